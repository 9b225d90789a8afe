"""Convert PyTorch Cassie policies into cassie-mjx Flax policy folders.

    python -m cassie_mjx.convert_torch IN.pt OUT_DIR [--format mlp|lstm]
        [--activation relu] [--output linear|tanh] [--trust]

Supported layouts (see CASSIE_FACTS in the project's reference folder):

(a) MLP actor (OSU apex style): a whole pickled module or its ``state_dict``
    with ``actor_layers.N.weight/bias`` and ``means.weight/bias``; the
    observation normaliser is ``obs_mean`` / ``obs_std`` (module attributes,
    or keys of the saved dict next to the weights).
(b) LSTM actor (OSU roadrunner style): a dict with ``model_state_dict``
    (``lstm.weight_ih_l0``, ``lstm.weight_hh_l0``, ``lstm.bias_ih_l0``,
    ``lstm.bias_hh_l0``, ... per layer, ``means.weight``, ``means.bias``) and a
    Welford normaliser ``welford_state_mean``, ``welford_state_mean_diff``
    (sum of squared deviations), ``welford_state_n``: std =
    sqrt(mean_diff / n).

Safety: files are opened with ``torch.load(weights_only=True)``, which runs
no code. A whole pickled module cannot be read that way; it needs
``--trust`` (``trust=True``), which unpickles arbitrary objects -- only for
files from a source you trust. Without it, such a file stops with an error
that says so.
"""

from __future__ import annotations

import argparse
import re
import sys
from typing import Any

import numpy as np

from cassie_mjx import policy as policy_io


class ConversionError(ValueError):
  """The file does not have the layout the converter expects."""


def _require_torch():
  try:
    import torch  # pylint: disable=import-outside-toplevel
  except ImportError:
    raise ImportError("converting PyTorch policies needs torch: pip install -e '.[torch]'") from None
  return torch


def load_file(path, trust: bool = False) -> Any:
  """``torch.load`` that runs no pickled code unless ``trust`` is set."""
  torch = _require_torch()
  try:
    return torch.load(path, map_location="cpu", weights_only=True)
  except FileNotFoundError:
    raise
  except Exception as e:  # pickle.UnpicklingError & friends
    if not trust:
      raise ConversionError(
          f"{path}: cannot be read as plain weights (weights_only=True refused it: "
          f"{str(e).splitlines()[0][:200]}). It is probably a whole pickled module, which "
          f"executes code when loaded; pass --trust (trust=True) only if you trust its source.") from None
    return torch.load(path, map_location="cpu", weights_only=False)


def _np(t) -> np.ndarray:
  return t.detach().cpu().numpy().astype(np.float32) if hasattr(t, "detach") else np.asarray(t, np.float32)


def _split_mlp(obj) -> tuple[dict, Any, Any]:
  """(state_dict, obs_mean, obs_std) from a module or a dict."""
  if hasattr(obj, "state_dict") and callable(obj.state_dict):
    sd = dict(obj.state_dict())
    return sd, getattr(obj, "obs_mean", None), getattr(obj, "obs_std", None)
  if not isinstance(obj, dict):
    raise ConversionError(f"expected a module or a dict of tensors, got {type(obj).__name__}")
  sd = dict(obj.get("state_dict", obj.get("model_state_dict", obj)))
  mean = obj.get("obs_mean", sd.pop("obs_mean", None))
  std = obj.get("obs_std", sd.pop("obs_std", None))
  return sd, mean, std


def convert_mlp(obj, activation: str = "relu", output: str = "linear"):
  """(PolicySpec, bundle) from an OSU-apex style MLP actor."""
  sd, mean, std = _split_mlp(obj)
  layer_re = re.compile(r"^actor_layers\.(\d+)\.(weight|bias)$")
  layers: dict[int, dict[str, np.ndarray]] = {}
  for key, val in sd.items():
    m = layer_re.match(key)
    if m:
      layers.setdefault(int(m.group(1)), {})[m.group(2)] = _np(val)
    elif key not in ("means.weight", "means.bias"):
      raise ConversionError(f"unexpected key {key!r}; an MLP actor has actor_layers.N.weight/bias "
                            "and means.weight/bias")
  if not layers:
    raise ConversionError("no actor_layers.N.weight found: not an MLP actor state_dict")
  for k in ("means.weight", "means.bias"):
    if k not in sd:
      raise ConversionError(f"missing key {k!r}")
  order = sorted(layers)
  params, prev = {}, None
  for i, n in enumerate(order):
    w, b = layers[n].get("weight"), layers[n].get("bias")
    if w is None or b is None:
      raise ConversionError(f"actor_layers.{n} needs both weight and bias")
    if w.ndim != 2 or b.shape != (w.shape[0],) or (prev is not None and w.shape[1] != prev):
      raise ConversionError(f"actor_layers.{n}.weight has shape {w.shape} (bias {b.shape}), which does "
                            f"not follow the previous layer's output size {prev}")
    params[f"hidden_{i}"] = {"kernel": w.T, "bias": b}
    prev = w.shape[0]
  mw, mb = _np(sd["means.weight"]), _np(sd["means.bias"])
  if mw.ndim != 2 or mw.shape[1] != prev or mb.shape != (mw.shape[0],):
    raise ConversionError(f"means.weight has shape {mw.shape}, expected (actions, {prev})")
  params[f"hidden_{len(order)}"] = {"kernel": mw.T, "bias": mb}
  obs_size = layers[order[0]]["weight"].shape[1]
  norm = _normalizer(mean, std, obs_size)
  spec = policy_io.PolicySpec(observation_size=obs_size, action_size=mw.shape[0],
                              hidden=tuple(layers[n]["weight"].shape[0] for n in order),
                              kind="mlp", activation=activation, output=output)
  return spec, {"normalizer": norm, "params": params}


def _normalizer(mean, std, n):
  mean = np.zeros(n, np.float32) if mean is None else _np(mean).reshape(-1)
  std = np.ones(n, np.float32) if std is None else _np(std).reshape(-1)
  for name, v in (("obs_mean", mean), ("obs_std", std)):
    if v.shape != (n,):
      raise ConversionError(f"{name} has shape {v.shape}, expected ({n},) for this network's input")
  if np.any(std <= 0):
    raise ConversionError("obs_std has non-positive entries")
  return {"mean": mean, "std": std}


def convert_lstm(obj, output: str = "linear"):
  """(PolicySpec, bundle) from an OSU-roadrunner style LSTM actor dict."""
  if not isinstance(obj, dict) or "model_state_dict" not in obj:
    raise ConversionError("an LSTM actor file is a dict with 'model_state_dict'")
  sd = obj["model_state_dict"]
  lstm_re = re.compile(r"^lstm\.(weight_ih|weight_hh|bias_ih|bias_hh)_l(\d+)$")
  layers: dict[int, dict[str, np.ndarray]] = {}
  for key, val in sd.items():
    m = lstm_re.match(key)
    if m:
      layers.setdefault(int(m.group(2)), {})[m.group(1)] = _np(val)
    elif key not in ("means.weight", "means.bias"):
      raise ConversionError(f"unexpected key {key!r}; an LSTM actor has lstm.weight_ih_lK, "
                            "lstm.weight_hh_lK, lstm.bias_ih_lK, lstm.bias_hh_lK, means.weight/bias")
  if not layers:
    raise ConversionError("no lstm.weight_ih_l0 found: not an LSTM actor")
  params, hidden, prev = {}, [], None
  for k in sorted(layers):
    lay = layers[k]
    for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
      if name not in lay:
        raise ConversionError(f"missing key 'lstm.{name}_l{k}'")
    h4, n_in = lay["weight_ih"].shape
    if h4 % 4 or lay["weight_hh"].shape != (h4, h4 // 4) or lay["bias_ih"].shape != (h4,) \
        or lay["bias_hh"].shape != (h4,) or (prev is not None and n_in != prev):
      raise ConversionError(f"lstm layer {k}: inconsistent shapes weight_ih {lay['weight_ih'].shape}, "
                            f"weight_hh {lay['weight_hh'].shape}")
    params[f"lstm_l{k}"] = {n: lay[n] for n in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")}
    hidden.append(h4 // 4)
    prev = h4 // 4
    if k == 0:
      obs_size = n_in
  for key in ("means.weight", "means.bias"):
    if key not in sd:
      raise ConversionError(f"missing key {key!r}")
  mw, mb = _np(sd["means.weight"]), _np(sd["means.bias"])
  if mw.shape[1:] != (prev,):
    raise ConversionError(f"means.weight has shape {mw.shape}, expected (actions, {prev})")
  params["means"] = {"kernel": mw.T, "bias": mb}
  mean = obj.get("welford_state_mean")
  m2 = obj.get("welford_state_mean_diff")
  n = obj.get("welford_state_n")
  std = None
  if mean is not None:
    if m2 is None or n is None:
      raise ConversionError("welford_state_mean needs welford_state_mean_diff and welford_state_n")
    std = np.sqrt(_np(m2) / float(n))
  spec = policy_io.PolicySpec(observation_size=obs_size, action_size=mw.shape[0], hidden=tuple(hidden),
                              kind="lstm", activation="tanh", output=output)
  return spec, {"normalizer": _normalizer(mean, std, obs_size), "params": params}


def convert(path, out_dir, fmt: str = "auto", activation: str = "relu", output: str = "linear",
            trust: bool = False):
  obj = load_file(path, trust=trust)
  if fmt == "auto":
    fmt = "lstm" if isinstance(obj, dict) and "model_state_dict" in obj else "mlp"
  if fmt == "mlp":
    spec, bundle = convert_mlp(obj, activation=activation, output=output)
  elif fmt == "lstm":
    spec, bundle = convert_lstm(obj, output=output)
  else:
    raise ConversionError(f"--format must be mlp, lstm or auto, got {fmt!r}")
  policy_io.save(out_dir, spec, bundle)
  return spec


def main(argv=None):
  ap = argparse.ArgumentParser(prog="python -m cassie_mjx.convert_torch", description=__doc__.split("\n\n")[0])
  ap.add_argument("input")
  ap.add_argument("output_dir")
  ap.add_argument("--format", default="auto", choices=["auto", "mlp", "lstm"])
  ap.add_argument("--activation", default="relu", choices=sorted(policy_io.ACTIVATIONS))
  ap.add_argument("--output", default="linear", choices=["linear", "tanh"])
  ap.add_argument("--trust", action="store_true", help="allow unpickling code (whole modules)")
  args = ap.parse_args(argv)
  try:
    spec = convert(args.input, args.output_dir, args.format, args.activation, args.output, args.trust)
  except (ConversionError, FileNotFoundError, ImportError) as e:
    ap.exit(2, f"convert_torch: error: {e}\n")
  print(f"wrote {args.output_dir}: {spec}")


if __name__ == "__main__":
  main(sys.argv[1:])
