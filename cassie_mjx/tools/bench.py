"""Benchmark: Cassie + ball physics in MJX, beside an anchor of similar size.

    python -m cassie_mjx.tools.bench                       # CPU-sized defaults
    python -m cassie_mjx.tools.bench --envs 1024,4096,8192 --steps 100 --json out.json

For each batch size it compiles one jitted rollout (``lax.scan`` over
``--steps`` control steps of the vmapped env ``step``), times the compile,
then times ``--repeats`` runs of it and prints:

* physics steps/s   = envs x steps x substeps / wall time
* sim s / wall s    = envs x steps x control dt / wall time
* env steps/s       = envs x steps / wall time (one step = one 30 Hz control step)

Every env gets its own random action at every step (drawn inside the scan
from a per-step key), so no work can be shared across the batch by ``vmap``.
``--tasks`` adds the full task envs beside the bare physics (``cassie``, the
PD demo task): ``low_level`` (π_L's env: reference, observation, 9 reward
terms) and ``dodge`` (π_H's env: the shipped π_L's MLP runs inside every
step), so the cost of each layer shows.
``ppo_low_level``, ``ppo_dodge`` time whole PPO training epochs
(``cassie_mjx.learning.ppo``: rollout, normaliser, 4 passes of SGD) of those envs
with their configs' networks, laid out as the GPU configs are (one
``--steps``-long unroll of every env per update, 32 minibatches or one per
env if fewer), after a first epoch that compiles; ``compile s`` is the
epoch's compilation alone (``training/compile_s``: ``cassie_mjx.learning.ppo``
compiles it ahead of its first call).
The anchor is Brax's MJX ``humanoid`` (27 DoF, 17 actuators, 5 physics steps
per env step), run the same way in the same process (``ppo_humanoid`` for
the training rows, with π_H's networks); ``ratio`` is Cassie's physics
steps/s over the humanoid's. ``--plot FILE`` draws env steps/s against the
batch size (log-log), one line per row kind.
``MiB`` (``program_bytes`` in the JSON) is the device memory the timed
program needs while it runs, from XLA's buffer assignment of the compiled
rollout or epoch (arguments, outputs, temporaries): the memory a batch size
costs, per row, on any backend. ``peak_bytes_so_far`` is the process's
device peak after each batch size (GPU only; it includes every row before).
``--profile DIR`` traces one more epoch of each PPO row with the JAX
profiler and prints how its device time splits into the rollout's physics
(by MJX stage), π_L's network, the task code, fresh resets, the normaliser
and the SGD passes (``cassie_mjx.tools.profiling``; the trace stays in DIR; per-op
device times exist on a GPU only).
``--compile-only`` compiles the env rows and reports their memory without
running them, for batch sizes this machine could not run in time.
``--compile-threads N`` compiles every row's program (each env row's
rollout; each PPO row's reset envs and epoch) first, N side by side, and
times them one after another only then, so that a sweep over many batch
sizes on a GPU host (16 cores for one GPU) waits for its compilations about
once instead of once per row; no compilation runs beside a timed run. Each
row's ``compile s`` is then its compilation beside the others (longer than
alone), and ``peak_bytes_so_far`` holds every row's envs from the start.
``--scene KEY=VALUE`` changes a physics setting of the ``cassie``,
``low_level`` and ``ppo_low_level`` rows (``cassie_mjx.sim.scene.SceneConfig``,
e.g. ``--scene ls_iterations=3``; recorded under ``scene`` in the JSON), to
time a solver variant whose fidelity ``scripts/solver_variants.py``
measured, or π_L's scene without the ball (``--tasks low_level --scene
with_ball=false``; the ``cassie`` and dodge rows need their ball). Without
``--scene`` the dodge rows run the shipped π_L's physics; with it, that
scene, on which the shipped π_L then runs (``DodgeConfig.low_level_physics:
own``, e.g. the reduced model of π_L's training configs). ``--ball kinematic`` gives the dodge rows the
kinematic ball (``ball.BallConfig.kinematic``: a mocap body at constant
velocity, no degrees of freedom) instead of the free, rolling one.
``--lever NAME:KEY=VALUE[,KEY=VALUE...]`` (repeatable) adds, after each
row of ``--tasks``, that row again with those scene settings
(``SceneConfig`` fields, checked as ``--scene``'s) laid on the row's own
scene, labelled ``TASK:NAME`` (``label`` and ``lever`` in the JSON;
``ratio_vs_baseline``: its env steps/s over its row's at that batch size;
``levers`` records the settings), so that several levers are timed in one
process beside their baseline and the anchor. A dodge row's lever runs its
baseline's π_L physics with the lever (``low_level_physics: own``, as
``--scene`` gives it); with ``--config`` a lever goes through the config:
``env.low_level_physics=own`` and every physics field of π_L's scene stated
under ``env.low_level.core.scene`` (``env.core.scene`` for a low-level
config), the lever's fields in place of their values (:func:`lever_settings`).
``--config FILE`` (with ``--set KEY=VALUE`` edits, as train.py takes them)
builds the rows of the config's task instead: ``dodge`` / ``ppo_dodge`` or
``low_level`` / ``ppo_low_level`` as ``train.py FILE`` would train them (the
scene, the ball, π_L, the task's settings, the networks and the rest of
``ppo``: fresh resets, the observation clip, domain randomisation), only
laid out per batch size as the other PPO rows; ``--tasks`` defaults to those
two rows, and ``--scene``/``--ball`` are refused (edit the config or
``--set``). ``--plot PNG`` draws env steps/s and each program's memory
against the batch size; ``--from-json FILE [FILE ...]`` measures nothing:
it prints ``--json`` results files as one Markdown table (for
``docs/performance.md``) and, with ``--plot``, draws them again as one
figure.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import itertools
import json
import pathlib
import platform
import re
import sys
import time

import jax
import jax.numpy as jnp

from cassie_mjx import cache, compat
from cassie_mjx import config as cfgmod
from cassie_mjx import tasks as registry
from cassie_mjx.learning import config as run_config
from cassie_mjx.learning import run as training_run
from cassie_mjx.sim import ball as ballmod  # ``ball``: dodge_env's argument (--ball)
from cassie_mjx.sim import scene
from cassie_mjx.tasks import base
from cassie_mjx.tasks.dodge import env as dodge
from cassie_mjx.tasks.low_level import env as low_level
from cassie_mjx.tasks.pd_stand import env as pd_stand
from cassie_mjx.tools import profiling


def _rollout_fn(env, n_envs: int, n_steps: int):
  reset = jax.vmap(env.reset)
  step = jax.vmap(env.step)
  act = env.action_size

  def run(key):
    k0, k1 = jax.random.split(key)
    state = reset(jax.random.split(k0, n_envs))

    def body(s, k):
      a = jax.random.uniform(k, (n_envs, act), minval=-1.0, maxval=1.0)
      s = step(s, a)
      return s, None

    state, _ = jax.lax.scan(body, state, jax.random.split(k1, n_steps))
    return state.pipeline_state.qpos

  return run


def _phase(label: str, what: str, seconds: float) -> None:
  """One line on stderr as each phase of a row ends, so that a run cut off
  by a deadline still shows how far each row got (e.g. compiled, not run)."""
  print(f"  [{label}] {what}: {seconds:.1f} s", file=sys.stderr, flush=True)


def _prepare_env(env, n_envs, n_steps, label=""):
  """An env row's rollout, compiled (the row's ``compile_s``)."""
  fn = jax.jit(_rollout_fn(env, n_envs, n_steps))
  t0 = time.perf_counter()
  compiled = fn.lower(jax.random.PRNGKey(0)).compile()
  compile_s = time.perf_counter() - t0
  _phase(label, "compiled", compile_s)
  return compiled, compile_s


def _run_env(prepared, n_envs, n_steps, repeats, substeps, ctrl_dt, compile_only=False, label=""):
  """Times a prepared env row: a warm-up run, then the best of ``repeats``."""
  compiled, compile_s = prepared
  memory = compiled_bytes(compiled)
  if compile_only:
    return {"envs": n_envs, "steps": n_steps, "compile_s": round(compile_s, 2), "program_bytes": memory}
  t0 = time.perf_counter()
  jax.block_until_ready(compiled(jax.random.PRNGKey(0)))  # warm-up (includes the reset)
  _phase(label, "warm-up run", time.perf_counter() - t0)
  walls = []
  for r in range(repeats):
    t0 = time.perf_counter()
    out = compiled(jax.random.PRNGKey(r + 1))
    jax.block_until_ready(out)
    walls.append(time.perf_counter() - t0)
    _phase(label, f"timed run {r + 1}/{repeats}", walls[-1])
  wall = min(walls)
  n = n_envs * n_steps
  return {
      "envs": n_envs, "steps": n_steps, "compile_s": round(compile_s, 2), "wall_s": round(wall, 4),
      "env_steps_per_s": n / wall, "physics_steps_per_s": n * substeps / wall,
      "sim_s_per_wall_s": n * ctrl_dt / wall, "finite": bool(jnp.all(jnp.isfinite(out))),
      "program_bytes": memory,
  }


def prepared_in_order(jobs, prepare, threads: int = 1):
  """Yields ``(job, prepare(job))`` in the order of ``jobs``. With
  ``threads`` > 1 every job is prepared first, that many side by side (XLA
  compiles one program on about one core; a GPU host has cores to spare),
  and only then yielded, so that no compilation (nor the GPU's autotuning)
  runs beside a timed run. A job's error is raised at its turn."""
  if threads <= 1:
    for job in jobs:
      yield job, prepare(job)
    return
  import collections  # pylint: disable=import-outside-toplevel
  import concurrent.futures  # pylint: disable=import-outside-toplevel
  pool = concurrent.futures.ThreadPoolExecutor(threads, thread_name_prefix="bench-compile")
  try:
    futures = collections.deque(pool.submit(prepare, job) for job in jobs)
    concurrent.futures.wait(futures)
  finally:  # after Ctrl-C, the jobs not yet begun are dropped, not compiled
    pool.shutdown(wait=False, cancel_futures=True)
  for job in jobs:  # each prepared program is let go once its row is timed
    yield job, futures.popleft().result()


def compiled_bytes(compiled) -> int | None:
  """Device memory one compiled program needs while it runs, from XLA's
  buffer assignment: arguments + outputs (less buffers they share) +
  temporaries. Exact for that program, on any backend (unlike the
  process-wide peak, which mixes every row run before)."""
  try:
    m = compiled.memory_analysis()
  except Exception:  # pragma: no cover - backend without the analysis
    return None
  if m is None:
    return None
  peak = getattr(m, "peak_memory_in_bytes", 0) or 0
  total = m.argument_size_in_bytes + m.output_size_in_bytes - m.alias_size_in_bytes + m.temp_size_in_bytes
  return int(max(peak, total))


def _peak_memory():
  try:
    stats = jax.local_devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use")
  except Exception:  # pragma: no cover - backend without stats
    return None


def _core(scene_cfg):
  return base.CoreConfig() if scene_cfg is None else base.CoreConfig(scene=scene_cfg)


def cassie_env(scene_cfg=None):
  env = pd_stand.PDStand(pd_stand.PDStandConfig(core=_core(scene_cfg)))
  return env, env.n_substeps, env.dt


def low_level_env(scene_cfg=None):
  env = low_level.LowLevel(low_level.LowLevelConfig(core=_core(scene_cfg)))
  return env, env.n_substeps, env.dt


# The dodge rows' balls (``--ball``): the scene's free ball, or the
# kinematic one (which keeps its speed, so no rolling friction).
BALLS = ("physics", "kinematic")


def dodge_env(scene_cfg=None, ball: str = "physics"):
  # The shipped π_L's physics, or with --scene that scene's
  # (DodgeConfig.low_level_physics: own; the PD gains stay π_L's).
  kb = ballmod.BallConfig()
  if ball == "kinematic":
    kb = ballmod.BallConfig(friction=ballmod.BallConfig().friction[:2] + (0.0,), kinematic=True)
  sc = dataclasses.replace(scene_cfg or scene.SceneConfig(), ball=kb)
  cfg = dodge.DodgeConfig(low_level=low_level.LowLevelConfig(core=base.CoreConfig(scene=sc)),
                          low_level_physics="own" if scene_cfg is not None else "trained")
  env = dodge.Dodge(cfg)
  return env, env.n_substeps, env.dt


def scene_overrides(items, flag: str = "--scene") -> dict:
  """``--scene KEY=VALUE`` items (or a lever's, ``flag`` naming it in
  errors) as SceneConfig fields (:func:`cassie_mjx.sim.scene.parse_overrides`),
  the ball's keys refused: these rows park it. Raises
  ``config.ConfigError`` naming the bad item."""
  for item in items:
    key = item.split("=", 1)[0].strip()
    if "=" in item and key.split(".")[0] in ("ball", "ball_park"):
      raise cfgmod.ConfigError(f"{flag} {key}: the ball is not a setting of these rows (they park it)")
  return scene.parse_overrides(items, flag)


def parse_lever(text: str) -> tuple[str, dict]:
  """``--lever NAME:KEY=VALUE[,KEY=VALUE...]`` as (NAME, {field: value}),
  the items parsed and checked as ``--scene``'s (:func:`scene_overrides`;
  a comma splits items only before the next ``KEY=``, so ``kp=[...]``
  keeps its commas). Raises ``config.ConfigError`` naming the bad part."""
  name, sep, rest = text.partition(":")
  name = name.strip()
  if not sep or not re.fullmatch(r"[A-Za-z0-9_.+-]+", name) or not rest.strip():
    raise cfgmod.ConfigError(f"--lever {text!r}: expected NAME:KEY=VALUE[,KEY=VALUE...] "
                             "(NAME of letters, digits and _ . + -)")
  items = [i.strip() for i in re.split(r",(?=\s*[A-Za-z_][\w.]*\s*=)", rest)]
  return name, scene_overrides(items, flag=f"--lever {name}")


def row_scene(env) -> scene.SceneConfig:
  """The scene a Cassie row's env runs (a dodge env's: π_L's, as resolved)."""
  cfg = env.config
  return (cfg.low_level if isinstance(cfg, dodge.DodgeConfig) else cfg).core.scene


def lever_settings(task: str, env, lever: dict) -> list[str]:
  """``--set`` items that give a ``--config`` row of ``task`` the scene
  ``env`` runs with ``lever``'s fields laid on it: for a dodge config
  ``env.low_level_physics=own`` and every physics field of that scene
  under ``env.low_level.core.scene`` (with ``own``, fields the config does
  not state would fall back to SceneConfig's defaults, the full model, not
  π_L's); for a low-level config the same fields under ``env.core.scene``."""
  sc = dataclasses.replace(row_scene(env), **lever)
  prefix, items = ("env.low_level.core.scene", ["env.low_level_physics=own"]) if task == "dodge" else \
      ("env.core.scene", [])
  keys = [f.name for f in dataclasses.fields(sc) if f.name not in dodge.TASK_SCENE or f.name in lever]
  return items + [f"{prefix}.{k}={json.dumps(getattr(sc, k))}" for k in keys]


TASKS = {"cassie": cassie_env, "low_level": low_level_env, "dodge": dodge_env}
# PPO training rows: (env, hidden sizes of the policy and value networks as
# in configs/low_level_pendulum.yaml and configs/dodge_setup*.yaml)
PPO_TASKS = {"ppo_low_level": (low_level_env, (256, 256, 128), (256, 256, 256)),
             "ppo_dodge": (dodge_env, (128, 128), (256, 256))}
PPO_ANCHOR_HIDDEN = ((128, 128), (256, 256))


def task_tables(ball: str = "physics"):
  """(TASKS, PPO_TASKS) with the dodge rows' ball set (``--ball``)."""
  make = functools.partial(dodge_env, ball=ball)
  return dict(TASKS, dodge=make), dict(PPO_TASKS, ppo_dodge=(make,) + PPO_TASKS["ppo_dodge"][1:])


def task_row(t: str, scene_cfg, tables) -> tuple:
  """Row ``t`` (an env row: env, substeps, ctrl dt; a PPO row: those, the
  networks' hidden sizes and None, None) on ``scene_cfg`` (None: the
  task's own), from ``tables`` (:func:`task_tables`)."""
  task_fns, ppo_fns = tables
  return task_fns[t](scene_cfg) if t in task_fns else ppo_fns[t][0](scene_cfg) + ppo_fns[t][1:] + (None, None)


def config_rows(path, overrides=()) -> tuple[str, tuple, tuple]:
  """``--config``: (task, env row, PPO row) of a train.py config, built as
  train.py builds them (``run_config.resolve``, the task's env class); the
  PPO row carries the config's ``ppo`` settings and its env config (for the
  domain randomisation). Raises ``config.ConfigError`` naming a bad key."""
  cfg, env_cfg = run_config.resolve(cfgmod.apply_overrides(cfgmod.load_yaml(path), list(overrides)))
  env = registry.get(cfg.task)[0](env_cfg)
  row = (env, env.n_substeps, env.dt)
  return cfg.task, row, row + (tuple(cfg.ppo.policy_hidden), tuple(cfg.ppo.value_hidden), cfg.ppo, env_cfg)


def _prepare_ppo(env, n_envs, n_steps, hidden, label="", base_ppo=None, env_cfg=None):
  """A PPO row's trainer, its envs reset and its epoch compiled (the row's
  ``compile_s``, ``training/compile_s``). ``base_ppo``, ``env_cfg``
  (``--config``): that config's ppo settings and domain randomisation,
  resized to the row's layout."""
  mb = min(32, n_envs)
  while n_envs % mb:
    mb -= 1
  layout = dict(num_timesteps=n_envs * n_steps, num_envs=n_envs, num_evals=2, batch_size=n_envs // mb,
                num_minibatches=mb, unroll_length=n_steps, policy_hidden=hidden[0], value_hidden=hidden[1],
                run_evals=False)
  if base_ppo is None:
    p = run_config.PPOConfig(num_updates_per_batch=4, episode_length=1000, obs_clip=5.0, **layout)
  else:
    p = dataclasses.replace(base_ppo, num_eval_envs=min(base_ppo.num_eval_envs, n_envs), **layout)
  trainer = training_run.make_trainer(env, env_cfg, p)  # env_cfg None: no domain randomisation
  t0 = time.perf_counter()
  state = trainer.init()
  jax.block_until_ready(state)
  _phase(label, "envs reset", time.perf_counter() - t0)
  _phase(label, "epoch compiled", trainer.compile_epoch(state))
  return trainer, state, mb


def _run_ppo(prepared, n_envs, n_steps, repeats, substeps, ctrl_dt, label="", profile_dir=None):
  """Times a prepared PPO row: a first epoch, then the best of ``repeats``.
  ``profile_dir``: one more epoch under the JAX profiler, its trace there
  and its parts in the row (``cassie_mjx.tools.profiling``)."""
  trainer, state, mb = prepared
  t0 = time.perf_counter()
  state, first = trainer.epoch(state)  # runs once (its metrics carry training/compile_s)
  _phase(label, "first epoch", time.perf_counter() - t0)
  walls = []
  for r in range(repeats):
    t0 = time.perf_counter()
    state, metrics = trainer.epoch(state)
    walls.append(time.perf_counter() - t0)
    _phase(label, f"timed epoch {r + 1}/{repeats}", walls[-1])
  wall = min(walls)
  n = trainer.steps_per_epoch
  memory = compiled_bytes(trainer.epoch_program)
  row = {
      "envs": n_envs, "steps": n_steps, "compile_s": round(first["training/compile_s"], 2), "wall_s": round(wall, 4),
      "env_steps_per_s": n / wall, "physics_steps_per_s": n * substeps / wall,
      "sim_s_per_wall_s": n * ctrl_dt / wall,
      "finite": bool(all(map(lambda v: v == v, metrics.values()))),
      "minibatches": mb, "updates_per_batch": trainer.p.num_updates_per_batch, "program_bytes": memory,
  }
  if profile_dir is not None:  # one more epoch (it consumes the state, which nothing needs after it)
    row["profile"] = profiling.profile(lambda: trainer.epoch(state)[0], profile_dir, trainer.epoch_program.as_text())
    print(profiling.format_summary(row["profile"]), flush=True)
  return row


def plot(results: dict, out: str) -> None:
  """env steps/s against the batch size, one line per row kind, and beside
  it each program's device memory (``program_bytes``); either panel only
  where the rows have its figure."""
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  panels = [(key, scale, label) for key, scale, label in (
      ("env_steps_per_s", 1.0, "env steps / s"),
      ("program_bytes", 2.0 ** -20, "device memory of the timed program (MiB)"))
            if any(r.get(key) for r in results["rows"])]  # --compile-only rows: memory alone
  if not panels:
    raise ValueError("the results hold neither env steps/s nor program memory to plot")
  fig, axes = plt.subplots(1, len(panels), figsize=(6.4 if len(panels) == 1 else 11.8, 4.2), squeeze=False)
  for ax, (key, scale, label) in zip(axes[0], panels):
    for k in sorted({_label(r) for r in results["rows"]}):
      rows = sorted((r for r in results["rows"] if _label(r) == k and r.get(key)), key=lambda r: r["envs"])
      if rows:
        ax.plot([r["envs"] for r in rows], [r[key] * scale for r in rows], "o-" if "humanoid" not in k else "s--",
                label=k)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("envs (batch size)")
    ax.set_ylabel(label)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
  fig.suptitle(_title(results))
  fig.tight_layout()
  fig.savefig(out, dpi=120)
  plt.close(fig)


def markdown_table(results: dict) -> str:
  """A results file's timed rows as a Markdown table (``--from-json``), in
  the order they were measured; a ``--compile-only`` row leaves its speed
  cells empty, an anchor row its ratio."""
  def cell(value, spec):
    return "" if value is None else format(value, spec)

  lines = ["| row | envs | env steps/s | physics steps/s | ratio | MiB | compile s |",
           "|---|---:|---:|---:|---:|---:|---:|"]
  for r in results["rows"]:
    mem = r.get("program_bytes")
    cells = [_label(r), f"{r['envs']}", cell(r.get("env_steps_per_s"), ",.0f"),
             cell(r.get("physics_steps_per_s"), ",.0f"), cell(r.get("ratio_vs_humanoid"), ".2f"),
             cell(None if mem is None else mem / 2**20, ",.0f"), cell(r["compile_s"], ".1f")]
    lines.append("| " + " | ".join(cells) + " |")
  return "\n".join(lines)


def _label(row: dict) -> str:
  """A row's name in a table or a plot's legend: its kind (a lever's row:
  ``TASK:NAME``), and where files were merged (:func:`merge_results`) and
  two of them have that kind, the file it came from."""
  return row.get("label", row["env"])


def _title(results: dict) -> str:
  """What a results file was measured on: the device, jax and the config."""
  return f"{results.get('device', '?')}, jax {results.get('jax', '?')}" + (
      f", {results['config']}" if results.get("config") else "")


def merge_results(files: list[tuple[str, dict]]) -> dict:
  """Several results files as one (``--from-json A B ...``): their rows in
  file order, for one table and one plot of, say, two configs' curves
  beside the anchor that one of them ran. A row kind that more than one file
  has is labelled with its file's name, so its lines stay apart. Nothing is
  recomputed: a ratio stays the one measured in its own process, and rows
  of a file run without the anchor keep none. The device, jax and config
  of the whole are each file's distinct values joined with ' + '."""
  if len(files) == 1:
    return files[0][1]
  def joined(key):
    values = list(dict.fromkeys(str(r[key]) for _, r in files if r.get(key)))
    return " + ".join(values) if values else None
  owners: dict[str, set] = {}  # row kind (a lever's row: its label) -> the files (by position) that have it
  for i, (_, res) in enumerate(files):
    for r in res["rows"]:
      owners.setdefault(_label(r), set()).add(i)
  rows = []
  for path, res in files:
    stem = pathlib.Path(path).stem
    rows += [dict(r, label=f"{_label(r)} ({stem})") if len(owners[_label(r)]) > 1 else dict(r) for r in res["rows"]]
  return {"device": joined("device"), "jax": joined("jax"), "config": joined("config"), "rows": rows}


def from_json(paths: list[str], plot_to: str | None) -> dict:
  """``--from-json FILE [FILE ...]``: results files printed as one Markdown
  table (several: :func:`merge_results`) and, with ``--plot``, drawn again
  as one figure; nothing is measured."""
  files = []
  for path in paths:
    try:
      with open(path) as f:
        results = json.load(f)
      rows = results["rows"]
      if not isinstance(rows, list) or any("env" not in r or "envs" not in r for r in rows):
        raise KeyError("rows")
    except (OSError, ValueError, KeyError, TypeError) as e:
      raise ValueError(f"--from-json {path}: not a results file of this bench ({type(e).__name__}: {e})") from None
    files.append((path, results))
  results = merge_results(files)
  print(_title(results))
  print(markdown_table(results))
  if plot_to:
    plot(results, plot_to)
    print(f"wrote {plot_to}")
  return results


def humanoid_env():
  from brax import envs
  env = envs.get_environment("humanoid", backend="mjx")
  return env, env._n_frames, float(env.dt)  # pylint: disable=protected-access


def device_name() -> str:
  """The first device as every measurement file names it, e.g. ``gpu:NVIDIA H100 80GB HBM3``."""
  dev = jax.devices()[0]
  return f"{dev.platform}:{getattr(dev, 'device_kind', '')}"


def _results_head(args, overrides, levers) -> dict:
  """What a results file records about its run, before its rows."""
  return {"device": device_name(), "jax": jax.__version__, "scene": overrides, "levers": levers, "ball": args.ball,
          "config": args.config, "config_set": list(args.overrides), "compile_threads": args.compile_threads}


def _named(r: dict, key: str) -> dict:
  """A row's result named by its key: ``env`` the task, and for a lever's
  row (key ``TASK:NAME``) ``lever`` NAME and ``label`` the key."""
  task, _, lever = key.partition(":")
  r["env"] = task
  if lever:
    r.update(lever=lever, label=key)
  return r


def _memory_only(args, sizes, envs, overrides, levers) -> dict:
  """``--compile-only``: each env row's compile time and program memory."""
  results = dict(_results_head(args, overrides, levers), compile_only=True, rows=[])
  width = max([13, *map(len, envs)])
  print(f"device {results['device']}  jax {jax.__version__}  (compile only: memory, no timing)", flush=True)
  print(f"{'env':{width}s} {'envs':>6s} {'compile s':>9s} {'MiB':>8s} {'KiB/env':>8s}")
  jobs = [(n, name) for n in sizes for name in envs]
  prepare = lambda job: _prepare_env(envs[job[1]][0], job[0], args.steps, label=f"{job[1]} {job[0]}")  # noqa: E731
  for (n, name), prepared in prepared_in_order(jobs, prepare, args.compile_threads):
    _, substeps, dt = envs[name]
    r = _run_env(prepared, n, args.steps, 1, substeps, dt, compile_only=True)
    _named(r, name).update(substeps=substeps, ctrl_dt=dt)
    b = r["program_bytes"]
    print(f"{name:{width}s} {n:6d} {r['compile_s']:9.1f} {'' if b is None else f'{b / 2**20:8.0f}':>8s} "
          f"{'' if b is None else f'{b / 2**10 / n:8.1f}':>8s}", flush=True)
    results["rows"].append(r)
  if args.json:
    with open(args.json, "w") as f:
      json.dump(results, f, indent=2)
    print(f"wrote {args.json}")
  return results


def main(argv=None) -> dict:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--envs", default="1,8,32", help="comma-separated batch sizes")
  p.add_argument("--steps", type=int, default=10, help="control steps per timed rollout")
  p.add_argument("--repeats", type=int, default=2)
  p.add_argument("--tasks", default=None,
                 help=f"comma-separated, of {', '.join(list(TASKS) + list(PPO_TASKS))} (default: cassie; with "
                      "--config, its task's env and PPO rows)")
  p.add_argument("--no-anchor", action="store_true", help="skip the Brax humanoid anchor")
  p.add_argument("--json", default=None, help="write the results here")
  p.add_argument("--plot", default=None, help="draw env steps/s against the batch size into this PNG")
  p.add_argument("--scene", action="append", default=[], metavar="KEY=VALUE",
                 help="a physics setting of the Cassie rows (cassie_mjx.sim.scene.SceneConfig), e.g. --scene "
                      "ls_iterations=3 (repeatable; the anchor is unchanged; the dodge rows then run the "
                      "shipped π_L on that physics)")
  p.add_argument("--lever", action="append", default=[], metavar="NAME:KEY=VALUE[,KEY=VALUE...]",
                 help="more rows of the same --tasks with these scene settings laid on each row's own scene, "
                      "labelled TASK:NAME (repeatable), e.g. --lever cg:solver=cg; with --config through "
                      "the config (a dodge config's π_L physics as env.low_level_physics=own)")
  p.add_argument("--ball", choices=BALLS, default="physics",
                 help="the dodge rows' ball: the free one that rolls or the kinematic one (the shipped π_H's)")
  p.add_argument("--config", default=None, metavar="FILE",
                 help="rows of a train.py config's task (its env and ppo settings) instead of the defaults")
  p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                 help="with --config: override a config value, as train.py --set (repeatable)")
  p.add_argument("--profile", default=None, metavar="DIR",
                 help="PPO rows: trace one more epoch with the JAX profiler into DIR/<row>_<envs> and print "
                      "where its device time goes (cassie_mjx.tools.profiling; per-op times on a GPU only)")
  p.add_argument("--compile-threads", type=int, default=1, metavar="N",
                 help="compile every row's program first, N side by side, then time them one after another "
                      "(a sweep of many sizes on a GPU host; compile s is then each one's time beside the others)")
  p.add_argument("--from-json", nargs="+", default=None, metavar="FILE",
                 help="measure nothing: print results files (--json) as one Markdown table, and redraw them as "
                      "one figure with --plot (a row kind two files share is labelled with its file's name)")
  p.add_argument("--compile-only", action="store_true",
                 help="env rows: compile and report the program's memory, run nothing (sizes beyond this machine)")
  args = p.parse_args(argv)
  if args.from_json:
    try:
      return from_json(args.from_json, args.plot)
    except ValueError as e:
      p.error(str(e))
  try:
    sizes = [int(s) for s in args.envs.split(",") if s]
  except ValueError:
    p.error(f"--envs must be comma-separated integers, got {args.envs!r}")
  if not sizes or min(sizes) < 1:
    p.error(f"--envs needs batch sizes >= 1, got {args.envs!r}")
  if args.steps < 1 or args.repeats < 1:
    p.error("--steps and --repeats must be >= 1")
  if args.compile_threads < 1:
    p.error(f"--compile-threads must be >= 1, got {args.compile_threads}")
  config_task = None
  if args.overrides and not args.config:
    p.error("--set edits a --config; without one the rows have no config to edit (use --scene)")
  if args.config:
    if args.scene or args.ball != "physics":
      p.error("--config sets the rows' scene and ball; edit the config or use --set instead of --scene/--ball")
    try:
      config_task, config_env, config_ppo = config_rows(args.config, args.overrides)
    except (cfgmod.ConfigError, ValueError, OSError) as e:
      p.error(f"--config {args.config}: {e}")
    if config_task not in TASKS:
      p.error(f"--config {args.config}: task {config_task!r} has no bench rows (of {', '.join(TASKS)})")
  if args.tasks is None:
    args.tasks = f"{config_task},ppo_{config_task}" if config_task else "cassie"
  tasks = [t for t in args.tasks.split(",") if t]
  if config_task is not None:
    other = [t for t in tasks if t in ("low_level", "dodge", "ppo_low_level", "ppo_dodge")
             and t not in (config_task, f"ppo_{config_task}")]
    if other:
      p.error(f"--tasks {','.join(other)}: --config {args.config} is a {config_task} config "
              f"(its rows: {config_task}, ppo_{config_task})")
  bad = [t for t in tasks if t not in TASKS and t not in PPO_TASKS]
  if bad or not tasks:
    p.error(f"--tasks: unknown {bad or tasks}; choose from {', '.join(list(TASKS) + list(PPO_TASKS))}")
  if args.compile_only and any(t in PPO_TASKS for t in tasks):
    p.error("--compile-only covers the env rows only (of " + ", ".join(TASKS) + ")")
  try:
    overrides = scene_overrides(args.scene)
  except ValueError as e:
    p.error(str(e))
  levers = {}
  for text in args.lever:
    try:
      name, settings = parse_lever(text)
    except ValueError as e:
      p.error(str(e))
    if name in levers:
      p.error(f"--lever {name}: named twice")
    levers[name] = settings
  for flag, settings in [("--scene", overrides)] + [(f"--lever {n}", v) for n, v in levers.items()]:
    if settings.get("with_ball") is False and [t for t in tasks if t in ("cassie", "dodge", "ppo_dodge")]:
      p.error(f"{flag} with_ball=false: the cassie and dodge rows roll the ball at Cassie; "
              "time a ball-free scene with --tasks low_level or ppo_low_level")
  if args.ball != "physics" and not [t for t in tasks if "dodge" in t]:
    p.error(f"--ball {args.ball} applies to the dodge and ppo_dodge rows; --tasks has neither")
  scene_cfg = None
  if overrides:
    scene_cfg = scene.SceneConfig(**overrides)
  tables = task_tables(args.ball)
  envs = {t: config_env if t == config_task else task_row(t, scene_cfg, tables) for t in tasks if t in tables[0]}
  trainers = {t: config_ppo if t == f"ppo_{config_task}" else task_row(t, scene_cfg, tables)
              for t in tasks if t in tables[1]}
  config_levers = {}  # lever -> (env row, PPO row) of the config with its settings

  def lever_row(t, row, name):
    """Row ``t`` (``row`` its baseline) with lever ``name``'s settings."""
    if config_task is not None and t in (config_task, f"ppo_{config_task}"):
      if name not in config_levers:
        try:
          config_levers[name] = config_rows(args.config, list(args.overrides) + lever_settings(
              config_task, row[0], levers[name]))[1:]
        except (cfgmod.ConfigError, ValueError, OSError) as e:
          p.error(f"--lever {name}: {e}")
      return config_levers[name][t != config_task]
    try:
      return task_row(t, dataclasses.replace(row_scene(row[0]), **levers[name]), tables)
    except ValueError as e:
      p.error(f"--lever {name}: {e}")

  def with_levers(rows):
    """``rows`` with each one's lever rows after it, keyed ``TASK:NAME``."""
    out = {}
    for t, row in rows.items():
      out[t] = row
      out.update((f"{t}:{n}", lever_row(t, row, n)) for n in levers)
    return out

  envs, trainers = with_levers(envs), with_levers(trainers)
  if args.compile_only:
    return _memory_only(args, sizes, envs, overrides, levers)

  device = device_name()
  print(f"device {device}  jax {jax.__version__}  python {platform.python_version()}", flush=True)
  if not args.no_anchor:
    if envs:
      envs["humanoid"] = humanoid_env()
    if trainers:
      trainers["ppo_humanoid"] = humanoid_env() + PPO_ANCHOR_HIDDEN + (None, None)
  results = dict(_results_head(args, overrides, levers), rows=[])
  width = max([13, *map(len, list(envs) + list(trainers))])
  header = (f"{'env':{width}s} {'envs':>6s} {'compile s':>9s} {'physics st/s':>13s} {'sim s/wall s':>12s} "
            f"{'env st/s':>10s} {'ratio':>6s} {'MiB':>8s}" + (f" {'vs base':>7s}" if levers else ""))

  def prepare(job):
    n, name = job
    if name in envs:
      return _prepare_env(envs[name][0], n, args.steps, label=f"{name} {n}")
    env, _, _, pol, val, base_ppo, env_cfg = trainers[name]
    return _prepare_ppo(env, n, args.steps, (pol, val), label=f"{name} {n}", base_ppo=base_ppo, env_cfg=env_cfg)

  def run(job, prepared):
    n, name = job
    if name in envs:
      _, substeps, dt = envs[name]
      r = _run_env(prepared, n, args.steps, args.repeats, substeps, dt, label=f"{name} {n}")
      _named(r, name).update(substeps=substeps, ctrl_dt=dt)
    else:
      _, substeps, dt, pol, val, _, _ = trainers[name]
      r = _run_ppo(prepared, n, args.steps, args.repeats, substeps, dt, label=f"{name} {n}",
                   profile_dir=None if args.profile is None else f"{args.profile}/{name.replace(':', '-')}_{n}")
      _named(r, name).update(substeps=substeps, ctrl_dt=dt, policy_hidden=list(pol), value_hidden=list(val))
    return r

  jobs = [(n, name) for n in sizes for name in list(envs) + list(trainers)]
  if args.compile_threads > 1:
    print(f"compiling {len(jobs)} programs, {args.compile_threads} side by side, before any is timed "
          "(compile s: each beside the others)", flush=True)
  print(header)
  timed = prepared_in_order(jobs, prepare, args.compile_threads)
  for n, of_size in itertools.groupby(timed, key=lambda item: item[0][0]):
    # each prepared program (its envs too) is let go once its row is timed
    row = {job[1]: run(job, prepared) for job, prepared in of_size}
    for r in row.values():
      if r["env"] not in tasks:
        continue  # an anchor row
      anchor = row.get("ppo_humanoid" if r["env"] in PPO_TASKS else "humanoid")
      if anchor is not None:
        r["ratio_vs_humanoid"] = r["physics_steps_per_s"] / anchor["physics_steps_per_s"]
      if "lever" in r:  # against its baseline row, timed in this process at this batch size
        r["ratio_vs_baseline"] = r["env_steps_per_s"] / row[r["env"]]["env_steps_per_s"]
    peak = _peak_memory()
    for name, r in row.items():
      r["peak_bytes_so_far"] = peak  # the process-wide device peak after this batch size
      ratio, base = r.get("ratio_vs_humanoid"), r.get("ratio_vs_baseline")
      mib = r.get("program_bytes")
      print(f"{name:{width}s} {n:6d} {r['compile_s']:9.1f} {r['physics_steps_per_s']:13.0f} "
            f"{r['sim_s_per_wall_s']:12.2f} {r['env_steps_per_s']:10.0f} "
            f"{'' if ratio is None else f'{ratio:6.2f}':>6s} {'' if mib is None else f'{mib / 2**20:8.0f}':>8s}"
            + (f" {'' if base is None else f'{base:7.3f}':>7s}" if levers else ""), flush=True)
      results["rows"].append(r)
    if args.json:  # after every batch size, so a cut-off run keeps its rows
      with open(args.json, "w") as f:
        json.dump(results, f, indent=2)
  results["peak_bytes_in_use"] = _peak_memory()
  if results["peak_bytes_in_use"]:
    print(f"peak device memory: {results['peak_bytes_in_use'] / 2**20:.0f} MiB")
  if args.json:
    with open(args.json, "w") as f:
      json.dump(results, f, indent=2)
    print(f"wrote {args.json}")
  if args.plot:
    plot(results, args.plot)
    print(f"wrote {args.plot}")
  return results


if __name__ == "__main__":
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  cache.disable()  # the compile columns are cold compilations (cassie_mjx/cache.py)
  main(sys.argv[1:])
