"""What π_L's hop in place can dodge: the scripted π_H over ball speed and rolling friction.

    python scripts/scripted_envelope.py speed     [--per 8] [--out FILE.json]
    python scripts/scripted_envelope.py friction  [--per 48] [--out FILE.json]

``speed``: balls from 3.5-4.5 m on setup 1's axis at a range of speeds; prints
the scripted π_H's dodge rate beside the ball's speed when the hop starts.
``friction``: setup-1 balls (U[3.5, 10] m, 1.75 m/s) with the floor-ball
rolling friction at 0.002 m (the scene's default), 0.0005 m and 0 (the
report's constant speed). Both use the shipped π_L, the setup-1 config's
domain randomisation, and ``eval_dodge.scripted_policy``. A few minutes on
a 2-core CPU.
"""
import argparse
import json

import numpy as np

from cassie_mjx.sim import ball
from cassie_mjx.tasks.dodge import env as dodge
from cassie_mjx.tasks.dodge import evaluate as eval_dodge

SPEEDS = (1.2, 1.35, 1.5, 1.6, 1.7, 1.85, 2.1, 2.5, 3.5, 5.0)
SLIDE, TORSION, SCENE_ROLLING = ball.BallConfig().friction  # the scene's ball
ROLLING = (SCENE_ROLLING, 0.0005, 0.0)


def _env(rolling: float):
  """Setup 1 with the scene's ball, its rolling friction set to ``rolling`` (m)."""
  over = [f"env.low_level.core.scene.ball.friction=[{SLIDE}, {TORSION}, {rolling}]",
          "env.low_level.core.scene.ball.kinematic=false"]  # a free ball, which rolling friction slows
  return dodge.Dodge(eval_dodge.report_protocol(eval_dodge.setup_config(1, over)))


def speed_sweep(per: int, seed: int, rollout_seed: int) -> dict:
  env = _env(SCENE_ROLLING)  # the scene's ball: it slows down on its way, so speed at the hop is measured
  rng = np.random.default_rng(seed)
  balls = np.array([[rng.uniform(3.5, 4.5), s, 0.0] for s in SPEEDS for _ in range(per)])
  traj = eval_dodge.rollout(env, [eval_dodge.scripted_policy(env)], np.zeros(len(balls), int), balls, 150,
                            seed=rollout_seed)
  bx = traj["ball"][:, :, 0]
  out = {}
  for i, s in enumerate(SPEEDS):
    idx = np.arange(i * per, (i + 1) * per)
    hop = (traj["a_ref"][idx] > 0).argmax(1)
    v_hop = -(bx[idx, hop] - bx[idx, np.maximum(hop - 1, 0)]) / env.ll.config.core.ctrl_dt
    out[str(s)] = {"dodge_rate": eval_dodge.episode_stats(traj, idx)["dodge_rate"],
                   "ball_speed_at_hop_mps": float(v_hop.mean())}
    print(f"start {s:.2f} m/s  at the hop {v_hop.mean():.2f} m/s  dodged {out[str(s)]['dodge_rate']:.0%}", flush=True)
  return out


def friction_sweep(per: int, seed: int, rollout_seed: int) -> dict:
  rng = np.random.default_rng(seed)
  balls = np.array([[r, 1.75, 0.0] for r in rng.uniform(3.5, 10.0, per)])
  out = {}
  for roll in ROLLING:
    env = _env(roll)
    traj = eval_dodge.rollout(env, [eval_dodge.scripted_policy(env)], np.zeros(per, int), balls, 240,
                              seed=rollout_seed)
    near = balls[:, 0] < 6.75
    every = eval_dodge.episode_stats(traj, np.arange(per))
    out[str(roll)] = {"dodge_rate": every["dodge_rate"],
                      "dodge_rate_r0_below_6.75": eval_dodge.episode_stats(traj, np.nonzero(near)[0])["dodge_rate"],
                      "dodge_rate_r0_from_6.75": eval_dodge.episode_stats(traj, np.nonzero(~near)[0])["dodge_rate"],
                      "collision_rate": every["collision_rate"]}
    print(f"rolling {roll} m: {out[str(roll)]}", flush=True)
  return out


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("sweep", choices=("speed", "friction"))
  ap.add_argument("--per", type=int, default=None, help="balls per speed (8) or in all (48)")
  ap.add_argument("--seed", type=int, default=None, help="ball draws (default: speed 0, friction 2)")
  ap.add_argument("--rollout-seed", type=int, default=None,
                  help="the rollout's keys (default: speed 5, friction 7; the defaults give the docs' figures)")
  ap.add_argument("--out", default=None, help="write the figures as JSON here")
  a = ap.parse_args(argv)
  seeds = {"speed": (0, 5), "friction": (2, 7)}[a.sweep]
  seed = seeds[0] if a.seed is None else a.seed
  rseed = seeds[1] if a.rollout_seed is None else a.rollout_seed
  res = (speed_sweep(a.per or 8, seed, rseed) if a.sweep == "speed" else friction_sweep(a.per or 48, seed, rseed))
  if a.out:
    with open(a.out, "w") as f:
      json.dump(res, f, indent=1)


if __name__ == "__main__":
  from cassie_mjx import compat
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  main()
