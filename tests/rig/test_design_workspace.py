"""Issue 12 item 7: the touch program is designed for the accuracy WORKSPACE (the rig's
``accuracy_workspace:``), not only for the touch poses, from candidates that vary the
arm configuration (the same point reached with other wrist angles; on the JR680 the
elbow-down arm is beyond q3's limit for every touch of the shipped gauge).

The predicted figures are the aligned RMS error over the rig's workspace poses (noise
2 um, geometric errors only); the physical ones the twin's tracker. The geometric
prediction falls by about 30 %; the physical error does not follow it reliably (see
:func:`test_the_twin_agrees_in_direction_on_the_main_job`).
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console

from calib.clearance import fixture_boxes
from calib.errors import ConfigError
from calib.gauge import load_gauge
from calib.ik import solve_touch_ik, touch_configurations
from calib.kinematics import flange
from calib.poses import AccuracyWorkspace, poses_in_box
from calib.robot import Robot, load_robot
from calib.targets import TargetError, draw_touch_targets
from rig.config import load_rig
from rig.program import Program, design_poses, generate_program, program_check
from rig.runner import plan
from tests.conftest import GAUGES, ROBOT, ROOT
from tests.rig.test_bad_config import _rig

TWIN_RIG = ROOT / "configs" / "rigs" / "twin.yaml"


def _setup() -> tuple[Robot, Any]:
    return load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")


def _predicted_ws(nominal: Robot, gauge: Any, program: Program, ws: np.ndarray) -> float:
    """The predicted aligned RMS error (mm) over ``ws`` of the fit of ``program``: what
    :meth:`calib.objective.MapObjective.predicted_error` gives at those poses."""
    check = program_check(nominal, gauge, program, workspace_q=ws)
    assert check.predicted_workspace_mm is not None
    return check.predicted_workspace_mm


def test_touch_configurations_reach_one_pose_with_different_arms(jr680: Robot) -> None:
    """Every configuration of a target puts the flange on that target (FK to 1e-9), the
    configurations of one target differ by more than 20 deg in some joint, slot 0 is
    :func:`calib.ik.solve_touch_ik`'s answer where it has one, and on the plate a
    third of the targets have a second arm (measured 21 of 60: the wrist flip, where
    -q5 - 180 deg stays within q5's +-125 deg; the elbow-down arm lies beyond q3's
    -90 deg limit for every touch of this gauge)."""
    g = load_gauge(GAUGES / "plate_block_angles.yaml")
    target, _, seeds = draw_touch_targets(jr680, g, "plate", 60, np.random.default_rng(3))
    q, have = touch_configurations(jr680, target, seeds, 3)
    q1, ok1 = solve_touch_ik(jr680, target, seeds)
    assert np.all(have[ok1, 0])      # (a flip may also rescue a seed outside the limits)
    np.testing.assert_allclose(q[ok1, 0], q1[ok1], atol=1e-12)
    t = flange(jr680.kin_vector(), q[have])
    rows = np.nonzero(have)[0]
    np.testing.assert_allclose(t[:, :3, 3], target[rows, :3, 3], atol=1e-9)
    np.testing.assert_allclose(t[:, :3, :3], target[rows, :3, :3], atol=1e-9)
    assert np.all(jr680.within_limits(q[have]))
    for r in range(len(target)):
        qs = q[r, have[r]]
        for a in range(len(qs)):
            for b in range(a):
                d = np.abs((qs[a] - qs[b] + np.pi) % (2 * np.pi) - np.pi).max()
                assert d > np.radians(20)
    assert np.sum(have.sum(axis=1) >= 2) >= 15, have.sum(axis=1)


def test_workspace_design_predicts_a_lower_workspace_error() -> None:
    """On the same candidates (the same seed draws them identically), the design for
    the rig's workspace predicts a lower workspace error than the design at the touch
    poses. Measured 0.1038 against 0.1526 mm on seed 1 (0.68x, printed); asserted
    <= 0.85x. It gives up some of the
    error at the touch poses for it (not asserted)."""
    nominal, gauge = _setup()
    rig = load_rig(TWIN_RIG)
    ws = design_poses(nominal, gauge, rig.accuracy)
    assert ws.shape == (200, 6)
    at_ws = generate_program(nominal, gauge, 80, seed=1, accuracy=rig.accuracy,
                             design_at="workspace")
    at_touch = generate_program(nominal, gauge, 80, seed=1, accuracy=rig.accuracy,
                                design_at="touches")
    assert at_ws.n_candidates == at_touch.n_candidates
    e_ws, e_touch = (_predicted_ws(nominal, gauge, p, ws) for p in (at_ws, at_touch))
    print(f"predicted workspace error: designed for the workspace {e_ws:.4f} mm, at the "
          f"touch poses {e_touch:.4f} mm")
    assert e_ws <= 0.85 * e_touch


def test_the_design_evaluates_the_rigs_own_workspace(tmp_path: Path) -> None:
    """A rig whose ``accuracy_workspace:`` is a list of joint configurations (here 40
    poses with the stylus far out and low, x 1.8-2.2 m, z 0.7-1.0 m) gets another
    program than the default workspace, one that predicts a lower error at those poses
    than the program designed for the default box (measured 0.0130 against 0.0161 mm,
    0.81x; asserted <= 0.9x); the plan prints that figure."""
    nominal, gauge = _setup()
    q = poses_in_box(nominal, np.array([1.8, -0.3, 0.7]), np.array([2.2, 0.3, 1.0]), 40,
                     fixture_boxes(gauge), seed=4)
    path = _rig(tmp_path, lambda d: d.update(accuracy_workspace={
        "joints_deg": [[float(v) for v in row] for row in np.degrees(q)]}))
    rig = load_rig(path)
    assert rig.accuracy.joints is not None
    np.testing.assert_allclose(design_poses(nominal, gauge, rig.accuracy), q, atol=1e-12)
    own = generate_program(nominal, gauge, 80, seed=2, accuracy=rig.accuracy,
                           design_at="workspace")
    default = generate_program(nominal, gauge, 80, seed=2, design_at="workspace")
    picked = [{tuple(np.round(t.q_touch, 9)) for t in p} for p in (own, default)]
    assert picked[0] != picked[1]
    e_own, e_default = (_predicted_ws(nominal, gauge, p, q) for p in (own, default))
    print(f"predicted error at the rig's 40 poses: {e_own:.4f} mm (designed for them), "
          f"{e_default:.4f} mm (designed for the default box)")
    assert e_own <= 0.9 * e_default
    log = tmp_path / "plan.txt"
    with open(log, "w") as fh:
        p = plan(nominal, gauge, touches=80, stops=1, seed=2, accuracy=rig.accuracy,
                 design_at="workspace", console=Console(file=fh, width=200))
    assert not p.refused
    text = log.read_text()
    assert "over the accuracy workspace after calibration: " in text
    assert f"{_predicted_ws(nominal, gauge, p.program, q):.4f} mm" in text


def test_planning_errors_stay_clear(tmp_path: Path) -> None:
    """A bad design_at, a configuration count below 1 and a workspace box the arm
    cannot reach are one-line errors naming what was expected; the main job refuses a
    bad --design-at with exit status 2 and one line on stderr."""
    nominal, gauge = _setup()
    with pytest.raises(ConfigError, match="design_at must be one of workspace, touches, "
                                          "got 'fixture'"):
        generate_program(nominal, gauge, 10, design_at="fixture")
    with pytest.raises(TargetError, match="expected configurations >= 1, got 0"):
        generate_program(nominal, gauge, 10, configurations=0)
    far = AccuracyWorkspace(lo=np.array([5.0, 5.0, 5.0]), hi=np.array([6.0, 6.0, 6.0]), n=5)
    with pytest.raises(ConfigError, match=r"^accuracy_workspace \(5 random poses .*\): only "
                                          r"0 of 5 workspace poses found") as err:
        generate_program(nominal, gauge, 10, per_face=10, accuracy=far, design_at="workspace")
    assert "\n" not in str(err.value)
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "simulate_session.py"),
                          "--design-at", "fixture", "--out", str(tmp_path / "o")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "--design-at" in lines[0] and "workspace" in lines[0], lines
    assert not (tmp_path / "o").exists()


_spec = importlib.util.spec_from_file_location("simulate_session",
                                               ROOT / "scripts" / "simulate_session.py")
assert _spec is not None and _spec.loader is not None
_job = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_job)


def test_the_twin_agrees_in_direction_on_the_main_job(tmp_path: Path) -> None:
    """The main job itself (twin rig: two-station gauge, c2, c3 estimated; default
    profile, 80 touches, seed 1), once designed over the workspace and once at the
    touch poses from the same candidates: the twin's PHYSICAL workspace error (tracker,
    aligned RMS) of the main job's method (SCKF+LM) agrees in direction with the
    prediction. Measured 0.067 mm against 0.123 mm (0.54x; programs and twin are
    deterministic for a seed); asserted lower.

    One draw, but no longer against the trend: over seeds 1-5 the medians are 0.067 mm
    designed for the workspace against 0.099 mm at the touch poses (worst seed 0.136
    against 0.132 mm). On the one-station gauge with the rigid fit (the default before)
    the direction did not hold over seeds (medians 0.209 against 0.200 mm), and with
    the rigid fit on two stations neither (0.168 against 0.123 mm): the workspace
    design varies the sag, which only the compliance model represents."""
    ws: dict[str, float] = {}
    for at in ("workspace", "touches"):
        out = tmp_path / at
        assert _job.main(["--touches", "80", "--stops", "1", "--seed", "1", "--design-at", at,
                          "--out", str(out)]) == 0
        report = json.loads((out / "report.json").read_text())
        m = report["methods"]["sckf+lm"]
        assert str(m["true_error_against"]).startswith("physical")
        ws[at] = m["true_error"]["workspace"]["after"]["aligned_rms_mm"]
    print(f"physical workspace error (SCKF+LM): designed for the workspace "
          f"{ws['workspace']:.4f} mm, at the touch poses {ws['touches']:.4f} mm")
    assert ws["workspace"] < ws["touches"]


def test_a_generated_program_has_the_touches_asked_for() -> None:
    """A picked touch whose transit was blocked even via home was dropped after the
    design, leaving fewer touches than asked (4 touches, per_face 20, seed 1 gave 3
    designed for the workspace with three arm configurations per target); now it is no
    candidate and the design is made again."""
    nominal, gauge = _setup()
    p = generate_program(nominal, gauge, 4, seed=1, per_face=20, configurations=3,
                         design_at="workspace")
    assert len(p) == 4 and p.dropped["transit blocked"] >= 1, p.dropped
