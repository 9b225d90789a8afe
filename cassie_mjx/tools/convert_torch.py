"""Convert PyTorch Cassie policies into cassie-mjx Flax policy folders.

    python -m cassie_mjx.tools.convert_torch IN.pt OUT_DIR [--format auto|mlp|lstm]
        [--activation relu|tanh|elu|silu] [--output linear|tanh]
        [--output-scale S] [--force] [--trust]

docs/pytorch_import.md tabulates the layouts, the notices and the errors,
and shows how to run a converted actor on the MJX Cassie
(:mod:`cassie_mjx.tools.foreign`).

What the file may be:

* a whole pickled actor module (needs ``--trust``, see below);
* a dict with the actor's weights under ``model_state_dict``,
  ``actor_state_dict`` or ``state_dict``, next to normaliser entries,
  settings and anything else (critic weights, optimiser states, step
  counters, numpy scalars: listed in a notice and ignored);
* a bare ``state_dict``.

The actor's weights (:data:`KEY_TABLE` maps each key name to its role):

* feed-forward: ``actor_layers.N.weight/bias`` or ``layers.N.weight/bias``;
* LSTM: ``lstm.weight_ih_lK``, ``lstm.weight_hh_lK``, ``lstm.bias_ih_lK``,
  ``lstm.bias_hh_lK`` (``torch.nn.LSTM``);
* the output layer: ``means``, ``mean``, ``network_out`` or ``mean_layer``
  (``.weight``/``.bias``);
* ignored: the critic (``critic_layers.N.*``, ``vf.*``) and the action
  noise (``log_stds.*``, ``dist.logstd``, ``log_std``, ``std``).

The observation normaliser: ``obs_mean``/``obs_std``, or Welford's
``welford_state_mean``, ``welford_state_mean_diff`` (sum of squared
deviations) and ``welford_state_n``, std = sqrt(mean_diff / n). A count of
1 is a never-updated normaliser, which the frameworks read as the
identity; a scalar or shape-(1,) entry applies to every input, as torch
broadcasts it. A file without one gets the identity.

Settings read from the file where it carries them: the activation
(``nonlinearity``: a name, a torch function or module), ``bounded`` (the
action is ``tanh`` of the output layer, or the output layer itself, unscaled)
and ``max_action`` (the action is ``tanh(x) * max_action``). A flag that contradicts the file is an error
unless ``--force`` is given; what the file does not say comes from the
flags or the defaults (relu, linear, scale 1), and a notice says so.

Safety: files are opened with ``torch.load(weights_only=True)``, which runs
no code; numpy scalars (step counters in training checkpoints) are
allow-listed for it, since building them runs none either. A whole
pickled module cannot be read that way: it needs ``--trust``
(``trust=True``), which unpickles arbitrary objects -- only for files from
a source you trust, with the training code that defines its classes
importable.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import pickle
import re
import sys
from typing import Any

import numpy as np

from cassie_mjx import policy as policy_io


class ConversionError(ValueError):
  """The file cannot be read or does not have a layout the converter knows.
  The message is one line and names the file's key or class."""


@dataclasses.dataclass(frozen=True)
class Conversion:
  """What :func:`convert_object` made of a file: the policy and the notices
  (what was ignored, assumed or overridden)."""
  spec: policy_io.PolicySpec
  bundle: dict
  notices: tuple[str, ...]


# ---------------------------------------------------------------------------
# Loading.
# ---------------------------------------------------------------------------
_ANSI = re.compile(r"\x1b\[[0-?]*[ -/]*[@-~]")
_BLOCKED = re.compile(r"GLOBAL (\S+) was not an allowed global")
# Globals a numpy scalar (np.int64(3), np.float64(...)) needs: building one
# from its dtype and bytes runs no code. numpy 1 names the module numpy.core.
_NUMPY_SCALAR_NAMES = ("numpy.core.multiarray.scalar", "numpy._core.multiarray.scalar", "numpy.dtype")


def _one_line(text: str, limit: int = 300) -> str:
  """``text`` without terminal escape codes, on one line, at most ``limit`` characters."""
  text = " ".join(_ANSI.sub("", str(text)).split())
  return text if len(text) <= limit else text[:limit - 3] + "..."


def _require_torch():
  try:
    import torch  # pylint: disable=import-outside-toplevel
  except ImportError:
    raise ImportError("converting PyTorch policies needs torch: pip install -e '.[torch]'") from None
  return torch


def _numpy_scalar_globals():
  """What torch's safe loader needs to build numeric numpy scalars: the
  scalar constructor, np.dtype and the numeric dtype classes (numpy >= 1.25
  builds a dtype as an instance of e.g. numpy.dtypes.Int64DType)."""
  scalar = getattr(np, "_core", None) or np.core
  scalar = scalar.multiarray.scalar
  dtype_classes = dict.fromkeys(cls for cls in vars(getattr(np, "dtypes", object)).values()
                                if isinstance(cls, type) and issubclass(cls, np.dtype)
                                and issubclass(getattr(cls, "type", type(None)), (np.bool_, np.number)))
  return [(scalar, "numpy.core.multiarray.scalar"), (scalar, "numpy._core.multiarray.scalar"),
          (np.dtype, "numpy.dtype"), *dtype_classes]


def _blocked_globals(torch, path, error) -> list[str]:
  """The globals torch's safe loader refuses in ``path``: all of them where
  torch can list them, else the one its message names."""
  try:
    found = list(torch.serialization.get_unsafe_globals_in_checkpoint(path))
  except Exception:  # not a zip checkpoint (legacy format) or unreadable: use the message
    found = []
  named = _BLOCKED.findall(_ANSI.sub("", str(error)))
  return list(dict.fromkeys(named + found))


def _code_packages(globals_: list[str]) -> list[str]:
  """The top-level packages of ``globals_`` that are not importable here
  (looked up without importing anything)."""
  missing = []
  for top in dict.fromkeys(g.split(".", 1)[0] for g in globals_ if "." in g):
    try:
      if importlib.util.find_spec(top) is None:
        missing.append(top)
    except (ImportError, ValueError):  # e.g. __main__ without a spec: not a package to point at
      pass
  return missing


def _where_code_goes(packages: list[str]) -> str:
  names = ", ".join(repr(p) for p in packages)
  return (f"package {names} is not importable here: put the folder that contains it (the root of the "
          "training code that wrote the file) on sys.path, e.g. PYTHONPATH=/path/to/that/code")


def _describe(error: BaseException) -> str:
  """``Type: message`` of ``error`` on one line (the type alone where the message is empty)."""
  text = _one_line(error)
  return f"{type(error).__name__}: {text}" if text else type(error).__name__


def _code_hint(global_: str, missing: list[str]) -> str:
  """Where the code that defines ``global_`` must be for --trust to load it."""
  module = global_.rsplit(".", 1)[0]
  if module == "__main__":
    return (f"{global_} was defined in the script that saved the file, which --trust cannot import: save "
            "the module's state_dict() from that script and convert that file")
  if missing:
    return _where_code_goes(missing)
  return f"the code that defines it ({module}) is importable here and runs during the load"


def load_file(path, trust: bool = False) -> Any:
  """``torch.load`` that runs no pickled code unless ``trust`` is set.

  A dict of tensors, numbers and numpy scalars loads without ``trust``.
  Anything else that torch's safe loader refuses stops with a one-line
  :class:`ConversionError` naming the global it refused and what to do.
  """
  torch = _require_torch()
  try:
    return torch.load(path, map_location="cpu", weights_only=True)
  except FileNotFoundError:
    raise
  except Exception as e:  # pickle.UnpicklingError, RuntimeError (not a torch file), ...
    error = e
  blocked = _blocked_globals(torch, path, error)
  if not blocked:
    raise ConversionError(f"{path}: torch cannot read it ({_describe(error)}): not a file torch.save wrote, "
                          "or a damaged one")
  if set(blocked) <= set(_NUMPY_SCALAR_NAMES):
    with torch.serialization.safe_globals(_numpy_scalar_globals()):
      return torch.load(path, map_location="cpu", weights_only=True)
  first = next(g for g in blocked if g not in _NUMPY_SCALAR_NAMES)
  missing = _code_packages(blocked)
  if not trust:
    raise ConversionError(
        f"{path}: torch refused a safe load (weights_only=True) because the file needs the global {first}, "
        "which only a full unpickling builds, and that runs code from the file (a whole pickled module "
        f"needs it). If you trust the file's source, pass --trust (trust=True); {_code_hint(first, missing)}")
  try:
    return torch.load(path, map_location="cpu", weights_only=False)
  except ModuleNotFoundError as e:
    package = (e.name or "").split(".", 1)[0] or (missing or [first.split(".", 1)[0]])[0]
    raise ConversionError(
        f"{path}: --trust load failed ({_describe(e)}): the file's {first} comes from the training code "
        f"that wrote it; {_where_code_goes([package])}") from None
  except (AttributeError, ImportError, pickle.UnpicklingError) as e:
    raise ConversionError(
        f"{path}: --trust load failed ({_describe(e)}): the importable training code does not define the "
        f"file's {first}; put the version of that code that wrote the file on sys.path "
        "(PYTHONPATH=/path/to/that/code)") from None


def _np(value) -> np.ndarray:
  if hasattr(value, "detach"):
    return value.detach().cpu().numpy().astype(np.float32)
  return np.asarray(value, np.float32)


# ---------------------------------------------------------------------------
# The file's parts: the actor's weights, its settings, what is ignored.
# ---------------------------------------------------------------------------
WEIGHT_CONTAINERS = ("model_state_dict", "actor_state_dict", "state_dict")
NORMALISER_NAMES = ("obs_mean", "obs_std", "welford_state_mean", "welford_state_mean_diff", "welford_state_n")
SETTING_NAMES = ("nonlinearity", "bounded", "max_action", "obs_dim", "action_dim")

# The one place that maps state-dict key names to layers: (pattern, role).
# dense: a feed-forward layer N; lstm: torch.nn.LSTM's layer K; head: the
# output layer; critic, log-std: not part of the action, ignored.
KEY_TABLE = (
    (re.compile(r"(?P<prefix>actor_layers|layers)\.(?P<n>\d+)\.(?P<param>weight|bias)"), "dense"),
    (re.compile(r"lstm\.(?P<param>weight_ih|weight_hh|bias_ih|bias_hh)_l(?P<n>\d+)"), "lstm"),
    (re.compile(r"(?P<prefix>means|mean|network_out|mean_layer)\.(?P<param>weight|bias)"), "head"),
    (re.compile(r"(?:critic_layers\.\d+|vf)\.(?:weight|bias)"), "critic"),
    (re.compile(r"log_stds\.(?:weight|bias)|dist\.logstd|log_std|std"), "log-std"),
)
_KNOWN_KEYS = ("actor_layers.N.weight/bias or layers.N.weight/bias, lstm.{weight_ih,weight_hh,bias_ih,bias_hh}_lK, "
               "an output layer means/mean/network_out/mean_layer.weight/bias, and the ignored critic_layers.N.*, "
               "vf.*, log_stds.*, dist.logstd, log_std, std")


@dataclasses.dataclass
class _Source:
  weights: dict            # the actor's state dict, key -> tensor
  where: str               # how messages name the weights' container
  values: dict             # normaliser/setting name -> (value, the name messages give it)
  ignored: list            # (category, name) of what the file holds beside the actor


def _top_level_category(key: str) -> str:
  low = key.lower()
  if "optim" in low:
    return "optimiser state"
  if "critic" in low or low.startswith("vf"):
    return "critic"
  if "std" in low:
    return "log-std"
  return "metadata"


def _is_array(val) -> bool:
  return hasattr(val, "detach") or isinstance(val, np.ndarray)


def _size(val) -> int:
  return val.numel() if hasattr(val, "numel") else int(np.size(val))


def _is_module(obj) -> bool:
  return not isinstance(obj, dict) and callable(getattr(obj, "state_dict", None))


def read_object(obj) -> _Source:
  """Splits a loaded file into the actor's weights, its normaliser and
  settings, and the entries that are ignored."""
  if _is_module(obj):
    cls = type(obj).__name__
    weights = dict(obj.state_dict())
    values = {n: (getattr(obj, n), f"{cls}.{n}") for n in NORMALISER_NAMES + SETTING_NAMES
              if getattr(obj, n, None) is not None}
    source = _Source(weights, f"{cls}.state_dict()", values, [])
  elif isinstance(obj, dict):
    containers = [k for k in WEIGHT_CONTAINERS if k in obj]
    if len(containers) > 1:
      raise ConversionError(f"the file has both {containers[0]!r} and {containers[1]!r}: which one holds the "
                            "actor is unclear")
    if not containers:  # a bare state dict
      source = _Source(dict(obj), "the state dict", {}, [])
    else:
      inner = obj[containers[0]]
      if not isinstance(inner, dict):
        raise ConversionError(f"{containers[0]} is a {type(inner).__name__}, expected a state dict of tensors")
      source = _Source(dict(inner), containers[0], {}, [])
      for key, val in obj.items():
        if key in containers:
          continue
        if key in NORMALISER_NAMES + SETTING_NAMES:
          source.values[key] = (val, key)
          continue
        category = _top_level_category(str(key))
        if category == "metadata" and _is_array(val) and _size(val) > 1:
          raise ConversionError(f"unexpected tensor {key!r} of shape {tuple(np.shape(val))} beside "
                                f"{containers[0]}: it might change the actor's output; if it does not, remove "
                                "it from the file (torch.load, del, torch.save)")
        source.ignored.append((category, str(key)))
  else:
    raise ConversionError(f"expected a module or a dict of tensors, got {type(obj).__name__}")
  for name in NORMALISER_NAMES:  # normalisers registered as buffers
    if name in source.weights:
      source.values.setdefault(name, (source.weights.pop(name), f"{name} (in {source.where})"))
  return source


# ---------------------------------------------------------------------------
# Layers.
# ---------------------------------------------------------------------------
@dataclasses.dataclass
class _Layout:
  kind: str                   # mlp | lstm
  layers: dict                # index -> {param: array}
  names: dict                 # index -> the key prefix messages use ("actor_layers.0", "lstm ... _l0")
  head: dict                  # {"weight", "bias"}
  head_name: str
  ignored: list               # (category, key)


def classify(weights: dict, where: str) -> _Layout:
  """Sorts a state dict's keys into layers by :data:`KEY_TABLE`."""
  roles: dict[str, dict] = {"dense": {}, "lstm": {}}
  names: dict[str, dict] = {"dense": {}, "lstm": {}}
  heads: dict[str, dict] = {}
  ignored = []
  for key, val in weights.items():
    for pattern, role in KEY_TABLE:
      m = pattern.fullmatch(key)
      if m:
        break
    else:
      raise ConversionError(f"unexpected key {key!r} in {where}; an actor's keys are {_KNOWN_KEYS}")
    if role in ("critic", "log-std"):
      ignored.append((role, key))
      continue
    if not hasattr(val, "shape"):
      raise ConversionError(f"{key} in {where} is a {type(val).__name__}, expected a tensor")
    if role == "head":
      heads.setdefault(m["prefix"], {})[m["param"]] = _np(val)
      continue
    n = int(m["n"])
    roles[role].setdefault(n, {})[m["param"]] = _np(val)
    names[role][n] = f"{m['prefix']}.{n}" if role == "dense" else f"lstm layer {n}"
  if roles["dense"] and roles["lstm"]:
    raise ConversionError(f"{where} has both feed-forward ({names['dense'][min(names['dense'])]}) and LSTM "
                          "layers (lstm.*): not one actor the converter knows")
  role = "lstm" if roles["lstm"] else "dense"
  if not roles[role]:
    raise ConversionError(f"no actor layers in {where} (actor_layers.N.weight, layers.N.weight or "
                          "lstm.weight_ih_l0)")
  missing = sorted(set(range(max(roles[role]) + 1)) - set(roles[role]))
  if missing:
    raise ConversionError(f"{where} skips actor layer {missing[0]}: its layers are {sorted(roles[role])}")
  if len(heads) != 1:
    found = ", ".join(sorted(heads)) or "none"
    raise ConversionError(f"{where} needs exactly one output layer (means, mean, network_out or mean_layer); "
                          f"found: {found}; remove the keys of any that is not the actor's")
  (head_name, head), = heads.items()
  for param in ("weight", "bias"):
    if param not in head:
      raise ConversionError(f"missing key '{head_name}.{param}' in {where}")
  return _Layout("lstm" if role == "lstm" else "mlp", roles[role], names[role], head, head_name, ignored)


def _dense_params(layout: _Layout, where: str):
  """(params, obs_size, hidden sizes) of a feed-forward actor."""
  params, prev, hidden = {}, None, []
  for i in sorted(layout.layers):
    name, lay = layout.names[i], layout.layers[i]
    for param in ("weight", "bias"):
      if param not in lay:
        raise ConversionError(f"missing key '{name}.{param}' in {where}")
    w, b = lay["weight"], lay["bias"]
    if w.ndim != 2 or b.shape != (w.shape[0],):
      raise ConversionError(f"{name}.weight in {where} has shape {w.shape} and its bias {b.shape}, expected "
                            "(outputs, inputs) and (outputs,)")
    if prev is not None and w.shape[1] != prev:
      raise ConversionError(f"{name}.weight in {where} has shape {w.shape}, expected ({w.shape[0]}, {prev}): "
                            f"the layer before it has {prev} outputs")
    params[f"hidden_{i}"] = {"kernel": w.T, "bias": b}
    hidden.append(w.shape[0])
    prev = w.shape[0]
  return params, layout.layers[0]["weight"].shape[1], tuple(hidden)


def _lstm_params(layout: _Layout, where: str):
  """(params, obs_size, hidden sizes) of an nn.LSTM actor."""
  params, prev, hidden = {}, None, []
  for k in sorted(layout.layers):
    lay = layout.layers[k]
    for param in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
      if param not in lay:
        raise ConversionError(f"missing key 'lstm.{param}_l{k}' in {where}")
    h4, n_in = lay["weight_ih"].shape
    if h4 % 4 or lay["weight_hh"].shape != (h4, h4 // 4) or lay["bias_ih"].shape != (h4,) \
        or lay["bias_hh"].shape != (h4,) or (prev is not None and n_in != prev):
      raise ConversionError(f"lstm layer {k}: inconsistent shapes lstm.weight_ih_l{k} {lay['weight_ih'].shape}, "
                            f"lstm.weight_hh_l{k} {lay['weight_hh'].shape} ({where})")
    params[f"lstm_l{k}"] = {p: lay[p] for p in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")}
    hidden.append(h4 // 4)
    prev = h4 // 4
  return params, layout.layers[0]["weight_ih"].shape[1], tuple(hidden)


def _head_params(layout: _Layout, where: str, n_in: int):
  w, b = layout.head["weight"], layout.head["bias"]
  if w.ndim != 2 or w.shape[1] != n_in or b.shape != (w.shape[0],):
    raise ConversionError(f"{layout.head_name}.weight in {where} has shape {w.shape} (bias {b.shape}), expected "
                          f"(actions, {n_in}): the output layer takes the last hidden layer's {n_in} outputs")
  return {"kernel": w.T, "bias": b}, w.shape[0]


# ---------------------------------------------------------------------------
# The normaliser.
# ---------------------------------------------------------------------------
def _per_input(value, label: str, n: int) -> np.ndarray:
  """A normaliser entry as one value per input: a scalar or shape-(1,)
  entry is broadcast, as torch does."""
  v = _np(value)
  if v.size == 1:
    return np.full(n, v.reshape(()), np.float32)
  if v.shape != (n,):
    raise ConversionError(f"{label} has shape {v.shape}, expected ({n},) (or (1,)) for this network's input")
  return v


def normaliser(values: dict, n: int) -> tuple[dict, list[str]]:
  """``{"mean", "std"}`` for ``n`` inputs from the file's normaliser
  entries, and notices."""
  apex = [k for k in ("obs_mean", "obs_std") if k in values]
  welford = [k for k in ("welford_state_mean", "welford_state_mean_diff", "welford_state_n") if k in values]
  label = {k: v[1] for k, v in values.items()}
  if apex and welford:
    raise ConversionError(f"the file has two normalisers, {label[apex[0]]} and {label[welford[0]]}")
  identity = {"mean": np.zeros(n, np.float32), "std": np.ones(n, np.float32)}
  if welford:
    if len(welford) < 3:
      absent = [k for k in ("welford_state_mean", "welford_state_mean_diff", "welford_state_n") if k not in welford]
      raise ConversionError(f"{label[welford[0]]} needs {' and '.join(absent)}, which the file lacks")
    count = float(np.asarray(_np(values["welford_state_n"][0])).reshape(-1)[0])
    if count == 1:
      return identity, [f"{label['welford_state_n']} is 1: a normaliser never updated, which its framework "
                        "reads as the identity; the raw observation goes into the network"]
    if not count > 1:
      raise ConversionError(f"{label['welford_state_n']} is {count:g}, expected a count >= 1")
    mean = _per_input(values["welford_state_mean"][0], label["welford_state_mean"], n)
    m2 = _per_input(values["welford_state_mean_diff"][0], label["welford_state_mean_diff"], n)
    std = np.sqrt(m2 / count)
    mean_key, std_key = "welford_state_mean", "welford_state_mean_diff"
  elif apex:
    mean = (_per_input(values["obs_mean"][0], label["obs_mean"], n) if "obs_mean" in values else identity["mean"])
    std = (_per_input(values["obs_std"][0], label["obs_std"], n) if "obs_std" in values else identity["std"])
    mean_key, std_key = "obs_mean", "obs_std"
  else:
    return identity, ["no observation normaliser in the file: the raw observation goes into the network"]
  notices = [f"{label[k]} has one value for every input (torch broadcasts it)"
             for k in (mean_key, std_key) if k in values and _size(values[k][0]) == 1 and n > 1]
  if not np.all(np.isfinite(mean)):
    raise ConversionError(f"{label[mean_key]} has non-finite entries")
  if not np.all(np.isfinite(std) & (std > 0)):
    raise ConversionError(f"{label.get(std_key, std_key)} gives a std that is zero, negative or non-finite "
                          "for some inputs")
  return {"mean": mean.astype(np.float32), "std": std.astype(np.float32)}, notices


# ---------------------------------------------------------------------------
# Settings: what the file says, what the flags say.
# ---------------------------------------------------------------------------
DEFAULTS = {"activation": "relu", "output": "linear", "output_scale": 1.0}


def _activation_name(value, label: str) -> str:
  if isinstance(value, str):
    raw = value
  elif isinstance(value, type):  # a module class, e.g. nn.Tanh
    raw = value.__name__
  else:  # a function (F.relu, torch.tanh) or a module instance (nn.ReLU())
    raw = getattr(value, "__name__", None) or type(value).__name__
  name = raw.rsplit(".", 1)[-1].strip("()").lower()
  if name not in policy_io.ACTIVATIONS:
    raise ConversionError(f"{label} is {_one_line(raw, 60)!r}, which the converter cannot express; supported: "
                          f"{', '.join(sorted(policy_io.ACTIVATIONS))}")
  return "silu" if name == "swish" else name


def _scalar(value, label: str, kind):
  arr = np.asarray(_np(value) if hasattr(value, "detach") else value)
  if arr.size != 1 or arr.dtype.kind not in "biuf":
    raise ConversionError(f"{label} is {_one_line(repr(value), 60)}, expected a single number")
  return kind(arr.reshape(()))


def file_settings(values: dict, kind: str) -> tuple[dict, list[str]]:
  """``{setting: (value, where the file says it)}`` for activation, output
  and output_scale, as far as the file carries them, and notices."""
  said, notices = {}, []
  if "nonlinearity" in values:
    val, label = values["nonlinearity"]
    if kind == "lstm":
      notices.append(f"{label} ignored: an LSTM actor's gates have fixed activations")
    else:
      said["activation"] = (_activation_name(val, label), label)
  if "bounded" in values:
    val, label = values["bounded"]
    said["output"] = ("tanh" if _scalar(val, label, bool) else "linear", label)
    said["output_scale"] = (1.0, label)  # bounded alone: tanh(x) or x, unscaled (max_action below scales)
  if "max_action" in values:
    val, label = values["max_action"]
    scale = _scalar(val, label, float)
    if not (np.isfinite(scale) and scale > 0):
      raise ConversionError(f"{label} is {scale}, expected a positive number")
    said["output_scale"] = (scale, label)
    said.setdefault("output", ("tanh", label))  # the action is tanh(x) * max_action
  return said, notices


_FLAG = {"activation": "--activation", "output": "--output", "output_scale": "--output-scale"}


def resolve_settings(said: dict, flags: dict, kind: str, force: bool) -> tuple[dict, list[str]]:
  """Each setting from the file, a flag or the default; a flag that
  contradicts the file is an error unless ``force``."""
  chosen, notices, assumed = {}, [], []
  if kind == "lstm" and flags.get("activation") is not None:
    raise ConversionError("--activation does not apply to an LSTM actor (its gates have fixed activations)")
  for name in ("activation", "output", "output_scale"):
    if kind == "lstm" and name == "activation":
      chosen[name] = "tanh"
      continue
    flag, (value, label) = flags.get(name), said.get(name, (None, None))
    same = value is None or flag is None or (
        np.isclose(flag, value, rtol=1e-6, atol=0) if name == "output_scale" else flag == value)
    if not same and not force:
      raise ConversionError(f"{_FLAG[name]} {flag} contradicts the file: {label} says {value}; drop "
                            f"{_FLAG[name]}, or pass --force to override the file")
    if not same:
      notices.append(f"{_FLAG[name]} {flag} overrides the file's {label} ({value}) (--force)")
    if flag is not None:
      chosen[name] = flag
    elif value is not None:
      chosen[name] = value
    else:
      chosen[name] = DEFAULTS[name]
      assumed.append(f"{name} {DEFAULTS[name]}")
  if assumed:
    notices.append(f"the file does not say its {', '.join(a.split()[0] for a in assumed)}: assumed "
                   f"{', '.join(assumed)} (set with {', '.join(_FLAG[a.split()[0]] for a in assumed)})")
  return chosen, notices


# ---------------------------------------------------------------------------
# Conversion.
# ---------------------------------------------------------------------------
def _ignored_notices(ignored: list) -> list[str]:
  by_category: dict[str, list[str]] = {}
  for category, name in ignored:
    by_category.setdefault(category, []).append(name)
  return [f"ignored ({category}): {', '.join(names)}" for category, names in by_category.items()]


def convert_object(obj, fmt: str = "auto", activation: str | None = None, output: str | None = None,
                   output_scale: float | None = None, force: bool = False) -> Conversion:
  """A loaded file (module or dict) as a policy. Flags left at ``None``
  come from the file, else the defaults."""
  if fmt not in ("auto", "mlp", "lstm"):
    raise ConversionError(f"--format must be mlp, lstm or auto, got {fmt!r}")
  source = read_object(obj)
  layout = classify(source.weights, source.where)
  if fmt != "auto" and fmt != layout.kind:
    raise ConversionError(f"--format {fmt}, but {source.where} holds an {layout.kind} actor")
  build = _dense_params if layout.kind == "mlp" else _lstm_params
  params, obs_size, hidden = build(layout, source.where)
  head, action_size = _head_params(layout, source.where, hidden[-1])
  params[f"hidden_{len(hidden)}" if layout.kind == "mlp" else "means"] = head
  for name, size in (("obs_dim", obs_size), ("action_dim", action_size)):
    if name in source.values and _scalar(*source.values[name], int) != size:
      raise ConversionError(f"{source.values[name][1]} is {source.values[name][0]}, but the weights give {size}")
  norm, norm_notices = normaliser(source.values, obs_size)
  said, said_notices = file_settings(source.values, layout.kind)
  flags = {"activation": activation, "output": output,
           "output_scale": None if output_scale is None else float(output_scale)}
  chosen, chosen_notices = resolve_settings(said, flags, layout.kind, force)
  try:
    spec = policy_io.PolicySpec(observation_size=int(obs_size), action_size=int(action_size), hidden=hidden,
                                kind=layout.kind, activation=chosen["activation"], output=chosen["output"],
                                output_scale=float(chosen["output_scale"]))
  except ValueError as e:
    raise ConversionError(str(e)) from None
  notices = (_ignored_notices(layout.ignored + source.ignored) + norm_notices + said_notices + chosen_notices)
  return Conversion(spec, {"normalizer": norm, "params": params}, tuple(notices))


def convert(path, out_dir, fmt: str = "auto", activation: str | None = None, output: str | None = None,
            trust: bool = False, output_scale: float | None = None, force: bool = False) -> Conversion:
  """Reads ``path`` and writes the policy folder ``out_dir``."""
  obj = load_file(path, trust=trust)
  try:
    result = convert_object(obj, fmt, activation, output, output_scale, force)
  except ConversionError as e:
    raise ConversionError(f"{path}: {e}") from None
  policy_io.save(out_dir, result.spec, result.bundle)
  return result


def main(argv=None):
  ap = argparse.ArgumentParser(prog="python -m cassie_mjx.tools.convert_torch", description=__doc__.split("\n\n")[0])
  ap.add_argument("input")
  ap.add_argument("output_dir")
  ap.add_argument("--format", default="auto", choices=["auto", "mlp", "lstm"])
  ap.add_argument("--activation", default=None, choices=sorted(policy_io.ACTIVATIONS),
                  help="hidden-layer activation (default: the file's, else relu)")
  ap.add_argument("--output", default=None, choices=["linear", "tanh"],
                  help="the action is the output layer (linear) or its tanh (default: the file's, else linear)")
  ap.add_argument("--output-scale", type=float, default=None,
                  help="the action is multiplied by this (default: the file's max_action, else 1)")
  ap.add_argument("--force", action="store_true", help="let the flags override what the file says")
  ap.add_argument("--trust", action="store_true", help="allow unpickling code (whole modules)")
  args = ap.parse_args(argv)
  try:
    result = convert(args.input, args.output_dir, args.format, args.activation, args.output, args.trust,
                     args.output_scale, args.force)
  except (ConversionError, FileNotFoundError, ImportError) as e:
    ap.exit(2, f"convert_torch: error: {_one_line(e, 2000)}\n")
  for notice in result.notices:
    print(f"notice: {notice}")
  print(f"wrote {args.output_dir}: {result.spec}")


if __name__ == "__main__":
  main(sys.argv[1:])
