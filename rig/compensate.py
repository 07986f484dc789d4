"""``dialcal compensate``: joint targets that put the CALIBRATED robot's tool where the
nominal model, or a Cartesian pose, meant it (issue 13)::

    dialcal compensate --robot CAL.yaml --nominal NOM.yaml
        (--joints J.csv | --poses X.csv [--frame FRAME.yaml] [--configuration WORDS]
         [--near-deg Q1 .. Q6] | --program P.yaml --gauge G.yaml) --out OUT
        [--tcp-mm X Y Z] [--overwrite]

``--robot`` is a calibrated robot YAML (it has the ``calibration:`` block a fit writes,
:func:`calib.robot.save_robot`), ``--nominal`` the nominal model the targets were made on.

The tool frame: the flange axes, origin at the tool centre point (TCP). The TCP is each
model's own stylus-ball centre at reading 0 (what a tracker measures), or, with
``--tcp-mm``, one point (mm) in the flange frame used on both models (a production tool
that replaces the indicator). A target is reached in position AND orientation, by IK on
the calibrated model (:mod:`calib.model`), the sag of a compliant model undone.

Inputs and outputs:

- ``--joints J.csv`` (``sample_id,q1_deg..q6_deg``, an optional ``reading_mm`` passed
  through as it is, so predict's J.csv will do; joint targets made on the nominal
  model: what an offline program or a teach pendant on an uncalibrated robot holds):
  OUT is the same CSV with the corrected angles (:func:`calib.model.compensate_joints`),
  plus ``residual_mm,residual_deg,status``.
- ``--poses X.csv`` (``sample_id,x_mm,y_mm,z_mm,qw,qx,qy,qz``: tool frames in the base
  frame, the TCP's position and the rotation of the tool frame in the base frame as a
  unit quaternion, Hamilton convention, scalar first, |q| within 1e-6 of 1): OUT is
  ``sample_id,q1_deg..q6_deg`` on the calibrated model, the pose columns as given,
  ``configuration`` (the answer's arm configuration, e.g. ``front up noflip``,
  :mod:`calib.configuration`) and ``residual_mm,residual_deg,status``
  (:func:`calib.model.compensate_poses`). The configuration is the zero pose's where the
  pose has one inside the limits, else the nearest; ``--near-deg`` sets another
  reference pose (whose configuration is then preferred, and which picks the turn of q4
  and q6), ``--configuration`` requires flags (a row reached only in another
  configuration is ``not in configuration``). With
  ``--frame FRAME.yaml`` (a user frame ``dialcal frame`` taught with this ``--robot``,
  :mod:`rig.frame`) the poses are in that work-object frame and are mapped into the
  base frame first; the run prints which frame the poses were in.
- ``--program P.yaml --gauge G.yaml`` (a program of the rig, read by
  :func:`rig.program.load_program` on the nominal model and the gauge, with all its
  checks): every tool pose of each touch is corrected, the touch pose, the stand-off,
  the end of the approach, the lift and the pose that reads the preload. OUT is the
  program YAML with every entry a corrected ``q_deg`` (an ``at_mm`` entry becomes the
  joint configuration the nominal loader solved for it, corrected) and its status and
  residual in a comment. The file holds touch poses only; the loader derives the other
  poses on the robot it is given, so load OUT with the CALIBRATED robot: then they are
  the corrected ones (to the IK tolerance; a compliant model's change of sag over the
  10-120 mm between them aside). Via poses are the rig's home, a joint configuration,
  not a tool pose: not corrected. ``--tcp-mm`` does not apply (touches are made with the
  stylus ball). The written program is then loaded on the calibrated robot and the
  gauge: a refusal (e.g. a pose now too near the fixture) is named too, exit 3.

Per row: ``residual_mm`` is the distance of the calibrated model's tool from its target,
``residual_deg`` the angle between their rotations; ``status`` is ``ok`` (both within
1e-6 m and 1e-6 rad, :data:`calib.model.POSITION_TOL_M`, and inside the calibrated
model's joint limits), ``unreachable`` (the IK misses the target), ``outside joint
limits`` (reached, but a joint beyond its limit) or, with ``--configuration``, ``not in
configuration``. Every row not ok is named on stderr
(where, the residual, which joint is out and its limit), OUT is still written, and the
exit status is :data:`EXIT_NOT_OK` (3). Bad input is one line and exit 2, nothing written.

Frames (:data:`FRAME_NOTE`, printed by every run and in ``--help``): a co-estimated
fixture does not pin the base frame, so compensation corrects the robot's shape and
leaves the base (work-object) frame to the user's frame teaching: ``dialcal frame``
(:mod:`rig.frame`) teaches it from touched reference points, ``--frame`` uses it.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, cast

import numpy as np
import yaml

from calib.configuration import configuration, describe, parse_configuration
from calib.errors import DataError, DialcalError
from calib.frame import UserFrame
from calib.kinematics import N_JOINTS, FloatArray
from calib.model import (
    POSITION_TOL_M,
    QUATERNION_TOL,
    ROTATION_TOL_RAD,
    Compensation,
    compensate_joints,
    compensate_poses,
    rotations,
)
from calib.robot import Robot
from calib.samples import POSE_COLUMNS, load_table
from rig.calibrated import load_calibrated_pair
from rig.frame import load_frame
from rig.output import check_out, write_csv, write_out
from rig.predict import READING, deg, load_joints

EXIT_NOT_OK = 3
"""Exit status when OUT is written but some rows are not ok (2 is bad input)."""
FRAME_NOTE = ("frames: a co-estimated fixture does not pin the base frame; compensation "
              "corrects the robot's shape and leaves the base (work-object) frame to your "
              "usual frame teaching")
"""The frame statement every compensate run prints (and its --help says)."""
POSE_INPUT = ("x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz")
"""The columns of X.csv after sample_id (mm; the quaternion w, x, y, z)."""
RESULT_COLUMNS = ("residual_mm", "residual_deg", "status")
CONFIGURATION_COLUMN = "configuration"
"""The --poses output's column of each answer's arm configuration, e.g. ``front up noflip``
(:mod:`calib.configuration`)."""
CHUNK_ROWS = 5000
"""Rows solved per batch: a huge file is solved chunk by chunk (its memory bounded), one
progress line on stderr per chunk when there is more than one."""
METRES_LOOK_M = 0.010
"""X.csv positions all within this of the base origin (inside the robot's base) look
like metres written in the mm columns: one warning line."""
OK, UNREACHABLE, OUTSIDE = "ok", "unreachable", "outside joint limits"
OTHER_CONFIGURATION = "not in configuration"
"""Status of a --poses row reached only in another arm configuration than --configuration."""
#: the program targets corrected per touch, by their TouchTarget attribute
PROGRAM_TARGETS = (("touch", "q_touch"), ("stand-off", "q_standoff"),
                   ("end of approach", "q_end"), ("lift", "q_lift"),
                   ("preload", "q_measure"))


def statuses(comp: Compensation) -> np.ndarray:
    """Per row (N,) ``ok``, ``unreachable``, ``outside joint limits`` or (a configuration
    was required) ``not in configuration``."""
    status = np.where(~comp.reached, UNREACHABLE, np.where(comp.within_limits, OK, OUTSIDE))
    if comp.in_configuration is not None:
        # reached only in another configuration: that is the news, within the limits or
        # not (a row in the configuration past a limit is outside joint limits)
        status = np.where(comp.reached & ~comp.in_configuration, OTHER_CONFIGURATION,
                          status)
    return status


def outside_limits(robot: Robot, q: FloatArray) -> list[str]:
    """Each joint of q (6,) rad beyond ``robot``'s limits (as :meth:`Robot.within_limits`
    has it), in words: ``q2 95 deg outside its limit [-120, 90] deg``."""
    lim, deg = np.degrees(robot.joint_limits), np.degrees(q)
    return [f"q{j + 1} {deg[j]:.6g} deg outside its limit [{lim[j, 0]:g}, {lim[j, 1]:g}] deg"
            for j in range(N_JOINTS)
            if not robot.joint_limits[j, 0] <= q[j] <= robot.joint_limits[j, 1]]


def why_not_ok(comp: Compensation, k: int, robot: Robot,
               required: np.ndarray | None = None) -> str:
    """Why row k is not ok, in words: the residual, every joint beyond its limit, or the
    configuration its solution is in instead of the ``required`` flags (3,)."""
    res = (f"residual {comp.position_residual[k] * 1e3:.6g} mm, "
           f"{math.degrees(comp.rotation_residual[k]):.6g} deg")
    out = outside_limits(robot, comp.q[k])
    if (comp.in_configuration is not None and comp.reached[k]
            and not comp.in_configuration[k]):
        got = describe(configuration(robot, comp.q[k]))[0]
        want = "" if required is None else describe(required)[0]
        return (f"{OTHER_CONFIGURATION} {want}: no solution in it found; the pose is "
                f"reached in {got}" + (f", {OUTSIDE}: {'; '.join(out)}" if out else ""))
    if not comp.reached[k]:
        return (f"{UNREACHABLE}: {res} (tolerance {POSITION_TOL_M * 1e3:g} mm, "
                f"{math.degrees(ROTATION_TOL_RAD):.3g} deg)" + (f"; {'; '.join(out)}"
                                                                if out else ""))
    return f"{OUTSIDE}: {'; '.join(out)} ({res})"


def result_cells(comp: Compensation, k: int, status: str) -> list[str]:
    """The ``residual_mm,residual_deg,status`` cells of row k."""
    return [f"{comp.position_residual[k] * 1e3:.3e}",
            f"{math.degrees(comp.rotation_residual[k]):.3e}", status]


def load_tool_poses(path: str | Path) -> tuple[Any, FloatArray]:
    """X.csv (see the module): the table and the tool frames (N, 4, 4) m; a DataError for
    an unknown or missing column, a bad cell, or a quaternion whose norm is not 1 within
    :data:`QUATERNION_TOL` (naming the norm and the line)."""
    t = load_table(path, POSE_INPUT, what="poses")
    quat = t.stack(POSE_INPUT[3:])
    norm = np.linalg.norm(quat, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_TOL)
    if bad.size:
        k = int(bad[0])
        raise DataError(f"{path} line {t.lines[k]} (sample {t.sample_id[k]}), columns "
                        f"qw,qx,qy,qz: norm {norm[k]:.9g}, expected a unit quaternion "
                        f"(norm 1 within {QUATERNION_TOL:g})")
    frames = np.tile(np.eye(4), (len(t), 1, 1))
    frames[:, :3, :3] = rotations(quat)
    frames[:, :3, 3] = t.stack(POSE_INPUT[:3]) / 1e3
    if np.all(np.linalg.norm(frames[:, :3, 3], axis=1) <= METRES_LOOK_M):
        print(f"dialcal: warning: {path}: every position lies within "
              f"{METRES_LOOK_M * 1e3:g} mm of the base origin, inside the robot's base: "
              "metres in the x_mm,y_mm,z_mm columns? They are read as mm", file=sys.stderr)
    return t, frames


@dataclass(frozen=True)
class Outcome:
    """What a compensate run made: per row (touch, for a program) the status (N,) and
    the message of each row not ok (where: why), and of a program that does not load
    back."""

    status: np.ndarray
    problems: list[str]

    @property
    def n_ok(self) -> int:
        return int(np.sum(self.status == OK))


def in_chunks(n: int, solve: Callable[[slice], Compensation]) -> Compensation:
    """``solve`` over rows [0, n) in slices of :data:`CHUNK_ROWS`, joined; a progress
    line on stderr after each slice when there is more than one."""
    parts = []
    for start in range(0, n, CHUNK_ROWS):
        parts.append(solve(slice(start, start + CHUNK_ROWS)))
        if n > CHUNK_ROWS:
            print(f"dialcal: compensate: {min(start + CHUNK_ROWS, n)} of {n} rows solved",
                  file=sys.stderr, flush=True)

    def joined(name: str) -> np.ndarray | None:
        got = [getattr(p, name) for p in parts]
        return None if any(g is None for g in got) else np.concatenate(got)

    # every field is an (N, ...) array, in_configuration may be None for all parts
    return Compensation(**cast(dict[str, Any], {f.name: joined(f.name)
                                                for f in fields(Compensation)}))


def _rows_outcome(comp: Compensation, where: list[str], robot: Robot,
                  required: np.ndarray | None = None) -> Outcome:
    status = statuses(comp)
    return Outcome(status, [f"{where[k]}: {why_not_ok(comp, int(k), robot, required)}"
                            for k in np.flatnonzero(status != OK)])


def compensate_joint_file(cal: Robot, nominal: Robot, path: str | Path, out: str | Path,
                          tcp: FloatArray | None) -> Outcome:
    """``--joints``: J.csv (angles within the nominal limits, readings within the
    indicator's range) -> OUT."""
    poses, _ = load_joints(path, nominal)
    comp = in_chunks(len(poses), lambda k: compensate_joints(cal, nominal, poses.q[k], tcp))
    outcome = _rows_outcome(comp, [f"{path} line {n} (sample {s})" for s, n in
                                   zip(poses.sample_id, poses.lines, strict=True)], cal)
    reading = [[f"{v:.9f}"] for v in poses.optional[READING]] if READING in poses.optional \
        else [[] for _ in range(len(poses))]
    write_csv(out, (*POSE_COLUMNS, *([READING] if READING in poses.optional else []),
                    *RESULT_COLUMNS),
              [[str(poses.sample_id[k]), *deg(comp.q[k]), *reading[k],
                *result_cells(comp, k, str(outcome.status[k]))] for k in range(len(poses))])
    return outcome


def compensate_pose_file(cal: Robot, nominal: Robot, path: str | Path, out: str | Path,
                         tcp: FloatArray | None, frame: UserFrame | None = None, *,
                         near: FloatArray | None = None,
                         require: np.ndarray | None = None) -> Outcome:
    """``--poses``: X.csv -> OUT (joint targets on the calibrated model, each with its
    arm configuration); with ``frame`` the poses are in that user frame and are mapped
    into the base frame first. ``near`` (6,) rad and ``require`` (3,) flags choose the
    configuration (:func:`calib.model.compensate_poses`)."""
    t, frames = load_tool_poses(path)
    if frame is not None:
        frames = frame.frames_to_base(frames)
    comp = in_chunks(len(t), lambda k: compensate_poses(cal, nominal, frames[k], tcp,
                                                        near=near, require=require))
    outcome = _rows_outcome(comp, [f"{path} line {n} (sample {s})" for s, n in
                                   zip(t.sample_id, t.lines, strict=True)], cal, require)
    given = t.stack(POSE_INPUT)
    words = describe(configuration(cal, comp.q)) if len(t) else []
    write_csv(out, (*POSE_COLUMNS, *POSE_INPUT, CONFIGURATION_COLUMN, *RESULT_COLUMNS),
              [[str(t.sample_id[k]), *deg(comp.q[k]), *(f"{v:.12g}" for v in given[k]),
                words[k], *result_cells(comp, k, str(outcome.status[k]))]
               for k in range(len(t))])
    return outcome


def compensate_program_file(cal: Robot, nominal: Robot, gauge_path: str | Path,
                            path: str | Path, out: str | Path, header: str) -> Outcome:
    """``--program``: P.yaml on the nominal model and the gauge -> OUT (a program YAML
    of corrected touch poses; see the module for what the loader derives)."""
    from calib.gauge import load_gauge
    from rig.program import load_program, program_entry

    gauge = load_gauge(gauge_path)
    program = load_program(path, nominal, gauge)
    name = program.name
    n = len(program)
    m = len(PROGRAM_TARGETS)
    q = np.array([[t.q_touch if getattr(t, attr) is None else getattr(t, attr)
                   for _, attr in PROGRAM_TARGETS]
                  for t in program.touches]).reshape(n * m, N_JOINTS)
    comp = compensate_joints(cal, nominal, q)
    each = statuses(comp).reshape(n, m)
    status = np.array([next((s for s in row if s != OK), OK) for row in each])
    problems = []
    for k, t in enumerate(program.touches):
        for i, (what, _) in enumerate(PROGRAM_TARGETS):
            if each[k, i] != OK:
                problems.append(f"{path} touches[{k}] (face {t.face}), {what} pose: "
                                f"{why_not_ok(comp, k * m + i, cal)}")
    pos = comp.position_residual.reshape(n, -1).max(axis=1)
    rot = comp.rotation_residual.reshape(n, -1).max(axis=1)
    lines = [f"# {line}" for line in header.splitlines()]
    lines += [yaml.safe_dump({"name": f"{name} (compensated)"}, sort_keys=False).strip(),
              "touches:"]
    for k, t in enumerate(program.touches):
        entry = program_entry(t, comp.q[m * k])
        flow = yaml.safe_dump(entry, sort_keys=False, default_flow_style=True,
                              width=100_000).strip()
        lines.append(f"- {flow}  # touches[{k}]: {status[k]}, worst residual of its "
                     f"{m} poses {pos[k] * 1e3:.3e} mm, "
                     f"{math.degrees(rot[k]):.3e} deg")
    write_out(out, "\n".join(lines) + "\n")
    try:
        load_program(out, cal, gauge)
    except DialcalError as err:
        problems.append(f"{out}: the compensated program does not load on the calibrated "
                        f"robot: {err}")
    return Outcome(status, problems)


def program_header(robot_path: str | Path, nominal_path: str | Path,
                   program_path: str | Path) -> str:
    """The comment at the top of a compensated program."""
    return (f"{program_path} compensated for the calibrated robot {robot_path} (made on "
            f"the nominal {nominal_path}) by dialcal compensate.\n"
            "Load it with the CALIBRATED robot: rig.program.load_program derives the "
            "stand-off, end, lift and preload\nposes on the robot it is given, and on the "
            "calibrated one they are the corrected ones. Via poses\n(the rig's home) are "
            "joint configurations and are not corrected.\n"
            f"{FRAME_NOTE}.")


def run_compensate(args: argparse.Namespace) -> Outcome:
    """Check everything, then compensate and write OUT (atomically); bad input is one
    DialcalError before anything is written."""
    inputs = {"--robot": args.robot, "--nominal": args.nominal, "--joints": args.joints,
              "--poses": args.poses, "--program": args.program, "--gauge": args.gauge,
              "--frame": args.frame}
    if args.program is not None and args.gauge is None:
        raise DataError("--program needs --gauge G.yaml (the gauge the program touches)")
    if args.program is None and args.gauge is not None:
        raise DataError("--gauge applies to --program only")
    if args.frame is not None and args.poses is None:
        raise DataError("--frame applies to --poses only (joint targets have no frame)")
    if args.poses is None and (args.configuration is not None or args.near_deg is not None):
        flag = "--configuration" if args.configuration is not None else "--near-deg"
        raise DataError(f"{flag} applies to --poses only (joint targets keep the "
                        "configuration they were made in)")
    require = (None if args.configuration is None
               else parse_configuration(args.configuration))
    near = None if args.near_deg is None else np.radians(np.asarray(args.near_deg, float))
    if args.program is not None and args.tcp_mm is not None:
        raise DataError("--tcp-mm does not apply to --program (its touches are made with "
                        "the stylus ball, each model's own)")
    cal, nominal = load_calibrated_pair(args.robot, args.nominal, "compensate")
    if near is not None:
        # the reference is a pose of the arm; one far outside makes every turn of a joint
        # equally far (in floating point), so which one an answer gets means nothing
        out = outside_limits(cal, near)
        if out:
            raise DataError(f"--near-deg: {'; '.join(out)} of {args.robot} (the reference "
                            "is a pose of the arm)")
    what = "program YAML" if args.program is not None else "CSV"
    check_out(args.out, inputs, args.overwrite, what=what)
    tcp = None if args.tcp_mm is None else np.asarray(args.tcp_mm, dtype=float) / 1e3
    if args.joints is not None:
        return compensate_joint_file(cal, nominal, args.joints, args.out, tcp)
    if args.poses is not None:
        frame = None if args.frame is None else load_frame(args.frame, args.robot)
        return compensate_pose_file(cal, nominal, args.poses, args.out, tcp, frame,
                                    near=near, require=require)
    return compensate_program_file(cal, nominal, args.gauge, args.program, args.out,
                                   program_header(args.robot, args.nominal, args.program))


def input_frame_note(args: argparse.Namespace) -> str:
    """Which frame the ``--poses`` were in."""
    if args.frame is None:
        return f"input poses: in the base frame of {args.robot}"
    return (f"input poses: in the user (work-object) frame of {args.frame}, mapped into "
            f"the base frame of {args.robot} by its transform")


def cmd_compensate(args: argparse.Namespace) -> int:
    """``dialcal compensate`` (see the module): exit 0, or 3 when some rows are not ok."""
    from rig.cli import console

    outcome = run_compensate(args)
    for line in outcome.problems:
        print(f"dialcal: compensate: {line}", file=sys.stderr)
    n = outcome.status.size
    unit = "touches" if args.program is not None else "rows"
    console.print(f"compensated {n} {unit} on {args.robot}: {outcome.n_ok} ok, "
                  f"{n - outcome.n_ok} not: {args.out}", markup=False, soft_wrap=True)
    if args.poses is not None:
        console.print(input_frame_note(args), markup=False, soft_wrap=True)
    console.print(FRAME_NOTE, markup=False, soft_wrap=True)
    if outcome.problems:
        bad = n - outcome.n_ok
        what = (f"{bad} of {n} {unit} not ok (see their status in {args.out})" if bad
                else f"{args.out} written, but see above")
        print(f"dialcal: compensate: {what}; exit status {EXIT_NOT_OK}", file=sys.stderr)
        return EXIT_NOT_OK
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``dialcal compensate``."""
    from rig.cli import angle_deg, length_mm

    sp = sub.add_parser(
        "compensate", help="joint targets that put the CALIBRATED robot's tool where the "
        "nominal model, or a Cartesian pose, meant it",
        description="Correct joint targets made on the nominal model (--joints), solve "
        "Cartesian tool poses (--poses), or correct a rig program (--program) for the "
        "calibrated robot: position and orientation of the tool frame (flange axes at the "
        "tool centre point), by IK on the calibrated model. Each row gets residual_mm, "
        f"residual_deg and a status ({OK} / {UNREACHABLE} / {OUTSIDE}, with --poses "
        f"--configuration also {OTHER_CONFIGURATION}); rows not ok are named on stderr, "
        f"OUT is still written, exit status {EXIT_NOT_OK}. Bad input: "
        f"one line, exit 2, nothing written. Note on {FRAME_NOTE}.")
    sp.add_argument("--robot", required=True, metavar="CAL.yaml",
                    help="calibrated robot YAML (with the calibration: block a fit writes)")
    sp.add_argument("--nominal", required=True, metavar="NOM.yaml",
                    help="the nominal robot YAML the targets were made on")
    src = sp.add_mutually_exclusive_group(required=True)
    src.add_argument("--joints", metavar="J.csv",
                     help="joint targets on the nominal model: sample_id,q1_deg..q6_deg")
    src.add_argument("--poses", metavar="X.csv",
                     help="tool poses in the base frame: sample_id,x_mm,y_mm,z_mm,qw,qx,qy,qz "
                     "(the tool frame's rotation in the base frame, a unit quaternion, "
                     "Hamilton, scalar first)")
    src.add_argument("--program", metavar="P.yaml",
                     help="a rig program YAML made on the nominal model (needs --gauge); "
                     "load the result with the calibrated robot")
    sp.add_argument("--gauge", metavar="G.yaml", help="the gauge YAML of --program")
    sp.add_argument("--frame", metavar="FRAME.yaml",
                    help="with --poses: the poses are in this user (work-object) frame, "
                    "taught with this --robot by dialcal frame; they are mapped into the "
                    "base frame before compensation")
    sp.add_argument("--configuration", metavar="WORDS",
                    help="with --poses: the arm configuration every answer must be in, "
                    "e.g. front,up,noflip, or some of it (up; front,flip): shoulder "
                    "front/back, elbow up/down, wrist noflip/flip (docs: "
                    "calib/configuration.py); a row reached only in another one is "
                    f"'{OTHER_CONFIGURATION}', exit {EXIT_NOT_OK}")
    sp.add_argument("--near-deg", type=angle_deg, nargs=6, metavar="Q",
                    help="with --poses: reference joint angles, deg, inside the joint "
                    "limits (default all 0, the zero pose): each answer is in the "
                    "reference's configuration where the pose has one inside the joint "
                    "limits, else the nearest, and of equal ones the nearest in joint "
                    "space (which turn of q4, q6)")
    sp.add_argument("--out", required=True, help="CSV (or program YAML) to write")
    sp.add_argument("--tcp-mm", type=length_mm, nargs=3, metavar=("X", "Y", "Z"),
                    help="tool centre point in the flange frame, mm, used on both models "
                    "(default: each model's stylus-ball centre at reading 0)")
    sp.add_argument("--overwrite", action="store_true",
                    help="replace an existing OUT (atomically)")
    sp.set_defaults(func=cmd_compensate)


__all__ = ["EXIT_NOT_OK", "FRAME_NOTE", "add_parser", "run_compensate"]
