"""Curricula: training stages in sequence, each warm-started from the last.

A curriculum file (``configs/dodge_report_curriculum.yaml``) lists stages; each stage is an
ordinary run config plus optional overrides and a stop rule::

    run_name: dodge_report_curriculum
    stages:
      - config: dodge_setup1.yaml          # relative to the curriculum file
        stop: {metric: dodged, at_least: 0.98}
      - config: dodge_setup2.yaml
        set: [ppo.num_timesteps=20_000_000]
        stop: {metric: dodged, at_least: 0.95}

``python train.py configs/dodge_report_curriculum.yaml`` validates every stage before
anything compiles, then trains stage 1, stage 2 from stage 1's last
checkpoint (normaliser, policy and value function), and so on. Each stage is
a normal run directory inside the curriculum's directory
(``1_dodge_setup1/``, ...); a stage ends at its step budget
(``ppo.num_timesteps``) or when its stop metric reaches the threshold.

``--resume DIR`` skips finished stages and continues the first unfinished one
from its newest checkpoint; the resolved stage configs are stored in
``DIR/curriculum.yaml``, so a resume does not depend on the original files.

A stage with ``clone:`` (dodging stages; beyond the report) starts instead
from a DAgger clone of the scripted π_H, made first into
``DIR/<stage>_clone/`` by :func:`cassie_mjx.learning.distill.distill` with the
options under ``clone:`` (:class:`cassie_mjx.learning.distill.Options`), so that PPO
fine-tunes a policy that already dodges (``configs/dodge_clone_curriculum.yaml``;
docs/training.md, "Starting from a clone (`distill`)"). A finished clone is kept across resumes.

Every invocation appends the seconds each stage's clone and training took
to ``DIR/timing.json`` (:func:`timing`), so the wall time of a curriculum
that ran over several commands adds up.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
from typing import Any

import jax
import yaml

from cassie_mjx import config as cfgmod
from cassie_mjx.learning import checkpoints, curves, distill
from cassie_mjx.learning import config as run_config
from cassie_mjx.learning import run as training_run

CURRICULUM_FILE = "curriculum.yaml"
TIMING_FILE = "timing.json"


@dataclasses.dataclass(frozen=True)
class Stage:
  """One stage of a curriculum (module docstring)."""
  config: str  # the stage's run config, a path (relative: to the curriculum file's folder)
  set: tuple[str, ...] = ()  # KEY=VALUE overrides of that config, as train.py's --set
  stop: run_config.StopConfig | None = None  # the stage's stop rule (None: its config's)
  name: str = ""  # its run directory inside the curriculum's ("" = <k>_<config stem>)
  clone: distill.Options | None = None  # warm start from a DAgger clone, not the previous stage


@dataclasses.dataclass(frozen=True)
class Curriculum:
  """A curriculum file."""
  stages: tuple[Stage, ...]  # trained in order, each from the one before
  run_name: str = "curriculum"  # the curriculum's run directory, runs/<run_name>-<time>

  def __post_init__(self):
    if not self.stages:
      raise ValueError("stages must list at least one stage")


def is_curriculum(data: dict) -> bool:
  return isinstance(data, dict) and "stages" in data


def resolve(data: dict, base_dir: pathlib.Path, overrides: list[str] = ()) -> tuple[str, list[dict]]:
  """Validates a curriculum mapping and every stage's run config.

  Returns ``(run_name, [{"name": ..., "config": resolved run config}, ...])``.
  Raises ``ConfigError`` naming the stage and the key."""
  cur = cfgmod.from_dict(Curriculum, data)
  stages = []
  for i, st in enumerate(cur.stages, 1):
    where = f"stages[{i - 1}]"
    path = pathlib.Path(st.config)
    if not path.is_absolute():
      path = base_dir / path
    try:
      raw = cfgmod.load_yaml(path)
      raw = cfgmod.apply_overrides(raw, list(st.set) + list(overrides))
      if st.stop is not None:
        raw["stop"] = cfgmod.to_dict(st.stop)
      cfg, _ = run_config.resolve(raw)
    except cfgmod.ConfigError as e:
      raise cfgmod.ConfigError(f"{where} ({st.config}): {e}") from None
    if st.clone is not None and cfg.task != "dodge":
      raise cfgmod.ConfigError(f"{where}.clone: a DAgger clone of the scripted π_H needs a dodging stage, "
                               f"got task {cfg.task!r}")
    name = st.name or f"{i}_{path.stem}"
    stages.append({"name": name, "config": cfgmod.to_dict(cfg)})
    if st.clone is not None:
      stages[-1]["clone"] = cfgmod.to_dict(st.clone)
  names = [s["name"] for s in stages]
  if len(set(names)) != len(names):
    raise cfgmod.ConfigError(f"stages: names must be unique, got {names}")
  return cur.run_name, stages


def run(run_dir: pathlib.Path, stages: list[dict], resume: bool = False,
        time_budget: float | None = None) -> bool:
  """Trains the stages in order (see the module docstring). Returns True when
  the last stage has finished, False when the time budget stopped it."""
  run_dir = pathlib.Path(run_dir)
  if jax.process_index() == 0:  # multi-host: process 0 writes the run directory
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / CURRICULUM_FILE).write_text(yaml.safe_dump({"stages": stages}, sort_keys=False))
  t0 = time.time()
  prev: pathlib.Path | None = None
  for i, st in enumerate(stages, 1):
    stage_dir = run_dir / st["name"]
    if checkpoints.is_finished(stage_dir):
      print(f"stage {i}/{len(stages)} {st['name']}: finished earlier")
      prev = stage_dir
      continue
    cfg, env_cfg = run_config.resolve(st["config"])
    if st.get("clone") is not None:
      if time_budget is not None and not _clone_fits(run_dir, st["name"], time_budget - (time.time() - t0)):
        print(f"stopped by the time budget before the clone of stage {st['name']}; continue with --resume {run_dir}")
        return False
      init = clone_stage(run_dir, st, cfg, env_cfg)
    else:
      init = checkpoints.latest_checkpoint(prev) if prev is not None else None
      if prev is not None and init is None:
        raise FileNotFoundError(f"stage {st['name']}: previous stage {prev} has no checkpoint to start from")
    budget = None if time_budget is None else max(time_budget - (time.time() - t0), 1.0)
    print(f"stage {i}/{len(stages)} {st['name']}" + (f" (from {init})" if init else ""))
    t_stage = time.time()
    _, _, finished = training_run.train(cfg, env_cfg, stage_dir, resume=resume or stage_dir.exists(),
                                    time_budget=budget, init_from=init)
    _log_time(run_dir, st["name"], "train", time.time() - t_stage)
    if jax.process_index() == 0:  # all stages so far on one step axis
      curves.plot_if_possible([run_dir / s["name"] for s in stages[:i]], run_dir / "curves.png")
    if not finished:
      print(f"stopped by the time budget in stage {st['name']}; continue with --resume {run_dir}")
      return False
    prev = stage_dir
  total = timing(run_dir)
  print(f"curriculum finished: final policy in {prev / 'policy'}; {total['total_s'] / 60:.1f} min in all "
        f"(clones {total['clone_s'] / 60:.1f}, training {total['train_s'] / 60:.1f}; {TIMING_FILE})")
  return True


def clone_stage(run_dir: pathlib.Path, stage: dict, cfg, env_cfg) -> pathlib.Path:
  """A ``clone:`` stage's warm start: the checkpoint of its DAgger clone in
  ``run_dir/<stage>_clone/``, made now unless a finished one (its
  ``distill.json``) is there from an earlier invocation."""
  out = pathlib.Path(run_dir) / f"{stage['name']}_clone"
  if jax.process_count() > 1:
    raise NotImplementedError(f"stage {stage['name']}: a clone stage runs in one process; make the clone "
                              "with python -m cassie_mjx.learning.distill and start the stage with --init-from")
  if not (out / "distill.json").is_file():
    import shutil  # pylint: disable=import-outside-toplevel
    shutil.rmtree(out, ignore_errors=True)  # a clone cut off half-way starts again
    print(f"stage {stage['name']}: DAgger clone of the scripted π_H into {out}")
    t = time.time()
    distill.distill(cfg, env_cfg, out, **stage["clone"])
    _log_time(run_dir, stage["name"], "clone", time.time() - t)
  init = checkpoints.latest_checkpoint(out)
  if init is None:
    raise FileNotFoundError(f"stage {stage['name']}: clone {out} has no checkpoint to start from")
  return init


def _clone_fits(run_dir: pathlib.Path, stage: str, seconds_left: float) -> bool:
  """Whether a stage's clone may start with ``seconds_left`` of the time
  budget: it is made already, or no clone of this run has been timed yet,
  or the longest one timed fits (a clone cannot stop half-way)."""
  if (pathlib.Path(run_dir) / f"{stage}_clone" / "distill.json").is_file():
    return True
  took = [r["seconds"] for r in _timing_rows(run_dir) if r["phase"] == "clone"]
  return not took or max(took) <= seconds_left


def _timing_rows(run_dir: pathlib.Path) -> list[dict]:
  """The rows of ``run_dir/timing.json`` (none before the first)."""
  path = pathlib.Path(run_dir) / TIMING_FILE
  return json.loads(path.read_text()) if path.is_file() else []


def _log_time(run_dir: pathlib.Path, stage: str, phase: str, seconds: float) -> None:
  if jax.process_index() != 0:
    return
  path = pathlib.Path(run_dir) / TIMING_FILE
  rows = _timing_rows(run_dir)
  rows.append({"stage": stage, "phase": phase, "seconds": round(seconds, 1), "device": str(jax.devices()[0]),
               "at": time.strftime("%Y-%m-%dT%H:%M:%S")})
  tmp = path.with_suffix(".tmp")
  tmp.write_text(json.dumps(rows, indent=1))
  tmp.replace(path)


def timing(run_dir: pathlib.Path) -> dict:
  """The wall time a curriculum run directory has taken so far, over all the
  invocations that trained it (``timing.json``): seconds per stage and phase
  (``clone``, ``train``; the training's include its compilation), and their
  sums."""
  out = {"stages": {}, "clone_s": 0.0, "train_s": 0.0}
  for r in _timing_rows(run_dir):
    per = out["stages"].setdefault(r["stage"], {"clone_s": 0.0, "train_s": 0.0})
    per[f"{r['phase']}_s"] += r["seconds"]
    out[f"{r['phase']}_s"] += r["seconds"]
  out["total_s"] = out["clone_s"] + out["train_s"]
  return out


def stage_dirs(run_dir: pathlib.Path) -> list[pathlib.Path]:
  """The stage run directories of a curriculum run directory, in order."""
  data = cfgmod.load_yaml(pathlib.Path(run_dir) / CURRICULUM_FILE)
  return [pathlib.Path(run_dir) / st["name"] for st in data["stages"]]


def load_stages(run_dir: pathlib.Path, overrides: list[str] = ()) -> list[dict[str, Any]]:
  """The resolved stages stored in a curriculum run directory (for --resume)."""
  data = cfgmod.load_yaml(pathlib.Path(run_dir) / CURRICULUM_FILE)
  out = []
  for st in data["stages"]:
    cfg, _ = run_config.resolve(cfgmod.apply_overrides(st["config"], list(overrides)))
    out.append({"name": st["name"], "config": cfgmod.to_dict(cfg)})
    if st.get("clone") is not None:
      out[-1]["clone"] = cfgmod.to_dict(cfgmod.from_dict(distill.Options, st["clone"],
                                                         path=f"{st['name']}.clone"))
  return out
