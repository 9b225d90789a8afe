"""The model reductions and larger timesteps against a stiff-loop truth.

    python scripts/model_reductions.py [--json out.json]

C MuJoCo (float64) over 1 s of the physics tests' PD motion
(``robot.pd_motion``) from the held home pose, robot without the ball. For
each timestep and loop time constant (``scene.timestep``,
``scene.loop_timeconst``) and integrator (``scene.integrator``), the
full model and the reduced one
(``plantar_linkage: lumped``, ``achilles_rod: distance``) are compared
with the stiff-loop truth (``scene.stiff_loop_model``: a quarter of the
shipped timestep, time constant 0.002 s) and with the shipped full model:
the largest pelvis gap over the run, in mm (docs/model.md, "A reduced
model", "A larger timestep"). Takes about a minute on one core.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from cassie_mjx.sim import robot, scene

# (timestep, loop time constant, integrator)
STEPS = ((1 / 480, 0.005, "euler"), (1 / 480, 0.0084, "euler"), (1 / 360, 0.0084, "euler"),
         (1 / 240, 0.0084, "euler"), (1 / 240, 0.012, "euler"), (1 / 240, 0.0084, "implicitfast"),
         (1 / 180, 0.0112, "euler"), (1 / 180, 0.0112, "implicitfast"), (1 / 150, 0.0134, "euler"),
         (1 / 150, 0.0134, "implicitfast"), (1 / 120, 0.0168, "euler"), (1 / 120, 0.0168, "implicitfast"))
UNSTABLE_M = 1.0  # a pelvis gap beyond this is a blown-up simulation, not an error


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("--json", default=None)
  args = ap.parse_args(argv)
  base = scene.SceneConfig(with_ball=False)
  truth = robot.pd_motion(scene.stiff_loop_model(base), substeps=16 * scene.STIFF_LOOP_SUBSTEPS)
  shipped = robot.pd_motion(scene.make_model(base))
  rows = []
  print(f"{'timestep':>9} {'loop tc':>8} {'integrator':>12} {'model':>8} {'to truth mm':>12} {'to shipped mm':>14} "
        f"{'pelvis z end':>13}")
  for dt, tc, integrator in STEPS:
    for name, kw in (("full", {}), ("reduced", scene.REDUCTIONS)):
      m = scene.make_model(scene.SceneConfig(with_ball=False, timestep=dt, loop_timeconst=tc, integrator=integrator,
                                             **kw))
      p = robot.pd_motion(m, substeps=int(round(1 / 30 / dt)))
      gap = float(np.abs(p - truth).max())
      row = dict(timestep=dt, loop_timeconst=tc, integrator=integrator, model=name,
                 stable=bool(np.isfinite(p).all() and gap < UNSTABLE_M), to_truth_mm=1e3 * gap,
                 to_shipped_mm=1e3 * float(np.abs(p - shipped).max()), pelvis_z_end=float(p[-1, 2]))
      rows.append(row)
      if not row["stable"]:
        print(f"  1/{round(1 / dt):<5} {tc:8.4f} {integrator:>12} {name:>8}  unstable (blew up)", flush=True)
        continue
      print(f"  1/{round(1 / dt):<5} {tc:8.4f} {integrator:>12} {name:>8} {row['to_truth_mm']:12.2f} "
            f"{row['to_shipped_mm']:14.2f} {row['pelvis_z_end']:13.4f}", flush=True)
  print(f"stiff-loop truth: pelvis z at the end {truth[-1, 2]:.4f} m")
  if args.json:
    with open(args.json, "w", encoding="utf-8") as f:
      json.dump({"truth_pelvis_z_end": float(truth[-1, 2]), "rows": rows}, f, indent=1)


if __name__ == "__main__":
  from cassie_mjx import compat
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  main(sys.argv[1:])
