"""Two variants of a config's env step, timed in turn in one process.

    python scripts/step_ab.py configs/low_level_pendulum.yaml \
        --a env.core.scene.pelvis_floor=true --b env.core.scene.pelvis_floor=false
    python scripts/step_ab.py configs/dodge_setup1_ball_path.yaml --envs 32 --rounds 24 \
        --a env.low_level.core.scene.pelvis_floor=true --b env.low_level.core.scene.pelvis_floor=false

The config's task env is built twice (``--a`` and ``--b``: ``--set``-style
edits, repeatable), its vmapped step compiled for ``--envs`` envs from the
same reset, every env with its own action; then the two compiled steps run
in turn, ``--rounds`` x 5 calls each. A machine whose speed drifts between
runs (a shared VM) still compares the two. Prints each variant's contact
pairs, median and minimum step time and the speed-up of b over a.
"""
from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np


def time_variants(config: str, variants: dict[str, list[str]], n: int, rounds: int) -> dict:
  """{name: {pairs, compile_s, median_ms, min_ms}} of the env step of
  ``config`` under each variant's overrides, timed in turn."""
  from cassie_mjx import config as cfgmod  # pylint: disable=import-outside-toplevel
  from cassie_mjx import tasks
  from cassie_mjx.learning import config as run_config
  fns = {}
  for name, overrides in variants.items():
    cfg, env_cfg = run_config.resolve(cfgmod.apply_overrides(cfgmod.load_yaml(config), list(overrides)))
    env = tasks.get(cfg.task)[0](env_cfg)
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))
    a = 0.1 * jax.random.normal(jax.random.PRNGKey(1), (n, env.action_size))  # every env its own action
    t = time.perf_counter()
    step = jax.jit(jax.vmap(env.step)).lower(s, a).compile()
    fns[name] = (step, s, a, time.perf_counter() - t, env.mj_model.npair)
  times = {k: [] for k in fns}
  for _ in range(rounds):
    for k, (step, s, a, _, _) in fns.items():
      t = time.perf_counter()
      for _ in range(5):
        y = step(s, a)
      jax.block_until_ready(y)
      times[k].append((time.perf_counter() - t) / 5)
  out = {k: {"pairs": int(fns[k][4]), "compile_s": round(fns[k][3], 1), "median_ms": round(1e3 * float(np.median(v)), 2),
             "min_ms": round(1e3 * float(np.min(v)), 2)} for k, v in times.items()}
  for k, r in out.items():
    print(f"{k:9s} {r['pairs']:2d} pairs: step median {r['median_ms']:.1f} ms, min {r['min_ms']:.1f} ms "
          f"({n} envs, {rounds} x 5 calls in turn), compile {r['compile_s']:.1f} s")
  return out


def main(argv=None) -> dict:
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("config", help="a train.py config (its task's env is timed)")
  ap.add_argument("--a", action="append", default=[], metavar="KEY=VALUE", help="variant a's edits (repeatable)")
  ap.add_argument("--b", action="append", default=[], metavar="KEY=VALUE", help="variant b's edits (repeatable)")
  ap.add_argument("--envs", type=int, default=32)
  ap.add_argument("--rounds", type=int, default=12, help="timing rounds (5 calls of each step a round)")
  ap.add_argument("--json", default=None, help="write the results here")
  args = ap.parse_args(argv)
  if args.envs < 1 or args.rounds < 1:
    ap.exit(2, f"step_ab.py: error: --envs and --rounds must be >= 1, got {args.envs}, {args.rounds}\n")
  out = time_variants(args.config, {"a": args.a, "b": args.b}, args.envs, args.rounds)
  print(f"speed-up of b over a: medians {out['a']['median_ms'] / out['b']['median_ms']:.3f}x, "
        f"minima {out['a']['min_ms'] / out['b']['min_ms']:.3f}x")
  res = {"config": args.config, "a": args.a, "b": args.b, "envs": args.envs, "device": str(jax.devices()[0]), **out}
  if args.json:
    with open(args.json, "w", encoding="utf-8") as f:
      json.dump(res, f, indent=1)
    print(f"wrote {args.json}")
  return res


if __name__ == "__main__":
  from cassie_mjx import compat
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  main()
