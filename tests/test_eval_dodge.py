"""The dodging evaluation end to end on a tiny batch: one batched rollout of
the learned policy and both baselines, Table 1, plots, index page; and the
baselines' behaviour on a ball that is certain to arrive."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from cassie_mjx import policy, shipped
from cassie_mjx.tasks.dodge import env as dodge
from cassie_mjx.tasks.dodge import evaluate as eval_dodge

SHIPPED_PI_HIGH = policy.folder(shipped.high_level(1))


@pytest.fixture(scope="module")
def cfg():
  """Setup 1 over the π_L and with the observation of the shipped setup-1
  π_H, as the notebook builds it: the same compiled rollout, so the
  notebook test finds it in the compilation cache."""
  return eval_dodge.setup_config(1, eval_dodge.trained_with_overrides(SHIPPED_PI_HIGH)
                                 + ["env.low_level.randomization.enabled=false"])


@pytest.fixture(scope="module")
def pi_high():
  """The shipped setup-1 π_H (the notebook evaluates it too)."""
  return SHIPPED_PI_HIGH


def test_tiny_evaluation_writes_every_artifact(cfg, pi_high, tmp_path):
  res = eval_dodge.evaluate(pi_high, setup=1, episodes=2, seed=0, out=tmp_path, env_config=cfg,
                            episode_length=12, table_episodes=1, render=False)
  for name in eval_dodge.CONTROLLERS:
    r = res[name]
    assert r["episodes"] == 2
    for k in ("dodge_rate", "collision_rate", "fall_rate", "mean_return", "jumps_per_episode"):
      assert np.isfinite(r[k])
    assert 0 <= r["mean_return"] <= 12
  assert res["never"]["jumps_per_episode"] == 0.0
  assert [row["report_a_dist_m"] for row in res["table1"]] == [1.9, 1.9, 2.8, 6.0]
  assert len(res["speed_sweep"]) == len(eval_dodge.SWEEP_SPEEDS)
  saved = json.loads((tmp_path / "metrics.json").read_text())
  assert saved["seed"] == 0 and saved["episode_length"] == 12
  for f in ("table1.md", "table1.csv", "fig2.png", "fig4_tests.png", "success_r0_m.png", "index.md"):
    assert (tmp_path / f).stat().st_size > 100, f
  assert "| learned |" in (tmp_path / "index.md").read_text()


def test_an_evaluation_of_the_learned_policy_alone(cfg, pi_high, tmp_path):
  """``baselines=()``: only the learned π_H's episodes (a third of the
  physics on a CPU); the metrics, the index and the plots say so."""
  res = eval_dodge.evaluate(pi_high, setup=1, episodes=2, seed=0, out=tmp_path, env_config=cfg,
                            episode_length=12, table_episodes=1, render=False, baselines=(), a_max_sweep=(0, 6))
  assert res["controllers"] == ["learned"] and res["scripted_side"] is None
  assert "scripted" not in res and "never" not in res and res["learned"]["episodes"] == 2
  index = (tmp_path / "index.md").read_text()
  assert "| learned |" in index and "| scripted |" not in index
  assert (tmp_path / "success_r0_m.png").stat().st_size > 100
  # The a_max sweep: the same balls again at each bound, in the same rollout.
  assert [row["a_max"] for row in res["a_max_sweep"]] == [0.0, 6.0]
  assert all(0.0 <= row["learned"] <= 1.0 for row in res["a_max_sweep"])
  assert "| a_max (m/s²) | learned |" in index and "| 6 |" in index
  assert (tmp_path / "success_a_max_speed.png").stat().st_size > 100
  with pytest.raises(ValueError, match="a_max_sweep: steering bounds must be >= 0"):
    eval_dodge.evaluate(pi_high, setup=1, episodes=2, env_config=cfg, a_max_sweep=(-1,))


def test_scripted_baseline_jumps_at_the_kinematic_moment(cfg):
  env = dodge.Dodge(cfg)
  act = eval_dodge.scripted_policy(env)
  obs = np.zeros(env.observation_size, np.float32)
  far, near = obs.copy(), obs.copy()
  far[0:3], far[3:6] = [6.0, 0, 0.0], [-2.0, 0, 0]
  near[0:3], near[3:6] = [1.0, 0, 0.0], [-2.0, 0, 0]
  a_far, a_near = np.asarray(act(far)), np.asarray(act(near))
  assert a_far[0] < 0 <= a_near[0]  # waits, then hops
  # Its a_dist is the trigger distance, so its reward agrees with the table.
  assert 1.0 < 10 * a_far[3] < 6.0 and a_far[3] == pytest.approx(a_near[3])
  np.testing.assert_allclose(a_near[1:3], 0.0)  # v_y fixed in setups 1-2
  # It hops once the ball is at most closing speed x (hop start to the
  # reference's mid-flight) plus the lead away.
  flight = np.nonzero(env.ll.ref.stance < 0.5)[0]
  trigger = eval_dodge.SCRIPTED_LEAD + 2.0 * (flight.mean() + 1) * env.dt
  for dist, hops in ((trigger + 0.02, False), (trigger - 0.02, True)):
    o = obs.copy()
    o[0:3], o[3:6] = [dist, 0, 0.0], [-2.0, 0, 0]
    assert (np.asarray(act(o))[0] >= 0) == hops, dist
  # The optional hop_timing reward term scores the scripted moment as right.
  assert float(dodge.hop_timing_score(-(trigger - 0.02), 2.0, env.t_mid, 0.3)) > 0.99
  assert float(dodge.hop_timing_score(-(trigger - 0.6), 2.0, env.t_mid, 0.3)) < 0.4  # 0.3 s late


def test_scripted_side_and_graded_hop_label(cfg):
  """Setup 3's sideways hop: "away" from the ball's offset flips with the
  offset's sign, "left" or "right" of the ball's heading does not,
  "preferred" takes the perpendicular nearer a fixed direction; a ramp
  grades a_ref by the distance to the trigger without changing a single
  hop."""
  import dataclasses
  env = dodge.Dodge(dataclasses.replace(cfg, fix_vy=False))
  obs = np.zeros(env.observation_size, np.float32)

  def at(dist, y):
    o = obs.copy()
    o[0:3], o[3:6] = [dist, y, 0.0], [-2.0, 0.0, 0.0]
    return o

  away, left = eval_dodge.scripted_policy(env), eval_dodge.scripted_policy(env, side="left")
  right = eval_dodge.scripted_policy(env, side="right")
  for y in (0.05, -0.05):  # ball heading -x, so its left is -y
    np.testing.assert_allclose(np.asarray(left(at(3.0, y)))[1:3], [0.0, -1.0], atol=1e-4)
    np.testing.assert_allclose(np.asarray(right(at(3.0, y)))[1:3], [0.0, 1.0], atol=1e-4)
    np.testing.assert_allclose(np.asarray(away(at(3.0, y)))[1:3], [0.0, -np.sign(y)], atol=1e-4)
  ramped = eval_dodge.scripted_policy(env, ramp=1.0)
  trigger = eval_dodge.SCRIPTED_LEAD + 2.0 * env.t_mid
  assert trigger > 1.3
  for dist in (trigger - 1.2, trigger - 0.3, trigger - 0.01, trigger + 0.01, trigger + 0.4, trigger + 3.0):
    a, g = np.asarray(away(at(dist, 0.0))), np.asarray(ramped(at(dist, 0.0)))
    assert (a[0] >= 0) == (g[0] >= 0), dist  # the same hop decision
    assert g[0] == pytest.approx(np.clip(trigger - dist, -1, 1), abs=1e-3)
    np.testing.assert_allclose(a[1:], g[1:])
  # "preferred": of the two perpendiculars, the one closer to the preferred
  # direction; it switches where the ball rolls along that direction.
  pref = eval_dodge.scripted_policy(env, side="preferred", preferred_deg=-22.5)
  w = np.array([np.cos(np.radians(-22.5)), np.sin(np.radians(-22.5))])
  for from_deg in np.arange(0.0, 360.0, 15.0) + 1.0:  # the ball comes from here, rolling at Cassie
    th = np.radians(from_deg)
    o = obs.copy()
    o[0:3], o[3:6] = [3.0 * np.cos(th), 3.0 * np.sin(th), 0.0], [-2.0 * np.cos(th), -2.0 * np.sin(th), 0.0]
    v = np.asarray(pref(o))[1:3]
    assert abs(v @ o[3:5]) < 1e-4 and np.linalg.norm(v) == pytest.approx(1.0, abs=1e-4)  # off the path
    assert v @ w > 0, from_deg
    heading_left = np.array([-o[4], o[3]]) / 2.0
    assert (v @ heading_left > 0) == (not 157.5 <= from_deg < 337.5), from_deg  # right of it in between
  with pytest.raises(ValueError, match="side must be one of"):
    eval_dodge.scripted_policy(env, side="up")
  with pytest.raises(ValueError, match="ramp must be >= 0"):
    eval_dodge.scripted_policy(env, ramp=-1.0)
  with pytest.raises(ValueError, match=r"toward must be in \[-1, 1\]"):
    eval_dodge.scripted_policy(env, toward=1.5)


def test_scripted_hop_toward_the_ball(cfg):
  """``toward``: the hop's velocity along the ball's path, toward the ball;
  in setups 1-2 (fix_vy) the only velocity, added to the sideways one in
  setup 3; the hop decision and a_dist do not change."""
  import dataclasses
  env = dodge.Dodge(cfg)
  assert env.config.fix_vy
  obs = np.zeros(env.observation_size, np.float32)
  obs[0:3], obs[3:6] = [1.2, 0.0, 0.0], [-1.75, 0.0, 0.0]  # setup 1's ball, inside the trigger (1.35 m)
  still, fwd = eval_dodge.scripted_policy(env), eval_dodge.scripted_policy(env, toward=0.5)
  a0, a1 = np.asarray(still(obs)), np.asarray(fwd(obs))
  np.testing.assert_allclose(a0[1:3], [0.0, 0.0], atol=1e-6)
  np.testing.assert_allclose(a1[1:3], [0.5, 0.0], atol=1e-4)  # +x: where the ball comes from
  assert a0[0] == a1[0] == 1.0 and a0[3] == a1[3]
  np.testing.assert_allclose(np.asarray(env.decode_action(a1)[1]), [0.5 * env.ll.config.command_range, 0.0],
                             atol=1e-4)
  np.testing.assert_allclose(np.asarray(eval_dodge.scripted_policy(env, toward=-0.5)(obs))[1:3], [-0.5, 0.0],
                             atol=1e-4)  # < 0: away from the ball
  env3 = dodge.Dodge(dataclasses.replace(cfg, fix_vy=False))
  o = np.zeros(env3.observation_size, np.float32)
  o[0:3], o[3:6] = [0.0, 3.0, 0.0], [0.0, -2.0, 0.0]  # from +y; its heading's left is +x
  v = np.asarray(eval_dodge.scripted_policy(env3, side="left", toward=0.5)(o))[1:3]
  np.testing.assert_allclose(v, [1.0, 0.5], atol=1e-4)


def test_a_bare_policy_folder_says_what_it_was_trained_with(tmp_path):
  assert eval_dodge.trained_with_overrides(tmp_path) == []  # no task.yaml: nothing known
  (tmp_path / "task.yaml").write_text(
      "task: dodge\nenv: {ball_path_obs: true, fix_vy: false, low_level_policy: low_level_pendulum_fast}\n")
  over = eval_dodge.trained_with_overrides(tmp_path)
  assert over == ['env.low_level_policy="low_level_pendulum_fast"', "env.ball_path_obs=true",
                  "env.ball_obs_noise=0.0", "env.action_delay=0.0"]
  cfg = eval_dodge.setup_config(3, over)
  assert cfg.ball_path_obs and cfg.low_level_policy == "low_level_pendulum_fast"
  # --low-level comes after these and wins; "shipped:NAME" is the same name.
  assert eval_dodge.setup_config(3, over + ["env.low_level_policy=shipped:low_level_pendulum"]).low_level_policy == \
      "low_level_pendulum"
  (tmp_path / "task.yaml").write_text("task: dodge\nenv: {fix_vy: false}\n")  # written before the fields
  assert eval_dodge.trained_with_overrides(tmp_path) == ['env.low_level_policy="low_level_pendulum"',
                                                         "env.ball_path_obs=false", "env.ball_obs_noise=0.0",
                                                         "env.action_delay=0.0"]


def test_bad_setup_is_refused():
  with pytest.raises(ValueError, match="--setup must be 1, 2 or 3"):
    eval_dodge.setup_config(4)


def _eval_cli():
  """eval.py's CLI (eval.py is a thin wrapper of cassie_mjx.tools.evaluate)."""
  from cassie_mjx.tools import evaluate  # pylint: disable=import-outside-toplevel
  return evaluate


@pytest.fixture(scope="module")
def unshipped_pi_high(tmp_path_factory):
  """A copy of the shipped setup-1 π_H outside the package: a bare folder
  that the manifest does not know."""
  import shutil  # pylint: disable=import-outside-toplevel
  return shutil.copytree(SHIPPED_PI_HIGH, tmp_path_factory.mktemp("pih") / "pi_high")


def test_eval_cli_needs_the_setup_of_an_unshipped_dodging_policy(unshipped_pi_high, capsys):
  with pytest.raises(SystemExit) as e:
    _eval_cli().main([str(unshipped_pi_high)])
  assert e.value.code == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and "a dodging policy outside the manifest needs --setup 1, 2 or 3" in err[0]


@pytest.mark.parametrize("extra, message", [
    (["--setup", "4"], "--setup must be 1, 2 or 3, got 4"),
    (["--setup", "1", "--episodes", "0"], "--episodes must be >= 1"),
    (["--setup", "1", "--baselines", "scripted,always"], "unknown baseline(s) 'always'"),
    (["--setup", "3", "--scripted-side", "up"], "scripted side must be one of away, left, right, preferred"),
    (["--setup", "1", "--scripted-toward", "2"], "scripted toward must be in [-1, 1]"),
    (["--video"], "--video applies to a low-level policy (π_L); dodge_setup1 is a dodging policy (π_H)"),
    (["--low-level", "dodge_setup3"], "--low-level dodge_setup3: a dodging policy (π_H), not a π_L"),
    (["--low-level", "no_such_policy"], "low_level_policy: no policy folder (network.json) at no_such_policy"),
    (["--a-max-sweep", "0,fast"], "--a-max-sweep '0,fast': expected comma-separated numbers (m/s²)"),
    (["--a-max-sweep", "0,-2"], "a_max_sweep: steering bounds must be >= 0 m/s², got [0.0, -2.0]"),
])
def test_eval_cli_errors_for_dodging_policies(pi_high, extra, message, capsys):
  with pytest.raises(SystemExit) as e:
    _eval_cli().main([shipped.high_level(1)] + extra)
  assert e.value.code == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and message in err[0]


def test_scripted_options_follow_the_pi_l_they_were_tuned_over():
  """The scripted baseline's default options: the shipped π_H's teacher
  (manifest) over a shipped π_L (any name form), the plain in-place rule
  over any other π_L; a given option always wins."""
  pendulum = policy.ASSETS / "low_level_pendulum"
  assert eval_dodge.scripted_options(1, "low_level_pendulum") == {"scripted_side": "away", "scripted_toward": 0.5}
  for name in (str(pendulum), "shipped:low_level_pendulum"):
    assert eval_dodge.scripted_options(1, name) == eval_dodge.scripted_options(1, "low_level_pendulum")
  assert eval_dodge.scripted_options(3, "low_level_pendulum_fast") == {"scripted_side": "preferred",
                                                                       "scripted_toward": 0.0}
  assert eval_dodge.scripted_options(2, "/elsewhere/pi_low") == {"scripted_side": "away", "scripted_toward": 0.0}
  assert eval_dodge.scripted_options(1, "low_level_pendulum", toward=0.0)["scripted_toward"] == 0.0
  assert eval_dodge.scripted_options(3, "low_level_pendulum", side="left")["scripted_side"] == "left"


@pytest.fixture(scope="module")
def unshipped_pi_low(tmp_path_factory):
  """A copy of the shipped π_L outside the package (not in the manifest)."""
  import shutil  # pylint: disable=import-outside-toplevel
  return shutil.copytree(policy.ASSETS / "low_level_pendulum", tmp_path_factory.mktemp("pil") / "pi_low")


@pytest.mark.parametrize("target, extra, expected", [
    ("dodge_setup1", [], (1, "away", 0.5)),  # its setup and teacher from the manifest
    ("shipped:dodge_setup1", [], (1, "away", 0.5)),
    ("dodge_setup3", [], (3, "preferred", 0.0)),
    ("dodge_setup3", ["--setup", "3", "--scripted-side", "away", "--scripted-toward", "0.25"], (3, "away", 0.25)),
    ("dodge_setup1", ["--low-level", "UNSHIPPED"], (1, "away", 0.0)),  # over a π_L the teacher was not tuned on
])
def test_eval_cli_passes_the_scripted_options_for_the_policy_s_pi_l(target, extra, expected, unshipped_pi_low,
                                                                     monkeypatch, tmp_path, capsys):
  """eval.py's wiring alone (the evaluation itself is tested above): a
  shipped π_H by its manifest name, the setup and options that reach
  eval_dodge.evaluate, and the line that names them."""
  seen = {}
  monkeypatch.setattr(eval_dodge, "evaluate", lambda *a, **kw: seen.update(kw, setup=a[1]) or {})
  extra = [str(unshipped_pi_low) if x == "UNSHIPPED" else x for x in extra]
  _eval_cli().main([target, "--episodes", "1", "--out", str(tmp_path)] + extra)
  assert (seen["setup"], seen["scripted_side"], seen["scripted_toward"]) == expected
  assert seen["env_config"].low_level_policy == (str(unshipped_pi_low) if "--low-level" in extra
                                                 else shipped.get(target).low_level)
  assert f"scripted π_H: side {expected[1]}, toward {expected[2]:g}" in capsys.readouterr().out


def test_a_group_without_a_crossing_is_written_as_none_not_nan(tmp_path):
  """A Table-1 group whose d never crossed a_dist has no a_dist: metrics.json
  stays valid JSON (null), the CSV cell is empty and the Markdown says why."""
  nan = float("nan")
  table = [{"test": 1, "r0_m": 10.0, "speed_mps": 1.5, "a_dist_m": nan, "report_a_dist_m": 1.9, "dodge_rate": 0.0},
           {"test": 2, "r0_m": 3.0, "speed_mps": 1.5, "a_dist_m": 1.25, "report_a_dist_m": 1.9, "dodge_rate": 0.5}]
  sweep = [{"speed_mps": 1.5, "a_dist_first_mean_m": nan, "dodge_rate": 0.0}]
  eval_dodge._write_table(table, sweep, tmp_path)  # pylint: disable=protected-access
  md = (tmp_path / "table1.md").read_text()
  assert "nan" not in md and md.count("d never crossed a_dist") == 2 and "| 1.25 |" in md
  rows = (tmp_path / "table1.csv").read_text().splitlines()
  assert rows[1].split(",")[3] == "" and rows[2].split(",")[3] == "1.25"
  safe = eval_dodge._json_safe({"table1": table, "x": [nan, 1.0]})  # pylint: disable=protected-access
  text = json.dumps(safe, allow_nan=False)  # raises on any NaN left
  assert json.loads(text)["table1"][0]["a_dist_m"] is None and json.loads(text)["x"] == [None, 1.0]


def test_every_shipped_pi_high_loads_for_its_setup():
  """Each shipped π_H (a manifest high_level entry) is a frozen MLP of the
  observation size of the dodging env its task.yaml describes (π_L and
  observation: what eval.py adopts for a bare folder), was trained for its
  manifest setup over the π_L its manifest entry names, and its teacher's
  options are valid scripted π_H options."""
  import yaml  # pylint: disable=import-outside-toplevel
  from cassie_mjx.learning import config as run_config  # pylint: disable=import-outside-toplevel
  for setup in shipped.SETUPS:
    entry = shipped.get(shipped.high_level(setup))
    folder = policy.folder(entry.name)
    _, env_cfg = run_config.resolve(yaml.safe_load((folder / policy.TASK_FILE).read_text()))
    assert eval_dodge.setup_of(env_cfg) == setup == entry.setup, entry.name
    assert env_cfg.low_level_policy == entry.low_level and env_cfg.ball_path_obs, entry.name
    adopted = eval_dodge.setup_config(setup, eval_dodge.trained_with_overrides(folder))
    assert (adopted.low_level_policy, adopted.ball_path_obs) == (env_cfg.low_level_policy, env_cfg.ball_path_obs)
    n_obs = dodge.Dodge(adopted).observation_size
    act = policy.load_frozen(entry.name, observation_size=n_obs)
    assert np.all(np.isfinite(np.asarray(act(jnp.zeros(n_obs))))), entry.name
    eval_dodge.check_scripted(**entry.teacher)
  assert eval_dodge.teacher_options(1) == eval_dodge.teacher_options(2) == {
      "scripted_toward": eval_dodge.SETUP12_TOWARD}
  assert eval_dodge.teacher_options(3) == {"scripted_side": "preferred"}


def test_a_dist_spread_is_measured_over_the_jump_phase_from_the_first_crossing():
  T = 40
  a_dist = np.full((3, T), 2.0)
  a_dist[0, 5:] = [1.0, 3.0] * ((T - 5) // 2) + [1.0] * ((T - 5) % 2)  # alternates after step 5
  a_dist[1, 12:] = 4.0  # a step before its crossing at 12 and a constant after
  first = np.zeros((3, T))
  first[0, 5], first[1, 12] = 1.0, 4.0  # episode 2 never crosses
  alive = np.ones((3, T))
  alive[0, 5 + 10:] = 0.0  # episode 0 ends 10 steps after its crossing
  spread = eval_dodge.a_dist_spread({"a_dist": a_dist, "a_dist_first": first, "alive": alive})
  assert spread[0] == pytest.approx(1.0)  # 1, 3, 1, ... over its 10 live steps
  assert spread[1] == 0.0  # the value before the crossing does not count
  assert np.isnan(spread[2])
  assert eval_dodge.JUMP_PHASE_STEPS == 30
