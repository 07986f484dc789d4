"""A session's cell time: the move-time model, the tour, the lift heights a generated
program chooses, and the approach step."""

from __future__ import annotations

import io
import itertools
import re
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any, cast

import numpy as np
import pytest
import yaml
from rich.console import Console

from calib.clearance import Box, fixture_boxes, path_clearance
from calib.errors import ConfigError
from calib.gauge import Gauge, load_gauge
from calib.kinematics import FloatArray, stylus
from calib.robot import Robot, load_robot
from drivers.base import Indicator, JointState, MoveResult, Reading, RobotLink, move_time
from rig.config import RigConfig, load_rig
from rig.program import (
    LIFT,
    LIFTS,
    OVERTRAVEL,
    STANDOFF,
    TRANSIT_STEP,
    TRAVEL_CLEARANCE,
    Program,
    TouchTarget,
    _inside,
    _Poses,
    _poses,
    _two_opt,
    assemble,
    generate_program,
    load_program,
    nearest_neighbour_order,
    planned_travel_s,
    program_yaml,
)
from rig.runner import within_rig_limits
from rig.session import APPROACH_STEP, Session
from rig.store import SessionStore
from sim.trajectory import Trajectory
from tests.conftest import ROOT

RIG = ROOT / "configs" / "rigs" / "twin.yaml"


def test_move_time_is_the_twins_trapezoid_and_triangle() -> None:
    """The planner's time of a move is the twin controller's, and both are the
    synchronised trapezoid: v / a + dq / v past the speed, 2 sqrt(dq / a) short of it,
    the slowest joint's."""
    speed, accel = np.radians([30, 30, 30, 60, 60, 90.0]), np.radians([100, 100, 100, 200,
                                                                      200, 300.0])
    q0 = np.zeros(6)
    long = np.radians([0, 60, 0, 0, 0, 0.0])      # 60 deg on joint 2: cruises
    assert move_time(q0, long, speed, accel)[0] == pytest.approx(60 / 30 + 30 / 100)
    short = np.radians([0, 0, 0, 0, 2, 0.0])      # 2 deg on joint 5: a triangle
    assert move_time(q0, short, speed, accel)[0] == pytest.approx(2 * np.sqrt(2 / 200))
    rng = np.random.default_rng(3)
    a, b = rng.uniform(-2, 2, (20, 6)), rng.uniform(-2, 2, (20, 6))
    batch = move_time(a, b, speed, accel)
    for k in range(20):
        assert batch[k] == Trajectory.plan(a[k], b[k], 0.0, speed, accel).duration
        assert batch[k] == move_time(b[k], a[k], speed, accel)[0]   # symmetric


def _length(cost: FloatArray, tour: list[int]) -> float:
    return float(sum(cost[a, b] for a, b in itertools.pairwise([0, *tour])))


def test_the_tour_is_a_permutation_no_segment_reversal_shortens() -> None:
    """2-opt from the nearest-neighbour tour: every node once, never longer than nearest
    neighbour, and no reversal of a stretch of the open tour from node 0 shortens it
    (checked by brute force, so a wrong gain formula or a missed last edge fails)."""
    rng = np.random.default_rng(11)
    for trial in range(5):
        pts = rng.uniform(0, 1, (25, 2))
        cost = np.linalg.norm(pts[:, None] - pts[None], axis=2)
        tour = _two_opt(cost)
        assert sorted(tour) == list(range(1, 25))
        nn: list[int] = []
        left, cur = list(range(1, 25)), 0
        while left:
            cur = left.pop(int(np.argmin(cost[cur, left])))
            nn.append(cur)
        assert _length(cost, tour) <= _length(cost, nn) + 1e-12
        best = _length(cost, tour)
        for i in range(len(tour)):
            for j in range(i + 1, len(tour)):
                flipped = tour[:i] + tour[i:j + 1][::-1] + tour[j + 1:]
                assert _length(cost, flipped) >= best - 1e-9, (trial, i, j)
    # a crossing nearest neighbour makes: 0 at the origin, then a zig-zag
    pts = np.array([[0, 0], [1, 0], [1, 1], [2, 0], [2, 1.0]])
    cost = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    assert _length(cost, _two_opt(cost, [1, 4, 2, 3])) == pytest.approx(4.0)


@pytest.fixture(scope="module")
def two_stations() -> tuple[Robot, Gauge, Program, tuple[FloatArray, FloatArray]]:
    rig = load_rig(RIG)
    assert rig.twin is not None and rig.limits is not None
    robot = within_rig_limits(load_robot(rig.twin["robot"]), rig.limits)
    gauge = load_gauge(rig.twin["gauge"])
    motion = (rig.limits.speed_max, rig.limits.accel_max)
    program = generate_program(robot, gauge, 40, seed=2, workspace=rig.workspace,
                               accuracy=rig.accuracy, design_at="workspace", motion=motion)
    return robot, gauge, program, motion


def test_a_generated_program_lifts_only_as_high_as_it_must_and_tours_for_time(
        two_stations: tuple[Robot, Gauge, Program, tuple[FloatArray, FloatArray]]) -> None:
    """Each touch's lift pose is where its ``lift`` says (the ball that far off the face
    along its normal, one of LIFTS); most touches need far less than the 120 mm that
    clears the blocks; and the travel takes at most 75 % of what the same touches took
    with 120 mm lifts in nearest-neighbour order (measured: 0.63 on the main job's seed 1
    program)."""
    robot, gauge, program, motion = two_stations
    kin = robot.kin_vector()
    lifts = np.array([t.lift for t in program.touches])
    assert set(lifts.tolist()) <= set(LIFTS)
    for t in program.touches:
        face = gauge.faces[gauge.index(t.face)]
        off = stylus(kin, np.stack([t.q_lift, t.q_touch]), np.zeros(2))
        assert float(face.normal @ (off[0] - off[1])) == pytest.approx(t.lift, abs=1e-6)
    assert np.mean(lifts < LIFT) >= 0.5, np.unique(lifts, return_counts=True)
    # the same touches, 120 mm lifts, in the nearest-neighbour order of their lift poses
    faces = np.array([t.face for t in program.touches])
    q = np.array([t.q_touch for t in program.touches])
    p = _poses(robot, gauge, faces, q)
    idx = np.array(nearest_neighbour_order(np.zeros(6), p.li))
    rig = load_rig(RIG)
    old, dropped = assemble(robot, gauge, faces[idx], p.subset(idx),
                            np.array([t.preload for t in program.touches])[idx],
                            order=False, workspace=rig.workspace)
    assert dropped == 0
    assert planned_travel_s(program.touches, *motion) <= 0.75 * planned_travel_s(old, *motion)
    # the figure itself: home -> via -> lift, then lift <-> stand-off both ways
    t = old[0]
    legs = list(itertools.pairwise((np.zeros(6), *t.via, t.q_lift)))
    want = sum(float(move_time(a, b, *motion)[0]) for a, b in legs) \
        + 2 * float(move_time(t.q_lift, t.q_standoff, *motion)[0])
    assert planned_travel_s(old[:1], *motion) == pytest.approx(want, rel=1e-12) and want > 1.0


def test_a_program_file_keeps_its_lifts_and_defaults_to_120_mm(
        tmp_path: Path,
        two_stations: tuple[Robot, Gauge, Program, tuple[FloatArray, FloatArray]]) -> None:
    """The program file says each touch's ``lift_mm``; loaded, the lift poses and via
    poses are the planned ones to the bit. A file without ``lift_mm`` (written by hand,
    or before the planner chose lifts) lifts 120 mm."""
    robot, gauge, program, _ = two_stations
    rig = load_rig(RIG)
    text = program_yaml(program)
    entries = yaml.safe_load(text)["touches"]
    assert [e["lift_mm"] for e in entries] == [t.lift * 1e3 for t in program.touches]
    back = load_program(tmp_path / "p.yaml", robot, gauge, text=text, workspace=rig.workspace)
    for a, b in zip(program.touches, back.touches, strict=True):
        assert np.array_equal(a.q_lift, b.q_lift) and a.lift == b.lift
        assert len(a.via) == len(b.via)
    plain = {"touches": [{k: v for k, v in e.items() if k != "lift_mm"} for e in entries[:3]]}
    old = load_program(tmp_path / "p.yaml", robot, gauge, text=yaml.safe_dump(plain))
    assert [t.lift for t in old.touches] == [LIFT] * 3


class _Line:
    """A robot on a line and an indicator that meets the face ``contact_m`` past the
    stand-off: records every commanded position along the approach line, in m."""

    def __init__(self, t: TouchTarget, contact_m: float) -> None:
        self.t, self.contact_m = t, contact_m
        self.q = np.asarray(t.q_lift, dtype=float)
        self.along: list[float] = []
        self.time = 0.0

    def _s(self) -> float:
        path = self.t.q_end - self.t.q_standoff
        return float((self.q - self.t.q_standoff) @ path / (path @ path)) * (STANDOFF
                                                                            + OVERTRAVEL)

    def move_to(self, q: FloatArray, speed: float | FloatArray, timeout: float = 60.0
                ) -> MoveResult:
        self.q = np.asarray(q, dtype=float)
        self.time += 0.1
        self.along.append(self._s())
        return MoveResult("reached", self.joint_state())

    def read(self, timeout: float = 1.0) -> Reading:
        self.time += 0.01
        return Reading(max(self._s() - self.contact_m, 0.0), self.time, b"frame")

    def clock(self) -> float:
        return self.time

    def is_stationary(self, speed_tol: float = 1e-4) -> bool:
        return True

    def joint_state(self) -> JointState:
        return JointState(self.q.copy(), np.zeros(6), self.time)


def test_the_approach_steps_1_mm_then_moves_once_to_the_preload(
        tmp_path: Path,
        two_stations: tuple[Robot, Gauge, Program, tuple[FloatArray, FloatArray]]) -> None:
    """From the stand-off the approach reads the indicator every 1 mm (or the step
    asked for, at most: the 22 mm line in equal steps); at the first reading past 0.2
    mm one move takes it to the preload. A step longer than the preload window's low
    end less the contact threshold (the first contact could read past a 3 mm preload)
    is refused when the session is made."""
    t = replace_preload(two_stations[2].touches[0], 0.005)
    store = SessionStore(tmp_path / "s.sqlite")
    assert APPROACH_STEP == 0.001
    for step, contact, reads_at in ((None, 0.0093, np.arange(1, 11) * 1e-3),
                                    (0.002, 0.0093, [0.002, 0.004, 0.006, 0.008, 0.010]),
                                    (0.0025, 0.0041, [0.022 / 9, 0.044 / 9])):   # 9 equal steps
        line = _Line(t, contact_m=contact)
        s = Session(cast(Indicator, line), cast(RobotLink, line), [t], store,
                    speed=np.ones(6), approach_step=APPROACH_STEP if step is None else step)
        rec = s._approach(t)
        assert rec.status == "ok" and rec.reading == pytest.approx(0.005, abs=1e-9)
        steps = line.along[2:]             # after the lift and stand-off moves
        np.testing.assert_allclose(steps[:-1], reads_at, atol=1e-9)
        assert steps[-1] == pytest.approx(contact + 0.005, abs=1e-9)   # the preload move
    for bad in (0.0029, 0.0, -0.001, float("nan"), float("inf"), 1e-12):
        with pytest.raises(ValueError, match=rf"approach step {bad * 1e3:g} mm: expected "
                                             r"0\.1 mm to 2\.8 mm \(at most the preload"):
            Session(cast(Indicator, line), cast(RobotLink, line), [t], store,
                    speed=np.ones(6), approach_step=bad)


def replace_preload(t: TouchTarget, preload: float) -> TouchTarget:
    from dataclasses import replace

    return replace(t, preload=preload)


def test_the_program_check_says_the_planned_travel(
        two_stations: tuple[Robot, Gauge, Program, tuple[FloatArray, FloatArray]]) -> None:
    """The main job's program check prints the planned travel at the rig's limits: its
    seconds, the via-home count and the lift heights used."""
    import io

    from rich.console import Console

    from rig.runner import plan

    robot, gauge, program, motion = two_stations
    rig = load_rig(RIG)
    out = io.StringIO()
    p = plan(robot, gauge, stored=program_yaml(program), workspace=rig.workspace,
             accuracy=rig.accuracy, limits=rig.limits, console=Console(file=out, width=400))
    seconds = planned_travel_s(p.program.touches, *motion)
    lifts = "/".join(str(round(h * 1e3)) for h in sorted({t.lift for t in program.touches}))
    via = sum(len(t.via) for t in program.touches)
    line = (f"travel: {seconds:.0f} s planned at the rig's speed and acceleration limits "
            f"(transits, {via} via home, lift <-> stand-off at {lifts} mm)")
    assert any(x.startswith(line) for x in p.lines), p.lines
    assert line in out.getvalue()
    assert seconds == pytest.approx(planned_travel_s(program.touches, *motion), rel=1e-12)


def test_the_runner_plans_a_generated_programs_tour_at_the_rigs_speed_and_accel(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``rig.runner.plan`` gives the generator the rig's limits as ``motion``: the twin
    rig's wrist joints run at 60-90 deg/s and 200-300 deg/s^2, twice and more the
    PLAN_SPEED / PLAN_ACCEL a tour is timed at without them, so a tour timed at the
    defaults orders the touches for a cell the rig is not."""
    import rig.runner

    seen: list[Any] = []

    def stop(*_a: Any, **k: Any) -> None:
        seen.append(k.get("motion"))
        raise ConfigError("stopped after planning was asked for")

    monkeypatch.setattr(rig.runner, "generate_program", stop)
    cfg = load_rig(RIG)
    assert cfg.twin is not None and cfg.limits is not None
    robot, gauge = load_robot(cfg.twin["robot"]), load_gauge(cfg.twin["gauge"])
    with pytest.raises(ConfigError, match="stopped after planning"):
        rig.runner.plan(robot, gauge, touches=5, stops=1, workspace=cfg.workspace,
                        limits=cfg.limits)
    assert len(seen) == 1 and seen[0] is not None
    np.testing.assert_array_equal(seen[0][0], cfg.limits.speed_max)
    np.testing.assert_array_equal(seen[0][1], cfg.limits.accel_max)


def test_every_lowered_lift_pose_is_clear_from_home_where_a_resume_moves_to_it(
        two_stations: tuple[Robot, Gauge, Program, tuple[FloatArray, FloatArray]]) -> None:
    """A resumed session (a new process: the robot at home) first moves straight to the
    lift pose of the last stored touch (``Session.run``), a move no transit check saw.
    A lift lowered below 120 mm must keep that move clear of the fixture (arm, indicator,
    plunger and ball) and inside the workspace: before, 3-6 of 40 lowered lifts were not
    (down to 6 mm into a face; on the twin the resume ended in a protective stop and the
    next touch was 'refused' with the link faulted)."""
    robot, gauge, program, _ = two_stations
    rig = load_rig(RIG)
    assert rig.workspace is not None
    low = [t for t in program.touches if t.lift < LIFT]
    assert low
    li = np.array([t.q_lift for t in low])
    home = np.zeros_like(li)
    # at the transit test's own step (the default 2 deg misses a 1 mm intrusion)
    c = path_clearance(robot, home, li, fixture_boxes(gauge), TRANSIT_STEP, tip=True)
    assert np.all(c >= TRAVEL_CLEARANCE), [(t.index, t.lift, float(x))
                                           for t, x in zip(low, c, strict=True) if x < 0.015]
    assert np.all(_inside(rig.workspace, robot, home, li))


def test_a_long_programs_transits_keep_clear_between_the_checked_samples() -> None:
    """A transit's clearance is checked along the whole joint-linear move, not only at
    samples 2 deg apart (on the joint that moves furthest): a swing between two 30 mm
    lifts skims the faces, and 2 deg is up to 50 mm of the arm's far end. Before, the
    110-touch seed 1 program on the two-station gauge passed the planner at 15.1 mm and
    went 1 mm into the fixture between its samples (0.1 deg apart here)."""
    cfg = load_rig(RIG)
    assert cfg.twin is not None and cfg.limits is not None
    robot = within_rig_limits(load_robot(cfg.twin["robot"]), cfg.limits)
    gauge = load_gauge(cfg.twin["gauge"])
    program = generate_program(robot, gauge, 110, seed=1, workspace=cfg.workspace,
                               motion=(cfg.limits.speed_max, cfg.limits.accel_max))
    a, b, prev = [], [], np.zeros(6)
    for t in program.touches:
        for q in (*t.via, t.q_lift):
            a.append(prev)
            b.append(q)
            prev = q
    c = path_clearance(robot, np.array(a), np.array(b), fixture_boxes(gauge),
                       step=float(np.radians(0.1)), tip=True)
    assert float(c.min()) >= TRAVEL_CLEARANCE, (int(np.argmin(c)), float(c.min()))


def test_a_hand_lowered_lift_whose_transit_is_blocked_names_the_touch_and_lift_mm(
        tmp_path: Path) -> None:
    """A program file whose ``lift_mm`` puts a touch's lift pose where no transit reaches
    it (from the previous touch's lift, nor via home) is refused before any motion in one
    line naming the file and line, the touch, its face and ``lift_mm``: before, it said
    only '1 touches cannot be reached ...', leaving the user to find which of 80."""
    cfg = load_rig(RIG)
    assert cfg.twin is not None and cfg.limits is not None
    robot = within_rig_limits(load_robot(cfg.twin["robot"]), cfg.limits)
    gauge = load_gauge(cfg.twin["gauge"])
    shipped = ROOT / "configs" / "programs" / "jr680_two_stations_80.yaml"
    doc = yaml.safe_load(shipped.read_text())
    touches = doc["touches"][:4]
    touches[2]["lift_mm"] = 20
    path = tmp_path / "hand.yaml"
    path.write_text(yaml.safe_dump({"touches": touches}, sort_keys=False))
    with pytest.raises(ConfigError) as err:
        load_program(path, robot, gauge, workspace=cfg.workspace)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path} line ")
    assert re.search(r"touches\[2\] \(face plate_hi\): lift_mm 20: .*fixture", msg), msg


def test_a_tour_whose_every_touch_is_blocked_drops_them_all() -> None:
    """Planned for time, touches none of which any transit reaches (here one touch of the
    shipped program whose lift pose is not clear from home) are dropped and counted, as
    the program-order planning does: before, the lift-height programme indexed the first
    of no kept touches (IndexError), which a 1-touch generated program could hit."""
    cfg = load_rig(RIG)
    assert cfg.twin is not None and cfg.limits is not None
    robot = within_rig_limits(load_robot(cfg.twin["robot"]), cfg.limits)
    gauge = load_gauge(cfg.twin["gauge"])
    program = load_program(ROOT / "configs" / "programs" / "jr680_two_stations_80.yaml",
                           robot, gauge, workspace=cfg.workspace)
    li = np.array([t.q_lift for t in program.touches])
    c = path_clearance(robot, np.zeros_like(li), li, fixture_boxes(gauge), tip=True)
    k = int(np.argmin(c))
    assert c[k] < TRAVEL_CLEARANCE
    t = program.touches[k]
    p = _poses(robot, gauge, np.array([t.face]), t.q_touch[None])
    for order in (False, True):
        touches, dropped = assemble(robot, gauge, np.array([t.face]), p,
                                    np.array([t.preload]), order=order,
                                    workspace=cfg.workspace)
        assert (touches, dropped) == ([], 1), order


@pytest.mark.parametrize("lift_mm, why", [
    (200, "lift -> stand-off near the fixture"),   # the lift line meets the block
    (120, None),                                   # the default lift: it loads
])
def test_a_lift_whose_line_meets_the_fixture_is_refused_naming_lift_mm(
        tmp_path: Path, lift_mm: float, why: str | None) -> None:
    """A touch of angle plate a whose 200 mm lift pose puts the lift -> stand-off line
    into the fixture is refused before any motion in one line naming the file, the touch,
    its face, the reason and the ``lift_mm`` that made it: before, the line named the
    reason but not the key the user had edited."""
    cfg = load_rig(RIG)
    assert cfg.twin is not None and cfg.limits is not None
    robot = within_rig_limits(load_robot(cfg.twin["robot"]), cfg.limits)
    gauge = load_gauge(cfg.twin["gauge"])
    q_deg = [-3.49704694080862, 40.08786379099701, 22.028744117759327, -160.23797495158146,
             10.790930618281811, 73.63758273735483]
    path = tmp_path / "hand.yaml"
    path.write_text(yaml.safe_dump({"touches": [{"face": "angle_a", "q_deg": q_deg,
                                                  "lift_mm": lift_mm}]}))
    if why is None:
        assert [t.lift for t in load_program(path, robot, gauge, workspace=cfg.workspace)
                ] == [lift_mm / 1e3]
        return
    with pytest.raises(ConfigError) as err:
        load_program(path, robot, gauge, workspace=cfg.workspace)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(str(path))
    assert re.search(rf"touches\[0\] \(face angle_a\): unreachable: {why}.*lift_mm 200",
                     msg), msg


def _blocking(blocked: list[tuple[FloatArray, FloatArray]]
              ) -> Callable[[FloatArray, FloatArray], np.ndarray]:
    """A transit test that fails exactly the moves listed in ``blocked`` (as it is then)."""

    def clear(a: FloatArray, b: FloatArray) -> np.ndarray:
        a, b = np.atleast_2d(a)[0], np.atleast_2d(b)[0]
        return np.array([not any(np.allclose(a, x) and np.allclose(b, y) for x, y in blocked)])

    return clear


def _scene(tmp_path: Path, program: Program) -> tuple[
        SessionStore, TouchTarget, TouchTarget, FloatArray,
        list[tuple[FloatArray, FloatArray]], Callable[[FloatArray, FloatArray], np.ndarray]]:
    """A store, the program's first two touches, home, and a transit test that fails
    the moves put in the (returned, still empty) blocked list."""
    blocked: list[tuple[FloatArray, FloatArray]] = []
    return (SessionStore(tmp_path / "s.sqlite"), program.touches[0], program.touches[1],
            np.zeros(6), blocked, _blocking(blocked))


def same(a: list[FloatArray], b: list[FloatArray]) -> bool:
    """Two move lists with the same poses (to numpy's default tolerance)."""
    return len(a) == len(b) and all(np.allclose(x, y) for x, y in zip(a, b, strict=True))


class _Standing:
    """A robot link that only says where it stands (``q``, (6,) rad)."""

    def __init__(self, q: FloatArray) -> None:
        self.q = np.asarray(q, dtype=float)

    def joint_state(self) -> JointState:
        return JointState(self.q.copy(), np.zeros(6), 0.0)


def test_a_resume_starts_with_moves_that_keep_clear_of_the_fixture(
        tmp_path: Path,
        two_stations: tuple[Robot, Gauge, Program, tuple[FloatArray, FloatArray]]) -> None:
    """A resumed session used to move straight from wherever the robot stood to the lift
    pose of the last stored touch, a move nothing had checked: from home, touch 15's
    lift pose of the shipped 80-touch program is behind the fixture. Now that first
    move passes the planner's transit test, or goes via home, or the session starts with
    the first touch to make (whose travel was planned); a robot left on a touch's
    approach line retracts along it first; and if nothing is clear, a SafetyError before
    any motion."""
    from calib.clearance import fixture_boxes
    from drivers.errors import SafetyError
    from rig.program import transit_check

    robot, gauge, program, _ = two_stations
    store, t0, t1, home, blocked, clear = _scene(tmp_path, program)

    def route(at: FloatArray, last: TouchTarget = t0, first: TouchTarget = t1,
              check: Callable[[FloatArray, FloatArray], np.ndarray] = clear
              ) -> list[FloatArray]:
        s = Session(cast(Indicator, object()), cast(RobotLink, _Standing(at)),
                    program.touches, store, speed=np.ones(6), transit_clear=check)
        return s.resume_route(last, first)


    assert same(route(home), [t0.q_lift])                        # clear: as before
    blocked.append((home, t0.q_lift))
    entry = (*t1.via, t1.q_lift)[0]
    assert same(route(home), [])                                 # touch 1 travels itself
    blocked.append((home, entry))
    with pytest.raises(SafetyError, match=r"resume: .* lift pose of touch 0 passes the "
                                          r"fixture, directly and via home.*nothing was sent"):
        route(home)
    # left mid-approach of touch 1: back along its line, then on to touch 0's lift
    mid = t1.q_standoff + 0.4 * (t1.q_end - t1.q_standoff)
    assert same(route(mid), [t1.q_standoff, t1.q_lift, t0.q_lift])
    # stopped mid-transit: the direct move blocked, via home clear
    x = 0.5 * (t0.q_lift + home) + 0.01
    blocked[:] = [(x, t0.q_lift)]
    assert same(route(x), [home, t0.q_lift])
    # the real test on the shipped program: touch 15's lift is blocked from home
    rig = load_rig(RIG)
    shipped = load_program(ROOT / "configs" / "programs" / "jr680_two_stations_80.yaml",
                           robot, gauge, workspace=rig.workspace)
    real = transit_check(robot, fixture_boxes(gauge), rig.workspace)
    t15, t16 = shipped.touches[15], shipped.touches[16]
    assert not real(home, t15.q_lift)[0]
    got = route(home, t15, t16, real)
    assert got == [] and real(home, (*t16.via, t16.q_lift)[0])[0]


def _travel_inputs(robot: Robot, gauge: Gauge, program: Program) -> tuple[
        RigConfig, list[Box], Callable[[FloatArray, FloatArray], np.ndarray], np.ndarray,
        FloatArray, _Poses]:
    """What :func:`rig.program._plan_travel` takes for ``program``'s touches: the rig, the
    fixture boxes, the fine transit test, the faces, the touch poses and their poses."""
    from calib.clearance import fixture_boxes
    from rig.program import transit_check

    rig = load_rig(RIG)
    boxes = fixture_boxes(gauge)
    face = np.array([t.face for t in program.touches])
    q = np.array([t.q_touch for t in program.touches])
    return (rig, boxes, transit_check(robot, boxes, rig.workspace), face, q,
            _poses(robot, gauge, face, q))


def test_the_lift_programme_screened_coarsely_answers_as_the_fine_test_would(
        two_stations: tuple[Robot, Gauge, Program, tuple[FloatArray, FloatArray]]) -> None:
    """The lift heights are screened with a fast transit test and the answer's transits
    checked with the planner's own, the programme running again without any that fail.
    Screened with a test that passes EVERY transit, the answer must still be the one the
    fine test alone gives, and every transit it uses (and every lowered lift's move from
    home) must pass the fine test."""
    from rig.program import _plan_travel

    robot, gauge, program, (speed, accel) = two_stations
    rig, boxes, fine, face, q, p = _travel_inputs(robot, gauge, program)
    lift = np.full(len(q), LIFT)
    home = np.zeros(6)

    def everything(a: FloatArray, b: FloatArray) -> np.ndarray:
        return np.ones(np.atleast_2d(a).shape[0], dtype=bool)

    args = (robot, gauge, face, p, lift, home, boxes, rig.workspace, fine, speed, accel)
    seq, li, heights, vias = _plan_travel(*args, coarse=fine)
    seq2, li2, heights2, vias2 = _plan_travel(*args, coarse=everything)
    assert seq == seq2 and np.array_equal(heights, heights2) and np.array_equal(li, li2)
    assert [len(v) for v in vias] == [len(v) for v in vias2]
    prev = home
    for k, via in zip(seq2, vias2, strict=True):
        for a, b in itertools.pairwise((prev, *via, li2[k])):
            assert fine(a, b)[0], k
        if heights2[k] < LIFT:
            assert fine(home, li2[k])[0], k
        prev = li2[k]


class _Mover(_Standing):
    """A robot link that goes where it is told and records every target."""

    def __init__(self, q: FloatArray) -> None:
        super().__init__(q)
        self.sent: list[FloatArray] = []
        self.state = None

    def move_to(self, q: FloatArray, speed: float | FloatArray, timeout: float = 60.0
                ) -> MoveResult:
        self.q = np.asarray(q, dtype=float)
        self.sent.append(self.q.copy())
        return MoveResult("reached", self.joint_state())


def test_a_retract_goes_back_along_the_approach_line_or_on_a_checked_move(
        tmp_path: Path,
        two_stations: tuple[Robot, Gauge, Program, tuple[FloatArray, FloatArray]],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A touch's retract used to go to its stand-off and lift pose from wherever the
    touch ended. After a refusal or a fault in the travel the robot stands between the
    previous touch's lift pose and this one's, and that move to the stand-off, 10 mm
    off this touch's face, was never planned. Now: on the approach line, back along it;
    off it, to the lift pose directly or via home where the planner's transit test
    passes; else the session stops (a SafetyError, nothing sent)."""
    from drivers.errors import SafetyError

    _, _, program, _ = two_stations
    store, t0, t1, home, blocked, clear = _scene(tmp_path, program)

    def session(at: FloatArray) -> tuple[Session, _Mover]:
        link = _Mover(at)
        return Session(cast(Indicator, object()), cast(RobotLink, link), program.touches,
                       store, speed=np.ones(6), transit_clear=clear), link


    mid = t1.q_standoff + 0.6 * (t1.q_end - t1.q_standoff)
    assert same(session(mid)[0].retract_moves(t1), [t1.q_standoff, t1.q_lift])
    down = t1.q_lift + 0.5 * (t1.q_standoff - t1.q_lift)
    assert same(session(down)[0].retract_moves(t1), [t1.q_lift])
    assert same(session(t0.q_lift)[0].retract_moves(t1), [t1.q_lift])
    blocked.append((t0.q_lift, t1.q_lift))
    assert same(session(t0.q_lift)[0].retract_moves(t1), [home, t1.q_lift])
    blocked.append((home, t1.q_lift))
    with pytest.raises(SafetyError, match=r"retract of touch 1: the robot stands off its "
                                          r"approach line .* nothing was sent"):
        session(t0.q_lift)[0].retract_moves(t1)
    # a travel refused before any motion: the robot is at touch 0's lift pose, and the
    # retract goes to touch 1's lift pose, not to its stand-off
    blocked.clear()
    s, link = session(t0.q_lift)

    def refuse(_t: TouchTarget) -> None:
        raise SafetyError("session move: outside the workspace box; nothing was sent")

    monkeypatch.setattr(s, "_approach", refuse)
    monkeypatch.setattr(s, "_record", lambda t, status, reading, raw=b"", flags=():
                        SimpleNamespace(status=status))
    assert s._touch(t1).status == "refused"
    assert same(link.sent, [t1.q_lift])
    # and with no clear way, the session is told to stop; nothing is sent
    blocked[:] = [(t0.q_lift, t1.q_lift), (home, t1.q_lift)]
    s, link = session(t0.q_lift)
    monkeypatch.setattr(s, "_approach", refuse)
    monkeypatch.setattr(s, "_record", lambda t, status, reading, raw=b"", flags=():
                        SimpleNamespace(status=status))
    assert s._touch(t1).status == "refused" and link.sent == []
    assert s._stop_after is not None and "retract of touch 1" in str(s._stop_after)


def test_a_strict_screen_cannot_make_the_lift_programme_send_an_unchecked_transit(
        two_stations: tuple[Robot, Gauge, Program, tuple[FloatArray, FloatArray]]) -> None:
    """The coarse screen of the lift programme can fail a transit the fine test passes
    (its samples are not the fine test's). A screen that fails every transit into one
    touch, or every transit at all, used to leave the programme with no finite answer,
    which it returned anyway: all lifts 30 mm, vias whose legs the fine test fails. Now
    the given lifts' route (checked finely by the tour) stays open, every leg of the
    answer passes the fine test, and a transit goes via home only where the fine test
    fails the direct move (as the loader decides)."""
    from rig.program import _plan_travel

    robot, gauge, program, (speed, accel) = two_stations
    rig, boxes, fine, face, q, p = _travel_inputs(robot, gauge, program)
    home = np.zeros(6)
    into = [t.q_lift for t in program.touches[:3]]

    def nothing(a: FloatArray, b: FloatArray) -> np.ndarray:
        return np.zeros(np.atleast_2d(a).shape[0], dtype=bool)

    def not_into_three(a: FloatArray, b: FloatArray) -> np.ndarray:
        b = np.atleast_2d(b)
        return np.array([not any(np.allclose(x, y, atol=0.05) for y in into) for x in b])

    for screen in (nothing, not_into_three):
        seq, li, heights, vias = _plan_travel(robot, gauge, face, p, np.full(len(q), LIFT),
                                              home, boxes, rig.workspace, fine, speed,
                                              accel, coarse=screen)
        assert len(seq) == len(q)
        prev = home
        for k, via in zip(seq, vias, strict=True):
            for a, b in itertools.pairwise((prev, *via, li[k])):
                assert fine(a, b)[0], (screen.__name__, k)
            assert bool(via) == (not fine(prev, li[k])[0]), (screen.__name__, k)
            if heights[k] < LIFT:
                assert fine(home, li[k])[0], (screen.__name__, k)
            prev = li[k]
    # with a screen that fails everything only the given (120 mm) lifts are left
    assert np.all(_plan_travel(robot, gauge, face, p, np.full(len(q), LIFT), home, boxes,
                               rig.workspace, fine, speed, accel, coarse=nothing)[2] == LIFT)


def test_a_fresh_session_starts_with_a_checked_move_and_the_runner_checks_them(
        tmp_path: Path,
        two_stations: tuple[Robot, Gauge, Program, tuple[FloatArray, FloatArray]],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A fresh session's first travel was planned from home; a robot that stands
    elsewhere (a session before it, a jog) used to go straight to the first travel pose.
    Now that move must pass the transit test, or the robot goes home first (on a
    touch's approach line it backs out along it), or a SafetyError before any motion.
    The on-line test holds the line's ends: a pose 1 mrad off it, or past its end, is
    not on it. And the runner gives every session the planner's transit test."""
    from drivers.errors import SafetyError

    _, _, program, _ = two_stations
    store, t0, t1, home, blocked, clear = _scene(tmp_path, program)
    entry = (*t0.via, t0.q_lift)[0]

    def start(at: FloatArray) -> list[FloatArray]:
        return Session(cast(Indicator, object()), cast(RobotLink, _Standing(at)),
                       program.touches, store, speed=np.ones(6),
                       transit_clear=clear).start_route(t0)

    x = t1.q_lift + 0.02
    assert start(home) == [] and start(x) == []
    blocked.append((x, entry))
    assert same(start(x), [home])
    blocked.append((home, entry))
    with pytest.raises(SafetyError, match=r"session start: .* touch 0's first travel pose "
                                          r"passes the fixture.*nothing was sent"):
        start(x)
    blocked.clear()
    mid = t1.q_standoff + 0.5 * (t1.q_end - t1.q_standoff)
    blocked.append((mid, entry))
    assert same(start(mid), [t1.q_standoff, t1.q_lift])
    # off the line by 1 mrad, or past its end: not on it (then home, as off any line)
    s = Session(cast(Indicator, object()), cast(RobotLink, _Standing(mid)),
                program.touches, store, speed=np.ones(6), transit_clear=clear)
    assert s._on_approach_line(mid + np.array([0.001, 0, 0, 0, 0, 0]), [t1]) is None
    assert s._on_approach_line(t1.q_end + 0.5 * (t1.q_end - t1.q_standoff), [t1]) is None
    assert s._on_approach_line(mid, [t1]) is not None

    # the runner's sessions carry the planner's transit test
    import rig.runner
    from rig.runner import plan, run

    made: list[object] = []

    class Stop(Exception):
        pass

    class Seen(Session):
        def run(self) -> dict[str, int]:
            made.append(self.transit_clear)
            raise Stop

    monkeypatch.setattr(rig.runner, "Session", Seen)
    rig_ = load_rig(RIG)
    robot, gauge = two_stations[0], two_stations[1]
    quiet = Console(file=io.StringIO())
    p = plan(robot, gauge, stored=program_yaml(program), workspace=rig_.workspace,
             limits=rig_.limits, console=quiet)
    with pytest.raises(Stop):
        run(rig_, robot, gauge, p, tmp_path / "out", seed=1, console=quiet)
    assert len(made) == 1 and callable(made[0])
    check = cast(Callable[[FloatArray, FloatArray], np.ndarray], made[0])
    assert check(home, home)[0] and not check(home, t0.q_standoff)[0]
