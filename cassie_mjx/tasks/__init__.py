"""Task registry: name -> (env class, config dataclass).

Each task lives in its own folder (``tasks/<name>/``), its env and config
dataclass in ``env.py``, beside what belongs to that task alone (the
low-level task's hop reference, the dodging task's scripted π_H, each
task's evaluation)::

    env = tasks.load("dodge")                                  # the default config
    env = tasks.load("dodge", overrides={"action_delay": 0.0})  # fields replaced
    cfg = tasks.default_config("dodge")                        # the config alone
    cfg = tasks.env_config("dodge", {"action_delay": 0.0})     # from a YAML mapping

``cassie_mjx.tasks.dodge.scripted`` holds the dodging task's scripted π_H.
"""

import dataclasses
from typing import Any

from cassie_mjx import config as cfgmod
from cassie_mjx.tasks.dodge import env as dodge
from cassie_mjx.tasks.low_level import env as low_level
from cassie_mjx.tasks.pd_stand import env as pd_stand

TASKS = {
    "pd_stand": (pd_stand.PDStand, pd_stand.PDStandConfig),
    "low_level": (low_level.LowLevel, low_level.LowLevelConfig),
    "dodge": (dodge.Dodge, dodge.DodgeConfig),
}


def get(name: str):
  if name not in TASKS:
    raise ValueError(f"unknown task {name!r}; available: {', '.join(sorted(TASKS))}")
  return TASKS[name]


def default_config(name: str):
  """The default config dataclass of task ``name``."""
  return get(name)[1]()


def env_config(name: str, env: dict[str, Any]):
  """The config dataclass of task ``name`` built from ``env``, a YAML
  mapping (a run config's ``env`` section, checked against the dataclass:
  ``cassie_mjx.config.from_dict``)."""
  return cfgmod.from_dict(get(name)[1], env, path="env")


def load(name: str, config=None, overrides: dict[str, Any] | None = None):
  """Task ``name`` built from ``config`` (its default when None), with the
  top-level fields in ``overrides`` replaced."""
  env_cls, cfg_cls = get(name)
  cfg = cfg_cls() if config is None else config
  if not isinstance(cfg, cfg_cls):
    raise TypeError(f"task {name!r} takes a {cfg_cls.__name__}, got {type(cfg).__name__}")
  if overrides:
    unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(cfg)})
    if unknown:
      raise ValueError(f"{cfg_cls.__name__} has no field {', '.join(map(repr, unknown))}")
    cfg = dataclasses.replace(cfg, **overrides)
  return env_cls(cfg)
