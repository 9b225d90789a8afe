"""The rolling cylinder (``ball.BallConfig(shape="cylinder")``): its rolling
and contacts in MJX, a size drawn per episode, π_H's observation layout
shared with the ball, and the configs' checks."""

import dataclasses
import pathlib

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from cassie_mjx import config, shipped
from cassie_mjx.learning import config as run_config
from cassie_mjx.sim import ball, robot, rotations, scene
from cassie_mjx.tasks.dodge import env as dodge
from cassie_mjx.tools import sim2sim

CONFIGS = pathlib.Path(__file__).resolve().parent.parent / "configs"
FREE = ball.BallConfig(shape="cylinder", radius=0.1, length=1.0, mass=3.0)


@pytest.fixture(scope="module")
def free_scene():
  """A free (simulated) cylinder beside Cassie: the model, its layout, and
  one jitted control period (16 physics steps) on the model of the size
  the data holds (``ball.sized_model``)."""
  m = scene.make_model(scene.SceneConfig(ball=FREE, pelvis_floor=False))
  lay = robot.Layout.from_model(m)
  sys = mjx.put_model(m)

  @jax.jit
  def period(d):
    return jax.lax.fori_loop(0, 16, lambda _, d: mjx.step(ball.sized_model(lay, sys, d), d), d)

  d0 = mjx.make_data(sys).replace(qpos=jnp.asarray(m.key_qpos[0], jnp.float32))
  return m, lay, sys, period, d0


def test_a_free_cylinder_rolls_across_its_axis_on_the_size_of_its_episode(free_scene):
  _, lay, _, period, d0 = free_scene
  assert lay.ball_cylinder and lay.ball_half_length == pytest.approx(0.5)
  # An episode's cylinder, smaller than the model's: 0.16 m across, 0.8 m long, rolling at 2 m/s along -x and +y.
  v = jnp.array([-2.0 * np.cos(0.3), 2.0 * np.sin(0.3), 0.0])
  d = ball.set_ball(lay, d0, jnp.array([12.0, 4.0, 0.08]), v, size=(0.08, 0.4))
  np.testing.assert_allclose(np.asarray(ball.ball_size(lay, d)), [0.08, 0.4], rtol=1e-6)
  heading = np.asarray(v[:2]) / 2.0
  for _ in range(15):  # 0.5 s
    d = period(d)
  pos, vel, axis = (np.asarray(f(lay, d)) for f in (ball.ball_pos, ball.ball_vel, ball.ball_axis))
  # It rests on the floor at its episode's radius (the model's is 0.1 m), axis level and across its heading.
  assert pos[2] == pytest.approx(0.08, abs=2e-3)
  assert abs(axis[2]) < 1e-2 and abs(axis[:2] @ heading) < 1e-2
  # It rolled 0.5 s along its heading (rolling friction slows it a little), without slipping.
  travelled = pos[:2] - np.array([12.0, 4.0])
  assert travelled @ heading == pytest.approx(1.0, rel=0.05)
  assert abs(travelled @ np.array([-heading[1], heading[0]])) < 0.01
  assert np.linalg.norm(vel[:2]) == pytest.approx(2.0, rel=0.05)
  spin = np.asarray(d.qvel[lay.ball_qvel + 3:lay.ball_qvel + 6])  # the free joint's: in the body frame
  assert abs(spin[2]) == pytest.approx(np.linalg.norm(vel[:2]) / 0.08, rel=0.04)  # soft contact: a little deeper
  assert np.linalg.norm(spin[:2]) < 0.05 * abs(spin[2])


def test_a_cylinder_touching_a_shin_is_a_contact_and_one_beside_it_is_not(free_scene):
  m, lay, sys, _, d0 = free_scene
  shin = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "left_shin")
  fwd = jax.jit(lambda d: mjx.forward(ball.sized_model(lay, sys, d), d))
  p = np.asarray(fwd(d0).geom_xpos[shin])
  # A long cylinder rolling along x, its axis along y: centred on the shin it overlaps it; 0.5 m in front it does not.
  for dx, touching in ((0.0, True), (0.5, False)):
    d = fwd(ball.set_ball(lay, d0, jnp.asarray(p + np.array([dx, 0.3, 0.0])), jnp.array([-1.0, 0.0, 0.0]),
                          size=(0.06, 0.5)))
    assert bool(ball.ball_contact(lay, d)) == touching
    assert (float(ball.min_ball_clearance(lay, d)) < 0) == touching
  # The pelvis's distance is to the nearest point of the axis, not to the centre.
  c = jnp.array([2.0, 0.4, 0.06])
  d = ball.set_ball(lay, d0, c, jnp.array([-1.0, 0.0, 0.0]), size=(0.06, 0.5))
  pelvis = np.asarray(d.qpos[0:3])
  expected = np.linalg.norm(np.array([2.0, pelvis[1], 0.06]) - pelvis)
  assert float(ball.ball_pelvis_distance(lay, d)) == pytest.approx(expected, rel=1e-5)


def test_a_kinematic_cylinder_turns_as_it_rolls():
  lay_m = scene.make_model(scene.SceneConfig(ball=dataclasses.replace(FREE, kinematic=True, friction=(0.8, 0.005, 0.0))))
  lay = robot.Layout.from_model(lay_m)
  d = mujoco.MjData(lay_m)
  ball.set_ball(lay, d, np.array([5.0, 0.0, 0.1]), np.array([-1.5, 0.0, 0.0]))
  q0 = d.mocap_quat[lay.ball_mocap].copy()
  for _ in range(48):  # 0.1 s
    ball.roll_ball(lay, d, lay_m.opt.timestep)
  assert ball.ball_pos(lay, d)[0] == pytest.approx(5.0 - 0.15)
  # It turned by 0.15 m / 0.1 m = 1.5 rad about its own axis, which stays where it was.
  turned = 2 * np.arccos(np.clip(abs(np.dot(q0, d.mocap_quat[lay.ball_mocap])), -1, 1))
  assert turned == pytest.approx(1.5, rel=1e-4)
  np.testing.assert_allclose(np.asarray(ball.ball_axis(lay, d)), rotations.quat_to_mat(q0)[:, 2], atol=1e-6)


@pytest.fixture(scope="module")
def cylinder_env():
  data = config.apply_overrides(config.load_yaml(CONFIGS / "dodge_cylinder_scratch.yaml"), [])
  _, cfg = run_config.resolve(data)
  return dodge.Dodge(cfg)


def test_one_observation_layout_serves_a_ball_and_a_cylinder(cylinder_env):
  env = cylinder_env
  assert env.sized_per_episode
  sphere = dodge.Dodge(dataclasses.replace(env.config, ball_setup=dodge.BallSetup(), low_level=dataclasses.replace(
      env.config.low_level, core=dataclasses.replace(env.config.low_level.core, scene=dataclasses.replace(
          env.config.low_level.core.scene, ball=ball.BallConfig(kinematic=True, friction=(0.8, 0.005, 0.0)))))))
  assert sphere.obs_layout() == env.obs_layout() and sphere.observation_size == env.observation_size
  lo, hi = env.obs_layout()["object"]
  assert hi - lo == len(ball.OBJECT_FEATURES)
  reset = jax.jit(jax.vmap(env.reset_to))
  r0, sp, ang = jnp.array([4.0, 6.0]), jnp.array([2.0, 3.0]), jnp.array([0.0, 2.0])
  length, diam = jnp.array([0.6, 1.9]), jnp.array([0.13, 0.24])
  s = reset(jax.random.split(jax.random.PRNGKey(0), 2), r0, sp, ang, length, diam)
  obj = np.asarray(s.obs[:, lo:hi])
  np.testing.assert_allclose(obj[:, 0], [0.6, 1.9], rtol=1e-6)  # length
  np.testing.assert_allclose(obj[:, 1], [0.065, 0.12], rtol=1e-6)  # radius
  for k in range(2):  # the axis: level, across the heading, to its left
    heading = -np.array([np.cos(float(ang[k])), np.sin(float(ang[k]))])
    np.testing.assert_allclose(obj[k, 2:4], [-heading[1], heading[0]], atol=1e-5)
    assert abs(obj[k, 4]) < 1e-5
  # The cylinder lies on the floor, the size it was given is the one its physics uses.
  z = np.asarray(jax.vmap(lambda d: ball.ball_pos(env.layout, d))(s.pipeline_state))[:, 2]
  np.testing.assert_allclose(z, [0.065, 0.12], rtol=1e-6)
  sized = ball.sized_model(env.layout, env.sys, jax.tree.map(lambda x: x[1], s.pipeline_state))
  np.testing.assert_allclose(np.asarray(sized.geom_size[env.layout.ball_geom]), [0.12, 0.95, 0.0], rtol=1e-6)
  # The ball's entries in the same slots: length 0, its radius, no axis.
  sb = jax.jit(sphere.reset)(jax.random.PRNGKey(1))
  np.testing.assert_allclose(np.asarray(sb.obs[lo:hi]), [0.0, 0.14, 0.0, 0.0, 0.0], atol=1e-6)
  # Drawn sizes stay in the config's ranges.
  rows = np.stack([np.asarray(x) for x in jax.vmap(env.sample_ball)(jax.random.split(jax.random.PRNGKey(2), 256))], 1)
  assert rows[:, 3].min() >= 0.5 and rows[:, 3].max() <= 2.0 and np.ptp(rows[:, 3]) > 1.0
  assert rows[:, 4].min() >= 0.12 and rows[:, 4].max() <= 0.25


def test_bad_cylinder_settings_are_errors_that_name_the_key():
  pi_low = shipped.default_low_level()
  with pytest.raises(ValueError, match="ball_setup.length must be \\[low, high\\] with low <= high"):
    dodge.BallSetup(length=(2.0, 1.0))
  with pytest.raises(ValueError, match="ball_setup.diameter must be \\[low, high\\] with 0 < low"):
    dodge.BallSetup(diameter=(0.0, 0.2))
  with pytest.raises(ValueError, match="ball_setup.length: a per-episode length is a cylinder's"):
    dodge.DodgeConfig(low_level_policy=pi_low, ball_setup=dodge.BallSetup(length=(0.5, 2.0)))
  with pytest.raises(ValueError, match="ball.shape must be one of sphere, cylinder"):
    ball.BallConfig(shape="cube")
  with pytest.raises(ValueError, match="a cylinder's need ball.touch: contacts"):
    ball.BallConfig(shape="cylinder", touch="geometry")
  with pytest.raises(ValueError, match="ball.length must be > 0"):
    ball.BallConfig(shape="cylinder", length=0.0)
  data = config.load_yaml(CONFIGS / "dodge_cylinder_scratch.yaml")
  with pytest.raises(config.ConfigError, match="env.ball_setup: ball_setup.length must be"):
    run_config.resolve(config.apply_overrides(data, ["env.ball_setup.length=[2.0, 0.5]"]))


def test_sim2sim_takes_the_task_of_a_dodging_config():
  """``python -m cassie_mjx.tools.sim2sim --config dodge_cylinder_scratch``: that
  config's object and ranges, without domain randomisation or pushes."""
  cfg = sim2sim.dodge_config(shipped.default_low_level(), 3, "scripted", config="dodge_cylinder_scratch")
  assert cfg.low_level.core.scene.ball.shape == "cylinder" and cfg.ball_setup.length == (0.5, 2.0)
  assert not cfg.low_level.randomization.enabled and cfg.low_level.push_prob == 0.0
  with pytest.raises(ValueError, match="a dodging config \\(task: dodge\\) is needed"):
    sim2sim.dodge_config(shipped.default_low_level(), 3, "scripted", config="low_level_pendulum")
