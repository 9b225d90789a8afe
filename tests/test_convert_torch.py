"""PyTorch -> Flax conversion: outputs match to 1e-5; bad files give errors
that name the problem; pickled code never runs without an explicit opt-in."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

torch = pytest.importorskip("torch")
nn = torch.nn

from cassie_mjx import convert_torch, policy  # noqa: E402


class FFActor(nn.Module):
  """An OSU-apex-like Gaussian feed-forward actor."""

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


def test_mlp_state_dict_roundtrip(tmp_path):
  torch.manual_seed(0)
  actor = FFActor()
  f = tmp_path / "actor.pt"
  torch.save({"state_dict": actor.state_dict(), "obs_mean": actor.obs_mean, "obs_std": actor.obs_std}, f)
  spec = convert_torch.convert(f, tmp_path / "out")
  act = policy.load_frozen(tmp_path / "out")
  obs = _obs(16, 12)
  ref = actor(torch.from_numpy(obs)).detach().numpy()
  np.testing.assert_allclose(np.asarray(jax.jit(act)(jnp.asarray(obs))), ref, atol=1e-5)
  assert spec.hidden == (32, 16) and spec.activation == "relu"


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
  with pytest.raises(convert_torch.ConversionError, match="trust"):
    convert_torch.convert(f, tmp_path / "out")
  assert not marker.exists()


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


def test_unknown_key_is_named(tmp_path):
  actor = FFActor()
  sd = dict(actor.state_dict())
  sd["critic.weight"] = torch.zeros(3, 3)
  f = tmp_path / "bad.pt"
  torch.save(sd, f)
  with pytest.raises(convert_torch.ConversionError, match="critic.weight"):
    convert_torch.convert(f, tmp_path / "out")


def test_wrong_shape_is_named(tmp_path):
  actor = FFActor()
  sd = dict(actor.state_dict())
  sd["means.weight"] = torch.zeros(4, 99)
  f = tmp_path / "shape.pt"
  torch.save(sd, f)
  with pytest.raises(convert_torch.ConversionError, match=r"means.weight has shape \(4, 99\)"):
    convert_torch.convert(f, tmp_path / "out")


def test_lstm_missing_key_is_named(tmp_path):
  lstm = nn.LSTM(6, 8)
  sd = {f"lstm.{k}": v for k, v in lstm.state_dict().items() if k != "bias_hh_l0"}
  sd.update({"means.weight": torch.zeros(2, 8), "means.bias": torch.zeros(2)})
  f = tmp_path / "lstm_bad.pt"
  torch.save({"model_state_dict": sd}, f)
  with pytest.raises(convert_torch.ConversionError, match="lstm.bias_hh_l0"):
    convert_torch.convert(f, tmp_path / "out")
