"""A converted foreign actor drives the MJX Cassie through the PD loop:
docs/pytorch_import.md's worked example, run as the page writes it, on one
env on the CPU; an LSTM's hidden state carried through a run; mappings of
the wrong size refused before anything compiles."""

import re
import shlex

import jax
import numpy as np
import pytest

torch = pytest.importorskip("torch")
nn = torch.nn

from cassie_mjx import policy  # noqa: E402
from cassie_mjx.sim import robot  # noqa: E402
from cassie_mjx.tools import convert_torch, foreign  # noqa: E402
from conftest import ROOT  # noqa: E402

PAGE = ROOT / "docs" / "pytorch_import.md"
N_OBS, N_ACT = 45, 10


class RoadrunnerFF(nn.Module):
  """A roadrunner-like feed-forward actor: layers.N, means, a Welford
  normaliser, tanh between layers, a bounded (tanh) output."""

  def __init__(self, seed):
    super().__init__()
    torch.manual_seed(seed)
    self.layers = nn.ModuleList([nn.Linear(N_OBS, 32), nn.Linear(32, 16)])
    self.means = nn.Linear(16, N_ACT)
    self.welford_state_n = 200
    self.welford_state_mean = torch.randn(N_OBS) * 0.5
    self.welford_state_mean_diff = (torch.rand(N_OBS) + 0.5) ** 2 * self.welford_state_n

  def save(self, path):
    torch.save({"model_state_dict": self.state_dict(), "welford_state_mean": self.welford_state_mean,
                "welford_state_mean_diff": self.welford_state_mean_diff, "welford_state_n": self.welford_state_n,
                "nonlinearity": "tanh", "bounded": True, "obs_dim": N_OBS, "action_dim": N_ACT,
                "layers": [32, 16], "model_class_name": "FFActor"}, path)

  def forward(self, x):
    x = (x - self.welford_state_mean) / torch.sqrt(self.welford_state_mean_diff / self.welford_state_n)
    for layer in self.layers:
      x = torch.tanh(layer(x))
    return torch.tanh(self.means(x))


def _page_blocks():
  """The worked example's shell command and Python code, as the page has them."""
  text = PAGE.read_text()
  example = text[text.index("### Worked example"):]
  (command,) = re.findall(r"```bash\n(.*?)\n```", example, re.S)
  (code,) = re.findall(r"```python\n(.*?)\n```", example, re.S)
  return command, code


def _torch_actions(actor, obs):
  with torch.no_grad():
    return actor(torch.from_numpy(np.array(obs, np.float32))).numpy()


def test_worked_example_drives_cassie_with_the_converted_network(tmp_path, monkeypatch, capsys):
  command, code = _page_blocks()
  words = shlex.split(command)
  assert words[:3] == ["python", "-m", "cassie_mjx.tools.convert_torch"], command
  monkeypatch.chdir(tmp_path)
  actor = RoadrunnerFF(seed=0)
  actor.save(tmp_path / words[3])
  convert_torch.main(words[3:])
  namespace = {}
  exec(compile(code, str(PAGE), "exec"), namespace)  # pylint: disable=exec-used
  run = namespace["run"]
  assert "80 control steps (2.00 s at 40.0 Hz): states finite" in capsys.readouterr().out

  assert run.finite and run.qpos.shape[0] == 81 and run.actions.shape == (80, N_ACT)
  # The network's actions, on what the mapping made of the sensors, went to the PD servos.
  np.testing.assert_allclose(run.actions, _torch_actions(actor, run.observations), atol=1e-5)
  lo, hi = (foreign.pd_loop(namespace["core"]).mj_model.actuator_ctrlrange[:, i] for i in (0, 1))
  np.testing.assert_allclose(run.targets, np.clip(robot.NEUTRAL_MOTORS + run.actions, lo, hi), atol=1e-6)
  np.testing.assert_allclose(run.observations[:, 0], run.qpos[:-1, 2], atol=1e-6)  # height first
  assert np.abs(run.actions).max() > 0.05

  # Another network of the same layout: another trajectory (the same compiled rollout).
  other = RoadrunnerFF(seed=1)
  other.save(tmp_path / "other.pt")
  convert_torch.convert(tmp_path / "other.pt", tmp_path / "other")
  run2 = foreign.drive(tmp_path / "other", namespace["observe"], seconds=2.0, core=namespace["core"])
  assert run2.finite
  np.testing.assert_allclose(run2.actions, _torch_actions(other, run2.observations), atol=1e-5)
  assert np.abs(run2.qpos - run.qpos).max() > 1e-2


def test_lstm_actor_keeps_its_hidden_state_through_the_run(tmp_path):
  """A converted LSTM, driven for 0.2 s: at each step, the action torch's
  LSTM gives for the whole observation sequence so far."""
  torch.manual_seed(3)
  n_obs = 42
  lstm, means = nn.LSTM(n_obs, 8), nn.Linear(8, N_ACT)
  sd = {**{f"lstm.{k}": v for k, v in lstm.state_dict().items()},
        **{f"means.{k}": v for k, v in means.state_dict().items()}}
  torch.save({"model_state_dict": sd, "welford_state_n": 1, "welford_state_mean": torch.zeros(1),
              "welford_state_mean_diff": torch.ones(1), "bounded": True}, tmp_path / "lstm.pt")
  convert_torch.convert(tmp_path / "lstm.pt", tmp_path / "lstm")

  def proprioception(r):
    keys = ("quat", "gyro", "linvel", "motor_pos", "motor_vel", "passive_pos", "passive_vel")
    return jax.numpy.concatenate([r[k] for k in keys])

  run = foreign.drive(tmp_path / "lstm", proprioception, seconds=0.2)
  assert run.finite and len(run.actions) == 6
  with torch.no_grad():
    y, _ = lstm(torch.from_numpy(np.array(run.observations))[:, None])
    want = torch.tanh(means(y[:, 0])).numpy()
  np.testing.assert_allclose(run.actions, want, atol=1e-5)
  assert np.abs(np.diff(run.actions, axis=0)).max() > 1e-4


def _folder(tmp_path, n_obs, n_act):
  spec = policy.PolicySpec(observation_size=n_obs, action_size=n_act, hidden=(4,), activation="relu",
                           output="linear")
  params = policy.make_module(spec).init(jax.random.PRNGKey(0), np.zeros(n_obs))["params"]
  return policy.save(tmp_path / "pol", spec,
                     {"normalizer": {"mean": np.zeros(n_obs), "std": np.ones(n_obs)}, "params": params})


def test_mappings_of_the_wrong_size_are_named(tmp_path):
  def gyro_only(r):
    return r["gyro"]

  with pytest.raises(ValueError, match=r"observation mapping gyro_only returns shape \(3,\), expected \(42,\)"):
    foreign.drive(_folder(tmp_path, 42, 10), gyro_only)
  with pytest.raises(ValueError, match=r"action mapping neutral_offsets .* the policy has 4 actions"):
    foreign.drive(_folder(tmp_path, 3, 4), gyro_only)
  with pytest.raises(ValueError, match=r"observation mapping <lambda> fails .*KeyError: 'pelvis_z'.*height"):
    foreign.drive(_folder(tmp_path, 42, 10), lambda r: r["pelvis_z"])
