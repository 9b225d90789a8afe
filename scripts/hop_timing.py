"""When a setup-3 π_H starts its hop, beside the scripted π_H on the same balls.

    python scripts/hop_timing.py POLICY [--side left] [--out FILE.json]

Balls start 10 m away from 8 directions (0, 45, ..., 315 degrees) at 2, 3.5,
5 and 8 m/s. For each speed the script prints, for the policy and for the
scripted π_H (``eval_dodge.scripted_policy`` with ``--side``), how many of
the 8 balls were dodged, the control step at which the first hop started
and the ball's distance then. The scripted π_H starts at the same step from
every direction; a clone whose steps spread over several control steps
has not learnt the hop's timing. The
dodging env is the one the policy folder's task.yaml records (its π_L and
observation); 200-step episodes, the nominal model. 72 s on a 2-core CPU
(compilation cache warm).
"""
import argparse
import json

import numpy as np

from cassie_mjx import policy as policy_io
from cassie_mjx.tasks.dodge import env as dodge
from cassie_mjx.tasks.dodge import evaluate as eval_dodge

SPEEDS = (2.0, 3.5, 5.0, 8.0)
DIRECTIONS = 8


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("policy", help="a setup-3 π_H policy folder (or a run's policy/)")
  ap.add_argument("--side", default="away", choices=eval_dodge.SIDES, help="the scripted π_H's side rule")
  ap.add_argument("--out", default=None, help="also write the figures to this JSON file")
  args = ap.parse_args(argv)
  cfg = eval_dodge.report_protocol(eval_dodge.setup_config(3, eval_dodge.trained_with_overrides(args.policy)))
  env = dodge.Dodge(cfg)
  actors = [policy_io.load_frozen(args.policy, observation_size=env.observation_size),
            eval_dodge.scripted_policy(env, side=args.side)]
  angles = np.linspace(0.0, 2 * np.pi, DIRECTIONS, endpoint=False)
  balls = np.array([[10.0, s, a] for s in SPEEDS for a in angles])
  n = len(balls)
  traj = eval_dodge.rollout(env, actors, np.repeat([0, 1], n), np.concatenate([balls, balls]), 200, 0,
                            model_index=np.concatenate([np.arange(n)] * 2))
  out = {"policy": str(args.policy), "side": args.side, "directions_deg": list(np.degrees(angles)), "rows": []}
  for c, name in enumerate(("policy", "scripted")):
    for si, speed in enumerate(SPEEDS):
      rows = np.arange(c * n + si * DIRECTIONS, c * n + (si + 1) * DIRECTIONS)
      step = [int(np.argmax(traj["jumps"][i] > 0)) if traj["jumps"][i].any() else -1 for i in rows]
      dist = [round(float(traj["d"][i][k]), 2) if k >= 0 else None for i, k in zip(rows, step)]
      dodged = int(sum(traj["dodged"][i].max() > 0 for i in rows))
      out["rows"].append({"controller": name, "speed_mps": speed, "dodged": dodged, "hop_step": step,
                          "distance_at_hop_m": dist})
      print(f"{name:8s} {speed:4.1f} m/s  dodged {dodged}/{DIRECTIONS}  hop step {step}  distance {dist}")
  if args.out:
    with open(args.out, "w", encoding="utf-8") as f:
      json.dump(out, f, indent=1)


if __name__ == "__main__":
  from cassie_mjx import compat
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  main()
