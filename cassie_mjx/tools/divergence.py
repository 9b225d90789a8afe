"""Count divergent physics under random or trained actions, as training sees it.

    python -m cassie_mjx.tools.divergence                                  # CPU-sized
    python -m cassie_mjx.tools.divergence --envs 8192 --steps 1221 --json out.json   # >= 1e7 env steps
    python -m cassie_mjx.tools.divergence --policy low_level_pendulum

The env is the low-level task of ``--config`` (default
``configs/low_level_pendulum.yaml``: its domain randomisation, pushes and episode
length), wrapped exactly as for training (Brax's vmap/episode/auto-reset
wrappers with the randomisation function), so an env that diverges is reset
the way a training run would reset it. Actions are uniform in [-1, 1] per
env and step (``--policy random``, the default) or the deterministic output
of a policy folder. Counted over all ``envs x steps`` env steps:

* ``forced_resets`` -- steps at which ``CassieEnv.finish_step`` flagged
  non-finite or exploding physics (``metrics["diverged"]``);
* ``nonfinite_obs`` / ``nonfinite_reward`` -- env steps whose observation or
  reward, as handed to the learner, held a NaN or Inf (target 0);
* ``episodes_ended`` -- all episode ends (falls, time limits, divergence).

The rollout runs in jitted chunks of ``--chunk`` steps with a progress bar;
every env draws its own action key, so ``vmap`` cannot share work.
"""

from __future__ import annotations

import argparse
import functools
import json
import pathlib
import platform
import sys
import time

import jax
import jax.numpy as jnp

from cassie_mjx import cache, compat
from cassie_mjx import config as cfgmod
from cassie_mjx import policy as policy_io
from cassie_mjx.learning import config as run_config
from cassie_mjx.sim import randomize
from cassie_mjx.tasks import base
from cassie_mjx.tasks.low_level import env as low_level
from cassie_mjx.tools import bench

ROOT = pathlib.Path(__file__).resolve().parents[2]
DEFAULT_CONFIG = ROOT / "configs" / "low_level_pendulum.yaml"


def make_env(config_path, n_envs: int, overrides=(), seed: int = 0):
  """(task env, wrapped env) of a low-level training config: ``n_envs``
  randomised models, as Brax PPO builds them."""
  data = cfgmod.apply_overrides(cfgmod.load_yaml(config_path), list(overrides))
  cfg, env_cfg = run_config.resolve(data)
  if cfg.task != "low_level":
    raise cfgmod.ConfigError(f"{config_path}: divergence counts run the low_level task, this config is "
                             f"task {cfg.task!r}")
  env = low_level.LowLevel(env_cfg)
  rand_fn = randomize.make_randomization_fn(env_cfg.randomization, env.mj_model)
  if rand_fn is not None:
    rand_fn = functools.partial(rand_fn, rng=jax.random.split(jax.random.PRNGKey(seed + 1), n_envs))
  return env, base.wrap_for_training(env, cfg.ppo.episode_length, randomization_fn=rand_fn)


def chunk_fn(wrapped, act_fn, n_envs: int, n_steps: int):
  """jit-able ``(state, key) -> (state, counts)`` over ``n_steps`` steps."""
  size = wrapped.action_size

  def run(state, key):
    def body(s, k):
      a = act_fn(s.obs, jax.random.split(k, n_envs), size)
      s = wrapped.step(s, a)
      counts = jnp.stack([
          jnp.sum(s.metrics["diverged"]),
          jnp.sum(~jnp.all(jnp.isfinite(s.obs), axis=-1)),
          jnp.sum(~jnp.isfinite(s.reward)),
          jnp.sum(s.done),
      ])
      return s, counts

    state, counts = jax.lax.scan(body, state, jax.random.split(key, n_steps))
    return state, jnp.sum(counts, axis=0)

  return run


def random_actions(obs, keys, size):
  del obs
  return jax.vmap(lambda k: jax.random.uniform(k, (size,), minval=-1.0, maxval=1.0))(keys)


def policy_actions(policy_dir, observation_size):
  act = policy_io.load_frozen(policy_dir, observation_size=observation_size)
  return lambda obs, keys, size: jax.vmap(act)(obs)


def count(wrapped, act_fn, n_envs: int, n_steps: int, chunk: int, seed: int = 0, progress: bool = True,
          on_chunk=None) -> dict:
  """Rolls ``n_envs`` envs for ``n_steps`` steps; returns the counts and timings.

  ``on_chunk(result)``, if given, receives the counts so far (``complete``
  false) after every chunk but the last, so a run cut short still leaves its
  figures; the returned result is the complete one."""
  from tqdm import tqdm

  chunk = max(1, min(chunk, n_steps))
  fn = jax.jit(chunk_fn(wrapped, act_fn, n_envs, chunk))
  key = jax.random.PRNGKey(seed)
  key, k0 = jax.random.split(key)
  state = jax.jit(wrapped.reset)(jax.random.split(k0, n_envs))
  t0 = time.perf_counter()
  state, totals = fn(state, jax.random.fold_in(key, 0))
  totals = jax.device_get(totals)
  compile_and_first = time.perf_counter() - t0
  done = chunk
  t1 = time.perf_counter()
  bar = tqdm(total=n_envs * n_steps, initial=n_envs * done, unit="step", unit_scale=True,
             disable=not progress, dynamic_ncols=True)
  i = 1
  while done < n_steps:  # whole chunks: the total may exceed n_steps by < chunk
    state, c = fn(state, jax.random.fold_in(key, i))
    totals = totals + jax.device_get(c)
    done += chunk
    i += 1
    bar.update(n_envs * chunk)
    bar.set_postfix(resets=int(totals[0]), nonfinite=int(totals[1] + totals[2]))
    if on_chunk is not None and done < n_steps:
      on_chunk(_result(totals, n_envs, chunk, done, compile_and_first, time.perf_counter() - t1, False))
  bar.close()
  return _result(totals, n_envs, chunk, done, compile_and_first, time.perf_counter() - t1, True)


def _result(totals, n_envs, chunk, done, compile_and_first, run_s, complete) -> dict:
  steps = n_envs * done
  return {
      "complete": bool(complete), "env_steps": int(steps), "envs": n_envs, "steps_per_env": int(done),
      "forced_resets": int(totals[0]), "nonfinite_obs": int(totals[1]),
      "nonfinite_reward": int(totals[2]), "episodes_ended": int(totals[3]),
      "first_chunk_s": round(compile_and_first, 2),
      "env_steps_per_s": (steps - n_envs * chunk) / run_s if done > chunk else None,
  }


def main(argv=None) -> dict:
  p = argparse.ArgumentParser(prog="python -m cassie_mjx.tools.divergence",
                              description=__doc__.split("\n\n")[0])
  p.add_argument("--config", default=str(DEFAULT_CONFIG), help="low-level training config (env, DR, episode length)")
  p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
  p.add_argument("--policy", default="random",
                 help="'random' (default), a policy folder or a shipped policy's name")
  p.add_argument("--envs", type=int, default=8)
  p.add_argument("--steps", type=int, default=20, help="control steps per env")
  p.add_argument("--chunk", type=int, default=50, help="control steps per jitted call")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--json", default=None, help="write the result here")
  args = p.parse_args(argv)
  if args.envs < 1 or args.steps < 1 or args.chunk < 1:
    p.error(f"--envs, --steps and --chunk must be >= 1, got {args.envs}, {args.steps}, {args.chunk}")
  try:
    env, wrapped = make_env(args.config, args.envs, args.overrides, args.seed)
  except (cfgmod.ConfigError, FileNotFoundError) as e:
    p.exit(2, f"{p.prog}: error: {e}\n")
  if args.policy == "random":
    act_fn = random_actions
  else:
    try:
      act_fn = policy_actions(args.policy, env.observation_size)
    except (FileNotFoundError, ValueError) as e:
      p.exit(2, f"{p.prog}: error: --policy {args.policy}: {e}\n")
  about = {"actions": args.policy, "config": str(args.config), "overrides": args.overrides,
           "device": bench.device_name(),
           "jax": jax.__version__, "python": platform.python_version(), "seed": args.seed}

  def write(result):
    if args.json:  # rewritten after every chunk: a run cut short keeps its counts so far
      tmp = pathlib.Path(args.json + ".tmp")
      tmp.write_text(json.dumps({**result, **about}, indent=1) + "\n")
      tmp.replace(args.json)

  out = {**count(wrapped, act_fn, args.envs, args.steps, args.chunk, args.seed, on_chunk=write), **about}
  write(out)
  print(json.dumps(out, indent=1))
  return out


if __name__ == "__main__":
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  cache.enable()  # compiled programs kept on disk for the next run (cassie_mjx/cache.py)
  sys.exit(0 if main() else 1)
