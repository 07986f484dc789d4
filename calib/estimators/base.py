"""What the seven estimators share: the typed :class:`Estimator` protocol, the
:class:`Context` they run in, the common ending that turns an estimate into a
:class:`calib.fit.Fit` (the shared result type), and the registry :data:`ESTIMATORS`
that :func:`fit` looks a method up in (filled by the family modules
:mod:`~calib.estimators.population`, :mod:`~calib.estimators.filters` and
:mod:`~calib.estimators.lm` when :mod:`calib.estimators` is imported).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol, TypeVar

import numpy as np

from calib.errors import FitError
from calib.fit import Fit, Observer
from calib.identifiability import Identifiability, analyse
from calib.kinematics import FloatArray
from calib.objective import ROBUST_TUNING, MapObjective, loss_rho
from calib.problem import Problem

BOX = 4.0
"""Half-width of the search box of SA, PSO and DE in each identifiable coordinate w_i
(prior sigmas)."""
AT_BOUND_TOL = 1e-6
"""A coordinate within this distance (prior sigmas) of the box is reported at the bound."""
AT_BOUND_NEAR = 0.05
"""...and so is one within this fraction of the box whose cost still falls outward: DE
re-draws out-of-box trials inside the box and SA's best may be an annealing point, so
neither lands exactly on a binding bound (measured: 0.005-0.014 sigma short of a 0.3
sigma box, where PSO, which clips, sits on it)."""
METHODS: dict[str, str] = {
    "sa": "M1 SA (scipy dual_annealing: generalised SA + L-BFGS-B local search)",
    "pso": "M2 PSO (vectorised global-best swarm)",
    "ekf": "M3 EKF (one sequential pass, Joseph form)",
    "de": "M4 DE (scipy differential_evolution, vectorized, no polish)",
    "sckf": "M5 SCKF (square-root cubature Kalman filter, one pass)",
    "lm": "M6 LM (MAP Levenberg-Marquardt, analytic Jacobian)",
    "sckf+lm": "M7 SCKF+LM (SCKF start point, then LM under the original prior)",
}
ROBUST_METHODS = frozenset({"lm", "sckf", "sckf+lm"})
"""The methods that apply a robust loss when asked (see the module docstring)."""
PAPER_LABEL = {"sa": "M1", "pso": "M2", "ekf": "M3", "de": "M4", "sckf": "M5", "lm": "M6",
               "sckf+lm": "M7"}


@dataclass
class Context:
    """What every estimator shares: the problem, its identifiable basis, the noise, the
    loss, and the :class:`~calib.objective.MapObjective` they make (``objective``)."""

    problem: Problem
    ident: Identifiability
    noise: float
    loss: str = "linear"

    @cached_property
    def objective(self) -> MapObjective:
        """The MAP objective on the identifiable subspace (cost, gradient, rows)."""
        return MapObjective(self.problem, self.ident, self.noise, loss=self.loss)

    @property
    def tuning(self) -> float:
        """The loss scale in units of the noise (inf for 'linear')."""
        return ROBUST_TUNING[self.loss]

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


def finish(ctx: Context, method: str, w: FloatArray, cost: list[float], rms: list[float],
            iterations: int, nfev: int, t0: float, converged: bool, message: str,
            extra: dict[str, object] | None = None, box: float | None = None) -> Fit:
    """Common ending: checks, Laplace covariance, noise estimate, Fit record.

    ``box``: the half-width of the search box the method was confined to (None:
    unbounded); the coordinates of w on it go to ``Fit.at_bound``."""
    if not np.all(np.isfinite(w)):
        raise FitError(f"{method}: produced non-finite parameters")
    obj = ctx.objective
    x = obj.x(w)
    start_cost = cost[0] if cost else obj.cost(np.zeros(ctx.rank))
    end_cost = obj.cost(w)
    if not end_cost < start_cost:
        converged = False
        message = f"no improvement over the start point ({message})"
    if not cost or cost[-1] != end_cost:
        cost.append(end_cost)
        rms.append(obj.rms_mm(w))
    # robust: the touches as weighted at the estimate
    weights = obj.data_terms(obj.residuals(x) / ctx.noise)[1]
    _, dof = obj.posterior(x, weights=weights)
    sigma_hat = obj.noise_estimate(x, dof)
    cov, _ = obj.posterior(x, noise=sigma_hat, weights=weights)
    return Fit(method=method, x=x, cov=cov, cost_history=cost, rms_history_mm=rms,
               iterations=iterations, nfev=nfev, wall_time_s=time.perf_counter() - t0,
               converged=converged, message=message, noise_m=ctx.noise,
               noise_estimated_m=sigma_hat, ident=ctx.ident,
               extra={"variant": METHODS[method], **(extra or {})}, loss=ctx.loss,
               loss_scale_m=ctx.tuning * ctx.noise, weights=weights,
               at_bound=[] if box is None else at_bound(ctx, w, box))


def at_bound(ctx: Context, w: FloatArray, box: float) -> list[str]:
    """Names of the coordinates of w (rank,) on the box +-box: within
    :data:`AT_BOUND_TOL` of it, or within :data:`AT_BOUND_NEAR` x box of it with the
    cost gradient pointing into the box (the cost still falls outward).

    Coordinate i is the i-th identifiable direction (column i of the basis, prior-scaled
    parameters); it is named ``w<i>~<name>`` after the free parameter whose axis that
    direction follows (``Identifiability.basis_axes``)."""
    names = ctx.ident.basis_axes
    gap = box - np.abs(w)
    on = gap <= AT_BOUND_TOL
    near = gap <= AT_BOUND_NEAR * box
    if np.any(near & ~on):
        outward = np.sign(w) * ctx.objective.cost_and_grad(w)[1] < 0.0
        on |= near & outward
    return [f"w{i}~{names[i]}" for i in np.flatnonzero(on)]


def notify(observer: Observer | None, method: str, ctx: Context, k: int, cost: float,
            w: FloatArray) -> None:
    if observer is not None:
        observer(method, k, cost, ctx.objective.x(w))


class Estimator(Protocol):
    """One estimator: the subspace fit of ``ctx`` from the prior mean, deterministic
    for ``seed``; ``observer(method, k, cost, x)`` is called as the fit proceeds."""

    def __call__(self, ctx: Context, seed: int, observer: Observer | None = None) -> Fit: ...


ESTIMATORS: dict[str, Estimator] = {}
"""Method name (a key of :data:`METHODS`) -> its estimator (registration order; the
paper's order is :data:`METHODS`)."""


E = TypeVar("E", bound=Estimator)


def register(name: str) -> Callable[[E], E]:
    """Decorator: enter an estimator in :data:`ESTIMATORS` under ``name`` (the function
    keeps its own signature, extra keyword options included)."""
    if name not in METHODS:
        raise FitError(f"cannot register '{name}': not one of {', '.join(METHODS)}")

    def enter(estimator: E) -> E:
        ESTIMATORS[name] = estimator
        return estimator

    return enter


def fit(problem: Problem, method: str, *, seed: int = 0, ident: Identifiability | None = None,
        observer: Observer | None = None, noise: float | None = None,
        loss: str = "linear") -> Fit:
    """Run one estimator by name (see :data:`METHODS`) on the problem's touches.

    ``noise`` (m) is the residual sigma all methods weight with (default problem.noise);
    ``loss`` the loss on the touch rows, for every method (see the module docstring).
    """
    if method not in ESTIMATORS:
        raise FitError(f"unknown method '{method}' (known: {', '.join(ESTIMATORS)})")
    ident = analyse(problem) if ident is None else ident
    if loss not in ROBUST_TUNING:
        raise FitError(f"unknown loss '{loss}' (known: {', '.join(ROBUST_TUNING)})")
    ctx = Context(problem=problem, ident=ident, noise=problem.noise if noise is None else noise,
                  loss=loss if method in ROBUST_METHODS else "linear")
    if ident.rank == 0:
        raise FitError("nothing is identifiable from these touches")
    return ESTIMATORS[method](ctx, seed, observer)
