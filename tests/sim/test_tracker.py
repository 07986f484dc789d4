"""Issue 12 item 1: the twin as a tracker (sim.tracker): the physical stylus-ball centre
and flange at commanded joint angles, the cell at rest under gravity, plunger free,
contacts off."""

from __future__ import annotations

import time

import mujoco
import numpy as np

from calib.gauge import load_gauge
from calib.kinematics import flange, stylus
from calib.poses import workspace_poses
from calib.robot import load_robot
from calib.synthetic import Truth
from sim.profile import load_profile
from sim.tracker import Tracker, twin_tracker
from sim.twin import Twin

ROBOT = "configs/robots/hsr_jr680.yaml"
GAUGE = "configs/gauges/plate_block_angles.yaml"


def _tracker(profile: str) -> tuple[Tracker, Truth]:
    return twin_tracker(load_robot(ROBOT), load_gauge(GAUGE),
                        load_profile(f"configs/twins/{profile}.yaml"))


def test_geometric_only_twin_is_the_truths_dh_model() -> None:
    """No sag (gravity compensated): the physical stylus and flange are the truth's D-H
    forward kinematics at reading 0, to <= 1 um and 1e-9 in the rotation."""
    tr, truth = _tracker("geometric-only")
    q = workspace_poses(load_robot(ROBOT), 200, seed=5)
    m = tr.measure(q)
    kin = truth.robot.kin_vector()
    assert np.max(np.linalg.norm(m.ball - stylus(kin, q, np.zeros(len(q))), axis=1)) < 1e-6
    t = flange(kin, q)
    assert np.max(np.linalg.norm(m.flange_pos - t[:, :3, 3], axis=1)) < 1e-6
    rot = np.zeros((len(q), 9))
    for k in range(len(q)):
        mujoco.mju_quat2Mat(rot[k], m.flange_quat[k])
    assert np.max(np.abs(rot.reshape(-1, 3, 3) - t[:, :3, :3])) < 1e-9


def test_default_twin_sags_by_a_tenth_of_a_millimetre_at_static_equilibrium() -> None:
    """With compliance the links settle where kp (q_cmd - q) holds gravity: the stylus
    differs from the geometric model by the sag (0.1-0.2 mm RMS over the workspace for
    the default stiffnesses 1e6-2e7 N m/rad and the 673 kg arm), the residual torque is
    ~0 against torques of 1e3-1e4 N m, and 200 poses take well under a second."""
    tr, truth = _tracker("default")
    q = workspace_poses(load_robot(ROBOT), 200, seed=5)
    t0 = time.perf_counter()
    m = tr.measure(q)
    assert time.perf_counter() - t0 < 5.0
    geo = stylus(truth.robot.kin_vector(), q, np.zeros(len(q)))
    sag = np.linalg.norm(m.ball - geo, axis=1)
    assert 0.08e-3 < np.sqrt(np.mean(sag ** 2)) < 0.25e-3
    held = tr.kp * np.abs(m.link_q - q)  # the servo torque = the gravity torque held
    assert held[:, 1].max() > 1e3
    assert np.max(np.abs(m.residual_Nm)) < 1e-6
    # the check can fail: the commanded angles themselves are not at equilibrium
    assert np.max(np.abs(tr.residual(q[0], q[0]))) > 1e2


def test_static_equilibrium_is_where_the_simulated_cell_comes_to_rest() -> None:
    """The static solve agrees with the dynamics: a twin started at q and stepped 3 s
    (servos critically damped) rests at the tracker's link angles to 1e-12 rad."""
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGE)
    profile = load_profile("configs/twins/default.yaml")
    q = np.radians([10.0, -20.0, 30.0, 5.0, 40.0, 0.0])
    twin = Twin(nominal, gauge, profile, initial_q=q)
    mujoco.mj_step(twin.model, twin.data, nstep=4000)
    tr, _ = twin_tracker(nominal, gauge, profile)
    m = tr.measure(q)
    assert np.max(np.abs(twin.data.qvel[:6])) < 1e-9
    assert np.max(np.abs(twin.link_angles() - m.link_q[0])) < 1e-12
    assert np.max(np.abs(m.link_q[0] - q)) > 1e-5  # it did sag


def test_contacts_are_off_in_the_trackers_copy_only() -> None:
    """Any workspace pose can be measured, through the fixture or not: contacts are
    disabled in the tracker's copy of the model, not in the twin's."""
    tr, _ = _tracker("default")
    assert tr.model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    twin = Twin(load_robot(ROBOT), load_gauge(GAUGE), load_profile(
        "configs/twins/default.yaml"))
    assert not twin.model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
