"""Levenberg-Marquardt (the paper's M6): MAP on the identifiable subspace.

The estimate minimises

    |r(x) / sigma|^2 + |c(x)|^2 + |z|^2,     z = B w,   x = x_nominal + S z,

over ``w``: ``r`` are the touch residuals (m), ``sigma`` the residual noise (m), ``c`` the
stiff constraint rows, ``z`` the estimated parameters in units of their prior sigma
``S``, and ``B`` an orthonormal basis of the identifiable directions (from
:mod:`calib.identifiability`): unidentifiable combinations stay at their prior mean
instead of wandering. The engine is ``scipy.optimize.least_squares(method='lm')``
(MINPACK) with the analytic Jacobian; ``F``, its Jacobian, the cost, the posterior and
the noise re-estimate are those of :class:`calib.objective.MapObjective` (which also
defines the losses below).

``noise='auto'`` re-estimates sigma from the post-fit residuals (dof-corrected) and
refits with it until the two agree to ``NOISE_RTOL`` (0.1%), at most ``NOISE_ROUNDS``
rounds, so the balance between data and prior, and the posterior covariance, follow
the data. The Fit's ``noise_m`` is the sigma the final round was weighted with (its
last cost too), ``noise_estimated_m`` what its residuals show, and ``noise_settled``
says whether they agreed before the cap.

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
The scale is re-estimated for the first ``NOISE_ROUNDS`` rounds only, then held: a
median can jump between two neighbouring residuals and back from round to round, and
the weights would follow that 2-cycle to the round cap. A fit whose scale was held says
so in its message, and its ``noise_settled`` is whether the final residuals agree with
the held scale to ``NOISE_RTOL``.
Cauchy (the default) re-descends: a touch 100 sigma off (a 0.2 mm slip against ~2 um
of noise) gets a weight of 1 / (1 + 20^2); Huber and soft-L1 keep a constant pull past
their scale (on the hardest of the measured corruptions 0.015 mm against Cauchy's 0.011).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from calib.errors import FitError, ProblemError
from calib.identifiability import Identifiability, analyse, consistent
from calib.kinematics import FloatArray
from calib.objective import (
    DEFAULT_LOSS,
    LOSSES,
    ROBUST_TUNING,
    Loss,
    MapObjective,
    loss_rho,
    robust_noise,
    robust_sigma,
)
from calib.problem import Problem
from calib.samples import Samples, seeded_split

__all__ = ["DEFAULT_LOSS", "LOSSES", "ROBUST_TUNING", "Fit", "Loss", "fit_lm", "loss_rho",
           "rejection", "robust_noise", "screen_outliers"]

DOWNWEIGHT_REPORT = 0.5
"""Touches whose final weight is below this are listed as down-weighted in the report."""
IRLS_ROUNDS = 60
IRLS_WEIGHT_TOL = 1e-4
NOISE_RTOL = 1e-3
"""``noise='auto'`` (and the IRLS scale) has settled when the sigma the residuals show
differs from the sigma the round was weighted with by less than this (relative). Far
below the estimate's own sampling error (1 / sqrt(2 (N - dof)): 6% for 160 touches);
measured, each round shrinks the mismatch 100x or more (plate_block_angles, starts from
1 nm to 3 mm: 1.3x off -> 7e-4 in one round), so it costs one round more than 1% would."""
NOISE_ROUNDS = 10
"""At most this many least-squares rounds with ``noise='auto'`` (measured: 2-5 from
starts 1 nm to 3 mm, against 1.76 um); a fit that reaches it reports
``noise_settled=False``. With a robust loss it is also the round after which the robust
scale is held (see the module docstring)."""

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
        noise_m: residual sigma (m) the final fit was weighted with (and its final cost
            computed with).
        noise_estimated_m: sigma estimated from the post-fit residuals (m).
        noise_settled: False when ``noise='auto'`` (or IRLS) stopped at its round cap
            with noise_m still more than :data:`NOISE_RTOL` from the sigma the
            residuals show (fixed noise: True).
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
    noise_settled: bool = True


@dataclass
class _Rounds:
    """What the LM rounds of one fit gathered: histories and counts."""

    cost: list[float] = field(default_factory=list)
    rms: list[float] = field(default_factory=list)
    xs: list[FloatArray] = field(default_factory=list)
    nfev: int = 0
    converged: bool = False
    message: str = ""
    sigma_hat: float | None = None
    """The sigma the last settled round's residuals show (None before one)."""
    noise_settled: bool = True
    scale_held: bool = False
    """The robust scale was held after NOISE_ROUNDS rounds (then noise_settled says
    whether the final residuals agree with it)."""

    def run(self, obj: MapObjective, w: FloatArray, max_nfev: int,
            observer: Observer | None) -> FloatArray:
        """One MINPACK LM fit of ``obj`` from w; its histories appended; the estimate."""
        res = least_squares(obj.fun, w, jac=obj.jac, method="lm", xtol=1e-10, ftol=1e-10,
                            gtol=1e-10, max_nfev=max_nfev)
        for c_k, rms_k, x_k in obj.trace:
            self.cost.append(c_k)
            self.rms.append(rms_k)
            self.xs.append(x_k)
            if observer is not None:
                observer("lm", len(self.cost) - 1, c_k, x_k)
        self.nfev += obj.nfev
        self.converged, self.message = bool(res.status > 0), str(res.message)
        return np.asarray(res.x, dtype=float)


def _reweigh(obj: MapObjective, x: FloatArray, auto: bool, done: _Rounds
             ) -> tuple[float, FloatArray, bool]:
    """After a round at x: the sigma and touch weights of the next round, and whether
    they settled (the fit at ``obj``'s sigma and weights is the answer); the sigma the
    residuals show goes to ``done.sigma_hat``."""
    dof = obj.posterior(x)[1]
    if obj.loss != "linear":
        shown = obj.noise_estimate(x, dof)
        s_new = shown if auto else obj.noise
        w_new = loss_rho(obj.residuals(x) / (s_new * obj.tuning), obj.loss)[1]
        # the covariance follows the residuals' sigma even where a fixed sigma weighs
        # them (before, a fixed 5 um weighting sigma also scaled the covariance: M6's
        # predicted error came out twice the 2.3 um touches' on the twin)
        done.sigma_hat = shown
        settled = (np.max(np.abs(w_new - obj.weights), initial=0.0) < IRLS_WEIGHT_TOL
                   and abs(s_new / obj.noise - 1.0) < NOISE_RTOL)
        return s_new, w_new, bool(settled)
    s_new = done.sigma_hat = obj.noise_estimate(x, dof)
    if not auto or abs(s_new / obj.noise - 1.0) < NOISE_RTOL:
        return obj.noise, obj.weights, True
    return s_new, obj.weights, False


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
    """Levenberg-Marquardt MAP fit of the :class:`calib.objective.MapObjective` (see the
    module docstring).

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
    ident = analyse(problem) if ident is None else ident
    require_touches(len(problem.samples), len(problem.space.free_names), ident.rank)
    sigma = problem.noise if noise == "auto" else float(noise)
    obj = MapObjective(problem, ident, sigma, loss=loss, prior_w=prior_w, weights=weights0)
    w = obj.w_of(problem.space.nominal if x0 is None else x0)
    weights = obj.weights
    done = _Rounds(message="no identifiable parameter (rank 0): nothing to fit")
    rounds = IRLS_ROUNDS if loss != "linear" else NOISE_ROUNDS
    for k in range(rounds if ident.rank else 0):
        if k:
            obj = MapObjective(problem, ident, sigma, loss=loss, prior_w=prior_w,
                               weights=weights)
        w = done.run(obj, w, max_nfev, observer)
        if not done.converged:
            break
        # the robust scale is re-estimated for NOISE_ROUNDS rounds, then held: a
        # median's estimate can jump between two neighbouring residuals from one round
        # to the next (a 2-cycle; seen at 0.16 %), and with the scale fixed the rounds
        # are a majorise-minimise descent that settles
        scale = noise == "auto" and (loss == "linear" or k < NOISE_ROUNDS)
        sigma, weights, settled = _reweigh(obj, obj.x(w), scale, done)
        if settled:
            _settled(done, obj, k, held=noise == "auto" and not scale)
            break
        if k == rounds - 1:
            _unsettled(done, obj, weights, sigma, rounds)
    return _fit_record(obj, ident, w, done, time.perf_counter() - t0)


def _settled(done: _Rounds, obj: MapObjective, k: int, held: bool) -> None:
    """Record that round k settled; with ``held`` the robust scale was held, not settled
    (the message says so; :func:`_fit_record` then checks the residuals against it)."""
    if obj.loss != "linear":
        done.message += f" (IRLS {obj.loss}: settled after {k + 1} rounds)"
    if held:
        done.message += (f" (robust scale held at {obj.noise * 1e3:.4g} mm after "
                         f"{NOISE_ROUNDS} rounds)")
        done.scale_held = True


def _unsettled(done: _Rounds, obj: MapObjective, weights: FloatArray, sigma: float,
               rounds: int) -> None:
    """Record that the last round still moved the noise (or the IRLS weights): the
    fit keeps the sigma it used and says which one the residuals show."""
    done.noise_settled = False
    change = float(np.max(np.abs(weights - obj.weights), initial=0.0))
    done.message += (f" (noise did not settle in {rounds} rounds: weighted with "
                     f"{obj.noise * 1e3:.4g} mm, the residuals show "
                     f"{sigma * 1e3:.4g} mm)")
    if obj.loss != "linear":
        done.converged = False
        done.message = (f"IRLS ({obj.loss}) did not settle in {rounds} rounds "
                        f"(weights still changing by {change:.2g})")


def _fit_record(obj: MapObjective, ident: Identifiability, w: FloatArray, done: _Rounds,
                wall: float) -> Fit:
    """The Fit of LM's estimate w under its last objective: the covariance with the
    sigma the residuals show, the final cost under the sigma the fit used."""
    x = obj.x(w)
    if not np.all(np.isfinite(x)):
        raise FitError("LM produced non-finite parameters")
    # the covariance follows the data: sigma estimated from the residuals, whatever
    # sigma weighted the fit (with a fixed noise the two may differ)
    sigma_cov = obj.noise if done.sigma_hat is None else done.sigma_hat
    cov, dof = obj.posterior(x, noise=sigma_cov)
    sigma_hat = obj.noise_estimate(x, dof)
    if done.scale_held:
        done.noise_settled = abs(sigma_hat / obj.noise - 1.0) < NOISE_RTOL
    if not done.rms or abs(done.rms[-1] - obj.rms_mm(w)) > 1e-12:
        done.rms.append(obj.rms_mm(w))
        done.cost.append(obj.cost(w))
    return Fit(
        method="lm", x=x, cov=cov, cost_history=done.cost, rms_history_mm=done.rms,
        iterations=len(done.xs), nfev=done.nfev, wall_time_s=wall, converged=done.converged,
        message=done.message, noise_m=obj.noise, noise_estimated_m=sigma_hat,
        noise_settled=done.noise_settled,
        ident=ident, extra={"x_history": done.xs}, loss=obj.loss,
        loss_scale_m=obj.tuning * obj.noise, weights=obj.weights)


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


SCREEN_MAX_FRACTION = 0.05
"""The largest share of the training touches gross-error screening may reject."""


def screening_budget(n_train: int, max_fraction: float = SCREEN_MAX_FRACTION,
                     contacts: bool = False) -> int:
    """How many of ``n_train`` training touches screening may reject at most; with
    ``contacts`` (``n_train`` counts contacts of several stops) at least one: 5 % of
    the 16 contacts of a 160-touch session is none, and a contact on a block's edge,
    10 gross errors, stayed in the fit without a word."""
    budget = int(np.floor(max_fraction * n_train))
    return max(budget, 1) if contacts and n_train > 1 else budget


def screen_outliers(problem: Problem, *, threshold: float = 6.0,
                    max_fraction: float = SCREEN_MAX_FRACTION,
                    noise: float | Literal["auto"] = "auto", loss: str = "linear"
                    ) -> Screening:
    """Reject gross errors one at a time: fit (LM), score every touch by its residual
    over a robust sigma (1.4826 MAD, floored at ``problem.noise``) and its leverage,
    ``|r| / (sigma sqrt(1 - h))`` (a leave-one-out residual: a designed program's
    touches carry high leverage and would otherwise hide their own errors), drop the
    worst above ``threshold``, refit; at most ``max_fraction`` of the touches. Where the
    samples carry their ``contact`` (several stops per contact), the worst touch's whole
    contact goes, and the budget counts contacts.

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
    # the budget counts what is rejected: touches, or contacts where the samples say
    units = len(samples) if samples.contact is None else np.unique(samples.contact).size
    limit = screening_budget(units, max_fraction, contacts=samples.contact is not None)
    taken = 0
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
        sigma = max(robust_sigma(r), problem.noise)
        # leverage at consistent readings, the touch rows per unit of the robust sigma
        h = MapObjective(consistent(prob, fit.x), noise=sigma).leverage(fit.x)
        n = len(prob.samples)
        score = np.abs(r) / (sigma * np.sqrt(np.clip(1.0 - h, 1e-6, None)))
        worst = int(np.argmax(score)) if n else 0
        if n == 0 or score[worst] <= threshold or taken >= limit:
            break
        taken += 1
        idx = np.flatnonzero(keep)[worst]
        rejected.append((str(samples.sample_id[idx]), float(r[worst] * 1e3),
                         float(score[worst])))
        keep[idx] = False
        if samples.contact is not None:
            # the other stops of its contact: the same point on the same face, a gross
            # error there (a ball on a block's edge) repeats in every stop, and a dozen
            # of them together drag the fit onto the good touches
            res = dict(zip(prob.samples.sample_id.tolist(), r.tolist(), strict=True))
            for j in np.flatnonzero(keep & (samples.contact == samples.contact[idx])):
                rejected.append((str(samples.sample_id[j]),
                                 float(res[str(samples.sample_id[j])] * 1e3), float("nan")))
                keep[j] = False
    return Screening(samples.subset(keep), tuple(rejected), threshold, sigma)


# ---------------------------------------------------------------- result acceptance
PHYSICAL_RANGE: dict[str, float] = {
    "length_change_m": 0.020,
    "angle_change_rad": float(np.radians(2.0)),
    "gain_error": 0.02,
    "face_offset_change_m": 0.050,
    "face_tilt_change_rad": float(np.radians(5.0)),
    "compliance_change_rad_per_Nm": 10e-6,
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
- joint compliance: 10 urad/(N m) from the file's nominal. An 80 kg-class arm's joints
  give 0.05-1; 10 would be a servo tuned like a spring, or a mass model in grams.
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
        elif sp.unit[i] == "rad/Nm":
            bound, value, unit = lim["compliance_change_rad_per_Nm"], change, "urad/Nm"
        elif "." in name:
            bound = lim["face_offset_change_m"] if sp.unit[i] == "m" else lim[
                "face_tilt_change_rad"]
            value, unit = change, "mm" if sp.unit[i] == "m" else "deg"
        else:
            bound = lim["length_change_m"] if sp.unit[i] == "m" else lim["angle_change_rad"]
            value, unit = change, "mm" if sp.unit[i] == "m" else "deg"
        bound = max(bound, lim["prior_sigmas"] * float(sp.sigma[i]))
        shown = {"mm": 1e3, "deg": float(np.degrees(1.0)), "ppm": 1e6, "urad/Nm": 1e6}[unit]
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
    sigma = robust_sigma(r) if r.size else 0.0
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


def training_share(n: int, seed: int, groups: NDArray[Any] | None = None,
                   faces: NDArray[Any] | None = None) -> NDArray[np.bool_]:
    """(n,) mask of the training touches a session export of n good touches makes
    (``groups``: their contacts, held out whole, a share of each of their ``faces``)."""
    return seeded_split(n, held_out_count(n), seed, groups, faces) == "train"
