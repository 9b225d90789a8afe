"""How a π_H fares in PPO's training episodes, beside the evaluation's.

    python scripts/training_episodes.py wrappers POLICY [--setup 2] [--envs 32] [--steps 300] [--randomize]
    python scripts/training_episodes.py sampled  POLICY [--setup 2] [--episodes 128] [--steps 200]
    python scripts/training_episodes.py reset_cost [--setup 2] [--envs 32] [--steps 150]
    python scripts/training_episodes.py normalizer POLICY --prior-count N [--batch 163840] [--setup 2] [--episodes 64]
    python scripts/training_episodes.py swap POLICY --with OTHER [--setup 2] [--episodes 64]

``wrappers``: the deterministic policy stepped through the training's own
wrappers (``envs.base.wrap_for_training``: Brax's vmap or domain-
randomisation vmap, episodes, auto-reset with replayed starts); prints the
dodge rate over every episode that ended (what ``progress.csv`` logs) beside
the rate over each env's first episode (one ball per env, as an evaluation
counts).
``sampled``: the evaluation's balls (``eval.py``'s seed and protocol, the
nominal model) played by the policy's mean and by actions sampled from its
tanh-Gaussian as in training; prints both dodge rates and the mean std.
``reset_cost``: random actions through the training's wrappers (no
randomisation) with Brax's replayed starts and with ``ppo.fresh_resets``;
prints, for each, the first call's time (compilation and one run) and the
env steps/s of a second, compiled run.
``normalizer``: training states merged into the policy's observation
normaliser as PPO's first update merges its batch (``--prior-count``: the
samples the normaliser has seen, e.g. a clone's ``distill.json`` samples;
``--batch``: one update's samples, 163840 in the GPU configs); prints the
deterministic dodge rate on the evaluation's balls with the old and the
merged normaliser, and how far the merge moves the network's inputs.
``swap``: two policies of one network shape (e.g. a run before and after
some PPO updates) with their weights and observation normalisers crossed:
the deterministic dodge rate of each of the four pairs on the evaluation's
balls, which tells whether a change in the rate came with the new weights
or with the new normaliser.
docs/training.md ("Starting from a clone (`distill`)") quotes ``normalizer``'s
figure for the setup-3 clone. Minutes on a 2-core CPU.
"""
import argparse
import functools
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from cassie_mjx import policy as policy_io
from cassie_mjx.sim import randomize
from cassie_mjx.tasks import base
from cassie_mjx.tasks.dodge import env as dodge
from cassie_mjx.tasks.dodge import evaluate as eval_dodge


def wrappers(pol, setup: int, n: int, T: int, randomized: bool) -> dict:
  over = [] if randomized else ["env.low_level.randomization.enabled=false"]
  cfg = eval_dodge.setup_config(setup, over)
  env = dodge.Dodge(cfg)
  fn = randomize.make_randomization_fn(cfg.low_level.randomization, env.mj_model)
  rand = functools.partial(fn, rng=jax.random.split(jax.random.PRNGKey(7), n)) if fn else None
  w = base.wrap_for_training(env, episode_length=1000, randomization_fn=rand)
  act = jax.vmap(policy_io.load_frozen(pol, observation_size=env.observation_size))

  @jax.jit
  def roll(s):
    def body(s, _):
      s2 = w.step(s, act(s.obs))
      return s2, (s2.done, s2.metrics["dodged"])
    return jax.lax.scan(body, s, None, length=T)

  _, (done, dodged) = roll(jax.jit(w.reset)(jax.random.split(jax.random.PRNGKey(0), n)))
  done, dodged = np.asarray(done), np.asarray(dodged)
  ended = done.any(0)
  first_end = done.argmax(0)
  first = np.array([dodged[:first_end[i] + 1, i].sum() > 0 for i in range(n) if ended[i]])
  return {"policy": str(pol), "setup": setup, "envs": n, "steps": T, "randomized": randomized,
          "episodes_ended": int(done.sum()), "dodged_per_ended_episode": float(dodged.sum() / max(done.sum(), 1)),
          "dodged_first_episode_per_env": float(first.mean()) if len(first) else None}


def _eval_balls(env, n: int) -> np.ndarray:
  """The evaluation's balls (``eval_dodge.evaluate``, seed 0): (n, 3) of r_0, speed, angle."""
  draw = jax.jit(jax.vmap(env.sample_ball))
  return np.stack([np.asarray(x) for x in draw(jax.random.split(jax.random.PRNGKey(1), n))], 1)


def _load_tanh_normal(pol):
  spec, bundle = policy_io.load(pol)
  if spec.output != "tanh_normal":
    raise ValueError(f"{pol}: a sampled policy needs a tanh_normal head, this one is {spec.output!r}")
  return spec, jax.tree.map(jnp.asarray, bundle)


def _actor(spec, consts):
  """act(obs, key, noise, normalizer) -> (action, std): the policy's mean (noise 0) or
  a sample from its tanh-Gaussian (noise 1), with the given observation normaliser."""
  net, k = policy_io.make_module(spec), spec.action_size

  def act(obs, key, noise, normalizer):
    x = policy_io.normalize(spec, {"normalizer": normalizer}, obs)
    out = net.apply({"params": consts["params"]}, x)
    scale = policy_io.tanh_normal_scale(out, k)
    return jnp.tanh(out[:k] + noise * scale * jax.random.normal(key, (k,))), scale
  return act


def _per_episode(n: int, *normalizers):
  """One normaliser per episode: each of ``normalizers`` for ``n`` episodes
  in turn (the layout ``_play`` takes)."""
  return jax.tree.map(lambda *xs: jnp.concatenate([jnp.stack([x] * n) for x in xs]), *normalizers)


def _play(env, act, balls, noise, normalizers, T: int):
  """Episode i of ``balls`` played with noise[i] and normalizers[i]: (dodged, mean std)."""
  def one(key, ball, noise, normalizer):
    s = env.reset_to(key, ball[0], ball[1], ball[2])

    def body(carry, kk):
      s, alive = carry
      a, scale = act(s.obs, kk, noise, normalizer)
      s2 = env.step(s, a)
      return (s2, alive * (1 - s2.done)), (jnp.where(alive > 0, s2.metrics["dodged"], 0.0), scale)

    _, (d, scale) = jax.lax.scan(body, (s, jnp.ones(())), jax.random.split(jax.random.fold_in(key, 9), T))
    return d.max(), scale.mean(0)

  keys = jax.random.split(jax.random.PRNGKey(0), len(balls))
  d, scale = jax.jit(jax.vmap(one))(keys, jnp.asarray(balls, jnp.float32), jnp.asarray(noise, jnp.float32),
                                    normalizers)
  return np.asarray(d), np.asarray(scale)


def sampled(pol, setup: int, n: int, T: int) -> dict:
  env = dodge.Dodge(eval_dodge.report_protocol(eval_dodge.setup_config(setup)))
  spec, consts = _load_tanh_normal(pol)
  balls = _eval_balls(env, n)
  d, scale = _play(env, _actor(spec, consts), np.concatenate([balls, balls]),
                   np.concatenate([np.zeros(n), np.ones(n)]), _per_episode(2 * n, consts["normalizer"]), T)
  return {"policy": str(pol), "setup": setup, "episodes": n, "steps": T,
          "deterministic_dodged": float(d[:n].mean()), "sampled_dodged": float(d[n:].mean()),
          "mean_std_before_tanh": scale.mean(0).round(3).tolist()}


def normalizer_shift(pol, setup: int, n: int, T: int, prior_count: int, batch: int, envs: int = 32,
                     unroll: int = 150) -> dict:
  """What PPO's first update does to a warm start's observation normaliser.

  States from the training's own wrappers (the setup's training config, no
  randomisation, fresh starts, actions sampled as in training) are merged
  into the policy's normaliser as Brax's running statistics would merge one
  update's ``batch`` samples into a normaliser of ``prior_count`` samples;
  then the deterministic policy plays the evaluation's balls with the old and
  with the merged normaliser (nothing else changes)."""
  spec, consts = _load_tanh_normal(pol)
  act = _actor(spec, consts)
  cfg = eval_dodge.setup_config(setup, ["env.low_level.randomization.enabled=false"])
  w = base.wrap_for_training(dodge.Dodge(cfg), episode_length=1000, fresh_resets=True)
  old = consts["normalizer"]

  @jax.jit
  def states(s, key):
    def body(s, k):
      a, _ = jax.vmap(act, in_axes=(0, 0, None, None))(s.obs, jax.random.split(k, envs), 1.0, old)
      s2 = w.step(s, a)
      return s2, s2.obs
    return jax.lax.scan(body, s, jax.random.split(key, unroll))[1]

  obs = np.asarray(states(jax.jit(w.reset)(jax.random.split(jax.random.PRNGKey(3), envs)), jax.random.PRNGKey(4)))
  obs = obs.reshape(-1, obs.shape[-1]).astype(np.float64)
  m1, v1 = np.asarray(old["mean"], np.float64), np.asarray(old["std"], np.float64) ** 2
  m2, v2 = obs.mean(0), obs.var(0)
  w1, w2 = prior_count / (prior_count + batch), batch / (prior_count + batch)
  m = w1 * m1 + w2 * m2
  v = w1 * (v1 + (m1 - m) ** 2) + w2 * (v2 + (m2 - m) ** 2)
  merged = {"mean": jnp.asarray(m, jnp.float32), "std": jnp.asarray(np.sqrt(v), jnp.float32)}
  # How far the merged normaliser moves a typical training state, in the old units.
  z_old = (obs - m1) / np.sqrt(v1)
  z_new = (obs - m) / np.sqrt(v)
  shift = np.abs(z_new - z_old).mean(0)
  env = dodge.Dodge(eval_dodge.report_protocol(eval_dodge.setup_config(setup)))
  balls = _eval_balls(env, n)
  d, _ = _play(env, act, np.concatenate([balls, balls]), np.zeros(2 * n), _per_episode(n, old, merged), T)
  top = np.argsort(-shift)[:8]
  return {"policy": str(pol), "setup": setup, "episodes": n, "steps": T, "prior_count": prior_count,
          "batch": batch, "training_states": int(len(obs)),
          "dodged_old_normalizer": float(d[:n].mean()), "dodged_merged_normalizer": float(d[n:].mean()),
          "mean_abs_input_shift": float(shift.mean()),
          "largest_input_shifts": {int(i): round(float(shift[i]), 3) for i in top}}


def swap(pol_a, pol_b, setup: int, n: int, T: int) -> dict:
  spec_a, ca = _load_tanh_normal(pol_a)
  spec_b, cb = _load_tanh_normal(pol_b)
  if spec_a != spec_b:
    raise ValueError(f"swap needs two policies of one network: {pol_a} has {spec_a}, {pol_b} has {spec_b}")
  env = dodge.Dodge(eval_dodge.report_protocol(eval_dodge.setup_config(setup)))
  balls = _eval_balls(env, n)
  both = np.concatenate([balls, balls])
  norms = _per_episode(n, ca["normalizer"], cb["normalizer"])
  out = {"a": str(pol_a), "b": str(pol_b), "setup": setup, "episodes": n, "steps": T}
  for w, consts in (("a", ca), ("b", cb)):
    d, _ = _play(env, _actor(spec_a, consts), both, np.zeros(2 * n), norms, T)
    out[f"weights_{w}_normalizer_a"] = float(d[:n].mean())
    out[f"weights_{w}_normalizer_b"] = float(d[n:].mean())
  return out


def reset_cost(setup: int, n: int, T: int) -> dict:
  env = dodge.Dodge(eval_dodge.setup_config(setup, ["env.low_level.randomization.enabled=false"]))
  out = {"setup": setup, "envs": n, "steps": T, "device": str(jax.devices()[0])}
  for fresh in (False, True):
    w = base.wrap_for_training(env, episode_length=1000, fresh_resets=fresh)

    @jax.jit
    def roll(s, key):
      def body(s, k):
        s2 = w.step(s, jax.random.uniform(k, (n, env.action_size), minval=-1.0, maxval=1.0))  # pylint: disable=cell-var-from-loop
        return s2, s2.done.sum()
      return jax.lax.scan(body, s, jax.random.split(key, T))

    s = jax.jit(w.reset)(jax.random.split(jax.random.PRNGKey(0), n))
    t0 = time.time()
    s, _ = roll(s, jax.random.PRNGKey(1))
    jax.block_until_ready(s.obs)
    first = time.time() - t0
    t0 = time.time()
    s, ended = roll(s, jax.random.PRNGKey(2))
    jax.block_until_ready(s.obs)
    run = time.time() - t0
    out["fresh" if fresh else "replay"] = {"first_call_s": round(first, 1), "run_s": round(run, 2),
                                           "env_steps_per_s": round(n * T / run, 1),
                                           "episodes_ended": int(np.asarray(ended).sum())}
  return out


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("what", choices=("wrappers", "sampled", "reset_cost", "normalizer", "swap"))
  ap.add_argument("policy", nargs="?", help="a π_H policy folder (network.json + params.msgpack) or a run "
                                            "directory (wrappers, sampled)")
  ap.add_argument("--setup", type=int, default=2)
  ap.add_argument("--envs", "--episodes", dest="n", type=int, default=None)
  ap.add_argument("--steps", type=int, default=None)
  ap.add_argument("--randomize", action="store_true", help="wrappers: the training's domain randomisation on")
  ap.add_argument("--prior-count", type=int, default=None, help="normalizer: samples behind the policy's normaliser")
  ap.add_argument("--batch", type=int, default=163840, help="normalizer: samples of one PPO update")
  ap.add_argument("--with", dest="other", default=None, help="swap: the second policy folder or run directory")
  ap.add_argument("--out", default=None, help="also write the result here (JSON)")
  args = ap.parse_args(argv)
  if args.what == "reset_cost":
    res = reset_cost(args.setup, args.n or 32, args.steps or 150)
  elif args.policy is None:
    ap.error(f"{args.what} needs a POLICY (a π_H policy folder or run directory)")
  else:
    def folder(path):
      path = pathlib.Path(path)
      return path / "policy" if (path / "policy" / "network.json").exists() else path
    pol = folder(args.policy)
    if args.what == "swap":
      if args.other is None:
        ap.error("swap needs --with OTHER (a second π_H policy folder or run directory)")
      res = swap(pol, folder(args.other), args.setup, args.n or 64, args.steps or 200)
    elif args.what == "wrappers":
      res = wrappers(pol, args.setup, args.n or 32, args.steps or 300, args.randomize)
    elif args.what == "sampled":
      res = sampled(pol, args.setup, args.n or 128, args.steps or 200)
    else:
      if args.prior_count is None or args.prior_count < 1:
        ap.error("normalizer needs --prior-count N >= 1 (the samples behind the policy's normaliser)")
      res = normalizer_shift(pol, args.setup, args.n or 64, args.steps or 200, args.prior_count, args.batch)
  print(json.dumps(res))
  if args.out:
    pathlib.Path(args.out).write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
  from cassie_mjx import compat
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  main()
