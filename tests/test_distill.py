"""Behaviour cloning of the scripted π_H (cassie_mjx.learning.distill): real MJX
rollouts of the dodging env (2 episodes of 6 steps), a real fit, a real
Brax checkpoint that a PPO warm start and eval.py read."""

import dataclasses
import json
import os
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cassie_mjx
from cassie_mjx import config, policy
from cassie_mjx.learning import checkpoints, curriculum, distill
from cassie_mjx.learning import config as run_config
from cassie_mjx.tools import train

ROOT = pathlib.Path(cassie_mjx.__file__).resolve().parent.parent


def _cfg(pi_low, extra=()):
  data = config.apply_overrides(config.load_yaml(ROOT / "configs" / "dodge_setup1.yaml"), [
      f"env.low_level_policy={pi_low}", "env.ball_setup.distance=[5.0,5.3]", "env.ball_setup.speed=[6,6]",
      "ppo.policy_hidden=[32]", "ppo.value_hidden=[16]", *extra])
  return run_config.resolve(data)


@pytest.fixture(scope="module")
def distilled(pi_low, tmp_path_factory):
  # With the ball-path observation and graded hop labels (setup 3's recipe).
  cfg, env_cfg = _cfg(pi_low, ["env.ball_path_obs=true"])
  out = tmp_path_factory.mktemp("distill") / "run"
  summary = distill.distill(cfg, env_cfg, out, envs=2, steps=6, iterations=2, fit_steps=300, minibatch=64,
                            std=0.3, seed=0, side="left", ramp=1.0, toward=0.25, log=lambda *_: None)
  return cfg, env_cfg, out, summary


def test_distill_writes_a_run_that_warm_starts_ppo_and_evaluates(distilled):
  cfg, env_cfg, out, summary = distilled
  assert [r["beta"] for r in summary["iterations"]] == [1.0, 0.5]
  assert summary["iterations"][1]["samples"] > summary["iterations"][0]["samples"] > 0  # DAgger aggregates
  assert json.loads((out / "distill.json").read_text())["clone_episodes"] == 2
  # --init-from finds the checkpoint, and its networks are the run's.
  ckpt = checkpoints.init_checkpoint(out)
  from brax.training.agents.ppo import checkpoint as ppo_ckpt
  norm, pol, val = ppo_ckpt.load(str(ckpt))
  n_obs, n_act = summary["observation_size"], summary["action_size"]
  from brax.training.acme import running_statistics
  net = checkpoints._network_factory(cfg.ppo)(n_obs, n_act, preprocess_observations_fn=running_statistics.normalize)  # pylint: disable=protected-access
  fresh = (net.policy_network.init(jax.random.PRNGKey(1)), net.value_network.init(jax.random.PRNGKey(2)))
  shapes = lambda t: jax.tree.map(jnp.shape, t)  # noqa: E731
  assert shapes((pol, val)) == shapes(fresh)
  assert np.all(np.asarray(norm.std) > 0) and float(np.sum(np.asarray(norm.mean) ** 2)) > 0  # fitted normaliser
  # The exported policy folder loads as eval.py loads it.
  act = policy.load_frozen(out / "policy", observation_size=n_obs)
  assert act(jnp.zeros(n_obs)).shape == (n_act,) == (4,)
  # Its observation has the three ball-path inputs, and the folder says so
  # (eval.py evaluates a bare folder on it).
  from cassie_mjx.tasks.dodge import evaluate as eval_dodge
  from cassie_mjx.tasks.dodge import env as dodge
  assert n_obs == dodge.Dodge(dataclasses.replace(env_cfg, ball_path_obs=False)).observation_size + 3
  assert "env.ball_path_obs=true" in eval_dodge.trained_with_overrides(out / "policy")
  assert summary["expert"] == {"side": "left", "ramp_m": 1.0, "toward": 0.25}


def test_clone_imitates_the_scripted_controller(distilled):
  """On the states it was fitted to, the clone's hop decision (the sign of
  a_ref, whose label is graded here) and a_dist follow the scripted
  controller's; its std is the one asked for (PPO's exploration at the
  warm start)."""
  fit = distilled[3]["fit"]
  assert fit["hop_agreement"] >= 0.9 and fit["a_dist_error"] < 0.1
  assert abs(fit["std_mean"] - 0.3) < 0.1
  # The balls start 5.0-5.3 m away at 6 m/s and the scripted controller
  # hops at 4.4 m (0.1 m + 6 m/s x 0.72 s to mid-flight): within these 6
  # steps, so both decisions were there to learn.
  assert 0.0 < fit["hop_fraction"] < 1.0


def test_discounted_returns_stop_at_the_episode_end():
  r = jnp.array([[1.0, 1.0, 1.0, 5.0]])
  alive = jnp.array([[1.0, 1.0, 0.0, 0.0]])
  g = np.asarray(distill.discounted_returns(r, alive, 0.5))
  np.testing.assert_allclose(g, [[1.5, 1.0, 0.0, 0.0]])


@pytest.mark.parametrize("kw, message", [
    ({"envs": 0}, "--envs must be >= 1"),
    ({"beta": 1.5}, r"--beta must be in \[0, 1\]"),
    ({"std": 0.0}, "--std must be > 0"),
    ({"side": "up"}, "--side must be one of away, left, right"),
    ({"ramp": -0.5}, "--ramp must be >= 0"),
    ({"toward": -1.5}, r"--toward must be in \[-1, 1\]"),
])
def test_distill_refuses_bad_arguments(pi_low, tmp_path, kw, message):
  cfg, env_cfg = _cfg(pi_low)
  with pytest.raises(config.ConfigError, match=message):
    distill.distill(cfg, env_cfg, tmp_path / "x", **kw)


def test_distill_refuses_a_non_dodging_config(tmp_path, capsys):
  with pytest.raises(SystemExit):
    distill.main([str(ROOT / "configs" / "quickstart_low_level_cpu.yaml"), "--out", str(tmp_path / "x")])
  assert "distill clones the scripted π_H of the dodging task" in capsys.readouterr().err


def test_a_curriculum_clone_stage_makes_its_clone_once(pi_low, tmp_path):
  """A curriculum stage with ``clone:`` (configs/dodge_clone_curriculum.yaml)
  starts PPO from a real DAgger clone made into DIR/<stage>_clone/, kept
  across resumes (only a clone cut off before its distill.json is made
  again); DIR/timing.json counts each clone's seconds. The same sizes as
  the module's fixture, so its compiled rollout is reused."""
  cfg, env_cfg = _cfg(pi_low, ["env.ball_path_obs=true"])
  opts = distill.Options(envs=2, steps=6, iterations=2, fit_steps=300, minibatch=64, side="left", ramp=1.0,
                         toward=0.25)
  stage = {"name": "s1", "config": config.to_dict(cfg), "clone": config.to_dict(opts)}
  init = curriculum.clone_stage(tmp_path, stage, cfg, env_cfg)
  clone = tmp_path / "s1_clone"
  assert init == checkpoints.latest_checkpoint(clone) == checkpoints.init_checkpoint(clone)
  assert json.loads((clone / "distill.json").read_text())["expert"] == {"side": "left", "ramp_m": 1.0, "toward": 0.25}
  spent = curriculum.timing(tmp_path)
  assert spent["stages"]["s1"]["clone_s"] > 0 and spent["train_s"] == 0.0
  made = (clone / "distill.json").stat().st_mtime_ns
  assert curriculum.clone_stage(tmp_path, stage, cfg, env_cfg) == init  # kept: not made again
  assert (clone / "distill.json").stat().st_mtime_ns == made and curriculum.timing(tmp_path) == spent
  (clone / "distill.json").unlink()  # cut off before it finished
  assert curriculum.clone_stage(tmp_path, stage, cfg, env_cfg) == init
  assert (clone / "distill.json").is_file()
  assert len(json.loads((tmp_path / curriculum.TIMING_FILE).read_text())) == 2
  # Under a time budget, a stage's clone starts only if the longest clone
  # timed so far fits what is left (a clone cannot stop half-way).
  longest = max(r["seconds"] for r in json.loads((tmp_path / curriculum.TIMING_FILE).read_text()))
  assert curriculum._clone_fits(tmp_path, "s1", 0.0)  # pylint: disable=protected-access  (made already)
  assert not curriculum._clone_fits(tmp_path, "s2", longest - 0.1)  # pylint: disable=protected-access
  assert curriculum._clone_fits(tmp_path, "s2", longest)  # pylint: disable=protected-access
  assert curriculum._clone_fits(tmp_path / "fresh", "s2", 0.0)  # pylint: disable=protected-access  (none timed)


def test_options_refuse_bad_values_naming_the_key():
  with pytest.raises(ValueError, match="fit_steps must be >= 1"):
    distill.Options(fit_steps=0)
  with pytest.raises(ValueError, match="lr must be > 0"):
    distill.Options(lr=0.0)
  import inspect  # pylint: disable=import-outside-toplevel
  defaults = dataclasses.asdict(distill.Options())
  sig = inspect.signature(distill.distill)
  assert defaults == {k: sig.parameters[k].default for k in defaults}  # one set of defaults


@pytest.mark.skipif(not os.environ.get("CASSIE_FULL_TESTS"),
                    reason="opt-in (CASSIE_FULL_TESTS=1): a PPO compile of the dodging task, about 2 min "
                           "more of a cold 2-core run, which the default suite keeps under 15 min")
def test_a_clone_curriculum_trains_ppo_from_its_clone(pi_low, tmp_path):
  """train.py on a one-stage curriculum with ``clone:``: a real DAgger clone,
  then a real Brax PPO epoch (tiny) from it, with the clone's normaliser
  held; timing.json holds both phases, and a resume of the finished
  curriculum makes and trains nothing."""
  import yaml  # pylint: disable=import-outside-toplevel
  from brax.training.agents.ppo import checkpoint as ppo_ckpt  # pylint: disable=import-outside-toplevel
  from conftest import normalizer_count  # pylint: disable=import-outside-toplevel
  tiny = [f"env.low_level_policy={pi_low}", "env.ball_setup.distance=[5.0,5.3]", "env.ball_setup.speed=[6,6]",
          "ppo.policy_hidden=[32]", "ppo.value_hidden=[16]", "env.ball_path_obs=true",  # the fixture's sizes
          "ppo.update_normalizer=false", "ppo.num_timesteps=640", "ppo.num_evals=2", "ppo.num_envs=8",
          "ppo.batch_size=8", "ppo.num_minibatches=2", "ppo.unroll_length=4", "ppo.episode_length=16",
          "ppo.num_eval_envs=4", "ppo.run_evals=false"]
  cur = tmp_path / "cur.yaml"
  cur.write_text(yaml.safe_dump({"run_name": "t", "stages": [{
      "config": str(ROOT / "configs" / "dodge_setup1.yaml"), "name": "s1", "set": tiny,
      "clone": {"envs": 2, "steps": 6, "iterations": 2, "fit_steps": 300, "minibatch": 64, "side": "left",
                "ramp": 1.0, "toward": 0.25}}]}))
  run = tmp_path / "run"
  train.main([str(cur), "--run-dir", str(run)])
  stage, clone = run / "s1", run / "s1_clone"
  assert checkpoints.is_finished(stage) and int(checkpoints.latest_checkpoint(stage).name) == 640
  (n0, p0, _), (n1, p1, _) = (ppo_ckpt.load(str(checkpoints.latest_checkpoint(r))) for r in (clone, stage))
  assert normalizer_count(n1) == normalizer_count(n0) > 0  # PPO started from the clone, normaliser held
  np.testing.assert_array_equal(np.asarray(n1.mean), np.asarray(n0.mean))
  assert any(not np.array_equal(x, y) for x, y in zip(jax.tree.leaves(p0), jax.tree.leaves(p1)))  # and trained
  spent = curriculum.timing(run)
  assert spent["stages"]["s1"]["clone_s"] > 0 and spent["stages"]["s1"]["train_s"] > 0
  stored = yaml.safe_load((run / curriculum.CURRICULUM_FILE).read_text())["stages"][0]
  assert stored["clone"]["side"] == "left" and stored["clone"]["envs"] == 2
  train.main(["--resume", str(run)])
  assert curriculum.timing(run) == spent and int(checkpoints.latest_checkpoint(stage).name) == 640
