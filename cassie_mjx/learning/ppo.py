"""The PPO loop: Brax's PPO parts around a training state that checkpoints whole.

``brax.training.agents.ppo.train`` keeps Adam's moments, the environments'
states and its random key inside one call, and its checkpoints hold only
the normaliser, policy and value parameters. A run resumed from one of them
restarts the optimiser and every episode, so it is not the run it
continues. This module runs the same algorithm from Brax's own parts --
the networks and inference function (``ppo.networks``), the clipped-surrogate
loss with GAE (``ppo.losses.compute_ppo_loss``), the rollout
(``acting.generate_unroll``), the pmean'd gradient (``gradients``), the
observation statistics (``acme.running_statistics``), the training
wrappers (domain-randomised vmap, episodes, auto-reset, composed by
``envs.base.wrap_for_training``) and the evaluator (``acting.Evaluator``) -- around
:class:`LoopState`, which holds everything the rest of a run depends on.
:meth:`PPO.save_state` writes it into each Brax-format checkpoint folder as
an orbax checkpoint of its own (``training_state/``) and :meth:`PPO.restore`
reads it back, so a resumed run is bit-identical to an uninterrupted one on
the CPU (``tests/test_train.py``).

One update: ``batch_size * num_minibatches / num_envs`` unrolls of
``unroll_length`` steps of every env; the normaliser takes the batch (unless
``ppo.update_normalizer`` is false); then
``num_updates_per_batch`` passes over it in ``num_minibatches`` shuffled
minibatches, one Adam step (after global-norm clipping) each. An epoch is
``ceil(num_timesteps / ((num_evals - 1) * steps per update))`` updates, one
jitted call; a checkpoint and a progress row follow every epoch.

Training-episode statistics (``episode/<metric>``: the mean over the
episodes that ended in the epoch, every env, every device) are reduced
inside the jitted epoch, with no host callback per update.

Several devices: the epoch is ``pmap``'d over the local devices (axis
``compat.PMAP_AXIS``), each with ``num_envs / devices`` envs; gradients,
normaliser statistics and episode sums are reduced over all devices of all
processes. What a resume restores with several processes: the replicated
parts (optimiser, parameters, normaliser); each process's envs and keys
start afresh (process 0 writes the run directory and sees only its own).
"""

from __future__ import annotations

import functools
import math
import pathlib
import sys
import time
from typing import Any, Callable

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax

from cassie_mjx import compat
from cassie_mjx import config as cfgmod
from cassie_mjx import policy as policy_io
from cassie_mjx.tasks import base

AXIS = compat.PMAP_AXIS
# A checkpoint folder's training state: one orbax checkpoint (a composite of
# the two items below), written after Brax's parameters; it counts once
# orbax has finalised it (:func:`state_saved`).
STATE_DIR = "training_state"
TRAIN_ITEM = "train"  # optimiser, parameters, normaliser (device 0's copy): small
ENVS_ITEM = "envs"    # each device's key and every env's state: large on a GPU (not carried between machines)
NPZ_STATE = "train_state.npz"  # a training state in the npz format, which restore refuses by name
_EXTRAS = ("truncation", "episode_metrics", "episode_done")


@flax.struct.dataclass
class LoopState:
  """Everything the rest of a run depends on; every leaf has a leading
  device axis (one entry per local device)."""
  optimizer_state: Any
  params: Any              # brax ppo_losses.PPONetworkParams(policy, value)
  normalizer_params: Any   # brax running_statistics.RunningStatisticsState
  key: jax.Array           # one key per device
  env_state: Any           # the wrapped env's brax State, num_envs / devices per device


def local_device_count(p) -> int:
  """How many local devices a PPOConfig trains on: all, or at most
  ``max_devices_per_host``."""
  local = jax.local_device_count()
  return min(local, p.max_devices_per_host) if p.max_devices_per_host else local


def local_devices(p) -> list:
  return jax.local_devices()[:local_device_count(p)]


def devices_used(p) -> int:
  """How many devices PPO will train on for a PPOConfig (all local ones,
  or at most ``ppo.max_devices_per_host``), times the number of
  processes; raises a ``ConfigError`` when ``ppo.num_envs`` (or
  ``num_eval_envs``) does not split evenly over them."""
  n = local_device_count(p)
  total = n * jax.process_count()
  for name in ("num_envs", "num_eval_envs"):
    v = getattr(p, name)
    if v % total:
      raise cfgmod.ConfigError(f"ppo.{name} ({v}) must be a multiple of the {total} devices training uses "
                               f"({jax.process_count()} process(es) x {n}); set ppo.{name} or "
                               "ppo.max_devices_per_host")
  return total


def epoch_updates(p) -> int:
  """Updates per epoch for a PPOConfig (Brax's count for its num_evals)."""
  per_update = p.batch_size * p.unroll_length * p.num_minibatches
  return max(1, math.ceil(p.num_timesteps / (max(p.num_evals - 1, 1) * per_update)))


class PPO:
  """PPO for one env and one ``cassie_mjx.learning.config.PPOConfig``.

  ``network_factory(observation_size, action_size,
  preprocess_observations_fn=...)`` builds Brax ``PPONetworks``;
  ``randomization_fn(model, rng)`` is Brax's domain-randomisation hook
  (``cassie_mjx.sim.randomize``)."""

  def __init__(self, env, p, network_factory: Callable, randomization_fn: Callable | None = None):
    from brax.training import gradients
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import losses as ppo_losses
    from brax.training.agents.ppo import networks as ppo_networks

    self.p = p
    self.raw_env = env
    self.randomization_fn = randomization_fn
    self.devices = local_devices(p)
    self.local_envs = p.num_envs // devices_used(p)  # raises if the envs do not split
    self.unrolls = p.batch_size * p.num_minibatches // p.num_envs
    self.steps_per_update = p.batch_size * p.unroll_length * p.num_minibatches
    self.updates_per_epoch = epoch_updates(p)
    self.steps_per_epoch = self.updates_per_epoch * self.steps_per_update

    root = jax.random.PRNGKey(p.seed)
    k_net, k_local = jax.random.split(root)  # networks: the same on every process
    self._k_policy, self._k_value = jax.random.split(k_net)
    k_local = jax.random.fold_in(k_local, jax.process_index())
    self._k_rand, self._k_reset, self._k_eval, self._k_loop = jax.random.split(k_local, 4)

    self.env = self._wrap(self.local_envs, self._k_rand)
    # Episode metrics that flag an event (at most 1 an episode): an epoch
    # whose mean of one exceeds 1 says so, with its largest episode sum.
    self._rate_keys = tuple(getattr(env, "rate_metrics", ()))
    normalize = running_statistics.normalize if p.normalize_observations else (lambda x, _: x)
    self.network = network_factory(env.observation_size, env.action_size,
                                   preprocess_observations_fn=normalize)
    self.make_policy = ppo_networks.make_inference_fn(self.network)
    self.optimizer = optax.chain(optax.clip_by_global_norm(p.max_grad_norm), optax.adam(p.learning_rate))
    loss = functools.partial(
        ppo_losses.compute_ppo_loss, ppo_network=self.network,
        discounting=p.discounting, reward_scaling=p.reward_scaling, gae_lambda=p.gae_lambda,
        clipping_epsilon=p.clipping_epsilon, normalize_advantage=True)
    self._grad = gradients.loss_and_pgrad(loss, pmap_axis_name=AXIS, has_aux=True)
    self._running_statistics = running_statistics
    self._epoch = jax.pmap(self._epoch_fn, axis_name=AXIS, devices=self.devices, donate_argnums=0)
    self._compiled_epoch = None  # self._epoch compiled for the state's shapes, at the first epoch
    self._compile_s_unreported = None  # its compilation's seconds, until the first epoch's metrics carry them
    self._reset = jax.pmap(self.env.reset, axis_name=AXIS, devices=self.devices)
    self._evaluator = None
    self._evaluator_ahead = None  # a Future of the evaluator, compiling (compile_evaluation_ahead)

  # -- the env ---------------------------------------------------------------
  def _wrap(self, n_envs: int, key):
    rand = None
    if self.randomization_fn is not None:  # the same models on every device
      rand = functools.partial(self.randomization_fn, rng=jax.random.split(key, n_envs))
    return base.wrap_for_training(self.raw_env, episode_length=self.p.episode_length,
                                  randomization_fn=rand, fresh_resets=self.p.fresh_resets)

  def _reset_keys(self, key):
    keys = jax.random.split(key, self.local_envs * len(self.devices))
    return keys.reshape((len(self.devices), self.local_envs) + keys.shape[1:])

  # -- state -------------------------------------------------------------------
  def _start(self, params=None, step: int = 0):
    """The host-side pieces of a fresh state: (optimiser, network params,
    normaliser) unreplicated, the loop keys and the env-reset keys."""
    from brax.training.acme import specs
    from brax.training.agents.ppo import losses as ppo_losses
    if params is None:
      norm = self._running_statistics.init_state(
          specs.Array((self.raw_env.observation_size,), jnp.dtype("float32")))
      net = ppo_losses.PPONetworkParams(policy=self.network.policy_network.init(self._k_policy),
                                        value=self.network.value_network.init(self._k_value))
    else:
      self._check_fits(params)
      norm, policy, value = params
      net = ppo_losses.PPONetworkParams(policy=policy, value=value)
    k_reset, k_loop = self._k_reset, self._k_loop
    if step:
      k_reset, k_loop = jax.random.fold_in(k_reset, step), jax.random.fold_in(k_loop, step)
    return ((self.optimizer.init(net), net, norm), jax.random.split(k_loop, len(self.devices)),
            self._reset_keys(k_reset))

  def fresh_params(self):
    """(normaliser, policy, value) of a fresh start, as Brax's checkpoints
    hold them (unreplicated)."""
    (_, net, norm), _, _ = self._start()
    return norm, net.policy, net.value

  def _check_fits(self, params) -> None:
    """Raises a ValueError naming the first entry of ``params`` (normaliser,
    policy, value) whose shape differs from this run's networks."""
    def fresh():
      (_, net, norm), _, _ = self._start()
      return norm, net.policy, net.value
    want = jax.tree_util.tree_flatten_with_path(jax.eval_shape(fresh))[0]
    got = jax.tree_util.tree_flatten_with_path(params)[0]
    names = ("normaliser", "policy", "value")
    if len(want) != len(got):
      raise ValueError(f"the parameters hold {len(got)} arrays, this run's networks {len(want)}")
    for (path, w), (_, g) in zip(want, got):
      if tuple(w.shape) != tuple(jnp.shape(g)):
        where = names[path[0].idx] + jax.tree_util.keystr(path[1:])
        raise ValueError(f"{where} has shape {tuple(jnp.shape(g))}, this run's networks need {tuple(w.shape)}")

  def init(self, params=None, step: int = 0) -> LoopState:
    """A fresh state; ``params`` = (normaliser, policy, value) as Brax's
    checkpoints hold them starts from those (warm start, or a checkpoint
    without a saved training state). ``step`` > 0 draws the env and loop
    keys for that point of a run rather than its start."""
    (opt, net, norm), loop_keys, reset_keys = self._start(params, step)
    opt, net, norm = compat.device_put_replicated((opt, net, norm), self.devices)
    return LoopState(optimizer_state=opt, params=net, normalizer_params=norm,
                     key=compat.device_put_stacked(loop_keys, self.devices),
                     env_state=self._reset(reset_keys))

  def _template(self) -> LoopState:
    """Shapes and dtypes of a state (nothing compiles or runs)."""
    n = len(self.devices)

    def build():
      (opt, net, norm), loop_keys, reset_keys = self._start()
      stack = lambda t: jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n,) + jnp.shape(x)), t)  # noqa: E731
      return LoopState(optimizer_state=stack(opt), params=stack(net), normalizer_params=stack(norm),
                       key=loop_keys, env_state=jax.vmap(self.env.reset)(reset_keys))

    return jax.eval_shape(build)

  @staticmethod
  def params(state: LoopState):
    """(normaliser, policy, value) of device 0, as Brax's checkpoints hold them."""
    first = lambda t: jax.tree.map(lambda x: x[0], t)  # noqa: E731
    return first(state.normalizer_params), first(state.params.policy), first(state.params.value)

  def save_state(self, folder: pathlib.Path, state: LoopState) -> None:
    """Writes the training state into a checkpoint folder (process 0) as one
    orbax checkpoint, ``STATE_DIR``: item ``train`` (optimiser, parameters,
    normaliser) and, with one process and ``ppo.save_env_state``, item
    ``envs`` (keys and every env's state). Orbax writes it into a temporary
    folder and renames that into place once complete, so a kill leaves the
    whole training state or none of it."""
    items = {TRAIN_ITEM: jax.tree.map(lambda x: x[0], _train_part(state))}
    if jax.process_count() == 1 and self.p.save_env_state:
      items[ENVS_ITEM] = {"key": state.key, "env_state": state.env_state}
    write_state(pathlib.Path(folder) / STATE_DIR, items)

  def restore(self, folder: pathlib.Path) -> tuple[LoopState, str]:
    """The state saved in a checkpoint folder; returns it and what it holds:
    ``"exact"`` (all of it), ``"optimizer"`` (training state; envs and keys
    start afresh) or ``"parameters"`` (Brax's parameters only, read with
    Brax's loader: also a fresh optimiser). A training state in the npz
    format is a :class:`CheckpointFormatError`; one that does not fit this
    run, a ValueError naming the entry."""
    folder = pathlib.Path(folder)
    step = int(folder.name) if folder.name.isdigit() else 1
    if not state_saved(folder):
      if (folder / NPZ_STATE).exists():
        raise CheckpointFormatError(
            f"{folder / NPZ_STATE}: a training state written in the npz format, which this version "
            f"does not read (it reads {STATE_DIR}/, an orbax checkpoint); start a new run, or "
            f"--init-from {folder} to start one from its parameters")
      return self.init(compat.load_ppo_params(folder), step=step), "parameters"
    path = folder / STATE_DIR
    fresh_env = not (path / ENVS_ITEM).is_dir() or jax.process_count() > 1
    template = self._template()
    train = read_state(path, TRAIN_ITEM, jax.eval_shape(lambda t: jax.tree.map(lambda x: x[0], t),
                                                        _train_part(template)))
    train = compat.device_put_replicated(train, self.devices)
    if not fresh_env:
      try:
        rest = read_state(path, ENVS_ITEM, {"key": template.key, "env_state": template.env_state})
      except ValueError as e:
        print(f"{e}; the envs start afresh")
        fresh_env = True
    if fresh_env:
      fresh = self.init(step=step)
      rest = {"key": fresh.key, "env_state": fresh.env_state}
    else:
      rest = compat.device_put_stacked(rest, self.devices)
    state = LoopState(optimizer_state=train["optimizer_state"], params=train["params"],
                      normalizer_params=train["normalizer_params"], key=rest["key"],
                      env_state=rest["env_state"])
    return state, "optimizer" if fresh_env else "exact"

  # -- training ----------------------------------------------------------------
  def _update(self, update_normalizer, entropy_cost, carry, _):
    from brax.training import acting
    p = self.p
    opt, net, norm, key, env_state = carry
    key, k_unroll, k_sgd = jax.random.split(key, 3)
    sample = self.make_policy((norm, net.policy))

    def policy(obs, k):
      with jax.named_scope("policy_sampling"):  # the parts of cassie_mjx.tools.profiling
        return sample(obs, k)

    def unroll(c, _):
      s, k = c
      k, k_next = jax.random.split(k)
      s, data = acting.generate_unroll(self.env, s, policy, k, p.unroll_length, extra_fields=_EXTRAS)
      return (s, k_next), data

    with jax.named_scope("rollout"):
      (env_state, _), data = jax.lax.scan(unroll, (env_state, k_unroll), None, length=self.unrolls)
    # [unrolls, time, envs, ...] -> [unrolls * envs, time, ...]
    data = jax.tree.map(lambda x: jnp.swapaxes(x, 1, 2).reshape((-1, x.shape[1]) + x.shape[3:]), data)
    # A traced flag, not a Python branch: runs that hold the normaliser
    # (``ppo.update_normalizer: false``) share the compiled epoch with runs
    # that update it (one compilation, one persistent-cache entry).
    with jax.named_scope("normalizer"):
      updated = self._running_statistics.update(norm, data.observation, pmap_axis_name=AXIS)
      norm = jax.tree.map(lambda new, old: jnp.where(update_normalizer, new, old), updated, norm)

    def sgd_pass(c, _):
      opt, net, k = c
      k, k_perm, k_mb = jax.random.split(k, 3)
      batches = jax.tree.map(lambda x: jax.random.permutation(k_perm, x).reshape(
          (p.num_minibatches, -1) + x.shape[1:]), data)

      def minibatch(c, batch):
        opt, net, k = c
        k, k_loss = jax.random.split(k)
        (_, metrics), grads = self._grad(net, norm, batch, k_loss, entropy_cost=entropy_cost)
        updates, opt = self.optimizer.update(grads, opt)
        return (opt, optax.apply_updates(net, updates), k), metrics

      (opt, net, _), metrics = jax.lax.scan(minibatch, (opt, net, k_mb), batches)
      return (opt, net, k), metrics

    with jax.named_scope("sgd"):
      (opt, net, _), losses = jax.lax.scan(sgd_pass, (opt, net, k_sgd), None, length=p.num_updates_per_batch)
    extras = data.extras["state_extras"]
    done = extras["episode_done"]
    ends = extras["episode_metrics"]
    length = jnp.maximum(ends["length"], 1.0)
    sums = {k: jnp.sum(done * (v / length if k.endswith("_per_step") else v)) for k, v in ends.items()}
    peaks = {k: jnp.max(done * ends[k]) for k in self._rate_keys if k in ends}
    return (opt, net, norm, key, env_state), (losses, sums, jnp.sum(done), peaks)

  def _epoch_fn(self, state: LoopState, update_normalizer: jax.Array, entropy_cost: jax.Array):
    carry = (state.optimizer_state, state.params, state.normalizer_params, state.key, state.env_state)
    carry, (losses, sums, ended, peaks) = jax.lax.scan(
        functools.partial(self._update, update_normalizer, entropy_cost), carry, None, length=self.updates_per_epoch)
    out = {"losses": jax.lax.pmean(jax.tree.map(jnp.mean, losses), AXIS),
           "peaks": jax.tree.map(lambda x: jax.lax.pmax(jnp.max(x), AXIS), peaks),
           "episode_sums": jax.tree.map(lambda x: jax.lax.psum(jnp.sum(x), AXIS), sums),
           "episodes": jax.lax.psum(jnp.sum(ended), AXIS)}
    return LoopState(*carry), out

  def epoch(self, state: LoopState, step: int = 0) -> tuple[LoopState, dict[str, float]]:
    """One epoch (``steps_per_epoch`` env steps) that starts at env step
    ``step`` of the run (it sets the entropy bonus's weight,
    ``PPOConfig.entropy_cost_at``); the state passed in is consumed (its
    buffers are donated). Returns the new state and the epoch's metrics
    (``training/...``, ``episode/...``); the first epoch's include
    ``training/compile_s``, the time its compilation took (or its load from
    the persistent cache), which ``training/sps`` leaves out."""
    state = _strong(state)
    update_normalizer = self._update_normalizer_flags()
    entropy_cost = self.p.entropy_cost_at(step)
    # Compiled ahead of the call so that its time is known apart from the
    # run's: ``training/sps`` is then the compiled epoch's speed, and a
    # time budget estimates the next epoch without the compilation.
    self.compile_epoch(state)
    compile_s, self._compile_s_unreported = self._compile_s_unreported, None
    t = time.time()
    state, out = self._compiled_epoch(state, update_normalizer, self._per_device(entropy_cost))
    out = jax.device_get(jax.tree.map(lambda x: x[0], out))
    dt = time.time() - t
    metrics = {f"training/{k}": float(v) for k, v in out["losses"].items()}
    metrics["training/sps"] = self.steps_per_epoch / max(dt, 1e-9)
    metrics["training/entropy_cost"] = entropy_cost
    if compile_s is not None:
      metrics["training/compile_s"] = compile_s
    n = float(out["episodes"])
    metrics["episode/count"] = n
    if n > 0:
      metrics.update({f"episode/{k}": float(v) / n for k, v in out["episode_sums"].items()})
    over = {k: float(v) for k, v in out["peaks"].items() if float(v) > 1.0 + 1e-6}
    if over:
      print("warning: an episode counted an event more than once: "
            + ", ".join(f"{k} up to {v:g} in one episode (episode/{k} = {metrics.get(f'episode/{k}', 0):.3f})"
                        for k, v in over.items()), file=sys.stderr)
    return state, metrics

  def _update_normalizer_flags(self):
    return jnp.full((len(self.devices),), bool(self.p.update_normalizer))

  def _per_device(self, x: float):
    """A traced scalar of the epoch, one entry per device: a new value
    (the entropy bonus's scheduled weight) needs no new compilation."""
    return jnp.full((len(self.devices),), x, jnp.float32)

  def compile_epoch(self, state: LoopState) -> float:
    """Compiles the epoch for ``state``'s shapes now rather than in the
    first :meth:`epoch` (which then reports this compilation's seconds as
    its ``training/compile_s``); e.g. several trainers' epochs side by side
    in threads, ``bench --compile-threads``. Runs nothing and leaves
    ``state`` as it is. Returns the seconds the compilation took; once
    compiled, does nothing and returns 0."""
    if self._compiled_epoch is not None:
      return 0.0
    t = time.time()
    self._compiled_epoch = self._epoch.lower(_strong(state), self._update_normalizer_flags(),
                                             self._per_device(self.p.entropy_cost)).compile(
        compat.epoch_compiler_options())
    self._compile_s_unreported = time.time() - t
    return self._compile_s_unreported

  @property
  def epoch_program(self):
    """The compiled epoch (``jax.stages.Compiled``: its cost and memory
    analyses), once the first epoch has run; None before."""
    return self._compiled_epoch

  def _new_evaluator(self):
    from brax.training import acting  # pylint: disable=import-outside-toplevel
    env = self._wrap(self.p.num_eval_envs, self._k_eval)
    return acting.Evaluator(
        env, functools.partial(self.make_policy, deterministic=True), num_eval_envs=self.p.num_eval_envs,
        episode_length=self.p.evaluation_length, action_repeat=1, key=self._k_eval)

  def compile_evaluation_ahead(self, params) -> None:
    """Builds Brax's evaluator and compiles its rollout in a background
    thread (``cassie-eval-compile``), so that the first :meth:`evaluate`
    finds it ready instead of compiling while training waits
    (``compat.compile_evaluator``; ``ppo.compile_eval_early``). ``params``:
    any parameters of the run (their shapes are what count). Does nothing
    once the evaluator exists or is on its way."""
    if self._evaluator is not None or self._evaluator_ahead is not None:
      return
    import concurrent.futures  # pylint: disable=import-outside-toplevel
    params = _fresh(params)  # copied now: the next epoch donates the state they came from
    key = jax.random.split(self._k_eval)[1]  # typed as run_evaluation's unroll keys
    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="cassie-eval-compile")
    self._evaluator_ahead = pool.submit(compat.compile_evaluator, self._new_evaluator, params, key)
    pool.shutdown(wait=False)  # the thread ends with its one task

  def evaluate(self, params, step: int) -> dict[str, float]:
    """Brax's evaluator (deterministic actions, ``num_eval_envs`` episodes),
    its key drawn from the step so that a resumed run evaluates alike."""
    if self._evaluator is None:
      if self._evaluator_ahead is not None:  # compiled in the background: wait for it (raises its error)
        self._evaluator, self._evaluator_ahead = self._evaluator_ahead.result(), None
      else:
        self._evaluator = self._new_evaluator()
    # Brax's Evaluator draws each evaluation's key from ``_key`` (brax 0.14.2;
    # tests/test_compat.py fails if that changes): set from the step.
    self._evaluator._key = jax.random.fold_in(self._k_eval, step)  # pylint: disable=protected-access
    metrics = self._evaluator.run_evaluation(_fresh(params), training_metrics={})
    return {k: float(v) for k, v in metrics.items() if np.ndim(v) == 0}

  def check_replicated(self, state: LoopState) -> None:
    """Raises if the devices' parameters, optimiser or normaliser drifted apart."""
    for x in jax.tree.leaves(_train_part(state)):
      x = np.asarray(x)
      if x.shape[0] > 1 and not (x == x[:1]).all():
        raise AssertionError("PPO state differs between devices")


def _fresh(params):
  """The parameters as new arrays from the host, for the evaluator. The
  training state's are device 0's slice of the pmapped state: their type
  carries its mesh axis "i" (compat item 1; jax.device_put keeps that). The
  evaluator's jitted unroll hands the mesh on to the env state it keeps for
  its next call, whose input type then differs from the first call's, so the
  second evaluation compiled the unroll again (2 x 30 s on the CPU;
  tests/test_train.py). Fresh arrays from the host (the networks' few MB)
  have no mesh, and the state's type stays put."""
  return jax.tree.map(lambda x: jnp.asarray(np.asarray(x)), params)


def with_constant_std(params, std: float, action_size: int):
  """Brax PPO parameters (normaliser, policy, value) whose policy's action
  std before the tanh is ``std`` in every state: the std half of the last
  layer's outputs gets zero weights and the bias that Brax's tanh-normal
  (softplus + 0.001) maps to ``std``. The mean half, the normaliser and
  the value network are unchanged (``ppo.warm_start_std``)."""
  norm, pol, value = params
  layers = pol["params"]
  last = policy_io.output_layer(layers)
  kernel, bias = np.asarray(layers[last]["kernel"]), np.asarray(layers[last]["bias"])
  if kernel.shape[-1] != 2 * action_size:
    raise ValueError(f"the policy's last layer {last!r} has {kernel.shape[-1]} outputs; a tanh-normal "
                     f"head over {action_size} actions has {2 * action_size}")
  if not std > policy_io.TANH_NORMAL_MIN_STD:
    raise ValueError(f"std must be > {policy_io.TANH_NORMAL_MIN_STD}, got {std}")
  kernel, bias = kernel.copy(), bias.copy()
  kernel[..., action_size:] = 0.0
  bias[action_size:] = np.log(np.expm1(std - policy_io.TANH_NORMAL_MIN_STD))  # softplus^-1
  layers = {**layers, last: {**layers[last], "kernel": jnp.asarray(kernel), "bias": jnp.asarray(bias)}}
  return norm, {**pol, "params": layers}, value


def _strong(tree):
  """``tree`` with weakly typed arrays made strongly typed (same dtype). A
  leaf that an env or wrapper computes from a Python scalar can come out
  of the epoch weakly typed when it went in strong (or the reverse), and
  the next call would compile the epoch again (as Brax's ppo.train also
  guards against); every epoch's input passes through here."""
  def leaf(x):
    return x.astype(x.dtype) if getattr(x, "weak_type", False) else x
  return jax.tree.map(leaf, tree)


def _train_part(state) -> dict:
  return {"optimizer_state": state.optimizer_state, "params": state.params,
          "normalizer_params": state.normalizer_params}


class CheckpointFormatError(ValueError):
  """A checkpoint whose training state is in a format this version does not read."""


def state_saved(folder) -> bool:
  """Whether a checkpoint folder holds a training state that orbax has
  finalised (written whole and moved into place)."""
  import orbax.checkpoint as ocp  # pylint: disable=import-outside-toplevel
  path = pathlib.Path(folder) / STATE_DIR
  return path.is_dir() and ocp.step.is_path_finalized(path)


def _checkpointer(items=(TRAIN_ITEM, ENVS_ITEM)):
  """An orbax checkpointer of a composite of ``items`` (PyTree items) that
  this process alone reads and writes (compat item 4)."""
  import orbax.checkpoint as ocp  # pylint: disable=import-outside-toplevel
  opts = compat.process_local_orbax_options()
  handler = ocp.CompositeCheckpointHandler(
      composite_options=ocp.CompositeOptions(multiprocessing_options=opts),
      **{name: ocp.PyTreeCheckpointHandler(multiprocessing_options=opts) for name in items})
  return ocp.Checkpointer(handler, multiprocessing_options=opts)


def _names(path) -> tuple[str, ...]:
  """A tree path as names: field, key or index of each level."""
  out = []
  for k in path:
    for attr in ("name", "key", "idx"):  # GetAttrKey, DictKey / FlattenedIndexKey, SequenceKey
      if hasattr(k, attr):
        out.append(str(getattr(k, attr)))
        break
    else:
      out.append(str(k))
  return tuple(out)


def _flat(tree) -> dict[tuple[str, ...], Any]:
  """The leaves of ``tree`` by the names of their paths."""
  flat = {_names(path): leaf for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]}
  if len(flat) != len(jax.tree.leaves(tree)):
    raise ValueError("two leaves of the training state have the same path names")
  return flat


def _nested(flat: dict[tuple[str, ...], Any]) -> dict:
  """Nested dicts with ``flat``'s leaves (names -> leaf) at their names."""
  out: dict = {}
  for names, leaf in flat.items():
    level = out
    for n in names[:-1]:
      level = level.setdefault(n, {})
    level[names[-1]] = leaf
  return out


def write_state(path: pathlib.Path, items: dict[str, Any]) -> None:
  """Writes ``items`` (name -> tree) as one orbax checkpoint at ``path``:
  each tree as nested dicts of host arrays, keyed by its path names. Arrays
  of size 0 are left out (orbax refuses them; :func:`read_state` makes them
  from the template)."""
  import orbax.checkpoint as ocp  # pylint: disable=import-outside-toplevel
  path = pathlib.Path(path).absolute()
  trees = {name: _nested({k: np.asarray(jax.device_get(v)) for k, v in _flat(tree).items() if np.size(v)})
           for name, tree in items.items()}
  _checkpointer(trees).save(path, ocp.args.Composite(**{n: ocp.args.PyTreeSave(t) for n, t in trees.items()}),
                            force=True)


def read_arrays(path: pathlib.Path, item: str) -> dict[str, np.ndarray]:
  """Every array of item ``item`` of the training state at ``path``, by its
  path names joined with ``/``; a damaged or missing item is a ValueError
  naming it."""
  import orbax.checkpoint as ocp  # pylint: disable=import-outside-toplevel
  path = pathlib.Path(path).absolute()
  try:
    ckpt = _checkpointer()
    saved = ckpt.metadata(path).item_metadata[item]
    saved = getattr(saved, "tree", saved)
    args = jax.tree.map(lambda _: ocp.RestoreArgs(restore_type=np.ndarray), saved)
    tree = ckpt.restore(path, ocp.args.Composite(**{item: ocp.args.PyTreeRestore(restore_args=args)}))[item]
    return {"/".join(k): np.asarray(v) for k, v in _flat(tree).items()}
  except Exception as e:  # truncated, missing files, not an orbax checkpoint
    why = " ".join(str(e).split())  # one line: tensorstore's messages span several
    raise ValueError(f"{path / item}: unreadable training state ({type(e).__name__}: {why})") from None


def read_state(path: pathlib.Path, item: str, template):
  """Item ``item`` of the training state at ``path`` in ``template``'s
  structure and dtypes; one for another structure or other shapes (another
  network, observation size, number of envs or devices) is a ValueError
  naming the entry."""
  want = {"/".join(k): v for k, v in _flat(template).items()}
  got = read_arrays(path, item)
  where = pathlib.Path(path).absolute() / item
  saved = {name for name, w in want.items() if math.prod(w.shape)}  # write_state leaves out size 0
  if set(got) != saved:
    differ = sorted(set(got) ^ saved)
    raise ValueError(f"{where}: saved for another training setup (entries differ: {differ[:3]})")
  for name in saved:
    if tuple(got[name].shape) != tuple(want[name].shape):
      raise ValueError(f"{where}: {name} has shape {got[name].shape}, this run needs {tuple(want[name].shape)}")
  return jax.tree_util.tree_unflatten(
      jax.tree_util.tree_structure(template),
      [got[name].astype(w.dtype) if name in saved else np.zeros(w.shape, w.dtype) for name, w in want.items()])
