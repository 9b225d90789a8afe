"""The training command: ``train.py [CONFIG] [--set k=v] [--resume RUN_DIR]``
(installed as ``cassie-train`` too; ``python -m cassie_mjx.tools.train``).

CONFIG is a path or a shipped config's name: one training run
(:mod:`cassie_mjx.learning.run`, whose module doc describes the run directory,
``--resume``, ``--init-from`` and ``--time-budget``) or a curriculum of
runs (:mod:`cassie_mjx.learning.curriculum`). With no config it trains
``configs/quickstart_cpu.yaml`` (``run_config.DEFAULT_CONFIG``).
"""

from __future__ import annotations

import argparse
import datetime
import pathlib

import jax
import yaml

from cassie_mjx import cache, compat
from cassie_mjx import config as cfgmod
from cassie_mjx import policy as policy_io
from cassie_mjx.learning import checkpoints, curriculum
from cassie_mjx.learning import config as run_config
from cassie_mjx.learning import run as training_run


def cli() -> None:
  """``train.py`` and ``cassie-train``: the workarounds, the compilation cache, :func:`main`."""
  compat.install()  # before any jax computation (cassie_mjx/compat.py)
  cache.enable()  # compiled programs kept on disk for the next run (cassie_mjx/cache.py)
  main()


def _maybe_init_distributed() -> None:
  """Multi-host runs: ``jax.distributed.initialize`` when the coordinator is
  given in the environment (JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES,
  JAX_PROCESS_ID; see docs/performance.md). jax itself reads only the
  address, so the other two are passed on here; left unset, jax's cluster
  auto-detection (SLURM, Open MPI, ...) fills them in."""
  import os  # pylint: disable=import-outside-toplevel
  addr = os.environ.get("JAX_COORDINATOR_ADDRESS")
  if not addr:
    return
  ids = {}
  for name, arg in (("JAX_NUM_PROCESSES", "num_processes"), ("JAX_PROCESS_ID", "process_id")):
    v = os.environ.get(name)
    if v is not None:
      try:
        ids[arg] = int(v)
      except ValueError:
        raise cfgmod.ConfigError(f"{name} must be an integer, got {v!r}") from None
  jax.distributed.initialize(addr, **ids)


def main(argv=None) -> None:
  ap = argparse.ArgumentParser(prog="train.py", description="Train a cassie-mjx policy with Brax PPO.")
  ap.add_argument("config", nargs="?", default=str(run_config.DEFAULT_CONFIG),
                  help="YAML config: a path or a shipped config's name (default: quickstart_cpu)")
  ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                  help="override a config value, e.g. --set ppo.num_envs=64 (repeatable)")
  ap.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run from its last checkpoint")
  ap.add_argument("--run-dir", metavar="DIR", help="where to write the run (default runs/<name>-<time>)")
  ap.add_argument("--init-from", metavar="RUN_OR_POLICY",
                  help="start from another run's parameters and normaliser (fresh optimiser), or from a "
                       "policy folder or a shipped policy's name (e.g. low_level_pendulum; fresh value network)")
  ap.add_argument("--time-budget", type=float, metavar="SECONDS",
                  help="stop cleanly after the last checkpoint that fits in this wall time (then resume)")
  args = ap.parse_args(argv)
  try:
    _maybe_init_distributed()
  except cfgmod.ConfigError as e:
    ap.exit(2, f"train.py: error: {e}\n")

  if args.time_budget is not None and not args.time_budget > 0:
    ap.exit(2, f"train.py: error: --time-budget must be > 0 seconds, got {args.time_budget}\n")
  init_from = None
  if args.init_from:
    try:
      init_from = checkpoints.init_checkpoint(args.init_from)
    except cfgmod.ConfigError as e:
      ap.exit(2, f"train.py: error: {e}\n")
    if args.resume:
      ap.exit(2, "train.py: error: --init-from starts a new run; --resume continues one (use one of them)\n")
  stages = None
  try:
    if args.resume:
      run_dir = pathlib.Path(args.resume)
      if (run_dir / curriculum.CURRICULUM_FILE).is_file():
        stages = curriculum.load_stages(run_dir, args.overrides)
      elif not (run_dir / "config.yaml").is_file():
        raise cfgmod.ConfigError(f"--resume {run_dir}: not a run directory (no config.yaml)")
      else:
        data = cfgmod.apply_overrides(cfgmod.load_yaml(run_dir / "config.yaml"), args.overrides)
    else:
      args.config = str(cfgmod.config_file(args.config))  # a shipped config's name: its file
      data = cfgmod.load_yaml(args.config)
      if curriculum.is_curriculum(data):
        name, stages = curriculum.resolve(data, pathlib.Path(args.config).resolve().parent, args.overrides)
      else:
        data = cfgmod.apply_overrides(data, args.overrides)
        name = None
    if stages is None:
      cfg, env_cfg = run_config.resolve(data)
      if not args.resume:
        name = cfg.run_name or pathlib.Path(args.config).stem
      training_run.check_multi_process(args.time_budget, cfg.stop)
    elif jax.process_count() > 1:  # refuse before stage 1 trains, not when a later stage starts
      for st in stages:
        training_run.check_multi_process(args.time_budget, run_config.resolve(st["config"])[0].stop)
  except cfgmod.ConfigError as e:
    ap.exit(2, f"train.py: error: {e}\n")
  if init_from is not None and stages is not None:
    ap.exit(2, "train.py: error: --init-from takes a single-stage config (a curriculum warm-starts "
            "each stage from the one before, or from its clone:)\n")
  if init_from is not None and not checkpoints.is_checkpoint(init_from):
    task_file = init_from / policy_io.TASK_FILE
    init_task = (yaml.safe_load(task_file.read_text()) or {}).get("task") if task_file.is_file() else None
    if init_task is not None and init_task != cfg.task:
      ap.exit(2, f"train.py: error: --init-from {args.init_from}: a policy of task {init_task!r}; "
                 f"this config trains task {cfg.task!r}\n")
  if not args.resume:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = pathlib.Path(args.run_dir) if args.run_dir else pathlib.Path("runs") / f"{name}-{stamp}"
  print(f"run directory: {run_dir}  (devices: {jax.devices()})")
  try:
    if stages is not None:
      curriculum.run(run_dir, stages, resume=bool(args.resume), time_budget=args.time_budget)
    else:
      training_run.train(cfg, env_cfg, run_dir, resume=bool(args.resume), time_budget=args.time_budget,
                     init_from=init_from)
  except cfgmod.ConfigError as e:  # e.g. a checkpoint that does not fit the run's networks
    ap.exit(2, f"train.py: error: {e}\n")


if __name__ == "__main__":
  cli()
