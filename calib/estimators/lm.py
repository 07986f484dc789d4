"""Least-squares estimators: M6 Levenberg-Marquardt (:func:`calib.fit.fit_lm`) and M7
SCKF+LM, the paper's method (one SCKF pass gives LM its start point)."""

from __future__ import annotations

import time

from calib.estimators.base import METHODS, Context, finish, notify, register
from calib.estimators.filters import sckf_pass
from calib.fit import Fit, Observer, fit_lm


# ----------------------------------------------------------------- M6 / M7
@register("lm")
def fit_lm_method(ctx: Context, seed: int, observer: Observer | None = None) -> Fit:
    """M6: :func:`calib.fit.fit_lm` with the same noise as the other methods."""
    out = fit_lm(ctx.problem, ident=ctx.ident, noise=ctx.noise, observer=observer,
                 loss=ctx.loss)
    out.extra = {"variant": METHODS["lm"]}
    return out


@register("sckf+lm")
def fit_sckf_lm(ctx: Context, seed: int, observer: Observer | None = None) -> Fit:
    """M7: SCKF pass, then LM from the SCKF estimate under the original prior (the
    paper's recipe: its LM, eqs. 27-29, starts from the SCKF's post estimate and has no
    prior term; ours keeps the prior every method has). Until 2026-12 the LM took the
    SCKF posterior as its prior, which already holds the data once, so the touches
    counted twice: where one SCKF pass had not converged (the twin's 480-touch
    sessions) that prior held LM near the SCKF's bias, 0.038 against LM's 0.031 mm
    median workspace error (seeds 1-5), and its predicted error was 0.8x the true.

    With a robust loss a robust LM from the nominal model with the original prior
    (M6) first weighs the touches, the SCKF pass weights each touch by that weight
    (noise sigma / sqrt(weight)) and the final, robust, LM starts from those weights:
    measured on the example with 10% gross errors, the gated SCKF alone passed some
    (0.28 mm held-out aligned), this 0.005 mm."""
    t0 = time.perf_counter()
    obj = ctx.objective
    weights = None
    pilot_nfev = 0
    if ctx.loss != "linear":
        pilot = fit_lm(ctx.problem, ident=ctx.ident, noise=ctx.noise, loss=ctx.loss)
        weights, pilot_nfev = pilot.weights, pilot.nfev
    w_s, _, cost, rms, _ = sckf_pass(ctx, observer, method="sckf+lm", weights=weights)
    lm = fit_lm(ctx.problem, ident=ctx.ident, noise=ctx.noise,
                x0=obj.x(w_s), loss=ctx.loss, weights0=weights)
    w = obj.w_of(lm.x)
    # LM's history in the common cost (original prior), after the SCKF part
    history = lm.extra.get("x_history", [])
    for x_k in history if isinstance(history, list) else []:
        wk = obj.w_of(x_k)
        cost.append(obj.cost(wk))
        rms.append(obj.rms_mm(wk))
        notify(observer, "sckf+lm", ctx, len(cost) - 1, cost[-1], wk)
    n = len(ctx.problem.samples)
    return finish(ctx, "sckf+lm", w, cost, rms, n + lm.iterations,
                   n * 2 * ctx.rank + lm.nfev + pilot_nfev, t0, lm.converged,
                   f"SCKF pass over {n} touches, then LM: {lm.message}",
                   {"lm_iterations": lm.iterations})
