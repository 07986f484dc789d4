"""The posterior covariance and noise estimate of an LM fit against the documented MAP
model (calib.fit's module docstring): in prior-scaled coordinates the cost is
|r / sigma|^2 + |c|^2 + |z|^2, so on the identifiable subspace the posterior precision is
A^T A + C^T C + I (A, C the data and constraint rows per prior sigma) and the
unidentifiable directions keep their prior. The whole calib suite passed with the prior
term's sign flipped, the constraint term's sign flipped, the null-space prior negated and
the noise estimate's dof correction reversed, or the fresh posterior's (``dialcal check``)
rows scaled by 1/sigma instead of sigma (benchmarks/mutation.py on calib/fit.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import yaml

from calib.fit import Fit, fit_lm
from calib.gauge import load_gauge
from calib.objective import MapObjective
from calib.problem import Problem
from tests.conftest import GAUGES, part, scenario

# The covariance uses the sigma estimated from the residuals before the final re-estimate
# that Fit.noise_estimated_m reports (same residuals, a dof from this covariance). In
# correlation units, measured: 1.6e-3 (plain gauge, sigma 1.8 um) and 3.3e-2 (the
# perpendicular gauge, whose moved face the scenario's touches do not fit: sigma 45 um),
# against 0.26 when the prior term's sign flips (the weakest identifiable direction has
# a data precision of ~7.6) and > 1 when the constraint term's does.
TOL = {False: 1e-2, True: 0.1}


def _perpendicular_gauge(tmp_path: Path) -> Path:
    data = yaml.safe_load((GAUGES / "plate_block_angles.yaml").read_text())
    data["faces"][2]["normal"] = [-1, 0, 0]
    data["constraints"].append({"type": "perpendicular", "faces": ["plate", "angle_a"]})
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _fit(tmp_path: Path, constrained: bool) -> tuple[Problem, Fit]:
    sc = scenario("plate_block_angles", 1)
    g = load_gauge(_perpendicular_gauge(tmp_path)) if constrained else sc.gauge
    pb = Problem(sc.nominal, g, part(sc.samples, "train"), noise=1e-6)
    return pb, fit_lm(pb, noise=1e-6)


@pytest.mark.parametrize("constrained", [False, True])
def test_posterior_is_the_inverse_map_hessian(tmp_path: Path, constrained: bool) -> None:
    pb, f = _fit(tmp_path, constrained)
    assert f.converged and f.cov is not None
    idx = pb.space.free_index
    sig = pb.space.sigma[idx]
    cov_z = f.cov[np.ix_(idx, idx)] / np.outer(sig, sig)
    basis, null = f.ident.basis, f.ident.null_basis
    _, jac = pb.jacobian(f.x)
    _, jac_c = pb.constraint_residuals(f.x)
    a = (jac[:, idx] * sig / f.noise_estimated_m) @ basis
    c = (jac_c[:, idx] * sig) @ basis
    assert c.shape[0] == (1 if constrained else 0)
    h = a.T @ a + c.T @ c + np.eye(basis.shape[1])
    want = scipy.linalg.cho_solve(scipy.linalg.cho_factor(h), np.eye(h.shape[0]))
    d = np.sqrt(np.diag(want))
    cov_w = basis.T @ cov_z @ basis
    err = (cov_w - want) / np.outer(d, d)
    assert np.abs(err).max() < TOL[constrained]
    # the same posterior evaluated afresh at x (the path of `dialcal check`): no fit
    # history, this sigma, the formula to rounding
    fresh, _ = MapObjective(pb, f.ident, f.noise_estimated_m).posterior(f.x)
    fresh_w = basis.T @ (fresh[np.ix_(idx, idx)] / np.outer(sig, sig)) @ basis
    assert np.abs((fresh_w - want) / np.outer(d, d)).max() < 1e-6
    if constrained:
        # along the stiff row (1 urad) the variance is tiny and invisible in the
        # correlation units above: compare it on its own
        u = c[0] / np.linalg.norm(c[0])
        assert float(u @ cov_w @ u) == pytest.approx(float(u @ want @ u), rel=0.1)
    # unidentifiable directions: their prior, unit variance in z, uncorrelated
    assert null.shape[1] > 0
    np.testing.assert_allclose(null.T @ cov_z @ null, np.eye(null.shape[1]), atol=1e-9)
    np.testing.assert_allclose(basis.T @ cov_z @ null, 0.0, atol=1e-9)
    # held parameters have no variance
    held = np.flatnonzero(~pb.space.free)
    assert np.all(f.cov[held] == 0.0) and np.all(f.cov[:, held] == 0.0)


def test_noise_estimate_is_dof_corrected(tmp_path: Path) -> None:
    """sigma_hat = sqrt(sum r^2 / (N - dof)), dof = trace((A^T A + I)^-1 A^T A), the
    effective number of fitted parameters (a prior-held direction fits nothing)."""
    pb, f = _fit(tmp_path, constrained=False)
    idx = pb.space.free_index
    sig = pb.space.sigma[idx]
    r, jac = pb.jacobian(f.x)
    a = (jac[:, idx] * sig / f.noise_estimated_m) @ f.ident.basis
    h_data = a.T @ a
    dof = float(np.trace(np.linalg.solve(h_data + np.eye(h_data.shape[0]), h_data)))
    assert 10 < dof < f.ident.rank + 1e-9
    want = np.sqrt(np.sum(r**2) / (r.size - dof))
    assert f.noise_estimated_m == pytest.approx(want, rel=1e-3)
