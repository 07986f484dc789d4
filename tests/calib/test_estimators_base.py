"""What the seven estimators share (calib/estimators/base.py), each part against an
independent computation (issue 11 item 14: the mutation benchmark's survivors there):
the filters' robust gate against scipy's documented rho', the common ending
:func:`finish` against the posterior and noise estimate written out by hand, the
at-bound report against the box and finite differences of the cost, and :func:`fit`'s
dispatch (which loss and noise each method gets, and its error messages)."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np
import pytest

from calib import estimators
from calib.errors import FitError
from calib.estimators.base import (
    AT_BOUND_NEAR,
    AT_BOUND_TOL,
    ESTIMATORS,
    METHODS,
    Context,
    at_bound,
    finish,
    notify,
    register,
)
from calib.fit import Fit
from calib.identifiability import analyse
from calib.problem import Problem
from tests.conftest import gauge, part, scenario


def _problem() -> Problem:
    sc = scenario("plate_block_angles", 1)
    train = part(sc.samples, "train")
    return Problem(sc.nominal, gauge("plate_block_angles"),
                   train.subset(np.arange(len(train)) < 40), noise=2e-6)


def _context(loss: str = "linear") -> Context:
    pb = _problem()
    return Context(problem=pb, ident=analyse(pb), noise=3e-6, loss=loss)


def _gauss_newton_step(ctx: Context) -> np.ndarray:
    """One Gauss-Newton step from the prior mean (lower cost than w = 0)."""
    obj = ctx.objective
    w0 = np.zeros(ctx.rank)
    j, f = obj.jac(w0), obj.fun(w0)
    return np.asarray(-np.linalg.solve(j.T @ j, j.T @ f))


# ----------------------------------------------------------------- context, gate
def test_context_makes_the_objective_it_describes() -> None:
    """The context's objective has its noise, loss and basis; tuning is the loss scale."""
    ctx = _context("huber")
    obj = ctx.objective
    assert obj.noise == 3e-6 and obj.loss == "huber" and obj.problem is ctx.problem
    np.testing.assert_array_equal(obj.basis, ctx.ident.basis)
    assert ctx.basis is ctx.ident.basis and ctx.rank == ctx.ident.rank == obj.rank
    assert ctx.tuning == 1.345 and ctx.objective is obj
    assert Context(ctx.problem, ctx.ident, 1e-6).tuning == float("inf")


@pytest.mark.parametrize(("loss", "rho_prime"), [
    ("cauchy", lambda z: 1.0 / (1.0 + z)),
    ("soft_l1", lambda z: (1.0 + z) ** -0.5),
    ("huber", lambda z: 1.0 if z <= 1.0 else z ** -0.5),
])
def test_gate_is_scipys_rho_prime_of_the_innovation_per_loss_scale(
        loss: str, rho_prime: Any) -> None:
    """The filters' weight of a normalised innovation e is rho'((e / C)^2), scipy's
    documented derivative, C the loss scale; linear has no gate."""
    ctx = _context(loss)
    gate = ctx.gate()
    assert gate is not None
    for e in (0.0, 0.5, 1.345, 3.0, -7.0, 40.0):
        assert gate(e) == pytest.approx(rho_prime((e / ctx.tuning) ** 2), rel=1e-12)
    assert Context(ctx.problem, ctx.ident, 1e-6).gate() is None


# ----------------------------------------------------------------- finish
def _by_hand(ctx: Context, w: np.ndarray, weights: np.ndarray
             ) -> tuple[np.ndarray, float, np.ndarray]:
    """x, the noise estimate and the posterior covariance (P, P) of finish, written out:
    H = A^T A + C^T C + I with A = sqrt(u) J / s, dof = trace(H^-1 A^T A) at s = the
    context's noise, then the covariance at the re-estimated noise."""
    pb, obj = ctx.problem, ctx.objective
    sp = pb.space
    idx, sig = sp.free_index, sp.sigma[sp.free_index]
    x = sp.nominal.copy()
    x[idx] += sig * (ctx.basis @ w)
    r, jac = pb.jacobian(x)
    j = jac[:, idx] * sig @ ctx.basis
    cj = pb.constraint_residuals(x)[1][:, idx] * sig @ ctx.basis

    def info(s: float) -> tuple[np.ndarray, np.ndarray]:
        a = j * np.sqrt(weights)[:, None] / s
        return a, np.linalg.inv(a.T @ a + cj.T @ cj + np.eye(ctx.rank))

    a, hinv = info(ctx.noise)
    dof = float(np.trace(hinv @ a.T @ a))
    if ctx.loss == "linear":
        sigma_hat = float(np.sqrt(np.sum(r**2) / (r.size - dof)))
    else:
        mad = 1.4826 * np.median(np.abs(r - np.median(r)))
        sigma_hat = float(mad * np.sqrt(r.size / (r.size - dof)))
    _, hinv = info(sigma_hat)
    nb = obj.null_basis
    cov = np.zeros((pb.n_params, pb.n_params))
    cov[np.ix_(idx, idx)] = (ctx.basis @ hinv @ ctx.basis.T + nb @ nb.T) * np.outer(sig, sig)
    return x, sigma_hat, cov


@pytest.mark.parametrize("loss", ["linear", "cauchy"])
def test_finish_is_the_laplace_posterior_at_the_re_estimated_noise(loss: str) -> None:
    """finish records x(w), the posterior covariance at the re-estimated noise with the
    touches weighted as at the estimate (rho' of r / noise / C by hand), the end cost and
    RMS appended to the histories, and the method's own fields."""
    ctx = _context(loss)
    obj = ctx.objective
    w = _gauss_newton_step(ctx)
    start = obj.cost(np.zeros(ctx.rank))
    assert obj.cost(w) < 0.5 * start
    r_over = ctx.problem.residuals(obj.x(w)) / ctx.noise
    u: np.ndarray = (np.ones_like(r_over) if loss == "linear"
                     else 1.0 / (1.0 + (r_over / ctx.tuning) ** 2))
    x, sigma_hat, cov = _by_hand(ctx, w, u)
    fit = finish(ctx, "sckf", w, [start], [1.0], iterations=7, nfev=11, t0=0.0,
                 converged=True, message="done", extra={"k": 1})
    assert isinstance(fit, Fit)
    np.testing.assert_allclose(fit.x, x, rtol=1e-12, atol=1e-15)
    assert fit.weights is not None and fit.cov is not None
    np.testing.assert_allclose(fit.weights, np.asarray(u), rtol=1e-10)
    assert fit.noise_estimated_m == pytest.approx(sigma_hat, rel=1e-8)
    np.testing.assert_allclose(fit.cov, cov, rtol=1e-6, atol=1e-6 * np.abs(cov).max())
    assert fit.cost_history == pytest.approx([start, obj.cost(w)], rel=1e-12)
    rms = np.sqrt(np.mean(ctx.problem.residuals(x) ** 2)) * 1e3
    assert fit.rms_history_mm == pytest.approx([1.0, rms], rel=1e-12)
    assert (fit.method, fit.iterations, fit.nfev, fit.converged, fit.message) == (
        "sckf", 7, 11, True, "done")
    assert fit.extra == {"variant": METHODS["sckf"], "k": 1}
    assert fit.noise_m == ctx.noise and fit.loss == loss and fit.ident is ctx.ident
    assert fit.loss_scale_m == ctx.tuning * ctx.noise
    assert fit.at_bound == [] and fit.wall_time_s > 0.0


def test_finish_without_improvement_and_with_the_end_cost_recorded() -> None:
    """No lower cost than the start is not converged, saying so around the method's
    message; a history ending at the end cost is not extended; non-finite parameters
    are a FitError naming the method."""
    ctx = _context()
    obj = ctx.objective
    zero = np.zeros(ctx.rank)
    fit = finish(ctx, "pso", zero, [], [], 1, 1, 0.0, True, "max iterations")
    assert fit.converged is False
    assert fit.message == "no improvement over the start point (max iterations)"
    assert fit.cost_history == [obj.cost(zero)]
    w = _gauss_newton_step(ctx)
    end = obj.cost(w)
    fit = finish(ctx, "de", w, [2 * end, end], [2.0, 1.0], 2, 5, 0.0, True, "ok")
    assert fit.converged and fit.message == "ok"
    assert fit.cost_history == [2 * end, end] and fit.rms_history_mm == [2.0, 1.0]
    # the start is the history's first cost when there is one (here below the end)
    t0 = time.perf_counter()
    fit = finish(ctx, "de", w, [0.5 * end], [1.0], 2, 5, t0, True, "ok")
    assert fit.converged is False and fit.message.startswith("no improvement")
    assert 0.0 <= fit.wall_time_s < time.perf_counter() - t0 + 1e-9
    with pytest.raises(FitError, match=r"^ekf: produced non-finite parameters$"):
        finish(ctx, "ekf", np.full(ctx.rank, np.nan), [], [], 0, 0, 0.0, True, "")


def test_at_bound_names_coordinates_on_the_box_or_pushing_out_of_it() -> None:
    """On the box (within AT_BOUND_TOL) a coordinate is named w<i>~<axis>; within
    AT_BOUND_NEAR x box only if the cost falls outward (sign by finite differences of
    the cost); inside the box, never. finish reports them for a boxed method."""
    ctx = _context()
    obj = ctx.objective
    box = 4.0
    w = np.clip(_gauss_newton_step(ctx), -1.0, 1.0)
    names = ctx.ident.basis_axes
    assert at_bound(ctx, w, box) == []
    w_on = w.copy()
    w_on[0] = box
    w_on[1] = -(box - 0.5 * AT_BOUND_TOL)
    assert at_bound(ctx, w_on, box) == [f"w0~{names[0]}", f"w1~{names[1]}"]
    # near: 0.5 of the near band inside, both signs of the coordinate
    h = 1e-6
    expect = []
    w_near = w.copy()
    for i, s in ((2, 1.0), (3, -1.0)):
        w_near[i] = s * (box - 0.5 * AT_BOUND_NEAR * box)
    for i in (2, 3):
        e = np.zeros(ctx.rank)
        e[i] = h
        slope = (obj.cost(w_near + e) - obj.cost(w_near - e)) / (2 * h)
        if np.sign(w_near[i]) * slope < 0:
            expect.append(f"w{i}~{names[i]}")
    assert at_bound(ctx, w_near, box) == expect
    # a band twice as wide would not reach; the far side of the band is never near
    w_out = w.copy()
    w_out[2] = box - 2 * AT_BOUND_NEAR * box
    assert at_bound(ctx, w_out, box) == []
    fit = finish(ctx, "pso", w_on, [1e30], [1.0], 1, 1, 0.0, True, "ok", box=box)
    assert fit.at_bound == [f"w0~{names[0]}", f"w1~{names[1]}"]


def test_at_bound_near_band_follows_the_gradient_sign(monkeypatch: pytest.MonkeyPatch
                                                      ) -> None:
    """With the gradient forced outward every near coordinate is named, whatever its
    sign; inward (even slightly, 0.5) or flat (0), none is, while one on the box still
    is. Both bands are closed: a gap of exactly AT_BOUND_TOL (box = TOL, w = 0) is on
    the box, one of exactly AT_BOUND_NEAR x box (box 20, |w| 19) is near."""
    ctx = _context()
    names = ctx.ident.basis_axes
    assert AT_BOUND_NEAR * 20.0 == 1.0
    box = 20.0
    w = np.zeros(ctx.rank)
    w[0], w[1], w[2] = 19.0, -19.0, box
    for slope, expect in ((-1.0, [0, 1, 2]), (0.5, [2]), (0.0, [2])):
        grad = np.zeros(ctx.rank) + slope * np.sign(w)   # +0.0 where flat
        monkeypatch.setattr(ctx.objective, "cost_and_grad",
                            lambda v, g=grad: (0.0, g))
        assert at_bound(ctx, w, box) == [f"w{i}~{names[i]}" for i in expect], slope
    # near only, none on the box: still named when the cost falls outward
    w[2] = 0.0
    monkeypatch.setattr(ctx.objective, "cost_and_grad", lambda v: (0.0, -np.sign(v)))
    assert at_bound(ctx, w, box) == [f"w0~{names[0]}", f"w1~{names[1]}"]
    assert at_bound(ctx, np.zeros(ctx.rank), AT_BOUND_TOL) == [
        f"w{i}~{names[i]}" for i in range(ctx.rank)]


# ----------------------------------------------------------------- dispatch
def test_notify_passes_the_full_vector() -> None:
    """The observer sees (method, k, cost, x(w)); no observer is fine."""
    ctx = _context()
    seen: list[tuple[str, int, float, np.ndarray]] = []
    w = np.full(ctx.rank, 0.1)
    notify(lambda m, k, c, x: seen.append((m, k, c, x)), "de", ctx, 3, 2.5, w)
    notify(None, "de", ctx, 3, 2.5, w)
    assert len(seen) == 1 and seen[0][:3] == ("de", 3, 2.5)
    np.testing.assert_array_equal(seen[0][3], ctx.objective.x(w))


def test_fit_dispatch_gives_each_method_its_loss_noise_and_basis(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """fit() hands the estimator a context with the given noise (default the problem's),
    the robust loss only for the robust methods, the given identifiability (not a new
    analysis), the seed and the observer; bad names and a rank-0 analysis are errors
    naming what is known."""
    assert set(estimators.ESTIMATORS) == set(METHODS)
    pb = _problem()
    ident = analyse(pb)
    got: list[tuple[Context, int, object]] = []

    def fake(ctx: Context, seed: int, observer: object = None) -> Any:
        got.append((ctx, seed, observer))
        return "fit"

    for m in ("lm", "pso"):
        monkeypatch.setitem(ESTIMATORS, m, fake)
    observer = print
    assert estimators.fit(pb, "lm", seed=4, ident=ident, observer=observer, noise=5e-6,
                          loss="cauchy") == "fit"
    ctx, seed, obs = got[-1]
    assert (ctx.loss, ctx.noise, seed, obs) == ("cauchy", 5e-6, 4, observer)
    assert ctx.ident is ident and ctx.problem is pb
    estimators.fit(pb, "pso", ident=ident, loss="cauchy")
    ctx, seed, obs = got[-1]
    assert (ctx.loss, ctx.noise, seed, obs) == ("linear", pb.noise, 0, None)
    with pytest.raises(FitError, match=r"^unknown method 'ga' \(known: ") as err:
        estimators.fit(pb, "ga", ident=ident)
    known = str(err.value).removeprefix("unknown method 'ga' (known: ").removesuffix(")")
    assert sorted(known.split(", ")) == sorted(METHODS)
    # without an analysis, fit() makes one of the problem
    estimators.fit(pb, "pso")
    assert got[-1][0].ident.rank == ident.rank
    np.testing.assert_allclose(np.abs(got[-1][0].ident.basis), np.abs(ident.basis),
                               atol=1e-9)
    with pytest.raises(FitError, match=r"^unknown loss 'l2' \(known: linear, soft_l1, "
                                       r"huber, cauchy\)$"):
        estimators.fit(pb, "lm", ident=ident, loss="l2")
    with pytest.raises(FitError, match=r"^nothing is identifiable from these touches$"):
        estimators.fit(pb, "lm", ident=dataclasses.replace(ident, rank=0))
    with pytest.raises(FitError, match=r"^cannot register 'ga': not one of sa, pso, ekf, "
                                       r"de, sckf, lm, sckf\+lm$"):
        register("ga")
    assert len(got) == 3


def test_register_enters_the_estimator_under_its_name(monkeypatch: pytest.MonkeyPatch
                                                      ) -> None:
    """register(name) returns the function unchanged and makes it ESTIMATORS[name]."""
    monkeypatch.setitem(ESTIMATORS, "sa", ESTIMATORS["sa"])

    def mine(ctx: Context, seed: int, observer: object = None) -> Any:
        return None

    assert register("sa")(mine) is mine
    assert ESTIMATORS["sa"] is mine
