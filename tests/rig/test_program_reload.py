"""A program the planner made must load again and plan the very same poses.

The defect seen (issue 12, a study variant of the two-station gauge with its angle
plates 700 mm aside and 1.2 m up, seed 3; on the shipped gauges too, 6 of seeds 0-199,
e.g. ``./run demo --seed 96``): the main job's planning stopped with "lift pose not
reachable". Not the reload: the program check's reference set
(:func:`rig.program.reference_candidates`) fed every candidate to
:func:`rig.program.feasible`, and one of them, 1 deg off the wrist singularity
(theta5 + q5 = 0; joint 5's D-H offset is 90 deg), had a lift pose whose damped
least-squares IK does not converge in its 80 iterations (the lift swings q4 and q6 by
tens of degrees across the singularity); the stand-off/lift IK raised instead of
rejecting the touch. The generator had been taught to drop such candidates, the
reference set and the loader had not (the loader's message named no touch). Now
``feasible`` counts them as a rejection for all three, and the generator plans at
angles and preloads the file keeps exactly (:func:`rig.program.file_exact`), so a
saved program loads back to the bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rich.console import Console

from calib.errors import ConfigError
from calib.gauge import Gauge, load_gauge
from calib.kinematics import flange, stylus
from calib.robot import Robot
from rig.config import load_rig
from rig.program import (
    UNREACHED,
    Program,
    feasible,
    file_exact,
    file_exact_mm,
    generate_program,
    load_program,
    program_yaml,
)
from rig.runner import plan
from tests.conftest import GAUGES, ROOT

TWIN_RIG = ROOT / "configs" / "rigs" / "twin.yaml"
#: the JR680 at its zero pose, the tool along +x, the wrist 0.5 deg off its singularity
#: (q5 = -90 deg is theta5 + q5 = 0): moving the flange 120 mm back along the tool axis
#: (the lift off a face the tool meets square) needs q4 and q6 to swing across the
#: singularity, and the IK's 80 damped steps do not get there (3000 do)
NEAR_SINGULAR_DEG = [0.0, 0.0, 0.0, 30.0, -90.5, 0.0]


def _wall_at_the_ball(robot: Robot, q_deg: list[float], path: Path) -> Gauge:
    """A one-face gauge (written to ``path``): a 200 x 200 mm wall the tool at ``q_deg``
    meets square, its nominal stylus ball just on it."""
    q = np.radians([q_deg])
    kin = robot.kin_vector()
    axis = flange(kin, q)[0, :3, 2]
    ball = stylus(kin, q, np.zeros(1))[0]
    point = ball + robot.tool.ball_radius * axis
    doc = {"name": "wall", "faces": [{
        "id": "wall", "normal": [float(v) for v in -axis],
        "point_mm": [float(v) for v in point * 1e3], "size_mm": [200, 200],
        "u_axis": [0, 1, 0]}]}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return load_gauge(path)


def test_a_touch_whose_lift_has_no_ik_is_a_rejection_not_an_error(
        jr680: Robot, tmp_path: Path) -> None:
    """``feasible`` (what the generator, the program check's reference set and the
    loader ask) rejects and counts a touch whose lift pose has no IK solution. Before
    it raised ``IKError: lift pose not reachable`` for the whole batch."""
    gauge = _wall_at_the_ball(jr680, NEAR_SINGULAR_DEG, tmp_path / "wall.yaml")
    q = np.radians([NEAR_SINGULAR_DEG])
    ok, poses, reasons = feasible(jr680, gauge, np.array(["wall"]), q)
    assert not ok[0]
    assert reasons[UNREACHED] == 1
    assert sum(reasons.values()) == 1, reasons
    assert poses.unreached(0) == "lift"


def test_loading_a_touch_whose_lift_has_no_ik_names_the_touch_and_face(
        jr680: Robot, tmp_path: Path) -> None:
    """A program file with that touch is refused in one line naming the entry, its face
    and the pose (before: "a stand-off or lift pose is unreachable: lift pose not
    reachable", no entry named)."""
    gauge = _wall_at_the_ball(jr680, NEAR_SINGULAR_DEG, tmp_path / "wall.yaml")
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump({"touches": [{"face": "wall",
                                                 "q_deg": NEAR_SINGULAR_DEG}]}))
    with pytest.raises(ConfigError) as err:
        load_program(path, jr680, gauge)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: touches[0] (face wall): unreachable: its lift pose "
                          "has no IK solution"), msg


def test_planning_on_the_raised_angle_plates_variant_seed_3(jr680: Robot,
                                                            tmp_path: Path) -> None:
    """The case seen: the two-station gauge with its angle plates at y = -/+700 mm,
    z = 1200 mm, turned 35 deg, seed 3. The main job's planning step
    (:func:`rig.runner.plan`: generate, write, load the text, check it against the
    reference set) completes; before, the reference set's candidate 288 (angle_a,
    theta5 + q5 = -1.05 deg) raised "lift pose not reachable". The program is kept
    small (the reference set, seeded by the program's seed, is the full one)."""
    doc = yaml.safe_load((GAUGES / "two_stations.yaml").read_text())
    angles = [f for f in doc["faces"] if f["id"] in ("angle_a", "angle_b")]
    for face, side in zip(angles, (-1, 1), strict=True):
        face["point_mm"] = [1600, side * 700, 1200]
        face["normal"] = [-0.819152, -side * 0.573576, 0]
    # the study's file listed them last (the candidates are drawn face by face)
    doc["faces"] = [f for f in doc["faces"] if f not in angles] + angles
    path = tmp_path / "raised_angles.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    gauge = load_gauge(path)
    rig = load_rig(TWIN_RIG)
    p = plan(jr680, gauge, touches=12, stops=1, design="random", seed=3, per_face=20,
             workspace=rig.workspace, accuracy=rig.accuracy, force=True,
             console=Console(quiet=True))
    assert len(p.program) == 12
    assert p.lines[0].startswith("program: 12 touches; "), p.lines


@pytest.mark.parametrize("seed", [96, 118])
def test_the_main_jobs_planning_on_the_shipped_gauge(jr680: Robot, seed: int) -> None:
    """The same on the twin rig's own gauge (``configs/gauges/two_stations.yaml``):
    ``./run demo --seed 96`` stopped with "lift pose not reachable" and ``--seed 118``
    with "stand-off pose not reachable" (6 of seeds 0-199 did, and as many on
    ``plate_block_angles.yaml``), each from one reference candidate next to the wrist
    singularity."""
    gauge = load_gauge(GAUGES / "two_stations.yaml")
    rig = load_rig(TWIN_RIG)
    p = plan(jr680, gauge, touches=12, stops=1, design="random", seed=seed, per_face=20,
             workspace=rig.workspace, accuracy=rig.accuracy, force=True,
             console=Console(quiet=True))
    assert len(p.program) == 12
    assert p.lines[0].startswith("program: 12 touches; "), p.lines


@settings(max_examples=20, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1),
       gauge_name=st.sampled_from(["two_stations", "plate_block_angles"]),
       configurations=st.sampled_from([1, 2]))
def test_a_generated_program_loads_back_to_the_same_poses(
        jr680: Robot, seed: int, gauge_name: str, configurations: int) -> None:
    """Generate -> ``program_yaml`` -> ``load_program`` (what the main job and a resume
    run) gives the very touch, stand-off, end, lift, preload-reading and via poses and
    preloads, bit for bit: the file holds the degrees and millimetres in full (repr)
    precision and the generator planned at the values those convert back to. Before,
    about 1 angle in 7 came back an ulp off (radians(degrees(q)) != q), so the loader
    solved its IK from other seeds than the generator had checked."""
    gauge = load_gauge(GAUGES / f"{gauge_name}.yaml")
    rig = load_rig(TWIN_RIG)
    gen = generate_program(jr680, gauge, 6, seed=seed, design="random", per_face=8,
                           workspace=rig.workspace, configurations=configurations)
    back = load_program("generated", jr680, gauge, text=program_yaml(gen),
                        workspace=rig.workspace)
    _same_poses(gen, back)


def _same_poses(a: Program, b: Program) -> None:
    """Every planned pose and preload of ``a`` and ``b`` equal to the bit."""
    assert len(a) == len(b) > 0
    for s, t in zip(a, b, strict=True):
        assert (s.face, s.preload) == (t.face, t.preload)
        for name in ("q_touch", "q_standoff", "q_end", "q_lift", "q_measure"):
            assert np.array_equal(getattr(s, name), getattr(t, name)), (s.index, name)
        assert len(s.via) == len(t.via)
        assert all(np.array_equal(u, v) for u, v in zip(s.via, t.via, strict=True))


@pytest.mark.parametrize("name", ["jr680_plate_block_angles_80", "jr680_two_stations_80"])
def test_a_shipped_program_saved_again_loads_to_the_same_poses(jr680: Robot,
                                                               name: str) -> None:
    """A hand-made or shipped file's degrees need not be fixed points of the file's
    conversions; the loader plans at the nearest ones, so load -> save -> load is exact
    too (the shipped programs name their gauge in their file name)."""
    gauge = load_gauge(GAUGES / f"{name.removeprefix('jr680_').removesuffix('_80')}.yaml")
    rig = load_rig(TWIN_RIG)
    first = load_program(ROOT / "configs" / "programs" / f"{name}.yaml", jr680, gauge,
                         workspace=rig.workspace)
    again = load_program("saved", jr680, gauge, text=program_yaml(first),
                         workspace=rig.workspace)
    _same_poses(first, again)


@given(q=st.lists(st.floats(-2 * np.pi, 2 * np.pi), min_size=6, max_size=6),
       preload=st.floats(0.0, 0.0127))
def test_file_exact_values_survive_the_files_units(q: list[float], preload: float) -> None:
    """What the generator plans at is a fixed point of the file's conversions, within a
    few ulps of what it was given."""
    got = file_exact(np.array(q))
    assert np.array_equal(np.radians(np.degrees(got)), got)
    assert np.allclose(got, q, rtol=1e-15, atol=1e-300)
    mm = file_exact_mm(np.array(preload))
    assert float(mm) * 1e3 / 1e3 == float(mm)
    assert abs(float(mm) - preload) <= 4 * np.spacing(max(preload, 1e-300))
