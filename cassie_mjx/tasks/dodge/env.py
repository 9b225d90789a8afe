"""High-level task: dodge a ball rolling at Cassie (the report's π_H).

The frozen low-level policy π_L runs inside ``step`` (same jitted program,
30 Hz): π_H chooses commands, π_L turns them into motor targets.

Action a_H in [-1, 1]^4 = [a_ref, v_x, v_y, a_dist]:

* a_ref >= 0 requests a hop (``jump_threshold``, beyond the report, shifts
  that point); once a hop starts it is latched on π_L until it ends (the
  reward still uses the raw a_ref);
* v_x, v_y are scaled by π_L's ``command_range`` (v_y = 0 when
  ``fix_vy``: setups 1 and 2);
* a_dist = 10 m x output, clipped below at 1 m.

Reward: sum(scale * term) over named terms (:func:`reward_terms`, weights
:class:`RewardScales`; each term is logged as ``reward/<name>``). The default
is the report's (0 or 1): ``agreement``, 1 when the hop decision agrees with
the threshold, i.e. ``(a_ref >= 0) == (d <= a_dist)``, d the ball-pelvis
distance (Euclidean; or squared with ``squared_distance``). Optional, weight
0 by default: ``alive`` (1 every step), ``dodge`` once when the ball passes
untouched, ``collision`` at a contact, ``hop_timing`` at each hop's start for
how well it is timed to the ball, ``a_dist_steady`` for a_dist moving after
it first meets d.

Observation: ball position relative to the pelvis, ball velocity, Cassie's
observable state (the low-level sensors), π_L's mode and phase, and 1 s
histories (10 entries, every 3rd step) of a_ref, the relative ball position
and a_dist.

Termination: any Cassie-ball contact, a fall; episodes last at most
``episode_length`` steps (1000 in the report: max return 1000), or, with
``end_after_pass`` > 0 (beyond the report), end that many seconds after
the ball has passed.

Per-episode metrics (Brax sums them over the episode): ``dodged`` (1 when
the ball has passed Cassie without touching it), ``collision``, ``fall``,
``jumps``, ``a_dist_first`` (a_dist at the first step with d <= a_dist) and
``vy_abs`` (|v_y| commanded at hop starts).
"""

from __future__ import annotations

import copy
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from cassie_mjx import policy as policy_io
from cassie_mjx import shipped
from cassie_mjx.sim import ball, robot, scene
from cassie_mjx.tasks import base
from cassie_mjx.tasks.low_level import env as low_level

HIST = 10
HIST_EVERY = 3
# The action a delayed episode applies at its first step: no hop, no velocity.
IDLE_ACTION = np.array([-1.0, 0.0, 0.0, 0.0], np.float32)


@dataclasses.dataclass(frozen=True)
class BallSetup:
  """Where the ball starts and how fast it rolls (the report's setups)."""
  distance: tuple[float, float] = (3.5, 10.0)  # r_0 (m)
  speed: tuple[float, float] = (1.75, 1.75)  # m/s
  speed_up_to_distance: bool = False  # setup 3: speed ~ U[lo, r_0]
  angle: tuple[float, float] = (0.0, 0.0)  # direction of the ball from Cassie (rad)
  length: tuple[float, float] | None = None  # m, a cylinder's length per episode (null: the scene's)
  diameter: tuple[float, float] | None = None  # m, a cylinder's diameter per episode (null: the scene's)

  def __post_init__(self):
    for name in ("distance", "speed", "angle", "length", "diameter"):
      if getattr(self, name) is None:
        continue
      lo, hi = getattr(self, name)
      if lo > hi:
        raise ValueError(f"ball_setup.{name} must be [low, high] with low <= high, got {[lo, hi]}")
    for name in ("length", "diameter"):
      if getattr(self, name) is not None and not getattr(self, name)[0] > 0:
        raise ValueError(f"ball_setup.{name} must be [low, high] with 0 < low, got {list(getattr(self, name))}")
    if self.distance[0] <= 0.5:
      raise ValueError(f"ball_setup.distance must start beyond 0.5 m, got {list(self.distance)}")
    if self.speed[0] < 0:
      raise ValueError(f"ball_setup.speed must be >= 0, got {list(self.speed)}")


@dataclasses.dataclass(frozen=True)
class Adversary:
  """A ball that keeps aiming at Cassie (beyond the report; all 0: its
  straight ball). Each control step, until the ball has passed, its heading
  turns toward the pelvis (``predict`` > 0: where the pelvis will be that
  many seconds on, at its current velocity) by at most what a lateral
  acceleration ``a_max`` gives, and its speed grows by ``speed_up``. Needs
  the kinematic ball (``scene.ball.kinematic``), whose velocity is state."""
  a_max: float = 0.0  # m/s^2, the largest lateral acceleration of the steering
  speed_up: float = 0.0  # m/s^2 along the heading
  predict: float = 0.0  # s ahead that the aim point is extrapolated from the pelvis velocity

  def __post_init__(self):
    for name in ("a_max", "speed_up", "predict"):
      if not getattr(self, name) >= 0:
        raise ValueError(f"adversary.{name} must be >= 0, got {getattr(self, name)}")

  @property
  def active(self) -> bool:
    return self.a_max > 0 or self.speed_up > 0


@dataclasses.dataclass(frozen=True)
class RewardScales:
  """Weights of π_H's reward terms (:func:`reward_terms`; docs/dodging.md, "Reward"); the reward is
  sum(scale * term). The defaults are the report's reward, the agreement alone; penalties weigh <= 0."""
  agreement: float = 1.0  # 1 when (a_ref >= 0) == (d <= a_dist): the report's 0/1 table
  alive: float = 0.0  # the constant 1 of every step (agreement 0, alive 1: the ablation of a 1-per-step reward)
  dodge: float = 0.0  # 1 once, when the ball has passed untouched
  collision: float = 0.0  # 1 once, at the contact that ends the episode (a penalty: <= 0)
  hop_timing: float = 0.0  # at a hop's start, 0..1 for how well it is timed to the ball (width: hop_timing_width)
  a_dist_steady: float = 0.0  # |a_dist - a_dist at its first crossing of d| (m), after it (a penalty: <= 0)


# Each term's allowed sign: +1 a reward (weight >= 0), -1 a penalty (weight <= 0).
REWARD_SIGNS = {"agreement": 1, "alive": 1, "dodge": 1, "collision": -1, "hop_timing": 1, "a_dist_steady": -1}


@dataclasses.dataclass(frozen=True)
class DodgeConfig:
  # π_L's task: what its actions and commands mean comes from its folder's task.yaml (low_level.MEANING_KEYS).
  low_level: low_level.LowLevelConfig = dataclasses.field(default_factory=low_level.LowLevelConfig)
  # π_L: a folder or a shipped policy's name; default the manifest's (cassie_mjx.shipped.default_low_level).
  low_level_policy: str = dataclasses.field(default_factory=shipped.default_low_level)
  # "trained": π_L's own physics (task.yaml) with this task's ball; "own": low_level.core.scene as set here.
  low_level_physics: str = "trained"
  ball_setup: BallSetup = dataclasses.field(default_factory=BallSetup)  # where the ball starts, how fast it rolls
  adversary: Adversary = dataclasses.field(default_factory=Adversary)  # a ball that re-aims at Cassie
  fix_vy: bool = True  # v_y = 0 whatever π_H outputs (setups 1 and 2)
  a_dist_scale: float = 10.0  # m: a_dist is this times its output
  a_dist_min: float = 1.0  # m: a_dist is clipped below at this
  squared_distance: bool = False  # True: d is the squared ball-pelvis distance (as the report writes it)
  pass_margin: float = 0.5  # the ball has passed when this far beyond the pelvis (m)
  reward: RewardScales = dataclasses.field(default_factory=RewardScales)  # reward weights (default: the report's)
  end_after_pass: float = 0.0  # s after an untouched pass at which the episode ends (0 = the report's: never)
  jump_threshold: float = 0.0  # raw a_ref that requests a hop (0 = the report's rule; docs/dodging.md, "Action")
  hop_timing_width: float = 0.3  # s, the width w of the hop_timing term's kernel (docs/dodging.md, "Reward")
  # True: 3 more inputs, the ball in the frame of its own path (docs/dodging.md, "Observation").
  ball_path_obs: bool = False
  # True: 5 more inputs, the object's length, radius and axis, one layout for a ball and a cylinder.
  object_obs: bool = False
  ball_obs_noise: float = 0.0  # std of Gaussian noise on the observed ball position (m) and velocity (m/s)
  action_delay: float = 0.0  # share of episodes whose π_H actions act one control step late

  def __post_init__(self):
    object.__setattr__(self, "low_level_policy", policy_io.portable_name(self.low_level_policy))
    if not (policy_io.folder(self.low_level_policy) / "network.json").is_file():
      raise ValueError(f"low_level_policy: no policy folder (network.json) at {self.low_level_policy}; "
                       f"the package ships the π_L {', '.join(shipped.low_levels())}, or train one "
                       "with configs/low_level_pendulum.yaml")
    if self.low_level_physics not in LOW_LEVEL_PHYSICS:
      raise ValueError(f"low_level_physics must be one of {list(LOW_LEVEL_PHYSICS)}, got {self.low_level_physics!r}")
    trained = low_level.trained_config(self.low_level_policy)  # read once
    adopted = adopt_low_level_meaning(self, trained)
    if adopted is not None:
      object.__setattr__(self, "low_level", adopted)
    check_low_level_match(self, trained)
    if not self.low_level.core.scene.with_ball:
      raise ValueError("low_level.core.scene.with_ball: the dodging task needs its ball (set it true)")
    for name, sign in REWARD_SIGNS.items():
      w = getattr(self.reward, name)
      if w * sign < 0:
        kind = "a reward weight: >= 0" if sign > 0 else "a penalty weight: <= 0"
        raise ValueError(f"reward.{name} must be {kind} (0 = off), got {w}")
    if not -1.0 < self.jump_threshold < 1.0:
      raise ValueError(f"jump_threshold must be in (-1, 1) (the a_ref output's range), got {self.jump_threshold}")
    if self.end_after_pass < 0:
      raise ValueError(f"end_after_pass must be >= 0 seconds (0 = never), got {self.end_after_pass}")
    if not self.hop_timing_width > 0:
      raise ValueError(f"hop_timing_width must be > 0 (s), got {self.hop_timing_width}")
    shape = self.low_level.core.scene.ball.shape
    for name in ("length", "diameter"):
      if getattr(self.ball_setup, name) is not None and shape != "cylinder":
        raise ValueError(f"ball_setup.{name}: a per-episode {name} is a cylinder's "
                         f"(low_level.core.scene.ball.shape: cylinder), the scene's object is a {shape}")
    if self.adversary.active and not self.low_level.core.scene.ball.kinematic:
      raise ValueError("adversary: a steering ball needs low_level.core.scene.ball.kinematic: true")
    if self.ball_obs_noise < 0:
      raise ValueError(f"ball_obs_noise must be >= 0 (m, m/s), got {self.ball_obs_noise}")
    if not 0 <= self.action_delay <= 1:
      raise ValueError(f"action_delay must be a share of episodes in [0, 1], got {self.action_delay}")
    if not self.a_dist_scale > self.a_dist_min > 0:
      raise ValueError(f"need a_dist_scale > a_dist_min > 0, got a_dist_scale={self.a_dist_scale}, "
                       f"a_dist_min={self.a_dist_min}")


# The scene fields that are the task's own, whatever π_L trained with: the
# ball (whether there is one, its size, mass, friction, touches and resting
# place; π_L trains with it parked out of reach or absent) and the
# floor-pelvis pair (it only acts on a fallen robot, after an episode ends).
TASK_SCENE = ("ball", "ball_park", "with_ball", "pelvis_floor")


def _with_task_scene_of(core: base.CoreConfig, other: scene.SceneConfig) -> base.CoreConfig:
  """``core`` with the :data:`TASK_SCENE` fields of ``other``."""
  return dataclasses.replace(core, scene=dataclasses.replace(
      core.scene, **{k: getattr(other, k) for k in TASK_SCENE}))


LOW_LEVEL_PHYSICS = ("trained", "own")
# The scene fields that change what π_L's actions do (its PD servos); the
# others are physics (DodgeConfig.low_level_physics).
SCENE_MEANING = ("kp", "kd")


def _meaning(ll: "low_level.LowLevelConfig", key: str, physics: str = "trained"):
  """``ll.<key>`` as far as it matters to π_L: the :data:`TASK_SCENE`
  fields are left out of ``core`` (a dodging task may use any ball);
  with ``physics="own"`` (``DodgeConfig.low_level_physics``) the whole scene
  but its PD gains is left out."""
  value = getattr(ll, key)
  if key != "core":
    return value
  if physics == "own":
    return dataclasses.replace(value, scene=scene.SceneConfig(**{k: getattr(value.scene, k) for k in SCENE_MEANING}))
  return _with_task_scene_of(value, scene.SceneConfig())


def adopt_low_level_meaning(config: "DodgeConfig", trained=None) -> "low_level.LowLevelConfig | None":
  """The π_L folder is the source of truth for what its actions mean: each
  of ``low_level.MEANING_KEYS`` left at its default in ``config.low_level`` takes the
  value π_L was trained with. Returns the updated low-level config (None
  when nothing changes). Values set to something else are left for
  :func:`check_low_level_match` to refuse. ``trained``: the folder's
  config if already read (:func:`cassie_mjx.tasks.low_level.env.trained_config`)."""
  trained = trained or low_level.trained_config(config.low_level_policy)
  if trained is None:
    return None
  default = low_level.LowLevelConfig()
  ph = config.low_level_physics
  take = {k: getattr(trained, k) for k in low_level.MEANING_KEYS
          if _meaning(config.low_level, k, ph) == _meaning(default, k, ph) != _meaning(trained, k, ph)}
  if "core" in take and ph == "own":  # π_L's PD gains and control period, this task's physics
    own = config.low_level.core.scene
    take["core"] = dataclasses.replace(take["core"], scene=dataclasses.replace(
        own, **{k: getattr(take["core"].scene, k) for k in SCENE_MEANING}))
  elif "core" in take:  # π_L's physics settings, this task's TASK_SCENE fields
    take["core"] = _with_task_scene_of(take["core"], config.low_level.core.scene)
  return dataclasses.replace(config.low_level, **take) if take else None


def check_low_level_match(config: "DodgeConfig", trained=None) -> None:
  """Raises if the π_L folder records a low-level config whose action
  meaning differs from ``config.low_level`` (``trained``: as above)."""
  trained = trained or low_level.trained_config(config.low_level_policy)
  if trained is None:
    return
  ph = config.low_level_physics
  bad = [k for k in low_level.MEANING_KEYS if _meaning(trained, k, ph) != _meaning(config.low_level, k, ph)]
  if bad:
    hint = "" if bad[0] != "core" or ph == "own" else \
        ", or env.low_level_physics=own to run π_L on this scene's physics"
    raise ValueError(f"low_level.{bad[0]}: π_L at {config.low_level_policy} was trained with "
                     f"{getattr(trained, bad[0])!r}, the dodging env has {getattr(config.low_level, bad[0])!r} "
                     f"(set env.low_level.{bad[0]} to match{hint})")


def reward_terms(a_ref, d, a_dist, passed, hit, timing=0.0, steady=0.0) -> dict:
  """The dodging reward as named terms, one per :class:`RewardScales` weight
  (each logged as ``reward/<name>``): ``agreement`` is the report's 0/1
  table, 1 when ``(a_ref >= 0) == (d <= a_dist)``; ``alive`` is 1;
  ``dodge`` and ``collision`` are the events (the ball ``passed``
  untouched, a ``hit``); ``hop_timing`` is ``timing`` (0..1 at a hop's
  start, see :func:`hop_timing_score`); ``a_dist_steady`` is ``steady`` (m,
  a_dist's distance from its value at the first crossing, after it)."""
  return {"agreement": jnp.where((a_ref >= 0.0) == (d <= a_dist), 1.0, 0.0), "alive": jnp.ones(()),
          "dodge": jnp.asarray(passed, jnp.float32), "collision": jnp.asarray(hit, jnp.float32),
          "hop_timing": jnp.asarray(timing, jnp.float32), "a_dist_steady": jnp.asarray(steady, jnp.float32)}


# Where a hop should have the ball at the middle of its flight: the ball's
# centre this far (m) in front of the pelvis. Swept with the 69.6 M-step π_L
# on setup 1 through the scripted baseline (12 balls at 3.5-6 m per value,
# CPU): 0.28 m ball 0.05/0.10/0.15/0.20/0.25 m -> 17/92/75/17/0 % dodged; a
# 0.22 m ball -0.20/0.00/0.15/0.34 m -> 0/67/100/0 % (docs/dodging.md,
# "The scripted π_H").
# π_L's flight comes a little later than the reference's, hence a lead above 0.
HOP_LEAD = 0.10


def mid_flight_time(ref, dt: float) -> float:
  """Seconds from a hop's start to the middle of the reference's flight."""
  flight = np.nonzero(np.asarray(ref.stance) < 0.5)[0]
  return float(flight.mean() + 1) * dt if flight.size else 0.5 * ref.n * dt


def hop_timing_score(along, speed_along, t_mid, width, lead=HOP_LEAD):
  """exp(-((tau - t_mid) / width)^2), tau = (-along - lead) / speed_along:
  the time until the ball (``along``: its signed distance along its path
  from the pelvis, negative before it passes; ``speed_along``: its speed
  along the path) is ``lead`` in front of the pelvis. 0 for a ball that
  does not approach."""
  tau = (-along - lead) / jnp.maximum(speed_along, 1e-3)
  return jnp.where(speed_along > 0.05, jnp.exp(-jnp.square((tau - t_mid) / width)), 0.0)


def total_reward(terms: dict, cfg: "DodgeConfig"):
  """sum(scale * term) over :func:`reward_terms`' terms, the scales ``cfg.reward``."""
  scales = dataclasses.asdict(cfg.reward)
  return sum(scales[k] * v for k, v in terms.items())


class Dodge(base.CassieEnv):
  """See the module docstring."""

  # Per-episode metrics that flag an event: at most 1 in an episode.
  rate_metrics = ("dodged", "collision", "fall", "diverged")

  def __init__(self, config: DodgeConfig | None = None):
    config = DodgeConfig() if config is None else config
    self.ll = low_level.LowLevel(config.low_level)
    # Share the low level's compiled scene: one model, one place.
    self.core = self.ll.core
    self.mj_model, self.sys, self.layout = self.ll.mj_model, self.ll.sys, self.ll.layout
    self.n_substeps = self.ll.n_substeps
    self._ctrl_lo, self._ctrl_hi = self.ll._ctrl_lo, self.ll._ctrl_hi  # pylint: disable=protected-access
    self._pelvis_body = self.ll._pelvis_body  # pylint: disable=protected-access
    self.config = config
    self.t_mid = mid_flight_time(self.ll.ref, self.dt)
    self.pi_low = policy_io.load_frozen(policy_io.folder(config.low_level_policy), observation_size=self.ll.observation_size)

  # The DR wrapper swaps ``sys`` on this env: keep the low level in sync.
  @property
  def sys(self):
    return self.ll.sys

  @sys.setter
  def sys(self, value):
    self.ll.sys = value

  def __copy__(self):
    """A shallow copy with a shallow copy of the low level: setting
    ``sys`` on it (Brax's DR wrapper, while it traces) leaves this env's
    ``sys`` alone (``base.wrap_for_training``)."""
    new = object.__new__(type(self))
    new.__dict__.update(self.__dict__)
    new.ll = copy.copy(self.ll)
    return new

  @property
  def action_size(self) -> int:
    return 4

  def _distance(self, data):
    return ball.ball_pelvis_distance(self.layout, data, squared=self.config.squared_distance)

  @property
  def sized_per_episode(self) -> bool:
    """The object's size is drawn per episode (``ball_setup.length`` or
    ``diameter``): the physics steps the model of each episode's size."""
    su = self.config.ball_setup
    return su.length is not None or su.diameter is not None

  def nominal_size(self) -> tuple[float, float]:
    """(length, diameter) of the scene's object (m; a sphere's length 0)."""
    return 2.0 * self.layout.ball_half_length, 2.0 * self.layout.ball_radius

  def episode_model(self, length, diameter):
    """A copy of the C model (``mj_model``) with the object of one
    episode's size (renders and C MuJoCo replays); ``mj_model`` itself for
    a sphere."""
    if not self.layout.ball_cylinder:
      return self.mj_model
    return ball.resize(self.layout, copy.deepcopy(self.mj_model), 0.5 * float(diameter), 0.5 * float(length))

  def sample_ball(self, rng: jax.Array):
    """(r_0, speed, angle, length, diameter, a_max) of one episode's object,
    drawn from ``ball_setup`` (length and diameter: the scene's where it
    draws none; a_max: ``adversary.a_max``)."""
    su = self.config.ball_setup
    k_r, k_s, k_a = jax.random.split(rng, 3)
    k_l, k_d = jax.random.split(jax.random.fold_in(rng, 3))
    r0 = jax.random.uniform(k_r, (), minval=su.distance[0], maxval=su.distance[1])
    hi = r0 if su.speed_up_to_distance else su.speed[1]
    speed = jax.random.uniform(k_s, (), minval=su.speed[0], maxval=jnp.maximum(hi, su.speed[0]))
    angle = jax.random.uniform(k_a, (), minval=su.angle[0], maxval=su.angle[1])
    nominal = self.nominal_size()
    size = [jnp.asarray(n, jnp.float32) if rg is None else jax.random.uniform(k, (), minval=rg[0], maxval=rg[1])
            for rg, k, n in ((su.length, k_l, nominal[0]), (su.diameter, k_d, nominal[1]))]
    return r0, speed, angle, size[0], size[1], jnp.asarray(self.config.adversary.a_max, jnp.float32)

  def reset(self, rng: jax.Array) -> base.State:
    rng, k_ball = jax.random.split(rng)
    return self.reset_to(rng, *self.sample_ball(k_ball))

  def reset_to(self, rng: jax.Array, r0, speed, angle, length=None, diameter=None, a_max=None) -> base.State:
    """An episode with the ball at distance ``r0`` (m) in direction ``angle``
    (rad, 0 = +x) rolling at ``speed`` (m/s) towards Cassie (evaluation grids
    use this; ``reset`` draws them from ``ball_setup``). ``length``,
    ``diameter``: a cylinder's size this episode (m; default the scene's);
    ``a_max``: an adversarial ball's steering bound this episode (m/s²;
    default ``adversary.a_max``; acts where the adversary is active)."""
    lay = self.layout
    rng, k_ll = jax.random.split(rng)
    k_delay, k_noise = jax.random.split(jax.random.fold_in(rng, 1))
    r0, speed, angle = (jnp.asarray(x, jnp.float32) for x in (r0, speed, angle))
    nominal = self.nominal_size()
    length, diameter = (jnp.asarray(n if x is None else x, jnp.float32) for x, n in zip((length, diameter), nominal))
    size = (0.5 * diameter, 0.5 * length)

    def place(q):
      pos, vel = ball.ball_start(lay, q[0:2], r0, speed, angle, radius=size[0])
      return pos, vel, jnp.stack(size)

    ll_state = self.ll.reset_standing(k_ll, place_ball=place)
    data = ll_state.pipeline_state
    ll_obs = ll_state.obs  # the ball is not part of π_L's observation
    rel, vel = self.observed_ball(data, k_noise)
    a_max = jnp.asarray(self.config.adversary.a_max if a_max is None else a_max, jnp.float32)
    info = {"rng": rng, "ll": ll_state.info, "ll_obs": ll_obs, "t": jnp.zeros((), jnp.int32), "a_max": a_max,
            "h_ref": jnp.zeros(HIST), "h_ball": jnp.tile(rel, HIST), "h_dist": jnp.zeros(HIST),
            "delayed": jax.random.bernoulli(k_delay, self.config.action_delay).astype(jnp.float32),
            "prev_action": jnp.asarray(IDLE_ACTION),
            "crossed": jnp.zeros(()), "a_dist_cross": jnp.zeros(()), "passed": jnp.zeros(()), "ball_dir": -jnp.array(
                [jnp.cos(angle), jnp.sin(angle), 0.0]), "r0": r0, "speed": speed}
    metrics = {k: jnp.zeros(()) for k in ("dodged", "collision", "fall", "jumps", "a_dist_first", "vy_abs",
                                          "diverged", *(f"reward/{t}" for t in dataclasses.asdict(self.config.reward)))}
    return base.State(data, self._obs(info, rel, vel, data), jnp.zeros(()), jnp.zeros(()), metrics, info)

  def observed_ball(self, data, noise_key):
    """The ball's position relative to the pelvis and its velocity as π_H
    sees them: with ``ball_obs_noise`` > 0, each plus Gaussian noise of
    that std (drawn with ``noise_key``)."""
    lay = self.layout
    rel = ball.ball_pos(lay, data) - robot.pelvis_pos(lay, data)
    vel = ball.ball_vel(lay, data)
    sd = self.config.ball_obs_noise
    if sd > 0:
      k_p, k_v = jax.random.split(noise_key)
      rel = rel + sd * jax.random.normal(k_p, rel.shape)
      vel = vel + sd * jax.random.normal(k_v, vel.shape)
    return rel, vel

  def decode_action(self, action):
    cfg = self.config
    action = jnp.clip(action, -1.0, 1.0)
    a_ref = action[0] - cfg.jump_threshold
    v = action[1:3] * self.ll.config.command_range
    if cfg.fix_vy:
      v = v.at[1].set(0.0)
    a_dist = jnp.maximum(cfg.a_dist_scale * action[3], cfg.a_dist_min)
    return a_ref, v, a_dist

  def step(self, state: base.State, action: jax.Array) -> base.State:
    plan = self.plan_step(state, action)
    data = plan["physics"]
    sys = ball.sized_model(self.layout, self.sys, data) if self.sized_per_episode else None
    data, hit = self.ll.physics_step_watching(data, plan["ll"]["targets"], plan["ll"]["push"],
                                              watch=self.ball_touch, sys=sys)
    return self.complete_step(state, plan, data, hit)

  def steered(self, state: base.State):
    """``state``'s physics with the adversarial ball's velocity turned
    toward the pelvis (:class:`Adversary`, ``ball.steer_ball``; the
    episode's ``a_max``, :meth:`reset_to`) until it has passed."""
    lay, adv, data = self.layout, self.config.adversary, state.pipeline_state
    pos, vel = ball.ball_pos(lay, data), ball.ball_vel(lay, data)
    target = robot.pelvis_pos(lay, data) + adv.predict * data.qvel[0:3]
    new = ball.steer_ball(vel, pos, target, self.dt, state.info["a_max"], adv.speed_up)
    return ball.set_ball(lay, data, pos, jnp.where(state.info["passed"] > 0, vel, new))

  def plan_step(self, state: base.State, action: jax.Array) -> dict:
    """The part of :meth:`step` before the physics: π_H's action decoded,
    π_L's action, π_L's plan (:meth:`LowLevel.plan_step`: latch, PD
    targets, push) and ``physics``, the state the period's physics starts
    from (an adversarial ball turned toward the pelvis, :meth:`steered`).
    Split out, like the low level's, so that C MuJoCo can run the physics
    in between (:mod:`cassie_mjx.tools.sim2sim`)."""
    info = state.info
    # An episode drawn as delayed (action_delay) applies the previous step's action.
    applied = jnp.where(info["delayed"] > 0, info["prev_action"], action)
    a_ref, v, a_dist = self.decode_action(applied)
    with jax.named_scope("low_level_policy"):  # a part of cassie_mjx.tools.profiling's summary
      ll_action = self.pi_low(info["ll_obs"])
    ll_in = base.State(state.pipeline_state, info["ll_obs"], jnp.zeros(()), jnp.zeros(()),
                       {}, info["ll"])
    physics = self.steered(state) if self.config.adversary.active else state.pipeline_state
    return {"a_ref": a_ref, "v": v, "a_dist": a_dist, "ll_in": ll_in, "action": action, "physics": physics,
            "ll": self.ll.plan_step(ll_in, ll_action, a_ref >= 0.0, v)}

  def complete_step(self, state: base.State, plan: dict, data, hit) -> base.State:
    """The part of :meth:`step` after the physics (``data``; ``hit``: the
    ball touched Cassie in one of the period's physics steps): π_L's phase,
    reward, termination, metrics, histories and observation."""
    cfg, lay = self.config, self.layout
    info = state.info
    a_ref, v, a_dist = plan["a_ref"], plan["v"], plan["a_dist"]
    was_standing = info["ll"]["mode"] == 0
    ll_out = self.ll.complete_step(plan["ll_in"], plan["ll"], data)
    started = was_standing & (ll_out.info["jumps"] > info["ll"]["jumps"])

    d = self._distance(data)
    fall = self.ll.fallen(data, self.ll.config.fall_height)
    rel = ball.ball_pos(lay, data) - robot.pelvis_pos(lay, data)
    beyond = jnp.dot(rel, info["ball_dir"]) > cfg.pass_margin
    newly_passed = beyond & (info["passed"] == 0) & ~hit  # passed: control steps since the pass + 1
    first_cross = (d <= a_dist) & (info["crossed"] == 0)
    # Scored from the ball's state before this period's physics: when the hop was asked for.
    rel0 = ball.ball_pos(lay, state.pipeline_state) - robot.pelvis_pos(lay, state.pipeline_state)
    timing = jnp.where(started, hop_timing_score(
        jnp.dot(rel0, info["ball_dir"]), jnp.dot(ball.ball_vel(lay, state.pipeline_state), info["ball_dir"]),
        self.t_mid, cfg.hop_timing_width), 0.0)
    steady = jnp.where(info["crossed"] > 0, jnp.abs(a_dist - info["a_dist_cross"]), 0.0)
    terms = reward_terms(a_ref, d, a_dist, newly_passed, hit, timing, steady)
    reward = total_reward(terms, cfg)
    t = info["t"] + 1
    roll = (t % HIST_EVERY) == 0

    def push(h, x):
      return jnp.where(roll, jnp.concatenate([jnp.atleast_1d(x), h[:-jnp.size(x)]]), h)

    rng, k_noise = jax.random.split(info["rng"]) if cfg.ball_obs_noise > 0 else (info["rng"], None)
    seen_rel, seen_vel = self.observed_ball(data, k_noise)
    info = dict(info, rng=rng, ll=ll_out.info, ll_obs=ll_out.obs, t=t, prev_action=plan["action"],
                h_ref=push(info["h_ref"], a_ref), h_ball=push(info["h_ball"], seen_rel),
                h_dist=push(info["h_dist"], a_dist / cfg.a_dist_scale),
                crossed=jnp.maximum(info["crossed"], first_cross.astype(jnp.float32)),
                a_dist_cross=jnp.where(first_cross, a_dist, info["a_dist_cross"]),
                passed=jnp.where(info["passed"] > 0, info["passed"] + 1.0, newly_passed.astype(jnp.float32)))
    metrics = {
        "dodged": newly_passed.astype(jnp.float32),
        "collision": hit.astype(jnp.float32),
        "fall": fall.astype(jnp.float32),
        "jumps": started.astype(jnp.float32),
        "a_dist_first": jnp.where(first_cross, a_dist, 0.0),
        "vy_abs": jnp.where(started, jnp.abs(v[1]), 0.0),
        **{f"reward/{k}": v for k, v in terms.items()},
    }
    over = (cfg.end_after_pass > 0) & ((info["passed"] - 1.0) * self.dt >= cfg.end_after_pass)
    done = (hit | fall | over).astype(jnp.float32)
    return self.finish_step(state, data, self._obs(info, seen_rel, seen_vel, data), reward, done, metrics, info)

  def obs_layout(self) -> dict[str, tuple[int, int]]:
    sizes = [("ball_rel", 3), ("ball_vel", 3), ("robot", 41), ("ll_mode", 2), ("h_ref", HIST),
             ("h_ball", 3 * HIST), ("h_dist", HIST)] + ([("ball_path", 3)] if self.config.ball_path_obs else []) + (
                 [("object", len(ball.OBJECT_FEATURES))] if self.config.object_obs else [])
    return base.slices(sizes)

  def _obs(self, info, rel, vel, data):
    """π_H's observation from the observed ball (``rel``, ``vel``:
    :meth:`observed_ball`), ``info`` and the physics ``data`` (the object's
    geometry, ``ball.object_features``)."""
    ll = info["ll"]
    sensors = info["ll_obs"][:41]
    mode = jnp.stack([ll["mode"].astype(jnp.float32), ll["phase"].astype(jnp.float32) / self.ll.n_jump])
    extra = [ball.ball_path_features(rel[:2], vel[:2])] if self.config.ball_path_obs else []
    if self.config.object_obs:
      extra.append(ball.object_features(self.layout, data))
    return jnp.concatenate([rel, vel, sensors, mode, info["h_ref"], info["h_ball"], info["h_dist"], *extra])
