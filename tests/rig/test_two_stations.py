"""Issue 12: a gauge with two stations (``configs/gauges/two_stations.yaml``: the
reference plate + block + angle plates, and a second plate + block raised to 1.0 m on
the robot's right). The planner moves between stations within the rig's workspace box,
and the second station lowers the predicted workspace error (the design's screen,
:meth:`calib.objective.MapObjective.predicted_error` through the program check)."""

from __future__ import annotations

import numpy as np

from calib.gauge import load_gauge
from calib.robot import Robot
from rig.config import load_rig
from rig.program import design_poses, generate_program, program_check
from tests.conftest import GAUGES, ROOT

TWIN_RIG = ROOT / "configs" / "rigs" / "twin.yaml"


def test_transits_between_stations_stay_in_the_workspace_box(jr680: Robot) -> None:
    """Every joint-linear move of a generated program, from the previous lift pose
    through its vias to the next lift pose, keeps flange and stylus in the rig's
    ``limits.workspace_mm`` box (:meth:`rig.safety.Workspace.violation`, the session's own
    check), and the program has the 80 touches asked for. Before the planner checked the
    box on transits (it checked only the fixture clearance), seed 1 planned a swing
    from the table station to a backward reach of the raised block (q1 144 deg, q2 -93
    deg) that passed the flange 127 mm behind the box's x = 300 mm wall: the session
    refused the move and stopped at touch 79."""
    rig = load_rig(TWIN_RIG)
    assert rig.workspace is not None
    gauge = load_gauge(GAUGES / "two_stations.yaml")
    program = generate_program(jr680, gauge, 80, seed=1, workspace=rig.workspace,
                               accuracy=rig.accuracy)
    assert len(program) == 80
    prev = np.zeros(6)
    for t in program:
        for q in (*t.via, t.q_lift):
            assert rig.workspace.violation(jr680, prev, q) is None, (t.index, t.face)
            prev = q
        prev = t.q_lift
    assert {t.face for t in program} >= {"plate_hi", "block_top_hi", "plate"}


def test_a_second_station_lowers_the_predicted_workspace_error(jr680: Robot) -> None:
    """80 touches, seed 1, noise 2 um, geometric errors only, over the twin rig's
    accuracy workspace: the two-station gauge predicts at most half the one-station
    error (measured 0.059 against 0.153 mm: the touches reach 1.0-1.1 m up and 0.9 m
    aside instead of one 0.6 x 0.5 m corner, so the workspace is less extrapolated)."""
    rig = load_rig(TWIN_RIG)
    got = {}
    for name in ("plate_block_angles", "two_stations"):
        gauge = load_gauge(GAUGES / f"{name}.yaml")
        program = generate_program(jr680, gauge, 80, seed=1, workspace=rig.workspace,
                                   accuracy=rig.accuracy)
        check = program_check(jr680, gauge, program,
                              workspace_q=design_poses(jr680, gauge, rig.accuracy))
        assert check.predicted_workspace_mm is not None
        got[name] = check.predicted_workspace_mm
    assert got["two_stations"] <= 0.5 * got["plate_block_angles"], got


def test_transits_keep_the_ball_clear_of_the_fixture(jr680: Robot) -> None:
    """Every transit of a generated program (previous lift pose, its vias, the next lift
    pose) keeps the stylus ball, not only the indicator body, a transit's clearance off
    every face on the nominal model (:func:`calib.clearance.path_clearance` with
    ``tip``). Seed 2: before the planner checked the ball, a direct swing passed it 12 mm
    from a face (the body's capsule ends 30 mm above the ball), and on a three-station
    study gauge one drove it 11 mm into a raised plate's edge (a protective stop)."""
    from calib.clearance import fixture_boxes, path_clearance
    from rig.program import TRAVEL_CLEARANCE

    rig = load_rig(TWIN_RIG)
    gauge = load_gauge(GAUGES / "two_stations.yaml")
    boxes = fixture_boxes(gauge)
    program = generate_program(jr680, gauge, 80, seed=2, workspace=rig.workspace,
                               accuracy=rig.accuracy)
    assert len(program) == 80
    moves, prev = [], np.zeros(6)
    for t in program:
        for q in (*t.via, t.q_lift):
            moves.append((prev, q))
            prev = q
    q0 = np.array([m[0] for m in moves])
    q1 = np.array([m[1] for m in moves])
    c = path_clearance(jr680, q0, q1, boxes, tip=True)
    assert np.all(c >= TRAVEL_CLEARANCE), (np.min(c), int(np.argmin(c)))


def test_a_third_station_near_the_base_lowers_the_predicted_workspace_error() -> None:
    """``configs/gauges/three_stations.yaml`` (a third plate + block 700 mm in front,
    550 mm up) against the two-station gauge: 80 touches, seed 1, on the twin rig's
    model (c2, c3 estimated: the figures the README and docs/design.md give), within
    its workspace box, noise 2 um: the predicted workspace error at most 0.8x (measured
    0.037 against 0.053 mm; the rigid model gives 0.030 against 0.045), and the new
    plate is touched (its block only 0-1 times in seeds 1-5 on this model)."""
    from calib.robot import load_robot

    rig = load_rig(TWIN_RIG)
    assert rig.twin is not None
    robot = load_robot(rig.twin["robot"])
    got, used = {}, {}
    for name in ("two_stations", "three_stations"):
        gauge = load_gauge(GAUGES / f"{name}.yaml")
        program = generate_program(robot, gauge, 80, seed=1, workspace=rig.workspace,
                                   accuracy=rig.accuracy, design_at="workspace")
        check = program_check(robot, gauge, program,
                              workspace_q=design_poses(robot, gauge, rig.accuracy))
        assert check.predicted_workspace_mm is not None and len(program) == 80
        got[name] = check.predicted_workspace_mm
        used[name] = {t.face for t in program}
    assert got["three_stations"] <= 0.8 * got["two_stations"], got
    assert "plate_lo" in used["three_stations"], used
