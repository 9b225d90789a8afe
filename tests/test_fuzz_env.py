"""Fuzzing the env step: whatever actions arrive (huge, infinite, NaN), the
learner gets finite observations and rewards and 0/1 dones — at batch 16
through the wrappers training uses (domain randomisation, episodes,
auto-reset; ``divergence.make_env``). The batch-1 case fuzzes the dodging
env's own step in ``tests/test_dodge.py`` (its compiled step is shared
there)."""

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from cassie_mjx import divergence
from conftest import FUZZ_VALUES

STEPS = 3


@pytest.fixture(scope="module")
def rollout():
  n = 16
  _, wrapped = divergence.make_env(divergence.DEFAULT_CONFIG, n)
  state0 = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), n))

  @jax.jit
  def run(actions):
    def body(s, a):
      s = wrapped.step(s, a)
      return s, (s.obs, s.reward, s.done, s.metrics["diverged"])
    return jax.lax.scan(body, state0, actions)[1]

  return n, wrapped.action_size, run


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(data=st.data())
def test_any_actions_give_finite_learner_inputs(rollout, data):
  n, size, run = rollout
  actions = data.draw(hnp.arrays(np.float32, (STEPS, n, size), elements=FUZZ_VALUES))
  obs, reward, done, diverged = (np.asarray(x) for x in run(actions))
  assert np.all(np.isfinite(obs)), "non-finite observation reached the learner"
  assert np.all(np.isfinite(reward)), "non-finite reward reached the learner"
  assert set(np.unique(done)) <= {0.0, 1.0}
  assert np.all(done >= diverged)  # a diverged env always ends its episode
