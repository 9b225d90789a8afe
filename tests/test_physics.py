"""MJX physics of Cassie + ball: agreement with C MuJoCo, stability, the ball,
the contact flag and batching. Small batches, shared compiled functions."""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from cassie_mjx.sim import ball, robot, scene
from cassie_mjx.tasks import base
from cassie_mjx.tools import sim2sim

# Every test here runs on this batch size, so the module compiles one reset
# and one step (batch 1 is the dodging env's fuzz test, test_dodge.py).
N = 64


def _actions(k, n=10, amp=0.2):
  return amp * np.sin(np.arange(n) * 0.7 + k * 0.3)


def test_mjx_matches_c_mujoco_over_one_second(env, batched):
  """Same initial state, same PD targets at 30 Hz for 1 s: pelvis within 5 mm
  (env 0 of the module's batch)."""
  s = batched.reset(batched.keys(N))
  m = env.mj_model
  d = mujoco.MjData(m)
  d.qpos[:] = np.asarray(s.pipeline_state.qpos[0])
  d.qvel[:] = np.asarray(s.pipeline_state.qvel[0])
  errs = []
  for k in range(int(round(1.0 / env.dt))):
    a = _actions(k)
    s = batched.step(s, jnp.asarray(np.tile(a, (N, 1)), jnp.float32))
    d.ctrl[:] = np.clip(robot.NEUTRAL_MOTORS + env.config.action_scale * a,
                        m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])
    for _ in range(env.n_substeps):
      mujoco.mj_step(m, d)
    errs.append(np.abs(np.asarray(s.pipeline_state.qpos[0, :3]) - d.qpos[:3]).max())
  assert d.qpos[2] > 0.8, "the reference motion should keep Cassie up for 1 s"
  assert max(errs) < 5e-3, f"MJX drifted {max(errs) * 1e3:.2f} mm from C MuJoCo"


def test_no_nan_256_envs_two_seconds_random_targets(env, batched):
  """Random targets for 2 s on 256 envs, run as four batches of 64 (the size
  at which XLA's concurrency-optimised CPU scheduler hangs on 2 cores unless
  compat.install() turns it off; the module's compiled step): no NaN,
  no divergence flagged by the guard."""
  n, batches = N, 4
  steps = int(round(2.0 / env.dt))
  for b in range(batches):
    s = batched.reset(batched.keys(n, seed=100 + b))
    key = jax.random.PRNGKey(200 + b)
    finite = True
    for _ in range(steps):
      key, k = jax.random.split(key)
      s = batched.step(s, jax.random.uniform(k, (n, 10), minval=-1.0, maxval=1.0))
      finite &= bool(jnp.all(jnp.isfinite(s.pipeline_state.qpos)) & (jnp.max(s.metrics["diverged"]) == 0))
    assert finite, f"batch {b}"
    # Random targets really moved the robot (not a frozen state).
    assert float(jnp.std(s.pipeline_state.qpos[:, 2])) > 1e-3


def _set_ball(state, i, lay, pos, vel):
  """The batch's env ``i`` with the ball at ``pos`` rolling at ``vel``."""
  ps = state.pipeline_state
  one = ball.set_ball(lay, jax.tree.map(lambda x: x[i], ps), pos, vel)
  return state.replace(pipeline_state=jax.tree.map(lambda a, b: a.at[i].set(b), ps, one))


@pytest.fixture(scope="module")
def ball_rollout(env, batched):
  """The module's batch, PD hold (zero action) for 1 s. Env 0: ball rolled into the
  legs; env 1: ball rolling past 0.8 m to the side; env 2: ball far away."""
  lay, r = env.layout, env.layout.ball_radius
  s = batched.reset(batched.keys(N, seed=3))
  s = _set_ball(s, 0, lay, [1.2, 0.0, r], [-3.0, 0.0, 0.0])
  s = _set_ball(s, 1, lay, [1.2, 0.8, r], [-3.0, 0.0, 0.0])
  s = _set_ball(s, 2, lay, [8.0, 4.0, r], [-2.0, 0.0, 0.0])
  contact, dist, traj = [], [], []
  for _ in range(int(round(1.0 / env.dt))):
    s = batched.step(s, jnp.zeros((N, 10)))
    contact.append(np.asarray(s.metrics["ball_contact"][:3]))
    ps = s.pipeline_state
    dist.append(np.asarray(jax.vmap(lambda d: ball.ball_pelvis_distance(lay, d))(ps))[:3])
    traj.append((np.asarray(ps.qpos[2, lay.ball_qpos:lay.ball_qpos + 3]),
                 np.asarray(ps.qvel[2, lay.ball_qvel:lay.ball_qvel + 6])))
  return np.array(contact), np.array(dist), traj


def test_contact_flag_fires_on_a_leg_hit(ball_rollout):
  contact, dist, _ = ball_rollout
  assert contact[:, 0].any(), "ball rolled into the legs without a contact"
  first = int(np.argmax(contact[:, 0]))
  assert dist[first, 0] < 1.2, "contact reported while the ball was still far"


def test_contact_flag_stays_off_when_ball_rolls_past(ball_rollout):
  contact, dist, _ = ball_rollout
  assert not contact[:, 1].any()
  # It did pass right beside Cassie (pelvis ~0.85 m above the ball centre).
  assert dist[:, 1].min() < 1.2


def test_ball_rolls_and_decelerates(env, ball_rollout):
  _, _, traj = ball_rollout
  r = env.layout.ball_radius
  pos0, vel0 = traj[0]
  pos1, vel1 = traj[-1]
  assert pos1[0] < pos0[0] - 1.5  # travelled ~2 m towards -x
  np.testing.assert_allclose([p[2] for p, _ in traj], r, atol=2e-3)  # stays on the floor
  speed0, speed1 = -vel0[0], -vel1[0]
  assert 0.0 < speed1 < speed0 - 0.05  # slows down (rolling friction)
  # Rolls rather than slides: spin matches v / r within 5 %.
  np.testing.assert_allclose(vel1[4] * r, vel1[0], rtol=0.05)


def test_jit_vmap_reset_and_step(env, batched):
  s = batched.reset(batched.keys(N, seed=4))
  assert s.obs.shape == (N, env.observation_size)
  s2 = batched.step(s, jnp.zeros((N, 10)))
  assert s2.obs.shape == (N, env.observation_size)
  assert bool(jnp.all(jnp.isfinite(s2.obs)))
  assert not np.allclose(np.asarray(s.pipeline_state.qpos), np.asarray(s2.pipeline_state.qpos))


def test_light_reset_data_steps_like_a_forward_one(env, batched):
  """``init_data`` skips the dynamics of ``mjx.forward`` (mass matrix,
  constraints, solve). (1) The step reads none of what it skips: with every
  field but the step's inputs set to NaN, two steps give bit-identical
  physics and observations. (2) What the reset's observation reads is
  forward's: body and site poses and the active contacts agree with C
  MuJoCo's ``mj_forward`` of the same state (env 0 and env 7)."""
  from conftest import poison_step_outputs
  s = batched.reset(batched.keys(N, seed=5))
  a, b = s, s.replace(pipeline_state=poison_step_outputs(s.pipeline_state))
  for k in range(2):
    act = jnp.full((N, 10), 0.2 * (k + 1), jnp.float32)  # not weak-typed: the compiled step is reused
    a, b = batched.step(a, act), batched.step(b, act)
    for x, y in ((a.pipeline_state.qpos, b.pipeline_state.qpos), (a.pipeline_state.qvel, b.pipeline_state.qvel),
                 (a.obs, b.obs), (a.reward, b.reward)):
      np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  m = env.mj_model
  for i in (0, 7):
    d = jax.tree_util.tree_map(lambda x: np.asarray(x[i]), s.pipeline_state)  # noqa: B023
    c = sim2sim._c_data(m, d)  # mj_forward at env i's state
    for field in ("xpos", "xquat", "site_xpos", "geom_xpos"):
      np.testing.assert_allclose(getattr(d, field), getattr(c, field), atol=1e-5, err_msg=field)
    con = ball._contact(d)
    mjx_active = sorted((int(g1), int(g2), float(x)) for g1, g2, x in zip(con.geom1, con.geom2, con.dist) if x < 0)
    c_active = sorted((int(k.geom1), int(k.geom2), float(k.dist)) for k in c.contact[:c.ncon])
    assert len(c_active) >= 2, c_active  # both feet on the floor
    assert [p[:2] for p in mjx_active] == [p[:2] for p in c_active], (mjx_active, c_active)
    np.testing.assert_allclose([p[2] for p in mjx_active], [p[2] for p in c_active], atol=1e-4)


def test_same_seed_gives_bit_identical_rollouts_on_cpu(batched):
  """Determinism: the same keys and actions give the same bits (CPU); a
  different seed gives a different episode."""
  def run(seed):
    s = batched.reset(batched.keys(N, seed=seed))
    key = jax.random.PRNGKey(seed)
    for _ in range(3):
      key, k = jax.random.split(key)
      s = batched.step(s, jax.random.uniform(k, (N, 10), minval=-1.0, maxval=1.0))
    return np.asarray(s.pipeline_state.qpos), np.asarray(s.obs)
  a, b, c = run(7), run(7), run(8)
  assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
  assert not np.array_equal(a[0], c[0])


def test_programs_share_one_traced_mjx_step(env, batched):
  """The env step calls MJX through the module-level jitted functions of
  ``tasks.base``, whose traced jaxpr every later program of the process
  reuses (tracing MJX's Python costs 10-30 s a program on 2 CPU cores):
  the step's jaxpr holds them as nested calls, not inlined MJX code."""
  s = jax.eval_shape(batched.reset, batched.keys(N, seed=6))
  step_jaxpr = jax.make_jaxpr(jax.vmap(env.step))(s, jnp.zeros((N, 10)))
  reset_jaxpr = jax.make_jaxpr(jax.vmap(env.reset))(batched.keys(N))

  def nested(jaxpr):
    names = []
    for eqn in jaxpr.eqns:
      if "jaxpr" in eqn.params and eqn.primitive.name in ("pjit", "jit"):
        names.append(eqn.params["name"])
      for p in eqn.params.values():
        for sub in (p if isinstance(p, (tuple, list)) else [p]):
          inner = getattr(sub, "jaxpr", None)
          if inner is not None:
            names += nested(getattr(inner, "jaxpr", inner))
    return names

  assert "step" in nested(step_jaxpr.jaxpr)
  assert "_mjx_light_forward" in nested(reset_jaxpr.jaxpr)


# The envs' own jitted mjx.step for the single-env C MuJoCo comparisons
# below: the elliptic scene with the ball compiles once for both.
_STEP = base._mjx_step  # pylint: disable=protected-access


def _pd_motion_mjx_and_c(m: mujoco.MjModel, periods: int = 15, substeps: int = 16, amp: float = 0.2):
  """0.5 s of the PD motion from the held home pose in MJX and in C MuJoCo
  side by side: qpos after each control period, (periods, nq) each."""
  d = robot.home_hold(m)
  mx, dx = mjx.put_model(m), mjx.put_data(m, d)
  mj, cq = [], []
  lo, hi = m.actuator_ctrlrange.T
  for k in range(periods):
    d.ctrl[:] = np.clip(robot.NEUTRAL_MOTORS + _actions(k, amp=amp), lo, hi)
    dx = dx.replace(ctrl=jnp.asarray(d.ctrl, jnp.float32))
    for _ in range(substeps):
      dx = _STEP(mx, dx)
      mujoco.mj_step(m, d)
    mj.append(np.asarray(dx.qpos))
    cq.append(d.qpos.copy())
  return np.array(mj), np.array(cq)


def test_mjx_elliptic_cones_match_c_mujoco_where_pyramidal_ones_sink():
  """``scene.cone: elliptic`` runs in MJX (its Newton solver's elliptic
  branch) as in C MuJoCo: 0.5 s of joint PD holding the home pose at the
  top of the randomised foot friction (3.0), pelvis within 1 mm (measured
  0.2 mm). Under pyramidal cones the same hold sinks: at friction 3 the
  softened foot contact lets the pelvis down by more than 10 cm in 0.5 s
  (measured: 0.70 m against 0.97 m; docs/model.md, "Friction cones")."""
  m, d = robot.home_hold_on("elliptic", 3.0)
  mx = mjx.put_model(m)
  dx = mjx.put_data(m, d)
  n = int(0.5 / m.opt.timestep)
  errs = []
  for _ in range(n):
    dx = _STEP(mx, dx)
    mujoco.mj_step(m, d)
    errs.append(np.abs(np.asarray(dx.qpos[:3]) - d.qpos[:3]).max())
  assert int((np.asarray(dx.contact.dist) < 0).sum()) >= 4, "both feet on the floor"
  assert max(errs) < 1e-3, f"MJX drifted {max(errs) * 1e3:.2f} mm from C MuJoCo"
  mp, dp = robot.home_hold_on("pyramidal", 3.0)
  for _ in range(n):
    mujoco.mj_step(mp, dp)
  assert dp.qpos[2] < d.qpos[2] - 0.1, (dp.qpos[2], d.qpos[2])


def test_scene_without_the_ball_moves_cassie_as_the_scene_with_it():
  """``scene.with_ball: false`` (π_L's training scene) leaves the parked
  ball out. C MuJoCo solves the ball as its own island, so there the
  robot's motion is the same bit for bit. MJX solves one problem for the
  whole model (one line search), so the two differ by rounding: over 0.5 s
  of the PD motion on elliptic cones, both stay as close to C MuJoCo
  (measured 2.0 and 2.1 mm) and within 1 mm of each other."""
  runs = {}
  robot_nq = scene.make_model(scene.SceneConfig(with_ball=False)).nq  # the robot comes first in both
  for with_ball in (True, False):
    m = scene.make_model(scene.SceneConfig(cone="elliptic", with_ball=with_ball))
    mj, cq = _pd_motion_mjx_and_c(m)
    runs[with_ball] = mj[:, :robot_nq], cq[:, :robot_nq]
    assert m.nv == (38 if with_ball else 32), m.nv
  (mjx_b, c_b), (mjx_n, c_n) = runs[True], runs[False]
  np.testing.assert_array_equal(c_b, c_n)
  err_b = np.abs(mjx_b[:, :3] - c_b[:, :3]).max()
  err_n = np.abs(mjx_n[:, :3] - c_n[:, :3]).max()
  assert err_n < 3e-3 and abs(err_n - err_b) < 1e-3, (err_b, err_n)
  assert np.abs(mjx_b - mjx_n).max() < 1e-2, np.abs(mjx_b - mjx_n).max()




def test_achilles_rod_as_a_distance_is_nearer_a_stiff_rod_than_the_soft_loop():
  """The model reductions against a stiff-loop truth (``scene.stiff_loop_model``:
  a quarter of the timestep, equality time constant 0.002 s), C MuJoCo
  over 1 s of the PD motion (docs/model.md, "A reduced model"). The full
  model's soft achilles `connect` stretches about 2 mm under the standing
  load and the pelvis ends 34 mm off the truth (measured); the rod as a
  fixed-length tendon, one row whose softness the 2.08-ms step allows,
  stays within 5 mm of it. The lumped foot linkage moves the full model by
  1.5 mm."""
  sc = scene.SceneConfig(with_ball=False)
  truth = robot.pd_motion(scene.stiff_loop_model(sc), substeps=16 * scene.STIFF_LOOP_SUBSTEPS)
  gap = {}
  for name, kw in (("full", {}), ("lumped", dict(plantar_linkage="lumped")), ("reduced", scene.REDUCTIONS)):
    gap[name] = robot.pd_motion(scene.make_model(dataclasses.replace(sc, **kw)))
  off = {name: 1e3 * np.abs(p - truth).max() for name, p in gap.items()}
  assert off["full"] > 20 and off["reduced"] < 8, off
  assert 1e3 * np.abs(gap["lumped"] - gap["full"]).max() < 3, off
  assert truth[-1, 2] > 0.9  # standing all along


@pytest.mark.parametrize("step", [{}, dict(timestep=scene.REDUCED["timestep"], loop_timeconst=scene.REDUCED["loop_timeconst"])],
                         ids=["dt480", "dt240"])
def test_reduced_model_runs_in_mjx_as_in_c_mujoco(step):
  """MJX's tendon equality and site tendon (the distance achilles rod) and
  the lumped foot: over 0.5 s of the PD motion on π_L's training physics
  (elliptic cones, no ball), MJX stays within 3 mm of C MuJoCo, at the
  shipped timestep and at twice it (8 physics steps a control period,
  the loop's time constant at 2 x the step; docs/model.md, "A larger
  timestep"). Measured: 1.6 mm and 0.015 mm."""
  m = scene.make_model(scene.SceneConfig(cone="elliptic", with_ball=False, **scene.REDUCTIONS, **step))
  mj, cq = _pd_motion_mjx_and_c(m, substeps=int(round(1 / 30 / m.opt.timestep)))
  err = float(np.abs(mj[:, :3] - cq[:, :3]).max())
  assert m.nv == 22 and cq[-1, 2] > 0.9
  assert err < 3e-3, f"MJX drifted {err * 1e3:.2f} mm from C MuJoCo"


def test_implicitfast_matches_c_mujoco_only_while_no_motor_saturates():
  """``scene.integrator: implicitfast`` (not used by any config;
  docs/model.md, "Beyond 1/240 s, and the implicitfast integrator"). C MuJoCo leaves a motor
  whose force is clamped at its limit out of the implicit velocity
  derivative; MJX 3.17 keeps every servo's damping in it. So the two agree
  while no motor saturates (the PD motion of the other tests, reduced model
  at 1/240 s: within 1 mm over 0.5 s, measured 0.020 mm) and part once
  motors saturate (targets 3x as far, the robot sinks to 0.48 m: more than
  1 mm, measured 14.6 mm, where Euler stays within 0.038 mm).
  If the second assertion fails, MJX has caught up: update the docs."""
  m = scene.make_model(scene.SceneConfig(cone="elliptic", with_ball=False, integrator="implicitfast",
                                         **scene.REDUCED))
  assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
  gaps = {}
  for amp in (0.2, 0.6):
    mj, cq = _pd_motion_mjx_and_c(m, substeps=8, amp=amp)
    gaps[amp] = 1e3 * float(np.abs(mj[:, :3] - cq[:, :3]).max())
  assert gaps[0.2] < 1.0 and gaps[0.6] > 1.0, gaps


def test_kinematic_ball_moves_and_touches_like_a_free_one_without_rolling_friction():
  """``ball.kinematic: true`` (a mocap body at constant velocity) against
  the free ball without rolling friction, which keeps its speed too: a
  ball rolled at 3 m/s into the PD-held legs. In C MuJoCo the two balls
  stay within 1 mm of each other until the first touch, which both see
  within one physics step of the other; MJX's kinematic ball is where C
  MuJoCo's is, and sees the touch at the same step."""
  rolling = ball.BallConfig(friction=(0.8, 0.005, 0.0))
  n = 240  # 0.5 s
  runs = {}
  for kinematic in (False, True):
    m = scene.make_model(scene.SceneConfig(ball=ball.BallConfig(friction=rolling.friction, kinematic=kinematic)))
    lay = robot.Layout.from_model(m)
    d = robot.home_hold(m)
    ball.set_ball(lay, d, [1.2, 0.0, lay.ball_radius], [-3.0, 0.0, 0.0])
    mujoco.mj_forward(m, d)
    pos, touch = [], []
    for _ in range(n):
      mujoco.mj_step(m, d)
      ball.roll_ball(lay, d, m.opt.timestep)
      pos.append(np.asarray(ball.ball_pos(lay, d)).copy())
      touch.append(bool(ball.ball_contact(lay, d)))
    runs[kinematic] = np.array(pos), np.array(touch), m, lay
  (pf, tf, _, _), (pk, tk, m, lay) = runs[False], runs[True]
  assert tf.any() and tk.any(), "the ball should reach the legs within 0.5 s"
  first_f, first_k = int(np.argmax(tf)), int(np.argmax(tk))
  assert abs(first_f - first_k) <= 1, (first_f, first_k)
  assert np.abs(pf[:first_f] - pk[:first_f]).max() < 1e-3
  np.testing.assert_allclose(pk[:, 0], 1.2 - 3.0 * m.opt.timestep * np.arange(1, n + 1), atol=1e-6)

  # MJX, the same kinematic scene and start.
  d = robot.home_hold(m)
  ball.set_ball(lay, d, [1.2, 0.0, lay.ball_radius], [-3.0, 0.0, 0.0])
  mujoco.mj_forward(m, d)
  mx, dx = mjx.put_model(m), mjx.put_data(m, d)
  step = jax.jit(lambda dx: ball.roll_ball(lay, _STEP(mx, dx), float(m.opt.timestep)))
  touch_x = []
  for _ in range(first_k + 1):
    dx = step(dx)
    touch_x.append(bool(ball.ball_contact(lay, dx)))
  assert int(np.argmax(touch_x)) == first_k and any(touch_x)
  np.testing.assert_allclose(np.asarray(dx.mocap_pos[0]), pk[first_k], atol=1e-4)


def test_ball_touches_by_geometry_match_mujocos_contacts():
  """ball.BallConfig(touch="geometry"): the ball-Cassie pairs leave the
  model, and ball.ball_clearances gives the distances MuJoCo's collision
  gives for them (C MuJoCo, 300 ball positions around the legs and pelvis,
  about a third of them touching): the same touches, the same distances."""
  cfg = scene.SceneConfig(cone="elliptic", ball=ball.BallConfig(kinematic=True, friction=(0.8, 0.005, 0.0)))
  m = scene.make_model(cfg)
  mg = scene.make_model(dataclasses.replace(cfg, ball=dataclasses.replace(cfg.ball, touch="geometry")))
  lay, lg = robot.Layout.from_model(m), robot.Layout.from_model(mg)
  assert not lay.ball_touch_geometry and lg.ball_touch_geometry and m.npair - mg.npair == 9
  assert list(lg.ball_touch_geoms) == list(lay.ball_touch_geoms)
  d, dg = mujoco.MjData(m), mujoco.MjData(mg)
  mujoco.mj_resetDataKeyframe(m, d, 0)
  rng = np.random.default_rng(0)
  touches, compared = 0, 0
  for _ in range(300):
    d.mocap_pos[lay.ball_mocap] = d.xpos[1] + rng.uniform([-0.4, -0.4, -1.0], [0.4, 0.4, 0.1])
    dg.qpos[:], dg.mocap_pos[:] = d.qpos, d.mocap_pos
    mujoco.mj_forward(m, d)
    mujoco.mj_forward(mg, dg)
    geo = np.asarray(ball.ball_clearances(lg, dg))
    assert bool(ball.ball_contact(lay, d)) == bool(ball.ball_contact(lg, dg)) == bool(np.any(geo < 0))
    touches += bool(np.any(geo < 0))
    for c in d.contact[:d.ncon]:
      if lay.ball_geom in (c.geom1, c.geom2):
        other = c.geom2 if c.geom1 == lay.ball_geom else c.geom1
        assert abs(geo[list(lg.ball_touch_geoms).index(other)] - c.dist) < 1e-6
        compared += 1
  assert 50 < touches < 250 and compared > touches
  with pytest.raises(ValueError, match="ball.touch must be one of contacts, geometry"):
    ball.BallConfig(touch="mesh")
