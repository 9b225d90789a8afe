"""The policies that ship in the package, as ``assets/policies/manifest.yaml``
lists them (read with :mod:`importlib.resources`, so it works from a wheel).

Each entry is one policy folder under ``cassie_mjx/assets/policies/``, named
by its key: a **low-level** policy (π_L: stands and hops at a commanded
velocity) or a **high-level** one (π_H: decides when and how to hop to dodge
the ball of one setup, over a given π_L). The code takes its defaults from
here: :func:`default_low_level` (the π_L a dodging config runs over unless
it names another), :func:`high_level` (the π_H of a setup), :func:`teacher`
(the scripted π_H options it was cloned from, the scripted baseline beside
it). ``train.py``, ``eval.py`` and configs name a shipped policy by its key
(``low_level_pendulum``); ``shipped:<key>`` is accepted as the same name.

This module reads only the manifest (no jax).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import pathlib

ASSETS = pathlib.Path(__file__).resolve().parent / "assets" / "policies"  # the shipped folders
MANIFEST = "manifest.yaml"
PREFIX = "shipped:"  # accepted before a key: "shipped:low_level_pendulum" is "low_level_pendulum"
ROLES = ("low_level", "high_level")
SETUPS = (1, 2, 3)
_COMMON = ("role", "summary", "config", "train", "evaluate", "figure", "device", "record")
_HIGH = ("setup", "low_level", "teacher")
_OPTIONAL = ("stage",)
TEACHER_KEYS = ("side", "toward")  # tasks.dodge.evaluate.scripted_policy's


@dataclasses.dataclass(frozen=True)
class Policy:
  """One manifest entry (the keys are explained in manifest.yaml)."""
  name: str
  role: str
  summary: str
  config: str
  train: str
  evaluate: str
  figure: str
  device: str
  record: str
  stage: int | None = None
  setup: int | None = None
  low_level: str | None = None
  teacher: dict | None = None


def parse(data, source: str = MANIFEST) -> tuple[str, dict[str, Policy]]:
  """(default π_L, {name: Policy}) from the manifest's parsed YAML; raises
  ValueError naming the entry and key that is wrong."""
  if not isinstance(data, dict) or set(data) != {"default_low_level", "policies"}:
    raise ValueError(f"{source}: expected the keys default_low_level and policies, got "
                     f"{sorted(data) if isinstance(data, dict) else type(data).__name__}")
  entries = data["policies"]
  if not isinstance(entries, dict) or not entries:
    raise ValueError(f"{source}: policies must map each policy's name to its entry")
  out = {}
  for name, entry in entries.items():
    where = f"{source}: policies.{name}"
    if not isinstance(entry, dict):
      raise ValueError(f"{where}: expected a mapping, got {entry!r}")
    role = entry.get("role")
    if role not in ROLES:
      raise ValueError(f"{where}.role must be one of {', '.join(ROLES)}, got {role!r}")
    need = _COMMON + (_HIGH if role == "high_level" else ())
    missing = [k for k in need if k not in entry]
    if missing:
      raise ValueError(f"{where}: missing {', '.join(missing)}")
    unknown = sorted(set(entry) - set(need) - set(_OPTIONAL))
    if unknown:
      raise ValueError(f"{where}: unknown key {unknown[0]} (a {role} entry has {', '.join(need + _OPTIONAL)})")
    if role == "high_level":
      if entry["setup"] not in SETUPS:
        raise ValueError(f"{where}.setup must be 1, 2 or 3, got {entry['setup']!r}")
      teacher = entry["teacher"]
      if not isinstance(teacher, dict) or not set(teacher) <= set(TEACHER_KEYS):
        raise ValueError(f"{where}.teacher must map scripted π_H options ({', '.join(TEACHER_KEYS)}) to "
                         f"values, got {teacher!r}")
    out[name] = Policy(name=name, **entry)
  for p in out.values():
    if p.role == "high_level" and (p.low_level not in out or out[p.low_level].role != "low_level"):
      raise ValueError(f"{source}: policies.{p.name}.low_level: {p.low_level!r} is not a low_level entry")
  for setup in SETUPS:
    n = [p.name for p in out.values() if p.setup == setup]
    if len(n) != 1:
      raise ValueError(f"{source}: setup {setup} needs exactly one high_level policy, got {n or 'none'}")
  default = data["default_low_level"]
  if default not in out or out[default].role != "low_level":
    raise ValueError(f"{source}: default_low_level {default!r} is not a low_level entry")
  return default, out


@functools.cache
def _load() -> tuple[str, dict[str, Policy]]:
  import yaml  # pylint: disable=import-outside-toplevel
  text = importlib.resources.files("cassie_mjx").joinpath("assets", "policies", MANIFEST).read_text("utf-8")
  return parse(yaml.safe_load(text), f"cassie_mjx/assets/policies/{MANIFEST}")


def policies() -> dict[str, Policy]:
  """Every shipped policy, by name."""
  return dict(_load()[1])


def names() -> list[str]:
  return list(_load()[1])


def bare(name) -> str:
  """``name`` without the ``shipped:`` prefix."""
  name = str(name)
  return name[len(PREFIX):] if name.startswith(PREFIX) else name


def is_shipped(name) -> bool:
  """Whether ``name`` (``NAME`` or ``shipped:NAME``) is a manifest entry."""
  return bare(name) in _load()[1]


def get(name) -> Policy:
  """The entry of ``name`` (``NAME`` or ``shipped:NAME``); ValueError
  naming it and the shipped names if there is none."""
  found = _load()[1].get(bare(name))
  if found is None:
    raise ValueError(f"{name!r} is not a shipped policy; the package ships {', '.join(names())}")
  return found


def folder(name) -> pathlib.Path:
  """The folder of the shipped policy ``name`` (ValueError if none ships)."""
  return ASSETS / get(name).name


def default_low_level() -> str:
  """The π_L a dodging config runs over unless it names another."""
  return _load()[0]


def high_level(setup: int) -> str:
  """The shipped π_H of ball setup 1, 2 or 3."""
  if setup not in SETUPS:
    raise ValueError(f"setup must be 1, 2 or 3, got {setup!r}")
  return next(p.name for p in _load()[1].values() if p.setup == setup)


def low_levels() -> list[str]:
  """The names of the shipped π_L."""
  return [p.name for p in _load()[1].values() if p.role == "low_level"]


def teacher(setup: int) -> dict:
  """The scripted π_H options (``tasks.dodge.evaluate.scripted_policy``'s keywords)
  of the teacher that setup's shipped π_H was cloned from."""
  return dict(get(high_level(setup)).teacher)
