"""Training runs: YAML config -> PPO (``cassie_mjx.ppo``) -> run directory.

A run directory holds::

    config.yaml          the resolved config (defaults filled in)
    checkpoints/NNNN/    one per epoch: Brax PPO parameters (orbax; what
                         Brax's loaders read) + training_state/ (orbax:
                         item train, the optimiser, parameters and
                         normaliser; item envs, every env's state and the
                         random keys)
    progress.csv         one row per epoch (steps, wall time, metrics)
    tb/                  TensorBoard events
    policy/              the final policy, exported (params + network config)
    curves.png           the learning curves, drawn at the end

``--resume RUN_DIR`` restores the newest complete checkpoint and trains for
the remaining steps in epochs of the same size: with both items of
``training_state/`` the run continues bit for bit as if it had not stopped
(on the CPU; a GPU may order its reductions differently); with the
``train`` item alone (say the ``envs`` item, large at GPU scale, was not
carried to another machine) the optimiser continues and the episodes start
afresh; from a checkpoint of Brax's own ``ppo.train`` (parameters only)
Adam starts afresh too.

``--init-from RUN_DIR_OR_CHECKPOINT_OR_POLICY`` starts a new run from another
run's parameters and normaliser (its newest complete checkpoint, or the
named checkpoint folder), with a fresh optimiser: fine-tuning with other
reward weights, say. The networks must be the same sizes. It also takes a
policy folder or a shipped policy's name (``--init-from
low_level_pendulum``): its policy network and observation normaliser, with
an untrained value network (a policy folder holds none;
:func:`policy_warm_start`).

``--time-budget SECONDS`` stops a run cleanly after the last checkpoint that
fits in the budget (and exports that policy): the way to use machines lent for
a fixed time. The budget counts from the start of the run; the next epoch is
estimated from the last one's time less its compilation
(``training/compile_s``), so the first epoch's compile does not stop a run
that has room for more. An interrupted run (crash, kill) loses at most one epoch.

The command with these flags (``train.py``, ``cassie-train``) is
:mod:`cassie_mjx.train`; it runs a curriculum's stages through
:mod:`cassie_mjx.curriculum`.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import pathlib
import shutil
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import yaml

from cassie_mjx import compat
from cassie_mjx import config as cfgmod
from cassie_mjx import curves, envs
from cassie_mjx import policy as policy_io
from cassie_mjx import ppo, randomize, shipped

DEFAULT_CONFIG = cfgmod.shipped_configs() / "quickstart_cpu.yaml"


@dataclasses.dataclass(frozen=True)
class PPOConfig:
  """PPO hyper-parameters (names and meanings as in ``brax...ppo.train``;
  ``cassie_mjx.ppo`` runs them)."""
  num_timesteps: int = 100_000  # env steps of the whole run
  num_envs: int = 32  # envs stepped in parallel
  episode_length: int = 300  # control steps at which an episode is cut
  num_evals: int = 5  # 1 + the number of epochs; a checkpoint and a progress row follow each epoch
  num_eval_envs: int = 32  # episodes of each of Brax's evaluations
  learning_rate: float = 3e-4  # Adam's
  entropy_cost: float = 1e-3  # weight of the entropy bonus
  discounting: float = 0.97  # discount factor gamma
  unroll_length: int = 20  # env steps of one unroll
  batch_size: int = 32  # unrolls a minibatch
  num_minibatches: int = 4  # minibatches a pass over the batch
  num_updates_per_batch: int = 4  # passes over each batch
  normalize_observations: bool = True  # running mean and std normalisation of the observation
  # False: a warm start's normaliser is held for the run (docs/training.md, "Starting from a clone (`distill`)").
  update_normalizer: bool = True
  # > 0: a warm start's action std (before the tanh) in every state; 0 = keep its (docs/training.md, "PPO").
  warm_start_std: float = 0.0
  obs_clip: float = 0.0  # > 0: the normalised observation is clipped to [-obs_clip, obs_clip] (0 = no clip)
  reward_scaling: float = 1.0  # factor on the reward in the loss
  clipping_epsilon: float = 0.2  # PPO's clip of the probability ratio
  gae_lambda: float = 0.95  # GAE's lambda
  max_grad_norm: float = 1.0  # global-norm clip of the gradient
  init_noise_std: float = 1.0  # the policy's initial action std (before tanh)
  keep_checkpoints: int = 3  # newest checkpoints kept in the run directory
  # Also checkpoint every env's state, for a bit-for-bit resume (docs/reliability.md, "Checkpoints and crash-resume").
  save_env_state: bool = True
  # True: an ended episode restarts from the task's reset (a new key); False: Brax's replay of the env's first start.
  fresh_resets: bool = False
  policy_hidden: tuple[int, ...] = (256, 256, 128)  # hidden layer sizes of the policy network
  value_hidden: tuple[int, ...] = (256, 256, 256)  # hidden layer sizes of the value network
  max_devices_per_host: int = 0  # 0 = all local devices
  seed: int = 0  # the run's random seed
  run_evals: bool = True  # False: no evaluation rollouts; the training episodes' metrics are logged (episode/...)
  eval_episode_length: int = 0  # > 0: steps of each evaluation rollout instead of episode_length
  compile_eval_early: bool = True  # the evaluator compiles in a background thread from the start (docs/performance.md)

  @property
  def evaluation_length(self) -> int:
    """Steps of each of Brax's evaluation rollouts: ``eval_episode_length``,
    or ``episode_length`` where that is 0."""
    return self.eval_episode_length or self.episode_length

  def __post_init__(self):
    for name in ("num_timesteps", "num_envs", "episode_length", "num_evals", "num_eval_envs",
                 "unroll_length", "batch_size", "num_minibatches", "num_updates_per_batch"):
      if getattr(self, name) < 1:
        raise ValueError(f"ppo.{name} must be >= 1, got {getattr(self, name)}")
    if not 0 <= self.eval_episode_length <= self.episode_length:
      raise ValueError(f"ppo.eval_episode_length must be in [0, ppo.episode_length = {self.episode_length}] "
                       f"(0 = episode_length), got {self.eval_episode_length}")
    if not self.learning_rate > 0:
      raise ValueError(f"ppo.learning_rate must be > 0, got {self.learning_rate}")
    if not 0 < self.discounting <= 1:
      raise ValueError(f"ppo.discounting must be in (0, 1], got {self.discounting}")
    if (self.batch_size * self.num_minibatches) % self.num_envs:
      raise ValueError(f"ppo.batch_size x ppo.num_minibatches ({self.batch_size * self.num_minibatches}) "
                       f"must be a multiple of ppo.num_envs ({self.num_envs})")
    if not self.init_noise_std > 0:
      raise ValueError(f"ppo.init_noise_std must be > 0, got {self.init_noise_std}")
    if self.warm_start_std != 0 and not 0.01 <= self.warm_start_std <= 10:
      raise ValueError(f"ppo.warm_start_std must be 0 (keep the warm start's std) or in [0.01, 10], "
                       f"got {self.warm_start_std}")
    if self.obs_clip < 0:
      raise ValueError(f"ppo.obs_clip must be >= 0 (0 = no clip), got {self.obs_clip}")
    if self.keep_checkpoints < 1:
      raise ValueError(f"ppo.keep_checkpoints must be >= 1, got {self.keep_checkpoints}")
    if self.max_devices_per_host < 0:
      raise ValueError("ppo.max_devices_per_host must be >= 0 (0 = all local devices)")


@dataclasses.dataclass(frozen=True)
class StopConfig:
  """Ends a run early, after the first checkpoint at which an episode metric reaches ``at_least``
  (docs/training.md, "Curricula")."""
  metric: str = ""  # eval/episode_<metric> (episode/<metric> with run_evals: false); "" = never stop early
  at_least: float = 1.0  # the metric's value that stops the run
  # With run_evals: false, a deterministic evaluation of the nominated checkpoint must reach at_least too.
  confirm: bool = True

  @property
  def confirms(self) -> bool:
    """Whether a stop nominated by the training episodes waits for an
    evaluation (a metric to stop on, and ``confirm``)."""
    return bool(self.metric and self.confirm)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  """A run config (train.py's YAML)."""
  task: str  # the task's name in cassie_mjx.envs.TASKS (pd_stand, low_level, dodge)
  env: dict[str, Any] = dataclasses.field(default_factory=dict)  # the task's config, checked against its dataclass
  ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)  # PPO's hyper-parameters
  stop: StopConfig = dataclasses.field(default_factory=StopConfig)  # when the run may end early
  run_name: str = ""  # runs/<run_name>-<time> ("" = the config file's stem)

  def __post_init__(self):
    envs.get(self.task)  # unknown task -> error naming the choices


def resolve(data: dict) -> tuple[TrainConfig, Any]:
  """Validates a raw config mapping (including that its envs split over the
  devices training will use); returns (TrainConfig, task config)."""
  cfg = cfgmod.from_dict(TrainConfig, data)
  _, env_cfg_cls = envs.get(cfg.task)
  env_cfg = cfgmod.from_dict(env_cfg_cls, cfg.env, path="env")
  cfg = dataclasses.replace(cfg, env=cfgmod.to_dict(env_cfg))
  ppo.devices_used(cfg.ppo)
  return cfg, env_cfg


def latest_checkpoint(run_dir: pathlib.Path) -> pathlib.Path | None:
  """Newest *complete* checkpoint: Brax's parameters finalised by orbax, the
  network config and, once any checkpoint of the run holds a finalised
  training state (``ppo.STATE_DIR``, written last), that too -- so a run
  killed between writing a checkpoint's parameters and its training state
  resumes exactly from the one before. (Checkpoints of Brax's own
  ``ppo.train`` hold parameters only.)"""
  import orbax.checkpoint as ocp  # pylint: disable=import-outside-toplevel
  root = pathlib.Path(run_dir) / "checkpoints"
  if not root.is_dir():
    return None
  done = [p for p in root.iterdir() if p.is_dir() and p.name.isdigit() and is_checkpoint(p)
          and ocp.step.is_path_finalized(p)]
  whole = [p for p in done if ppo.state_saved(p)]
  done = whole or done
  return max(done, key=lambda p: int(p.name)) if done else None


def init_checkpoint(path) -> pathlib.Path:
  """The folder ``--init-from`` names: a checkpoint folder itself, a run
  directory's newest complete checkpoint, or a policy folder (a path or a
  shipped policy's name: ``cassie_mjx.policy.folder``)."""
  name = str(path)
  path = shipped.folder(name) if shipped.is_shipped(name) else pathlib.Path(name)
  if is_checkpoint(path):
    return path
  found = latest_checkpoint(path) if path.is_dir() else None
  if found is None and (path / "network.json").is_file():
    return path
  if found is None:
    raise cfgmod.ConfigError(f"--init-from {name}: neither a checkpoint folder (ppo_network_config.json), "
                             "a run directory with a complete checkpoint, a policy folder (network.json) "
                             f"nor a shipped policy ({', '.join(shipped.names())})")
  return found


# A policy folder stores its normaliser's mean and std, not how many
# observations they summarise; a warm start from one counts them as this
# many, so that ppo.update_normalizer moves them as it would a long run's.
WARM_START_COUNT = 10**8


def policy_warm_start(folder, fresh, obs_clip: float = 0.0):
  """(normaliser, policy, value) as Brax's checkpoints hold them, from a
  policy folder: its normaliser (counted as :data:`WARM_START_COUNT`
  observations) and policy network, and ``fresh``'s value network (the
  ``(normaliser, policy, value)`` of a fresh start: a policy folder holds
  no value network). ``obs_clip``: the run's ``ppo.obs_clip``, which must
  be the policy's. Raises ValueError naming what does not fit."""
  spec, bundle = policy_io.load(folder)
  if (spec.kind, spec.output, spec.activation) != ("mlp", "tanh_normal", "swish"):
    raise ValueError(f"{folder}: a warm start needs a Brax PPO policy (an mlp with tanh_normal output and "
                     f"swish activation), this one is {spec.kind}, {spec.output}, {spec.activation}")
  if spec.obs_clip != float(obs_clip):
    raise ValueError(f"{folder}: the policy clips normalised observations at {spec.obs_clip:g}, "
                     f"ppo.obs_clip is {float(obs_clip):g} (set ppo.obs_clip={spec.obs_clip:g})")
  norm, _, value = fresh
  dtype = jnp.asarray(norm.mean).dtype
  mean = jnp.asarray(bundle["normalizer"]["mean"], dtype)
  std = jnp.asarray(bundle["normalizer"]["std"], dtype)
  if mean.shape != jnp.shape(norm.mean):
    raise ValueError(f"{folder}: the policy observes {mean.shape[-1]} numbers, this run's env "
                     f"{jnp.shape(norm.mean)[-1]}")
  count = (type(norm.count)(hi=0, lo=WARM_START_COUNT) if hasattr(norm.count, "hi")
           else jnp.asarray(WARM_START_COUNT, jnp.asarray(norm.count).dtype))
  norm = norm.replace(count=count, mean=mean, std=std, summed_variance=jnp.square(std) * WARM_START_COUNT)
  return norm, {"params": jax.tree.map(jnp.asarray, bundle["params"])}, value


def checkpoint_config(env, ppo_cfg: PPOConfig):
  """The network config Brax's checkpoints store beside the parameters
  (what ``--init-from`` and the policy loaders read)."""
  from brax.training.agents.ppo import checkpoint as ppo_ckpt
  return ppo_ckpt.network_config(observation_size=env.observation_size, action_size=env.action_size,
                                 normalize_observations=ppo_cfg.normalize_observations,
                                 network_factory=_network_factory(ppo_cfg))


def _network_factory(ppo_cfg: PPOConfig):
  from brax.training.agents.ppo import networks as ppo_networks
  make = functools.partial(ppo_networks.make_ppo_networks,
                           policy_hidden_layer_sizes=tuple(ppo_cfg.policy_hidden),
                           value_hidden_layer_sizes=tuple(ppo_cfg.value_hidden),
                           init_noise_std=ppo_cfg.init_noise_std)
  if not ppo_cfg.obs_clip:
    return make
  clip = float(ppo_cfg.obs_clip)

  def factory(observation_size, action_size, preprocess_observations_fn=lambda x, _: x, **kwargs):
    # Brax passes its normaliser here; the clip follows it (cassie_mjx.policy
    # applies the same clip to an exported policy: PolicySpec.obs_clip).
    def preprocess(obs, params):
      return jnp.clip(preprocess_observations_fn(obs, params), -clip, clip)
    return make(observation_size, action_size, preprocess_observations_fn=preprocess, **kwargs)

  return factory


class EarlyStop(Exception):
  """Raised by the logger (after a checkpoint) to end a run early."""


class BudgetReached(EarlyStop):
  """The next epoch would not fit the time budget."""


class TargetReached(EarlyStop):
  """The run's ``stop`` metric reached its threshold."""


def metric_entry(scalars: dict, name: str) -> tuple[str, float] | None:
  """(column, value) of an episode metric: the evaluation's if the row has
  one, else the training episodes'."""
  for key in (f"eval/episode_{name}", f"episode/{name}"):
    if key in scalars:
      return key, float(scalars[key])
  return None


class _Logger:
  def __init__(self, run_dir: pathlib.Path, total: int, start_step: int,
               time_budget: float | None = None, stop: StopConfig = StopConfig(), t0: float | None = None):
    self.csv_path = run_dir / "progress.csv"
    self.t0 = time.time() if t0 is None else t0  # the time budget counts from here
    self.time_budget = time_budget
    self.stop = stop
    self.t_last = self.t0
    self.last_epoch = 0.0
    self.start_step = start_step
    self.rows = []
    if self.csv_path.exists():
      with open(self.csv_path, newline="") as f:
        # Rows past the checkpoint resumed from belong to epochs that will
        # run again (a run killed between logging and checkpointing).
        rows = list(csv.DictReader(f))
      self.rows = [r for r in rows if int(float(r["step"])) <= start_step]
      if len(self.rows) < len(rows):
        self._write_csv()
    # run_wall_s: seconds of the whole run, its commands summed (a resumed run goes on from its last row's).
    last = self.rows[-1] if self.rows else {}
    self.run_offset = float(last.get("run_wall_s") or last.get("wall_s") or 0.0)
    try:
      from tensorboardX import SummaryWriter
      self.tb = SummaryWriter(str(run_dir / "tb"))
    except Exception:  # pragma: no cover - tensorboardX missing
      self.tb = None
    from tqdm import tqdm
    self.bar = tqdm(total=total, initial=start_step, unit="step", unit_scale=True, dynamic_ncols=True,
                    desc="train")
    self.last = start_step

  def begin_epochs(self) -> None:
    """The epochs start now: the set-up before (envs, first reset, restore)
    does not count into the first epoch's time, from which a time budget
    estimates the next."""
    self.t_last = time.time()

  def __call__(self, step: int, metrics: dict) -> None:
    """One progress row: ``step`` counts from the start of the run (a
    resumed run goes on from its checkpoint's step)."""
    scalars = {k: float(v) for k, v in metrics.items() if np.ndim(v) == 0}
    step = int(step)
    wall = time.time() - self.t0
    self.rows.append({"step": step, "wall_s": round(wall, 2), "run_wall_s": round(self.run_offset + wall, 2),
                      **scalars})
    self._write_csv()
    if self.tb is not None:
      for k, v in scalars.items():
        self.tb.add_scalar(k, v, step)
      self.tb.flush()
    sps = (step - self.start_step) / max(wall, 1e-9)
    post = {"sps": f"{sps:,.0f}"}
    for label, keys in (("reward", ("eval/episode_reward", "episode/sum_reward")),
                        ("dodged", ("eval/episode_dodged", "episode/dodged"))):
      val = next((scalars[k] for k in keys if k in scalars), None)
      if val is not None:
        post[label] = f"{val:.3g}"
    self.bar.set_postfix(post)
    self.bar.update(max(0, step - self.last))
    now = time.time()
    if step > self.last:  # the next epoch's estimate: this one's time without its compilation
      self.last_epoch = now - self.t_last - scalars.get("training/compile_s", 0.0)
    self.t_last = now
    self.last = step
    if step <= self.start_step:
      return
    if self.stop.metric:
      found = metric_entry(scalars, self.stop.metric)
      if found is not None and found[1] >= self.stop.at_least:
        raise TargetReached(f"{found[0]} = {found[1]:.3f} >= {self.stop.at_least} at {step} steps")
    if self.time_budget is not None and now - self.t0 + 1.1 * self.last_epoch > self.time_budget:
      raise BudgetReached(f"time budget of {self.time_budget:.0f} s reached at {step} steps")

  def needs_confirmation(self, step: int, metrics: dict) -> bool:
    """Whether this epoch's row would stop the run on the training episodes
    alone while ``stop.confirm`` asks for an evaluation first (see
    :class:`StopConfig`)."""
    if not self.stop.confirms or int(step) <= self.start_step:
      return False
    found = metric_entry({k: v for k, v in metrics.items() if np.ndim(v) == 0}, self.stop.metric)
    return found is not None and not found[0].startswith("eval/") and found[1] >= self.stop.at_least

  def _write_csv(self) -> None:
    """Rewrites progress.csv atomically (columns: the union of all rows')."""
    keys = sorted({k for r in self.rows for k in r} - {"step", "wall_s", "run_wall_s"})
    tmp = self.csv_path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
      w = csv.DictWriter(f, fieldnames=["step", "wall_s", "run_wall_s"] + keys)
      w.writeheader()
      w.writerows(self.rows)
    tmp.replace(self.csv_path)

  def close(self):
    self.bar.close()
    if self.tb is not None:
      self.tb.close()


TASK_FILE = "task.yaml"


def export_policy(run_dir: pathlib.Path, params, env, cfg: TrainConfig) -> pathlib.Path:
  """Writes the final policy as a ``cassie_mjx.policy`` folder
  (``run_dir/policy``), with the task and env config it was trained on
  (``task.yaml``: what its actions mean)."""
  spec, bundle = policy_io.from_brax(params, env.observation_size, env.action_size,
                                     cfg.ppo.policy_hidden, obs_clip=cfg.ppo.obs_clip)
  out = policy_io.save(run_dir / "policy", spec, bundle)
  (out / TASK_FILE).write_text(yaml.safe_dump({"task": cfg.task, "env": cfg.env}, sort_keys=False))
  return out


def is_checkpoint(path) -> bool:
  """Whether ``path`` is one checkpoint folder of a run (RUN/checkpoints/STEP)."""
  return (pathlib.Path(path) / "ppo_network_config.json").is_file()


def export_checkpoint(checkpoint, out_dir) -> pathlib.Path:
  """The policy of one checkpoint of a run (``RUN/checkpoints/STEP``, not
  only the run's last one) as a policy folder ``out_dir/policy``, exactly as
  :func:`export_policy` writes it at the end of a run, with the run's task
  and env config from ``RUN/config.yaml``: ``eval.py`` and
  ``cassie_mjx.eval_low_level`` evaluate checkpoints through it."""
  checkpoint = pathlib.Path(checkpoint)
  if not is_checkpoint(checkpoint):
    raise FileNotFoundError(f"{checkpoint} is not a checkpoint folder (no ppo_network_config.json)")
  cfg_file = checkpoint.parent.parent / "config.yaml"
  if not cfg_file.is_file():
    raise FileNotFoundError(f"checkpoint {checkpoint}: its run's {cfg_file} is missing "
                            "(a checkpoint is read with the config of the run it belongs to)")
  cfg, env_cfg = resolve(cfgmod.load_yaml(cfg_file))
  env = envs.get(cfg.task)[0](env_cfg)
  return export_policy(pathlib.Path(out_dir), compat.load_ppo_params(checkpoint), env, cfg)


FINISHED = "finished.json"


def is_finished(run_dir: pathlib.Path) -> bool:
  """Whether a run ended for good (all steps, or its stop target reached)."""
  return (pathlib.Path(run_dir) / FINISHED).is_file()


def check_multi_process(time_budget: float | None, stop: StopConfig | None) -> None:
  """Several processes (multi-host): Brax calls the progress and checkpoint
  callbacks on process 0 only, so a stop that process 0 decides alone (the
  time budget, a success target) would leave the other processes waiting
  for it in the next epoch's collectives, forever. Refused up front."""
  n = jax.process_count()
  if n == 1:
    return
  if time_budget is not None:
    raise cfgmod.ConfigError(f"--time-budget needs a single process ({n} processes here): process 0 "
                             "alone would stop and the others would wait for it; end the run by "
                             "ppo.num_timesteps instead")
  if stop is not None and stop.metric:
    raise cfgmod.ConfigError(f"stop.metric ({stop.metric!r}) needs a single process ({n} processes "
                             "here): process 0 alone would stop and the others would wait for it; "
                             "remove the stop rule (stages then end at ppo.num_timesteps)")


def make_trainer(env, env_cfg, p: PPOConfig):
  """The PPO trainer of ``env`` as train.py runs it: ``p``'s networks and the
  domain randomisation of the task's own ``randomization`` section, or its
  low level's (dodge). The benchmark's ``--config`` rows use it too."""
  rand_cfg = getattr(env_cfg, "randomization", None)
  if rand_cfg is None and hasattr(env_cfg, "low_level"):
    rand_cfg = env_cfg.low_level.randomization
  rand_fn = randomize.make_randomization_fn(rand_cfg, env.mj_model) if rand_cfg is not None else None
  return ppo.PPO(env, p, _network_factory(p), randomization_fn=rand_fn)


def train(cfg: TrainConfig, env_cfg, run_dir: pathlib.Path, resume: bool = False,
          time_budget: float | None = None, init_from: pathlib.Path | None = None):
  """Trains one run. ``resume``: continue from the run's newest checkpoint;
  ``init_from``: a checkpoint of another run to start from (warm start, used
  by curricula; ignored when resuming from a checkpoint of this run).

  Returns ``(make_policy, params, finished)``; ``finished`` is False when the
  time budget stopped the run (resume it later)."""
  t_start = time.time()
  p = cfg.ppo
  check_multi_process(time_budget, cfg.stop)
  env_cls, _ = envs.get(cfg.task)
  env = env_cls(env_cfg)
  main_process = jax.process_index() == 0  # the one that writes the run directory
  if main_process:
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(cfgmod.to_dict(cfg), sort_keys=False))
    (run_dir / FINISHED).unlink(missing_ok=True)
  ckpt_dir = run_dir / "checkpoints"
  restore = latest_checkpoint(run_dir) if resume else None
  start = int(restore.name) if restore is not None else 0
  remaining = max(p.num_timesteps - start, 1)
  if resume and restore is None:
    print(f"no complete checkpoint in {run_dir}; starting from scratch", file=sys.stderr)
  elif restore is not None:
    print(f"resuming from {restore} ({start} steps done, {remaining} to go)")
  if jax.process_count() > 1:  # every process must continue from the same checkpoint
    from jax.experimental import multihost_utils
    multihost_utils.assert_equal(
        np.asarray(start, np.int64),
        f"processes found different checkpoints in {run_dir} (this one: step {start}); "
        "a multi-host --resume needs the run directory on a filesystem that every host sees")
  source = restore
  if source is None and init_from is not None:
    source = pathlib.Path(init_from)
    print(f"warm start from {source}")

  ckpt_config = checkpoint_config(env, p)
  trainer = make_trainer(env, env_cfg, p)
  if restore is not None:
    try:
      state, held = trainer.restore(restore)
    except ppo.CheckpointFormatError as e:
      raise cfgmod.ConfigError(f"--resume {run_dir}: {e}") from None
    except ValueError as e:
      raise cfgmod.ConfigError(f"--resume {run_dir}: {e} (resume with the run's own ppo settings)") from None
    if held != "exact":
      print(f"{restore} holds no complete training state ({held} restored): the episodes"
            + (" and the optimiser" if held == "parameters" else "") + " start afresh")
  elif source is not None:
    try:
      if is_checkpoint(source):
        params = compat.load_ppo_params(source)
      else:  # a policy folder
        params = policy_warm_start(source, trainer.fresh_params(), p.obs_clip)
      if p.warm_start_std > 0:
        params = ppo.with_constant_std(params, p.warm_start_std, env.action_size)
        print(f"warm start's action std set to {p.warm_start_std} (ppo.warm_start_std)")
      state = trainer.init(params)
    except ValueError as e:
      raise cfgmod.ConfigError(f"warm start from {source}: {e} (a warm start needs the same task "
                               "observation and the same ppo.policy_hidden and ppo.value_hidden)") from None
  else:
    state = trainer.init()
  logger = _Logger(run_dir, p.num_timesteps, start, time_budget, cfg.stop, t0=t_start) if main_process else None

  def checkpoint(step, state):
    """Brax-format parameters (orbax, atomic), then the whole training
    state in the same folder (ppo.PPO.save_state: orbax, atomic), then the
    oldest beyond keep_checkpoints go."""
    params = trainer.params(state)
    if main_process:
      compat.save_ppo_checkpoint(str(ckpt_dir), step, params, ckpt_config)
      done = sorted((d for d in ckpt_dir.iterdir() if d.is_dir() and d.name.isdigit()),
                    key=lambda d: int(d.name))
      trainer.save_state(next(d for d in done if int(d.name) == step), state)  # Brax zero-pads the name
      for old in done[:-p.keep_checkpoints]:
        shutil.rmtree(old, ignore_errors=True)
    return params

  if main_process and p.compile_eval_early and (p.run_evals or cfg.stop.confirms):
    trainer.compile_evaluation_ahead(trainer.params(state))
  step = start
  reason = None
  try:
    if p.run_evals and start == 0 and p.num_evals > 1 and main_process:
      logger(0, trainer.evaluate(trainer.params(state), 0))
    if logger is not None:
      logger.begin_epochs()
    while step < p.num_timesteps:
      state, metrics = trainer.epoch(state)
      step += trainer.steps_per_epoch
      params = checkpoint(step, state)
      if main_process and (p.run_evals or logger.needs_confirmation(step, metrics)):
        metrics.update(trainer.evaluate(params, step))
      if logger is not None:
        logger(step, metrics)
    trainer.check_replicated(state)
    reason = "all steps trained"
  except EarlyStop as e:
    print(f"\n{e}; exporting the last checkpoint")
    reason = None if isinstance(e, BudgetReached) else str(e)
  finally:
    if logger is not None:
      logger.close()
  params = trainer.params(state)
  if main_process:
    out = export_policy(run_dir, params, env, cfg)
    print(f"policy exported to {out}")
    curves.plot_if_possible(run_dir)
    if reason is not None:
      (run_dir / FINISHED).write_text(json.dumps({"reason": reason, "step": logger.last}) + "\n")
  return trainer.make_policy, params, reason is not None
