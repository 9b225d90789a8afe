"""Reference hop and the low-level stand/hop environment."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cassie_mjx
from cassie_mjx.sim import ball, robot, scene
from cassie_mjx.tasks.low_level import env as low_level
from cassie_mjx.tasks.low_level import reference


@pytest.fixture(scope="module")
def ref():
  return reference.make_jump_reference()


def test_hop_reference_clears_the_ball(ref):
  ball_d = 2 * ball.BallConfig().radius
  sole_peak = ref.foot_z.max() - reference.FOOT_SITE_REST
  assert sole_peak > ball_d + 0.05
  first, last = ref.flight
  assert np.all(ref.stance[first:last + 1] == 0) and ref.stance[0] == 1 and ref.stance[-1] == 1
  # Ballistic flight: lands at the take-off height, vz0 = g T / 2.
  t_flight = (last - first + 1) * (1 / 30)  # the last flight sample is the touchdown
  assert ref.pelvis_z.max() == pytest.approx(0.98 + 9.81 * t_flight**2 / 8, abs=0.02)
  assert ref.pelvis_z[-1] == pytest.approx(ref.stand_height)


def test_hop_reference_is_built_once_per_config(ref):
  """Every LowLevel env asks for its reference; the IK runs once per
  JumpConfig (and the reference's model compiles once)."""
  assert reference.make_jump_reference() is ref
  assert reference.reference_model() is reference.reference_model()


def test_ik_reference_puts_feet_where_asked(ref):
  """Forward kinematics of the reference motor angles (tarsus from the loop)
  reproduces the planned leg length at every step."""
  ik = reference.LegIK(scene.make_model())
  for t in range(0, ref.n, 5):
    x = ref.motors[t]
    q = ik._set("left", ik.home, np.array([x[0], x[2], x[3], x[4]]))  # pylint: disable=protected-access
    ik._fk(q)  # pylint: disable=protected-access
    foot = ik.d.site_xpos[ik.site["left"]] - q[0:3]
    assert foot[2] == pytest.approx(-(ref.pelvis_z[t] - ref.foot_z[t]), abs=2e-3)
    assert abs(ik._loop_gap("left", q)) < 1e-6  # pylint: disable=protected-access


def test_jump_config_validation():
  with pytest.raises(ValueError, match="jump.crouch_height"):
    reference.JumpConfig(crouch_height=1.2)
  with pytest.raises(ValueError, match="jump.flight_time"):
    reference.JumpConfig(flight_time=0.0)
  with pytest.raises(ValueError, match=r"jump.foot_placement must be in \[0, 1.5\], got -0.1"):
    reference.JumpConfig(foot_placement=-0.1)
  with pytest.raises(ValueError, match=r"jump.launch must be one of \['ramp', 'pendulum'\], got 'lip'"):
    reference.JumpConfig(launch="lip")


def test_default_reference_has_no_velocity_lean(ref):
  assert not ref.motor_delta.any() and not ref.foot_offset.any()


@pytest.fixture(scope="module")
def placed_ref():
  return reference.make_jump_reference(reference.JumpConfig(foot_placement=1.0))


def test_foot_placement_keeps_the_feet_planted_in_stance(placed_ref):
  """With foot_placement 1 the stance feet stay where they are on the
  floor while the pelvis travels (per m/s of command): at the origin up to
  take-off, at the hop's end point from touchdown on; and forward kinematics
  of the leaning motor angles puts each foot site there (x and y commands,
  both signs), at the in-place hop's height."""
  ref = placed_ref
  first, last = ref.flight
  np.testing.assert_allclose((ref.travel + ref.foot_offset)[:first], 0.0, atol=1e-9)
  np.testing.assert_allclose((ref.travel + ref.foot_offset)[last + 1:], ref.travel[-1], atol=1e-9)
  assert ref.foot_offset[first - 1] < -0.1 and ref.foot_offset[last] > 0.1  # behind, then ahead
  ik = reference.LegIK(scene.make_model())
  hw = reference.JumpConfig().stance_half_width
  for d, (ax, sign) in enumerate(((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0))):
    for t in (first - 1, (first + last) // 2, last, ref.n - 8):
      x = ref.motors[t] + ref.motor_delta[d, t]
      for side, base_i, y0 in (("left", 0, hw), ("right", 5, -hw)):
        q = ik._set(side, ik.home, x[[base_i, base_i + 2, base_i + 3, base_i + 4]])  # pylint: disable=protected-access
        ik._fk(q)  # pylint: disable=protected-access
        foot = ik.d.site_xpos[ik.site[side]] - q[0:3]
        want = np.array([0.0, y0, -(ref.pelvis_z[t] - ref.foot_z[t])])
        want[ax] += sign * ref.foot_offset[t]
        np.testing.assert_allclose(foot, want, atol=2e-3, err_msg=f"{side} foot, row {t}, command {d}")


def test_ramp_launch_needs_a_centre_of_pressure_beyond_the_foot(placed_ref):
  """The kinematic ramp (the default reference, jump.launch: ramp) starts the pelvis
  moving only at push-off: at 1 m/s an upright pelvis over planted feet
  would need its centre of pressure about 0.3 m behind the foot site, four
  times as far as the sole reaches (docs/low_level.md, "Dynamics of the
  horizontal motion")."""
  assert placed_ref.launch_cop.min() < -3 * reference.FOOT_HALF_LENGTH
  assert placed_ref.landing_cop.max() > 2 * reference.FOOT_HALF_LENGTH
  assert not placed_ref.launch_cop[:6].any()  # no motion, no shift, in the first crouch steps


@pytest.fixture(scope="module")
def pendulum_ref():
  return reference.make_jump_reference(reference.JumpConfig(foot_placement=1.0, launch="pendulum"))


def test_pendulum_launch_is_a_pendulum_over_planted_feet(pendulum_ref, placed_ref):
  """launch: pendulum. The pelvis starts moving with the crouch and leaves
  the floor at the commanded speed, and lands and comes to rest over its
  planted feet. Inverse dynamics of the sampled motion (``launch_cop``,
  ``landing_cop``) recovers the centre of pressure the forward pendulum was
  solved with: constant through the launch, inside the sole; ahead of the
  foot through absorption and back under it by the end."""
  ref = pendulum_ref
  first, last = ref.flight
  assert ref.n == placed_ref.n and ref.flight == placed_ref.flight
  np.testing.assert_allclose(ref.pelvis_z, placed_ref.pelvis_z)  # same heights
  s = ref.speed
  assert 0 < s[0] < 0.05 and np.all(np.diff(s[:first]) > 0) and s[first - 1] == pytest.approx(1.0)
  np.testing.assert_allclose(s[first:last + 1], 1.0)
  assert np.all(np.diff(s[last:]) < 1e-9) and abs(s[-1]) < 0.01
  np.testing.assert_allclose(np.diff(ref.travel[first - 1:last + 1]), 1 / 30)  # flight at 1 m/s
  _, _, (delta, p0) = reference._pendulum_speed(reference.JumpConfig(), reference._segments(reference.JumpConfig()))  # pylint: disable=protected-access
  assert -reference.FOOT_HALF_LENGTH < delta < -0.06
  np.testing.assert_allclose(ref.launch_cop[1:-2], delta, atol=3e-3)
  assert np.all(np.abs(ref.launch_cop) < reference.FOOT_HALF_LENGTH)
  np.testing.assert_allclose(ref.landing_cop[1:5], p0, atol=3e-3)
  assert abs(ref.landing_cop[-1]) < 5e-3
  # Planted feet: behind the hip at take-off, ahead of it at touchdown.
  np.testing.assert_allclose((ref.travel + ref.foot_offset)[:first], 0.0, atol=1e-9)
  np.testing.assert_allclose((ref.travel + ref.foot_offset)[last + 1:], ref.travel[-1], atol=1e-9)
  # A longer recovery brakes with less: inside the sole from 0.45 s on.
  cfg = reference.JumpConfig(recover_time=0.45)
  _, _, (_, p_slow) = reference._pendulum_speed(cfg, reference._segments(cfg))  # pylint: disable=protected-access
  assert p_slow < reference.FOOT_HALF_LENGTH < p0


def test_pendulum_config_resolves_to_the_pendulum_reference():
  """configs/low_level_pendulum.yaml: the pendulum reference, planted feet,
  the slower recovery, and the toe feed-forward and the load shift at
  launch only. It and low_level_pendulum_fast.yaml resolve to the env
  config their shipped π_L's task.yaml records (reference, reward, physics),
  but for the floor-pelvis contact pair, which acts only after a fall
  (scene.SceneConfig.pelvis_floor)."""
  import pathlib  # pylint: disable=import-outside-toplevel
  from cassie_mjx import config, shipped  # pylint: disable=import-outside-toplevel
  from cassie_mjx.learning import config as run_config
  root = pathlib.Path(cassie_mjx.__file__).resolve().parent.parent / "configs"
  cfg, env_cfg = run_config.resolve(config.load_yaml(root / "low_level_pendulum.yaml"))
  assert cfg.task == "low_level" and cfg.run_name == "low_level_pendulum"
  assert (env_cfg.jump.launch, env_cfg.jump.foot_placement, env_cfg.jump.recover_time,
          env_cfg.jump.toe_feedforward, env_cfg.jump.load_shift,
          env_cfg.jump.landing_feedforward) == ("pendulum", 1.0, 0.45, 1.0, 1.0, 0.0)
  assert env_cfg.reward.pelvis_vel == 0.6 and env_cfg.core.scene.timestep == 1 / 240
  _, _, (_, p0) = reference._pendulum_speed(env_cfg.jump, reference._segments(env_cfg.jump))  # pylint: disable=protected-access
  assert 0 < p0 < reference.FOOT_HALF_LENGTH
  for name in shipped.low_levels():
    entry = shipped.get(name)
    cfg, env_cfg = run_config.resolve(config.load_yaml(root.parent / entry.config))
    assert cfg.run_name == name
    trained = low_level.trained_config(name)
    scene_cfg = dataclasses.replace(env_cfg.core.scene, pelvis_floor=trained.core.scene.pelvis_floor)
    assert dataclasses.replace(env_cfg, core=dataclasses.replace(env_cfg.core, scene=scene_cfg)) == trained, name


def test_fast_pendulum_config_leaves_the_floor_sooner_with_the_centre_of_pressure_in_the_sole():
  """configs/low_level_pendulum_fast.yaml is the pendulum config with a
  shallower, shorter crouch and a shorter push-off: its reference leaves
  the floor 11 control steps after the command instead of 15, flies as
  long and, for a hop toward the ball at half the command range
  (setup 2's scripted π_H), still asks for a centre of pressure inside
  the sole at launch."""
  import pathlib  # pylint: disable=import-outside-toplevel
  from cassie_mjx import config  # pylint: disable=import-outside-toplevel
  from cassie_mjx.learning import config as run_config
  root = pathlib.Path(cassie_mjx.__file__).resolve().parent.parent / "configs"
  cfg, fast = run_config.resolve(config.load_yaml(root / "low_level_pendulum_fast.yaml"))
  base_cfg, base = run_config.resolve(config.load_yaml(root / "low_level_pendulum.yaml"))
  assert cfg.run_name == "low_level_pendulum_fast" and cfg.ppo == base_cfg.ppo and fast.reward == base.reward
  assert (fast.jump.crouch_height, fast.jump.crouch_time, fast.jump.push_time) == (0.86, 0.2, 0.167)
  assert dataclasses.replace(fast.jump, crouch_height=0.82, crouch_time=0.3, push_time=0.2) == base.jump
  ref_fast, ref = reference.make_jump_reference(fast.jump), reference.make_jump_reference(base.jump)
  assert (ref.flight[0], ref_fast.flight[0]) == (15, 11)
  assert ref_fast.flight[1] - ref_fast.flight[0] == ref.flight[1] - ref.flight[0]
  _, _, (delta, _) = reference._pendulum_speed(fast.jump, reference._segments(fast.jump))  # pylint: disable=protected-access
  assert 0.5 * abs(delta) < reference.FOOT_HALF_LENGTH < abs(delta)  # inside up to 0.5 m/s, not at 1 m/s


def _foot_cop(m, d, lay):
  """Centre of pressure of each foot along x, from its foot site (m), and its normal load (N)."""
  import mujoco  # pylint: disable=import-outside-toplevel
  out = []
  for side, site in zip(("left", "right"), lay.foot_sites):
    g = m.geom(f"{side}_foot").id
    fz = mx = 0.0
    for i in range(d.ncon):
      c = d.contact[i]
      if g in (c.geom1, c.geom2):
        f = np.zeros(6)
        mujoco.mj_contactForce(m, d, i, f)
        fz += f[0]
        mx += f[0] * c.pos[0]
    out.append((mx / fz - d.site_xpos[site][0], fz))
  return np.array(out)


def test_toe_feedforward_moves_the_centre_of_pressure_by_torque_over_load():
  """What jump.toe_feedforward relies on, in C MuJoCo: on the reference's
  standing pose (0.15 s after release, the load settled at about 210 N a
  foot), offsetting both foot motors' PD targets by +-0.15 rad changes the
  toe torque by about Kp x 0.15 = 3 N m (within 30 %: the foot yields a
  little) and moves each foot's centre of pressure by that change over the
  load (back for +, forward for -), within 15 %."""
  import mujoco  # pylint: disable=import-outside-toplevel
  m = scene.make_model(scene.SceneConfig(with_ball=False))
  lay = robot.Layout.from_model(m)
  ref = reference.make_jump_reference()
  iq, _ = robot.state_index(reference.reference_model(), m)
  feet = [i for i in range(m.nu) if m.actuator(i).name.endswith("_foot")]
  kp = m.actuator_gainprm[feet[0], 0] * m.actuator_gear[feet[0], 0]
  dofs = [m.jnt_dofadr[m.joint(f"{side}_foot").id] for side in ("left", "right")]

  def settle(offset):
    d = mujoco.MjData(m)
    d.qpos[:] = ref.stand_qpos[iq]
    mujoco.mj_forward(m, d)
    ctrl = d.qpos[lay.motor_qpos].copy()
    ctrl[feet] += offset
    for _ in range(int(0.15 / m.opt.timestep)):
      d.ctrl[:] = ctrl
      mujoco.mj_step(m, d)
    return _foot_cop(m, d, lay), d.qfrc_actuator[dofs].copy()

  (base, tq0) = settle(0.0)
  for off in (0.15, -0.15):
    got, tq = settle(off)
    np.testing.assert_allclose(tq - tq0, kp * off, rtol=0.3, err_msg=f"toe torque, offset {off}")
    np.testing.assert_allclose(got[:, 0] - base[:, 0], -(tq - tq0) / got[:, 1], rtol=0.15,
                               err_msg=f"centre of pressure, offset {off}")


def test_leg_thrust_moves_the_load_between_the_feet():
  """What jump.load_shift relies on, in C MuJoCo: on the reference's
  standing pose (0.15 s after release, about 210 N a foot), PD-target
  offsets of LegIK.thrust_torque / Kp asking for +dF more vertical force
  under the left foot and -dF under the right move the load towards the
  left foot for dF > 0 and towards the right for dF < 0, by 30-100 % of dF
  (measured 45 %: the legs yield, so the targets' torque is not all
  realised), and roll the pelvis by less than 0.5 degrees. The torque has no
  foot-motor part and no hip yaw."""
  import mujoco  # pylint: disable=import-outside-toplevel
  m = scene.make_model(scene.SceneConfig(with_ball=False))
  lay = robot.Layout.from_model(m)
  ref = reference.make_jump_reference()
  ik = reference.LegIK(reference.reference_model())
  iq, _ = robot.state_index(reference.reference_model(), m)
  kp = m.actuator_gainprm[:, 0] * m.actuator_gear[:, 0]

  def settle(dfz):
    tau = np.zeros(10)
    for k, (side, sign) in enumerate((("left", 1.0), ("right", -1.0))):
      tau[5 * k + np.array([0, 2, 3, 4])] = ik.thrust_torque(side, ref.stand_qpos, sign * dfz)
    d = mujoco.MjData(m)
    d.qpos[:] = ref.stand_qpos[iq]
    mujoco.mj_forward(m, d)
    ctrl = d.qpos[lay.motor_qpos] + tau / kp
    for _ in range(int(0.15 / m.opt.timestep)):
      d.ctrl[:] = ctrl
      mujoco.mj_step(m, d)
    w, x, y, z = d.qpos[3:7]
    return tau, _foot_cop(m, d, lay)[:, 1], np.degrees(np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))

  _, base, _ = settle(0.0)
  assert abs(base[0] - base[1]) < 5.0 and 150 < base.mean() < 260
  for dfz in (60.0, -60.0):
    tau, loads, roll = settle(dfz)
    assert np.all(tau[[1, 4, 6, 9]] == 0.0) and abs(tau[3]) > 5.0  # the knee does most of it
    moved = (loads[0] - base[0] - (loads[1] - base[1])) / 2.0
    assert 0.3 * abs(dfz) < moved * np.sign(dfz) < abs(dfz), (dfz, loads, base)
    assert abs(roll) < 0.5, roll


def test_toe_feedforward_offsets_only_the_foot_targets(ll_fns):
  """jump.toe_feedforward adds vx x toe_torque / Kp to the two foot motors'
  PD targets and to nothing else; the tracked reference is unchanged."""
  cfg = lambda g: low_level.LowLevelConfig(jump=reference.JumpConfig(launch="pendulum", toe_feedforward=g))
  on, off = low_level.LowLevel(cfg(1.0)), low_level.LowLevel(cfg(0.0))
  s = ll_fns[0](jax.random.PRNGKey(0))
  row = on.ref.flight[0] - 3  # push-off: the centre of pressure behind the foot
  s = s.replace(info=dict(s.info, mode=jnp.asarray(1, jnp.int32), phase=jnp.asarray(row - 1, jnp.int32),
                          cmd_v=jnp.array([0.8, -0.5])))
  a = jnp.zeros(on.action_size)
  t_on = np.asarray(on.plan_step(s, a, jnp.asarray(False), jnp.zeros(2))["targets"])
  t_off = np.asarray(off.plan_step(s, a, jnp.asarray(False), jnp.zeros(2))["targets"])
  want = np.zeros(10)
  want[[4, 9]] = 0.8 * on.ref.toe_torque[row] / 20.0
  assert on.ref.toe_torque[row] > 10.0  # N m per m/s: well beyond the residual's 6 N m
  np.testing.assert_allclose(t_on - t_off, want, atol=1e-6)
  np.testing.assert_allclose(on.ref_motors(row, jnp.array([0.8, -0.5])), off.ref_motors(row, jnp.array([0.8, -0.5])))
  with pytest.raises(ValueError, match=r"jump.toe_feedforward must be in \[0, 1.5\], got 2"):
    reference.JumpConfig(toe_feedforward=2)
  # jump.load_shift: vy x leg_torque / Kp on the hip roll, hip pitch and knee
  # targets, opposite on the two legs, added to the toe's.
  both = low_level.LowLevel(low_level.LowLevelConfig(jump=reference.JumpConfig(
      launch="pendulum", toe_feedforward=1.0, load_shift=2.0)))
  t_both = np.asarray(both.plan_step(s, a, jnp.asarray(False), jnp.zeros(2))["targets"])
  kp = np.array([400.0, 200.0, 200.0, 500.0, 20.0] * 2)
  lt = both.ref.leg_torque[row]
  np.testing.assert_allclose(t_both - t_on, 2.0 * -0.5 * lt / kp, atol=1e-6)
  assert lt[3] * lt[8] < 0 and abs(lt[3]) > 20.0 and np.all(lt[[1, 4, 6, 9]] == 0.0)
  # vy > 0 needs the centre of pressure on the right (-y): the right leg pushes more.
  assert on.ref.launch_cop[row] < 0 and lt[3] < 0 < lt[8]
  with pytest.raises(ValueError, match=r"jump.load_shift must be in \[0, 3.0\], got -1"):
    reference.JumpConfig(load_shift=-1)
  # jump.landing_feedforward scales both from touchdown on and leaves the launch alone.
  half = low_level.LowLevel(low_level.LowLevelConfig(jump=reference.JumpConfig(
      launch="pendulum", toe_feedforward=1.0, load_shift=2.0, landing_feedforward=0.5)))
  land = both.ref.flight[1] + 2
  assert np.abs(np.asarray(both._ff[land])).max() > 0.05  # pylint: disable=protected-access
  np.testing.assert_allclose(half._ff[land], 0.5 * both._ff[land], atol=1e-7)  # pylint: disable=protected-access
  np.testing.assert_allclose(half._ff[row], both._ff[row], atol=1e-7)  # pylint: disable=protected-access


def test_env_reference_motors_follow_the_command(placed_ref):
  """The env's motor reference is the in-place hop's plus the lean,
  piecewise linear in (vx, vy); standing rows and foot_placement 0 have none."""
  env = low_level.LowLevel(low_level.LowLevelConfig(jump=reference.JumpConfig(foot_placement=1.0)))
  row = placed_ref.flight[0] - 1
  m0 = placed_ref.motors[row]
  got = env.ref_motors(row, jnp.array([0.5, -0.25]))
  want = m0 + 0.5 * placed_ref.motor_delta[0, row] + 0.25 * placed_ref.motor_delta[3, row]
  np.testing.assert_allclose(got, want, atol=1e-6)
  stand = env.n_jump
  np.testing.assert_allclose(env.ref_motors(stand, jnp.array([1.0, 1.0])), placed_ref.stand_motors, atol=1e-6)
  plain = low_level.LowLevel()
  np.testing.assert_allclose(plain.ref_motors(row, jnp.array([1.0, 1.0])), m0, atol=1e-6)
  # A mid-hop reset on the leaning reference starts from the leaning pose:
  # at take-off under a (1, 0) command both feet are planted behind the hip.
  import mujoco  # pylint: disable=import-outside-toplevel
  m = scene.make_model()
  d = mujoco.MjData(m)
  lay = robot.Layout.from_model(m)
  hw = reference.JumpConfig().stance_half_width
  d.qpos[:] = np.asarray(env.ref_qpos(row, jnp.array([1.0, 0.0])))
  mujoco.mj_kinematics(m, d)
  feet = d.site_xpos[lay.foot_sites] - d.qpos[0:3]
  np.testing.assert_allclose(feet[:, 0], placed_ref.foot_offset[row], atol=3e-3)
  np.testing.assert_allclose(feet[:, 1], [hw, -hw], atol=3e-3)
  np.testing.assert_allclose(feet[:, 2], placed_ref.foot_z[row] - placed_ref.pelvis_z[row], atol=3e-3)
  np.testing.assert_allclose(env.ref_qpos(stand, jnp.array([1.0, 1.0])), placed_ref.stand_qpos, atol=1e-6)


@pytest.fixture(scope="module")
def ll_env():
  return low_level.LowLevel()


@pytest.fixture(scope="module")
def ll_fns(ll_env):
  """The module's two compiled functions. ``command_step`` (the explicit
  commands of the tasks above) is tested through ``step``, its random
  schedule, which calls it: one compiled physics step instead of two (each
  about 35 s of compilation on 2 cores)."""
  return jax.jit(ll_env.reset), jax.jit(ll_env.step)


def _hop_now(s):
  """The state with the schedule's standing timer run out: the next
  ``step`` asks for a hop."""
  return s.replace(info=dict(s.info, stand_timer=jnp.asarray(0, jnp.int32)))


def _stand_on(s):
  """The state with a standing timer far in the future: no hop is asked for."""
  return s.replace(info=dict(s.info, stand_timer=jnp.asarray(10_000, jnp.int32)))


def test_observation_layout(ll_env, ll_fns):
  lay = ll_env.obs_layout()
  assert lay["ref_7"][1] == ll_env.observation_size == 139
  s = ll_fns[0](jax.random.PRNGKey(0))
  assert s.obs.shape == (139,)


def test_command_latch_and_reference_preview(ll_env, ll_fns):
  """The schedule asks for a hop at a random velocity, then, mid-hop, asks
  for none and draws a new velocity every step (``step`` hands both to
  ``command_step``): the hop runs on at the velocity latched at its start."""
  reset, step = ll_fns
  s = _hop_now(reset(jax.random.PRNGKey(2)))  # a seed whose hop is not one of the in-place ones
  zero = jnp.zeros(10)
  s = step(s, zero)
  assert int(s.info["mode"]) == 1 and int(s.info["phase"]) == 1
  latched = np.asarray(s.info["cmd_v"])
  assert np.all(np.abs(latched) <= ll_env.config.command_range) and np.abs(latched).min() > 0.1
  for _ in range(5):
    s = step(s, zero)
  assert int(s.info["mode"]) == 1 and int(s.info["phase"]) == 6
  np.testing.assert_array_equal(np.asarray(s.info["cmd_v"]), latched)
  # The schedule did offer another velocity: had Cassie been standing at
  # this state, the hop it asked for would have started at a different one.
  standing = s.replace(info=dict(s.info, mode=jnp.zeros_like(s.info["mode"])))
  offered = step(_hop_now(standing), zero)
  assert int(offered.info["mode"]) == 1
  assert not np.array_equal(np.asarray(offered.info["cmd_v"]), latched)
  # The observation previews the reference 1, 3 and 7 steps ahead.
  lay = ll_env.obs_layout()
  r1 = np.asarray(s.obs[slice(*lay["ref_1"])])
  r7 = np.asarray(s.obs[slice(*lay["ref_7"])])
  assert r1[7] == pytest.approx(7 / ll_env.n_jump) and r7[7] == pytest.approx(13 / ll_env.n_jump)
  assert r1[6] == 1.0  # hop flag


def test_random_schedule_hops_and_logs_named_terms(ll_env, ll_fns):
  reset, step = ll_fns
  s = reset(jax.random.PRNGKey(2))
  s = s.replace(info=dict(s.info, stand_timer=jnp.asarray(2, jnp.int32)))
  modes = []
  for _ in range(6):
    s = step(s, jnp.zeros(10))
    modes.append(int(s.info["mode"]))
  assert modes[0] == 0 and 1 in modes  # the schedule issued a hop
  for k in low_level.RewardScales.__dataclass_fields__:
    assert f"reward/{k}" in s.metrics and np.isfinite(float(s.metrics[f"reward/{k}"]))
  assert np.isfinite(float(s.reward))


def test_no_global_position_in_observation(ll_env, ll_fns):
  """Shifting the robot on the floor leaves the observation unchanged."""
  reset, step = ll_fns
  s = _stand_on(reset(jax.random.PRNGKey(3)))
  moved = s.pipeline_state.qpos.at[0:2].add(jnp.array([3.0, -2.0]))
  s2 = s.replace(pipeline_state=s.pipeline_state.replace(qpos=moved),
                 info=dict(s.info, origin=s.info["origin"] + jnp.array([3.0, -2.0])))
  a, b = step(s, jnp.zeros(10)), step(s2, jnp.zeros(10))
  # Equal up to float32 rounding of positions 3 m away from the origin.
  np.testing.assert_allclose(np.asarray(a.obs), np.asarray(b.obs), atol=1e-3)
  assert not np.allclose(np.asarray(a.pipeline_state.qpos[0:2]), np.asarray(b.pipeline_state.qpos[0:2]))


def test_diverged_physics_ends_the_episode_without_nans(ll_env, ll_fns):
  """A blown-up state (NaN velocity) is flagged, ends the episode (Brax's
  auto-reset replaces it) and never reaches the learner as NaN."""
  reset, step = ll_fns
  s = _stand_on(reset(jax.random.PRNGKey(4)))
  ok = step(s, jnp.zeros(10))
  assert float(ok.metrics["diverged"]) == 0.0
  bad = s.replace(pipeline_state=s.pipeline_state.replace(qvel=s.pipeline_state.qvel.at[7].set(jnp.nan)))
  out = step(bad, jnp.zeros(10))
  assert float(out.metrics["diverged"]) == 1.0 and float(out.done) == 1.0
  assert np.all(np.isfinite(np.asarray(out.obs))) and np.isfinite(float(out.reward))
  # Exploding (finite but absurd) velocities count as divergence too.
  fast = s.replace(pipeline_state=s.pipeline_state.replace(qvel=s.pipeline_state.qvel.at[0].set(5e3)))
  assert bool(ll_env.diverged(fast.pipeline_state))


def test_reference_poses_match_the_reference(ref):
  """The whole-model pose of each row (used for resets mid-hop) has its feet
  where the row says, the stance width of the config, closed loops and the
  row's vertical velocity."""
  import mujoco  # pylint: disable=import-outside-toplevel
  m = scene.make_model()
  d = mujoco.MjData(m)
  lay = robot.Layout.from_model(m)
  hw = reference.JumpConfig().stance_half_width
  for t in list(range(0, ref.n, 4)) + [None]:
    d.qpos[:] = ref.stand_qpos if t is None else ref.qpos[t]
    mujoco.mj_kinematics(m, d)
    feet = d.site_xpos[lay.foot_sites]
    want_z = ref.foot_z[-1] if t is None else ref.foot_z[t]
    np.testing.assert_allclose(feet[:, 2], want_z, atol=2e-3)
    np.testing.assert_allclose(feet[:, 1], [hw, -hw], atol=2e-3)
  np.testing.assert_allclose(ref.qvel[:, 2], ref.pelvis_vz, atol=1e-4)


def test_the_ball_cannot_roll_between_the_standing_feet(ref):
  """A default ball rolling along the centre line at the reference standing
  pose touches Cassie: standing still does not dodge it."""
  import mujoco  # pylint: disable=import-outside-toplevel
  m = scene.make_model()
  d = mujoco.MjData(m)
  geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ball")
  r = ball.BallConfig().radius
  others = {int(g) for pair in zip(m.pair_geom1, m.pair_geom2) if geom in pair for g in pair} - {geom}
  others = [g for g in others if m.geom_bodyid[g] != 0]  # not the floor
  deepest = 1.0
  for x in np.linspace(-0.3, 0.3, 31):
    d.qpos[:] = ref.stand_qpos
    d.qpos[-7:-4] = [x, 0.0, r]
    mujoco.mj_kinematics(m, d)
    deepest = min(deepest, min(mujoco.mj_geomDistance(m, d, g, geom, 1.0, None) for g in others))
  assert deepest < -0.03  # overlaps by more than 3 cm


def test_training_resets_start_mid_hop_on_the_reference(ll_fns):
  env = low_level.LowLevel(low_level.LowLevelConfig(start_mid_hop=1.0))
  s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(5), 8))
  phase = np.asarray(s.info["phase"])
  assert np.all(np.asarray(s.info["mode"]) == 1) and len(set(phase.tolist())) > 2
  assert np.all((phase >= 0) & (phase < env.n_jump))
  qpos, qvel = np.asarray(s.pipeline_state.qpos), np.asarray(s.pipeline_state.qvel)
  np.testing.assert_allclose(qpos[:, 2], env.ref.pelvis_z[phase], atol=1e-5)
  np.testing.assert_allclose(qvel[:, 2], env.ref.pelvis_vz[phase], atol=1e-4)
  cmd = np.asarray(s.info["cmd_v"])
  np.testing.assert_allclose(qvel[:, 0:2], cmd * env.ref.speed[phase][:, None], atol=1e-5)
  # The hop started where the travelled reference distance says.
  origin = np.asarray(s.info["origin"])
  np.testing.assert_allclose(origin + env.ref.travel[phase][:, None] * cmd, qpos[:, 0:2], atol=1e-5)
  # The default config (start_mid_hop 0) resets with reset_standing: the
  # module's compiled reset.
  assert low_level.LowLevelConfig().start_mid_hop == 0.0
  standing = ll_fns[0](jax.random.PRNGKey(6))
  assert int(standing.info["mode"]) == 0 and float(standing.pipeline_state.qvel[2]) == 0.0
  with pytest.raises(ValueError, match="start_mid_hop"):
    low_level.LowLevelConfig(start_mid_hop=1.5)


def test_clearance_term_pays_for_foot_height_in_flight_only():
  env = low_level.LowLevel(low_level.LowLevelConfig())

  @jax.jit
  def terms_at(row):
    s = env._reset(jax.random.PRNGKey(0), row, jnp.zeros(2))
    return env._reward_terms(s.pipeline_state, jnp.zeros(10), jnp.zeros(10), row, s.info, s.info)

  first, last = env.ref.flight
  apex = (first + last) // 2
  t = terms_at(jnp.asarray(apex))
  # On the reference pose the lower foot site is at the reference height.
  rise = env.ref.foot_z[apex] - reference.FOOT_SITE_REST
  expected = min(rise / (env.config.jump.foot_peak - reference.FOOT_SITE_REST), 1.0)
  assert float(t["clearance"]) == pytest.approx(expected, abs=0.03)
  assert float(t["clearance"]) > 0.8 and float(t["flight"]) == 1.0
  # Standing (row n_jump) and the crouch (row 0) pay nothing.
  assert float(terms_at(jnp.asarray(env.n_jump))["clearance"]) == 0.0
  assert float(terms_at(jnp.asarray(0))["clearance"]) == 0.0


def test_low_level_env_without_the_ball_resets_to_the_same_robot_state(placed_ref):
  """π_L's training scene has no ball (``scene.with_ball: false``), and a
  reduced model lacks some of the linkage's joints (``scene.plantar_linkage``,
  ``scene.achilles_rod``): the reference's whole-model poses, built on the
  full scene with the ball, are taken joint by joint, and mid-hop resets of
  a leaning hop give the same robot state and observation in every scene."""
  from cassie_mjx.tasks import base
  del placed_ref  # built once for the module: the leaning reference both envs use
  jump = reference.JumpConfig(foot_placement=1.0)
  scenes = (scene.SceneConfig(), scene.SceneConfig(with_ball=False),
            scene.SceneConfig(with_ball=False, **scene.REDUCTIONS))
  envs = [low_level.LowLevel(low_level.LowLevelConfig(start_mid_hop=1.0, jump=jump, core=base.CoreConfig(scene=sc)))
          for sc in scenes]
  keys = jax.random.split(jax.random.PRNGKey(3), 4)
  full, bare, reduced = (jax.jit(jax.vmap(e.reset))(keys) for e in envs)
  nq, nv = envs[1].mj_model.nq, envs[1].mj_model.nv
  assert bare.pipeline_state.qpos.shape[-1] == nq == envs[0].mj_model.nq - 7
  np.testing.assert_array_equal(bare.pipeline_state.qpos, full.pipeline_state.qpos[:, :nq])
  np.testing.assert_array_equal(bare.pipeline_state.qvel, full.pipeline_state.qvel[:, :nv])
  assert np.any(np.asarray(bare.info["cmd_v"]) != 0)  # leaning hops, so the lean's entries are sliced too
  np.testing.assert_allclose(bare.obs, full.obs, atol=1e-6)
  iq, iv = robot.state_index(envs[0].mj_model, envs[2].mj_model)
  assert reduced.pipeline_state.qpos.shape[-1] == envs[2].mj_model.nq == nq - 12
  np.testing.assert_array_equal(reduced.pipeline_state.qpos, full.pipeline_state.qpos[:, iq])
  np.testing.assert_array_equal(reduced.pipeline_state.qvel, full.pipeline_state.qvel[:, iv])
  np.testing.assert_allclose(reduced.obs, full.obs, atol=1e-6)
