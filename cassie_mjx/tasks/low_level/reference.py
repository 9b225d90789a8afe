"""Reference motions for the low-level policy: standing and one whole hop.

Method: key phases + smooth splines for the pelvis height and the feet, and
inverse kinematics of Cassie's leg with MuJoCo for the motor angles.

* Pelvis height: stand -> crouch (cosine), push-off (cubic Hermite ending at
  the take-off height with the take-off velocity), ballistic flight
  (``vz0 = g T_flight / 2``), landing absorption (Hermite from the landing
  velocity down to a crouch), recovery to standing (cosine).
* Feet: on the floor in stance; in flight they are tucked up along a sine to
  ``foot_peak`` above the floor (default 0.40 m for the foot site, 0.38 m for
  the sole: above the default 0.28 m ball plus 5 cm).
* Motor angles: for every control step, the leg length ``pelvis - foot`` is
  turned into hip roll, hip pitch, knee and foot motor angles by damped
  Gauss-Newton IK on the MuJoCo model: the foot site is placed under the hip
  and the sole kept level; the passive tarsus follows the knee through the
  achilles-rod loop (solved exactly, springs at rest).
* Commanded hop velocity (vx, vy) shapes the reference through a profile
  ``s(t)`` in [0, 1] (0 while crouching, rising during push-off, 1 in flight,
  back to 0 during landing): reference pelvis velocity ``v s(t)`` and
  displacement ``v integral(s)``. With ``foot_placement`` 0 (the default)
  the motor reference is the same for every
  velocity and the policy's residual action has to add the lean a moving
  hop needs. With ``foot_placement`` g > 0 the feet are placed as a moving
  hop places them: planted on the floor in stance while the pelvis travels
  over them (behind the hip at take-off, ahead of it at touchdown), swung
  between the two in flight; the offsets per m/s are scaled by g. The IK is
  solved at +-1 m/s along x and along y, and the env interpolates the motor
  angles piecewise linearly in (vx, vy) (``JumpReference.motor_delta``).
* How ``s(t)`` rises and falls (``jump.launch``). ``ramp`` (the default):
  0 through the crouch, a cosine from 0 to 1 during
  push-off, a cosine down to ``landing_speed_fraction`` during absorption and
  to 0 during recovery. That is kinematics only: an upright Cassie whose
  feet stay planted can only accelerate its pelvis sideways by putting its
  centre of pressure behind it, and at 1 m/s the ramp needs the centre of
  pressure 0.31 m behind the foot, where the foot reaches 0.08 m
  (``launch_cop``; docs/low_level.md, "Dynamics of the horizontal motion").
  ``pendulum`` (the shipped
  π_L's, configs/low_level_pendulum.yaml): the pelvis
  moves as a point mass on massless legs over planted feet (the linear
  inverted pendulum with the height profile above, ``x'' = (x - p)(z'' + g)
  / (z - h)``). At launch the centre of pressure ``p`` sits a fixed
  distance behind the foot site from the start of the crouch on, chosen so
  that the pelvis leaves the floor at the commanded velocity; at landing the
  feet touch down ahead of the pelvis, the centre of pressure stays ahead
  of the foot site through absorption and moves back under it during
  recovery, both chosen so that the pelvis comes to rest over the feet
  when recovery ends. The
  centres of pressure per m/s are ``JumpReference.launch_cop`` and
  ``landing_cop``.

Everything is computed once, in numpy, into fixed-size arrays that the
jitted env indexes by phase (``JumpReference``).
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco
import numpy as np

from cassie_mjx.sim import robot, scene

G = 9.81
LAUNCHES = ("ramp", "pendulum")  # JumpConfig.launch
FOOT_HALF_LENGTH = 0.08  # m: the sole capsule reaches this far either side of the foot site (cassie.xml)


@dataclasses.dataclass(frozen=True)
class JumpConfig:
  """Timing (s) and geometry (m) of the reference hop; 30 Hz control steps."""
  ctrl_dt: float = 1.0 / 30.0  # s, one reference row; the low-level env sets it to its control period
  stand_height: float = 0.98  # pelvis height standing
  crouch_height: float = 0.82  # pelvis height at the bottom of the crouch and of the landing absorption
  takeoff_height: float = 0.98  # pelvis height at take-off and touchdown
  crouch_time: float = 0.3  # stand -> crouch (cosine)
  push_time: float = 0.2  # push-off: crouch -> take-off
  flight_time: float = 0.4  # ballistic flight
  absorb_time: float = 0.2  # landing absorption: touchdown -> crouch
  recover_time: float = 0.3  # crouch -> standing (cosine)
  foot_peak: float = 0.40  # foot-site height at mid-flight (the sole 2 cm lower)
  stance_half_width: float = 0.10  # foot sites this far either side of the pelvis centre line
  landing_speed_fraction: float = 0.3  # s(t) at the end of absorption
  foot_placement: float = 0.0  # gain on a moving hop's planted-foot offsets: 0 = feet under the hips, 1 = planted
  launch: str = "ramp"  # how s(t) rises and falls: "ramp" (kinematic cosines) or "pendulum" (module docstring)
  toe_feedforward: float = 0.0  # gain on the toe-motor feed-forward (JumpReference.toe_torque) x vx; 0 = off
  load_shift: float = 0.0  # gain on the leg-thrust feed-forward (JumpReference.leg_torque) x vy; 0 = off
  landing_feedforward: float = 1.0  # gain on both feed-forwards from touchdown on (0 = the launch only)

  def __post_init__(self):
    for f in dataclasses.fields(self):
      if f.name not in ("foot_placement", "launch", "toe_feedforward", "load_shift",
                        "landing_feedforward") and getattr(self, f.name) <= 0:
        raise ValueError(f"jump.{f.name} must be > 0, got {getattr(self, f.name)}")
    for name, hi in (("toe_feedforward", 1.5), ("load_shift", 3.0), ("landing_feedforward", 1.5)):
      if not 0 <= getattr(self, name) <= hi:
        raise ValueError(f"jump.{name} must be in [0, {hi}], got {getattr(self, name)}")
    if self.launch not in LAUNCHES:
      raise ValueError(f"jump.launch must be one of {list(LAUNCHES)}, got {self.launch!r}")
    if not 0 <= self.foot_placement <= 1.5:
      raise ValueError(f"jump.foot_placement must be in [0, 1.5], got {self.foot_placement}")
    if not self.crouch_height < self.stand_height:
      raise ValueError(f"jump.crouch_height ({self.crouch_height}) must be below "
                       f"jump.stand_height ({self.stand_height})")


@dataclasses.dataclass(frozen=True)
class JumpReference:
  """Per-control-step arrays of one hop (length ``n``); index by phase."""
  pelvis_z: np.ndarray  # (n,) pelvis height
  pelvis_vz: np.ndarray  # (n,) vertical velocity
  speed: np.ndarray  # (n,) s(t): fraction of the commanded horizontal velocity
  travel: np.ndarray  # (n,) integral of s(t) dt: horizontal displacement per (m/s)
  foot_z: np.ndarray  # (n,) foot-site height of both feet
  stance: np.ndarray  # (n,) 1 where the feet should be on the floor
  # (n,) horizontal foot-site offset from the hip per m/s of command (planted
  # feet; already scaled by ``foot_placement``)
  foot_offset: np.ndarray
  # (4, n, nq) whole-model pose at a command of +1, -1 m/s along x, then
  # +1, -1 along y, minus ``qpos`` (legs only; zeros when ``foot_placement``
  # is 0)
  qpos_delta: np.ndarray
  qpos: np.ndarray  # (n, nq) whole-model pose of each row (pelvis at x = y = 0), for resets mid-hop
  qvel: np.ndarray  # (n, nv) its velocity (hop velocity excluded: it scales with the command)
  stand_qpos: np.ndarray  # (nq,) standing pose
  stand_height: float
  flight: tuple[int, int]  # [first, last] flight step
  # Centre of pressure per m/s of command, ahead of the foot site (m), that
  # the pelvis motion needs with the feet planted and the pelvis upright:
  # (n_launch,) over the crouch and push-off (from standing to take-off),
  # (n_landing,) from touchdown to the end of recovery. Computed for either
  # ``launch``; the foot reaches ``FOOT_HALF_LENGTH``.
  launch_cop: np.ndarray
  landing_cop: np.ndarray
  # (n,) toe-motor torque per foot per m/s of vx (N m) that puts the centre
  # of pressure at ``launch_cop`` / ``landing_cop`` under the reference's
  # vertical load (the pelvis height profile's m (z'' + g) / 2 per foot; 0 in
  # flight). Positive turns the toe up and moves the centre of pressure back.
  toe_torque: np.ndarray
  # (n, 10) motor torques per m/s of vy (N m; hip roll, hip pitch and knee)
  # that move the vertical load from one foot to the other so that the
  # centre of pressure sits ``launch_cop`` / ``landing_cop`` to the side of
  # the feet's midpoint: each foot's vertical force changes by
  # +-load x cop / stance_half_width (``LegIK.thrust_torque``; 0 in flight).
  leg_torque: np.ndarray
  motor_qpos: np.ndarray  # (10,) qpos addresses of the motor joints (robot.Layout.motor_qpos)

  # The motor references are the motor joints of the poses: one source.
  @property
  def motors(self) -> np.ndarray:
    """(n, 10) motor angle reference (hop in place)."""
    return self.qpos[:, self.motor_qpos]

  @property
  def motor_delta(self) -> np.ndarray:
    """(4, n, 10) the motor part of ``qpos_delta``: the lean of the legs."""
    return self.qpos_delta[:, :, self.motor_qpos]

  @property
  def stand_motors(self) -> np.ndarray:
    """(10,) standing motor reference."""
    return self.stand_qpos[self.motor_qpos]

  @property
  def n(self) -> int:
    return len(self.pelvis_z)


def _hermite(p0, v0, p1, v1, T, tau):
  """Cubic Hermite on [0, T] evaluated at tau in [0, 1]."""
  h00 = 2 * tau**3 - 3 * tau**2 + 1
  h10 = tau**3 - 2 * tau**2 + tau
  h01 = -2 * tau**3 + 3 * tau**2
  h11 = tau**3 - tau**2
  return h00 * p0 + h10 * T * v0 + h01 * p1 + h11 * T * v1


def _smooth(tau):
  return 0.5 - 0.5 * np.cos(np.pi * tau)


class LegIK:
  """Inverse kinematics of one leg on the MuJoCo model (pelvis fixed upright)."""

  def __init__(self, model: mujoco.MjModel):
    self.m = model
    self.d = mujoco.MjData(model)
    self.lay = robot.Layout.from_model(model)
    self.home = self.lay.home_qpos.copy()
    self.home[0:7] = [0, 0, 1.0, 1, 0, 0, 0]
    J = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)
    self.q = {s: {j: int(model.jnt_qposadr[J(f"{s}_{j}")]) for j in
                  ("hip_roll", "hip_yaw", "hip_pitch", "knee", "shin", "tarsus", "heel_spring", "foot")}
              for s in ("left", "right")}
    self.site = {s: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{s}_foot") for s in ("left", "right")}
    self.foot_geom = {s: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{s}_foot") for s in ("left", "right")}
    self.eq = {s: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, f"{s}_achilles_rod_loop")
               for s in ("left", "right")}
    self._qpos = self.home.copy()
    self.home_pitch = {s: self._foot_pitch(s, self.home) for s in ("left", "right")}

  def _fk(self, qpos):
    self.d.qpos[:] = qpos
    mujoco.mj_kinematics(self.m, self.d)

  def _foot_pitch(self, side, qpos):
    self._fk(qpos)
    g = self.foot_geom[side]
    axis = self.d.geom_xmat[g].reshape(3, 3)[:, 2]  # capsule axis
    return np.arctan2(axis[2], np.hypot(axis[0], axis[1]))

  def _loop_gap(self, side, qpos):
    """Achilles rod length error (m) for this configuration."""
    self._fk(qpos)
    e = self.eq[side]
    b1, b2 = self.m.eq_obj1id[e], self.m.eq_obj2id[e]
    p1 = self.d.xpos[b1]
    p2 = self.d.xpos[b2] + self.d.xmat[b2].reshape(3, 3) @ self.m.eq_data[e, 3:6]
    return np.linalg.norm(p2 - p1) - np.linalg.norm(self.m.eq_data[e, 0:3])

  def tarsus_for(self, side, qpos):
    """Tarsus angle that closes the achilles loop: the Illinois variant of
    regula falsi on the bracket [50, 170] degrees. It keeps the root
    bracketed like bisection and converges superlinearly (about 10
    evaluations of the loop instead of 60: building a reference takes a
    fifth of the time); it stops when the rod length is right to 1e-13 m."""
    lo, hi = np.deg2rad(50.0), np.deg2rad(170.0)
    q = qpos.copy()
    ia = self.q[side]["tarsus"]

    def f(t):
      q[ia] = t
      return self._loop_gap(side, q)

    flo, fhi = f(lo), f(hi)
    if flo * fhi > 0:
      raise ValueError(f"achilles loop cannot close for {side} knee {qpos[self.q[side]['knee']]:.3f}")
    kept = 0  # which end stayed in the last step: +1 lo, -1 hi
    for _ in range(100):
      t = (lo * fhi - hi * flo) / (fhi - flo)
      ft = f(t)
      if abs(ft) < 1e-13 or hi - lo < 1e-15:
        return t
      if ft * flo > 0:
        lo, flo = t, ft
        if kept == -1:
          fhi *= 0.5  # hi stayed twice: halve its weight (Illinois)
        kept = -1
      else:
        hi, fhi = t, ft
        if kept == 1:
          flo *= 0.5
        kept = 1
    return t

  def _set(self, side, qpos, x):
    q = qpos.copy()
    idx = self.q[side]
    q[idx["hip_roll"]], q[idx["hip_pitch"]], q[idx["knee"]], q[idx["foot"]] = x
    q[idx["shin"]] = 0.0
    q[idx["heel_spring"]] = 0.0
    q[idx["tarsus"]] = self.tarsus_for(side, q)
    return q

  def _residual(self, side, qpos, x, target):
    q = self._set(side, qpos, x)
    self._fk(q)
    pos = self.d.site_xpos[self.site[side]] - q[0:3]
    pitch = self._foot_pitch(side, q)
    return np.concatenate([pos - target, [0.3 * (pitch - self.home_pitch[side])]]), q

  def _jacobian(self, side, qpos, x, target, eps):
    """The residual at motor angles ``x`` and its forward-difference Jacobian."""
    r = self._residual(side, qpos, x, target)[0]
    jac = np.zeros((4, 4))
    for k in range(4):
      dx = np.zeros(4)
      dx[k] = eps
      jac[:, k] = (self._residual(side, qpos, x + dx, target)[0] - r) / eps
    return r, jac

  def solve(self, side, target, x0=None, iters=30):
    """Motor angles [roll, pitch, knee, foot] putting the foot site at
    ``target`` (pelvis frame, pelvis upright at the origin), sole level."""
    idx = self.q[side]
    x = np.array([self.home[idx[j]] for j in ("hip_roll", "hip_pitch", "knee", "foot")]) if x0 is None else x0.copy()
    for _ in range(iters):
      r, jac = self._jacobian(side, self.home, x, target, 1e-5)
      if np.linalg.norm(r) < 1e-6:
        break
      x = x - np.linalg.solve(jac.T @ jac + 1e-6 * np.eye(4), jac.T @ r)
    r, _ = self._residual(side, self.home, x, target)
    if np.linalg.norm(r[:3]) > 2e-3:
      raise ValueError(f"IK failed for the {side} foot at {np.round(target, 3)} "
                       f"(error {np.linalg.norm(r[:3]) * 1e3:.1f} mm): out of reach?")
    return x

  def motors_for_leg_length(self, length, half_width, x0=None, offset=(0.0, 0.0)):
    """All 10 motor angles for both feet ``half_width`` either side of the
    pelvis centre line, ``length`` (pelvis-to-foot-site) below the pelvis,
    both shifted horizontally by ``offset`` (x, y; pelvis frame)."""
    out, sol = [], {}
    for side, sign in (("left", 1.0), ("right", -1.0)):
      y = sign * half_width + offset[1]
      sol[side] = self.solve(side, np.array([offset[0], y, -length]),
                             None if x0 is None else x0[side])
      roll, pitch, knee, foot = sol[side]
      out += [roll, 0.0, pitch, knee, foot]
    return np.array(out), sol

  def thrust_torque(self, side, qpos, dfz):
    """Motor torques [roll, pitch, knee, foot] (N m) that add ``dfz`` (N) of
    vertical floor force under this foot, directed along the leg (foot site
    to pelvis, so that the whole body's force still points at the pelvis),
    with the sole flat on the floor and no foot-motor torque: the statics of
    the leg on pose ``qpos`` (pelvis upright), ``tau = -J^T f - M P`` where
    J is the foot site's Jacobian in the motor angles (loop closed), P the
    sole pitch's, and the floor's moment M takes what the foot would carry."""
    idx = self.q[side]
    x = np.array([qpos[idx[j]] for j in ("hip_roll", "hip_pitch", "knee", "foot")])
    r0, jac = self._jacobian(side, qpos, x, np.zeros(3), 1e-6)
    p, J, P = r0[:3], jac[:3], jac[3] / 0.3  # foot site from the pelvis; undo the residual's weight
    f = dfz / p[2] * p  # along the leg, pointing from the foot at the pelvis; vertical part dfz
    tau = -J.T @ f
    return tau - tau[3] / P[3] * P

  def qpos_for(self, sol, pelvis_z):
    """The whole-model pose (loops closed, springs at rest) of an IK
    solution of :meth:`motors_for_leg_length`, pelvis upright at height
    ``pelvis_z`` above x = y = 0."""
    q = self.home.copy()
    q[2] = pelvis_z
    for side in ("left", "right"):
      q = self._set(side, q, sol[side])
    return q


def _segments(cfg: JumpConfig):
  """The pelvis height profile as (steps, height(tau)) segments, tau in [0, 1]
  over each: crouch, push-off, flight, absorption, recovery."""
  dt = cfg.ctrl_dt
  steps = lambda T: max(1, int(round(T / dt)))
  nf = steps(cfg.flight_time)
  Tf = nf * dt
  vz0 = G * Tf / 2.0
  np_, na = steps(cfg.push_time), steps(cfg.absorb_time)
  drop = cfg.stand_height - cfg.crouch_height
  return [
      (steps(cfg.crouch_time), lambda tau: cfg.stand_height - drop * _smooth(tau)),
      (np_, lambda tau: _hermite(cfg.crouch_height, 0.0, cfg.takeoff_height, vz0, np_ * dt, tau)),
      (nf, lambda tau: cfg.takeoff_height + vz0 * tau * Tf - 0.5 * G * (tau * Tf) ** 2),
      (na, lambda tau: _hermite(cfg.takeoff_height, -vz0, cfg.crouch_height, 0.0, na * dt, tau)),
      (steps(cfg.recover_time), lambda tau: cfg.crouch_height + drop * _smooth(tau)),
  ]


def _pendulum(segs, dt, x0, v0, cop, substeps: int = 64):
  """Linear inverted pendulum over the floor, ``x'' = (x - cop(t)) (z'' + g) / z``,
  with the height ``z(t)`` of ``segs`` (consecutive segments); RK4.
  Returns (x, v) at the end of every control step."""
  def z_and_zdd(t):
    # Height and its second difference inside the segment that holds t.
    for n, f in segs:
      T = n * dt
      if t <= T:
        break
      t -= T
    t = min(t, T)
    eps = 1e-4 * T
    a, b = max(t - eps, 0.0), min(t + eps, T)
    m = 0.5 * (a + b)
    return f(t / T), (f(a / T) - 2 * f(m / T) + f(b / T)) / (0.5 * (b - a)) ** 2

  def acc(t, x):
    z, zdd = z_and_zdd(t)
    return (x - cop(t)) * (zdd + G) / z

  n_steps = sum(n for n, _ in segs)
  h = dt / substeps
  x, v, t = float(x0), float(v0), 0.0
  xs, vs = [], []
  for _ in range(n_steps):
    for _ in range(substeps):
      k1x, k1v = v, acc(t, x)
      k2x, k2v = v + 0.5 * h * k1v, acc(t + 0.5 * h, x + 0.5 * h * k1x)
      k3x, k3v = v + 0.5 * h * k2v, acc(t + 0.5 * h, x + 0.5 * h * k2x)
      k4x, k4v = v + h * k3v, acc(t + h, x + h * k3x)
      x += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
      v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
      t += h
    xs.append(x); vs.append(v)
  return np.array(xs), np.array(vs)


def _pendulum_speed(cfg: JumpConfig, segs):
  """``s(t)`` and ``travel`` (per m/s) of ``launch: pendulum`` for the crouch +
  push-off and for absorption + recovery, and the two centres of pressure
  (per m/s, ahead of the foot site): ``-delta`` from the start of the crouch
  to take-off, ``p0`` through absorption and back to 0 during recovery."""
  dt = cfg.ctrl_dt
  launch, landing = segs[:2], segs[3:]
  # Launch from rest over the foot site: linear in delta, so solve at delta = 1.
  x1, v1 = _pendulum(launch, dt, 0.0, 0.0, lambda t: -1.0)
  delta = 1.0 / v1[-1]
  # Landing at 1 m/s with the feet d ahead, the centre of pressure p0 ahead
  # of the foot site through absorption, then linearly back under it by the
  # end of recovery: x(T) = v(T) = 0 (at rest over the feet) fixes (d, p0).
  Ta, T = landing[0][0] * dt, sum(n for n, _ in landing) * dt
  shape = lambda t: 1.0 if t < Ta else (T - t) / (T - Ta)
  basis = [_pendulum(landing, dt, x0, v0, (lambda t, c=c: c * shape(t)))
           for x0, v0, c in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))]
  end = np.array([[b[0][-1], b[1][-1]] for b in basis])  # rows: x0, v0, cop
  d, p0 = np.linalg.solve(np.stack([-end[0], end[2]], axis=1), -end[1])
  xl = -d * basis[0][0] + basis[1][0] + p0 * basis[2][0]
  vl = -d * basis[0][1] + basis[1][1] + p0 * basis[2][1]
  return (v1 * delta, x1 * delta), (vl, xl + d), (-delta, p0)


def _cop_needed(x, z, dt):
  """Centre of pressure (ahead of the planted foot at x = 0) that moves an
  upright point-mass pelvis along the sampled ``x(t), z(t)``."""
  xdd = np.gradient(np.gradient(x, dt), dt)
  zdd = np.gradient(np.gradient(z, dt), dt)
  return x - xdd * z / (zdd + G)


def _profiles(cfg: JumpConfig):
  dt = cfg.ctrl_dt
  segs = _segments(cfg)
  (nc, _), (npush, _), (nf, _), (na, _), (nr, _) = segs
  z, s, fz, stance = [], [], [], []
  for k, (n, f) in enumerate(segs):
    for i in range(n):
      z.append(f((i + 1) / n))
      stance.append(0.0 if k == 2 else 1.0)
      fz.append(cfg.foot_peak * np.sin(np.pi * (i + 1) / (n + 1)) if k == 2 else 0.0)
  first_flight, last_flight = nc + npush, nc + npush + nf - 1
  if cfg.launch == "ramp":
    s = ([0.0] * nc + [_smooth((i + 1) / npush) for i in range(npush)] + [1.0] * nf
         + [1.0 - (1.0 - cfg.landing_speed_fraction) * _smooth((i + 1) / na) for i in range(na)]
         + [cfg.landing_speed_fraction * (1.0 - _smooth((i + 1) / nr)) for i in range(nr)])
    s = np.array(s)
    travel = np.cumsum(s) * dt
  else:
    (s_up, x_up), (s_down, x_down), _ = _pendulum_speed(cfg, segs)
    take = x_up[-1]
    x_fl = take + dt * np.arange(1, nf + 1)
    s = np.concatenate([s_up, np.ones(nf), s_down])
    travel = np.concatenate([x_up, x_fl, x_fl[-1] + x_down])
  z = np.array(z)
  vz = np.gradient(z, dt)
  # The centre of pressure each motion needs (feet planted at the origin
  # until take-off, at the hop's end point from touchdown on).
  up = slice(0, first_flight)
  launch_cop = _cop_needed(np.concatenate([[0.0], travel[up]]),
                           np.concatenate([[cfg.stand_height], z[up]]), dt)[1:]
  down = slice(last_flight, len(z))
  landing_cop = _cop_needed(np.concatenate([travel[down], [travel[-1]]]) - travel[-1],
                            np.concatenate([z[down], [cfg.stand_height]]), dt)[1:-1]
  return (z, vz, s, travel, np.array(fz), np.array(stance), (first_flight, last_flight),
          (launch_cop, landing_cop))


FOOT_SITE_REST = 0.02  # foot-site height above the floor with the sole on it


def _foot_offset(travel, flight):
  """Foot-site offset from the hip (per m/s) of feet that stay where they
  are on the floor while the pelvis travels ``travel``: planted at the
  origin until take-off, swung (smoothly) in flight to where the pelvis
  ends the hop, planted there from touchdown on."""
  first, last = flight
  end = travel[-1]
  off = np.empty_like(travel)
  off[:first] = -travel[:first]
  take, land = -travel[first - 1], end - travel[last]
  nf = last - first + 1
  for k in range(nf):
    off[first + k] = take + (land - take) * _smooth((k + 1) / nf)
  off[last + 1:] = end - travel[last + 1:]
  return off


@functools.lru_cache(maxsize=1)
def reference_model() -> mujoco.MjModel:
  """The model whose qpos/qvel layout the reference's poses use: the
  default scene's (full linkage, free ball). Compiled once and shared:
  read it, do not change it."""
  return scene.make_model()


@functools.lru_cache(maxsize=8)
def make_jump_reference(cfg: JumpConfig = JumpConfig(), model_key: str = "default") -> JumpReference:
  """Builds the hop reference (cached per config)."""
  del model_key
  ik = LegIK(reference_model())
  z, vz, s, travel, fz, stance, flight, (launch_cop, landing_cop) = _profiles(cfg)
  hw = cfg.stance_half_width
  poses, sols, x0 = [], [], None
  for zi, fi in zip(z, fz):
    _, x0 = ik.motors_for_leg_length(zi - (FOOT_SITE_REST + fi), hw, x0)
    sols.append(x0)
    poses.append(ik.qpos_for(x0, zi))
  offset = cfg.foot_placement * _foot_offset(travel, flight)
  qdelta = np.zeros((4, len(poses), len(poses[0])))
  if cfg.foot_placement > 0:
    for d, (ax, sign) in enumerate(((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0))):
      for i, (zi, fi) in enumerate(zip(z, fz)):
        xy = np.zeros(2)
        xy[ax] = sign * offset[i]
        _, sol_d = ik.motors_for_leg_length(zi - (FOOT_SITE_REST + fi), hw, sols[i], offset=xy)
        qdelta[d, i] = ik.qpos_for(sol_d, zi) - poses[i]
  first, last = flight
  zz = np.concatenate([[cfg.stand_height], z, [cfg.stand_height]])
  load = float(ik.m.body_subtreemass[ik.m.body("pelvis").id]) * (
      np.gradient(np.gradient(zz, cfg.ctrl_dt), cfg.ctrl_dt)[1:-1] + G) / 2.0
  cop = np.zeros(len(z))
  cop[:first], cop[last + 1:] = launch_cop, landing_cop  # rows up to take-off, after touchdown
  toe_torque = -cop * load * stance
  # The sideways centre of pressure from the load split between the feet
  # (+-hw): the left foot's vertical force changes by load * cop / hw per m/s.
  leg_torque = np.zeros((len(z), 10))
  for i in np.flatnonzero(stance):
    dfz = load[i] * cop[i] / hw
    for k, (side, sign) in enumerate((("left", 1.0), ("right", -1.0))):
      leg_torque[i, 5 * k + np.array([0, 2, 3, 4])] = ik.thrust_torque(side, poses[i], sign * dfz)
  _, sol = ik.motors_for_leg_length(cfg.stand_height - FOOT_SITE_REST, hw)
  poses = np.array(poses)
  # Central differences of the poses (one-sided at the ends) = joint velocities.
  model = ik.m
  vel = np.zeros((len(poses), model.nv))
  for i in range(len(poses)):
    a, b = max(i - 1, 0), min(i + 1, len(poses) - 1)
    mujoco.mj_differentiatePos(model, vel[i], (b - a) * cfg.ctrl_dt, poses[a], poses[b])
  return JumpReference(pelvis_z=z, pelvis_vz=vz, speed=s, travel=travel, foot_z=FOOT_SITE_REST + fz,
                       stance=stance, foot_offset=offset, qpos_delta=qdelta,
                       launch_cop=launch_cop, landing_cop=landing_cop, toe_torque=toe_torque, leg_torque=leg_torque,
                       qpos=poses, qvel=vel, stand_qpos=ik.qpos_for(sol, cfg.stand_height),
                       stand_height=cfg.stand_height, flight=flight, motor_qpos=np.asarray(ik.lay.motor_qpos))
