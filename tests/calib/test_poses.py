"""Pose helpers (calib.poses) by hand: stand-off and lift moves of the flange, which rows
the IK reaches, and the accuracy workspace's poses in a box (the mutation run of
benchmarks/mutation.py found these checked only through the planner and the sessions)."""

from __future__ import annotations

import numpy as np
import pytest

from calib.clearance import clearance, fixture_boxes
from calib.ik import IKError
from calib.kinematics import flange, stylus
from calib.poses import (
    AccuracyWorkspace,
    lift,
    moved,
    poses_in_box,
    standoff,
    standoff_shift,
    workspace_poses,
)
from calib.robot import Robot
from tests.conftest import gauge

Q = np.radians([[10.0, 20.0, 30.0, 40.0, -50.0, 60.0],
                [-30.0, 5.0, 45.0, -20.0, 60.0, -10.0]])


def _frames(robot: Robot, q: np.ndarray) -> np.ndarray:
    return flange(robot.kin_vector(), q)


def test_a_stand_off_moves_the_flange_back_along_its_own_axis(jr680: Robot) -> None:
    """Each row's flange goes back ``distance`` (one per row) along its own z axis, away
    from what it points at, at the same orientation (to the IK's 1e-9)."""
    d = np.array([0.010, 0.025])
    before, after = _frames(jr680, Q), _frames(jr680, standoff(jr680, Q, d))
    back = before[:, :3, 3] - after[:, :3, 3]
    assert np.allclose(back, d[:, None] * before[:, :3, 2], atol=1e-9)
    assert np.allclose(after[:, :3, :3], before[:, :3, :3], atol=1e-9)
    assert np.allclose(standoff_shift(jr680, Q, 0.01), -0.01 * before[:, :3, 2])
    # a scalar distance is every row's
    same = _frames(jr680, standoff(jr680, Q, 0.02))
    assert np.allclose(before[:, :3, 3] - same[:, :3, 3], 0.02 * before[:, :3, 2], atol=1e-9)


def test_a_lift_moves_the_flange_along_the_face_normal(jr680: Robot) -> None:
    """The lift pose: the flange ``distance`` along the (unit) face normal, same
    orientation."""
    normal = np.array([0.0, 0.6, 0.8])
    before, after = _frames(jr680, Q), _frames(jr680, lift(jr680, Q, normal, 0.12))
    assert np.allclose(after[:, :3, 3] - before[:, :3, 3], 0.12 * normal, atol=1e-9)
    assert np.allclose(after[:, :3, :3], before[:, :3, :3], atol=1e-9)


def test_moved_says_which_rows_it_reached_and_the_others_raise(jr680: Robot) -> None:
    """A shift of 10 m is out of reach: :func:`moved` marks that row (and only it) not
    converged without raising; :func:`standoff` and :func:`lift` raise an IKError naming
    the pose."""
    q, ok = moved(jr680, Q, np.array([[0.0, 0.0, 0.05], [10.0, 0.0, 0.0]]))
    assert q.shape == (2, 6) and ok.tolist() == [True, False]
    assert np.allclose(_frames(jr680, q[:1])[0, :3, 3] - _frames(jr680, Q[:1])[0, :3, 3],
                       [0.0, 0.0, 0.05], atol=1e-9)
    with pytest.raises(IKError, match="stand-off pose not reachable"):
        standoff(jr680, Q, np.array([0.01, 10.0]))
    with pytest.raises(IKError, match="lift pose not reachable"):
        lift(jr680, Q, np.array([1.0, 0.0, 0.0]), 10.0)


def test_poses_in_a_box_lie_in_it_clear_of_the_fixture(jr680: Robot) -> None:
    """Every pose puts the stylus ball (reading 0) inside the box, the arm clear of the
    fixture by the clearance asked for, and the joints within the limits less the
    margin; the draw repeats for a seed and differs for another; a box out of reach is a
    ValueError saying so."""
    boxes = fixture_boxes(gauge("plate_block_angles"))
    lo, hi = np.array([0.8, -0.6, 0.8]), np.array([1.8, 0.6, 1.6])
    margin = np.radians(10.0)
    q = poses_in_box(jr680, lo, hi, 40, boxes, seed=3, fixture_clearance=0.1, margin=margin)
    assert q.shape == (40, 6)
    p = stylus(jr680.kin_vector(), q, np.zeros(40))
    assert np.all((p >= lo) & (p <= hi))
    assert np.all(clearance(jr680, q, boxes) >= 0.1)
    lim = jr680.joint_limits
    assert np.all(q >= lim[:, 0] + margin) and np.all(q <= lim[:, 1] - margin)
    again = poses_in_box(jr680, lo, hi, 40, boxes, seed=3, fixture_clearance=0.1,
                         margin=margin)
    assert np.array_equal(q, again)
    assert not np.array_equal(q, poses_in_box(jr680, lo, hi, 40, boxes, seed=4,
                                              fixture_clearance=0.1, margin=margin))
    with pytest.raises(ValueError, match="out of reach"):
        poses_in_box(jr680, np.array([5.0, 5.0, 5.0]), np.array([6.0, 6.0, 6.0]), 5, boxes,
                     max_draws=2000)


def test_workspace_poses_are_uniform_within_the_limits_less_the_margin(jr680: Robot) -> None:
    """The synthetic workspace: n poses inside the limits less the margin, spread over
    most of that range (a uniform draw), the same for a seed, another for another seed."""
    margin = np.radians(10.0)
    q = workspace_poses(jr680, 2000, seed=2, margin=margin)
    lim = jr680.joint_limits
    lo, hi = lim[:, 0] + margin, lim[:, 1] - margin
    assert q.shape == (2000, 6)
    assert np.all(q >= lo) and np.all(q <= hi)
    assert np.all(q.min(axis=0) < lo + 0.02 * (hi - lo))
    assert np.all(q.max(axis=0) > hi - 0.02 * (hi - lo))
    assert np.array_equal(q, workspace_poses(jr680, 2000, seed=2, margin=margin))
    assert not np.array_equal(q, workspace_poses(jr680, 2000, seed=3, margin=margin))
    assert np.array_equal(workspace_poses(jr680, 5), workspace_poses(jr680, 5, seed=0))


def test_an_accuracy_workspace_is_its_joints_or_its_box(jr680: Robot) -> None:
    """Given joints, the workspace is those poses; else ``n`` poses in its box from its
    seed and clearance (:func:`poses_in_box`); ``describe`` says which, in mm."""
    boxes = fixture_boxes(gauge("plate_block_angles"))
    given = AccuracyWorkspace(joints=Q)
    assert np.array_equal(given.poses(jr680, boxes), Q)
    assert given.describe() == "2 joint configurations (accuracy_workspace.joints_deg)"
    # a box down at the plate, so that the fixture and the clearance decide which poses
    box = AccuracyWorkspace(lo=np.array([1.0, -0.4, 0.45]), hi=np.array([1.8, 0.4, 0.9]),
                            n=12, seed=5, fixture_clearance=0.15)
    want = poses_in_box(jr680, box.lo, box.hi, 12, boxes, seed=5, fixture_clearance=0.15)
    got = box.poses(jr680, boxes)
    assert np.array_equal(got, want)
    assert not np.array_equal(got, poses_in_box(jr680, box.lo, box.hi, 12, [], seed=5))
    assert not np.array_equal(got, poses_in_box(jr680, box.lo, box.hi, 12, boxes, seed=5))
    assert box.describe() == ("12 random poses with the stylus in the box [1000, -400, 450]"
                              "..[1800, 400, 900] mm, >= 150 mm from the fixture (seed 5)")
