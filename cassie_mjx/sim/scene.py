"""The simulated world: Cassie, a floor and the ball.

This is the one place where the scene is assembled: the floor and the
contact pairs are defined here, the ball's body, geom and pairs in
:mod:`cassie_mjx.sim.ball`, which ``make_spec`` calls.
``make_model(SceneConfig(...))`` returns a compiled ``mujoco.MjModel`` that
MJX, C MuJoCo (sim-to-sim checks) and the renderer all share.

Contacts are explicit ``<pair>`` elements only (every geom has contype =
conaffinity = 0), so MJX evaluates exactly these pairs and nothing else:

* floor - left/right foot         (condim 3, ``SceneConfig.foot_condim``; feet are
                                   the only robot parts that touch the floor in an
                                   episode: a fall ends it before a shin or the
                                   pelvis would)
* floor - ball                    (condim 6: sliding, torsional and rolling
                                   friction, so the ball rolls and slows down;
                                   not with a kinematic ball, which needs no floor)
* ball  - every collision capsule of both legs and the pelvis sphere
                                   (condim 1: the episode ends at first touch,
                                   only the detection matters; condim 3
                                   with elliptic cones, which MJX needs;
                                   none with ``ball.BallConfig(touch="geometry")``,
                                   which finds the touches in closed form)
* left foot - right foot, left tarsus - right tarsus (condim 3; the legs
                                   cannot pass through each other at the feet;
                                   ``SceneConfig(leg_pairs=False)`` leaves them out)
* floor - pelvis sphere           (condim 3; holds a fallen robot up, for
                                   pictures: the sphere is 0.37 m above the
                                   floor at the lowest pelvis that is not a
                                   fall, so it never acts in an episode;
                                   ``SceneConfig(pelvis_floor=False)``, which
                                   the training configs set, leaves it out)

``SceneConfig(with_ball=False)`` leaves the ball and its pairs out, for
tasks that never use it. ``ball.BallConfig(kinematic=True)`` makes the ball a
mocap body that moves in a straight line at the velocity it was given
(``cassie_mjx.sim.ball.set_ball``, ``roll_ball``): no degrees of freedom and no
floor contact, while MJX's collision still finds its touches of Cassie.
"""

from __future__ import annotations

import dataclasses
import pathlib
import typing

import mujoco
import numpy as np

from cassie_mjx import config
from cassie_mjx.sim import ball, build_cassie

CASSIE_XML = pathlib.Path(__file__).resolve().parent.parent / "assets" / "cassie.xml"

PLANTAR_LINKAGES = ("closed", "lumped")
ACHILLES_RODS = ("body", "distance")
CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}
SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}  # MJX has no PGS
JACOBIANS = {"auto": mujoco.mjtJacobian.mjJAC_AUTO, "dense": mujoco.mjtJacobian.mjJAC_DENSE,
             "sparse": mujoco.mjtJacobian.mjJAC_SPARSE}
# The foot-floor pairs' contact dimensions: sliding friction (3), plus
# torsional (4), plus rolling (6); frictionless feet (1) cannot stand
# (docs/performance.md, "Speed levers").
FOOT_CONDIMS = (3, 4, 6)


# The reduced model: both loops' passive bodies folded away, 22 instead of
# 32 degrees of freedom (docs/model.md, "A reduced model").
REDUCTIONS = {"plantar_linkage": "lumped", "achilles_rod": "distance"}
# The reduced model at twice the timestep (docs/model.md, "A larger
# timestep"): π_L's training physics, with ``cone:
# elliptic``, ``ls_iterations: 4`` and ``with_ball: false`` beside it in
# configs/low_level_pendulum.yaml; 8 physics steps a 30 Hz control period instead of 16.
REDUCED = {**REDUCTIONS, "timestep": 1.0 / 240.0, "loop_timeconst": 0.0084}


@dataclasses.dataclass(frozen=True)
class SceneConfig:
  """Physics options of the scene (defaults measured, see docs/model.md).

  ``preset: NAME`` in a config fills in the fields of ``PRESETS[NAME]``,
  and keys stated beside it win; ``--set ....scene.preset=NAME`` (and
  ``--scene preset=NAME``) writes them over what a file states, later
  items winning (``cassie_mjx.config``). ``reduced`` is :data:`REDUCED`;
  ``full`` sets the same fields back to their defaults, the full model at
  1/480 s that the shipped policies run on.
  """
  PRESETS: typing.ClassVar[dict[str, dict]] = {}  # filled below the class

  timestep: float = 1.0 / 480.0  # s, one physics step (16 a 30 Hz control period)
  iterations: int = 4  # Newton solver iterations (docs/model.md, "Solver choices")
  ls_iterations: int = 6  # line-search iterations of each Newton iteration
  cone: str = "pyramidal"  # friction cone: "pyramidal" (MuJoCo's) or "elliptic" (docs/model.md, "Friction cones")
  floor_friction: float = 1.0  # sliding friction of the foot-floor and pelvis-floor pairs
  # Joint PD stiffness per leg [hip roll, hip yaw, hip pitch, knee, foot], output side; both legs alike.
  kp: tuple[float, ...] = build_cassie.DEFAULT_KP
  kd: tuple[float, ...] = build_cassie.DEFAULT_KD  # joint PD damping, in kp's order
  ball: ball.BallConfig = dataclasses.field(default_factory=ball.BallConfig)  # the ball to dodge
  ball_park: tuple[float, float] = (20.0, 0.0)  # (x, y) m, where the ball rests when no task places it
  with_ball: bool = True  # False: no ball at all (docs/model.md, "A scene without the ball")
  # The foot's crank and plantar rod: "closed" (full model) or "lumped" (docs/model.md, "A reduced model").
  plantar_linkage: str = "closed"
  # The achilles rod: "body" (full model) or "distance" (a tendon) (docs/model.md, "A reduced model").
  achilles_rod: str = "body"
  # s, softness of the loop equalities (solref[0]), >= 2 x timestep (docs/model.md, "The closed loops").
  loop_timeconst: float = 0.005
  # "euler" or "implicitfast" (no config uses it) (docs/model.md, "Beyond 1/240 s, and the implicitfast integrator").
  integrator: str = "euler"
  # False: no floor-pelvis pair, which only holds a fallen robot up (docs/model.md, "Contacts").
  pelvis_floor: bool = True
  solver: str = "newton"  # constraint solver: "newton" or "cg" (docs/performance.md, "Speed levers")
  jacobian: str = "auto"  # constraint Jacobian: "auto" (dense below 60 DoF off a TPU), "dense" or "sparse"
  foot_condim: int = 3  # contact dimension of the foot-floor pairs: 3, 4 or 6 (docs/performance.md, "Speed levers")
  leg_pairs: bool = True  # False: no foot-foot and tarsus-tarsus pairs (docs/performance.md, "Speed levers")

  def __post_init__(self):
    if not 0 < self.timestep <= 0.01:
      raise ValueError(f"scene.timestep must be in (0, 0.01] s, got {self.timestep}")
    if self.iterations < 1 or self.ls_iterations < 1:
      raise ValueError("scene.iterations and scene.ls_iterations must be >= 1, got "
                       f"{self.iterations}, {self.ls_iterations}")
    if self.cone not in CONES:
      raise ValueError(f"scene.cone must be one of {sorted(CONES)}, got {self.cone!r}")
    for name in ("kp", "kd"):
      v = getattr(self, name)
      if len(v) != 5 or min(v) < 0:
        raise ValueError(f"scene.{name} must be 5 non-negative gains [hip roll, hip yaw, "
                         f"hip pitch, knee, foot], got {v}")
    if not self.floor_friction > 0:
      raise ValueError(f"scene.floor_friction must be > 0, got {self.floor_friction}")
    if not isinstance(self.with_ball, bool):
      raise ValueError(f"scene.with_ball must be true or false, got {self.with_ball!r}")
    if self.plantar_linkage not in PLANTAR_LINKAGES:
      raise ValueError(f"scene.plantar_linkage must be one of {list(PLANTAR_LINKAGES)}, got "
                       f"{self.plantar_linkage!r}")
    if not self.loop_timeconst >= 2 * self.timestep:
      raise ValueError(f"scene.loop_timeconst ({self.loop_timeconst} s) must be >= 2 x scene.timestep "
                       f"({2 * self.timestep:.6g} s): a stiffer loop than the step can resolve blows up")
    if self.integrator not in INTEGRATORS:
      raise ValueError(f"scene.integrator must be one of {list(INTEGRATORS)}, got {self.integrator!r}")
    if self.achilles_rod not in ACHILLES_RODS:
      raise ValueError(f"scene.achilles_rod must be one of {list(ACHILLES_RODS)}, got {self.achilles_rod!r}")
    if self.solver not in SOLVERS:
      raise ValueError(f"scene.solver must be one of {list(SOLVERS)}, got {self.solver!r}")
    if self.jacobian not in JACOBIANS:
      raise ValueError(f"scene.jacobian must be one of {list(JACOBIANS)}, got {self.jacobian!r}")
    if self.foot_condim not in FOOT_CONDIMS:
      raise ValueError(f"scene.foot_condim must be one of {list(FOOT_CONDIMS)} (1, frictionless, lets the feet "
                       f"slide), got {self.foot_condim!r}")
    if not isinstance(self.leg_pairs, bool):
      raise ValueError(f"scene.leg_pairs must be true or false, got {self.leg_pairs!r}")


SceneConfig.PRESETS.update(
    full={k: SceneConfig.__dataclass_fields__[k].default for k in REDUCED}, reduced=REDUCED)
config.register_presets("scene", SceneConfig.PRESETS)


def parse_overrides(items, flag: str = "--scene") -> dict:
  """Command-line ``KEY=VALUE`` items as SceneConfig fields, parsed and
  checked as ``train.py --set`` values are (``cassie_mjx.config``: YAML
  scalars, the field's type, SceneConfig's own range checks). Returns
  {field: value}, a ``preset=NAME`` item expanded into its fields where it
  stands (later items win); raises ``config.ConfigError`` naming the bad
  item."""
  for item in items:
    if "=" not in item:
      raise config.ConfigError(f"{flag} {item!r}: expected KEY=VALUE")
  try:
    data = config.apply_overrides({}, ["scene." + item for item in items]).get("scene", {})
    cfg = config.from_dict(SceneConfig, data, "scene")
  except config.ConfigError as e:
    raise config.ConfigError(f"{flag}: {e}".replace("--set scene.", "scene.")) from None
  return {k: getattr(cfg, k) for k in data}


def make_spec(cfg: SceneConfig = SceneConfig()) -> mujoco.MjSpec:
  spec = mujoco.MjSpec.from_file(str(CASSIE_XML))
  spec.option.timestep = cfg.timestep
  spec.option.iterations = cfg.iterations
  spec.option.ls_iterations = cfg.ls_iterations
  spec.option.cone = CONES[cfg.cone]
  spec.option.integrator = INTEGRATORS[cfg.integrator]
  spec.option.solver = SOLVERS[cfg.solver]
  spec.option.jacobian = JACOBIANS[cfg.jacobian]

  tex = spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=512, height=512,
                         rgb1=[0.32, 0.36, 0.4], rgb2=[0.26, 0.3, 0.34])
  del tex
  spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                   builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=256, height=256,
                   rgb1=[0.55, 0.7, 0.85], rgb2=[0.1, 0.12, 0.16])
  mat = spec.add_material(name="grid", texrepeat=[8, 8], reflectance=0.1)
  mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
  spec.worldbody.add_light(name="sun", pos=[0, 0, 6], dir=[0, 0.2, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                           diffuse=[0.8, 0.8, 0.8])
  spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                          material="grid", contype=0, conaffinity=0)

  if cfg.with_ball:
    ball.add_ball(spec, cfg.ball, cfg.ball_park)
  skip = ()
  if cfg.plantar_linkage == "lumped":
    skip += _lump_plantar_linkage(spec)
  if cfg.achilles_rod == "distance":
    skip += _achilles_rod_as_distance(spec)
  for e in spec.equalities:
    e.solref = [cfg.loop_timeconst, e.solref[1]]

  def pair(a, b, condim, friction=None):
    p = spec.add_pair(geomname1=a, geomname2=b, condim=condim)
    if friction is not None:
      p.friction = list(friction)
    return p

  touch_dim = 1 if cfg.cone == "pyramidal" else 3
  ff = cfg.floor_friction
  for side in ("left", "right"):
    pair("floor", f"{side}_foot", cfg.foot_condim, (ff, ff, 0.005, 0.0001, 0.0001))
  if cfg.with_ball:
    ball.add_ball_pairs(spec, cfg.ball, touch_dim)
  if cfg.pelvis_floor:
    pair("floor", "pelvis_collision", 3, (ff, ff, 0.005, 0.0001, 0.0001))
  if cfg.leg_pairs:
    pair("left_foot", "right_foot", 3, (0.5, 0.5, 0.005, 0.0001, 0.0001))
    pair("left_tarsus_lower", "right_tarsus_lower", 3, (0.5, 0.5, 0.005, 0.0001, 0.0001))

  park = [cfg.ball_park[0], cfg.ball_park[1], cfg.ball.radius]
  free_ball = cfg.with_ball and not cfg.ball.kinematic
  key = spec.add_key(name="home", qpos=list(build_cassie.home_qpos(skip)) + (park + [1, 0, 0, 0] if free_ball else []))
  if cfg.with_ball and cfg.ball.kinematic:
    key.mpos = park
  return spec


def _lump_plantar_linkage(spec: mujoco.MjSpec) -> tuple[str, ...]:
  """Folds each leg's foot crank and plantar rod into its foot joint
  (``SceneConfig.plantar_linkage = "lumped"``). The linkage is a
  parallelogram: measured at the home pose, the crank turns 1.005 times as
  fast as the foot and the rod keeps its direction, so its points all move
  on circles of the crank's radius. The two bodies stay, without their
  joints (so welded to the tarsus, turned to their home angles, their mass
  carried by the tarsus); the foot joint gets the crank's moment of inertia
  about its axis plus rod mass x crank radius^2 as armature and the crank's
  damping. Returns the removed joints' names (one leg's, without side)."""
  home = build_cassie.HOME_LEFT
  for side in ("left", "right"):
    crank, rod = spec.body(f"{side}_foot_crank"), spec.body(f"{side}_plantar_rod")
    jc, jr, jf = (spec.joint(f"{side}_{n}") for n in ("foot_crank", "plantar_rod", "foot"))
    a = np.asarray(jc.axis, float) / np.linalg.norm(jc.axis)
    ixx, iyy, izz, ixy, ixz, iyz = crank.fullinertia
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    c = np.asarray(crank.ipos, float)
    arm = np.asarray(rod.pos, float)
    about_axis = a @ inertia @ a + crank.mass * (c @ c - (a @ c) ** 2)
    about_axis += rod.mass * (arm @ arm - (a @ arm) ** 2)
    jf.armature = jf.armature + about_axis
    jf.damping = np.asarray(jf.damping) + np.asarray(jc.damping)
    for body, joint, name in ((crank, jc, "foot_crank"), (rod, jr, "plantar_rod")):
      angle = build_cassie.mirror_home(name, home[name])[0] if side == "right" else home[name][0]
      turn = np.zeros(4)
      mujoco.mju_axisAngle2Quat(turn, np.asarray(joint.axis, float), angle)
      quat = np.zeros(4)
      mujoco.mju_mulQuat(quat, np.asarray(body.quat, float), turn)
      body.quat = quat
      spec.delete(joint)
    spec.delete(spec.equality(f"{side}_plantar_rod_loop"))
  return ("foot_crank", "plantar_rod")


def _achilles_rod_as_distance(spec: mujoco.MjSpec) -> tuple[str, ...]:
  """Replaces each leg's achilles rod body by a fixed-length spatial tendon
  between its two ends (``SceneConfig.achilles_rod = "distance"``): the
  rod's ball joint at the hip and the point of the heel spring that the
  full model's `connect` holds it to. A rod on ball joints at both ends
  only keeps that distance; what is lost is its own motion's inertia
  (0.16 kg, half now at each end) and its spin about its axis. Returns the
  removed joint's name (without side)."""
  full = spec.copy().compile()  # where the connect holds the rod's far end, in the heel spring's frame
  eq = {mujoco.mj_id2name(full, mujoco.mjtObj.mjOBJ_EQUALITY, i): full.eq_data[i] for i in range(full.neq)}
  lengths = {}
  for side in ("left", "right"):
    rod, hip, heel = (spec.body(f"{side}_{n}") for n in ("achilles_rod", "hip_pitch", "heel_spring"))
    data = eq[f"{side}_achilles_rod_loop"]
    lengths[side] = float(np.linalg.norm(data[0:3]))  # the anchor in the rod's frame, whose origin is the hip end
    ends = ((hip, np.asarray(rod.pos, float)), (heel, np.asarray(data[3:6], float)))
    for k, (parent, pos) in enumerate(ends):
      end = parent.add_body(name=f"{side}_achilles_end{k}", pos=list(pos))
      end.mass, end.inertia, end.explicitinertial = rod.mass / 2, [1e-7] * 3, True
      end.add_site(name=f"{side}_achilles_end{k}", pos=[0, 0, 0])
    spec.delete(spec.equality(f"{side}_achilles_rod_loop"))
    spec.delete(rod)
    t = spec.add_tendon(name=f"{side}_achilles_rod", width=0.007, rgba=[0.75, 0.75, 0.78, 1])
    t.wrap_site(f"{side}_achilles_end0")
    t.wrap_site(f"{side}_achilles_end1")
    spec.add_equality(name=f"{side}_achilles_rod_length", type=mujoco.mjtEq.mjEQ_TENDON,
                      objtype=mujoco.mjtObj.mjOBJ_TENDON, name1=f"{side}_achilles_rod")  # solref: make_spec's loop_timeconst
  # A tendon equality holds length - length at qpos0 at data[0]: set it to the rod's length.
  m = spec.copy().compile()
  for side in ("left", "right"):
    t = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, f"{side}_achilles_rod")
    e = spec.equality(f"{side}_achilles_rod_length")
    e.data = [lengths[side] - m.tendon_length0[t]] + [0.0] * (len(e.data) - 1)
  return ("achilles_rod",)


def make_model(cfg: SceneConfig = SceneConfig()) -> mujoco.MjModel:
  """Compiles the scene. Raises ``ValueError`` naming the bad option."""
  model = make_spec(cfg).compile()
  kp = np.tile(np.asarray(cfg.kp, float), 2)
  kd = np.tile(np.asarray(cfg.kd, float), 2)
  set_pd_gains(model, kp, kd)
  return model


STIFF_LOOP_SUBSTEPS = 4  # the stiff-loop truth's physics steps per scene timestep
STIFF_LOOP_SOLREF = 0.002  # its equality time constant (s)


def stiff_loop_model(cfg: SceneConfig = SceneConfig()) -> mujoco.MjModel:
  """The scene ``cfg`` as a stiff-loop truth for C MuJoCo: a quarter of the
  timestep (0.52 ms), equality time constant 0.002 s instead of 0.005 (too
  stiff for the 2.08-ms step) and 50 Newton iterations. The measure of
  how much the loops' softness, or a model reduction, moves the robot
  (docs/model.md, "A reduced model"); step it ``STIFF_LOOP_SUBSTEPS`` times
  per scene timestep."""
  m = make_model(dataclasses.replace(cfg, timestep=cfg.timestep / STIFF_LOOP_SUBSTEPS))
  m.eq_solref[:, 0] = STIFF_LOOP_SOLREF
  m.opt.iterations = 50
  return m


def pd_params(gear, kp, kd):
  """Actuator (gainprm[0], biasprm[1], biasprm[2]) of joint PD servos.

  A MuJoCo affine actuator with transmission gear g produces the motor-side
  force gain * ctrl + b1 * (g q) + b2 * (g qdot) and the joint torque g x force,
  so the joint-side law  tau = kp (ctrl - q) - kd qdot  needs
  gain = kp / g, b1 = -kp / g^2, b2 = -kd / g^2. Works on numpy and jax arrays.
  """
  return kp / gear, -kp / gear**2, -kd / gear**2


def set_pd_gains(model: mujoco.MjModel, kp, kd) -> None:
  """Writes joint-side PD gains (10 each) into a C ``MjModel`` in place."""
  gear = model.actuator_gear[:, 0]
  g, b1, b2 = pd_params(gear, np.asarray(kp, float), np.asarray(kd, float))
  model.actuator_gainprm[:, 0] = g
  model.actuator_biasprm[:, 1] = b1
  model.actuator_biasprm[:, 2] = b2


def foot_floor_pair_ids(model: mujoco.MjModel) -> np.ndarray:
  """Indices (into model.pair_*) of the two foot-floor pairs."""
  floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
  feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{s}_foot") for s in ("left", "right")]
  pairs = [{int(a), int(b)} for a, b in zip(model.pair_geom1, model.pair_geom2)]
  return np.array([i for i, p in enumerate(pairs) if p in ({floor, feet[0]}, {floor, feet[1]})])


def set_foot_friction(model: mujoco.MjModel, mu: float) -> None:
  """Sets the sliding friction of the foot-floor pairs of a C ``MjModel``
  in place (what the domain randomisation's ``friction`` draws)."""
  model.pair_friction[foot_floor_pair_ids(model), 0:2] = mu


def foot_contact_rows(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
  """Indices of the constraint rows (``data.efc_*``) of the feet's contacts
  in C MuJoCo data after ``mj_forward``: the pyramid edges, or the elliptic
  cone's rows, of every contact that involves a foot."""
  feet = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{s}_foot") for s in ("left", "right")}
  kinds = (int(mujoco.mjtConstraint.mjCNSTR_CONTACT_PYRAMIDAL), int(mujoco.mjtConstraint.mjCNSTR_CONTACT_ELLIPTIC))
  return np.array([i for i in range(data.nefc) if data.efc_type[i] in kinds
                   and {int(data.contact[data.efc_id[i]].geom1), int(data.contact[data.efc_id[i]].geom2)} & feet],
                  dtype=int)

