"""Issue 10, defects a hostile tester found on main after the first round (D2-D4, W1-W4,
U3-U5): inputs overwritten by the outputs, synth over a session, an interrupted compare
truncating the previous recording, readings in inch accepted, absurd option values
accepted, an empty rejection reason, the program check ignoring screening, and unhelpful
or missing refusals. Each test runs ``rig.cli.main`` in-process."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import calib.compare
import calib.report
from calib.fit import (
    PHYSICAL_RANGE,
    fit_lm,
    rejection,
    screening_budget,
)
from calib.gauge import load_gauge
from calib.problem import Problem
from calib.robot import load_robot
from calib.samples import load_samples
from rig.cli import build_parser, main
from rig.program import Program, generate_program, program_check
from tests.calib.test_robust import corrupt
from tests.conftest import GAUGES, ROBOT, ROOT, part

EXAMPLE = ROOT / "examples" / "plate_block_angles" / "samples.csv"
GAUGE = GAUGES / "plate_block_angles.yaml"
IO = ["--robot", str(ROBOT), "--gauge", str(GAUGE)]


def _rows(path: Path = EXAMPLE) -> list[dict[str, str]]:
    with path.open(encoding="utf-8-sig", newline="") as fh:
        return list(csv.DictReader(fh))


def _write_rows(rows: list[dict[str, str]], path: Path) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


def _one_line(capsys: pytest.CaptureFixture[str], code: int, expected: int) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == expected, err
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


# ------------------------------------------------- D2: an input inside --out
@pytest.mark.parametrize("accepted", [True, False])
def test_d2_an_input_that_is_an_output_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], accepted: bool) -> None:
    """--robot out/robot_calibrated.yaml was overwritten in place (accepted fit) or
    renamed to .stale (rejected fit, here by --noise-mm 0.0001: all touches
    down-weighted)."""
    out = tmp_path / "rt3"
    out.mkdir()
    model = out / "robot_calibrated.yaml"
    shutil.copy(ROBOT, model)
    before = model.read_bytes()
    extra = [] if accepted else ["--noise-mm", "0.0001"]
    code = main(["calibrate", "--robot", str(model), "--gauge", str(GAUGE), "--samples",
                 str(EXAMPLE), "--out", str(out), *extra])
    line = _one_line(capsys, code, 2)
    assert "--robot" in line and "robot_calibrated.yaml" in line, line
    assert model.read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == ["robot_calibrated.yaml"]


@pytest.mark.parametrize("command", ["calibrate", "compare"])
def test_an_input_that_is_a_symlink_loop_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str) -> None:
    """A --robot that is a loop of symbolic links: one line naming it, exit 2 (the check
    that an input is not an output raised RuntimeError from Path.resolve)."""
    loop = tmp_path / "loop.yaml"
    loop.symlink_to(loop)
    code = main([command, "--robot", str(loop), "--gauge", str(GAUGE), "--samples",
                 str(EXAMPLE), "--out", str(tmp_path / "o")])
    assert str(loop) in _one_line(capsys, code, 2)


def test_d2_compare_refuses_a_samples_file_it_would_write(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    out.mkdir()
    samples = out / "comparison.json"
    shutil.copy(EXAMPLE, samples)
    before = samples.read_bytes()
    # spelled through another path to the same file: resolved paths are compared
    code = main(["compare", *IO, "--samples", str(out / ".." / "o" / "comparison.json"),
                 "--out", str(out), "--methods", "lm", "--method", "lm"])
    line = _one_line(capsys, code, 2)
    assert "--samples" in line and "comparison.json" in line, line
    assert samples.read_bytes() == before


# ------------------------------------------------- D3: synth over a session
def test_d3_synth_never_overwrites(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    session = tmp_path / "session"
    session.mkdir()
    (session / "samples.csv").write_text("recorded touches\n")
    (session / "session.sqlite").write_text("a session store\n")
    before = _snapshot(session)
    code = main(["synth", *IO, "--out", str(session), "--n-train", "40", "--n-test", "0"])
    line = _one_line(capsys, code, 2)
    assert "samples.csv" in line and "overwrite" in line, line
    assert _snapshot(session) == before


# ------------------------------------------------- D4: interrupted runs
def test_d4_an_interrupted_compare_leaves_the_previous_results_whole(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "o"
    argv = ["compare", *IO, "--samples", str(EXAMPLE), "--out", str(out),
            "--methods", "lm,sckf", "--method", "lm"]
    assert main(argv) == 0
    before = _snapshot(out)
    assert {"calibration.rrd", "report.json", "robot_calibrated.yaml", "comparison.md",
            "comparison.json"} <= set(before)
    real = calib.compare.fit

    def interrupted(train: Problem, method: str, **kw: Any) -> Any:
        if method == "sckf":     # after lm has logged its iterations to the recording
            raise KeyboardInterrupt
        return real(train, method, **kw)

    monkeypatch.setattr(calib.compare, "fit", interrupted)
    other = _write_rows(_rows()[:120], tmp_path / "other.csv")
    code = main([*argv[:5], "--samples", str(other), *argv[7:]])
    capsys.readouterr()
    assert code == 130
    assert _snapshot(out) == before     # byte for byte, and no temporary file left


def test_d4_an_interrupted_calibrate_leaves_the_previous_report(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """report.json was written before robot_calibrated.yaml: an interrupt between the two
    left a report that does not describe the model beside it."""
    out = tmp_path / "o"
    argv = ["calibrate", *IO, "--samples", str(EXAMPLE), "--out", str(out)]
    assert main(argv) == 0
    before = _snapshot(out)

    def interrupted(*_a: Any, **_k: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(calib.report, "save_robot", interrupted)
    other = _write_rows(_rows()[:120], tmp_path / "other.csv")
    assert main([*argv[:5], "--samples", str(other), *argv[7:]]) == 130
    capsys.readouterr()
    assert _snapshot(out) == before


# ------------------------------------------------- W1: readings no dial indicator gives
@pytest.mark.parametrize("kind", ["inch", "count-down"])
def test_w1_readings_in_inch_or_counting_down_are_rejected(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str) -> None:
    """Both stay inside the indicator's range and were accepted (exit 0, held-out RMSE
    1.43 mm): the robust sigma of the training residuals left is 1.43 mm (inch) and
    2.86 mm (count-down), against 1 um on the example."""
    rows = _rows()
    for r in rows:
        v = float(r["reading_mm"])
        r["reading_mm"] = repr(v / 25.4 if kind == "inch" else 12.7 - v)
    samples = _write_rows(rows, tmp_path / "samples.csv")
    out = tmp_path / "o"
    code = main(["calibrate", *IO, "--samples", str(samples), "--out", str(out)])
    line = _one_line(capsys, code, 3)
    assert "readings in inch?" in line and "count-down" in line, line
    assert not (out / "robot_calibrated.yaml").exists()


def test_w1_the_bound_passes_the_example_by_a_wide_margin() -> None:
    s = load_samples(EXAMPLE)
    prob = Problem(load_robot(ROBOT), load_gauge(GAUGE), part(s, "train"))
    f = fit_lm(prob, loss="cauchy")
    assert rejection(prob, f) is None
    r = prob.residuals(f.x)
    sigma = 1.4826 * np.median(np.abs(r - np.median(r)))
    assert sigma < PHYSICAL_RANGE["residual_sigma_m"] / 10, sigma


# ------------------------------------------------- W2: option ranges, down-weighting
@pytest.mark.parametrize("argv", [
    ["calibrate", "--noise-mm", "1e-300"], ["calibrate", "--noise-mm", "1e6"],
    ["calibrate", "--noise-mm", "1e-20"], ["compare", "--noise-mm", "1e-300"],
    ["check", "--noise-mm", "2"],
    ["calibrate", "--prior-length-mm", "1e-300"], ["check", "--prior-length-mm", "1e4"],
    ["calibrate", "--prior-angle-deg", "45"], ["compare", "--prior-gain-ppm", "1e9"],
    ["calibrate", "--rtol", "0.9"], ["check", "--rtol", "1e-20"],
])
def test_w2_options_outside_their_physical_range(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    extra = ["--out", str(tmp_path / "o")] if argv[0] != "check" else []
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([argv[0], *IO, "--samples", str(EXAMPLE), *extra,
                                   *argv[1:]])
    line = _one_line(capsys, int(str(exc.value.code)), 2)
    assert f"argument {argv[1]}: expected" in line and " in [" in line, line


def test_w2_a_fit_that_down_weights_most_touches_is_rejected(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--noise-mm 0.0002 (allowed, but 5x below the example's 1 um) puts 38% of the
    touches past Cauchy's scale (5 x 0.2 um): the fit converges on the rest and was
    written as accepted. (At 0.0005 it down-weights 11%, at 0.0003 26%.)"""
    out = tmp_path / "o"
    code = main(["calibrate", *IO, "--samples", str(EXAMPLE), "--out", str(out),
                 "--noise-mm", "0.0002"])
    line = _one_line(capsys, code, 3)
    assert "down-weighted 38%" in line and "over 25%" in line, line
    assert not (out / "robot_calibrated.yaml").exists()


@pytest.mark.parametrize("seed", [0, 1])
def test_w2_ten_percent_gross_errors_stay_under_the_share(seed: int) -> None:
    """The bound leaves room: 10% gross errors down-weight about 10%, accepted."""
    s = load_samples(EXAMPLE)
    train, bad = corrupt(part(s, "train"), seed)
    prob = Problem(load_robot(ROBOT), load_gauge(GAUGE), train)
    f = fit_lm(prob, loss="cauchy")
    assert f.weights is not None
    low = f.weights < 0.5
    assert set(train.sample_id[low]) == bad       # the gross errors, and only them
    share = float(np.mean(low))
    assert share <= 0.1 < PHYSICAL_RANGE["downweighted_share"], share
    assert rejection(prob, f) is None


# ------------------------------------------------- W3: never an empty reason
def test_w3_an_impossible_length_is_refused_at_load(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """d_mm: 1e300 once reached the fit (rank 0, "did not converge: ;"): now the robot
    file's physical bound refuses it, naming the line, before any fit."""
    robot = tmp_path / "robot.yaml"
    robot.write_text(ROBOT.read_text().replace("d_mm: 653.5,", "d_mm: 1e300,"))
    code = main(["calibrate", "--robot", str(robot), "--gauge", str(GAUGE), "--samples",
                 str(EXAMPLE), "--out", str(tmp_path / "o")])
    line = _one_line(capsys, code, 2)
    assert "robot.yaml line" in line and "d_mm" in line and "10000 mm" in line, line


def test_w3_the_rejection_reason_is_never_empty() -> None:
    """An engine that stops without a message (scipy at iteration 0) still gets a
    reason: iterations and rank."""
    import dataclasses

    from calib.fit import fit_lm, rejection
    from calib.problem import Problem

    s = load_samples(EXAMPLE)
    prob = Problem(load_robot(ROBOT), load_gauge(GAUGE), part(s, "train"))
    fit = dataclasses.replace(fit_lm(prob, max_nfev=2), converged=False, message="  ")
    why = rejection(prob, fit)
    assert why is not None
    reason = why.split("did not converge:")[1]
    assert "iterations" in reason and "rank" in reason, why


# ------------------------------------------------- W4: screening's share in the budget
def test_w4_the_program_check_allows_for_screening() -> None:
    """43 and 44 touches (33 training) passed the check; screening then took one and the
    fit refused the 32 left. 46 touches (35 training, screening at most 1) pass."""
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGE)
    full = generate_program(nominal, gauge, 46, seed=1)
    for n, refused in ((43, True), (44, True), (46, False)):
        check = program_check(nominal, gauge, Program(full.touches[:n], full.source), seed=1)
        why = " ".join(check.missing)
        assert bool(check.missing) == refused, (n, why)
        if refused:
            assert "screening may reject 1 of the 33 training touches" in why, why


def test_w4_the_fit_says_when_screening_took_the_touches(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """33 training touches of the example (the set-up limits the rank to 32: the fit
    accepts 33, refuses 32); screening (with a threshold every touch exceeds) rejects
    its budget of 1 and the 32 left are refused: the message says screening took them."""
    rows = _rows()
    train = [r for r in rows if r["split"] == "train"][:33]
    assert screening_budget(len(train)) == 1
    samples = _write_rows(train + [r for r in rows if r["split"] == "test"],
                          tmp_path / "s.csv")
    code = main(["calibrate", *IO, "--samples", str(samples), "--out", str(tmp_path / "o"),
                 "--reject-sigma", "1e-9"])
    line = _one_line(capsys, code, 2)
    assert "screening rejected 1 of 33 training touches" in line, line
    assert "32 touches cannot identify" in line, line


# ------------------------------------------------- U3-U5: refusals that help
def test_u3_no_training_touches(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = _rows()
    for r in rows:
        r["split"] = "test"
    samples = _write_rows(rows, tmp_path / "s.csv")
    code = main(["calibrate", *IO, "--samples", str(samples), "--out", str(tmp_path / "o")])
    line = _one_line(capsys, code, 2)
    assert "no training touches" in line and "split" in line, line


def test_u4_check_says_calibrate_would_refuse(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    samples = _write_rows(_rows()[:5], tmp_path / "s.csv")
    code = main(["check", *IO, "--samples", str(samples)])
    out = capsys.readouterr()
    assert code == 2, out.err
    assert "Identifiability" in out.out           # the analysis is still printed
    lines = [line for line in out.err.splitlines() if line.strip()]
    assert len(lines) == 1 and "calibrate would refuse these samples:" in lines[0], out.err
    assert "touches cannot identify" in lines[0], lines


def test_u4_check_passes_what_calibrate_accepts(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", *IO, "--samples", str(EXAMPLE)]) == 0
    assert "would refuse" not in capsys.readouterr().err


@pytest.mark.parametrize("methods", ["", ",", "lm,"])
def test_u5_empty_methods_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     methods: str) -> None:
    code = main(["compare", *IO, "--samples", str(EXAMPLE), "--out", str(tmp_path / "o"),
                 f"--methods={methods}", "--method", "lm"])
    line = _one_line(capsys, code, 2)
    assert "--methods" in line and "empty method name" in line, line
    assert not (tmp_path / "o").exists()


def test_u5_an_empty_sample_id_names_line_and_column(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = _rows()
    rows[3]["sample_id"] = " "
    samples = _write_rows(rows, tmp_path / "s.csv")
    code = main(["calibrate", *IO, "--samples", str(samples), "--out", str(tmp_path / "o")])
    line = _one_line(capsys, code, 2)
    assert "s.csv line 5, column sample_id: empty" in line, line


def test_u5_an_empty_out_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", *IO, "--samples", str(EXAMPLE), "--out", ""])
    line = _one_line(capsys, int(str(exc.value.code)), 2)
    assert "argument --out: expected a folder, got an empty path" in line, line
