"""Sim-to-sim: the same policy, commands and seeds in MJX and in C MuJoCo.

    python -m cassie_mjx.tools.sim2sim [POLICY] [--episodes 32] [--seconds 10]

A policy trained in MJX may exploit MJX's solver; C MuJoCo (``mujoco.MjData``,
the same compiled ``MjModel``, the same physics steps per 30 Hz control step:
π_L's own, from its folder's ``task.yaml``) is the reference it should
transfer to. The task logic (commands, latch,
reference, observation, reward, termination) is the env's own jitted code
(:meth:`LowLevel.plan_step` / :meth:`LowLevel.complete_step`); only the
physics of each control period differs: ``mjx.step`` against
``mujoco.mj_step``, as many times each (the C state is handed back to the task code through
``mjx.put_data``).

The report: for each engine, the share of episodes that stand for the whole
time, the mean time to a fall, and the pelvis-position gap between the two
after 1 s (or at the end of shorter runs), over the episodes standing in both. Domain randomisation is off in both (C MuJoCo runs the nominal
model).

    python -m cassie_mjx.tools.sim2sim [POLICY] --setup N [--high-level PI_H|scripted]

does the same for the dodging task (:func:`run_dodge`): π_L and π_H (a
policy folder, or the scripted baseline of :mod:`cassie_mjx.tasks.dodge.evaluate`)
in :meth:`Dodge.plan_step` / :meth:`Dodge.complete_step`, the ball contact
watched after every physics step in both engines, the same balls (drawn
from setup N's ranges) and seeds; it reports the dodge, collision and fall
rates per engine and the share of episodes whose outcome agrees.
"""

from __future__ import annotations

import argparse
import json
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from cassie_mjx import cache, compat, shipped
from cassie_mjx import policy as policy_io
from cassie_mjx.sim import ball, randomize
from cassie_mjx.tasks.dodge import env as dodge
from cassie_mjx.tasks.dodge import evaluate as eval_dodge
from cassie_mjx.tasks.low_level import env as low_level


def _env(policy_dir=None):
  """π_L's env: the defaults with what its actions mean (``MEANING_KEYS``:
  reference, physics) from its folder's ``task.yaml``, as
  ``eval_low_level`` builds it; domain randomisation and pushes off."""
  import dataclasses  # pylint: disable=import-outside-toplevel
  cfg = low_level.LowLevelConfig(randomization=randomize.DomainRandomization(enabled=False), push_prob=0.0)
  trained = low_level.trained_config(policy_dir) if policy_dir is not None else None
  if trained is not None:
    cfg = dataclasses.replace(cfg, **{k: getattr(trained, k) for k in low_level.MEANING_KEYS})
  return low_level.LowLevel(cfg)


def _c_data(m: mujoco.MjModel, data) -> mujoco.MjData:
  """C MuJoCo data at the state of an mjx.Data (an env's reset)."""
  d = mujoco.MjData(m)
  d.qpos[:] = np.asarray(data.qpos)
  d.qvel[:] = np.asarray(data.qvel)
  d.ctrl[:] = np.asarray(data.ctrl)
  d.mocap_pos[:] = np.asarray(data.mocap_pos)  # a kinematic ball (ball.BallConfig.kinematic)
  d.mocap_quat[:] = np.asarray(data.mocap_quat)
  d.userdata[:] = np.asarray(data.userdata)
  mujoco.mj_forward(m, d)
  return d


def _c_period(env, d: mujoco.MjData, plan: dict, watch=None, m: mujoco.MjModel | None = None) -> bool:
  """One control period in C MuJoCo, as :meth:`CassieEnv.physics_step_watching`
  runs it in MJX: ``plan``'s PD targets (clipped to the ranges) and push
  held for ``n_substeps`` calls of ``mj_step``; returns whether
  ``watch(d)`` held after any of them. ``m``: the model (default
  ``env.mj_model``; an episode's own object size: ``Dodge.episode_model``)."""
  m = env.mj_model if m is None else m
  d.ctrl[:] = np.clip(np.asarray(plan["targets"]), m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])
  d.xfrc_applied[:] = 0.0
  d.xfrc_applied[env._pelvis_body] = np.asarray(plan["push"])  # pylint: disable=protected-access
  seen = False
  for _ in range(env.n_substeps):
    mujoco.mj_step(m, d)
    ball.roll_ball(env.layout, d, m.opt.timestep)
    seen = seen or (watch is not None and bool(watch(d)))
  return seen


def run(policy_dir, episodes: int = 32, seconds: float = 10.0, seed: int = 0) -> dict:
  """Stands for ``seconds`` in both engines, on π_L's own physics; returns
  per-engine figures."""
  env = _env(policy_dir)
  act = policy_io.load_frozen(policy_dir, observation_size=env.observation_size)
  T = int(round(seconds / env.dt))
  keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
  no_jump, zero_v = jnp.array(False), jnp.zeros(2)

  # MJX: the env's own step, batched.
  def mjx_episode(key):
    s = env.reset_standing(key)

    def body(s, _):
      s2 = env.command_step(s, act(s.obs), no_jump, zero_v)
      return s2, (s2.done, s2.pipeline_state.qpos[0:3])

    _, (done, pos) = jax.lax.scan(body, s, None, length=T)
    return done, pos

  done_m, pos_m = jax.jit(jax.vmap(mjx_episode))(keys)

  # C MuJoCo: the same task code around mujoco.mj_step.
  reset = jax.jit(env.reset_standing)
  plan = jax.jit(lambda s: env.plan_step(s, act(s.obs), no_jump, zero_v))
  complete = jax.jit(env.complete_step)
  m = env.mj_model
  done_c = np.zeros((episodes, T))
  pos_c = np.zeros((episodes, T, 3))
  for i in range(episodes):
    s = reset(keys[i])
    d = _c_data(m, s.pipeline_state)
    for t in range(T):
      p = plan(s)
      _c_period(env, d, p)
      s = complete(s, p, mjx.put_data(m, d))
      done_c[i, t] = float(s.done)
      pos_c[i, t] = d.qpos[0:3]
      if s.done:
        done_c[i, t:] = 1.0
        pos_c[i, t:] = d.qpos[0:3]
        break
  done_m, pos_m = np.asarray(done_m), np.asarray(pos_m)

  def figures(done):
    fell = done.max(1) > 0
    t_fall = np.where(fell, done.argmax(1) + 1, T) * env.dt
    return {"stand_success": float((~fell).mean()), "mean_time_to_fall_s": float(t_fall.mean())}

  one_s = min(int(round(1.0 / env.dt)), T) - 1
  both_up = (done_m[:, one_s] == 0) & (done_c[:, one_s] == 0)
  gap = np.linalg.norm(pos_m[:, one_s] - pos_c[:, one_s], axis=-1)
  return {"policy": str(policy_dir), "episodes": episodes, "seconds": seconds, "seed": seed,
          "device": str(jax.devices()[0]), "mjx": figures(done_m), "c_mujoco": figures(done_c),
          "pelvis_gap_m": {"at_s": (one_s + 1) * env.dt, "episodes": int(both_up.sum()),
                           "mean": float(gap[both_up].mean()) if both_up.any() else float("nan"),
                           "max": float(gap[both_up].max()) if both_up.any() else float("nan")}}


def _outcomes(dodged, hit, fell) -> dict:
  return {"dodge_rate": float(np.mean(dodged)), "collision_rate": float(np.mean(hit)),
          "fall_rate": float(np.mean(fell))}


def dodge_config(policy_dir, setup: int, high_level: str = "scripted", overrides=(), config=None) -> dodge.DodgeConfig:
  """Setup ``setup``'s config (or ``config``'s, a dodging config: the
  cylinder's, say) for :func:`run_dodge`: π_L ``policy_dir``, a π_H
  folder's observation settings from its ``task.yaml``, no domain
  randomisation or pushes, the evaluation's protocol (episodes run on
  after a pass, as in eval.py), then ``overrides``."""
  own = [] if high_level in ("scripted", "never") else [
      o for o in eval_dodge.trained_with_overrides(high_level) if not o.startswith("env.low_level_policy=")]
  cfg = eval_dodge.setup_config(setup, [*own, f"env.low_level_policy={policy_dir}",
                                        "env.low_level.randomization.enabled=false",
                                        "env.low_level.push_prob=0.0", *overrides], config=config)
  return eval_dodge.report_protocol(cfg)


def run_dodge(policy_dir, setup: int = 1, high_level: str = "scripted", episodes: int = 32,
              seconds: float = 6.7, seed: int = 0, overrides=(), scripted_side: str = "away",
              scripted_toward: float = 0.0, config=None) -> dict:
  """The dodging task in both engines (module docstring). ``high_level``: a
  π_H folder, ``scripted`` or ``never`` (the evaluation's baselines), on
  :func:`dodge_config`; ``seconds``: 6.7 s (200 control steps) lets a setup-1 ball
  arrive from 10 m; ``overrides``: ``--set``-style edits of the setup's run
  config; ``scripted_side``, ``scripted_toward``: the scripted π_H's side
  rule in setup 3 and its hop toward the ball (``eval_dodge.scripted_policy``)."""
  eval_dodge.check_scripted(scripted_side, toward=scripted_toward,
                            names={"side": "--scripted-side", "toward": "--scripted-toward"})
  env = dodge.Dodge(dodge_config(policy_dir, setup, high_level, overrides, config))
  if high_level == "scripted":
    act = eval_dodge.scripted_policy(env, side=scripted_side, toward=scripted_toward)
  elif high_level == "never":
    act = eval_dodge.never_policy(env)
  else:
    act = policy_io.load_frozen(high_level, observation_size=env.observation_size)
  T = int(round(seconds / env.dt))
  keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
  balls = jax.vmap(env.sample_ball)(jax.random.split(jax.random.PRNGKey(seed + 1), episodes))
  reset = jax.jit(env.reset_to)

  def summary(dodged, hit, fell):
    return np.asarray(dodged) > 0, np.asarray(hit) > 0, np.asarray(fell) > 0

  # MJX: the env's own step, batched; an episode stops counting at its end.
  def mjx_episode(key, *start):
    s = env.reset_to(key, *start)

    def body(carry, _):
      s, over = carry
      s2 = env.step(s, act(s.obs))
      m = {k: s2.metrics[k] * (1.0 - over) for k in ("dodged", "collision", "fall")}
      return (s2, jnp.maximum(over, s2.done)), m

    _, m = jax.lax.scan(body, (s, jnp.zeros(())), None, length=T)
    return m["dodged"].max(), m["collision"].max(), m["fall"].max()

  mjx_out = summary(*jax.jit(jax.vmap(mjx_episode))(keys, *balls))

  # C MuJoCo: the same task code around mujoco.mj_step, contact read after every step.
  plan = jax.jit(lambda s: env.plan_step(s, act(s.obs)))
  complete = jax.jit(env.complete_step)
  c_out = np.zeros((3, episodes), bool)
  for i in range(episodes):
    s = reset(keys[i], *(b[i] for b in balls))
    m = env.episode_model(balls[3][i], balls[4][i])  # the episode's object size (a cylinder's)
    d = _c_data(m, s.pipeline_state)
    for _ in range(T):
      p = plan(s)
      if env.config.adversary.active:  # the plan's steered ball (Dodge.plan_step): its velocity is userdata
        d.userdata[ball.USERDATA_VEL] = np.asarray(ball.ball_vel(env.layout, p["physics"]))
      hit = _c_period(env, d, p["ll"], watch=env.ball_touch, m=m)
      s = complete(s, p, mjx.put_data(m, d), jnp.asarray(hit))
      for k, name in enumerate(("dodged", "collision", "fall")):
        c_out[k, i] |= float(s.metrics[name]) > 0
      if s.done:
        break
  agree = np.mean(np.all(np.stack(mjx_out) == c_out, axis=0))
  return {"low_level_policy": policy_io.portable_name(policy_dir), "high_level": str(high_level), "setup": setup,
          "config": None if config is None else str(config),
          "scripted_side": scripted_side if high_level == "scripted" else None,
          "scripted_toward": scripted_toward if high_level == "scripted" else None,
          "episodes": episodes, "seconds": T * env.dt, "seed": seed, "device": str(jax.devices()[0]),
          "mjx": _outcomes(*mjx_out), "c_mujoco": _outcomes(*c_out), "same_outcome": float(agree)}


def main(argv=None):
  ap = argparse.ArgumentParser(prog="python -m cassie_mjx.tools.sim2sim", description=__doc__.split("\n\n")[0])
  ap.add_argument("policy", nargs="?", default=None,
                  help="π_L: a policy folder or a shipped policy's name (default: the manifest's default π_L)")
  ap.add_argument("--episodes", type=int, default=32)
  ap.add_argument("--seconds", type=float, default=10.0)
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--setup", type=int, default=None,
                  help="dodging task with ball setup 1, 2 or 3 (default: π_L standing)")
  ap.add_argument("--config", default=None, metavar="CONFIG",
                  help="the dodging task of this config (a path or a shipped config's name, e.g. "
                       "dodge_cylinder_scratch) instead of --setup's")
  ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                  help="with --setup or --config: change the env's config, e.g. --set env.adversary.a_max=4")
  ap.add_argument("--high-level", default="scripted",
                  help="with --setup: a π_H policy folder, 'scripted' or 'never' (the eval baselines)")
  ap.add_argument("--scripted-side", default=None,
                  help="with --setup 3 and --high-level scripted: its side rule (tasks.dodge.scripted.SIDES; "
                       "default: tasks.dodge.evaluate.scripted_options for the setup and π_L)")
  ap.add_argument("--scripted-toward", type=float, default=None, metavar="U",
                  help="with --high-level scripted: its hop velocity toward the ball, a fraction of "
                       "π_L's command range in [-1, 1] (default: tasks.dodge.evaluate.scripted_options)")
  ap.add_argument("--json", default=None, help="also write the figures here")
  args = ap.parse_args(argv)
  if args.policy is None:
    args.policy = shipped.default_low_level()
  if args.episodes < 1 or not args.seconds > 0:
    ap.error("--episodes must be >= 1 and --seconds > 0")
  if args.setup is not None and args.setup not in (1, 2, 3):
    ap.error(f"--setup must be 1, 2 or 3, got {args.setup}")
  try:
    if args.setup is None and args.config is None:
      if args.overrides:
        ap.error("--set applies to the dodging task (--setup or --config)")
      res = run(args.policy, args.episodes, args.seconds, args.seed)
    else:
      setup = args.setup
      if setup is None:  # the config's ball: its closest setup gives the scripted π_H's defaults
        setup = eval_dodge.setup_of(eval_dodge.setup_config(0, config=args.config))
      scripted = eval_dodge.scripted_options(setup, args.policy, args.scripted_side, args.scripted_toward)
      res = run_dodge(args.policy, setup, args.high_level, args.episodes, args.seconds, args.seed,
                      overrides=args.overrides, config=args.config, **scripted)
  except (FileNotFoundError, ValueError) as e:
    ap.exit(2, f"sim2sim: error: {e}\n")
  print(json.dumps(res, indent=2))
  if args.json:
    with open(args.json, "w") as f:
      json.dump(res, f, indent=2)


if __name__ == "__main__":
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  cache.enable()  # compiled programs kept on disk for the next run (cassie_mjx/cache.py)
  main(sys.argv[1:])
