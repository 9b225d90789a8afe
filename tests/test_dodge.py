"""The dodging environment: π_L inside the step, the report's action
decoding, reward table, latch, histories, termination on contact."""

import copy
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import cassie_mjx
from cassie_mjx import config, policy, shipped
from cassie_mjx.sim import ball, robot, scene
from cassie_mjx.tasks.dodge import env as dodge
from cassie_mjx.tasks.dodge import evaluate as eval_dodge
from cassie_mjx.tasks.low_level import env as low_level
from cassie_mjx.tasks.low_level import reference


@pytest.fixture(scope="module")
def env(pi_low):
  cfg = dodge.DodgeConfig(low_level_policy=pi_low, end_after_pass=0.19,
                          ball_setup=dodge.BallSetup(distance=(1.2, 1.2), speed=(4.0, 4.0)))
  return dodge.Dodge(cfg)


@pytest.fixture(scope="module")
def fns(env):
  return jax.jit(env.reset), jax.jit(env.step)


def test_decode_action_follows_the_report(env):
  a_ref, v, a_dist = env.decode_action(jnp.array([0.2, 0.5, 0.7, 0.35]))
  assert float(a_ref) == pytest.approx(0.2)
  np.testing.assert_allclose(np.asarray(v), [0.5, 0.0])  # v_y fixed (setups 1-2)
  assert float(a_dist) == pytest.approx(3.5)
  _, _, a_min = env.decode_action(jnp.array([0.0, 0.0, 0.0, 0.02]))
  assert float(a_min) == pytest.approx(1.0)  # clipped below at 1 m


def test_jump_threshold_shifts_the_hop_request(pi_low):
  shifted = dodge.Dodge(dodge.DodgeConfig(low_level_policy=pi_low, jump_threshold=0.95))
  assert float(shifted.decode_action(jnp.array([0.9, 0.0, 0.0, 0.5]))[0]) < 0.0  # not yet a hop request
  assert float(shifted.decode_action(jnp.array([1.0, 0.0, 0.0, 0.5]))[0]) == pytest.approx(0.05)
  with pytest.raises(ValueError, match=r"jump_threshold must be in \(-1, 1\)"):
    dodge.DodgeConfig(low_level_policy=pi_low, jump_threshold=1.0)


def test_step_reads_only_the_physics_inputs_of_its_state(env, fns):
  """The dodging step (π_L's plan, the physics, π_H's observation and
  reward) reads no field of the incoming mjx.Data but base.STEP_INPUTS:
  with every other float field set to NaN, two steps give the same bits.
  ppo.fresh_resets relies on it (it takes only those fields of a new start)."""
  from conftest import poison_step_outputs
  reset, step = fns
  s = reset(jax.random.PRNGKey(3))
  a, b = s, s.replace(pipeline_state=poison_step_outputs(s.pipeline_state))
  for act in ([1.0, 0.3, 0.0, 0.2], [-1.0, 0.0, 0.0, -1.0]):
    a, b = step(a, jnp.array(act)), step(b, jnp.array(act))
    for x, y in ((a.pipeline_state.qpos, b.pipeline_state.qpos), (a.pipeline_state.qvel, b.pipeline_state.qvel),
                 (a.obs, b.obs), (a.reward, b.reward), (a.done, b.done)):
      np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_reward_table_and_latch(env, fns):
  reset, step = fns
  s = reset(jax.random.PRNGKey(0))
  d0 = float(jnp.linalg.norm(s.pipeline_state.qpos[35:38] - s.pipeline_state.qpos[0:3]))
  assert 1.0 < d0 < 2.0
  # jump & d <= a_dist (10 m): reward 1; the hop starts.
  s1 = step(s, jnp.array([1.0, 0.0, 0.0, 1.0]))
  assert float(s1.reward) == 1.0 and int(s1.info["ll"]["mode"]) == 1
  assert float(s1.metrics["jumps"]) == 1.0
  # stand request while hopping: the hop goes on (latch); stand & d > a_dist (1 m): reward 1.
  s2 = step(s1, jnp.array([-1.0, 0.0, 0.0, -1.0]))
  assert int(s2.info["ll"]["mode"]) == 1 and float(s2.reward) == 1.0
  # jump & d > a_dist: reward 0 (the raw a_ref counts, not the latched hop).
  s3 = step(s2, jnp.array([1.0, 0.0, 0.0, -1.0]))
  assert float(s3.reward) == 0.0
  assert float(s3.metrics["reward/agreement"]) == 0.0 and float(s2.metrics["reward/agreement"]) == 1.0


def test_optional_dodge_and_collision_terms(pi_low):
  terms = dodge.reward_terms(jnp.array(0.5), jnp.array(2.0), jnp.array(3.0), jnp.array(True), jnp.array(False))
  assert {k: float(v) for k, v in terms.items()} == {"agreement": 1.0, "alive": 1.0, "dodge": 1.0,
                                                    "collision": 0.0, "hop_timing": 0.0, "a_dist_steady": 0.0}
  assert list(terms) == [f.name for f in dataclasses.fields(dodge.RewardScales)]  # one weight per term
  report = dodge.DodgeConfig(low_level_policy=pi_low)
  shaped = dodge.DodgeConfig(low_level_policy=pi_low, reward=dodge.RewardScales(dodge=10.0, collision=-5.0))
  assert float(dodge.total_reward(terms, report)) == 1.0  # the report's reward by default
  assert float(dodge.total_reward(terms, shaped)) == 11.0
  hit = dodge.reward_terms(jnp.array(-1.0), jnp.array(0.3), jnp.array(1.0), jnp.array(False), jnp.array(True))
  assert float(dodge.total_reward(hit, shaped)) == -5.0  # stood while d <= a_dist, and was hit
  alive = dodge.DodgeConfig(low_level_policy=pi_low, reward=dodge.RewardScales(agreement=0.0, alive=1.0))
  assert float(dodge.total_reward(hit, alive)) == 1.0  # 1 per step alive, agreement or not
  with pytest.raises(ValueError, match=r"reward.collision must be a penalty weight: <= 0 \(0 = off\), got 5.0"):
    dodge.DodgeConfig(low_level_policy=pi_low, reward=dodge.RewardScales(collision=5.0))
  with pytest.raises(ValueError, match=r"reward.dodge must be a reward weight: >= 0"):
    dodge.DodgeConfig(low_level_policy=pi_low, reward=dodge.RewardScales(dodge=-1.0))
  # The config file's form, and the loose keys the weights once were are unknown keys.
  data = {"low_level_policy": pi_low, "reward": {"dodge": 10.0, "collision": -5.0}}
  assert config.from_dict(dodge.DodgeConfig, data).reward == shaped.reward
  with pytest.raises(config.ConfigError, match="env: reward.collision must be a penalty weight"):
    config.from_dict(dodge.DodgeConfig, {"low_level_policy": pi_low, "reward": {"collision": 5.0}}, "env")
  with pytest.raises(config.ConfigError, match="unknown key env.dodge_bonus"):
    config.from_dict(dodge.DodgeConfig, {"low_level_policy": pi_low, "dodge_bonus": 10.0}, "env")
  # sum(scale * term), to the bit the weighted sum written out.
  t = dodge.reward_terms(jnp.array(0.5), jnp.array(2.0), jnp.array(3.0), True, True, jnp.array(0.37), jnp.array(0.81))
  w = dodge.RewardScales(dodge=33.0, collision=-5.0, hop_timing=10.0, a_dist_steady=-0.05)
  got = dodge.total_reward(t, dodge.DodgeConfig(low_level_policy=pi_low, reward=w))
  assert float(got) == float(t["agreement"] + 33.0 * t["dodge"] - 5.0 * t["collision"] + 10.0 * t["hop_timing"]
                             - 0.05 * t["a_dist_steady"])


def test_hop_timing_scores_a_hop_by_when_the_ball_will_be_under_it(env, fns, pi_low):
  """The optional timing guide, paid when a hop starts: 1 when the ball
  will be HOP_LEAD in front of the pelvis at the reference's mid-flight,
  less the further the hop is from that moment."""
  f, lead = dodge.hop_timing_score, dodge.HOP_LEAD
  t_mid = env.t_mid
  assert 0.3 < t_mid < 1.2  # hop start to mid-flight of the shipped reference
  right = -(lead + 2.0 * t_mid)  # a ball at 2 m/s this far up its path arrives on time
  assert float(f(right, 2.0, t_mid, 0.3)) == pytest.approx(1.0)
  assert float(f(right + 0.6, 2.0, t_mid, 0.3)) == pytest.approx(np.exp(-1.0), rel=1e-5)  # 0.3 s late
  assert float(f(right - 0.6, 2.0, t_mid, 0.3)) == pytest.approx(np.exp(-1.0), rel=1e-5)  # 0.3 s early
  assert float(f(right, 0.0, t_mid, 0.3)) == 0.0  # a ball that does not come
  terms = dodge.reward_terms(jnp.array(-1.0), jnp.array(2.0), jnp.array(1.0), False, False, jnp.array(0.25))
  guided = dodge.DodgeConfig(low_level_policy=pi_low, reward=dodge.RewardScales(hop_timing=2.0))
  assert float(dodge.total_reward(terms, guided)) == pytest.approx(1.5)
  assert float(dodge.total_reward(terms, dodge.DodgeConfig(low_level_policy=pi_low))) == 1.0  # off by default
  with pytest.raises(ValueError, match=r"hop_timing_width must be > 0 \(s\), got 0.0"):
    dodge.DodgeConfig(low_level_policy=pi_low, hop_timing_width=0.0)

  # In the env (ball 1.2 m away at 4 m/s: tau = 0.275 s): standing scores
  # nothing; the step that starts a hop is scored from the ball's state then.
  reset, step = fns
  s = reset(jax.random.PRNGKey(0))
  stand, hop = jnp.array([-1.0, 0.0, 0.0, -1.0]), jnp.array([1.0, 0.0, 0.0, -1.0])
  assert float(step(s, stand).metrics["reward/hop_timing"]) == 0.0
  s1 = step(s, hop)
  assert float(s1.metrics["jumps"]) == 1.0
  lay, data = env.layout, s.pipeline_state
  rel = ball.ball_pos(lay, data) - robot.pelvis_pos(lay, data)
  want = f(jnp.dot(rel, s.info["ball_dir"]), jnp.dot(ball.ball_vel(lay, data), s.info["ball_dir"]), t_mid, 0.3)
  assert float(s1.metrics["reward/hop_timing"]) == pytest.approx(float(want), rel=1e-5) and float(want) > 0.0
  assert float(step(s1, hop).metrics["reward/hop_timing"]) == 0.0  # the hop in progress is not scored again


def test_episode_ends_the_set_time_after_the_ball_has_passed(env, fns, pi_low):
  """end_after_pass = 0.19 s (the fixture): the step that makes it 6 control
  steps (0.2 s) since the pass ends the episode, as neither a collision nor
  a fall; one step earlier, or with no pass, it goes on."""
  reset, step = fns
  s = reset(jax.random.PRNGKey(0))  # the ball 1.2 m away at 4 m/s: no contact in the first step
  stand = jnp.array([-1.0, 0.0, 0.0, -1.0])

  def after(passed):  # info["passed"]: control steps since the pass + 1 (0: not passed)
    return step(s.replace(info=dict(s.info, passed=jnp.asarray(passed, jnp.float32))), stand)

  early, late, never = after(5.0), after(6.0), after(0.0)
  assert float(early.info["passed"]) == 6.0 and float(early.done) == 0.0
  assert float(late.done) == 1.0
  assert float(late.metrics["collision"]) == 0.0 and float(late.metrics["fall"]) == 0.0
  assert float(never.info["passed"]) == 0.0 and float(never.done) == 0.0
  with pytest.raises(ValueError, match="end_after_pass must be >= 0 seconds"):
    dodge.DodgeConfig(low_level_policy=pi_low, end_after_pass=-1.0)


def test_histories_update_every_third_step(env, fns):
  reset, step = fns
  s = reset(jax.random.PRNGKey(1))
  for k in range(1, 4):
    s = step(s, jnp.array([-0.5, 0.0, 0.0, 0.3]))
    changed = bool(jnp.any(s.info["h_ref"] != 0))
    assert changed == (k == 3)
  assert float(s.info["h_ref"][0]) == pytest.approx(-0.5)
  assert float(s.info["h_dist"][0]) == pytest.approx(0.3)
  assert s.obs.shape == (env.observation_size,) == (dodge.Dodge.obs_layout(env)["h_dist"][1],)


def test_ball_path_features_in_the_balls_own_frame():
  # Ball 3 m ahead, 0.5 m to +y, rolling at 2 m/s along -x: it closes at
  # 2 m/s x cos, and the pelvis is 0.5 m to the left of its heading (-y).
  d, c, lat = np.asarray(ball.ball_path_features(jnp.array([3.0, 0.5]), jnp.array([-2.0, 0.0])))
  assert d == pytest.approx(np.hypot(3.0, 0.5)) and c == pytest.approx(2.0 * 3.0 / np.hypot(3.0, 0.5))
  assert lat == pytest.approx(0.5, abs=1e-5)
  # Mirrored across the path: the offset changes sign; rolling away: no closing speed.
  assert float(ball.ball_path_features(jnp.array([3.0, -0.5]), jnp.array([-2.0, 0.0]))[2]) == pytest.approx(-0.5)
  assert float(ball.ball_path_features(jnp.array([3.0, 0.0]), jnp.array([2.0, 0.0]))[1]) == 0.0
  # A ball at rest: no heading, no offset, finite.
  np.testing.assert_allclose(np.asarray(ball.ball_path_features(jnp.array([3.0, 4.0]), jnp.zeros(2))),
                             [5.0, 0.0, 0.0], atol=1e-5)


def test_ball_path_obs_appends_the_features(env, fns):
  path_env = dodge.Dodge(dataclasses.replace(env.config, ball_path_obs=True))
  lay = path_env.obs_layout()
  assert lay["ball_path"] == (env.observation_size, env.observation_size + 3) == (
      lay["ball_path"][0], path_env.observation_size)
  key = jax.random.PRNGKey(3)
  plain, s = fns[0](key), jax.jit(path_env.reset)(key)
  np.testing.assert_array_equal(np.asarray(s.obs[:env.observation_size]), np.asarray(plain.obs))
  np.testing.assert_allclose(np.asarray(s.obs[env.observation_size:]),
                             np.asarray(ball.ball_path_features(plain.obs[0:2], plain.obs[3:5])), rtol=1e-5)


def test_contact_with_the_ball_terminates(env, fns):
  reset, step = fns
  s = reset(jax.random.PRNGKey(2))
  hit = False
  for _ in range(20):
    s = step(s, jnp.array([-1.0, 0.0, 0.0, -1.0]))  # stand still: the ball rolls into the legs
    if float(s.done):
      hit = float(s.metrics["collision"]) == 1.0
      break
  assert hit


def test_contact_is_watched_at_every_physics_step(env, fns):
  """The ball (1.2 m away, 4 m/s) touches the standing legs and bounces
  between the physics steps of a control period: the watched flag sees
  touches that the period's last physics step alone misses (the report ends
  the episode at any contact)."""
  from cassie_mjx.sim import robot  # pylint: disable=import-outside-toplevel
  reset, step = fns
  s = reset(jax.random.PRNGKey(3))
  watched, last = [], []
  for _ in range(14):  # stepping on past the first contact, as no reset follows here
    s = step(s, jnp.array([-1.0, 0.0, 0.0, -1.0]))
    watched.append(float(s.metrics["collision"]) == 1.0)
    last.append(bool(ball.ball_contact(env.layout, s.pipeline_state)))
  assert all(w for w, l in zip(watched, last) if l)  # the last physics step is watched too
  assert any(w and not l for w, l in zip(watched, last)), (watched, last)


def test_kinematic_ball_gives_the_free_balls_episode(env, fns, pi_low):
  """The module's task with the kinematic ball whose touches are found by
  geometry (every setup config's ball): the same first observation, a ball
  moving at its constant velocity, and standing still ends the episode with
  the collision at the same control step as the free ball's (1.2 m away at
  4 m/s, its rolling friction left: 2 mm slower by then). The kinematic
  ball with its contact pairs is built here and stepped in MJX by
  tests/test_physics.py (the same touches as C MuJoCo's)."""
  def with_ball(kb):
    return dodge.Dodge(dataclasses.replace(env.config, low_level=dataclasses.replace(
        env.config.low_level, core=dataclasses.replace(env.config.low_level.core, scene=dataclasses.replace(
            env.config.low_level.core.scene, ball=kb)))))
  kb = ball.BallConfig(friction=(0.8, 0.005, 0.0), kinematic=True)
  kin = with_ball(kb)
  # Stepped below: the kinematic ball without its contact pairs (touches by
  # geometry). ``kin``, with its pairs, is only built, for the models' sizes.
  geo = with_ball(dataclasses.replace(kb, touch="geometry"))
  assert kin.layout.kinematic_ball and kin.mj_model.nv == env.mj_model.nv - 6
  assert geo.layout.ball_touch_geometry and geo.mj_model.npair == kin.mj_model.npair - 9
  reset, step = fns
  sf, sg = reset(jax.random.PRNGKey(2)), jax.jit(geo.reset)(jax.random.PRNGKey(2))
  np.testing.assert_allclose(np.asarray(sg.obs), np.asarray(sf.obs), atol=2e-3)
  p0, v0 = np.asarray(ball.ball_pos(geo.layout, sg.pipeline_state)), np.asarray(sg.obs[3:6])
  ends = {}
  for name, s, f in (("free", sf, step), ("geometry", sg, jax.jit(geo.step))):
    for k in range(1, 21):
      s = f(s, jnp.array([-1.0, 0.0, 0.0, -1.0]))  # stand still: the ball rolls into the legs
      if float(s.done):
        ends[name] = (k, float(s.metrics["collision"]))
        break
    if name != "free":
      np.testing.assert_allclose(np.asarray(ball.ball_pos(geo.layout, s.pipeline_state)), p0 + v0 * k * geo.dt,
                                 atol=1e-4)
  assert ends["free"] == ends["geometry"] and ends["free"][1] == 1.0, ends


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_actions_give_finite_learner_inputs_at_batch_1(env, fns, data):
  """The batch-1 half of the env-step fuzz (batch 16: tests/test_randomize.py): any
  4-vector, NaN and inf included, for three steps."""
  from conftest import FUZZ_VALUES  # pylint: disable=import-outside-toplevel
  reset, step = fns
  s = reset(jax.random.PRNGKey(5))
  for a in data.draw(hnp.arrays(np.float32, (3, 4), elements=FUZZ_VALUES)):
    s = step(s, jnp.asarray(a))
    assert np.all(np.isfinite(np.asarray(s.obs))) and np.isfinite(float(s.reward))
    assert float(s.done) in (0.0, 1.0) and float(s.done) >= float(s.metrics["diverged"])


def test_config_errors_name_the_key(pi_low):
  with pytest.raises(config.ConfigError, match="a_dist_scale > a_dist_min"):
    config.from_dict(dodge.DodgeConfig, {"a_dist_scale": 1.0, "a_dist_min": 2.0, "low_level_policy": pi_low})
  with pytest.raises(config.ConfigError, match=r"ball_setup.distance must be \[low, high\]"):
    config.from_dict(dodge.DodgeConfig, {"ball_setup": {"distance": [10, 3]}, "low_level_policy": pi_low})
  with pytest.raises(ValueError, match="low_level_policy: no policy folder"):
    dodge.DodgeConfig(low_level_policy="/nonexistent/policy")


def test_shipped_low_level_policy_is_named_portably(pi_low):
  """Configs name a shipped π_L by its manifest name ("low_level_pendulum"),
  never the absolute path of one checkout, so a run's config.yaml reads the
  same elsewhere; "shipped:<name>" is the same name. The default π_L is the
  manifest's."""
  folder = policy.ASSETS / "low_level_pendulum"
  for name in (str(folder), "shipped:low_level_pendulum", "low_level_pendulum"):
    assert policy.portable_name(name) == "low_level_pendulum"
    assert dodge.DodgeConfig(low_level_policy=name).low_level_policy == "low_level_pendulum"
    assert policy.folder(name) == folder
  # The absolute path written on another machine (a GPU run's config.yaml).
  assert policy.portable_name("/elsewhere/repo/cassie_mjx/assets/policies/low_level_pendulum") == \
      "low_level_pendulum"
  assert policy.portable_name(pi_low) == pi_low  # a user's folder stays a path
  assert policy.portable_name("shipped:nothing") == "shipped:nothing"  # not in the manifest: as written
  with pytest.raises(ValueError, match="no policy folder .* at shipped:nothing; the package ships the π_L "
                                       "low_level_pendulum, low_level_pendulum_fast"):
    dodge.DodgeConfig(low_level_policy="shipped:nothing")
  assert dodge.DodgeConfig().low_level_policy == shipped.default_low_level() == "low_level_pendulum"


def test_every_shipped_pi_low_loads_and_the_dodging_env_adopts_its_reference():
  """Each shipped π_L (a manifest low_level entry) is a frozen MLP of its
  own low-level env's observation size, and a dodging config that names it
  takes over what its actions mean from its task.yaml: the pendulum π_L
  brings its pendulum launch and feed-forwards with it."""
  assert shipped.low_levels() == ["low_level_pendulum", "low_level_pendulum_fast"]
  for name in shipped.low_levels():
    folder = policy.folder(name)
    trained = low_level.trained_config(name)
    n_obs = low_level.LowLevel(trained).observation_size
    a = policy.load_frozen(folder, observation_size=n_obs)(jnp.zeros(n_obs))
    assert a.shape == (10,) and np.all(np.isfinite(np.asarray(a))), folder.name
    cfg = dodge.DodgeConfig(low_level_policy=name)
    for key in low_level.MEANING_KEYS:
      if key != "core":  # the physics: π_L's own, with this task's ball (low_level_physics)
        assert getattr(cfg.low_level, key) == getattr(trained, key), (folder.name, key)
  pendulum = dodge.DodgeConfig(low_level_policy="low_level_pendulum").low_level.jump
  assert pendulum.launch == "pendulum" and pendulum.toe_feedforward == 1.0 and pendulum.load_shift == 1.0
  assert pendulum != reference.JumpConfig()  # taken from the folder, not the defaults
  fast = dodge.DodgeConfig(low_level_policy="low_level_pendulum_fast").low_level.jump
  assert (fast.crouch_height, fast.crouch_time) == (0.86, 0.2) and fast.launch == "pendulum"


def test_low_level_trained_with_other_action_scale_is_refused(pi_low, tmp_path):
  import shutil
  import yaml
  pol = tmp_path / "pi_low"
  shutil.copytree(pi_low, pol)
  (pol / "task.yaml").write_text(yaml.safe_dump({"task": "low_level", "env": {"action_scale": 0.5}}))
  ll = low_level.LowLevelConfig(action_scale=0.4)
  with pytest.raises(ValueError, match="low_level.action_scale: .* trained with 0.5, the dodging env has 0.4"):
    dodge.DodgeConfig(low_level_policy=str(pol), low_level=ll)  # checked when the config is built
  # Left at its default, the setting is taken from π_L's task.yaml.
  assert dodge.DodgeConfig(low_level_policy=str(pol)).low_level.action_scale == 0.5
  (pol / "task.yaml").write_text(yaml.safe_dump({"task": "low_level", "env": {"push_force": 5.0}}))
  dodge.check_low_level_match(dodge.DodgeConfig(low_level_policy=str(pol)))  # DR may differ


def test_a_dodging_task_may_use_another_ball_than_pi_low_trained_beside(pi_low, tmp_path):
  """π_L trains with the ball parked out of reach: the ball is not part of
  what its actions mean, but the rest of the physics is."""
  import shutil
  import yaml
  pol = tmp_path / "pi_low"
  shutil.copytree(pi_low, pol)
  (pol / "task.yaml").write_text(yaml.safe_dump(
      {"task": "low_level", "env": {"core": {"scene": {"timestep": 0.002, "ball": {"radius": 0.14}}}}}))
  # Left at its default, the core is taken from π_L, with this task's ball.
  cfg = config.from_dict(dodge.DodgeConfig, {"low_level_policy": str(pol),
                                             "low_level": {"core": {"scene": {"ball": {"radius": 0.11}}}}})
  assert cfg.low_level.core.scene.timestep == 0.002 and cfg.low_level.core.scene.ball.radius == 0.11
  # A core set by the task keeps the task's physics, so a timestep π_L
  # did not train with is refused ...
  with pytest.raises(ValueError, match="low_level.core: .* trained with"):
    config.from_dict(dodge.DodgeConfig, {"low_level_policy": str(pol), "low_level": {
        "core": {"scene": {"timestep": 0.0025, "ball": {"radius": 0.11}}}}})
  # ... and the same timestep with another ball is accepted.
  cfg = config.from_dict(dodge.DodgeConfig, {"low_level_policy": str(pol), "low_level": {
      "core": {"scene": {"timestep": 0.002, "ball": {"radius": 0.11, "mass": 0.45}}}}})
  assert cfg.low_level.core.scene.ball.radius == 0.11 and cfg.low_level.core.scene.timestep == 0.002
  # Nothing set: π_L's physics, the default ball.
  cfg = dodge.DodgeConfig(low_level_policy=str(pol))
  assert cfg.low_level.core.scene.timestep == 0.002
  # A π_L trained without the ball in its scene (scene.with_ball: false,
  # configs/low_level_pendulum.yaml) drives a dodging task that has one ...
  (pol / "task.yaml").write_text(yaml.safe_dump(
      {"task": "low_level", "env": {"core": {"scene": {"cone": "elliptic", "with_ball": False}}}}))
  cfg = dodge.DodgeConfig(low_level_policy=str(pol))
  assert cfg.low_level.core.scene.cone == "elliptic" and cfg.low_level.core.scene.with_ball
  # ... and the dodging task refuses to lose its ball.
  with pytest.raises(ValueError, match="low_level.core.scene.with_ball: the dodging task needs its ball"):
    config.from_dict(dodge.DodgeConfig, {"low_level_policy": str(pol), "low_level": {
        "core": {"scene": {"cone": "elliptic", "with_ball": False}}}})


def test_low_level_physics_own_runs_pi_low_on_the_dodging_scene(pi_low, tmp_path):
  """``low_level_physics: own``: the dodging env keeps the scene its config
  sets (here the reduced model at twice the timestep, which π_L was not
  trained on) and takes only π_L's PD gains; by default such a scene is
  refused, and the error names the option. Other PD gains are refused
  either way."""
  import shutil
  import yaml
  pol = tmp_path / "pi_low"
  shutil.copytree(pi_low, pol)
  (pol / "task.yaml").write_text(yaml.safe_dump(
      {"task": "low_level", "env": {"core": {"scene": {"cone": "elliptic", "kp": [300.0, 200, 200, 500, 20]}}}}))
  reduced = dict(scene.REDUCED)
  with pytest.raises(ValueError, match="low_level.core: .* or env.low_level_physics=own"):
    config.from_dict(dodge.DodgeConfig, {"low_level_policy": str(pol), "low_level": {"core": {"scene": reduced}}})
  cfg = config.from_dict(dodge.DodgeConfig, {"low_level_policy": str(pol), "low_level_physics": "own",
                                             "low_level": {"core": {"scene": reduced}}})
  sc = cfg.low_level.core.scene
  assert (sc.achilles_rod, sc.timestep, sc.cone) == ("distance", 1 / 240, "pyramidal")  # its own physics ...
  assert sc.kp == (300.0, 200, 200, 500, 20)  # ... with π_L's PD gains
  env = dodge.Dodge(cfg)
  assert env.n_substeps == 8 and env.mj_model.nv == 22 + 6  # the reduced robot and the free ball
  with pytest.raises(ValueError, match="low_level.core: .* trained with"):
    config.from_dict(dodge.DodgeConfig, {"low_level_policy": str(pol), "low_level_physics": "own",
                                         "low_level": {"core": {"scene": dict(reduced, kp=[450.0, 200, 200, 500, 20])}}})
  with pytest.raises(ValueError, match="low_level_physics must be one of"):
    dodge.DodgeConfig(low_level_policy=str(pol), low_level_physics="mine")


def test_setup_configs_validate(pi_low):
  from cassie_mjx.learning import config as run_config
  import pathlib
  root = pathlib.Path(cassie_mjx.__file__).resolve().parent.parent / "configs"
  for n, setup in ((1, (1.75, 1.75)), (2, (1.75, 10.0)), (3, (1.75, 10.0))):
    data = config.apply_overrides(config.load_yaml(root / f"dodge_setup{n}.yaml"), [f"env.low_level_policy={pi_low}"])
    cfg, env_cfg = run_config.resolve(data)
    assert cfg.task == "dodge" and env_cfg.ball_setup.speed == setup
    assert env_cfg.fix_vy == (n < 3)
    # The report's ball keeps its speed: no rolling friction in the setups,
    # the scene's other ball settings (and the scene default's 0.002 m) untouched.
    setup_ball = env_cfg.low_level.core.scene.ball
    assert setup_ball.friction[2] == 0.0 and setup_ball.friction[:2] == ball.BallConfig().friction[:2]
    assert (setup_ball.radius, setup_ball.mass) == (ball.BallConfig().radius, ball.BallConfig().mass)
    assert ball.BallConfig().friction[2] > 0
    assert setup_ball.kinematic and not ball.BallConfig().kinematic  # the setups' ball moves without DoFs
    # Setups 2 and 3 inherit setup 1's recipe (`base: dodge_setup1.yaml`) ...
    assert env_cfg.reward == dodge.RewardScales(hop_timing=10.0, dodge=33.0)
    assert (env_cfg.hop_timing_width, env_cfg.end_after_pass) == (0.15, 0.5)
    assert cfg.run_name == f"dodge_setup{n}" and cfg.ppo.num_envs == 8192
    # ... and the evaluation strips it back to the report's reward and episodes.
    report = eval_dodge.report_protocol(env_cfg)
    assert report.reward == dodge.RewardScales() and report.end_after_pass == 0.0
    assert dataclasses.asdict(report.reward) == {"agreement": 1.0, "alive": 0.0, "dodge": 0.0, "collision": 0.0,
                                                 "hop_timing": 0.0, "a_dist_steady": 0.0}
    assert report.ball_setup == env_cfg.ball_setup and report.low_level == env_cfg.low_level
  assert env_cfg.ball_setup.speed_up_to_distance and env_cfg.ball_setup.angle[1] > 6.28


def test_step_carries_the_metrics_it_does_not_write(env):
  """Brax's evaluator adds ``reward`` to the metrics at its reset and then
  scans the step, whose carry must keep its keys: a dodging step that drops
  it makes a deterministic evaluation of a dodging run (``ppo.run_evals``,
  the stop's confirmation) fail to trace. Shapes
  only (jax.eval_shape: traced, not compiled)."""
  s = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
  s = s.replace(metrics={**s.metrics, "reward": s.reward})
  out = jax.eval_shape(env.step, s, jax.ShapeDtypeStruct((env.action_size,), jnp.float32))
  assert set(out.metrics) == set(s.metrics)


def test_a_copy_swaps_sys_without_touching_the_original(env):
  """Dodge's ``sys`` is its low level's: a copy (``base.wrap_for_training``
  wraps one for the DR wrapper) has a low level of its own."""
  c = copy.copy(env)
  assert c.ll is not env.ll and c.pi_low is env.pi_low and c.config is env.config
  swapped = env.sys.replace(body_mass=env.sys.body_mass * 2.0)
  c.sys = swapped
  assert c.sys is swapped and c.ll.sys is swapped
  assert env.sys is not swapped and env.ll.sys is not swapped


def test_action_delay_applies_the_previous_steps_action(env, fns):
  """An episode drawn as delayed (action_delay 1) hops one control step
  after π_H asks; an undelayed one (0) at once; the first step of a delayed
  episode applies the idle action (no hop)."""
  reset, step = fns
  delayed_env = dodge.Dodge(dataclasses.replace(env.config, action_delay=1.0))
  d_reset, d_step = jax.jit(delayed_env.reset), jax.jit(delayed_env.step)
  key = jax.random.PRNGKey(4)
  hop, stand = jnp.array([1.0, 0.0, 0.0, -1.0]), jnp.array([-1.0, 0.0, 0.0, -1.0])
  now, late = reset(key), d_reset(key)
  assert float(now.info["delayed"]) == 0.0 and float(late.info["delayed"]) == 1.0
  now1, late1 = step(now, hop), d_step(late, hop)
  assert float(now1.metrics["jumps"]) == 1.0 and float(late1.metrics["jumps"]) == 0.0
  np.testing.assert_array_equal(np.asarray(late1.info["prev_action"]), np.asarray(hop))
  late2 = d_step(late1, stand)  # the hop asked for at the first step starts now
  assert float(late2.metrics["jumps"]) == 1.0
  with pytest.raises(ValueError, match="action_delay must be a share of episodes"):
    dataclasses.replace(env.config, action_delay=1.5)


def test_ball_obs_noise_perturbs_only_the_observed_ball(env, fns):
  """ball_obs_noise: the observed ball position and velocity (and their
  history) carry noise of about that std; the physics, the distance that
  the reward and the termination read, and the rest of the observation do not."""
  reset, step = fns
  noisy = dodge.Dodge(dataclasses.replace(env.config, ball_obs_noise=0.05))
  n_reset, n_step = jax.jit(noisy.reset), jax.jit(noisy.step)
  key, a = jax.random.PRNGKey(5), jnp.array([-1.0, 0.0, 0.0, -1.0])
  s, t = step(reset(key), a), n_step(n_reset(key), a)
  np.testing.assert_array_equal(np.asarray(s.pipeline_state.qpos), np.asarray(t.pipeline_state.qpos))
  assert float(s.reward) == float(t.reward)
  lay = env.obs_layout()
  diff = np.asarray(t.obs - s.obs)
  seen = np.concatenate([diff[slice(*lay["ball_rel"])], diff[slice(*lay["ball_vel"])]])
  assert 0.0 < np.abs(seen).max() < 0.05 * 5  # noise within 5 sigma
  np.testing.assert_array_equal(diff[slice(*lay["robot"])], 0.0)
  t2 = n_step(t, a)  # a new draw every step
  assert not np.array_equal(np.asarray(t2.obs[:3] - t.obs[:3]),
                            np.asarray(step(s, a).obs[:3] - s.obs[:3]))
  with pytest.raises(ValueError, match="ball_obs_noise must be >= 0"):
    dataclasses.replace(env.config, ball_obs_noise=-0.1)


def test_scratch_configs_train_from_random_initialisation(pi_low):
  """The from-scratch recipe: every setup config has π_H's own randomisation
  on, π_L's domain randomisation on, fresh resets, no clone; the curriculum
  runs setups 1 -> 2 -> 3 without a clone stage."""
  from cassie_mjx.learning import curriculum
  from cassie_mjx.learning import config as run_config
  import pathlib
  root = pathlib.Path(cassie_mjx.__file__).resolve().parent.parent / "configs"
  name, stages = curriculum.resolve(config.load_yaml(root / "dodge_scratch_curriculum.yaml"), root)
  assert [eval_dodge.setup_of(run_config.resolve(s["config"])[1]) for s in stages] == [1, 2, 3]
  for st in stages:
    assert "clone" not in st
    cfg, env_cfg = run_config.resolve(st["config"])
    assert env_cfg.ball_obs_noise > 0 and 0 < env_cfg.action_delay < 1
    assert env_cfg.low_level.randomization.enabled and cfg.ppo.fresh_resets and cfg.ppo.run_evals
    assert cfg.stop.metric == "dodged" and cfg.stop.confirms


def test_a_dist_steady_measures_a_dist_from_its_first_crossing_on(env, fns, pi_low):
  reset, step = fns
  s = reset(jax.random.PRNGKey(0))  # the ball 1.2 m away: a_dist 10 m crosses d at once
  s1 = step(s, jnp.array([1.0, 0.0, 0.0, 1.0]))
  assert float(s1.metrics["a_dist_first"]) == 10.0 and float(s1.metrics["reward/a_dist_steady"]) == 0.0
  s2 = step(s1, jnp.array([1.0, 0.0, 0.0, 0.5]))  # a_dist moves to 5 m after the crossing
  assert float(s2.metrics["reward/a_dist_steady"]) == pytest.approx(5.0)
  assert float(s2.reward) == 1.0  # weight 0 (the default): logged, not paid
  terms = dodge.reward_terms(jnp.array(1.0), jnp.array(2.0), jnp.array(5.0), False, False, 0.0, 5.0)
  steady = dodge.DodgeConfig(low_level_policy=pi_low, reward=dodge.RewardScales(a_dist_steady=-0.1))
  assert float(dodge.total_reward(terms, steady)) == pytest.approx(0.5)
  with pytest.raises(ValueError, match="reward.a_dist_steady must be a penalty weight: <= 0"):
    dodge.DodgeConfig(low_level_policy=pi_low, reward=dodge.RewardScales(a_dist_steady=0.1))


@settings(max_examples=200, deadline=None)
@given(vel=hnp.arrays(np.float32, 2, elements=st.floats(-9.0, 9.0, width=32)),
       rel=hnp.arrays(np.float32, 2, elements=st.floats(-10.0, 10.0, width=32)),
       a_max=st.floats(0.0, 20.0), speed_up=st.floats(0.0, 3.0))
def test_the_steering_bound_holds_for_every_ball_and_target(vel, rel, a_max, speed_up):
  """Each control step an adversarial ball's velocity changes across its
  heading by at most a_max x dt, and along it by speed_up x dt."""
  dt = 1.0 / 30.0
  v = jnp.array([vel[0], vel[1], 0.0])
  new = np.asarray(ball.steer_ball(v, jnp.zeros(3), jnp.array([rel[0], rel[1], 0.9]), dt, a_max, speed_up))
  speed = float(np.linalg.norm(vel))
  if speed < 1e-3:
    return
  assert np.linalg.norm(new[:2]) == pytest.approx(speed + speed_up * dt, rel=1e-4, abs=1e-5)
  turn = abs(np.arctan2(vel[0] * new[1] - vel[1] * new[0], vel @ new[:2]))
  assert turn <= a_max * dt / max(speed, 1e-3) + 1e-5  # a lateral acceleration of at most a_max
  assert new[2] == 0.0


def test_an_adversarial_ball_turns_toward_the_pelvis_within_its_lateral_acceleration(env, pi_low):
  dt = 1.0 / 30.0
  pos, vel = jnp.array([5.0, 0.0, 0.14]), jnp.array([-2.0, 0.0, 0.0])
  # The pelvis 90 degrees off the ball's heading: a turn of a_max * dt / speed.
  v = ball.steer_ball(vel, pos, jnp.array([5.0, 3.0, 1.0]), dt, a_max=3.0)
  assert float(jnp.linalg.norm(v[:2])) == pytest.approx(2.0)
  assert float(jnp.arctan2(v[1], -v[0])) == pytest.approx(3.0 * dt / 2.0, rel=1e-5)  # turned toward +y
  # A target within reach is aimed at exactly; speed_up adds speed_up * dt.
  v = ball.steer_ball(vel, pos, jnp.array([0.0, 0.05, 1.0]), dt, a_max=100.0, speed_up=6.0)
  aim = jnp.array([-5.0, 0.05]) / jnp.linalg.norm(jnp.array([-5.0, 0.05]))
  np.testing.assert_allclose(np.asarray(v[:2]), np.asarray(aim * 2.2), rtol=1e-5)
  # In the env: a kinematic ball aimed 0.6 m beside Cassie is turned toward the pelvis until it passes.
  kb = ball.BallConfig(friction=(0.8, 0.005, 0.0), kinematic=True, touch="geometry")
  cfg = dataclasses.replace(env.config, adversary=dodge.Adversary(a_max=4.0), low_level=dataclasses.replace(
      env.config.low_level, core=dataclasses.replace(env.config.low_level.core, scene=dataclasses.replace(
          env.config.low_level.core.scene, ball=kb))))
  adv = dodge.Dodge(cfg)
  s = adv.reset(jax.random.PRNGKey(0))
  lay = adv.layout
  pos = ball.ball_pos(lay, s.pipeline_state)
  s = s.replace(pipeline_state=ball.set_ball(lay, s.pipeline_state, pos + jnp.array([0.0, 0.6, 0.0]),
                                              ball.ball_vel(lay, s.pipeline_state)))
  before = ball.ball_vel(lay, s.pipeline_state)
  after = ball.ball_vel(lay, adv.steered(s))
  assert float(jnp.linalg.norm(after[:2] - before[:2])) == pytest.approx(4.0 * adv.dt, rel=1e-3)
  passed = s.replace(info=dict(s.info, passed=jnp.ones(())))
  np.testing.assert_allclose(np.asarray(ball.ball_vel(lay, adv.steered(passed))), np.asarray(before))
  # An episode's own bound (reset_to's a_max, what eval.py's --a-max-sweep sets): 0 leaves the heading alone.
  straight = s.replace(info=dict(s.info, a_max=jnp.zeros(())))
  np.testing.assert_allclose(np.asarray(ball.ball_vel(lay, adv.steered(straight))), np.asarray(before), atol=1e-6)
  assert float(s.info["a_max"]) == 4.0  # reset's: the config's
  with pytest.raises(ValueError, match="a steering ball needs low_level.core.scene.ball.kinematic: true"):
    dodge.DodgeConfig(low_level_policy=pi_low, adversary=dodge.Adversary(a_max=1.0))
  with pytest.raises(ValueError, match="adversary.a_max must be >= 0"):
    dodge.Adversary(a_max=-1.0)
