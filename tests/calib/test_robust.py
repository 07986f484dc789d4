"""Issue 10, item 16: gross reading errors (0.2-0.5 mm, inside the indicator's range: a
ball slipping off an edge, a bump) in 10% of the training touches. The robust loss
(Cauchy by IRLS, :mod:`calib.fit`) keeps the held-out aligned 3-D error <= 0.02 mm
where least squares gave 0.1-0.3 mm, costs < 5% on clean data, and is what
``dialcal calibrate`` and ``compare`` use by default."""

from __future__ import annotations

import json
from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from calib.estimators import Context, fit
from calib.fit import DEFAULT_LOSS, NOISE_RTOL, Fit, fit_lm, loss_rho
from calib.gauge import load_gauge
from calib.identifiability import analyse
from calib.problem import Problem
from calib.report import evaluate
from calib.robot import Robot, load_robot
from calib.samples import Samples, load_samples, save_samples
from rig.cli import main
from tests.conftest import GAUGES, ROBOT, ROOT, part, scenario

EXAMPLE = ROOT / "examples" / "plate_block_angles"
GAUGE = GAUGES / "plate_block_angles.yaml"


def corrupt(train: Samples, seed: int, fraction: float = 0.1) -> tuple[Samples, set[str]]:
    """10% of the rows (seeded) get +-0.2..0.5 mm added to their reading."""
    rng = np.random.default_rng(seed)
    n = len(train)
    k = round(fraction * n)
    rows = rng.choice(n, k, replace=False)
    reading = train.reading.copy()
    reading[rows] += rng.choice([-1.0, 1.0], k) * rng.uniform(0.2e-3, 0.5e-3, k)
    return replace(train, reading=reading), {str(train.sample_id[i]) for i in rows}


@cache
def _example() -> tuple[Problem, Problem, Robot]:
    s = load_samples(EXAMPLE / "samples.csv")
    train = Problem(load_robot(ROBOT), load_gauge(GAUGE), part(s, "train"))
    return train, train.with_samples(part(s, "test")), load_robot(
        EXAMPLE / "true_robot.yaml")


def _error(train: Problem, test: Problem, f: Fit, truth: Robot) -> float:
    ev = evaluate(train, test, f, truth=truth)
    assert ev.true_error is not None
    return float(ev.true_error["test_touches"]["after"]["aligned_rms_mm"])


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_ten_percent_gross_errors_on_the_example(seed: int) -> None:
    train, test, truth = _example()
    clean = fit_lm(train)
    bad, ids = corrupt(train.samples, seed)
    prob = train.with_samples(bad)
    plain = fit_lm(prob)
    robust = fit_lm(prob, loss=DEFAULT_LOSS)
    assert robust.converged and robust.loss == "cauchy"
    # least squares is dragged away (measured 0.10-0.28 mm), the robust fit is not
    assert _error(prob, test, plain, truth) > 0.05
    assert _error(prob, test, robust, truth) <= 0.02
    # it down-weights exactly the corrupted touches (at most two good ones beside them)
    assert robust.weights is not None
    low = {str(i) for i in bad.sample_id[robust.weights < 0.5]}
    assert ids <= low and len(low - ids) <= 2, (sorted(ids), sorted(low))
    # the noise re-estimate (MAD) stays at the clean level; the RMS one is 50x off
    assert 0.7 < robust.noise_estimated_m / clean.noise_estimated_m < 1.5
    assert plain.noise_estimated_m > 20 * clean.noise_estimated_m


def test_clean_data_costs_less_than_five_percent() -> None:
    """On the example and over six synthetic truths (RMS: one truth's held-out error is a
    single draw; per truth the ratio was 0.92-1.24, a 3-4 sigma touch of high leverage
    weighing 0.6-0.7)."""
    train, test, truth = _example()
    assert _error(train, test, fit_lm(train, loss=DEFAULT_LOSS), truth) <= 1.05 * _error(
        train, test, fit_lm(train), truth)
    plain, robust = [], []
    for seed in range(1, 7):
        sc = scenario("plate_block_angles", seed)
        s = sc.samples
        tr = Problem(sc.nominal, sc.gauge, part(s, "train"))
        te = tr.with_samples(part(s, "test"))
        plain.append(_error(tr, te, fit_lm(tr), sc.truth.robot))
        robust.append(_error(tr, te, fit_lm(tr, loss=DEFAULT_LOSS), sc.truth.robot))
    ratio = float(np.sqrt(np.mean(np.square(robust)) / np.mean(np.square(plain))))
    assert ratio <= 1.05, (plain, robust)


def test_irls_reaches_the_robust_optimum_with_a_quadratic_prior() -> None:
    """The IRLS fixed point is a stationary point of data_cost (robust) + |c|^2 + |w|^2
    (prior quadratic), the objective the other estimators minimise."""
    train, _, _ = _example()
    bad, _ = corrupt(train.samples, 0)
    prob = train.with_samples(bad)
    ident = analyse(prob)
    f = fit_lm(prob, ident=ident, noise=5e-6, loss="cauchy")
    ctx = Context(prob, ident, 5e-6, "cauchy")
    w = ident.basis.T @ prob.space.z_from_x(f.x)
    g = ctx.objective.cost_and_grad(w)[1]
    g0 = ctx.objective.cost_and_grad(np.zeros_like(w))[1]
    assert np.linalg.norm(g) < 1e-4 * np.linalg.norm(g0)  # IRLS stops at weights to 1e-4
    # and it is not the least-squares point: there the robust gradient is large
    ls = fit_lm(prob, ident=ident, noise=5e-6)
    g_ls = ctx.objective.cost_and_grad(ident.basis.T @ prob.space.z_from_x(ls.x))[1]
    assert np.linalg.norm(g_ls) > 100 * np.linalg.norm(g), (np.linalg.norm(g_ls), np.linalg.norm(g))


@pytest.mark.parametrize("loss", ["soft_l1", "huber", "cauchy"])
def test_loss_weight_is_the_derivative_of_rho(loss: str) -> None:
    u = np.linspace(-30.0, 30.0, 241)
    rho, drho = loss_rho(u, loss)
    h = 1e-6
    z = u * u
    num = (loss_rho(np.sqrt(z + h), loss)[0] - loss_rho(np.sqrt(np.maximum(z - h, 0)), loss)[0])
    np.testing.assert_allclose(drho[z > h], (num / (2 * h))[z > h], rtol=1e-5)
    assert np.all((drho > 0) & (drho <= 1.0)) and rho[len(u) // 2] == 0.0


def test_sckf_lm_and_lm_use_the_loss_the_others_say_they_do_not() -> None:
    train, test, truth = _example()
    bad, _ = corrupt(train.samples, 1)
    prob = replace(train.with_samples(bad), noise=5e-6)  # as compare weighs (5 um)
    ident = analyse(prob)
    for m in ("lm", "sckf+lm"):
        f = fit(prob, m, ident=ident, loss="cauchy")
        assert f.loss == "cauchy" and f.converged, m
        assert _error(prob, test, f, truth) <= 0.02, m
        plain = fit(prob, m, ident=ident)
        assert plain.loss == "linear" and _error(prob, test, plain, truth) > 0.05, m
    assert fit(prob, "ekf", ident=ident, loss="cauchy").loss == "linear"


def _corrupt_file(tmp: Path, seed: int = 0) -> tuple[Path, set[str]]:
    s = load_samples(EXAMPLE / "samples.csv")
    assert s.split is not None
    is_train = np.asarray(s.split == "train", dtype=bool)
    bad, ids = corrupt(s.subset(is_train), seed)
    reading = s.reading.copy()
    reading[is_train] = bad.reading
    path = tmp / "samples.csv"
    save_samples(replace(s, reading=reading), path)
    return path, ids


def _args(samples: Path, out: Path) -> list[str]:
    return ["--robot", str(ROBOT), "--gauge", str(GAUGE), "--samples", str(samples),
            "--truth", str(EXAMPLE / "true_robot.yaml"), "--out", str(out)]


@pytest.mark.parametrize("command", ["calibrate", "compare"])
def test_cli_is_robust_by_default_and_reports_it(tmp_path: Path, command: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    samples, ids = _corrupt_file(tmp_path)
    extra = ["--methods", "lm,sckf+lm,ekf,sa,pso,de", "--method", "sckf+lm"] \
        if command == "compare" else []
    assert main([command, *_args(samples, tmp_path / "robust"), *extra]) == 0
    shown = " ".join(capsys.readouterr().out.split())     # rich wraps long lines
    rep = json.loads((tmp_path / "robust" / "report.json").read_text())
    # README: a rejected touch is named, with its residual, on the screen and in the report
    screened = rep["screening"]["rejected_train"] + rep["screening"]["rejected_test"]
    assert screened and {e["sample_id"] for e in screened} <= ids
    for e in rep["screening"]["rejected_train"]:
        assert (f"rejected training touch {e['sample_id']}: residual "
                f"{e['residual_mm']:+.4f} mm, over 6 robust sigma") in shown, shown
    method = "lm" if command == "calibrate" else "sckf+lm"
    entry = rep["methods"][method]
    assert entry["loss"]["name"] == "cauchy" and 0 < entry["loss"]["scale_mm"] < 0.05
    assert entry["loss"]["scale_sigmas"] == 5          # README: scale 5 robust sigmas
    if command == "compare":   # README: EKF, SA, PSO and DE stay least squares, say so
        for quadratic in ("ekf", "sa", "pso", "de"):
            assert rep["methods"][quadratic]["loss"] == {
                "name": "linear", "scale_mm": None, "scale_sigmas": None,
                "downweighted": []}, quadratic
    err = entry["true_error"]["test_touches"]["after"]["aligned_rms_mm"]
    assert err <= 0.02
    # what screening (at most 5%) did not reject, the loss down-weighted, with weights
    rejected = {e["sample_id"] for e in rep["screening"]["rejected_train"]}
    low = {e["sample_id"]: e for e in entry["loss"]["downweighted"]}
    assert ids - rejected <= set(low)
    assert all(e["weight"] < 0.5 and abs(e["residual_mm"]) > 0.1
               for k, e in low.items() if k in ids)
    assert rep["result"]["accepted"] is True
    # --loss linear: what it was before
    assert main([command, *_args(samples, tmp_path / "plain"), *extra, "--loss", "linear"]) == 0
    plain = json.loads((tmp_path / "plain" / "report.json").read_text())["methods"][method]
    assert plain["loss"] == {"name": "linear", "scale_mm": None, "scale_sigmas": None,
                             "downweighted": []}
    assert plain["true_error"]["test_touches"]["after"]["aligned_rms_mm"] > 2 * err


def test_a_robust_scale_that_jumps_between_two_values_still_settles(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The robust scale is a median (1.4826 MAD): between two rounds it can jump between
    two neighbouring residuals and back, a 2-cycle the weights follow (seen on the
    rigid-joint twin session of tests/rig/test_end_to_end.py, seed 3: 1.3798 / 1.3820
    um, the weights changing by 4.3e-4 for 800 rounds). Here the estimate is made to
    alternate by +-0.2 % on every call: the fit re-estimates the scale for its first
    rounds only, then holds it, and the weights settle (a majorise-minimise descent at a
    fixed scale) and the fit is converged."""
    from calib.objective import MapObjective

    estimate = MapObjective.noise_estimate
    calls = [0]

    def jumping(self: MapObjective, x: np.ndarray, dof: float) -> float:
        calls[0] += 1
        return float(estimate(self, x, dof)) * (1.0 + 0.002 * (-1) ** calls[0])

    monkeypatch.setattr(MapObjective, "noise_estimate", jumping)
    train, _, _ = _example()
    bad, _ = corrupt(train.samples, 0)
    f = fit_lm(train.with_samples(bad), loss="cauchy")
    assert f.converged and "settled after" in f.message, f.message
    # held, not settled: the message says so, and noise_settled follows the residuals
    assert "robust scale held" in f.message, f.message
    agree = abs(f.noise_estimated_m / f.noise_m - 1.0) < NOISE_RTOL
    assert f.noise_settled == agree, (f.noise_settled, f.noise_estimated_m, f.noise_m)


def test_a_robust_fit_at_a_fixed_sigma_takes_its_covariance_from_the_residuals() -> None:
    """Under a robust loss with a fixed weighting sigma the covariance follows the sigma
    the residuals show, not the one assumed (before, a 5 um assumption scaled M6's
    predicted error to twice the twin's 2.3 um touches'): assuming 5 or 20 um changes
    the covariance by what the weights change, not by the 16x the assumption would (in
    the coordinates the touches determine; the prior holds the others either way)."""
    sc = scenario("plate_block_angles", 3)
    prob = Problem(sc.nominal, sc.gauge, part(sc.samples, "train"))
    f5, f20 = (fit_lm(prob, noise=s, loss="cauchy") for s in (5e-6, 20e-6))
    assert f5.noise_estimated_m < 0.5 * 5e-6, f5.noise_estimated_m
    assert f5.cov is not None and f20.cov is not None
    d5, d20 = np.diag(f5.cov), np.diag(f20.cov)
    ratio = float(np.max(d20[d5 > 0] / d5[d5 > 0]))
    assert ratio < 1.3, ratio            # 1.10 here; 15.6 with the assumed sigma
