"""Can an upright Cassie follow the hop reference's horizontal motion?

    python scripts/hop_feasibility.py [--out FILE.json] [--replay POLICY_DIR --episodes 16
                                       --runs LAUNCH:TOE_FEEDFORWARD:LOAD_SHIFT[:LANDING] ...]

Static part (numpy, seconds): for each ``jump.launch`` (``ramp``, ``pendulum``)
the centre of pressure that the reference's pelvis motion needs over planted
feet (``JumpReference.launch_cop`` / ``landing_cop``, per m/s of command),
against the reach of the sole (``reference.FOOT_HALF_LENGTH``); and the
toe-motor torque per foot that puts the centre of pressure there
(``JumpReference.toe_torque``: the launch's vertical load times the shift), against what π_L's residual can
add to the reference through the foot's PD servo (Kp x ``action_scale``); and
the largest hip and knee torques of the sideways load shift
(``JumpReference.leg_torque``).

``--replay``: runs ``eval_low_level``'s single-hop protocol (16 hops at random
(vx, vy), the nominal model with pushes on, π_L's training physics) with a π_L standing
and its residual scaled by ``alpha`` during the hop (1 = the policy, 0 = the
bare reference under PD), and prints the displacement slopes per phase as
``scripts/hop_velocity.py`` does, for each ``--runs`` entry (``jump.launch``,
``jump.toe_feedforward``, ``jump.load_shift`` and optionally
``jump.landing_feedforward``, 1 when left out), with the fall rate of the
hops whose |vx| or |vy| exceeds 0.5 m/s. docs/low_level.md ("Dynamics of
the horizontal motion") quotes both.
"""
import argparse
import dataclasses
import json

import numpy as np

from cassie_mjx.sim import scene
from cassie_mjx.tasks.low_level import env as low_level
from cassie_mjx.tasks.low_level import reference


def static(launch: str, foot_placement: float = 1.0) -> dict:
  cfg = reference.JumpConfig(launch=launch, foot_placement=foot_placement)
  ref = reference.make_jump_reference(cfg)
  env_cfg = low_level.LowLevelConfig()
  m = scene.make_model()
  torque = np.abs(ref.toe_torque[:ref.flight[0]])  # N m per foot per m/s, up to take-off
  foot = [i for i in range(m.nu) if m.actuator(i).name.endswith("foot")][0]
  kp = float(m.actuator_gainprm[foot, 0] * m.actuator_gear[foot, 0])
  reach = kp * env_cfg.action_scale
  return {
      "launch": launch, "foot_half_length_m": reference.FOOT_HALF_LENGTH,
      "launch_cop_m_per_mps": ref.launch_cop.round(4).tolist(),
      "landing_cop_m_per_mps": ref.landing_cop.round(4).tolist(),
      "launch_cop_max_m_per_mps": float(np.abs(ref.launch_cop).max()),
      "landing_cop_max_m_per_mps": float(np.abs(ref.landing_cop).max()),
      "toe_torque_max_Nm_per_mps": float(torque.max()),
      # jump.load_shift's torques (hip roll, hip pitch, knee; the largest of the two legs)
      "leg_torque_max_Nm_per_mps": dict(zip(("hip_roll", "hip_pitch", "knee"),
                                            np.abs(ref.leg_torque[:, [0, 2, 3]]).max(axis=0).round(2).tolist())),
      "foot_kp_Nm_per_rad": kp, "residual_toe_torque_Nm": reach,
      # The speed at which the launch's torque need meets the residual's reach.
      "speed_within_residual_mps": float(reach / torque.max()),
      "speed_within_sole_mps": float(reference.FOOT_HALF_LENGTH / np.abs(ref.launch_cop).max()),
  }


def replay(policy_dir, launch: str, alphas, episodes: int = 16, seed: int = 0,
           toe_feedforward: float = 0.0, load_shift: float = 0.0, landing_feedforward: float = 1.0,
           recover_time: float | None = None) -> list[dict]:
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel
  from cassie_mjx.tasks.low_level import evaluate as ev  # pylint: disable=import-outside-toplevel
  from cassie_mjx import policy as policy_io  # pylint: disable=import-outside-toplevel
  from cassie_mjx.sim import robot
  cfg = ev.with_scene(ev.env_config_for(policy_dir),
                      scene.parse_overrides(["cone=elliptic", "with_ball=false", "preset=reduced"]))
  cfg = dataclasses.replace(cfg, jump=dataclasses.replace(cfg.jump, foot_placement=1.0, launch=launch,
                                                          toe_feedforward=toe_feedforward, load_shift=load_shift,
                                                          landing_feedforward=landing_feedforward))
  if recover_time is not None:
    cfg = dataclasses.replace(cfg, jump=dataclasses.replace(cfg.jump, recover_time=recover_time))
  env = low_level.LowLevel(cfg)
  act = policy_io.load_frozen(policy_dir, observation_size=env.observation_size)
  sps = 1.0 / env.dt
  script = ev._script("hop", episodes, np.random.default_rng(seed), sps, env.n_jump)  # pylint: disable=protected-access
  lay = env.layout

  @jax.jit
  def run(alpha, cmds_all):
    def one(key, cmds):
      def body(s, c):
        a = act(s.obs) * jnp.where(s.info["mode"] == 1, alpha, 1.0)
        s2 = env.command_step(s, a, c[0] > 0.5, c[1:])
        feet = robot.feet_pos(lay, s2.pipeline_state)[:, 2] - reference.FOOT_SITE_REST
        return s2, {"fall": s2.done, "feet": feet, "xy": s2.pipeline_state.qpos[0:2]}
      return jax.lax.scan(body, env.reset_standing(key), cmds)[1]
    return jax.vmap(one)(jax.random.split(jax.random.PRNGKey(seed), episodes), cmds_all)

  start, (first, last) = int(sps), env.ref.flight
  out = []
  for alpha in alphas:
    traj = jax.tree.map(np.asarray, run(jnp.float32(alpha), jnp.asarray(script)))
    hop, v_cmd, _ = ev.hop_metrics(env, traj, script, sps)
    slopes = {}
    for name, (a, b) in {"push": (0, first), "flight": (first, last + 1), "landing": (last + 1, env.n_jump)}.items():
      d = traj["xy"][:, start - 1 + b] - traj["xy"][:, start - 1 + a]
      slopes[name] = [float(np.polyfit(v_cmd[:, i], d[:, i], 1)[0]) for i in range(2)]
    fell = traj["fall"].max(axis=1) > 0
    fast = {f"fall_rate_abs_v{ax}_above_0.5": [float(fell[b].mean()) if b.any() else float("nan"), int(b.sum())]
            for ax, b in (("x", np.abs(v_cmd[:, 0]) > 0.5), ("y", np.abs(v_cmd[:, 1]) > 0.5))}
    r = {"launch": launch, "toe_feedforward": toe_feedforward, "load_shift": load_shift,
         "recover_time": env.config.jump.recover_time,
         "landing_feedforward": landing_feedforward, "alpha": float(alpha), "episodes": episodes, **fast,
         **{k: hop[k] for k in ("landing_success", "velocity_error", "velocity_gain", "foot_clearance_m")},
         "slopes_m_per_mps": slopes,
         "reference_push_travel_m_per_mps": float(env.ref.travel[first - 1])}
    print(json.dumps(r), flush=True)
    out.append(r)
  return out


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--out", default=None)
  p.add_argument("--replay", default=None, metavar="POLICY_DIR")
  p.add_argument("--alphas", type=float, nargs="+", default=[1.0, 0.0])
  p.add_argument("--episodes", type=int, default=16)
  p.add_argument("--recover-time", type=float, default=None,
                 help="jump.recover_time of the replays (default: the policy's own, 0.45 s for the shipped π_L)")
  p.add_argument("--runs", nargs="+", default=["ramp:0:0", "pendulum:0:0", "pendulum:1:0"],
                 metavar="LAUNCH:TOE:SHIFT[:LANDING]",
                 help="references to replay: jump.launch, jump.toe_feedforward, jump.load_shift "
                      "[, jump.landing_feedforward (default 1)]")
  a = p.parse_args(argv)
  res = {"static": [static(launch) for launch in reference.LAUNCHES]}
  for r in res["static"]:
    print(f"{r['launch']:>8}: centre of pressure {r['launch_cop_max_m_per_mps']:.3f} m (launch), "
          f"{r['landing_cop_max_m_per_mps']:.3f} m (landing) per m/s, the sole reaches {r['foot_half_length_m']} m; "
          f"toe torque {r['toe_torque_max_Nm_per_mps']:.1f} N m per foot per m/s, the residual adds "
          f"{r['residual_toe_torque_Nm']:.1f} N m: within the sole up to {r['speed_within_sole_mps']:.2f} m/s, "
          f"within the residual up to {r['speed_within_residual_mps']:.2f} m/s")
  if a.replay:
    res["replay"] = []
    for spec in a.runs:
      try:
        launch, toe, shift, *landing = spec.split(":")
        toe, shift, landing = float(toe), float(shift), float(landing[0]) if landing else 1.0
        if len(spec.split(":")) > 4:
          raise ValueError
      except ValueError:
        p.error(f"--runs entry {spec!r} is not LAUNCH:TOE_FEEDFORWARD:LOAD_SHIFT[:LANDING] (e.g. pendulum:1:0)")
      res["replay"] += replay(a.replay, launch, a.alphas, a.episodes, toe_feedforward=toe, load_shift=shift,
                              landing_feedforward=landing, recover_time=a.recover_time)
  if a.out:
    with open(a.out, "w") as f:
      json.dump(res, f, indent=1)


if __name__ == "__main__":
  from cassie_mjx import compat
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  main()
