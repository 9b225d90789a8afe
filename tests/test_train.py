"""train.py end to end on a tiny config: run dir, logs, checkpoints, export,
resume; and the one-line errors for bad input."""

import contextlib
import csv
import pathlib
import threading
import time

import jax
import numpy as np
import pytest
import yaml

import cassie_mjx
from cassie_mjx import config, policy
from cassie_mjx.learning import checkpoints, ppo
from cassie_mjx.learning import config as run_config
from cassie_mjx.learning import run as training_run
from cassie_mjx.tools import train

@pytest.fixture(scope="module")
def run(tiny_run):
  return tiny_run


def test_run_directory_contents(run):
  cfg = yaml.safe_load((run / "config.yaml").read_text())
  assert cfg["task"] == "low_level" and cfg["ppo"]["num_envs"] == 8
  assert cfg["env"]["randomization"]["enabled"] is False  # resolved, defaults filled in
  rows = list(csv.DictReader(open(run / "progress.csv")))
  assert [int(r["step"]) for r in rows] == [640, 1280] and "episode/sum_reward" in rows[0]  # one row per epoch
  assert float(rows[0]["episode/count"]) >= 8  # episodes of 16 steps ended in each epoch  assert {float(r["training/entropy_cost"]) for r in rows} == {pytest.approx(cfg["ppo"]["entropy_cost"])}
  assert "episode/reward/motor_pos" in rows[0]  # every reward term is logged
  assert "episode/jumps" in rows[0] and "training/policy_loss" in rows[0]
  newest = checkpoints.latest_checkpoint(run)
  from cassie_mjx.learning import ppo
  assert int(newest.name) == 1280 and ppo.state_saved(newest)
  assert sorted(p.name for p in (newest / ppo.STATE_DIR).iterdir() if p.is_dir()) == [ppo.ENVS_ITEM, ppo.TRAIN_ITEM]
  assert list((run / "tb").iterdir())
  assert (run / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # drawn at the end of the run


def test_curves_cli(run, tmp_path, capsys):
  from cassie_mjx.learning import curves
  out = tmp_path / "c.png"
  assert curves.main([str(run), str(run), "--out", str(out)]) == 0  # two "stages" end to end
  assert out.stat().st_size > 10_000
  assert curves.main([str(tmp_path / "nowhere")]) == 2
  assert "no progress.csv" in capsys.readouterr().err


def test_curves_draw_each_reward_term_once():
  """A GPU run's progress.csv (training episodes and the evaluation after
  every epoch in one file): the reward panel holds the env's four terms,
  not the evaluator's ``_std`` columns beside them."""
  from conftest import ROOT
  from cassie_mjx.learning import curves
  rows = curves.read_csv(ROOT / "docs" / "results" / "training" / "setup2_scratch_progress.csv")
  assert any("eval/episode_reward/agreement_std" in r for r in rows)
  assert curves.reward_terms(rows) == ["agreement", "collision", "dodge", "hop_timing"]


def test_exported_policy_loads_frozen(run):
  act = policy.load_frozen(run / "policy", observation_size=139)
  import jax.numpy as jnp
  a = act(jnp.zeros(139))
  assert a.shape == (10,) and float(abs(a).max()) <= 1.0
  with pytest.raises(ValueError, match="expects observations of size 139"):
    policy.load_frozen(run / "policy", observation_size=50)


def test_a_checkpoint_counts_once_its_training_state_is_written(run, tmp_path):
  """A run killed after orbax committed a checkpoint's parameters but before
  orbax finalised its training state (none yet, or orbax's temporary folder)
  resumes from the checkpoint before (exactly); a run whose checkpoints hold
  parameters only (Brax's ppo.train) resumes from the newest."""
  import shutil
  from cassie_mjx.learning import ppo
  copy = tmp_path / "run"
  shutil.copytree(run, copy)
  newest = checkpoints.latest_checkpoint(copy)
  state = newest / ppo.STATE_DIR
  state.rename(newest / (ppo.STATE_DIR + ".orbax-checkpoint-tmp-1"))  # as a kill in orbax's write leaves it
  assert not ppo.state_saved(newest) and int(checkpoints.latest_checkpoint(copy).name) == 640
  shutil.rmtree(newest / (ppo.STATE_DIR + ".orbax-checkpoint-tmp-1"))
  assert int(checkpoints.latest_checkpoint(copy).name) == 640
  for d in (copy / "checkpoints").iterdir():
    shutil.rmtree(d / ppo.STATE_DIR, ignore_errors=True)
  assert checkpoints.latest_checkpoint(copy) == newest


def test_a_damaged_training_state_is_reported(run, tmp_path):
  """A training state with truncated files, or one of another network or of
  other shapes, is an error that names its item's folder (the trainer then
  says what it restores); orbax leaves no temporary folder behind."""
  import shutil

  import jax
  import jax.numpy as jnp
  from cassie_mjx.learning import ppo
  src = checkpoints.latest_checkpoint(run) / ppo.STATE_DIR
  bad = tmp_path / "bad" / ppo.STATE_DIR
  shutil.copytree(src, bad)
  for f in (bad / ppo.TRAIN_ITEM / "d").iterdir():
    f.write_bytes(f.read_bytes()[:10])
  template = {"w": jax.ShapeDtypeStruct((1, 3), jnp.float32)}
  with pytest.raises(ValueError, match=f"{ppo.STATE_DIR}/train: unreadable training state"):
    ppo.read_state(bad, ppo.TRAIN_ITEM, template)
  with pytest.raises(ValueError, match=f"{ppo.STATE_DIR}/train: saved for another training setup"):
    ppo.read_state(src, ppo.TRAIN_ITEM, template)
  other = tmp_path / "other" / ppo.STATE_DIR
  ppo.write_state(other, {ppo.TRAIN_ITEM: {"w": jnp.zeros((1, 4))}})
  assert ppo.state_saved(other.parent)
  with pytest.raises(ValueError, match=r"train: w has shape \(1, 4\), this run needs \(1, 3\)"):
    ppo.read_state(other, ppo.TRAIN_ITEM, template)
  assert [p.name for p in other.parent.iterdir()] == [ppo.STATE_DIR]  # orbax's temporary folder renamed


def test_resume_from_a_training_state_in_the_npz_format_names_the_file(run, tmp_path, capsys):
  """A checkpoint whose training state is an npz file (the format before
  orbax) is refused with one line that names the file and its format."""
  import shutil
  from cassie_mjx.learning import ppo
  copy = tmp_path / "run"
  shutil.copytree(run, copy)
  (copy / checkpoints.FINISHED).unlink(missing_ok=True)
  for d in (copy / "checkpoints").iterdir():
    shutil.rmtree(d / ppo.STATE_DIR)
    (d / ppo.NPZ_STATE).write_bytes(b"PK")
  with pytest.raises(SystemExit) as e:
    train.main(["--resume", str(copy)])
  assert e.value.code == 2
  err = capsys.readouterr().err.strip().splitlines()
  npz = checkpoints.latest_checkpoint(copy) / ppo.NPZ_STATE
  assert len(err) == 1 and f"{npz}: a training state written in the npz format" in err[0], err


def test_a_training_state_checkpoint_of_one_process_among_several(run, tmp_path, monkeypatch):
  """Process 0 of a multi-host run writes the training state alone (orbax
  limited to that process, compat item 4): it reads back unchanged."""
  import jax
  from cassie_mjx.learning import ppo
  src = checkpoints.latest_checkpoint(run) / ppo.STATE_DIR
  saved = ppo.read_arrays(src, ppo.TRAIN_ITEM)
  monkeypatch.setattr(jax, "process_count", lambda: 2)
  out = tmp_path / ppo.STATE_DIR
  ppo.write_state(out, {ppo.TRAIN_ITEM: saved})  # names with "/" read back as the same names
  back = ppo.read_arrays(out, ppo.TRAIN_ITEM)
  monkeypatch.undo()
  assert sorted(back) == sorted(saved)
  for k, v in saved.items():
    assert back[k].dtype == v.dtype and back[k].tobytes() == v.tobytes(), k


def test_resume_with_other_networks_is_a_one_line_error(run, tmp_path, capsys):
  import shutil
  copy = tmp_path / "run"
  shutil.copytree(run, copy)
  (copy / checkpoints.FINISHED).unlink(missing_ok=True)
  with pytest.raises(SystemExit) as e:
    train.main(["--resume", str(copy), "--set", "ppo.policy_hidden=[16]"])
  assert e.value.code == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and "saved for another training setup" in err[0] and "--resume" in err[0], err


def test_init_from_names_a_checkpoint_and_refuses_other_networks(run, tmp_path, capsys):
  """--init-from takes a run directory (its newest complete checkpoint) or a
  checkpoint folder; parameters for other network sizes stop the new run
  with one line that names the entry, before it trains. (The warm start
  itself is the curriculum's, tested in test_curriculum.py.)"""
  from conftest import LOW_LEVEL_QUICKSTART, TINY_TRAIN
  newest = checkpoints.latest_checkpoint(run)
  assert checkpoints.init_checkpoint(run) == newest and checkpoints.init_checkpoint(newest) == newest
  with pytest.raises(config.ConfigError, match="neither a checkpoint folder"):
    checkpoints.init_checkpoint(tmp_path)
  new = tmp_path / "new"
  with pytest.raises(SystemExit) as e:
    train.main([str(LOW_LEVEL_QUICKSTART), "--run-dir", str(new), "--init-from", str(run)] + TINY_TRAIN
                  + ["--set", "ppo.policy_hidden=[16, 16]"])
  assert e.value.code == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and err[0].startswith("train.py: error: warm start from"), err
  assert "policy['params']['hidden_0']" in err[0] and "(32,), this run's networks need (16,)" in err[0], err
  assert not (new / "checkpoints").exists()  # stopped before anything trained
  with pytest.raises(SystemExit) as e:
    train.main(["--resume", str(run), "--init-from", str(run)])
  assert e.value.code == 2 and "use one of them" in capsys.readouterr().err
  with pytest.raises(SystemExit) as e:
    train.main([str(run_config.DEFAULT_CONFIG.parent / "dodge_report_curriculum.yaml"), "--init-from", str(run)])
  assert e.value.code == 2 and "--init-from takes a single-stage config" in capsys.readouterr().err


def test_init_from_takes_a_policy_folder_or_a_shipped_name(tmp_path, capsys):
  """--init-from also takes a policy folder, by path or by its shipped name
  (either form); a policy of another task stops the run with one line
  that names the flag, before anything is built; anything else is named
  with what --init-from takes."""
  pendulum = policy.ASSETS / "low_level_pendulum"
  for name in ("low_level_pendulum", "shipped:low_level_pendulum", str(pendulum)):
    assert checkpoints.init_checkpoint(name) == pendulum
  with pytest.raises(config.ConfigError, match="--init-from nothing_here: neither a checkpoint folder .* "
                                               "nor a shipped policy \\(low_level_pendulum, "):
    checkpoints.init_checkpoint("nothing_here")
  with pytest.raises(SystemExit) as e:
    train.main([str(run_config.DEFAULT_CONFIG), "--run-dir", str(tmp_path / "new"), "--init-from",
                   "low_level_pendulum"])
  assert e.value.code == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert err == ["train.py: error: --init-from low_level_pendulum: a policy of task 'low_level'; "
                 "this config trains task 'dodge'"], err
  assert not (tmp_path / "new").exists()


def test_a_policy_warm_start_holds_the_folder_s_policy_and_normaliser():
  """policy_warm_start: Brax's (normaliser, policy, value) from a shipped
  policy folder; exported again (what train.py writes at a run's end) it
  is the same policy, the normaliser counts WARM_START_COUNT observations
  and normalises as the folder's does, and the value network is the fresh
  one given. A clip or observation size that differs is refused, naming it."""
  from brax.training.acme import running_statistics, specs  # pylint: disable=import-outside-toplevel
  from conftest import normalizer_count  # pylint: disable=import-outside-toplevel
  spec, bundle = policy.load("low_level_pendulum")
  n = spec.observation_size
  fresh_norm = running_statistics.init_state(specs.Array((n,), np.dtype("float32")))
  value = {"params": {"hidden_0": {"kernel": np.ones((n, 4), np.float32)}}}
  params = checkpoints.policy_warm_start("low_level_pendulum", (fresh_norm, None, value), obs_clip=spec.obs_clip)
  assert params[2] is value and normalizer_count(params[0]) == checkpoints.WARM_START_COUNT
  spec2, bundle2 = policy.from_brax(params, n, spec.action_size, spec.hidden, obs_clip=spec.obs_clip)
  assert spec2 == spec
  for a, b in zip(jax.tree.leaves(bundle2), jax.tree.leaves(bundle)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  x = np.random.default_rng(0).normal(size=(3, n)).astype(np.float32)
  np.testing.assert_allclose(np.asarray(running_statistics.normalize(x, params[0])),
                             (x - bundle["normalizer"]["mean"]) / bundle["normalizer"]["std"], rtol=1e-5, atol=1e-5)
  with pytest.raises(ValueError, match="ppo.obs_clip is 5"):
    checkpoints.policy_warm_start("low_level_pendulum", (fresh_norm, None, value), obs_clip=5.0)
  small = running_statistics.init_state(specs.Array((n - 1,), np.dtype("float32")))
  with pytest.raises(ValueError, match=f"the policy observes {n} numbers, this run's env {n - 1}"):
    checkpoints.policy_warm_start("low_level_pendulum", (small, None, value), obs_clip=spec.obs_clip)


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
    (["configs/quickstart_low_level_cpu.yaml", "--set", "ppo.num_envs=-4"], "ppo.num_envs must be >= 1"),
    (["configs/quickstart_low_level_cpu.yaml", "--set", "ppo.bogus=1"], "unknown key ppo.bogus"),
    (["configs/quickstart_low_level_cpu.yaml", "--set", "task=fly"], "unknown task 'fly'"),
    (["configs/quickstart_low_level_cpu.yaml", "--set", "env.command_range=5"], "command_range must be in"),
    (["--resume", "/nonexistent/run"], "not a run directory"),
    (["configs/quickstart_low_level_cpu.yaml", "--time-budget", "-5"], "--time-budget must be > 0"),
    (["configs/quickstart_low_level_cpu.yaml", "--set", "ppo.num_envs"], "expected key=value"),
    (["configs/quickstart_low_level_cpu.yaml", "--set", "ppo.num_envs=lots"], "ppo.num_envs: expected an integer"),
    (["configs/quickstart_low_level_cpu.yaml", "--set", "ppo.discounting=1.5"], "ppo.discounting must be in (0, 1]"),
    (["configs/quickstart_low_level_cpu.yaml", "--set", "ppo.batch_size=7"], "must be a multiple of ppo.num_envs"),
    (["configs/quickstart_low_level_cpu.yaml", "--set", "env.core.scene.timestep=0"], "scene.timestep must be in"),
    (["configs/quickstart_cpu.yaml", "--set", "env.a_dist_min=20"], "need a_dist_scale > a_dist_min"),
    (["configs/quickstart_cpu.yaml", "--set", "env.ball_setup.distance=[9, 4]"], "ball_setup.distance must be [low, high]"),
    (["configs/quickstart_cpu.yaml", "--set", "env.low_level.action_scale=0.5"], "low_level.action_scale: π_L"),
    (["configs/quickstart_cpu.yaml", "--set", "stop.at_least=high"], "stop.at_least: expected a number"),
    (["configs/quickstart_cpu.yaml", "--set", "ppo.eval_episode_length=151"],
     "ppo.eval_episode_length must be in [0, ppo.episode_length = 150]"),
    (["configs/quickstart_cpu.yaml", "--set", "stop.confirm=maybe"], "stop.confirm: expected"),
])
def test_cli_errors_are_one_line(args, message, capsys, monkeypatch):
  monkeypatch.chdir(run_config.DEFAULT_CONFIG.parent.parent)
  with pytest.raises(SystemExit) as e:
    train.main(args)
  assert e.value.code == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and message in err[0], err


def test_malformed_yaml_is_reported_with_its_line(tmp_path, capsys):
  bad = tmp_path / "bad.yaml"
  bad.write_text("task: low_level\nppo: {num_envs: 8\n")
  with pytest.raises(SystemExit) as e:
    train.main([str(bad)])
  assert e.value.code == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and "malformed YAML (line" in err[0]


def test_an_entropy_schedule_trains_on_the_compiled_epoch_of_a_constant_bonus(run, tmp_path):
  """``ppo.entropy_cost_end``: the bonus's weight halves by the second of
  two epochs; the weight is an input of the epoch, so this run's epoch is
  the tiny run's compiled program (from the persistent cache)."""
  from conftest import LOW_LEVEL_QUICKSTART, TINY_TRAIN  # pylint: disable=import-outside-toplevel
  train.main([str(LOW_LEVEL_QUICKSTART), "--run-dir", str(tmp_path / "sched")] + TINY_TRAIN
             + ["--set", "ppo.entropy_cost_end=0.0"])
  rows = list(csv.DictReader(open(tmp_path / "sched" / "progress.csv")))
  first, second = (float(r["training/entropy_cost"]) for r in rows)
  constant = float(next(csv.DictReader(open(run / "progress.csv")))["training/entropy_cost"])
  assert first == pytest.approx(constant) and second == pytest.approx(constant / 2)


def test_the_entropy_schedule_is_linear_over_the_run_and_checked():
  p = run_config.PPOConfig(num_timesteps=1000, entropy_cost=0.01, entropy_cost_end=0.001)
  assert [p.entropy_cost_at(s) for s in (0, 500, 1000, 2000)] == pytest.approx([0.01, 0.0055, 0.001, 0.001])
  assert run_config.PPOConfig(entropy_cost=0.01).entropy_cost_at(10**9) == 0.01  # null: constant
  with pytest.raises(ValueError, match="ppo.entropy_cost and ppo.entropy_cost_end must be >= 0"):
    run_config.PPOConfig(entropy_cost_end=-0.1)


def test_resolve_rejects_bad_env_key():
  with pytest.raises(config.ConfigError, match="env: unknown key|unknown key env.wings"):
    run_config.resolve({"task": "low_level", "env": {"wings": 2}})


def test_eval_cli_refuses_a_non_policy_folder(tmp_path, capsys):
  with pytest.raises(SystemExit) as e:
    _eval_cli().main([str(tmp_path)])
  assert e.value.code == 2
  assert "neither a run directory" in capsys.readouterr().err


def _eval_cli():
  """eval.py's CLI (eval.py is a thin wrapper of cassie_mjx.tools.evaluate)."""
  from cassie_mjx.tools import evaluate  # pylint: disable=import-outside-toplevel
  return evaluate


def _actions(folder, obs):
  return np.asarray(jax.vmap(policy.load_frozen(folder, observation_size=obs.shape[-1]))(obs))


def test_any_checkpoint_exports_as_a_policy_folder(run, tmp_path):
  """The run's last checkpoint exports to the policy train.py wrote at its
  end (same actions, same task.yaml); an earlier one to another policy."""
  steps = sorted(d for d in (run / "checkpoints").iterdir() if d.name.isdigit())
  assert [int(d.name) for d in steps][-2:] == [640, 1280]
  obs = np.random.default_rng(0).normal(size=(5, 139)).astype(np.float32)
  last = checkpoints.export_checkpoint(steps[-1], tmp_path / "last")
  assert last == tmp_path / "last" / "policy"
  np.testing.assert_allclose(_actions(last, obs), _actions(run / "policy", obs), atol=1e-6)
  assert (last / policy.TASK_FILE).read_text() == (run / "policy" / policy.TASK_FILE).read_text()
  first = checkpoints.export_checkpoint(steps[-2], tmp_path / "first")
  assert not np.allclose(_actions(first, obs), _actions(last, obs), atol=1e-6)
  with pytest.raises(FileNotFoundError, match="not a checkpoint folder"):
    checkpoints.export_checkpoint(run, tmp_path / "x")
  import shutil  # pylint: disable=import-outside-toplevel
  alone = tmp_path / "copied" / "checkpoints" / steps[-1].name
  shutil.copytree(steps[-1], alone)
  with pytest.raises(FileNotFoundError, match="config.yaml is missing"):
    checkpoints.export_checkpoint(alone, tmp_path / "y")


@pytest.mark.parametrize("cli", ["eval.py", "eval_low_level"])
def test_eval_clis_take_a_checkpoint(cli, run, tmp_path, monkeypatch, capsys):
  """Both evaluation commands export a checkpoint's policy into --out (or,
  for eval.py, RUN/eval_STEP) and evaluate that folder, recording the
  checkpoint. The evaluation itself is replaced here (it is tested in
  test_eval_low_level.py); the export is real."""
  from cassie_mjx.tasks.low_level import evaluate as eval_low_level  # pylint: disable=import-outside-toplevel
  from cassie_mjx.tools import eval_low_level as eval_low_level_cli  # pylint: disable=import-outside-toplevel
  seen = {}

  def fake_evaluate(policy_dir, *args, checkpoint=None, **kwargs):
    seen.update(policy=pathlib.Path(policy_dir), checkpoint=checkpoint, out=args[2] if len(args) > 2 else None)
    return {"policy": str(policy_dir)}

  monkeypatch.setattr(eval_low_level, "evaluate", fake_evaluate)
  ckpt = checkpoints.latest_checkpoint(run)
  out = tmp_path / "ev"
  if cli == "eval.py":
    _eval_cli().main([str(ckpt), "--episodes", "1", "--out", str(out)])
  else:
    eval_low_level_cli.main([str(ckpt), "--episodes", "1", "--out", str(out)])
  assert seen["policy"] == out / "policy" and str(seen["checkpoint"]) == str(ckpt) and str(seen["out"]) == str(out)
  obs = np.zeros((1, 139), np.float32)
  np.testing.assert_allclose(_actions(seen["policy"], obs), _actions(run / "policy", obs), atol=1e-6)
  assert "policy exported to" in "".join(capsys.readouterr())


def test_eval_cli_puts_another_pi_low_under_a_dodging_policy(monkeypatch, capsys):
  """--low-level sets the π_L of the dodging evaluation (its reference
  adopted from the folder), by name like the target; a π_L refuses the
  dodging flags, naming the flag. The evaluation is replaced
  (test_eval_dodge.py runs it); the config is real."""
  from cassie_mjx.tasks.dodge import evaluate as eval_dodge  # pylint: disable=import-outside-toplevel
  seen = {}
  monkeypatch.setattr(eval_dodge, "evaluate",
                      lambda pol, setup, *a, env_config=None, **k: seen.update(setup=setup, cfg=env_config) or {})
  _eval_cli().main(["dodge_setup3", "--episodes", "1", "--low-level", "low_level_pendulum_fast"])
  assert seen["setup"] == 3 and seen["cfg"].low_level_policy == "low_level_pendulum_fast"
  assert seen["cfg"].low_level.jump.crouch_height == 0.86 and eval_dodge.setup_of(seen["cfg"]) == 3
  for extra in (["--low-level", "low_level_pendulum_fast"], ["--setup", "2"], ["--randomize"]):
    with pytest.raises(SystemExit) as e:
      _eval_cli().main(["low_level_pendulum"] + extra)
    assert e.value.code == 2
    assert capsys.readouterr().err.strip() == (f"eval.py: error: {extra[0]} applies to a dodging policy (π_H); "
                                               "low_level_pendulum is a low-level policy (π_L)")
  with pytest.raises(SystemExit) as e:
    _eval_cli().main(["dodge_setup3", "--low-level", "/no/such/pi_low"])
  assert e.value.code == 2 and "no policy folder" in capsys.readouterr().err


def test_eval_cli_names_the_missing_run_config_of_a_lone_checkpoint(run, tmp_path, capsys):
  import shutil  # pylint: disable=import-outside-toplevel
  ckpt = checkpoints.latest_checkpoint(run)
  alone = tmp_path / "checkpoints" / ckpt.name
  shutil.copytree(ckpt, alone)
  with pytest.raises(SystemExit) as e:
    _eval_cli().main([str(alone)])
  assert e.value.code == 2
  assert "config.yaml is missing" in capsys.readouterr().err


def test_logger_stops_at_target_and_budget(tmp_path):
  log = training_run._Logger(tmp_path, total=100, start_step=10, stop=run_config.StopConfig("dodged", 0.9))
  log(10, {"eval/episode_dodged": 0.95})  # the row of the step resumed from never stops a run
  log(15, {"eval/episode_dodged": 0.5})
  with pytest.raises(training_run.TargetReached, match="dodged = 0.950 >= 0.9 at 25 steps"):
    log(25, {"episode/dodged": 0.95, "training/sps": 2.0})
  log.close()
  log = training_run._Logger(tmp_path / "confirm", total=100, start_step=10, stop=run_config.StopConfig("dodged", 0.9))
  assert not log.needs_confirmation(10, {"episode/dodged": 0.95})  # the step resumed from
  assert not log.needs_confirmation(15, {"episode/dodged": 0.85})
  assert log.needs_confirmation(15, {"episode/dodged": np.float32(0.95), "training/sps": 2.0})
  assert not log.needs_confirmation(15, {"episode/dodged": 0.95, "eval/episode_dodged": 0.5})  # evaluated already
  log(15, {"episode/dodged": 0.95, "eval/episode_dodged": 0.75})  # the evaluation has the last word
  with pytest.raises(training_run.TargetReached, match=r"eval/episode_dodged = 0.920 >= 0.9 at 20 steps"):
    log(20, {"episode/dodged": 0.91, "eval/episode_dodged": 0.92})
  log.close()
  unconfirmed = training_run._Logger(tmp_path / "confirm", total=100, start_step=10,
                                 stop=run_config.StopConfig("dodged", 0.9, confirm=False))
  assert not unconfirmed.needs_confirmation(15, {"episode/dodged": 0.95})
  unconfirmed.close()
  log = training_run._Logger(tmp_path, total=100, start_step=25, time_budget=1e-3)  # resumed at 25
  with pytest.raises(training_run.BudgetReached):
    log(30, {"training/sps": 1.0})
  log.close()
  rows = list(csv.DictReader(open(tmp_path / "progress.csv")))
  assert [int(r["step"]) for r in rows] == [10, 15, 25, 30]  # every row kept, columns merged
  assert rows[2]["episode/dodged"] == "0.95" and rows[2]["training/sps"] == "2.0"
  assert rows[-1]["eval/episode_dodged"] == "" and rows[-1]["training/sps"] == "1.0"
  # The next epoch is estimated from this one's time without its
  # compilation: 50 s into a 60-s budget, after an epoch of 45 s of which
  # 40 s compiled, one more epoch (about 5 s) fits; without that it would not.
  for compile_s, stops in ((40.0, False), (0.0, True)):
    (tmp_path / str(compile_s)).mkdir()
    log = training_run._Logger(tmp_path / str(compile_s), total=100, start_step=0, time_budget=60.0)
    log.t0, log.t_last = time.time() - 50.0, time.time() - 45.0
    try:
      log(10, {"training/compile_s": compile_s} if compile_s else {})
      stopped = False
    except training_run.BudgetReached:
      stopped = True
    log.close()
    assert stopped == stops, compile_s
  # Resumed from an older checkpoint (the newer one was lost): the rows of
  # the epochs that will run again are dropped.
  training_run._Logger(tmp_path, total=100, start_step=15).close()
  assert [int(r["step"]) for r in csv.DictReader(open(tmp_path / "progress.csv"))] == [10, 15]


def test_default_quickstart_uses_the_shipped_pendulum_low_level_policy():
  """`python train.py` with no argument trains configs/quickstart_cpu.yaml,
  over the manifest's default π_L."""
  from cassie_mjx import shipped  # pylint: disable=import-outside-toplevel
  from cassie_mjx.tasks.dodge import env as dodge
  assert run_config.DEFAULT_CONFIG.name == "quickstart_cpu.yaml" and run_config.DEFAULT_CONFIG.is_file()
  cfg, env_cfg = run_config.resolve(config.load_yaml(run_config.DEFAULT_CONFIG))
  assert cfg.task == "dodge" and env_cfg.low_level_policy == "low_level_pendulum" == shipped.default_low_level()
  assert policy.folder(env_cfg.low_level_policy) == \
      pathlib.Path(cassie_mjx.__file__).resolve().parent / "assets" / "policies" / "low_level_pendulum"
  dodge.check_low_level_match(env_cfg)  # the shipped π_L was trained with these settings


def test_num_envs_must_split_over_the_devices(monkeypatch):
  p = run_config.PPOConfig(num_envs=32, num_eval_envs=32, batch_size=32)
  assert ppo.devices_used(p) == 1  # this CPU
  import jax
  monkeypatch.setattr(jax, "local_device_count", lambda: 3)
  with pytest.raises(config.ConfigError, match=r"ppo.num_envs \(32\) must be a multiple of the 3 devices"):
    ppo.devices_used(p)
  assert ppo.devices_used(run_config.PPOConfig(num_envs=32, num_eval_envs=32, batch_size=32,
                                                  max_devices_per_host=2)) == 2


@contextlib.contextmanager
def _eval_unroll_traces():
  """The names of the threads in which Brax's evaluation rollout
  (``generate_eval_unroll``) was traced, and so compiled, inside the block."""
  traced = []
  def record(event, _secs, fun_name="", **_):
    if event == "/jax/core/compile/jaxpr_trace_duration" and fun_name == "generate_eval_unroll":
      traced.append(threading.current_thread().name)
  jax.monitoring.register_event_duration_secs_listener(record)
  try:
    yield traced
  finally:  # the listener would otherwise outlive the test in this worker
    jax.monitoring.unregister_event_duration_listener(record)


def test_run_evals_logs_evaluations_whose_reward_is_the_weighted_terms(tiny_run, tmp_path):
  """``ppo.run_evals: true`` (the default; the low-level quickstart uses it):
  Brax's evaluator runs before the first epoch and after every epoch, and
  its ``eval/`` columns land in progress.csv beside the training ones. The
  evaluation's summed reward is the weighted sum of its summed reward terms
  (the env's reward is exactly that), its episodes last 1 to
  ``episode_length`` steps, and the training itself is untouched: the same
  first epoch as ``tiny_run`` (same config and seed, no evaluations). The
  evaluation rollout compiles once for both evaluations, here on first use
  (``ppo.compile_eval_early: false``; the stop test below compiles it ahead)."""
  import math

  from conftest import LOW_LEVEL_QUICKSTART, TINY_TRAIN

  run_dir = tmp_path / "evals"
  with _eval_unroll_traces() as traced:
    train.main([str(LOW_LEVEL_QUICKSTART), "--run-dir", str(run_dir)] + TINY_TRAIN
                  + ["--set", "ppo.run_evals=true", "--set", "ppo.num_timesteps=640", "--set", "ppo.num_evals=2",
                     "--set", "ppo.compile_eval_early=false", "--set", "ppo.eval_episode_length=6"])
  assert len(traced) == 1, "the evaluation rollout was traced (and compiled) again for the second evaluation"
  rows = {int(r["step"]): r for r in csv.DictReader(open(run_dir / "progress.csv"))}
  assert sorted(rows) == [0, 640]  # the evaluation before training, then one epoch
  scales = yaml.safe_load((run_dir / "config.yaml").read_text())["env"]["reward"]  # resolved: every term
  for step, r in rows.items():
    total = float(r["eval/episode_reward"])
    terms = {k: float(r[f"eval/episode_reward/{k}"]) for k in scales}
    weighted = sum(scales[k] * v for k, v in terms.items())
    assert math.isfinite(total) and total == pytest.approx(weighted, rel=1e-4, abs=1e-4), (step, total, weighted)
    # ppo.eval_episode_length (16, the training episodes' length, without
    # it); the stop test below compiles the same evaluation (from the cache)
    assert 1.0 <= float(r["eval/avg_episode_length"]) <= 6.0
  assert rows[0]["episode/sum_reward"] == ""  # step 0 is the evaluation alone
  # Evaluations take no step of training: the first epoch is tiny_run's.
  first = {int(r["step"]): r for r in csv.DictReader(open(tiny_run / "progress.csv"))}[640]
  assert rows[640]["episode/sum_reward"] == first["episode/sum_reward"]
  assert rows[640]["training/policy_loss"] == first["training/policy_loss"]


def test_evaluations_last_eval_episode_length_or_an_episode():
  p = run_config.PPOConfig(episode_length=16)
  assert p.evaluation_length == 16 and run_config.PPOConfig(episode_length=16, eval_episode_length=6).evaluation_length == 6


def test_a_stop_on_training_episodes_waits_for_an_evaluation(tiny_run, tmp_path):
  """``stop`` with ``run_evals: false`` (``stop.confirm``, the default): when
  the training episodes reach the target, the evaluator plays the
  checkpoint's own parameters (for ``ppo.eval_episode_length`` steps) before
  the run may stop, its columns land in that epoch's row, and finished.json
  names the evaluation's figure. The first epoch is tiny_run's (same config
  and seed): evaluating takes no step of training. The evaluator's rollout
  was traced (and compiled) once, in the background thread that
  ``ppo.compile_eval_early`` (the default) starts with the run."""
  import json

  from conftest import LOW_LEVEL_QUICKSTART, TINY_TRAIN

  run_dir = tmp_path / "stop"
  with _eval_unroll_traces() as traced:
    train.main([str(LOW_LEVEL_QUICKSTART), "--run-dir", str(run_dir)] + TINY_TRAIN
                  + ["--set", "stop.metric=reward/motor_pos", "--set", "stop.at_least=-1e9",
                     "--set", "ppo.eval_episode_length=6"])
  assert len(traced) == 1 and traced[0].startswith("cassie-eval-compile"), traced
  rows = list(csv.DictReader(open(run_dir / "progress.csv")))
  assert [int(r["step"]) for r in rows] == [640]  # stopped after the first of two epochs
  # The evaluation ran 6 steps (ppo.eval_episode_length), not the 16 of an episode.
  assert float(rows[0]["eval/episode_reward/motor_pos"]) > -1e9 and 1.0 <= float(rows[0]["eval/avg_episode_length"]) <= 6.0
  reason = json.loads((run_dir / checkpoints.FINISHED).read_text())["reason"]
  assert reason.startswith("eval/episode_reward/motor_pos = ") and reason.endswith(">= -1000000000.0 at 640 steps")
  first = {int(r["step"]): r for r in csv.DictReader(open(tiny_run / "progress.csv"))}[640]
  assert rows[0]["training/policy_loss"] == first["training/policy_loss"]
  assert "eval/episode_reward/motor_pos" not in first  # tiny_run has no stop rule: no evaluation


def test_sigkill_at_a_random_moment_then_resume(tiny_run, tmp_path):
  """A real train.py process killed with SIGKILL at a random moment after its
  first checkpoint leaves only complete checkpoints; its step-640 checkpoint
  is bit-identical to the uninterrupted run's (tiny_run: same config and
  seed); --resume from it continues in epochs of the original size, and
  the resumed run's next checkpoint (parameters, optimiser, normaliser,
  every env's state) and progress row are bit-identical to the
  uninterrupted run's; a budget stop leaves the run resumable."""
  import os
  import random
  import shutil
  import signal
  import subprocess
  import sys
  import time

  import numpy as np
  from brax.training.agents.ppo import checkpoint as ppo_ckpt
  from conftest import LOW_LEVEL_QUICKSTART, ROOT, TINY_TRAIN
  from cassie_mjx.learning import ppo

  run_dir = tmp_path / "killed"
  more = ["--set", "ppo.num_timesteps=3200", "--set", "ppo.num_evals=6",  # 5 epochs of 640 steps
          "--set", "ppo.keep_checkpoints=5"]
  proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), str(LOW_LEVEL_QUICKSTART),
                           "--run-dir", str(run_dir)] + TINY_TRAIN + more,
                          cwd=tmp_path, env=dict(os.environ), stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE)
  try:
    deadline = time.time() + 600
    def first_whole():  # the first checkpoint with its training state finalised (it lands last)
      c = checkpoints.latest_checkpoint(run_dir)
      return c is not None and ppo.state_saved(c)

    while not first_whole() and proc.poll() is None and time.time() < deadline:
      time.sleep(0.2)
    assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
    time.sleep(random.Random().uniform(0.0, 1.5))  # anywhere in a later epoch or checkpoint write
    proc.send_signal(signal.SIGKILL)
  finally:
    proc.kill()
    proc.wait()
  assert proc.returncode == -signal.SIGKILL
  assert not checkpoints.is_finished(run_dir)

  newest = checkpoints.latest_checkpoint(run_dir)
  assert newest is not None and int(newest.name) % 640 == 0
  ppo_ckpt.load(str(newest))  # complete: it loads
  by_step = lambda run: {int(d.name): d for d in (run / "checkpoints").iterdir() if d.name.isdigit()}  # noqa: E731
  ours, ref = by_step(run_dir)[640], by_step(tiny_run)[640]
  for x, y in zip(jax_leaves(ppo_ckpt.load(str(ours))), jax_leaves(ppo_ckpt.load(str(ref))), strict=True):
    np.testing.assert_array_equal(x, y)

  # Resume from step 640 (later checkpoints, if the kill came later, are
  # dropped: the uninterrupted run to compare with ends at 1280); a
  # 1-second budget stops it after one more epoch of 640 steps.
  for step, d in by_step(run_dir).items():
    if step > 640:
      shutil.rmtree(d)
  train.main(["--resume", str(run_dir), "--set", "ppo.keep_checkpoints=1", "--time-budget", "1"])
  after = checkpoints.latest_checkpoint(run_dir)
  assert not checkpoints.is_finished(run_dir)  # stopped by the budget: resumable
  assert int(after.name) == 1280
  assert list(by_step(run_dir)) == [1280]  # keep_checkpoints=1
  ref = by_step(tiny_run)[1280]
  for item in (ppo.TRAIN_ITEM, ppo.ENVS_ITEM):
    a, b = ppo.read_arrays(after / ppo.STATE_DIR, item), ppo.read_arrays(ref / ppo.STATE_DIR, item)
    assert sorted(a) == sorted(b) and len(a) > 10, item
    for k in a:
      assert a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes(), (item, k)
  rows = list(csv.DictReader(open(run_dir / "progress.csv")))
  assert [int(r["step"]) for r in rows] == [640, 1280]  # no epoch logged twice
  tiny_rows = {int(r["step"]): r for r in csv.DictReader(open(tiny_run / "progress.csv"))}
  assert float(tiny_rows[640]["training/compile_s"]) > 0  # the first epoch compiled
  uninterrupted = tiny_rows[1280]
  differ = {k for k in rows[-1] if rows[-1][k] != uninterrupted[k]}
  # The same epoch, timed differently (and compiled again by the new process).
  assert differ <= {"wall_s", "run_wall_s", "training/sps", "training/compile_s"}, differ
  # The run's own clock goes on across the resume: the first command's seconds, then the second's.
  assert float(rows[1]["run_wall_s"]) == pytest.approx(float(rows[0]["run_wall_s"]) + float(rows[1]["wall_s"]),
                                                       abs=0.02)
  assert float(rows[-1]["training/compile_s"]) > 0 and uninterrupted["training/compile_s"] == ""
  # The exported policy is the one of the last checkpoint.
  saved = ppo_ckpt.load(str(after))
  exported = policy.load(run_dir / "policy")[1]
  np.testing.assert_allclose(np.asarray(exported["normalizer"]["mean"]), np.asarray(saved[0].mean), atol=1e-6)


def jax_leaves(tree):
  import jax
  import numpy as np
  return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def test_stops_that_process_0_decides_alone_are_refused_with_several_processes(monkeypatch, capsys):
  """Brax runs the progress callback on process 0 only: a time budget or a
  success target would stop process 0 and leave the others waiting."""
  import jax
  training_run.check_multi_process(10.0, run_config.StopConfig(metric="dodged"))  # one process: fine
  monkeypatch.setattr(jax, "process_count", lambda: 2)
  with pytest.raises(config.ConfigError, match=r"--time-budget needs a single process \(2 processes here\)"):
    training_run.check_multi_process(10.0, run_config.StopConfig())
  with pytest.raises(config.ConfigError, match=r"stop.metric \('dodged'\) needs a single process"):
    training_run.check_multi_process(None, run_config.StopConfig(metric="dodged", at_least=0.9))
  training_run.check_multi_process(None, run_config.StopConfig())  # step budget only: fine
  with pytest.raises(SystemExit):
    train.main(["configs/dodge_report_curriculum.yaml"])  # its stages stop at success targets
  assert "stop.metric ('dodged') needs a single process" in capsys.readouterr().err


def test_multi_host_environment_is_passed_to_jax_distributed(monkeypatch, capsys):
  """jax reads only JAX_COORDINATOR_ADDRESS; train.py passes the process
  count and id on (the two-host example of docs/performance.md)."""
  import jax
  seen = []
  monkeypatch.setattr(jax.distributed, "initialize", lambda *a, **k: seen.append((a, k)))
  monkeypatch.delenv("JAX_COORDINATOR_ADDRESS", raising=False)
  train._maybe_init_distributed()
  assert seen == []  # single host: nothing to start
  monkeypatch.setenv("JAX_COORDINATOR_ADDRESS", "10.0.0.1:1234")
  monkeypatch.setenv("JAX_NUM_PROCESSES", "2")
  monkeypatch.setenv("JAX_PROCESS_ID", "1")
  train._maybe_init_distributed()
  assert seen == [(("10.0.0.1:1234",), {"num_processes": 2, "process_id": 1})]
  monkeypatch.setenv("JAX_PROCESS_ID", "first")
  with pytest.raises(SystemExit):
    train.main(["configs/quickstart_low_level_cpu.yaml"])
  assert "JAX_PROCESS_ID must be an integer, got 'first'" in capsys.readouterr().err


def test_epoch_inputs_are_strongly_typed():
  """A weakly typed leaf (from a Python scalar in an env's state) would make
  the next epoch call compile again: ppo._strong retypes it, same values."""
  import jax.numpy as jnp
  import numpy as np
  from cassie_mjx.learning import ppo
  weak = jnp.asarray(0.5) * 2  # weak_type=True
  tree = ppo._strong({"w": weak, "s": jnp.ones(3, jnp.float32), "i": jnp.asarray(3)})
  assert weak.weak_type and not any(x.weak_type for x in tree.values())
  assert tree["w"].dtype == weak.dtype and float(tree["w"]) == 1.0
  np.testing.assert_array_equal(np.asarray(tree["s"]), np.ones(3))
