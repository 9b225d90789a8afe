"""Curricula: every stage validated up front; stages run in order, each
warm-started from the previous one's last checkpoint; stop targets; resume
skips finished stages."""

import pathlib

import jax
import numpy as np
import pytest
import yaml

from cassie_mjx import config, policy
from cassie_mjx.learning import checkpoints, curriculum
from cassie_mjx.learning import config as run_config
from cassie_mjx.tools import train

CONFIGS = run_config.DEFAULT_CONFIG.parent

def test_the_report_curriculum_is_the_reports(pi_low):
  data = config.load_yaml(CONFIGS / "dodge_report_curriculum.yaml")
  name, stages = curriculum.resolve(data, CONFIGS, [f"env.low_level_policy={pi_low}"])
  assert name == "dodge_report_curriculum"
  assert [s["name"] for s in stages] == ["1_dodge_setup1", "2_dodge_setup2", "3_dodge_setup3"]
  setups = [s["config"]["env"]["ball_setup"] for s in stages]
  assert setups[0]["speed"] == [1.75, 1.75] and setups[1]["speed"] == [1.75, 10.0]
  assert setups[2]["speed_up_to_distance"] and setups[2]["angle"][1] == pytest.approx(2 * np.pi)
  assert [s["config"]["env"]["fix_vy"] for s in stages] == [True, True, False]
  assert [s["config"]["stop"]["at_least"] for s in stages] == [0.98, 0.95, 0.90]


def test_the_clone_curriculum_fine_tunes_each_setups_clone(pi_low):
  """configs/dodge_clone_curriculum.yaml: the three setups over the pendulum π_L
  (setup 2 over its quicker hop), each stage a DAgger clone of the scripted
  π_H with the shipped π_H's teachers, then PPO with the normaliser held,
  no randomisation and no entropy bonus, to the issue's targets."""
  data = config.load_yaml(CONFIGS / "dodge_clone_curriculum.yaml")
  _, stages = curriculum.resolve(data, CONFIGS)
  assert [s["config"]["env"]["low_level_policy"] for s in stages] == [
      "low_level_pendulum", "low_level_pendulum_fast", "low_level_pendulum"]
  assert [s["config"]["env"]["fix_vy"] for s in stages] == [True, True, False]
  assert [(s["clone"]["toward"], s["clone"]["side"], s["clone"]["ramp"]) for s in stages] == [
      (0.5, "away", 1.0), (0.5, "away", 1.0), (0.0, "preferred", 1.0)]
  assert all(s["clone"]["envs"] == 128 and s["clone"]["iterations"] == 8 for s in stages)
  for s in stages:
    p = s["config"]["ppo"]
    assert (p["update_normalizer"], p["entropy_cost"], p["fresh_resets"]) == (False, 0.0, True)
    assert s["config"]["env"]["low_level"]["randomization"]["enabled"] is False
  assert [s["config"]["stop"]["at_least"] for s in stages] == [0.98, 0.95, 0.93]
  assert all(s["config"]["stop"]["confirm"] for s in stages)  # each stop waits for an evaluation
  assert "clone" not in curriculum.resolve(config.load_yaml(CONFIGS / "dodge_report_curriculum.yaml"), CONFIGS,
                                           [f"env.low_level_policy={pi_low}"])[1][0]


@pytest.mark.parametrize("name", ["dodge_setup1.yaml", "dodge_setup2.yaml", "dodge_setup3.yaml",
                                  "dodge_setup1_ball_path.yaml", "dodge_setup2_ball_path_fast.yaml",
                                  "dodge_setup3_ball_path.yaml"])
def test_the_setups_evaluations_last_until_every_episode_is_decided(name, pi_low):
  """``ppo.eval_episode_length``: a stop's evaluation counts each env's
  first episode as far as it got, so it must outlast the slowest ball of
  the setup (farthest, slowest, then ``pass_margin`` beyond the pelvis)
  plus ``end_after_pass``."""
  from cassie_mjx.learning import config as run_config
  cfg, env_cfg = run_config.resolve(config.apply_overrides(config.load_yaml(CONFIGS / name),
                                                         [f"env.low_level_policy={pi_low}"]))
  su = env_cfg.ball_setup
  latest = (su.distance[1] + env_cfg.pass_margin) / su.speed[0] + env_cfg.end_after_pass
  assert env_cfg.end_after_pass > 0 and 0 < cfg.ppo.eval_episode_length <= cfg.ppo.episode_length
  assert latest < cfg.ppo.eval_episode_length * env_cfg.low_level.core.ctrl_dt, (latest, name)


@pytest.mark.parametrize("data, message", [
    ({"stages": [{"config": "dodge_setup1.yaml", "clone": {"envs": 0}}]}, "stages[0].clone: envs must be >= 1"),
    ({"stages": [{"config": "dodge_setup1.yaml", "clone": {"side": "up"}}]}, "stages[0].clone: side must be one of"),
    ({"stages": [{"config": "dodge_setup1.yaml", "clone": {"envz": 3}}]}, "unknown key stages[0].clone.envz"),
    ({"stages": []}, "at least one stage"),
    ({"stages": [{"config": "nope.yaml"}]}, "stages[0] (nope.yaml): config file not found"),
    ({"stages": [{"config": "dodge_setup1.yaml", "set": ["ppo.num_envs=0"]}]}, "ppo.num_envs must be >= 1"),
    ({"stages": [{"config": "dodge_setup1.yaml", "stop": {"metrc": "dodged"}}]}, "unknown key stages[0].stop.metrc"),
    ({"stages": [{"config": "dodge_setup1.yaml"}], "speed": 3}, "unknown key speed"),
])
def test_bad_curricula_are_refused_before_training(data, message, pi_low):
  with pytest.raises(config.ConfigError) as e:
    curriculum.resolve(data, CONFIGS, [f"env.low_level_policy={pi_low}"])
  assert message in str(e.value)


def test_a_clone_stage_must_be_a_dodging_one():
  data = {"stages": [{"config": "quickstart_low_level_cpu.yaml", "clone": {}}]}
  with pytest.raises(config.ConfigError, match="stages.0..clone: a DAgger clone of the scripted π_H needs a "
                                               "dodging stage, got task 'low_level'"):
    curriculum.resolve(data, CONFIGS)


def test_dodge_config_names_a_missing_low_level_policy(tmp_path):
  with pytest.raises(config.ConfigError, match="low_level_policy: no policy folder"):
    run_config.resolve({"task": "dodge", "env": {"low_level_policy": str(tmp_path / "none")}})


def test_finished_stages_are_skipped_and_the_next_warm_starts(tiny_run, tmp_path):
  """A real curriculum run: stage "a" is conftest's tiny run (finished), so
  only stages "b" and "c" train (PPO, tiny), each starting from the previous
  stage's last checkpoint, c with its observation normaliser held
  (``ppo.update_normalizer: false``) and its action std reset
  (``ppo.warm_start_std``); a resume of the finished curriculum
  trains nothing."""
  import shutil
  from conftest import LOW_LEVEL_QUICKSTART, TINY_TRAIN, normalizer_count
  run = tmp_path / "run"
  shutil.copytree(tiny_run, run / "a")
  (run / "a" / checkpoints.FINISHED).write_text("{}")
  cur = tmp_path / "cur.yaml"
  stage = {"config": str(LOW_LEVEL_QUICKSTART)}
  cur.write_text(yaml.safe_dump({"run_name": "t", "stages": [dict(stage, name="a"), dict(stage, name="b"),
                                                           dict(stage, name="c", set=["ppo.update_normalizer=false",
                                                                                     "ppo.warm_start_std=0.2"])]}))
  one_epoch = ["--set", "ppo.num_timesteps=640", "--set", "ppo.num_evals=2"]
  train.main([str(cur), "--run-dir", str(run)] + TINY_TRAIN + one_epoch)
  a, b, c = run / "a", run / "b", run / "c"
  for r in (b, c):
    assert checkpoints.is_finished(r) and "all steps" in (r / checkpoints.FINISHED).read_text()
    assert int(checkpoints.latest_checkpoint(r).name) == 640
  before = int(checkpoints.latest_checkpoint(a).name)
  from brax.training.agents.ppo import checkpoint as ppo_ckpt
  (na, _, _), (nb, pb, _), (nc, pc, _) = (ppo_ckpt.load(str(checkpoints.latest_checkpoint(r))) for r in (a, b, c))
  # Stage b's observation statistics continue stage a's (warm start).
  assert normalizer_count(nb) == normalizer_count(na) + 640
  # Stage c starts from b's and, with update_normalizer false, keeps them
  # while its policy trains.
  assert normalizer_count(nc) == normalizer_count(nb)
  np.testing.assert_array_equal(np.asarray(nc.mean), np.asarray(nb.mean))
  np.testing.assert_array_equal(np.asarray(nc.std), np.asarray(nb.std))
  assert any(not np.array_equal(x, y) for x, y in zip(jax.tree.leaves(pb), jax.tree.leaves(pc)))
  # ... and with ppo.warm_start_std its action std started at 0.2 in every
  # state: one epoch of 16 Adam steps later the std half of its last layer
  # has near-zero weights and a bias still near softplus^-1(0.2 - 0.001).
  def std_half(p):
    last = p["params"][policy.output_layer(p["params"])]
    n = last["bias"].shape[0] // 2
    return np.asarray(last["kernel"])[:, n:], np.asarray(jax.nn.softplus(last["bias"][n:])) + 0.001
  (kb, sb), (kc, sc) = std_half(pb), std_half(pc)
  assert np.abs(kc).max() < 0.02 < np.abs(kb).max()
  np.testing.assert_allclose(sc, 0.2, rtol=0.05)
  assert int(checkpoints.latest_checkpoint(a).name) == before  # a was not retrained
  assert (b / "policy" / "network.json").is_file()
  assert (run / "curves.png").is_file()  # both stages on one step axis
  stored = yaml.safe_load((run / curriculum.CURRICULUM_FILE).read_text())
  assert [s["name"] for s in stored["stages"]] == ["a", "b", "c"]
  # timing.json: the seconds of the stages this invocation trained (a was
  # skipped), which a resume of the finished curriculum leaves as they are.
  spent = curriculum.timing(run)
  assert set(spent["stages"]) == {"b", "c"} and spent["clone_s"] == 0.0
  assert all(v["train_s"] > 0 for v in spent["stages"].values())
  assert spent["total_s"] == pytest.approx(sum(v["train_s"] for v in spent["stages"].values()))
  train.main(["--resume", str(run)])
  assert int(checkpoints.latest_checkpoint(b).name) == 640 and int(checkpoints.latest_checkpoint(c).name) == 640
  assert curriculum.timing(run) == spent
