"""The TRUE cell of a twin: drawn from the nominal robot and gauge with the profile's
errors, and written out for evaluation only (``dialcal compare --truth``). A session
never sees it: the twin's physics is built from it (:mod:`sim.mjcf`), the rig plans on
the nominal model.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from calib.compliance import Compliance, MassModel
from calib.gauge import Gauge
from calib.kinematics import I_TOOL, N_JOINTS, joint_transforms, kin_index
from calib.report import replacing, write_text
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
    robot = _true_mass(truth.robot.with_kin_vector(kin), profile, seed)
    x = truth.x.copy()
    x[: len(kin)] = kin
    if nominal.mass is not None and nominal.compliance is not None and robot.compliance:
        x[-N_JOINTS:] = robot.compliance.c   # the problem's c1..c6 follow the faces
    return Truth(robot=robot, x=x, planes=truth.planes)


def link_midpoint_mass(robot: Robot, link_mass_kg: list[float]) -> MassModel:
    """The twin's mass model for a robot file without one: each link's mass at the middle
    of its D-H link (from joint frame i's origin to frame i's), no tool mass."""
    kin = robot.kin_vector()
    theta = kin[[kin_index("theta", j + 1) for j in range(N_JOINTS)]]
    const = joint_transforms(kin, -theta)      # C_i = Tz Tx Rx Ry: frame i in joint frame i
    com = np.array([(np.linalg.inv(const[i]) @ np.r_[const[i, :3, 3] / 2, 1.0])[:3]
                    for i in range(N_JOINTS)])
    return MassModel(mass=np.array([*link_mass_kg, 0.0, 0.0], dtype=float),
                     frame=np.array([*range(1, N_JOINTS + 1), N_JOINTS, N_JOINTS]),
                     com=np.vstack([com, np.zeros((2, 3))]),
                     gravity=np.array([0.0, 0.0, -9.81]),
                     names=(*(f"link{i + 1}" for i in range(N_JOINTS)), "tool", "payload"))


def _true_mass(robot: Robot, profile: TwinProfile, seed: int) -> Robot:
    """The true robot with its TRUE mass model and compliance: the nominal masses (the
    robot file's, else the profile's ``link_mass_kg``) each off by
    ``physics.mass_error_rel`` (drawn with its own stream of ``seed``, so the geometric
    draw is that of a rigid twin), ``c_i = 1 / joint_stiffness_Nm_rad``, and gravity
    zero where the profile compensates it (``compliance: false``)."""
    nominal = robot.mass or link_midpoint_mass(robot, profile.physics.link_mass_kg)
    rng = np.random.default_rng([seed, 31_337])
    rel = profile.physics.mass_error_rel
    factors = np.ones(nominal.mass.shape[0])
    factors[:N_JOINTS] = np.clip(1.0 + rel * rng.normal(size=N_JOINTS), 0.1, None)
    mass = nominal.scaled(factors)
    if not profile.effects.compliance:
        mass = mass.with_gravity(np.zeros(3))
    c = 1.0 / np.array(profile.effects.joint_stiffness_Nm_rad, dtype=float)
    comp = Compliance(c=c, estimate=(False,) * N_JOINTS, sigma=np.zeros(N_JOINTS))
    return replace(robot, mass=mass, compliance=comp)


def write_truth(truth: Truth, folder: str | Path, header: str) -> tuple[Path, Path]:
    """``true_robot.yaml`` and ``true_faces.yaml`` in ``folder``, each atomically (a
    temporary beside it renamed, :func:`calib.report.replacing`: a failure part-way
    leaves the previous file whole and no temporary); ``header`` names where the truth
    came from (profile, seed)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rob = folder / "true_robot.yaml"
    with replacing(rob) as tmp:
        save_robot(truth.robot, tmp, header=f"TRUTH of {header}; evaluation only.")
    faces = {fid: {"normal": [float(v) for v in n], "offset_mm": float(c * 1e3)}
             for fid, (n, c) in truth.planes.items()}
    fac = folder / "true_faces.yaml"
    write_text(fac, "# TRUE face planes n . x = offset; evaluation only\n"
               + yaml.safe_dump(faces, sort_keys=False))
    return rob, fac
