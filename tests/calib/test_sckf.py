"""The square-root cubature Kalman filter against the filters it must equal."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from calib.estimators.filters import cubature_points, ekf_update, sckf_update, tria
from calib.kinematics import FloatArray


def _kf_update(x: np.ndarray, p: np.ndarray, h: np.ndarray, z: float, r: float
               ) -> tuple[np.ndarray, np.ndarray]:
    s = float(h @ p @ h + r)
    k = p @ h / s
    return x + k * (z - h @ x), p - np.outer(k, k) * s


def test_tria_is_a_lower_triangular_square_root() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 11))
    s = tria(a)
    np.testing.assert_allclose(s @ s.T, a @ a.T, atol=1e-12)
    assert np.all(np.triu(s, 1) == 0) and np.all(np.diag(s) >= 0)


def test_sckf_equals_kalman_filter_on_linear_gaussian_problem() -> None:
    rng = np.random.default_rng(1)
    n = 6
    x_true = rng.normal(size=n)
    p0 = np.diag(rng.uniform(0.5, 2.0, n))
    x_kf, p_kf = np.zeros(n), p0.copy()
    x_ck, s_ck = np.zeros(n), np.asarray(np.linalg.cholesky(p0), dtype=np.float64)
    r = 0.01**2
    for _ in range(200):
        h = rng.normal(size=n)
        z = float(h @ x_true + rng.normal(0, 0.01))
        x_kf, p_kf = _kf_update(x_kf, p_kf, h, z, r)
        def linear(pts: FloatArray, h: FloatArray = h) -> FloatArray:
            return pts @ h

        x_ck, s_ck, _ = sckf_update(x_ck, s_ck, linear, z, np.sqrt(r))
        np.testing.assert_allclose(x_ck, x_kf, atol=1e-10, rtol=0)
        np.testing.assert_allclose(s_ck @ s_ck.T, p_kf, atol=1e-10, rtol=0)
    # and the EKF (Joseph form) is the same filter on a linear problem
    x_e, p_e = np.zeros(n), p0.copy()
    rng = np.random.default_rng(1)
    rng.normal(size=n)
    rng.uniform(0.5, 2.0, n)
    x_kf, p_kf = np.zeros(n), p0.copy()
    for _ in range(50):
        h = rng.normal(size=n)
        z = float(h @ x_true + rng.normal(0, 0.01))
        x_kf, p_kf = _kf_update(x_kf, p_kf, h, z, r)
        x_e, p_e, _ = ekf_update(x_e, p_e, float(h @ x_e), h, z, r)
    np.testing.assert_allclose(x_e, x_kf, atol=1e-10)
    np.testing.assert_allclose(p_e, p_kf, atol=1e-10)


def _ckf_update(x: np.ndarray, p: np.ndarray, h: Callable[[FloatArray], FloatArray], z: float,
                r: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Covariance-form CKF (Arasaratnam & Haykin, Algorithm 1) for reference."""
    pts = cubature_points(x, np.linalg.cholesky(p))
    zs = h(pts)
    z_hat = zs.mean()
    p_zz = np.mean((zs - z_hat) ** 2) + r
    p_xz = np.mean((pts - x) * (zs - z_hat)[:, None], axis=0)
    k = p_xz / p_zz
    return x + k * (z - z_hat), p - np.outer(k, k) * p_zz


def test_square_root_form_matches_covariance_form_on_nonlinear_problem() -> None:
    rng = np.random.default_rng(2)
    n = 4
    x_true = rng.normal(size=n)

    def h_of(a: FloatArray) -> Callable[[FloatArray], FloatArray]:
        return lambda pts: np.sin(pts @ a) + 0.1 * (pts @ a) ** 2

    x_c, p_c = np.zeros(n), np.eye(n)
    x_s, s_s = np.zeros(n), np.eye(n)
    r = 0.05**2
    for _ in range(100):
        a = rng.normal(size=n)
        z = float(h_of(a)(x_true[None])[0] + rng.normal(0, 0.05))
        x_c, p_c = _ckf_update(x_c, p_c, h_of(a), z, r)
        x_s, s_s, _ = sckf_update(x_s, s_s, h_of(a), z, np.sqrt(r))
        np.testing.assert_allclose(x_s, x_c, atol=1e-10, rtol=0)
        np.testing.assert_allclose(s_s @ s_s.T, p_c, atol=1e-10, rtol=0)
    assert np.linalg.norm(x_s - x_true) < 0.5


def test_square_root_factor_stays_triangular_and_finite_over_10000_touches() -> None:
    rng = np.random.default_rng(3)
    n = 8
    x_true = rng.normal(size=n)
    x, s = np.zeros(n), np.eye(n)
    for _ in range(10_000):
        a = rng.normal(size=n)
        # mildly nonlinear, like a plane residual in the kinematic errors
        z = float(x_true @ a + 0.05 * np.sin(x_true @ a) + rng.normal(0, 1e-3))
        def mild(pts: FloatArray, a: FloatArray = a) -> FloatArray:
            return pts @ a + 0.05 * np.sin(pts @ a)

        x, s, _ = sckf_update(x, s, mild, z, 1e-3)
    assert np.all(np.isfinite(s)) and np.all(np.isfinite(x))
    assert np.all(np.triu(s, 1) == 0)
    assert np.all(np.diag(s) > 0)
    # the covariance shrank and the estimate converged
    assert np.max(np.diag(s @ s.T)) < 1e-6
    assert np.linalg.norm(x - x_true) < 1e-3
