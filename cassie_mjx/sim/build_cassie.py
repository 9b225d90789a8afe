"""Generator of the project's Cassie MJCF (``cassie_mjx/assets/cassie.xml``).

The robot is described once, as the *left* leg plus the pelvis, in plain
Python tables below; the right leg is produced by reflecting the left leg
through the robot's sagittal plane. Writing the leg once keeps the two sides
consistent by construction (a typo cannot make the legs differ).

The numbers (link lengths, masses, inertias, joint ranges, springs, damping,
armature, gears, torque limits) are the public Agility Robotics figures listed
in ``shared/reference``; the structure of this file, the reflection code, the
collision and visual design and the solver settings are our own.

Regenerate with::

    python -m cassie_mjx.sim.build_cassie

``tests/test_model.py`` checks that the committed XML equals the generator's
output, so the two cannot drift apart.

Reflection rule
---------------
Every body frame has one local axis that the sagittal reflection flips
(``mirror``: 1 = local y for the hip roll/yaw bodies, 2 = local z from the hip
pitch body down). With ``M_p`` and ``M_c`` the diagonal reflections of the
parent and child frames, the mirrored child is placed at ``M_p p`` with
orientation ``R' = M_p R M_c``, its centre of mass at ``M_c c`` and its inertia
``M_c I M_c``. A hinge about local z maps onto a hinge about ``-M_c z``: for
``mirror=1`` this reverses the joint, so we keep the axis and negate the joint
range and reference instead (the usual Cassie sign convention: the right hip
roll/yaw angles are the negatives of the left ones).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from typing import Sequence

import numpy as np

ASSET_PATH = pathlib.Path(__file__).resolve().parent.parent / "assets" / "cassie.xml"

Vec = Sequence[float]


@dataclasses.dataclass(frozen=True)
class Joint:
  kind: str = "hinge"  # hinge | ball
  range_deg: tuple[float, float] | None = None
  ref_deg: float = 0.0
  damping: float = 0.0
  armature: float = 0.0
  stiffness: float = 0.0
  cls: str = ""  # default class name (motor | spring | passive)


@dataclasses.dataclass(frozen=True)
class Capsule:
  """A capsule between two points of the body frame."""
  name: str
  radius: float
  a: Vec
  b: Vec
  role: str  # "collision" (ball / floor contact) or "visual"
  rgba: str = ""


@dataclasses.dataclass(frozen=True)
class Body:
  name: str
  pos: Vec
  mass: float
  com: Vec
  inertia: Vec  # ixx iyy izz ixy ixz iyz
  mirror: int  # local axis flipped by the sagittal reflection
  xyaxes: Vec | None = None
  joint: Joint | None = None
  geoms: tuple[Capsule, ...] = ()
  sites: tuple[tuple[str, Vec], ...] = ()
  children: tuple["Body", ...] = ()


# Colours of the visual geoms (group 1).
DARK = "0.15 0.15 0.17 1"
GREY = "0.55 0.57 0.6 1"
ORANGE = "0.93 0.45 0.1 1"
ROD = "0.75 0.75 0.78 1"

# --------------------------------------------------------------------------
# The left leg (hip roll body and everything below it).
# --------------------------------------------------------------------------
_FOOT = Body(
    "foot", pos=(0.408, -0.04, 0), mass=0.1498, com=(0.00474, 0.02748, -0.00014),
    inertia=(0.00017388, 0.00016793, 0.00033261, 0.00011814, 1.36e-06, -4e-07),
    mirror=2, joint=Joint(range_deg=(-140, -30), damping=1, armature=0.01225, cls="motor"),
    geoms=(
        Capsule("foot", 0.02, (-0.052821, 0.092622, 0), (0.069746, -0.010224, 0), "collision"),
        Capsule("foot_vis", 0.022, (-0.052821, 0.092622, 0), (0.069746, -0.010224, 0), "visual", DARK),
    ),
    # Foot site: the midpoint of the sole capsule axis (radius 0.02 above the sole).
    sites=(("foot", (0.0085, 0.0412, 0.0)),),
)

_PLANTAR = Body(
    "plantar_rod", pos=(0.055, 0, -0.00791), mass=0.1186, com=(0.17792, 0, 0),
    inertia=(2.779e-06, 0.001774, 0.001775, -2.34e-08, -8.1e-09, 0), mirror=2,
    joint=Joint(cls="passive"),
    geoms=(Capsule("plantar_vis", 0.006, (0, 0, 0), (0.35012, 0, 0), "visual", ROD),),
)

_FOOT_CRANK = Body(
    "foot_crank", pos=(0.058, -0.034, 0.02275), mass=0.1261, com=(0.00493, 2e-05, -0.00215),
    inertia=(2.6941e-05, 4.9621e-05, 6.3362e-05, -2.1e-09, -3.9623e-06, -1.09e-08), mirror=2,
    joint=Joint(range_deg=(-140, -30), damping=1, cls="passive"),
    children=(_PLANTAR,),
)

_HEEL_SPRING = Body(
    "heel_spring", pos=(-0.01269, -0.03059, 0.00092),
    xyaxes=(-0.91211, 0.40829, 0.036948, -0.40992, -0.90952, -0.068841),
    mass=0.126, com=(0.081, 0.0022, 0),
    inertia=(2.959e-05, 0.00022231, 0.0002007, 7.15e-06, -6e-07, 1e-07), mirror=2,
    joint=Joint(stiffness=1250, cls="spring"),
    geoms=(Capsule("heel_vis", 0.01, (0, 0, 0), (0.1, 0, 0), "visual", GREY),),
)

_TARSUS = Body(
    "tarsus", pos=(0.43476, 0.02, 0), xyaxes=(0.52992, 0.84805, 0, -0.84805, 0.52992, 0),
    mass=0.782, com=(0.11046, -0.03058, -0.00131),
    inertia=(0.00039238, 0.013595, 0.013674, 0.00023651, -4.987e-05, -4.82e-06), mirror=2,
    joint=Joint(range_deg=(50, 170), ref_deg=58, damping=0.1, cls="passive"),
    geoms=(
        Capsule("tarsus_upper", 0.028, (0.01, -0.03059, 0.00092), (0.23, -0.04, 0), "collision"),
        Capsule("tarsus_lower", 0.02, (0.208, -0.04, 0), (0.43, -0.04, 0), "collision"),
        Capsule("tarsus_vis", 0.024, (0.01, -0.045, 0), (0.43, -0.04, 0), "visual", GREY),
    ),
    children=(_HEEL_SPRING, _FOOT_CRANK, _FOOT),
)

_SHIN = Body(
    "shin", pos=(0.06068, 0.04741, 0), mass=0.577, com=(0.18338, 0.001169, 0.0002123),
    inertia=(0.00035939, 0.014728, 0.014707, -0.00020981, 2.266e-05, -1.2e-07), mirror=2,
    joint=Joint(range_deg=(-20, 20), stiffness=1500, damping=0.1, cls="spring"),
    geoms=(
        Capsule("shin", 0.03, (-0.045, 0.0, 0), (0.43476, 0.0, 0), "collision"),
        Capsule("shin_vis", 0.032, (-0.045, 0.01, 0), (0.43476, 0.0, 0), "visual", GREY),
    ),
    children=(_TARSUS,),
)

_KNEE_SPRING = Body(
    "knee_spring", pos=(0.06068, 0.08241, 0), mass=0.186, com=(0.0836, 0.0034, 0),
    inertia=(5.215e-05, 0.00041205, 0.0003669, 6.87e-06, 0, 0), mirror=2,
)

_KNEE = Body(
    "knee", pos=(0.12, 0, 0.0045), xyaxes=(0.70711, -0.70711, 0, 0.70711, 0.70711, 0),
    mass=0.7578, com=(0.023, 0.03207, -0.002181),
    inertia=(0.001376, 0.0010335, 0.0021637, -0.00039744, -4.085e-05, -5.374e-05), mirror=2,
    joint=Joint(range_deg=(-164, -37), ref_deg=-45, damping=1, armature=0.09344, cls="motor"),
    geoms=(Capsule("knee_vis", 0.035, (0, 0, 0), (0.06068, 0.06, 0), "visual", ORANGE),),
    children=(_KNEE_SPRING, _SHIN),
)

_ACHILLES = Body(
    "achilles_rod", pos=(0, 0, 0.045),
    xyaxes=(0.7922, -0.60599, -0.072096, 0.60349, 0.79547, -0.054922),
    mass=0.1567, com=(0.24719, 0, 0),
    inertia=(3.754e-06, 0.004487, 0.004488, -3.74e-08, -1.61e-08, 0), mirror=2,
    joint=Joint(kind="ball", damping=0.01, cls="passive"),
    geoms=(Capsule("achilles_vis", 0.007, (0, 0, 0), (0.5012, 0, 0), "visual", ROD),),
)

_HIP_PITCH = Body(
    "hip_pitch", pos=(0, 0, -0.09), xyaxes=(0, 0, -1, 1, 0, 0), mass=5.52,
    com=(0.05946, 5e-05, -0.03581),
    inertia=(0.010898, 0.029714, 0.030257, -0.0002669, -5.721e-05, 9.17e-06), mirror=2,
    joint=Joint(range_deg=(-50, 80), damping=1, armature=0.09344, cls="motor"),
    geoms=(Capsule("thigh_vis", 0.08, (0, 0, -0.05), (0.12, 0, -0.05), "visual", DARK),),
    children=(_ACHILLES, _KNEE),
)

_HIP_YAW = Body(
    "hip_yaw", pos=(0, 0, -0.07), xyaxes=(0, 0, 1, 0, 1, 0), mass=1.171,
    com=(0, -1e-05, -0.034277),
    inertia=(0.002443, 0.002803, 0.000842, -4e-08, 2.462e-07, -2.71e-08), mirror=1,
    joint=Joint(range_deg=(-22.5, 22.5), damping=1, armature=0.038125, cls="motor"),
    geoms=(Capsule("hip_yaw_vis", 0.045, (0, 0, 0), (0, 0, -0.08), "visual", ORANGE),),
    children=(_HIP_PITCH,),
)

LEFT_LEG = Body(
    "hip_roll", pos=(0.021, 0.135, 0), xyaxes=(0, 0, -1, 0, 1, 0), mass=1.82,
    com=(-0.01793, 0.0001, -0.04428),
    inertia=(0.003431, 0.003793, 0.002135, -6.65e-07, -0.00084, 3.99e-06), mirror=1,
    joint=Joint(range_deg=(-15, 22.5), damping=1, armature=0.038125, cls="motor"),
    geoms=(Capsule("hip_roll_vis", 0.05, (0, 0, 0), (0, 0, -0.07), "visual", DARK),),
    children=(_HIP_YAW,),
)

PELVIS = dict(
    mass=10.33, com=(0.05066, 0.000346, 0.02841),
    inertia=(0.085821, 0.049222, 0.08626, 1.276e-05, -0.00016022, -0.000414),
    imu=(0.03155, 0, -0.07996),
)

# Loop closures: (body1, body2, anchor in body1's frame).
LOOPS = (("plantar_rod", "foot", (0.35012, 0, 0)), ("achilles_rod", "heel_spring", (0.5012, 0, 0)))

# Motors: joint, gear, motor-side torque limit (N m).
MOTORS = (("hip_roll", 25, 4.5), ("hip_yaw", 25, 4.5), ("hip_pitch", 16, 12.2),
          ("knee", 16, 12.2), ("foot", 50, 0.9))

# Default joint PD gains per leg [hip roll, hip yaw, hip pitch, knee, foot],
# output side (N m / rad, N m s / rad): Li et al.'s Cassie gains.
DEFAULT_KP = (400.0, 200.0, 200.0, 500.0, 20.0)
DEFAULT_KD = (4.0, 4.0, 10.0, 20.0, 4.0)

# Standing pose of one leg, joint by joint in qpos order (left leg). Ball
# joints are quaternions (w, x, y, z).
HOME_LEFT = dict(
    hip_roll=(0.00449956,), hip_yaw=(0.0,), hip_pitch=(0.497301,),
    achilles_rod=(0.97861, -0.0164104, 0.0177766, -0.204298), knee=(-1.1997,),
    shin=(0.0,), tarsus=(1.42671,), heel_spring=(0.0,), foot_crank=(-1.52439,),
    plantar_rod=(1.50645,), foot=(-1.59681,),
)
HOME_PELVIS_Z = 1.0059301


# --------------------------------------------------------------------------
# Reflection.
# --------------------------------------------------------------------------
def _m(axis: int) -> np.ndarray:
  d = np.ones(3)
  d[axis] = -1.0
  return d


def _mirror_body(b: Body, parent_axis: int) -> Body:
  mp, mc = _m(parent_axis), _m(b.mirror)
  pos = tuple(mp * np.asarray(b.pos))
  xyaxes = None
  if b.xyaxes is not None:
    x, y = np.asarray(b.xyaxes[:3]), np.asarray(b.xyaxes[3:])
    xyaxes = tuple(np.concatenate([mc[0] * mp * x, mc[1] * mp * y]))
  ixx, iyy, izz, ixy, ixz, iyz = b.inertia
  inertia = (ixx, iyy, izz, mc[0] * mc[1] * ixy, mc[0] * mc[2] * ixz, mc[1] * mc[2] * iyz)
  joint = b.joint
  if joint is not None and joint.kind == "hinge" and b.mirror != 2:
    # Axis z reverses under this reflection: negate the angle convention.
    rng = None if joint.range_deg is None else (-joint.range_deg[1], -joint.range_deg[0])
    joint = dataclasses.replace(joint, range_deg=rng, ref_deg=-joint.ref_deg)
  geoms = tuple(dataclasses.replace(g, a=tuple(mc * np.asarray(g.a)), b=tuple(mc * np.asarray(g.b)))
                for g in b.geoms)
  sites = tuple((n, tuple(mc * np.asarray(p))) for n, p in b.sites)
  children = tuple(_mirror_body(c, b.mirror) for c in b.children)
  return dataclasses.replace(b, pos=pos, xyaxes=xyaxes, com=tuple(mc * np.asarray(b.com)),
                             inertia=inertia, joint=joint, geoms=geoms, sites=sites,
                             children=children)


def mirror_home(name: str, values: tuple[float, ...]) -> tuple[float, ...]:
  """Right-leg value of a left-leg home joint coordinate."""
  body = _find(LEFT_LEG, name)
  if body.joint.kind == "ball":
    # Quaternion of R' = M R M with M flipping local z: (w, -x, -y, z).
    w, x, y, z = values
    return (w, -x, -y, z)
  return tuple(-v for v in values) if body.mirror != 2 else values


def _find(b: Body, name: str) -> Body:
  if b.name == name:
    return b
  for c in b.children:
    try:
      return _find(c, name)
    except KeyError:
      pass
  raise KeyError(name)


# --------------------------------------------------------------------------
# XML emission.
# --------------------------------------------------------------------------
def _f(v: Vec) -> str:
  return " ".join(f"{float(x):.6g}" if abs(float(x)) > 0 else "0" for x in v)


def _emit_body(b: Body, side: str, indent: int, out: list[str]) -> None:
  pad = " " * indent
  attrs = f'name="{side}_{b.name}" pos="{_f(b.pos)}"'
  if b.xyaxes is not None:
    attrs += f' xyaxes="{_f(b.xyaxes)}"'
  out.append(f"{pad}<body {attrs}>")
  out.append(f'{pad}  <inertial pos="{_f(b.com)}" mass="{b.mass:g}" fullinertia="{_f(b.inertia)}"/>')
  j = b.joint
  if j is not None:
    ja = f'name="{side}_{b.name}" type="{j.kind}" class="{j.cls}"'
    if j.range_deg is not None:
      ja += f' range="{_f(j.range_deg)}"'
    if j.ref_deg:
      ja += f' ref="{j.ref_deg:g}"'
    if j.damping:
      ja += f' damping="{j.damping:g}"'
    if j.armature:
      ja += f' armature="{j.armature:g}"'
    if j.stiffness:
      ja += f' stiffness="{j.stiffness:g}"'
    out.append(f"{pad}  <joint {ja}/>")
  for g in b.geoms:
    cls = "collision" if g.role == "collision" else "visual"
    rgba = f' rgba="{g.rgba}"' if g.rgba else ""
    out.append(f'{pad}  <geom name="{side}_{g.name}" class="{cls}" size="{g.radius:g}" '
               f'fromto="{_f(tuple(g.a) + tuple(g.b))}"{rgba}/>')
  for n, p in b.sites:
    out.append(f'{pad}  <site name="{side}_{n}" pos="{_f(p)}"/>')
  for c in b.children:
    _emit_body(c, side, indent + 2, out)
  out.append(f"{pad}</body>")


HEADER = """<!--
  Cassie (Agility Robotics) for cassie-mjx. GENERATED by
  `python -m cassie_mjx.sim.build_cassie`: edit the generator, not this file.

  Full closed-loop model: floating pelvis, 10 motors, shin + heel springs, the
  passive tarsus driven by the achilles rod and the foot by the plantar rod,
  both loops closed by `connect` equalities. nq 35, nv 32, nu 10; 33.3 kg.

  Solver choices (measured, see docs/model.md and tests/test_model.py):
  * timestep 1/480 s (2.083 ms): exactly 16 physics steps per 30 Hz policy
    step. Menagerie's 0.5 ms is 4x slower to simulate; at about 2 ms MJX still
    matches C MuJoCo once the loop-closure equalities are softened.
  * Newton solver, 4 iterations, 6 line-search iterations. Measured in C
    MuJoCo over 1 s of PD motion against 100 iterations: 4 iterations differ
    by < 0.01 mm, 2 by 4 mm, 1 lets the loops come apart (0.9 m error).
  * equality solref 0.005 (2.4 x timestep; a time constant below 2 x timestep
    is stiffer than the integrator can resolve). Against a stiff-loop truth
    (0.5 ms, solref 0.002) over 1 s: 31 mm pelvis error and 3.0 mm loop
    opening, versus 86 mm and 7.6 mm at solref 0.008.
  * Euler integrator with implicit joint damping (eulerdamp on: turning it
    off made the spring/rod subsystem diverge).
  * All geoms have contype = conaffinity = 0. Contacts come only from the
    explicit <pair> list that cassie_mjx/sim/scene.py adds (feet-floor,
    ball-floor, ball-legs, foot-foot): MJX evaluates only those pairs.
  * Visual geoms (group 1, coloured) carry no mass and no contact; collision
    geoms are group 3 (hidden by default in renders).
-->
"""


def build_xml() -> str:
  right = _mirror_body(LEFT_LEG, 1)
  out = [HEADER, '<mujoco model="cassie">',
         '  <compiler angle="degree" autolimits="true"/>',
         '  <option timestep="0.00208333333" iterations="4" ls_iterations="6" solver="Newton"/>',
         "  <default>",
         '    <geom contype="0" conaffinity="0"/>',
         '    <equality solref="0.005 1"/>',
         '    <default class="motor"><joint limited="true"/></default>',
         '    <general ctrllimited="true" forcelimited="true"/>',
         '    <default class="spring"><joint/></default>',
         '    <default class="passive"><joint/></default>',
         '    <default class="collision"><geom type="capsule" group="3" rgba="0.8 0.2 0.2 0.4"/></default>',
         '    <default class="visual"><geom type="capsule" group="1" mass="0"/></default>',
         "  </default>",
         "  <worldbody>",
         f'    <body name="pelvis" pos="0 0 {HOME_PELVIS_Z}">',
         '      <camera name="track" pos="0 -3.2 0.4" xyaxes="1 0 0 0 0.2 1" mode="trackcom"/>',
         '      <camera name="side" pos="3.2 0 0.4" xyaxes="0 1 0 -0.2 0 1" mode="trackcom"/>',
         f'      <inertial pos="{_f(PELVIS["com"])}" mass="{PELVIS["mass"]:g}" '
         f'fullinertia="{_f(PELVIS["inertia"])}"/>',
         '      <freejoint name="pelvis"/>',
         '      <geom name="pelvis_vis" type="ellipsoid" class="visual" size="0.15 0.12 0.13" '
         f'pos="0.03 0 0.03" rgba="{DARK}"/>',
         '      <geom name="pelvis_collision" type="sphere" class="collision" size="0.14" pos="0.03 0 0.02"/>',
         f'      <site name="imu" pos="{_f(PELVIS["imu"])}"/>']
  _emit_body(LEFT_LEG, "left", 6, out)
  _emit_body(right, "right", 6, out)
  out += ["    </body>", "  </worldbody>", "  <equality>"]
  for side in ("left", "right"):
    for b1, b2, anchor in LOOPS:
      out.append(f'    <connect name="{side}_{b1}_loop" body1="{side}_{b1}" body2="{side}_{b2}" '
                 f'anchor="{_f(anchor)}"/>')
  out += ["  </equality>", "  <actuator>"]
  # Joint PD servos at the physics rate: ctrl is the target joint angle (rad),
  # the actuator force is the motor-side torque, clipped to the motor limit,
  # and the joint torque is gear x force. The gains written here are the
  # defaults of DEFAULT_KP / DEFAULT_KD; cassie_mjx.sim.scene.set_pd_gains
  # rewrites them from the config.
  for side, body in (("left", LEFT_LEG), ("right", right)):
    for i, (joint, gear, limit) in enumerate(MOTORS):
      lo, hi = _find(body, joint).joint.range_deg
      kp, kd = DEFAULT_KP[i], DEFAULT_KD[i]
      out.append(f'    <general name="{side}_{joint}" joint="{side}_{joint}" gear="{gear}" '
                 f'ctrlrange="{math.radians(lo):.6g} {math.radians(hi):.6g}" '
                 f'forcerange="{-limit:g} {limit:g}" gaintype="fixed" biastype="affine" '
                 f'gainprm="{kp / gear:.6g}" biasprm="0 {-kp / gear**2:.6g} {-kd / gear**2:.6g}"/>')
  out += ["  </actuator>", "</mujoco>", ""]
  return "\n".join(out)


def home_qpos(skip: tuple[str, ...] = ()) -> np.ndarray:
  """Home keyframe of the robot alone (35 values), without the joints named
  in ``skip`` (one leg's names, e.g. ``("foot_crank", "plantar_rod")``)."""
  q = [0.0, 0.0, HOME_PELVIS_Z, 1.0, 0.0, 0.0, 0.0]
  for side in ("left", "right"):
    for name, vals in HOME_LEFT.items():
      if name not in skip:
        q += list(vals if side == "left" else mirror_home(name, vals))
  return np.asarray(q)


def main() -> None:
  ASSET_PATH.parent.mkdir(parents=True, exist_ok=True)
  ASSET_PATH.write_text(build_xml())
  print(f"wrote {ASSET_PATH}")


if __name__ == "__main__":
  main()
