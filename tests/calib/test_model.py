"""Issue 13: the model as a function (prediction) and its inverse (compensation)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.compliance import gravity_torque, robot_link_angles
from calib.ik import pose_error
from calib.kinematics import flange, geometric_jacobian, stylus, tool_vector
from calib.model import (
    compensate,
    compensate_joints,
    compensate_poses,
    encoder_angles,
    into_limits,
    predict,
    quaternions,
    rotations,
    solve_pose,
    tool_frames,
)
from calib.robot import Robot, load_robot
from calib.synthetic import perturb_robot
from tests.conftest import ROBOT


def _compliant(robot: Robot) -> Robot:
    assert robot.mass is not None and robot.compliance is not None
    c = np.array([0.05, 0.05, 0.1, 0.5, 0.5, 1.0]) * 1e-6
    return replace(robot, compliance=replace(robot.compliance, c=c))


def _poses(n: int, seed: int) -> np.ndarray:
    lim = load_robot(ROBOT).joint_limits
    return np.random.default_rng(seed).uniform(0.6 * lim[:, 0], 0.6 * lim[:, 1], (n, 6))


def test_prediction_is_the_stylus_at_the_link_angles() -> None:
    """A rigid model predicts its D-H stylus; a compliant one the stylus at the sagged
    link angles (up to 0.1-0.5 mm away here), readings included."""
    robot = _compliant(load_robot(ROBOT))
    q, r = _poses(50, 1), np.linspace(0.0, 0.008, 50)
    rigid = replace(robot, compliance=None)
    assert np.allclose(predict(rigid, q, r).ball, stylus(rigid.kin_vector(), q, r), atol=1e-12)
    sagged = stylus(robot.kin_vector(), robot_link_angles(robot, q), r)
    assert np.allclose(predict(robot, q, r).ball, sagged, atol=1e-12)
    assert np.max(np.linalg.norm(sagged - stylus(robot.kin_vector(), q, r), axis=1)) > 1e-4


def test_encoder_angles_invert_the_sag() -> None:
    """The static equilibrium q_l = q + c tau(q_l) inverted exactly (not its first-order
    form q_l = q + c tau(q), which is off by the second-order term): with the arm 100x
    softer than here, so that term is large, the round trip holds to 1e-14 rad
    (measured 2e-16; the first-order inverse misses by 1.2e-4 rad)."""
    robot = _compliant(load_robot(ROBOT))
    assert robot.compliance is not None
    soft = replace(robot, compliance=replace(robot.compliance, c=robot.compliance.c * 100))
    q = _poses(100, 2)
    for r in (robot, soft):
        back = robot_link_angles(r, encoder_angles(r, q), iterations=8)
        assert np.max(np.abs(back - q)) < 1e-14
    # the inverse of the first-order form (q = q_l - c tau(q), solved by fixed point)
    # misses the equilibrium by the second-order term: the test can tell them apart
    assert soft.mass is not None and soft.compliance is not None
    old = q.copy()
    for _ in range(8):
        old = q - soft.compliance.c * gravity_torque(soft.kin_vector(), old, soft.mass)
    assert np.max(np.abs(robot_link_angles(soft, old, iterations=8) - q)) > 1e-9


def test_compensated_targets_put_the_calibrated_tool_where_the_nominal_meant() -> None:
    """A 'calibrated' arm 2-4 mm off the nominal: compensated joints put its tool frame at
    the nominal frame to 1 um and 1 urad (compliance included), not the nominal joints."""
    nominal = load_robot(ROBOT)
    cal = _compliant(perturb_robot(nominal, np.random.default_rng(3)))
    q = _poses(300, 4)
    comp = compensate_joints(cal, nominal, q)
    want, got = tool_frames(nominal, q), tool_frames(cal, comp.q)
    ok = comp.ok
    assert ok.mean() > 0.97
    assert np.max(np.linalg.norm(got[ok, :3, 3] - want[ok, :3, 3], axis=1)) < 1e-6
    assert np.max(comp.rotation_residual[ok]) < 1e-6
    before = np.linalg.norm(tool_frames(cal, q)[:, :3, 3] - want[:, :3, 3], axis=1)
    assert np.median(before) > 1e-3
    # a row flagged as not reached really misses
    miss = ~comp.reached
    assert np.all(comp.position_residual[miss] + comp.rotation_residual[miss] > 1e-6)


def test_a_tool_centre_point_is_the_same_point_on_both_models() -> None:
    nominal = load_robot(ROBOT)
    cal = perturb_robot(nominal, np.random.default_rng(5))
    q, tcp = _poses(20, 6), np.array([0.01, -0.02, 0.15])
    comp = compensate_joints(cal, nominal, q, tcp=tcp)
    ok = comp.ok
    assert ok.sum() >= 18
    t = tool_frames(cal, comp.q, tcp)
    assert np.allclose(t[ok, :3, 3], tool_frames(nominal, q, tcp)[ok, :3, 3], atol=1e-6)
    # the TCP really is 0.15 m out along the flange z, not the stylus ball
    f = predict(cal, comp.q).flange
    assert np.allclose(t[:, :3, 3] - f[:, :3, 3], f[:, :3, :3] @ tcp, atol=1e-12)


def test_a_pose_solves_to_the_same_joints_whatever_else_the_file_holds() -> None:
    """compensate_poses answers a tool pose by itself: alone, among others, or at another
    row it gets the same joint configuration (the IK seeds are not drawn per row, so the
    arm configuration does not hang on the file's length or order)."""
    nominal = load_robot(ROBOT)
    cal = perturb_robot(nominal, np.random.default_rng(3))
    q = _poses(6, 5)
    frames = tool_frames(nominal, q)
    all_rows = compensate_poses(cal, nominal, frames)
    reordered = compensate_poses(cal, nominal, frames[::-1])
    assert all_rows.ok.all() and reordered.ok.all()
    for k in range(len(q)):
        alone = compensate_poses(cal, nominal, frames[k:k + 1])
        assert np.allclose(alone.q[0], all_rows.q[k], atol=1e-9), k
        assert np.allclose(reordered.q[len(q) - 1 - k], all_rows.q[k], atol=1e-9), k


def _tool(robot: Robot, q: np.ndarray, tcp: np.ndarray | None) -> np.ndarray:
    """Tool frames (N, 4, 4) by hand: the flange at the sagged link angles, moved by tcp
    (None: the model's stylus ball at reading 0, from :func:`calib.kinematics.tool_vector`)."""
    kin = robot.kin_vector()
    f = flange(kin, robot_link_angles(robot, q))
    f[:, :3, 3] += f[:, :3, :3] @ (tool_vector(kin, np.zeros(1))[0] if tcp is None else tcp)
    return f


def test_a_rigid_model_with_masses_has_encoder_angles_equal_to_link_angles() -> None:
    """Masses but no compliance: nothing sags, the encoder angles are the link angles."""
    robot = replace(load_robot(ROBOT), compliance=None)
    assert robot.mass is not None
    q = _poses(10, 7)
    assert np.array_equal(encoder_angles(robot, q), q)


def test_solve_pose_converges_in_a_few_steps_and_stops() -> None:
    """From seeds 0.01 rad off, the LM solve reaches the flange targets to 1e-12 (the
    pose error by hand) within 8 iterations, where a damping that starts large (1)
    has not; integer seeds are seeds like any other."""
    robot = replace(load_robot(ROBOT), compliance=None)
    kin = robot.kin_vector()
    q = _poses(40, 8)
    target = flange(kin, q)
    seeds = q + np.random.default_rng(9).uniform(-0.01, 0.01, q.shape)
    got = solve_pose(kin, target, seeds, iterations=8)
    assert np.max(np.abs(pose_error(target, flange(kin, got)))) < 1e-12
    assert np.allclose(got, q, atol=1e-9)
    # the same from whole-radian seeds given as integers
    q_int = np.array([[0, -1, 1, 0, 1, 0], [1, 0, 1, 1, -1, 2]])
    got = solve_pose(kin, flange(kin, q_int + 0.05), q_int)
    assert np.allclose(got, q_int + 0.05, atol=1e-9)


def test_solve_pose_near_the_wrist_singularity() -> None:
    """theta5 + q5 = 1e-4 rad (axes 4 and 6 within 0.006 deg of each other: joint 5's
    D-H offset is 90 deg, so that is q5 = -90 deg + 1e-4 rad): the damped solve still
    converges to the target pose from a seed 0.01 rad off, not stalls."""
    robot = replace(load_robot(ROBOT), compliance=None)
    kin = robot.kin_vector()
    q5 = 1e-4 - float(robot.dh[4, 0])
    q = np.array([[0.1, -0.4, 0.6, 0.3, q5, -0.2]])
    _, jac = geometric_jacobian(kin, q)
    assert np.linalg.svd(jac, compute_uv=False)[0, -1] < 1e-3   # singular indeed
    target = flange(kin, q)
    got = solve_pose(kin, target, q + 0.01)
    assert np.max(np.abs(pose_error(target, flange(kin, got)))) < 1e-10


def test_the_residuals_of_an_unreachable_target_by_hand() -> None:
    """Targets 4 m out (out of reach): not reached; the position residual is the distance of
    the solved tool point, the rotation residual scipy's angle between the rotations,
    for the stylus ball and for a tool centre point at the wrist centre (0, 0, -d6)."""
    robot = load_robot(ROBOT)
    q = _poses(6, 10)
    wrist = np.array([0.0, 0.0, -robot.dh[5, 1]])
    for tcp in (None, wrist):
        target = _tool(robot, q, tcp)
        target[:, :3, :3] = Rotation.from_rotvec(
            np.random.default_rng(11).normal(0, 0.2, (6, 3))).as_matrix() @ target[:, :3, :3]
        target[:, :3, 3] = [4.0, 0.5, 1.0] + 0.1 * q[:, :3]
        c = compensate(robot, target, q, tcp)
        got = _tool(robot, c.q, tcp)
        pos = np.linalg.norm(got[:, :3, 3] - target[:, :3, 3], axis=1)
        rot = (Rotation.from_matrix(got[:, :3, :3]).inv()
               * Rotation.from_matrix(target[:, :3, :3])).magnitude()
        assert np.allclose(c.position_residual, pos, rtol=1e-9)
        assert np.allclose(c.rotation_residual, rot, rtol=1e-6, atol=1e-12)
        assert np.all(pos > 0.5) and not np.any(c.reached)


def test_integer_targets_are_targets() -> None:
    """A target frame of whole metres (an integer array) is compensated as the same
    frame in floats would be: the stylus reaches it."""
    robot = replace(load_robot(ROBOT), compliance=None)
    q = np.array([[0.0, -0.5, 0.5, 0.0, -1.0, 0.0]])
    target = np.array([[[-1, 0, 0, 1], [0, 1, 0, 0], [0, 0, -1, 1], [0, 0, 0, 1]]])
    c = compensate(robot, target, q)
    tip = stylus(robot.kin_vector(), c.q, np.zeros(1))
    assert bool(c.reached[0]) and np.allclose(tip, [[1.0, 0.0, 1.0]], atol=1e-6)


def test_into_limits_by_hand() -> None:
    """Joint 3 (limits -90..220 deg) at 3.5 rad wraps to 3.5 - 2 pi (outside) and is
    moved back by a turn; joint 6 (+-360 deg) at 4 rad wraps to 4 - 2 pi (inside) and
    stays; joint 1 (+-170 deg) at 3.1 rad is outside either way and stays wrapped; -4
    rad on joint 3 wraps to 2 pi - 4 (inside)."""
    robot = load_robot(ROBOT)
    q = np.array([[3.1, 0.0, 3.5, 0.0, 0.0, 4.0], [0.0, 0.0, -4.0, 7.0, 0.0, -4.0]])
    want = np.array([[3.1, 0.0, 3.5, 0.0, 0.0, 4.0 - 2 * np.pi],
                     [0.0, 0.0, 2 * np.pi - 4.0, 7.0 - 2 * np.pi, 0.0, 2 * np.pi - 4.0]])
    assert np.allclose(into_limits(robot, q), want, atol=1e-12)


def test_compensate_poses_reaches_cartesian_targets_from_scratch() -> None:
    """Cartesian tool targets the calibrated model can reach (its tool frames at random
    joints, one with a straight wrist): solved from scratch to 1 um and 1 urad, inside
    the joint limits, the tool frame checked by hand; a target 4 m out is reported not
    reached with its true residual."""
    nominal = load_robot(ROBOT)
    cal = _compliant(perturb_robot(nominal, np.random.default_rng(12)))
    tcp = np.array([0.0, 0.01, 0.12])
    q = _poses(8, 13)
    q[3, 4] = 0.0                                  # the wrist singularity
    target = _tool(cal, q, tcp)
    far = target[:1].copy()
    far[0, :3, 3] = [4.0, 0.5, 1.0]
    c = compensate_poses(cal, nominal, np.concatenate([target, far]), tcp=tcp, seed=1)
    got = _tool(cal, c.q, tcp)
    assert np.all(c.ok[:8]) and not c.reached[8]
    assert np.max(np.linalg.norm(got[:8, :3, 3] - target[:, :3, 3], axis=1)) < 1e-6
    rot = (Rotation.from_matrix(got[:8, :3, :3]).inv()
           * Rotation.from_matrix(target[:, :3, :3])).magnitude()
    assert np.max(rot) < 1e-6
    lim = cal.joint_limits
    assert np.all((c.q[:8] >= lim[:, 0]) & (c.q[:8] <= lim[:, 1]))
    assert c.position_residual[8] == pytest.approx(
        np.linalg.norm(got[8, :3, 3] - far[0, :3, 3]), rel=1e-9)
    assert np.allclose(c.position_residual[:8], np.linalg.norm(
        got[:8, :3, 3] - target[:, :3, 3], axis=1), atol=1e-12)


def test_quaternions_by_hand() -> None:
    """A turn of a about z is (cos a/2, 0, 0, sin a/2), scalar first; a turn of 3/2 pi
    comes out with w >= 0 (its negative); one (3, 3) matrix gives (1, 4); rotations()
    inverts it."""
    a = np.array([0.3, 1.5 * np.pi])
    c, s = np.cos(a), np.sin(a)
    rz = np.zeros((2, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    want = np.column_stack([np.cos(a / 2), 0 * a, 0 * a, np.sin(a / 2)])
    want[1] *= -1.0                                # w = cos(3/4 pi) < 0: flipped
    assert np.allclose(quaternions(rz), want, atol=1e-15)
    assert quaternions(rz[0]).shape == (1, 4)
    assert np.allclose(rotations(want), rz, atol=1e-15)
    assert np.allclose(rotations(np.array([1.0, 0.0, 0.0, 0.0])), np.eye(3)[None])


def test_solve_pose_converges_near_singularities_from_seeds_far_off() -> None:
    """2000 poses, half of them within 0.02 rad of the wrist singularity, seeded 0.2 rad
    off in every joint: all but at most 2 reach their flange targets to 1e-9 (measured:
    1; a damping that shrinks on a failed step, or a damped matrix J^T J - lambda I,
    leaves 50-100 unconverged, one reset to 10 on failure 6)."""
    robot = replace(load_robot(ROBOT), compliance=None)
    kin = robot.kin_vector()
    rng = np.random.default_rng(0)
    lim = robot.joint_limits
    q = rng.uniform(0.8 * lim[:, 0], 0.8 * lim[:, 1], (2000, 6))
    q[:1000, 4] = rng.uniform(-0.02, 0.02, 1000)
    target = flange(kin, q)
    got = solve_pose(kin, target, q + rng.uniform(-0.2, 0.2, q.shape))
    err = np.max(np.abs(pose_error(target, flange(kin, got))), axis=1)
    assert np.sum(err > 1e-9) <= 2


def test_into_limits_turns_either_way_and_keeps_the_limits_themselves() -> None:
    """Limits -4..1 rad: 2.5 is moved down a turn (to 2.5 - 2 pi = -3.78); a joint
    exactly at a limit is inside and stays, however a turn would move it; a turn that
    lands exactly on a limit is taken."""
    robot = load_robot(ROBOT)
    wrap = float((-1.0 + np.pi) % (2 * np.pi) - np.pi)      # -1 after the wrap
    up = wrap + 2 * np.pi
    lims = np.array([[-4.0, 1.0], [wrap, up + 0.1], [wrap - 0.2, wrap], [up - 0.1, up + 1.0],
                     [wrap - 3.0, wrap - 2 * np.pi + 1e-12], [-3.0, up]])
    r = replace(robot, joint_limits=lims)
    q = np.array([[2.5, wrap, wrap, wrap, wrap, wrap]])
    want = np.array([[2.5 - 2 * np.pi, wrap, wrap, up, wrap, wrap]])
    assert np.allclose(into_limits(r, q), want, atol=1e-12)
    lims[5] = [up, up + 1.0]                                 # lands exactly on lo
    assert into_limits(replace(robot, joint_limits=lims), q)[0, 5] == up
    lims[5] = [wrap - 3.0 - 2 * np.pi, wrap - 2 * np.pi]     # exactly on hi, going down
    q5 = np.array([[2.5, wrap, wrap, wrap, wrap, wrap]])
    assert into_limits(replace(robot, joint_limits=lims), q5)[0, 5] == wrap - 2 * np.pi


def test_compensate_poses_one_target_the_stylus_and_the_same_seed() -> None:
    """One reachable target, the stylus ball as the tool centre point: solved, its
    rotation residual scipy's angle; the same seed gives the same joints."""
    nominal = load_robot(ROBOT)
    cal = perturb_robot(nominal, np.random.default_rng(14))
    q = _poses(1, 15)
    target = _tool(cal, q, None)
    c = compensate_poses(cal, nominal, target, seed=3)
    assert c.ok.tolist() == [True]
    got = _tool(cal, c.q, None)
    assert np.linalg.norm(got[0, :3, 3] - target[0, :3, 3]) < 1e-6
    rot = (Rotation.from_matrix(got[:, :3, :3]).inv()
           * Rotation.from_matrix(target[:, :3, :3])).magnitude()
    assert c.rotation_residual.dtype == np.float64
    assert np.allclose(c.rotation_residual, rot, atol=1e-12)
    again = compensate_poses(cal, nominal, _tool(cal, _poses(3, 16), None), seed=3)
    assert np.array_equal(again.q, compensate_poses(cal, nominal, _tool(
        cal, _poses(3, 16), None), seed=3).q)


def test_an_unreachable_cartesian_target_gets_the_nearest_answer_found() -> None:
    """A target 4 m out: not reached; the answer kept is the least position residual
    over the seed sets, no worse than the best of 5000 random joint configurations
    (a search independent of the solver)."""
    nominal = load_robot(ROBOT)
    target = np.eye(4)[None].copy()
    target[0, :3, 3] = [4.0, 0.5, 1.0]
    target[0, :3, :3] = Rotation.from_rotvec([0.0, 2.0, 0.0]).as_matrix()
    c = compensate_poses(nominal, nominal, target)
    lim = nominal.joint_limits
    q = np.random.default_rng(17).uniform(lim[:, 0], lim[:, 1], (5000, 6))
    best = np.min(np.linalg.norm(_tool(nominal, q, None)[:, :3, 3] - target[0, :3, 3],
                                 axis=1))
    assert not c.reached[0]
    assert c.position_residual[0] <= best + 1e-3
    got = _tool(nominal, c.q, None)
    assert c.position_residual[0] == pytest.approx(
        np.linalg.norm(got[0, :3, 3] - target[0, :3, 3]), rel=1e-9)
