"""Curricula: training stages in sequence, each warm-started from the last.

A curriculum file (``configs/curriculum.yaml``) lists stages; each stage is an
ordinary run config plus optional overrides and a stop rule::

    run_name: curriculum
    stages:
      - config: dodge_setup1.yaml          # relative to the curriculum file
        stop: {metric: dodged, at_least: 0.98}
      - config: dodge_setup2.yaml
        set: [ppo.num_timesteps=20_000_000]
        stop: {metric: dodged, at_least: 0.95}

``python train.py configs/curriculum.yaml`` validates every stage before
anything compiles, then trains stage 1, stage 2 from stage 1's last
checkpoint (normaliser, policy and value function), and so on. Each stage is
a normal run directory inside the curriculum's directory
(``1_dodge_setup1/``, ...); a stage ends at its step budget
(``ppo.num_timesteps``) or when its stop metric reaches the threshold.

``--resume DIR`` skips finished stages and continues the first unfinished one
from its newest checkpoint; the resolved stage configs are stored in
``DIR/curriculum.yaml``, so a resume does not depend on the original files.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Any

import jax
import yaml

from cassie_mjx import config as cfgmod
from cassie_mjx import curves
from cassie_mjx import training

CURRICULUM_FILE = "curriculum.yaml"


@dataclasses.dataclass(frozen=True)
class Stage:
  config: str
  set: tuple[str, ...] = ()
  stop: training.StopConfig | None = None
  name: str = ""


@dataclasses.dataclass(frozen=True)
class Curriculum:
  stages: tuple[Stage, ...]
  run_name: str = "curriculum"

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
      cfg, _ = training.resolve(raw)
    except cfgmod.ConfigError as e:
      raise cfgmod.ConfigError(f"{where} ({st.config}): {e}") from None
    name = st.name or f"{i}_{path.stem}"
    stages.append({"name": name, "config": cfgmod.to_dict(cfg)})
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
    if training.is_finished(stage_dir):
      print(f"stage {i}/{len(stages)} {st['name']}: finished earlier")
      prev = stage_dir
      continue
    cfg, env_cfg = training.resolve(st["config"])
    init = training.latest_checkpoint(prev) if prev is not None else None
    if prev is not None and init is None:
      raise FileNotFoundError(f"stage {st['name']}: previous stage {prev} has no checkpoint to start from")
    budget = None if time_budget is None else max(time_budget - (time.time() - t0), 1.0)
    print(f"stage {i}/{len(stages)} {st['name']}" + (f" (from {init})" if init else ""))
    _, _, finished = training.train(cfg, env_cfg, stage_dir, resume=resume or stage_dir.exists(),
                                    time_budget=budget, init_from=init)
    if jax.process_index() == 0:  # all stages so far on one step axis
      curves.plot_if_possible([run_dir / s["name"] for s in stages[:i]], run_dir / "curves.png")
    if not finished:
      print(f"stopped by the time budget in stage {st['name']}; continue with --resume {run_dir}")
      return False
    prev = stage_dir
  print(f"curriculum finished: final policy in {prev / 'policy'}")
  return True


def stage_dirs(run_dir: pathlib.Path) -> list[pathlib.Path]:
  """The stage run directories of a curriculum run directory, in order."""
  data = cfgmod.load_yaml(pathlib.Path(run_dir) / CURRICULUM_FILE)
  return [pathlib.Path(run_dir) / st["name"] for st in data["stages"]]


def load_stages(run_dir: pathlib.Path, overrides: list[str] = ()) -> list[dict[str, Any]]:
  """The resolved stages stored in a curriculum run directory (for --resume)."""
  data = cfgmod.load_yaml(pathlib.Path(run_dir) / CURRICULUM_FILE)
  out = []
  for st in data["stages"]:
    cfg, _ = training.resolve(cfgmod.apply_overrides(st["config"], list(overrides)))
    out.append({"name": st["name"], "config": cfgmod.to_dict(cfg)})
  return out
