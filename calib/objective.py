"""The MAP objective: residuals, weighted Jacobian, cost, posterior and predicted error.

One object, :class:`MapObjective`, owns everything the estimators, the identifiability
analysis, gross-error screening and program design compute from the weighted Jacobian
(docs/design.md, section 5). In the subspace coordinates ``w`` of a basis ``B`` of the
prior-scaled free parameters (``z = B w``, ``x = x_nominal + S z``) it is

    F(w) = [ sqrt(u) r(x) / sigma ;  c(x) ;  L^-1 (w - w0) ],      cost = 0.5 |F|^2,

with ``r`` the touch residuals (m, :meth:`calib.problem.Problem.residuals`), ``sigma``
the residual noise (m), ``u`` the IRLS weights of the touches (ones unless a robust
fit is reweighting them), ``c`` the stiff perpendicularity rows
(:meth:`calib.problem.Problem.constraint_residuals`, already per 1 urad) and
``N(w0, L L^T)`` the prior on ``w`` (default ``N(0, I)``). With a robust loss the
recorded cost replaces ``|r / sigma|^2`` by ``sum C^2 rho((r_i / sigma)^2 / C^2)``
(scipy's losses, ``C = ROBUST_TUNING[loss]`` in units of sigma); the prior and
constraint rows stay quadratic.

Without an :class:`~calib.identifiability.Identifiability` the basis is the identity
(all free coordinates): the analysis and the design work there, before any basis
exists.

The posterior covariance is the Laplace approximation with the original prior
``N(0, I)``: ``(A^T A + C^T C + I)^-1`` on the basis (A: data rows, C: constraint
rows), the prior on the rest; it is solved by Cholesky (the 1-urad constraint rows
make the information matrix stiff: an explicit inverse loses digits there), and a
matrix that is not positive definite is a :class:`~calib.errors.FitError`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import scipy.linalg

from calib.errors import FitError
from calib.kinematics import FloatArray
from calib.metrics import rigid_basis
from calib.problem import Problem

if TYPE_CHECKING:
    from calib.identifiability import Identifiability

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


def robust_sigma(r: FloatArray) -> float:
    """1.4826 MAD of r (N,): the residual sigma a few gross errors do not inflate."""
    return float(1.4826 * np.median(np.abs(r - np.median(r))))


def robust_noise(r: FloatArray, dof: float) -> float:
    """Residual sigma (m) robust to gross errors: 1.4826 MAD of r (N,) m, times
    sqrt(N / (N - dof)) for the fitted degrees of freedom (floored at 1 nm)."""
    n = r.size
    return max(robust_sigma(r) * float(np.sqrt(n / max(n - dof, 1.0))), 1e-9)


def spd_inverse(h: FloatArray, what: str) -> FloatArray:
    """The inverse (n, n) of a symmetric positive definite ``h`` by Cholesky,
    ``h = L L^T``, ``h^-1 = L^-T L^-1`` (symmetric to rounding); a :class:`FitError`
    naming ``what`` when ``h`` is not positive definite (or not finite).

    numpy's LAPACK, not scipy's ``cho_solve``: scipy's bundled OpenBLAS threads its
    triangular solves, and on a loaded 2-core machine one 32 x 32 solve took 10-25 ms
    (single-threaded: 0.04 ms); this takes 0.04 ms either way."""
    n = h.shape[0]
    if n == 0:
        return np.zeros((0, 0))
    if not np.all(np.isfinite(h)):
        raise FitError(f"{what}: the information matrix ({n} x {n}) is not positive "
                       "definite (it has non-finite entries)")
    try:
        lower = np.linalg.cholesky(h)
    except np.linalg.LinAlgError as err:
        raise FitError(f"{what}: the information matrix ({n} x {n}) is not positive "
                       f"definite ({err})") from err
    inv_lower = np.linalg.solve(lower, np.eye(n))
    return np.asarray(inv_lower.T @ inv_lower)


@dataclass(frozen=True)
class _Point:
    """The model at one full vector x: touch residuals r (N,) m and their Jacobian
    (N, n_free) over the free parameters (SI), constraint rows c (K,) and theirs
    (K, n_free); dc/dw (K, rank)."""

    x: FloatArray
    r: FloatArray
    jf: FloatArray
    c: FloatArray
    cf: FloatArray
    cj: FloatArray


class MapObjective:
    """The MAP objective of ``problem``'s touches (see the module docstring).

    Args:
        problem: the touches, parameter space, prior and constraint rows.
        ident: its identifiability (the basis ``B`` and null basis); None: the identity
            basis of all free coordinates, no null space.
        noise: residual sigma (m) weighting the touches; default ``problem.noise``.
        loss: 'linear' or a robust loss (see :data:`ROBUST_TUNING`).
        prior_w: (mean (rank,), lower-triangular square root (rank, rank)) of a prior on
            ``w`` replacing ``N(0, I)`` in F (SCKF+LM); the posterior keeps ``N(0, I)``.
        weights: (N,) IRLS weights of the touch rows (default ones).
    """

    def __init__(self, problem: Problem, ident: Identifiability | None = None,
                 noise: float | None = None, *, loss: str = "linear",
                 prior_w: tuple[FloatArray, FloatArray] | None = None,
                 weights: FloatArray | None = None) -> None:
        if loss not in ROBUST_TUNING:
            raise FitError(f"unknown loss '{loss}' (known: {', '.join(LOSSES)})")
        self.problem = problem
        space = problem.space
        self.idx = space.free_index
        self.sig = space.sigma[self.idx]
        n_free = self.idx.shape[0]
        self.basis: FloatArray = np.eye(n_free) if ident is None else ident.basis
        self.null_basis: FloatArray = (np.zeros((n_free, 0)) if ident is None
                                       else ident.null_basis)
        self.noise = problem.noise if noise is None else float(noise)
        self.loss = loss
        self.tuning = ROBUST_TUNING[loss]
        self.weights = (np.ones(len(problem.samples)) if weights is None
                        else np.asarray(weights, dtype=float))
        self.w0: FloatArray = np.zeros(self.rank)
        self.s_inv: FloatArray | None = None
        if prior_w is not None:
            self.w0 = prior_w[0]
            self.s_inv = scipy.linalg.solve_triangular(prior_w[1], np.eye(self.rank),
                                                       lower=True)
        self._point: _Point | None = None
        self._single: list[Problem] | None = None
        self.nfev = 0
        self.trace: list[tuple[float, float, FloatArray]] = []
        """(cost, train RMS mm, x) at each Jacobian evaluation (the engine's iterations)."""

    # ------------------------------------------------------------- coordinates
    @property
    def rank(self) -> int:
        """Number of subspace coordinates w."""
        return int(self.basis.shape[1])

    def x(self, w: FloatArray) -> FloatArray:
        """Full SI parameter vector (P,) of subspace coordinates w (rank,)."""
        return self.problem.space.x_from_z(self.basis @ w)

    def xs(self, ws: FloatArray) -> FloatArray:
        """Full vectors (K, P) of subspace coordinates (K, rank)."""
        sp = self.problem.space
        out = np.tile(sp.nominal, (ws.shape[0], 1))
        out[:, self.idx] += (ws @ self.basis.T) * self.sig
        return out

    def w_of(self, x: FloatArray) -> FloatArray:
        """Subspace coordinates (rank,) of a full vector x (its part in the basis)."""
        return self.basis.T @ self.problem.space.z_from_x(x)

    # ------------------------------------------------------------- evaluation
    def _at(self, x: FloatArray) -> _Point:
        """The model at x, evaluated once (the last point is kept)."""
        pt = self._point
        if pt is not None and np.array_equal(x, pt.x):
            return pt
        r, jac = self.problem.jacobian(x)
        c, jc = self.problem.constraint_residuals(x)
        b = self.basis
        jf, cf = jac[:, self.idx], jc[:, self.idx]
        pt = _Point(x=x.copy(), r=r, jf=jf, c=c, cf=cf, cj=(cf * self.sig) @ b)
        self._point = pt
        return pt

    def _prior(self, w: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Prior rows of F (rank,) and their Jacobian (rank, rank) at w."""
        if self.s_inv is None:
            return w, np.eye(w.shape[0])
        return self.s_inv @ (w - self.w0), self.s_inv

    def data_terms(self, f: FloatArray) -> tuple[FloatArray, FloatArray]:
        """C^2 rho(f^2 / C^2) and rho' of touch rows f (any shape) per noise."""
        if self.loss == "linear":
            return f * f, np.ones_like(f)
        rho, drho = loss_rho(f / self.tuning, self.loss)
        return self.tuning**2 * rho, drho

    def residuals(self, x: FloatArray) -> FloatArray:
        """Touch residuals (N,) m at x."""
        return self._at(x).r

    def rows(self, x: FloatArray, noise: float | None = None,
             weights: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """dF/dw at x: data rows (N, rank) per ``noise`` (default the objective's) times
        sqrt(``weights``) (default its IRLS weights), and constraint rows (K, rank)."""
        pt = self._at(x)
        s = self.noise if noise is None else noise
        u = self.weights if weights is None else weights
        return (pt.jf / (s / np.sqrt(u))[:, None] * self.sig) @ self.basis, pt.cj

    def weighted_jacobian(self, x: FloatArray) -> FloatArray:
        """Data and constraint rows of dF/dw at x stacked, (N + K, rank)."""
        return np.vstack(self.rows(x))

    def constraints(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Constraint rows c (K,) of F and dc/dw (K, rank) at x."""
        pt = self._at(x)
        return pt.c, pt.cj

    def constraints_many(self, ws: FloatArray) -> FloatArray:
        """Constraint rows (M, K) of F at M points ws (M, rank), in one batched call."""
        return self.problem.constraint_residuals_many(self.xs(ws))

    def touch_many(self, ws: FloatArray, k: int) -> FloatArray:
        """Touch ``k``'s residual per noise (M,) at M points ws (M, rank), batched."""
        return self.problem.residuals_many(self.xs(ws), np.array([k]))[:, 0] / self.noise

    def touch_row(self, k: int, x: FloatArray) -> tuple[float, FloatArray]:
        """Touch ``k`` alone at x: its residual per noise and its row of dF/dw (rank,)
        (a one-touch evaluation, for a sequential filter)."""
        if self._single is None:
            pb, n = self.problem, len(self.problem.samples)
            self._single = [pb.with_samples(pb.samples.subset(np.arange(n) == i))
                            for i in range(n)]
        r, jac = self._single[k].jacobian(x)
        return float(r[0]) / self.noise, (jac[0, self.idx] / self.noise * self.sig) @ self.basis

    # ------------------------------------------------------------- the engine's view
    def fun(self, w: FloatArray) -> FloatArray:
        """F(w) (N + K + rank,), for ``scipy.optimize.least_squares``."""
        self.nfev += 1
        pt = self._at(self.x(w))
        f = np.concatenate([pt.r * (np.sqrt(self.weights) / self.noise), pt.c,
                            self._prior(w)[0]])
        if not np.all(np.isfinite(f)):
            raise FitError("LM: residuals became non-finite (NaN/inf) during the fit")
        return f

    def jac(self, w: FloatArray) -> FloatArray:
        """dF/dw (N + K + rank, rank) at w; records (cost, RMS, x) in :attr:`trace`."""
        x = self.x(w)
        a, cj = self.rows(x)
        r = self._at(x).r
        self.trace.append((self.cost(w), float(np.sqrt(np.mean(r**2)) * 1e3), x))
        return np.vstack([a, cj, self._prior(w)[1]])

    # ------------------------------------------------------------- cost
    def cost(self, w: FloatArray) -> float:
        """0.5 |F|^2 at w (rank,), robust on the touch rows (see the module): the
        batched :meth:`cost_many` of one point, so every estimator's costs compare."""
        return float(self.cost_many(w[None])[0])

    def cost_many(self, ws: FloatArray) -> FloatArray:
        """0.5 |F|^2 (K,) of K points ws (K, rank) at once, constraint rows included: one
        batched forward kinematics, no loop over the members."""
        xs = self.xs(ws)
        f = self.problem.residuals_many(xs) / self.noise
        prior = ws if self.s_inv is None else (ws - self.w0) @ self.s_inv.T
        cost = np.sum(self.data_terms(f)[0], axis=1) + np.sum(prior * prior, axis=1)
        if self.problem.gauge.perpendicular:
            cost += np.sum(self.problem.constraint_residuals_many(xs) ** 2, axis=1)
        return 0.5 * cost

    def cost_and_grad(self, w: FloatArray) -> tuple[float, FloatArray]:
        """0.5 |F|^2 and its analytic gradient (rank,) at w (robust: J^T rho' f)."""
        pt = self._at(self.x(w))
        f = pt.r / self.noise
        data, drho = self.data_terms(f)
        p, pj = self._prior(w)
        jw = np.vstack([pt.jf / self.noise, pt.cf]) * self.sig @ self.basis
        grad = jw.T @ np.concatenate([drho * f, pt.c]) + pj.T @ p
        return 0.5 * float(np.sum(data) + pt.c @ pt.c + p @ p), grad

    def rms_mm(self, w: FloatArray) -> float:
        """Training residual RMS (mm) at w."""
        return float(np.sqrt(np.mean(self._at(self.x(w)).r ** 2)) * 1e3)

    # ------------------------------------------------------------- after the fit
    def information(self, x: FloatArray, noise: float | None = None,
                    weights: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """Data rows A (N, rank) and the posterior information ``A^T A + C^T C + I``
        (rank, rank) at x (``noise``, ``weights`` as in :meth:`rows`)."""
        a, cj = self.rows(x, noise, weights)
        return a, a.T @ a + cj.T @ cj + np.eye(a.shape[1])

    def posterior(self, x: FloatArray, noise: float | None = None,
                  weights: FloatArray | None = None) -> tuple[FloatArray, float]:
        """Posterior covariance (P, P) SI of x (zeros on held parameters) and the
        effective number of fitted parameters trace(cov A^T A).

        Identifiable directions: ``(A^T A + C^T C + I)^-1`` by Cholesky; the null
        directions keep their prior (unit variance in z)."""
        a, h = self.information(x, noise, weights)
        cov_w = spd_inverse(h, "posterior covariance")
        dof = float(np.trace(cov_w @ (a.T @ a)))
        nb = self.null_basis
        cov_z = self.basis @ cov_w @ self.basis.T + nb @ nb.T
        p = self.problem.n_params
        cov = np.zeros((p, p))
        cov[np.ix_(self.idx, self.idx)] = cov_z * np.outer(self.sig, self.sig)
        return cov, dof

    def leverage(self, x: FloatArray, noise: float | None = None) -> FloatArray:
        """Leverage (N,) of each touch under the posterior at x: a_i H^-1 a_i^T."""
        a, h = self.information(x, noise)
        cov_w = spd_inverse(h, "touch leverage")
        return np.einsum("ij,ij->i", a @ cov_w, a)

    def noise_estimate(self, x: FloatArray, dof: float) -> float:
        """Residual sigma (m) from the residuals at x for ``dof`` fitted parameters:
        dof-corrected RMS ('linear'), or 1.4826 MAD (:func:`robust_noise`, robust)."""
        r = self.residuals(x)
        if self.loss != "linear":
            return robust_noise(r, dof)
        return float(np.sqrt(np.sum(r**2) / max(r.size - dof, 1.0)))

    # ------------------------------------------------------------- predicted error
    def stylus_rows(self, q: FloatArray, reading: FloatArray | None = None,
                    x: FloatArray | None = None, aligned: bool = True) -> FloatArray:
        """Stylus-point Jacobian (3E, n_free) per prior sigma (z coordinates) at poses
        q (E, 6) rad with readings (E,) m (default 0), under x (default nominal); with
        ``aligned`` the rigid motions of the point set are projected out."""
        p, g = self._stylus(q, reading, x)
        g = g * self.sig
        if not aligned:
            return g
        qr = rigid_basis(p)
        return np.asarray(g - qr @ (qr.T @ g))

    def _stylus(self, q: FloatArray, reading: FloatArray | None,
                x: FloatArray | None) -> tuple[FloatArray, FloatArray]:
        """Stylus points (E, 3) m and their Jacobian (3E, n_free) SI at poses q."""
        x = self.problem.space.nominal if x is None else x
        reading = np.zeros(q.shape[0]) if reading is None else reading
        p, g = self.problem.stylus_jacobian_at(x, q, reading)
        return p, g.reshape(3 * p.shape[0], -1)[:, self.idx]

    def predicted_error(self, cov: FloatArray, q: FloatArray,
                        reading: FloatArray | None = None, x: FloatArray | None = None
                        ) -> dict[str, float]:
        """Predicted RMS 3-D stylus error (mm) at poses q (E, 6) rad, readings (E,) m
        (default 0), of a model x (default nominal) with covariance ``cov`` (P, P) SI:
        raw, and after the best rigid alignment (the six rigid motions of the point
        set projected out). First-order propagation; needs no truth."""
        p, g = self._stylus(q, reading, x)
        c = cov[np.ix_(self.idx, self.idx)]
        e = max(p.shape[0], 1)
        qr = rigid_basis(p)
        g_aligned = g - qr @ (qr.T @ g)
        raw = float(np.einsum("ij,ij->", g @ c, g)) / e
        aligned = float(np.einsum("ij,ij->", g_aligned @ c, g_aligned)) / e
        return {"n": int(p.shape[0]), "raw_rms_mm": float(np.sqrt(max(raw, 0.0)) * 1e3),
                "aligned_rms_mm": float(np.sqrt(max(aligned, 0.0)) * 1e3)}
