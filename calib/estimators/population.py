"""Population and annealing estimators: M1 simulated annealing (scipy
``dual_annealing``), M2 particle swarm (vectorised, written here) and M4 differential
evolution (scipy ``differential_evolution``). All search the box ``|w_i| <= BOX`` of
the identifiable subspace coordinates (prior sigmas)."""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import differential_evolution, dual_annealing

from calib.estimators.base import BOX, Context, finish, notify, register
from calib.fit import Fit, Observer
from calib.kinematics import FloatArray


# ----------------------------------------------------------------- M1 SA
@register("sa")
def fit_sa(ctx: Context, seed: int, observer: Observer | None = None,
           maxiter: int = 30, maxfun: int = 1500, box: float = BOX) -> Fit:
    """M1: scipy dual_annealing in the +-box sigma box, local search with the analytic
    gradient. Iterations = annealing iterations; the history holds each new best.

    Converged = scipy's ``success``: dual_annealing has no convergence test of its own;
    it reports success when it ran its ``maxiter`` annealing iterations, and failure
    when the function budget ``maxfun`` (or a callback) stopped it first (``status``
    is 0 in both cases in scipy 1.17, so it does not tell them apart)."""
    t0 = time.perf_counter()
    obj = ctx.objective
    cost: list[float] = [obj.cost(np.zeros(ctx.rank))]
    rms: list[float] = [obj.rms_mm(np.zeros(ctx.rank))]
    nfev = 0

    def f(w: FloatArray) -> float:
        nonlocal nfev
        nfev += 1
        return obj.cost(w)

    def jac(w: FloatArray) -> FloatArray:
        return obj.cost_and_grad(w)[1]

    def callback(w: FloatArray, value: float, context: int) -> bool:
        cost.append(float(value))
        rms.append(obj.rms_mm(w))
        notify(observer, "sa", ctx, len(cost) - 1, float(value), w)
        return False

    res = dual_annealing(f, bounds=[(-box, box)] * ctx.rank, seed=seed, maxiter=maxiter,
                         maxfun=maxfun, x0=np.zeros(ctx.rank), callback=callback,
                         minimizer_kwargs={"method": "L-BFGS-B", "jac": jac,
                                           "options": {"maxiter": 200}})
    msg = "; ".join(res.message) if isinstance(res.message, list) else str(res.message)
    return finish(ctx, "sa", res.x, cost, rms, int(res.nit), int(res.nfev), t0,
                  bool(res.success), msg, box=box)


# ----------------------------------------------------------------- M2 PSO
@register("pso")
def fit_pso(ctx: Context, seed: int, observer: Observer | None = None, particles: int = 40,
            iterations: int = 100, inertia: float = 0.72, c1: float = 1.49,
            c2: float = 1.49, stall: int = 25, rtol: float = 1e-9, box: float = BOX) -> Fit:
    """M2: global-best PSO (Clerc-Kennedy constants), velocities clamped to the box
    width; converged when the best cost improves less than ``rtol`` (relative) over
    ``stall`` iterations. One particle starts at the prior mean."""
    t0 = time.perf_counter()
    obj = ctx.objective
    rng = np.random.default_rng(seed)
    r = ctx.rank
    # initial swarm drawn from the prior (clipped to the box); one particle at its mean
    pos = np.clip(rng.normal(0.0, 1.0, (particles, r)), -box, box)
    pos[0] = 0.0
    vel = rng.normal(0.0, 0.1, (particles, r))
    val = obj.cost_many(pos)
    best_pos, best_val = pos.copy(), val.copy()
    g = int(np.argmin(val))
    cost, rms = [float(val[g])], [obj.rms_mm(pos[g])]
    converged, it = False, 0
    for it in range(1, iterations + 1):
        r1, r2 = rng.random((particles, r)), rng.random((particles, r))
        vel = inertia * vel + c1 * r1 * (best_pos - pos) + c2 * r2 * (best_pos[g] - pos)
        np.clip(vel, -box, box, out=vel)
        pos = np.clip(pos + vel, -box, box)
        val = obj.cost_many(pos)
        better = val < best_val
        best_pos[better], best_val[better] = pos[better], val[better]
        g = int(np.argmin(best_val))
        cost.append(float(best_val[g]))
        notify(observer, "pso", ctx, it, cost[-1], best_pos[g])
        if it > stall and cost[-stall - 1] - cost[-1] <= rtol * cost[-1]:
            converged = True
            break
    rms += [float("nan")] * (len(cost) - 2)
    rms.append(obj.rms_mm(best_pos[g]))
    msg = (f"best cost stalled for {stall} iterations" if converged
           else f"iteration budget ({iterations}) reached while still improving")
    return finish(ctx, "pso", best_pos[g], cost, rms, it, particles * (it + 1), t0,
                  converged, msg, box=box)


# ----------------------------------------------------------------- M4 DE
@register("de")
def fit_de(ctx: Context, seed: int, observer: Observer | None = None, popsize: int = 5,
           maxiter: int = 40, box: float = BOX) -> Fit:
    """M4: scipy differential_evolution (best1bin), vectorised population evaluation,
    no gradient polish (so the result is DE's own). One member starts at the prior mean."""
    t0 = time.perf_counter()
    obj = ctx.objective
    cost: list[float] = [obj.cost(np.zeros(ctx.rank))]
    rms: list[float] = [obj.rms_mm(np.zeros(ctx.rank))]

    def f(ws: FloatArray) -> FloatArray:  # (rank, S) -> (S,)
        return obj.cost_many(np.ascontiguousarray(ws.T))

    def callback(intermediate_result: object) -> None:
        value = float(intermediate_result.fun)  # type: ignore[attr-defined]
        cost.append(value)
        rms.append(float("nan"))
        notify(observer, "de", ctx, len(cost) - 1, value,
                intermediate_result.x)  # type: ignore[attr-defined]

    rng = np.random.default_rng(seed)
    n_pop = popsize * ctx.rank
    init = np.clip(rng.normal(0.0, 1.0, (n_pop, ctx.rank)), -box, box)  # from the prior
    init[0] = 0.0
    res = differential_evolution(f, bounds=[(-box, box)] * ctx.rank, vectorized=True,
                                 updating="deferred", maxiter=maxiter, init=init, tol=1e-10,
                                 seed=seed, polish=False, callback=callback)
    rms[-1:] = [obj.rms_mm(res.x)]
    return finish(ctx, "de", res.x, cost, rms, int(res.nit), int(res.nfev), t0,
                  bool(res.success), str(res.message), box=box)
