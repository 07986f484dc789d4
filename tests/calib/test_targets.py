"""Touch targets (calib.targets) and the test-data generator's errors (calib.synthetic):
a target puts the ball where it says, a target that cannot be planned is a TargetError,
and the generator neither treats a missing true reading as exact nor leaves ``synth``
with a traceback (issue 11 items 1 and 10)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calib.errors import DialcalError
from calib.ik import solve_touch_ik
from calib.kinematics import I_TOOL, flange, stylus
from calib.robot import Robot
from calib.synthetic import make_truth, plan_touches, true_readings
from calib.targets import TargetError, draw_touch_targets, ik_seeds, touch_targets
from rig.cli import main
from tests.conftest import GAUGES, ROBOT, gauge


def test_a_touch_target_puts_the_ball_on_the_face_at_its_tilt(jr680: Robot) -> None:
    """Solved by IK and read back by forward kinematics (calib.kinematics.stylus, not
    the target's own arithmetic): the ball centre is one radius outside the face at
    the asked-for point, and the tool axis makes the asked-for tilt and azimuth with the
    inward normal, to IK's tolerance (1e-9 of pose error)."""
    g = gauge("plate_block_angles")
    face = g.faces[g.index("plate")]
    su, sv = np.array([0.03, -0.05, 0.0]), np.array([0.02, 0.04, -0.03])
    tilt, azimuth = np.radians([0.0, 20.0, 38.0]), np.radians([0.0, 75.0, -120.0])
    spin, reading = np.radians([10.0, -60.0, 150.0]), np.array([0.003, 0.005, 0.008])
    target = touch_targets(jr680, face, su, sv, tilt, azimuth, spin, reading)
    q, ok = solve_touch_ik(jr680, target, ik_seeds(jr680, np.random.default_rng(0), (12, 3)))
    assert ok.all()
    kin = jr680.kin_vector()
    ball = face.point + su[:, None] * face.u + sv[:, None] * face.v \
        + jr680.tool.ball_radius * face.normal
    np.testing.assert_allclose(stylus(kin, q, reading), ball, atol=1e-8)
    z = flange(kin, q)[:, :3, 2]
    np.testing.assert_allclose(np.arccos(np.clip(-z @ face.normal, -1, 1)), tilt, atol=1e-7)
    lateral = -z - (-z @ face.normal)[:, None] * face.normal
    got = np.arctan2(lateral @ face.v, lateral @ face.u)
    np.testing.assert_allclose(got[1:], azimuth[1:], atol=1e-6)


@pytest.mark.parametrize(("face_id", "m", "tilt_deg", "preload", "says"), [
    ("no_such_face", 5, 40.0, (0.003, 0.008),
     "no face 'no_such_face' in gauge plate_block_angles (faces: plate, "),
    ("plate", 5, 90.0, (0.003, 0.008), "expected tilt_max in [0, 90) deg, got 90 deg"),
    ("plate", 5, 40.0, (0.008, 0.003),
     "expected a preload window 0 <= low <= high, got 8-3 mm"),
    ("plate", -1, 40.0, (0.003, 0.008), "expected m >= 0"),
])
def test_a_target_that_cannot_be_planned_is_a_target_error(
        jr680: Robot, face_id: str, m: int, tilt_deg: float, preload: tuple[float, float],
        says: str) -> None:
    """Before calib.targets an unknown face was a bare KeyError, a swapped window or a
    negative count a numpy ValueError from inside the draw, and a tilt of 90 deg or
    more was accepted (its stylus line lies in or beyond the face's plane)."""
    with pytest.raises(TargetError) as err:
        draw_touch_targets(jr680, gauge("plate_block_angles"), face_id, m,
                           np.random.default_rng(0), float(np.radians(tilt_deg)), preload)
    assert says in str(err.value)
    assert isinstance(err.value, DialcalError)


def test_a_target_tilted_into_the_face_plane_is_a_target_error(jr680: Robot) -> None:
    g = gauge("plate_block_angles")
    one = np.zeros(1)
    with pytest.raises(TargetError, match="touch target 0 on face plate: expected a tilt"):
        touch_targets(jr680, g.faces[0], one, one, np.radians([90.0]), one, one, one)


def test_the_generator_refuses_a_truth_without_a_true_reading(jr680: Robot) -> None:
    """Issue 11 item 10: the truth correction mapped a NaN true reading to 0 ("already
    at its planned reading") and returned the touch. A truth whose indicator gain is -1
    (no reading at any pose: the stylus line never meets the face in the reading's
    scale) must raise, naming the face, not return touches nobody can read."""
    g = gauge("plate_block_angles")
    truth = make_truth(jr680, g, np.random.default_rng(2))
    kin = truth.robot.kin_vector()
    kin[I_TOOL + 3] = -1.0
    dead = replace(truth, robot=truth.robot.with_kin_vector(kin))
    assert np.isnan(true_readings(dead, np.array(["plate"]), np.zeros((1, 6)))).all()
    with pytest.raises(TargetError, match="face plate: the TRUE stylus line of planned "
                                          "touch 0 is parallel to the face"):
        plan_touches(jr680, g, "plate", 3, np.random.default_rng(3), truth=dead)
    # the same truth with a live indicator plans touches at their planned readings
    q = plan_touches(jr680, g, "plate", 3, np.random.default_rng(3), truth=truth)
    assert q.shape == (3, 6)


def test_true_readings_of_no_touches_are_none(jr680: Robot) -> None:
    """An empty batch (a face no pose reaches) is an empty answer, not a broadcast
    error from inside numpy."""
    truth = make_truth(jr680, gauge("single_face"), np.random.default_rng(0))
    assert true_readings(truth, np.array([], dtype=str), np.zeros((0, 6))).shape == (0,)


def test_synth_on_an_unreachable_face_is_one_line_and_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A gauge face 6 m away: ``synth`` ended in a numpy ValueError traceback (and
    would have ended in a bare RuntimeError). Now one line names the face and the
    count, the status is 2, and nothing is written."""
    far = (GAUGES / "single_face.yaml").read_text().replace("[1400, 0, 500]",
                                                             "[6000, 0, 500]")
    assert "[6000, 0, 500]" in far
    (tmp_path / "far.yaml").write_text(far)
    out = tmp_path / "out"
    rc = main(["synth", "--robot", str(ROBOT), "--gauge", str(tmp_path / "far.yaml"),
               "--out", str(out), "--n-train", "8", "--n-test", "2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "face top: only 0 of 10 touches reachable" in err[0], err
    assert not out.exists()
