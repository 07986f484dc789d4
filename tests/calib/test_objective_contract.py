"""The MAP objective's contract, each part against an independent computation (issue 11
item 14: the survivors of ``benchmarks/mutation.py --modules calib/objective.py``).

The robust losses against the formulas scipy.optimize.least_squares documents, the noise
estimates and the SPD inverse by hand, the per-touch rows of the sequential filters and
the batched constraint rows against :class:`~calib.problem.Problem` directly, the stylus
rows and the predicted error against finite differences of the forward kinematics, the
gradient (prior term at a non-zero w) against finite differences of the cost, and the
posterior with explicit weights against the information matrix written out by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.errors import FitError
from calib.identifiability import analyse
from calib.objective import (
    LOSSES,
    MapObjective,
    loss_rho,
    robust_noise,
    robust_sigma,
    spd_inverse,
)
from calib.problem import Problem
from tests.calib.test_objective import _objective, _perpendicular_problem
from tests.conftest import gauge, part, scenario

# z on both sides of 1, exactly 1, and between 1 and 2 (where a huber kink at 2 differs)
Z = np.array([0.0, 0.04, 0.5, 1.0, 1.5, 4.0, 9.0, 30.0])

#: scipy.optimize.least_squares' documented rho(z) per loss
RHO = {
    "linear": lambda z: z,
    "soft_l1": lambda z: 2.0 * ((1.0 + z) ** 0.5 - 1.0),
    "huber": lambda z: np.array([zi if zi <= 1.0 else 2.0 * zi**0.5 - 1.0 for zi in z]),
    "cauchy": lambda z: np.log(1.0 + z),
}


# ----------------------------------------------------------------- the losses
@pytest.mark.parametrize("loss", LOSSES)
def test_loss_rho_is_scipys_documented_rho_and_its_derivative(loss: str) -> None:
    """rho(z) at z = u^2 is the documented formula (u of either sign), and rho'(z) the
    central difference of that formula (one-sided at z = 0; at huber's kink z = 1 both
    sides have slope 1)."""
    u = np.sqrt(Z) * np.where(np.arange(Z.size) % 2 == 0, 1.0, -1.0)
    rho, drho = loss_rho(u, loss)
    assert rho.shape == drho.shape == Z.shape
    np.testing.assert_allclose(rho, RHO[loss](Z), rtol=1e-12, atol=1e-15)
    h = 1e-6
    lo = np.maximum(Z - h, 0.0)
    fd = (RHO[loss](Z + h) - RHO[loss](lo)) / (Z + h - lo)
    np.testing.assert_allclose(drho, fd, rtol=2e-6)


def test_loss_rho_of_integer_residuals_is_float() -> None:
    """Integer residuals give float rho and rho' (the annotation's FloatArray)."""
    for loss in LOSSES:
        rho, drho = loss_rho(np.array([0, 1, 2, 3]), loss)
        assert rho.dtype == np.float64 and drho.dtype == np.float64, loss


def test_an_unknown_loss_names_the_known_ones(tmp_path: Path) -> None:
    """Both the function and the objective reject a loss scipy does not have, naming the
    four it does."""
    known = r"unknown loss 'l2' \(known: linear, soft_l1, huber, cauchy\)"
    with pytest.raises(FitError, match=known):
        loss_rho(np.ones(3), "l2")
    with pytest.raises(FitError, match=known):
        MapObjective(_perpendicular_problem(tmp_path, n=12), loss="l2")


# ----------------------------------------------------------------- noise, inverse
def test_robust_sigma_is_1_4826_mad_by_hand() -> None:
    """An asymmetric sample with a gross error: median 4, absolute deviations
    3, 2, 0, 3, 26 (median 3): sigma = 1.4826 * 3, the 30 does not inflate it."""
    r = np.array([1.0, 2.0, 4.0, 7.0, 30.0])
    assert robust_sigma(r) == pytest.approx(1.4826 * 3.0, rel=1e-15)


def test_robust_noise_corrects_for_the_fitted_degrees_of_freedom() -> None:
    """sqrt(N / (N - dof)) with N = 5: dof 2 gives sqrt(5/3); past N - 1 the
    denominator is floored at 1 (dof 4.5: sqrt(5)); a constant sample floors at 1 nm."""
    r = np.array([1.0, 2.0, 4.0, 7.0, 30.0]) * 1e-6
    mad = 1.4826 * 3e-6
    assert robust_noise(r, 2.0) == pytest.approx(mad * np.sqrt(5 / 3), rel=1e-12)
    assert robust_noise(r, 4.5) == pytest.approx(mad * np.sqrt(5.0), rel=1e-12)
    assert robust_noise(np.full(6, 3e-6), 1.0) == 1e-9


def test_spd_inverse_of_empty_and_scalar_matrices_and_bad_ones() -> None:
    """A 0 x 0 information (rank 0) inverts to 0 x 0, a 1 x 1 to its reciprocal; a
    non-SPD or non-finite matrix is a FitError naming what and the size."""
    assert spd_inverse(np.zeros((0, 0)), "empty").shape == (0, 0)
    np.testing.assert_allclose(spd_inverse(np.array([[4.0]]), "one"), [[0.25]], rtol=1e-15)
    with pytest.raises(FitError, match=r"^tilt: the information matrix \(2 x 2\) is not "
                                       r"positive definite \("):
        spd_inverse(np.array([[1.0, 2.0], [2.0, 1.0]]), "tilt")
    with pytest.raises(FitError, match=r"^nan: .*\(1 x 1\).*non-finite entries"):
        spd_inverse(np.array([[np.nan]]), "nan")


# ----------------------------------------------------------------- per touch, batched
def test_touch_rows_of_the_sequential_filters_are_rows_of_the_full_problem(
        tmp_path: Path) -> None:
    """touch_row(k, x) is touch k's residual per noise and its row of dr/dw per noise
    (no IRLS weight), from Problem.jacobian of all touches; touch_many(ws, k) is touch k's
    residual per noise at each member; constraints_many the constraint rows per member."""
    obj, w = _objective(tmp_path)
    pb = obj.problem
    x = obj.x(w)
    r, jac = pb.jacobian(x)
    rows = jac[:, obj.idx] * obj.sig @ obj.basis / obj.noise
    for k in (5, 0, len(pb.samples) - 1, 5):
        res, row = obj.touch_row(k, x)
        assert res == pytest.approx(r[k] / obj.noise, rel=1e-12)
        np.testing.assert_allclose(row, rows[k], rtol=1e-9, atol=1e-9 * np.abs(rows[k]).max())
    ws = np.random.default_rng(8).normal(0.0, 1.0, (4, obj.rank))
    for k in (3, 17):
        np.testing.assert_allclose(obj.touch_many(ws, k),
                                   [pb.residuals(obj.x(v))[k] / obj.noise for v in ws],
                                   rtol=1e-10)
    many = obj.constraints_many(ws)
    one = np.array([pb.constraint_residuals(obj.x(v))[0] for v in ws])
    assert many.shape == one.shape and np.abs(one).max() > 1.0
    np.testing.assert_allclose(many, one, rtol=1e-10)


# ----------------------------------------------------------------- stylus, predicted error
def _fd_stylus(obj: MapObjective, q: np.ndarray, reading: np.ndarray, x: np.ndarray,
               h: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """Stylus points (E, 3) and d(points)/d(x_free) (3E, n_free) SI by central
    differences of the forward model (the points of Problem.stylus_jacobian_at, whose
    compliance deflection is part of the point; its analytic derivative is not used)."""
    pb = obj.problem

    def point(v: np.ndarray) -> np.ndarray:
        return pb.stylus_jacobian_at(v, q, reading)[0]

    g = np.empty((3 * q.shape[0], obj.idx.size))
    for j, i in enumerate(obj.idx):
        e = np.zeros(x.size)
        e[i] = h * max(abs(x[i]), obj.sig[j], 1e-3)
        g[:, j] = (point(x + e) - point(x - e)).reshape(-1) / (2 * e[i])
    return point(x), g


def _align(p: np.ndarray, g: np.ndarray) -> np.ndarray:
    """g minus its least-squares fit by the six rigid motions of points p (by hand)."""
    c = p - p.mean(axis=0)
    cols = [np.tile(np.eye(3)[k], p.shape[0]) for k in range(3)]
    cols += [np.cross(np.eye(3)[k], c).reshape(-1) for k in range(3)]
    rigid = np.column_stack(cols)
    coef = np.linalg.lstsq(rigid, g, rcond=None)[0]
    return np.asarray(g - rigid @ coef)


def _poses(obj: MapObjective) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(11)
    q = obj.problem.samples.q[:5]
    x = obj.problem.space.nominal.copy()
    x[obj.idx] += rng.normal(0.0, 1.0, obj.idx.size) * obj.sig
    return q, np.asarray(rng.uniform(1e-3, 6e-3, q.shape[0])), x


def test_stylus_rows_are_the_stylus_derivative_per_prior_sigma(tmp_path: Path) -> None:
    """Raw rows: the finite-difference stylus derivative times the prior sigma, at the
    given readings and x; aligned (the default) rows: raw minus its fit by the rigid
    motions, orthogonal to them."""
    obj, _ = _objective(tmp_path)
    q, reading, x = _poses(obj)
    p, g = _fd_stylus(obj, q, reading, x)
    raw = obj.stylus_rows(q, reading, x, aligned=False)
    scale = np.abs(g * obj.sig).max()
    np.testing.assert_allclose(raw, g * obj.sig, atol=1e-5 * scale)
    aligned = obj.stylus_rows(q, reading, x)
    np.testing.assert_allclose(aligned, _align(p, g * obj.sig), atol=1e-5 * scale)
    rigid = _align(p, np.eye(3 * q.shape[0])) - np.eye(3 * q.shape[0])   # -projection
    assert np.abs(rigid @ aligned).max() < 1e-9 * scale
    # readings and x matter (a different stylus point and derivative)
    _, g0 = _fd_stylus(obj, q, np.zeros(q.shape[0]), obj.problem.space.nominal)
    assert np.abs(g0 - g).max() > 1e-3 * np.abs(g).max()
    np.testing.assert_allclose(obj.stylus_rows(q, aligned=False), g0 * obj.sig,
                               atol=1e-5 * scale)


def test_predicted_error_by_hand(tmp_path: Path) -> None:
    """sqrt(trace(G C G^T) / E) in mm, G the stylus derivative (finite differences) at a
    non-nominal x, raw and rigidly aligned; at a single pose the alignment removes all
    (a point has no rotation, translations span it) and the raw error is per one pose."""
    obj, _ = _objective(tmp_path)
    q, reading, x = _poses(obj)
    rng = np.random.default_rng(4)
    m = rng.normal(0.0, 1.0, (obj.problem.n_params,) * 2)
    cov = 1e-10 * (m @ m.T)
    c = cov[np.ix_(obj.idx, obj.idx)]
    p, g = _fd_stylus(obj, q, reading, x)
    ga = _align(p, g)
    out = obj.predicted_error(cov, q, reading, x)
    assert out["n"] == 5
    assert out["raw_rms_mm"] == pytest.approx(np.sqrt(np.trace(g @ c @ g.T) / 5) * 1e3,
                                              rel=1e-5)
    assert out["aligned_rms_mm"] == pytest.approx(np.sqrt(np.trace(ga @ c @ ga.T) / 5) * 1e3,
                                                  rel=1e-5)
    assert out["aligned_rms_mm"] < 0.9 * out["raw_rms_mm"]
    one = obj.predicted_error(cov, q[:1], reading[:1], x)
    assert one["n"] == 1
    assert one["raw_rms_mm"] == pytest.approx(np.sqrt(np.trace(g[:3] @ c @ g[:3].T)) * 1e3,
                                              rel=1e-5)
    assert one["aligned_rms_mm"] < 1e-9 * one["raw_rms_mm"]


# ----------------------------------------------------------------- gradient, posterior
def _prior_dominated(loss: str) -> tuple[MapObjective, np.ndarray, np.ndarray, np.ndarray]:
    """An objective without constraint rows (their 1-urad scale dominates any gradient)
    and with a noise (10 mm) large enough that the prior term of the gradient is of the
    data term's size (at 3 um the data term is ~1e7 times larger); a non-trivial prior
    N(w0, L L^T) and a w away from w0: (objective, w, w0, L)."""
    sc = scenario("plate_block_angles", 1)
    train = part(sc.samples, "train")
    pb = Problem(sc.nominal, gauge("plate_block_angles"),
                 train.subset(np.arange(len(train)) < 40), noise=2e-6)
    ident = analyse(pb)
    rng = np.random.default_rng(3)
    r = ident.rank
    lower = np.tril(rng.normal(0.0, 0.1, (r, r))) + np.eye(r)
    w0 = rng.normal(0.0, 0.3, r)
    obj = MapObjective(pb, ident, 1e-2, loss=loss, weights=rng.uniform(0.2, 1.0, 40),
                       prior_w=(w0, lower))
    return obj, rng.normal(0.0, 0.5, r), w0, lower


@pytest.mark.parametrize("loss", ["linear", "cauchy"])
def test_gradient_with_the_prior_at_nonzero_w(loss: str) -> None:
    """cost_and_grad is the gradient of cost at a w away from the prior mean, where the
    prior term s_inv^T s_inv (w - w0) is large; the prior rows of F are s_inv (w - w0)
    with s_inv the inverse of the given lower-triangular root (solved by hand)."""
    obj, w, w0, lower = _prior_dominated(loss)
    prior_rows = np.linalg.solve(lower, w - w0)
    np.testing.assert_allclose(obj.fun(w)[-obj.rank:], prior_rows, rtol=1e-10, atol=1e-12)
    value, grad = obj.cost_and_grad(w)
    assert value == pytest.approx(obj.cost(w), rel=1e-12)
    h = 1e-5
    fd = np.array([(obj.cost(w + h * e) - obj.cost(w - h * e)) / (2 * h)
                   for e in np.eye(w.size)])
    prior_grad = np.linalg.solve(lower.T, prior_rows)
    assert np.linalg.norm(prior_grad) > 0.1 * np.linalg.norm(grad)
    np.testing.assert_allclose(grad, fd, atol=1e-4 * float(np.linalg.norm(prior_grad)))


def test_posterior_leverage_and_noise_honour_explicit_weights_and_noise(
        tmp_path: Path) -> None:
    """posterior(x, noise, weights) and leverage(x, noise) from the information written
    out by hand, H = J^T diag(u) J / s^2 + C^T C + I (J = dr/dw from Problem.jacobian),
    with u and s other than the objective's own; the dof-corrected noise estimate floors
    its denominator at 1."""
    obj, w = _objective(tmp_path)
    pb = obj.problem
    x = obj.x(w)
    r, jac = pb.jacobian(x)
    j = jac[:, obj.idx] * obj.sig @ obj.basis
    cj = pb.constraint_residuals(x)[1][:, obj.idx] * obj.sig @ obj.basis
    u = np.random.default_rng(2).uniform(0.05, 3.0, r.size)
    s = 7e-6
    a = j * np.sqrt(u)[:, None] / s
    hinv = np.linalg.inv(a.T @ a + cj.T @ cj + np.eye(obj.rank))
    cov, dof = obj.posterior(x, s, u)
    cov_z = obj.basis @ hinv @ obj.basis.T + obj.null_basis @ obj.null_basis.T
    expect = np.zeros_like(cov)
    expect[np.ix_(obj.idx, obj.idx)] = cov_z * np.outer(obj.sig, obj.sig)
    np.testing.assert_allclose(cov, expect, rtol=1e-6, atol=1e-6 * np.abs(expect).max())
    assert dof == pytest.approx(np.trace(hinv @ a.T @ a), rel=1e-8)
    a1 = j / s * np.sqrt(obj.weights)[:, None]
    h1 = np.linalg.inv(a1.T @ a1 + cj.T @ cj + np.eye(obj.rank))
    np.testing.assert_allclose(obj.leverage(x, s), np.einsum("ij,jk,ik->i", a1, h1, a1),
                               rtol=1e-6)
    assert obj.noise_estimate(x, r.size - 0.5) == pytest.approx(np.sqrt(np.sum(r**2)),
                                                                rel=1e-12)
    assert obj.noise_estimate(x, 4.0) == pytest.approx(np.sqrt(np.sum(r**2) / (r.size - 4)),
                                                       rel=1e-12)
    bad = x.copy()
    bad[obj.idx[0]] = np.nan
    with pytest.raises(FitError, match=r"^touch leverage: "):
        obj.leverage(bad)
    with pytest.raises(FitError, match=r"^posterior covariance: "):
        obj.posterior(bad)


def test_identity_basis_without_an_analysis(tmp_path: Path) -> None:
    """Without an Identifiability: the identity basis of all free coordinates and an
    empty null basis; data rows per noise with unit weights, the data_terms of the
    linear loss f^2 and ones of f's shape."""
    pb = _perpendicular_problem(tmp_path, n=12)
    obj = MapObjective(pb)
    n_free = pb.space.free_index.size
    assert obj.basis.shape == (n_free, n_free) and obj.null_basis.shape == (n_free, 0)
    f = np.arange(6.0).reshape(2, 3)
    data, drho = obj.data_terms(f)
    np.testing.assert_array_equal(data, f * f)
    np.testing.assert_array_equal(drho, np.ones((2, 3)))
    np.testing.assert_array_equal(obj.fun(np.zeros(obj.rank))[-obj.rank:], 0.0)


# ----------------------------------------------------------------- the point cache
def test_the_model_is_evaluated_once_per_point_and_not_reused_at_another(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """residuals, rows and constraints at one x evaluate the model once (the engine
    asks for F and dF/dw at the same w); at another x, or after the caller changed its
    array in place, they are that x's, not the cached ones."""
    obj, w = _objective(tmp_path)
    pb = obj.problem
    calls = []
    jacobian = pb.jacobian

    def counted(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        calls.append(1)
        return jacobian(x)

    monkeypatch.setattr(pb, "jacobian", counted)
    x = obj.x(w)
    r1 = obj.residuals(x).copy()
    a1 = obj.rows(x)[0].copy()
    obj.constraints(x)
    assert len(calls) == 1
    x2 = obj.x(w + 0.3)
    np.testing.assert_allclose(obj.residuals(x2), pb.residuals(x2), rtol=1e-12)
    assert np.abs(obj.rows(x2)[0] - a1).max() > 1e-6 * np.abs(a1).max()
    assert len(calls) == 2
    x[obj.idx[0]] += 5 * obj.sig[0]                   # the caller's array, in place
    np.testing.assert_allclose(obj.residuals(x), pb.residuals(x), rtol=1e-12)
    assert np.abs(obj.residuals(x) - r1).max() > 1e-9
    # the trace's RMS is the training RMS in mm of the residuals at w
    obj.jac(w)
    assert obj.trace[-1][1] == pytest.approx(np.sqrt(np.mean(pb.residuals(obj.x(w)) ** 2))
                                             * 1e3, rel=1e-12)
    assert obj.rms_mm(w) == pytest.approx(obj.trace[-1][1], rel=1e-12)
    assert obj.trace[-1][0] == pytest.approx(obj.cost(w), rel=1e-12)


def test_non_finite_residuals_stop_the_fit(tmp_path: Path) -> None:
    """F with a NaN is a FitError saying so, not a NaN handed to the engine."""
    obj, w = _objective(tmp_path)
    with pytest.raises(FitError, match=r"^LM: residuals became non-finite \(NaN/inf\)"):
        obj.fun(np.full_like(w, np.nan))


def test_coordinates_and_the_evaluation_count(tmp_path: Path) -> None:
    """xs(ws) is the (K, P) stack of x(w) (x = nominal + S B w on the free parameters,
    written out here), and nfev counts the evaluations of F (the fit reports it)."""
    obj, _ = _objective(tmp_path)
    sp = obj.problem.space
    ws = np.random.default_rng(6).normal(0.0, 1.0, (3, obj.rank))
    expect = np.tile(sp.nominal, (3, 1))
    expect[:, sp.free_index] += (ws @ obj.basis.T) * sp.sigma[sp.free_index]
    xs = obj.xs(ws)
    assert xs.shape == (3, obj.problem.n_params)
    np.testing.assert_allclose(xs, expect, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(obj.x(ws[1]), expect[1], rtol=1e-12, atol=1e-15)
    assert obj.nfev == 0
    for v in ws:
        obj.fun(v)
    assert obj.nfev == 3
