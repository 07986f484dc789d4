"""The TRUE cell of a twin: drawn from the nominal robot and gauge with the profile's
errors, and written out for evaluation only (``dialcal compare --truth``). A session
never sees it: the twin's physics is built from it (:mod:`sim.mjcf`), the rig plans on
the nominal model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from calib.gauge import Gauge
from calib.kinematics import I_TOOL
from calib.robot import Robot, save_robot
from calib.synthetic import Truth, make_truth
from sim.profile import TwinProfile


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


def write_truth(truth: Truth, folder: str | Path, header: str) -> tuple[Path, Path]:
    """``true_robot.yaml`` and ``true_faces.yaml`` in ``folder``; ``header`` names where
    the truth came from (profile, seed)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rob = folder / "true_robot.yaml"
    save_robot(truth.robot, rob, header=f"TRUTH of {header}; evaluation only.")
    faces = {fid: {"normal": [float(v) for v in n], "offset_mm": float(c * 1e3)}
             for fid, (n, c) in truth.planes.items()}
    fac = folder / "true_faces.yaml"
    fac.write_text("# TRUE face planes n . x = offset; evaluation only\n"
                   + yaml.safe_dump(faces, sort_keys=False))
    return rob, fac
