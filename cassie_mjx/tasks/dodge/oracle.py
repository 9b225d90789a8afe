"""The physical limit of dodging: which balls can any hop of π_L dodge?

    python -m cassie_mjx.tasks.dodge.oracle --setup 1 [--policy NAME_OR_DIR] [--balls 1000]
        [--seed 0] [--randomize] [--out DIR]

For every ball of ``eval.py``'s draw (the same seed gives the same balls,
episode keys and, with ``--randomize``, the same models as the main
episodes of :func:`cassie_mjx.tasks.dodge.evaluate.evaluate`), the oracle simulates a
grid of hop plans over the π_L that ``--policy`` runs on and counts the ball
as dodgeable when any plan dodges it. A plan knows the ball's future path
(it rolls straight at a constant speed): it is

* ``lead`` (m): when to hop. The hop starts once the ball will be ``lead``
  metres from the pelvis at mid-flight (the scripted π_H's trigger,
  :func:`cassie_mjx.tasks.dodge.scripted.hop_frame`, with its ``lead`` free);
* ``toward``: the hop velocity along the ball's path, toward the ball, as a
  fraction of π_L's command range;
* ``lateral``: the hop velocity across the path (+: to the path's left), as
  a fraction of that range; only where the setup lets π_H command v_y
  (not ``fix_vy``).

The grid is the product of :data:`LEADS`, :data:`TOWARD` and
:data:`LATERAL` (``--leads``, ``--toward``, ``--lateral``). The oracle sees
the true ball: ``ball_obs_noise`` and ``action_delay`` are off also with
``--randomize``, which draws π_L's model ranges as in training. The episode
runs until the slowest ball of the draw has passed (plus
:data:`MARGIN_STEPS`), so a dodge counts as ``eval.py`` counts it.

Writes ``oracle.json``: the dodgeable fraction, each ball's (r_0, speed,
angle), whether any plan dodged it and the first plan that did.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np

from cassie_mjx import compat, shipped
from cassie_mjx import policy as policy_io
from cassie_mjx.sim import randomize
from cassie_mjx.tasks.dodge import env as dodge
from cassie_mjx.tasks.dodge import evaluate as eval_dodge
from cassie_mjx.tasks.dodge import scripted

LEADS = (-0.4, -0.2, 0.0, 0.1, 0.2, 0.4, 0.6, 0.9, 1.2)
TOWARD = (-1.0, -0.5, 0.0, 0.5, 1.0)
LATERAL = (-1.0, -0.5, 0.0, 0.5, 1.0)
MARGIN_STEPS = 45  # 1.5 s at 30 Hz after the slowest ball reaches the pelvis


def plan_grid(fix_vy: bool, leads=LEADS, toward=TOWARD, lateral=LATERAL) -> np.ndarray:
  """(K, 3) plans (lead, toward, lateral); lateral 0 only with ``fix_vy``."""
  lat = (0.0,) if fix_vy else tuple(lateral)
  for name, vals in (("lead", leads), ("toward", toward), ("lateral", lat)):
    if len(vals) == 0:
      raise ValueError(f"the oracle's {name} grid is empty")
  for name, vals in (("toward", toward), ("lateral", lat)):
    bad = [v for v in vals if not -1.0 <= v <= 1.0]
    if bad:
      raise ValueError(f"the oracle's {name} values are fractions of π_L's command range in [-1, 1], got {bad}")
  return np.array(list(itertools.product(leads, toward, lat)), np.float32)


def plan_action(env: dodge.Dodge, plan, obs):
  """π_H's action for one plan (lead, toward, lateral) from the observed
  ball (its true position and velocity: the oracle runs without noise)."""
  lead, toward, lateral = plan[0], plan[1], plan[2]
  dist, _, trigger, heading, left, a_dist = scripted.hop_frame(env, obs, lead)
  a_ref = jnp.where(dist <= trigger, 1.0, -1.0)
  vel = -toward * heading + lateral * left
  return jnp.concatenate([a_ref[None], vel, a_dist[None]])


def episode_steps(env: dodge.Dodge, balls: np.ndarray) -> int:
  """Control steps until the slowest ball of ``balls`` (rows of r_0, speed, ...)
  reaches the pelvis, plus :data:`MARGIN_STEPS`."""
  arrive = float(np.max(balls[:, 0] / np.maximum(balls[:, 1], 1e-3)))
  return int(np.ceil(arrive / env.dt)) + MARGIN_STEPS


def _runner(env: dodge.Dodge, T: int, randomization: bool):
  """``run(keys, plans, balls, model_keys)`` -> per episode (dodged,
  collision, fall), each ever during its T steps."""

  def one(key, plan, start):
    s = env.reset_to(key, *(start[i] for i in range(eval_dodge.BALL_COLUMNS)))

    def body(carry, _):
      s, alive, ev = carry
      s2 = env.step(s, plan_action(env, plan, s.obs))
      live = alive > 0
      ev = ev + jnp.where(live, jnp.stack([s2.metrics["dodged"], s2.metrics["collision"], s2.metrics["fall"]]), 0.0)
      return (s2, alive * (1.0 - s2.done), ev), None

    (_, _, ev), _ = jax.lax.scan(body, (s, jnp.ones(()), jnp.zeros(3)), None, length=T)
    return ev > 0

  dr = env.config.low_level.randomization if randomization else None
  run = randomize.vmap_over_models(env, one, dr)  # every chunk on its own models, one compilation
  return lambda keys, plans, balls, model_keys: np.asarray(
      run(jnp.asarray(model_keys), keys, jnp.asarray(plans), jnp.asarray(balls)))


def _pi_high_dir(setup: int, policy) -> pathlib.Path:
  """The π_H folder whose task.yaml names the π_L: ``policy`` (a folder or
  a shipped name), else the shipped π_H of ``setup``."""
  if setup not in eval_dodge.SETUP_FILES:
    raise ValueError(f"--setup must be 1, 2 or 3, got {setup}")
  name = policy if policy is not None else shipped.high_level(setup)
  path = policy_io.folder(name)
  if not path.is_dir():
    raise FileNotFoundError(f"--policy {name!r} is neither a folder nor a shipped policy")
  return path


def oracle(setup: int, policy=None, balls: int = 1000, seed: int = 0, randomization: bool = False,
           leads=LEADS, toward=TOWARD, lateral=LATERAL, chunk: int = 4096, episode_length: int | None = None,
           progress: bool = True) -> dict:
  """See the module docstring. ``policy``: a π_H folder or manifest name
  whose ``task.yaml`` names the π_L (default: the shipped π_H of
  ``setup``); ``chunk``: episodes simulated at once (balls x plans);
  ``episode_length``: control steps (default :func:`episode_steps`)."""
  if balls < 1:
    raise ValueError(f"--balls must be >= 1, got {balls}")
  if chunk < 1:
    raise ValueError(f"--chunk must be >= 1, got {chunk}")
  policy_dir = _pi_high_dir(setup, policy)
  cfg = eval_dodge.report_protocol(eval_dodge.setup_config(setup, eval_dodge.trained_with_overrides(policy_dir)))
  cfg = dataclasses.replace(cfg, ball_obs_noise=0.0, action_delay=0.0)
  plans = plan_grid(cfg.fix_vy, leads, toward, lateral)
  env = dodge.Dodge(cfg)
  K = len(plans)
  drawn = eval_dodge.draw_balls(env, balls, seed)  # eval.py's main episodes: their balls, keys and models
  T = int(episode_length or episode_steps(env, drawn))
  ep_keys = np.asarray(eval_dodge.episode_keys(seed, balls))
  model_keys = np.asarray(eval_dodge.model_keys(seed, balls))
  run = _runner(env, T, randomization)

  ball_of = np.repeat(np.arange(balls), K)
  plan_of = np.tile(np.arange(K), balls)
  n = len(ball_of)
  size = min(chunk, n)
  events = np.zeros((n, 3), bool)
  bar = None
  if progress:
    from tqdm import tqdm  # pylint: disable=import-outside-toplevel
    bar = tqdm(total=n, desc=f"oracle setup {setup}", unit="ep")
  for lo in range(0, n, size):
    idx = np.arange(lo, lo + size) % n  # the last chunk wraps round: one shape, one compilation
    out = run(ep_keys[ball_of[idx]], plans[plan_of[idx]], drawn[ball_of[idx]], model_keys[ball_of[idx]])
    keep = idx[:min(size, n - lo)]
    events[keep] = out[:len(keep)]
    if bar is not None:
      bar.update(len(keep))
  if bar is not None:
    bar.close()
  dodged = events[:, 0].reshape(balls, K)
  fell = events[:, 2].reshape(balls, K)
  ok = dodged & ~fell  # a plan counts only if π_L stays up through the episode
  first = np.where(ok.any(1), ok.argmax(1), -1)
  return {
      "setup": setup, "policy": str(policy_dir), "balls": balls, "seed": seed,
      "randomization": bool(randomization and cfg.low_level.randomization.enabled),
      "episode_length": T, "plans": K, "device": str(jax.devices()[0]),
      "grid": {"lead_m": list(map(float, leads)), "toward": list(map(float, toward)),
               "lateral": sorted({float(p[2]) for p in plans})},
      "dodgeable": float(ok.any(1).mean()),
      "plans_that_dodge_mean": float(ok.sum(1).mean()),
      "per_plan": [{"lead_m": float(q[0]), "toward": float(q[1]), "lateral": float(q[2]),
                    "dodge_rate": float(ok[:, k].mean())} for k, q in enumerate(plans)],
      "per_ball": [{"r0_m": float(b[0]), "speed_mps": float(b[1]), "angle_rad": float(b[2]),
                    "dodgeable": bool(f >= 0),
                    "plan": None if f < 0 else dict(zip(("lead_m", "toward", "lateral"), map(float, plans[f])))}
                   for b, f in zip(drawn, first)],
  }


def main(argv=None) -> int:
  compat.install()  # before any jax computation (cassie_mjx/compat.py)
  ap = argparse.ArgumentParser(prog="python -m cassie_mjx.tasks.dodge.oracle", description=__doc__.split("\n\n")[0])
  ap.add_argument("--setup", type=int, required=True, help="ball setup 1, 2 or 3")
  ap.add_argument("--policy", default=None, help="π_H folder or shipped name whose π_L the hops run on "
                  "(default: the shipped π_H of the setup)")
  ap.add_argument("--balls", type=int, default=1000)
  ap.add_argument("--seed", type=int, default=0, help="eval.py's --seed: the same balls")
  ap.add_argument("--randomize", action="store_true", help="each ball on its domain-randomised model, as eval.py's")
  ap.add_argument("--leads", type=float, nargs="+", default=list(LEADS), metavar="M")
  ap.add_argument("--toward", type=float, nargs="+", default=list(TOWARD), metavar="U")
  ap.add_argument("--lateral", type=float, nargs="+", default=list(LATERAL), metavar="U")
  ap.add_argument("--chunk", type=int, default=4096, help="episodes simulated at once")
  ap.add_argument("--episode-length", type=int, default=None, help="control steps (default: until every ball passed)")
  ap.add_argument("--out", default=None, help="folder for oracle.json")
  args = ap.parse_args(argv)
  try:
    res = oracle(args.setup, args.policy, args.balls, args.seed, args.randomize, args.leads, args.toward,
                 args.lateral, args.chunk, args.episode_length)
  except (ValueError, FileNotFoundError) as e:
    print(f"python -m cassie_mjx.tasks.dodge.oracle: error: {e}", file=sys.stderr)
    return 2
  print(f"setup {res['setup']}: {res['dodgeable']:.1%} of {res['balls']} balls dodgeable by some hop "
        f"({res['plans']} plans each, {'randomised' if res['randomization'] else 'nominal'} models, {res['device']})")
  if args.out:
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "oracle.json").write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out / 'oracle.json'}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
