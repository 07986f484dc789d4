"""The seven estimators of the paper (Table II) behind one interface.

    fit(problem, method, *, seed=0, ident=None, observer=None) -> Fit

=========  ==================================================================
``sa``     M1 simulated annealing: scipy ``dual_annealing`` (generalised SA of
           Tsallis & Stariolo with its L-BFGS-B local search, analytic gradient).
``pso``    M2 particle swarm: a small vectorised global-best swarm written here;
           the whole swarm is evaluated in one batched FK call per iteration.
``ekf``    M3 extended Kalman filter: one sequential pass, Joseph-form update.
``de``     M4 differential evolution: scipy ``differential_evolution``,
           ``vectorized=True`` (one batched FK call per generation), no polish.
``sckf``   M5 square-root cubature Kalman filter (NOTES.md): one pass; the 2n
           cubature points of a touch are evaluated in one batched call.
``lm``     M6 Levenberg-Marquardt MAP fit (:func:`calib.fit.fit_lm`).
``sckf+lm`` M7 the paper's method: one SCKF pass gives LM its start point and its
           prior (mean and covariance).
=========  ==================================================================

All of them estimate the same thing: the identifiable subspace ``w`` of the
prior-scaled parameters (``z = B w``, see :mod:`calib.fit`), with the same prior and
noise model, so their costs ``0.5 |F|^2`` are comparable. The population and annealing
methods search the box ``|w_i| <= 4`` (4 prior sigmas along each identifiable
direction). All are deterministic for a seed. Every method's posterior covariance for
the predicted accuracy is the Laplace approximation at its own estimate.

Robust loss (``fit(..., loss='cauchy')``, :mod:`calib.fit`): LM runs it by IRLS;
SCKF+LM weighs the touches by a robust LM first, runs its SCKF pass with those
weights and a robust final LM; the SCKF alone gates each touch by its innovation
(:mod:`calib.estimators.filters`). SA, PSO, DE and the EKF keep the quadratic loss
(their Fit says ``loss='linear'``), measured on the example with 10% gross errors of
0.2-0.5 mm: the population methods search a +-4 sigma box where, far from the
optimum, every touch looks like an outlier under a re-descending loss and the prior
takes over (PSO 1.06 -> 1.55 mm held-out aligned, DE and SA no better); the EKF,
linearised at a start millimetres off, gated good touches (0.27 -> 0.54 mm). The
gated SCKF: 0.47 -> 0.28 and 0.40 -> 0.022 mm on two corruptions; robust LM and
SCKF+LM: 0.005-0.014 mm.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import differential_evolution, dual_annealing

from calib.errors import FitError
from calib.estimators.filters import ekf_update, sckf_update
from calib.fit import (
    ROBUST_TUNING,
    Fit,
    Observer,
    estimate_noise,
    fit_lm,
    loss_rho,
    posterior,
    robust_noise,
)
from calib.identifiability import Identifiability, analyse
from calib.kinematics import FloatArray
from calib.problem import Problem

BOX = 4.0
METHODS: dict[str, str] = {
    "sa": "M1 SA (scipy dual_annealing: generalised SA + L-BFGS-B local search)",
    "pso": "M2 PSO (vectorised global-best swarm)",
    "ekf": "M3 EKF (one sequential pass, Joseph form)",
    "de": "M4 DE (scipy differential_evolution, vectorized, no polish)",
    "sckf": "M5 SCKF (square-root cubature Kalman filter, one pass)",
    "lm": "M6 LM (MAP Levenberg-Marquardt, analytic Jacobian)",
    "sckf+lm": "M7 SCKF+LM (SCKF start point and prior, then LM)",
}
ROBUST_METHODS = frozenset({"lm", "sckf", "sckf+lm"})
"""The methods that apply a robust loss when asked (see the module docstring)."""
PAPER_LABEL = {"sa": "M1", "pso": "M2", "ekf": "M3", "de": "M4", "sckf": "M5", "lm": "M6",
               "sckf+lm": "M7"}


@dataclass
class Context:
    """What every estimator shares: the problem, its identifiable basis, the noise."""

    problem: Problem
    ident: Identifiability
    noise: float
    loss: str = "linear"

    @property
    def tuning(self) -> float:
        """The loss scale in units of the noise (inf for 'linear')."""
        return ROBUST_TUNING[self.loss]

    def data_terms(self, f: FloatArray) -> tuple[FloatArray, FloatArray]:
        """C^2 rho(f^2 / C^2) and rho' of touch rows f (any shape) per noise."""
        if self.loss == "linear":
            return f * f, np.ones_like(f)
        rho, drho = loss_rho(f / self.tuning, self.loss)
        return self.tuning**2 * rho, drho

    def gate(self) -> Callable[[float], float] | None:
        """The robust weight of a normalised innovation, for the filters (None: linear)."""
        if self.loss == "linear":
            return None

        def weight(e: float) -> float:
            return float(loss_rho(np.array([e / self.tuning]), self.loss)[1][0])

        return weight

    @property
    def basis(self) -> FloatArray:
        return self.ident.basis

    @property
    def rank(self) -> int:
        return self.ident.rank

    def x(self, w: FloatArray) -> FloatArray:
        """Full SI parameter vector of subspace coordinates w (rank,)."""
        return self.problem.space.x_from_z(self.basis @ w)

    def xs(self, ws: FloatArray) -> FloatArray:
        """Full vectors (K, P) of subspace coordinates (K, rank)."""
        sp = self.problem.space
        out = np.tile(sp.nominal, (ws.shape[0], 1))
        idx = sp.free_index
        out[:, idx] += (ws @ self.basis.T) * sp.sigma[idx]
        return out

    def cost_many(self, ws: FloatArray) -> FloatArray:
        """0.5 |F|^2 of K points (K, rank) at once: data, constraints and prior."""
        xs = self.xs(ws)
        r = self.problem.residuals_many(xs) / self.noise
        cost = np.sum(self.data_terms(r)[0], axis=1) + np.sum(ws * ws, axis=1)
        if self.problem.gauge.perpendicular:
            cost += np.array([np.sum(self.problem.constraint_residuals(x)[0] ** 2) for x in xs])
        return 0.5 * cost

    def cost(self, w: FloatArray) -> float:
        return float(self.cost_many(w[None])[0])

    def cost_and_grad(self, w: FloatArray) -> tuple[float, FloatArray]:
        """0.5 |F|^2 and its gradient J_F^T F (analytic)."""
        x = self.x(w)
        r, jac = self.problem.jacobian(x)
        c, jc = self.problem.constraint_residuals(x)
        idx = self.problem.space.free_index
        sig = self.problem.space.sigma[idx]
        f = r / self.noise
        data, drho = self.data_terms(f)
        jw = np.vstack([jac[:, idx] / self.noise, jc[:, idx]]) * sig @ self.basis
        grad = jw.T @ np.concatenate([drho * f, c]) + w
        return 0.5 * float(np.sum(data) + c @ c + w @ w), grad

    def rms_mm(self, w: FloatArray) -> float:
        r = self.problem.residuals(self.x(w))
        return float(np.sqrt(np.mean(r**2)) * 1e3)


def _finish(ctx: Context, method: str, w: FloatArray, cost: list[float], rms: list[float],
            iterations: int, nfev: int, t0: float, converged: bool, message: str,
            extra: dict[str, object] | None = None) -> Fit:
    """Common ending: checks, Laplace covariance, noise estimate, Fit record."""
    if not np.all(np.isfinite(w)):
        raise FitError(f"{method}: produced non-finite parameters")
    x = ctx.x(w)
    start_cost = cost[0] if cost else ctx.cost(np.zeros(ctx.rank))
    end_cost = ctx.cost(w)
    if not end_cost < start_cost:
        converged = False
        message = f"no improvement over the start point ({message})"
    if not cost or cost[-1] != end_cost:
        cost.append(end_cost)
        rms.append(ctx.rms_mm(w))
    a, c = _rows(ctx, x)
    r = ctx.problem.residuals(x)
    weights = ctx.data_terms(r / ctx.noise)[1]
    a = a * np.sqrt(weights)[:, None]   # robust: the touches as weighted at the estimate
    _, dof = posterior(ctx.problem, ctx.ident, x, ctx.noise, rows=(a, c))
    sigma_hat = (estimate_noise(ctx.problem, x, dof, r) if ctx.loss == "linear"
                 else robust_noise(r, dof))
    cov, _ = posterior(ctx.problem, ctx.ident, x, sigma_hat,
                       rows=(a * (ctx.noise / sigma_hat), c))
    return Fit(method=method, x=x, cov=cov, cost_history=cost, rms_history_mm=rms,
               iterations=iterations, nfev=nfev, wall_time_s=time.perf_counter() - t0,
               converged=converged, message=message, noise_m=ctx.noise,
               noise_estimated_m=sigma_hat, ident=ctx.ident,
               extra={"variant": METHODS[method], **(extra or {})}, loss=ctx.loss,
               loss_scale_m=ctx.tuning * ctx.noise, weights=weights)


def _rows(ctx: Context, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Data rows (per noise) and constraint rows of dF/dw at x."""
    _, jac = ctx.problem.jacobian(x)
    _, jc = ctx.problem.constraint_residuals(x)
    idx = ctx.problem.space.free_index
    sig = ctx.problem.space.sigma[idx]
    return (jac[:, idx] / ctx.noise * sig) @ ctx.basis, (jc[:, idx] * sig) @ ctx.basis


def _notify(observer: Observer | None, method: str, ctx: Context, k: int, cost: float,
            w: FloatArray) -> None:
    if observer is not None:
        observer(method, k, cost, ctx.x(w))


# ----------------------------------------------------------------- M1 SA
def fit_sa(ctx: Context, seed: int, observer: Observer | None = None,
           maxiter: int = 30, maxfun: int = 1500) -> Fit:
    """M1: scipy dual_annealing in the +-4 sigma box, local search with the analytic
    gradient. Iterations = annealing iterations; the history holds each new best."""
    t0 = time.perf_counter()
    cost: list[float] = [ctx.cost(np.zeros(ctx.rank))]
    rms: list[float] = [ctx.rms_mm(np.zeros(ctx.rank))]
    nfev = 0

    def f(w: FloatArray) -> float:
        nonlocal nfev
        nfev += 1
        return ctx.cost(w)

    def jac(w: FloatArray) -> FloatArray:
        return ctx.cost_and_grad(w)[1]

    def callback(w: FloatArray, value: float, context: int) -> bool:
        cost.append(float(value))
        rms.append(ctx.rms_mm(w))
        _notify(observer, "sa", ctx, len(cost) - 1, float(value), w)
        return False

    res = dual_annealing(f, bounds=[(-BOX, BOX)] * ctx.rank, seed=seed, maxiter=maxiter,
                         maxfun=maxfun, x0=np.zeros(ctx.rank), callback=callback,
                         minimizer_kwargs={"method": "L-BFGS-B", "jac": jac,
                                           "options": {"maxiter": 200}})
    done = bool(res.success) and "Maximum" not in str(res.message[0] if isinstance(
        res.message, list) else res.message)
    msg = "; ".join(res.message) if isinstance(res.message, list) else str(res.message)
    return _finish(ctx, "sa", res.x, cost, rms, int(res.nit), int(res.nfev), t0, done, msg)


# ----------------------------------------------------------------- M2 PSO
def fit_pso(ctx: Context, seed: int, observer: Observer | None = None, particles: int = 40,
            iterations: int = 100, inertia: float = 0.72, c1: float = 1.49,
            c2: float = 1.49, stall: int = 25, rtol: float = 1e-9) -> Fit:
    """M2: global-best PSO (Clerc-Kennedy constants), velocities clamped to the box
    width; converged when the best cost improves less than ``rtol`` (relative) over
    ``stall`` iterations. One particle starts at the prior mean."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    r = ctx.rank
    # initial swarm drawn from the prior (clipped to the box); one particle at its mean
    pos = np.clip(rng.normal(0.0, 1.0, (particles, r)), -BOX, BOX)
    pos[0] = 0.0
    vel = rng.normal(0.0, 0.1, (particles, r))
    val = ctx.cost_many(pos)
    best_pos, best_val = pos.copy(), val.copy()
    g = int(np.argmin(val))
    cost, rms = [float(val[g])], [ctx.rms_mm(pos[g])]
    converged, it = False, 0
    for it in range(1, iterations + 1):
        r1, r2 = rng.random((particles, r)), rng.random((particles, r))
        vel = inertia * vel + c1 * r1 * (best_pos - pos) + c2 * r2 * (best_pos[g] - pos)
        np.clip(vel, -BOX, BOX, out=vel)
        pos = np.clip(pos + vel, -BOX, BOX)
        val = ctx.cost_many(pos)
        better = val < best_val
        best_pos[better], best_val[better] = pos[better], val[better]
        g = int(np.argmin(best_val))
        cost.append(float(best_val[g]))
        _notify(observer, "pso", ctx, it, cost[-1], best_pos[g])
        if it > stall and cost[-stall - 1] - cost[-1] <= rtol * cost[-1]:
            converged = True
            break
    rms += [float("nan")] * (len(cost) - 2)
    rms.append(ctx.rms_mm(best_pos[g]))
    msg = (f"best cost stalled for {stall} iterations" if converged
           else f"iteration budget ({iterations}) reached while still improving")
    return _finish(ctx, "pso", best_pos[g], cost, rms, it, particles * (it + 1), t0,
                   converged, msg)


# ----------------------------------------------------------------- M3 EKF
def _touch_order(ctx: Context) -> range:
    return range(len(ctx.problem.samples))


def fit_ekf(ctx: Context, seed: int, observer: Observer | None = None) -> Fit:
    """M3: one pass, each touch linearised at the current estimate (Joseph form).
    Constraint pseudo-measurements are processed first. Iterations = touches."""
    t0 = time.perf_counter()
    pb = ctx.problem
    idx = pb.space.free_index
    sig = pb.space.sigma[idx]
    r = ctx.rank
    w, p = np.zeros(r), np.eye(r)
    cost, rms = [ctx.cost(w)], [ctx.rms_mm(w)]
    every = max(1, len(pb.samples) // 10)
    c, jc = pb.constraint_residuals(ctx.x(w))
    for row in range(c.shape[0]):
        w, p, _ = ekf_update(w, p, float(c[row]), (jc[row, idx] * sig) @ ctx.basis, 0.0, 1.0)
    single = [pb.with_samples(pb.samples.subset(np.arange(len(pb.samples)) == k))
              for k in _touch_order(ctx)]
    for k, one in enumerate(single):
        res, jac = one.jacobian(ctx.x(w))
        h_row = (jac[0, idx] / ctx.noise * sig) @ ctx.basis
        w, p, _ = ekf_update(w, p, float(res[0]) / ctx.noise, h_row, 0.0, 1.0)
        if (k + 1) % every == 0:
            cost.append(ctx.cost(w))
            rms.append(ctx.rms_mm(w))
            _notify(observer, "ekf", ctx, k + 1, cost[-1], w)
    return _finish(ctx, "ekf", w, cost, rms, len(single), len(single), t0, True,
                   f"one pass over {len(single)} touches", {"history_every_touches": every})


# ----------------------------------------------------------------- M4 DE
def fit_de(ctx: Context, seed: int, observer: Observer | None = None, popsize: int = 5,
           maxiter: int = 40) -> Fit:
    """M4: scipy differential_evolution (best1bin), vectorised population evaluation,
    no gradient polish (so the result is DE's own). One member starts at the prior mean."""
    t0 = time.perf_counter()
    cost: list[float] = [ctx.cost(np.zeros(ctx.rank))]
    rms: list[float] = [ctx.rms_mm(np.zeros(ctx.rank))]

    def f(ws: FloatArray) -> FloatArray:  # (rank, S) -> (S,)
        return ctx.cost_many(np.ascontiguousarray(ws.T))

    def callback(intermediate_result: object) -> None:
        value = float(intermediate_result.fun)  # type: ignore[attr-defined]
        cost.append(value)
        rms.append(float("nan"))
        _notify(observer, "de", ctx, len(cost) - 1, value,
                intermediate_result.x)  # type: ignore[attr-defined]

    rng = np.random.default_rng(seed)
    n_pop = popsize * ctx.rank
    init = np.clip(rng.normal(0.0, 1.0, (n_pop, ctx.rank)), -BOX, BOX)  # from the prior
    init[0] = 0.0
    res = differential_evolution(f, bounds=[(-BOX, BOX)] * ctx.rank, vectorized=True,
                                 updating="deferred", maxiter=maxiter, init=init, tol=1e-10,
                                 seed=seed, polish=False, callback=callback)
    rms[-1:] = [ctx.rms_mm(res.x)]
    return _finish(ctx, "de", res.x, cost, rms, int(res.nit), int(res.nfev), t0,
                   bool(res.success), str(res.message))


# ----------------------------------------------------------------- M5 SCKF
def sckf_pass(ctx: Context, observer: Observer | None = None, method: str = "sckf",
              weights: FloatArray | None = None,
              ) -> tuple[FloatArray, FloatArray, list[float], list[float]]:
    """One SCKF pass over the touches from the prior (w = 0, S = I).

    With a robust loss each touch is gated by its innovation (see
    :mod:`calib.estimators.filters`), or, with ``weights`` (N,), weighted by them
    (noise sigma / sqrt(weight)) instead.
    Returns the estimate w, its square-root covariance S (rank, rank), and the cost and
    residual-RMS histories (every N/10 touches)."""
    pb = ctx.problem
    r = ctx.rank
    w, s = np.zeros(r), np.eye(r)
    cost, rms = [ctx.cost(w)], [ctx.rms_mm(w)]
    every = max(1, len(pb.samples) // 10)
    for row in range(len(pb.gauge.perpendicular)):
        def h_c(pts: FloatArray, row: int = row) -> FloatArray:
            return np.array([pb.constraint_residuals(x)[0][row] for x in ctx.xs(pts)])
        w, s, _ = sckf_update(w, s, h_c, 0.0, 1.0)
    gate = ctx.gate() if weights is None else None
    for k in range(len(pb.samples)):
        def h(pts: FloatArray, k: int = k) -> FloatArray:
            return pb.residuals_many(ctx.xs(pts), np.array([k]))[:, 0] / ctx.noise
        s_r = 1.0 if weights is None else 1.0 / np.sqrt(max(float(weights[k]), 1e-12))
        w, s, _ = sckf_update(w, s, h, 0.0, s_r, gate)
        if (k + 1) % every == 0:
            cost.append(ctx.cost(w))
            rms.append(ctx.rms_mm(w))
            _notify(observer, method, ctx, k + 1, cost[-1], w)
    return w, s, cost, rms


def fit_sckf(ctx: Context, seed: int, observer: Observer | None = None) -> Fit:
    """M5: one square-root cubature Kalman filter pass (Q = 0)."""
    t0 = time.perf_counter()
    w, s, cost, rms = sckf_pass(ctx, observer)
    n = len(ctx.problem.samples)
    return _finish(ctx, "sckf", w, cost, rms, n, n * 2 * ctx.rank, t0, True,
                   f"one pass over {n} touches",
                   {"history_every_touches": max(1, n // 10),
                    "filter_sigma_trace": float(np.sum(s * s))})


# ----------------------------------------------------------------- M6 / M7
def fit_lm_method(ctx: Context, seed: int, observer: Observer | None = None) -> Fit:
    """M6: :func:`calib.fit.fit_lm` with the same noise as the other methods."""
    out = fit_lm(ctx.problem, ident=ctx.ident, noise=ctx.noise, observer=observer,
                 loss=ctx.loss)
    out.extra = {"variant": METHODS["lm"]}
    return out


def fit_sckf_lm(ctx: Context, seed: int, observer: Observer | None = None) -> Fit:
    """M7: SCKF pass, then LM from the SCKF estimate with the SCKF posterior as its prior
    (the paper's recipe). Note: that prior already holds the data once, so LM counts
    the touches twice; on well-posed set-ups this changes little, and the reported
    covariance is the Laplace one with the original prior, like every other method.

    With a robust loss, a gross error would enter twice as well: through the SCKF prior
    (where LM's weights cannot reach it) and through LM. So a robust LM from the
    nominal model with the original prior (M6) first weighs the touches, the SCKF pass
    weights each touch by that weight (noise sigma / sqrt(weight)) and the final,
    robust, LM starts from those weights: measured on the example with 10% gross
    errors, the gated SCKF alone passed some (0.28 mm held-out aligned), this 0.005 mm."""
    t0 = time.perf_counter()
    weights = None
    pilot_nfev = 0
    if ctx.loss != "linear":
        pilot = fit_lm(ctx.problem, ident=ctx.ident, noise=ctx.noise, loss=ctx.loss)
        weights, pilot_nfev = pilot.weights, pilot.nfev
    w_s, s_s, cost, rms = sckf_pass(ctx, observer, method="sckf+lm", weights=weights)
    lm = fit_lm(ctx.problem, ident=ctx.ident, noise=ctx.noise,
                x0=ctx.x(w_s), prior_w=(w_s, s_s), loss=ctx.loss, weights0=weights)
    w = ctx.basis.T @ ctx.problem.space.z_from_x(lm.x)
    # LM's history in the common cost (original prior), after the SCKF part
    history = lm.extra.get("x_history", [])
    for x_k in history if isinstance(history, list) else []:
        wk = ctx.basis.T @ ctx.problem.space.z_from_x(x_k)
        cost.append(ctx.cost(wk))
        rms.append(ctx.rms_mm(wk))
        _notify(observer, "sckf+lm", ctx, len(cost) - 1, cost[-1], wk)
    n = len(ctx.problem.samples)
    return _finish(ctx, "sckf+lm", w, cost, rms, n + lm.iterations,
                   n * 2 * ctx.rank + lm.nfev + pilot_nfev, t0, lm.converged,
                   f"SCKF pass over {n} touches, then LM: {lm.message}",
                   {"lm_iterations": lm.iterations})


FITTERS: dict[str, Callable[..., Fit]] = {
    "sa": fit_sa, "pso": fit_pso, "ekf": fit_ekf, "de": fit_de, "sckf": fit_sckf,
    "lm": fit_lm_method, "sckf+lm": fit_sckf_lm,
}


def fit(problem: Problem, method: str, *, seed: int = 0, ident: Identifiability | None = None,
        observer: Observer | None = None, noise: float | None = None,
        loss: str = "linear") -> Fit:
    """Run one estimator by name (see :data:`METHODS`) on the problem's touches.

    ``noise`` (m) is the residual sigma all methods weight with (default problem.noise);
    ``loss`` the loss on the touch rows, for every method (see the module docstring).
    """
    if method not in FITTERS:
        raise FitError(f"unknown method '{method}' (known: {', '.join(FITTERS)})")
    ident = ident or analyse(problem)
    if loss not in ROBUST_TUNING:
        raise FitError(f"unknown loss '{loss}' (known: {', '.join(ROBUST_TUNING)})")
    ctx = Context(problem=problem, ident=ident, noise=problem.noise if noise is None else noise,
                  loss=loss if method in ROBUST_METHODS else "linear")
    if ident.rank == 0:
        raise FitError("nothing is identifiable from these touches")
    return FITTERS[method](ctx, seed, observer)


__all__ = ["METHODS", "PAPER_LABEL", "Context", "fit"]
