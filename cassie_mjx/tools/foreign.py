"""Drive the MJX Cassie with a converted foreign policy (``convert_torch``).

A policy trained in another framework observes its own vector, built by its
training code in its own order, and its actions mean what that code made of
them (usually motor-position targets for the PD servos). Running it here
takes two functions that translate:

* an observation mapping ``observe(readings) -> obs``: ``readings`` is a dict
  of this project's sensors (:func:`readings`, every entry a 1-D array; see
  :data:`READINGS`), ``obs`` the actor's input vector of the folder's
  ``observation_size``. It runs inside ``jit``: write it with ``jax.numpy``.
* an action mapping ``targets(action, readings) -> (10,)`` motor-position
  targets in rad, motors in ``robot.MOTOR_NAMES`` order. The default,
  :func:`neutral_offsets`, adds the action to the neutral standing pose
  ``robot.NEUTRAL_MOTORS``.

:func:`drive` runs one env for ``seconds`` at the control rate: each control
step reads the sensors, maps them, runs the network (an LSTM's hidden state
carried), maps its action to targets, and holds them for the control period
while MuJoCo's joint PD servos (the scene's ``kp``, ``kd``, torque-limited)
track them at every physics step. The PD gains and the control rate are the
scene's and the core's: set them to what the actor was trained with
(:func:`core_config`, e.g. ``OSU_KP``/``OSU_KD``). docs/pytorch_import.md
has a worked example (``tests/test_foreign.py`` runs it).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from cassie_mjx import policy as policy_io
from cassie_mjx.sim import robot, scene
from cassie_mjx.tasks import base

# The readings an observation mapping gets, with their sizes. Motor order:
# robot.MOTOR_NAMES (left hip roll, hip yaw, hip pitch, knee, foot, then the
# right leg); passive joints: robot.PASSIVE_NAMES (left shin, tarsus, heel
# spring, then the right leg).
READINGS = {
    "quat": 4,          # pelvis orientation (w, x, y, z), world frame: the IMU's
    "gravity": 3,       # unit gravity direction in the pelvis frame ((0, 0, -1) upright)
    "gyro": 3,          # pelvis angular velocity, pelvis frame
    "linvel": 3,        # pelvis linear velocity, pelvis frame (a state estimator's output)
    "world_linvel": 3,  # pelvis linear velocity, world frame
    "height": 1,        # pelvis height above the floor (m; simulator truth, a state estimator's on the robot)
    "motor_pos": 10,    # motor joint angles (rad)
    "motor_vel": 10,    # motor joint velocities (rad/s)
    "passive_pos": 6,   # shin, tarsus, heel-spring angles (rad)
    "passive_vel": 6,   # their velocities (rad/s)
    "time": 1,          # seconds since the start (for a clock input)
    "last_action": None,  # the network's previous action (zeros at the start), of the policy's action_size
}

# OSU apex's joint PD gains per leg [hip roll, hip yaw, hip pitch, knee, foot]
# (output side), for actors trained with them.
OSU_KP = (100.0, 100.0, 88.0, 96.0, 50.0)
OSU_KD = (10.0, 10.0, 8.0, 9.6, 5.0)


def core_config(kp=None, kd=None, ctrl_dt: float = 1.0 / 30.0, **scene_fields) -> base.CoreConfig:
  """The physics a foreign actor runs on: the default scene without the
  ball, with PD gains ``kp``, ``kd`` (5 per leg; default: the scene's) and
  the control period ``ctrl_dt`` (s). ``scene_fields``: further
  ``scene.SceneConfig`` fields."""
  gains = {k: tuple(float(x) for x in v) for k, v in (("kp", kp), ("kd", kd)) if v is not None}
  return base.CoreConfig(scene=scene.SceneConfig(with_ball=False, **gains, **scene_fields), ctrl_dt=ctrl_dt)


class PDLoop(base.CassieEnv):
  """The bare PD loop as a Brax env: the action is the 10 motor-position
  targets (rad); the observation is ``robot.proprioception``; an episode
  starts at the home pose, at rest, and ends on a fall or diverged physics."""

  def reset(self, rng: jax.Array) -> base.State:
    del rng
    qpos = jnp.asarray(self.layout.home_qpos)
    data = self.init_data(qpos, jnp.zeros(self.mj_model.nv))
    zero = jnp.zeros(())
    return base.State(data, robot.proprioception(self.layout, data), zero, zero,
                      {"fall": zero, "diverged": zero}, {})

  def step(self, state: base.State, action: jax.Array) -> base.State:
    data = self.physics_step(state.pipeline_state, action)
    fall = self.fallen(data).astype(jnp.float32)
    return self.finish_step(state, data, robot.proprioception(self.layout, data), jnp.zeros(()), fall,
                            {"fall": fall}, state.info)


@functools.lru_cache(maxsize=4)
def pd_loop(core: base.CoreConfig) -> PDLoop:
  """One :class:`PDLoop` per core config (its compiled rollouts are reused)."""
  return PDLoop(core)


def readings(env: base.CassieEnv, data, time, last_action) -> dict[str, jax.Array]:
  """This project's sensors in ``data``, named as in :data:`READINGS`."""
  lay = env.layout
  return {
      "quat": robot.pelvis_quat(lay, data), "gravity": robot.gravity_in_pelvis(lay, data),
      "gyro": robot.pelvis_angvel(lay, data), "linvel": robot.pelvis_linvel(lay, data),
      "world_linvel": data.qvel[0:3], "height": data.qpos[2:3],
      "motor_pos": robot.motor_pos(lay, data), "motor_vel": robot.motor_vel(lay, data),
      "passive_pos": robot.passive_pos(lay, data), "passive_vel": robot.passive_vel(lay, data),
      "time": jnp.reshape(time, (1,)), "last_action": last_action,
  }


def neutral_offsets(action, readings_):  # pylint: disable=unused-argument
  """Motor targets = the neutral standing pose + ``action`` (rad)."""
  return jnp.asarray(robot.NEUTRAL_MOTORS, jnp.float32) + action


@dataclasses.dataclass(frozen=True)
class Trajectory:
  """What :func:`drive` recorded: ``n`` control steps of ``dt`` seconds.
  ``qpos``/``qvel`` hold the start and the state after every step
  (``n + 1`` rows); ``observations``, ``actions`` and ``targets`` what the
  network saw, gave and the PD servos got at each step."""
  dt: float
  qpos: np.ndarray          # (n + 1, nq)
  qvel: np.ndarray          # (n + 1, nv)
  observations: np.ndarray  # (n, observation_size)
  actions: np.ndarray       # (n, action_size)
  targets: np.ndarray       # (n, 10), after clipping to the actuators' ranges
  fell: np.ndarray          # (n,) bool: fallen after the step (pelvis low or tilted)

  @property
  def finite(self) -> bool:
    return bool(np.isfinite(self.qpos).all() and np.isfinite(self.qvel).all())

  def summary(self) -> str:
    n = len(self.actions)
    fall = f"fell at {self.dt * (int(np.argmax(self.fell)) + 1):.2f} s" if self.fell.any() else "no fall"
    return (f"{n} control steps ({n * self.dt:.2f} s at {1 / self.dt:.1f} Hz): states "
            f"{'finite' if self.finite else 'NOT finite'}; {fall}; pelvis height {self.qpos[-1, 2]:.3f} m; "
            f"largest |action| {np.abs(self.actions).max():.3f}")


def _check_mappings(env, spec, observe, targets):
  """Trace both mappings once, before anything compiles: their outputs must
  have the sizes the network and the motors need."""
  if targets is neutral_offsets and spec.action_size != 10:
    raise ValueError(f"action mapping neutral_offsets adds the action to the 10 neutral motor angles, but the "
                     f"policy has {spec.action_size} actions: pass an action mapping of its own")
  data = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).pipeline_state
  r = jax.eval_shape(lambda d: readings(env, d, 0.0, jnp.zeros(spec.action_size)), data)
  checks = ((observe, "observation", (r,), (spec.observation_size,), "the policy's observation_size"),
            (targets, "action", (jax.ShapeDtypeStruct((spec.action_size,), jnp.float32), r), (10,),
             "motor targets"))
  for fn, kind, args, want, what in checks:
    name = getattr(fn, "__name__", repr(fn))
    try:
      out = jax.eval_shape(fn, *args)
    except (TypeError, ValueError, KeyError, IndexError) as e:
      raise ValueError(f"{kind} mapping {name} fails on this project's readings "
                       f"({type(e).__name__}: {' '.join(str(e).split())[:200]}); the readings are "
                       f"{', '.join(READINGS)}") from None
    shape = getattr(out, "shape", type(out).__name__)
    if shape != want:
      raise ValueError(f"{kind} mapping {name} returns shape {shape}, expected {want}: {what}")


@functools.lru_cache(maxsize=8)
def _rollout(env: PDLoop, spec: policy_io.PolicySpec, observe, targets, n: int):
  """The jitted rollout of ``n`` control steps; the parameters are an
  argument, so networks of one spec share one compilation."""

  def act(bundle, carry, obs):
    if spec.kind == "lstm":
      return policy_io.apply_lstm(spec, bundle, carry, obs)
    return carry, policy_io.apply_mlp(spec, bundle, obs)

  lo, hi = (jnp.asarray(env.mj_model.actuator_ctrlrange[:, i], jnp.float32) for i in (0, 1))

  def run(bundle):
    state = env.reset(jax.random.PRNGKey(0))
    carry = policy_io.make_module(spec).initial_carry() if spec.kind == "lstm" else ()

    def control_step(c, k):
      state, carry, last = c
      r = readings(env, state.pipeline_state, k * env.dt, last)
      obs = observe(r)
      carry, action = act(bundle, carry, obs)
      target = jnp.clip(targets(action, r), lo, hi)
      state = env.step(state, target)
      d = state.pipeline_state
      return (state, carry, action), (d.qpos, d.qvel, obs, action, target, state.metrics["fall"] > 0)

    start = state.pipeline_state
    _, out = jax.lax.scan(control_step, (state, carry, jnp.zeros(spec.action_size)), jnp.arange(n))
    return start.qpos, start.qvel, out

  return jax.jit(run)


def drive(policy_dir, observe: Callable, targets: Callable = neutral_offsets, seconds: float = 2.0,
          core: base.CoreConfig | None = None) -> Trajectory:
  """Runs the policy folder ``policy_dir`` (e.g. written by
  ``convert_torch``) on one MJX Cassie, standing at the home pose at rest,
  for ``seconds`` at the control rate through the PD loop; see the module
  docstring for ``observe`` and ``targets``. ``core``: the physics and
  control period (default: :func:`core_config`)."""
  spec, bundle = policy_io.load(policy_dir)
  if spec.output == "tanh_normal":
    raise ValueError(f"{policy_dir}: a tanh_normal policy is one of this project's; drive runs foreign "
                     "(converted) policies, whose outputs are linear or tanh")
  if not seconds > 0:
    raise ValueError(f"seconds must be > 0, got {seconds}")
  env = pd_loop(core if core is not None else core_config())
  _check_mappings(env, spec, observe, targets)
  n = max(1, int(round(seconds / env.dt)))
  q0, v0, (qpos, qvel, obs, actions, target, fell) = _rollout(env, spec, observe, targets, n)(
      jax.tree.map(jnp.asarray, bundle))
  return Trajectory(env.dt, np.vstack([q0[None], qpos]), np.vstack([v0[None], qvel]), np.asarray(obs),
                    np.asarray(actions), np.asarray(target), np.asarray(fell))
