"""The dodging task's scripted π_H and the never-jump controller.

The scripted π_H knows the ball's position and velocity (the first six
observation entries, which π_H observes too) and hops at the kinematically
right moment: sideways, out of the ball's path, in setup 3, to the side
``side`` names; along the ball's path toward it at ``toward`` of π_L's
command range. Both act through the same ``Dodge.step`` as a learned π_H
(π_L inside): the evaluation's baselines (:mod:`cassie_mjx.tasks.dodge.evaluate`),
the teacher that :mod:`cassie_mjx.learning.distill` clones, and the scripted π_H
of :mod:`cassie_mjx.tools.sim2sim`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from cassie_mjx.sim import ball
from cassie_mjx.tasks.dodge import env as dodge

# Where the scripted hop wants the ball at the middle of the reference's
# flight (m in front of the pelvis): the lead the optional hop_timing reward
# term uses too, swept in dodge.py.
SCRIPTED_LEAD = dodge.HOP_LEAD


SIDES = ("away", "left", "right", "preferred")
# side="preferred": hop to the side of the ball's path whose perpendicular
# points most along this direction (deg in the world frame, 0 = +x, Cassie's
# heading at reset). The shipped pendulum π_L hops best forward and to its
# right and worst toward +y and backwards; per 45° sector of ball direction
# "right" was best for balls from 180-315° and "left" elsewhere. A preferred
# direction of -22.5° switches near there, at 157.5° and 337.5°
# (docs/dodging.md, "The scripted π_H").
PREFERRED_HOP_DEG = -22.5

# toward=SETUP12_TOWARD: in setups 1-2 (v_y fixed to 0) the scripted π_H
# hops toward the ball at half of π_L's command range; the shipped π_H of
# setups 1 and 2 were cloned from it (their manifest teacher, distill --toward).
# In place, the pendulum π_L's soles come down on a 1.75 m/s ball (0 % of
# setup 1's balls); hopping toward it, the ball passes under them sooner
# (98-100 % of 64-128 CPU balls per seed; 0.25: 57 %, 0.75: 92 %, 1.0:
# 89 %). The window is narrow: a lead 0.05 m either side of SCRIPTED_LEAD
# gives 39-91 % (docs/dodging.md, "The scripted π_H").
SETUP12_TOWARD = 0.5


def check_scripted(side: str = "away", ramp: float = 0.0, toward: float = 0.0, names=None) -> None:
  """Raises ValueError if an option of :func:`scripted_policy` is out of
  range. ``names`` maps an option to what the message calls it (a CLI
  flag, e.g. ``{"side": "--side"}``); the default is the option's name."""
  name = {"side": "side", "ramp": "ramp", "toward": "toward", **(names or {})}
  if side not in SIDES:
    raise ValueError(f"{name['side']} must be one of {', '.join(SIDES)}, got {side!r}")
  if not ramp >= 0:
    raise ValueError(f"{name['ramp']} must be >= 0 (metres; 0 = a_ref of ±1), got {ramp}")
  if not -1.0 <= toward <= 1.0:
    raise ValueError(f"{name['toward']} must be in [-1, 1] (a fraction of π_L's command range), got {toward}")


def hop_frame(env, obs, lead):
  """What a hop rule reads from π_H's observation of the ball: (distance,
  lateral offset, trigger, heading, left, a_dist). The trigger is the
  distance at which a hop started now has the ball ``lead`` metres from the
  pelvis at mid-flight (``lead + closing speed * env.t_mid``); heading is
  the ball's direction of travel, left its perpendicular; a_dist the
  action output that sets a_dist to the trigger."""
  p, v = obs[0:2], obs[3:5]
  dist, closing, lateral = ball.ball_path_features(p, v)
  trigger = lead + closing * env.t_mid
  heading = v / (jnp.linalg.norm(v) + 1e-6)
  left = jnp.array([-heading[1], heading[0]])
  a_dist = jnp.clip(trigger / env.config.a_dist_scale, 0.0, 1.0)
  return dist, lateral, trigger, heading, left, a_dist


def scripted_policy(env: dodge.Dodge, lead: float = SCRIPTED_LEAD, side: str = "away", ramp: float = 0.0,
                    preferred_deg: float = PREFERRED_HOP_DEG, toward: float = 0.0):
  """Hops so that the ball reaches Cassie at the middle of the hop's flight.

  From the observed relative ball position p and velocity v: closing speed
  c = -v.p/|p|, time until the ball is ``lead`` metres from the pelvis
  t = (|p| - lead) / c. The hop starts when t <= t_mid (hop start to
  mid-flight, from the reference). Its a_dist is set to the trigger
  distance, so that its reward agrees with the table. Without ``fix_vy`` it
  hops at full speed perpendicular to the ball's path: ``side`` "away" from
  the side the ball is offset to, or always to the "left" or the "right"
  of the ball's heading (continuous functions of the observation, which a
  clone can fit; the sign of a small offset is not), or to the
  "preferred" side: the perpendicular with the larger component along
  ``preferred_deg`` (world frame, 0 = +x). That is the sign of a linear
  function of the ball's velocity, and it switches only for balls that
  roll along that direction.

  ``ramp`` (m): 0 gives a_ref = ±1; > 0 grades it by the distance to the
  trigger, a_ref = clip((trigger - |p|) / ramp, -1, 1). The sign, hence
  every hop, is the same; a clone fitted to the graded labels learns where
  the trigger is from every state, not only from the few at the switch.

  ``toward`` (a fraction of π_L's command range, in [-1, 1]): a hop
  velocity along the ball's path, toward the ball (< 0: away from it),
  added to the sideways one; the env clips each component to the range.
  With ``fix_vy`` (setups 1-2, the ball on the x axis) it is the only
  velocity: a hop toward the ball raises the speed at which the ball
  passes under the soles (:data:`SETUP12_TOWARD`).
  """
  check_scripted(side, ramp, toward)
  reach = float(lead)
  preferred = jnp.array([np.cos(np.radians(preferred_deg)), np.sin(np.radians(preferred_deg))])
  cfg = env.config

  def act(obs):
    dist, lateral, trigger, heading, left, a_dist = hop_frame(env, obs, reach)
    if ramp > 0:
      a_ref = jnp.clip((trigger - dist) / ramp, -1.0, 1.0)
    else:
      a_ref = jnp.where(dist <= trigger, 1.0, -1.0)
    if side == "away":  # away from the ball's lateral offset (> 0: the pelvis is to the path's left)
      left = jnp.where(lateral < 0, -left, left)
    elif side == "right":
      left = -left
    elif side == "preferred":
      left = jnp.where(left @ preferred >= 0, 1.0, -1.0) * left
    vel = -toward * heading + (0.0 if cfg.fix_vy else left)
    return jnp.concatenate([a_ref[None], vel, a_dist[None]])

  return act


def never_policy(_env):
  """Stands still: a_ref < 0 always, a_dist at its minimum."""
  return lambda obs: jnp.array([-1.0, 0.0, 0.0, 0.0])
