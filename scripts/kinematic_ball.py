"""The kinematic ball against the free one: same episodes, same outcomes?

    python scripts/kinematic_ball.py [--setup 1] [--episodes 64] [--steps 200] [--json FILE]
                                     [--compare ball|reduced]

``ball.BallConfig.kinematic`` replaces the free, rolling ball (6 degrees of
freedom and a condim-6 floor contact in every physics step) by a mocap body
moved at its spawn velocity; MJX's collision still finds its touches of
Cassie. The setup configs roll the ball without rolling friction, so before
a touch both move alike, and the dodging episode ends at the first touch.

For the shipped π_H of a setup (``cassie_mjx.shipped.high_level``, over
the π_L and with the observation its ``task.yaml`` records; or
``--policy``) this runs the same ``--episodes`` balls and seeds with each
ball (the report's protocol: episodes run ``--steps`` control steps, no
ending after the pass) and prints, per ball, the dodge, collision and fall
rates; then the share of episodes whose outcome (dodged, hit, fell) is the
same with both balls, and the largest difference of the ball's and the
pelvis's positions over the steps after which both episodes still ran (by
second: MJX's rounding differs between the two models, and the hops
amplify it). Speed is the bench's to measure (``python -m cassie_mjx.tools.bench
--tasks dodge,ppo_dodge --ball kinematic``): the wall times here include
the rollout's compilation.

``--compare reduced`` asks the same of the physics instead of the ball:
the kinematic ball on the full model against the reduced model at
timestep 1/240 s (docs/model.md), both as the setup config's scene sets
them (``env.low_level_physics=own``; both shipped π_L train on the reduced
model).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import numpy as np

from cassie_mjx import policy as policy_io
from cassie_mjx import shipped
from cassie_mjx.tasks.dodge import env as dodge
from cassie_mjx.tasks.dodge import evaluate as eval_dodge

KINEMATIC = "env.low_level.core.scene.ball.kinematic="
SCENE = "env.low_level.core.scene."
# Each comparison: two (name, config overrides) runs on the same balls and seeds.
COMPARE = {
    "ball": (("free", [KINEMATIC + "false"]), ("kinematic", [KINEMATIC + "true"])),
    "reduced": (("full", [KINEMATIC + "true", "env.low_level_physics=own", SCENE + "preset=full"]),
                ("reduced", [KINEMATIC + "true", "env.low_level_physics=own", SCENE + "preset=reduced"])),
}


def run(setup: int = 1, episodes: int = 64, steps: int = 200, seed: int = 0, policy=None,
        compare: str = "ball") -> dict:
  policy = policy or shipped.high_level(setup)
  own = eval_dodge.trained_with_overrides(policy)  # its π_L and observation
  out = {"setup": setup, "episodes": episodes, "steps": steps, "seed": seed, "compare": compare,
         "policy": policy_io.portable_name(policy), "device": str(jax.devices()[0])}
  trajs, balls = {}, None
  for name, over in COMPARE[compare]:
    env = dodge.Dodge(eval_dodge.report_protocol(eval_dodge.setup_config(setup, own + over)))
    dt = env.dt  # the same control period for both
    if balls is None:  # the same balls for both
      keys = jax.random.split(jax.random.PRNGKey(seed + 1), episodes)
      balls = np.stack([np.asarray(x) for x in jax.jit(jax.vmap(env.sample_ball))(keys)], 1)
    actor = policy_io.load_frozen(policy, observation_size=env.observation_size)
    t0 = time.perf_counter()
    traj = eval_dodge.rollout(env, [actor], np.zeros(episodes, int), balls, steps, seed)
    wall = time.perf_counter() - t0
    trajs[name] = traj
    stats = eval_dodge.episode_stats(traj, np.arange(episodes))
    out[name] = {"nv": int(env.mj_model.nv), "npair": int(env.mj_model.npair),
                 **{k: stats[k] for k in ("dodge_rate", "collision_rate", "fall_rate", "jumps_per_episode")},
                 "wall_s_with_compilation": round(wall, 2)}
    print(f"{name:9s} nv {env.mj_model.nv}  dodged {stats['dodge_rate']:.1%}  hit {stats['collision_rate']:.1%}  "
          f"fell {stats['fall_rate']:.1%}  ({episodes} x {steps} steps, {wall:.0f} s with compilation)", flush=True)
  f, k = (trajs[name] for name, _ in COMPARE[compare])

  def outcome(t):
    return np.stack([t["dodged"].max(1) > 0, t["collision"].max(1) > 0, t["fall"].max(1) > 0], 1)

  same = np.all(outcome(f) == outcome(k), axis=1)

  def still_running(t):  # the episode goes on after the step (alive[t] is before it)
    a = t["alive"] > 0
    return np.concatenate([a[:, 1:], a[:, -1:]], axis=1)

  # Not the step that ends an episode: after a touch the kinematic ball is
  # not pushed back but drives on into the legs for the rest of the period.
  both = still_running(f) & still_running(k)
  ball_gap = np.where(both, np.abs(f["ball"] - k["ball"]).max(-1), 0.0).max()
  gap = np.where(both, np.abs(f["qpos"][..., :3] - k["qpos"][..., :3]).max(-1), 0.0)  # (episodes, steps)
  pelvis_ep, gap_t = gap.max(1), gap.max(0)  # per episode, per step
  pelvis_gap = pelvis_ep.max()
  per_s = int(round(1.0 / dt))
  out.update(same_outcome=float(same.mean()), differing_episodes=np.nonzero(~same)[0].tolist(),
             max_ball_gap_m=float(ball_gap), max_pelvis_gap_m=float(pelvis_gap),
             median_episode_pelvis_gap_m=float(np.median(pelvis_ep)),
             episodes_pelvis_gap_over_1cm=int((pelvis_ep > 0.01).sum()),
             # the largest pelvis gap over the episodes up to each whole second (chaos grows it)
             pelvis_gap_by_second_m={str(t // per_s): float(gap_t[:t].max()) for t in range(per_s, steps + 1, per_s)})
  print(f"same outcome in {same.mean():.1%} of episodes (differing: {out['differing_episodes']}); "
        f"largest gap while both ran: ball {ball_gap * 1e3:.2f} mm, pelvis {pelvis_gap * 1e3:.2f} mm")
  print(f"per episode, the largest pelvis gap: median {np.median(pelvis_ep) * 1e3:.2f} mm, "
        f"over 1 cm in {int((pelvis_ep > 0.01).sum())} of {episodes}")
  print("largest pelvis gap up to each second (mm): " + ", ".join(
      f"{t} s {g * 1e3:.2f}" for t, g in out["pelvis_gap_by_second_m"].items()))
  return out


def main(argv=None) -> dict:
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("--setup", type=int, default=1, choices=(1, 2, 3))
  ap.add_argument("--episodes", type=int, default=64)
  ap.add_argument("--steps", type=int, default=200, help="control steps per episode (30 Hz)")
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--policy", default=None, help="a π_H policy folder or shipped name (default: the setup's shipped one)")
  ap.add_argument("--compare", default="ball", choices=sorted(COMPARE),
                  help="ball: free vs kinematic; reduced: the full model vs the reduced one at 1/240 s")
  ap.add_argument("--json", default=None)
  args = ap.parse_args(argv)
  if args.episodes < 2 or args.steps < 1:
    ap.error("--episodes must be >= 2 and --steps >= 1")
  res = run(args.setup, args.episodes, args.steps, args.seed, args.policy, args.compare)
  if args.json:
    with open(args.json, "w", encoding="utf-8") as fh:
      json.dump(res, fh, indent=2)
    print(f"wrote {args.json}")
  return res


if __name__ == "__main__":
  from cassie_mjx import compat
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  main(sys.argv[1:])
