"""Shared fixtures: one env and one set of compiled functions per batch size.

JIT compilation dominates the CPU test time, so every compiled function is
built once per session here and shared; the JAX persistent compilation cache
(``.jax_cache/`` at the repository root) makes a second run much faster.
"""

import os
import pathlib

ROOT = pathlib.Path(__file__).resolve().parent.parent
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(ROOT / ".jax_cache"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "2")

import cassie_mjx  # noqa: E402,F401  (sets XLA flags before jax starts)
import jax  # noqa: E402
import pytest  # noqa: E402

from cassie_mjx.envs import pd_stand  # noqa: E402


@pytest.fixture(scope="session")
def env():
  return pd_stand.PDStand()


class Batched:
  """jit(vmap(reset)) and jit(vmap(step)) of one env, compiled lazily."""

  def __init__(self, env):
    self.env = env
    self.reset = jax.jit(jax.vmap(env.reset))
    self.step = jax.jit(jax.vmap(env.step))

  def keys(self, n, seed=0):
    return jax.random.split(jax.random.PRNGKey(seed), n)


@pytest.fixture(scope="session")
def batched(env):
  return Batched(env)
