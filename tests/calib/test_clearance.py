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
