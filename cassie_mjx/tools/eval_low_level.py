"""The low-level evaluation's command (:mod:`cassie_mjx.tasks.low_level.evaluate`).

    python -m cassie_mjx.tools.eval_low_level POLICY_DIR [--episodes 100] [--out DIR] [--seed 0]
    python -m cassie_mjx.tools.eval_low_level RUN/checkpoints/STEP --out DIR   # one checkpoint of a run

A checkpoint folder instead of a policy folder is exported first
(``cassie_mjx.learning.checkpoints.export_checkpoint``: ``DIR/policy``,
with the run's ``task.yaml``, as train.py exports a run's last one) and
recorded as ``checkpoint`` in ``metrics.json``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tempfile

from cassie_mjx import cache, compat
from cassie_mjx.learning import checkpoints
from cassie_mjx.sim import scene
from cassie_mjx.tasks.low_level import evaluate as eval_low_level


def main(argv=None):
  ap = argparse.ArgumentParser(prog="python -m cassie_mjx.tools.eval_low_level",
                               description=eval_low_level.__doc__.split("\n\n")[0])
  ap.add_argument("policy", help="policy folder (network.json + params.msgpack), a shipped π_L's name "
                                 "(e.g. low_level_pendulum), or one checkpoint of a "
                                 "run (RUN/checkpoints/STEP: its policy is exported to OUT/policy first, "
                                 "or to a printed temporary folder without --out)")
  ap.add_argument("--episodes", type=int, default=100)
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--out", default=None)
  ap.add_argument("--video", action="store_true", help="also write hop.gif and hop_strip.png (needs MUJOCO_GL)")
  ap.add_argument("--scene", action="append", default=[], metavar="KEY=VALUE",
                  help="measure on other physics than the policy's own (cassie_mjx.sim.scene.SceneConfig), "
                       "e.g. --scene cone=elliptic (repeatable)")
  args = ap.parse_args(argv)
  if args.episodes < 1:
    ap.error(f"--episodes must be >= 1, got {args.episodes}")
  try:
    overrides = scene.parse_overrides(args.scene)
  except ValueError as e:
    ap.error(str(e))
  try:
    policy_dir, checkpoint = args.policy, None
    if checkpoints.is_checkpoint(args.policy):
      checkpoint = args.policy
      root = pathlib.Path(args.out) if args.out else pathlib.Path(tempfile.mkdtemp(prefix="eval_low_level_"))
      policy_dir = checkpoints.export_checkpoint(checkpoint, root)
      print(f"checkpoint {checkpoint}: policy exported to {policy_dir}", file=sys.stderr)
    res = eval_low_level.evaluate(policy_dir, args.episodes, args.seed, args.out, video=args.video,
                                  scene_overrides=overrides, checkpoint=checkpoint)
  except (FileNotFoundError, ValueError, RuntimeError) as e:
    ap.exit(2, f"eval_low_level: error: {e}\n")
  print(json.dumps(res, indent=2))


if __name__ == "__main__":
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  cache.enable()  # compiled programs kept on disk for the next run (cassie_mjx/cache.py)
  main(sys.argv[1:])
