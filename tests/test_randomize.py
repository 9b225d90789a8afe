"""Domain randomisation through Brax's own wrappers."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from cassie_mjx.sim import randomize
from cassie_mjx.tasks import base
from conftest import FUZZ_VALUES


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


def test_vmap_models_runs_each_episode_on_its_keys_model(env):
  """Evaluations score a policy on training's models: episode i on the
  model of model_keys[i] (equal keys, equal models), env.sys restored."""
  original = env.sys
  one = lambda x: env.sys.body_mass[1] + 0.0 * x  # what model this episode ran on
  keys = jax.random.split(jax.random.PRNGKey(3), 3)[np.array([0, 1, 0, 2])]
  mass = np.asarray(randomize.vmap_models(env, one, randomize.DomainRandomization(), keys)(jnp.zeros(4)))
  assert mass[0] == mass[2] and len(set(mass.round(6))) == 3
  assert env.sys is original
  nominal = float(original.body_mass[1])
  assert not np.any(np.isclose(mass, nominal, rtol=0, atol=1e-9))
  for cfg in (None, randomize.DomainRandomization(enabled=False)):
    np.testing.assert_array_equal(randomize.vmap_models(env, one, cfg, keys)(jnp.zeros(4)), nominal)


def test_vmap_models_runs_in_two_threads_take_turns(env):
  """Two evaluations in two threads at once (say, two setups scored side
  by side): each ``run`` swaps ``env.sys`` for its trace, so without a
  lock one trace read the other's model (a tracer of another trace) and a
  run could restore the other's tracer as the env's own. ``one`` reads
  ``env.sys`` twice with a pause between, so that the two traces overlap."""
  import concurrent.futures
  import time

  original = env.sys

  def one(x):
    first = env.sys.body_mass[1]
    time.sleep(0.2)  # at trace time: the other thread's run starts meanwhile
    return env.sys.body_mass[1] - first + 0.0 * x

  def score(seed):
    keys = jax.random.split(jax.random.PRNGKey(seed), 2)
    return np.asarray(randomize.vmap_models(env, one, randomize.DomainRandomization(), keys)(jnp.zeros(2)))

  with concurrent.futures.ThreadPoolExecutor(2) as pool:
    out = [f.result() for f in [pool.submit(score, s) for s in (5, 6)]]
  np.testing.assert_array_equal(np.concatenate(out), 0.0)  # each trace saw one model throughout
  assert env.sys is original


N = 16  # also the batch of the env-step fuzz below


@pytest.fixture(scope="module")
def wrapped(env):
  """PDStand wrapped as training wraps an env: N randomised models,
  5-step episodes, auto-reset; reset and step compiled once."""
  fn = randomize.make_randomization_fn(randomize.DomainRandomization(), env.mj_model)
  fn = functools.partial(fn, rng=jax.random.split(jax.random.PRNGKey(1), N))
  w = base.wrap_for_training(env, episode_length=5, randomization_fn=fn)
  return jax.jit(w.reset), jax.jit(w.step), w.action_size


def test_brax_wrappers_step_randomized_envs(wrapped):
  reset, step, size = wrapped
  s = reset(jax.random.split(jax.random.PRNGKey(0), N))
  for _ in range(6):
    s = step(s, jnp.zeros((N, size)))
  assert bool(jnp.all(jnp.isfinite(s.obs)))
  # EpisodeWrapper counted and AutoResetWrapper reset after 5 steps.
  assert np.all(np.asarray(s.info["steps"]) == 1)


def test_auto_reset_restores_the_task_info(wrapped):
  """After the 5-step episode ends, the task's own info (PDStand's
  last_action) is the first state's again, as the physics and the
  observation are (Brax's AutoResetWrapper restores only those two)."""
  reset, step, size = wrapped
  s0 = reset(jax.random.split(jax.random.PRNGKey(0), N))
  s = s0
  for _ in range(5):
    s = step(s, jnp.full((N, size), 0.3, jnp.float32))
  assert np.all(np.asarray(s.done) == 1.0)
  np.testing.assert_array_equal(np.asarray(s.info["last_action"]), np.asarray(s0.info["last_action"]))
  np.testing.assert_array_equal(np.asarray(s.obs), np.asarray(s0.obs))
  s = step(s, jnp.full((N, size), 0.3, jnp.float32))
  assert np.all(np.asarray(s.info["last_action"]) == np.float32(0.3))


def test_fresh_resets_start_new_episodes_where_done(wrapped, env):
  """ppo.fresh_resets: an env whose episode ended gets the task's reset
  with a new key (here: a new ball), the others go on untouched, and a
  task that keeps no key in info['rng'] is refused by name."""
  reset, _, _ = wrapped
  fn = randomize.make_randomization_fn(randomize.DomainRandomization(), env.mj_model)
  fn = functools.partial(fn, rng=jax.random.split(jax.random.PRNGKey(1), N))
  w = base.wrap_for_training(env, episode_length=5, randomization_fn=fn, fresh_resets=True)
  s0 = reset(jax.random.split(jax.random.PRNGKey(0), N))
  s0 = s0.replace(info=dict(s0.info, last_action=jnp.full((N, 10), 0.3, jnp.float32)))
  done = jnp.zeros(N).at[::2].set(1.0)
  s = jax.jit(w._fresh_where_done)(s0.replace(done=done))  # pylint: disable=protected-access
  lay = env.layout
  ball0 = np.asarray(s0.pipeline_state.qpos[:, lay.ball_qpos])
  ball = np.asarray(s.pipeline_state.qpos[:, lay.ball_qpos])
  assert np.all(ball[::2] != ball0[::2]) and np.all(ball[1::2] == ball0[1::2])
  np.testing.assert_array_equal(np.asarray(s.obs[1::2]), np.asarray(s0.obs[1::2]))
  assert np.all(np.asarray(s.info["last_action"][::2]) == 0) and np.all(np.asarray(s.info["last_action"][1::2]) == 0.3)
  assert not np.any(np.all(np.asarray(s.info["rng"]) == np.asarray(s0.info["rng"]), axis=-1))  # keys move on
  np.testing.assert_array_equal(np.asarray(s.info["steps"]), np.asarray(s0.info["steps"]))  # the wrappers' own

  class NoKey(type(env)):
    def reset(self, rng):
      st = super().reset(rng)
      return st.replace(info={k: v for k, v in st.info.items() if k != "rng"})
  with pytest.raises(ValueError, match="info\\['rng'\\].*NoKey"):
    jax.eval_shape(base.wrap_for_training(NoKey(), episode_length=5, fresh_resets=True).reset,
                   jax.random.split(jax.random.PRNGKey(0), 2))


def test_restore_task_info_keeps_random_keys_going():
  done = jnp.array([1.0, 0.0])
  first = {"rng": jnp.zeros((2, 2)), "t": jnp.zeros(2), "ll": {"rng": jnp.zeros((2, 2)), "phase": jnp.zeros((2, 3))}}
  now = {"rng": jnp.ones((2, 2)), "t": jnp.full(2, 7.0), "ll": {"rng": jnp.ones((2, 2)), "phase": jnp.ones((2, 3))},
         "steps": jnp.full(2, 3.0)}
  out = base.restore_task_info(done, first, now)
  assert set(out) == {"rng", "t", "ll"}  # the wrappers' own entries are left alone
  np.testing.assert_array_equal(np.asarray(out["t"]), [0.0, 7.0])
  np.testing.assert_array_equal(np.asarray(out["ll"]["phase"]), [[0, 0, 0], [1, 1, 1]])
  assert np.all(np.asarray(out["rng"]) == 1) and np.all(np.asarray(out["ll"]["rng"]) == 1)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_actions_give_finite_learner_inputs_at_batch_16(wrapped, data):
  """The env-step fuzz at batch 16, through the training wrappers (domain
  randomisation, episodes, auto-reset): whatever actions arrive — huge,
  infinite, NaN — the learner gets finite observations and rewards, 0/1
  dones, and a diverged env ends its episode. (Batch 1: the dodging env's
  step, tests/test_dodge.py.)"""
  reset, step, size = wrapped
  s = reset(jax.random.split(jax.random.PRNGKey(2), N))
  for a in data.draw(hnp.arrays(np.float32, (3, N, size), elements=FUZZ_VALUES)):
    s = step(s, jnp.asarray(a))
    obs, reward, done = (np.asarray(x) for x in (s.obs, s.reward, s.done))
    assert np.all(np.isfinite(obs)), "non-finite observation reached the learner"
    assert np.all(np.isfinite(reward)), "non-finite reward reached the learner"
    assert set(np.unique(done)) <= {0.0, 1.0}
    assert np.all(done >= np.asarray(s.metrics["diverged"]))


def test_each_randomised_wrapper_swaps_sys_on_a_copy_of_its_own(env, monkeypatch):
  """Brax's DR wrapper sets ``sys`` on the env it wraps while it traces.
  Two wrappers of one env traced at once in two threads (the evaluator
  compiled beside the first epoch, ``bench --compile-threads``) would meet
  each other's tracers there (UnexpectedTracerError on the GPU): each
  wrapper swaps ``sys`` on a copy, and the env's own stays put."""
  fn = randomize.make_randomization_fn(randomize.DomainRandomization(), env.mj_model)
  w = base.wrap_for_training(env, episode_length=5,
                             randomization_fn=functools.partial(fn, rng=jax.random.split(jax.random.PRNGKey(1), 2)))
  inner = w.unwrapped
  assert inner is not env and type(inner) is type(env)
  seen = {}

  def spy(rng):  # the wrapped env's reset, seen from inside the wrapper's trace
    seen["copy"] = isinstance(inner.sys.body_mass, jax.core.Tracer)
    seen["env"] = isinstance(env.sys.body_mass, jax.core.Tracer)
    return type(inner).reset(inner, rng)

  monkeypatch.setattr(inner, "reset", spy)
  jax.eval_shape(w.reset, jax.random.split(jax.random.PRNGKey(0), 2))
  assert seen == {"copy": True, "env": False}
  assert not isinstance(inner.sys.body_mass, jax.core.Tracer)  # put back after the trace


def test_two_randomised_wrappers_of_one_env_trace_side_by_side(env):
  """What the GPU sweep and ``train.py`` with a confirmed stop do: two
  threads trace a step of two randomised wrappers of one env at once (no
  compilation: ``jax.eval_shape``). With one ``sys`` shared by both
  wrappers this raises UnexpectedTracerError."""
  import concurrent.futures

  fn = randomize.make_randomization_fn(randomize.DomainRandomization(), env.mj_model)

  def trace(seed):
    w = base.wrap_for_training(env, episode_length=5,
                               randomization_fn=functools.partial(fn, rng=jax.random.split(jax.random.PRNGKey(seed), 2)))
    state = jax.eval_shape(w.reset, jax.random.split(jax.random.PRNGKey(0), 2))
    return jax.eval_shape(w.step, state, jax.ShapeDtypeStruct((2, w.action_size), jnp.float32))

  with concurrent.futures.ThreadPoolExecutor(2) as pool:
    out = [f.result() for f in [pool.submit(trace, s) for s in (1, 2)]]
  assert out[0].obs.shape == out[1].obs.shape == (2, env.observation_size)
  assert not isinstance(env.sys.body_mass, jax.core.Tracer)
