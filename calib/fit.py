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

Robust loss (``loss='soft_l1'|'huber'|'cauchy'``, scipy's definitions). The touch
term becomes ``sum C^2 rho((r_i / sigma)^2 / C^2)`` with ``C = ROBUST_TUNING[loss]``
(in units of sigma), while the constraint and prior rows stay quadratic. scipy's
``least_squares(loss=...)`` would apply the loss to EVERY row (the prior rows too; a
prior row at 3 prior sigmas would be down-weighted like an outlier) and refuses any
loss with MINPACK's ``method='lm'``; so the loss is applied by iteratively reweighted
least squares on the data rows only: each round is an ordinary weighted MAP fit
(MINPACK LM, warm-started) with the touch rows scaled by ``sqrt(rho'(z_i))``, the
weights recomputed from its residuals, until they change by less than
``IRLS_WEIGHT_TOL`` (a fit whose weights do not settle in ``IRLS_ROUNDS`` is reported
as not converged). For these losses ``rho`` is concave in ``z = f^2``, so with the scale
fixed each round lowers the robust objective (a majorise-minimise step) and the fixed
point is its stationary point (tested). The first round has all weights 1: the
re-descending Cauchy loss, which is not convex, starts from the least-squares fit. The
scale ``sigma`` comes from a robust estimate (1.4826 MAD of the residuals,
dof-corrected) when ``noise='auto'``: an RMS would be inflated by the very outliers the
loss is meant to ignore (to 0.1 mm with 10% of 0.2-0.5 mm errors, against ~2 um).
Cauchy (the default) re-descends: a touch 100 sigma off (a 0.2 mm slip against ~2 um
of noise) gets a weight of 1 / (1 + 20^2); Huber and soft-L1 keep a constant pull past
their scale (on the hardest of the measured corruptions 0.015 mm against Cauchy's 0.011).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.linalg
from numpy.typing import NDArray
from scipy.optimize import least_squares

from calib.errors import FitError, ProblemError
from calib.identifiability import Identifiability, analyse, consistent, weighted_jacobian
from calib.kinematics import FloatArray
from calib.problem import Problem
from calib.samples import Samples, seeded_split

Loss = Literal["linear", "soft_l1", "huber", "cauchy"]
LOSSES: tuple[str, ...] = ("linear", "soft_l1", "huber", "cauchy")
DEFAULT_LOSS: Loss = "cauchy"
ROBUST_TUNING: dict[str, float] = {"linear": float("inf"), "soft_l1": 1.345,
                                   "huber": 1.345, "cauchy": 5.0}
"""Loss scale C per loss, in units of the residual sigma (the loss scale in m is
C sigma). Cauchy (the default), 5: measured on 8 synthetic plate_block_angles truths
(1 um noise, ~3 um repeatability), on clean data its held-out aligned 3-D error is the
plain fit's to 1% RMS over the truths (per truth 0.92-1.24x: a 3-4 sigma touch of high
leverage gets a weight of 0.6-0.7; C = 3 gave 1.06 RMS and up to 1.54x), while with
10% gross errors of 0.2-0.5 mm (about 100 sigma: weights below 0.003) it stays
<= 0.010 mm (plain least squares: 0.10-0.28 mm). Huber and soft-L1, 1.345 (Huber's
95%-efficiency constant): they never stop pulling (constant force past C), so a
larger C lets 10% of gross errors through (C = 5: 0.05-0.09 mm)."""
DOWNWEIGHT_REPORT = 0.5
"""Touches whose final weight is below this are listed as down-weighted in the report."""
IRLS_ROUNDS = 60
IRLS_WEIGHT_TOL = 1e-4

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
        loss: the loss on the touch rows ('linear' or a robust one, see the module).
        loss_scale_m: the loss scale C sigma (m) at the end (inf for 'linear').
        weights: (N,) final IRLS weight rho'(z) per training touch (ones for 'linear').
        at_bound: the search-box coordinates the estimate sits on (within
            :data:`calib.estimators.base.AT_BOUND_TOL` of the bound), each named
            ``w<i>~<parameter>`` after the parameter that dominates that identifiable
            direction; empty for unbounded methods (LM, the filters). A non-empty list
            means the box, not the data, decided those coordinates.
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
    loss: str = "linear"
    loss_scale_m: float = float("inf")
    weights: FloatArray | None = None
    at_bound: list[str] = field(default_factory=list)


def loss_rho(u: FloatArray, loss: str) -> tuple[FloatArray, FloatArray]:
    """scipy's rho(z) and rho'(z) at z = u^2, for residuals u (N,) in units of the
    loss scale (so the touch cost is C^2 rho(z) and its IRLS weight rho'(z))."""
    z = np.asarray(u, dtype=float) ** 2
    if loss == "linear":
        return z, np.ones_like(z)
    if loss == "soft_l1":
        t = np.sqrt(1.0 + z)
        return 2.0 * (t - 1.0), 1.0 / t
    if loss == "huber":
        big = z > 1.0
        zs = np.where(big, z, 1.0)
        return np.where(big, 2.0 * np.sqrt(zs) - 1.0, z), np.where(big, 1.0 / np.sqrt(zs), 1.0)
    if loss == "cauchy":
        return np.log1p(z), 1.0 / (1.0 + z)
    raise FitError(f"unknown loss '{loss}' (known: {', '.join(LOSSES)})")


def data_cost(r: FloatArray, noise: float, loss: str) -> float:
    """The touch term sum C^2 rho((r / noise)^2 / C^2) (= |r / noise|^2 for 'linear')."""
    if loss == "linear":
        return float(np.sum((r / noise) ** 2))
    c = ROBUST_TUNING[loss]
    return float(c * c * np.sum(loss_rho(r / (noise * c), loss)[0]))


def robust_noise(r: FloatArray, dof: float) -> float:
    """Residual sigma (m) robust to gross errors: 1.4826 MAD of r (N,) m, times
    sqrt(N / (N - dof)) for the fitted degrees of freedom (floored at 1 nm)."""
    n = r.size
    return max(_robust_sigma(r) * float(np.sqrt(n / max(n - dof, 1.0))), 1e-9)


class _Objective:
    """F(w) and its Jacobian with one shared evaluation per w."""

    def __init__(self, problem: Problem, basis: FloatArray, noise: float,
                 prior_w: tuple[FloatArray, FloatArray] | None = None,
                 sqrt_w: FloatArray | None = None, loss: str = "linear") -> None:
        self.problem = problem
        # IRLS: touch rows scaled by sqrt(weight); the recorded cost is the robust one
        self.sqrt_w = np.ones(len(problem.samples)) if sqrt_w is None else sqrt_w
        self.loss = loss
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
        self._cost = 0.0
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
        sw = self.sqrt_w / self.noise
        self._f = np.concatenate([r * sw, c, prior_r])
        jz = np.vstack([jac[:, self.idx] * sw[:, None], jc[:, self.idx]]) * self.sig
        self._j = np.vstack([jz @ self.basis, prior_j])
        self._w = w.copy()
        self._r = r
        n = r.shape[0]
        self._cost = 0.5 * (data_cost(r, self.noise, self.loss)
                            + float(self._f[n:] @ self._f[n:]))

    def fun(self, w: FloatArray) -> FloatArray:
        self.nfev += 1
        self._eval(w)
        if not np.all(np.isfinite(self._f)):
            raise FitError("LM: residuals became non-finite (NaN/inf) during the fit")
        return self._f

    def jac(self, w: FloatArray) -> FloatArray:
        self._eval(w)
        self.cost.append(self._cost)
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
    loss: str = "linear",
    weights0: FloatArray | None = None,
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
        loss: 'linear' (least squares) or a robust loss on the touch rows
            ('soft_l1', 'huber', 'cauchy'; iteratively reweighted, see the module).
        weights0: (N,) IRLS weights of the first round (default ones: a plain fit).
    """
    t0 = time.perf_counter()
    if loss not in LOSSES:
        raise FitError(f"unknown loss '{loss}' (known: {', '.join(LOSSES)})")
    ident = ident or analyse(problem)
    require_touches(len(problem.samples), len(problem.space.free_names), ident.rank)
    robust = loss != "linear"
    tuning = ROBUST_TUNING[loss]
    sigma = problem.noise if noise == "auto" else float(noise)
    x_start = problem.space.nominal if x0 is None else x0
    w = ident.basis.T @ problem.space.z_from_x(x_start)
    cost: list[float] = []
    rms: list[float] = []
    nfev = iters = 0
    xs: list[FloatArray] = []
    converged, message = False, ""
    sigma_hat = sigma
    weights = np.ones(len(problem.samples)) if weights0 is None else np.asarray(weights0)
    last: _Objective | None = None
    rounds = IRLS_ROUNDS if robust else 4
    for _round in range(rounds):
        obj = _Objective(problem, ident.basis, sigma, prior_w, np.sqrt(weights), loss)
        if ident.rank == 0:
            message = "no identifiable parameter (rank 0): nothing to fit"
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
        r_w = obj.cached_residuals(w)
        r_w = problem.residuals(x) if r_w is None else r_w
        if robust:
            # IRLS: new scale and weights from these residuals; settled -> done
            s_new = robust_noise(r_w, dof) if noise == "auto" else sigma
            w_new = loss_rho(r_w / (s_new * tuning), loss)[1]
            sigma_hat = s_new
            if (np.max(np.abs(w_new - weights), initial=0.0) < IRLS_WEIGHT_TOL
                    and abs(s_new / sigma - 1.0) < 1e-3):
                message = f"{message} (IRLS {loss}: settled after {_round + 1} rounds)"
                break
            sigma, weights = s_new, w_new
            if _round == rounds - 1:
                change = float(np.max(np.abs(w_new - obj.sqrt_w**2), initial=0.0))
                converged = False
                message = (f"IRLS ({loss}) did not settle in {rounds} rounds "
                           f"(weights still changing by {change:.2g})")
            continue
        sigma_hat = estimate_noise(problem, x, dof, r_w)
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
    sigma_hat = robust_noise(r_end, dof) if robust else estimate_noise(problem, x, dof, r_end)
    # the final cost, if the engine's last Jacobian was not at the final point
    final_rms = float(np.sqrt(np.mean(r_end**2)) * 1e3)
    if not rms or abs(rms[-1] - final_rms) > 1e-12:
        rms.append(final_rms)
        prior_end = w if prior_w is None else scipy.linalg.solve_triangular(
            prior_w[1], w - prior_w[0], lower=True)
        c_end = problem.constraint_residuals(x)[0]
        cost.append(0.5 * (data_cost(r_end, sigma, loss) + float(c_end @ c_end)
                           + float(prior_end @ prior_end)))
    used = last.sqrt_w**2 if last is not None else weights
    return Fit(
        method="lm", x=x, cov=cov, cost_history=cost, rms_history_mm=rms, iterations=iters,
        nfev=nfev, wall_time_s=time.perf_counter() - t0, converged=converged,
        message=message, noise_m=sigma, noise_estimated_m=sigma_hat, ident=ident,
        extra={"x_history": xs}, loss=loss,
        loss_scale_m=tuning * (last.noise if last is not None else sigma), weights=used,
    )


def require_touches(n_touch: int, n_free: int, rank: int) -> None:
    """Refuse a training set too small to identify the parameters (ProblemError).

    The rule the fit applies, and the program check before motion applies to the
    training share of a program: with fewer touches than estimated parameters, and
    the rank no higher than the touch count, the rank is limited by the touches, not by
    the set-up."""
    if n_touch <= rank and n_touch < n_free:
        raise ProblemError(
            f"{n_touch} touches cannot identify the parameters: {n_free} are estimated and "
            f"the touches limit the rank to {rank}; record at least {n_free} "
            "(several times that for a useful fit)"
        )


@dataclass(frozen=True)
class Screening:
    """Touches kept and rejected as gross errors (sample id, residual mm, score)."""

    kept: Samples
    rejected: tuple[tuple[str, float, float], ...]
    threshold: float
    sigma_m: float


def _robust_sigma(r: FloatArray) -> float:
    return float(1.4826 * np.median(np.abs(r - np.median(r))))


SCREEN_MAX_FRACTION = 0.05
"""The largest share of the training touches gross-error screening may reject."""


def screening_budget(n_train: int, max_fraction: float = SCREEN_MAX_FRACTION) -> int:
    """How many of ``n_train`` training touches screening may reject at most."""
    return int(np.floor(max_fraction * n_train))


def screen_outliers(problem: Problem, *, threshold: float = 6.0,
                    max_fraction: float = SCREEN_MAX_FRACTION,
                    noise: float | Literal["auto"] = "auto", loss: str = "linear"
                    ) -> Screening:
    """Reject gross errors one at a time: fit (LM), score every touch by its residual
    over a robust sigma (1.4826 MAD, floored at ``problem.noise``) and its leverage,
    ``|r| / (sigma sqrt(1 - h))`` (a leave-one-out residual: a designed program's
    touches carry high leverage and would otherwise hide their own errors), drop the
    worst above ``threshold``, refit; at most ``max_fraction`` of the touches.

    A touch that slipped off a small face's edge, or a gross reading error, leaves a
    residual of tenths of mm against um for the others: one such touch among 80 can
    pull the fit 0.4 mm away at other poses (measured on the twin). With a robust
    ``loss`` the scoring fits are robust ones, so that more gross errors than the
    budget do not drag the fit onto the good touches and get them rejected instead.

    When the touches left after a rejection are too few to fit, the ProblemError says
    that screening took them (which touches), not only that they are too few."""
    samples = problem.samples
    keep = np.ones(len(samples), dtype=bool)
    rejected: list[tuple[str, float, float]] = []
    sigma = problem.noise
    limit = screening_budget(len(samples), max_fraction)
    while True:
        prob = problem.with_samples(samples.subset(keep))
        try:
            fit = fit_lm(prob, noise=noise, loss=loss)
        except ProblemError as err:
            if not rejected:
                raise
            ids = ", ".join(r[0] for r in rejected)
            raise ProblemError(
                f"gross-error screening rejected {len(rejected)} of {len(samples)} training "
                f"touches ({ids}), and the {int(keep.sum())} left are too few: {err}") from err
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


# ---------------------------------------------------------------- result acceptance
PHYSICAL_RANGE: dict[str, float] = {
    "length_change_m": 0.020,
    "angle_change_rad": float(np.radians(2.0)),
    "gain_error": 0.02,
    "face_offset_change_m": 0.050,
    "face_tilt_change_rad": float(np.radians(5.0)),
    "prior_sigmas": 20.0,
    "residual_sigma_m": 50e-6,
    "downweighted_share": 0.25,
}
"""How far a calibrated parameter may move from nominal and still be a calibration.

- lengths (D-H a, d; tool offsets and length): 20 mm. An industrial arm is 1-5 mm off
  before calibration (NOTES.md), the default prior is 1 mm; a link "corrected" by more
  than 20 mm is a wrong nominal model, a moved fixture or a unit slip, not a D-H error.
- angles (theta offsets, alpha, beta): 2 deg. Mastering offsets and axis misalignments
  are hundredths to tenths of a degree; 2 deg at 1 m reach is 35 mm at the tool.
- indicator gain error: 2% (20000 ppm). A dial indicator's span error is a few um over
  12.7 mm (< 0.1%); 2% is 100 default prior sigmas.
- face offsets and tilts: 50 mm and 5 deg from the gauge file's nominal placement (a
  fixture placed by hand is a few mm and tenths of a degree off).
- and never less than ``prior_sigmas`` prior sigmas: a user who declares a looser prior
  is not refused by a bound tighter than the prior they gave.
- the tool length stays positive (the ball sits beyond the flange): a length <= 0 is
  not a tool (and the robot YAML refuses it).
- ``residual_sigma_m``, 50 um: the robust sigma (1.4826 MAD) of the training
  residuals after the fit. A dial indicator calibration leaves microns (the example
  data about 1 um, the twin's default profile about 4 um); tens of um left after the
  fit mean readings that are not a dial indicator's mm: a file in inches (1.43 mm left
  on the example), a count-down indicator (12.7 - r: 2.86 mm), a fixture moved during the
  session. The MAD, not the RMS: gross errors the robust loss ignores must not
  condemn the fit.
- ``downweighted_share``, 25%: a robust fit that down-weighted (weight below
  :data:`DOWNWEIGHT_REPORT`) more than this share of the training touches fitted
  a minority of them, not the data (10% of gross errors down-weights 10%, clean data
  none; a --noise-mm far below the real noise down-weights all).
"""


def out_of_range(problem: Problem, x: FloatArray) -> list[str]:
    """Parameters of x (P,) SI outside :data:`PHYSICAL_RANGE`, one text each (mm, deg)."""
    sp = problem.space
    lim = PHYSICAL_RANGE
    out: list[str] = []
    for i, name in enumerate(sp.names):
        change = float(x[i] - sp.nominal[i])
        if name == "indicator_gain":
            bound, value, unit = lim["gain_error"], float(x[i]), "ppm"
        elif "." in name:
            bound = lim["face_offset_change_m"] if sp.unit[i] == "m" else lim[
                "face_tilt_change_rad"]
            value, unit = change, "mm" if sp.unit[i] == "m" else "deg"
        else:
            bound = lim["length_change_m"] if sp.unit[i] == "m" else lim["angle_change_rad"]
            value, unit = change, "mm" if sp.unit[i] == "m" else "deg"
        bound = max(bound, lim["prior_sigmas"] * float(sp.sigma[i]))
        shown = {"mm": 1e3, "deg": float(np.degrees(1.0)), "ppm": 1e6}[unit]
        if not np.isfinite(value) or abs(value) > bound:
            what = "value" if unit == "ppm" else "change"
            out.append(f"{name} {what} {value * shown:+.6g} {unit} beyond +-{bound * shown:g} "
                       f"{unit}")
    i_len = sp.names.index("tool_length")
    if not x[i_len] > 0:
        out.append(f"tool_length {x[i_len] * 1e3:.6g} mm is not positive")
    return out


def rejection(problem: Problem, fit: Fit) -> str | None:
    """Why a fit is not a usable calibration (did not converge, left the physical range,
    left residuals no dial indicator leaves, or down-weighted too many touches: see
    :data:`PHYSICAL_RANGE`), or None when it is one. The reason is never empty."""
    if not fit.converged:
        why = fit.message.strip() or (
            f"the engine stopped after {fit.iterations} iterations without a reason "
            f"(rank {fit.ident.rank} of {len(fit.ident.names)} parameters)")
        return f"the fit ({fit.method}) did not converge: {why}"
    bad = out_of_range(problem, fit.x)
    if bad:
        more = f" (and {len(bad) - 3} more)" if len(bad) > 3 else ""
        return (f"the fit ({fit.method}) left the physical range: {'; '.join(bad[:3])}{more}")
    lim = PHYSICAL_RANGE
    r = problem.residuals(fit.x)
    sigma = _robust_sigma(r) if r.size else 0.0
    if not sigma <= lim["residual_sigma_m"]:
        return (f"the fit ({fit.method}) leaves training residuals of {sigma * 1e3:.3g} mm "
                f"(robust sigma), over the {lim['residual_sigma_m'] * 1e3:g} mm a dial "
                "indicator calibration leaves (microns): readings in inch? a count-down "
                "indicator (range - reading)? a fixture moved during the session?")
    if fit.loss != "linear" and fit.weights is not None and fit.weights.size:
        share = float(np.mean(fit.weights < DOWNWEIGHT_REPORT))
        if share > lim["downweighted_share"]:
            return (f"the robust fit ({fit.method}, {fit.loss}) down-weighted {share:.0%} of "
                    f"the training touches, over {lim['downweighted_share']:.0%}: it fits a "
                    "minority of them (is --noise-mm far below the real noise, or are many "
                    "readings wrong?)")
    return None


# ---------------------------------------------------------------- sessions
def held_out_count(n_ok: int) -> int:
    """How many of a session's n_ok good touches its export holds out for testing: a
    quarter (the seeded split's cap, :func:`calib.samples.held_out`; the former "at
    least 10" was cut back to n_ok // 4 by that cap below 40 touches)."""
    return n_ok // 4


def training_share(n: int, seed: int) -> NDArray[np.bool_]:
    """(n,) mask of the training touches a session export of n good touches makes."""
    return seeded_split(n, held_out_count(n), seed) == "train"
