"""Arm configurations (calib/configuration.py) and the choice of one for a Cartesian
target (calib.model.compensate_poses, ``near`` and ``require``)."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from calib.configuration import configuration, describe, matches, parse_configuration
from calib.errors import DataError
from calib.ik import wrist_flip
from calib.kinematics import chain
from calib.model import compensate_poses, tool_frames
from calib.robot import Robot, load_robot
from calib.synthetic import perturb_robot
from tests.conftest import ROBOT

ALL = [np.array(c) for c in itertools.product([1, -1], [1, -1], [1, -1])]


@pytest.fixture(scope="module")
def robots() -> tuple[Robot, Robot]:
    nominal = load_robot(ROBOT)
    cal = perturb_robot(nominal, np.random.default_rng(4), sigma_length=1e-3,
                        sigma_angle=float(np.radians(0.1)))
    return nominal, cal


def _random_q(robot: Robot, n: int, seed: int) -> np.ndarray:
    lo, hi = robot.joint_limits[:, 0] + 0.2, robot.joint_limits[:, 1] - 0.2
    return np.random.default_rng(seed).uniform(lo, hi, (n, 6))


def test_the_flags_are_the_jr680s_shoulder_elbow_and_wrist() -> None:
    """On the JR680: front when q1 points at the wrist centre (not away from it); elbow up
    between the stretched arm (q3 = atan2(-a3, d4) - 90 deg = -78.69 deg: a3 -206.14 mm,
    d4 1030.38 mm) and the folded one half a turn on; noflip for |q5| < 90 deg (joint 5's
    D-H offset is 90 deg). The zero pose is front up noflip."""
    robot = load_robot(ROBOT)
    q = _random_q(robot, 400, 1)
    flags = configuration(robot, q)
    wc = chain(robot.kin_vector(), q).frames[:, 4, :3, 3]
    towards = np.cos(q[:, 0] - np.arctan2(wc[:, 1], wc[:, 0])) > 0
    assert np.array_equal(flags[:, 0] == 1, towards)
    stretched = np.degrees(np.arctan2(206.14449, 1030.37534)) - 90.0
    assert stretched == pytest.approx(-78.686, abs=1e-3)
    rel = (np.degrees(q[:, 2]) - stretched) % 360.0
    assert np.array_equal(flags[:, 1] == 1, rel < 180.0)
    assert np.array_equal(flags[:, 2] == 1, np.abs(q[:, 4]) < np.pi / 2)
    assert describe(configuration(robot, np.zeros((1, 6)))) == ["front up noflip"]
    assert set(np.unique(flags)) == {-1, 1}
    assert {tuple(f) for f in flags} == {tuple(c) for c in ALL}   # all eight occur


def test_a_wrist_flip_changes_the_wrist_flag_only_and_not_the_pose() -> None:
    robot = load_robot(ROBOT)
    q = _random_q(robot, 50, 2)
    theta5 = float(robot.dh[4, 0])
    flipped = wrist_flip(q, theta5)
    a, b = configuration(robot, q), configuration(robot, flipped)
    assert np.array_equal(a[:, :2], b[:, :2]) and np.array_equal(a[:, 2], -b[:, 2])
    assert np.allclose(tool_frames(robot, q), tool_frames(robot, flipped), atol=1e-9)


def test_configuration_words_are_parsed_and_bad_ones_named() -> None:
    assert list(parse_configuration("front,up,noflip")) == [1, 1, 1]
    assert list(parse_configuration("Flip back")) == [-1, 0, -1]
    assert list(parse_configuration("down")) == [0, -1, 0]
    assert describe(parse_configuration("Flip back")) == ["back flip"]   # 0: no word
    assert matches(np.array([[1, -1, 1], [1, 1, 1]]), np.array([0, -1, 0])).tolist() == [
        True, False]
    for text, what in (("front,sideways", "'sideways' is not a configuration word"),
                       ("up,down", "the elbow is given twice"), (" , ", "empty")):
        with pytest.raises(DataError, match=what) as err:
            parse_configuration(text, where="--configuration")
        assert str(err.value).startswith("--configuration: ")
        if "twice" not in what:
            assert str(err.value).endswith("front/back, up/down, noflip/flip")


def test_each_of_the_eight_configurations_of_a_pose_is_found_on_demand(
        robots: tuple[Robot, Robot]) -> None:
    """One tool pose, every configuration required in turn (the joint limits widened so
    that all eight are allowed): each answer reaches the pose on the calibrated model to
    1 um, is in the configuration asked for, and the eight are eight different arms."""
    nominal, cal = robots
    wide = np.array([[-np.pi, np.pi]] * 6) * 2
    nominal, cal = replace(nominal, joint_limits=wide), replace(cal, joint_limits=wide)
    target = tool_frames(nominal, np.radians([[30.0, -20.0, 40.0, 30.0, -40.0, 20.0]]))
    answers = []
    for want in ALL:
        c = compensate_poses(cal, nominal, target, require=want)
        assert c.ok[0] and c.in_configuration is not None and c.in_configuration[0]
        assert np.array_equal(configuration(cal, c.q)[0], want)
        got = tool_frames(cal, c.q)
        assert np.linalg.norm(got[0, :3, 3] - target[0, :3, 3]) < 1e-6
        answers.append(c.q[0])
    q = np.array(answers)
    gap = np.abs(q[:, None] - q[None]).max(axis=2) + np.eye(8) * 10
    assert gap.min() > np.radians(5)


def test_by_default_a_pose_gets_the_zero_poses_configuration_where_it_has_one(
        robots: tuple[Robot, Robot]) -> None:
    """Random poses of the nominal arm (10 deg inside its limits): with no ``require``
    every pose that can be solved front up noflip inside the limits is (the answer on
    demand is ok), and the rest get another; a back-shoulder ``near`` turns the
    preference around. A few poses near a singularity are not ok on the calibrated
    model in any configuration (3 of 120 here: rows 22 and 56 reached only outside the
    limits, row 108 not to 1 um)."""
    nominal, cal = robots
    target = tool_frames(nominal, _random_q(nominal, 120, 3))
    default = compensate_poses(cal, nominal, target)
    assert default.in_configuration is None and default.ok.sum() >= 117
    got = configuration(cal, default.q)
    on_demand = compensate_poses(cal, nominal, target, require=np.array([1, 1, 1]))
    preferred = matches(got, np.array([1, 1, 1])) & default.ok
    assert preferred.sum() >= 0.8 * len(target)
    assert np.array_equal(preferred, on_demand.ok)
    back = np.radians([180.0, -60.0, 150.0, 0.0, 0.0, 0.0])
    assert describe(configuration(nominal, back[None])) == ["back down noflip"]
    other = compensate_poses(cal, nominal, target, near=back)
    assert other.ok.sum() >= 117
    in_back = matches(configuration(cal, other.q), np.array([-1, -1, 1])) & other.ok
    can = compensate_poses(cal, nominal, target, require=np.array([-1, -1, 1])).ok
    assert np.array_equal(in_back, can) and can.sum() >= 0.4 * len(target)


def test_near_chooses_the_turn_of_q6(robots: tuple[Robot, Robot]) -> None:
    """q6 has +-360 deg: the same pose is q6 and q6 - 360 deg; the answer is the one
    nearer ``near``."""
    nominal, cal = robots
    q = np.radians([[10.0, -10.0, 20.0, 15.0, -30.0, 100.0]])
    target = tool_frames(nominal, q)
    plain = compensate_poses(cal, nominal, target)
    turned = compensate_poses(cal, nominal, target, near=np.radians([0, 0, 0, 0, 0, -300]))
    assert plain.ok[0] and turned.ok[0]
    assert np.degrees(plain.q[0, 5]) == pytest.approx(100.0, abs=1.0)
    assert np.degrees(turned.q[0, 5]) == pytest.approx(-260.0, abs=1.0)
    assert np.allclose(plain.q[0, :5], turned.q[0, :5])


def test_a_pose_not_reachable_in_the_required_configuration_is_not_ok(
        robots: tuple[Robot, Robot]) -> None:
    """Required back: a wrist centre 2.06 m in front of the base is out of the back
    shoulder's reach (1.95 m from joint 2, which is then 0.25 m behind axis 1): not ok,
    not in the configuration, the joints those of the front solution. Lower and nearer
    the back shoulder reaches it only with q2 past its limit: in the configuration, outside the
    limits (preferred to another configuration inside them)."""
    nominal, cal = robots
    far, near_ = tool_frames(nominal, np.radians([[0.0, 60.0, -60.0, 0.0, 20.0, 0.0],
                                                  [0.0, 60.0, 10.0, 0.0, 30.0, 0.0]]))
    for target in (far, near_):
        assert compensate_poses(cal, nominal, target[None], require=np.array([1, 0, 0])).ok[0]
    back = compensate_poses(cal, nominal, np.stack([far, near_]), require=np.array([-1, 0, 0]))
    assert back.in_configuration is not None
    assert list(back.in_configuration) == [False, True]
    assert list(back.reached) == [True, True] and list(back.within_limits) == [True, False]
    assert not back.ok.any()
    assert list(configuration(cal, back.q)[:, 0]) == [1, -1]


def test_a_configuration_the_calibrated_arm_has_inside_the_limits_is_found(
        robots: tuple[Robot, Robot]) -> None:
    """Tool poses of the CALIBRATED arm at joint angles inside the limits, near the
    stretched or folded elbow (q3 within 1-3 deg of -78.69 or 101.31) or the wrist
    singularity: the configuration of those angles exists inside the limits, so the
    default (front up noflip) or ``require`` must find it. The nominal model's solution
    of that configuration was far off or did not exist (the calibrated arm reaches
    further), and the refinement on the calibrated model from the nominal candidates and
    the random seed sets did not get there: 13 of 1,000 such poses over the whole joint
    range were answered in another configuration or not at all, 3 of them by default."""
    nominal, cal = robots
    q = np.radians([
        [-82.97961551015081, 28.178101578953545, 100.30154520511435, -69.05344366488161,
         14.88819752382668, -231.00809480494627],
        [156.6985237160706, 78.06677989130527, 100.1204830651299, 167.05130124508722,
         -52.93850784923585, -130.59911178869973],
        [-169.73819736116735, 70.96177366838207, -75.84013359690032, -94.26726456846791,
         113.12973337418698, 99.49334208146648],
        [120.2121231643256, 56.03077495430361, 147.83971021286297, 105.41484458202001,
         -85.89994490152328, 70.11069021482682]])
    assert cal.within_limits(q).all()
    flags = configuration(cal, q)
    assert describe(flags[:2]) == ["front up noflip"] * 2
    target = tool_frames(cal, q)
    default = compensate_poses(cal, nominal, target[:2])
    assert default.ok.all()
    assert describe(configuration(cal, default.q)) == ["front up noflip"] * 2
    # a partial requirement leaves the other flags to near's configuration: the first
    # pass's answer is noflip but back down, so the retry must run for the rest too
    noflip = compensate_poses(cal, nominal, target[:2], require=np.array([0, 0, 1]))
    assert noflip.ok.all()
    assert describe(configuration(cal, noflip.q)) == ["front up noflip"] * 2
    for k in (2, 3):
        c = compensate_poses(cal, nominal, target[k:k + 1], require=flags[k])
        assert c.ok[0], (describe(flags[k]), np.degrees(c.q[0]))


def test_a_pose_that_takes_the_retry_gets_the_same_answer_in_any_file(
        robots: tuple[Robot, Robot]) -> None:
    """The poses no first-pass candidate solves (near a singularity: rows 22, 56 and 108
    of the random poses above) are answered from the random seed sets too; one draw
    serves every row, so such a pose's answer is the same to the bit alone, among the
    others in another order, or behind poses the first pass solves (seeds drawn per
    row of the retry moved row 56 by 6e-13 rad, and could move it to another arm)."""
    nominal, cal = robots
    target = tool_frames(nominal, _random_q(nominal, 120, 3))
    hard = [22, 56, 108]
    together = compensate_poses(cal, nominal, target[hard])
    assert not together.ok.any()
    mixed = compensate_poses(cal, nominal, target[[108, 0, 56, 1, 22]])
    for i, k in enumerate(hard):
        alone = compensate_poses(cal, nominal, target[k:k + 1])
        assert np.array_equal(alone.q[0], together.q[i]), k
        assert np.array_equal(mixed.q[[4, 2, 0][i]], together.q[i]), k


def test_of_the_configurations_a_pose_has_the_answer_is_in_most_of_nears_flags_then_nearest(
        robots: tuple[Robot, Robot]) -> None:
    """The ranking against an oracle: each pose solved in each of the eight configurations
    on demand; of those ok, the default answer (no ``require``, ``near`` a back down
    noflip pose) is the one that shares the most flags with ``near``'s configuration, and
    of those the nearest ``near`` in joint space (the README: 'of equal answers the one
    nearest it in joint space wins'). Some poses have two answers one flag off (a
    ranking without the distance took the first of them on two of 40 rows, one without
    the flags the nearest on most)."""
    nominal, cal = robots
    target = tool_frames(nominal, _random_q(nominal, 40, 5))
    near = np.radians([180.0, -60.0, 150.0, 0.0, 0.0, 0.0])
    preferred = configuration(nominal, near[None])[0]
    default = compensate_poses(cal, nominal, target, near=near)
    each = [compensate_poses(cal, nominal, target, near=near, require=c) for c in ALL]
    ties = 0
    for k in range(len(target)):
        options = sorted(((int(np.sum(c != preferred)), float(np.linalg.norm(e.q[k] - near)),
                           e.q[k]) for c, e in zip(ALL, each, strict=True) if e.ok[k]),
                         key=lambda o: o[:2])
        if not options:
            assert not default.ok[k], k
            continue
        ties += len(options) > 1 and options[0][0] == options[1][0]
        assert default.ok[k], k
        assert np.allclose(default.q[k], options[0][2], atol=1e-9), (k, options)
    assert ties >= 2


def test_a_near_far_from_every_answer_does_not_outweigh_the_ranking(
        robots: tuple[Robot, Robot]) -> None:
    """``near`` with q6 at 1e150 rad (finite; the CLI refuses it, compensate_poses took
    it): the distance is the last key, so every pose ok by default is still ok and in the
    same configuration (no flag depends on q6). The ranking was one scaled
    sum (tier 1e6, flags 1e3, distance), in which the distance swamped the tier: 8 of 29
    ok rows came out not ok."""
    nominal, cal = robots
    target = tool_frames(nominal, _random_q(nominal, 30, 7))
    default = compensate_poses(cal, nominal, target)
    far = compensate_poses(cal, nominal, target, near=np.array([0, 0, 0, 0, 0, 1e150]))
    assert default.ok.sum() >= 28
    assert np.array_equal(far.ok, default.ok)
    ok = default.ok
    assert np.array_equal(configuration(cal, far.q[ok]), configuration(cal, default.q[ok]))
