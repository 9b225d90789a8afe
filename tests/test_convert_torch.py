"""PyTorch -> Flax conversion of the actor files the PyTorch Cassie RL
frameworks write: whole pickled modules of small look-alike classes, and
dicts, converted and compared with torch to 1e-5 on raw observations (so
the normaliser is tested too; LSTMs over 50 steps with the hidden state
carried). Bad or unsupported files stop with a one-line error that names
the key or class; pickled code never runs without an explicit opt-in."""

import importlib
import json
import os
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

torch = pytest.importorskip("torch")
nn = torch.nn

from cassie_mjx import policy  # noqa: E402
from cassie_mjx.tools import convert_torch

N_IN, N_OUT = 10, 3

# Look-alikes of the frameworks' actor classes, written into a package
# rl/policies/actors.py that the tests put on sys.path, so that whole
# pickled modules refer to rl.policies.actors.<Class> as the real files do.
ACTORS_SOURCE = '''
import torch
import torch.nn as nn
import torch.nn.functional as F


def _linears(sizes):
  return nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))


class Gaussian_FF_Actor(nn.Module):
  """apex: actor_layers, means, a learned log_stds layer, obs_mean/obs_std."""

  def __init__(self, n_in, n_out, layers=(16, 8), nonlinearity=F.relu, bounded=False):
    super().__init__()
    self.actor_layers = _linears((n_in,) + layers)
    self.means = nn.Linear(layers[-1], n_out)
    self.log_stds = nn.Linear(layers[-1], n_out)
    self.nonlinearity = nonlinearity
    self.bounded = bounded
    self.obs_mean, self.obs_std = 0.0, 1.0

  def forward(self, x):
    x = (x - self.obs_mean) / self.obs_std
    for layer in self.actor_layers:
      x = self.nonlinearity(layer(x))
    x = self.means(x)
    return torch.tanh(x) if self.bounded else x


class DiagonalGaussian(nn.Module):
  def __init__(self, n):
    super().__init__()
    self.logstd = nn.Parameter(torch.zeros(n))


class GaussianMLP(nn.Module):
  """Older apex: actor and critic in one module (head mean, critic_layers, vf, dist.logstd)."""

  def __init__(self, n_in, n_out, layers=(16, 8), nonlinearity="tanh", bounded=False):
    super().__init__()
    self.actor_layers = _linears((n_in,) + layers)
    self.mean = nn.Linear(layers[-1], n_out)
    self.critic_layers = _linears((n_in,) + layers)
    self.vf = nn.Linear(layers[-1], 1)
    self.dist = DiagonalGaussian(n_out)
    self.nonlinearity = torch.tanh if nonlinearity == "tanh" else F.relu
    self.bounded = bounded
    self.obs_mean, self.obs_std = None, None

  def forward(self, x):
    x = (x - self.obs_mean) / self.obs_std
    for layer in self.actor_layers:
      x = self.nonlinearity(layer(x))
    x = self.mean(x)
    return torch.tanh(x) if self.bounded else x


class FF_Actor(nn.Module):
  """Deterministic apex actor: head network_out, action tanh(x) * max_action."""

  def __init__(self, n_in, n_out, layers=(16, 8), nonlinearity=F.relu, max_action=1.0):
    super().__init__()
    self.actor_layers = _linears((n_in,) + layers)
    self.network_out = nn.Linear(layers[-1], n_out)
    self.nonlinearity = nonlinearity
    self.max_action = max_action

  def forward(self, x):
    for layer in self.actor_layers:
      x = self.nonlinearity(layer(x))
    return torch.tanh(self.network_out(x)) * self.max_action


class Net(nn.Module):
  """roadrunner's base: a Welford normaliser that starts never updated (count 1)."""

  def __init__(self):
    super().__init__()
    self.welford_state_mean = torch.zeros(1)
    self.welford_state_mean_diff = torch.ones(1)
    self.welford_state_n = 1

  def normalize_state(self, x):
    mean, diff = self.welford_state_mean, self.welford_state_mean_diff
    if self.welford_state_n == 1:
      mean, diff = torch.zeros(x.shape[-1]), torch.ones(x.shape[-1])
    return (x - mean) / torch.sqrt(diff / self.welford_state_n)


class FFActor(Net):
  """roadrunner feed-forward: layers.N, means, an std parameter, the activation by name."""

  def __init__(self, n_in, n_out, layers=(16, 8), nonlinearity="tanh", bounded=False):
    super().__init__()
    self.layers = _linears((n_in,) + layers)
    self.means = nn.Linear(layers[-1], n_out)
    self.std = nn.Parameter(torch.tensor(0.13), requires_grad=False)
    self.nonlinearity = getattr(torch, nonlinearity)
    self.bounded = bounded

  def forward(self, x):
    x = self.normalize_state(x)
    for layer in self.layers:
      x = self.nonlinearity(layer(x))
    x = self.means(x)
    return torch.tanh(x) if self.bounded else x


class LSTMActor(Net):
  """roadrunner LSTM: lstm (torch.nn.LSTM), means, an std parameter."""

  def __init__(self, n_in, n_out, layers=(8, 8), bounded=False):
    super().__init__()
    self.lstm = nn.LSTM(n_in, layers[0], len(layers))
    self.means = nn.Linear(layers[-1], n_out)
    self.std = nn.Parameter(torch.tensor(0.13), requires_grad=False)
    self.bounded = bounded

  def forward(self, seq):  # (T, n_in): one episode, the hidden state carried through it
    y, _ = self.lstm(self.normalize_state(seq)[:, None])
    y = self.means(y[:, 0])
    return torch.tanh(y) if self.bounded else y


class Actor_LSTM_v2(nn.Module):
  """Multi-biped controller: batch-first lstm, head mean_layer, a log_std parameter."""

  def __init__(self, n_in, n_out, hidden=8, num_layers=2):
    super().__init__()
    self.lstm = nn.LSTM(n_in, hidden, num_layers, batch_first=True)
    self.mean_layer = nn.Linear(hidden, n_out)
    self.log_std = nn.Parameter(torch.zeros(1, n_out))

  def forward(self, seq):
    y, _ = self.lstm(seq[None])
    return self.mean_layer(y[0])
'''


@pytest.fixture(scope="module")
def actors(tmp_path_factory):
  """The look-alike training code, importable as rl.policies.actors."""
  root = tmp_path_factory.mktemp("training_code")
  (root / "rl" / "policies").mkdir(parents=True)
  (root / "rl" / "__init__.py").write_text("")
  (root / "rl" / "policies" / "__init__.py").write_text("")
  (root / "rl" / "policies" / "actors.py").write_text(ACTORS_SOURCE)
  sys.path.insert(0, str(root))
  importlib.invalidate_caches()
  yield importlib.import_module("rl.policies.actors")
  sys.path.remove(str(root))
  for name in [n for n in sys.modules if n == "rl" or n.startswith("rl.")]:
    del sys.modules[name]


def _raw_obs(n, seed=0):
  """Raw observations: far from zero mean and unit scale, so a wrong
  normaliser shows."""
  rng = np.random.default_rng(seed)
  return (1.5 + 3.0 * rng.normal(size=(n, N_IN))).astype(np.float32)


def _torch_actions(actor, obs):
  with torch.no_grad():
    return actor(torch.from_numpy(obs)).numpy()


def _flax_actions(folder, obs):
  """An MLP folder's actions for a batch, or an LSTM folder's actions for
  the sequence ``obs`` with the hidden state carried from step to step."""
  spec, bundle = policy.load(folder)
  if spec.kind == "mlp":
    return np.asarray(jax.jit(policy.load_frozen(folder))(jnp.asarray(obs)))

  def run(bundle, seq):
    step = lambda carry, o: policy.apply_lstm(spec, bundle, carry, o)  # noqa: E731
    return jax.lax.scan(step, policy.make_module(spec).initial_carry(), seq)[1]

  return np.asarray(jax.jit(run)(bundle, jnp.asarray(obs)))


def _assert_same_actions(folder, actor, n=50, seed=1):
  obs = _raw_obs(n, seed)
  np.testing.assert_allclose(_flax_actions(folder, obs), _torch_actions(actor, obs), atol=1e-5)


def _trained_apex(actor):
  actor.obs_mean = torch.randn(N_IN) * 2
  actor.obs_std = torch.rand(N_IN) * 3 + 0.5
  return actor


def _trained_welford(actor, n=100):
  actor.welford_state_mean = torch.randn(N_IN) * 2
  actor.welford_state_mean_diff = (torch.rand(N_IN) * 3 + 0.5) ** 2 * n
  actor.welford_state_n = n
  return actor


def _welford_entries(actor):
  return {"welford_state_mean": actor.welford_state_mean, "welford_state_mean_diff": actor.welford_state_mean_diff,
          "welford_state_n": actor.welford_state_n}


def _assert_one_line(message):
  assert "\n" not in message and "\x1b" not in message, repr(message)


# ---------------------------------------------------------------------------
# Whole pickled modules (--trust).
# ---------------------------------------------------------------------------
# case: (build the actor, spec fields the file sets, phrases the notices hold)
MODULE_CASES = {
    "Gaussian_FF_Actor": (lambda a: _trained_apex(a.Gaussian_FF_Actor(N_IN, N_OUT)),
                          {"activation": "relu", "output": "linear"}, ["ignored (log-std): log_stds.weight"]),
    "Gaussian_FF_Actor tanh, bounded, scalar normaliser": (
        lambda a: a.Gaussian_FF_Actor(N_IN, N_OUT, nonlinearity=torch.tanh, bounded=True),
        {"activation": "tanh", "output": "tanh"}, ["Gaussian_FF_Actor.obs_mean has one value for every input"]),
    "Gaussian_FF_Actor, nn.ELU() instance": (lambda a: _trained_apex(a.Gaussian_FF_Actor(N_IN, N_OUT,
                                                                                     nonlinearity=nn.ELU())),
                                           {"activation": "elu"}, ["ignored (log-std): log_stds.weight"]),
    "GaussianMLP with its critic": (
        lambda a: _trained_apex(a.GaussianMLP(N_IN, N_OUT, nonlinearity="relu", bounded=True)),
        {"activation": "relu", "output": "tanh"},
        ["ignored (critic): critic_layers.0.weight, critic_layers.0.bias", "vf.bias", "dist.logstd"]),
    "FF_Actor tanh(x) * 1.7": (lambda a: a.FF_Actor(N_IN, N_OUT, max_action=1.7),
                               {"output": "tanh", "output_scale": 1.7}, ["no observation normaliser"]),
    "FFActor layers.N": (lambda a: _trained_welford(a.FFActor(N_IN, N_OUT, nonlinearity="relu", bounded=True)),
                         {"activation": "relu", "output": "tanh", "hidden": (16, 8)}, ["ignored (log-std): std"]),
    "LSTMActor": (lambda a: _trained_welford(a.LSTMActor(N_IN, N_OUT, bounded=True)),
                  {"kind": "lstm", "output": "tanh", "hidden": (8, 8)}, ["ignored (log-std): std"]),
}


@pytest.mark.parametrize("case", list(MODULE_CASES))
def test_whole_module_converts_with_trust(actors, tmp_path, case):
  build, fields, notices = MODULE_CASES[case]
  torch.manual_seed(0)
  actor = build(actors)
  f = tmp_path / "actor.pt"
  torch.save(actor, f)
  result = convert_torch.convert(f, tmp_path / "out", trust=True)
  _assert_same_actions(tmp_path / "out", actor)
  assert {k: getattr(result.spec, k) for k in fields} == fields
  for phrase in notices:
    assert any(phrase in n for n in result.notices), (phrase, result.notices)


def test_module_without_its_training_code(actors, tmp_path, monkeypatch):
  """Without the package that defines its class, the error says which
  global torch refused, why, and where the code must be importable."""
  f = tmp_path / "actor.pt"
  torch.save(actors.Gaussian_FF_Actor(N_IN, N_OUT), f)
  root = str(pathlib.Path(actors.__file__).parents[2])
  monkeypatch.setattr(sys, "path", [p for p in sys.path if p != root])
  for name in [n for n in sys.modules if n == "rl" or n.startswith("rl.")]:
    monkeypatch.delitem(sys.modules, name)
  with pytest.raises(convert_torch.ConversionError) as refused:
    convert_torch.convert(f, tmp_path / "out")
  msg = str(refused.value)
  _assert_one_line(msg)
  for phrase in ("torch refused a safe load", "global rl.policies.actors.Gaussian_FF_Actor", "--trust",
                 "package 'rl' is not importable here", "sys.path", "PYTHONPATH"):
    assert phrase in msg, (phrase, msg)
  with pytest.raises(convert_torch.ConversionError) as failed:
    convert_torch.convert(f, tmp_path / "out", trust=True)
  msg = str(failed.value)
  _assert_one_line(msg)
  for phrase in ("No module named 'rl'", "rl.policies.actors.Gaussian_FF_Actor", "PYTHONPATH"):
    assert phrase in msg, (phrase, msg)


def test_module_whose_class_the_training_code_lacks(actors, tmp_path, monkeypatch):
  """--trust with a package rl importable that does not define the file's
  class: the error says so and asks for the version that wrote the file."""
  f = tmp_path / "actor.pt"
  torch.save(actors.FF_Actor(N_IN, N_OUT), f)
  other = tmp_path / "other_code"
  (other / "rl" / "policies").mkdir(parents=True)
  for init in ("rl/__init__.py", "rl/policies/__init__.py"):
    (other / init).write_text("")
  (other / "rl" / "policies" / "actors.py").write_text("class Gaussian_FF_Actor:\n  pass\n")
  root = str(pathlib.Path(actors.__file__).parents[2])
  monkeypatch.setattr(sys, "path", [str(other)] + [p for p in sys.path if p != root])
  for name in [n for n in sys.modules if n == "rl" or n.startswith("rl.")]:
    monkeypatch.delitem(sys.modules, name)
  importlib.invalidate_caches()
  with pytest.raises(convert_torch.ConversionError) as failed:
    convert_torch.convert(f, tmp_path / "out", trust=True)
  msg = str(failed.value)
  _assert_one_line(msg)
  for phrase in ("--trust load failed (AttributeError", "does not define the file's rl.policies.actors.FF_Actor",
                 "the version of that code that wrote the file", "PYTHONPATH"):
    assert phrase in msg, (phrase, msg)


def test_legacy_format_module_names_its_class(actors, tmp_path):
  """A module saved in torch's pre-zip format: the refused class comes from
  torch's message, shown without its escape codes."""
  torch.manual_seed(8)
  actor = _trained_apex(actors.Gaussian_FF_Actor(N_IN, N_OUT))
  f = tmp_path / "legacy.pt"
  torch.save(actor, f, _use_new_zipfile_serialization=False)
  with pytest.raises(convert_torch.ConversionError,
                     match=r"global rl.policies.actors.Gaussian_FF_Actor.*--trust") as refused:
    convert_torch.convert(f, tmp_path / "out")
  _assert_one_line(str(refused.value))
  convert_torch.convert(f, tmp_path / "out", trust=True)
  _assert_same_actions(tmp_path / "out", actor)


@pytest.mark.parametrize("contents", [b"", b"not a file that torch wrote"], ids=["empty", "text"])
def test_file_torch_cannot_read(tmp_path, contents):
  f = tmp_path / "actor.pt"
  f.write_bytes(contents)
  with pytest.raises(convert_torch.ConversionError, match=r"torch cannot read it \(\w+Error.*torch.save") as refused:
    convert_torch.convert(f, tmp_path / "out")
  _assert_one_line(str(refused.value))
  assert str(refused.value).startswith(str(f))


class FFActor(nn.Module):
  """An OSU-apex-like Gaussian feed-forward actor, defined in this module."""

  def __init__(self, n_in=12, hidden=(32, 16), n_out=4):
    super().__init__()
    sizes = (n_in,) + hidden
    self.actor_layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))
    self.means = nn.Linear(hidden[-1], n_out)
    self.obs_mean = torch.randn(n_in)
    self.obs_std = torch.rand(n_in) + 0.5

  def forward(self, x):
    x = (x - self.obs_mean) / self.obs_std
    for layer in self.actor_layers:
      x = torch.relu(layer(x))
    return self.means(x)


def _obs(n, size, seed=0):
  return np.random.default_rng(seed).normal(size=(n, size)).astype(np.float32)


def test_whole_module_needs_trust(tmp_path):
  torch.manual_seed(1)
  actor = FFActor()
  f = tmp_path / "module.pt"
  torch.save(actor, f)
  with pytest.raises(convert_torch.ConversionError, match="--trust"):
    convert_torch.convert(f, tmp_path / "out")
  convert_torch.convert(f, tmp_path / "out", trust=True)
  act = policy.load_frozen(tmp_path / "out")
  obs = _obs(4, 12, seed=1)
  np.testing.assert_allclose(np.asarray(act(jnp.asarray(obs))),
                             actor(torch.from_numpy(obs)).detach().numpy(), atol=1e-5)


class _Evil:
  def __init__(self, path):
    self.path = path

  def __reduce__(self):
    return (os.system, (f"touch {self.path}",))


def test_pickled_code_does_not_run_without_trust(tmp_path):
  marker = tmp_path / "pwned"
  f = tmp_path / "evil.pt"
  torch.save({"state_dict": {}, "payload": _Evil(marker)}, f)
  with pytest.raises(convert_torch.ConversionError, match=r"global \w+\.system.*--trust") as refused:
    convert_torch.convert(f, tmp_path / "out")
  _assert_one_line(str(refused.value))
  assert not marker.exists()


# ---------------------------------------------------------------------------
# Dicts.
# ---------------------------------------------------------------------------
def test_mlp_state_dict_roundtrip(tmp_path):
  torch.manual_seed(0)
  actor = FFActor()
  f = tmp_path / "actor.pt"
  torch.save({"state_dict": actor.state_dict(), "obs_mean": actor.obs_mean, "obs_std": actor.obs_std}, f)
  spec = convert_torch.convert(f, tmp_path / "out").spec
  act = policy.load_frozen(tmp_path / "out")
  obs = _obs(16, 12)
  ref = actor(torch.from_numpy(obs)).detach().numpy()
  np.testing.assert_allclose(np.asarray(jax.jit(act)(jnp.asarray(obs))), ref, atol=1e-5)
  assert spec.hidden == (32, 16) and spec.activation == "relu"


# normaliser state of a roadrunner LSTM dict: (count, mean, sum of squares, a phrase of the notices)
WELFORD_CASES = {
    "never updated, shape (1,)": (1, torch.zeros(1), torch.ones(1), "welford_state_n is 1"),
    "never updated, full size": (1, torch.randn(N_IN), torch.rand(N_IN) + 1, "welford_state_n is 1"),
    "one value for every input": (37, torch.tensor([0.5]), torch.tensor([37 * 4.0]),
                                  "welford_state_mean has one value for every input"),
    "trained": (100, torch.randn(N_IN) * 2, (torch.rand(N_IN) * 3 + 0.5) ** 2 * 100, "ignored (metadata)"),
}


@pytest.mark.parametrize("case", list(WELFORD_CASES))
def test_lstm_dict_with_welford_normaliser(actors, tmp_path, case):
  count, mean, m2, phrase = WELFORD_CASES[case]
  torch.manual_seed(2)
  actor = actors.LSTMActor(N_IN, N_OUT)
  actor.welford_state_n, actor.welford_state_mean, actor.welford_state_mean_diff = count, mean, m2
  f = tmp_path / "lstm.pt"
  torch.save({"model_state_dict": actor.state_dict(), **_welford_entries(actor), "obs_dim": N_IN,
              "action_dim": N_OUT, "layers": [8, 8], "bounded": False, "learn_std": False, "std": 0.13,
              "model_class_name": "LSTMActor"}, f)
  result = convert_torch.convert(f, tmp_path / "out")
  _assert_same_actions(tmp_path / "out", actor)
  assert result.spec.kind == "lstm" and result.spec.output == "linear"
  assert any(phrase in n for n in result.notices), result.notices


def test_ff_dict_carries_its_activation_and_bound(actors, tmp_path):
  torch.manual_seed(3)
  actor = _trained_welford(actors.FFActor(N_IN, N_OUT, nonlinearity="tanh", bounded=True))
  f = tmp_path / "ff.pt"
  torch.save({"model_state_dict": actor.state_dict(), **_welford_entries(actor), "nonlinearity": "tanh",
              "bounded": True, "layers": [16, 8], "model_class_name": "FFActor"}, f)
  spec = convert_torch.convert(f, tmp_path / "out").spec
  _assert_same_actions(tmp_path / "out", actor)
  assert (spec.activation, spec.output, spec.hidden) == ("tanh", "tanh", (16, 8))


def test_training_checkpoint_loads_without_trust(actors, tmp_path):
  """actor_state_dict (lstm.*, mean_layer.*), the critic, optimiser states
  and numpy scalars: read by the safe loader, everything but the actor
  ignored and listed."""
  torch.manual_seed(4)
  actor = actors.Actor_LSTM_v2(N_IN, N_OUT)
  critic = nn.Sequential(nn.Linear(N_IN, 8), nn.ReLU(), nn.Linear(8, 1))
  opts = [torch.optim.Adam(m.parameters(), lr=1e-3) for m in (actor, critic)]
  obs = torch.from_numpy(_raw_obs(5))
  (actor(obs).square().mean() + critic(obs).square().mean()).backward()
  for opt in opts:
    opt.step()
  f = tmp_path / "checkpoint.pt"
  torch.save({"actor_state_dict": actor.state_dict(), "critic_state_dict": critic.state_dict(),
              "actor_optimizer_state_dict": opts[0].state_dict(),
              "critic_optimizer_state_dict": opts[1].state_dict(),
              "total_steps": np.int64(4096), "iteration": np.int64(2), "best_reward": np.float64(12.5)}, f)
  result = convert_torch.convert(f, tmp_path / "out")
  _assert_same_actions(tmp_path / "out", actor)
  notices = " | ".join(result.notices)
  for phrase in ("ignored (log-std): log_std", "ignored (critic): critic_state_dict",
                 "ignored (optimiser state): actor_optimizer_state_dict, critic_optimizer_state_dict",
                 "ignored (metadata): total_steps, iteration, best_reward", "no observation normaliser"):
    assert phrase in notices, (phrase, notices)


# state dicts that do not say their settings: given by the flags
FLAG_CASES = {
    "GaussianMLP state_dict, --activation tanh": (
        lambda a: _trained_apex(a.GaussianMLP(N_IN, N_OUT, nonlinearity="tanh")),
        lambda m: {"state_dict": m.state_dict(), "obs_mean": m.obs_mean, "obs_std": m.obs_std},
        {"activation": "tanh"}),
    "FF_Actor state_dict, --output tanh --output-scale 1.7": (
        lambda a: a.FF_Actor(N_IN, N_OUT, max_action=1.7), lambda m: m.state_dict(),
        {"output": "tanh", "output_scale": 1.7}),
}


@pytest.mark.parametrize("case", list(FLAG_CASES))
def test_state_dict_with_flags(actors, tmp_path, case):
  build, contents, flags = FLAG_CASES[case]
  torch.manual_seed(5)
  actor = build(actors)
  f = tmp_path / "sd.pt"
  torch.save(contents(actor), f)
  result = convert_torch.convert(f, tmp_path / "out", **flags)
  _assert_same_actions(tmp_path / "out", actor)
  assert any(n.startswith("the file does not say its") for n in result.notices), result.notices


def test_lstm_roundtrip(tmp_path):
  torch.manual_seed(2)
  n_in, hidden, n_out = 10, 24, 4
  lstm = nn.LSTM(n_in, hidden, num_layers=2, batch_first=True)
  means = nn.Linear(hidden, n_out)
  sd = {f"lstm.{k}": v for k, v in lstm.state_dict().items()}
  sd.update({f"means.{k}": v for k, v in means.state_dict().items()})
  mean, m2, n = torch.randn(n_in), torch.rand(n_in) * 50 + 5, 100
  f = tmp_path / "lstm.pt"
  torch.save({"model_state_dict": sd, "welford_state_mean": mean, "welford_state_mean_diff": m2,
              "welford_state_n": n, "obs_dim": n_in, "action_dim": n_out}, f)
  convert_torch.convert(f, tmp_path / "out")
  spec, bundle = policy.load(tmp_path / "out")
  obs = _obs(1, n_in * 6, seed=3).reshape(1, 6, n_in)
  x = (torch.from_numpy(obs) - mean) / torch.sqrt(m2 / n)
  ref = means(lstm(x)[0]).detach().numpy()[0]
  carry = policy.make_module(spec).initial_carry()
  outs = []
  for t in range(6):
    carry, a = policy.apply_lstm(spec, bundle, carry, jnp.asarray(obs[0, t]))
    outs.append(np.asarray(a))
  np.testing.assert_allclose(np.array(outs), ref, atol=1e-5)


def test_output_scale_is_written_only_where_it_is_not_1(actors, tmp_path):
  f = tmp_path / "ff.pt"
  torch.save(actors.FF_Actor(N_IN, N_OUT, max_action=1.7), f)
  convert_torch.convert(f, tmp_path / "scaled", trust=True)
  assert json.loads((tmp_path / "scaled" / "network.json").read_text())["output_scale"] == pytest.approx(1.7)
  torch.save(actors.FF_Actor(N_IN, N_OUT).state_dict(), f)
  convert_torch.convert(f, tmp_path / "plain")
  assert "output_scale" not in json.loads((tmp_path / "plain" / "network.json").read_text())


# ---------------------------------------------------------------------------
# Flags against the file.
# ---------------------------------------------------------------------------
def _relu_module(a, f):
  torch.save(a.Gaussian_FF_Actor(N_IN, N_OUT), f)
  return {"trust": True}


def _bounded_dict(a, f):
  m = a.FFActor(N_IN, N_OUT, bounded=True)
  torch.save({"model_state_dict": m.state_dict(), "bounded": True, "nonlinearity": "tanh"}, f)
  return {}


def _scaled_module(a, f):
  torch.save(a.FF_Actor(N_IN, N_OUT, max_action=1.7), f)
  return {"trust": True}


# case: (write the file, the contradicting flag, its error, the value it forces)
CONTRADICTIONS = {
    "--activation against nonlinearity": (
        _relu_module, {"activation": "tanh"},
        r"--activation tanh contradicts the file: Gaussian_FF_Actor.nonlinearity says relu.*--force",
        ("activation", "tanh")),
    "--output against bounded": (_bounded_dict, {"output": "linear"},
                                 r"--output linear contradicts the file: bounded says tanh", ("output", "linear")),
    "--output-scale against bounded": (_bounded_dict, {"output_scale": 2.0},
                                       r"--output-scale 2.0 contradicts the file: bounded says 1.0",
                                       ("output_scale", 2.0)),
    "--output-scale against max_action": (
        _scaled_module, {"output_scale": 2.0}, r"--output-scale 2.0 contradicts the file: FF_Actor.max_action says 1.7",
        ("output_scale", 2.0)),
}


@pytest.mark.parametrize("case", list(CONTRADICTIONS))
def test_flag_contradicting_the_file_is_an_error_unless_forced(actors, tmp_path, case):
  write, flag, error, (field, value) = CONTRADICTIONS[case]
  f = tmp_path / "actor.pt"
  kwargs = write(actors, f)
  with pytest.raises(convert_torch.ConversionError, match=error) as refused:
    convert_torch.convert(f, tmp_path / "out", **kwargs, **flag)
  _assert_one_line(str(refused.value))
  assert not (tmp_path / "out").exists()
  result = convert_torch.convert(f, tmp_path / "out", **kwargs, **flag, force=True)
  assert getattr(result.spec, field) == value
  assert any("(--force)" in n for n in result.notices), result.notices


def test_flag_agreeing_with_the_file_is_fine(actors, tmp_path):
  f = tmp_path / "actor.pt"
  torch.save(actors.FF_Actor(N_IN, N_OUT, max_action=1.7), f)
  spec = convert_torch.convert(f, tmp_path / "out", trust=True, activation="relu", output="tanh",
                               output_scale=1.7).spec
  assert (spec.activation, spec.output, spec.output_scale) == ("relu", "tanh", 1.7)


# ---------------------------------------------------------------------------
# Unsupported variants: one-line errors that name the key.
# ---------------------------------------------------------------------------
def _ff_sd():
  torch.manual_seed(6)
  return dict(FFActor().state_dict())


def _lstm_sd():
  torch.manual_seed(7)
  lstm, means = nn.LSTM(6, 8), nn.Linear(8, 2)
  return {**{f"lstm.{k}": v for k, v in lstm.state_dict().items()},
          **{f"means.{k}": v for k, v in means.state_dict().items()}}


def _with(sd, **changes):
  sd = dict(sd)
  for key, val in changes.items():
    if val is None:
      del sd[key.replace("__", ".")]
    else:
      sd[key.replace("__", ".")] = val
  return sd


# case: (the file's contents, convert's keyword arguments, the error)
BAD_FILES = {
    "unknown key": (lambda: _with(_ff_sd(), critic__weight=torch.zeros(3, 3)), {}, r"unexpected key 'critic.weight'"),
    "wrong shape": (lambda: _with(_ff_sd(), means__weight=torch.zeros(4, 99)), {},
                    r"means.weight in the state dict has shape \(4, 99\) .*expected \(actions, 16\)"),
    "hidden layer of the wrong width": (
        lambda: _with(_ff_sd(), actor_layers__1__weight=torch.zeros(16, 7)), {},
        r"actor_layers.1.weight in the state dict has shape \(16, 7\), expected \(16, 32\)"),
    "lstm key missing": (lambda: {"model_state_dict": _with(_lstm_sd(), lstm__bias_hh_l0=None)}, {},
                         r"missing key 'lstm.bias_hh_l0' in model_state_dict"),
    "normaliser of another size": (
        lambda: {"model_state_dict": _lstm_sd(), "welford_state_mean": torch.zeros(3),
                 "welford_state_mean_diff": torch.ones(3) * 5, "welford_state_n": 5}, {},
        r"welford_state_mean has shape \(3,\), expected \(6,\)"),
    "Welford state incomplete": (lambda: {"model_state_dict": _lstm_sd(), "welford_state_mean": torch.zeros(6)}, {},
                                 r"welford_state_mean needs welford_state_mean_diff and welford_state_n"),
    "zero std": (lambda: {"state_dict": _ff_sd(), "obs_std": torch.zeros(12)}, {}, r"obs_std gives a std that is zero"),
    "unknown activation": (lambda: {"model_state_dict": _ff_sd(), "nonlinearity": "softsign"}, {},
                           r"nonlinearity is 'softsign', which the converter cannot express"),
    "two output layers": (lambda: _with(_ff_sd(), mean__weight=torch.zeros(4, 16), mean__bias=torch.zeros(4)), {},
                          r"exactly one output layer .*found: mean, means"),
    "feed-forward and LSTM layers": (lambda: {**_ff_sd(), **_with(_lstm_sd(), means__weight=None, means__bias=None)},
                                     {}, r"both feed-forward \(actor_layers.0\) and LSTM layers"),
    "LSTMCell layers": (lambda: {"model_state_dict": {**_with(_ff_sd(), actor_layers__0__weight=None,
                                                               actor_layers__0__bias=None),
                                                      **{f"actor_layers.0.{k}": v for k, v in
                                                         nn.LSTMCell(12, 32).state_dict().items()}}}, {},
                        r"unexpected key 'actor_layers.0.weight_ih' in model_state_dict"),
    "a layer missing": (lambda: _with(_ff_sd(), actor_layers__1__weight=None, actor_layers__1__bias=None,
                                      actor_layers__2__weight=torch.zeros(16, 32),
                                      actor_layers__2__bias=torch.zeros(16)), {}, r"skips actor layer 1"),
    "two weight containers": (lambda: {"model_state_dict": _ff_sd(), "actor_state_dict": _ff_sd()}, {},
                              r"both 'model_state_dict' and 'actor_state_dict'"),
    "unread tensor beside the weights": (lambda: {"model_state_dict": _ff_sd(), "obs_scale": torch.ones(12)}, {},
                                         r"unexpected tensor 'obs_scale' of shape \(12,\)"),
    "obs_dim against the weights": (lambda: {"model_state_dict": _ff_sd(), "obs_dim": 44}, {},
                                    r"obs_dim is 44, but the weights give 12"),
    "--format against the weights": (lambda: {"model_state_dict": _lstm_sd()}, {"fmt": "mlp"},
                                     r"--format mlp, but model_state_dict holds an lstm actor"),
    "--activation on an LSTM": (lambda: {"model_state_dict": _lstm_sd()}, {"activation": "relu"},
                                r"--activation does not apply to an LSTM actor"),
    "numpy array (not a scalar)": (lambda: {"state_dict": _ff_sd(), "obs_mean": np.zeros(12)}, {},
                                   r"refused a safe load .*global numpy\._?core\.multiarray\._reconstruct.*--trust"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_unsupported_variant_is_named(tmp_path, case):
  contents, kwargs, error = BAD_FILES[case]
  f = tmp_path / "bad.pt"
  torch.save(contents(), f)
  with pytest.raises(convert_torch.ConversionError, match=error) as refused:
    convert_torch.convert(f, tmp_path / "out", **kwargs)
  _assert_one_line(str(refused.value))
  assert str(refused.value).startswith(str(f))
  assert not (tmp_path / "out").exists()


def test_cli_prints_notices_and_one_line_errors(actors, tmp_path, capsys):
  f = tmp_path / "actor.pt"
  torch.save(actors.GaussianMLP(N_IN, N_OUT).state_dict(), f)
  convert_torch.main([str(f), str(tmp_path / "out"), "--activation", "tanh"])
  out = capsys.readouterr().out
  assert "notice: ignored (critic): critic_layers.0.weight" in out and f"wrote {tmp_path / 'out'}" in out
  torch.save(actors.GaussianMLP(N_IN, N_OUT), f)
  with pytest.raises(SystemExit) as exit_:
    convert_torch.main([str(f), str(tmp_path / "out2")])
  err = capsys.readouterr().err
  assert exit_.value.code == 2 and err.count("\n") == 1 and "\x1b" not in err
  assert "rl.policies.actors.GaussianMLP" in err and "--trust" in err
