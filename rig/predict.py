"""``dialcal predict --robot R.yaml --joints J.csv --out P.csv``: the robot model as a
function (issue 13), for users and for tests.

J.csv: ``sample_id,q1_deg..q6_deg`` and an optional ``reading_mm`` (default 0); no other
column (an unknown one is refused, named with its file). Every angle inside the robot's
joint limits, every reading inside ``tool.range_mm``.

P.csv: ``sample_id,q1_deg..q6_deg,reading_mm`` as given (``reading_mm`` 0 where J.csv
has none), then ``x_mm,y_mm,z_mm``: the stylus-ball centre at that reading under the
full model (:func:`calib.model.predict`: the sag of a compliant model included, when the
YAML has ``links:`` and ``compliance:``), then the flange pose
``flange_x_mm,flange_y_mm,flange_z_mm`` and ``qw,qx,qy,qz``: the rotation of the flange
frame in the base frame as a unit quaternion, Hamilton convention, scalar first, ``qw >=
0`` (it maps flange-frame coordinates to base-frame ones;
:func:`calib.model.quaternions`). Base frame, mm. The columns of the tracker's T.csv
(:mod:`rig.track`) plus ``reading_mm``, so the two compare column by column.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from calib.errors import DataError
from calib.kinematics import FloatArray
from calib.model import Prediction, predict, quaternions
from calib.robot import Robot, load_robot
from calib.samples import POSE_COLUMNS, Poses, load_poses
from rig.output import check_out, write_csv
from rig.track import TRACK_COLUMNS

READING = "reading_mm"
PREDICT_COLUMNS = (*POSE_COLUMNS, READING, *TRACK_COLUMNS)
"""The header of P.csv."""


def mm(values: FloatArray) -> list[str]:
    """Cells of lengths (K,) m, in mm to 1 pm."""
    return [f"{v * 1e3:.9f}" for v in values]


def deg(values: FloatArray) -> list[str]:
    """Cells of angles (K,) rad, in degrees to 1e-9 deg."""
    return [f"{v:.9f}" for v in np.degrees(values)]


def prediction_rows(poses: Poses, reading: FloatArray, p: Prediction) -> list[list[str]]:
    """P.csv rows (see the module) of poses, readings (N,) m and their prediction."""
    quat = quaternions(p.flange[:, :3, :3])
    return [[str(poses.sample_id[k]), *deg(poses.q[k]), f"{reading[k] * 1e3:.9f}",
             *mm(p.ball[k]), *mm(p.flange[k, :3, 3]), *(f"{v:.12f}" for v in quat[k])]
            for k in range(len(poses))]


def load_joints(path: str | Path, robot: Robot) -> tuple[Poses, FloatArray]:
    """J.csv (see the module) checked against ``robot``: the poses and the readings (N,)
    m; a DataError naming file, line and column for an unknown or missing column, a bad
    cell, an angle outside its limit or a reading outside the indicator's range; one
    warning line on stderr when the angles look like radians (:func:`radians_hint`)."""
    poses = load_poses(path, robot, optional=(READING,), strict=True)
    reading = poses.optional.get(READING, np.zeros(len(poses))) / 1e3
    lo, hi = robot.tool.range
    bad = np.flatnonzero((reading < lo) | (reading > hi))
    if bad.size:
        k = int(bad[0])
        raise DataError(f"{path} line {poses.lines[k]}, column {READING}: "
                        f"{reading[k] * 1e3:.6g} mm is outside the indicator's range "
                        f"[{lo * 1e3:g}, {hi * 1e3:g}] mm (tool.range_mm of robot {robot.name})")
    hint = radians_hint(path, poses.q)
    if hint:
        print(hint, file=sys.stderr)
    return poses, reading


def radians_hint(path: str | Path, q: FloatArray) -> str | None:
    """A warning when the angles (N, 6) rad, read from the degree columns of ``path``,
    look like radians: every one within +-2 pi "degrees" and some beyond 0.5 (not a
    home pose); else None. Radians are inside every joint limit, so nothing refuses
    them."""
    deg_ = np.abs(np.degrees(q))
    if deg_.size and np.all(deg_ <= 2 * np.pi) and np.max(deg_) > 0.5:
        return (f"dialcal: warning: {path}: every angle lies within +-{2 * np.pi:.2f} deg: "
                "radians in the q1_deg..q6_deg columns? They are read as degrees")
    return None


def run_predict(robot_path: str | Path, joints_path: str | Path, out: str | Path, *,
                overwrite: bool = False) -> Prediction:
    """``dialcal predict``: read, check, predict, write P.csv atomically. Bad input (and
    an ``--out`` that :func:`rig.output.check_out` refuses) is one DataError before
    anything is written."""
    robot = load_robot(robot_path)
    check_out(out, {"--robot": robot_path, "--joints": joints_path}, overwrite, what="P.csv")
    poses, reading = load_joints(joints_path, robot)
    p = predict(robot, poses.q, reading)
    write_csv(out, PREDICT_COLUMNS, prediction_rows(poses, reading, p))
    return p


def cmd_predict(args: argparse.Namespace) -> int:
    """The model's stylus-ball centres and flange poses at the joints of a CSV."""
    from rig.cli import console

    p = run_predict(args.robot, args.joints, args.out, overwrite=args.overwrite)
    console.print(f"predicted {p.ball.shape[0]} poses on {args.robot}: {args.out}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``dialcal predict``."""
    sp = sub.add_parser(
        "predict", help="the model as a function: stylus-ball centre and flange pose at "
        "the joints of a CSV",
        description="Where the robot model puts the stylus-ball centre and the flange at "
        "the joint angles of J.csv (sample_id,q1_deg..q6_deg, optional reading_mm, default "
        "0), the sag of a compliant model included. P.csv repeats those columns and adds "
        "x_mm,y_mm,z_mm (ball centre), flange_x_mm,flange_y_mm,flange_z_mm and qw,qx,qy,qz: "
        "the flange frame's rotation in the base frame, a unit quaternion, Hamilton, "
        "scalar first (qw >= 0). Bad input: one line, exit 2, nothing written.")
    sp.add_argument("--robot", required=True, help="robot YAML (nominal or calibrated)")
    sp.add_argument("--joints", required=True, metavar="J.csv",
                    help="CSV with sample_id,q1_deg..q6_deg[,reading_mm]")
    sp.add_argument("--out", required=True, metavar="P.csv", help="CSV to write")
    sp.add_argument("--overwrite", action="store_true",
                    help="replace an existing P.csv (atomically)")
    sp.set_defaults(func=cmd_predict)


__all__ = ["PREDICT_COLUMNS", "add_parser", "load_joints", "radians_hint", "run_predict"]
