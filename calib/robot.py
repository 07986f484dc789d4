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

Every number must be a plain decimal finite number (not a YAML boolean such as ``yes``,
not ``.nan``, not YAML 1.1's ``1:30``, ``0x10`` or ``1_000``) within its physical bound
(:data:`LINK_MAX_MM` and the constants beside it).
A sample whose reading is outside ``tool.range_mm`` or whose joint angle is outside
``joint_limits_deg`` is refused (:func:`calib.samples.check_against_robot`).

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
JointLimitDeg = Annotated[float, within(-JOINT_LIMIT_MAX_DEG, JOINT_LIMIT_MAX_DEG, "deg",
                                        "two turns either way is more than any joint has")]


class _Joint(BaseModel):
    model_config = ConfigDict(extra="forbid")
    alpha_deg: AngleDeg
    a_mm: LinkMm
    d_mm: LinkMm
    theta_deg: AngleDeg
    beta_deg: AngleDeg | None = None


class _Tool(BaseModel):
    model_config = ConfigDict(extra="forbid")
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
    calibration: dict[str, Any] | None = None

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
    """

    name: str
    dh: FloatArray
    hayati: tuple[bool, ...]
    tool: Tool
    joint_limits: FloatArray
    calibration: dict[str, Any] | None = field(default=None, compare=False)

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
    return Robot(
        name=f.name,
        dh=dh,
        hayati=hayati,
        tool=tool,
        joint_limits=np.radians(np.array(f.joint_limits_deg, dtype=float)),
        calibration=f.calibration,
    )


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
