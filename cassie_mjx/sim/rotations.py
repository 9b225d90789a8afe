"""Rotations as quaternions (w, x, y, z), for JAX and NumPy arrays alike.

The robot's sensors (:mod:`cassie_mjx.sim.robot`: gravity and velocity in
the pelvis frame, the heading) and the object's orientation
(:mod:`cassie_mjx.sim.ball`: a cylinder's axis and spin) use these, on
``mjx.Data`` (JAX) and on C MuJoCo's ``MjData`` (NumPy, in its float64).
"""

from __future__ import annotations

import jax.numpy as jnp
import mujoco
import numpy as np

# What computes with NumPy: arrays and scalars of it, and C MuJoCo's model and data.
_NUMPY = (np.ndarray, np.generic, float, int, mujoco.MjData, mujoco.MjModel)


def xp_of(*xs):
  """``numpy`` where every one of ``xs`` is NumPy's (or C MuJoCo's), else ``jax.numpy``."""
  return np if all(isinstance(x, _NUMPY) for x in xs) else jnp


def quat_to_mat(q):
  """The rotation matrix of quaternion ``q`` (..., 4)."""
  xp = xp_of(q)
  w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
  return xp.stack([
      xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
      xp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
      xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
  ], -2)


def yaw_of(q):
  """The heading (rad, about z) of quaternion ``q`` (..., 4)."""
  xp = xp_of(q)
  w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
  return xp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def quat_mul(a, b):
  """The Hamilton product a * b of two quaternions."""
  xp = xp_of(a, b)
  w1, x1, y1, z1 = a[0], a[1], a[2], a[3]
  w2, x2, y2, z2 = b[0], b[1], b[2], b[3]
  return xp.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                   w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
