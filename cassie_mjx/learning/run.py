"""Training runs: YAML config -> PPO (``cassie_mjx.learning.ppo``) -> run directory.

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
:mod:`cassie_mjx.tools.train`; it runs a curriculum's stages through
:mod:`cassie_mjx.learning.curriculum`.
"""

from __future__ import annotations

import csv
import json
import pathlib
import shutil
import sys
import time

import jax
import numpy as np
import yaml

from cassie_mjx import compat, tasks
from cassie_mjx import config as cfgmod
from cassie_mjx.learning import checkpoints, curves, ppo
from cassie_mjx.learning import config as run_config
from cassie_mjx.sim import randomize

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
               time_budget: float | None = None, stop: run_config.StopConfig = run_config.StopConfig(),
               t0: float | None = None):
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
    :class:`cassie_mjx.learning.config.StopConfig`)."""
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


def check_multi_process(time_budget: float | None, stop: run_config.StopConfig | None) -> None:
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


def make_trainer(env, env_cfg, p: run_config.PPOConfig):
  """The PPO trainer of ``env`` as train.py runs it: ``p``'s networks and the
  domain randomisation of the task's own ``randomization`` section, or its
  low level's (dodge). The benchmark's ``--config`` rows use it too."""
  rand_cfg = getattr(env_cfg, "randomization", None)
  if rand_cfg is None and hasattr(env_cfg, "low_level"):
    rand_cfg = env_cfg.low_level.randomization
  rand_fn = randomize.make_randomization_fn(rand_cfg, env.mj_model) if rand_cfg is not None else None
  return ppo.PPO(env, p, checkpoints._network_factory(p), randomization_fn=rand_fn)


def train(cfg: run_config.TrainConfig, env_cfg, run_dir: pathlib.Path, resume: bool = False,
          time_budget: float | None = None, init_from: pathlib.Path | None = None):
  """Trains one run. ``resume``: continue from the run's newest checkpoint;
  ``init_from``: a checkpoint of another run to start from (warm start, used
  by curricula; ignored when resuming from a checkpoint of this run).

  Returns ``(make_policy, params, finished)``; ``finished`` is False when the
  time budget stopped the run (resume it later)."""
  t_start = time.time()
  p = cfg.ppo
  check_multi_process(time_budget, cfg.stop)
  env_cls, _ = tasks.get(cfg.task)
  env = env_cls(env_cfg)
  main_process = jax.process_index() == 0  # the one that writes the run directory
  if main_process:
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(cfgmod.to_dict(cfg), sort_keys=False))
    (run_dir / checkpoints.FINISHED).unlink(missing_ok=True)
  ckpt_dir = run_dir / "checkpoints"
  restore = checkpoints.latest_checkpoint(run_dir) if resume else None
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

  ckpt_config = checkpoints.checkpoint_config(env, p)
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
      if checkpoints.is_checkpoint(source):
        params = compat.load_ppo_params(source)
      else:  # a policy folder
        params = checkpoints.policy_warm_start(source, trainer.fresh_params(), p.obs_clip)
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
      state, metrics = trainer.epoch(state, step)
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
    out = checkpoints.export_policy(run_dir, params, env, cfg)
    print(f"policy exported to {out}")
    curves.plot_if_possible(run_dir)
    if reason is not None:
      (run_dir / checkpoints.FINISHED).write_text(json.dumps({"reason": reason, "step": logger.last}) + "\n")
  return trainer.make_policy, params, reason is not None
