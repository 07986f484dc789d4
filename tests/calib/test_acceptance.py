"""Issue 10, item 8: a fit that did not converge, or whose parameters left their
physical range, is never written as robot_calibrated.yaml; calibrate and compare exit
3 then (2 is bad input); every robot YAML written loads back with the same parameters."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

import rig.cli
from calib.fit import PHYSICAL_RANGE, fit_lm, out_of_range, rejection
from calib.gauge import load_gauge
from calib.problem import Prior, Problem
from calib.report import build_report, evaluate, inputs_block, method_entry, write_results
from calib.robot import load_robot
from calib.samples import load_samples
from rig.cli import EXIT_REJECTED, main
from tests.conftest import GAUGES, ROBOT, ROOT, part

EXAMPLE = ROOT / "examples" / "plate_block_angles"
GAUGE = GAUGES / "plate_block_angles.yaml"
SAMPLES = EXAMPLE / "samples.csv"


def _problem(prior: Prior | None = None) -> Problem:
    s = load_samples(SAMPLES)
    return Problem(load_robot(ROBOT), load_gauge(GAUGE), part(s, "train"),
                   prior=prior or Prior())


def test_physical_range_names_what_left_it() -> None:
    prob = _problem()
    sp = prob.space
    x = sp.nominal.copy()
    assert out_of_range(prob, x) == []
    idx = {n: i for i, n in enumerate(sp.names)}
    x[idx["a2"]] += 0.025                       # 25 mm: a wrong nominal model
    x[idx["theta3"]] += np.radians(3.0)         # 3 deg
    x[idx["indicator_gain"]] = 0.05             # 5% span error
    x[idx["plate.offset"]] += 0.15              # fixture 150 mm away (20 x its 5 mm prior)
    bad = out_of_range(prob, x)
    assert {b.split()[0] for b in bad} == {"theta3", "a2", "indicator_gain", "plate.offset"}
    assert "a2 change +25 mm beyond +-20 mm" in bad
    # inside the range: 19 mm, 1.9 deg, 1.9% are accepted
    y = sp.nominal.copy()
    y[idx["a2"]] += 0.019
    y[idx["theta3"]] += np.radians(1.9)
    y[idx["indicator_gain"]] = 0.019
    assert out_of_range(prob, y) == []
    # the -149 mm tool of the issue: not a tool
    z = sp.nominal.copy()
    z[idx["tool_length"]] = -0.149
    assert any("tool_length -149 mm is not positive" in b for b in out_of_range(prob, z))
    # a looser prior widens the range to 20 prior sigmas: 25 mm is fine with 5 mm sigma
    loose = _problem(Prior(length=5e-3))
    assert any(b.startswith("theta3") for b in out_of_range(loose, x))
    assert not any(b.startswith("a2") for b in out_of_range(loose, x))
    assert PHYSICAL_RANGE["prior_sigmas"] * 5e-3 == pytest.approx(0.1)


def _args(robot: Path, out: Path, *more: str) -> list[str]:
    return ["--robot", str(robot), "--gauge", str(GAUGE), "--samples", str(SAMPLES),
            "--out", str(out), "--reject-sigma", "0", *more]


def _wrong_robot(tmp: Path, mm: float = 40.0) -> Path:
    """The nominal model with a2 40 mm off: the fit 'corrects' a2 by -39 mm."""
    d = yaml.safe_load(ROBOT.read_text())
    d["joints"][1]["a_mm"] += mm
    path = tmp / "wrong.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def test_calibrate_refuses_a_fit_outside_the_physical_range(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "robot_calibrated.yaml").write_text("# an earlier run's result\n")
    rc = main(["calibrate", *_args(_wrong_robot(tmp_path), out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == EXIT_REJECTED == 3
    assert len(err) == 1 and "a2 change -39" in err[0] and "no robot_calibrated.yaml" in err[0]
    assert not (out / "robot_calibrated.yaml").exists()
    assert (out / "robot_calibrated.yaml.stale").read_text() == "# an earlier run's result\n"
    report = json.loads((out / "report.json").read_text())
    assert report["result"]["accepted"] is False and "a2" in report["result"]["reason"]


def test_calibrate_refuses_a_fit_that_did_not_converge(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    real = fit_lm

    def starved(*a: Any, **k: Any) -> Any:
        return real(*a, **{**k, "max_nfev": 2})     # LM stopped by its budget

    monkeypatch.setattr(rig.cli, "fit_lm", starved)
    rc = main(["calibrate", *_args(ROBOT, tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3 and len(err) == 1 and "did not converge" in err[0], err
    assert not (tmp_path / "o" / "robot_calibrated.yaml").exists()


def test_compare_exits_3_when_the_chosen_method_did_not_converge(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["compare", *_args(ROBOT, tmp_path / "pso", "--methods", "lm,pso",
                                 "--method", "pso")])
    err = capsys.readouterr().err.strip().splitlines()
    rows = json.loads((tmp_path / "pso" / "comparison.json").read_text())
    assert [r["converged"] for r in rows[1:]] == [True, False]   # PSO: budget reached
    assert rc == 3 and len(err) == 1 and "pso" in err[0] and "did not converge" in err[0]
    assert not (tmp_path / "pso" / "robot_calibrated.yaml").exists()
    # the same comparison, LM chosen: a good result, exit 0
    assert main(["compare", *_args(ROBOT, tmp_path / "lm", "--methods", "lm,pso",
                                   "--method", "lm")]) == 0
    assert load_robot(tmp_path / "lm" / "robot_calibrated.yaml").tool.length > 0


@pytest.mark.parametrize("loss", ["linear", "cauchy"])
def test_written_robot_yaml_loads_back(tmp_path: Path, loss: str) -> None:
    prob = _problem()
    s = load_samples(SAMPLES)
    test = prob.with_samples(part(s, "test"))
    f = fit_lm(prob, loss=loss)
    assert rejection(prob, f) is None
    ev = evaluate(prob, test, f)
    report = build_report(prob, f.ident, {"lm": method_entry(prob, f, ev)},
                          inputs_block(ROBOT, GAUGE, SAMPLES, len(prob.samples), len(test.samples),
                                       "split column"))
    _, yml = write_results(tmp_path, prob, f, report, "lm")
    assert yml is not None
    back = load_robot(yml)
    want = prob.robot_at(f.x)
    np.testing.assert_allclose(back.kin_vector(), want.kin_vector(), rtol=0, atol=1e-9)
    assert back.hayati == want.hayati
    np.testing.assert_allclose(back.joint_limits, want.joint_limits, rtol=0, atol=1e-9)
    assert back.tool.ball_radius == pytest.approx(want.tool.ball_radius, abs=1e-9)
    # and it calibrates again as a nominal model: the same residuals
    np.testing.assert_allclose(
        Problem(back, prob.gauge, prob.samples).residuals(
            np.concatenate([back.kin_vector(), f.x[len(back.kin_vector()):]])),
        prob.residuals(f.x), rtol=0, atol=1e-9)
