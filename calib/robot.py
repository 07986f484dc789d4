"""The robot model: D-H parameters, the indicator (tool), joint limits; YAML load/save.

File schema (``configs/robots/<name>.yaml``, mm and degrees)::

    name: hsr_jr680
    convention: standard_dh
    joints:                      # six maps
      - {alpha_deg: -90, a_mm: 249.85, d_mm: 653.5, theta_deg: 0}
      - {alpha_deg: 0, a_mm: 900.3, d_mm: 0, theta_deg: -90, beta_deg: 0}   # Hayati
      ...
    tool: {length_mm: 150, offset_x_mm: 0, offset_y_mm: 0, ball_radius_mm: 1.0,
           range_mm: [-0.1, 12.7]}   # the indicator's measuring range (default shown)
    joint_limits_deg: [[-170, 170], ...]
    calibration: {...}           # written by a fit; ignored on load except for display

The mass model and the joint compliance (:mod:`calib.compliance`; optional, both or
neither needed for a compliance fit)::

    links:                       # six maps: link i is rigid with D-H frame i
      - {mass_kg: 300, com_mm: [-125.1, 327.2, 0.7]}   # centre of mass in frame i
      ...
    tool: {..., mass_kg: 0.5, com_mm: [0, 0, 60]}      # indicator, in the flange frame
    payload: {mass_kg: 0, com_mm: [0, 0, 0]}           # anything else on the flange
    gravity_m_per_s2: [0, 0, -9.81]                     # base frame (the default)
    compliance:                  # six maps, joint i: q_link = q_encoder + c_i tau_i
      - {urad_per_Nm: 0.1, sigma_urad_per_Nm: 0.1, estimate: true}
      ...

Compliance is in micro-radians per newton metre: the numbers of an industrial arm are
0.01-10 (1 / stiffness in MN m/rad, the unit of stiffness datasheets), where rad/(N m)
would need exponents and deg/(kN m) leading zeros. A calibrated file adds
``std_urad_per_Nm`` (the posterior standard deviation) to each estimated joint.

Every number must be a plain decimal finite number (not a YAML boolean such as ``yes``,
not ``.nan``, not YAML 1.1's ``1:30``, ``0x10`` or ``1_000``) within its physical bound
(:data:`LINK_MAX_MM` and the constants beside it).
A sample whose reading is outside ``tool.range_mm`` or whose joint angle is outside
``joint_limits_deg`` is refused (:func:`calib.samples.check_samples`).

A joint uses Hayati's parameterisation (``beta`` estimated, ``d`` held) when its YAML
has ``beta_deg`` or, with ``parallel_axes: auto`` (the default), when its twist is
within :data:`PARALLEL_TOL_DEG` of 0 or 180 deg, i.e. its axis is parallel to the next
joint's axis. Joint 6 is never Hayati: z6 is the flange axis, not a joint axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, field_validator

from calib.compliance import GRAVITY, Compliance, MassModel
from calib.errors import ConfigError
from calib.io import load_yaml_mapping, validate, within
from calib.kinematics import DH_FIELDS, I_TOOL, N_JOINTS, N_KIN, FloatArray

PARALLEL_TOL_DEG = 1.0

#: Travel of the dial indicator's plunger (m): a 12.7 mm (0.5 in) indicator. The one
#: definition of it: the default range below, the indicator drivers' default range, the
#: twin's plunger (``sim.mjcf.PLUNGER_RANGE``) and the synthetic readings use it.
INDICATOR_TRAVEL = 0.0127

#: The window (m) a touch's settled reading must lie in: 3-8 mm into the travel, clear of
#: the spring's free end and of saturation. The one definition of it: the session, the
#: jog mode, the program planner and the synthetic data default to it.
PRELOAD_WINDOW: tuple[float, float] = (0.003, 0.008)

#: Measuring range of the indicator (mm) when the robot file gives none: the
#: :data:`INDICATOR_TRAVEL`, and a free plunger zeroed at rest may read a few negative
#: micrometres (the serial indicators' default range too).
DEFAULT_RANGE_MM = (-0.1, INDICATOR_TRAVEL * 1e3)


# ---------------------------------------------------------------- physical bounds
# Every number of a robot file has a physical bound, here and only here, with the
# reason no real arm or indicator lies beyond it. A value beyond is a unit slip or a
# typo (``d_mm: 1e300`` overflowed the kinematics and still "passed" the check); the
# loader refuses it in one line naming file, line and key. The bounds are wide on
# purpose: they catch gross errors, the fit's own acceptance (calib.fit.PHYSICAL_RANGE)
# judges how far a calibration may move a parameter.
LINK_MAX_MM = 10_000.0
"""|a|, |d| <= 10 m: the largest industrial arms reach about 4 m."""
ANGLE_MAX_DEG = 360.0
"""|alpha|, |theta|, |beta| <= 360 deg: D-H angles are periodic; beyond one turn is a
unit slip (radians written as degrees are small, milliradians as degrees large)."""
TOOL_LENGTH_MAX_MM = 2_000.0
"""0 < tool length <= 2 m: the ball sits beyond the flange, on an indicator holder,
not on a boom."""
TOOL_OFFSET_MAX_MM = 1_000.0
"""|offset_x|, |offset_y| <= 1 m off the flange axis."""
BALL_RADIUS_MAX_MM = 50.0
"""0 < ball radius <= 50 mm: stylus balls are 0.5 to 10 mm across."""
GAIN_ERROR_MAX_PPM = 1e5
"""|gain error| <= 1e5 ppm (10%): a dial indicator's span error is below 0.1%."""
RANGE_MAX_MM = 1_000.0
"""|range_mm| <= 1 m: no dial indicator travels a metre (common ones: 12.7 to 100 mm)."""
JOINT_LIMIT_MAX_DEG = 720.0
"""joint limits within +-720 deg: two turns either way, more than any arm's joint 6."""

LinkMm = Annotated[float, within(-LINK_MAX_MM, LINK_MAX_MM, "mm",
                                 "no arm link is longer than 10 m")]
AngleDeg = Annotated[float, within(-ANGLE_MAX_DEG, ANGLE_MAX_DEG, "deg",
                                   "D-H angles are periodic: beyond one turn is a unit slip")]
ToolLengthMm = Annotated[float, within(0.0, TOOL_LENGTH_MAX_MM, "mm",
                                       "the stylus ball lies beyond the flange, within 2 m",
                                       open_lo=True)]
ToolOffsetMm = Annotated[float, within(-TOOL_OFFSET_MAX_MM, TOOL_OFFSET_MAX_MM, "mm",
                                       "an indicator sits within 1 m of the flange axis")]
BallRadiusMm = Annotated[float, within(0.0, BALL_RADIUS_MAX_MM, "mm",
                                       "stylus balls are 0.5 to 10 mm across", open_lo=True)]
GainPpm = Annotated[float, within(-GAIN_ERROR_MAX_PPM, GAIN_ERROR_MAX_PPM, "ppm",
                                  "a dial indicator's span error is below 0.1%")]
RangeMm = Annotated[float, within(-RANGE_MAX_MM, RANGE_MAX_MM, "mm",
                                  "no dial indicator travels a metre")]
MASS_MAX_KG = 10_000.0
"""0 <= mass <= 10 t per link, tool or payload: the heaviest arms weigh a few tonnes."""
GRAVITY_MAX = 100.0
"""|gravity component| <= 100 m/s^2: 10 g, no cell stands in more (9.81 on earth)."""
COMPLIANCE_MAX_URAD_PER_NM = 10_000.0
"""|c| <= 1e4 urad/(N m): 1 N m turning a joint by 10 mrad is a toy arm (industrial arms:
0.01-10). A fitted c may come out slightly negative when the touches hardly determine
it, so the bound is on |c|; a prior sigma must be positive."""

MassKg = Annotated[float, within(0.0, MASS_MAX_KG, "kg", "no arm link weighs 10 t")]
GravityMs2 = Annotated[float, within(-GRAVITY_MAX, GRAVITY_MAX, "m/s^2",
                                     "no cell stands in more than 10 g")]
ComplianceUrad = Annotated[float, within(-COMPLIANCE_MAX_URAD_PER_NM,
                                         COMPLIANCE_MAX_URAD_PER_NM, "urad/(N m)",
                                         "industrial joints give 0.01-10 urad per N m")]
ComplianceSigma = Annotated[float, within(0.0, COMPLIANCE_MAX_URAD_PER_NM, "urad/(N m)",
                                          "a prior sigma is positive and below 1e4",
                                          open_lo=True)]
JointLimitDeg = Annotated[float, within(-JOINT_LIMIT_MAX_DEG, JOINT_LIMIT_MAX_DEG, "deg",
                                        "two turns either way is more than any joint has")]


class _Joint(BaseModel):
    model_config = ConfigDict(extra="forbid")
    alpha_deg: AngleDeg
    a_mm: LinkMm
    d_mm: LinkMm
    theta_deg: AngleDeg
    beta_deg: AngleDeg | None = None


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")
    mass_kg: MassKg
    com_mm: tuple[LinkMm, LinkMm, LinkMm] = (0.0, 0.0, 0.0)


class _JointCompliance(BaseModel):
    model_config = ConfigDict(extra="forbid")
    urad_per_Nm: ComplianceUrad
    estimate: bool = False
    sigma_urad_per_Nm: ComplianceSigma | None = None
    std_urad_per_Nm: ComplianceSigma | None = None


class _Tool(BaseModel):
    model_config = ConfigDict(extra="forbid")
    mass_kg: MassKg = 0.0
    com_mm: tuple[LinkMm, LinkMm, LinkMm] = (0.0, 0.0, 0.0)
    length_mm: ToolLengthMm
    offset_x_mm: ToolOffsetMm = 0.0
    offset_y_mm: ToolOffsetMm = 0.0
    ball_radius_mm: BallRadiusMm = 1.0
    gain_error_ppm: GainPpm = 0.0
    range_mm: tuple[RangeMm, RangeMm] = DEFAULT_RANGE_MM

    @field_validator("range_mm")
    @classmethod
    def _range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not v[0] < v[1]:
            raise ValueError(f"expected [min, max] with min < max, got [{v[0]}, {v[1]}]")
        return v


class _RobotFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    convention: Literal["standard_dh"] = "standard_dh"
    parallel_axes: Literal["auto", "standard"] = "auto"
    joints: list[_Joint]
    tool: _Tool
    joint_limits_deg: list[tuple[JointLimitDeg, JointLimitDeg]]
    links: list[_Body] | None = None
    payload: _Body | None = None
    gravity_m_per_s2: tuple[GravityMs2, GravityMs2, GravityMs2] | None = None
    compliance: list[_JointCompliance] | None = None
    calibration: dict[str, Any] | None = None

    @field_validator("links", "compliance")
    @classmethod
    def _six_each(cls, v: list[Any] | None) -> list[Any] | None:
        if v is not None and len(v) != N_JOINTS:
            raise ValueError(f"expected {N_JOINTS} entries (one per joint), got {len(v)}")
        return v

    @field_validator("joints")
    @classmethod
    def _six(cls, v: list[_Joint]) -> list[_Joint]:
        if len(v) != N_JOINTS:
            raise ValueError(f"expected {N_JOINTS} joints, got {len(v)}")
        return v

    @field_validator("joint_limits_deg")
    @classmethod
    def _limits(cls, v: list[tuple[float, float]]) -> list[tuple[float, float]]:
        if len(v) != N_JOINTS:
            raise ValueError(f"expected {N_JOINTS} [min, max] pairs, got {len(v)}")
        for i, (lo, hi) in enumerate(v):
            if not lo < hi:
                raise ValueError(f"joint {i + 1}: min {lo} deg is not below max {hi} deg")
        return v


@dataclass(frozen=True)
class Tool:
    """The dial indicator on the flange (SI).

    Attributes:
        length: L0, flange to stylus-ball centre along flange z at reading 0 (m).
        offset_x, offset_y: plunger axis offset in the flange x-y plane (m).
        ball_radius: stylus ball radius (m); only shifts each face's offset.
        gain_error: indicator span error g (dimensionless); reading scale is (1 + g).
        range: (min, max) m, the readings the indicator can give; a sample outside is
            refused.
    """

    length: float
    offset_x: float = 0.0
    offset_y: float = 0.0
    ball_radius: float = 0.001
    gain_error: float = 0.0
    range: tuple[float, float] = (DEFAULT_RANGE_MM[0] / 1000.0, DEFAULT_RANGE_MM[1] / 1000.0)


@dataclass(frozen=True)
class Robot:
    """A 6-axis arm in the D-H convention of :mod:`calib.kinematics` (SI units).

    Attributes:
        name: model name.
        dh: (6, 5) rows per joint, columns theta, d, a, alpha, beta (rad, m, m, rad, rad).
        hayati: per joint, True where beta is estimated and d held (parallel next axis).
        tool: the indicator.
        joint_limits: (6, 2) rad, [min, max] per joint.
        calibration: the ``calibration:`` block of a calibrated file, else None.
        mass: the mass model (links, tool, payload, gravity), or None.
        compliance: the joint compliance (needs ``mass``), or None: a rigid arm.
    """

    name: str
    dh: FloatArray
    hayati: tuple[bool, ...]
    tool: Tool
    joint_limits: FloatArray
    calibration: dict[str, Any] | None = field(default=None, compare=False)
    mass: MassModel | None = field(default=None, compare=False)
    compliance: Compliance | None = field(default=None, compare=False)

    def kin_vector(self) -> FloatArray:
        """The kinematic parameter vector of :mod:`calib.kinematics`, shape (N_KIN,)."""
        t = self.tool
        return np.concatenate(
            [self.dh.reshape(-1), [t.offset_x, t.offset_y, t.length, t.gain_error]]
        )

    def with_kin_vector(self, kin: FloatArray) -> Robot:
        """A copy with parameters taken from ``kin`` (N_KIN,)."""
        kin = np.asarray(kin, dtype=float)
        if kin.shape != (N_KIN,):
            raise ValueError(f"kin vector must have shape ({N_KIN},), got {kin.shape}")
        tool = replace(
            self.tool,
            offset_x=float(kin[I_TOOL]),
            offset_y=float(kin[I_TOOL + 1]),
            length=float(kin[I_TOOL + 2]),
            gain_error=float(kin[I_TOOL + 3]),
        )
        return replace(self, dh=kin[:I_TOOL].reshape(N_JOINTS, len(DH_FIELDS)).copy(), tool=tool)

    def with_hayati(self, hayati: tuple[bool, ...] | None) -> Robot:
        """A copy with another choice of Hayati joints (None: detect from the twists)."""
        return replace(self, hayati=detect_hayati(self.dh) if hayati is None else tuple(hayati))

    def reach(self) -> float:
        """An upper bound (m) on the distance of the stylus-ball centre from the base
        origin at any joint angles and reading: the D-H lengths |d| + |a| of every joint,
        the tool's length and offset and the indicator's travel (triangle inequality)."""
        t = self.tool
        return float(np.sum(np.abs(self.dh[:, 1:3])) + abs(t.length)
                     + np.hypot(t.offset_x, t.offset_y) + max(abs(v) for v in t.range))

    def within_limits(self, q: FloatArray) -> np.ndarray:
        """Per-row bool for joint angles (N, 6) rad inside the joint limits."""
        q = np.atleast_2d(q)
        return np.all((q >= self.joint_limits[:, 0]) & (q <= self.joint_limits[:, 1]), axis=1)


def detect_hayati(dh: FloatArray) -> tuple[bool, ...]:
    """Joints 1..5 whose axis is within PARALLEL_TOL_DEG of parallel to the next axis."""
    alpha = dh[:, 3]
    near = np.abs(np.sin(alpha)) < np.sin(np.radians(PARALLEL_TOL_DEG))
    return tuple(bool(near[i]) and i < N_JOINTS - 1 for i in range(N_JOINTS))


def load_robot(path: str | Path) -> Robot:
    """Load ``configs/robots/<name>.yaml`` (mm, deg) into a :class:`Robot` (SI)."""
    data = load_yaml_mapping(path, "robot")
    if "joints" not in data and "faces" in data:
        raise ConfigError(f"{path}: this is a gauge file (it has 'faces'), expected a robot")
    if "joints" not in data:
        raise ConfigError(f"{path}: not a robot file: expected keys name, joints, tool, "
                          f"joint_limits_deg (got {', '.join(map(str, data)) or 'nothing'})")
    f: _RobotFile = validate(_RobotFile, data, path)
    dh = np.array(
        [
            [
                np.radians(j.theta_deg),
                j.d_mm / 1000.0,
                j.a_mm / 1000.0,
                np.radians(j.alpha_deg),
                np.radians(j.beta_deg or 0.0),
            ]
            for j in f.joints
        ]
    )
    if f.parallel_axes == "standard":
        hayati = tuple(False for _ in range(N_JOINTS))
        if any(j.beta_deg for j in f.joints):
            raise ConfigError(f"{data.where(('parallel_axes',))}: beta_deg given but "
                              "parallel_axes is 'standard'")
    else:
        auto = detect_hayati(dh)
        hayati = tuple(auto[i] or f.joints[i].beta_deg is not None for i in range(N_JOINTS))
        if f.joints[-1].beta_deg is not None:
            raise ConfigError(f"{data.where(('joints', 5, 'beta_deg'))}: joints[5]: beta_deg "
                              "is not allowed on joint 6 "
                              "(z6 is the flange axis, not a joint axis)")
    tool = Tool(
        length=f.tool.length_mm / 1000.0,
        offset_x=f.tool.offset_x_mm / 1000.0,
        offset_y=f.tool.offset_y_mm / 1000.0,
        ball_radius=f.tool.ball_radius_mm / 1000.0,
        gain_error=f.tool.gain_error_ppm * 1e-6,
        range=(f.tool.range_mm[0] / 1000.0, f.tool.range_mm[1] / 1000.0),
    )
    mass, compliance = _mass_and_compliance(f, data)
    return Robot(
        name=f.name,
        dh=dh,
        hayati=hayati,
        tool=tool,
        joint_limits=np.radians(np.array(f.joint_limits_deg, dtype=float)),
        calibration=f.calibration,
        mass=mass,
        compliance=compliance,
    )


def _mass_and_compliance(f: _RobotFile, data: Any) -> tuple[MassModel | None,
                                                           Compliance | None]:
    """The mass model and compliance of a validated file (SI), or None each."""
    if f.links is None:
        for key in ("compliance", "payload", "gravity_m_per_s2"):
            if getattr(f, key) is not None:
                raise ConfigError(f"{data.where((key,))}: '{key}' needs the mass model "
                                  "'links:' (six maps of mass_kg, com_mm)")
        return None, None
    bodies = [*f.links, _Body(mass_kg=f.tool.mass_kg, com_mm=f.tool.com_mm),
              f.payload or _Body(mass_kg=0.0)]
    mass = MassModel(
        mass=np.array([b.mass_kg for b in bodies], dtype=float),
        frame=np.array([*range(1, N_JOINTS + 1), N_JOINTS, N_JOINTS], dtype=np.intp),
        com=np.array([b.com_mm for b in bodies], dtype=float) / 1000.0,
        gravity=GRAVITY.copy() if f.gravity_m_per_s2 is None
        else np.array(f.gravity_m_per_s2, dtype=float),
        names=(*(f"link{i + 1}" for i in range(N_JOINTS)), "tool", "payload"))
    if f.compliance is None:
        return mass, None
    for i, jc in enumerate(f.compliance):
        if jc.estimate and jc.sigma_urad_per_Nm is None:
            raise ConfigError(f"{data.where(('compliance', i, 'estimate'))}: compliance[{i}]: "
                              "estimate: true needs sigma_urad_per_Nm (the prior sigma)")
    comp = f.compliance
    std = (None if not any(jc.std_urad_per_Nm is not None for jc in comp)
           else np.array([jc.std_urad_per_Nm or 0.0 for jc in comp]) * 1e-6)
    return mass, Compliance(
        c=np.array([jc.urad_per_Nm for jc in comp]) * 1e-6,
        estimate=tuple(jc.estimate for jc in comp),
        sigma=np.array([jc.sigma_urad_per_Nm or 0.0 for jc in comp]) * 1e-6,
        std=std)


def mass_compliance_dict(robot: Robot) -> dict[str, Any]:
    """The ``links``, ``payload``, ``gravity_m_per_s2`` and ``compliance`` entries of a
    robot file (mm, urad/(N m)); empty for a robot without a mass model. The tool's
    mass is written in its ``tool:`` map by :func:`robot_to_dict`."""
    mass = robot.mass
    if mass is None:
        return {}

    def body(k: int) -> dict[str, Any]:
        return {"mass_kg": round(float(mass.mass[k]), 9),
                "com_mm": [round(float(v) * 1e3, 6) for v in mass.com[k]]}

    out: dict[str, Any] = {"links": [body(k) for k in range(N_JOINTS)],
                           "payload": body(N_JOINTS + 1),
                           "gravity_m_per_s2": [round(float(v), 9) for v in mass.gravity]}
    comp = robot.compliance
    if comp is not None:
        entries = []
        for i in range(N_JOINTS):
            e: dict[str, Any] = {"urad_per_Nm": round(float(comp.c[i]) * 1e6, 9),
                                 "estimate": bool(comp.estimate[i])}
            if comp.sigma[i] > 0:
                e["sigma_urad_per_Nm"] = round(float(comp.sigma[i]) * 1e6, 6)
            if comp.std is not None and comp.std[i] > 0:
                e["std_urad_per_Nm"] = float(f"{comp.std[i] * 1e6:.4g}")
            entries.append(e)
        out["compliance"] = entries
    return out


def _angle_deg(rad: float) -> float:
    """A D-H angle in degrees for a file, wrapped by whole turns if beyond
    :data:`ANGLE_MAX_DEG` (the same kinematics), so every written file loads back."""
    deg = float(np.degrees(rad))
    if abs(deg) > ANGLE_MAX_DEG:
        deg = math.remainder(deg, 360.0)
    return round(deg, 9)


def robot_to_dict(robot: Robot, calibration: dict[str, Any] | None = None) -> dict[str, Any]:
    """The YAML mapping of a robot (mm, deg), same schema as the input files."""
    joints = []
    for i in range(N_JOINTS):
        theta, d, a, alpha, beta = robot.dh[i]
        j: dict[str, float] = {
            "alpha_deg": _angle_deg(alpha),
            "a_mm": round(float(a * 1000.0), 9),
            "d_mm": round(float(d * 1000.0), 9),
            "theta_deg": _angle_deg(theta),
        }
        if robot.hayati[i]:
            j["beta_deg"] = _angle_deg(beta)
        joints.append(j)
    t = robot.tool
    out: dict[str, Any] = {
        "name": robot.name,
        "convention": "standard_dh",
        "parallel_axes": "auto",
        "joints": joints,
        "tool": {
            "length_mm": round(t.length * 1000.0, 9),
            "offset_x_mm": round(t.offset_x * 1000.0, 9),
            "offset_y_mm": round(t.offset_y * 1000.0, 9),
            "ball_radius_mm": round(t.ball_radius * 1000.0, 9),
            "gain_error_ppm": round(t.gain_error * 1e6, 6),
            "range_mm": [round(v * 1000.0, 9) for v in t.range],
        },
        "joint_limits_deg": [
            [round(float(v), 9) for v in np.degrees(lim)] for lim in robot.joint_limits
        ],
    }
    if robot.mass is not None:
        out["tool"]["mass_kg"] = round(float(robot.mass.mass[N_JOINTS]), 9)
        out["tool"]["com_mm"] = [round(float(v) * 1e3, 6) for v in robot.mass.com[N_JOINTS]]
    out.update(mass_compliance_dict(robot))
    if not any(robot.hayati) and any(detect_hayati(robot.dh)):
        out["parallel_axes"] = "standard"
    if calibration is not None:
        out["calibration"] = calibration
    return out


def save_robot(robot: Robot, path: str | Path, calibration: dict[str, Any] | None = None,
               header: str | None = None) -> None:
    """Write a robot YAML (mm, deg); ``header`` lines become a leading comment."""
    text = yaml.safe_dump(robot_to_dict(robot, calibration), sort_keys=False, width=100)
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + text
    Path(path).write_text(text)
