"""Behaviour cloning of π_H from the scripted controller: a warm start for PPO.

    python -m cassie_mjx.learning.distill configs/dodge_setup2.yaml --out runs/distill_setup2
    python train.py configs/dodge_setup2.yaml --init-from runs/distill_setup2
    python eval.py runs/distill_setup2 --episodes 128      # the cloned policy itself

Beyond the report, which trains π_H by PPO from scratch. The scripted π_H
of :mod:`cassie_mjx.tasks.dodge.scripted` (a hop timed from the ball's distance and
closing speed) dodges far more balls than PPO finds on a small budget
(setup 2 on the CPU: 84 % against 43 %). Cloning it
gives PPO a start that already dodges, and PPO's own reward then refines it.

The cloning is DAgger (Ross et al., 2011): iteration 0 rolls out the
scripted controller; iteration i rolls out a mixture that acts as the
scripted controller with probability ``beta**i`` and as the current clone
otherwise, and every visited state is labelled with the scripted action.
After each iteration the clone is fitted to all data gathered so far:

* the policy network's mean, through tanh, to the scripted action (clipped
  to ±``--target-clip``, since tanh never reaches ±1), and its std to
  ``--std`` (PPO's exploration noise at the warm start);
* the value network to the discounted returns of the run's own reward
  (``ppo.discounting``, ``ppo.reward_scaling``) along the rollouts, so
  PPO's first advantages are not measured against a random critic;
* the observation normaliser to the visited states.

The rollouts run to ``--steps`` whatever ``env.end_after_pass`` says, so
the states after a pass are labelled too.

Two options shape the labels (``envs.scripted.scripted_policy``), for setup 3
above all: ``--side left`` (or ``right``) has the teacher hop always to one
side of the ball's heading, a continuous function of the observation,
instead of away from the ball's small lateral offset, whose sign a clone
cannot fit; ``--side preferred`` hops to the side nearer the direction the
π_L hops best (``envs.scripted.PREFERRED_HOP_DEG``), the sign of a linear
function of the ball's velocity; ``--ramp M`` grades the a_ref label by the
distance to the hop trigger over M metres (the same hops), so that every
state tells the clone where the trigger is. With ``env.ball_path_obs``,
``--side preferred`` makes a setup-3 clone over the pendulum π_L that
dodges 92–99 % of 128 CPU balls ("left": 82 %;
``configs/dodge_setup3_ball_path.yaml``; docs/training.md, "Starting from
a clone (`distill`)"). For setups
1-2, where π_H may not command v_y, ``--toward 0.5`` has the teacher hop
toward the ball along its path (``envs.scripted.SETUP12_TOWARD``): over the
pendulum π_L such clones dodge 99–100 % of 1000 setup-1 balls and 86–88 %
of setup-2 balls (``configs/dodge_setup1_ball_path.yaml``; docs/training.md,
"Starting from a clone (`distill`)").
The shipped π_H start from clones made so (their manifest entry's
``teacher``; ``configs/dodge_clone_curriculum.yaml``).

The output is a run directory that ``--init-from`` and ``eval.py`` read: a
Brax-format checkpoint (the run's ``ppo.policy_hidden``/``value_hidden``
networks), ``config.yaml``, the exported ``policy/`` and ``distill.json``
(per-iteration dodge rate of the rollout policy and the fit losses).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
import yaml

from cassie_mjx import cache, compat
from cassie_mjx import config as cfgmod
from cassie_mjx import policy as policy_io
from cassie_mjx.learning import checkpoints
from cassie_mjx.learning import config as run_config
from cassie_mjx.tasks.dodge import env as dodge
from cassie_mjx.tasks.dodge import scripted


def _networks(env, p):
  from brax.training.acme import running_statistics, specs  # pylint: disable=import-outside-toplevel
  net = checkpoints._network_factory(p)(env.observation_size, env.action_size,  # pylint: disable=protected-access
                                     preprocess_observations_fn=running_statistics.normalize)
  norm0 = running_statistics.init_state(specs.Array((env.observation_size,), jnp.dtype("float32")))
  return net, norm0


def make_collect(env: dodge.Dodge, net, n_envs: int, T: int, side: str = "away", ramp: float = 0.0,
                 toward: float = 0.0):
  """A jitted rollout of ``n_envs`` episodes of ``T`` steps: each step acts
  as the scripted controller with probability ``beta``, else as the clone
  (its deterministic action). Balls come from the env's setup ranges.
  Returns per-step arrays (n, T, ...): ``obs``, ``expert`` (the label),
  ``reward``, ``alive`` (1 until the episode ends) and ``dodged``.
  ``side``, ``ramp``, ``toward``: the scripted controller's (``envs.scripted.scripted_policy``)."""
  expert = scripted.scripted_policy(env, side=side, ramp=ramp, toward=toward)

  def clone_action(params, obs):
    out = net.policy_network.apply(params[0], params[1], obs)
    return jnp.tanh(out[..., :env.action_size])

  def one(key, params, beta):
    k_reset, k_mix = jax.random.split(key)
    s = env.reset(k_reset)

    def body(carry, k):
      s, alive = carry
      a_exp = expert(s.obs)
      a = jnp.where(jax.random.uniform(k) < beta, a_exp, clone_action(params, s.obs))
      s2 = env.step(s, a)
      live = alive > 0
      out = {"obs": s.obs, "expert": a_exp, "alive": alive, "reward": jnp.where(live, s2.reward, 0.0),
             "dodged": jnp.where(live, s2.metrics["dodged"], 0.0)}
      return (s2, alive * (1.0 - s2.done)), out

    _, traj = jax.lax.scan(body, (s, jnp.ones(())), jax.random.split(k_mix, T))
    return traj

  batched = jax.vmap(one, in_axes=(0, None, None))
  return jax.jit(lambda key, params, beta: batched(jax.random.split(key, n_envs), params, beta))


def seeds(seed: int, iterations: int):
  """(network init key, rollout key of each iteration, the final rollout's key)."""
  k_init, k_roll = jax.random.split(jax.random.PRNGKey(seed))
  keys = jax.random.split(k_roll, iterations + 1)
  return k_init, list(keys[:iterations]), keys[iterations]


def discounted_returns(reward, alive, discount: float):
  """Σ_k γ^k r_{t+k} within each episode, (n, T) arrays, 0 after its end."""
  def back(g, x):
    r, a = x
    g = a * (r + discount * g)
    return g, g

  _, out = jax.lax.scan(back, jnp.zeros(reward.shape[0]), (reward.T, alive.T), reverse=True)
  return out.T


def make_fit(net, p, action_size: int, std: float, target_clip: float, lr: float):
  """One jitted Adam step on a minibatch: the policy's tanh-mean to the
  label, its std to ``std``, the value to the return."""
  opt = optax.adam(lr)

  def loss(tp, norm, batch):
    policy_params, value_params = tp
    out = net.policy_network.apply(norm, policy_params, batch["obs"])
    mean = jnp.tanh(out[..., :action_size])
    scale = policy_io.tanh_normal_scale(out, action_size)
    target = jnp.clip(batch["expert"], -target_clip, target_clip)
    w = batch["alive"]
    pol = jnp.sum(w * jnp.sum((mean - target) ** 2, -1)) / jnp.maximum(jnp.sum(w), 1.0)
    sd = jnp.mean((scale - std) ** 2)
    v = net.value_network.apply(norm, value_params, batch["obs"])
    val = jnp.sum(w * (v - batch["return"]) ** 2) / jnp.maximum(jnp.sum(w), 1.0)
    return pol + sd + 0.01 * val, {"policy": pol, "std": sd, "value": val}

  @jax.jit
  def step(tp, opt_state, norm, batch):
    (_, parts), g = jax.value_and_grad(loss, has_aux=True)(tp, norm, batch)
    updates, opt_state = opt.update(g, opt_state, tp)
    return optax.apply_updates(tp, updates), opt_state, parts

  return opt, step


def fit_quality(net, action_size: int, norm, policy_params, pool: dict) -> dict:
  """How closely the clone follows the labels on the states it was fitted
  to: the fraction of states where its hop decision (the sign of a_ref)
  is the scripted one, the fraction the scripted controller hops at, the
  mean |a_dist - label| (action units) and the mean std (before tanh)."""
  raw = np.asarray(jax.jit(net.policy_network.apply)(norm, policy_params, jnp.asarray(pool["obs"])))
  mean = np.tanh(raw[:, :action_size])
  std = np.asarray(policy_io.tanh_normal_scale(raw, action_size))
  label = pool["expert"]
  return {"hop_agreement": float(np.mean((mean[:, 0] >= 0) == (label[:, 0] >= 0))),
          "hop_fraction": float(np.mean(label[:, 0] >= 0)),
          "a_dist_error": float(np.mean(np.abs(mean[:, 3] - label[:, 3]))),
          "std_mean": float(std.mean()), "states": int(len(label))}


def check_options(o: dict, flag=lambda name: f"--{name.replace('_', '-')}") -> None:
  """Raises ValueError naming the first out-of-range option of
  :func:`distill` in ``o`` (name -> value, the fields of :class:`Options`),
  as ``flag(name)`` spells it (the CLI's ``--fit-steps``; a curriculum
  stage's ``clone.fit_steps``)."""
  for name in ("envs", "steps", "iterations", "fit_steps", "minibatch"):
    if o[name] < 1:
      raise ValueError(f"{flag(name)} must be >= 1, got {o[name]}")
  if not 0.0 <= o["beta"] <= 1.0:
    raise ValueError(f"{flag('beta')} must be in [0, 1], got {o['beta']}")
  if not 0.0 < o["target_clip"] < 1.0:
    raise ValueError(f"{flag('target_clip')} must be in (0, 1), got {o['target_clip']}")
  if not o["std"] > 0.0:
    raise ValueError(f"{flag('std')} must be > 0, got {o['std']}")
  if not o["lr"] > 0.0:
    raise ValueError(f"{flag('lr')} must be > 0, got {o['lr']}")
  scripted.check_scripted(o["side"], o["ramp"], o["toward"],
                            names={k: flag(k) for k in ("side", "ramp", "toward")})


@dataclasses.dataclass(frozen=True)
class Options:
  """:func:`distill`'s options as data: a curriculum stage's ``clone:``
  (``cassie_mjx.learning.curriculum``). The defaults are the CLI's."""
  envs: int = 64  # episodes per DAgger iteration
  steps: int = 200  # control steps per episode (200 = 6.7 s)
  iterations: int = 4  # DAgger iterations
  beta: float = 0.5  # iteration i acts as the scripted π_H with probability beta**i
  fit_steps: int = 1500  # Adam steps after each iteration
  minibatch: int = 512  # labelled states per Adam step
  std: float = 0.3  # the clone's action std (before tanh) for PPO
  target_clip: float = 0.95  # labels clipped to [-target_clip, target_clip] for the tanh-mean to fit
  lr: float = 1e-3  # Adam's learning rate
  seed: int = 0  # random seed of the networks' initialisation, the rollouts and the minibatches
  side: str = "away"  # which way the scripted π_H hops off the ball's path (setup 3; envs.scripted.SIDES)
  ramp: float = 0.0  # m, > 0: a_ref labels graded by the distance to the hop trigger over this (0 = labels of +-1)
  toward: float = 0.0  # the teacher's hop velocity toward the ball, a fraction of π_L's command range in [-1, 1]

  def __post_init__(self):
    check_options(dataclasses.asdict(self), flag=lambda name: name)


def distill(cfg: run_config.TrainConfig, env_cfg: dodge.DodgeConfig, out: pathlib.Path, envs: int = 64,
            steps: int = 200, iterations: int = 4, beta: float = 0.5, fit_steps: int = 1500,
            minibatch: int = 512, std: float = 0.3, target_clip: float = 0.95, lr: float = 1e-3,
            seed: int = 0, side: str = "away", ramp: float = 0.0, toward: float = 0.0, log=print) -> dict:
  """See the module docstring. Returns the summary written to distill.json."""
  from brax.training.acme import running_statistics  # pylint: disable=import-outside-toplevel
  if cfg.task != "dodge":
    raise cfgmod.ConfigError(f"task: distill clones the scripted π_H of the dodging task, got {cfg.task!r}")
  try:  # before anything compiles, naming the CLI flag
    check_options({"envs": envs, "steps": steps, "iterations": iterations, "beta": beta, "fit_steps": fit_steps,
                   "minibatch": minibatch, "std": std, "target_clip": target_clip, "lr": lr, "side": side,
                   "ramp": ramp, "toward": toward})
  except ValueError as e:
    raise cfgmod.ConfigError(str(e)) from None
  p = cfg.ppo
  # Episodes run their whole length (end_after_pass 0), so that the states
  # after a pass are labelled too: a clone that never saw them keeps
  # hopping there (measured: 4.1 hops an episode against the scripted 1.0).
  env = dodge.Dodge(dataclasses.replace(env_cfg, end_after_pass=0.0))
  net, norm = _networks(env, p)
  k_init, k_iters, k_final = seeds(seed, iterations)
  kp, kv = jax.random.split(k_init)
  tp = (net.policy_network.init(kp), net.value_network.init(kv))
  collect = make_collect(env, net, envs, steps, side, ramp, toward)
  opt, fit_step = make_fit(net, p, env.action_size, std, target_clip, lr)
  opt_state = opt.init(tp)
  data, history = [], []
  t0 = time.time()
  for it in range(iterations):
    b = beta ** it
    traj = jax.device_get(collect(k_iters[it], (norm, tp[0]), jnp.float32(b)))
    traj["return"] = np.asarray(discounted_returns(jnp.asarray(traj["reward"] * p.reward_scaling),
                                                   jnp.asarray(traj["alive"]), p.discounting))
    dodged = float((traj["dodged"].max(1) > 0).mean())
    flat = {k: v.reshape((-1,) + v.shape[2:]) for k, v in traj.items() if k != "dodged"}
    keep = flat["alive"] > 0
    data.append({k: v[keep] for k, v in flat.items()})
    pool = {k: np.concatenate([d[k] for d in data]) for k in data[0]}
    norm = running_statistics.update(norm, jnp.asarray(flat["obs"][keep]))
    rng = np.random.default_rng(seed + it)
    parts = {}
    for _ in range(fit_steps):
      idx = rng.integers(0, len(pool["obs"]), min(minibatch, len(pool["obs"])))
      tp, opt_state, parts = fit_step(tp, opt_state, norm, {k: jnp.asarray(v[idx]) for k, v in pool.items()})
    row = {"iteration": it, "beta": b, "rollout_dodged": dodged, "samples": int(len(pool["obs"])),
           **{f"loss_{k}": float(v) for k, v in parts.items()}, "wall_s": round(time.time() - t0, 1)}
    history.append(row)
    log(f"iteration {it}: beta {b:.3f}  rollout dodged {dodged:6.1%}  samples {row['samples']:6d}  "
        f"policy loss {row['loss_policy']:.4f}  value loss {row['loss_value']:.3f}  {row['wall_s']:.0f} s")
  fit = fit_quality(net, env.action_size, norm, tp[0], pool)
  log(f"fit on its {len(pool['obs'])} states: hop decision agrees {fit['hop_agreement']:.1%}, "
      f"a_dist off by {fit['a_dist_error']:.3f}, std {fit['std_mean']:.2f}")
  # The clone alone, on fresh balls (beta 0).
  final = jax.device_get(collect(k_final, (norm, tp[0]), jnp.float32(0.0)))
  clone_dodged = float((final["dodged"].max(1) > 0).mean())
  log(f"clone alone: dodged {clone_dodged:.1%} of {envs} episodes")

  out = pathlib.Path(out)
  out.mkdir(parents=True, exist_ok=True)
  (out / "config.yaml").write_text(yaml.safe_dump(cfgmod.to_dict(cfg), sort_keys=False))
  params = (norm, tp[0], tp[1])
  compat.save_ppo_checkpoint(str(out / "checkpoints"), 1, params, checkpoints.checkpoint_config(env, p))
  checkpoints.export_policy(out, params, env, cfg)
  summary = {"config": cfg.run_name, "observation_size": env.observation_size, "action_size": env.action_size,
             "envs": envs, "steps": steps, "iterations": history, "fit": fit,
             "clone_dodged": clone_dodged, "clone_episodes": envs, "std": std, "seed": seed,
             "expert": {"side": side, "ramp_m": ramp, "toward": toward},
             "device": str(jax.devices()[0]), "wall_s": round(time.time() - t0, 1)}
  (out / "distill.json").write_text(json.dumps(summary, indent=2))
  return summary


def main(argv=None) -> dict:
  ap = argparse.ArgumentParser(prog="python -m cassie_mjx.learning.distill", description=__doc__.split("\n\n")[0])
  ap.add_argument("config", help="a dodging run config (e.g. configs/dodge_setup2.yaml)")
  ap.add_argument("--out", required=True, help="the run directory to write")
  ap.add_argument("--set", dest="overrides", action="append", default=[], help="key.sub=value (repeatable)")
  ap.add_argument("--envs", type=int, default=64, help="episodes per DAgger iteration")
  ap.add_argument("--steps", type=int, default=200, help="control steps per episode (200 = 6.7 s)")
  ap.add_argument("--iterations", type=int, default=4)
  ap.add_argument("--beta", type=float, default=0.5, help="iteration i acts as the expert with prob. beta**i")
  ap.add_argument("--fit-steps", type=int, default=1500, help="Adam steps after each iteration")
  ap.add_argument("--std", type=float, default=0.3, help="the clone's action std (before tanh) for PPO")
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--side", default="away", choices=scripted.SIDES,
                  help="which way the scripted π_H hops off the ball's path (setup 3; see "
                       "envs.scripted.scripted_policy)")
  ap.add_argument("--ramp", type=float, default=0.0, metavar="M",
                  help="> 0: label a_ref graded by the distance to the hop trigger over M metres "
                       "(the same hops; 0 = labels of ±1)")
  ap.add_argument("--toward", type=float, default=0.0, metavar="U",
                  help="the teacher's hop velocity toward the ball along its path, a fraction of π_L's "
                       "command range in [-1, 1] (setups 1-2: see envs.scripted.SETUP12_TOWARD)")
  args = ap.parse_args(argv)
  try:
    data = cfgmod.apply_overrides(cfgmod.load_yaml(args.config), args.overrides)
    cfg, env_cfg = run_config.resolve(data)
    return distill(cfg, env_cfg, pathlib.Path(args.out), envs=args.envs, steps=args.steps,
                   iterations=args.iterations, beta=args.beta, fit_steps=args.fit_steps, std=args.std,
                   seed=args.seed, side=args.side, ramp=args.ramp, toward=args.toward)
  except cfgmod.ConfigError as e:
    ap.exit(2, f"distill: error: {e}\n")


if __name__ == "__main__":
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  cache.enable()  # compiled programs kept on disk for the next run (cassie_mjx/cache.py)
  main(sys.argv[1:])
