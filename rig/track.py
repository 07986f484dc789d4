"""The twin as a tracker, for judging a calibration against the PHYSICAL stylus
(evaluation only): ``dialcal track --rig RIG.yaml --joints J.csv --out T.csv``.

The rig's twin (its ``twin:`` key) is asked, through the driver registry's
``sim-tracker`` service (so ``rig`` never imports ``sim``), for the stylus-ball centre
and the flange pose of the cell at rest under gravity at the commanded joint angles,
plunger free, contacts off (:mod:`sim.tracker`). The truth files of the same twin
(``true_robot.yaml``, ``true_faces.yaml``) are written beside the output.

T.csv: ``sample_id,q1_deg..q6_deg`` as given, then ``x_mm,y_mm,z_mm`` (the ball
centre), ``flange_x_mm,flange_y_mm,flange_z_mm`` and ``qw,qx,qy,qz`` (the flange
orientation), base frame. :func:`calib.samples.load_poses` reads it back.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.clearance import fixture_boxes
from calib.errors import ConfigError, DataError
from calib.gauge import Gauge
from calib.io import config_path
from calib.kinematics import FloatArray
from calib.robot import Robot, load_robot
from calib.samples import POSE_COLUMNS, Samples, load_poses
from drivers.registry import start_services
from rig.config import RigConfig, load_rig
from rig.output import check_out, check_written, write_csv, write_together

#: the tracker columns after the pose ones (mm; the quaternion is w, x, y, z)
BALL_COLUMNS = ("x_mm", "y_mm", "z_mm")
TRACK_COLUMNS = (*BALL_COLUMNS, "flange_x_mm", "flange_y_mm", "flange_z_mm",
                 "qw", "qx", "qy", "qz")


@dataclass(frozen=True)
class Tracked:
    """Physical positions at poses: ``sample_id`` (N,), ``q`` (N, 6) rad, ``ball`` (N, 3)
    m, ``flange`` (N, 3) m, ``quat`` (N, 4)."""

    sample_id: NDArray[np.str_]
    q: FloatArray
    ball: FloatArray
    flange: FloatArray
    quat: FloatArray


def track(rig: RigConfig, sample_id: NDArray[np.str_], q: FloatArray, out: str | Path
          ) -> Tracked:
    """Measure the rig's twin at commanded angles ``q`` (N, 6) rad; write T.csv to
    ``out`` and the twin's truth files beside it, as one set (:func:`write_together`).
    A ConfigError for a rig without a twin."""
    service = tracker(rig)
    ball, flange, quat = service.measure(np.asarray(q, dtype=float))
    result = Tracked(np.asarray(sample_id, dtype=str), np.asarray(q, dtype=float),
                     np.asarray(ball), np.asarray(flange), np.asarray(quat))
    out = Path(out)

    def write(stage: Path) -> None:
        save_tracked(result, stage / out.name)
        service.write_truth(stage)

    write_together(out, out.parent, write, last=out.name)
    return result


def tracker(rig: RigConfig) -> Any:
    """The rig's twin as a tracker (``sim.services.TrackerService``: ``measure(q)`` ->
    ball, flange origin, flange quaternion); a ConfigError for a rig without a twin."""
    _require_twin(rig)
    return start_services("sim-tracker", twin=rig.twin, base=rig.path.parent)


def _require_twin(rig: RigConfig) -> dict[str, Any]:
    """The rig's ``twin:`` block; a ConfigError (before any file is read or device
    opened) for a rig without one."""
    if rig.twin is None:
        raise ConfigError(f"{rig.path}: twin: the tracker needs a rig with a twin: key "
                          "(a hardware cell has none; measure it with a real tracker)")
    return rig.twin


def save_tracked(t: Tracked, path: str | Path) -> None:
    """Write T.csv (see the module), atomically."""
    q_deg = np.degrees(t.q)
    write_csv(path, [*POSE_COLUMNS, *TRACK_COLUMNS],
              ([str(t.sample_id[k]), *(f"{v:.9f}" for v in q_deg[k]),
                *(f"{v * 1e3:.9f}" for v in t.ball[k]),
                *(f"{v * 1e3:.9f}" for v in t.flange[k]),
                *(f"{v:.12f}" for v in t.quat[k])] for k in range(len(t.sample_id))))


TRUTH_FILES = ("true_robot.yaml", "true_faces.yaml")


def rig_inputs(rig_path: str | Path, rig: RigConfig) -> dict[str, Path]:
    """The files a command reads through its rig, by what names them: ``--rig`` itself
    and the files its keys name (``twin.robot``, ``twin.gauge``, ``twin.profile``,
    ``robot.eds``; absolute, as :func:`rig.config.load_rig` found them)."""
    named = {"--rig": Path(rig_path)}
    for key in ("robot", "gauge", "profile"):
        if rig.twin is not None and rig.twin.get(key):
            named[f"--rig {rig_path} twin.{key}"] = Path(rig.twin[key])
    if isinstance(rig.robot.get("eds"), str):
        named[f"--rig {rig_path} robot.eds"] = Path(rig.robot["eds"])
    return named


def run_track(rig_path: str | Path, joints_path: str | Path, out: str | Path, *,
              overwrite: bool = False) -> Tracked:
    """``dialcal track``: the joints CSV ``sample_id,q1_deg..q6_deg`` (other columns
    ignored: a samples.csv will do) checked against the twin's nominal joint limits,
    measured, written to ``out``. Bad input is a DataError / ConfigError naming the
    file, line and column; so is an ``--out`` that :func:`rig.output.check_out` refuses
    (a directory, an input, a truth file's name, an existing file without
    ``overwrite``) and truth files beside it that :func:`check_written` refuses (a
    directory, an input -- the rig, a file the rig names, --joints --, an existing file
    without ``overwrite``)."""
    rig = load_rig(rig_path)
    twin = _require_twin(rig)
    inputs: dict[str, str | Path | None] = {**rig_inputs(rig_path, rig),
                                            "--joints": joints_path}
    check_out(out, inputs, overwrite, what="T.csv", beside=TRUTH_FILES)
    check_written(f"--out {out}", (Path(out).parent / name for name in TRUTH_FILES), inputs,
                  overwrite, "track writes the twin's truth beside T.csv")
    nominal = load_robot(config_path(rig.path.parent, twin["robot"]))
    poses = load_poses(joints_path, nominal)
    return track(rig, poses.sample_id, poses.q, out)


#: what the main job names the tracker's output in its folder
TRUTH_POSITIONS = "truth_positions.csv"
#: the sample_id prefix of the workspace rows of a truth-positions file
WORKSPACE_ID = "workspace-"


def track_for_evaluation(rig: RigConfig, nominal: Robot, gauge: Gauge, samples: Samples,
                         out: str | Path) -> Path:
    """The physical truth a session on the twin is judged against: the tracker at the
    joints of every touch of ``samples`` and at the rig's accuracy workspace
    (:attr:`rig.config.RigConfig.accuracy`, planned on the nominal model and fixture),
    written to ``out`` (T.csv; the ``dialcal compare --truth-positions`` input)."""
    ws = rig.accuracy.poses(nominal, fixture_boxes(gauge))
    ids = [*(str(s) for s in samples.sample_id), *(f"{WORKSPACE_ID}{k:04d}"
                                                     for k in range(len(ws)))]
    if len(set(ids)) != len(ids):
        raise DataError(f"samples: a sample_id starts with {WORKSPACE_ID!r}, the prefix of "
                        "the workspace poses")
    track(rig, np.array(ids, dtype=str), np.vstack([samples.q, ws]), out)
    return Path(out)


def cmd_track(args: argparse.Namespace) -> int:
    """The twin as a tracker: physical stylus positions at the joints of a CSV."""
    from rig.cli import console

    t = run_track(args.rig, args.joints, args.out, overwrite=args.overwrite)
    console.print(f"tracked {len(t.sample_id)} poses on the twin of {args.rig}: "
                  f"{args.out} (+ true_robot.yaml, true_faces.yaml beside it; evaluation "
                  "only)")
    return 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``dialcal track``."""
    tr = sub.add_parser("track", help="the twin as a tracker: its physical stylus-ball "
                        "centre at the joints of a CSV (evaluation only)")
    tr.add_argument("--rig", required=True, help="rig YAML with a twin: key")
    tr.add_argument("--joints", required=True,
                    help="CSV with sample_id,q1_deg..q6_deg (other columns ignored)")
    tr.add_argument("--out", required=True,
                    help="T.csv to write (true_robot.yaml, true_faces.yaml beside it)")
    tr.add_argument("--overwrite", action="store_true",
                    help="replace an existing T.csv and the truth files beside it "
                    "(as one set)")
    tr.set_defaults(func=cmd_track)
