"""The MuJoCo twin: a TRUE HSR-JR680 (nominal + injected errors) pressing a dial
indicator on a gauge fixture at its TRUE pose.

Model (generated MJCF, from the same D-H definition as :mod:`calib.kinematics`):

- one body per joint: body i sits at frame (i-1) rotated by theta_i about z, its hinge
  is that z axis; the constant part ``Tz(d) Tx(a) Rx(alpha) Ry(beta)`` places the next
  body; the flange follows joint 6. Links are capsules with ASSUMED masses and inertias
  of an 80 kg-class arm (:data:`LINK_MASS_KG`).
- joints are position servos (MuJoCo position actuators) whose gain is the joint
  stiffness of the profile, so the arm sags under gravity by torque / stiffness; the
  encoder reports the motor side (the servo target), as on a geared arm. With
  ``compliance: false`` gravity is compensated and the joints are very stiff.
- the indicator: a plunger on a slide joint along the flange axis at (tx, ty), range
  12.7 mm, a spring giving 1.0 N at rest and 1.5 N at full travel, a ball stylus.
- the fixture: one slab per gauge face, its top surface on the TRUE plane; a face tied
  parallel above its root (a gauge block's top) is a solid of the full block length.
- contact (NOTES.md): solimp d = 0.9999, solref time constant 2 dt, dt 0.5 ms; the
  reading is ``q_plunger - contact.dist`` (the penetration added back), divided by the
  indicator's span factor (1 + g).

Non-geometric effects (switchable in ``configs/twins/*.yaml``): repeatability (a fresh
unobserved joint offset at every stop), compliance (gravity sag), Gaussian noise,
quantisation, rare outliers, slow drift of the stylus length.

Time is simulation time: nothing here reads the wall clock; a twin is bit-for-bit
repeatable for a seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field

from calib.clearance import (
    LINK_RADIUS_M,
    LINK_SPAN,
    TOOL_RADIUS_M,
    TOOL_TIP_CLEARANCE_M,
    fixture_boxes,
)
from calib.gauge import Gauge
from calib.io import load_yaml_mapping, validate
from calib.kinematics import I_TOOL, N_JOINTS, FloatArray
from calib.robot import INDICATOR_TRAVEL, Robot, save_robot
from calib.synthetic import Truth, make_truth

PLUNGER_RANGE = INDICATOR_TRAVEL
SPRING_FORCE_REST = 1.0
SPRING_FORCE_FULL = 1.5
#: Defaults of the profile's physics: ASSUMED link masses (kg) of an 80 kg-payload arm,
#: joints 1..6 (the flange carries 6).
LINK_MASS_KG = (300.0, 180.0, 120.0, 45.0, 20.0, 8.0)
#: ASSUMED reflected rotor inertia (kg m^2) per joint (geared servo motors).
ARMATURE = (60.0, 60.0, 30.0, 5.0, 5.0, 2.0)


class _Errors(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sigma_length_mm: float = Field(ge=0)
    sigma_angle_deg: float = Field(ge=0)
    axis_misalignment_deg: float = 0.0
    tool_length_error_mm: float = 0.0
    gain_error_ppm: float = 0.0
    face_offset_mm: float = Field(ge=0)
    face_tilt_deg: float = Field(ge=0)


class _Effects(BaseModel):
    model_config = ConfigDict(extra="forbid")
    repeatability_deg: float = Field(ge=0)
    compliance: bool
    joint_stiffness_Nm_rad: list[float] = Field(min_length=6, max_length=6)
    noise_mm: float = Field(ge=0)
    resolution_mm: float = Field(ge=0)
    outlier_rate: float = Field(ge=0, le=1)
    outlier_mm: float = Field(ge=0)
    drift_mm_per_h: float = 0.0


class _Physics(BaseModel):
    model_config = ConfigDict(extra="forbid")
    timestep_s: float = Field(gt=0, le=0.002)
    link_mass_kg: list[float] = Field(default=list(LINK_MASS_KG), min_length=6, max_length=6)
    armature_kgm2: list[float] = Field(default=list(ARMATURE), min_length=6, max_length=6)


class _Profile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    seed: int = 0
    errors: _Errors
    effects: _Effects
    physics: _Physics


@dataclass(frozen=True)
class TwinProfile:
    """A loaded twin profile (the YAML's units: mm, deg)."""

    name: str
    seed: int
    errors: _Errors
    effects: _Effects
    physics: _Physics
    text: str


def load_profile(path: str | Path) -> TwinProfile:
    """Load ``configs/twins/<name>.yaml``."""
    data = load_yaml_mapping(path, "twin profile")
    p: _Profile = validate(_Profile, data, path)
    return TwinProfile(p.name, p.seed, p.errors, p.effects, p.physics, Path(path).read_text())


def draw_truth(nominal: Robot, gauge: Gauge, profile: TwinProfile, seed: int) -> Truth:
    """The true robot and faces of a twin: nominal + errors drawn with ``seed``."""
    e = profile.errors
    rng = np.random.default_rng(seed)
    truth = make_truth(nominal, gauge, rng, face_offset=e.face_offset_mm / 1e3,
                       face_tilt=float(np.radians(e.face_tilt_deg)),
                       sigma_length=e.sigma_length_mm / 1e3,
                       sigma_angle=float(np.radians(e.sigma_angle_deg)),
                       axis_misalignment=float(np.radians(e.axis_misalignment_deg)),
                       sigma_gain=0.0)
    kin = truth.robot.kin_vector()
    kin[I_TOOL + 2] = nominal.tool.length + e.tool_length_error_mm / 1e3
    kin[I_TOOL + 3] = e.gain_error_ppm * 1e-6
    robot = truth.robot.with_kin_vector(kin)
    x = truth.x.copy()
    x[: len(kin)] = kin
    return Truth(robot=robot, x=x, planes=truth.planes)


def _quat(rot: FloatArray) -> str:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(rot, dtype=float).reshape(-1))
    return " ".join(f"{v:.15g}" for v in q)


def _rx(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _v(x: FloatArray) -> str:
    return " ".join(f"{float(v):.15g}" for v in x)


def build_mjcf(robot: Robot, gauge: Gauge, planes: dict[str, tuple[FloatArray, float]],
               profile: TwinProfile) -> str:
    """The MJCF text of the twin for a TRUE robot and TRUE face planes."""
    dt = profile.physics.timestep_s
    eff = profile.effects
    grav = "0" if not eff.compliance else "-9.81"
    # position servos: stiffness = kp; critically damped against the armature + link
    lines = [f'<mujoco model="dialcal_twin_{profile.name}">',
             f'  <option timestep="{dt}" integrator="implicitfast" gravity="0 0 {grav}"/>',
             '  <default><geom contype="0" conaffinity="0" density="0"/></default>',
             "  <worldbody>"]
    solref = f"{2 * dt:.6g} 1"
    solimp = "0.9999 0.9999 0.001 0.5 2"
    for box in fixture_boxes(gauge, planes):
        lines.append(f'    <geom name="face_{box.face}" type="box" size="{_v(box.half)}" '
                     f'pos="{_v(box.centre)}" quat="{_quat(box.rot)}" '
                     f'contype="0" conaffinity="3" solref="{solref}" solimp="{solimp}" '
                     'rgba="0.6 0.6 0.7 1"/>')
    kin = robot.kin_vector()
    indent = "    "
    for i in range(N_JOINTS):
        theta, d, a, _alpha, _beta = kin[i * 5: i * 5 + 5]
        if i == 0:
            pos, rot = np.zeros(3), _rz(theta)
        else:
            _, dp, ap, alp, bep = kin[(i - 1) * 5: i * 5]
            pos, rot = np.array([ap, 0.0, dp]), _rx(alp) @ _ry(bep) @ _rz(theta)
        m = profile.physics.link_mass_kg[i]
        seg = np.array([a, 0.0, d])
        length = max(float(np.linalg.norm(seg)), 0.15)
        r = LINK_RADIUS_M[i]
        inertia = m * (3 * r * r + length * length) / 12.0
        gravcomp = "0" if eff.compliance else "1"
        lines += [f'{indent}<body name="link{i + 1}" pos="{_v(pos)}" quat="{_quat(rot)}" '
                  f'gravcomp="{gravcomp}">',
                  f'{indent}  <joint name="j{i + 1}" type="hinge" axis="0 0 1" '
                  f'armature="{profile.physics.armature_kgm2[i]}"/>',
                  f'{indent}  <inertial pos="{_v(seg / 2)}" mass="{m}" '
                  f'diaginertia="{inertia:.6g} {inertia:.6g} {m * r * r / 2:.6g}"/>']
        if np.linalg.norm(seg) > 1e-6:
            lines.append(f'{indent}  <geom name="link{i + 1}_geom" type="capsule" size="{r}" '
                         f'fromto="{_v(seg * LINK_SPAN[0])} {_v(seg * LINK_SPAN[1])}" contype="2" '
                         'rgba="0.9 0.5 0.1 1"/>')
        indent += "  "
    _, d6, a6, al6, be6 = kin[25:30]
    tx, ty, length, _g = kin[I_TOOL: I_TOOL + 4]
    rb = robot.tool.ball_radius
    k = (SPRING_FORCE_FULL - SPRING_FORCE_REST) / PLUNGER_RANGE
    springref = -SPRING_FORCE_REST / k
    lines += [f'{indent}<body name="flange" pos="{_v(np.array([a6, 0.0, d6]))}" '
              f'quat="{_quat(_rx(al6) @ _ry(be6))}">',
              f'{indent}  <geom name="tool_geom" type="capsule" size="{TOOL_RADIUS_M}" '
              f'fromto="{tx:.9g} {ty:.9g} 0 {tx:.9g} {ty:.9g} '
              f'{length - TOOL_TIP_CLEARANCE_M:.9g}" contype="2" rgba="0.3 0.3 0.3 1"/>',
              f'{indent}  <body name="plunger" pos="{_v(np.array([tx, ty, 0.0]))}" gravcomp="1">',
              f'{indent}    <joint name="plunger" type="slide" axis="0 0 -1" limited="true" '
              f'range="0 {PLUNGER_RANGE}" stiffness="{k:.9g}" springref="{springref:.9g}" '
              f'damping="5" solreflimit="{solref}" solimplimit="{solimp}"/>',
              f'{indent}    <inertial pos="0 0 {length * 0.5:.9g}" mass="0.02" '
              'diaginertia="1e-6 1e-6 1e-7"/>',
              f'{indent}    <geom name="ball" type="sphere" size="{rb}" pos="0 0 {length:.12g}" '
              f'contype="1" condim="1" solref="{solref}" solimp="{solimp}" '
              'rgba="0.8 0.1 0.1 1"/>',
              f'{indent}    <site name="ball_centre" pos="0 0 {length:.12g}"/>',
              f"{indent}  </body>",
              f"{indent}</body>"]
    for _ in range(N_JOINTS):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines.append("  </worldbody>")
    lines.append("  <actuator>")
    for i in range(N_JOINTS):
        kp = eff.joint_stiffness_Nm_rad[i]
        inertia = profile.physics.armature_kgm2[i] + profile.physics.link_mass_kg[i] * 0.5
        kv = 2.0 * np.sqrt(kp * inertia)
        lines.append(f'    <position name="servo{i + 1}" joint="j{i + 1}" kp="{kp:.9g}" '
                     f'kv="{kv:.9g}"/>')
    lines += ["  </actuator>", "</mujoco>"]
    return "\n".join(lines) + "\n"


@dataclass
class Trajectory:
    """A synchronised trapezoidal joint move from q0 to q1 starting at t0 (sim s)."""

    q0: FloatArray
    q1: FloatArray
    t0: float
    duration: float
    t_acc: float

    @staticmethod
    def plan(q0: FloatArray, q1: FloatArray, t0: float, speed: FloatArray,
             accel: FloatArray) -> Trajectory:
        dq = np.abs(q1 - q0)
        # per joint: time of a trapezoid at its limits; all joints share the slowest
        t_acc_j = speed / accel
        t_j = np.where(dq > speed * t_acc_j, dq / speed + t_acc_j,
                       2 * np.sqrt(dq / accel))
        duration = float(np.max(t_j)) if dq.size else 0.0
        t_acc = float(min(np.max(t_acc_j), duration / 2)) if duration > 0 else 0.0
        return Trajectory(q0.copy(), q1.copy(), t0, duration, t_acc)

    def at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Position and velocity at sim time t."""
        if self.duration <= 0 or t >= self.t0 + self.duration:
            return self.q1.copy(), np.zeros_like(self.q1)
        tau = max(t - self.t0, 0.0)
        ta, big_t = self.t_acc, self.duration
        vpk = 1.0 / (big_t - ta)  # peak of the normalised profile s(t) in [0, 1]
        if tau < ta:
            s, ds = 0.5 * vpk / ta * tau**2, vpk / ta * tau
        elif tau < big_t - ta:
            s, ds = 0.5 * vpk * ta + vpk * (tau - ta), vpk
        else:
            rem = big_t - tau
            s, ds = 1.0 - 0.5 * vpk / ta * rem**2, vpk / ta * rem
        return self.q0 + s * (self.q1 - self.q0), ds * (self.q1 - self.q0)

    @property
    def end(self) -> float:
        return self.t0 + self.duration


@dataclass(frozen=True)
class Contact:
    """What the stylus touches now: status 'contact', 'no contact', 'multiple',
    'saturated'; the face id; the geometric plunger displacement (m)."""

    status: str
    face: str | None
    displacement: float


class Twin:
    """The simulated cell. Advance it with :meth:`step`; command it with :meth:`command`."""

    control_period = 0.01  # servo set-points at 100 Hz; physics at 2 kHz

    def __init__(self, nominal: Robot, gauge: Gauge, profile: TwinProfile,
                 seed: int | None = None, initial_q: FloatArray | None = None) -> None:
        self.nominal = nominal
        self.gauge = gauge
        self.profile = profile
        self.seed = profile.seed if seed is None else seed
        self.truth = draw_truth(nominal, gauge, profile, self.seed)
        self.rng = np.random.default_rng(self.seed + 1_000_003)
        self.xml = build_mjcf(self.truth.robot, gauge, self.truth.planes, profile)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.dt = self.model.opt.timestep
        self._plunger_q = self.model.jnt_qposadr[mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_JOINT, "plunger")]
        self._ball = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "ball")
        self._faces = {mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"face_{f}"): f
                       for f in gauge.ids}
        self._links = {mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM,
                                         f"link{i + 1}_geom") for i in range(N_JOINTS)} - {-1}
        self._links.add(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "tool_geom"))
        q0 = np.zeros(N_JOINTS) if initial_q is None else np.asarray(initial_q, dtype=float)
        self.motor = q0.copy()
        self.offset = np.zeros(N_JOINTS)  # repeatability: unobserved motor-to-link offset
        self.data.qpos[:N_JOINTS] = q0
        self.data.ctrl[:] = q0
        self.traj: Trajectory | None = None
        self.halted = False
        self._sat_guard = True
        self._col_guard = True
        self.flags: set[str] = set()
        self.collisions: list[str] = []
        #: (sim time s, kind, text) of protective stops: 'saturated', 'collision'
        self.events: list[tuple[float, str, str]] = []
        mujoco.mj_forward(self.model, self.data)
        self._settle_static()

    # ---- time
    @property
    def time(self) -> float:
        """Simulation time, s."""
        return float(self.data.time)

    def _settle_static(self) -> None:
        # start at rest, sagged: the servo equilibrium under gravity
        for _ in range(2000):
            mujoco.mj_step(self.model, self.data)
        self.data.time = 0.0

    def rest(self, key: int) -> None:
        """Put the cell at rest at the present motor command, as if it had waited there
        long (plunger free, sagged servo equilibrium), and re-seed the twin's random
        effects from (seed, key). A session calls this at the start of touch ``key`` so
        that every touch is a function of the program and the seed only: a session
        resumed after a crash gives the samples of an uninterrupted one. Simulation time
        runs on (it is not part of a sample)."""
        if self.traj is not None:
            # a finished move ends at its target; an unfinished one (the retract after a
            # fault did not complete) stops where the motors are
            if self.time >= self.traj.end - 1e-9:
                self.motor = self.traj.at(self.traj.end)[0]
            self.traj = None
        t = self.time
        self.rng = np.random.default_rng([self.seed, 1_000_003, int(key)])
        rep = np.radians(self.profile.effects.repeatability_deg)
        self.offset = self.rng.normal(0.0, rep, N_JOINTS) if rep > 0 else np.zeros(N_JOINTS)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:N_JOINTS] = self.motor + self.offset
        self.data.ctrl[:N_JOINTS] = self.motor + self.offset
        mujoco.mj_forward(self.model, self.data)
        self._settle_static()
        self.data.time = t
        self.halted = False
        self._sat_guard = True
        self._col_guard = True
        self.flags.clear()

    def step(self, duration: float) -> None:
        """Advance by ``duration`` s of simulation, following the commanded trajectory."""
        end = self.time + duration
        n_sub = max(1, round(self.control_period / self.dt))
        while self.time < end - 1e-12:
            if self.traj is not None and not self.halted:
                q, _ = self.traj.at(self.time)
                self.motor = q
                if self.time >= self.traj.end:
                    self.traj = None
            self.data.ctrl[:N_JOINTS] = self.motor + self.offset
            steps = min(n_sub, max(1, round((end - self.time) / self.dt)))
            mujoco.mj_step(self.model, self.data, nstep=steps)
            if not np.all(np.isfinite(self.data.qpos)):
                raise FloatingPointError("twin: the simulation became unstable (NaN)")
            self._watch()

    def _watch(self) -> None:
        """Protective stop on plunger over-travel; report fixture collisions."""
        c = self.contact(fresh=False)
        if c.status == "saturated":
            if self._sat_guard and not self.halted:
                self.halt()
                self.flags.add("saturated")
                self.events.append((self.time, "saturated",
                                    f"plunger at its travel on {c.face}: protective stop"))
        else:
            self._sat_guard = True
        hit = self._link_collision()
        if hit is None:
            self._col_guard = True
        elif self._col_guard and not self.halted:
            self.collisions.append(f"t={self.time:.3f}s {hit}")
            self.events.append((self.time, "collision", hit))
            self.flags.add("collision")
            self.halt()

    def _link_collision(self) -> str | None:
        d = self.data
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = int(con.geom1), int(con.geom2)
            if (g1 in self._links and g2 in self._faces) or (g2 in self._links
                                                             and g1 in self._faces):
                link = g1 if g1 in self._links else g2
                face = self._faces[g2 if g1 == link else g1]
                name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, link)
                return f"{name} hit face {face}"
        return None

    # ---- commands
    def command(self, q: FloatArray, speed: FloatArray, accel: FloatArray) -> None:
        """Start a joint move of the motors to q (rad) within speed / accel limits."""
        self.halted = False
        self.flags.discard("saturated")
        # a command issued while saturated (the retract) must not be stopped at once
        self._sat_guard = self.contact(fresh=False).status != "saturated"
        self._col_guard = self._link_collision() is None
        self.flags.discard("collision")
        rep = np.radians(self.profile.effects.repeatability_deg)
        # a new stop: the link ends where the motor says, give or take the scatter
        self.offset = self.rng.normal(0.0, rep, N_JOINTS) if rep > 0 else np.zeros(N_JOINTS)
        self.traj = Trajectory.plan(self.motor.copy(), np.asarray(q, dtype=float), self.time,
                                    np.asarray(speed, dtype=float),
                                    np.asarray(accel, dtype=float))

    def halt(self) -> None:
        """Stop where the motors are now."""
        self.traj = None
        self.halted = True

    @property
    def moving(self) -> bool:
        return self.traj is not None

    # ---- sensing
    def joint_state(self) -> tuple[FloatArray, FloatArray]:
        """Encoder angles (motor side, rad) and their rates."""
        if self.traj is not None:
            q, dq = self.traj.at(self.time)
            return q, dq
        return self.motor.copy(), np.zeros(N_JOINTS)

    def link_angles(self) -> FloatArray:
        """The TRUE link angles (evaluation only)."""
        return self.data.qpos[:N_JOINTS].copy()

    def contact(self, fresh: bool = True) -> Contact:
        """What the stylus touches and the geometric displacement (penetration added).

        Contacts in MjData belong to the state before the last step; ``fresh``
        recomputes them for the present positions, so that dist and q_plunger describe
        one instant (the watchdog between steps skips that)."""
        d = self.data
        if fresh:
            mujoco.mj_forward(self.model, d)
        qp = float(d.qpos[self._plunger_q])
        hits = []
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = int(con.geom1), int(con.geom2)
            if self._ball in (g1, g2):
                other = g2 if g1 == self._ball else g1
                if other in self._faces:
                    hits.append((self._faces[other], float(con.dist)))
        if not hits:
            return Contact("no contact", None, max(qp, 0.0))
        if len({h[0] for h in hits}) > 1:
            return Contact("multiple", None, qp - min(h[1] for h in hits))
        disp = qp - min(h[1] for h in hits)
        if qp >= PLUNGER_RANGE - 5e-5:
            return Contact("saturated", hits[0][0], disp)
        return Contact("contact", hits[0][0], disp)

    def indicator_value(self, window: int = 20) -> tuple[float, Contact]:
        """What the indicator displays (m): physics, then the device's own effects.

        Like a real digital indicator, the display integrates: the geometric
        displacement is averaged over ``window`` physics steps (10 ms at 0.5 ms), which
        also removes the sub-micrometre chatter of a light plunger on a stiff contact.
        The status is the one seen most often in the window."""
        samples: list[Contact] = []
        for _ in range(window):
            self.step(self.dt)
            samples.append(self.contact())
        statuses = [c.status for c in samples]
        status = max(set(statuses), key=statuses.count)
        faces = [c.face for c in samples if c.face is not None]
        face = max(set(faces), key=faces.count) if faces else None
        c = Contact(status, face, float(np.mean([c.displacement for c in samples])))
        eff = self.profile.effects
        g = float(self.truth.robot.kin_vector()[I_TOOL + 3])
        value = c.displacement / (1.0 + g)
        value += eff.drift_mm_per_h / 1e3 * self.time / 3600.0
        if eff.noise_mm > 0:
            value += self.rng.normal(0.0, eff.noise_mm / 1e3)
        if eff.outlier_rate > 0 and self.rng.random() < eff.outlier_rate:
            value += self.rng.choice([-1.0, 1.0]) * eff.outlier_mm / 1e3
        if eff.resolution_mm > 0:
            res = eff.resolution_mm / 1e3
            value = round(value / res) * res
        if c.status == "saturated":
            value = max(value, PLUNGER_RANGE + 1e-4)  # the display shows over-range
        return value, c

    # ---- truth (evaluation only)
    def write_truth(self, folder: str | Path) -> tuple[Path, Path]:
        """``true_robot.yaml`` and ``true_faces.yaml`` for ``dialcal compare --truth``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        rob = folder / "true_robot.yaml"
        save_robot(self.truth.robot, rob, header=f"TRUTH of twin profile {self.profile.name} "
                                                  f"(seed {self.seed}); evaluation only.")
        faces = {fid: {"normal": [float(v) for v in n], "offset_mm": float(c * 1e3)}
                 for fid, (n, c) in self.truth.planes.items()}
        fac = folder / "true_faces.yaml"
        fac.write_text("# TRUE face planes n . x = offset; evaluation only\n"
                       + yaml.safe_dump(faces, sort_keys=False))
        return rob, fac

    def describe(self) -> dict[str, Any]:
        """Identity of the twin for session metadata (no truth in it)."""
        return {"profile": self.profile.name, "seed": self.seed, "dt_s": self.dt,
                "mujoco": mujoco.__version__}

