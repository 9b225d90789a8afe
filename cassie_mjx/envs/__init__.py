"""Task registry: name -> (env class, config dataclass).

Each task lives in its own module with its config dataclass beside it.
"""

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
