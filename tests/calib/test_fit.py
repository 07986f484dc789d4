"""LM recovery of a known truth, predicted vs true accuracy, one-face boundedness."""

from __future__ import annotations

import numpy as np
import pytest

from calib.fit import Fit, fit_lm
from calib.poses import workspace_poses
from calib.problem import Problem
from calib.report import Evaluation, evaluate
from calib.synthetic import Scenario
from tests.conftest import part, scenario


def _run(sc: Scenario) -> tuple[Evaluation, Fit]:
    s = sc.samples
    train = Problem(sc.nominal, sc.gauge, part(s, "train"))
    test = train.with_samples(part(s, "test"))
    fit = fit_lm(train)
    ev = evaluate(train, test, fit, truth=sc.truth.robot,
                  workspace_q=workspace_poses(sc.nominal, 300, seed=2))
    return ev, fit


@pytest.mark.parametrize("seed", [1, 2])
def test_recovery_on_reference_setup(seed: int) -> None:
    """Issue 2, acceptance 3: about 2 mm before, <= 0.03 mm RMS aligned after."""
    sc = scenario("plate_block_angles", seed)
    assert np.sum(sc.samples.split == "train") == 160
    assert np.sum(sc.samples.split == "test") == 40
    ev, fit = _run(sc)
    assert fit.converged
    assert ev.true_error is not None
    at_test = ev.true_error["test_touches"]
    assert at_test["before"]["aligned_rms_mm"] > 1.0
    assert at_test["after"]["aligned_rms_mm"] <= 0.03
    # the raw and workspace figures are reported beside it
    for key in ("raw_rms_mm", "raw_max_mm", "aligned_max_mm"):
        assert np.isfinite(at_test["after"][key])
    ws = ev.true_error["workspace"]["after"]
    assert ws["aligned_rms_mm"] < ev.true_error["workspace"]["before"]["aligned_rms_mm"] / 5
    # held-out residuals reach the noise floor (1 um noise + ~3 um repeatability)
    assert ev.residuals["after"]["test"]["rmse_mm"] < 0.006


@pytest.mark.parametrize(("patch", "tilt"), [(None, 40.0), ((100.0, 35.0), 30.0)],
                         ids=["whole-faces", "patches"])
def test_predicted_accuracy_agrees_with_truth_within_factor_2(
    patch: tuple[float, float] | None, tilt: float
) -> None:
    """The posterior covariance predicts the aligned held-out 3-D error.

    One seed's held-out error is a single draw dominated by a few weak directions
    (over 8 seeds the per-seed ratio predicted/true ranged 0.7-2.3), so the claim that
    the prediction is calibrated is tested on the RMS over four independent truths.
    """
    pred, true = [], []
    for seed in range(4):
        ev, _ = _run(scenario("plate_block_angles", 10 + seed, patch=patch, tilt=tilt))
        assert ev.true_error is not None
        pred.append(ev.predicted["test_touches"]["aligned_rms_mm"])
        true.append(ev.true_error["test_touches"]["after"]["aligned_rms_mm"])
    ratio = float(np.sqrt(np.mean(np.square(pred)) / np.mean(np.square(true))))
    assert 0.5 <= ratio <= 2.0, (pred, true)


def test_one_face_stays_bounded_and_says_why() -> None:
    """The paper's set-up: residuals reach the noise floor, true error does not."""
    from calib.identifiability import warnings_for

    sc = scenario("single_face", 1, n_train=120, n_test=35)
    ev, fit = _run(sc)
    assert ev.true_error is not None
    for key in ("test_touches", "workspace"):
        d = ev.true_error[key]
        assert d["after"]["aligned_rms_mm"] <= d["before"]["aligned_rms_mm"]
    assert ev.residuals["after"]["test"]["rmse_mm"] < 0.01
    # the residual is at the noise floor, the workspace error is not: the prediction says so
    assert ev.predicted["workspace"]["aligned_rms_mm"] > 50 * ev.residuals["after"]["test"][
        "rmse_mm"]
    train = Problem(sc.nominal, sc.gauge, part(sc.samples, "train"))
    assert any("one face only" in w for w in warnings_for(train, fit.ident))


def test_budget_exhausted_is_reported_not_hidden() -> None:
    sc = scenario("plate_block_angles", 1)
    train = Problem(sc.nominal, sc.gauge, part(sc.samples, "train"))
    fit = fit_lm(train, max_nfev=2)
    assert not fit.converged
    assert fit.message
    # it does not pretend the start point is a result either: it moved, and says it stopped
    assert not np.array_equal(fit.x, train.space.nominal)


def test_fit_is_deterministic() -> None:
    sc = scenario("plate_block_angles", 1)
    train = Problem(sc.nominal, sc.gauge, part(sc.samples, "train"))
    np.testing.assert_array_equal(fit_lm(train).x, fit_lm(train).x)


def test_cost_history_decreases() -> None:
    sc = scenario("plate_block_angles", 1)
    train = Problem(sc.nominal, sc.gauge, part(sc.samples, "train"))
    fit = fit_lm(train, noise=5e-6)
    assert fit.cost_history[-1] < 1e-3 * fit.cost_history[0]
    assert len(fit.cost_history) >= 3
    assert fit.rms_history_mm[-1] < 0.01 < fit.rms_history_mm[0]
