"""Where a π_L's hop velocity goes: achieved vs commanded, per phase of the hop.

    python scripts/hop_velocity.py POLICY_DIR [--foot-placement 0 1.0 ...] [--episodes 48] [--out FILE.json]

For each ``jump.foot_placement`` value (default: the one the policy was
trained with), runs ``eval_low_level``'s single-hop protocol (1 s standing,
one hop at a random (vx, vy) in [-1, 1]^2 m/s, domain randomisation on) and
prints, besides the velocity error and landing success, the least-squares
slope of the pelvis displacement over the command in each phase of the hop
(push-off, flight, landing + recovery) next to the reference's displacement
per m/s in that phase. A π_L that follows the command has slopes near the
reference's; one that hops on the spot has slopes near 0. About 4 min per
value on a 2-core CPU
(compilation), seconds on a GPU.
"""
import argparse
import dataclasses
import json

import numpy as np

from cassie_mjx import policy as policy_io
from cassie_mjx.tasks.low_level import env as low_level
from cassie_mjx.tasks.low_level import evaluate as eval_low_level


def measure(policy_dir, foot_placement=None, episodes: int = 48, seed: int = 0) -> dict:
  cfg = eval_low_level.env_config_for(policy_dir)
  if foot_placement is not None:
    cfg = dataclasses.replace(cfg, jump=dataclasses.replace(cfg.jump, foot_placement=foot_placement))
  env = low_level.LowLevel(cfg)
  act = policy_io.load_frozen(policy_dir, observation_size=env.observation_size)
  sps = 1.0 / env.dt
  script = eval_low_level._script("hop", episodes, np.random.default_rng(seed), sps, env.n_jump)  # pylint: disable=protected-access
  traj = eval_low_level.rollout(env, act, script, seed)
  hop, v_cmd, _ = eval_low_level.hop_metrics(env, traj, script, sps)
  start, (first, last) = int(sps), env.ref.flight
  travel = np.concatenate([[0.0], env.ref.travel])  # displacement per m/s after k steps of the hop
  phases = {"push": (0, first), "flight": (first, last + 1), "landing": (last + 1, env.n_jump)}
  out = {"foot_placement": cfg.jump.foot_placement, "episodes": episodes,
         "velocity_error": hop["velocity_error"], "landing_success": hop["landing_success"],
         "slope_whole_hop": hop["velocity_gain"],  # hops that did not fall
         "phases": {}}
  for name, (a, b) in phases.items():
    d = traj["xy"][:, start - 1 + b] - traj["xy"][:, start - 1 + a]
    out["phases"][name] = {"slope_m_per_mps": [float(np.polyfit(v_cmd[:, i], d[:, i], 1)[0]) for i in range(2)],
                           "reference_m_per_mps": float(travel[b] - travel[a])}
  return out


def main():
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("policy")
  ap.add_argument("--foot-placement", type=float, nargs="*", default=None)
  ap.add_argument("--episodes", type=int, default=48)
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--out", default=None)
  args = ap.parse_args()
  if args.episodes < 2:
    ap.error(f"--episodes must be >= 2 (a slope needs two hops), got {args.episodes}")
  res = [measure(args.policy, fp, args.episodes, args.seed) for fp in (args.foot_placement or [None])]
  for r in res:
    print(json.dumps(r), flush=True)
  if args.out:
    with open(args.out, "w") as f:
      json.dump(res, f, indent=1)


if __name__ == "__main__":
  from cassie_mjx import compat
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  main()
