"""The device machine's shell scripts that can run here: ``scripts/device_bg.sh``
(jobs that outlive one device command) starts a job in its own process
session, records its exit status and log, and ``wait`` stops at its
deadline while a job still runs."""
import os
import pathlib
import shutil
import subprocess
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(shutil.which("setsid") is None, reason="needs setsid (util-linux)")


def _bg(tmp_path, *args, timeout=60):
  env = dict(os.environ, DEVICE_BG_DIR=str(tmp_path / "bg"), OUT=str(tmp_path / "out"))
  (tmp_path / "out").mkdir(exist_ok=True)
  return subprocess.run(["bash", "scripts/device_bg.sh", *args], cwd=tmp_path / "repo", env=env,
                        capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def repo(tmp_path):
  """A repository root with the device scripts and no .whl/ (nothing to install)."""
  (tmp_path / "repo" / "scripts").mkdir(parents=True)
  for name in ("device_bg.sh", "device_env.sh"):
    shutil.copy(ROOT / "scripts" / name, tmp_path / "repo" / "scripts" / name)
  return tmp_path


def test_device_bg_runs_a_job_past_its_command_and_reports_it(repo):
  bg = repo / "bg"
  r = _bg(repo, "start", "a", 'echo "out=$OUT"; sleep 1; echo finished; exit 3')
  assert r.returncode == 0 and "started a" in r.stdout, r.stdout + r.stderr
  assert not (bg / "a.rc").exists()  # start returned before the job ended
  r = _bg(repo, "wait", "30", "a")
  assert (bg / "a.rc").read_text().strip() == "3"
  assert "== a: ended, rc=3" in r.stdout and "finished" in r.stdout, r.stdout
  assert f"out={bg / 'a'}" in (bg / "a.log").read_text()  # the job's own OUT, not the command's
  assert (repo / "out" / "a.log").is_file()  # the log is copied into the command's $OUT
  r = _bg(repo, "start", "a", "true")
  assert r.returncode == 2 and "exists already" in r.stdout


def test_device_bg_wait_stops_at_its_deadline(repo):
  _bg(repo, "start", "slow", "sleep 8")  # ends by itself a few seconds after the test
  t = time.time()
  r = _bg(repo, "wait", "2", "slow")
  assert time.time() - t < 7 and "== slow: running" in r.stdout, r.stdout
  r = _bg(repo, "bogus")
  assert r.returncode == 2 and "usage" in r.stdout
