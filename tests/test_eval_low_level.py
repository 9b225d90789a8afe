"""The π_L evaluation protocols run end to end on a tiny batch (real MJX,
a real policy file) and report every figure the docs quote."""

import json

import jax
import numpy as np
import pytest

from cassie_mjx import policy
from cassie_mjx.sim import randomize
from cassie_mjx.tasks.low_level import env as low_level
from cassie_mjx.tasks.low_level import evaluate as eval_low_level
from cassie_mjx.tools import eval_low_level as eval_low_level_cli


@pytest.fixture(scope="module")
def random_policy(tmp_path_factory):
  """A freshly initialised (untrained) policy folder of the right size."""
  env = low_level.LowLevel()
  spec = policy.PolicySpec(observation_size=env.observation_size, action_size=10, hidden=(32, 32))
  params = policy.make_module(spec).init(jax.random.PRNGKey(0), np.zeros(spec.observation_size))["params"]
  bundle = {"normalizer": {"mean": np.zeros(spec.observation_size), "std": np.ones(spec.observation_size)},
            "params": params}
  return policy.save(tmp_path_factory.mktemp("pol") / "random", spec, bundle)


def test_protocols_report_all_figures(random_policy, tmp_path):
  cfg = low_level.LowLevelConfig(randomization=randomize.DomainRandomization(enabled=False))
  res = eval_low_level.evaluate(random_policy, episodes=2, seed=0, out=tmp_path, env_config=cfg,
                                stand_time=2.0, n_hops=1, scene_overrides={"iterations": 4})
  for key in ("stand_success", "landing_success", "five_success", "velocity_error",
              "foot_clearance_m", "flight_time_s"):
    assert key in res
  # An untrained policy cannot stand for 2 s: the protocol must say so.
  assert res["stand_success"] == 0.0
  written = json.loads((tmp_path / "metrics.json").read_text())
  assert written["episodes"] == 2 and written["scene_overrides"] == {"iterations": 4}
  assert (tmp_path / "hop.png").stat().st_size > 10_000


def test_wrong_policy_size_is_refused(tmp_path):
  spec = policy.PolicySpec(observation_size=50, action_size=10, hidden=(8,))
  params = policy.make_module(spec).init(jax.random.PRNGKey(0), np.zeros(50))["params"]
  path = policy.save(tmp_path / "small", spec, {"normalizer": {"mean": np.zeros(50), "std": np.ones(50)},
                                                 "params": params})
  with pytest.raises(ValueError, match="expects observations of size 50"):
    eval_low_level.evaluate(path, episodes=1)


def test_evaluation_takes_the_action_meaning_from_the_policy_folder(random_policy, tmp_path):
  """A π_L trained with a leaning reference (task.yaml: jump.foot_placement)
  is evaluated on that reference; the protocol's randomisation and pushes
  stay the evaluation's defaults, whatever the training used."""
  import shutil  # pylint: disable=import-outside-toplevel
  folder = tmp_path / "leaning"
  shutil.copytree(random_policy, folder)
  (folder / "task.yaml").write_text(
      "task: low_level\nenv:\n  jump:\n    foot_placement: 1.0\n  push_force: 5.0\n")
  cfg = eval_low_level.env_config_for(folder)
  assert cfg.jump.foot_placement == 1.0
  assert cfg.push_force == low_level.LowLevelConfig().push_force
  assert eval_low_level.env_config_for(random_policy) == low_level.LowLevelConfig()


def test_scene_option_changes_only_the_physics(random_policy):
  """``--scene KEY=VALUE`` measures a policy on other physics: it replaces
  that field of the scene and nothing of what the policy's actions mean."""
  from cassie_mjx.sim import scene  # pylint: disable=import-outside-toplevel
  base = eval_low_level.env_config_for(random_policy)
  cfg = eval_low_level.with_scene(base, scene.parse_overrides(["cone=elliptic", "ls_iterations=4"]))
  assert cfg.core.scene == scene.SceneConfig(cone="elliptic", ls_iterations=4)
  assert cfg.jump == base.jump and cfg.action_scale == base.action_scale
  assert eval_low_level.with_scene(base, {}) is base


@pytest.mark.parametrize("args, message", [
    (["--scene", "cone=round"], "--scene: scene.cone must be one of ['elliptic', 'pyramidal'], got 'round'"),
    (["--scene", "cone"], "--scene 'cone': expected KEY=VALUE"),
    (["--scene", "substeps=8"], "--scene: unknown key scene.substeps"),
])
def test_scene_option_refuses_bad_settings(random_policy, args, message, capsys):
  with pytest.raises(SystemExit):
    eval_low_level_cli.main([str(random_policy)] + args)
  assert message in capsys.readouterr().err


@pytest.mark.parametrize("follow", [1.0, 0.5, 0.0])
def test_hop_velocity_figures_on_a_known_trajectory(follow):
  """hop_metrics on a pelvis path that travels ``follow`` x the commanded
  reference displacement: the gain is ``follow`` on both axes and the mean
  error is (1 - follow) x the mean commanded speed."""
  env = low_level.LowLevel()
  sps = 1.0 / env.dt
  n = 16
  script = eval_low_level._script("hop", n, np.random.default_rng(3), sps, env.n_jump)  # pylint: disable=protected-access
  T, start = script.shape[1], int(sps)
  v = script[:, start, 1:]
  travel = np.concatenate([np.zeros(start), env.ref.travel, np.full(T - start - env.n_jump, env.ref.travel[-1])])
  traj = {"xy": follow * travel[None, :, None] * v[:, None, :], "fall": np.zeros((n, T)),
          "feet": np.full((n, T, 2), 0.1)}
  res, v_cmd, v_ach = eval_low_level.hop_metrics(env, traj, script, sps)
  np.testing.assert_allclose(v_cmd, v)
  np.testing.assert_allclose(v_ach, follow * v, atol=1e-6)
  np.testing.assert_allclose(res["velocity_gain"], [follow, follow], atol=1e-6)
  assert res["velocity_error"] == pytest.approx((1 - follow) * np.linalg.norm(v, axis=1).mean(), abs=1e-6)
  assert res["velocity_samples"] == n and res["landing_success"] == 1.0
