"""The batched Cassie environment core shared by every task.

A task is a subclass of :class:`CassieEnv` that implements ``reset(rng)`` and
``step(state, action)`` as pure functions over an explicit
``brax.envs.base.State`` (physics in ``state.pipeline_state``, an
``mjx.Data``). The core provides what every task needs:

* the compiled scene (``self.mj_model`` for C MuJoCo and rendering,
  ``self.sys`` for MJX; Brax's domain-randomisation wrapper swaps ``sys``,
  on a shallow copy of the env (:func:`wrap_for_training`). A task whose
  ``sys`` lives in another object, as :class:`~cassie_mjx.tasks.dodge.env.Dodge`'s
  lives in its low level, copies that object in ``__copy__`` too);
* :meth:`physics_step`: motor-position targets -> joint PD at the physics rate
  (MuJoCo affine actuators, torque-limited) for ``n_substeps`` physics steps;
* the 30 Hz control period (``n_substeps = round(ctrl_dt / timestep)``);
* random pushes (``xfrc_applied`` on the pelvis) as a hook for robustness.

Batching, episodes, auto-reset and domain randomisation come from Brax's own
wrappers (:func:`wrap_for_training`); tasks are written for a single env.
One addition (:class:`AutoResetWrapper`): Brax's auto-reset puts back an
ended episode's physics and observation but not its ``info``, where a task
keeps state of its own.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from typing import Callable

import jax
import jax.numpy as jnp
import mujoco
from brax.envs import base as brax_base
from brax.envs.wrappers import training as brax_training
from mujoco import mjx

from cassie_mjx.sim import ball as ballmod  # ``ball``: init_data's argument
from cassie_mjx.sim import robot
from cassie_mjx.sim import scene

State = brax_base.State
MAX_QVEL = 1e3  # rad/s or m/s: beyond this the physics has blown up


# MJX's physics, each function jitted once per process and called from the
# tasks' (traced) code. Tracing MJX's Python (its kinematic-tree scans, the
# collision table, the solver) takes 10-30 s per program on a 2-core CPU;
# JAX caches a nested jit's traced jaxpr by its argument shapes, so the
# reset, the env step, the PPO epoch and the evaluation rollout of a
# process -- and every task on the same scene -- trace it once. XLA inlines
# the call: on the CPU, 15 steps of 64 envs gave bit-identical states with
# and without the nesting (docs/performance.md, "Tracing MJX once per
# process").
_mjx_step = jax.jit(mjx.step)


@jax.jit
def _mjx_light_forward(sys: mjx.Model, data: mjx.Data) -> mjx.Data:
  """Kinematics, centre of mass and contacts: what a reset's observation reads."""
  return mjx.collision(sys, mjx.com_pos(sys, mjx.kinematics(sys, data)))


@dataclasses.dataclass(frozen=True)
class CoreConfig:
  """Physics and control-rate settings common to all Cassie tasks."""
  scene: scene.SceneConfig = dataclasses.field(default_factory=scene.SceneConfig)  # the physics
  ctrl_dt: float = 1.0 / 30.0  # s, control period, run as round(ctrl_dt / scene.timestep) physics steps

  def __post_init__(self):
    if not self.ctrl_dt > 0:
      raise ValueError(f"ctrl_dt must be > 0 s, got {self.ctrl_dt}")
    if self.ctrl_dt < self.scene.timestep:
      raise ValueError(f"ctrl_dt ({self.ctrl_dt}) must be >= scene.timestep ({self.scene.timestep})")


class CassieEnv(brax_base.Env):
  """Base class of the Cassie tasks (single-env, pure-functional)."""

  def __init__(self, core: CoreConfig):
    self.core = core
    self.mj_model: mujoco.MjModel = scene.make_model(core.scene)
    # On this process's own device: MJX's default is jax.devices()[0], which
    # in a multi-host run is process 0's device for every process.
    self.sys: mjx.Model = mjx.put_model(self.mj_model, device=jax.local_devices()[0])
    self.layout = robot.Layout.from_model(self.mj_model)
    self.n_substeps = max(1, int(round(core.ctrl_dt / core.scene.timestep)))
    self._ctrl_lo = jnp.asarray(self.mj_model.actuator_ctrlrange[:, 0])
    self._ctrl_hi = jnp.asarray(self.mj_model.actuator_ctrlrange[:, 1])
    self._pelvis_body = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")

  # -- Brax Env interface ---------------------------------------------------
  @property
  def dt(self) -> float:
    """Control period actually simulated (n_substeps x timestep)."""
    return self.n_substeps * float(self.mj_model.opt.timestep)

  @property
  def action_size(self) -> int:
    return self.mj_model.nu

  @property
  def backend(self) -> str:
    return "mjx"

  @property
  def observation_size(self):
    rng = jax.random.PRNGKey(0)
    return jax.eval_shape(self.reset, rng).obs.shape[-1]

  # -- physics --------------------------------------------------------------
  def init_data(self, qpos: jax.Array, qvel: jax.Array, ball=None) -> mjx.Data:
    """mjx.Data at (qpos, qvel) with what a reset's observation reads: the
    kinematics (body and site poses) and the contact list. ``ball``: an
    optional (position, velocity[, size]) of the ball (``ball.set_ball``).

    The dynamics (mass matrix, constraints, the solve) are left out on
    purpose: ``mjx.step`` recomputes all of them from qpos, qvel and ctrl
    and reads nothing else that ``mjx.forward`` would have set (the
    solver's warm start stays zero either way), so a rollout from here is
    bit-identical to one from ``mjx.forward``
    (``test_light_reset_data_steps_like_a_forward_one``), and a reset
    compiles in about half the time (64 envs on the 2-core CPU: 29 s
    against 52 s). This matters most where a reset sits inside the step
    (``ppo.fresh_resets``)."""
    data = mjx.make_data(self.sys)
    data = data.replace(qpos=qpos, qvel=qvel, ctrl=qpos[self.layout.motor_qpos])
    if ball is not None:
      data = ballmod.set_ball(self.layout, data, *ball)
    return _mjx_light_forward(self.sys, data)

  def physics_step(self, data: mjx.Data, motor_targets: jax.Array,
                   push: jax.Array | None = None) -> mjx.Data:
    """Advances one control period holding the PD targets fixed.

    ``motor_targets`` are the 10 desired motor joint angles (rad), clipped to
    the joint ranges; the PD law and the torque limits run inside MuJoCo at
    every physics step. ``push`` is an optional 6-vector (force, torque)
    applied to the pelvis during the period.
    """
    return self.physics_step_watching(data, motor_targets, push)[0]

  def physics_step_watching(self, data: mjx.Data, motor_targets: jax.Array,
                            push: jax.Array | None = None,
                            watch: Callable[[mjx.Data], jax.Array] | None = None, sys=None):
    """:meth:`physics_step` that also returns whether ``watch(data)`` (a
    boolean) held after any of its physics steps: ``(data, seen)``. Events
    shorter than a control period (a foot grazing the ball for 10 ms) are
    seen here, not only in the period's last physics step. ``sys``: the
    model to step (default ``self.sys``; a task whose object has its own
    size each episode passes ``ball.sized_model``'s)."""
    sys = self.sys if sys is None else sys
    ctrl = jnp.clip(motor_targets, self._ctrl_lo, self._ctrl_hi)
    data = data.replace(ctrl=ctrl)
    if push is not None:
      xfrc = jnp.zeros_like(data.xfrc_applied).at[self._pelvis_body].set(push)
      data = data.replace(xfrc_applied=xfrc)

    lay, dt = self.layout, float(self.mj_model.opt.timestep)

    def body(_, carry):
      d, seen = carry
      d = ballmod.roll_ball(lay, _mjx_step(sys, d), dt)
      return d, (seen | watch(d)) if watch is not None else seen

    return jax.lax.fori_loop(0, self.n_substeps, body, (data, jnp.zeros((), bool)))

  # -- helpers for tasks ------------------------------------------------------
  def ball_touch(self, data) -> jax.Array:
    """The ball touches Cassie in this physics step (the report's
    termination); tasks watch it after every physics step
    (``physics_step_watching(..., watch=self.ball_touch)``). Reads an
    mjx.Data or a C ``mujoco.MjData`` alike."""
    return ballmod.ball_contact(self.layout, data)

  def diverged(self, data: mjx.Data) -> jax.Array:
    """Non-finite or exploding physics (|qvel| > ``MAX_QVEL``) in this env."""
    q = jnp.concatenate([data.qpos, data.qvel])
    return ~jnp.all(jnp.isfinite(q)) | (jnp.max(jnp.abs(data.qvel)) > MAX_QVEL)

  def finish_step(self, state: State, data: mjx.Data, obs, reward, done, metrics, info) -> State:
    """The one exit of every task's ``step``: an env whose physics diverged
    ends its episode (Brax's auto-reset then replaces its state), is counted
    in ``metrics["diverged"]``, and never hands the learner a NaN/Inf
    observation or reward (they are zeroed). ``metrics`` are this step's
    values; keys the incoming state has beyond them (Brax's evaluator adds
    ``reward`` at its reset) are carried through, since a ``lax.scan`` over
    steps needs the same keys in and out."""
    bad = self.diverged(data)
    obs = jnp.where(jnp.isfinite(obs) & ~bad, obs, 0.0)
    reward = jnp.where(bad | ~jnp.isfinite(reward), 0.0, reward)
    done = jnp.maximum(done, bad.astype(jnp.float32))
    metrics = {**state.metrics, **metrics, "diverged": bad.astype(jnp.float32)}
    return state.replace(pipeline_state=data, obs=obs, reward=reward, done=done, metrics=metrics, info=info)

  def fallen(self, data: mjx.Data, min_height: float = 0.55) -> jax.Array:
    """Pelvis below ``min_height`` or tilted more than ~60 degrees."""
    up = -robot.gravity_in_pelvis(self.layout, data)[2]
    return (data.qpos[2] < min_height) | (up < 0.5)


# The fields of mjx.Data that a physics step reads from the state it starts
# at; every other field is an output of the step (kinematics, dynamics,
# contacts, sensors), recomputed from these. The tests check that the tasks'
# steps read nothing else (tests/test_physics.py, tests/test_dodge.py).
STEP_INPUTS = frozenset({"time", "qpos", "qvel", "act", "history", "qacc_warmstart", "plugin_state", "ctrl",
                         "qfrc_applied", "xfrc_applied", "eq_active", "mocap_pos", "mocap_quat", "userdata"})

# What Brax's wrappers keep in ``info`` (everything else is the task's).
WRAPPER_INFO = frozenset({"steps", "truncation", "episode_done", "episode_metrics", "first_pipeline_state",
                          "first_obs", "first_info"})


def where_done(done: jax.Array, if_done: jax.Array, otherwise: jax.Array) -> jax.Array:
  """Per env (batch axis first): ``if_done`` where ``done``, else ``otherwise``."""
  d = jnp.reshape(done, done.shape + (1,) * (otherwise.ndim - done.ndim))
  return jnp.where(d, if_done, otherwise)


def restore_task_info(done: jax.Array, first: dict, now: dict) -> dict:
  """``now`` with the entries of envs that are ``done`` (batch axis first)
  replaced by ``first``, except random keys (any entry named ``rng``, at
  any depth), which go on, so that each episode draws new random numbers."""
  def pick(path, f, n):
    if path and getattr(path[-1], "key", None) == "rng":
      return n
    return where_done(done, f, n)
  return jax.tree_util.tree_map_with_path(pick, first, {k: now[k] for k in first})


class AutoResetWrapper(brax_training.AutoResetWrapper):
  """Brax's auto-reset, and the task's ``info`` reset with it; optionally a
  fresh episode instead of a replay.

  Brax's wrapper gives an env whose episode ended its first physics state
  and observation back, but leaves ``info`` as the ended episode left it.
  A task's info is part of its state -- π_L's hop phase, stand timer,
  reference origin and sensor history; the dodging task's π_L state, ball
  histories and pass flags -- so without this a new episode started from
  the first physics state with the last episode's phase, timers and flags
  (after its first dodge an env would never count another, as its
  ``passed`` flag stays set; ``test_auto_reset_restores_the_task_info``).
  The first info is kept in
  ``info["first_info"]`` and restored with the physics (random keys go on).

  ``fresh=True`` (``ppo.fresh_resets``): an env whose episode ended starts
  a new one from the task's ``reset`` with a new key (a new ball, a new
  command schedule) instead of replaying its first episode's start. Brax's
  replay means a run of N envs sees only N starts for its whole training:
  32 balls in the CPU configs (32 envs; docs/training.md, "PPO"). The reset
  is computed for the whole batch in a ``lax.cond`` that runs only at
  steps where some episode ended, and its state is kept only where one
  did; each env keeps its own domain-randomised model. Of the new start's
  physics only the step's inputs (:data:`STEP_INPUTS`) are taken; the
  rest (body poses, contacts) the next step recomputes from them, and
  leaving it out lets XLA drop the reset's collision pass and most of its
  outputs: a 4-step rollout with fresh resets compiled in 35.1 s instead
  of 39.2 s (8 envs, 2-core CPU).
  """

  def __init__(self, env: brax_base.Env, fresh: bool = False):
    super().__init__(env)
    self.fresh = fresh

  def reset(self, rng: jax.Array) -> State:
    state = super().reset(rng)
    if self.fresh and "rng" not in state.info:
      raise ValueError(f"fresh resets need the task to keep its random key in info['rng']; "
                       f"{type(self.env.unwrapped).__name__} does not")
    state.info["first_info"] = {k: v for k, v in state.info.items() if k not in WRAPPER_INFO}
    return state

  def step(self, state: State, action: jax.Array) -> State:
    state = super().step(state, action)
    info = dict(state.info)
    info.update(restore_task_info(state.done, info["first_info"], info))
    state = state.replace(info=info)
    if self.fresh:
      state = jax.lax.cond(jnp.any(state.done > 0), self._fresh_where_done, lambda s: s, state)
    return state

  @jax.named_scope("fresh_reset")  # a part of cassie_mjx.tools.profiling's summary
  def _fresh_where_done(self, state: State) -> State:
    keys = jax.vmap(jax.random.split)(state.info["rng"])  # (n, 2, key)
    new = self.env.reset(keys[:, 1])
    where = functools.partial(where_done, state.done > 0)
    info = dict(state.info)
    task_keys = [k for k in info if k not in WRAPPER_INFO]
    info.update(jax.tree.map(where, {k: new.info[k] for k in task_keys}, {k: info[k] for k in task_keys}))
    info["rng"] = where(new.info["rng"], keys[:, 0])  # the envs that go on: a key not used for a reset
    old = state.pipeline_state
    physics = {f: jax.tree.map(where, getattr(new.pipeline_state, f), getattr(old, f))
               for f in STEP_INPUTS if hasattr(old, f)}
    return state.replace(pipeline_state=old.replace(**physics),
                         obs=jax.tree.map(where, new.obs, state.obs), info=info)


def wrap_for_training(env: brax_base.Env, episode_length: int, action_repeat: int = 1,
                      randomization_fn: Callable | None = None, fresh_resets: bool = False) -> brax_base.Env:
  """Brax's own training wrappers, composed as ``brax...training.wrap``
  does: (DR-)vmap, episodes, auto-reset -- the last one with the task's
  info reset too, and fresh episodes with ``fresh_resets``
  (:class:`AutoResetWrapper`)."""
  if randomization_fn is None:
    env = brax_training.VmapWrapper(env)
  else:
    # Brax's DR wrapper sets ``sys`` on the env it wraps while it traces a
    # reset or step, and puts the old one back after. Two wrappers of one
    # env traced at once in two threads (the evaluator compiled beside the
    # first epoch, ``bench --compile-threads``) would each find the other's
    # tracer there (UnexpectedTracerError, or a tracer left in ``sys`` for
    # good). So each wrapper swaps ``sys`` on a shallow copy of its own
    # (``Dodge.__copy__`` copies its low level too).
    env = brax_training.DomainRandomizationVmapWrapper(copy.copy(env), randomization_fn)
  env = brax_training.EpisodeWrapper(env, episode_length, action_repeat)
  return AutoResetWrapper(env, fresh=fresh_resets)


def slices(sizes) -> dict[str, tuple[int, int]]:
  """``[(name, size), ...]`` -> ``{name: (start, stop)}`` of a flat vector."""
  out, i = {}, 0
  for name, n in sizes:
    out[name] = (i, i + n)
    i += n
  return out
