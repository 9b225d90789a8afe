"""Task registry: name -> (env class, config dataclass).

Each task lives in its own module with its config dataclass beside it::

    env = envs.load("dodge")                                  # the default config
    env = envs.load("dodge", overrides={"action_delay": 0.0})  # fields replaced
    cfg = envs.default_config("dodge")                        # the config alone

``cassie_mjx.envs.scripted`` holds the dodging task's scripted π_H.
"""

import dataclasses
from typing import Any

from cassie_mjx.envs import dodge, low_level, pd_stand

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
