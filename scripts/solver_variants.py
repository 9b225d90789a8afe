"""Constraint-solver variants: what each costs in fidelity and buys in speed.

    python scripts/solver_variants.py [--variants 4:6,4:3,...] [--envs 32] [--json out.json]
                                      [--scene KEY=VALUE ...]

A variant is ``[cg]ITERATIONS:LS_ITERATIONS[:TOLERANCE]`` (``scene.iterations``,
``scene.ls_iterations``, MuJoCo's ``opt.tolerance``; the shipped scene is
4:6:1e-8, Newton; a ``cg`` prefix selects MuJoCo's conjugate-gradient
solver instead, e.g. ``cg16:6``). For each one, on this machine:

* ``pd_err_mm``: the largest pelvis-position gap to a converged C MuJoCo
  reference (float64, 100 Newton and 50 line-search iterations, tolerance
  1e-12, same loop softness) over 1 s of the PD motion of
  ``tests/test_physics.py`` (targets ``0.2 sin(0.7 i + 0.3 k)``), the MJX
  side run with the variant. The shipped settings give 0.12 mm
  (docs/model.md).
* ``hop_gap_mm``: the shipped π_L (the manifest's default, on its own
  reference and the variant's scene) standing 0.5 s, one commanded hop
  (vx, vy) per env, then standing again, 3 s in all, MJX with the variant
  against MJX with the shipped settings (same seeds): the largest pelvis
  gap over the run, its median over the envs, and the envs that fell.
* ``physics_steps_per_s``: ``mjx.step`` of the variant, vmapped over
  ``--envs`` envs with a different random PD target per env and step
  (so ``vmap`` shares no work), after a compile and one warm-up;
  ``control_steps_per_s`` divides it by the physics steps of a 30 Hz
  control period (16 at the shipped timestep, 8 at ``--scene
  preset=reduced``'s 1/240 s).

``--scene KEY=VALUE`` (``scene.SceneConfig`` fields, e.g.
``plantar_linkage=lumped``) changes the model of every listed variant, so
a model reduction is measured the same way: against the converged full
model (PD motion, the start state carried over joint by joint) and against
the shipped π_L's hops on the shipped scene.

The line search is a fixed-length scan with a ``cond`` per iteration
(MJX's ``_while_loop_scan``): under ``vmap`` the ``cond`` becomes a select,
so every env pays all ``ls_iterations`` of every Newton iteration. The
Newton loop is a ``while_loop``, which under ``vmap`` runs until the last
env of the batch has converged (or ``iterations``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from cassie_mjx import config, shipped
from cassie_mjx import policy as policy_io
from cassie_mjx.sim import randomize, robot, scene
from cassie_mjx.tasks.low_level import env as low_level

SHIPPED = (4, 6, 1e-8, "newton")
SOLVERS = scene.SOLVERS  # also SceneConfig.solver's (scene.solver in a config)


def parse(text: str):
  out = []
  for item in text.split(","):
    parts = item.split(":")
    solver = "cg" if parts[0].startswith("cg") else "newton"
    try:
      if len(parts) not in (2, 3):
        raise ValueError
      out.append((int(parts[0].removeprefix("cg")), int(parts[1]),
                  float(parts[2]) if len(parts) == 3 else SHIPPED[2], solver))
    except ValueError:
      raise SystemExit(f"--variants: {item!r} is not [cg]ITERATIONS:LS_ITERATIONS[:TOLERANCE]") from None
  return out


def _model(it, ls, tol, solver="newton", scene_kw=None):
  m = scene.make_model(scene.SceneConfig(iterations=it, ls_iterations=ls, **(scene_kw or {})))
  m.opt.tolerance = tol
  m.opt.solver = SOLVERS[solver]
  return m


def _actions(k, n=10, amp=0.2):
  return amp * np.sin(np.arange(n) * 0.7 + k * 0.3)


def c_reference(env):
  """The converged C MuJoCo side of the PD motion on the shipped scene, run
  once for every variant: (its model, the initial MjData, pelvis positions
  after each control period)."""
  m_ref = _model(100, 50, 1e-12)  # Newton
  s = env.reset(jax.random.PRNGKey(0))
  d = mujoco.MjData(m_ref)
  d.qpos[:] = np.asarray(s.pipeline_state.qpos)
  d.qvel[:] = np.asarray(s.pipeline_state.qvel)
  start = mujoco.MjData(m_ref)
  start.qpos[:], start.qvel[:] = d.qpos, d.qvel
  lo, hi = m_ref.actuator_ctrlrange[:, 0], m_ref.actuator_ctrlrange[:, 1]
  pelvis = []
  for k in range(int(round(1.0 / env.dt))):
    d.ctrl[:] = np.clip(robot.NEUTRAL_MOTORS + env.config.action_scale * _actions(k), lo, hi)
    for _ in range(env.n_substeps):
      mujoco.mj_step(m_ref, d)
    pelvis.append(d.qpos[:3].copy())
  return m_ref, start, np.array(pelvis)


def pd_error_mm(variant, env, reference, scene_kw=None) -> float:
  """MJX (variant, scene changes ``scene_kw``) vs the converged C MuJoCo
  ``reference`` (:func:`c_reference`) over 1 s of the PD motion: the
  largest pelvis gap."""
  m_ref, start, pelvis = reference
  m_v = _model(*variant, scene_kw=scene_kw)
  sys_v = mjx.put_model(m_v)
  d_v = mujoco.MjData(m_v)
  d_v.qpos[:], d_v.qvel[:] = robot.transfer_state(m_ref, start.qpos, start.qvel, m_v)
  dx = mjx.put_data(m_v, d_v)
  lo, hi = m_v.actuator_ctrlrange[:, 0], m_v.actuator_ctrlrange[:, 1]
  substeps = int(round(env.dt / m_v.opt.timestep))  # a --scene timestep changes it

  @jax.jit
  def period(dx, ctrl):
    dx = dx.replace(ctrl=ctrl)
    return jax.lax.fori_loop(0, substeps, lambda _, d: mjx.step(sys_v, d), dx)

  err = 0.0
  for k, ref in enumerate(pelvis):
    ctrl = np.clip(robot.NEUTRAL_MOTORS + env.config.action_scale * _actions(k), lo, hi)
    dx = period(dx, jnp.asarray(ctrl, jnp.float32))
    err = max(err, float(np.abs(np.asarray(dx.qpos[:3]) - ref).max()))
  return 1e3 * err


def hop_rollout(variant, n_envs: int, seconds: float = 3.0, scene_kw=None):
  """Pelvis positions (envs, T, 3) and fall flags of the shipped π_L: stand
  0.5 s, one hop at a per-env command, stand; MJX with the variant."""
  it, ls, tol, solver = variant
  sc = scene.SceneConfig(iterations=it, ls_iterations=ls, **(scene_kw or {}))
  pi_low = shipped.default_low_level()
  trained = low_level.trained_config(pi_low) or low_level.LowLevelConfig()
  cfg = dataclasses.replace(trained, core=dataclasses.replace(trained.core, scene=sc),
                            randomization=randomize.DomainRandomization(enabled=False), push_prob=0.0)
  env = low_level.LowLevel(cfg)
  if (tol, solver) != SHIPPED[2:]:
    env.mj_model.opt.tolerance = tol
    env.mj_model.opt.solver = SOLVERS[solver]
    env.sys = mjx.put_model(env.mj_model)
  act = policy_io.load_frozen(pi_low, observation_size=env.observation_size)
  T, hop_at = int(round(seconds / env.dt)), int(round(0.5 / env.dt))
  vs = jax.random.uniform(jax.random.PRNGKey(7), (n_envs, 2), minval=-1.0, maxval=1.0)

  def episode(key, v):
    s = env.reset_standing(key)

    def body(s, t):
      s2 = env.command_step(s, act(s.obs), t == hop_at, v)
      return s2, (s2.pipeline_state.qpos[0:3], s2.done)

    _, (pos, done) = jax.lax.scan(body, s, jnp.arange(T))
    return pos, done.max()

  pos, fell = jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(0), n_envs), vs)
  return np.asarray(pos), np.asarray(fell) > 0


def physics_speed(variant, n_envs: int, steps: int = 160, repeats: int = 2, scene_kw=None) -> float:
  m = _model(*variant, scene_kw=scene_kw)
  sys_v = mjx.put_model(m)
  d0 = mjx.put_data(m, mujoco.MjData(m))
  lay = robot.Layout.from_model(m)
  d0 = d0.replace(qpos=jnp.asarray(lay.home_qpos, d0.qpos.dtype))
  batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (n_envs,) + x.shape), d0)
  lo, hi = jnp.asarray(m.actuator_ctrlrange[:, 0]), jnp.asarray(m.actuator_ctrlrange[:, 1])

  @jax.jit
  def run(batch, key):
    def body(b, k):
      u = jax.random.uniform(k, (n_envs, m.nu), minval=-0.3, maxval=0.3)
      ctrl = jnp.clip(jnp.asarray(robot.NEUTRAL_MOTORS) + u, lo, hi)
      return jax.vmap(lambda d, c: mjx.step(sys_v, d.replace(ctrl=c)))(b, ctrl), None
    return jax.lax.scan(body, batch, jax.random.split(key, steps))[0].qpos

  jax.block_until_ready(run(batch, jax.random.PRNGKey(0)))  # compile + warm-up
  best = float("inf")
  for r in range(repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(run(batch, jax.random.PRNGKey(r + 1)))
    best = min(best, time.perf_counter() - t0)
  return n_envs * steps / best


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("--variants", default="4:6,4:4,4:3,3:6,3:3,2:6,4:6:1e-6")
  ap.add_argument("--envs", type=int, default=32, help="batch of the speed and hop runs")
  ap.add_argument("--hop-envs", type=int, default=16)
  ap.add_argument("--json", default=None)
  ap.add_argument("--scene", action="append", default=[], metavar="KEY=VALUE",
                  help="a scene.SceneConfig field for every variant's model (e.g. plantar_linkage=lumped)")
  args = ap.parse_args(argv)
  variants = parse(args.variants)
  try:
    scene_kw = scene.parse_overrides(args.scene)
  except config.ConfigError as e:
    ap.error(str(e))
  if SHIPPED not in variants:
    variants.insert(0, SHIPPED)
  from cassie_mjx.tasks.pd_stand import env as pd_stand
  pd_env = pd_stand.PDStand()
  print(f"device {jax.devices()[0]}  jax {jax.__version__}  mujoco {mujoco.__version__}", flush=True)
  reference = c_reference(pd_env)
  hops = {SHIPPED: hop_rollout(SHIPPED, args.hop_envs)}  # every variant is compared with this one
  base_pos = hops[SHIPPED][0]
  rows = []
  for v in variants:
    pd = pd_error_mm(v, pd_env, reference, scene_kw)
    pos, fell = hops[v] if v in hops and not scene_kw else hop_rollout(v, args.hop_envs, scene_kw=scene_kw)
    gap = 1e3 * np.linalg.norm(pos - base_pos, axis=-1).max(axis=1)  # per env, mm
    sps = physics_speed(v, args.envs, scene_kw=scene_kw)
    row = dict(scene=scene_kw, solver=v[3], iterations=v[0], ls_iterations=v[1], tolerance=v[2], pd_err_mm=pd,
               hop_gap_max_mm=float(gap.max()), hop_gap_median_mm=float(np.median(gap)),
               hop_falls=int(fell.sum()), hop_envs=args.hop_envs, physics_steps_per_s=sps, envs=args.envs,
               control_steps_per_s=sps / int(round(pd_env.dt / scene.SceneConfig(**scene_kw).timestep)))
    rows.append(row)
    print(f"{'cg' if v[3] == 'cg' else ''}{v[0]}:{v[1]}:{v[2]:g}  pd {pd:9.5f} mm  hop gap max {row['hop_gap_max_mm']:10.4g} mm "
          f"median {row['hop_gap_median_mm']:10.4g} mm  falls {row['hop_falls']}/{args.hop_envs}  "
          f"{sps:9,.0f} physics steps/s", flush=True)
  out = {"device": str(jax.devices()[0]), "jax": jax.__version__, "mujoco": mujoco.__version__,
         "scene": scene_kw, "rows": rows}
  if args.json:
    with open(args.json, "w", encoding="utf-8") as f:
      json.dump(out, f, indent=1)
  return out


if __name__ == "__main__":
  from cassie_mjx import compat
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  main(sys.argv[1:])
