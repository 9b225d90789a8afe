"""Friction cones: how the floor's friction coefficient softens the contact, and a π_L standing on it.

    python scripts/friction_cones.py [--policy PI_L] [--envs 16] [--dr-envs 256] [--c-episodes 4]
                                     [--json docs/friction_cones_cpu.json]

The randomised foot-floor friction spans [0.3, 3.0] (CASSIE_FACTS). Under
MuJoCo's pyramidal friction cones a contact's regulariser R grows with its
friction coefficient, so the same floor is stiff at 0.3 and soft at 3.0;
elliptic cones keep the normal softness whatever the friction. Measured,
for each cone (``scene.cone``), with ``--policy`` (a π_L folder or shipped
name; default: the manifest's default π_L) where a π_L stands:

1. ``R``: MuJoCo's regulariser of a foot-floor contact row at the home pose,
   per friction coefficient (C MuJoCo).
2. ``drop``: a 15 kg capsule (0.2 m long, 2 cm radius) dropped 4 cm onto
   the floor, C MuJoCo: its deepest penetration and its depth after 1 s
   (mm), per friction coefficient; not Cassie, the floor alone.
3. ``pd_hold_z``: the pelvis height after 0.5 s of joint PD holding the home
   pose (C MuJoCo), per friction coefficient.
4. ``stand``: π_L standing 10 s in MJX, domain randomisation and
   pushes off, ``--envs`` episodes per friction coefficient.
5. ``stand_c``: the same in C MuJoCo (``sim2sim``'s task code around
   ``mj_step``), ``--c-episodes`` per friction coefficient, the time of each
   fall (None: stood), with 4 and with 100 solver iterations.
6. ``stand_dr``: the evaluation's standing protocol (domain randomisation
   and pushes on, as ``eval_low_level``), ``--dr-envs`` episodes, with the
   randomised friction of every episode that fell.

Both shipped π_L train on elliptic cones (configs/low_level_pendulum.yaml);
``eval_low_level --scene cone=pyramidal`` measures a π_L's figures on
pyramidal ones.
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
import mujoco
import numpy as np

from cassie_mjx import policy as policy_io
from cassie_mjx import shipped
from cassie_mjx.sim import randomize, robot, scene
from cassie_mjx.tasks.low_level import env as low_level
from cassie_mjx.tasks.low_level import evaluate as eval_low_level

POLICY = shipped.default_low_level()  # --policy
FRICTIONS = (0.3, 1.0, 2.0, 2.8, 3.0)


DROP_XML = """<mujoco><option timestep="{dt}" iterations="4" ls_iterations="6" cone="{cone}"/>
<worldbody><geom name="floor" type="plane" size="0 0 1" contype="0" conaffinity="0"/>
<body pos="0 0 0.06"><freejoint/><geom name="bar" type="capsule" fromto="-0.1 0 0 0.1 0 0" size="0.02"
 mass="15" contype="0" conaffinity="0"/></body></worldbody>
<contact><pair geom1="floor" geom2="bar" condim="3" friction="{mu} {mu} 0.005 0.0001 0.0001"/></contact></mujoco>"""


def drop(cone: str, mu: float) -> dict:
  """The floor alone: a capsule dropped 4 cm (contact solref/solimp at MuJoCo's defaults)."""
  m = mujoco.MjModel.from_xml_string(DROP_XML.format(dt=scene.SceneConfig().timestep, cone=cone, mu=mu))
  d = mujoco.MjData(m)
  depth = []
  for _ in range(int(round(1.0 / m.opt.timestep))):
    mujoco.mj_step(m, d)
    depth.append(0.02 - d.qpos[2])
  return {"deepest_mm": round(1e3 * float(max(depth)), 2), "after_1s_mm": round(1e3 * float(depth[-1]), 2)}


def pd_hold_z(cone: str, mu: float, seconds: float = 0.5) -> float:
  m, d = robot.home_hold_on(cone, mu)
  for _ in range(int(round(seconds / m.opt.timestep))):
    mujoco.mj_step(m, d)
  return float(d.qpos[2])


def _env(cone: str, dr: bool) -> low_level.LowLevel:
  cfg = eval_low_level.with_scene(eval_low_level.env_config_for(POLICY), {"cone": cone})
  if not dr:
    cfg = dataclasses.replace(cfg, randomization=randomize.DomainRandomization(enabled=False), push_prob=0.0)
  return low_level.LowLevel(cfg)


def stand_per_friction(cone: str, n: int, seconds: float = 10.0) -> dict:
  """Standing with DR and pushes off, the foot friction fixed per group."""
  env = _env(cone, dr=False)
  act = policy_io.load_frozen(POLICY, observation_size=env.observation_size)
  foot_pairs = scene.foot_floor_pair_ids(env.mj_model)
  T = int(round(seconds / env.dt))
  no_jump, zero_v = jnp.array(False), jnp.zeros(2)

  def episode(sys_, key):
    env.sys = sys_
    s = env.reset_standing(key)

    def body(s, _):
      s2 = env.command_step(s, act(s.obs), no_jump, zero_v)
      return s2, s2.done

    return jax.lax.scan(body, s, None, length=T)[1]

  base = env.sys
  fr = jnp.stack([base.pair_friction.at[foot_pairs, 0:2].set(mu) for mu in FRICTIONS for _ in range(n)])
  axes = jax.tree.map(lambda _: None, base).tree_replace({"pair_friction": 0})
  keys = jax.random.split(jax.random.PRNGKey(0), n * len(FRICTIONS))
  try:
    done = np.asarray(jax.jit(jax.vmap(episode, in_axes=(axes, 0)))(base.tree_replace({"pair_friction": fr}), keys))
  finally:
    env.sys = base
  out = {}
  for i, mu in enumerate(FRICTIONS):
    fell = done[i * n:(i + 1) * n].max(1) > 0
    out[str(mu)] = float(1.0 - fell.mean())
  return out


def stand_c(cone: str, n: int, seconds: float = 10.0, iterations=(4, 100)) -> dict:
  """C MuJoCo standing with DR and pushes off: {iterations: {mu: [fall time s or None]}}."""
  from mujoco import mjx  # pylint: disable=import-outside-toplevel
  from cassie_mjx.tools import sim2sim  # pylint: disable=import-outside-toplevel
  env = _env(cone, dr=False)
  act = policy_io.load_frozen(POLICY, observation_size=env.observation_size)
  no_jump, zero_v = jnp.array(False), jnp.zeros(2)
  reset = jax.jit(env.reset_standing)
  plan = jax.jit(lambda s: env.plan_step(s, act(s.obs), no_jump, zero_v))
  complete = jax.jit(env.complete_step)
  keys = jax.random.split(jax.random.PRNGKey(0), n)
  m = env.mj_model
  out = {}
  for it in iterations:
    m.opt.iterations, m.opt.ls_iterations = it, max(6, it // 2)
    out[str(it)] = {}
    for mu in FRICTIONS:
      scene.set_foot_friction(m, mu)
      falls = []
      for e in range(n):
        s = reset(keys[e])
        d = sim2sim._c_data(m, s.pipeline_state)  # pylint: disable=protected-access
        fall = None
        for t in range(int(round(seconds / env.dt))):
          p = plan(s)
          sim2sim._c_period(env, d, p)  # pylint: disable=protected-access
          s = complete(s, p, mjx.put_data(m, d))
          if s.done:
            fall = round((t + 1) * env.dt, 2)
            break
        falls.append(fall)
      out[str(it)][str(mu)] = falls
  return out


def stand_dr(cone: str, n: int, seed: int = 0) -> dict:
  """``eval_low_level``'s standing protocol (DR and pushes on)."""
  env = _env(cone, dr=True)
  act = policy_io.load_frozen(POLICY, observation_size=env.observation_size)
  script = eval_low_level._script("stand", n, np.random.default_rng(seed), 1.0 / env.dt, env.n_jump)  # pylint: disable=protected-access
  tr = eval_low_level.rollout(env, act, script, seed)
  fell = tr["fall"].max(-1) > 0
  # The same models as the rollout's (eval_low_level.rollout draws them from seed + 1).
  fn = randomize.make_randomization_fn(env.config.randomization, env.mj_model)
  sys_v, _ = fn(env.sys, jax.random.split(jax.random.PRNGKey(seed + 1), n))
  foot_pairs = scene.foot_floor_pair_ids(env.mj_model)
  mu = np.asarray(sys_v.pair_friction[:, foot_pairs[0], 0])
  return {"episodes": n, "stand_success": float(1.0 - fell.mean()),
          "friction_of_the_fallen": sorted(round(float(x), 3) for x in mu[fell]),
          "episodes_above_2.8": int((mu > 2.8).sum())}


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("--policy", default=None, help="the π_L: a folder or a shipped name (default: the manifest's)")
  ap.add_argument("--envs", type=int, default=16, help="episodes per friction coefficient (no DR)")
  ap.add_argument("--dr-envs", type=int, default=256, help="episodes of the randomised standing protocol (0: skip)")
  ap.add_argument("--c-episodes", type=int, default=4, help="C MuJoCo episodes per friction coefficient (0: skip)")
  ap.add_argument("--cones", default="pyramidal,elliptic")
  ap.add_argument("--json", default=None)
  args = ap.parse_args(argv)
  global POLICY  # pylint: disable=global-statement  (read by the measurements above)
  POLICY = args.policy or POLICY
  res = {"policy": POLICY, "device": str(jax.devices()[0]), "frictions": list(FRICTIONS), "cones": {}}
  for cone in args.cones.split(","):
    t = time.time()
    r = {"R": {str(mu): robot.foot_contact_R(cone, mu) for mu in FRICTIONS},
         "drop": {str(mu): drop(cone, mu) for mu in FRICTIONS},
         "pd_hold_z": {str(mu): pd_hold_z(cone, mu) for mu in FRICTIONS}}
    print(cone, "R", {k: round(v, 4) for k, v in r["R"].items()}, flush=True)
    print(cone, "drop test (mm)", r["drop"], flush=True)
    print(cone, "PD hold z after 0.5 s", {k: round(v, 3) for k, v in r["pd_hold_z"].items()}, flush=True)
    if args.envs:
      r["stand"] = stand_per_friction(cone, args.envs)
      print(cone, f"stand 10 s, no DR, {args.envs} per friction", r["stand"], flush=True)
    if args.c_episodes:
      r["stand_c"] = stand_c(cone, args.c_episodes)
      print(cone, f"stand 10 s in C MuJoCo, no DR, {args.c_episodes} per friction", r["stand_c"], flush=True)
    if args.dr_envs:
      r["stand_dr"] = stand_dr(cone, args.dr_envs)
      print(cone, "stand 10 s, DR and pushes", r["stand_dr"], flush=True)
    r["wall_s"] = time.time() - t
    res["cones"][cone] = r
  if args.json:
    pathlib.Path(args.json).write_text(json.dumps(res, indent=2))
  return res


if __name__ == "__main__":
  from cassie_mjx import cache, compat
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  cache.enable()
  main(sys.argv[1:])
