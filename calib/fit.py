"""Levenberg-Marquardt (the paper's M6): MAP on the identifiable subspace.

The estimate minimises

    |r(x) / sigma|^2 + |c(x)|^2 + |z|^2,     z = B w,   x = x_nominal + S z,

over ``w``: ``r`` are the touch residuals (m), ``sigma`` the residual noise (m), ``c`` the
stiff constraint rows, ``z`` the estimated parameters in units of their prior sigma
``S``, and ``B`` an orthonormal basis of the identifiable directions (from
:mod:`calib.identifiability`): unidentifiable combinations stay at their prior mean
instead of wandering. The engine is ``scipy.optimize.least_squares(method='lm')``
(MINPACK) with the analytic Jacobian.

``noise='auto'`` re-estimates sigma from the post-fit residuals (dof-corrected) and
refits when it differs from the assumed value by more than 1.5x either way, so the
balance between data and prior, and the posterior covariance, follow the data.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import scipy.linalg
from scipy.optimize import least_squares

from calib.errors import FitError, ProblemError
from calib.identifiability import Identifiability, analyse, consistent, weighted_jacobian
from calib.kinematics import FloatArray
from calib.problem import Problem
from calib.samples import Samples

Observer = Callable[[str, int, float, FloatArray], None]
"""observer(method, iteration, cost, x): called once per iteration (cost = 0.5 |F|^2)."""


@dataclass
class Fit:
    """The result of an estimator.

    Attributes:
        method: short name ('lm', ...).
        x: (P,) SI full parameter vector (held parameters at nominal).
        cov: (P, P) SI posterior covariance of x (zeros on held parameters), or None.
        cost_history: 0.5 |F|^2 per iteration (F = weighted residuals + prior), first = start.
        rms_history_mm: train residual RMS (mm) per iteration.
        iterations: iterations (Jacobian evaluations for LM).
        nfev: residual evaluations.
        wall_time_s: wall time of the fit.
        converged: True if the engine reported convergence.
        message: the engine's message.
        noise_m: residual sigma used for weighting at the end (m).
        noise_estimated_m: sigma estimated from the post-fit residuals (m).
        ident: the identifiability analysis the fit used.
    """

    method: str
    x: FloatArray
    cov: FloatArray | None
    cost_history: list[float]
    rms_history_mm: list[float]
    iterations: int
    nfev: int
    wall_time_s: float
    converged: bool
    message: str
    noise_m: float
    noise_estimated_m: float
    ident: Identifiability
    extra: dict[str, object] = field(default_factory=dict)


class _Objective:
    """F(w) and its Jacobian with one shared evaluation per w."""

    def __init__(self, problem: Problem, basis: FloatArray, noise: float,
                 prior_w: tuple[FloatArray, FloatArray] | None = None) -> None:
        self.problem = problem
        # prior on w: default N(0, I); else N(w0, S S^T) -> residual S^-1 (w - w0)
        if prior_w is None:
            self.w0: FloatArray = np.zeros(basis.shape[1])
            self.s_inv: FloatArray | None = None
        else:
            self.w0 = prior_w[0]
            self.s_inv = scipy.linalg.solve_triangular(prior_w[1], np.eye(basis.shape[1]),
                                                       lower=True)
        self.basis = basis
        self.noise = noise
        idx = problem.space.free_index
        self.idx = idx
        self.sig = problem.space.sigma[idx]
        self._w: FloatArray | None = None
        self._f: FloatArray = np.zeros(0)
        self._j: FloatArray = np.zeros((0, 0))
        self._r: FloatArray = np.zeros(0)
        self.nfev = 0
        self.cost: list[float] = []
        self.rms: list[float] = []
        self.xs: list[FloatArray] = []

    def x(self, w: FloatArray) -> FloatArray:
        return self.problem.space.x_from_z(self.basis @ w)

    def _eval(self, w: FloatArray) -> None:
        if self._w is not None and np.array_equal(w, self._w):
            return
        x = self.x(w)
        r, jac = self.problem.jacobian(x)
        c, jc = self.problem.constraint_residuals(x)
        if self.s_inv is None:
            prior_r, prior_j = w, np.eye(w.shape[0])
        else:
            prior_r, prior_j = self.s_inv @ (w - self.w0), self.s_inv
        self._f = np.concatenate([r / self.noise, c, prior_r])
        jz = np.vstack([jac[:, self.idx] / self.noise, jc[:, self.idx]]) * self.sig
        self._j = np.vstack([jz @ self.basis, prior_j])
        self._w = w.copy()
        self._r = r

    def fun(self, w: FloatArray) -> FloatArray:
        self.nfev += 1
        self._eval(w)
        if not np.all(np.isfinite(self._f)):
            raise FitError("LM: residuals became non-finite (NaN/inf) during the fit")
        return self._f

    def jac(self, w: FloatArray) -> FloatArray:
        self._eval(w)
        self.cost.append(0.5 * float(self._f @ self._f))
        self.rms.append(float(np.sqrt(np.mean(self._r**2)) * 1e3))
        self.xs.append(self.x(w))
        return self._j

    def cached_residuals(self, w: FloatArray) -> FloatArray | None:
        """Touch residuals (N,) m if the last evaluation was at w."""
        if self._w is None or not np.array_equal(w, self._w):
            return None
        return self._r

    def cached_rows(self, w: FloatArray) -> tuple[FloatArray, FloatArray] | None:
        """(data rows, constraint rows) of dF/dw if the last evaluation was at w."""
        if self._w is None or not np.array_equal(w, self._w):
            return None
        n = self.problem.samples.q.shape[0]
        k = len(self.problem.gauge.perpendicular)
        return self._j[:n], self._j[n: n + k]

    def data_jacobian(self, w: FloatArray, noise: float) -> tuple[FloatArray, FloatArray]:
        """Data rows (N, rank) and constraint rows (K, rank) of dF/dw at w."""
        x = self.x(w)
        _, jac = self.problem.jacobian(x)
        _, jc = self.problem.constraint_residuals(x)
        return (jac[:, self.idx] / noise * self.sig) @ self.basis, \
            (jc[:, self.idx] * self.sig) @ self.basis


def posterior(problem: Problem, ident: Identifiability, x: FloatArray,
              noise: float, rows: tuple[FloatArray, FloatArray] | None = None,
              ) -> tuple[FloatArray, float]:
    """Posterior covariance (P, P) SI of x and the effective number of parameters.

    Identifiable directions: (A^T A + I)^-1 with A the data and constraint rows per
    prior sigma; unidentifiable directions keep their prior (unit variance in z).
    ``rows`` may pass (A, C) already evaluated at x with this noise.
    """
    if rows is None:
        obj = _Objective(problem, ident.basis, noise)
        w = ident.basis.T @ problem.space.z_from_x(x)
        a, c = obj.data_jacobian(w, noise)
    else:
        a, c = rows
    h_data = a.T @ a
    h = h_data + c.T @ c + np.eye(a.shape[1])
    cov_w = np.linalg.inv(h)
    dof = float(np.trace(cov_w @ h_data))
    nb = ident.null_basis
    cov_z = ident.basis @ cov_w @ ident.basis.T + nb @ nb.T
    idx = problem.space.free_index
    sig = problem.space.sigma[idx]
    cov = np.zeros((problem.n_params, problem.n_params))
    cov[np.ix_(idx, idx)] = cov_z * np.outer(sig, sig)
    return cov, dof


def estimate_noise(problem: Problem, x: FloatArray, dof: float,
                   r: FloatArray | None = None) -> float:
    """Residual sigma (m) from the residuals at x (or given r), corrected for the dof."""
    r = problem.residuals(x) if r is None else r
    return float(np.sqrt(np.sum(r**2) / max(r.size - dof, 1.0)))


def fit_lm(
    problem: Problem,
    *,
    ident: Identifiability | None = None,
    x0: FloatArray | None = None,
    noise: float | Literal["auto"] = "auto",
    max_nfev: int = 200,
    observer: Observer | None = None,
    prior_w: tuple[FloatArray, FloatArray] | None = None,
) -> Fit:
    """Levenberg-Marquardt MAP fit (see the module docstring).

    Args:
        problem: the training touches.
        ident: identifiability at nominal; computed if None.
        x0: start (P,) SI; default nominal.
        noise: residual sigma (m) for weighting, or 'auto' (start from problem.noise).
        max_nfev: evaluation budget per round; exceeding it is reported as not converged.
        observer: called once per iteration.
        prior_w: (mean, lower-triangular square-root covariance) of a prior on the
            subspace coordinates replacing the default N(0, I) (used by SCKF+LM).
    """
    t0 = time.perf_counter()
    ident = ident or analyse(problem)
    n_touch, n_free = len(problem.samples), len(problem.space.free_names)
    if n_touch <= ident.rank and n_touch < n_free:
        # the rank is limited by the number of touches, not by the set-up
        raise ProblemError(
            f"{n_touch} touches cannot identify the parameters: {n_free} are estimated and "
            f"the touches limit the rank to {ident.rank}; record at least {n_free} "
            "(several times that for a useful fit)"
        )
    sigma = problem.noise if noise == "auto" else float(noise)
    x_start = problem.space.nominal if x0 is None else x0
    w = ident.basis.T @ problem.space.z_from_x(x_start)
    cost: list[float] = []
    rms: list[float] = []
    nfev = iters = 0
    xs: list[FloatArray] = []
    converged, message = False, ""
    sigma_hat = sigma
    last: _Objective | None = None
    for _round in range(4):
        obj = _Objective(problem, ident.basis, sigma, prior_w)
        if ident.rank == 0:
            break
        res = least_squares(obj.fun, w, jac=obj.jac, method="lm", xtol=1e-10, ftol=1e-10,
                            gtol=1e-10, max_nfev=max_nfev)
        w = res.x
        nfev += obj.nfev
        iters += len(obj.cost)
        cost += obj.cost
        rms += obj.rms
        xs += obj.xs
        if observer is not None:
            for k, (c_k, x_k) in enumerate(zip(obj.cost, obj.xs, strict=True)):
                observer("lm", len(cost) - len(obj.cost) + k, c_k, x_k)
        converged = bool(res.status > 0)
        message = str(res.message)
        if not converged:
            break
        x = obj.x(w)
        _, dof = posterior(problem, ident, x, sigma, rows=obj.cached_rows(w))
        last = obj
        sigma_hat = estimate_noise(problem, x, dof, obj.cached_residuals(w))
        if noise != "auto" or 1 / 1.5 <= sigma_hat / sigma <= 1.5:
            break
        sigma = sigma_hat
    x = problem.space.x_from_z(ident.basis @ w)
    if not np.all(np.isfinite(x)):
        raise FitError("LM produced non-finite parameters")
    # the covariance follows the data: sigma estimated from the residuals, whatever
    # sigma weighted the fit (with a fixed noise the two may differ)
    final_sigma = sigma_hat
    rows = last.cached_rows(w) if last is not None else None
    if rows is not None and last is not None and final_sigma != last.noise:
        rows = (rows[0] * (last.noise / final_sigma), rows[1])
    cov, dof = posterior(problem, ident, x, final_sigma, rows=rows)
    r_end = last.cached_residuals(w) if last is not None else None
    if r_end is None:
        r_end = problem.residuals(x)
    sigma_hat = estimate_noise(problem, x, dof, r_end)
    # the final cost, if the engine's last Jacobian was not at the final point
    final_rms = float(np.sqrt(np.mean(r_end**2)) * 1e3)
    if not rms or abs(rms[-1] - final_rms) > 1e-12:
        rms.append(final_rms)
        prior_end = w if prior_w is None else scipy.linalg.solve_triangular(
            prior_w[1], w - prior_w[0], lower=True)
        f_end = np.concatenate([r_end / sigma, problem.constraint_residuals(x)[0], prior_end])
        cost.append(0.5 * float(f_end @ f_end))
    return Fit(
        method="lm", x=x, cov=cov, cost_history=cost, rms_history_mm=rms, iterations=iters,
        nfev=nfev, wall_time_s=time.perf_counter() - t0, converged=converged,
        message=message, noise_m=sigma, noise_estimated_m=sigma_hat, ident=ident,
        extra={"x_history": xs},
    )


def with_noise(problem: Problem, noise: float) -> Problem:
    """A copy of the problem with another assumed residual sigma (m)."""
    return replace(problem, noise=noise)


@dataclass(frozen=True)
class Screening:
    """Touches kept and rejected as gross errors (sample id, residual mm, score)."""

    kept: Samples
    rejected: tuple[tuple[str, float, float], ...]
    threshold: float
    sigma_m: float


def _robust_sigma(r: FloatArray) -> float:
    return float(1.4826 * np.median(np.abs(r - np.median(r))))


def screen_outliers(problem: Problem, *, threshold: float = 6.0, max_fraction: float = 0.05,
                    noise: float | Literal["auto"] = "auto") -> Screening:
    """Reject gross errors one at a time: fit (LM), score every touch by its residual
    over a robust sigma (1.4826 MAD, floored at ``problem.noise``) and its leverage,
    ``|r| / (sigma sqrt(1 - h))`` (a leave-one-out residual: a designed program's
    touches carry high leverage and would otherwise hide their own errors), drop the
    worst above ``threshold``, refit; at most ``max_fraction`` of the touches.

    A touch that slipped off a small face's edge, or a gross reading error, leaves a
    residual of tenths of mm against um for the others: one such touch among 80 can
    pull the fit 0.4 mm away at other poses (measured on the twin)."""
    samples = problem.samples
    keep = np.ones(len(samples), dtype=bool)
    rejected: list[tuple[str, float, float]] = []
    sigma = problem.noise
    limit = int(np.floor(max_fraction * len(samples)))
    while True:
        prob = problem.with_samples(samples.subset(keep))
        fit = fit_lm(prob, noise=noise)
        r = prob.residuals(fit.x)
        sigma = max(_robust_sigma(r), problem.noise)
        jw = weighted_jacobian(consistent(prob, fit.x), fit.x)
        n = len(prob.samples)
        jd = jw[:n] * (problem.noise / sigma)  # rows per unit of the robust sigma
        info = np.eye(jw.shape[1]) + jw[n:].T @ jw[n:] + jd.T @ jd
        h = np.einsum("ij,ij->i", jd, np.linalg.solve(info, jd.T).T)
        score = np.abs(r) / (sigma * np.sqrt(np.clip(1.0 - h, 1e-6, None)))
        worst = int(np.argmax(score)) if n else 0
        if n == 0 or score[worst] <= threshold or len(rejected) >= limit:
            break
        idx = np.flatnonzero(keep)[worst]
        rejected.append((str(samples.sample_id[idx]), float(r[worst] * 1e3),
                         float(score[worst])))
        keep[idx] = False
    return Screening(samples.subset(keep), tuple(rejected), threshold, sigma)
