"""Sim-to-sim: the env's task code around C MuJoCo's mj_step reproduces the
MJX rollout of the same policy and seeds (short horizon, tiny batch)."""

import numpy as np
import pytest

from cassie_mjx.learning import config as run_config
from cassie_mjx.tools import bench, sim2sim

QUICKSTART = str(run_config.DEFAULT_CONFIG)  # configs/quickstart_cpu.yaml, wherever pytest runs from


def test_c_mujoco_and_mjx_agree_under_the_same_policy(pi_low):
  res = sim2sim.run(pi_low, episodes=2, seconds=0.3, seed=0)
  for engine in ("mjx", "c_mujoco"):
    assert set(res[engine]) == {"stand_success", "mean_time_to_fall_s"}
    assert 0.0 <= res[engine]["stand_success"] <= 1.0
  gap = res["pelvis_gap_m"]
  assert gap["episodes"] == 2 and gap["at_s"] == pytest.approx(0.3)  # nobody falls within 0.3 s
  assert gap["max"] < 5e-3  # the same physics within 5 mm (docs/model.md: 0.12 mm after 1 s of PD)
  assert np.isfinite(gap["mean"])


@pytest.mark.parametrize("args, message", [
    (["--tasks", "walk"], "--tasks: unknown"),
    (["--envs", "0"], "--envs needs batch sizes >= 1"),
    (["--envs", "a,b"], "--envs must be comma-separated integers"),
    (["--tasks", "ppo_dodge", "--compile-only"], "--compile-only covers the env rows only"),
    (["--scene", "substeps=8"], "--scene: unknown key scene.substeps; allowed keys: achilles_rod, ball, ball_park, cone, floor_friction"),
    (["--scene", "ball.radius=0.2"], "--scene ball.radius: the ball is not a setting of these rows"),
    (["--scene", "ls_iterations"], "expected KEY=VALUE"),
    (["--scene", "ls_iterations=three"], "--scene: scene.ls_iterations: expected an integer, got 'three'"),
    (["--scene", "ls_iterations=0"], "scene.iterations and scene.ls_iterations must be >= 1"),
    (["--scene", "with_ball=false", "--tasks", "low_level,dodge"], "the cassie and dodge rows roll the ball"),
    (["--scene", "with_ball=false"], "--scene with_ball=false: the cassie and dodge rows roll the ball"),
    (["--ball", "kinematic", "--tasks", "low_level"], "--ball kinematic applies to the dodge and ppo_dodge rows"),
    (["--ball", "glass"], "argument --ball: invalid choice: 'glass'"),
    (["--set", "ppo.num_envs=8"], "--set edits a --config"),
    (["--compile-threads", "0"], "--compile-threads must be >= 1, got 0"),
    (["--lever", "solver=cg"], "--lever 'solver=cg': expected NAME:KEY=VALUE[,KEY=VALUE...]"),
    (["--lever", "cg:solver=pgs"], "--lever cg: scene.solver must be one of ['newton', 'cg'], got 'pgs'"),
    (["--lever", "big:ball.radius=0.2"], "--lever big ball.radius: the ball is not a setting of these rows"),
    (["--lever", "a:solver=cg", "--lever", "a:leg_pairs=false"], "--lever a: named twice"),
    (["--lever", "bare:with_ball=false"], "--lever bare with_ball=false: the cassie and dodge rows roll the ball"),
    (["--config", QUICKSTART, "--scene", "ls_iterations=3"], "--config sets the rows' scene and ball"),
    (["--config", "/nowhere/c.yaml"], "--config /nowhere/c.yaml: "),
    (["--config", QUICKSTART, "--set", "env.a_dist_min=20"], "need a_dist_scale > a_dist_min"),
    (["--config", QUICKSTART, "--tasks", "low_level"],
     f"--tasks low_level: --config {QUICKSTART} is a dodge config (its rows: dodge, ppo_dodge)"),
])
def test_bench_refuses_bad_arguments(args, message, capsys):
  with pytest.raises(SystemExit):
    bench.main(args)
  assert message in capsys.readouterr().err


def test_bench_config_rows_are_the_configs_env_and_ppo():
  """``--config``: the rows of a train.py config's task, built as train.py
  builds them (here the setup-1 ball-path config with an edit: the touches
  by geometry and no floor-pelvis pair leave 4 pairs; π_L's physics at 8
  physics steps a control period; the config's networks and ppo settings)."""
  task, (env, substeps, dt), ppo_row = bench.config_rows(str(run_config.DEFAULT_CONFIG.parent / "dodge_setup1_ball_path.yaml"),
                                                         ["ppo.fresh_resets=false"])
  assert task == "dodge" and env.mj_model.npair == 4 and substeps == 8 and dt == pytest.approx(1 / 30)
  assert env.config.low_level_policy == "low_level_pendulum"
  assert ppo_row[:3] == (env, substeps, dt) and ppo_row[3:5] == ((128, 128), (256, 256))
  assert ppo_row[5].fresh_resets is False and ppo_row[5].obs_clip == 5.0 and ppo_row[6] is env.config


def test_bench_times_a_config_s_ppo_row(tmp_path):
  """A real PPO row of ``--config`` (the CPU quickstart, 2 envs, 2 steps):
  the config's networks and update count, finite losses, the config named
  in the JSON; ``--profile``: one more epoch traced, its program's ops
  carrying the scopes that cassie_mjx.tools.profiling sums a GPU trace into."""
  import gzip
  import json
  from cassie_mjx.tools import profiling
  out = tmp_path / "b.json"
  # --compile-threads 2: the trainer's envs are reset and its epoch compiled
  # in a worker thread (PPO.compile_epoch), then timed here.
  res = bench.main(["--config", QUICKSTART, "--tasks", "ppo_dodge", "--envs", "2", "--steps", "2",
                    "--repeats", "1", "--no-anchor", "--json", str(out), "--profile", str(tmp_path / "prof"),
                    "--compile-threads", "2"])
  (row,) = res["rows"]
  assert res["compile_threads"] == 2 and row["compile_s"] > 0  # the worker's compilation, reported by the first epoch
  assert row["env"] == "ppo_dodge" and row["envs"] == 2 and row["finite"] and row["env_steps_per_s"] > 0
  assert row["policy_hidden"] == [64, 64] and row["updates_per_batch"] == 4
  saved = json.loads(out.read_text())
  assert saved["config"] == QUICKSTART and saved["rows"][0]["env"] == "ppo_dodge"
  assert saved["rows"][0]["profile"]["wall_s"] > 0 and saved["rows"][0]["profile"]["trace"]
  with gzip.open(tmp_path / "prof" / "ppo_dodge_2" / "program.hlo.txt.gz", "rt") as f:
    meta = profiling.op_metadata(f.read())
  parts = {profiling.part_of(*m) for m in meta.values()}
  want = {"physics: solver", "physics: position stage, rest (kinematics, inertia, mass matrix)",
          "π_L network", "policy sampling", "normalizer", "sgd: gradient and optimiser", "task code (cassie_mjx)"}
  # The collision stage is told apart by MJX's own source frames; where jax
  # leaves them out of the program's metadata, its ops count as the
  # position stage (the fwd_position scope) instead.
  if any("mujoco/mjx" in src for _, src in meta.values()):
    want.add("physics: collision")
  assert want <= parts


def test_bench_prepares_side_by_side_then_yields_in_order():
  """``--compile-threads``' scheduler: with 2 threads two preparations run
  at once (each waits at a barrier for the other: one at a time would time
  out), all end before the first job is handed out, the jobs come back in
  their order, and a job's error surfaces at its turn. With 1 thread each
  job is prepared just before it is handed out."""
  import threading
  barrier, done = threading.Barrier(2, timeout=10), []

  def prepare(job):
    if job in ("a", "b"):
      barrier.wait()  # raises BrokenBarrierError unless "a" and "b" overlap
    if job == "bad":
      raise ValueError("job bad")
    done.append(job)
    return job.upper()

  got = bench.prepared_in_order(["a", "b", "c", "bad"], prepare, threads=2)
  assert next(got) == ("a", "A") and sorted(done) == ["a", "b", "c"]
  assert list(zip(range(2), got)) == [(0, ("b", "B")), (1, ("c", "C"))]
  with pytest.raises(ValueError, match="job bad"):
    next(got)
  done.clear()
  one = bench.prepared_in_order(["c", "d"], prepare, threads=1)
  assert next(one) == ("c", "C") and done == ["c"]
  assert next(one) == ("d", "D") and done == ["c", "d"]


def test_bench_compile_only_rows_are_the_config_s_env():
  """``--compile-only`` with ``--config`` compiles the config's env (the
  setup-1 ball-path config over low_level_pendulum_fast: π_L's physics at 8
  physics steps a control period, its reference) and names the config; the
  default dodge row runs the manifest's default π_L on its physics."""
  from cassie_mjx import shipped  # pylint: disable=import-outside-toplevel
  res = bench.main(["--config", str(run_config.DEFAULT_CONFIG.parent / "dodge_setup1_ball_path.yaml"), "--tasks", "dodge",
                    "--set", "env.low_level_policy=low_level_pendulum_fast",
                    "--compile-only", "--envs", "1", "--steps", "1"])
  (row,) = res["rows"]
  assert row["env"] == "dodge" and row["substeps"] == 8 and res["config"].endswith("dodge_setup1_ball_path.yaml")
  env, substeps, _ = bench.dodge_env()
  assert env.config.low_level_policy == shipped.default_low_level() and substeps == 8
  assert env.config.low_level.core.scene.timestep == 1 / 240 and env.config.low_level.jump.launch == "pendulum"


def test_bench_scene_settings_reach_the_rows_physics():
  over = bench.scene_overrides(["ls_iterations=3", "timestep=2e-3", "kp=[1, 2, 3, 4, 5]"])
  assert over == {"ls_iterations": 3, "timestep": 0.002, "kp": (1.0, 2.0, 3.0, 4.0, 5.0)}
  from cassie_mjx.sim import scene
  env, substeps, _ = bench.cassie_env(scene.SceneConfig(ls_iterations=3))
  assert env.mj_model.opt.ls_iterations == 3 and env.sys.opt.ls_iterations == 3 and substeps == 16
  assert bench.cassie_env()[0].mj_model.opt.ls_iterations == scene.SceneConfig().ls_iterations == 6


def test_bench_ball_option_reaches_the_dodge_rows():
  """``--ball kinematic`` gives the dodge and ppo_dodge rows the kinematic
  ball (6 fewer degrees of freedom, the shipped π_H's), the default the free one."""
  tasks, ppo_tasks = bench.task_tables("kinematic")
  assert ppo_tasks["ppo_dodge"][0] is tasks["dodge"] and ppo_tasks["ppo_dodge"][1:] == bench.PPO_TASKS["ppo_dodge"][1:]
  kin = tasks["dodge"]()[0]
  assert kin.layout.kinematic_ball and kin.mj_model.nv == 22  # the shipped π_L's reduced robot, no ball DoFs
  free = bench.task_tables()[0]["dodge"]()[0]
  assert not free.layout.kinematic_ball and free.mj_model.nv == 22 + 6
  assert bench.TASKS["dodge"] is bench.dodge_env  # the module's tables stay as they were


def test_bench_scene_reaches_the_dodge_rows():
  """``--scene`` gives the dodge rows that physics, on which the shipped π_L
  runs (``low_level_physics: own``): here the reduced model at 8 physics
  steps a control period, with
  the kinematic ball of ``--ball``; the shipped π_L's PD gains stay."""
  from cassie_mjx.sim import scene
  sc = scene.SceneConfig(**scene.parse_overrides(["preset=reduced"]))
  env, substeps, dt = bench.task_tables("kinematic")[0]["dodge"](sc)
  assert env.config.low_level_physics == "own" and (substeps, env.mj_model.nv) == (8, 22)
  assert env.layout.kinematic_ball and dt == pytest.approx(1 / 30)
  assert env.config.low_level.core.scene.kp == scene.SceneConfig().kp


def test_bench_program_bytes_counts_arguments_and_temporaries():
  """The bench's per-row memory: XLA's buffer assignment of a compiled
  program, at least its inputs and outputs, and growing with the batch."""
  import jax
  import jax.numpy as jnp

  def f(x):
    return jnp.tanh(x @ x.T).sum(axis=0)

  small = bench.compiled_bytes(jax.jit(f).lower(jnp.ones((64, 32))).compile())
  big = bench.compiled_bytes(jax.jit(f).lower(jnp.ones((512, 32))).compile())
  assert small >= 64 * 32 * 4 + 64 * 4
  assert big >= 512 * 32 * 4 + 512 * 4 and big > 4 * small


def test_dodging_in_c_mujoco_sees_the_same_collisions():
  """The shipped π_L, standing still (never-jump π_H), a ball at 1.5 m
  rolling at 4 m/s: both engines end both episodes on the contact, read
  after every physics step (C MuJoCo's contact list in the C loop)."""
  from cassie_mjx import shipped
  res = sim2sim.run_dodge(shipped.default_low_level(), setup=1, high_level="never", episodes=2, seconds=0.67,
                          overrides=["env.ball_setup.distance=[1.5,1.5]", "env.ball_setup.speed=[4.0,4.0]"])
  for engine in ("mjx", "c_mujoco"):
    assert res[engine] == {"dodge_rate": 0.0, "collision_rate": 1.0, "fall_rate": 0.0}, res
  assert res["same_outcome"] == 1.0


def test_a_pi_high_folder_brings_its_observation_not_its_pi_low():
  """A π_H folder's task.yaml sets the observation (the shipped setup-3
  π_H has the ball-path inputs); π_L is the one given. Both by name."""
  from cassie_mjx import shipped
  assert shipped.get("dodge_setup3").low_level == "low_level_pendulum"
  cfg = sim2sim.dodge_config("low_level_pendulum_fast", 3, "dodge_setup3")
  assert cfg.ball_path_obs and not cfg.fix_vy
  assert cfg.low_level_policy == "low_level_pendulum_fast"  # the given π_L, not the π_H's
  assert not cfg.low_level.randomization.enabled and cfg.low_level.push_prob == 0.0
  assert not sim2sim.dodge_config("low_level_pendulum", 3, "scripted").ball_path_obs


def test_sim2sim_cli_refuses_a_bad_setup(capsys):
  with pytest.raises(SystemExit):
    sim2sim.main(["--setup", "4"])
  assert "--setup must be 1, 2 or 3" in capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [
    (["--scripted-side", "up"], "--scripted-side must be one of away, left, right, preferred"),
    (["--scripted-toward", "1.5"], "--scripted-toward must be in [-1, 1]"),
])
def test_sim2sim_cli_names_a_bad_scripted_option(extra, message, capsys):
  with pytest.raises(SystemExit):
    sim2sim.main(["--setup", "1"] + extra)
  assert message in capsys.readouterr().err


def test_bench_from_json_prints_the_table_and_redraws_the_plot(tmp_path, capsys):
  """``--from-json`` measures nothing: a results file the bench wrote (the
  H200 batch-size sweep; docs/performance.md, "One H200: the training
  configs' batch-size curves") comes back as a Markdown table, one line per row in
  the order measured, and ``--plot`` draws it again with both panels
  (speed, memory); a ``--compile-only`` file has memory alone; several
  files make one table and one figure; a file of another kind is refused
  by name."""
  import json
  from PIL import Image
  docs = run_config.DEFAULT_CONFIG.parent.parent / "docs"
  src = docs / "results" / "performance" / "bench_h200_batch_curve_dodge_setup1_pendulum.json"
  rows = json.loads(src.read_text())["rows"]
  bench.main(["--from-json", str(src), "--plot", str(tmp_path / "sweep.png")])
  lines = capsys.readouterr().out.splitlines()
  table = [l for l in lines if l.startswith("| ") and not l.startswith("| row ")]
  assert len(table) == len(rows) == 30
  for line, r in zip(table, rows):
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[0] == r["env"] and int(cells[1]) == r["envs"]
    assert float(cells[2].replace(",", "")) == pytest.approx(r["env_steps_per_s"], abs=0.5)
    assert float(cells[5].replace(",", "")) == pytest.approx(r["program_bytes"] / 2**20, abs=0.5)
    assert (cells[4] == "") == ("ratio_vs_humanoid" not in r)  # the anchor rows have no ratio
  w, h = Image.open(tmp_path / "sweep.png").size
  assert w > 2 * h  # two panels side by side

  bench.main(["--from-json", str(docs / "results" / "performance" / "bench_cpu_memory_compile_only.json"), "--plot", str(tmp_path / "memory.png")])
  table = [l for l in capsys.readouterr().out.splitlines() if l.startswith("| ") and not l.startswith("| row ")]
  assert table and all(l.split("|")[3].strip() == "" for l in table)  # compiled only: no speed
  w, h = Image.open(tmp_path / "memory.png").size
  assert w < 2 * h  # the memory panel alone

  # Several files, one table and one figure: π_L's curve (run without the
  # anchor) after π_H's; a kind both files have is labelled with its file.
  low = docs / "results" / "performance" / "bench_h200_batch_curve_low_level_pendulum.json"
  low_rows = json.loads(low.read_text())["rows"]
  bench.main(["--from-json", str(src), str(low), "--plot", str(tmp_path / "both.png")])
  lines = capsys.readouterr().out.splitlines()
  assert lines[0].endswith("configs/dodge_setup1_pendulum.yaml + configs/low_level_pendulum.yaml")
  table = [l for l in lines if l.startswith("| ") and not l.startswith("| row ")]
  assert [l.split("|")[1].strip() for l in table] == [r["env"] for r in rows + low_rows]
  assert all(l.split("|")[5].strip() == "" for l in table[len(rows):])  # no anchor in π_L's run: no ratio
  w, h = Image.open(tmp_path / "both.png").size
  assert w > 2 * h  # one figure, both panels
  twin = tmp_path / "again.json"
  twin.write_text(src.read_text())
  merged = bench.merge_results([(str(src), json.loads(src.read_text())), (str(twin), json.loads(twin.read_text()))])
  labels = {r["label"] for r in merged["rows"]}
  assert len(merged["rows"]) == 60 and len(labels) == 10 and "ppo_dodge (again)" in labels
  assert merged["device"] == "gpu:NVIDIA H200"  # one device: named once

  with pytest.raises(SystemExit):
    bench.main(["--from-json", str(docs / "results" / "model" / "model_reductions_timestep_integrator_cpu.json")])
  assert "--from-json " in (err := capsys.readouterr().err) and "model_reductions_timestep_integrator_cpu.json: not a results file" in err


def test_bench_lever_rows_are_the_baseline_s_scene_with_the_lever():
  """``--lever``: its items split at the commas before each ``KEY=``; a
  lever's row runs its baseline row's own scene with the lever's fields
  laid on it. For a dodge ``--config`` that goes through the config as
  ``env.low_level_physics=own`` and π_L's physics fields stated under
  ``env.low_level.core.scene`` (here the reduced model at 8 physics steps
  a control period, as the baseline's, with CG and without the two leg
  pairs); without one, through the row's scene as ``--scene`` gives it."""
  import dataclasses  # pylint: disable=import-outside-toplevel

  import mujoco  # pylint: disable=import-outside-toplevel
  assert bench.parse_lever("stiff: kp=[1, 2, 3, 4, 5], ls_iterations=3") == (
      "stiff", {"kp": (1.0, 2.0, 3.0, 4.0, 5.0), "ls_iterations": 3})
  assert bench.parse_lever("r:preset=reduced")[1]["timestep"] == 1 / 240
  _, (env, substeps, _), _ = bench.config_rows(QUICKSTART)
  lever = {"solver": "cg", "leg_pairs": False}
  sets = bench.lever_settings("dodge", env, lever)
  assert sets[0] == "env.low_level_physics=own" and "env.low_level.core.scene.solver=\"cg\"" in sets
  _, (fast, fast_substeps, _), ppo_row = bench.config_rows(QUICKSTART, sets)
  assert fast.config.low_level_physics == "own" and ppo_row[0] is fast and (fast_substeps, substeps) == (8, 8)
  assert bench.row_scene(fast) == dataclasses.replace(bench.row_scene(env), **lever)
  assert fast.mj_model.opt.solver == mujoco.mjtSolver.mjSOL_CG and fast.mj_model.npair == env.mj_model.npair - 2
  assert fast.mj_model.nv == env.mj_model.nv and fast.mj_model.opt.timestep == env.mj_model.opt.timestep
  tables = bench.task_tables()
  base = bench.task_row("dodge", None, tables)[0]
  sparse = bench.task_row("dodge", dataclasses.replace(bench.row_scene(base), jacobian="sparse"), tables)[0]
  assert sparse.config.low_level_physics == "own" and sparse.mj_model.opt.jacobian == mujoco.mjtJacobian.mjJAC_SPARSE
  assert (sparse.mj_model.nv, sparse.mj_model.npair, sparse.n_substeps) == (base.mj_model.nv, base.mj_model.npair, 8)


def test_bench_times_levers_beside_their_baseline(tmp_path, capsys):
  """Two levers of a ``--config`` row timed in one process beside it (the
  CPU quickstart's dodge row, 2 envs, 2 steps): the rows in the JSON
  labelled ``TASK:NAME``, each with a finite, positive rate and its ratio
  to the baseline, the levers' settings recorded; ``--from-json`` keeps the
  labels. Both levers compile the baseline's program on a CPU (the dense
  Jacobian is what ``auto`` picks below 60 degrees of freedom, Newton the
  default solver), so they share its compilation through the cache."""
  import json  # pylint: disable=import-outside-toplevel
  out = tmp_path / "levers.json"
  res = bench.main(["--config", QUICKSTART, "--tasks", "dodge", "--envs", "2", "--steps", "2", "--repeats", "1",
                    "--no-anchor", "--lever", "dense:jacobian=dense", "--lever", "newton:solver=newton",
                    "--json", str(out)])
  saved = json.loads(out.read_text())
  assert saved["levers"] == {"dense": {"jacobian": "dense"}, "newton": {"solver": "newton"}}
  rows = saved["rows"]
  assert [(r["env"], r.get("lever"), r.get("label")) for r in rows] == [
      ("dodge", None, None), ("dodge", "dense", "dodge:dense"), ("dodge", "newton", "dodge:newton")]
  assert [r["envs"] for r in rows] == [2, 2, 2] and rows == res["rows"]
  for r in rows:
    assert r["finite"] and 0 < r["env_steps_per_s"] < float("inf") and 0 < r["physics_steps_per_s"] < float("inf")
  for r in rows[1:]:
    assert r["ratio_vs_baseline"] == r["env_steps_per_s"] / rows[0]["env_steps_per_s"]
  capsys.readouterr()
  bench.main(["--from-json", str(out)])
  table = capsys.readouterr().out
  assert "| dodge:dense | 2 |" in table and "| dodge:newton | 2 |" in table and "| dodge | 2 |" in table
