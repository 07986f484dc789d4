"""Issue 13 items 4-5: ``dialcal validate`` on the twin (ISO 9283 cube and the accuracy
workspace, nominal and compensated joint targets, judged by the twin's tracker), the
verification session that stands in on hardware, and the main job ending with it.

Bounds, from the set-up runs (seed 1; the sessions below and ``./run demo``) and the
physics that justifies them:

- Compensation cannot beat the model: after it, the calibrated model's tool is on the
  target to ~1e-9 m (asserted < 1e-5 mm), so the twin's physical stylus misses the
  nominal intent by the model's own error there. Asserted: the compensated workspace
  RMS equals the report's physical workspace error of the same model at the same poses
  within 10 % (measured 0.0244 vs 0.0248 mm geometric-only, 0.373 vs 0.377 mm for the
  64-touch main job; the poses move by the compensation, ~mrad, and the frame fit has
  the 5 cube points more).
- Geometric-only profile, 64 touches, ``dialcal calibrate`` (LM): the issue's
  acceptance figures are asserted as written: workspace <= 0.03 mm aligned RMS
  (measured 0.0294, from 3.68: 125x), ISO |AD| <= 0.05 mm (0.015, from 5.25) and
  aligned AP <= 0.05 mm (0.024, from 4.37). The twin and the session are seeded, so
  the figures are deterministic. Before the twin's high-tilt fix (docs/design.md §13)
  they were 0.0244, 0.029 and 0.035: the readings moved by under 1 um (and the 1 um
  data frame's rounding with them), and a 64-touch fit on a noiseless twin leaves the
  directions its touches do not reach to the prior, where sub-um changes move the
  figure (the main job's geometric-only seed 1 went 0.019 -> 0.028 mm the same way,
  predicted 0.032-0.035). The workspace margin is now 2 %.
- RP = RD = 0 to rounding (every cycle commands the same angles on a static tracker;
  asserted < 1e-9 mm, measured ~1e-12 mm).
- Default profile (the 64-touch main job, seed 1, the twin rig's compliant model and
  two-station gauge): the model leaves its own prediction error, 0.072 mm aligned RMS
  after compensation (3.68 before, 51x). The same job's physical workspace error on
  seeds 3 / 4 / 5 is 0.129 / 0.193 / 0.202 mm (tests/rig/test_end_to_end.py), so
  asserted <= 0.28 mm (1.37x the worst, as there) and >= 12x (the former 0.45 mm and
  8x were set for the rigid model and one station, 0.373 mm).
- Verification (held-out touches of the geometric-only session): reading error 0.6 um
  RMS against a 10-13 um tolerance; a reading shifted by 0.2 mm fails alone.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
import yourdfpy
from rich.console import Console

from calib.compliance import robot_link_angles
from calib.gauge import load_gauge
from calib.iso9283 import position_accuracy
from calib.model import predict
from calib.poses import workspace_poses
from calib.rerun_log import ARROW_COLOURS, ERROR_FIELD_MAGNIFY, read_blueprint
from calib.robot import load_robot, save_robot
from calib.samples import POSE_COLUMNS, load_poses
from rig.cli import main as dialcal
from rig.cli import review_rrd
from rig.compensate import RESULT_COLUMNS
from rig.config import load_rig
from rig.runner import plan, run
from rig.track import BALL_COLUMNS, TRACK_COLUMNS, track_for_evaluation
from tests.conftest import ROOT, rrd_entities

NOMINAL = ROOT / "configs" / "robots" / "hsr_jr680.yaml"
GAUGE = ROOT / "configs" / "gauges" / "plate_block_angles.yaml"
PROGRAM = ROOT / "configs" / "programs" / "jr680_plate_block_angles_80.yaml"


def _rig(tmp: Path, profile: str) -> Path:
    text = (ROOT / "configs" / "rigs" / "twin.yaml").read_text()
    rig = tmp / "rig.yaml"
    rig.write_text(text.replace("configs/twins/default.yaml", f"configs/twins/{profile}.yaml"))
    return rig


@pytest.fixture(scope="module")
def geometric(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 64-touch session on the geometric-only twin, the tracker's truth, and a
    calibration (``dialcal calibrate``, LM): robot_calibrated.yaml and report.json."""
    d = tmp_path_factory.mktemp("geometric")
    rig_path = _rig(d, "geometric-only")
    rig = load_rig(rig_path)
    nominal, gauge = load_robot(NOMINAL), load_gauge(GAUGE)
    console = Console(file=open(d / "log.txt", "w"), width=120)
    p = plan(nominal, gauge, touches=64, stops=1, seed=1, console=console)
    res = run(rig, nominal, gauge, p, d, seed=1, console=console, n_test=16)
    assert res.samples is not None
    positions = track_for_evaluation(rig, nominal, gauge, res.samples, d / "T.csv")
    assert dialcal(["calibrate", "--robot", str(NOMINAL), "--gauge", str(GAUGE), "--samples",
                    str(d / "samples.csv"), "--truth-positions", str(positions),
                    "--out", str(d / "cal")]) == 0
    return d


def _validate(rig: Path, cal: Path, out: Path, *extra: str) -> int:
    return dialcal(["validate", "--rig", str(rig), "--robot", str(cal / "robot_calibrated.yaml"),
                    "--nominal", str(NOMINAL), "--out", str(out), *extra])


def _workspace_after(report: Path) -> float:
    lm = json.loads(report.read_text())["methods"]
    method = json.loads(report.read_text())["result"]["method"]
    return float(lm[method]["true_error"]["workspace"]["after"]["aligned_rms_mm"])


def test_validate_on_the_geometric_only_twin(geometric: Path, tmp_path: Path) -> None:
    """Compensated joint targets put the physical stylus within the model's own error
    of the nominal intent, over the workspace and at the ISO cube; the programs are
    written in the joint-table format."""
    out = tmp_path / "v"
    assert _validate(geometric / "rig.yaml", geometric / "cal", out) == 0
    v = json.loads((out / "validation.json").read_text())
    before, after = v["before"]["aligned"], v["after"]["aligned"]
    ws_b, ws_a = before["workspace"]["rms_mm"], after["workspace"]["rms_mm"]
    model = _workspace_after(geometric / "cal" / "report.json")
    print(f"geometric-only: workspace {ws_b:.3f} -> {ws_a:.4f} mm aligned RMS (model's "
          f"own {model:.4f}); AP {before['cube']['ap_max_mm']:.3f} -> "
          f"{after['cube']['ap_max_mm']:.4f}, |AD| {before['cube']['ad_max_abs_mm']:.3f} -> "
          f"{after['cube']['ad_max_abs_mm']:.4f} mm; raw AP after "
          f"{v['after']['raw']['cube']['ap_max_mm']:.3f} mm")
    assert after["workspace"]["n"] >= 190
    assert ws_b > 2.0 and ws_a < ws_b / 50
    assert ws_a <= 0.03                                  # issue 13 acceptance
    assert ws_a == pytest.approx(model, rel=0.10)
    assert v["compensation"]["max_position_residual_mm"] < 1e-5
    ad_b, ad_a = before["cube"]["ad_max_abs_mm"], after["cube"]["ad_max_abs_mm"]
    assert ad_a <= 0.05 and ad_a < ad_b / 50             # issue 13 acceptance
    assert after["cube"]["ap_max_mm"] <= 0.05            # aligned; issue 13 acceptance
    assert before["cube"]["ap_max_mm"] > 2.0
    for cond in ("before", "after"):
        for frame in ("raw", "aligned"):
            assert v[cond][frame]["cube"]["rp_max_mm"] < 1e-9
            assert v[cond][frame]["cube"]["rd_max_mm"] < 1e-9
    # the programs: 30 cycles of P1..P5, then the 200 workspace poses
    nom = load_poses(out / "validation_program_nominal.csv")
    comp = load_poses(out / "validation_program_compensated.csv",
                      values=("residual_mm", "residual_deg"))
    assert len(nom) == len(comp) == 150 + 200
    assert list(nom.sample_id[:6]) == ["iso-c01-P1", "iso-c01-P2", "iso-c01-P3", "iso-c01-P4",
                                       "iso-c01-P5", "iso-c02-P1"]
    with (out / "validation_program_compensated.csv").open() as f:
        status = [row["status"] for row in csv.DictReader(f)]
    assert set(status) <= {"ok", "unreachable", "outside joint limits"}
    assert [s for s, st in zip(comp.sample_id, status, strict=True) if st != "ok"] == \
        v["compensation"]["failed"]
    # one format: `dialcal compensate --joints` on the nominal program writes the same
    # columns, statuses and angles as the validation's compensated program
    again = tmp_path / "again.csv"
    assert dialcal(["compensate", "--robot", str(geometric / "cal" / "robot_calibrated.yaml"),
                    "--nominal", str(NOMINAL), "--joints",
                    str(out / "validation_program_nominal.csv"), "--out", str(again)]) in (0, 3)
    with again.open() as f, (out / "validation_program_compensated.csv").open() as g:
        theirs, ours = list(csv.reader(f)), list(csv.reader(g))
    assert theirs[0] == ours[0] == [*POSE_COLUMNS, *RESULT_COLUMNS]
    assert [r[-1] for r in theirs[1:]] == status
    assert np.allclose(np.array([r[1:7] for r in theirs[1:]], dtype=float),
                       np.degrees(comp.q), atol=1e-6)
    # an independent path: the tracker command on the compensated program, the raw AP
    # of P1 from its 30 rows against the commanded P1 of validation.json
    t = tmp_path / "T.csv"
    assert dialcal(["track", "--rig", str(geometric / "rig.yaml"), "--joints",
                    str(out / "validation_program_compensated.csv"), "--out", str(t)]) == 0
    tr = load_poses(t, values=TRACK_COLUMNS, what="tracker")
    ball = tr.values[:, :len(BALL_COLUMNS)]
    p1 = np.char.endswith(tr.sample_id.astype(str), "-P1")
    assert p1.sum() == 30
    ap = position_accuracy(ball[p1], np.array(v["cube"]["poses_mm"]["P1"]))
    assert ap == pytest.approx(v["after"]["raw"]["cube"]["ap_mm"]["P1"], abs=1e-6)
    assert "ISO 9283" in (out / "validation.md").read_text()


def _tracked(rig: Path, program: Path, out: Path) -> np.ndarray:
    """The twin tracker's stylus centres (N, 3) m at a program CSV (``dialcal track``;
    ``out`` in a folder of its own: the truth files written beside it are not replaced
    unasked)."""
    assert dialcal(["track", "--rig", str(rig), "--joints", str(program), "--out",
                    str(out)]) == 0
    t = load_poses(out, values=TRACK_COLUMNS, what="tracker")
    return np.asarray(t.values[:, :len(BALL_COLUMNS)]) / 1e3


#: Rerun stores positions and vectors as float32: at 1-2.5 m one unit in the last
#: place is 1.2e-7..2.4e-7 m, so a tip read back is exact to ~2e-7 m; the arrows are
#: 0.02-8 mm long, 100x more at least
F32_M = 3e-7


def test_validation_rrd_holds_the_error_field_to_the_physical_truth(
        geometric: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """validation.rrd (issue 13 item 6, on the twin): one arrow per workspace pose from
    the nominal intent to the tracked physical stylus at the nominal targets
    (error_field/before/truth) and at the compensated ones (after/truth), raw and in
    the aligned frame; the ISO cube's commanded and attained points; the figures of
    validation.json as bars; a blueprint whose views all show something, and
    ``dialcal review`` lists it. The tracked positions are measured again here with
    ``dialcal track`` on the two program files."""
    out = tmp_path / "v"
    assert _validate(geometric / "rig.yaml", geometric / "cal", out) == 0
    rrd = out / "validation.rrd"
    v = json.loads((out / "validation.json").read_text())
    nominal = load_robot(NOMINAL)
    nom = load_poses(out / "validation_program_nominal.csv")
    n_cube = 5 * v["cube"]["cycles"]
    ws = slice(n_cube, None)
    intent = predict(nominal, nom.q[ws]).ball
    tracked = {"before": _tracked(geometric / "rig.yaml",
                                  out / "validation_program_nominal.csv", tmp_path / "b" / "T.csv"),
               "after": _tracked(geometric / "rig.yaml",
                                 out / "validation_program_compensated.csv",
                                 tmp_path / "a" / "T.csv")}
    ents = rrd_entities(rrd)
    for cond, ball in tracked.items():
        e = ents[f"/error_field/{cond}/truth"]
        origins, vectors = np.array(e["Arrows3D:origins"]), np.array(e["Arrows3D:vectors"])
        assert origins.shape == vectors.shape == (200, 3), cond   # one per workspace pose
        assert e["magnify"] == [ERROR_FIELD_MAGNIFY]
        np.testing.assert_allclose(origins, intent, atol=F32_M)
        np.testing.assert_allclose(origins + vectors / ERROR_FIELD_MAGNIFY, ball[ws],
                                   atol=F32_M)
        np.testing.assert_allclose(e["error_mm"],
                                   np.linalg.norm(ball[ws] - intent, axis=1) * 1e3,
                                   atol=1e-6)
        # the aligned arrows: the same poses, their RMS the judged workspace figure
        a = ents[f"/error_field/{cond}/truth_aligned"]
        err = np.array(a["error_mm"])
        assert err.shape == (200,)
        judged = ~np.isin(nom.sample_id[ws], v["compensation"]["failed"])
        assert np.sqrt(np.mean(err[judged] ** 2)) == pytest.approx(
            v[cond]["aligned"]["workspace"]["rms_mm"], rel=1e-9)
        # the cube: the attained points of every cycle
        np.testing.assert_allclose(np.array(ents[f"/validation/cube/{cond}"][
            "Points3D:positions"]), ball[:n_cube], atol=F32_M)
    before = np.array(ents["/error_field/before/truth_aligned"]["error_mm"])[judged]
    after = np.array(ents["/error_field/after/truth_aligned"]["error_mm"])[judged]
    assert np.sqrt(np.mean(before ** 2)) > 50 * np.sqrt(np.mean(after ** 2))
    # the workspace poses whose compensation failed are the red arrows after it
    red = int.from_bytes(bytes([*ARROW_COLOURS["failed"], 255]), "big")
    for path in ("after/truth", "after/truth_aligned"):
        colours = np.array(ents[f"/error_field/{path}"]["Arrows3D:colors"])
        assert np.array_equal(colours == red, ~judged), path
    assert not np.any(np.array(ents["/error_field/before/truth"]["Arrows3D:colors"]) == red)
    commanded = np.array(ents["/validation/cube/commanded"]["Points3D:positions"])
    np.testing.assert_allclose(commanded * 1e3, [v["cube"]["poses_mm"][f"P{k}"]
                                                 for k in range(1, 6)], atol=1e-3)
    # the figures as bars: [before, after], aligned and raw, as in validation.json
    for frame in ("aligned", "raw"):
        for name, part, key in (("ap_max_mm", "cube", "ap_max_mm"),
                                ("ad_max_abs_mm", "cube", "ad_max_abs_mm"),
                                ("workspace_rms_mm", "workspace", "rms_mm")):
            bars = ents[f"/validation/metrics/{frame}_{name}"]
            values = bars["BarChart:values"][0]["buffer"]      # a tensor of shape [2]
            assert values == pytest.approx([v[c][frame][part][key]
                                            for c in ("before", "after")], rel=1e-12)
    # the blueprint: the error field (aligned first), raw, the cube, the bars
    bp = read_blueprint(rrd)
    assert bp is not None
    rows, _ = review_rrd(rrd)
    assert not {view.name: view.missing(list(rows)) for view in bp.views
                if view.missing(list(rows))}
    spaces = [view for view in bp.views if view.kind == "3D"]
    assert spaces[0].includes("/error_field/after/truth_aligned") and \
        spaces[0].includes("/error_field/before/truth_aligned")
    assert any(view.includes("/error_field/after/truth") for view in spaces)
    assert any(view.includes("/validation/cube/commanded") for view in spaces)
    assert {view.origin for view in bp.views if view.kind == "BarChart"} == {
        e for e in ents if e.startswith("/validation/metrics/") and not
        e.endswith("/methods")}
    capsys.readouterr()
    assert dialcal(["review", str(rrd)]) == 0
    printed = capsys.readouterr().out
    assert "/error_field/after/truth" in printed and "blueprint: " in printed
    assert "NOTHING" not in printed


def test_the_shipped_program_compensated_for_a_real_fit_loads_back(geometric: Path,
                                                                    tmp_path: Path) -> None:
    """The 80-touch program compensated for the geometric-only fit passes the loader's
    clearance checks on the calibrated model as the nominal program does on the
    nominal: the fitted wrist link (~1 mm long, 0 on the nominal) grows no capsule
    (:data:`calib.clearance.MIN_LINK_LENGTH_M`; before it, touch 79 exited 3 'near
    the fixture')."""
    out = tmp_path / "p.yaml"
    assert dialcal(["compensate", "--robot", str(geometric / "cal" / "robot_calibrated.yaml"),
                    "--nominal", str(NOMINAL), "--program", str(PROGRAM), "--gauge",
                    str(GAUGE), "--out", str(out)]) == 0
    assert len(yaml.safe_load(out.read_text())["touches"]) == 80


def _held_out(d: Path, out: Path, shift_mm: float = 0.0) -> Path:
    """The session's held-out touches (not used in the fit) as a verification CSV; the
    reading of the first shifted by ``shift_mm``."""
    with (d / "samples.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["split"] == "test"]
    rows[0]["reading_mm"] = f"{float(rows[0]['reading_mm']) + shift_mm:.6f}"
    with out.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[k for k in rows[0] if k != "split"],
                           extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return out


def test_a_verification_session_compares_measured_with_predicted_readings(
        geometric: Path, tmp_path: Path) -> None:
    """The hardware path, on the twin without its tracker: held-out touches pass within
    the tolerance from the predicted accuracy (a few 10 um); a reading 0.2 mm off fails,
    alone, and the command exits 1."""
    s = _held_out(geometric, tmp_path / "S.csv")
    base = ["--verify-samples", str(s), "--gauge", str(GAUGE)]
    assert _validate(geometric / "rig.yaml", geometric / "cal", tmp_path / "a", *base) == 0
    v = json.loads((tmp_path / "a" / "validation.json").read_text())
    print(f"verification: {v['n_pass']}/{v['n']}, error {v['rms_error_mm']:.4f} mm RMS, "
          f"tolerance {v['tolerance_mm']}")
    assert v["mode"] == "verification" and v["passed"] and v["n"] >= 12
    assert v["rms_error_mm"] < 0.01                   # the held-out residuals: ~2-5 um
    assert 0.005 < v["tolerance_mm"]["min"] <= v["tolerance_mm"]["max"] < 0.1
    # the measured-minus-predicted reading is the fit's held-out residual per reading
    rows = list(csv.DictReader((tmp_path / "a" / "verification.csv").open()))
    err = np.array([float(r["error_mm"]) for r in rows])
    pred = np.array([float(r["predicted_reading_mm"]) for r in rows])
    meas = np.array([float(r["reading_mm"]) for r in rows])
    assert np.allclose(meas - pred, err, atol=2e-6)
    bad = _held_out(geometric, tmp_path / "B.csv", shift_mm=0.2)
    assert _validate(geometric / "rig.yaml", geometric / "cal", tmp_path / "b", "--verify-samples",
                     str(bad), "--gauge", str(GAUGE)) == 1
    vb = json.loads((tmp_path / "b" / "validation.json").read_text())
    assert vb["failed"] == [rows[0]["sample_id"]] and not vb["passed"]


def _one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str], *words: str) -> None:
    assert dialcal(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dialcal: error:"), err
    for w in words:
        assert w in err[0], (w, err[0])


def test_bad_input_is_one_line_and_exit_2(geometric: Path, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str],
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    rig = str(geometric / "rig.yaml")
    cal = str(geometric / "cal" / "robot_calibrated.yaml")
    out = str(tmp_path / "o")
    # a robot YAML without the calibration block (the nominal one) as --robot
    _one_line_exit_2(capsys, ["validate", "--rig", rig, "--robot", str(NOMINAL), "--nominal",
                              str(NOMINAL), "--out", out], str(NOMINAL), "calibration")
    # missing files
    _one_line_exit_2(capsys, ["validate", "--rig", str(tmp_path / "none.yaml"), "--robot", cal,
                              "--nominal", str(NOMINAL), "--out", out], "none.yaml")
    _one_line_exit_2(capsys, ["validate", "--rig", rig, "--robot", str(tmp_path / "no.yaml"),
                              "--nominal", str(NOMINAL), "--out", out], "no.yaml")
    # a rig without a twin, and no verification touches
    hw = str(ROOT / "configs" / "rigs" / "hardware_example.yaml")
    _one_line_exit_2(capsys, ["validate", "--rig", hw, "--robot", cal, "--nominal",
                              str(NOMINAL), "--out", out], "twin", "--verify-samples")
    # verification touches without the gauge, a missing samples file, another fit's report
    s = str(_held_out(geometric, tmp_path / "S.csv"))
    _one_line_exit_2(capsys, ["validate", "--rig", hw, "--robot", cal, "--nominal",
                              str(NOMINAL), "--out", out, "--verify-samples", s], "--gauge")
    _one_line_exit_2(capsys, ["validate", "--rig", hw, "--robot", cal, "--nominal",
                              str(NOMINAL), "--out", out, "--gauge", str(GAUGE),
                              "--verify-samples", str(tmp_path / "missing.csv")], "missing.csv")
    other = tmp_path / "report.json"
    rep = json.loads((geometric / "cal" / "report.json").read_text())
    rep["inputs"]["samples"]["sha256"] = "0" * 64
    other.write_text(json.dumps(rep))
    _one_line_exit_2(capsys, ["validate", "--rig", hw, "--robot", cal, "--nominal",
                              str(NOMINAL), "--out", out, "--gauge", str(GAUGE),
                              "--verify-samples", s, "--report", str(other)], "another fit")
    # a name longer than the file system takes: argparse's one line, not a traceback
    with pytest.raises(SystemExit) as exc:
        dialcal(["validate", "--rig", rig, "--robot", cal, "--nominal", str(NOMINAL),
                 "--out", str(tmp_path / ("x" * 300) / "o")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be a folder" in err[0], err
    # a folder the system will not make (as /proc does to root) is refused before the 8 s
    # of tracking, in one line naming it
    bad = tmp_path / "ro" / "o"
    real_mkdir = Path.mkdir

    def refuse(self: Path, *a: Any, **k: Any) -> None:
        if self == bad:
            raise PermissionError(13, "Permission denied", str(self))
        real_mkdir(self, *a, **k)

    monkeypatch.setattr(Path, "mkdir", refuse)
    _one_line_exit_2(capsys, ["validate", "--rig", rig, "--robot", cal, "--nominal",
                              str(NOMINAL), "--out", str(bad)], str(bad),
                     "cannot make this folder")
    monkeypatch.undo()
    assert not (tmp_path / "o" / "validation.json").exists()


def _main_job() -> Any:
    spec = importlib.util.spec_from_file_location("simulate_session",
                                                  ROOT / "scripts" / "simulate_session.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_main_job_ends_with_the_validation(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """Default profile (sag on, the geometric model): the main job's folder holds every
    file the README lists (session, samples, truth, comparison, calibrated model, URDF,
    recordings, validation and both programs), its summary has the ISO line, and the
    compensated workspace error is the model's own prediction error there. Every line
    that names a file shows its path as it is: a folder named ``demo[old]`` used to be
    printed ``demo`` (rich took ``[old]`` for markup), so the paths a user copied were
    not the files'."""
    out = tmp_path / "demo[old]"
    assert _main_job().main(["--touches", "200", "--stops", "5", "--seed", "1",
                             "--out", str(out)]) == 0
    text = capsys.readouterr().out
    flat = text.replace("\n", "")   # a long line may wrap; the path must be whole
    for shown in (f"to {out / 'samples.csv'};", f"in {out / 'true_robot.yaml'}",
                  f": {out / 'truth_positions.csv'}", f"wrote {out / 'comparison.md'}",
                  f"rerun '{out / 'calibration.rrd'}'", f"wrote {out / 'report.json'} and "
                  f"{out / 'robot_calibrated.yaml'}", f"files in {out}:",
                  f"review '{out / 'session.rrd'}'", f"review '{out / 'validation.rrd'}'"):
        assert shown in flat, (shown, text)
    # README (Quick start): the files the main job leaves in its folder
    made = {p.name for p in out.iterdir()}
    assert made >= {
        "session.sqlite", "session.rrd", "samples.csv", "true_robot.yaml",
        "truth_positions.csv", "comparison.md", "comparison.json", "report.json",
        "robot_calibrated.yaml", "robot_calibrated.urdf", "calibration.rrd",
        "validation.json", "validation.md", "validation.rrd",
        "validation_program_nominal.csv", "validation_program_compensated.csv"}, sorted(made)
    assert all((out / name).stat().st_size > 0 for name in made), sorted(made)
    assert "ISO 9283 cube: AP" in text and "aligned RMS" in text
    v = json.loads((out / "validation.json").read_text())
    assert (out / "validation_program_compensated.csv").exists()
    b, a = v["before"]["aligned"]["workspace"], v["after"]["aligned"]["workspace"]
    model = _workspace_after(out / "report.json")
    print(f"main job (64 touches): workspace {b['rms_mm']:.3f} -> {a['rms_mm']:.4f} mm "
          f"(model's own {model:.4f}); AP after "
          f"{v['after']['aligned']['cube']['ap_max_mm']:.4f}, |AD| after "
          f"{v['after']['aligned']['cube']['ad_max_abs_mm']:.4f} mm")
    assert a["rms_mm"] == pytest.approx(model, rel=0.10)
    assert a["rms_mm"] <= 0.28 and a["rms_mm"] < b["rms_mm"] / 12
    assert "robot_calibrated.urdf" in text and "validation.rrd" in text
    # a second run in the folder is refused: the validation files are the job's outputs
    assert _main_job().main(["--touches", "64", "--stops", "1", "--seed", "1",
                             "--out", str(out)]) == 2
    assert yaml.safe_load((out / "robot_calibrated.yaml").read_text())["calibration"]
    # ... and so is a run into a folder that holds only the URDF or only validation.rrd
    for name in ("robot_calibrated.urdf", "validation.rrd"):
        other = tmp_path / f"only_{name}"
        other.mkdir()
        (other / name).write_text("x")
        assert _main_job().main(["--touches", "64", "--stops", "1", "--out",
                                 str(other)]) == 2, name
        assert sorted(p.name for p in other.iterdir()) == [name]
    # the calibrated model as URDF, read by an independent parser (yourdfpy): its
    # stylus_ball is dialcal's prediction of the calibrated model. The URDF holds the
    # kinematics only (the compliance is an extension element parsers ignore), so it
    # is posed at the model's LINK angles (the main job's robot estimates c2 and c3, so
    # they differ from the encoder angles by the model's sag).
    cal = load_robot(out / "robot_calibrated.yaml")
    assert cal.compliance is not None and cal.compliance.c[1] > 0
    urdf = yourdfpy.URDF.load(str(out / "robot_calibrated.urdf"), load_meshes=False)
    q = workspace_poses(cal, 6, seed=4)
    want = predict(cal, q).ball
    link = robot_link_angles(cal, q)
    assert np.max(np.abs(link - q)) > 1e-6          # the sag is really in the comparison
    nominal_ball = predict(load_robot(NOMINAL), q).ball
    for k in range(len(q)):
        urdf.update_cfg(link[k])
        got = urdf.get_transform("stylus_ball", "base_link")[:3, 3]
        assert np.linalg.norm(got - want[k]) < 1e-9, k
        assert np.linalg.norm(got - nominal_ball[k]) > 1e-4, k     # it is calibrated


def test_the_fits_own_samples_are_no_verification(geometric: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """--verify-samples is touches NOT used in the fit: the fit's own samples file (its
    sha256 is the calibration block's samples_sha256) is one line and exit 2, not a
    'verification' the fit passes by construction."""
    hw = str(ROOT / "configs" / "rigs" / "hardware_example.yaml")
    samples = geometric / "samples.csv"
    _one_line_exit_2(capsys, ["validate", "--rig", hw, "--robot",
                              str(geometric / "cal" / "robot_calibrated.yaml"), "--nominal",
                              str(NOMINAL), "--out", str(tmp_path / "o"), "--gauge",
                              str(GAUGE), "--verify-samples", str(samples)],
                     str(samples), "used in the fit")
    assert not (tmp_path / "o").exists()


def test_validate_keeps_the_results_already_in_its_folder(geometric: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    """A second validate into a folder that holds a validation.json (e.g. the main
    job's out folder, the twin's validation) is one line and exit 2, the file kept;
    --overwrite replaces it."""
    hw = str(ROOT / "configs" / "rigs" / "hardware_example.yaml")
    s = str(_held_out(geometric, tmp_path / "S.csv"))
    out = tmp_path / "run"
    out.mkdir()
    (out / "validation.json").write_text("recorded\n")
    argv = ["validate", "--rig", hw, "--robot", str(geometric / "cal" / "robot_calibrated.yaml"),
            "--nominal", str(NOMINAL), "--out", str(out), "--gauge", str(GAUGE),
            "--verify-samples", s]
    _one_line_exit_2(capsys, argv, str(out / "validation.json"), "exists", "--overwrite")
    assert (out / "validation.json").read_text() == "recorded\n"
    assert not (out / "verification.csv").exists()
    assert dialcal([*argv, "--overwrite"]) == 0
    assert json.loads((out / "validation.json").read_text())["mode"] == "verification"


def test_a_calibration_of_another_robot_is_refused_before_any_work(
        geometric: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """validate compensates too: a --robot of another robot than --nominal is one line
    naming both (rig.calibrated.check_same_robot), not 'place a smaller cube'."""
    cal = load_robot(geometric / "cal" / "robot_calibrated.yaml")
    other = tmp_path / "other.yaml"
    save_robot(replace(cal, name="other_arm"), other, calibration=cal.calibration)
    _one_line_exit_2(capsys, ["validate", "--rig", str(geometric / "rig.yaml"), "--robot",
                              str(other), "--nominal", str(NOMINAL), "--out",
                              str(tmp_path / "o")], str(other), "'other_arm'")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("given", ["1", "0", "1001", "1e9", "x"])
def test_cycles_outside_2_to_1000_is_refused_by_the_parser_naming_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], given: str) -> None:
    """Hostile-test defect D10: --cycles 1e9 was taken (30 million rows of program, the
    memory exhausted) and --cycles 1 was refused by the library in words not naming
    --cycles. Both are argparse's one line naming --cycles and its range, exit 2, before
    any file is read (the paths here do not exist) and no --out folder made."""
    out = tmp_path / "new" / "o"
    with pytest.raises(SystemExit) as exc:
        dialcal(["validate", "--rig", str(tmp_path / "r.yaml"), "--robot",
                 str(tmp_path / "c.yaml"), "--nominal", str(NOMINAL), "--out", str(out),
                 "--cycles", given])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "argument --cycles" in err[0] and "[2, 1000]" in err[0], err
    assert not out.exists()


@pytest.mark.parametrize("case", ["verify-samples", "report"])
def test_an_input_that_validate_would_write_over_is_refused_with_overwrite_too(
        geometric: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
        ) -> None:
    """Hostile-test defect D3: ``validate --overwrite`` with --verify-samples being
    verification.csv in --out (or --report being its validation.json) wrote the result
    over its own input. An input among the files the run writes into --out is one line
    naming the flag, exit 2, with --overwrite too; the input keeps its bytes."""
    hw = str(ROOT / "configs" / "rigs" / "hardware_example.yaml")
    out = tmp_path / "run"
    out.mkdir()
    s = _held_out(geometric, out / "verification.csv")
    report = geometric / "cal" / "report.json"
    extra: list[str] = []
    if case == "report":
        s = _held_out(geometric, tmp_path / "S.csv")
        report = Path(shutil.copy(report, out / "validation.json"))
        extra = ["--report", str(report)]
    kept = {p: p.read_bytes() for p in (s, report)}
    _one_line_exit_2(capsys, ["validate", "--rig", hw, "--robot",
                              str(geometric / "cal" / "robot_calibrated.yaml"), "--nominal",
                              str(NOMINAL), "--out", str(out), "--gauge", str(GAUGE),
                              "--verify-samples", str(s), *extra, "--overwrite"],
                     f"--{case}", "is an input")
    assert {p: p.read_bytes() for p in kept} == kept


def _fit_rows(d: Path, out: Path, edit: str) -> Path:
    """The fit's own samples file, changed by bytes only (``blank``: an extra blank line;
    ``line-ends``: LF for CRLF) or cut to a few of its training rows (``subset``; the
    split column dropped, one row's id renamed: the joints are the touch)."""
    text = (d / "samples.csv").read_text()
    if edit == "blank":
        out.write_text(text + "\n")
    elif edit == "line-ends":     # the other line ends than the file's (csv writes CRLF)
        data = (d / "samples.csv").read_bytes()
        out.write_bytes(data.replace(b"\r\n", b"\n") if b"\r\n" in data
                        else data.replace(b"\n", b"\r\n"))
    else:
        with (d / "samples.csv").open() as f:
            rows = [r for r in csv.DictReader(f)]
        train = [r for r in rows if r["split"] == "train"][:3]
        train[0]["sample_id"] = "renamed"
        test = [r for r in rows if r["split"] == "test"][:2]
        with out.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=[k for k in rows[0] if k != "split"],
                               extrasaction="ignore")
            w.writeheader()
            w.writerows([*test, *train])
    return out


@pytest.mark.parametrize("edit", ["blank", "line-ends", "subset"])
def test_the_fits_own_touches_are_no_verification_whatever_the_bytes(
        geometric: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], edit: str
        ) -> None:
    """Hostile-test defect D5: the fit's samples file with an extra blank line, other line
    ends, or a subset of its rows passed as a 'verification' (the check compared the
    whole file's sha256). The touches are compared with the fit's training touches (the
    report's inputs name the samples file; its hash is checked): one line naming the
    overlap, exit 2, no --out."""
    hw = str(ROOT / "configs" / "rigs" / "hardware_example.yaml")
    s = _fit_rows(geometric, tmp_path / "S.csv", edit)
    with (geometric / "samples.csv").open() as f:
        first = next(r["sample_id"] for r in csv.DictReader(f) if r["split"] == "train")
    _one_line_exit_2(capsys, ["validate", "--rig", hw, "--robot",
                              str(geometric / "cal" / "robot_calibrated.yaml"), "--nominal",
                              str(NOMINAL), "--out", str(tmp_path / "o"), "--gauge",
                              str(GAUGE), "--verify-samples", str(s)],
                     str(s), "used in the fit", "renamed" if edit == "subset" else first)
    assert not (tmp_path / "o").exists()


def test_without_the_fits_samples_file_the_check_says_what_it_could_not_do(
        geometric: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """D5, the limit: a report whose samples file is gone (moved to another machine)
    allows only the whole-file hash: held-out touches pass, with one warning line on
    stderr naming the file the touches could not be compared with."""
    hw = str(ROOT / "configs" / "rigs" / "hardware_example.yaml")
    cal = tmp_path / "cal"
    shutil.copytree(geometric / "cal", cal)
    rep = json.loads((cal / "report.json").read_text())
    rep["inputs"]["samples"]["path"] = str(tmp_path / "gone" / "samples.csv")
    (cal / "report.json").write_text(json.dumps(rep))
    s = _held_out(geometric, tmp_path / "S.csv")
    assert dialcal(["validate", "--rig", hw, "--robot", str(cal / "robot_calibrated.yaml"),
                    "--nominal", str(NOMINAL), "--out", str(tmp_path / "o"), "--gauge",
                    str(GAUGE), "--verify-samples", str(s)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gone" in err[0] and "not compared" in err[0], err


@pytest.mark.parametrize("case", ["same-file", "calibrated-copy"])
def test_a_calibrated_nominal_is_refused(geometric: Path, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str], case: str
                                        ) -> None:
    """Hostile-test defect D15: --nominal being --robot (or another calibrated file)
    reported AP x -> x, a comparison of the calibration with itself. One line naming
    --nominal, exit 2, before any work."""
    hw = str(ROOT / "configs" / "rigs" / "hardware_example.yaml")
    cal = geometric / "cal" / "robot_calibrated.yaml"
    nominal = cal if case == "same-file" else Path(shutil.copy(cal, tmp_path / "nominal.yaml"))
    s = _held_out(geometric, tmp_path / "S.csv")
    _one_line_exit_2(capsys, ["validate", "--rig", hw, "--robot", str(cal), "--nominal",
                              str(nominal), "--out", str(tmp_path / "o"), "--gauge",
                              str(GAUGE), "--verify-samples", str(s)],
                     f"--nominal {nominal}", "calibration" if case != "same-file"
                     else "same file")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("case", ["new", "overwrite"])
def test_an_interrupted_twin_validation_leaves_the_old_set_or_none(
        geometric: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch, case: str) -> None:
    """Hostile-test defect D4: Ctrl-C while validation.rrd was written left
    validation.json, .md and the program CSVs of the new run without the .rrd (with
    --overwrite: beside the previous run's .rrd, a mix of two runs). The set is written
    into a stage folder and moved at the end: an interrupt leaves the previous files
    byte for byte (or none), and no stage."""
    import rig.validate

    out = tmp_path / "v"
    out.mkdir()
    extra: list[str] = []
    if case == "overwrite":
        for name in rig.validate.TWIN_FILES:
            (out / name).write_text(f"previous {name}\n")
        extra = ["--overwrite"]
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def interrupted(path: Path, *args: Any, **kwargs: Any) -> None:
        Path(path).write_bytes(b"half an rrd")
        raise KeyboardInterrupt

    monkeypatch.setattr(rig.validate, "write_validation_rrd", interrupted)
    assert _validate(geometric / "rig.yaml", geometric / "cal", out, *extra) == 130
    assert "interrupted" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def _verify_argv(geometric: Path, tmp_path: Path, report: Path) -> list[str]:
    """A hardware verification of the held-out touches against ``report``."""
    return ["validate", "--rig", str(ROOT / "configs" / "rigs" / "hardware_example.yaml"),
            "--robot", str(geometric / "cal" / "robot_calibrated.yaml"), "--nominal",
            str(NOMINAL), "--out", str(tmp_path / "o"), "--gauge", str(GAUGE),
            "--verify-samples", str(_held_out(geometric, tmp_path / "S.csv")),
            "--report", str(report)]


@pytest.mark.parametrize(("edit", "words"), [
    (lambda e: e.update(noise_estimated_mm="abc"), ("noise_estimated_mm", "'abc'")),
    (lambda e: e.update(noise_estimated_mm=float("nan")), ("noise_estimated_mm", "nan")),
    (lambda e: e["predicted_error"]["test_touches"].update(aligned_rms_mm=-1.0),
     ("predicted_error.test_touches.aligned_rms_mm", "-1.0")),
    (lambda e: e.pop("predicted_error"), ("predicted_error.test_touches", "missing")),
], ids=["text", "nan", "negative", "missing"])
def test_a_report_with_a_bad_tolerance_figure_is_one_line(
        geometric: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], edit: Any,
        words: tuple[str, ...]) -> None:
    """The verification's tolerance is made of the report's predicted error and noise:
    a figure there that is text, NaN, negative or missing is bad input naming the key,
    exit 2, no folder (it was a TypeError traceback from np.hypot, or exit 1 with every
    touch failing a NaN tolerance)."""
    rep = json.loads((geometric / "cal" / "report.json").read_text())
    edit(rep["methods"][rep["result"]["method"]])
    bad = tmp_path / "report.json"
    bad.write_text(json.dumps(rep))
    _one_line_exit_2(capsys, _verify_argv(geometric, tmp_path, bad), str(bad), *words)
    assert not (tmp_path / "o").exists()


def test_a_report_that_is_no_json_object_says_so(geometric: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "report.json"
    bad.write_text("[1, 2]")
    _one_line_exit_2(capsys, _verify_argv(geometric, tmp_path, bad),
                     "expected a JSON object, got list")


def test_an_option_of_the_other_mode_is_refused_not_ignored(
        geometric: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--report belongs to a verification session and --cycles to the twin validation:
    given to the other mode, each is one line naming it, exit 2, before any work (they
    were silently ignored)."""
    rig = str(geometric / "rig.yaml")
    cal = str(geometric / "cal" / "robot_calibrated.yaml")
    _one_line_exit_2(capsys, ["validate", "--rig", rig, "--robot", cal, "--nominal",
                              str(NOMINAL), "--out", str(tmp_path / "o"), "--report",
                              str(tmp_path / "nowhere.json")], "--report", "leave it out")
    report = geometric / "cal" / "report.json"
    _one_line_exit_2(capsys, [*_verify_argv(geometric, tmp_path, report), "--cycles", "5"],
                     "--cycles 5", "verification session")
    assert not (tmp_path / "o").exists()


def test_a_twin_validation_with_another_fixture_is_refused(
        geometric: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """In the twin validation, --gauge must hold every face of the twin's own fixture,
    where the twin has it: the workspace and cube poses are planned clear of it. A gauge
    that lacks one (the one-station gauge on the two-station twin) or moves one is one
    line naming the face, exit 2, before any work (it was taken as given, so the poses
    kept clear of a fixture the twin's cell does not have); the twin's own file, or a
    copy of it, is accepted."""
    from rig.validate import _rig_gauge

    rig = str(geometric / "rig.yaml")
    cal = str(geometric / "cal" / "robot_calibrated.yaml")
    argv = ["validate", "--rig", rig, "--robot", cal, "--nominal", str(NOMINAL),
            "--out", str(tmp_path / "o"), "--gauge"]
    _one_line_exit_2(capsys, [*argv, str(GAUGE)], "--gauge", "plate_hi", "lacks",
                     "leave --gauge out")
    twin_gauge = ROOT / "configs" / "gauges" / "two_stations.yaml"
    moved = tmp_path / "moved.yaml"
    moved.write_text(twin_gauge.read_text().replace("point_mm: [1000, -900, 1100]",
                                                    "point_mm: [1000, -890, 1100]"))
    _one_line_exit_2(capsys, [*argv, str(moved)], "block_top_hi", "places elsewhere")
    assert not (tmp_path / "o").exists()
    copy = tmp_path / "copy.yaml"
    copy.write_text(twin_gauge.read_text())
    loaded = load_rig(geometric / "rig.yaml")
    assert [f.id for f in _rig_gauge(loaded, copy).faces] == \
        [f.id for f in _rig_gauge(loaded, None).faces]


def test_a_twin_validation_compares_the_fixture_boxes_not_the_face_fields(
        tmp_path: Path) -> None:
    """The poses keep clear of the fixture's boxes (:func:`calib.clearance.fixture_boxes`),
    and a block's box comes from its ``parallel`` constraint, not from its faces: a
    --gauge with the twin's faces but without the plate/block constraint shrank the
    100 mm block to a 20 mm slab and was accepted. The same boxes written otherwise (the
    25 deg normals to nine digits, a plate's u_axis reversed) are the twin's fixture:
    they were refused as "places elsewhere"."""
    from calib.errors import ConfigError
    from rig.validate import _rig_gauge

    rig = load_rig(ROOT / "configs" / "rigs" / "twin.yaml")
    text = (ROOT / "configs" / "gauges" / "two_stations.yaml").read_text()
    loose = tmp_path / "loose.yaml"
    line = "  - {type: parallel, faces: [plate, block_top], separation_mm: 100}\n"
    assert text.count(line) == 1
    loose.write_text(text.replace(line, ""))
    with pytest.raises(ConfigError, match=r"face block_top, which .* places elsewhere"):
        _rig_gauge(rig, loose)
    c, s = np.cos(np.radians(25.0)), np.sin(np.radians(25.0))
    same = text.replace("[-0.906308, 0.422618, 0]", f"[{-c:.9f}, {s:.9f}, 0]").replace(
        "u_axis: [1, 0, 0]", "u_axis: [-1, 0, 0]", 1)
    assert same.count(f"{s:.9f}") == 1 and "[-1, 0, 0]" in same
    written = tmp_path / "same.yaml"
    written.write_text(same)
    assert _rig_gauge(rig, written).ids == _rig_gauge(rig, None).ids


def test_validate_refuses_a_calibration_of_another_robot_and_flags_another_nominal(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """README: compensate refuses a calibrated YAML of another robot than --nominal
    (another name, or a link or angle further off than 20 mm, 2 deg) and warns when
    --nominal is not the file the fit started from; "validate checks the same". Each
    refusal is one line naming --robot, exit 2, before any work; a calibration inside the
    bounds (19.5 mm, 1.95 deg) passes the check and stops only at the rig (no twin, no
    --verify-samples); a recorded nominal sha256 other than --nominal's is one warning
    line naming both before that, the same sha256 none."""
    from calib.io import sha256_file

    nominal = load_robot(NOMINAL)
    hw = str(ROOT / "configs" / "rigs" / "hardware_example.yaml")
    sha = sha256_file(NOMINAL)
    no_twin = "twin: missing"

    def calibrated(name: str, index: int | None = None, change: float = 0.0,
                   robot_name: str | None = None, recorded: str = sha) -> Path:
        kin = nominal.kin_vector()
        if index is not None:
            kin[index] += change
        robot = nominal.with_kin_vector(kin)
        if robot_name is not None:
            robot = replace(robot, name=robot_name)
        path = tmp_path / f"{name}.yaml"
        save_robot(robot, path, calibration={"method": "lm", "nominal_robot_sha256": recorded})
        return path

    def argv(path: Path) -> list[str]:
        return ["validate", "--rig", hw, "--robot", str(path), "--nominal", str(NOMINAL),
                "--out", str(tmp_path / "o")]

    other = calibrated("other", robot_name="other_arm")
    _one_line_exit_2(capsys, argv(other), str(other), "'other_arm'", "'hsr_jr680'")
    a2, alpha3 = 7, 13
    for name, index, change, words in (
            ("long", a2, 0.0205, ("a2 is +20.5 mm", "beyond the 20 mm")),
            ("short", a2, -0.0205, ("a2 is -20.5 mm", "beyond the 20 mm")),
            ("turned", alpha3, np.radians(2.05), ("alpha3 is +2.05 deg", "beyond the 2 deg")),
            ("back", alpha3, -np.radians(2.05), ("alpha3 is -2.05 deg", "beyond the 2 deg"))):
        path = calibrated(name, index, change)
        _one_line_exit_2(capsys, argv(path), f"--robot {path}", *words,
                         "not a calibration of")
    for name, index, change in (("near", a2, 0.0195), ("tilted", alpha3, np.radians(1.95))):
        _one_line_exit_2(capsys, argv(calibrated(name, index, change)), no_twin)
    assert not (tmp_path / "o").exists()
    elsewhere = calibrated("elsewhere", a2, 0.001, recorded="0" * 64)
    assert dialcal(argv(elsewhere)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and no_twin in err[1], err
    assert err[0].startswith("dialcal: warning: --nominal") and str(NOMINAL) in err[0], err
    assert sha[:12] in err[0] and "0" * 12 in err[0], err
