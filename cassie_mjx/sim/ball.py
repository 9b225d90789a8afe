"""The object Cassie dodges, a ball or a rolling cylinder: what it is, where
it sits in the model, and how it moves and touches.

* :class:`BallConfig`, the object's shape (a sphere, or a cylinder lying
  on its side that rolls perpendicular to its axis), size, mass, friction
  and kind (free or kinematic) and how its touches are found;
  ``scene.SceneConfig.ball`` holds one (``core.scene.ball`` in a task's
  YAML);
* :func:`add_ball` and :func:`add_ball_pairs`, the body, geom and contact
  pairs that ``scene.make_spec`` adds to the MJCF scene;
  :func:`ball_contact_pair_ids` finds those pairs in a compiled model;
* :func:`layout_fields`, the ball's indices into the model's arrays, which
  ``robot.Layout.from_model`` reads once (its ``ball_*`` fields);
* the ball's state in ``mjx.Data`` or ``mujoco.MjData``: :func:`ball_pos`,
  :func:`ball_vel`, :func:`ball_axis`, :func:`ball_size`, :func:`set_ball`,
  :func:`roll_ball`, :func:`ball_start` (an episode's start: on the floor,
  rolling at the pelvis), :func:`ball_pelvis_distance`;
* an object whose size is drawn per episode (a cylinder's length and
  diameter): its size is state, ``userdata[3:5]`` = (radius, half-length),
  and :func:`sized_model` gives the physics the model of that size;
* its touches of Cassie: :func:`ball_contact`, :func:`ball_clearances`,
  :func:`min_ball_clearance`;
* its path: :func:`ball_path_features` (the ball in the frame of its own
  path) and :func:`steer_ball` (a ball whose heading turns toward a
  target).

Every ``lay`` argument is a ``robot.Layout``: this module sits below
``scene`` and ``robot`` (``scene`` builds the ball from a
:class:`BallConfig`, ``robot.Layout`` reads its indices through
:func:`layout_fields`), so it imports neither and reads only the layout's
``ball_*`` fields and its ``has_ball`` and ``kinematic_ball``.

Which balls a task rolls stays with the task: the dodging task's
``BallSetup`` (the report's setups), ``Adversary`` (a ball that re-aims at
Cassie) and ``Dodge.sample_ball`` in ``cassie_mjx/tasks/dodge/env.py``, and the
stand task's ranges in ``PDStandConfig``. They are fields of the tasks'
configs (``env.ball_setup``, ``env.adversary``), checked against the rest
of those configs (an adversary needs the kinematic ball of
``low_level.core.scene``), and no simulation code uses them.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from cassie_mjx.sim.rotations import quat_mul, quat_to_mat, xp_of

# Collision capsules of one leg that the ball can touch (see build_cassie).
LEG_COLLISION_GEOMS = ("shin", "tarsus_upper", "tarsus_lower", "foot")
# Every Cassie geom a touch of the ball counts on.
BALL_TOUCH_GEOMS = tuple(f"{side}_{g}" for side in ("left", "right") for g in LEG_COLLISION_GEOMS) + (
    "pelvis_collision",)
BALL_TOUCH = ("contacts", "geometry")
SHAPES = ("sphere", "cylinder")
# userdata entries: a kinematic object's velocity, then a cylinder's size (radius, half-length).
USERDATA_VEL = slice(0, 3)
USERDATA_SIZE = slice(3, 5)


@dataclasses.dataclass(frozen=True)
class BallConfig:
  """The object Cassie has to dodge. Default: a 0.28 m, 0.6 kg playground ball, too wide to roll between the feet
  of the home stance, so Cassie must lift its soles above 0.33 m (ball + 5 cm) or step out of its path
  (docs/model.md, "The ball (`ball.BallConfig`)"). ``shape: cylinder``: a solid cylinder lying on its side,
  rolling perpendicular to its axis (docs/model.md, "The rolling cylinder")."""
  radius: float = 0.14  # m, the sphere's or the cylinder's radius (a task may draw a cylinder's per episode)
  shape: str = "sphere"  # "sphere" or "cylinder"
  length: float = 1.0  # m, the cylinder's length (a task may draw it per episode); unused by a sphere
  mass: float = 0.6  # kg, hollow-sphere inertia
  friction: tuple[float, float, float] = (0.8, 0.005, 0.002)  # floor-ball friction: sliding, torsional, rolling (m)
  rgba: tuple[float, float, float, float] = (0.95, 0.95, 0.2, 1.0)  # colour in renders
  kinematic: bool = False  # True: a mocap body moved at constant velocity (docs/model.md, "A kinematic ball")
  # "contacts" (MJX's contact pairs) or "geometry" (closed-form distances) (docs/model.md, "Touches by geometry")
  touch: str = "contacts"

  def __post_init__(self):
    if self.shape not in SHAPES:
      raise ValueError(f"ball.shape must be one of {', '.join(SHAPES)}, got {self.shape!r}")
    if not self.length > 0:
      raise ValueError(f"ball.length must be > 0 m, got {self.length}")
    if self.shape == "cylinder" and self.touch == "geometry":
      raise ValueError("ball.touch: geometry finds a sphere's touches in closed form; a cylinder's need "
                       "ball.touch: contacts (MJX's cylinder contacts)")
    if self.touch not in BALL_TOUCH:
      raise ValueError(f"ball.touch must be one of {', '.join(BALL_TOUCH)}, got {self.touch!r}")
    if not self.radius > 0:
      raise ValueError(f"ball.radius must be > 0 m, got {self.radius}")
    if not self.mass > 0:
      raise ValueError(f"ball.mass must be > 0 kg, got {self.mass}")
    if len(self.friction) != 3 or min(self.friction) < 0:
      raise ValueError(f"ball.friction must be 3 non-negative numbers, got {self.friction}")
    if not isinstance(self.kinematic, bool):
      raise ValueError(f"ball.kinematic must be true or false, got {self.kinematic!r}")
    if self.kinematic and self.friction[2] != 0:
      raise ValueError(f"ball.kinematic: true keeps the ball's speed, which a rolling ball does only "
                       f"without rolling friction; set ball.friction's third entry to 0 (got "
                       f"{list(self.friction)})")


# ---------------------------------------------------------------------------
# The ball in the model.
# ---------------------------------------------------------------------------
# A cylinder's body turns its geom's axis (the frame's z) into the world's
# x at rest: it lies on its side.
LYING = (np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0)


def inertia(shape: str, mass, radius, half_length=0.0):
  """Principal moments of inertia: a hollow sphere (a football is a thin
  shell), I = 2/3 m r^2; a solid cylinder about its axis (z) m r^2 / 2, and
  m (3 r^2 + L^2) / 12 across it."""
  xp = xp_of(radius)
  if shape == "sphere":
    return xp.full(3, 2.0 / 3.0 * mass * radius * radius)
  across = mass * (3.0 * radius * radius + 4.0 * half_length * half_length) / 12.0
  return xp.stack([across, across, 0.5 * mass * radius * radius])


def add_ball(spec: mujoco.MjSpec, cfg: BallConfig, park: tuple[float, float]) -> None:
  """The ball, a free body resting at ``park`` (x, y); added last, so that
  its 7 qpos and 6 qvel entries come after the robot's. A kinematic ball is
  a mocap body instead (no qpos or qvel), its velocity in ``userdata[0:3]``.
  A cylinder lies on its side (:data:`LYING`) and keeps its size in
  ``userdata[3:5]`` (:func:`set_ball`)."""
  r, m, cyl = cfg.radius, cfg.mass, cfg.shape == "cylinder"
  body = spec.worldbody.add_body(name="ball", pos=[park[0], park[1], r], quat=list(LYING) if cyl else [1, 0, 0, 0])
  if cfg.kinematic:
    body.mocap = True
  else:
    body.add_freejoint(name="ball")
  if cfg.kinematic or cyl:
    spec.nuserdata = USERDATA_SIZE.stop if cyl else USERDATA_VEL.stop
  kind, size = (mujoco.mjtGeom.mjGEOM_CYLINDER, [r, cfg.length / 2, 0]) if cyl else (mujoco.mjtGeom.mjGEOM_SPHERE,
                                                                                    [r, 0, 0])
  body.add_geom(name="ball", type=kind, size=size, rgba=list(cfg.rgba), contype=0, conaffinity=0, group=1)
  body.mass = m
  body.ipos = [0.0, 0.0, 0.0]
  body.iquat = [1.0, 0.0, 0.0, 0.0]
  body.inertia = list(inertia(cfg.shape, m, r, cfg.length / 2))
  body.explicitinertial = True


def add_ball_pairs(spec: mujoco.MjSpec, cfg: BallConfig, touch_dim: int) -> None:
  """The ball's contact pairs: floor-ball (condim 6: sliding, torsional and
  rolling friction; none for a kinematic ball, which needs no floor), then
  ball-Cassie with each of :data:`BALL_TOUCH_GEOMS` (condim ``touch_dim``;
  none with ``touch = "geometry"``)."""
  bf = cfg.friction
  if not cfg.kinematic:
    p = spec.add_pair(geomname1="floor", geomname2="ball", condim=6)
    p.friction = [bf[0], bf[0], bf[1], bf[2], bf[2]]
  if cfg.touch == "contacts":
    for g in BALL_TOUCH_GEOMS:
      spec.add_pair(geomname1="ball", geomname2=g, condim=touch_dim)


def ball_contact_pair_ids(model: mujoco.MjModel) -> np.ndarray:
  """Indices (into model.pair_*) of the ball-Cassie pairs."""
  ball = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "ball")
  floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
  g1, g2 = model.pair_geom1, model.pair_geom2
  hit = ((g1 == ball) & (g2 != floor)) | ((g2 == ball) & (g1 != floor))
  return np.nonzero(hit)[0]


def _geom_ids(model: mujoco.MjModel, names) -> np.ndarray:
  out = []
  for n in names:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)
    if i < 0:
      raise ValueError(f"model has no {mujoco.mjtObj.mjOBJ_GEOM.name} named {n!r}")
    out.append(i)
  return np.asarray(out)


def layout_fields(model: mujoco.MjModel) -> dict:
  """The ball's fields of ``robot.Layout`` read from a compiled model:
  ``ball_qpos``, ``ball_qvel`` (-1 without a free ball), ``ball_mocap``
  (-1 without a kinematic one), ``ball_geom`` (-1 without the ball),
  ``ball_body``, ``ball_radius``, ``ball_cylinder``, ``ball_half_length``
  (the model's size; a cylinder's episode keeps its own in userdata),
  ``ball_touch_geoms`` (the Cassie geoms of the ball's
  pairs, or with no ball-Cassie pairs, :data:`BALL_TOUCH_GEOMS`),
  ``ball_touch_geometry`` (no such pairs: touches by geometry) and
  ``ball_touch_size`` (those geoms' (radius, half-length) then). Raises
  ``ValueError`` on a model whose ball is neither free nor kinematic, or
  whose touch geoms by geometry are not capsules or spheres."""
  ball_j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "ball")
  ball_g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "ball")
  ball_b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "ball")
  mocap = int(model.body_mocapid[ball_b]) if ball_b >= 0 else -1
  if (ball_g >= 0) != (ball_j >= 0 or mocap >= 0):
    raise ValueError("model needs a ball geom with either a ball joint or a mocap ball body, or neither")
  if mocap >= 0 and model.nuserdata < USERDATA_VEL.stop:
    raise ValueError(f"a kinematic ball keeps its velocity in userdata[0:3]; the model has nuserdata={model.nuserdata}")
  cylinder = ball_g >= 0 and int(model.geom_type[ball_g]) == int(mujoco.mjtGeom.mjGEOM_CYLINDER)
  if ball_g >= 0 and int(model.geom_type[ball_g]) not in (int(mujoco.mjtGeom.mjGEOM_SPHERE),
                                                         int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
    kind = mujoco.mjtGeom(int(model.geom_type[ball_g])).name
    raise ValueError(f"the ball geom must be a sphere or a cylinder, got {kind}")
  if cylinder and model.nuserdata < USERDATA_SIZE.stop:
    raise ValueError(f"a cylinder keeps its size in userdata[3:5]; the model has nuserdata={model.nuserdata}")
  floor = _geom_ids(model, ["floor"])[0]
  touch = set()
  for g1, g2 in zip(model.pair_geom1, model.pair_geom2):
    if ball_g >= 0 and ball_g in (g1, g2) and floor not in (g1, g2):
      touch.add(int(g2 if g1 == ball_g else g1))
  by_geometry = ball_g >= 0 and not touch
  if by_geometry and cylinder:
    raise ValueError("a cylinder's touches need its contact pairs (ball.touch: contacts)")
  if by_geometry:
    touch = set(int(g) for g in _geom_ids(model, list(BALL_TOUCH_GEOMS)))
  size = []
  for g in sorted(touch):
    kind = int(model.geom_type[g])
    if by_geometry and kind not in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_SPHERE)):
      name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
      raise ValueError(f"ball touches by geometry need capsules and spheres; geom {name!r} is "
                       f"{mujoco.mjtGeom(kind).name}")
    size.append((model.geom_size[g, 0], model.geom_size[g, 1] if kind == int(mujoco.mjtGeom.mjGEOM_CAPSULE) else 0.0))
  return dict(
      ball_qpos=int(model.jnt_qposadr[ball_j]) if ball_j >= 0 else -1,
      ball_qvel=int(model.jnt_dofadr[ball_j]) if ball_j >= 0 else -1,
      ball_mocap=mocap,
      ball_geom=int(ball_g), ball_body=int(ball_b),
      ball_radius=float(model.geom_size[ball_g, 0]) if ball_g >= 0 else 0.0,
      ball_cylinder=bool(cylinder), ball_half_length=float(model.geom_size[ball_g, 1]) if cylinder else 0.0,
      ball_touch_geoms=np.asarray(sorted(touch), dtype=int),
      ball_touch_geometry=bool(by_geometry), ball_touch_size=np.asarray(size, float).reshape(-1, 2),
  )


# ---------------------------------------------------------------------------
# The ball's state (simulator ground truth, not robot sensors).
# ---------------------------------------------------------------------------
def need_ball(lay) -> None:
  """Raises a clear error on a layout whose scene has no ball."""
  if not lay.has_ball:
    raise ValueError("this scene has no ball (scene.with_ball: false); the task needs one")


def ball_pos(lay, d) -> jax.Array:
  need_ball(lay)
  if lay.kinematic_ball:
    return d.mocap_pos[lay.ball_mocap]
  return d.qpos[lay.ball_qpos:lay.ball_qpos + 3]


def ball_vel(lay, d) -> jax.Array:
  need_ball(lay)
  if lay.kinematic_ball:
    return d.userdata[USERDATA_VEL]
  return d.qvel[lay.ball_qvel:lay.ball_qvel + 3]


def ball_quat(lay, d):
  """The ball body's orientation quaternion (w, x, y, z)."""
  need_ball(lay)
  if lay.kinematic_ball:
    return d.mocap_quat[lay.ball_mocap]
  return d.qpos[lay.ball_qpos + 3:lay.ball_qpos + 7]


def lying_quat(vel, xp=jnp):
  """The orientation of a cylinder on its side that rolls along ``vel``'s
  horizontal direction: its axis horizontal and perpendicular to it (at
  rest, :data:`LYING`: the axis along x)."""
  speed = xp.sqrt(vel[0] * vel[0] + vel[1] * vel[1])
  moving = speed > 1e-6
  ux = xp.where(moving, vel[0] / xp.maximum(speed, 1e-6), 0.0)
  uy = xp.where(moving, vel[1] / xp.maximum(speed, 1e-6), 1.0)
  h = np.sqrt(0.5)
  return xp.stack([xp.full_like(ux, h), h * ux, h * uy, xp.zeros_like(ux)])


def ball_axis(lay, d) -> jax.Array:
  """A cylinder's axis (a unit vector, world frame); zeros for a sphere."""
  if not lay.ball_cylinder:
    return xp_of(d).zeros(3)
  return quat_to_mat(ball_quat(lay, d))[:, 2]


def ball_size(lay, d):
  """(radius, half-length) of this episode's object (m): a cylinder's from
  ``userdata[3:5]`` (:func:`set_ball`; the model's where unset), a
  sphere's from the model (half-length 0)."""
  xp = xp_of(d)
  if not lay.ball_cylinder:
    return xp.asarray(lay.ball_radius), xp.asarray(0.0)
  r, hl = d.userdata[USERDATA_SIZE.start], d.userdata[USERDATA_SIZE.start + 1]
  return xp.where(r > 0, r, lay.ball_radius), xp.where(r > 0, hl, lay.ball_half_length)


def resize(lay, model, radius, half_length):
  """``model`` with a cylinder of ``radius`` and ``half_length`` (m) and
  the inertia of that size (its mass kept). An ``mjx.Model`` is returned
  changed; a C ``mujoco.MjModel`` is written in place (and returned)."""
  xp = xp_of(model)
  radius, half_length = xp.asarray(radius), xp.asarray(half_length)
  size = xp.stack([radius, half_length, xp.zeros_like(radius)])
  moments = inertia("cylinder", model.body_mass[lay.ball_body], radius, half_length)
  if xp is np:
    model.geom_size[lay.ball_geom] = size
    model.body_inertia[lay.ball_body] = moments
    return model
  return model.replace(geom_size=model.geom_size.at[lay.ball_geom].set(size.astype(model.geom_size.dtype)),
                       body_inertia=model.body_inertia.at[lay.ball_body].set(moments.astype(model.body_inertia.dtype)))


def sized_model(lay, model, d):
  """``model`` with the cylinder of the size that ``d`` holds
  (:func:`ball_size`, :func:`resize`): the physics of an episode whose
  cylinder was drawn its own length and diameter. A sphere's model is
  returned as it is."""
  if not lay.ball_cylinder:
    return model
  return resize(lay, model, *ball_size(lay, d))


def set_ball(lay, d, pos, vel, size=None):
  """``d`` with the ball's centre at ``pos`` moving at ``vel`` (world
  frame, m and m/s). A free ball gets the spin of rolling without slipping
  (omega = z x v / radius); a kinematic one keeps ``vel`` in userdata. A
  cylinder lies with its axis across ``vel`` (:func:`lying_quat`) and keeps
  ``size`` (radius, half-length; default the size ``d`` holds,
  :func:`ball_size`) in userdata.
  Works on ``mjx.Data`` (returns a new one) and on ``mujoco.MjData``
  (written in place, in its own float64)."""
  need_ball(lay)
  xp = xp_of(d)
  pos, vel = xp.asarray(pos, d.qpos.dtype), xp.asarray(vel, d.qpos.dtype)
  size = xp.stack(ball_size(lay, d)) if size is None else xp.asarray(size, d.qpos.dtype)
  size = size.astype(d.qpos.dtype)

  def put(a, i, x):  # a with a[i:i + len(x)] = x
    return xp.concatenate([a[:i], x, a[i + x.shape[0]:]])

  fields = {}
  if lay.ball_cylinder:
    quat = lying_quat(vel, xp).astype(d.qpos.dtype)
    fields["userdata"] = put(d.userdata, USERDATA_SIZE.start, size)
  else:
    quat = xp.asarray([1.0, 0.0, 0.0, 0.0], pos.dtype)
  if lay.kinematic_ball:
    fields["mocap_pos"] = put(d.mocap_pos.reshape(-1), 3 * lay.ball_mocap, pos).reshape(-1, 3)
    fields["mocap_quat"] = put(d.mocap_quat.reshape(-1), 4 * lay.ball_mocap, quat).reshape(-1, 4)
    fields["userdata"] = put(fields.get("userdata", d.userdata), USERDATA_VEL.start, vel)
  else:
    omega = xp.stack([-vel[1], vel[0], xp.zeros_like(vel[2])]) / size[0]
    if lay.ball_cylinder:  # a free joint's angular velocity is in the body's frame
      omega = quat_to_mat(quat).T @ omega
    fields["qpos"] = put(d.qpos, lay.ball_qpos, xp.concatenate([pos, quat]))
    fields["qvel"] = put(d.qvel, lay.ball_qvel, xp.concatenate([vel, omega]))
  if xp is np:
    for k, v in fields.items():
      getattr(d, k)[:] = v
    return d
  return d.replace(**fields)


def _spin(q, vel, radius, dt, xp):
  """Quaternion ``q`` turned by one step of rolling without slipping at
  ``vel`` (about z x vel, by |vel| dt / radius)."""
  rot = xp.stack([-vel[1], vel[0], xp.zeros_like(vel[0])]) * (dt / radius)
  angle = xp.sqrt(xp.sum(rot * rot))
  axis = rot / xp.maximum(angle, 1e-12)
  turn = xp.concatenate([xp.cos(angle / 2)[None], xp.sin(angle / 2) * axis])
  return quat_mul(turn, q)


def roll_ball(lay, d, dt: float):
  """A kinematic ball moved on by one physics step of ``dt`` seconds (the
  physics moves a free ball itself: ``d`` unchanged); a kinematic cylinder
  also turns as it would roll. Called after every ``mjx.step`` /
  ``mujoco.mj_step``, so that the ball's position always belongs to the
  same time as the robot's."""
  if not lay.kinematic_ball:
    return d
  vel = d.userdata[USERDATA_VEL]
  if isinstance(d, mujoco.MjData):
    d.mocap_pos[lay.ball_mocap] += dt * vel
    if lay.ball_cylinder:
      q = _spin(d.mocap_quat[lay.ball_mocap].copy(), vel, ball_size(lay, d)[0], dt, np)
      d.mocap_quat[lay.ball_mocap] = q / np.linalg.norm(q)
    return d
  d = d.replace(mocap_pos=d.mocap_pos.at[lay.ball_mocap].add(dt * vel))
  if lay.ball_cylinder:
    q = _spin(d.mocap_quat[lay.ball_mocap], vel, ball_size(lay, d)[0], dt, jnp)
    d = d.replace(mocap_quat=d.mocap_quat.at[lay.ball_mocap].set(q / jnp.linalg.norm(q)))
  return d


def ball_start(lay, pelvis_xy, distance, speed, angle=0.0, radius=None):
  """The ball's start (position, velocity; world frame): on the floor at
  ``distance`` from the pelvis in the direction ``angle`` (rad, 0 = +x),
  rolling at ``speed`` towards the pelvis; its centre ``radius`` above the
  floor (default the model's). For ``base.CassieEnv.init_data``'s ``ball``
  (:func:`set_ball` adds a free ball's spin, a cylinder's orientation)."""
  need_ball(lay)
  direction = jnp.array([jnp.cos(angle), jnp.sin(angle)])
  pos = pelvis_xy + distance * direction
  vel = -speed * direction
  z = lay.ball_radius if radius is None else radius
  return jnp.stack([pos[0], pos[1], jnp.asarray(z, pos.dtype)]), jnp.array([vel[0], vel[1], 0.0])


def nearest_point(lay, d, p):
  """The point of the object nearest to its centre line that is closest
  to ``p``: a sphere's centre, or the point of a cylinder's axis segment
  nearest to ``p``."""
  c = ball_pos(lay, d)
  if not lay.ball_cylinder:
    return c
  axis = ball_axis(lay, d)
  hl = ball_size(lay, d)[1]
  t = jnp.clip(jnp.dot(p - c, axis), -hl, hl)
  return c + t * axis


def ball_pelvis_distance(lay, d, squared: bool = False) -> jax.Array:
  """The distance (m) from the pelvis (the floating base's position,
  qpos[0:3], as ``robot.pelvis_pos``) to the ball's centre, or its square;
  for a cylinder, to the nearest point of its axis (:func:`nearest_point`)."""
  diff = nearest_point(lay, d, d.qpos[0:3]) - d.qpos[0:3]
  d2 = jnp.sum(diff * diff)
  return d2 if squared else jnp.sqrt(d2)


OBJECT_FEATURES = ("length", "radius", "axis_x", "axis_y", "axis_z")


def object_features(lay, d) -> jax.Array:
  """The object's geometry as π_H observes it (:data:`OBJECT_FEATURES`):
  length and radius (m), and a cylinder's axis, signed to point to the
  left of its heading (a sphere: length 0, axis 0), so that one
  observation layout serves both shapes."""
  r, hl = ball_size(lay, d)
  axis = ball_axis(lay, d)
  if lay.ball_cylinder:
    v = ball_vel(lay, d)
    left = jnp.array([-v[1], v[0], 0.0])
    axis = jnp.where(jnp.dot(axis, left) < 0, -axis, axis)
  return jnp.concatenate([jnp.stack([2.0 * hl, r]).astype(jnp.float32), axis.astype(jnp.float32)])


# ---------------------------------------------------------------------------
# Touches of Cassie.
# ---------------------------------------------------------------------------
def _contact(d):
  impl = getattr(d, "_impl", None)
  return impl.contact if impl is not None and hasattr(impl, "contact") else d.contact


def ball_clearances(lay, d) -> jax.Array:
  """Signed distances (m) from the ball's sphere to each of
  ``lay.ball_touch_geoms`` (capsules and spheres), from the geom poses in
  ``d`` (an mjx.Data or a C ``mujoco.MjData``): negative where they
  overlap. The closed form of MuJoCo's sphere-capsule and sphere-sphere
  collision; ``BallConfig.touch = "geometry"`` finds touches with it."""
  g = np.asarray(lay.ball_touch_geoms)
  xpos = jnp.asarray(d.geom_xpos)
  p, c = xpos[g], xpos[lay.ball_geom]
  axis = jnp.reshape(jnp.asarray(d.geom_xmat)[g], (-1, 3, 3))[:, :, 2]  # a capsule's axis: its frame's z
  half = jnp.asarray(lay.ball_touch_size[:, 1])
  t = jnp.clip(jnp.sum((c - p) * axis, axis=-1), -half, half)
  return jnp.linalg.norm(c - (p + t[:, None] * axis), axis=-1) - lay.ball_radius - jnp.asarray(lay.ball_touch_size[:, 0])


def _ball_cassie_contacts(lay, d):
  """(mask, dist) over the contact list: mask selects the ball-Cassie pairs;
  in a scene that finds touches by geometry, the distances to the touch geoms."""
  if lay.ball_touch_geometry:
    dist = ball_clearances(lay, d)
    return jnp.ones(dist.shape, bool), dist
  c = _contact(d)
  g1, g2 = c.geom1, c.geom2
  other = jnp.where(g1 == lay.ball_geom, g2, g1)
  involves_ball = (g1 == lay.ball_geom) | (g2 == lay.ball_geom)
  return involves_ball & jnp.isin(other, jnp.asarray(lay.ball_touch_geoms)), c.dist


def ball_contact(lay, d) -> jax.Array:
  """True when the ball touches any part of Cassie (the report's termination).

  Reads the contact list that the last physics step computed; only the
  ball-Cassie pairs of the scene are considered (none in a scene without
  the ball, where this is always false). With ``BallConfig.touch =
  "geometry"``, the same from :func:`ball_clearances` of the poses that
  step computed its contacts from.
  """
  mask, dist = _ball_cassie_contacts(lay, d)
  return jnp.any(mask & (dist < 0.0))


def min_ball_clearance(lay, d) -> jax.Array:
  """Smallest signed distance between the ball and Cassie's collision geoms."""
  mask, dist = _ball_cassie_contacts(lay, d)
  return jnp.min(jnp.where(mask, dist, jnp.inf))


# ---------------------------------------------------------------------------
# The ball's path.
# ---------------------------------------------------------------------------
def ball_path_features(rel, vel):
  """(distance, closing speed, lateral offset) of a ball at horizontal
  position ``rel`` from the pelvis, moving at ``vel``: |rel|, the speed at
  which that distance shrinks (>= 0), and the pelvis's signed distance from
  the ball's line of travel (> 0: to the left of the ball's heading; 0 for a
  ball at rest)."""
  dist = jnp.linalg.norm(rel)
  closing = jnp.maximum(-jnp.dot(vel, rel) / (dist + 1e-6), 0.0)
  heading = vel / (jnp.linalg.norm(vel) + 1e-6)
  lateral = heading[1] * rel[0] - heading[0] * rel[1]
  return jnp.stack([dist, closing, lateral])


def steer_ball(vel, ball, target, dt: float, a_max: float, speed_up: float = 0.0):
  """The ball's velocity ``vel`` (3,) one control step of ``dt`` later:
  its horizontal heading turned toward ``target`` by at most
  ``a_max * dt / speed`` radians (a lateral acceleration of at most
  ``a_max``), its speed raised by ``speed_up * dt``; ``ball``: its
  position."""
  v = vel[:2]
  speed = jnp.linalg.norm(v)
  heading = v / jnp.maximum(speed, 1e-6)
  to = target[:2] - ball[:2]
  aim = to / jnp.maximum(jnp.linalg.norm(to), 1e-6)
  angle = jnp.arctan2(heading[0] * aim[1] - heading[1] * aim[0], heading @ aim)
  turn = jnp.clip(angle, -a_max * dt / jnp.maximum(speed, 1e-3), a_max * dt / jnp.maximum(speed, 1e-3))
  c, s = jnp.cos(turn), jnp.sin(turn)
  new = jnp.array([c * heading[0] - s * heading[1], s * heading[0] + c * heading[1]]) * (speed + speed_up * dt)
  return jnp.concatenate([new, vel[2:]])
