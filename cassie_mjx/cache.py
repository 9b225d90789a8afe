"""JAX's persistent compilation cache, for the command-line tools.

Compiling the MJX programs is a large part of a short run: the CPU
quickstart (``python train.py``) takes 2 min 0 s with the cache off and
1 min 23 s with it warm on a 2-core AMD EPYC (docs/performance.md, "The
quickstart over the pendulum π_L"), and a π_H training epoch at 32768 envs
compiles in 43.9 s on an H100 (docs/performance.md, "Compile time and the
compilation cache"). The commands ``train.py``, ``eval.py`` and
``python -m cassie_mjx.{tools.eval_low_level, learning.distill, tools.sim2sim, tools.divergence}`` call
:func:`enable` first, so the second run of the same program on the same
machine loads it from disk instead (JAX keys each entry on the program, the
jax/jaxlib version, the device and the XLA flags).

* Where: ``~/.cache/cassie_mjx/jax`` (:data:`DEFAULT_DIR`).
* ``JAX_COMPILATION_CACHE_DIR=DIR`` puts it elsewhere (JAX reads that
  variable itself, and :func:`enable` then leaves it alone); set it empty,
  ``JAX_COMPILATION_CACHE_DIR=``, to switch the cache off.
* The cache is trusted code: keep it in a folder only you can write
  (JAX's own warning, ``jax.experimental.compilation_cache``).
* Importing the library changes nothing; only the commands' ``__main__``
  blocks call :func:`enable`, so notebooks and tests choose for themselves.
* ``python -m cassie_mjx.tools.bench`` calls :func:`disable`: its compile
  columns are cold compilations, whatever the environment says.
"""

from __future__ import annotations

import os
import pathlib

import jax

ENV = "JAX_COMPILATION_CACHE_DIR"
DEFAULT_DIR = pathlib.Path("~/.cache/cassie_mjx/jax")


def enable(path: str | os.PathLike | None = None) -> str | None:
  """Turns JAX's persistent compilation cache on for this process, before
  the first compilation; returns its folder, or None where it stays off
  (``JAX_COMPILATION_CACHE_DIR`` set empty, or a folder that cannot be made).
  ``path`` overrides the default folder; an explicit
  ``JAX_COMPILATION_CACHE_DIR`` wins over both."""
  if ENV in os.environ:
    return os.environ[ENV] or None
  folder = pathlib.Path(path if path is not None else DEFAULT_DIR).expanduser()
  try:
    folder.mkdir(parents=True, exist_ok=True)
  except OSError:
    return None  # a read-only home: compile as without the cache
  jax.config.update("jax_compilation_cache_dir", str(folder))
  return str(folder)


def disable() -> None:
  """No persistent cache for this process, even if the environment names
  one (``cassie_mjx.tools.bench``: compile times must be cold)."""
  jax.config.update("jax_enable_compilation_cache", False)
