#!/usr/bin/env python
"""Evaluate a trained policy: ``python eval.py RUN_DIR_OR_POLICY [--episodes K] [--out DIR]``.

Today this evaluates low-level (stand/hop) policies with the protocols of
``cassie_mjx.eval_low_level``; the dodging evaluation (Table 1, figures,
videos, baselines) is the evaluation issue's work.
"""
import argparse
import json
import pathlib
import sys

import cassie_mjx  # noqa: F401


def main(argv=None):
  ap = argparse.ArgumentParser(prog="eval.py", description=__doc__.split("\n\n")[0])
  ap.add_argument("target", help="a run directory (uses RUN/policy) or a policy folder")
  ap.add_argument("--episodes", type=int, default=100)
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--out", default=None, help="output folder (default: RUN/eval or ./eval)")
  ap.add_argument("--video", action="store_true")
  args = ap.parse_args(argv)
  target = pathlib.Path(args.target)
  pol = target / "policy" if (target / "policy" / "network.json").exists() else target
  if not (pol / "network.json").exists():
    ap.exit(2, f"eval.py: error: {target} is neither a run directory with policy/ nor a policy folder "
               "(expected network.json and params.msgpack)\n")
  task = None
  cfg_file = target / "config.yaml"
  if cfg_file.exists():
    import yaml  # pylint: disable=import-outside-toplevel
    task = (yaml.safe_load(cfg_file.read_text()) or {}).get("task")
  if task not in (None, "low_level"):
    ap.exit(2, f"eval.py: error: evaluation of task {task!r} is not implemented yet "
               "(only low_level policies)\n")
  from cassie_mjx import eval_low_level  # pylint: disable=import-outside-toplevel
  out = pathlib.Path(args.out) if args.out else (target / "eval" if cfg_file.exists() else pathlib.Path("eval"))
  if args.episodes < 1:
    ap.exit(2, f"eval.py: error: --episodes must be >= 1, got {args.episodes}\n")
  try:
    res = eval_low_level.evaluate(pol, args.episodes, args.seed, out, video=args.video)
  except (FileNotFoundError, ValueError, RuntimeError) as e:
    ap.exit(2, f"eval.py: error: {e}\n")
  print(json.dumps(res, indent=2))
  print(f"wrote {out}")


if __name__ == "__main__":
  main(sys.argv[1:])
