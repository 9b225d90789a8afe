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
# The tests compile with LLVM at -O0 instead of XLA's default -O2: on the
# 2-core CPU the 64-env Cassie step then compiles in 28 s instead of 43 s
# (-O1) and its reset in 11 s instead of 19 s, and compilation is most of
# the suite. The code runs about 2.2 times slower, which matters only where a
# test is bound by running the physics: ``Batched`` below compiles those at
# -O1 (docs/performance.md, "The CPU test suite"). Last-bit rounding differs
# from a default build; no test depends on it. The train.py subprocesses of
# the tests inherit the flag. The PPO training epoch compiles as fast at -O1
# and runs three times faster, so it is compiled at -O1
# (CASSIE_MJX_EPOCH_OPT_LEVEL, cassie_mjx/compat.py item 6): the tiny training
# run took 160 s instead of 202 s.
# Offscreen rendering: where OSMesa is installed (`apt-get install libosmesa6`,
# which .ci/run does) and no GL backend is chosen, the render tests draw real
# frames through it; MuJoCo reads MUJOCO_GL when it is first imported.
import ctypes.util  # noqa: E402

if "MUJOCO_GL" not in os.environ and ctypes.util.find_library("OSMesa"):
  os.environ["MUJOCO_GL"] = "osmesa"
  os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

TEST_OPT_LEVEL = "--xla_backend_optimization_level=0"
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
  os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + TEST_OPT_LEVEL).strip()

from cassie_mjx import compat  # noqa: E402

compat.install()  # the workarounds (cassie_mjx/compat.py), before jax starts its backend

os.environ.setdefault(compat.EPOCH_OPT_ENV, "1")  # read when the epoch compiles; subprocesses inherit it
import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from cassie_mjx.tasks.pd_stand import env as pd_stand  # noqa: E402


# CASSIE_COMPILE_LOG=FILE: append one line per XLA compilation (test id,
# function, seconds; cache hits are not compilations) to FILE, to see which
# tests' compilations make up the suite's time (scripts/compile_profile.py
# sums them).
if os.environ.get("CASSIE_COMPILE_LOG"):
  def _log_compile(event, secs, fun_name="?", **_):
    if event == "/jax/core/compile/backend_compile_duration":
      test = os.environ.get("PYTEST_CURRENT_TEST", "(collection)").rsplit(" ", 1)[0]
      with open(os.environ["CASSIE_COMPILE_LOG"], "a", encoding="utf-8") as f:
        f.write(f"{test}\t{fun_name}\t{secs:.2f}\n")
  jax.monitoring.register_event_duration_secs_listener(_log_compile)


# CASSIE_TEST_TIMELINE=FILE: append one line per test (worker, test id,
# start and end, epoch seconds) to FILE, to see how the two workers share
# the suite and whether one waits at the end.
if os.environ.get("CASSIE_TEST_TIMELINE"):
  import time as _time

  @pytest.hookimpl(hookwrapper=True)
  def pytest_runtest_protocol(item, nextitem):  # pylint: disable=unused-argument
    start = _time.time()
    yield
    with open(os.environ["CASSIE_TEST_TIMELINE"], "a", encoding="utf-8") as f:
      f.write(f"{os.environ.get('PYTEST_XDIST_WORKER', 'main')}\t{item.nodeid}\t{start:.1f}\t{_time.time():.1f}\n")


def _cpu_ticks():
  """(steal, total) CPU time of the whole machine so far, from /proc/stat
  (Linux; None elsewhere). Steal is time the hypervisor gave this VM's
  cores to other guests."""
  try:
    with open("/proc/stat", encoding="utf-8") as f:
      ticks = [int(x) for x in f.readline().split()[1:]]
  except (OSError, ValueError):
    return None
  return ticks[7] if len(ticks) > 7 else 0, sum(ticks[:8])


_TICKS_AT_START = _cpu_ticks()


def _cpu_model() -> str:
  try:
    with open("/proc/cpuinfo", encoding="utf-8") as f:
      for line in f:
        if line.startswith("model name"):
          return line.split(":", 1)[1].strip()
  except OSError:
    pass
  import platform
  return platform.processor() or "unknown CPU"


def pytest_terminal_summary(terminalreporter):
  """The CPU and the time the hypervisor stole from it, on the line before
  the pass count (also under ``-q``): the suite's time depends on them more
  than on most changes of ours (docs/performance.md, "The CPU test suite":
  the same code took 6.5 min on one 2-core VM and 14-17 min on another)."""
  line = f"cpu: {_cpu_model()}, {os.cpu_count()} cores; jax {jax.__version__}"
  now = _cpu_ticks()
  if now is not None and _TICKS_AT_START is not None and now[1] > _TICKS_AT_START[1]:
    steal = (now[0] - _TICKS_AT_START[0]) / (now[1] - _TICKS_AT_START[1])
    line += f"; {100 * steal:.1f} % of the CPU time stolen by the hypervisor during the run"
  terminalreporter.write_line(line)


# pytest-xdist (``-n 2`` in pyproject.toml): XLA compiles one program on one
# core, so two workers nearly halve a suite that is mostly compilation. Each
# test module runs whole on one worker (its module fixtures compile once),
# and the modules that share the session's training run (``tiny_run``) run
# on the same worker.
SHARED_GROUPS = {"test_train": "tiny_run", "test_compat": "tiny_run", "test_curriculum": "tiny_run",
                 "test_multidevice": "tiny_run"}


# The groups in the order the workers take them: the longest first (wall
# seconds in a cold run on 2 cores in the comments), so that the
# last ones handed out are short and the two workers finish together. In
# collection order (alphabetical) test_notebook comes last, onto a worker
# that then finishes 96 s after the other. test_notebook comes after
# test_eval_dodge, whose compiled rollout it loads from the cache. Groups
# not listed run after these, in collection order.
LONGEST_FIRST = ("test_physics",         # 480
                 "tiny_run",             # 460: train, compat, curriculum, two devices
                 "test_sim2sim",         # 177
                 "test_low_level",       # 155
                 "test_eval_dodge",      # 150
                 "test_dodge",           # 130
                 "test_cylinder",        # 110
                 "test_distill",         # 110 (290 with CASSIE_FULL_TESTS=1)
                 "test_randomize",       # 110
                 "test_divergence",      # 88
                 "test_eval_low_level",  # 81
                 "test_notebook")        # 89


def _group(item) -> str:
  module = item.module.__name__.rpartition(".")[2]
  return SHARED_GROUPS.get(module, module)


@pytest.hookimpl(tryfirst=True)  # before xdist reads the marks
def pytest_collection_modifyitems(config, items):
  rank = {g: i for i, g in enumerate(LONGEST_FIRST)}
  items.sort(key=lambda item: rank.get(_group(item), len(rank)))  # stable: a module's tests stay in order
  for item in items:
    item.add_marker(pytest.mark.xdist_group(_group(item)))


@pytest.fixture(scope="session")
def env():
  return pd_stand.PDStand()


class Batched:
  """jit(vmap(reset)) and jit(vmap(step)) of one env, compiled lazily."""

  # The step runs 2 s of 256 envs in test_physics.py: optimised code (-O1)
  # runs it in about half the time that the tests' -O0 would.
  STEP_OPTIONS = {"xla_backend_optimization_level": 1}

  def __init__(self, env):
    self.env = env
    self.reset = jax.jit(jax.vmap(env.reset))
    self.step = jax.jit(jax.vmap(env.step), compiler_options=self.STEP_OPTIONS)

  def keys(self, n, seed=0):
    return jax.random.split(jax.random.PRNGKey(seed), n)


@pytest.fixture(scope="session")
def batched(env):
  return Batched(env)


LOW_LEVEL_QUICKSTART = ROOT / "configs" / "quickstart_low_level_cpu.yaml"
TINY_TRAIN = ["--set", "ppo.num_timesteps=1280", "--set", "ppo.num_evals=3", "--set", "ppo.num_envs=8",
              "--set", "ppo.batch_size=8", "--set", "ppo.num_minibatches=2", "--set", "ppo.unroll_length=4",
              "--set", "ppo.num_eval_envs=4", "--set", "ppo.episode_length=16",
              "--set", "ppo.policy_hidden=[32, 32]", "--set", "ppo.value_hidden=[32, 32]",
              # training-episode metrics instead of a separate evaluator: one
              # compilation less (the evaluator path is Brax's own)
              "--set", "ppo.run_evals=false"]


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
  """One real train.py run (low-level quickstart, tiny sizes: two epochs of
  640 env steps), shared by the training and compatibility tests: run
  directory with checkpoints."""
  from cassie_mjx.tools import train
  run_dir = tmp_path_factory.mktemp("runs") / "tiny"
  train.main([str(LOW_LEVEL_QUICKSTART), "--run-dir", str(run_dir)] + TINY_TRAIN)
  return run_dir


def normalizer_count(normalizer) -> int:
  """Observations a Brax running-statistics normaliser has seen."""
  c = normalizer.count  # brax's UInt64 (hi, lo) or a plain number
  return int(getattr(c, "hi", 0)) * 2**32 + int(getattr(c, "lo", c))


@pytest.fixture(scope="session")
def pi_low(tmp_path_factory):
  """An untrained π_L file of the right size (stands in for the shipped one)."""
  from cassie_mjx import policy
  from cassie_mjx.tasks.low_level import env as low_level
  n = low_level.LowLevel().observation_size
  spec = policy.PolicySpec(observation_size=n, action_size=10, hidden=(16,))
  params = policy.make_module(spec).init(jax.random.PRNGKey(0), np.zeros(n))["params"]
  params = jax.tree.map(lambda x: 0.0 * x, params)  # zero residual: track the reference
  return str(policy.save(tmp_path_factory.mktemp("pil") / "pi_low", spec,
                         {"normalizer": {"mean": np.zeros(n), "std": np.ones(n)}, "params": params}))


# Fuzzed actions (test_randomize.py, test_dodge.py): ordinary values, any
# float32 (+-3e38, inf, nan) and the extremes by name. The named values are
# float32 numbers themselves: hypothesis >= 6.175 refuses an element that
# changes when it is stored (1e30 as a float64 is not a float32).
_HUGE = float(np.float32(1e30))
FUZZ_VALUES = st.one_of(st.floats(-1.5, 1.5, width=32), st.floats(width=32),
                        st.sampled_from([np.nan, np.inf, -np.inf, _HUGE, -_HUGE]))


def poison_step_outputs(data):
  """``data`` (an mjx.Data, batched or not) with every float field that is
  not a physics step's input (``envs.base.STEP_INPUTS``) set to NaN: a step
  from it gives the same bits as from ``data`` only if it reads nothing
  else."""
  import jax
  import jax.numpy as jnp
  from cassie_mjx.tasks import base
  paths, tree = jax.tree_util.tree_flatten_with_path(data)
  names = [jax.tree_util.keystr(p).rpartition(".")[2] for p, _ in paths]
  assert base.STEP_INPUTS <= set(names), base.STEP_INPUTS - set(names)  # MJX renamed a field
  poisoned = [x if n in base.STEP_INPUTS or not jnp.issubdtype(x.dtype, jnp.floating) else jnp.full_like(x, jnp.nan)
              for n, (_, x) in zip(names, paths)]
  assert sum(y is not x for y, (_, x) in zip(poisoned, paths)) > 40  # the outputs really were poisoned
  return jax.tree_util.tree_unflatten(tree, poisoned)
