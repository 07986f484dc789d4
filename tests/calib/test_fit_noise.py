"""The auto-noise loop of LM (issue 11 item 10b): it iterates to a stated relative
tolerance with a cap, says in the Fit whether the noise settled, and its final cost is
weighted with the sigma the fit used."""

from __future__ import annotations

import numpy as np
import pytest

import calib.fit
from calib.fit import NOISE_RTOL, Fit, fit_lm
from calib.objective import MapObjective
from calib.problem import Problem
from tests.conftest import part, scenario


def _train(noise: float) -> Problem:
    sc = scenario("plate_block_angles", 1)
    return Problem(sc.nominal, sc.gauge, part(sc.samples, "train"), noise=noise)


def _used_sigma_is_consistent(pb: Problem, fit: Fit) -> None:
    """The Fit's noise_m weighted its estimate: a fit at that fixed sigma lands on the
    same x (to 1e-4 prior sigma: LM's stopping tolerance on the weakest directions
    leaves ~2e-6; the old loop's unused sigma put x 0.15 prior sigma away), and the last
    cost is the objective's cost there under noise_m."""
    fixed = fit_lm(pb, ident=fit.ident, noise=fit.noise_m)
    scale = pb.space.sigma
    assert np.max(np.abs(fixed.x - fit.x) / scale) < 1e-4
    obj = MapObjective(pb, fit.ident, fit.noise_m)
    assert fit.cost_history[-1] == pytest.approx(obj.cost(obj.w_of(fit.x)), rel=1e-9)


def test_auto_noise_settles_to_the_stated_tolerance() -> None:
    """Started 1.3x off (2.3 um against 1.76 um), the loop used to stop at once (within
    its 1.5x band) and weight the fit with 2.3 um; now the sigma the fit used and the
    one its residuals show agree to NOISE_RTOL."""
    pb = _train(2.3e-6)
    fit = fit_lm(pb, noise="auto")
    assert fit.converged and fit.noise_settled
    assert abs(fit.noise_estimated_m / fit.noise_m - 1.0) < 2 * NOISE_RTOL
    assert 1.5e-6 < fit.noise_m < 2.0e-6
    _used_sigma_is_consistent(pb, fit)


def test_far_start_settles_and_reports_the_sigma_it_used() -> None:
    """Started 10 mm off (5+ rounds: it used to stop after 4 with a sigma it then
    reported and costed but never fitted with), the fit settles and its noise_m, x and
    final cost belong together."""
    pb = _train(1e-2)
    fit = fit_lm(pb, noise="auto")
    assert fit.noise_settled
    assert abs(fit.noise_estimated_m / fit.noise_m - 1.0) < 2 * NOISE_RTOL
    _used_sigma_is_consistent(pb, fit)


def test_a_noise_that_does_not_settle_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    """At the round cap the Fit says the noise did not settle (and by how much), and
    still reports and costs the sigma it fitted with, not the unused next estimate."""
    monkeypatch.setattr(calib.fit, "NOISE_ROUNDS", 2)
    pb = _train(1e-3)
    fit = fit_lm(pb, noise="auto")
    assert not fit.noise_settled
    assert "noise did not settle in 2 rounds" in fit.message
    assert abs(fit.noise_estimated_m / fit.noise_m - 1.0) > 0.5
    _used_sigma_is_consistent(pb, fit)
    assert fit_lm(pb, noise=2e-6).noise_settled   # a fixed noise has nothing to settle
