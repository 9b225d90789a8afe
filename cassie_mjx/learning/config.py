"""A training run's config: train.py's YAML as dataclasses.

:class:`TrainConfig` is one run (the task, its env config, PPO's
hyper-parameters, when it may stop early); :func:`resolve` checks a raw
mapping and returns it with the task's config dataclass. The run itself is
:mod:`cassie_mjx.learning.run`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from cassie_mjx import config as cfgmod
from cassie_mjx import tasks
from cassie_mjx.learning import ppo

DEFAULT_CONFIG = cfgmod.shipped_configs() / "quickstart_cpu.yaml"


@dataclasses.dataclass(frozen=True)
class PPOConfig:
  """PPO hyper-parameters (names and meanings as in ``brax...ppo.train``;
  ``cassie_mjx.learning.ppo`` runs them)."""
  num_timesteps: int = 100_000  # env steps of the whole run
  num_envs: int = 32  # envs stepped in parallel
  episode_length: int = 300  # control steps at which an episode is cut
  num_evals: int = 5  # 1 + the number of epochs; a checkpoint and a progress row follow each epoch
  num_eval_envs: int = 32  # episodes of each of Brax's evaluations
  learning_rate: float = 3e-4  # Adam's
  entropy_cost: float = 1e-3  # weight of the entropy bonus (at the run's start, with entropy_cost_end)
  # A number: the entropy bonus's weight falls linearly from entropy_cost to this over num_timesteps (null: constant).
  entropy_cost_end: float | None = None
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

  def entropy_cost_at(self, step: int) -> float:
    """The entropy bonus's weight for an epoch that starts at env step ``step``."""
    if self.entropy_cost_end is None:
      return self.entropy_cost
    frac = min(max(step / self.num_timesteps, 0.0), 1.0)
    return self.entropy_cost + (self.entropy_cost_end - self.entropy_cost) * frac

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
    if not self.entropy_cost >= 0 or (self.entropy_cost_end is not None and not self.entropy_cost_end >= 0):
      raise ValueError(f"ppo.entropy_cost and ppo.entropy_cost_end must be >= 0, got {self.entropy_cost}, "
                       f"{self.entropy_cost_end}")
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
  task: str  # the task's name in cassie_mjx.tasks.TASKS (pd_stand, low_level, dodge)
  env: dict[str, Any] = dataclasses.field(default_factory=dict)  # the task's config, checked against its dataclass
  ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)  # PPO's hyper-parameters
  stop: StopConfig = dataclasses.field(default_factory=StopConfig)  # when the run may end early
  run_name: str = ""  # runs/<run_name>-<time> ("" = the config file's stem)

  def __post_init__(self):
    tasks.get(self.task)  # unknown task -> error naming the choices


def resolve(data: dict) -> tuple[TrainConfig, Any]:
  """Validates a raw config mapping (including that its envs split over the
  devices training will use); returns (TrainConfig, task config)."""
  cfg = cfgmod.from_dict(TrainConfig, data)
  env_cfg = tasks.env_config(cfg.task, cfg.env)
  cfg = dataclasses.replace(cfg, env=cfgmod.to_dict(env_cfg))
  ppo.devices_used(cfg.ppo)
  return cfg, env_cfg
