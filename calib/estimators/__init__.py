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
``sckf+lm`` M7 the paper's method: one SCKF pass gives LM its start point; LM then
           runs under the original prior (not the SCKF posterior, which would count
           the touches twice).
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

Layout: :mod:`~calib.estimators.base` (the :class:`Estimator` protocol, the
:class:`Context`, the registry :data:`ESTIMATORS` and :func:`fit`),
:mod:`~calib.estimators.population` (SA, PSO, DE), :mod:`~calib.estimators.filters`
(EKF, SCKF and their update steps), :mod:`~calib.estimators.lm` (LM, SCKF+LM). This
module only re-exports; importing it registers all seven.
"""

from __future__ import annotations

from calib.estimators import filters, lm, population  # noqa: F401  (registers the seven)
from calib.estimators.base import (
    BOX,
    ESTIMATORS,
    METHODS,
    PAPER_LABEL,
    ROBUST_METHODS,
    Context,
    Estimator,
    fit,
)
from calib.estimators.filters import fit_ekf, fit_sckf, sckf_pass
from calib.estimators.lm import fit_lm_method, fit_sckf_lm
from calib.estimators.population import fit_de, fit_pso, fit_sa
from calib.fit import Fit

FITTERS = ESTIMATORS
"""The registry under its former name."""

__all__ = ["BOX", "ESTIMATORS", "FITTERS", "METHODS", "PAPER_LABEL", "ROBUST_METHODS",
           "Context", "Estimator", "Fit", "fit", "fit_de", "fit_ekf", "fit_lm_method",
           "fit_pso", "fit_sa", "fit_sckf", "fit_sckf_lm", "sckf_pass"]
