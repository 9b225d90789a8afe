"""The Cassie model and the scene (C MuJoCo; no JIT)."""

import mujoco
import numpy as np
import pytest
from mujoco import mjx

from cassie_mjx.sim import ball, build_cassie, robot, scene


@pytest.fixture(scope="module")
def model():
  return scene.make_model()


def test_committed_xml_matches_generator():
  assert build_cassie.ASSET_PATH.read_text() == build_cassie.build_xml(), (
      "assets/cassie.xml is stale: run python -m cassie_mjx.sim.build_cassie")


def test_robot_dimensions_and_mass():
  m = mujoco.MjModel.from_xml_path(str(build_cassie.ASSET_PATH))
  assert (m.nq, m.nv, m.nu, m.neq) == (35, 32, 10, 4)
  assert abs(m.body_mass.sum() - 33.3) <= 0.5


def test_scene_dimensions(model):
  # Robot 35/32 plus the ball's free joint (7/6); 10 motors.
  assert (model.nq, model.nv, model.nu) == (42, 38, 10)
  body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "ball")
  assert model.body_mass[body] == pytest.approx(0.6)
  assert abs(model.body_mass.sum() - model.body_mass[body] - 33.3) <= 0.5


def test_motor_gears_and_limits(model):
  gear = model.actuator_gear[:, 0]
  np.testing.assert_allclose(gear, [25, 25, 16, 16, 50] * 2)
  np.testing.assert_allclose(model.actuator_forcerange[:, 1], [4.5, 4.5, 12.2, 12.2, 0.9] * 2)
  # Output torque limits: 112.5, 195.2, 45 N m.
  np.testing.assert_allclose(model.actuator_forcerange[:, 1] * gear, [112.5, 112.5, 195.2, 195.2, 45] * 2)


def test_right_leg_mirrors_left(model):
  d = mujoco.MjData(model)
  mujoco.mj_resetDataKeyframe(model, d, 0)
  mujoco.mj_forward(model, d)
  for name in ("hip_pitch", "knee", "shin", "tarsus", "foot", "heel_spring", "plantar_rod"):
    left = d.body(f"left_{name}").xpos
    right = d.body(f"right_{name}").xpos
    np.testing.assert_allclose(right, left * [1, -1, 1], atol=1e-6, err_msg=name)
  # Feet (sole capsule of radius 0.02) rest on the floor in the home pose.
  lay = robot.Layout.from_model(model)
  feet = d.site_xpos[lay.foot_sites]
  np.testing.assert_allclose(feet[:, 2], 0.02, atol=0.002)
  # The achilles/plantar loops are closed at home (constraint violation < 2 mm).
  assert np.abs(d.efc_pos[d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY]).max() < 2e-3


def test_pd_hold_falls_over_without_feedback(model):
  """Documented fact: joint PD on the home pose alone does not balance."""
  d = robot.home_hold(model)
  heights = []
  for _ in range(int(3.0 / model.opt.timestep)):
    mujoco.mj_step(model, d)
    heights.append(d.qpos[2])
  assert heights[int(0.5 / model.opt.timestep)] > 0.85  # still up at 0.5 s
  assert min(heights) < 0.5  # down by 3 s


def test_contact_pairs_only(model):
  assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)
  names = {tuple(sorted((mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, a),
                         mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, b))))
           for a, b in zip(model.pair_geom1, model.pair_geom2)}
  assert ("floor", "left_foot") in names and ("ball", "floor") in names
  assert ("ball", "left_shin") in names and ("ball", "right_foot") in names
  assert len(ball.ball_contact_pair_ids(model)) == 9


def _pair_list(m):
  """The geom names of each pair, in the model's order."""
  return [tuple(sorted((mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, a),
                        mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, b))))
          for a, b in zip(m.pair_geom1, m.pair_geom2)]


def _pair_names(m):
  return set(_pair_list(m))


def test_the_floor_pelvis_pair_cannot_act_before_a_fall(model):
  """``scene.pelvis_floor: false`` (the training configs) leaves out exactly
  the floor-pelvis pair. It can go because it never acts in an episode: with
  the pelvis at the lowest height that is not a fall, at any tilt, the
  sphere's lowest point is 0.37 m above the floor, more than a pelvis
  falling at 5 m/s covers in a control period, and a fall ends the episode
  at the end of the period in which it happens."""
  from cassie_mjx.tasks.low_level import env as low_level
  without = scene.make_model(scene.SceneConfig(pelvis_floor=False))
  assert _pair_names(model) - _pair_names(without) == {("floor", "pelvis_collision")}
  assert _pair_names(without) < _pair_names(model)
  g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "pelvis_collision")
  assert model.geom_bodyid[g] == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
  lowest = min(low_level.LowLevelConfig().fall_height, 0.55)  # 0.55: base.CassieEnv.fallen's default
  clearance = lowest - np.linalg.norm(model.geom_pos[g]) - model.geom_size[g, 0]
  assert clearance > 0.35 and clearance > 5.0 * low_level.LowLevelConfig().core.ctrl_dt


def _model_arrays(m):
  """Every array of a compiled model and of its options, by name."""
  out = {f"opt.{k}": np.asarray(getattr(m.opt, k)) for k in dir(m.opt)
         if not k.startswith("_") and isinstance(getattr(m.opt, k), (int, float, np.ndarray))}
  out.update((k, getattr(m, k)) for k in dir(m) if not k.startswith("_") and isinstance(getattr(m, k), np.ndarray))
  return out


def _changed(a, b):
  """Names of the arrays that differ between two models' :func:`_model_arrays`."""
  a, b = _model_arrays(a), _model_arrays(b)
  return {k for k in a if a[k].shape != b[k].shape or a[k].tobytes() != b[k].tobytes()}


def test_speed_lever_switches_change_only_their_model_fields(model):
  """The solver switches of SceneConfig (docs/performance.md, "Speed
  levers"): by default MuJoCo's Newton solver, the automatic Jacobian and
  15 pairs, the foot-floor pairs of condim 3; each switch changes
  exactly its own fields of the compiled model."""
  foot = scene.foot_floor_pair_ids(model)
  assert model.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON and model.opt.jacobian == mujoco.mjtJacobian.mjJAC_AUTO
  assert model.npair == 15 and list(model.pair_dim[foot]) == [3, 3]
  for kw, fields in [({"solver": "cg"}, {"opt.solver"}), ({"jacobian": "dense"}, {"opt.jacobian"}),
                     ({"jacobian": "sparse"}, {"opt.jacobian"}), ({"foot_condim": 4}, {"pair_dim"}),
                     ({"foot_condim": 6}, {"pair_dim"})]:
    m = scene.make_model(scene.SceneConfig(**kw))
    assert _changed(model, m) == fields, kw
  assert scene.make_model(scene.SceneConfig(solver="cg")).opt.solver == mujoco.mjtSolver.mjSOL_CG
  assert scene.make_model(scene.SceneConfig(jacobian="sparse")).opt.jacobian == mujoco.mjtJacobian.mjJAC_SPARSE
  m = scene.make_model(scene.SceneConfig(foot_condim=6))
  assert list(m.pair_dim[foot]) == [6, 6] and (np.delete(m.pair_dim, foot) == np.delete(model.pair_dim, foot)).all()
  no_legs = scene.make_model(scene.SceneConfig(leg_pairs=False))
  assert _pair_names(model) - _pair_names(no_legs) == {("left_foot", "right_foot"),
                                                       ("left_tarsus_lower", "right_tarsus_lower")}
  legs = [i for i, names in enumerate(_pair_list(model)) if names not in _pair_list(no_legs)]
  arrays, fewer = _model_arrays(model), _model_arrays(no_legs)
  for k in {k for k in _changed(model, no_legs) if k.startswith("pair_")}:
    assert (np.delete(arrays[k], legs, axis=0) == fewer[k]).all(), k  # the other pairs as they were, in order
  assert {k for k in _changed(model, no_legs) if not k.startswith(("pair_", "name"))} == set()


def test_mjx_takes_every_foot_condim_with_both_cones():
  """MJX takes the foot-floor pairs at every allowed condim with either
  cone (it has no condim 1 with elliptic ones), with the CG solver and the
  sparse Jacobian: each model goes through ``mjx.put_model`` with those
  options, and the feet's 4 contacts (2 a capsule foot) get 2 (condim - 1)
  pyramid rows or condim elliptic rows each."""
  per_contact = {"pyramidal": lambda dim: 2 * (dim - 1), "elliptic": lambda dim: dim}
  for cone, rows in per_contact.items():
    nefc = {}
    for dim in scene.FOOT_CONDIMS:
      mx = mjx.put_model(scene.make_model(scene.SceneConfig(cone=cone, foot_condim=dim, solver="cg", jacobian="sparse")))
      assert mx.opt.solver == mjx.SolverType.CG and mx.opt.jacobian == mjx.JacobianType.SPARSE
      nefc[dim] = mjx.make_data(mx)._impl.efc_J.shape[0]  # pylint: disable=protected-access
    assert {dim: n - nefc[3] for dim, n in nefc.items()} == {dim: 4 * (rows(dim) - rows(3)) for dim in nefc}, cone


@pytest.mark.parametrize("make, message", [
    (lambda: scene.SceneConfig(timestep=0.0), "scene.timestep"),
    (lambda: scene.SceneConfig(iterations=0), "iterations"),
    (lambda: scene.SceneConfig(kp=(1.0, 2.0)), "scene.kp"),
    (lambda: ball.BallConfig(radius=0.0), "ball.radius"),
    (lambda: ball.BallConfig(mass=-1.0), "ball.mass"),
    (lambda: scene.SceneConfig(cone="round"), "scene.cone must be one of"),
    (lambda: scene.SceneConfig(plantar_linkage="open"), "scene.plantar_linkage must be one of"),
    (lambda: scene.SceneConfig(achilles_rod="spring"), "scene.achilles_rod must be one of"),
    (lambda: scene.SceneConfig(integrator="rk4"), r"scene.integrator must be one of \['euler', 'implicitfast'\], got 'rk4'"),
    (lambda: scene.SceneConfig(solver="pgs"), r"scene.solver must be one of \['newton', 'cg'\], got 'pgs'"),
    (lambda: scene.SceneConfig(jacobian="band"), r"scene.jacobian must be one of \['auto', 'dense', 'sparse'\]"),
    (lambda: scene.SceneConfig(foot_condim=1), r"scene.foot_condim must be one of \[3, 4, 6\] \(1, frictionless"),
    (lambda: scene.SceneConfig(leg_pairs="no"), "scene.leg_pairs must be true or false"),
])
def test_scene_config_errors_name_the_key(make, message):
  with pytest.raises(ValueError, match=message):
    make()


def test_ball_size_changes_the_model():
  m = scene.make_model(scene.SceneConfig(ball=ball.BallConfig(radius=0.15, mass=1.0)))
  g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ball")
  b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "ball")
  assert m.geom_size[g, 0] == pytest.approx(0.15) and m.body_mass[b] == pytest.approx(1.0)


def test_pyramidal_cones_soften_the_feet_with_friction_elliptic_ones_do_not():
  """Why ``scene.cone`` exists (docs/model.md, "Friction cones"): with
  MuJoCo's pyramidal cones a contact's regulariser grows with its friction
  coefficient, so over the randomised foot friction [0.3, 3.0] the
  foot-floor contact goes from stiff to soft (measured: R 0.033, 0.67 and
  30 at 0.3, 1 and 3); with elliptic cones its normal row keeps one
  softness whatever the friction."""
  pyr = {mu: robot.foot_contact_R("pyramidal", mu) for mu in (0.3, 1.0, 3.0)}
  assert pyr[3.0] / pyr[1.0] > 20 and pyr[1.0] / pyr[0.3] > 10, pyr
  ell = {mu: robot.foot_contact_R("elliptic", mu) for mu in (0.3, 1.0, 3.0)}
  assert ell[0.3] == pytest.approx(ell[1.0], rel=1e-9) and ell[3.0] == pytest.approx(ell[1.0], rel=1e-9), ell


def test_elliptic_scene_gives_the_ball_touch_pairs_three_dimensions():
  """MJX implements no condim-1 elliptic contact: the ball-Cassie pairs
  (detection only) are condim 1 under pyramidal cones and 3 under elliptic
  ones; every other pair keeps its dimension."""
  pyr = scene.make_model(scene.SceneConfig())
  ell = scene.make_model(scene.SceneConfig(cone="elliptic"))
  assert pyr.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and ell.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
  touch = ball.ball_contact_pair_ids(pyr)
  assert np.all(pyr.pair_dim[touch] == 1) and np.all(ell.pair_dim[touch] == 3)
  others = np.setdiff1d(np.arange(pyr.npair), touch)
  np.testing.assert_array_equal(pyr.pair_dim[others], ell.pair_dim[others])


def test_scene_without_the_ball_keeps_the_robot_indices():
  """``scene.with_ball: false``: no ball body, joint, geom or pair (6 fewer
  degrees of freedom, 7 fewer qpos); the robot's indices and its home pose
  are those of the scene with the ball, whose ball comes last."""
  full = scene.make_model(scene.SceneConfig())
  bare = scene.make_model(scene.SceneConfig(with_ball=False))
  assert (bare.nq, bare.nv, bare.nbody) == (full.nq - 7, full.nv - 6, full.nbody - 1)
  assert ball.ball_contact_pair_ids(bare).size == 0 and bare.npair == full.npair - 10
  np.testing.assert_array_equal(bare.key_qpos[0], full.key_qpos[0][:bare.nq])
  lf, lb = robot.Layout.from_model(full), robot.Layout.from_model(bare)
  np.testing.assert_array_equal(lf.motor_qpos, lb.motor_qpos)
  np.testing.assert_array_equal(lf.passive_qvel, lb.passive_qvel)
  assert lf.has_ball and not lb.has_ball and lb.ball_touch_geoms.size == 0
  d = mujoco.MjData(bare)
  with pytest.raises(ValueError, match="this scene has no ball"):
    ball.ball_pos(lb, d)
  with pytest.raises(ValueError, match="scene.with_ball must be true or false, got 'no'"):
    scene.SceneConfig(with_ball="no")


def test_kinematic_ball_is_a_mocap_body_without_degrees_of_freedom():
  """``ball.kinematic: true``: the ball is a mocap body (no joint, no floor
  pair), its velocity in userdata; its pairs with Cassie stay, and the
  robot's indices and home pose are those of the other scenes."""
  kb = ball.BallConfig(friction=(0.8, 0.005, 0.0), kinematic=True)
  full = scene.make_model(scene.SceneConfig())
  kin = scene.make_model(scene.SceneConfig(ball=kb))
  assert (kin.nq, kin.nv, kin.nbody, kin.nmocap, kin.nuserdata) == (full.nq - 7, full.nv - 6, full.nbody, 1, 3)
  assert kin.npair == full.npair - 1  # the floor-ball pair
  np.testing.assert_array_equal(ball.ball_contact_pair_ids(kin), ball.ball_contact_pair_ids(full) - 1)
  np.testing.assert_array_equal(kin.key_qpos[0], full.key_qpos[0][:kin.nq])
  np.testing.assert_allclose(kin.key_mpos[0], [20.0, 0.0, 0.14])  # parked at ball_park
  lk, lf = robot.Layout.from_model(kin), robot.Layout.from_model(full)
  assert lk.has_ball and lk.kinematic_ball and not lf.kinematic_ball and lk.ball_qpos == lk.ball_qvel == -1
  np.testing.assert_array_equal(lk.ball_touch_geoms, lf.ball_touch_geoms)
  np.testing.assert_array_equal(lk.motor_qpos, lf.motor_qpos)
  # set_ball / ball_pos / ball_vel on C MuJoCo data (in place) and on mjx.Data.
  d = mujoco.MjData(kin)
  ball.set_ball(lk, d, [3.0, 1.0, 0.14], [-2.0, 0.5, 0.0])
  np.testing.assert_allclose(np.asarray(ball.ball_pos(lk, d)), [3.0, 1.0, 0.14], rtol=1e-6)
  np.testing.assert_allclose(np.asarray(ball.ball_vel(lk, d)), [-2.0, 0.5, 0.0], rtol=1e-6)
  ball.roll_ball(lk, d, 0.5)
  np.testing.assert_allclose(d.mocap_pos[0], [2.0, 1.25, 0.14], rtol=1e-6)
  dx = ball.set_ball(lk, mjx.make_data(kin), [3.0, 1.0, 0.14], [-2.0, 0.5, 0.0])
  np.testing.assert_allclose(np.asarray(ball.roll_ball(lk, dx, 0.5).mocap_pos[0]), [2.0, 1.25, 0.14], rtol=1e-6)
  df = ball.set_ball(lf, mujoco.MjData(full), [3.0, 1.0, 0.14], [-2.0, 0.5, 0.0])
  np.testing.assert_allclose(df.qvel[lf.ball_qvel + 3:lf.ball_qvel + 6], np.array([-0.5, -2.0, 0.0]) / 0.14,
                             rtol=1e-6)  # a free ball rolls: omega = z x v / r
  assert ball.roll_ball(lf, df, 0.5) is df and df.qpos[lf.ball_qpos] == pytest.approx(3.0)
  with pytest.raises(ValueError, match="ball.kinematic: true keeps the ball's speed.*third entry to 0"):
    ball.BallConfig(kinematic=True)
  with pytest.raises(ValueError, match="ball.kinematic must be true or false, got 'yes'"):
    ball.BallConfig(friction=(0.8, 0.005, 0.0), kinematic="yes")




@pytest.mark.parametrize("kw, removed_dofs, neq, ntendon", [
    (dict(plantar_linkage="lumped"), 4, 2, 0),
    (dict(achilles_rod="distance"), 6, 4, 2),
    (scene.REDUCTIONS, 10, 2, 2),
])
def test_reduced_models_keep_the_home_pose_and_the_mass(kw, removed_dofs, neq, ntendon):
  """The model reductions (docs/model.md, "A reduced model") take degrees
  of freedom and equality rows out, keep every remaining body where the
  full model has it at the home pose, and keep the robot's mass; the home
  pose is the full model's, joint by joint (``robot.state_index``)."""
  full = scene.make_model(scene.SceneConfig(with_ball=False))
  red = scene.make_model(scene.SceneConfig(with_ball=False, **kw))
  assert (red.nv, red.neq, red.ntendon) == (full.nv - removed_dofs, neq, ntendon)
  assert red.body_mass.sum() == pytest.approx(full.body_mass.sum(), abs=1e-9)
  iq, iv = robot.state_index(full, red)
  np.testing.assert_array_equal(red.key_qpos[0], full.key_qpos[0][iq])
  assert iv.shape == (red.nv,)
  df, dr = robot.home_hold(full), robot.home_hold(red)
  B = mujoco.mjtObj.mjOBJ_BODY
  for b in range(red.nbody):
    name = mujoco.mj_id2name(red, B, b)
    i = mujoco.mj_name2id(full, B, name)
    if i >= 0:
      np.testing.assert_allclose(dr.xpos[b], df.xpos[i], atol=1e-12, err_msg=name)
  lf, lr = robot.Layout.from_model(full), robot.Layout.from_model(red)
  np.testing.assert_array_equal(robot.motor_pos(lr, dr), robot.motor_pos(lf, df))
  np.testing.assert_array_equal(robot.passive_pos(lr, dr), robot.passive_pos(lf, df))


def test_lumped_foot_linkage_moves_its_inertia_into_the_foot_joint():
  """The crank turns with the foot (a parallelogram): its moment about its
  axis plus the rod's mass on the crank's 55 mm radius become the foot
  joint's extra armature, the crank's damping its extra damping."""
  full = scene.make_model(scene.SceneConfig(with_ball=False))
  red = scene.make_model(scene.SceneConfig(with_ball=False, plantar_linkage="lumped"))
  J = mujoco.mjtObj.mjOBJ_JOINT
  for side in ("left", "right"):
    assert mujoco.mj_name2id(red, J, f"{side}_foot_crank") == mujoco.mj_name2id(red, J, f"{side}_plantar_rod") == -1
    f0 = full.jnt_dofadr[mujoco.mj_name2id(full, J, f"{side}_foot")]
    f1 = red.jnt_dofadr[mujoco.mj_name2id(red, J, f"{side}_foot")]
    crank = full.jnt_dofadr[mujoco.mj_name2id(full, J, f"{side}_foot_crank")]
    rod = mujoco.mj_name2id(full, mujoco.mjtObj.mjOBJ_BODY, f"{side}_plantar_rod")
    extra = red.dof_armature[f1] - full.dof_armature[f0]
    # crank: I_zz + m (x^2 + y^2) of its COM; rod: m r^2, r = 55 mm.
    assert extra == pytest.approx(6.3362e-05 + 0.1261 * (0.00493**2 + 2e-05**2) + full.body_mass[rod] * 0.055**2, rel=1e-6)
    assert red.dof_damping[f1] == pytest.approx(full.dof_damping[f0] + full.dof_damping[crank])


def test_achilles_rod_as_a_distance_keeps_the_rod_length_at_home():
  """``achilles_rod: distance``: a spatial tendon from the rod's hip end to
  its heel end, held at the rod's 0.5012 m; at the home pose it is within
  the full model's loop-closure tolerance (2 mm)."""
  red = scene.make_model(scene.SceneConfig(with_ball=False, achilles_rod="distance"))
  d = robot.home_hold(red)
  np.testing.assert_allclose(d.ten_length, 0.5012, atol=2e-3)
  assert (red.eq_type == mujoco.mjtEq.mjEQ_TENDON).sum() == 2
  # length - length at qpos0 is held at data[0]: length0 + data[0] is the rod's length.
  t = red.eq_obj1id[red.eq_type == mujoco.mjtEq.mjEQ_TENDON]
  np.testing.assert_allclose(red.tendon_length0[t] + red.eq_data[red.eq_type == mujoco.mjtEq.mjEQ_TENDON, 0], 0.5012,
                             atol=1e-9)


def test_state_index_names_a_missing_joint():
  red = scene.make_model(scene.SceneConfig(with_ball=False, **scene.REDUCTIONS))
  full = scene.make_model(scene.SceneConfig())
  with pytest.raises(ValueError, match="joint 'left_achilles_rod' of the target model is not in the source model"):
    robot.state_index(red, full)
