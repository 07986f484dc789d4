"""Issue 12 item 4: the gravity torque of calib.compliance is MuJoCo's, and the twin's
servo equilibrium is the model's ``q_link = q_encoder + c tau(q_link)`` with the TRUE
masses and ``c = 1 / stiffness`` that sim.truth writes in true_robot.yaml."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from calib.compliance import gravity_torque, robot_link_angles
from calib.robot import load_robot
from sim.profile import load_profile
from sim.truth import draw_truth, write_truth
from sim.twin import Twin
from tests.conftest import ROBOT, ROOT, gauge

PROFILES = ROOT / "configs" / "twins"


def test_gravity_torque_matches_mujoco() -> None:
    """tau of the TRUE mass model equals MuJoCo's generalised gravity force of the
    twin's own model (``-qfrc_bias`` at zero velocity, plus the gravity compensation of
    the 20 g plunger) to 1e-9 of each joint's largest torque, at 50 random poses."""
    nominal, g = load_robot(ROBOT), gauge("plate_block_angles")
    profile = load_profile(PROFILES / "default.yaml")
    twin = Twin(nominal, g, profile, seed=2)
    truth = twin.truth.robot
    assert truth.mass is not None
    model, data = twin.model, mujoco.MjData(twin.model)
    q = np.random.default_rng(4).uniform(-1.5, 1.5, (50, 6))
    ref = np.empty((50, 6))
    for k, qk in enumerate(q):
        data.qpos[:6], data.qvel[:] = qk, 0.0
        mujoco.mj_forward(model, data)
        ref[k] = -data.qfrc_bias[:6] + data.qfrc_gravcomp[:6]
    tau = gravity_torque(truth.kin_vector(), q, truth.mass)
    scale = np.abs(ref).max(axis=0)
    assert scale[1] > 1e3 and scale[2] > 1e2                 # joints 2, 3 carry the arm
    assert np.all(np.abs(tau - ref)[:, 1:] <= 1e-9 * scale[1:])
    assert np.all(np.abs(tau[:, 0]) <= 1e-9 * scale[1])      # vertical axis 1: no torque


def test_twin_settles_at_the_model_equilibrium() -> None:
    """At rest away from the fixture the twin's link angles are the model's static
    equilibrium of the truth (true masses, c = 1 / stiffness) to 1e-12 rad; the sag
    itself is tens of urad."""
    nominal, g = load_robot(ROBOT), gauge("plate_block_angles")
    profile = load_profile(PROFILES / "default.yaml")
    for q0 in ([0.3, -0.4, 0.5, 0.2, 0.6, 0.1], [-0.5, 0.2, 0.1, -0.3, -0.8, 0.4]):
        twin = Twin(nominal, g, profile, seed=1, initial_q=np.array(q0))
        sag = twin.link_angles() - q0
        assert np.abs(sag[1:3]).max() > 2e-5
        model = robot_link_angles(twin.truth.robot, np.array(q0))[0]
        np.testing.assert_allclose(twin.link_angles(), model, rtol=0, atol=1e-12)


def test_truth_masses_are_not_the_nominal(tmp_path: Path) -> None:
    """The TRUE masses differ from the robot file's by the profile's mass_error_rel
    (10%: not handed to the fit), c_i = 1 / joint_stiffness_Nm_rad, and true_robot.yaml
    carries both; the geometric-only twin compensates gravity (zero in its truth)."""
    nominal, g = load_robot(ROBOT), gauge("plate_block_angles")
    assert nominal.mass is not None
    profile = load_profile(PROFILES / "default.yaml")
    truth = draw_truth(nominal, g, profile, 1)
    assert truth.robot.mass is not None and truth.robot.compliance is not None
    rel = truth.robot.mass.mass[:6] / nominal.mass.mass[:6] - 1.0
    assert 0.02 < np.std(rel) < 0.3 and np.all(np.abs(rel) > 1e-4)
    k = np.array(profile.effects.joint_stiffness_Nm_rad)
    np.testing.assert_allclose(truth.robot.compliance.c, 1.0 / k, rtol=1e-15)
    rob, _ = write_truth(truth, tmp_path, "default seed 1")
    back = load_robot(rob)
    assert back.compliance is not None and back.mass is not None
    np.testing.assert_allclose(back.compliance.c, 1.0 / k, rtol=1e-6)
    np.testing.assert_allclose(back.mass.mass, truth.robot.mass.mass, rtol=1e-9)
    rigid = draw_truth(nominal, g, load_profile(PROFILES / "geometric-only.yaml"), 1)
    assert rigid.robot.mass is not None
    assert np.all(rigid.robot.mass.gravity == 0.0)
