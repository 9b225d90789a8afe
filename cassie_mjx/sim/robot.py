"""Cassie's state layout and sensor functions, shared by every task.

``Layout.from_model`` reads once, from the compiled model, where each joint,
site and geom sits in qpos/qvel/site/geom arrays. The functions below are pure
functions of ``(layout, data)`` that work on ``mjx.Data`` inside ``jit`` and
``vmap`` (and on ``mujoco.MjData`` through the same attribute names).

What a real Cassie senses (and so what a low-level policy may observe):
pelvis orientation (IMU quaternion), pelvis angular velocity (gyro, pelvis
frame), a pelvis linear-velocity estimate (pelvis frame), the 10 motor
encoders (positions, velocities) and the passive joint encoders (shin spring,
tarsus, heel spring). Global position is *not* sensed.

The ball's state and its touches of Cassie are functions of the same
``(layout, data)`` in :mod:`cassie_mjx.sim.ball`.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from cassie_mjx.sim import ball, scene
from cassie_mjx.sim.rotations import quat_to_mat

MOTOR_NAMES = tuple(f"{s}_{j}" for s in ("left", "right")
                    for j in ("hip_roll", "hip_yaw", "hip_pitch", "knee", "foot"))
PASSIVE_NAMES = tuple(f"{s}_{j}" for s in ("left", "right") for j in ("shin", "tarsus", "heel_spring"))

# Neutral standing motor targets per leg [hip roll, yaw, pitch, knee, foot]
# (left leg; the right hip roll and yaw take the opposite sign).
NEUTRAL_LEFT = (0.0045, 0.0, 0.4973, -1.1997, -1.5968)
NEUTRAL_MOTORS = np.array(NEUTRAL_LEFT + (-NEUTRAL_LEFT[0], -NEUTRAL_LEFT[1]) + NEUTRAL_LEFT[2:])


def _ids(model, kind, names):
  out = []
  for n in names:
    i = mujoco.mj_name2id(model, kind, n)
    if i < 0:
      raise ValueError(f"model has no {kind.name} named {n!r}")
    out.append(i)
  return np.asarray(out)


@dataclasses.dataclass(frozen=True)
class Layout:
  """Static indices into the model's arrays (numpy, safe to close over)."""
  motor_qpos: np.ndarray
  motor_qvel: np.ndarray
  passive_qpos: np.ndarray
  passive_qvel: np.ndarray
  motor_range: np.ndarray  # (10, 2) joint limits, rad
  foot_sites: np.ndarray
  imu_site: int
  # The ball's fields, read by ball.layout_fields; cassie_mjx.sim.ball's functions read them.
  ball_qpos: int  # first of 7; -1 in a scene without the ball (scene.with_ball) or with a kinematic one
  ball_qvel: int  # first of 6; -1 without the ball or with a kinematic one
  ball_mocap: int  # the kinematic ball's index into mocap_pos (ball.BallConfig.kinematic); else -1
  ball_geom: int  # -1 without the ball
  ball_radius: float  # the model's (a cylinder's episode keeps its own in userdata: ball.ball_size)
  ball_touch_geoms: np.ndarray  # Cassie geoms whose contact with the ball counts
  home_qpos: np.ndarray
  # No ball-Cassie contact pairs (ball.BallConfig.touch = "geometry"): a
  # touch is found from the ball's distance to those geoms, capsules or
  # spheres of these (radius, half-length) sizes.
  ball_touch_geometry: bool = False
  ball_touch_size: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
  ball_body: int = -1  # the ball's body; -1 without the ball
  ball_cylinder: bool = False  # the object is a cylinder (ball.BallConfig.shape)
  ball_half_length: float = 0.0  # m, the model's cylinder half-length; 0 for a sphere

  @property
  def has_ball(self) -> bool:
    return self.ball_geom >= 0

  @property
  def kinematic_ball(self) -> bool:
    return self.ball_mocap >= 0

  @classmethod
  def from_model(cls, model: mujoco.MjModel) -> "Layout":
    J = mujoco.mjtObj.mjOBJ_JOINT
    motors = _ids(model, J, MOTOR_NAMES)
    passive = _ids(model, J, PASSIVE_NAMES)
    ball_fields = ball.layout_fields(model)
    key = _ids(model, mujoco.mjtObj.mjOBJ_KEY, ["home"])[0]
    return cls(
        motor_qpos=model.jnt_qposadr[motors], motor_qvel=model.jnt_dofadr[motors],
        passive_qpos=model.jnt_qposadr[passive], passive_qvel=model.jnt_dofadr[passive],
        motor_range=model.jnt_range[motors].copy(),
        foot_sites=_ids(model, mujoco.mjtObj.mjOBJ_SITE, ["left_foot", "right_foot"]),
        imu_site=int(_ids(model, mujoco.mjtObj.mjOBJ_SITE, ["imu"])[0]),
        home_qpos=model.key_qpos[key].copy(), **ball_fields,
    )


def home_hold(model: mujoco.MjModel) -> mujoco.MjData:
  """C MuJoCo data at the "home" keyframe, the PD servos' targets set to
  hold its motor angles, forward dynamics computed."""
  d = mujoco.MjData(model)
  mujoco.mj_resetDataKeyframe(model, d, _ids(model, mujoco.mjtObj.mjOBJ_KEY, ["home"])[0])
  d.ctrl[:] = d.qpos[Layout.from_model(model).motor_qpos]
  mujoco.mj_forward(model, d)
  return d


def home_hold_on(cone: str, foot_friction: float) -> tuple[mujoco.MjModel, mujoco.MjData]:
  """The C MuJoCo scene with friction cone ``cone`` and the foot-floor
  friction set, and its data at the home pose held by joint PD
  (:func:`home_hold`)."""
  m = scene.make_model(scene.SceneConfig(cone=cone))
  scene.set_foot_friction(m, foot_friction)
  return m, home_hold(m)


def foot_contact_R(cone: str, mu: float) -> float:
  """MuJoCo's regulariser R of the first constraint row of a foot-floor
  contact (a pyramid edge, or the elliptic cone's normal row) at the home
  pose, the foot-floor friction set to ``mu``: how soft the floor is. With
  pyramidal cones it grows with ``mu`` (docs/model.md, "Friction cones")."""
  m, d = home_hold_on(cone, mu)
  rows = scene.foot_contact_rows(m, d)
  if not rows.size:
    raise RuntimeError("no foot touches the floor at the home pose")
  return float(d.efc_R[rows[0]])


def state_index(src: mujoco.MjModel, dst: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
  """Index arrays ``(iq, iv)`` such that ``qpos[..., iq]`` and ``qvel[...,
  iv]`` of model ``src`` are the same joints' coordinates in model ``dst``,
  matched by joint name: e.g. the full model's states in a reduced one
  (``scene.SceneConfig.plantar_linkage``, ``with_ball``), whose missing
  joints are dropped. Raises if ``dst`` has a joint that ``src`` lacks."""
  sizes = {int(mujoco.mjtJoint.mjJNT_FREE): (7, 6), int(mujoco.mjtJoint.mjJNT_BALL): (4, 3)}
  J = mujoco.mjtObj.mjOBJ_JOINT
  iq, iv = np.zeros(dst.nq, int), np.zeros(dst.nv, int)
  for j in range(dst.njnt):
    name = mujoco.mj_id2name(dst, J, j)
    i = mujoco.mj_name2id(src, J, name)
    if i < 0:
      raise ValueError(f"joint {name!r} of the target model is not in the source model")
    nq, nv = sizes.get(int(dst.jnt_type[j]), (1, 1))
    iq[dst.jnt_qposadr[j]:dst.jnt_qposadr[j] + nq] = np.arange(src.jnt_qposadr[i], src.jnt_qposadr[i] + nq)
    iv[dst.jnt_dofadr[j]:dst.jnt_dofadr[j] + nv] = np.arange(src.jnt_dofadr[i], src.jnt_dofadr[i] + nv)
  return iq, iv


def transfer_state(src: mujoco.MjModel, qpos, qvel, dst: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
  """``(qpos, qvel)`` of model ``src`` as model ``dst``'s (:func:`state_index`)."""
  iq, iv = state_index(src, dst)
  return np.asarray(qpos)[..., iq], np.asarray(qvel)[..., iv]


def pd_motion(model: mujoco.MjModel, seconds: float = 1.0, substeps: int = 16, action_scale: float = 0.3,
              amp: float = 0.2) -> np.ndarray:
  """C MuJoCo pelvis positions (periods, 3) over ``seconds`` of the physics
  tests' PD motion from the held home pose: at 30 Hz, motor targets
  ``NEUTRAL_MOTORS + action_scale * amp * sin(0.7 i + 0.3 k)`` (motor i,
  period k), ``substeps`` physics steps a period. The fidelity yardstick of
  docs/model.md (solver choices, model reductions)."""
  d = home_hold(model)
  lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
  out = []
  for k in range(int(round(seconds * 30))):
    d.ctrl[:] = np.clip(NEUTRAL_MOTORS + action_scale * amp * np.sin(np.arange(10) * 0.7 + k * 0.3), lo, hi)
    for _ in range(substeps):
      mujoco.mj_step(model, d)
    out.append(d.qpos[:3].copy())
  return np.array(out)


# ---------------------------------------------------------------------------
# Sensors (what the robot measures).
# ---------------------------------------------------------------------------
def pelvis_quat(lay: Layout, d) -> jax.Array:
  del lay
  return d.qpos[3:7]


def gravity_in_pelvis(lay: Layout, d) -> jax.Array:
  """Unit gravity direction in the pelvis frame ((0, 0, -1) when upright)."""
  rot = quat_to_mat(pelvis_quat(lay, d))
  return rot.T @ jnp.array([0.0, 0.0, -1.0])


def pelvis_angvel(lay: Layout, d) -> jax.Array:
  """Gyro: angular velocity in the pelvis frame (free-joint qvel[3:6])."""
  del lay
  return d.qvel[3:6]


def pelvis_linvel(lay: Layout, d) -> jax.Array:
  """Linear velocity of the pelvis in its own frame (state-estimator output)."""
  rot = quat_to_mat(pelvis_quat(lay, d))
  return rot.T @ d.qvel[0:3]


def motor_pos(lay: Layout, d) -> jax.Array:
  return d.qpos[lay.motor_qpos]


def motor_vel(lay: Layout, d) -> jax.Array:
  return d.qvel[lay.motor_qvel]


def passive_pos(lay: Layout, d) -> jax.Array:
  return d.qpos[lay.passive_qpos]


def passive_vel(lay: Layout, d) -> jax.Array:
  return d.qvel[lay.passive_qvel]


def proprioception(lay: Layout, d) -> jax.Array:
  """All of the robot's own sensors, concatenated (4+3+3+10+10+6+6 = 42)."""
  return jnp.concatenate([pelvis_quat(lay, d), pelvis_angvel(lay, d), pelvis_linvel(lay, d),
                          motor_pos(lay, d), motor_vel(lay, d),
                          passive_pos(lay, d), passive_vel(lay, d)])


# ---------------------------------------------------------------------------
# Task quantities (simulator ground truth, not robot sensors).
# ---------------------------------------------------------------------------
def pelvis_pos(lay: Layout, d) -> jax.Array:
  del lay
  return d.qpos[0:3]


def feet_pos(lay: Layout, d) -> jax.Array:
  """(2, 3) world positions of the left and right foot sites."""
  return d.site_xpos[lay.foot_sites]
