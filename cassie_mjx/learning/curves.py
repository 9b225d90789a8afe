"""Training curves of a run: ``progress.csv`` as one figure.

    python -m cassie_mjx.learning.curves RUN_DIR [RUN_DIR ...] [--out FILE]

writes ``RUN_DIR/curves.png`` (or ``--out``): one panel per metric group,
env steps on the x axis — the episode outcomes (dodged, collision, fall for
the dodging task; the logged episode metrics otherwise), the return, every
logged reward term, and PPO's health (KL, policy std, value loss), which is
where a run that blows up shows it first — and the dodge rate against the
run's wall time (``run_wall_s``: its commands summed, compilation included). Several run directories (e.g. the
stages of a curriculum, ``RUN/1_dodge_setup1 RUN/2_...``) are drawn one
after the other on one step axis, a dashed line at each stage boundary.
``train.py`` calls :func:`plot` at the end of every run.
"""

from __future__ import annotations

import argparse
import csv
import math
import pathlib
import sys

# Panels: (title, metrics, log scale). A metric is drawn under its
# ``episode/`` (run_evals: false) or ``eval/episode_`` name, whichever the
# run logged.
PANELS = (
    ("episode outcome (rate)", ("dodged", "collision", "fall"), False),
    ("return", ("sum_reward",), False),
    ("episode length (control steps)", ("length",), False),
    ("reward terms (sum per episode)", None, False),
    ("PPO: KL between old and new policy", ("training/kl_mean",), True),
    ("PPO: mean policy std (before tanh)", ("training/policy_dist_mean_std",), False),
    ("PPO: value loss", ("training/v_loss",), True),
)


def read(run_dir) -> list[dict[str, float]]:
  path = pathlib.Path(run_dir) / "progress.csv"
  if not path.is_file():
    raise FileNotFoundError(f"{run_dir}: no progress.csv (not a run directory, or no epoch finished yet)")
  return read_csv(path)


def read_csv(path) -> list[dict[str, float]]:
  """The rows of one progress CSV, each column that has a value as a float."""
  rows = []
  with open(path, newline="") as f:
    for r in csv.DictReader(f):
      rows.append({k: float(v) for k, v in r.items() if v not in (None, "")})
  return rows


def _column(rows, name):
  for key in (name, f"episode/{name}", f"eval/episode_{name}"):
    if any(key in r for r in rows):
      return key
  return None


def reward_terms(rows) -> list[str]:
  """The reward terms a run logged, from its training episodes'
  (``episode/reward/T``) or its evaluations' (``eval/episode_reward/T``)
  columns; not the evaluator's spreads (``eval/episode_reward/T_std``),
  which are no terms."""
  return sorted({k.rsplit("/", 1)[-1] for r in rows for k in r
                 if k.startswith(("episode/reward/", "eval/episode_reward/")) and not k.endswith("_std")})


def plot(run_dirs, out=None) -> pathlib.Path:
  """Draws the curves of one run (or of consecutive runs) into a PNG."""
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  run_dirs = [pathlib.Path(d) for d in ([run_dirs] if isinstance(run_dirs, (str, pathlib.Path)) else run_dirs)]
  runs = [(d, read(d)) for d in run_dirs]
  rows = [r for _, rs in runs for r in rs]
  if not rows:
    raise ValueError(f"{run_dirs[0]}: progress.csv has no rows yet")
  # Each stage of a curriculum counts its steps and its seconds (run_wall_s, else wall_s) from 0: lay them
  # end to end.
  xs, walls, bounds = [], [], []
  for _, rs in runs:
    step0, wall0 = (xs[-1], walls[-1]) if xs else (0.0, 0.0)
    if xs:
      bounds.append(step0)
    xs.extend(step0 + r.get("step", i) for i, r in enumerate(rs))
    walls.extend(wall0 + r.get("run_wall_s", r.get("wall_s", math.nan)) for r in rs)
  terms = reward_terms(rows)
  panels = []
  for title, names, log in PANELS:
    names = tuple(f"reward/{t}" for t in terms) if names is None else names
    cols = [(n, _column(rows, n)) for n in names]
    cols = [(n, c) for n, c in cols if c is not None]
    if cols:
      panels.append((title, cols, log))
  # The deterministic evaluation's dodge rate where the run logged one (run_evals), else the training episodes'.
  dodged = next((k for k in ("eval/episode_dodged", "episode/dodged") if any(k in r for r in rows)), None)
  timed = dodged is not None and any(math.isfinite(w) for w in walls)
  ncol = 2
  nrow = math.ceil((len(panels) + timed) / ncol)
  fig, axes = plt.subplots(nrow, ncol, figsize=(11, 2.8 * nrow), squeeze=False)
  for ax, (title, cols, log) in zip(axes.flat, panels):
    ys = []
    for name, col in cols:
      pts = [(x, r[col]) for x, r in zip(xs, rows) if col in r and math.isfinite(r[col])]
      if pts:
        ax.plot(*zip(*pts), marker=".", label=name.rsplit("/", 1)[-1])
        ys += [y for _, y in pts]
    if log and ys:  # PPO's KL can be slightly negative (an estimate)
      if min(ys) > 0:
        ax.set_yscale("log")
      else:
        ax.set_yscale("symlog", linthresh=1e-3)
    for b in bounds:
      ax.axvline(b, color="grey", ls="--", lw=0.8)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("env steps", fontsize=8)
    ax.tick_params(which="both", labelsize=7)
    if len(cols) > 1:
      ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
  if timed:
    ax = list(axes.flat)[len(panels)]
    pts = [(w / 60.0, r[dodged]) for w, r in zip(walls, rows) if dodged in r and math.isfinite(w)]
    ax.plot(*zip(*pts), marker=".")
    ax.set_title(f"{dodged} against wall time (compilation included)", fontsize=9)
    ax.set_xlabel("wall time (min)", fontsize=8)
    ax.tick_params(which="both", labelsize=7)
    ax.grid(alpha=0.3)
  for ax in list(axes.flat)[len(panels) + timed:]:
    ax.axis("off")
  fig.suptitle(" → ".join(d.name for d in run_dirs), fontsize=10)
  fig.tight_layout()
  out = pathlib.Path(out) if out else run_dirs[-1] / "curves.png"
  fig.savefig(out, dpi=90)
  plt.close(fig)
  return out


def plot_if_possible(run_dirs, out=None) -> pathlib.Path | None:
  """:func:`plot`, or None (with a one-line note) where matplotlib is not
  installed or nothing was logged yet; training never fails on a figure."""
  try:
    return plot(run_dirs, out)
  except ImportError:
    print("matplotlib is not installed: no curves.png (python -m cassie_mjx.learning.curves RUN_DIR draws it later)")
  except (FileNotFoundError, ValueError) as e:
    print(f"no curves.png: {e}")
  return None


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
  ap.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
  ap.add_argument("--out", help="PNG file (default: RUN_DIR/curves.png of the last run)")
  args = ap.parse_args(argv)
  try:
    print(plot(args.run_dirs, args.out))
  except (FileNotFoundError, ValueError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  return 0


if __name__ == "__main__":
  sys.exit(main())
