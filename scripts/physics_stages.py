"""Where a Cassie physics step goes: ``mjx.step`` split into its stages.

    python scripts/physics_stages.py [--envs 32] [--steps 64] [--repeats 3] \
        [--scene KEY=VALUE ...] [--json out.json]

``mjx.step`` is timed as a chain of growing prefixes, each a jitted
``lax.scan`` of ``--steps`` calls vmapped over ``--envs`` envs:

  kinematics  ->  + mass matrix  ->  + collision  ->  + constraints
  ->  + velocity, actuation  ->  + solver  ->  + integration (= mjx.step)

A stage's cost is its prefix's time less the one before. The stages are
MJX 3.17's own functions in ``mjx.forward``'s order (private modules of
``mujoco.mjx._src``).

What keeps the figures honest:

* the states are real: a PD rollout of the ``cassie`` bench task (each env
  with its own random targets: feet on the floor, the ball rolling; in a
  scene without the ball, ``--scene with_ball=false``, π_L's env with the
  same random actions) gives the start batch, then ``--steps`` physics steps of ``mjx.step`` from it
  are recorded (qpos, qvel, ctrl and the solver's warm start, the step's
  inputs). Every row runs its prefix at those recorded states in order, so
  the solver starts from the warm start a rollout gives it, and ``vmap``
  shares no work across the batch;
* each call's input depends on the call before: the prefix's whole output
  (every float array of ``mjx.Data``, so nothing is dead code) is reduced
  to one number ``s`` per env, and the next call's input is the recorded
  state plus ``1e-30 tanh(s)`` in qpos and qvel. In float32 that changes
  nothing, but XLA cannot know it, so it can neither hoist a prefix out of
  the loop nor drop any of its outputs. The reduction reads the Data once
  per call; its cost is the ``reduction only`` row (the empty prefix),
  which every row includes and no stage's difference does;
* the last row (all stages) is printed beside a free ``mjx.step`` rollout
  of the same length; and before anything is timed, the chain of all
  stages must give ``mjx.step``'s state (bit for bit on the CPU, within
  1e-4 elsewhere, where two programs may round differently; the gap is
  ``chain_gap`` in the JSON).

Prefix times include XLA's fusion across stage boundaries, so a
difference is the stage's marginal cost within the step, which is what
removing or shrinking it would save.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import collision_driver, constraint, forward, sensor, smooth, solver

from cassie_mjx.sim import scene
from cassie_mjx.tools import bench


# (row name, MJX functions of the stage), in mjx.forward's and mjx.step's
# order; each row times the chain up to and including its stage.
# fwd_velocity includes the passive forces (springs, damping).
STAGES = (
    ("kinematics", (smooth.kinematics, smooth.com_pos, smooth.camlight, smooth.tendon)),
    ("mass matrix", (smooth.crb, smooth.tendon_armature, smooth.factor_m)),
    ("collision", (collision_driver.collision,)),
    ("constraints", (constraint.make_constraint, smooth.transmission)),
    ("velocity, actuation", (sensor.sensor_pos, forward.fwd_velocity, sensor.sensor_vel,
                             forward.fwd_actuation, forward.fwd_acceleration)),
    ("solver", (solver.solve, sensor.sensor_acc)),
    ("integration", (forward.euler,)),
)


def chain(m, d, n_stages):
  for _, fns in STAGES[:n_stages]:
    for fn in fns:
      d = fn(m, d)
  return d


def _reduce(d) -> jax.Array:
  """One number per env from every float array of ``d``."""
  total = jnp.zeros(())
  for leaf in jax.tree_util.tree_leaves(d):
    if jnp.issubdtype(leaf.dtype, jnp.floating) and leaf.size:
      total = total + jnp.sum(jnp.where(jnp.isfinite(leaf), leaf, 0.0))
  return total


# The inputs of mjx.step that change along a rollout; every other field of
# mjx.Data is an output of some stage.
INPUTS = ("qpos", "qvel", "ctrl", "qacc_warmstart")


def rollout_fn(m, n_steps: int, record: bool):
  """Jitted: ``n_steps`` physics steps of a free ``mjx.step`` rollout from a
  batch (PD targets held). ``record``: returns each step's inputs stacked
  as [step, env, ...] (the states every prefix runs at); otherwise the last
  qpos only (the timed rollout the chain is compared with)."""

  def body(d, _):
    return jax.vmap(lambda x: mjx.step(m, x))(d), ({k: getattr(d, k) for k in INPUTS} if record else None)

  def run(d):
    d, xs = jax.lax.scan(body, d, None, length=n_steps)
    return xs if record else d.qpos

  return jax.jit(run)


def prefix_fn(m, n_stages: int):
  """Jitted: the first ``n_stages`` stages at every recorded state, one
  recorded step after the other (a ``lax.scan``), vmapped over the envs;
  each call's input depends on the call before through the nudge."""

  def one(template, x, nudge):
    d = template.replace(**x)
    d = d.replace(qpos=d.qpos + nudge, qvel=d.qvel + nudge)
    return 1e-30 * jnp.tanh(_reduce(chain(m, d, n_stages)))

  def run(template, xs):
    nudge0 = jnp.zeros(template.qpos.shape[:1])
    body = lambda nudge, x: (jax.vmap(one)(template, x, nudge), None)
    return jax.lax.scan(body, nudge0, xs)[0]

  return jax.jit(run)


def start_states(env, n_envs: int, n_ctrl: int = 8, seed: int = 0):
  """A batch of distinct physics states from ``n_ctrl`` control steps of
  ``env`` (the bench's ``cassie`` task, or π_L's env in a scene without the
  ball), each env with its own random actions."""
  reset, step = jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
  key = jax.random.PRNGKey(seed)
  state = reset(jax.random.split(key, n_envs))
  for i in range(n_ctrl):
    a = 0.3 * jax.random.uniform(jax.random.fold_in(key, i), (n_envs, env.action_size), minval=-1, maxval=1)
    state = step(state, a)
  return state.pipeline_state


def check_chain(m, d) -> float:
  """Largest |difference| between the chain of all stages and mjx.step over
  the batch (0.0: the stages are the step)."""
  ref = jax.jit(jax.vmap(lambda x: mjx.step(m, x)))(d)
  mine = jax.jit(jax.vmap(lambda x: chain(m, x, len(STAGES))))(d)
  return float(max(jnp.max(jnp.abs(a - b)) for a, b in
                   ((ref.qpos, mine.qpos), (ref.qvel, mine.qvel), (ref.qacc, mine.qacc))))


def _time(fn, args, repeats: int, label: str):
  """(best wall time of ``repeats`` runs after a warm-up, compile time)."""
  t0 = time.perf_counter()
  compiled = fn.lower(*args).compile()
  compile_s = time.perf_counter() - t0
  bench._phase(label, "compiled", compile_s)
  jax.block_until_ready(compiled(*args))
  walls = []
  for _ in range(repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    walls.append(time.perf_counter() - t0)
  bench._phase(label, f"best of {repeats}", min(walls))
  return min(walls), compile_s


def main(argv=None) -> dict:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--envs", type=int, default=32)
  p.add_argument("--steps", type=int, default=64, help="physics steps per timed call")
  p.add_argument("--repeats", type=int, default=3)
  p.add_argument("--scene", action="append", default=[], metavar="KEY=VALUE",
                 help="a SceneConfig setting (e.g. cone=elliptic); repeatable")
  p.add_argument("--json", default=None)
  args = p.parse_args(argv)
  overrides = bench.scene_overrides(args.scene)
  scene_cfg = scene.SceneConfig(**overrides) if overrides else None
  # The PD task rolls the ball at Cassie; a scene without the ball starts
  # from π_L's env instead (standing, the same random actions).
  with_ball = scene_cfg is None or scene_cfg.with_ball
  env, _, _ = bench.cassie_env(scene_cfg) if with_ball else bench.low_level_env(scene_cfg)
  m = env.sys
  d = start_states(env, args.envs)
  gap = check_chain(m, d)
  # Bit for bit on the CPU; another backend may fuse the two programs
  # differently and round differently, so allow float32 noise there.
  if gap > 1e-4:
    raise SystemExit(f"the stages do not add up to mjx.step (largest gap {gap:g}): "
                     "this MJX version orders forward() differently; update STAGES")
  print(f"chain of all stages vs mjx.step: largest gap {gap:g}", file=sys.stderr)
  xs = rollout_fn(m, args.steps, record=True)(d)
  n = args.envs * args.steps
  rows, prev = [], None
  # Prefix 0 is the reduction alone (an identity prefix): the floor under every row.
  for k in range(len(STAGES) + 1):
    name = STAGES[k - 1][0] if k else "reduction only"
    wall, c = _time(prefix_fn(m, k), (d, xs), args.repeats, name)
    rows.append({"stage": name, "prefix_wall_s": wall, "compile_s": round(c, 2)})
    if prev is not None:
      rows[-1]["stage_s"] = wall - prev
    prev = wall
  full = rows[-1]["prefix_wall_s"]
  # The same steps as a free rollout, for comparison with the chain's last row.
  rollout_s, _ = _time(rollout_fn(m, args.steps, record=False), (d,), args.repeats, "mjx.step rollout")
  stage_total = sum(r["stage_s"] for r in rows[1:])
  for r in rows[1:]:
    r["share"] = r["stage_s"] / stage_total if stage_total > 0 else float("nan")
  print(f"\n{jax.devices()[0].device_kind} ({jax.default_backend()}), {args.envs} envs x "
        f"{args.steps} physics steps, scene {overrides or 'as shipped'}")
  print(f"all stages at the recorded states: {n / full:,.0f} physics steps/s; "
        f"mjx.step rollout: {n / rollout_s:,.0f}")
  print(f"{'stage':<22}{'prefix ms':>11}{'stage ms':>10}{'share':>8}")
  for r in rows:
    stage = f"{1e3 * r['stage_s']:10.2f}{100 * r['share']:7.1f}%" if "stage_s" in r else ""
    print(f"{r['stage']:<22}{1e3 * r['prefix_wall_s']:11.2f}{stage}")
  out = {"device": bench.device_name(), "backend": jax.default_backend(), "jax": jax.__version__,
         "envs": args.envs, "steps": args.steps, "repeats": args.repeats, "scene": overrides,
         "physics_steps_per_s": n / full, "rollout_physics_steps_per_s": n / rollout_s,
         "rows": rows,
         "chain_gap": gap, "nefc": int(d._impl.efc_J.shape[1]), "ncon": int(d._impl.contact.dist.shape[1]),
         "argv": sys.argv[1:] if argv is None else list(argv)}
  if args.json:
    with open(args.json, "w") as f:
      json.dump(out, f, indent=1)
  return out


if __name__ == "__main__":
  from cassie_mjx import compat
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  main()
