"""Issue 12 item 3: the true 3-D error against measured stylus centres (``dialcal
calibrate/compare --truth-positions T.csv``, the twin tracker's output), with the
geometric one (``--truth``) kept beside it and labelled; the predicted workspace
accuracy refers to the same workspace poses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calib.kinematics import stylus
from calib.poses import workspace_poses
from calib.robot import load_robot
from calib.samples import load_samples, seeded_split
from rig.cli import main
from rig.track import Tracked, save_tracked
from tests.conftest import ROOT

ROBOT = ROOT / "configs" / "robots" / "hsr_jr680.yaml"
GAUGE = ROOT / "configs" / "gauges" / "plate_block_angles.yaml"
IO = ["--robot", str(ROBOT), "--gauge", str(GAUGE)]


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic set (true D-H model known) with a split, and a T.csv of its truth's
    stylus at every touch and at 60 workspace poses (reading 0): a tracker on a cell
    with no sag."""
    d = tmp_path_factory.mktemp("synth")
    assert main(["synth", *IO, "--out", str(d), "--n-train", "60", "--n-test", "20",
                 "--seed", "4"]) == 0
    s = load_samples(d / "samples.csv")
    truth = load_robot(d / "true_robot.yaml")
    ws = workspace_poses(load_robot(ROBOT), 60, seed=9)
    q = np.vstack([s.q, ws])
    ids = np.array([*s.sample_id, *(f"workspace-{k:04d}" for k in range(60))])
    ball = stylus(truth.kin_vector(), q, np.zeros(len(q)))
    save_tracked(Tracked(ids, q, ball, ball, np.tile([1.0, 0, 0, 0], (len(q), 1))),
                 d / "T.csv")
    return d


def _calibrate(d: Path, out: Path, *extra: str) -> dict:
    assert main(["calibrate", *IO, "--samples", str(d / "samples.csv"), "--out", str(out),
                 "--seed", "2", *extra]) == 0
    return json.loads((out / "report.json").read_text())["methods"]["lm"]


def test_truth_positions_make_the_true_error_physical_with_the_geometric_beside(
        synthetic: Path, tmp_path: Path) -> None:
    """With --truth-positions the true error is measured against the file's centres
    (labelled physical), over the workspace of the file's non-touch rows, and the
    predicted workspace accuracy is at those same poses; --truth's geometric figures
    stand beside it. Here the centres are the true D-H model's, so over the workspace
    (reading 0 in both) physical = geometric."""
    lm = _calibrate(synthetic, tmp_path / "a", "--truth", str(synthetic / "true_robot.yaml"),
                    "--truth-positions", str(synthetic / "T.csv"))
    assert lm["true_error_against"].startswith("physical")
    phys, geo = lm["true_error"]["workspace"], lm["geometric_error"]["workspace"]
    assert phys["after"]["n"] == 60
    for k in ("aligned_rms_mm", "raw_rms_mm", "aligned_max_mm"):
        assert phys["after"][k] == pytest.approx(geo["after"][k], rel=1e-6, abs=1e-9)
        assert phys["before"][k] == pytest.approx(geo["before"][k], rel=1e-6, abs=1e-9)
    # the predicted workspace figure refers to the file's 60 poses, not the default draw
    plain = _calibrate(synthetic, tmp_path / "b", "--truth", str(synthetic / "true_robot.yaml"))
    assert plain["true_error_against"].startswith("geometric")
    assert "geometric_error" not in plain
    assert plain["true_error"]["workspace"]["after"]["n"] == 500
    assert lm["predicted_error"]["workspace"] != plain["predicted_error"]["workspace"]


def test_compare_tables_say_what_the_true_error_was_measured_against(
        synthetic: Path, tmp_path: Path) -> None:
    """comparison.md names the truth: GEOMETRIC with --truth alone, PHYSICAL (with a
    geometric column) with --truth-positions."""
    base = ["compare", *IO, "--samples", str(synthetic / "samples.csv"), "--methods", "lm",
            "--method", "lm", "--truth", str(synthetic / "true_robot.yaml")]
    assert main([*base, "--out", str(tmp_path / "g")]) == 0
    md = (tmp_path / "g" / "comparison.md").read_text()
    assert "Against the truth's GEOMETRIC model" in md and "PHYSICAL" not in md
    assert main([*base, "--truth-positions", str(synthetic / "T.csv"),
                 "--out", str(tmp_path / "p")]) == 0
    md = (tmp_path / "p" / "comparison.md").read_text()
    assert "Against the PHYSICAL stylus" in md and "geometric workspace aligned RMS" in md


def test_truth_positions_without_a_held_out_touch_or_at_other_joints_are_refused(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A T.csv missing a held-out touch, or tracked at other joints than the touch's:
    one line naming the file (and line, column), exit 2, no report written."""
    s = load_samples(synthetic / "samples.csv")
    lines = (synthetic / "T.csv").read_text().splitlines()
    test_ids = set(s.sample_id[(s.split if s.split is not None
                                else seeded_split(len(s), 20, 2)) == "test"])
    first = next(k for k, r in enumerate(lines) if r.split(",")[0] in test_ids)
    cells = lines[first].split(",")
    cells[1] = f"{float(cells[1]) + 0.01:.9f}"  # q1 0.01 deg off the touch's
    # a TRAINING touch moved too (hostile test: that passed, exit 0, though the file
    # holds positions of another session)
    train = next(k for k, r in enumerate(lines[1:], 1)
                 if r.split(",")[0] in set(s.sample_id) - test_ids)
    tcells = lines[train].split(",")
    tcells[2] = f"{float(tcells[2]) + 0.01:.9f}"
    cases = {
        "moved-training": ([*lines[:train], ",".join(tcells), *lines[train + 1:]],
                           f"line {train + 1}, column q2_deg: touch"),
        "missing": ([*lines[:first], *lines[first + 1:]],
                    f"no row for held-out touch(es) {lines[first].split(',')[0]}"),
        "moved": ([*lines[:first], ",".join(cells), *lines[first + 1:]],
                  f"line {first + 1}, column q1_deg: touch"),
    }
    for name, (rows, expected) in cases.items():
        bad = tmp_path / f"{name}.csv"
        bad.write_text("\n".join(rows) + "\n")
        out = tmp_path / name
        rc = main(["calibrate", *IO, "--samples", str(synthetic / "samples.csv"), "--out",
                   str(out), "--seed", "2", "--truth-positions", str(bad)])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and expected in err and str(bad) in err, err
        assert not (out / "report.json").exists()


def test_the_main_job_summary_leads_with_the_physical_workspace_figure(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """After the session line: the physical workspace accuracy (aligned RMS, max,
    predicted) with the geometric figure beside it, named and in mm; then the held-out
    touch poses; then the residuals."""
    from rig.cli import CompareResult
    from tests.rig.test_session_safety import demo

    def err(before: float, after: float, mx: float = 0.0, n: int = 19) -> dict:
        return {"before": {"aligned_rms_mm": before},
                "after": {"aligned_rms_mm": after, "aligned_max_mm": mx, "n": n}}

    report = {"methods": {"lm": {
        "residuals": {"before": {"test": {"rmse_mm": 1.9, "n": 19}},
                      "after": {"test": {"rmse_mm": 0.004, "n": 19}}},
        "true_error_against": "physical: measured stylus-ball centres",
        "true_error": {"test_touches": err(2.278, 0.0196),
                       "workspace": err(3.703, 0.259, 0.689, 200)},
        "geometric_error": {"test_touches": err(2.27, 0.0209),
                            "workspace": err(3.70, 0.215, 0.6, 200)},
        "predicted_error": {"test_touches": {"aligned_rms_mm": 0.0128},
                            "workspace": {"aligned_rms_mm": 0.337}}}}}
    demo.summary(CompareResult(0, "lm", report, {}, tmp_path), {"ok": 78}, 268.0, 9.0)
    printed = " ".join(capsys.readouterr().out.split())
    ws = printed.index("physical accuracy over the workspace (200 poses, aligned): 3.703 mm "
                       "-> 0.259 mm RMS, 0.689 mm max (predicted 0.337 mm); geometric (true "
                       "D-H model) 0.215 mm RMS")
    held = printed.index("physical 3-D error at the held-out touch poses (aligned): 2.278 mm "
                         "-> 0.0196 mm RMS (predicted 0.0128 mm); geometric 0.0209 mm")
    assert printed.index("session: 78 good") < ws < held < printed.index(
        "held-out residual RMSE")


@pytest.mark.parametrize(("scale", "expected"), [
    (1e-3, "metres instead of mm?"), (1e3, "micrometres instead of mm?")])
def test_truth_positions_in_another_unit_are_refused(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], scale: float,
        expected: str) -> None:
    """A T.csv whose x_mm, y_mm, z_mm hold metres (1000x too small: hostile test, it
    passed with absurd errors) or micrometres (1000x too large): one line naming the
    file, line, column, value and the likely unit; exit 2, no report."""
    from calib.samples import load_poses
    from rig.track import BALL_COLUMNS

    t = load_poses(synthetic / "T.csv", values=BALL_COLUMNS)
    lines = (synthetic / "T.csv").read_text().splitlines()
    col = {h: i for i, h in enumerate(lines[0].split(","))}
    rows = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        for c in BALL_COLUMNS:
            cells[col[c]] = f"{float(cells[col[c]]) * scale:.9f}"
        rows.append(",".join(cells))
    bad = tmp_path / "T_unit.csv"
    bad.write_text("\n".join(rows) + "\n")
    out = tmp_path / "out"
    rc = main(["calibrate", *IO, "--samples", str(synthetic / "samples.csv"), "--out",
               str(out), "--seed", "2", "--truth-positions", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    # metres: the row farthest out; micrometres: the first row beyond reach (the first)
    k = int(np.argmax(np.linalg.norm(t.values, axis=1))) if scale < 1 else 0
    j = int(np.argmax(np.abs(t.values[k])))
    assert f"{bad} line {t.lines[k]}, column {BALL_COLUMNS[j]}: " in err, err
    assert f"{t.values[k, j] * scale:.6g} mm" in err and expected in err, err
    assert not (out / "report.json").exists()


def test_compare_writes_the_robot_of_its_method_not_the_first_or_the_default(
        tmp_path: Path) -> None:
    """README (Commands, compare): ``robot_calibrated.yaml`` comes from ``--method``. With
    two methods run and the second chosen, the file's ``calibration.method`` is it; with
    the first chosen, it is that one, and the two files hold different estimates. The
    two are SCKF (one pass: converged on 400 touches) and SCKF+LM (LM and SCKF+LM end at
    the same MAP estimate, so they could not tell the files apart)."""
    import json

    import yaml

    from calib.robot import load_robot

    data = tmp_path / "synth"
    assert main(["synth", *IO, "--out", str(data), "--n-train", "400", "--n-test", "40",
                 "--seed", "4"]) == 0
    out = tmp_path / "c"
    assert main(["compare", *IO, "--samples", str(data / "samples.csv"), "--methods",
                 "sckf,sckf+lm", "--method", "sckf+lm", "--out", str(out)]) == 0
    cal = yaml.safe_load((out / "robot_calibrated.yaml").read_text())
    assert cal["calibration"]["method"] == "sckf+lm"
    rows = json.loads((out / "comparison.json").read_text())
    assert {r["method"] for r in rows} == {"before", "sckf", "sckf+lm"}
    got = load_robot(out / "robot_calibrated.yaml").kin_vector()
    first = tmp_path / "sckf"
    assert main(["compare", *IO, "--samples", str(data / "samples.csv"), "--methods",
                 "sckf,sckf+lm", "--method", "sckf", "--out", str(first)]) == 0
    other = load_robot(first / "robot_calibrated.yaml").kin_vector()
    assert yaml.safe_load((first / "robot_calibrated.yaml").read_text())[
        "calibration"]["method"] == "sckf"
    assert abs(got - other).max() > 1e-7     # two estimates, one file each
