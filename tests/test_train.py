"""train.py end to end on a tiny config: run dir, logs, checkpoints, export,
resume; and the one-line errors for bad input."""

import csv

import pytest
import yaml

from cassie_mjx import config, policy, training

@pytest.fixture(scope="module")
def run(tiny_run):
  return tiny_run


def test_run_directory_contents(run):
  cfg = yaml.safe_load((run / "config.yaml").read_text())
  assert cfg["task"] == "low_level" and cfg["ppo"]["num_envs"] == 8
  assert cfg["env"]["randomization"]["enabled"] is False  # resolved, defaults filled in
  rows = list(csv.DictReader(open(run / "progress.csv")))
  assert len(rows) == 2 and "eval/episode_reward" in rows[0]
  assert "eval/episode_reward/motor_pos" in rows[0]  # every reward term is logged
  assert training.latest_checkpoint(run) is not None
  assert list((run / "tb").iterdir())


def test_exported_policy_loads_frozen(run):
  act = policy.load_frozen(run / "policy", observation_size=139)
  import jax.numpy as jnp
  a = act(jnp.zeros(139))
  assert a.shape == (10,) and float(abs(a).max()) <= 1.0
  with pytest.raises(ValueError, match="expects observations of size 139"):
    policy.load_frozen(run / "policy", observation_size=50)


def test_resume_continues_from_last_checkpoint(run):
  before = int(training.latest_checkpoint(run).name)
  training.main(["--resume", str(run), "--set", "ppo.num_timesteps=1280"])
  after = int(training.latest_checkpoint(run).name)
  assert after > before
  rows = list(csv.DictReader(open(run / "progress.csv")))
  steps = [int(r["step"]) for r in rows]
  assert steps == sorted(steps) and steps[-1] == after


def test_truncated_policy_file_is_reported(run, tmp_path):
  import shutil
  bad = tmp_path / "bad_policy"
  shutil.copytree(run / "policy", bad)
  data = (bad / "params.msgpack").read_bytes()
  (bad / "params.msgpack").write_bytes(data[: len(data) // 2])
  with pytest.raises(ValueError, match="truncated"):
    policy.load(bad)


@pytest.mark.parametrize("args, message", [
    (["configs/nope.yaml"], "config file not found"),
    (["configs/quickstart_cpu.yaml", "--set", "ppo.num_envs=-4"], "ppo.num_envs must be >= 1"),
    (["configs/quickstart_cpu.yaml", "--set", "ppo.bogus=1"], "unknown key ppo.bogus"),
    (["configs/quickstart_cpu.yaml", "--set", "task=fly"], "unknown task 'fly'"),
    (["configs/quickstart_cpu.yaml", "--set", "env.command_range=5"], "command_range must be in"),
    (["--resume", "/nonexistent/run"], "not a run directory"),
])
def test_cli_errors_are_one_line(args, message, capsys, monkeypatch):
  monkeypatch.chdir(training.DEFAULT_CONFIG.parent.parent)
  with pytest.raises(SystemExit) as e:
    training.main(args)
  assert e.value.code == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and message in err[0], err


def test_resolve_rejects_bad_env_key():
  with pytest.raises(config.ConfigError, match="env: unknown key|unknown key env.wings"):
    training.resolve({"task": "low_level", "env": {"wings": 2}})


def test_eval_cli_refuses_a_non_policy_folder(tmp_path, capsys):
  import importlib.util
  spec = importlib.util.spec_from_file_location("eval_cli", training.DEFAULT_CONFIG.parent.parent / "eval.py")
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  with pytest.raises(SystemExit) as e:
    mod.main([str(tmp_path)])
  assert e.value.code == 2
  assert "neither a run directory" in capsys.readouterr().err
