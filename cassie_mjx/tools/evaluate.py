"""Evaluate a trained policy: ``python eval.py RUN_DIR_OR_POLICY [--setup N] [--episodes K] [--out DIR]``
(installed as ``cassie-eval`` too).

The target is a run directory, one checkpoint of a run, a policy folder, or
a shipped policy by its name in ``cassie_mjx/assets/policies/manifest.yaml``
(``python eval.py dodge_setup3``, ``python eval.py low_level_pendulum``;
``shipped:<name>`` is the same name, ``./<name>`` a folder of that name here).
``--low-level`` takes a π_L the same ways.

* a dodging policy (π_H; a run of task ``dodge``, a shipped π_H, or a policy
  folder with ``--setup``): metrics against the scripted and never-jump
  baselines, the report's Table 1, figures, success maps, strips, GIF and
  ``index.md`` (:mod:`cassie_mjx.tasks.dodge.evaluate`). A shipped π_H runs on its own
  setup unless ``--setup`` names another. A policy folder runs on the
  setup's config with the π_L and observation its ``task.yaml`` records
  (``eval_dodge.trained_with_overrides``); ``--low-level PI_L`` runs it over
  another π_L than the one it was trained with (e.g.
  ``low_level_pendulum_fast``);
* a curriculum run directory: its last stage that has exported a policy;
* one checkpoint of a run (``RUN/checkpoints/STEP``): its policy is exported
  to ``OUT/policy`` first (default ``OUT``: ``RUN/eval_STEP``) and evaluated
  as the run's own;
* a low-level policy (π_L): the stand / single-hop / five-hop protocols
  (:mod:`cassie_mjx.tasks.low_level.evaluate`).

The kind is read from the run's ``config.yaml``; for a bare policy folder it
follows from its observation size. A flag of the other kind is an error
(e.g. ``--setup`` for a π_L, ``--video`` for a π_H).
"""
import argparse
import json
import pathlib
import sys

from cassie_mjx import cache, compat, shipped
from cassie_mjx import config as cfgmod
from cassie_mjx import policy as policy_io
from cassie_mjx.learning import checkpoints, curriculum
from cassie_mjx.learning import config as run_config
from cassie_mjx.tasks.dodge import evaluate as eval_dodge
from cassie_mjx.tasks.low_level import env as low_level
from cassie_mjx.tasks.low_level import evaluate as eval_low_level


def _kind(target: pathlib.Path, pol: pathlib.Path):
  """(task name, the run's config mapping or None) of a run dir or policy
  folder: from the run's ``config.yaml``, else the policy's ``task.yaml``
  (written by train.py), else the policy's observation size."""
  import yaml  # pylint: disable=import-outside-toplevel
  cfg_file = target / "config.yaml"
  if cfg_file.exists():
    data = yaml.safe_load(cfg_file.read_text()) or {}
    return data.get("task"), data
  task_file = pol / policy_io.TASK_FILE
  if task_file.exists():
    return (yaml.safe_load(task_file.read_text()) or {}).get("task"), None
  spec = json.loads((pol / "network.json").read_text())
  n_low = low_level.LowLevel().observation_size
  return ("low_level" if spec.get("observation_size") == n_low else "dodge"), None


# The flags that apply to one kind of policy only (argparse dest names; each
# defaults to None or False, so that a given one is seen).
DODGE_FLAGS = ("setup", "low_level", "episode_length", "no_render", "baselines", "scripted_side",
               "scripted_toward", "randomize", "overrides", "a_max_sweep")
LOW_LEVEL_FLAGS = ("video",)


def _misplaced_flag(args, task: str):
  """The first flag given that does not apply to a policy of ``task``, as
  typed (``--setup``), or None."""
  mine = DODGE_FLAGS if task == "low_level" else LOW_LEVEL_FLAGS
  for dest in mine:
    if getattr(args, dest) not in (None, False):
      return "--set" if dest == "overrides" else "--" + dest.replace("_", "-")
  return None


def _out_dir(given, target: pathlib.Path, checkpoint) -> pathlib.Path:
  """--out, else RUN/eval_STEP for a checkpoint, RUN/eval for a run, ./eval."""
  if given:
    return pathlib.Path(given)
  if checkpoint is not None:
    return target / f"eval_{pathlib.Path(checkpoint).name}"
  return target / "eval" if (target / "config.yaml").exists() else pathlib.Path("eval")


def main(argv=None):
  ap = argparse.ArgumentParser(prog="eval.py", description=__doc__.split("\n\n")[0])
  ap.add_argument("target", help="a run directory (uses RUN/policy), a policy folder, a shipped policy's "
                                 "name (e.g. dodge_setup3, low_level_pendulum) or one checkpoint of a run "
                                 "(RUN/checkpoints/STEP)")
  ap.add_argument("--setup", type=int, default=None,
                  help="ball setup 1, 2 or 3 (dodging policies; default for a shipped π_H: its own)")
  ap.add_argument("--episodes", type=int, default=None,
                  help="episodes per controller (default 1000 on a GPU, 100 on a CPU)")
  ap.add_argument("--episode-length", type=int, default=None, help="steps per dodging episode (default 1000)")
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--out", default=None,
                  help="output folder (default: RUN/eval, RUN/eval_STEP for a checkpoint, or ./eval)")
  ap.add_argument("--video", action="store_true", help="low-level policies: also render a GIF")
  ap.add_argument("--no-render", action="store_true", help="dodging policies: skip strips and GIFs")
  ap.add_argument("--low-level", default=None, metavar="PI_L",
                  help="dodging policies: the π_L under π_H instead of the one its config names (a policy "
                       "folder or a shipped π_L's name, e.g. low_level_pendulum)")
  ap.add_argument("--baselines", default=None, metavar="LIST",
                  help="dodging policies: the baselines that run beside the learned π_H on the same balls, "
                       "comma-separated from scripted,never (the default), or none")
  ap.add_argument("--scripted-side", default=None, metavar="SIDE",
                  help="dodging policies: the scripted π_H's side rule in setup 3: away, left, right or "
                       "preferred (tasks.dodge.scripted.scripted_policy; default: "
                       "tasks.dodge.evaluate.scripted_options, preferred over the pendulum π_L, else away)")
  ap.add_argument("--scripted-toward", type=float, default=None, metavar="U",
                  help="dodging policies: the scripted π_H's hop velocity toward the ball along its path, "
                       "a fraction of π_L's command range in [-1, 1] (default: "
                       "tasks.dodge.evaluate.scripted_options, setups 1-2 over the pendulum π_L 0.5, "
                       "else 0: in place)")
  ap.add_argument("--set", dest="overrides", action="append", default=None, metavar="KEY=VALUE",
                  help="dodging policies: change the env's config, e.g. --set env.adversary.a_max=4 "
                       "(repeatable; after the policy's own settings)")
  ap.add_argument("--a-max-sweep", default=None, metavar="LIST",
                  help="dodging policies: each controller also meets the same balls as adversarial balls "
                       "steering with each of these a_max (m/s², comma-separated, e.g. 0,2,4,8): dodge rates "
                       "against a_max and an a_max x speed success map")
  ap.add_argument("--randomize", action="store_true",
                  help="dodging policies: every episode on its own domain-randomised model, drawn as "
                       "in training (default: the nominal model)")
  args = ap.parse_args(argv)
  if args.episodes is not None and args.episodes < 1:
    ap.exit(2, f"eval.py: error: --episodes must be >= 1, got {args.episodes}\n")
  if args.setup is not None and args.setup not in (1, 2, 3):
    ap.exit(2, f"eval.py: error: --setup must be 1, 2 or 3, got {args.setup}\n")
  try:
    a_max_sweep = [float(a) for a in args.a_max_sweep.split(",") if a.strip()] if args.a_max_sweep else []
  except ValueError:
    ap.exit(2, f"eval.py: error: --a-max-sweep {args.a_max_sweep!r}: expected comma-separated numbers (m/s²)\n")
  entry = shipped.get(args.target) if shipped.is_shipped(args.target) else None
  target = shipped.folder(entry.name) if entry is not None else pathlib.Path(args.target)
  if args.low_level and shipped.is_shipped(args.low_level) and shipped.get(args.low_level).role != "low_level":
    ap.exit(2, f"eval.py: error: --low-level {args.low_level}: a dodging policy (π_H), not a π_L "
               f"(the shipped π_L: {', '.join(shipped.low_levels())})\n")
  if (target / curriculum.CURRICULUM_FILE).is_file():  # a curriculum: its last stage with a policy
    done = [d for d in curriculum.stage_dirs(target) if (d / "policy" / "network.json").exists()]
    if not done:
      ap.exit(2, f"eval.py: error: curriculum {target} has no stage with an exported policy yet\n")
    target = done[-1]
    print(f"evaluating the curriculum's last trained stage: {target}")
  checkpoint = None
  if checkpoints.is_checkpoint(target):  # one checkpoint: exported, then evaluated as its run's policy
    checkpoint, target = target, target.parent.parent
  out = _out_dir(args.out, target, checkpoint)
  if checkpoint is not None:
    try:
      pol = checkpoints.export_checkpoint(checkpoint, out)
    except (FileNotFoundError, ValueError) as e:
      ap.exit(2, f"eval.py: error: {e}\n")
    print(f"checkpoint {checkpoint}: policy exported to {pol}")
  else:
    pol = target / "policy" if (target / "policy" / "network.json").exists() else target
  if not (pol / "network.json").exists():
    ap.exit(2, f"eval.py: error: {target} is neither a run directory with policy/ nor a policy folder "
               "(expected network.json and params.msgpack) nor a shipped policy "
               f"({', '.join(shipped.names())})\n")
  import jax  # pylint: disable=import-outside-toplevel
  episodes = args.episodes or (1000 if jax.default_backend() == "gpu" else 100)
  task, run_cfg = _kind(target, pol)
  flag = _misplaced_flag(args, task) if task in ("low_level", "dodge") else None
  if flag is not None:
    kinds = {"low_level": "a low-level policy (π_L)", "dodge": "a dodging policy (π_H)"}
    other = "dodge" if task == "low_level" else "low_level"
    ap.exit(2, f"eval.py: error: {flag} applies to {kinds[other]}; {args.target} is {kinds[task]}\n")
  try:
    if task == "low_level":
      res = eval_low_level.evaluate(pol, episodes, args.seed, out, video=args.video, checkpoint=checkpoint)
    elif task == "dodge":
      env_cfg = None
      setup = args.setup
      if setup is None and entry is not None:
        setup = entry.setup
      low = ([f"env.low_level_policy={args.low_level}"] if args.low_level else []) + list(args.overrides or [])
      if run_cfg is not None and setup is None:
        _, env_cfg = run_config.resolve(cfgmod.apply_overrides(run_cfg, low))
        setup = eval_dodge.setup_of(env_cfg)
      if setup is None:
        ap.exit(2, "eval.py: error: a dodging policy outside the manifest needs --setup 1, 2 or 3\n")
      if env_cfg is None:  # a bare folder: its own π_L and observation, then --low-level's π_L
        env_cfg = eval_dodge.setup_config(setup, eval_dodge.trained_with_overrides(pol) + low)
      baselines = args.baselines if args.baselines is not None else "scripted,never"
      scripted = eval_dodge.scripted_options(setup, env_cfg.low_level_policy, args.scripted_side,
                                             args.scripted_toward)
      print(f"scripted π_H: side {scripted['scripted_side']}, toward {scripted['scripted_toward']:g} "
            f"(setup {setup}, π_L {env_cfg.low_level_policy})")
      res = eval_dodge.evaluate(pol, setup, episodes, args.seed, out, env_config=env_cfg,
                                episode_length=args.episode_length, render=not args.no_render,
                                randomization=args.randomize, **scripted, a_max_sweep=a_max_sweep,
                                baselines=() if baselines.strip() == "none" else
                                [b.strip() for b in baselines.split(",") if b.strip()])
    else:
      ap.exit(2, f"eval.py: error: no evaluation for task {task!r} (dodge and low_level have one)\n")
  except (FileNotFoundError, ValueError, RuntimeError) as e:
    ap.exit(2, f"eval.py: error: {e}\n")
  print(json.dumps(res, indent=2)[:4000])
  print(f"wrote {out}")


def cli() -> None:
  """``eval.py`` and ``cassie-eval``: the workarounds, the compilation cache, :func:`main`."""
  compat.install()  # before any jax computation (cassie_mjx/compat.py)
  cache.enable()  # compiled programs kept on disk for the next run (cassie_mjx/cache.py)
  main(sys.argv[1:])


if __name__ == "__main__":
  cli()
