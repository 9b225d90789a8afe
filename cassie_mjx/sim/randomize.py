"""Domain randomisation of the physics, in the form Brax's wrappers take.

``make_randomization_fn(cfg, mj_model)`` returns ``fn(sys, rng) -> (sys_v,
in_axes)``: ``sys_v`` is an ``mjx.Model`` whose randomised fields carry a
leading batch axis (one entry per env) and ``in_axes`` marks those fields
with 0. Pass it to ``brax.training.agents.ppo.train(randomization_fn=...)``
or to :func:`cassie_mjx.tasks.base.wrap_for_training`; Brax's
``DomainRandomizationVmapWrapper`` swaps the model into each env.

Randomised (each factor drawn independently per env, uniform in its range):

* ``mass``       -- every robot body's mass (and inertia, same factor);
* ``friction``   -- sliding friction of the foot-floor pairs (absolute value);
* ``damping``    -- every robot joint's damping;
* ``stiffness``  -- shin and heel spring stiffness;
* ``kp``, ``kd`` -- PD gains of each of the 10 servos.

Ranges default to the literature values listed in docs/model.md. Pushes and
sensor noise are task-level (they live in the env's ``step``).
"""

from __future__ import annotations

import dataclasses
import threading

import jax
import mujoco
import numpy as np

from cassie_mjx.sim import scene


@dataclasses.dataclass(frozen=True)
class DomainRandomization:
  """Ranges [low, high] of the per-env draws (module docstring; docs/model.md)."""
  enabled: bool = True  # False: every env runs on the nominal model
  mass: tuple[float, float] = (0.8, 1.2)  # factor on every robot body's mass and inertia
  friction: tuple[float, float] = (0.3, 3.0)  # sliding friction of the foot-floor pairs (absolute)
  damping: tuple[float, float] = (0.7, 4.0)  # factor on every robot joint's damping
  stiffness: tuple[float, float] = (0.8, 1.2)  # factor on the shin and heel spring stiffness
  kp: tuple[float, float] = (0.7, 1.3)  # factor on each servo's PD stiffness
  kd: tuple[float, float] = (0.7, 1.3)  # factor on each servo's PD damping

  def __post_init__(self):
    for f in dataclasses.fields(self):
      if f.name == "enabled":
        continue
      lo, hi = getattr(self, f.name)
      if not 0 < lo <= hi:
        raise ValueError(f"randomization.{f.name} must be [low, high] with 0 < low <= high, "
                         f"got {[lo, hi]}")


def _static_indices(m: mujoco.MjModel):
  ball_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "ball")
  robot_bodies = np.array([b for b in range(1, m.nbody) if b != ball_body])
  ball_joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "ball")
  robot_dofs = np.array([i for i in range(6, m.nv) if m.dof_jntid[i] != ball_joint])
  springs = np.nonzero(m.jnt_stiffness > 0)[0]
  foot_pairs = scene.foot_floor_pair_ids(m)
  return robot_bodies, robot_dofs, springs, foot_pairs


def make_randomization_fn(cfg: DomainRandomization, mj_model: mujoco.MjModel):
  """Brax-style randomisation function (see the module docstring), or None
  when ``cfg.enabled`` is false."""
  if not cfg.enabled:
    return None
  bodies, dofs, springs, foot_pairs = _static_indices(mj_model)

  def randomize(sys, rng):
    def one(key):
      ks = jax.random.split(key, 6)
      u = lambda k, rng_, n: jax.random.uniform(k, (n,), minval=rng_[0], maxval=rng_[1])
      mass_f = u(ks[0], cfg.mass, len(bodies))
      body_mass = sys.body_mass.at[bodies].multiply(mass_f)
      body_inertia = sys.body_inertia.at[bodies].multiply(mass_f[:, None])
      fr = u(ks[1], cfg.friction, 1)[0]
      pair_friction = sys.pair_friction.at[foot_pairs, 0:2].set(fr)
      dof_damping = sys.dof_damping.at[dofs].multiply(u(ks[2], cfg.damping, len(dofs)))
      jnt_stiffness = sys.jnt_stiffness.at[springs].multiply(u(ks[3], cfg.stiffness, len(springs)))
      nu = sys.actuator_gainprm.shape[0]
      kp_f, kd_f = u(ks[4], cfg.kp, nu), u(ks[5], cfg.kd, nu)
      gain = sys.actuator_gainprm.at[:, 0].multiply(kp_f)
      bias = sys.actuator_biasprm.at[:, 1].multiply(kp_f).at[:, 2].multiply(kd_f)
      return body_mass, body_inertia, pair_friction, dof_damping, jnt_stiffness, gain, bias

    (body_mass, body_inertia, pair_friction, dof_damping, jnt_stiffness, gain,
     bias) = jax.vmap(one)(rng)
    fields = {
        "body_mass": body_mass, "body_inertia": body_inertia, "pair_friction": pair_friction,
        "dof_damping": dof_damping, "jnt_stiffness": jnt_stiffness,
        "actuator_gainprm": gain, "actuator_biasprm": bias,
    }
    sys_v = sys.tree_replace(fields)
    in_axes = jax.tree.map(lambda _: None, sys).tree_replace({k: 0 for k in fields})
    return sys_v, in_axes

  return randomize


# Held by each vmap_models run while ``env.sys`` is swapped (see there).
_SWAP_LOCK = threading.RLock()


def vmap_models(env, one, cfg: DomainRandomization | None, model_keys: jax.Array):
  """``jit(vmap(one))`` over episodes, each on its own randomised model.

  ``one(*args)`` simulates one episode with ``env`` (its arguments batched
  on axis 0). With ``cfg`` enabled, episode ``i`` runs on the model drawn
  from ``cfg`` with ``model_keys[i]`` (equal keys, equal models), swapped into
  ``env.sys`` inside the vmapped function, as Brax's
  ``DomainRandomizationVmapWrapper`` does in training; with ``cfg`` None or
  disabled, every episode runs on ``env.sys``. The evaluations use this, so
  that a policy can be scored on the models it was trained on. Returns
  ``run(*args)``, which leaves ``env.sys`` as it found it.

  ``one`` closes over ``env``, so the swap cannot go to a copy as the
  training wrappers' does (:func:`cassie_mjx.tasks.base.wrap_for_training`).
  Instead every ``run`` holds one module lock from the swap to the
  restore: two runs in two threads (over one env or two) take turns rather
  than trace with each other's model, or restore the other's tracer as the
  env's own. Only tracing ``env`` itself in another thread during a
  ``run`` is left unguarded.
  """
  run = vmap_over_models(env, one, cfg)
  return lambda *args: run(model_keys, *args)


def vmap_over_models(env, one, cfg: DomainRandomization | None):
  """:func:`vmap_models` with the models' keys given at every call:
  ``run(model_keys, *args)``. Calls of equal shapes share one compilation
  (the models are data to it), so a long evaluation can run in chunks,
  each on its own models (:mod:`cassie_mjx.tasks.dodge.oracle`)."""
  fn = make_randomization_fn(cfg, env.mj_model) if cfg is not None else None
  if fn is None:
    f = jax.jit(jax.vmap(one))
    return lambda _model_keys, *args: f(*args)
  compiled = {}

  def on_model(sys, *args):
    env.sys = sys
    return one(*args)

  def run(model_keys, *args):
    with _SWAP_LOCK:
      original = env.sys
      try:
        sys_v, in_axes = fn(original, model_keys)
        if len(args) not in compiled:
          compiled[len(args)] = jax.jit(jax.vmap(on_model, in_axes=(in_axes,) + (0,) * len(args)))
        return compiled[len(args)](sys_v, *args)
      finally:
        env.sys = original

  return run
