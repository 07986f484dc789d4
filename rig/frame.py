"""``dialcal frame``: teach a user (work-object) frame with the calibrated model
(issue 13 item 2)::

    dialcal frame --robot CAL.yaml --points F.csv --out FRAME.yaml
        [--tcp-mm X Y Z] [--overwrite]

A co-estimated fixture does not pin the robot's base frame, so ``dialcal compensate``
corrects the robot's shape and leaves the work-object frame to the user. Jog the stylus
ball (or, with ``--tcp-mm``, a tool centre point given in the flange frame) onto three
or more reference points of the work object whose coordinates in the work-object frame
are known (the corners of a fixture plate), record the joint angles, and this command
fits the rigid transform from the calibrated model's predicted tool positions at those
joints and the known coordinates (:func:`calib.frame.user_frame`, least squares).

F.csv: ``sample_id,q1_deg..q6_deg,x_mm,y_mm,z_mm`` (the angles inside the robot's joint
limits; x, y, z the point in the work-object frame, mm); no other column. At least 3
points, not on one line (:data:`calib.frame.MIN_SPREAD_M`): else one line naming them.

FRAME.yaml (``format: dialcal-user-frame``, ``version: 1``): the transform
``translation_mm``, ``quaternion: {qw, qx, qy, qz}`` (Hamilton, scalar first, ``qw >=
0``) and ``rpy_deg`` (roll, pitch, yaw about the fixed base axes x, y, z in turn:
``R = Rz(yaw) Ry(pitch) Rx(roll)``), which map work-object coordinates into the base
frame (``p_base = R p_work + t``); per point its residual (mm), their RMS and max; the
robot file's path and SHA-256 and the TCP used. ``dialcal compensate --poses X.csv
--frame FRAME.yaml`` reads it (:func:`load_frame`) and refuses a frame taught with
another robot file (the hash differs: a re-fit moves the base frame by what the fit
could not see, so the old frame is off by as much).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation

from calib.errors import ConfigError
from calib.frame import UserFrame, user_frame
from calib.io import load_yaml_mapping, sha256_file, validate
from calib.kinematics import FloatArray
from calib.model import QUATERNION_TOL, quaternions, rotations
from calib.samples import load_poses
from rig.calibrated import load_calibrated
from rig.output import check_out, write_out

FORMAT = "dialcal-user-frame"
VERSION = 1
POINT_COLUMNS = ("x_mm", "y_mm", "z_mm")
"""The columns of F.csv after the joint angles: the point in the work-object frame."""
CONVENTION = ("maps work-object coordinates into the base frame: p_base = R p_work + t "
              "(R from the quaternion, Hamilton, scalar first; rpy_deg: roll, pitch, yaw "
              "about the fixed base axes x, y, z in turn, R = Rz(yaw) Ry(pitch) Rx(roll))")
RPY_TOL_DEG = 1e-6
"""The largest rotation (deg) between ``rpy_deg`` and the quaternion of one FRAME.yaml."""


def run_frame(robot_path: str | Path, points_path: str | Path, out: str | Path, *,
              tcp: FloatArray | None = None, overwrite: bool = False) -> UserFrame:
    """Read and check everything, fit the frame, write FRAME.yaml atomically (see the
    module); bad input is one DialcalError before anything is written."""
    robot = load_calibrated(robot_path, "frame")
    check_out(out, {"--robot": robot_path, "--points": points_path}, overwrite,
              what="FRAME.yaml")
    poses = load_poses(points_path, robot, values=POINT_COLUMNS, what="points",
                       strict=True)
    names = [f"{points_path} line {n} (sample {s})"
             for s, n in zip(poses.sample_id, poses.lines, strict=True)]
    frame = user_frame(robot, poses.q, poses.values / 1e3, tcp, names=names)
    write_out(out, frame_text(frame, robot_path, [str(s) for s in poses.sample_id], tcp))
    return frame


def frame_text(frame: UserFrame, robot_path: str | Path, sample_ids: list[str],
               tcp: FloatArray | None) -> str:
    """FRAME.yaml (see the module) of a fitted frame."""
    quat = quaternions(frame.rotation[None])[0]
    rpy = Rotation.from_matrix(frame.rotation).as_euler("xyz", degrees=True)
    data: dict[str, Any] = {
        "format": FORMAT, "version": VERSION,
        "convention": CONVENTION,
        "robot": {"path": str(robot_path), "sha256": sha256_file(robot_path)},
        "tcp_mm": None if tcp is None else [float(v * 1e3) for v in tcp],
        "translation_mm": [float(v * 1e3) for v in frame.translation],
        "quaternion": dict(zip(("qw", "qx", "qy", "qz"), (float(v) for v in quat),
                               strict=True)),
        "rpy_deg": [float(v) for v in rpy],
        "residual_rms_mm": frame.rms * 1e3,
        "residual_max_mm": float(frame.residuals.max() * 1e3),
        "points": [{"sample_id": s, "residual_mm": float(r * 1e3)}
                   for s, r in zip(sample_ids, frame.residuals, strict=True)],
    }
    head = ("# A user (work-object) frame taught with dialcal frame: the transform "
            "work object -> base of the\n# calibrated robot below. tcp_mm null: the "
            "stylus-ball centre at reading 0.\n")
    return head + yaml.safe_dump(data, sort_keys=False, width=100)


_Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Quaternion(BaseModel):
    model_config = ConfigDict(extra="forbid")
    qw: _Finite
    qx: _Finite
    qy: _Finite
    qz: _Finite


class _RobotRef(BaseModel):
    model_config = ConfigDict(extra="forbid")
    path: str
    sha256: str


class _Point(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sample_id: str
    residual_mm: _Finite


class _FrameFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    format: str
    version: int
    convention: str
    robot: _RobotRef
    tcp_mm: tuple[_Finite, _Finite, _Finite] | None = None
    translation_mm: tuple[_Finite, _Finite, _Finite]
    quaternion: _Quaternion
    rpy_deg: tuple[_Finite, _Finite, _Finite] | None = None
    residual_rms_mm: _Finite
    residual_max_mm: _Finite
    points: list[_Point] = Field(min_length=3)


def load_frame(path: str | Path, robot_path: str | Path) -> UserFrame:
    """FRAME.yaml (see the module), checked: its format and version, a unit quaternion
    (within :data:`QUATERNION_TOL`), ``rpy_deg`` agreeing with it (within
    :data:`RPY_TOL_DEG`), and the robot's hash equal to that of ``robot_path`` (the
    calibrated robot it is used with). Each failure is one ConfigError line."""
    data = load_yaml_mapping(path, "user frame")
    f: _FrameFile = validate(_FrameFile, data, path)
    if f.format != FORMAT or f.version != VERSION:
        raise ConfigError(f"{path}: format {f.format!r} version {f.version}, expected "
                          f"format {FORMAT!r} version {VERSION} (a FRAME.yaml dialcal frame "
                          "writes)")
    q = f.quaternion
    quat = np.array([q.qw, q.qx, q.qy, q.qz])
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > QUATERNION_TOL:
        raise ConfigError(f"{path} line {data.line_of(('quaternion',))}: quaternion: norm "
                          f"{norm:.9g}, expected a unit quaternion (norm 1 within "
                          f"{QUATERNION_TOL:g})")
    rot = rotations(quat)[0]
    if f.rpy_deg is not None:
        other = Rotation.from_euler("xyz", f.rpy_deg, degrees=True).as_matrix()
        angle = math.degrees(Rotation.from_matrix(rot.T @ other).magnitude())
        if angle > RPY_TOL_DEG:
            raise ConfigError(f"{path} line {data.line_of(('rpy_deg',))}: rpy_deg "
                              f"{list(f.rpy_deg)} is {angle:.6g} deg from the quaternion's "
                              "rotation; they must describe one rotation (edit both, or "
                              "delete rpy_deg: the quaternion is the one read)")
    sha = sha256_file(robot_path)
    if f.robot.sha256 != sha:
        raise ConfigError(f"{path}: robot.sha256 {f.robot.sha256[:12]}... is not that of "
                          f"--robot {robot_path} ({sha[:12]}...): the frame was taught with "
                          f"another robot file ({f.robot.path}), whose base frame may differ "
                          "by what its fit could not see; teach it again with this robot "
                          "(dialcal frame)")
    residuals = np.array([p.residual_mm for p in f.points]) / 1e3
    return UserFrame(rotation=rot, translation=np.array(f.translation_mm) / 1e3,
                     residuals=residuals)


def cmd_frame(args: argparse.Namespace) -> int:
    """``dialcal frame`` (see the module)."""
    from rig.cli import console

    tcp = None if args.tcp_mm is None else np.asarray(args.tcp_mm, dtype=float) / 1e3
    frame = run_frame(args.robot, args.points, args.out, tcp=tcp, overwrite=args.overwrite)
    console.print(f"user frame from {frame.residuals.size} points on {args.robot}: "
                  f"residual RMS {frame.rms * 1e3:.4f} mm, max "
                  f"{frame.residuals.max() * 1e3:.4f} mm: {args.out}", markup=False,
                  soft_wrap=True)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``dialcal frame``."""
    from rig.cli import length_mm

    sp = sub.add_parser(
        "frame", help="teach a user (work-object) frame from 3 or more touched reference "
        "points with the calibrated model",
        description="Fit the rigid transform work object -> base of the calibrated robot "
        "from reference points touched with the stylus ball (or --tcp-mm): F.csv holds "
        "sample_id,q1_deg..q6_deg (the joints at the touch) and x_mm,y_mm,z_mm (the point "
        "in the work-object frame). FRAME.yaml holds translation_mm, the quaternion "
        "qw,qx,qy,qz (Hamilton, scalar first) and rpy_deg (fixed axes x, y, z), which "
        "map work-object coordinates into the base frame, and the residual per point. "
        "Use it with dialcal compensate --poses X.csv --frame FRAME.yaml. At least 3 "
        "points, not on one line. Bad input: one line, exit 2, nothing written.")
    sp.add_argument("--robot", required=True, metavar="CAL.yaml",
                    help="calibrated robot YAML (with the calibration: block a fit writes)")
    sp.add_argument("--points", required=True, metavar="F.csv",
                    help="sample_id,q1_deg..q6_deg,x_mm,y_mm,z_mm (work-object frame)")
    sp.add_argument("--out", required=True, metavar="FRAME.yaml", help="YAML to write")
    sp.add_argument("--tcp-mm", type=length_mm, nargs=3, metavar=("X", "Y", "Z"),
                    help="the touching point in the flange frame, mm (default: the "
                    "stylus-ball centre at reading 0)")
    sp.add_argument("--overwrite", action="store_true",
                    help="replace an existing FRAME.yaml (atomically)")
    sp.set_defaults(func=cmd_frame)


__all__ = ["CONVENTION", "FORMAT", "POINT_COLUMNS", "VERSION", "add_parser", "frame_text",
           "load_frame", "run_frame"]
