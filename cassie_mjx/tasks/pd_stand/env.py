"""PD-stand task: residual motor targets around the standing pose, a ball
rolling at Cassie. The foundation's demo and benchmark task.

Action: 10 numbers in [-1, 1], scaled by ``action_scale`` (rad) around the
neutral standing motor positions. Observation: the robot's sensors
(``robot.proprioception``) plus the ball's position and velocity relative to
the pelvis. Reward: named terms, each logged as ``reward/<name>``.
Termination: a fall or any Cassie-ball contact.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cassie_mjx.sim import ball, robot
from cassie_mjx.tasks import base


@dataclasses.dataclass(frozen=True)
class RewardScales:
  """Weights of PDStand's reward terms; the reward is their weighted sum times the control period."""
  alive: float = 1.0  # the constant 1 of every step
  height: float = 1.0  # exp(-20 (z - target_height)^2), z the pelvis height (m)
  upright: float = 0.5  # the pelvis's up axis along world up (1 upright)
  action_rate: float = -0.01  # |a - a_prev|^2 (a penalty)


@dataclasses.dataclass(frozen=True)
class PDStandConfig:
  core: base.CoreConfig = dataclasses.field(default_factory=base.CoreConfig)  # physics and control rate
  action_scale: float = 0.3  # rad of motor target per unit of action, around the neutral standing pose
  ball_distance: tuple[float, float] = (3.5, 10.0)  # m, the ball's start along +x, U[lo, hi]
  ball_speed: tuple[float, float] = (1.75, 1.75)  # m/s towards Cassie, U[lo, hi]
  target_height: float = 0.95  # m, the pelvis height the height term pays for
  reward: RewardScales = dataclasses.field(default_factory=RewardScales)  # reward weights

  def __post_init__(self):
    for name in ("ball_distance", "ball_speed"):
      lo, hi = getattr(self, name)
      if not 0 <= lo <= hi:
        raise ValueError(f"{name} must be [low, high] with 0 <= low <= high, got {[lo, hi]}")
    if not self.action_scale > 0:
      raise ValueError(f"action_scale must be > 0 rad, got {self.action_scale}")


class PDStand(base.CassieEnv):
  """See the module docstring."""

  def __init__(self, config: PDStandConfig = PDStandConfig()):
    super().__init__(config.core)
    self.config = config
    self._neutral = jnp.asarray(robot.NEUTRAL_MOTORS)

  def reset(self, rng: jax.Array) -> base.State:
    lay, cfg = self.layout, self.config
    k_q, k_d, k_s = jax.random.split(rng, 3)
    qpos = jnp.asarray(lay.home_qpos)
    qpos = qpos.at[lay.motor_qpos].add(0.02 * jax.random.normal(k_q, (10,)))
    qvel = jnp.zeros(self.mj_model.nv)
    dist = jax.random.uniform(k_d, (), minval=cfg.ball_distance[0], maxval=cfg.ball_distance[1])
    speed = jax.random.uniform(k_s, (), minval=cfg.ball_speed[0], maxval=cfg.ball_speed[1])
    data = self.init_data(qpos, qvel, ball=ball.ball_start(lay, qpos[0:2], dist, speed))
    info = {"last_action": jnp.zeros(10), "rng": rng}
    metrics = {f"reward/{k}": jnp.zeros(()) for k in dataclasses.asdict(cfg.reward)}
    metrics["ball_contact"] = jnp.zeros(())
    metrics["fall"] = jnp.zeros(())
    metrics["diverged"] = jnp.zeros(())
    return base.State(data, self._obs(data), jnp.zeros(()), jnp.zeros(()), metrics, info)

  def step(self, state: base.State, action: jax.Array) -> base.State:
    cfg = self.config
    action = jnp.clip(action, -1.0, 1.0)
    targets = self._neutral + cfg.action_scale * action
    data, hit = self.physics_step_watching(state.pipeline_state, targets, watch=self.ball_touch)
    fall = self.fallen(data)
    terms = self._reward_terms(data, action, state.info["last_action"])
    scales = dataclasses.asdict(cfg.reward)
    reward = sum(scales[k] * v for k, v in terms.items()) * self.dt
    done = (fall | hit).astype(jnp.float32)
    metrics = {f"reward/{k}": v for k, v in terms.items()}
    metrics["ball_contact"] = hit.astype(jnp.float32)
    metrics["fall"] = fall.astype(jnp.float32)
    info = dict(state.info, last_action=action)
    return self.finish_step(state, data, self._obs(data), reward, done, metrics, info)

  def _reward_terms(self, data, action, last_action):
    lay, cfg = self.layout, self.config
    up = -robot.gravity_in_pelvis(lay, data)[2]
    return {
        "alive": jnp.ones(()),
        "height": jnp.exp(-20.0 * jnp.square(data.qpos[2] - cfg.target_height)),
        "upright": up,
        "action_rate": jnp.sum(jnp.square(action - last_action)),
    }

  def _obs(self, data):
    lay = self.layout
    rel = ball.ball_pos(lay, data) - robot.pelvis_pos(lay, data)
    return jnp.concatenate([robot.proprioception(lay, data), rel, ball.ball_vel(lay, data)])
