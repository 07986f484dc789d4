"""The arm's collision capsules do not depend on millimetre changes of the model: a
calibrated (or the twin's true, perturbed) JR680 has the nominal's capsules, in the
planner's geometry (:func:`calib.clearance.link_segments`) and in the twin's MuJoCo
model (:func:`sim.mjcf.build_mjcf`) alike (issue 13, found by ``dialcal compensate``:
the nominal wrist link has length 0, a perturbed one ~1-2 mm, which grew a 50 mm
capsule the nominal program was never checked against)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from calib.clearance import MIN_LINK_LENGTH_M, link_segments
from calib.gauge import load_gauge
from calib.kinematics import chain
from calib.robot import Robot, load_robot
from calib.synthetic import perturb_robot
from sim.mjcf import build_mjcf
from sim.profile import load_profile
from tests.conftest import GAUGES, ROBOT, ROOT


def _link_lengths(robot: Robot) -> np.ndarray:
    """Origin-to-origin lengths (6,) m of the links (they do not depend on q)."""
    o = chain(robot.kin_vector(), np.zeros((1, 6))).frames[0, :, :3, 3]
    return np.asarray(np.linalg.norm(np.diff(o, axis=0), axis=1))


def _mjcf_link_capsules(robot: Robot) -> list[str]:
    """The link geoms of the twin's MJCF for ``robot`` as the true robot."""
    gauge = load_gauge(GAUGES / "plate_block_angles.yaml")
    planes = {f.id: (f.normal, float(f.normal @ f.point)) for f in gauge.faces}
    profile = load_profile(ROOT / "configs" / "twins" / "default.yaml")
    return re.findall(r'geom name="(link\d)_geom"', build_mjcf(robot, gauge, planes, profile))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_perturbed_robot_has_the_nominal_capsules(seed: int) -> None:
    nominal = load_robot(ROBOT)
    true = perturb_robot(nominal, np.random.default_rng(seed))
    lengths = _link_lengths(true)
    # the case: the nominal wrist link is 0, the perturbed one a millimetre or so
    assert _link_lengths(nominal)[4] == 0.0 and 1e-6 < lengths[4] < MIN_LINK_LENGTH_M
    # every real link (nominal >= 200.6 mm, perturbed by mm) is far above the threshold
    assert np.all(np.delete(lengths, 4) > 15 * MIN_LINK_LENGTH_M)
    q = np.random.default_rng(seed).uniform(-1.0, 1.0, (3, 6))
    a_nom, _, r_nom = link_segments(nominal, q)
    a_true, _, r_true = link_segments(true, q)
    assert a_true.shape == a_nom.shape and len(r_nom) == 6   # 5 links + the indicator
    assert np.array_equal(r_true, r_nom)
    assert _mjcf_link_capsules(true) == _mjcf_link_capsules(nominal) == \
        ["link1", "link2", "link3", "link4", "link6"]


def test_a_transit_checks_the_ball_where_the_indicator_body_clears() -> None:
    """The indicator body's capsule ends 30 mm above the ball (the free plunger). A face
    5 mm above the ball centre, across the tool axis, is clear of the body by more than
    a transit's 15 mm; only ``tip=True`` sees the ball inside it. Without the tip a swing
    between lift poses drove the ball 11 mm into a raised plate's edge on the twin (a
    protective stop)."""
    from calib.clearance import Box, clearance, path_clearance
    from rig.program import TRAVEL_CLEARANCE

    robot = load_robot(ROBOT)
    q = np.radians([[0.0, 20.0, 30.0, 0.0, 40.0, 0.0]])
    frame = chain(robot.kin_vector(), q).frames[0, -1]
    axis = frame[:3, 2]
    ball = frame[:3, 3] + robot.tool.length * axis
    # a 100 mm cube whose face (normal -axis) lies 5 mm up the tool axis from the ball
    u = np.cross(axis, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    rot = np.stack([u, np.cross(-axis, u), -axis], axis=1)
    face = ball - 0.005 * axis
    box = Box("face", face + 0.05 * axis, rot, np.array([0.05, 0.05, 0.05]))
    body_only = float(clearance(robot, q, [box])[0])
    with_tip = float(clearance(robot, q, [box], tip=True)[0])
    assert body_only >= TRAVEL_CLEARANCE, body_only
    assert with_tip < 0.0, with_tip
    # along a move that ends there, too (a spin about the tool axis: the indicator stays)
    start = q + np.radians([[0.0, 0.0, 0.0, 0.0, 0.0, -60.0]])
    assert path_clearance(robot, start, q, [box])[0] >= TRAVEL_CLEARANCE
    assert path_clearance(robot, start, q, [box], tip=True)[0] < 0.0


def _offset_tool_robot() -> Robot:
    """The JR680 with its indicator 20 mm off the flange axis, so a sign slip in the
    offset or along the tool axis moves a capsule."""
    from dataclasses import replace

    robot = load_robot(ROBOT)
    return replace(robot, tool=replace(robot.tool, offset_x=0.02, offset_y=-0.01))


def test_the_capsules_are_where_the_arm_and_the_indicator_are() -> None:
    """Each link capsule covers the middle of its link (LINK_SPAN of the origin-to-origin
    segment), the indicator body runs from the flange, at the tool's offset, down the
    flange z axis to TOOL_TIP_CLEARANCE_M short of the ball, and with ``tip`` a last
    capsule of the ball's radius runs on to the ball centre, which is the model's own
    stylus at reading 0 (:func:`calib.kinematics.stylus`)."""
    from calib.clearance import LINK_RADIUS_M, LINK_SPAN, TOOL_RADIUS_M, TOOL_TIP_CLEARANCE_M
    from calib.kinematics import stylus

    robot = _offset_tool_robot()
    q = np.random.default_rng(3).uniform(-1.0, 1.0, (4, 6))
    frames = chain(robot.kin_vector(), q).frames
    o = frames[:, :, :3, 3]
    starts, ends, radii = link_segments(robot, q)
    keep = np.flatnonzero(_link_lengths(robot) >= MIN_LINK_LENGTH_M)
    seg = o[:, 1:] - o[:, :-1]
    assert np.allclose(starts[:, :-1], (o[:, :-1] + LINK_SPAN[0] * seg)[:, keep], atol=1e-12)
    assert np.allclose(ends[:, :-1], (o[:, :-1] + LINK_SPAN[1] * seg)[:, keep], atol=1e-12)
    assert np.array_equal(radii[:-1], np.asarray(LINK_RADIUS_M)[keep])
    ball = stylus(robot.kin_vector(), q, np.zeros(q.shape[0]))
    axis = frames[:, -1, :3, 2]
    root = frames[:, -1, :3, 3] + frames[:, -1, :3, :3] @ np.array([0.02, -0.01, 0.0])
    assert np.allclose(starts[:, -1], root, atol=1e-12)
    assert np.allclose(ends[:, -1], ball - TOOL_TIP_CLEARANCE_M * axis, atol=1e-12)
    assert radii[-1] == TOOL_RADIUS_M
    t_starts, t_ends, t_radii = link_segments(robot, q, tip=True)
    assert np.array_equal(t_starts[:, :-1], starts) and np.array_equal(t_ends[:, :-1], ends)
    assert np.allclose(t_starts[:, -1], ends[:, -1]) and np.allclose(t_ends[:, -1], ball)
    assert t_radii[-1] == robot.tool.ball_radius and np.array_equal(t_radii[:-1], radii)


def test_the_touched_face_is_skipped_for_the_indicator_only_down_to_tool_min() -> None:
    """``tool_skip`` lets the indicator (body, and with ``tip`` the ball too) into a box,
    the face being touched, and counts it (as -inf) only when its surface distance is
    below ``tool_min`` (a negative depth; else the box is +inf for it); the links always
    count, skipped box or not."""
    from calib.clearance import Box, clearance

    robot = _offset_tool_robot()
    q = np.radians([[0.0, 20.0, 30.0, 0.0, 40.0, 0.0]])
    frame = chain(robot.kin_vector(), q).frames[0, -1]
    axis = frame[:3, 2]
    root = frame[:3, 3] + frame[:3, :3] @ np.array([0.02, -0.01, 0.0])
    ball = root + robot.tool.length * axis
    u = np.cross(axis, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    rot = np.stack([u, np.cross(-axis, u), -axis], axis=1)

    def box_with_face_at(point: np.ndarray) -> Box:     # face across the axis at point
        return Box("face", point + 0.05 * axis, rot, np.array([0.05, 0.05, 0.05]))

    from calib.clearance import clearance_matrix

    def links_only(box: Box) -> float:
        return float(clearance_matrix(robot, q, [box], tip=True)[0, :-2].min())

    touched = box_with_face_at(ball - 0.005 * axis)     # the ball (1 mm radius) 5 mm in
    skip = np.array([[True]])
    arm = links_only(touched)
    assert 0.0 < arm < np.inf
    assert clearance(robot, q, [touched], tip=True)[0] == pytest.approx(-0.001)
    assert clearance(robot, q, [touched])[0] > 0.0        # the body 25 mm off
    assert clearance(robot, q, [touched], tip=True, tool_skip=skip,
                     tool_min=-0.002)[0] == pytest.approx(arm)
    assert clearance(robot, q, [touched], tip=True, tool_skip=skip,
                     tool_min=-0.0005)[0] == -np.inf
    # the indicator body (6 mm radius) 10 mm inside
    deep = box_with_face_at(ball - 0.04 * axis)
    assert clearance(robot, q, [deep])[0] == pytest.approx(-0.006)
    assert clearance(robot, q, [deep], tool_skip=skip,
                     tool_min=-0.01)[0] == pytest.approx(links_only(deep))
    assert clearance(robot, q, [deep], tool_skip=skip, tool_min=-0.001)[0] == -np.inf
    # a link inside a skipped box still counts
    wrist = chain(robot.kin_vector(), q).frames[0, 4, :3, 3]
    around = Box("face", wrist, np.eye(3), np.array([0.3, 0.3, 0.3]))
    assert clearance(robot, q, [around], tool_skip=skip)[0] < 0.0
    assert clearance(robot, q, [around], tool_skip=skip, tip=True)[0] < 0.0
