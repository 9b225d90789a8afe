"""Benchmark: Cassie + ball physics in MJX, beside an anchor of similar size.

    python -m cassie_mjx.bench                       # CPU-sized defaults
    python -m cassie_mjx.bench --envs 1024,4096,8192 --steps 100 --json out.json

For each batch size it compiles one jitted rollout (``lax.scan`` over
``--steps`` control steps of the vmapped env ``step``), times the compile,
then times ``--repeats`` runs of it and prints:

* physics steps/s   = envs x steps x substeps / wall time
* sim s / wall s    = envs x steps x control dt / wall time
* env steps/s       = envs x steps / wall time (one step = one 30 Hz control step)

Every env gets its own random action at every step (drawn inside the scan
from a per-step key), so no work can be shared across the batch by ``vmap``.
``--tasks`` adds the full task envs beside the bare physics (``cassie``, the
PD demo task): ``low_level`` (π_L's env: reference, observation, 9 reward
terms) and ``dodge`` (π_H's env: the shipped π_L's MLP runs inside every
step), so the cost of each layer shows.
The anchor is Brax's MJX ``humanoid`` (27 DoF, 17 actuators, 5 physics steps
per env step), run the same way in the same process; ``ratio`` is Cassie's
physics steps/s over the humanoid's.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import cassie_mjx  # noqa: F401  (XLA flags, compat)
import jax
import jax.numpy as jnp


def _rollout_fn(env, n_envs: int, n_steps: int):
  reset = jax.vmap(env.reset)
  step = jax.vmap(env.step)
  act = env.action_size

  def run(key):
    k0, k1 = jax.random.split(key)
    state = reset(jax.random.split(k0, n_envs))

    def body(s, k):
      a = jax.random.uniform(k, (n_envs, act), minval=-1.0, maxval=1.0)
      s = step(s, a)
      return s, None

    state, _ = jax.lax.scan(body, state, jax.random.split(k1, n_steps))
    return state.pipeline_state.qpos

  return run


def _time_env(env, n_envs, n_steps, repeats, substeps, ctrl_dt):
  fn = jax.jit(_rollout_fn(env, n_envs, n_steps))
  key = jax.random.PRNGKey(0)
  t0 = time.perf_counter()
  compiled = fn.lower(key).compile()
  compile_s = time.perf_counter() - t0
  jax.block_until_ready(compiled(key))  # warm-up (includes the reset)
  walls = []
  for r in range(repeats):
    t0 = time.perf_counter()
    out = compiled(jax.random.PRNGKey(r + 1))
    jax.block_until_ready(out)
    walls.append(time.perf_counter() - t0)
  wall = min(walls)
  n = n_envs * n_steps
  return {
      "envs": n_envs, "steps": n_steps, "compile_s": round(compile_s, 2), "wall_s": round(wall, 4),
      "env_steps_per_s": n / wall, "physics_steps_per_s": n * substeps / wall,
      "sim_s_per_wall_s": n * ctrl_dt / wall, "finite": bool(jnp.all(jnp.isfinite(out))),
  }


def _peak_memory():
  try:
    stats = jax.local_devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use")
  except Exception:  # pragma: no cover - backend without stats
    return None


def cassie_env():
  from cassie_mjx.envs import pd_stand
  env = pd_stand.PDStand()
  return env, env.n_substeps, env.dt


def low_level_env():
  from cassie_mjx.envs import low_level
  env = low_level.LowLevel()
  return env, env.n_substeps, env.dt


def dodge_env():
  from cassie_mjx.envs import dodge
  env = dodge.Dodge()
  return env, env.n_substeps, env.dt


TASKS = {"cassie": cassie_env, "low_level": low_level_env, "dodge": dodge_env}


def humanoid_env():
  from brax import envs
  env = envs.get_environment("humanoid", backend="mjx")
  return env, env._n_frames, float(env.dt)  # pylint: disable=protected-access


def main(argv=None) -> dict:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--envs", default="1,8,32", help="comma-separated batch sizes")
  p.add_argument("--steps", type=int, default=10, help="control steps per timed rollout")
  p.add_argument("--repeats", type=int, default=2)
  p.add_argument("--tasks", default="cassie", help=f"comma-separated, of {', '.join(TASKS)}")
  p.add_argument("--no-anchor", action="store_true", help="skip the Brax humanoid anchor")
  p.add_argument("--json", default=None, help="write the results here")
  args = p.parse_args(argv)
  try:
    sizes = [int(s) for s in args.envs.split(",") if s]
  except ValueError:
    p.error(f"--envs must be comma-separated integers, got {args.envs!r}")
  if not sizes or min(sizes) < 1:
    p.error(f"--envs needs batch sizes >= 1, got {args.envs!r}")
  if args.steps < 1 or args.repeats < 1:
    p.error("--steps and --repeats must be >= 1")
  tasks = [t for t in args.tasks.split(",") if t]
  bad = [t for t in tasks if t not in TASKS]
  if bad or not tasks:
    p.error(f"--tasks: unknown {bad or tasks}; choose from {', '.join(TASKS)}")

  dev = jax.devices()[0]
  device = f"{dev.platform}:{getattr(dev, 'device_kind', '')}"
  print(f"device {device}  jax {jax.__version__}  python {platform.python_version()}", flush=True)
  envs = {t: TASKS[t]() for t in tasks}
  if not args.no_anchor:
    envs["humanoid"] = humanoid_env()
  results = {"device": device, "jax": jax.__version__, "rows": []}
  header = f"{'env':9s} {'envs':>6s} {'compile s':>9s} {'physics st/s':>13s} {'sim s/wall s':>12s} {'env st/s':>10s} {'ratio':>6s}"
  print(header)
  for n in sizes:
    row = {}
    for name, (env, substeps, dt) in envs.items():
      r = _time_env(env, n, args.steps, args.repeats, substeps, dt)
      r.update(env=name, substeps=substeps, ctrl_dt=dt)
      row[name] = r
    if "humanoid" in row:
      for name in tasks:
        row[name]["ratio_vs_humanoid"] = (row[name]["physics_steps_per_s"]
                                          / row["humanoid"]["physics_steps_per_s"])
    for name, r in row.items():
      ratio = r.get("ratio_vs_humanoid")
      print(f"{name:9s} {n:6d} {r['compile_s']:9.1f} {r['physics_steps_per_s']:13.0f} "
            f"{r['sim_s_per_wall_s']:12.2f} {r['env_steps_per_s']:10.0f} "
            f"{'' if ratio is None else f'{ratio:6.2f}'}", flush=True)
      results["rows"].append(r)
    if args.json:  # after every batch size, so a cut-off run keeps its rows
      with open(args.json, "w") as f:
        json.dump(results, f, indent=2)
  results["peak_bytes_in_use"] = _peak_memory()
  if results["peak_bytes_in_use"]:
    print(f"peak device memory: {results['peak_bytes_in_use'] / 2**20:.0f} MiB")
  if args.json:
    with open(args.json, "w") as f:
      json.dump(results, f, indent=2)
    print(f"wrote {args.json}")
  return results


if __name__ == "__main__":
  main(sys.argv[1:])
