"""Sequential estimators over the touches: the square-root cubature Kalman filter (M5),
the extended Kalman filter (M3), and the generic filter steps they are built on.

Parameter estimation as filtering (NOTES.md, Arasaratnam & Haykin 2009): the state is
the parameter vector with a random walk ``x_k = x_{k-1} + w_k`` (Q = 0 by default, so
the time update is only ``S = Tria([S, S_Q])``), and each touch is one scalar
measurement ``z_k = 0 = h_k(x) + v_k`` with ``h_k`` its plane residual. One pass over
the data: repeated passes would over-count the information.

Square-root CKF measurement update (n states, m = 2n cubature points
``xi_i = sqrt(n) [I, -I]_i``, weights 1/m, ``Tria(A)``: the lower-triangular S with
``S S^T = A A^T`` from an economy QR of ``A^T``)::

    X_i = S xi_i + x;  Z_i = h(X_i);  z^ = mean Z_i
    Xc = [X_i - x] / sqrt(m);  Zc = [Z_i - z^] / sqrt(m)
    S_zz = Tria([Zc, S_R]);  P_xz = Xc Zc^T;  K = P_xz S_zz^-T S_zz^-1
    x <- x + K (z - z^);  S <- Tria([Xc - K Zc, K S_R])

The EKF uses the linearised ``H_k`` (1 x n) and the Joseph form
``P <- (I - K H) P (I - K H)^T + K R K^T``.

Robust SCKF update (``gate``): a gross reading error shows as an innovation far outside
its predicted spread. ``gate(e)`` maps the normalised innovation ``e = (z - z^) / s_zz``
to a weight ``w`` in (0, 1] (the robust loss's ``rho'(e^2 / C^2)``) and the update is
redone with the measurement noise inflated to ``R / w`` (the classic outlier-robust
Kalman update by noise inflation). A one-pass filter can only judge a touch against
what it has seen: an error among the first touches, while the prior spread is still
millimetres, passes ungated.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from calib.estimators.base import Context, finish, notify, register
from calib.fit import Fit, Observer
from calib.kinematics import FloatArray


def tria(a: FloatArray) -> FloatArray:
    """Lower-triangular S (n, n) with S S^T = A A^T, for A (n, k), k >= 1.

    Economy QR of A^T; the signs are fixed so that diag(S) >= 0 (unique factor)."""
    r: FloatArray = np.asarray(np.linalg.qr(a.T, mode="r"))
    n = a.shape[0]
    if r.shape[0] < n:
        r = np.vstack([r, np.zeros((n - r.shape[0], n))])
    s = r[:n].T
    signs = np.where(np.diag(s) < 0, -1.0, 1.0)
    return s * signs


def cubature_points(x: FloatArray, s: FloatArray) -> FloatArray:
    """The 2n cubature points (2n, n) of mean x (n,) and square-root covariance S."""
    sn = np.sqrt(x.shape[0]) * s.T                     # rows: sqrt(n) S e_i
    return np.concatenate([x + sn, x - sn])


def sckf_update(
    x: FloatArray,
    s: FloatArray,
    h: Callable[[FloatArray], FloatArray],
    z: float,
    s_r: float,
    gate: Callable[[float], float] | None = None,
) -> tuple[FloatArray, FloatArray, float]:
    """One scalar square-root CKF measurement update.

    Args:
        x: (n,) state mean.  s: (n, n) lower-triangular square root of its covariance.
        h: maps cubature points (2n, n) to predicted measurements (2n,) in ONE call.
        z: the measurement.  s_r: square root of the measurement noise variance.
        gate: robust weight of the normalised innovation (see the module), or None.
    Returns:
        the updated mean, square-root factor, and the innovation z - z^.
    """
    pts = cubature_points(x, s)
    m = pts.shape[0]
    zs = h(pts)
    z_hat = float(np.mean(zs))
    xc = (pts - x).T / np.sqrt(m)                    # (n, m)
    zc = ((zs - z_hat) / np.sqrt(m))[None, :]        # (1, m)
    # Tria of a single row is its norm: no QR needed for a scalar measurement
    s_zz = float(np.sqrt(zc @ zc.T + s_r * s_r)[0, 0])
    if gate is not None:
        weight = gate((z - z_hat) / s_zz)
        if weight < 1.0:
            s_r = s_r / np.sqrt(weight)
            s_zz = float(np.sqrt(zc @ zc.T + s_r * s_r)[0, 0])
    p_xz = xc @ zc.T                                 # (n, 1)
    k = p_xz / (s_zz * s_zz)                         # (n, 1)
    innovation = z - z_hat
    x_new = x + k[:, 0] * innovation
    s_new = tria(np.hstack([xc - k @ zc, k * s_r]))
    return x_new, s_new, innovation


FILTER_SHARE_TOL = 1.0
"""A filter pass is converged when the state's share of the last touches' predicted
innovation variance, H P H^T / R, averaged below this (see :func:`filter_converged`):
the estimate predicts a touch at least as well as the indicator reads it. Measured
(mean over the last N/10 touches): 0.24-0.37 on the paper set-up (120 touches) and the
plate-block-angles example (160); 7.5-50 after 30 of those 160 touches; 4e5 after 5."""


def filter_converged(share: list[float], tol: float = FILTER_SHARE_TOL) -> tuple[bool, str]:
    """Whether a one-pass filter converged, and why, from ``share`` (one per touch):
    ``H P H^T / R``, the variance of the touch's prediction due to the state's
    uncertainty before its update, per measurement noise variance.

    Criterion: over the last ``k = max(3, ceil(n / 10))`` touches, the mean share is
    below ``tol``: the state's uncertainty no longer dominates the prediction of a new
    touch, which the reading noise now does, so one more touch like them moves the
    estimate little (a scalar update's expected step, in posterior sigmas, is
    sqrt(share)). A pass over too few touches for the directions it has to learn does
    not meet it: each new touch still carries a direction with the prior's spread.
    Deterministic: it depends on the touch geometry and the covariance, not on the
    readings."""
    n = len(share)
    k = max(3, -(-n // 10))
    if n < k:
        return False, f"only {n} touches (needs at least {k} to judge)"
    mean = float(np.mean(share[-k:]))
    if mean < tol:
        return True, f"last {k} touches: mean state share of innovation variance {mean:.3g}"
    return False, (f"still learning: the last {k} touches had a mean state share "
                   f"{mean:.3g} of their innovation variance (tol {tol})")


def ekf_update(
    x: FloatArray, p: FloatArray, h_val: float, h_row: FloatArray, z: float, r: float
) -> tuple[FloatArray, FloatArray, float]:
    """One scalar EKF update in Joseph form. h_row (n,) is dh/dx at x."""
    ph = p @ h_row
    s = float(h_row @ ph + r)
    k = ph / s
    innovation = z - h_val
    x_new = x + k * innovation
    a = np.eye(x.shape[0]) - np.outer(k, h_row)
    p_new = a @ p @ a.T + r * np.outer(k, k)
    return x_new, 0.5 * (p_new + p_new.T), innovation


# ----------------------------------------------------------------- M3 EKF
def _touch_order(ctx: Context) -> range:
    return range(len(ctx.problem.samples))


@register("ekf")
def fit_ekf(ctx: Context, seed: int, observer: Observer | None = None) -> Fit:
    """M3: one pass, each touch linearised at the current estimate (Joseph form).
    Constraint pseudo-measurements are processed first. Iterations = touches.
    Converged: :func:`filter_converged` on ``H P H^T`` of each touch."""
    t0 = time.perf_counter()
    obj = ctx.objective
    n = len(ctx.problem.samples)
    w, p = np.zeros(ctx.rank), np.eye(ctx.rank)
    cost, rms = [obj.cost(w)], [obj.rms_mm(w)]
    every = max(1, n // 10)
    c, jc = obj.constraints(obj.x(w))
    for row in range(c.shape[0]):
        w, p, _ = ekf_update(w, p, float(c[row]), jc[row], 0.0, 1.0)
    share: list[float] = []
    for k in _touch_order(ctx):
        f_k, h_row = obj.touch_row(k, obj.x(w))
        share.append(float(h_row @ p @ h_row))          # R = 1 in noise units
        w, p, _ = ekf_update(w, p, f_k, h_row, 0.0, 1.0)
        if (k + 1) % every == 0:
            cost.append(obj.cost(w))
            rms.append(obj.rms_mm(w))
            notify(observer, "ekf", ctx, k + 1, cost[-1], w)
    done, why = filter_converged(share)
    return finish(ctx, "ekf", w, cost, rms, n, n, t0, done,
                  f"one pass over {n} touches; {why}",
                  {"history_every_touches": every})


# ----------------------------------------------------------------- M5 SCKF
def sckf_pass(ctx: Context, observer: Observer | None = None, method: str = "sckf",
              weights: FloatArray | None = None,
              ) -> tuple[FloatArray, FloatArray, list[float], list[float], list[float]]:
    """One SCKF pass over the touches from the prior (w = 0, S = I).

    With a robust loss each touch is gated by its innovation (see
    :mod:`calib.estimators.filters`), or, with ``weights`` (N,), weighted by them
    (noise sigma / sqrt(weight)) instead.
    Returns the estimate w, its square-root covariance S (rank, rank), the cost and
    residual-RMS histories (every N/10 touches) and, per touch, the state's share of its
    innovation variance (``H P H^T / R``, from the update's information gain
    ``det P_before / det P_after - 1``, exact for a linear measurement)."""
    pb = ctx.problem
    obj = ctx.objective
    r = ctx.rank
    w, s = np.zeros(r), np.eye(r)
    cost, rms = [obj.cost(w)], [obj.rms_mm(w)]
    every = max(1, len(pb.samples) // 10)
    for row in range(len(pb.gauge.perpendicular)):
        def h_c(pts: FloatArray, row: int = row) -> FloatArray:
            return obj.constraints_many(pts)[:, row]
        w, s, _ = sckf_update(w, s, h_c, 0.0, 1.0)
    gate = ctx.gate() if weights is None else None
    share: list[float] = []
    for k in range(len(pb.samples)):
        def h(pts: FloatArray, k: int = k) -> FloatArray:
            return obj.touch_many(pts, k)
        s_r = 1.0 if weights is None else 1.0 / np.sqrt(max(float(weights[k]), 1e-12))
        logdet = float(np.sum(np.log(np.diag(s))))
        w, s, _ = sckf_update(w, s, h, 0.0, s_r, gate)
        gain = 2.0 * (logdet - float(np.sum(np.log(np.diag(s)))))
        share.append(float(np.expm1(max(gain, 0.0))))
        if (k + 1) % every == 0:
            cost.append(obj.cost(w))
            rms.append(obj.rms_mm(w))
            notify(observer, method, ctx, k + 1, cost[-1], w)
    return w, s, cost, rms, share


@register("sckf")
def fit_sckf(ctx: Context, seed: int, observer: Observer | None = None) -> Fit:
    """M5: one square-root cubature Kalman filter pass (Q = 0).
    Converged: :func:`filter_converged` on each touch's information gain."""
    t0 = time.perf_counter()
    w, s, cost, rms, share = sckf_pass(ctx, observer)
    done, why = filter_converged(share)
    n = len(ctx.problem.samples)
    return finish(ctx, "sckf", w, cost, rms, n, n * 2 * ctx.rank, t0, done,
                  f"one pass over {n} touches; {why}",
                   {"history_every_touches": max(1, n // 10),
                    "filter_sigma_trace": float(np.sum(s * s))})
