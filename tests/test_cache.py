"""The commands' persistent compilation cache (cassie_mjx/cache.py): where
it goes, how the environment moves or disables it, and the benchmark's
cold compilations. Each case is a fresh process (JAX sets its cache up once
per process), with HOME in a temporary folder."""

import os
import subprocess
import sys

from cassie_mjx import cache

# Compile one small program after the cache call; JAX caches only programs
# that took longer to compile than this minimum, so it is set to 0 here.
SCRIPT = """
import sys
import jax, jax.numpy as jnp
from cassie_mjx import cache
print("folder", getattr(cache, sys.argv[1])())
print(float(jax.jit(lambda x: jnp.sin(x) * 2.0 + x ** 3)(jnp.arange(5.0)).sum()))
"""


def _run(tmp_path, call, **env_vars):
  env = {k: v for k, v in os.environ.items() if k != cache.ENV}
  env.update(HOME=str(tmp_path), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", **env_vars)
  proc = subprocess.run([sys.executable, "-c", SCRIPT, call], env=env, capture_output=True, text=True,
                        timeout=300, check=False)
  assert proc.returncode == 0, proc.stderr[-2000:]
  return proc.stdout


def _entries(folder):
  return [p for p in folder.rglob("*") if p.is_file()] if folder.exists() else []


def test_commands_cache_compiled_programs_under_home(tmp_path):
  out = _run(tmp_path, "enable")
  folder = tmp_path / ".cache" / "cassie_mjx" / "jax"
  assert f"folder {folder}" in out
  assert _entries(folder), "the compiled program was not written to the default folder"


def test_the_environment_moves_or_switches_off_the_cache(tmp_path):
  elsewhere = tmp_path / "elsewhere"
  assert f"folder {elsewhere}" in _run(tmp_path, "enable", JAX_COMPILATION_CACHE_DIR=str(elsewhere))
  assert _entries(elsewhere)
  assert not _entries(tmp_path / ".cache")
  assert "folder None" in _run(tmp_path, "enable", JAX_COMPILATION_CACHE_DIR="")  # empty: off
  assert not _entries(tmp_path / ".cache")


def test_the_benchmark_compiles_cold_whatever_the_environment_says(tmp_path):
  named = tmp_path / "named"
  _run(tmp_path, "disable", JAX_COMPILATION_CACHE_DIR=str(named))
  assert not _entries(named)


COMMANDS = ("train.py", "eval.py", "cassie_mjx/tools/train.py", "cassie_mjx/tools/evaluate.py",
            "cassie_mjx/tools/eval_low_level.py", "cassie_mjx/learning/distill.py",
            "cassie_mjx/tools/sim2sim.py", "cassie_mjx/tools/divergence.py")


def test_every_command_enables_the_cache_and_the_benchmark_disables_it():
  from conftest import ROOT

  def main_block(path):
    """The command's __main__ block, or the body of the cli() it calls
    (train.py, eval.py and the train/eval modules start through cli())."""
    src = (ROOT / path).read_text()
    block = src.split('if __name__ == "__main__":', 1)[1]
    if "cli()" in block and "def cli(" not in src:  # a wrapper: cli comes from the package
      module = src.split("from cassie_mjx.", 1)[1].split(" import cli", 1)[0]
      src = (ROOT / "cassie_mjx" / f"{module.replace('.', '/')}.py").read_text()
    if "cli()" in block:
      block = src.split("def cli(", 1)[1].split("\ndef ", 1)[0]
    return block

  assert [c for c in COMMANDS if "cache.enable()" not in main_block(c)] == []
  bench = main_block("cassie_mjx/tools/bench.py")
  assert "cache.disable()" in bench and "cache.enable()" not in bench
