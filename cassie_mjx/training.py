"""Training runs: YAML config -> Brax PPO -> run directory.

A run directory holds::

    config.yaml          the resolved config (defaults filled in)
    checkpoints/NNNN/    Brax PPO checkpoints (orbax; one per evaluation)
    progress.csv         one row per evaluation (steps, wall time, metrics)
    tb/                  TensorBoard events
    policy/              the final policy, exported (params + network config)

``--resume RUN_DIR`` restores the newest complete checkpoint (normaliser,
policy and value parameters) and trains for the remaining steps. The
optimiser state is not part of Brax's checkpoint and restarts (Adam's moments
re-estimate within a few updates).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime
import functools
import json
import pathlib
import shutil
import sys
import time
from typing import Any

import cassie_mjx  # noqa: F401  (XLA flags, compat)
import jax
import yaml

from cassie_mjx import config as cfgmod
from cassie_mjx import envs

DEFAULT_CONFIG = pathlib.Path(__file__).resolve().parent.parent / "configs" / "quickstart_cpu.yaml"


@dataclasses.dataclass(frozen=True)
class PPOConfig:
  """Brax PPO hyper-parameters (names as in ``brax...ppo.train``)."""
  num_timesteps: int = 100_000
  num_envs: int = 32
  episode_length: int = 300
  num_evals: int = 5
  num_eval_envs: int = 32
  learning_rate: float = 3e-4
  entropy_cost: float = 1e-3
  discounting: float = 0.97
  unroll_length: int = 20
  batch_size: int = 32
  num_minibatches: int = 4
  num_updates_per_batch: int = 4
  normalize_observations: bool = True
  reward_scaling: float = 1.0
  clipping_epsilon: float = 0.2
  gae_lambda: float = 0.95
  max_grad_norm: float = 1.0
  policy_hidden: tuple[int, ...] = (256, 256, 128)
  value_hidden: tuple[int, ...] = (256, 256, 256)
  max_devices_per_host: int = 0  # 0 = all local devices
  seed: int = 0

  def __post_init__(self):
    for name in ("num_timesteps", "num_envs", "episode_length", "num_evals", "num_eval_envs",
                 "unroll_length", "batch_size", "num_minibatches", "num_updates_per_batch"):
      if getattr(self, name) < 1:
        raise ValueError(f"ppo.{name} must be >= 1, got {getattr(self, name)}")
    if not self.learning_rate > 0:
      raise ValueError(f"ppo.learning_rate must be > 0, got {self.learning_rate}")
    if not 0 < self.discounting <= 1:
      raise ValueError(f"ppo.discounting must be in (0, 1], got {self.discounting}")
    if (self.batch_size * self.num_minibatches) % self.num_envs:
      raise ValueError(f"ppo.batch_size x ppo.num_minibatches ({self.batch_size * self.num_minibatches}) "
                       f"must be a multiple of ppo.num_envs ({self.num_envs})")
    if self.max_devices_per_host < 0:
      raise ValueError("ppo.max_devices_per_host must be >= 0 (0 = all local devices)")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  task: str
  env: dict[str, Any] = dataclasses.field(default_factory=dict)
  ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
  run_name: str = ""

  def __post_init__(self):
    envs.get(self.task)  # unknown task -> error naming the choices


def resolve(data: dict) -> tuple[TrainConfig, Any]:
  """Validates a raw config mapping; returns (TrainConfig, task config)."""
  cfg = cfgmod.from_dict(TrainConfig, data)
  _, env_cfg_cls = envs.get(cfg.task)
  env_cfg = cfgmod.from_dict(env_cfg_cls, cfg.env, path="env")
  cfg = dataclasses.replace(cfg, env=cfgmod.to_dict(env_cfg))
  return cfg, env_cfg


def latest_checkpoint(run_dir: pathlib.Path) -> pathlib.Path | None:
  """Newest *complete* checkpoint (orbax commit marker + network config)."""
  root = pathlib.Path(run_dir) / "checkpoints"
  if not root.is_dir():
    return None
  done = [p for p in root.iterdir() if p.is_dir() and p.name.isdigit()
          and (p / "ppo_network_config.json").exists()
          and ((p / "commit_success.txt").exists() or (p / "_CHECKPOINT_METADATA").exists())]
  return max(done, key=lambda p: int(p.name)) if done else None


def _network_factory(ppo_cfg: PPOConfig):
  from brax.training.agents.ppo import networks as ppo_networks
  return functools.partial(ppo_networks.make_ppo_networks,
                           policy_hidden_layer_sizes=tuple(ppo_cfg.policy_hidden),
                           value_hidden_layer_sizes=tuple(ppo_cfg.value_hidden))


class _Logger:
  def __init__(self, run_dir: pathlib.Path, total: int, start_step: int):
    self.csv_path = run_dir / "progress.csv"
    self.t0 = time.time()
    self.start_step = start_step
    self.rows_written = self.csv_path.exists()
    try:
      from tensorboardX import SummaryWriter
      self.tb = SummaryWriter(str(run_dir / "tb"))
    except Exception:  # pragma: no cover - tensorboardX missing
      self.tb = None
    from tqdm import tqdm
    self.bar = tqdm(total=total, initial=start_step, unit="step", unit_scale=True, dynamic_ncols=True,
                    desc="train")
    self.last = start_step

  def __call__(self, step: int, metrics: dict) -> None:
    step = int(step) + self.start_step
    scalars = {k: float(v) for k, v in metrics.items() if getattr(v, "ndim", 0) == 0}
    wall = time.time() - self.t0
    row = {"step": step, "wall_s": round(wall, 2), **scalars}
    header = ["step", "wall_s"] + sorted(scalars)
    new = not self.rows_written
    with open(self.csv_path, "a", newline="") as f:
      w = csv.DictWriter(f, fieldnames=header, extrasaction="ignore")
      if new:
        w.writeheader()
      w.writerow(row)
    self.rows_written = True
    if self.tb is not None:
      for k, v in scalars.items():
        self.tb.add_scalar(k, v, step)
      self.tb.flush()
    sps = (step - self.start_step) / max(wall, 1e-9)
    self.bar.set_postfix(reward=f"{scalars.get('eval/episode_reward', float('nan')):.1f}",
                         sps=f"{sps:,.0f}")
    self.bar.update(max(0, step - self.last))
    self.last = step

  def close(self):
    self.bar.close()
    if self.tb is not None:
      self.tb.close()


def export_policy(run_dir: pathlib.Path, params, env, ppo_cfg: PPOConfig) -> pathlib.Path:
  """Writes the final policy as a ``cassie_mjx.policy`` folder (``run_dir/policy``)."""
  from cassie_mjx import policy as policy_io
  spec, bundle = policy_io.from_brax(params, env.observation_size, env.action_size,
                                     ppo_cfg.policy_hidden)
  return policy_io.save(run_dir / "policy", spec, bundle)


def train(cfg: TrainConfig, env_cfg, run_dir: pathlib.Path, resume: bool = False):
  from brax.training.agents.ppo import train as ppo
  from cassie_mjx import randomize

  env_cls, _ = envs.get(cfg.task)
  env = env_cls(env_cfg)
  p = cfg.ppo
  run_dir.mkdir(parents=True, exist_ok=True)
  (run_dir / "config.yaml").write_text(yaml.safe_dump(cfgmod.to_dict(cfg), sort_keys=False))
  ckpt_dir = run_dir / "checkpoints"
  restore = latest_checkpoint(run_dir) if resume else None
  start = int(restore.name) if restore is not None else 0
  remaining = max(p.num_timesteps - start, 1)
  if resume and restore is None:
    print(f"no complete checkpoint in {run_dir}; starting from scratch", file=sys.stderr)
  elif restore is not None:
    print(f"resuming from {restore} ({start} steps done, {remaining} to go)")

  # Domain randomisation: the task's own section, or its low level's (dodge).
  rand_cfg = getattr(env_cfg, "randomization", None)
  if rand_cfg is None and hasattr(env_cfg, "low_level"):
    rand_cfg = env_cfg.low_level.randomization
  rand_fn = randomize.make_randomization_fn(rand_cfg, env.mj_model) if rand_cfg is not None else None
  logger = _Logger(run_dir, p.num_timesteps, start)

  # Brax numbers checkpoints by its own step count; offset them by the steps
  # already done so that resumed runs keep a monotonic history.
  from brax.training.agents.ppo import checkpoint as ppo_ckpt
  original_save = ppo_ckpt.save

  def save(path, step, params, config):
    return original_save(path, step + start, params, config)

  ppo.checkpoint.save = save
  try:
    make_policy, params, _ = ppo.train(
        environment=env, num_timesteps=remaining, num_envs=p.num_envs, episode_length=p.episode_length,
        num_evals=p.num_evals, num_eval_envs=p.num_eval_envs, learning_rate=p.learning_rate,
        entropy_cost=p.entropy_cost, discounting=p.discounting, unroll_length=p.unroll_length,
        batch_size=p.batch_size, num_minibatches=p.num_minibatches,
        num_updates_per_batch=p.num_updates_per_batch,
        normalize_observations=p.normalize_observations, reward_scaling=p.reward_scaling,
        clipping_epsilon=p.clipping_epsilon, gae_lambda=p.gae_lambda, max_grad_norm=p.max_grad_norm,
        network_factory=_network_factory(p), seed=p.seed + start,
        max_devices_per_host=p.max_devices_per_host or None,
        randomization_fn=rand_fn, progress_fn=logger,
        save_checkpoint_path=str(ckpt_dir), restore_checkpoint_path=str(restore) if restore else None)
  finally:
    ppo.checkpoint.save = original_save
    logger.close()
  out = export_policy(run_dir, params, env, p)
  print(f"policy exported to {out}")
  return make_policy, params


def main(argv=None) -> None:
  ap = argparse.ArgumentParser(prog="train.py", description="Train a cassie-mjx policy with Brax PPO.")
  ap.add_argument("config", nargs="?", default=str(DEFAULT_CONFIG),
                  help=f"YAML config (default: {DEFAULT_CONFIG.relative_to(DEFAULT_CONFIG.parent.parent)})")
  ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                  help="override a config value, e.g. --set ppo.num_envs=64 (repeatable)")
  ap.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run from its last checkpoint")
  ap.add_argument("--run-dir", metavar="DIR", help="where to write the run (default runs/<name>-<time>)")
  args = ap.parse_args(argv)

  try:
    if args.resume:
      run_dir = pathlib.Path(args.resume)
      if not (run_dir / "config.yaml").is_file():
        raise cfgmod.ConfigError(f"--resume {run_dir}: not a run directory (no config.yaml)")
      data = cfgmod.load_yaml(run_dir / "config.yaml")
    else:
      data = cfgmod.load_yaml(args.config)
    data = cfgmod.apply_overrides(data, args.overrides)
    cfg, env_cfg = resolve(data)
  except cfgmod.ConfigError as e:
    ap.exit(2, f"train.py: error: {e}\n")
  if not args.resume:
    name = cfg.run_name or pathlib.Path(args.config).stem
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = pathlib.Path(args.run_dir) if args.run_dir else pathlib.Path("runs") / f"{name}-{stamp}"
  print(f"run directory: {run_dir}  (devices: {jax.devices()})")
  train(cfg, env_cfg, run_dir, resume=bool(args.resume))


if __name__ == "__main__":
  main()
