"""A non-editable install works from outside the repository: the package,
its configs and its shipped policies are package data, and both CLIs run."""

import json
import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
  target = tmp_path_factory.mktemp("site")
  build = tmp_path_factory.mktemp("build")
  r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                      "--no-compile", "--target", str(target), str(ROOT)],
                     capture_output=True, text=True, timeout=600, cwd=build,
                     env=dict(os.environ, PIP_NO_INPUT="1"))
  assert r.returncode == 0, r.stderr[-2000:]
  return target


def _run(installed, cwd, *args):
  env = dict(os.environ, PYTHONPATH=str(installed))  # this interpreter's dependencies, the installed package
  return subprocess.run(list(args), capture_output=True, text=True, timeout=300, cwd=cwd, env=env)


def test_the_installed_package_runs_both_clis_and_loads_configs_and_policies_by_name(installed, tmp_path):
  for exe in ("cassie-train", "cassie-eval"):
    r = _run(installed, tmp_path, sys.executable, str(installed / "bin" / exe), "--help")
    assert r.returncode == 0 and "usage:" in r.stdout, (exe, r.stderr[-1500:])
  code = (
      "import cassie_mjx, json, jax.numpy as jnp, numpy as np\n"
      "from cassie_mjx import compat, config, policy\n"
      "from cassie_mjx.learning import config as run_config\n"
      "compat.install()\n"
      "cfg, env_cfg = run_config.resolve(config.load_yaml('dodge_setup3_scratch'))\n"
      "act = policy.load_frozen('dodge_setup1', observation_size=102)\n"
      "a = np.asarray(act(jnp.zeros(102)))\n"
      "print(json.dumps({'package': cassie_mjx.__file__, 'run_name': cfg.run_name, 'envs': cfg.ppo.num_envs,\n"
      "                  'pi_low': str(env_cfg.low_level_policy), 'action': a.tolist()}))\n")
  r = _run(installed, tmp_path, sys.executable, "-c", code)
  assert r.returncode == 0, r.stderr[-2000:]
  out = json.loads(r.stdout.strip().splitlines()[-1])
  assert pathlib.Path(out["package"]).is_relative_to(installed)  # not the repository's checkout
  assert (out["run_name"], out["envs"]) == ("dodge_setup3_scratch", 32768)
  assert out["pi_low"] == "low_level_pendulum"
  assert len(out["action"]) == 4 and all(abs(x) <= 1.0 for x in out["action"])
  r = _run(installed, tmp_path, sys.executable, str(installed / "bin" / "cassie-train"), "no_such_config")
  assert r.returncode == 2 and "config file not found: no_such_config" in r.stderr
