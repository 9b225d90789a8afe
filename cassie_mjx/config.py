"""Configs as data: frozen dataclasses, filled from YAML and validated early.

``from_dict(Cls, mapping)`` builds a (nested) dataclass from plain data and
stops with a ``ConfigError`` that names the offending key (``scene.ball.mass``)
and what is allowed, before anything is compiled. Dataclasses validate their
value ranges in ``__post_init__`` (raising ``ValueError``), which is reported
with the key path too.

A dataclass with a ``PRESETS`` class attribute ({name: {field: value}})
also takes a ``preset: NAME`` key. In a YAML mapping the preset's values
fill in the fields and the keys stated beside it win (``scene: {preset:
reduced, timestep: 0.002}``). On the command line (:func:`apply_overrides`)
``--set env.core.scene.preset=reduced`` writes the preset's fields at that
point of the ``--set`` list, over what the file states, so it also changes
a resumed run, whose recorded config states every field; later ``--set``s
win. The built dataclass holds the values, not the name, so a resolved
config written back (``to_dict``) states every field.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import pathlib
import re
import types
import typing
from typing import Any, Mapping

import yaml


class ConfigError(ValueError):
  """A config value is missing, unknown, of the wrong type or out of range."""


_SCIENTIFIC = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)[eE][+-]?\d+$")


def _type_name(tp) -> str:
  return getattr(tp, "__name__", str(tp))


def _convert(tp, value, path: str):
  origin = typing.get_origin(tp)
  args = typing.get_args(tp)
  if tp is Any:
    return value
  if origin in (typing.Union, types.UnionType):
    if value is None and type(None) in args:
      return None
    real = [a for a in args if a is not type(None)]
    if len(real) == 1:  # Optional[X]: report X's own error
      return _convert(real[0], value, path)
    errors = []
    for a in args:
      if a is type(None):
        continue
      try:
        return _convert(a, value, path)
      except ConfigError as e:
        errors.append(str(e))
    raise ConfigError(f"{path}: expected {' or '.join(_type_name(a) for a in args)}, got {value!r}")
  if dataclasses.is_dataclass(tp):
    if isinstance(value, tp):
      return value
    if not isinstance(value, Mapping):
      raise ConfigError(f"{path}: expected a mapping of {tp.__name__} fields, got {value!r}")
    return from_dict(tp, value, path)
  if origin is tuple:
    if not isinstance(value, (list, tuple)):
      raise ConfigError(f"{path}: expected a list, got {value!r}")
    if len(args) == 2 and args[1] is Ellipsis:
      return tuple(_convert(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
    if len(value) != len(args):
      raise ConfigError(f"{path}: expected a list of {len(args)} values, got {len(value)}: {value!r}")
    return tuple(_convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
  if origin is dict:
    if not isinstance(value, Mapping):
      raise ConfigError(f"{path}: expected a mapping, got {value!r}")
    return {str(k): _convert(args[1], v, f"{path}.{k}") for k, v in value.items()}
  if tp is bool:
    if not isinstance(value, bool):
      raise ConfigError(f"{path}: expected true or false, got {value!r}")
    return value
  if tp is int:
    if isinstance(value, bool) or not isinstance(value, int):
      raise ConfigError(f"{path}: expected an integer, got {value!r}")
    return value
  if tp is float:
    if isinstance(value, str) and _SCIENTIFIC.match(value.strip()):
      value = float(value)  # "1e-4": YAML 1.1 reads a number without a dot as a string
    if isinstance(value, bool) or not isinstance(value, (int, float)):
      raise ConfigError(f"{path}: expected a number, got {value!r}")
    return float(value)
  if tp is str:
    if not isinstance(value, str):
      raise ConfigError(f"{path}: expected a string, got {value!r}")
    return value
  if isinstance(tp, type) and not isinstance(value, tp):
    raise ConfigError(f"{path}: expected {tp.__name__}, got {value!r}")
  return value


PRESET_KEY = "preset"
# {the key a preset-taking dataclass sits under in a config: its PRESETS};
# each module that defines one registers it when it is imported (scene.py:
# "scene"). Every module that builds a config holding such a dataclass
# imports the module that defines it, so the key is registered wherever
# overrides of such a config are applied.
_PRESETS_BY_KEY: dict[str, Mapping[str, Mapping[str, Any]]] = {}


def register_presets(key: str, presets: Mapping[str, Mapping[str, Any]]) -> None:
  """Lets ``--set ....KEY.preset=NAME`` expand ``presets[NAME]`` (:func:`apply_overrides`)."""
  _PRESETS_BY_KEY[key] = presets


def _presets_under(key: str):
  return _PRESETS_BY_KEY.get(key)


def expand_preset(cls, data: Mapping[str, Any], path: str = "") -> dict:
  """``data`` with its ``preset: NAME`` key (if any) replaced by the
  values of ``cls.PRESETS[NAME]``; the keys stated in ``data`` win."""
  data = dict(data)
  presets = getattr(cls, "PRESETS", None)
  if PRESET_KEY not in data or presets is None:
    return data
  where = f"{path}." if path else ""
  name = data.pop(PRESET_KEY)
  if not isinstance(name, str) or name not in presets:
    raise ConfigError(f"{where}{PRESET_KEY}: expected one of {sorted(presets)}, got {name!r}")
  return {**presets[name], **data}


def from_dict(cls, data: Mapping[str, Any], path: str = ""):
  """Builds dataclass ``cls`` from ``data``; unknown keys are errors."""
  if data is None:
    data = {}
  if not isinstance(data, Mapping):
    raise ConfigError(f"{path or 'config'}: expected a mapping, got {data!r}")
  data = expand_preset(cls, data, path)
  hints = typing.get_type_hints(cls)
  fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
  unknown = sorted(set(data) - set(fields))
  if unknown:
    where = f"{path}." if path else ""
    allowed = sorted(fields) + ([PRESET_KEY] if getattr(cls, "PRESETS", None) else [])
    raise ConfigError(f"unknown key {where}{unknown[0]!s}; allowed keys: {', '.join(allowed)}")
  kwargs = {}
  for name, value in data.items():
    kwargs[name] = _convert(hints[name], value, f"{path}.{name}" if path else name)
  missing = [n for n, f in fields.items() if n not in kwargs
             and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
  if missing:
    where = f"{path}." if path else ""
    raise ConfigError(f"missing key {where}{missing[0]}")
  try:
    return cls(**kwargs)
  except ConfigError:
    raise
  except (ValueError, TypeError) as e:
    # A top-level section whose own message already names the key
    # ("scene.cone must ...") gets no second "scene: " in front of it.
    named_here = "." not in path and str(e).startswith(path + ".")
    raise ConfigError(f"{path}: {e}" if path and not named_here else str(e)) from None


def to_dict(obj) -> Any:
  """Plain-data (YAML-ready) form of a config dataclass."""
  if dataclasses.is_dataclass(obj):
    return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
  if isinstance(obj, (list, tuple)):
    return [to_dict(v) for v in obj]
  if isinstance(obj, dict):
    return {k: to_dict(v) for k, v in obj.items()}
  return obj


BASE_KEY = "base"


def merge(base: dict, over: dict) -> dict:
  """``over`` on top of ``base``: mappings merge key by key, anything else
  (numbers, lists, strings) in ``over`` replaces the value in ``base``."""
  out = dict(base)
  for k, v in over.items():
    out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
  return out


# Where the configs sit in a source checkout: beside the package.
SOURCE_CONFIGS = pathlib.Path(__file__).resolve().parent.parent / "configs"


def shipped_configs() -> pathlib.Path:
  """The folder of the shipped configs: the repository's ``configs/``,
  installed as the package data ``cassie_mjx.configs``; in a source
  checkout run without an install (``PYTHONPATH=.``), that folder itself."""
  try:
    return pathlib.Path(str(importlib.resources.files("cassie_mjx.configs")))
  except ModuleNotFoundError:
    if (SOURCE_CONFIGS / "__init__.py").is_file():
      return SOURCE_CONFIGS
    raise ConfigError("the shipped configs are missing: cassie_mjx.configs is not installed and no configs/ "
                      f"folder is at {SOURCE_CONFIGS.parent}; reinstall with pip install -e .") from None


def config_file(name: str | pathlib.Path) -> pathlib.Path:
  """A config given as a path (``configs/low_level_pendulum.yaml``, ``my.yaml``) or
  by the name of a shipped one (``low_level_pendulum`` or ``low_level_pendulum.yaml``), so a
  wheel install finds its configs without knowing where they are."""
  path = pathlib.Path(name)
  if path.is_file():
    return path
  shipped = shipped_configs()
  candidate = shipped / (path.name if path.suffix == ".yaml" else path.name + ".yaml")
  if path.parent == pathlib.Path(".") or path.parent.name == "configs":
    if candidate.is_file():
      return candidate
  names = ", ".join(sorted(f.stem for f in shipped.glob("*.yaml")))
  raise ConfigError(f"config file not found: {name} (neither a file nor a shipped config; shipped: {names})")


def load_yaml(path: str | pathlib.Path, _seen: tuple = ()) -> dict:
  """A YAML config as a mapping. A top-level ``base: other.yaml`` (relative
  to this file) loads that file first and merges this one on top of it
  (:func:`merge`), so that related configs state only what differs."""
  path = config_file(path) if not _seen else pathlib.Path(path)  # a shipped config by name too
  if not path.is_file():
    where = f" (the base of {_seen[-1]})" if _seen else ""
    raise ConfigError(f"config file not found: {path}{where}")
  try:
    data = yaml.safe_load(path.read_text())
  except yaml.YAMLError as e:
    mark = getattr(e, "problem_mark", None)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
    raise ConfigError(f"{path}: malformed YAML{where}: {getattr(e, 'problem', e)}") from None
  if data is None:
    return {}
  if not isinstance(data, dict):
    raise ConfigError(f"{path}: the top level must be a mapping of keys, got {type(data).__name__}")
  base = data.pop(BASE_KEY, None)
  if base is None:
    return data
  if not isinstance(base, str) or not base:
    raise ConfigError(f"{path}: {BASE_KEY} must name a YAML file, got {base!r}")
  base_path = (path.parent / base).resolve()
  chain = _seen + (path.resolve(),)
  if base_path in chain:
    raise ConfigError(f"{path}: {BASE_KEY}: {base} includes itself "
                      f"({' -> '.join(p.name for p in chain + (base_path,))})")
  return merge(load_yaml(base_path, chain), data)


def apply_overrides(data: dict, overrides: list[str]) -> dict:
  """Applies ``key.sub=value`` overrides (values parsed as YAML scalars).
  ``....scene.preset=NAME`` writes that preset's fields into the mapping,
  replacing the values there (see the module doc)."""
  data = dict(data)
  for item in overrides:
    if "=" not in item:
      raise ConfigError(f"--set {item!r}: expected key=value")
    key, raw = item.split("=", 1)
    value = yaml.safe_load(raw) if raw else ""
    node = data
    parts = key.strip().split(".")
    for p in parts[:-1]:
      child = node.get(p)
      child = dict(child) if isinstance(child, dict) else {}
      node[p] = child
      node = child
    presets = _presets_under(parts[-2]) if parts[-1] == PRESET_KEY and len(parts) > 1 else None
    if presets is None:
      node[parts[-1]] = value
      continue
    if not isinstance(value, str) or value not in presets:
      raise ConfigError(f"--set {key.strip()}: expected one of {sorted(presets)}, got {value!r}")
    node.pop(PRESET_KEY, None)
    node.update(presets[value])
  return data
