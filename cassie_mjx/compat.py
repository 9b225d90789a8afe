"""The one place where cassie-mjx works around its dependencies.

Importing ``cassie_mjx`` or any of its modules changes nothing outside the
package: ``XLA_FLAGS``, the ``jax`` namespace and MJX's functions stay as
they are. One call installs the workarounds that act on them::

    from cassie_mjx import compat
    compat.install()   # first thing, before any jax computation

It adds the CPU scheduler flag to ``XLA_FLAGS`` (item 3), puts
``jax.device_put_replicated`` back where this jax lacks it (item 1) and
bounds MJX's Newton loop (item 8). ``train.py``, ``eval.py``, and every
``python -m cassie_mjx.X`` command and script in ``scripts/`` that runs jax
call it first, and so do ``tests/conftest.py`` and
``notebooks/evaluate.ipynb``. No function of the package installs anything by itself: its PPO
(``cassie_mjx.learning.ppo``) calls this module's :func:`device_put_replicated`
directly, and MJX gives the same results without item 8, only with a host
round trip per Newton iteration on a GPU. Code of your own that calls
``brax.training.agents.ppo.train`` on jax >= 0.10, runs vmapped rollouts of
64 or more envs on a small CPU, or wants the GPU speed that
docs/performance.md reports calls :func:`install` first. The other items
are functions to call in place of Brax's and change nothing global.

brax 0.14.2 on jax >= 0.10
--------------------------
1. ``brax.training.agents.ppo.train`` (and ``brax.training.pmap``) call
   ``jax.device_put_replicated``, which jax 0.10 removed (google/brax#671).
   :func:`install` puts back a function with the old contract: stack the value
   once per device along a new leading axis and place shard ``i`` on device
   ``i`` -- exactly what ``pmap``'d training steps expect as replicated input.
   The arrays carry the sharding that Brax's ``pmap`` (axis ``"i"``) gives its
   outputs: with any other mesh axis name the training epoch, fed the shim's
   arrays on its first call and its own outputs on the second, compiles twice
   (measured on the CPU: +34 s on the second epoch of the tiny quickstart).
2. ``brax.training.agents.ppo.checkpoint.load_policy`` cannot read the config
   that ``ppo.checkpoint.save`` wrote: kernel-initialiser entries left at
   ``None`` are saved as ``null`` and looked up as a registered name on load
   (``KeyError: None``), and the observation size, saved as a
   ``specs.Array``, comes back as a ``{"shape", "dtype"}`` mapping that the
   network factory mistakes for a dict of observation keys
   (``KeyError: 'state'``). :func:`load_ppo_policy` is a drop-in replacement
   that treats ``null`` as "use the default" and restores the size.
4. ``ppo.checkpoint.save`` writes through orbax, which, in a run of several
   processes (multi-host), synchronises all processes around every save
   (collectives over every device); Brax calls the checkpoint callback on
   process 0 only, so process 0 waits in that sync while the others run the
   next epoch's collectives: a deadlock (seen in a two-process CPU run:
   process 0 in a gloo all-reduce, process 1 in an all-gather, both
   asleep); orbax also refuses to write process-local ``jax.Array`` s there.
   :func:`save_ppo_checkpoint` saves host copies with orbax limited to the
   calling process (:func:`process_local_orbax_options`); with one process
   it is ``ppo.checkpoint.save``. ``cassie_mjx.learning.ppo`` writes and reads the
   training state the same way.
5. Brax's checkpoint ``save`` and ``load`` hand the path to orbax, which
   refuses a relative one (``ValueError: Checkpoint path should be
   absolute``), so ``--init-from runs/<run>`` failed where
   ``--init-from /abs/runs/<run>`` worked. :func:`load_ppo_params`,
   :func:`load_ppo_policy` and :func:`save_ppo_checkpoint` resolve the path
   first, and so does ``cassie_mjx.learning.ppo`` for the training state.

XLA's CPU backend on small machines
-----------------------------------
3. With XLA's "concurrency-optimised" thunk scheduler (on by default in
   jaxlib 0.10), a jitted MJX rollout -- ``mjx.step`` repeated inside
   ``fori_loop``/``scan`` or unrolled, vmapped over 64 or more envs -- hangs
   forever on a 2-core CPU: the thread that runs the program blocks in
   ``tsl::BlockUntilReady`` inside the thread pool while every other worker
   sleeps (seen with gdb; 0 % CPU). Batches of <= 32 happen to fit the
   schedule and run. :func:`configure_xla` adds
   ``--xla_cpu_enable_concurrency_optimized_scheduler=false`` to
   ``XLA_FLAGS`` before jax starts its backend; with it, 64 and 256 envs run
   (about 4.7 k physics steps/s on 2 cores, the same as 32 envs).
   The eigen-thread flag and ``--xla_cpu_use_thunk_runtime=false`` do not
   help. The flag only touches the CPU compiler. Opt out with
   ``CASSIE_MJX_KEEP_XLA_FLAGS=1``.

6. Not a failure, a cost: the tests compile with LLVM at -O0
   (``--xla_backend_optimization_level=0``), which compiles most Cassie
   programs a third faster and runs them 2-3 times slower. The PPO training
   epoch is the exception: it compiles as fast at -O1 and runs three times
   faster (tests/conftest.py's tiny training run on the 2-core CPU: compile
   58.4 s at -O0, 59.4 s at -O1; an epoch of 640 env steps 26 s and 7 s), and
   the tests run many epochs. :func:`epoch_compiler_options` reads
   ``CASSIE_MJX_EPOCH_OPT_LEVEL`` (e.g. ``1``) and returns the per-program
   ``compiler_options`` that override the flag for the epoch alone. Unset
   (the default, and on the GPU), the epoch compiles as XLA_FLAGS say. The
   evaluation rollouts were measured too and stay with the flag: at -O1 the
   π_L protocols' test took 81 s instead of 93 s, the dodging evaluation's
   76 s instead of 58 s.

brax 0.14.2's evaluator, compiled ahead
---------------------------------------
7. Not a failure, a cost: ``acting.Evaluator`` compiles on the path of the
   first evaluation. Its constructor jits and runs the env's reset, and its
   first ``run_evaluation`` compiles the rollout (``_generate_eval_unroll``,
   jitted with the env state donated), while training waits. On an H200
   that was 70-113 s for each stage of the clone curriculum, almost all of
   a stop's confirming evaluation (docs/performance.md, "Compile time and
   the compilation cache").
   :func:`compile_evaluator` builds the evaluator and compiles its rollout
   ahead (``lower(...).compile()``), so that ``ppo.PPO`` can do both in a
   background thread while the first epochs train
   (``ppo.compile_eval_early``); the compiled program then stands in for
   the jitted one. Should Brax ever call it with arguments of other types
   than those it was compiled for, the call goes back to the jitted
   function, with a warning, instead of failing.

MJX 3.17's constraint solver on a GPU
-------------------------------------
8. Not a failure, a cost: ``mjx._src.solver.solve`` runs its Newton
   iterations as a ``lax.while_loop`` that stops when every env has met the
   tolerance or ``opt.iterations``. Under ``vmap`` its predicate is "any env
   not done", which the GPU hands to the host after every iteration before
   the next can be launched: 800 round trips in a PPO epoch of 20 control
   steps x 8 physics steps x 5 checks, and the GPU idle for 15 % of the
   epoch (H200, π_H's PPO at 16384 envs: 207 ms of gaps in 1371 ms, 32 ms
   of them right after those copies; docs/performance.md, "Where an
   epoch's device time goes"). In
   float32 the loop runs to its limit anyway (the tolerance never stops it:
   docs/performance.md, "Solver variants"). :func:`install_solver_loop`
   makes ``solve`` run the same loop as a ``lax.scan`` of
   ``opt.iterations`` steps, each step the body under a ``lax.cond`` on the
   same predicate (under ``vmap`` a select, as the batched while loop's own
   step is), so the trip count is known and nothing goes back to the host.
   The iterations are the same, only the steps after convergence become
   no-ops instead of being skipped. Opt out with
   ``CASSIE_MJX_SOLVER_WHILE_LOOP=1`` (read by :func:`install`).

``tests/test_compat.py`` shows that each failure is real (without the fix) and
that the fix works; ``tests/test_import_effects.py`` that importing installs
nothing and that :func:`install` and every command install items 1, 3 and 8.
"""

from __future__ import annotations

import contextvars
import functools
import json
import os
from typing import Any

import jax
import numpy as np

CPU_SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler=false"


def configure_xla() -> None:
  """Adds the CPU scheduler flag to XLA_FLAGS (see item 3 of the module doc).

  Effective only before jax creates its CPU backend (first computation), so
  :func:`install` runs it first; a warning says when it came too late.
  """
  if os.environ.get("CASSIE_MJX_KEEP_XLA_FLAGS"):
    return
  flags = os.environ.get("XLA_FLAGS", "")
  if "xla_cpu_enable_concurrency_optimized_scheduler" in flags:
    return
  os.environ["XLA_FLAGS"] = (flags + " " + CPU_SCHEDULER_FLAG).strip()
  try:
    from jax._src import xla_bridge  # pylint: disable=import-outside-toplevel
    started = bool(getattr(xla_bridge, "_backends", {}))
  except Exception:  # pragma: no cover - private API moved
    started = False
  if started:
    import warnings  # pylint: disable=import-outside-toplevel
    warnings.warn("cassie_mjx.compat.install() ran after jax started its backend: XLA_FLAGS "
                  f"{CPU_SCHEDULER_FLAG} is not in effect; CPU batches of 64+ envs may hang. "
                  "Call it before running any jax computation.", stacklevel=3)


EPOCH_OPT_ENV = "CASSIE_MJX_EPOCH_OPT_LEVEL"


def epoch_compiler_options() -> dict[str, Any] | None:
  """``compiler_options`` for the PPO training epoch (item 6 of the module
  doc): ``{"xla_backend_optimization_level": N}`` with N from
  ``CASSIE_MJX_EPOCH_OPT_LEVEL``, or None (XLA_FLAGS decide) when it is unset."""
  value = os.environ.get(EPOCH_OPT_ENV, "").strip()
  if not value:
    return None
  if value not in ("0", "1", "2", "3"):
    raise ValueError(f"{EPOCH_OPT_ENV} must be an LLVM optimisation level 0-3, got {value!r}")
  return {"xla_backend_optimization_level": int(value)}


PMAP_AXIS = "i"  # brax.training.agents.ppo.train._PMAP_AXIS_NAME (checked by a test)


def _pmap_sharding(devices):
  mesh = jax.sharding.Mesh(np.asarray(list(devices)), (PMAP_AXIS,))
  return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(PMAP_AXIS))


def device_put_stacked(x: Any, devices) -> Any:
  """Places arrays with a leading axis of ``len(devices)`` entry ``i`` on
  device ``i``, sharded as a ``pmap`` (axis ``"i"``) shards its outputs
  (what ``jax.device_put_sharded`` of a list of entries did)."""
  sharding = _pmap_sharding(devices)
  # Through numpy: a weakly typed scalar (e.g. a Python float in the state)
  # lands strongly typed, as a restored array does, so that a jitted
  # function fed either compiles once.
  return jax.tree.map(lambda leaf: jax.device_put(np.asarray(leaf), sharding), x)


def device_put_replicated(x: Any, devices) -> Any:
  """``jax.device_put_replicated`` as it was before jax 0.10, sharded as
  Brax's ``pmap`` shards its outputs (item 1 of the module doc)."""
  devices = list(devices)
  n = len(devices)
  return device_put_stacked(jax.tree.map(lambda leaf: np.broadcast_to(np.asarray(leaf)[None],
                                                                      (n,) + np.shape(leaf)), x),
                            devices)


def install() -> None:
  """Installs the workarounds that change global state (module doc): the
  CPU scheduler flag in ``XLA_FLAGS`` (item 3, :func:`configure_xla`;
  unless ``CASSIE_MJX_KEEP_XLA_FLAGS`` is set), the jax shim where this jax
  lacks ``device_put_replicated`` (item 1) and the bounded Newton loop
  (item 8, :func:`install_solver_loop`; unless ``CASSIE_MJX_SOLVER_WHILE_LOOP``
  is set). Call it before any jax computation; calling it again changes
  nothing."""
  configure_xla()
  if not hasattr(jax, "device_put_replicated"):
    jax.device_put_replicated = device_put_replicated
  if not os.environ.get(SOLVER_WHILE_ENV):
    install_solver_loop()


# -- item 8: MJX's Newton loop with a known trip count -----------------------
SOLVER_WHILE_ENV = "CASSIE_MJX_SOLVER_WHILE_LOOP"
_NEWTON_BOUND = contextvars.ContextVar("cassie_mjx_newton_bound", default=None)


def bounded_while_loop(cond_fun, body_fun, init_val, max_iter: int):
  """``lax.while_loop(cond_fun, body_fun, init_val)`` for a loop known to
  stop within ``max_iter`` iterations: a ``lax.scan`` of ``max_iter``
  steps, each ``body_fun`` under ``lax.cond(cond_fun(val))``. The same
  values as the while loop (the steps after it would have stopped change
  nothing), with a trip count XLA knows."""
  def step(val, _):
    return jax.lax.cond(cond_fun(val), body_fun, lambda v: v, val), None

  return jax.lax.scan(step, init_val, None, length=max_iter)[0]


class _LaxForSolver:
  """``jax.lax`` as MJX's solver module sees it: ``while_loop`` is bounded
  by ``opt.iterations`` while :func:`install_solver_loop`'s ``solve`` runs."""

  def __getattr__(self, name):
    return getattr(jax.lax, name)

  @staticmethod
  def while_loop(cond_fun, body_fun, init_val):
    bound = _NEWTON_BOUND.get()
    if bound is None:
      return jax.lax.while_loop(cond_fun, body_fun, init_val)
    return bounded_while_loop(cond_fun, body_fun, init_val, bound)


class _JaxForSolver:
  """``jax`` as MJX's solver module sees it (everything but ``lax`` is jax's)."""
  lax = _LaxForSolver()

  def __getattr__(self, name):
    return getattr(jax, name)


def solver_loop_installed() -> bool:
  from mujoco.mjx._src import solver  # pylint: disable=import-outside-toplevel
  return bool(getattr(solver.solve, "_cassie_mjx_bounded", False))


def install_solver_loop() -> None:
  """Item 8: MJX's ``solve`` with its Newton loop bounded by the model's
  ``opt.iterations`` (``forward`` looks ``solver.solve`` up at each call)."""
  from mujoco.mjx._src import solver  # pylint: disable=import-outside-toplevel
  if solver_loop_installed():
    return
  original = solver.solve

  @functools.wraps(original)  # keeps the name: MJX's named scope "solve"
  def solve(m, d):
    token = _NEWTON_BOUND.set(int(m.opt.iterations))
    try:
      return original(m, d)
    finally:
      _NEWTON_BOUND.reset(token)

  solve._cassie_mjx_bounded = True  # pylint: disable=protected-access
  solve._cassie_mjx_original = original  # pylint: disable=protected-access
  solver.solve = solve
  solver.jax = _JaxForSolver()


def load_ppo_config(path) -> Any:
  """Reads the ``ppo_network_config.json`` of a Brax PPO checkpoint folder."""
  from brax.training import checkpoint as brax_ckpt
  from brax.training import networks
  from etils import epath
  from ml_collections import config_dict

  cfg_path = epath.Path(path) / "ppo_network_config.json"
  if not cfg_path.exists():
    raise FileNotFoundError(f"not a Brax PPO checkpoint (no ppo_network_config.json): {path}")
  data = json.loads(cfg_path.read_text())
  kwargs = data.get("network_factory_kwargs", {})
  if isinstance(kwargs.get("activation"), str):
    kwargs["activation"] = networks.ACTIVATION[kwargs["activation"]]
  for key in brax_ckpt._KERNEL_INIT_FN_KEYWORDS:  # pylint: disable=protected-access
    name = kwargs.get(key)
    if name is None:
      kwargs.pop(key, None)  # saved as null: the factory's default applies
    else:
      kwargs[key] = networks.KERNEL_INITIALIZER[name]
  data["observation_size"] = _obs_size(data.get("observation_size"))
  return config_dict.create(**data)


def _obs_size(saved):
  """The observation size as the network factories take it.

  ``ppo.train`` saves ``specs.Array`` objects, which arrive as
  ``{"shape": [n], "dtype": "unserializable ..."}``; the factories then see a
  mapping and look up an observation key (``KeyError: 'state'``).
  """
  if isinstance(saved, dict) and "shape" in saved:
    return int(saved["shape"][-1])
  if isinstance(saved, dict):
    return {k: _obs_size(v) if isinstance(v, dict) else v for k, v in saved.items()}
  return saved


def load_ppo_policy(path, network_factory=None, deterministic: bool = True):
  """Replacement for ``brax...ppo.checkpoint.load_policy`` (see module doc)."""
  from brax.training import checkpoint as brax_ckpt
  from brax.training.agents.ppo import networks as ppo_networks

  network_factory = network_factory or ppo_networks.make_ppo_networks
  path = _absolute(path)
  config = load_ppo_config(path)
  params = brax_ckpt.load(path)
  network = brax_ckpt.get_network(config, network_factory)
  return ppo_networks.make_inference_fn(network)(params, deterministic=deterministic)

def _absolute(path) -> str:
  """orbax takes absolute paths only (item 5 of the module doc)."""
  return os.path.abspath(os.fspath(path))


def load_ppo_params(path):
  """``brax.training.agents.ppo.checkpoint.load`` (normaliser, policy,
  value) of a checkpoint folder, relative paths included (item 5)."""
  from brax.training.agents.ppo import checkpoint as ppo_ckpt
  return ppo_ckpt.load(_absolute(path))


def save_ppo_checkpoint(path, step: int, params, config) -> None:
  """``brax.training.agents.ppo.checkpoint.save`` that also works when only
  this process of several calls it (item 4 of the module doc), and from a
  relative path (item 5)."""
  from brax.training import checkpoint as brax_ckpt
  from brax.training.agents.ppo import checkpoint as ppo_ckpt
  path = _absolute(path)
  if jax.process_count() == 1:
    ppo_ckpt.save(path, step, params, config)
    return
  import orbax.checkpoint as ocp  # pylint: disable=import-outside-toplevel
  opts = process_local_orbax_options()

  class _Local:  # brax's module namespace for orbax, with a checkpointer of this process only
    def __getattr__(self, name):
      return getattr(ocp, name)

    @staticmethod
    def PyTreeCheckpointer():  # noqa: N802  (orbax's name)
      return ocp.Checkpointer(ocp.PyTreeCheckpointHandler(multiprocessing_options=opts),
                              multiprocessing_options=opts)

  params = _host_copy(params)
  real = brax_ckpt.ocp
  brax_ckpt.ocp = _Local()
  try:
    ppo_ckpt.save(path, step, params, config)
  finally:
    brax_ckpt.ocp = real


def process_local_orbax_options():
  """orbax ``MultiprocessingOptions`` of this process alone (item 4 of the
  module doc): a checkpointer built with them neither waits for nor
  synchronises with the other processes of a multi-host run."""
  import orbax.checkpoint as ocp  # pylint: disable=import-outside-toplevel
  me = jax.process_index()
  return ocp.options.MultiprocessingOptions(primary_host=me, active_processes={me})


class AheadOfTime:
  """Calls ``compiled`` (a ``jax.stages.Compiled`` of ``jitted``) and, should
  its arguments' types differ from those it was compiled for, ``jitted``
  from then on, with a warning (item 7 of the module doc)."""

  def __init__(self, compiled, jitted):
    self.compiled, self.jitted = compiled, jitted

  def __call__(self, *args):
    if self.compiled is not None:
      try:
        return self.compiled(*args)
      except (TypeError, ValueError) as e:  # raised before it runs: nothing is donated yet
        import warnings  # pylint: disable=import-outside-toplevel
        warnings.warn(f"the program compiled ahead does not take these arguments ({e}); "
                      "it compiles again on this call", stacklevel=2)
        self.compiled = None
    return self.jitted(*args)


def compile_evaluator(make_evaluator, policy_params, key):
  """``make_evaluator()`` (a Brax ``acting.Evaluator``, whose constructor
  compiles and runs the env's reset) with its rollout compiled for
  ``policy_params`` and an unroll key like ``key`` (item 7 of the module
  doc): its first ``run_evaluation`` runs at once."""
  evaluator = make_evaluator()
  jitted = evaluator._generate_eval_unroll  # pylint: disable=protected-access
  compiled = jitted.lower(evaluator._eval_state_to_donate, policy_params, key).compile()  # pylint: disable=protected-access
  evaluator._generate_eval_unroll = AheadOfTime(compiled, jitted)  # pylint: disable=protected-access
  return evaluator


def _host_copy(tree):
  """numpy copies of a parameter tree's arrays: orbax refuses process-local
  ``jax.Array`` s in a multi-process run, and the parameters are the same on
  every process. Brax's ``UInt64`` (the normaliser's count) turns numbers
  back into jax arrays in ``__post_init__``, so its fields are set directly."""
  import copy  # pylint: disable=import-outside-toplevel
  from brax.training.types import UInt64

  def leaf(x):
    if isinstance(x, UInt64):
      u = copy.copy(x)  # no __post_init__
      object.__setattr__(u, "hi", np.asarray(x.hi))
      object.__setattr__(u, "lo", np.asarray(x.lo))
      return u
    return np.asarray(x) if isinstance(x, jax.Array) else x

  return jax.tree.map(leaf, tree, is_leaf=lambda x: isinstance(x, UInt64))
