"""File formats: round trips, and the calibrate command's result files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calib.metrics import position_error
from calib.poses import workspace_poses
from calib.robot import Robot, load_robot, save_robot
from calib.samples import load_samples, save_samples
from rig.cli import main
from tests.conftest import GAUGES, ROBOT, ROOT, part, scenario

EXAMPLE = ROOT / "examples" / "plate_block_angles"


def test_robot_yaml_round_trip(jr680: Robot, tmp_path: Path) -> None:
    path = tmp_path / "r.yaml"
    save_robot(jr680, path)
    back = load_robot(path)
    np.testing.assert_allclose(back.dh, jr680.dh, atol=1e-12)
    np.testing.assert_allclose(back.joint_limits, jr680.joint_limits, atol=1e-12)
    assert back.hayati == jr680.hayati and back.tool == jr680.tool


def test_standard_convention_survives_a_round_trip(jr680: Robot, tmp_path: Path) -> None:
    std = jr680.with_hayati((False,) * 6)
    save_robot(std, tmp_path / "s.yaml")
    assert load_robot(tmp_path / "s.yaml").hayati == (False,) * 6


def test_samples_csv_round_trip(tmp_path: Path) -> None:
    s = scenario("plate_block_angles", 1).samples
    save_samples(s, tmp_path / "s.csv")
    back = load_samples(tmp_path / "s.csv")
    np.testing.assert_allclose(back.q, s.q, atol=1e-10)
    np.testing.assert_allclose(back.reading, s.reading, atol=1e-9)
    assert back.split is not None and s.split is not None
    assert list(back.face) == list(s.face) and list(back.split) == list(s.split)


def test_a_samples_or_program_file_that_fails_part_way_keeps_the_old_one(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A save that fails part-way (a full disk, Ctrl-C) leaves the previous samples CSV
    and program YAML whole, and no temporary beside them: both are written to a
    temporary file and renamed."""
    import csv

    from rig.program import Program, save_program

    s = scenario("plate_block_angles", 1).samples
    path = tmp_path / "s.csv"
    save_samples(s, path)
    before = path.read_bytes()
    real = csv.writer

    class Full:
        def __init__(self, handle: Any) -> None:
            self.w, self.rows = real(handle), 0

        def writerow(self, row: list[object]) -> None:
            self.rows += 1
            if self.rows == 3:
                raise OSError(28, "No space left on device")
            self.w.writerow(row)

    monkeypatch.setattr(csv, "writer", Full)
    with pytest.raises(OSError):
        save_samples(s.subset(np.arange(5)), path)
    assert path.read_bytes() == before and sorted(tmp_path.iterdir()) == [path]
    monkeypatch.undo()
    prog = tmp_path / "p.yaml"
    prog.write_text("touches: [old]\n")
    monkeypatch.setattr(Path, "write_text", lambda self, *a, **k: (_ for _ in ()).throw(
        OSError(28, "No space left on device")))
    with pytest.raises(OSError):
        save_program(Program([], "empty"), prog)
    monkeypatch.undo()
    assert prog.read_text() == "touches: [old]\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.yaml", "s.csv"]


def test_calibrate_writes_report_and_a_reusable_robot(jr680: Robot, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    code = main(["calibrate", "--robot", str(ROBOT), "--gauge",
                 str(GAUGES / "plate_block_angles.yaml"), "--samples",
                 str(EXAMPLE / "samples.csv"), "--truth", str(EXAMPLE / "true_robot.yaml"),
                 "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "TRUE 3-D" in text and "predicted" in text
    report = json.loads((out / "report.json").read_text())
    assert report["format"] == "dialcal-report" and report["version"] == 1
    lm = report["methods"]["lm"]
    assert lm["converged"] is True
    assert lm["residuals"]["after"]["test"]["rmse_mm"] < lm["residuals"]["before"]["test"][
        "rmse_mm"] / 100
    assert lm["true_error"]["test_touches"]["after"]["aligned_rms_mm"] <= 0.03
    assert set(report["inputs"]) >= {"robot", "gauge", "samples", "n_train", "n_test"}
    assert "d1 + fixture translation along base z" in report["identifiability"][
        "unidentifiable_combinations"]
    assert lm["parameters"]["beta2"]["estimated"] is True
    # the calibrated robot is a valid nominal model, and it is the better one
    calibrated = load_robot(out / "robot_calibrated.yaml")
    assert calibrated.calibration is not None
    assert calibrated.calibration["method"] == "lm"
    assert calibrated.calibration["samples_sha256"] == report["inputs"]["samples"]["sha256"]
    # better, judged against the truth from the FILE (not the fit in memory): at the
    # held-out touches it is the robot the report judged, and over 200 workspace poses
    # (extrapolation beyond the touched region) its true aligned error is a small
    # fraction of the nominal model's. Measured: 0.0057 mm at the held-out touches;
    # workspace 3.73 -> 0.079 mm. Asserted: 0.12 mm (1.5x) and a 20x gain (47x measured)
    truth = load_robot(EXAMPLE / "true_robot.yaml")
    samples = load_samples(EXAMPLE / "samples.csv")
    held = part(samples, "test")
    at_test = position_error(calibrated, truth, held.q, held.reading)["aligned_rms_mm"]
    assert at_test == pytest.approx(
        lm["true_error"]["test_touches"]["after"]["aligned_rms_mm"], rel=1e-6)
    q = workspace_poses(jr680, 200, seed=11)
    after = position_error(calibrated, truth, q)["aligned_rms_mm"]
    before = position_error(jr680, truth, q)["aligned_rms_mm"]
    assert after <= 0.12 and after < before / 20, (before, after)
    capsys.readouterr()
    code = main(["check", "--robot", str(out / "robot_calibrated.yaml"), "--gauge",
                 str(GAUGES / "plate_block_angles.yaml"), "--samples",
                 str(EXAMPLE / "samples.csv")])
    assert code == 0
    assert "Predicted 3-D stylus error" in capsys.readouterr().out


def test_report_json_holds_what_reading_the_report_describes(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """README ("Reading the report"): per method the residuals before|after x train|test
    (RMSE, MAE, STD, MAX in mm), the predicted error at the held-out touch poses and over
    the workspace, `true_error` with --truth ONLY, and per parameter its nominal,
    estimate, change, prior and posterior sigma; at the top level `identifiability`,
    `warnings` and `inputs` (the paths and the SHA-256 of the files)."""
    import hashlib

    files = {"robot": ROBOT, "gauge": GAUGES / "plate_block_angles.yaml",
             "samples": EXAMPLE / "samples.csv"}
    out = tmp_path / "out"
    assert main(["calibrate", *(a for k, p in files.items() for a in (f"--{k}", str(p))),
                 "--out", str(out)]) == 0
    capsys.readouterr()
    report = json.loads((out / "report.json").read_text())
    assert report["format"] == "dialcal-report" and report["version"] == 1
    for key, path in files.items():
        assert report["inputs"][key] == {
            "path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}, key
    ident = report["identifiability"]
    assert ident["rank"] > 0 and "d1 + fixture translation along base z" in ident[
        "unidentifiable_combinations"]
    assert any("theta1 and d1" in w for w in report["warnings"]), report["warnings"]
    lm = report["methods"]["lm"]
    for when in ("before", "after"):
        for part_ in ("train", "test"):
            assert set(lm["residuals"][when][part_]) >= {
                "rmse_mm", "mae_mm", "std_mm", "max_mm"}, (when, part_)
    assert lm["residuals"]["after"]["test"]["n"] == report["inputs"]["n_test"]
    assert set(lm["predicted_error"]) == {"test_touches", "workspace"}
    assert "true_error" not in lm and "geometric_error" not in lm   # no --truth
    rows = lm["parameters"]
    assert {"a2", "theta3", "tool_length", "indicator_gain", "plate.offset"} <= set(rows)
    for name, row in rows.items():
        if not row["estimated"]:
            continue
        unit = next(k for k in row if k.startswith("nominal_"))[len("nominal_"):]
        nom, est, change = (row[f"{k}_{unit}"] for k in ("nominal", "estimate", "change"))
        assert change == pytest.approx(est - nom, abs=1e-12), name
        prior, post = row[f"sigma_prior_{unit}"], row[f"sigma_posterior_{unit}"]
        assert 0 < post <= prior * (1 + 1e-9), (name, prior, post)  # data only narrow it
    # the default prior (1 mm / 0.1 deg) on the arm's lengths and angles
    assert rows["a2"]["sigma_prior_mm"] == pytest.approx(1.0)
    assert rows["theta3"]["sigma_prior_deg"] == pytest.approx(0.1)
    # with --truth the true error is there, raw and aligned
    assert main(["calibrate", *(a for k, p in files.items() for a in (f"--{k}", str(p))),
                 "--truth", str(EXAMPLE / "true_robot.yaml"), "--out", str(tmp_path / "t")]) == 0
    true = json.loads((tmp_path / "t" / "report.json").read_text())["methods"]["lm"][
        "true_error"]
    assert {"raw_rms_mm", "aligned_rms_mm"} <= set(true["test_touches"]["after"]), true
