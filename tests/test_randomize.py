"""Domain randomisation through Brax's own wrappers."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from cassie_mjx import randomize
from cassie_mjx.envs import base


def test_randomization_fn_batches_the_chosen_fields(env):
  fn = randomize.make_randomization_fn(randomize.DomainRandomization(), env.mj_model)
  sys_v, in_axes = fn(env.sys, jax.random.split(jax.random.PRNGKey(0), 3))
  assert sys_v.body_mass.shape == (3,) + env.sys.body_mass.shape
  assert in_axes.body_mass == 0 and in_axes.actuator_gainprm == 0 and in_axes.geom_size is None
  masses = np.asarray(sys_v.body_mass[:, 1])
  assert len(set(masses.round(6))) == 3  # each env draws its own
  ratio = np.asarray(sys_v.body_mass[:, 1:]) / np.asarray(env.sys.body_mass[1:])
  ball = env.mj_model.body("ball").id - 1
  assert np.all(ratio[:, ball] == 1.0)  # the ball is not part of the robot
  assert np.all((ratio >= 0.8 - 1e-6) & (ratio <= 1.2 + 1e-6))
  # PD gain scaling keeps the servo law consistent: bias/gain = -1/gear.
  gain, bias = np.asarray(sys_v.actuator_gainprm[..., 0]), np.asarray(sys_v.actuator_biasprm[..., 1])
  np.testing.assert_allclose(bias / gain, np.broadcast_to(-1.0 / env.mj_model.actuator_gear[:, 0], gain.shape),
                             rtol=1e-5)


def test_disabled_randomization_is_none(env):
  assert randomize.make_randomization_fn(randomize.DomainRandomization(enabled=False), env.mj_model) is None


def test_brax_wrappers_step_randomized_envs(env):
  n = 4
  fn = randomize.make_randomization_fn(randomize.DomainRandomization(), env.mj_model)
  fn = functools.partial(fn, rng=jax.random.split(jax.random.PRNGKey(1), n))
  wrapped = base.wrap_for_training(env, episode_length=5, randomization_fn=fn)
  s = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), n))
  step = jax.jit(wrapped.step)
  for _ in range(6):
    s = step(s, jnp.zeros((n, 10)))
  assert bool(jnp.all(jnp.isfinite(s.obs)))
  # EpisodeWrapper counted and AutoResetWrapper reset after 5 steps.
  assert np.all(np.asarray(s.info["steps"]) == 1)
