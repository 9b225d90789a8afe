"""Importing cassie_mjx changes no global state; ``compat.install()`` and
every command install the workarounds (cassie_mjx/compat.py's module doc).

Each check runs in a fresh interpreter: this test process has imported the
package and installed everything already (tests/conftest.py).
"""

import json
import os
import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent

# What compat.install() changes, read in the child: XLA_FLAGS, the jax
# namespace's device_put_replicated (or None), and the two names of MJX's
# solver module that install_solver_loop replaces.
_STATE = r'''
import os
import jax
from mujoco.mjx._src import solver

def state():
  return {"XLA_FLAGS": os.environ.get("XLA_FLAGS"),
          "jax.device_put_replicated": getattr(jax, "device_put_replicated", None),
          "mujoco.mjx._src.solver.solve": solver.solve,
          "mujoco.mjx._src.solver.jax": solver.jax}

def same(a, b):
  return {k: a[k] == b[k] if k == "XLA_FLAGS" else a[k] is b[k] for k in a}

def report(**values):
  import json
  print("REPORT " + json.dumps(values))
'''

_IMPORT_ALL = _STATE + r'''
import importlib, pkgutil, warnings
before = state()
import cassie_mjx
modules = [m.name for m in pkgutil.walk_packages(cassie_mjx.__path__, "cassie_mjx.")]
for name in modules:
  importlib.import_module(name)
after_import = state()
from jax._src import xla_bridge
backend_started = xla_bridge.backends_are_initialized()
from cassie_mjx import compat
with warnings.catch_warnings(record=True) as caught:
  warnings.simplefilter("always")
  compat.install()
after_install = state()
want_dpr = before["jax.device_put_replicated"] or compat.device_put_replicated
report(modules=modules, unchanged_by_import=same(before, after_import), backend_started=backend_started,
       warnings=[str(w.message) for w in caught],
       installed={"XLA_FLAGS": compat.CPU_SCHEDULER_FLAG in (after_install["XLA_FLAGS"] or ""),
                  "jax.device_put_replicated": after_install["jax.device_put_replicated"] is want_dpr,
                  "solver loop": compat.solver_loop_installed(),
                  "solver sees jax": after_install["mujoco.mjx._src.solver.jax"] is not jax},
       flags_kept="--xla_backend_optimization_level=0" in (after_install["XLA_FLAGS"] or ""))
'''


def _child(code: str) -> dict:
  env = dict(os.environ, XLA_FLAGS="--xla_backend_optimization_level=0")
  for name in ("CASSIE_MJX_KEEP_XLA_FLAGS", "CASSIE_MJX_SOLVER_WHILE_LOOP"):
    env.pop(name, None)
  out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=300)
  assert out.returncode == 0, out.stderr[-3000:]
  lines = [line for line in out.stdout.splitlines() if line.startswith("REPORT ")]
  assert len(lines) == 1, out.stdout[-2000:] + out.stderr[-2000:]
  return json.loads(lines[0][len("REPORT "):])


def test_importing_the_package_changes_nothing_and_install_installs_everything():
  got = _child(_IMPORT_ALL)
  assert {"cassie_mjx.compat", "cassie_mjx.learning.run", "cassie_mjx.tasks.dodge.env"} <= set(got["modules"])
  changed = [k for k, same in got["unchanged_by_import"].items() if not same]
  assert not changed, f"importing cassie_mjx and its modules changed {changed}"
  # The commands call install() after their imports: it is in time only if
  # no import starts jax's backend.
  assert not got["backend_started"], "an import of the package started jax's backend"
  assert got["warnings"] == []
  missing = [k for k, done in got["installed"].items() if not done]
  assert not missing, f"compat.install() did not install {missing}"
  assert got["flags_kept"], "compat.install() dropped the XLA_FLAGS it found"


# The programs that run no jax computation (files, plots, model XML,
# torch weights, test logs) and so install nothing.
NO_JAX = {"cassie_mjx/sim/build_cassie.py", "cassie_mjx/learning/curves.py", "cassie_mjx/tools/convert_torch.py",
          "scripts/compile_profile.py", "scripts/test_timeline.py"}


def _programs():
  """Every file with a ``__main__`` block: train.py, eval.py, the package's
  ``python -m`` modules and scripts/*.py."""
  files = [ROOT / "train.py", ROOT / "eval.py", *sorted((ROOT / "cassie_mjx").rglob("*.py")),
           *sorted((ROOT / "scripts").glob("*.py"))]
  return [f.relative_to(ROOT).as_posix() for f in files
          if re.search(r'^if __name__ == "__main__":', f.read_text(), re.M)]


_RUN_EACH = _STATE + r'''
import contextlib, io, runpy, sys
from cassie_mjx import compat
untouched = state()
installed_before = compat.solver_loop_installed() or compat.CPU_SCHEDULER_FLAG in (untouched["XLA_FLAGS"] or "")
results = {}
for path in PROGRAMS:
  sys.argv = [path, "--help"]  # argparse exits before the program computes anything
  try:
    with contextlib.redirect_stdout(io.StringIO()):
      if path.startswith("cassie_mjx/"):
        runpy.run_module(path[:-3].replace("/", "."), run_name="__main__", alter_sys=True)
      else:
        runpy.run_path(path, run_name="__main__")
  except SystemExit as e:
    if e.code not in (0, None):
      raise
  now = state()
  results[path] = {"XLA_FLAGS": compat.CPU_SCHEDULER_FLAG in (now["XLA_FLAGS"] or ""),
                   "jax.device_put_replicated": now["jax.device_put_replicated"] is (
                       untouched["jax.device_put_replicated"] or compat.device_put_replicated),
                   "solver loop": compat.solver_loop_installed()}
  # back to the untouched state for the next program
  if untouched["XLA_FLAGS"] is None:
    os.environ.pop("XLA_FLAGS", None)
  else:
    os.environ["XLA_FLAGS"] = untouched["XLA_FLAGS"]
  if untouched["jax.device_put_replicated"] is None and hasattr(jax, "device_put_replicated"):
    del jax.device_put_replicated
  solver.solve = untouched["mujoco.mjx._src.solver.solve"]
  solver.jax = untouched["mujoco.mjx._src.solver.jax"]
report(results=results, installed_before=installed_before)
'''


def test_every_command_installs_the_workarounds_before_it_runs():
  """train.py, eval.py, each ``python -m cassie_mjx.X`` and each script that
  runs jax call compat.install() before their ``main`` (run with --help,
  which returns from ``main`` before any computation)."""
  programs = _programs()
  assert {"train.py", "eval.py", "cassie_mjx/tools/train.py", "cassie_mjx/tools/bench.py"} <= set(programs)
  assert NO_JAX <= set(programs), NO_JAX - set(programs)  # a program left the list: update it
  run = [p for p in programs if p not in NO_JAX]
  got = _child(f"PROGRAMS = {run!r}\n" + _RUN_EACH)
  assert not got["installed_before"], "importing cassie_mjx.compat installed something"
  got = got["results"]
  assert set(got) == set(run)
  missing = {p: [k for k, done in r.items() if not done] for p, r in got.items() if not all(r.values())}
  assert not missing, f"these commands do not install everything: {missing}"


def test_install_after_jax_started_warns():
  """The CPU flag only acts before jax starts its backend: installing later
  says so."""
  got = _child(_STATE + r'''
import warnings
import jax.numpy as jnp
jnp.zeros(1).block_until_ready()
from cassie_mjx import compat
with warnings.catch_warnings(record=True) as caught:
  warnings.simplefilter("always")
  compat.install()
report(warnings=[str(w.message) for w in caught])
''')
  assert len(got["warnings"]) == 1 and "ran after jax started its backend" in got["warnings"][0], got
