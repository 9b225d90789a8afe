"""The ball's touches by contact pairs or by geometry (scene.ball.touch),
side by side: π_H's env step time, and the shipped π_H's episodes.

    python scripts/ball_touch.py                      # both parts, CPU sizes
    python scripts/ball_touch.py --part speed --envs 32 --rounds 12
    python scripts/ball_touch.py --part outcomes --balls 32 --steps 400 --json out.json

``speed``: the dodging env step of ``--config`` compiled twice (touch
"contacts" and "geometry"), then timed in turn, ``--rounds`` x 5 calls each
from the same state, in one process: a machine whose speed drifts between
runs (a shared VM) still compares the two. Prints the medians and minima.

``outcomes``: for each setup, the shipped π_H
(``cassie_mjx.shipped.high_level``) on the same ``--balls`` balls and seeds with
either touch (the report's protocol, nominal model): dodged, collision and
fall per episode, whether they are the same, and the largest qpos
difference while both episodes run (docs/model.md, "Touches by geometry").
"""
from __future__ import annotations

import argparse
import json

import jax
import numpy as np

TOUCHES = ("contacts", "geometry")


def _touch(touch: str) -> str:
  return f"env.low_level.core.scene.ball.touch={touch}"


def speed(config: str, n: int, rounds: int) -> dict:
  from step_ab import time_variants  # pylint: disable=import-outside-toplevel  (scripts/step_ab.py)
  out = time_variants(config, {touch: [_touch(touch)] for touch in TOUCHES}, n, rounds)
  print(f"speed-up: medians {out['contacts']['median_ms'] / out['geometry']['median_ms']:.2f}x, "
        f"minima {out['contacts']['min_ms'] / out['geometry']['min_ms']:.2f}x")
  return {"config": config, "envs": n, "device": str(jax.devices()[0]), **out}


def outcomes(n: int, T: int, seed: int) -> dict:
  from cassie_mjx import shipped, policy as policy_io  # pylint: disable=import-outside-toplevel
  from cassie_mjx.tasks.dodge import evaluate as eval_dodge
  from cassie_mjx.tasks.dodge import env as dodge  # pylint: disable=import-outside-toplevel
  out = {}
  for setup in shipped.SETUPS:
    name = shipped.high_level(setup)
    pol = policy_io.folder(name)
    res = {}
    for touch in TOUCHES:
      cfg = eval_dodge.report_protocol(eval_dodge.setup_config(
          setup, eval_dodge.trained_with_overrides(pol) + [_touch(touch)]))
      env = dodge.Dodge(cfg)
      learned = policy_io.load_frozen(pol, observation_size=env.observation_size)
      balls = np.stack([np.asarray(x) for x in jax.jit(jax.vmap(env.sample_ball))(
          jax.random.split(jax.random.PRNGKey(seed + 1), n))], 1)
      traj = eval_dodge.rollout(env, [learned], np.zeros(n, int), balls, T, seed=seed)
      res[touch] = {k: traj[k].max(1) > 0 for k in ("dodged", "collision", "fall")}
      res[touch]["steps"], res[touch]["qpos"] = traj["alive"].sum(1), traj["qpos"]
    a, b = res["contacts"], res["geometry"]
    both = np.minimum(a["steps"], b["steps"]).astype(int)
    dq = max((float(np.abs(a["qpos"][i, :both[i]] - b["qpos"][i, :both[i]]).max()) for i in range(n) if both[i]),
             default=0.0)
    out[setup] = {"policy": name, "balls": n, "steps": T,
                  "same_outcome_episodes": int(np.sum(np.all([a[k] == b[k] for k in ("dodged", "collision", "fall")], 0))),
                  **{f"{k}_{t}": int(res[t][k].sum()) for t in TOUCHES for k in ("dodged", "collision", "fall")},
                  "max_abs_qpos_diff_m": round(dq, 4)}
    print(f"setup {setup} ({name}): {out[setup]}", flush=True)
  return out


def main(argv=None) -> None:
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("--part", choices=("speed", "outcomes", "both"), default="both")
  ap.add_argument("--config", default="configs/dodge_setup1_ball_path.yaml", help="speed: the dodging config")
  ap.add_argument("--envs", type=int, default=32, help="speed: batch size")
  ap.add_argument("--rounds", type=int, default=12, help="speed: timing rounds (5 calls of each step a round)")
  ap.add_argument("--balls", type=int, default=32, help="outcomes: episodes a setup and touch")
  ap.add_argument("--steps", type=int, default=400, help="outcomes: control steps an episode")
  ap.add_argument("--seed", type=int, default=7)
  ap.add_argument("--json", default=None, help="write the results here")
  args = ap.parse_args(argv)
  for name in ("envs", "rounds", "balls", "steps"):
    if getattr(args, name) < 1:
      ap.exit(2, f"ball_touch.py: error: --{name} must be >= 1, got {getattr(args, name)}\n")
  res = {}
  if args.part in ("speed", "both"):
    res["speed"] = speed(args.config, args.envs, args.rounds)
  if args.part in ("outcomes", "both"):
    res["outcomes"] = outcomes(args.balls, args.steps, args.seed)
  if args.json:
    with open(args.json, "w", encoding="utf-8") as f:
      json.dump(res, f, indent=1)
    print(f"wrote {args.json}")


if __name__ == "__main__":
  from cassie_mjx import compat
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  main()
