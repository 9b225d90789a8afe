"""Data-parallel training (cassie_mjx.learning.ppo's pmap path) on two host devices.

XLA's device count is fixed when jax starts, so the two-device run is a
``train.py`` subprocess with ``--xla_force_host_platform_device_count=2``;
the one-device run it is compared with is conftest's ``tiny_run`` (same
config and seed, one device)."""

import csv
import os
import subprocess
import sys

from brax.training.agents.ppo import checkpoint as ppo_ckpt

from cassie_mjx.learning import checkpoints


def _rows(run_dir):
  return {int(r["step"]): r for r in csv.DictReader(open(run_dir / "progress.csv"))}


def test_two_devices_train_in_sync_and_match_one_device(tiny_run, tmp_path):
  from conftest import LOW_LEVEL_QUICKSTART, ROOT, TINY_TRAIN, normalizer_count
  env = dict(os.environ)
  env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
  run = tmp_path / "two"
  proc = subprocess.run([sys.executable, str(ROOT / "train.py"), str(LOW_LEVEL_QUICKSTART), "--run-dir", str(run)]
                        + TINY_TRAIN, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
  out = proc.stdout + proc.stderr
  assert proc.returncode == 0, out[-3000:]
  assert "CpuDevice(id=1)" in out  # both devices trained (4 of the 8 envs each)
  # The trainer checks at the end that the parameters, optimiser and
  # normaliser states are identical on every device (PPO.check_replicated);
  # the run got there.
  assert checkpoints.is_finished(run) and "all steps" in (run / checkpoints.FINISHED).read_text()
  # The observation statistics are summed over both devices' envs: 1280, not 640.
  newest = checkpoints.latest_checkpoint(run)
  assert int(newest.name) == 1280
  assert normalizer_count(ppo_ckpt.load(str(newest))[0]) == 1280
  # Learning curve: the first epoch (640 steps) matches the one-device run's
  # within noise (other env keys per device, so not bit-identical).
  two, one = _rows(run), _rows(tiny_run)
  assert sorted(two) == [640, 1280] and 640 in one
  r1, r2 = float(one[640]["episode/sum_reward"]), float(two[640]["episode/sum_reward"])
  assert abs(r2 - r1) < 0.1 * abs(r1), (r1, r2)
  assert abs(float(two[640]["episode/fall"]) - float(one[640]["episode/fall"])) < 0.25
  assert float(two[1280]["episode/sum_reward"]) > 0.0
