"""Policy networks as Flax modules, their files, and frozen inference.

One network description (``PolicySpec``) covers the policies this project
trains with Brax PPO and the foreign PyTorch policies it imports
(``cassie_mjx.tools.convert_torch``):

* ``kind: mlp``  -- observation normaliser, Dense layers ``hidden_0..hidden_k``
  (the last one is the output layer; Brax's layout), activation between them.
  ``output``: ``tanh_normal`` (Brax PPO: the first half of the outputs is the
  mean, the action is ``tanh(mean)``), ``linear`` or ``tanh``; a ``linear``
  or ``tanh`` action is multiplied by ``output_scale`` (default 1, e.g.
  ``tanh(x) * 1.7``).
* ``kind: lstm`` -- normaliser, stacked LSTM layers with PyTorch's gate
  equations and parameter layout, a ``means`` Dense output layer.

A policy on disk is a folder with ``network.json`` (the spec) and
``params.msgpack`` (``{"normalizer": {"mean", "std"}, "params": ...}``) and,
for a policy that train.py or distill exported, ``task.yaml``
(:data:`TASK_FILE`: the task and env config it was trained on, what its
actions mean).
:func:`load_frozen` turns it into a jit/vmap-able function whose parameters
are constants (closed over, never in an optimiser state) and whose output is
under ``stop_gradient``.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shutil
from typing import Any, Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from cassie_mjx import shipped

ACTIVATIONS: dict[str, Callable] = {"swish": nn.swish, "silu": nn.swish, "relu": nn.relu,
                                    "tanh": jnp.tanh, "elu": nn.elu}


ASSETS = shipped.ASSETS
# A policy folder shipped in the package is named by its manifest key
# (cassie_mjx/assets/policies/manifest.yaml, cassie_mjx.shipped) in configs
# and on the command line, so that a run's config.yaml and an exported
# task.yaml read the same on every machine (not the absolute path of one
# checkout). "shipped:<key>" is accepted as the same name.
SHIPPED = shipped.PREFIX

TASK_FILE = "task.yaml"  # a policy folder's task and env config (cassie_mjx.learning.checkpoints.export_policy)


def folder(name) -> pathlib.Path:
  """The folder a policy name (e.g. a ``low_level_policy`` value) names: a
  shipped policy's key (or ``"shipped:<key>"``) is
  ``cassie_mjx/assets/policies/<key>``, whether or not a folder of that name
  exists where you are (write ``./<key>`` for that one); anything else is a
  path."""
  name = str(name)
  if name.startswith(SHIPPED):
    return ASSETS / name[len(SHIPPED):]
  if shipped.is_shipped(name):
    return ASSETS / name
  return pathlib.Path(name)


def portable_name(name) -> str:
  """``name`` as configs store it: a shipped policy (its key, ``"shipped:<key>"``
  or its folder in this checkout) is its key. So is the absolute path of a
  shipped folder in another checkout (a config.yaml written on another
  machine, e.g. the GPU one) when that path no longer exists here. Anything
  else stays as given (a ``"shipped:<name>"`` the manifest does not list
  included, so that an error names it as written)."""
  name = str(name)
  if shipped.is_shipped(name):
    return shipped.bare(name)
  if name.startswith(SHIPPED):
    return name
  path = pathlib.Path(name)
  try:
    rel = path.resolve().relative_to(ASSETS)
  except ValueError:
    rel = None
  if rel is not None and len(rel.parts) == 1 and shipped.is_shipped(rel.parts[0]):
    return rel.parts[0]
  parts = path.parts
  if (not path.exists() and len(parts) >= 4 and parts[-4:-1] == ("cassie_mjx", "assets", "policies")
      and shipped.is_shipped(parts[-1])):
    return parts[-1]
  return name


@dataclasses.dataclass(frozen=True)
class PolicySpec:
  """A policy network's shape and output (a policy folder's network.json)."""
  observation_size: int  # inputs
  action_size: int  # actions
  hidden: tuple[int, ...]  # hidden layer sizes (the LSTM layers' with kind lstm)
  kind: str = "mlp"  # mlp | lstm
  activation: str = "swish"  # of the hidden layers (ACTIVATIONS)
  output: str = "tanh_normal"  # tanh_normal | linear | tanh
  obs_clip: float = 0.0  # > 0: normalised observations clipped to [-obs_clip, obs_clip]
  output_scale: float = 1.0  # linear/tanh outputs: the action is the output times this

  def __post_init__(self):
    if self.kind not in ("mlp", "lstm"):
      raise ValueError(f"policy kind must be 'mlp' or 'lstm', got {self.kind!r}")
    if self.activation not in ACTIVATIONS:
      raise ValueError(f"policy activation {self.activation!r} unknown; choose from {sorted(ACTIVATIONS)}")
    if self.output not in ("tanh_normal", "linear", "tanh"):
      raise ValueError(f"policy output must be tanh_normal, linear or tanh, got {self.output!r}")
    if not (np.isfinite(self.output_scale) and self.output_scale > 0):
      raise ValueError(f"policy output_scale must be a positive number, got {self.output_scale}")
    if self.output == "tanh_normal" and self.output_scale != 1.0:
      raise ValueError("policy output_scale applies to linear and tanh outputs, not tanh_normal")
    if self.obs_clip < 0:
      raise ValueError(f"policy obs_clip must be >= 0 (0 = no clip), got {self.obs_clip}")
    if self.observation_size < 1 or self.action_size < 1 or not self.hidden:
      raise ValueError("policy needs observation_size, action_size >= 1 and at least one hidden layer")

  @property
  def output_size(self) -> int:
    return 2 * self.action_size if self.output == "tanh_normal" else self.action_size


class MLP(nn.Module):
  """Brax-compatible MLP: Dense ``hidden_i`` layers, last one linear."""
  layer_sizes: Sequence[int]
  activation: str = "swish"

  @nn.compact
  def __call__(self, x):
    act = ACTIVATIONS[self.activation]
    for i, size in enumerate(self.layer_sizes):
      x = nn.Dense(size, name=f"hidden_{i}")(x)
      if i < len(self.layer_sizes) - 1:
        x = act(x)
    return x


def output_layer(layers) -> str:
  """The name of an :class:`MLP`'s (or Brax's) output layer among its
  ``hidden_i`` parameter groups: the highest ``i``."""
  return max(layers, key=lambda name: int(name.rpartition("_")[2]))


class TorchLSTMCell(nn.Module):
  """One LSTM layer with PyTorch's equations and parameter names
  (``weight_ih`` (4H, I), ``weight_hh`` (4H, H), ``bias_ih``, ``bias_hh``;
  gate order i, f, g, o)."""
  hidden: int

  @nn.compact
  def __call__(self, carry, x):
    h, c = carry
    n_in = x.shape[-1]
    w_ih = self.param("weight_ih", nn.initializers.lecun_normal(), (4 * self.hidden, n_in))
    w_hh = self.param("weight_hh", nn.initializers.lecun_normal(), (4 * self.hidden, self.hidden))
    b_ih = self.param("bias_ih", nn.initializers.zeros, (4 * self.hidden,))
    b_hh = self.param("bias_hh", nn.initializers.zeros, (4 * self.hidden,))
    gates = x @ w_ih.T + b_ih + h @ w_hh.T + b_hh
    i, f, g, o = jnp.split(gates, 4, axis=-1)
    c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(g)
    h = jax.nn.sigmoid(o) * jnp.tanh(c)
    return (h, c), h


class LSTMPolicy(nn.Module):
  hidden: Sequence[int]
  action_size: int

  @nn.compact
  def __call__(self, carry, x):
    new = []
    for k, size in enumerate(self.hidden):
      carry_k, x = TorchLSTMCell(size, name=f"lstm_l{k}")(carry[k], x)
      new.append(carry_k)
    return tuple(new), nn.Dense(self.action_size, name="means")(x)

  def initial_carry(self, batch_shape=()):
    return tuple((jnp.zeros(batch_shape + (h,)), jnp.zeros(batch_shape + (h,))) for h in self.hidden)


def make_module(spec: PolicySpec) -> nn.Module:
  if spec.kind == "mlp":
    return MLP(tuple(spec.hidden) + (spec.output_size,), spec.activation)
  return LSTMPolicy(tuple(spec.hidden), spec.action_size)


TANH_NORMAL_MIN_STD = 0.001  # brax.training.distribution.NormalTanhDistribution's min_std


def tanh_normal_scale(out, action_size: int):
  """The std (before tanh) of a ``tanh_normal`` head's raw output ``out``:
  softplus of its second half plus Brax's minimum, as Brax's
  ``NormalTanhDistribution`` computes it."""
  return jax.nn.softplus(out[..., action_size:]) + TANH_NORMAL_MIN_STD


def _head(spec: PolicySpec, out):
  if spec.output == "tanh_normal":
    return jnp.tanh(out[..., :spec.action_size])
  if spec.output == "tanh":
    out = jnp.tanh(out)
  return out if spec.output_scale == 1.0 else out * spec.output_scale


def normalize(spec: PolicySpec, bundle: dict, obs):
  """The network's input: ``(obs - mean) / std``, clipped to ``spec.obs_clip``."""
  norm = bundle["normalizer"]
  x = (obs - norm["mean"]) / norm["std"]
  return jnp.clip(x, -spec.obs_clip, spec.obs_clip) if spec.obs_clip else x


def apply_mlp(spec: PolicySpec, bundle: dict, obs):
  """Deterministic action of an MLP policy (normaliser included)."""
  x = normalize(spec, bundle, obs)
  return _head(spec, make_module(spec).apply({"params": bundle["params"]}, x))


def apply_lstm(spec: PolicySpec, bundle: dict, carry, obs):
  """One step of an LSTM policy: returns (new carry, action)."""
  x = normalize(spec, bundle, obs)
  carry, out = make_module(spec).apply({"params": bundle["params"]}, carry, x)
  return carry, _head(spec, out)


# ---------------------------------------------------------------------------
# Files.
# ---------------------------------------------------------------------------
def save(path, spec: PolicySpec, bundle: dict) -> pathlib.Path:
  """Writes ``network.json`` + ``params.msgpack`` atomically (tmp + rename)."""
  path = pathlib.Path(path)
  tmp = path.with_name(path.name + ".tmp")
  shutil.rmtree(tmp, ignore_errors=True)
  tmp.mkdir(parents=True)
  data = jax.tree.map(np.asarray, jax.device_get(bundle))
  (tmp / "params.msgpack").write_bytes(serialization.msgpack_serialize(data))
  desc = dataclasses.asdict(spec)
  if desc["output_scale"] == 1.0:  # the default is left out: network.json names a scale only where one applies
    del desc["output_scale"]
  (tmp / "network.json").write_text(json.dumps(desc, indent=2))
  shutil.rmtree(path, ignore_errors=True)
  tmp.rename(path)
  return path


def load(path) -> tuple[PolicySpec, dict]:
  """Reads a policy folder (a path or a shipped policy's name: :func:`folder`);
  errors name the missing or broken file."""
  path = folder(path)
  net, prm = path / "network.json", path / "params.msgpack"
  for f in (net, prm):
    if not f.is_file():
      raise FileNotFoundError(f"policy folder {path} has no {f.name}")
  try:
    raw = json.loads(net.read_text())
    raw["hidden"] = tuple(raw["hidden"])
    spec = PolicySpec(**raw)
  except (json.JSONDecodeError, TypeError, KeyError) as e:
    raise ValueError(f"{net}: not a policy network description ({e})") from None
  try:
    bundle = serialization.msgpack_restore(prm.read_bytes())
  except Exception as e:  # msgpack raises several types on truncation
    raise ValueError(f"{prm}: unreadable or truncated parameter file ({type(e).__name__}: {e})") from None
  _check_shapes(spec, bundle, prm)
  return spec, bundle


def _check_shapes(spec: PolicySpec, bundle: dict, where) -> None:
  norm = bundle.get("normalizer", {})
  for key in ("mean", "std"):
    shape = np.shape(norm.get(key))
    if shape != (spec.observation_size,):
      raise ValueError(f"{where}: normalizer.{key} has shape {shape}, expected "
                       f"({spec.observation_size},) for this network")
  module = make_module(spec)
  x = jnp.zeros((spec.observation_size,))
  if spec.kind == "mlp":
    expected = jax.eval_shape(module.init, jax.random.PRNGKey(0), x)["params"]
  else:
    expected = jax.eval_shape(module.init, jax.random.PRNGKey(0), module.initial_carry(), x)["params"]
  got = jax.tree.map(np.shape, bundle.get("params", {}))
  want = jax.tree.map(lambda s: s.shape, expected)
  if got != want:
    raise ValueError(f"{where}: parameter shapes {got} do not match the network {want}")


def load_frozen(path, observation_size: int | None = None) -> Callable[[jax.Array], jax.Array]:
  """A frozen, jit/vmap-able MLP policy ``obs -> action`` from a folder.

  The parameters are closed-over constants and the output is under
  ``stop_gradient``: nothing upstream can train them. ``observation_size``,
  when given, is checked against the file.
  """
  spec, bundle = load(path)
  if spec.kind != "mlp":
    raise ValueError(f"{path}: load_frozen serves MLP policies, this one is {spec.kind!r}")
  if observation_size is not None and observation_size != spec.observation_size:
    raise ValueError(f"{path}: policy expects observations of size {spec.observation_size}, "
                     f"the environment gives {observation_size}")
  consts = jax.tree.map(jnp.asarray, bundle)

  def act(obs):
    return jax.lax.stop_gradient(apply_mlp(spec, consts, obs))

  act.spec = spec  # type: ignore[attr-defined]
  return act


def from_brax(params: Any, observation_size: int, action_size: int, hidden: Sequence[int],
              activation: str = "swish", obs_clip: float = 0.0) -> tuple[PolicySpec, dict]:
  """(spec, bundle) from Brax PPO's ``(normalizer, policy, value)`` params
  (``obs_clip``: the run's ``ppo.obs_clip``)."""
  normalizer, policy = params[0], params[1]
  spec = PolicySpec(observation_size=int(observation_size), action_size=int(action_size),
                    hidden=tuple(int(h) for h in hidden), activation=activation, output="tanh_normal",
                    obs_clip=float(obs_clip))
  bundle = {"normalizer": {"mean": np.asarray(normalizer.mean), "std": np.asarray(normalizer.std)},
            "params": jax.tree.map(np.asarray, policy["params"])}
  return spec, bundle
