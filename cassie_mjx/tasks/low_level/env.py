"""Low-level task: standing and hopping primitives with commanded velocity.

The policy π_L tracks the reference of :mod:`cassie_mjx.tasks.low_level.reference`.

Commands (set as parameters, not observations of the network proper, as in
the report; they shape the reference states that *are* observed):
``jump`` (request a hop; latched until the hop ends), ``vx``, ``vy`` (hop
velocity in the heading frame, m/s, within ``command_range``).

* During training (``step``), a random schedule issues the commands: stand
  for U[gap] seconds, hop with a random (vx, vy), stand again, ...
* Other tasks (the dodging env) drive it through :meth:`LowLevel.command_step`.

Observation (``obs_layout`` lists the slices): gravity in the pelvis frame,
gyro, pelvis linear velocity (pelvis frame), motor and passive joint
positions and velocities, heading error (sin, cos), the previous action, the
motor positions and gravity of the 2 previous control steps, and the
reference states 1, 3 and 7 control steps ahead (20 numbers each: see
:meth:`LowLevel.reference_state`). No global position is observed.

Action: 10 residuals in [-1, 1] added, times ``action_scale`` (0.3) rad, to the
reference motor angles of the next step; PD servos track the result. With
``jump.toe_feedforward`` > 0 the foot motors' targets also get the offset that
puts the reference's toe torque on them (``JumpReference.toe_torque`` / Kp,
times vx), and with ``jump.load_shift`` > 0 the hip and knee motors' targets
the offset that moves the load between the feet (``JumpReference.leg_torque``
/ Kp, times vy); the tracked reference (``motor_pos``, the observed reference
states) includes neither.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from cassie_mjx import config as cfgmod
from cassie_mjx import policy as policy_io
from cassie_mjx.sim import randomize, robot, rotations
from cassie_mjx.tasks import base
from cassie_mjx.tasks.low_level import reference

LOOKAHEAD = (1, 3, 7)
# Low-level settings that change what π_L's actions and commands mean: a π_L
# folder's task.yaml is the source of truth for them (the dodging env adopts
# them, eval_low_level evaluates with them).
MEANING_KEYS = ("action_scale", "command_range", "core", "jump")
REF_SIZE = 20
FLIGHT_CLEARANCE = 0.05  # m: both soles this high = airborne (metric and reward)


def both_feet_up(feet_z: jax.Array) -> jax.Array:
  """Both foot sites more than ``FLIGHT_CLEARANCE`` above their standing height."""
  return jnp.min(feet_z) - reference.FOOT_SITE_REST > FLIGHT_CLEARANCE


@dataclasses.dataclass(frozen=True)
class RewardScales:
  """Weights of π_L's reward terms (:meth:`LowLevel._reward_terms`; docs/low_level.md, "Environment
  (`cassie_mjx/tasks/low_level/env.py`)")."""
  motor_pos: float = 0.3  # exp(-4 |q - q_ref|^2) over the 10 motors
  pelvis_height: float = 0.2  # exp(-40 dz^2) against the reference height
  pelvis_vel: float = 0.2  # exp(-3 |dv_xy|^2 - dv_z^2) against the reference velocity
  pelvis_pos: float = 0.1  # exp(-3 |dp_xy|^2) against the hop's origin plus the reference's travel
  orientation: float = 0.15  # exp(-10 |g_xy|^2 - 3 yaw^2)
  feet_height: float = 0.3  # exp(-40 sum dz_foot^2) against the reference foot-site height
  stance_width: float = 0.2  # exp(-100 sum dy_foot^2), foot sites' sideways offsets against +-jump.stance_half_width
  flight: float = 0.5  # 1 while the reference is in flight and both foot sites are > 5 cm up
  clearance: float = 1.0  # in flight: the lower foot site's rise over the reference's, clipped to [0, 1]
  torque: float = -0.02  # mean (motor force / limit)^2
  action_rate: float = -0.02  # |a - a_prev|^2
  impact: float = -0.05  # sum (downward foot-site speed)^2 of the foot sites below 5 cm


@dataclasses.dataclass(frozen=True)
class LowLevelConfig:
  core: base.CoreConfig = dataclasses.field(default_factory=base.CoreConfig)  # physics and control rate
  jump: reference.JumpConfig = dataclasses.field(default_factory=reference.JumpConfig)  # the reference hop
  reward: RewardScales = dataclasses.field(default_factory=RewardScales)  # reward weights
  # Domain randomisation of the physics, per env (docs/model.md, "Domain randomisation (`cassie_mjx/sim/randomize.py`)")
  randomization: randomize.DomainRandomization = dataclasses.field(
      default_factory=randomize.DomainRandomization)
  action_scale: float = 0.3  # rad of PD target per unit of residual action
  command_range: float = 1.0  # |vx|, |vy| <= this (m/s)
  stand_gap: tuple[float, float] = (1.0, 5.0)  # seconds of standing between hops
  zero_velocity_prob: float = 0.2  # share of hops commanded in place
  push_force: float = 20.0  # N, random horizontal pushes on the pelvis
  push_prob: float = 0.01  # per control step
  obs_noise: float = 0.01  # std of Gaussian noise on the sensors
  fall_height: float = 0.55  # m: a pelvis below this is a fall (as is a tilt beyond about 60 degrees)
  start_mid_hop: float = 0.0  # share of training resets at a random phase of a random hop (evaluation: never)

  def __post_init__(self):
    if not self.action_scale > 0:
      raise ValueError(f"action_scale must be > 0 rad, got {self.action_scale}")
    if not 0 < self.command_range <= 2.0:
      raise ValueError(f"command_range must be in (0, 2] m/s, got {self.command_range}")
    lo, hi = self.stand_gap
    if not 0 < lo <= hi:
      raise ValueError(f"stand_gap must be [low, high] seconds with 0 < low <= high, got {[lo, hi]}")
    for name in ("zero_velocity_prob", "push_prob", "start_mid_hop"):
      v = getattr(self, name)
      if not 0 <= v <= 1:
        raise ValueError(f"{name} must be in [0, 1], got {v}")
    if self.push_force < 0 or self.obs_noise < 0:
      raise ValueError("push_force and obs_noise must be >= 0")


def trained_config(policy) -> LowLevelConfig | None:
  """The low-level config a π_L folder (a path or ``"shipped:<name>"``) was
  trained with (its ``task.yaml``, written by train.py), or None for a
  folder without one."""
  import yaml  # pylint: disable=import-outside-toplevel
  task_file = policy_io.folder(policy) / "task.yaml"
  if not task_file.is_file():
    return None
  return cfgmod.from_dict(LowLevelConfig, (yaml.safe_load(task_file.read_text()) or {}).get("env", {}))


class LowLevel(base.CassieEnv):
  """Standing + hopping tracking task (see the module docstring)."""

  def __init__(self, config: LowLevelConfig = LowLevelConfig()):
    super().__init__(config.core)
    self.config = config
    if abs(config.jump.ctrl_dt - self.dt) > 1e-9:
      config = dataclasses.replace(config, jump=dataclasses.replace(config.jump, ctrl_dt=self.dt))
      self.config = config
    ref = reference.make_jump_reference(config.jump)
    self.ref = ref
    n = ref.n
    # Row n is the standing reference (what follows a hop).
    self._r_z = jnp.asarray(np.append(ref.pelvis_z, ref.stand_height))
    self._r_vz = jnp.asarray(np.append(ref.pelvis_vz, 0.0))
    self._r_s = jnp.asarray(np.append(ref.speed, 0.0))
    self._r_travel = jnp.asarray(np.append(ref.travel, ref.travel[-1]))
    self._r_foot = jnp.asarray(np.append(ref.foot_z, reference.FOOT_SITE_REST))
    self._r_stance = jnp.asarray(np.append(ref.stance, 1.0))
    self._r_motors = jnp.asarray(np.vstack([ref.motors, ref.stand_motors]))
    # Velocity-dependent motor change (+x, -x, +y, -y), zero on the standing row.
    self._placement = config.jump.foot_placement > 0
    self._r_dmotors = jnp.asarray(np.concatenate([ref.motor_delta, np.zeros((4, 1, 10))], axis=1))
    # The reference holds whole-model poses of the default scene; this
    # env's scene may lack some of its joints (scene.with_ball,
    # scene.plantar_linkage), so they are taken joint by joint.
    iq, iv = robot.state_index(reference.reference_model(), self.mj_model)
    self._r_dqpos = jnp.asarray(np.concatenate([ref.qpos_delta, np.zeros((4, 1, ref.qpos.shape[1]))], axis=1)[..., iq])
    self._r_qpos = jnp.asarray(np.vstack([ref.qpos, ref.stand_qpos])[:, iq])
    self._r_qvel = jnp.asarray(np.vstack([ref.qvel, np.zeros(ref.qvel.shape[1])])[:, iv])
    self.n_jump = n
    self._peak_rise = float(config.jump.foot_peak - reference.FOOT_SITE_REST)
    self._force_limit = jnp.asarray(self.mj_model.actuator_forcerange[:, 1])
    # Feed-forwards (jump.toe_feedforward along vx, jump.load_shift along
    # vy): PD-target offsets per m/s of command, torque / nominal Kp, as a
    # (n + 1, 2, 10) table, times jump.landing_feedforward from touchdown on;
    # zero on the standing row.
    self._ff = None
    jc = config.jump
    if jc.toe_feedforward > 0 or jc.load_shift > 0:
      m = self.mj_model
      kp = m.actuator_gainprm[:, 0] * m.actuator_gear[:, 0]
      feet = np.array([m.actuator(i).name.endswith("_foot") for i in range(m.nu)], float)
      per_vx = jc.toe_feedforward * ref.toe_torque[:, None] * feet[None, :]
      per_vy = jc.load_shift * ref.leg_torque
      table = np.concatenate([np.stack([per_vx, per_vy], axis=1), np.zeros((1, 2, m.nu))]) / kp
      table[ref.flight[1] + 1:] *= jc.landing_feedforward
      self._ff = jnp.asarray(table, jnp.float32)
    self._gap = (int(round(config.stand_gap[0] / self.dt)), int(round(config.stand_gap[1] / self.dt)))

  # -- reference ------------------------------------------------------------
  def ref_motors(self, row, cmd_v):
    """Motor angle reference of ``row`` for a hop commanded at ``cmd_v``:
    the in-place hop's angles plus, with ``jump.foot_placement`` > 0, the
    planted-foot lean, piecewise linear in vx and vy."""
    return self._leaning(self._r_motors, self._r_dmotors, row, cmd_v)

  def ref_qpos(self, row, cmd_v):
    """Whole-model pose of ``row`` (the start of a mid-hop reset) for a hop
    commanded at ``cmd_v``, leaning like :meth:`ref_motors`."""
    return self._leaning(self._r_qpos, self._r_dqpos, row, cmd_v)

  def _leaning(self, table, delta, row, cmd_v):
    """``table[row]`` plus the lean of ``delta`` (+x, -x, +y, -y at 1 m/s)
    weighted piecewise linearly by ``cmd_v``."""
    if not self._placement:
      return table[row]
    w = jnp.stack([jnp.maximum(cmd_v[0], 0.0), jnp.maximum(-cmd_v[0], 0.0),
                   jnp.maximum(cmd_v[1], 0.0), jnp.maximum(-cmd_v[1], 0.0)])
    return table[row] + jnp.einsum("k,kj->j", w, delta[:, row])

  def _row(self, mode, phase, k):
    """Reference row ``k`` steps ahead (standing row when not hopping)."""
    idx = jnp.where(mode > 0, jnp.minimum(phase + k, self.n_jump), self.n_jump)
    return idx

  def reference_state(self, info, k: int) -> jax.Array:
    """The 20-number reference state k control steps ahead:
    [pelvis z, pelvis vz, vx, vy (heading frame), foot-site z, stance flag,
    hop flag, phase in [0, 1], commanded vx, vy, 10 motor angles]."""
    i = self._row(info["mode"], info["phase"], k)
    v = info["cmd_v"] * self._r_s[i]
    hopping = (i < self.n_jump).astype(jnp.float32)
    phase = i.astype(jnp.float32) / self.n_jump
    return jnp.concatenate([
        jnp.stack([self._r_z[i], self._r_vz[i], v[0], v[1], self._r_foot[i], self._r_stance[i],
                   hopping, phase]), info["cmd_v"] * hopping, self.ref_motors(i, info["cmd_v"])])

  # -- Brax API ---------------------------------------------------------------
  def reset(self, rng: jax.Array) -> base.State:
    """Training reset: standing, or with probability ``start_mid_hop`` at a
    random phase of a hop with a random command."""
    if self.config.start_mid_hop <= 0:
      return self.reset_standing(rng)
    rng, k_on, k_phase, k_v = jax.random.split(rng, 4)
    hop = jax.random.uniform(k_on) < self.config.start_mid_hop
    phase = jnp.where(hop, jax.random.randint(k_phase, (), 0, self.n_jump), self.n_jump)
    r = self.config.command_range
    v = jnp.where(hop, jax.random.uniform(k_v, (2,), minval=-r, maxval=r), 0.0)
    return self._reset(rng, phase, v)

  def reset_standing(self, rng: jax.Array, place_ball=None) -> base.State:
    """Standing on the reference pose, no hop under way. ``place_ball``: an
    optional function of the start's qpos that returns the ball's
    (position, velocity) for :meth:`init_data`, so that a task with a ball
    (the dodging task) gets its start from this one forward pass instead
    of a second one (a reset compiles in less time; it sits inside the
    training step with ``ppo.fresh_resets``)."""
    return self._reset(rng, jnp.asarray(self.n_jump), jnp.zeros(2), place_ball)

  def _reset(self, rng, row, cmd_v, place_ball=None):
    """At reference row ``row`` (``n_jump`` = standing) of a hop commanded
    at ``cmd_v``, motors perturbed by 0.02 rad."""
    lay = self.layout
    rng, k_q, k_gap, k_noise = jax.random.split(rng, 4)
    hop = row < self.n_jump
    qpos = self.ref_qpos(row, cmd_v * hop)
    qpos = qpos.at[lay.motor_qpos].add(0.02 * jax.random.normal(k_q, (10,)))
    qvel = self._r_qvel[row].at[0:2].set(cmd_v * self._r_s[row])
    data = self.init_data(qpos, qvel, ball=None if place_ball is None else place_ball(qpos))
    mp = robot.motor_pos(lay, data)
    grav = robot.gravity_in_pelvis(lay, data)
    origin = qpos[0:2] - self._r_travel[row] * cmd_v * hop
    info = {
        "rng": rng,
        "mode": hop.astype(jnp.int32), "phase": jnp.where(hop, row, 0).astype(jnp.int32),
        "cmd_v": cmd_v, "origin": origin, "yaw0": jnp.zeros(()),
        "stand_timer": jax.random.randint(k_gap, (), self._gap[0], self._gap[1] + 1),
        "last_action": jnp.zeros(10), "hist": jnp.tile(jnp.concatenate([mp, grav]), 2),
        "foot_z": robot.feet_pos(lay, data)[:, 2], "jumps": jnp.zeros(()),
    }
    metrics = {f"reward/{k}": jnp.zeros(()) for k in dataclasses.asdict(self.config.reward)}
    metrics.update({"fall": jnp.zeros(()), "hopping": jnp.zeros(()), "jumps": jnp.zeros(()),
                    "diverged": jnp.zeros(()),
                    "flight": jnp.zeros(())})
    obs = self._obs(data, info, k_noise)
    return base.State(data, obs, jnp.zeros(()), jnp.zeros(()), metrics, info)

  def step(self, state: base.State, action: jax.Array) -> base.State:
    """Training step: commands from the random schedule."""
    info = state.info
    rng, k_gap, k_v, k_zero = jax.random.split(info["rng"], 4)
    want = (info["mode"] == 0) & (info["stand_timer"] <= 0)
    r = self.config.command_range
    v = jax.random.uniform(k_v, (2,), minval=-r, maxval=r)
    v = jnp.where(jax.random.uniform(k_zero) < self.config.zero_velocity_prob, 0.0, v)
    state = state.replace(info=dict(info, rng=rng))
    out = self.command_step(state, action, want, v)
    # New standing gap after a hop ends.
    ended = (info["mode"] == 1) & (out.info["mode"] == 0)
    gap = jax.random.randint(k_gap, (), self._gap[0], self._gap[1] + 1)
    timer = jnp.where(ended, gap, out.info["stand_timer"])
    return out.replace(info=dict(out.info, stand_timer=timer))

  def command_step(self, state: base.State, action: jax.Array, jump: jax.Array,
                   v_cmd: jax.Array) -> base.State:
    """One 30 Hz step under explicit commands (used by higher-level tasks).

    ``jump`` (bool) starts a hop if Cassie is standing; a hop in progress runs
    to its end whatever the commands (the latch). ``v_cmd`` (2,) is clipped
    to ``command_range`` and latched at the start of the hop.
    """
    plan = self.plan_step(state, action, jump, v_cmd)
    data = self.physics_step(state.pipeline_state, plan["targets"], plan["push"])
    return self.complete_step(state, plan, data)

  def plan_step(self, state: base.State, action: jax.Array, jump: jax.Array, v_cmd: jax.Array) -> dict:
    """The part of :meth:`command_step` before the physics: commands and
    latch, the PD targets and the push of this control period. Split out so
    that another simulator (C MuJoCo, :mod:`cassie_mjx.tools.sim2sim`) can run the
    physics in between."""
    cfg = self.config
    info = state.info
    data0 = state.pipeline_state
    start = (info["mode"] == 0) & jump
    v_cmd = jnp.clip(v_cmd, -cfg.command_range, cfg.command_range)
    mode = jnp.where(start, 1, info["mode"])
    phase = jnp.where(start, 0, info["phase"])
    cmd_v = jnp.where(start, v_cmd, info["cmd_v"])
    origin = jnp.where(start, data0.qpos[0:2], info["origin"])
    info = dict(info, mode=mode, phase=phase, cmd_v=cmd_v, origin=origin,
                jumps=info["jumps"] + start.astype(jnp.float32))

    action = jnp.clip(action, -1.0, 1.0)
    row = self._row(mode, phase, 1)
    targets = self.ref_motors(row, cmd_v) + cfg.action_scale * action
    if self._ff is not None:  # on the targets only: not a motor angle to track
      targets = targets + cmd_v @ self._ff[row]
    rng, k_push, k_pf, k_noise = jax.random.split(info["rng"], 4)
    push_on = jax.random.uniform(k_push) < cfg.push_prob
    pf = jax.random.uniform(k_pf, (2,), minval=-cfg.push_force, maxval=cfg.push_force)
    push = jnp.concatenate([jnp.where(push_on, pf, 0.0), jnp.zeros(4)])
    return {"info": dict(info, rng=rng), "action": action, "row": row, "targets": targets, "push": push,
            "start": start, "noise_key": k_noise}

  def complete_step(self, state: base.State, plan: dict, data) -> base.State:
    """The part of :meth:`command_step` after the physics (``data``):
    phase, reward terms, termination, metrics and observation."""
    lay, cfg = self.layout, self.config
    info, action, row, start = plan["info"], plan["action"], plan["row"], plan["start"]
    mode, phase = info["mode"], info["phase"]
    # Advance the phase; a finished hop returns to standing.
    next_phase = jnp.where(mode > 0, phase + 1, 0)
    done_hop = (mode > 0) & (next_phase >= self.n_jump)
    info = dict(info, phase=jnp.where(done_hop, 0, next_phase),
                mode=jnp.where(done_hop, 0, mode),
                origin=jnp.where(done_hop, data.qpos[0:2], info["origin"]),
                stand_timer=info["stand_timer"] - (mode == 0).astype(jnp.int32))

    terms = self._reward_terms(data, action, state.info["last_action"], row, info, state.info)
    scales = dataclasses.asdict(cfg.reward)
    reward = sum(scales[k] * v for k, v in terms.items())
    fall = self.fallen(data, cfg.fall_height)
    feet = robot.feet_pos(lay, data)[:, 2]
    mp = robot.motor_pos(lay, data)
    grav = robot.gravity_in_pelvis(lay, data)
    # History: this step's (motor positions, gravity), then the previous one's.
    hist = jnp.concatenate([mp, grav, state.info["hist"][:13]])
    info = dict(info, last_action=action, hist=hist, foot_z=feet)
    metrics = {f"reward/{k}": v for k, v in terms.items()}
    metrics.update({"fall": fall.astype(jnp.float32), "hopping": (mode > 0).astype(jnp.float32),
                    "jumps": start.astype(jnp.float32),  # summed per episode = hops started
                    # summed per episode = control steps with both soles > 5 cm up
                    "flight": both_feet_up(feet).astype(jnp.float32)})
    obs = self._obs(data, info, plan["noise_key"])
    return self.finish_step(state, data, obs, reward, fall.astype(jnp.float32), metrics, info)

  # -- reward -----------------------------------------------------------------
  def _reward_terms(self, data, action, last_action, row, info, prev_info):
    """Named reward terms (each logged as ``reward/<name>``); ``row`` is the
    reference row this step was tracking."""
    lay = self.layout
    mp = robot.motor_pos(lay, data)
    z, vel = data.qpos[2], data.qvel[0:3]
    v_ref = info["cmd_v"] * self._r_s[row]
    travel = self._r_travel[row] * info["cmd_v"] * (row < self.n_jump)
    p_ref = info["origin"] + travel
    grav = robot.gravity_in_pelvis(lay, data)
    yaw = rotations.yaw_of(robot.pelvis_quat(lay, data))
    feet_xyz = robot.feet_pos(lay, data)
    feet = feet_xyz[:, 2]
    vfz = (feet - prev_info["foot_z"]) / self.dt
    force = data.actuator_force / self._force_limit
    # Feet sites across the heading frame (left +, right -) vs the stance width.
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    rel = feet_xyz[:, 0:2] - data.qpos[0:2]
    across = -s * rel[:, 0] + c * rel[:, 1]
    hw = self.config.jump.stance_half_width
    return {
        "motor_pos": jnp.exp(-4.0 * jnp.sum(jnp.square(mp - self.ref_motors(row, info["cmd_v"])))),
        "pelvis_height": jnp.exp(-40.0 * jnp.square(z - self._r_z[row])),
        "pelvis_vel": jnp.exp(-3.0 * jnp.sum(jnp.square(vel[0:2] - v_ref))
                              - 1.0 * jnp.square(vel[2] - self._r_vz[row])),
        "pelvis_pos": jnp.exp(-3.0 * jnp.sum(jnp.square(data.qpos[0:2] - p_ref))),
        "orientation": jnp.exp(-10.0 * jnp.sum(jnp.square(grav[0:2])) - 3.0 * jnp.square(yaw)),
        "feet_height": jnp.exp(-40.0 * jnp.sum(jnp.square(feet - self._r_foot[row]))),
        "flight": (1.0 - self._r_stance[row]) * both_feet_up(feet),
        "clearance": (1.0 - self._r_stance[row]) * jnp.clip(
            (jnp.min(feet) - reference.FOOT_SITE_REST) / self._peak_rise, 0.0, 1.0),
        "stance_width": jnp.exp(-100.0 * (jnp.square(across[0] - hw) + jnp.square(across[1] + hw))),
        "torque": jnp.mean(jnp.square(force)),
        "action_rate": jnp.sum(jnp.square(action - last_action)),
        "impact": jnp.sum(jnp.square(jnp.minimum(vfz, 0.0)) * (feet < 0.05)),
    }

  # -- observation --------------------------------------------------------------
  def obs_layout(self) -> dict[str, tuple[int, int]]:
    sizes = [("gravity", 3), ("gyro", 3), ("linvel", 3), ("motor_pos", 10), ("motor_vel", 10),
             ("passive_pos", 6), ("passive_vel", 6), ("heading", 2), ("last_action", 10),
             ("history", 26)] + [(f"ref_{k}", REF_SIZE) for k in LOOKAHEAD]
    return base.slices(sizes)

  def _obs(self, data, info, noise_key):
    lay = self.layout
    yaw = rotations.yaw_of(robot.pelvis_quat(lay, data)) - info["yaw0"]
    sensors = jnp.concatenate([
        robot.gravity_in_pelvis(lay, data), robot.pelvis_angvel(lay, data),
        robot.pelvis_linvel(lay, data), robot.motor_pos(lay, data), robot.motor_vel(lay, data),
        robot.passive_pos(lay, data), robot.passive_vel(lay, data)])
    sensors = sensors + self.config.obs_noise * jax.random.normal(noise_key, sensors.shape)
    refs = [self.reference_state(info, k) for k in LOOKAHEAD]
    return jnp.concatenate([sensors, jnp.array([jnp.sin(yaw), jnp.cos(yaw)]), info["last_action"],
                            info["hist"]] + refs)
