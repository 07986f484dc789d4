"""The seven estimators: the paper's comparison reproduced, and judged on true accuracy."""

from __future__ import annotations

import json
from collections.abc import Callable
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from calib.compare import Outcome, run_comparison
from calib.estimators import METHODS, fit
from calib.fit import Fit
from calib.identifiability import Identifiability, analyse
from calib.poses import workspace_poses
from calib.problem import Problem
from rig.cli import main
from tests.conftest import GAUGES, ROBOT, ROOT, part, scenario


@cache
def _paper() -> tuple[dict[str, Outcome], float]:
    """One face, 120 train + 35 test, before-calibration residual RMSE about 2.3 mm."""
    sc = scenario("single_face", 1, n_train=120, n_test=35, error_scale=0.5)
    s = sc.samples
    train = Problem(sc.nominal, sc.gauge, part(s, "train"))
    test = train.with_samples(part(s, "test"))
    before = float(np.sqrt(np.mean(test.residuals(test.space.nominal) ** 2)) * 1e3)
    return run_comparison(train, test, analyse(train), seed=0, truth=sc.truth.robot), before


@cache
def _multi() -> dict[str, Outcome]:
    sc = scenario("plate_block_angles", 1)
    s = sc.samples
    train = Problem(sc.nominal, sc.gauge, part(s, "train"))
    test = train.with_samples(part(s, "test"))
    return run_comparison(train, test, analyse(train), seed=0, truth=sc.truth.robot,
                          workspace_q=workspace_poses(sc.nominal, 200, seed=3))


def _test_rmse(o: Outcome) -> float:
    return float(o.evaluation.residuals["after"]["test"]["rmse_mm"])


# Per-method bounds (issue 11 item 12), each 1.3x the WORST of three truths, measured
# on seeds 1, 2, 3 of the scenario (methods at seed 0; /tmp script: run_comparison on
# scenario(..., seed) for seed in 1..3). The tests run seed 1. The margin: an RMSE from
# 35-40 held-out touches has a standard error of about rmse / sqrt(2 n) = 11-12 %, so
# 1.3x the worst draw is about 2.5 standard errors above any measured value. Measured
# again with the canonical identifiable basis (calib.identifiability.subspace_bases),
# which moved SA, PSO, DE and the SCKF once; EKF and LM do not depend on the basis'
# orientation and kept their figures. SA's figures are one draw of a chaotic search
# (see test_estimates_do_not_move_with_rounding_noise_in_the_jacobian). The three
# mutations the issue names land far outside (measured, same seeds):
#   EKF with 20x its noise: multi-face held-out 6.8 / 11.2 / 8.8 um (bound 4.8);
#   a +-1 sigma box for SA/PSO/DE: SA multi-face true 1.15 / 1.90 / 2.70 mm (bound
#   0.192), held-out 423 / 598 / 360 um (bound 25.5); on the paper set-up SA's
#   2.6 / 4.6 / 128 um does not catch it on the tested seed 1.
# (PSO and DE are far from the noise floor with their budgets; their bounds hold them to
# what they do today, and with a +-1 box they do better, not worse (paper set-up: PSO
# 41 / 42 / 71 um, DE 249 / 239 / 205 um), so the box is caught by SA.)
PAPER_TEST_RMSE_UM = {          # measured seeds 1 / 2 / 3 -> bound
    "sa": 10.6,                 # 3.26 / 8.17 / 5.77
    "pso": 158.0,               # 115 / 74.1 / 121
    "ekf": 3.5,                 # 2.19 / 2.68 / 2.58
    "de": 501.0,                # 386 / 347 / 306
    "sckf": 3.84,               # 2.53 / 2.96 / 2.93
    "lm": 3.5,                  # 2.24 / 2.68 / 2.64
    "sckf+lm": 3.55,            # 2.33 / 2.68 / 2.73
}
MULTI_TEST_RMSE_UM = {
    "sa": 25.5,                 # 14.6 / 19.6 / 4.53
    "pso": 395.0,               # 267 / 304 / 179
    "ekf": 4.8,                 # 2.72 / 3.66 / 2.88
    "de": 1269.0,               # 854 / 976 / 651
    "sckf": 3.54,               # 1.97 / 2.21 / 2.72
    "lm": 3.0,                  # 1.94 / 2.02 / 2.32
    "sckf+lm": 3.16,            # 1.94 / 2.03 / 2.43
}
MULTI_TRUE_ALIGNED_MM = {       # true 3-D error at the held-out touches, aligned
    "sa": 0.192,                # 0.148 / 0.093 / 0.052
    "pso": 3.23,                # 2.48 / 2.11 / 0.497
    "ekf": 0.033,               # 0.025 / 0.011 / 0.014
    "de": 5.68,                 # 1.30 / 2.98 / 4.37
    "sckf": 0.0107,             # 0.0058 / 0.0056 / 0.0082
    "lm": 0.011,                # 0.0058 / 0.0086 / 0.0038
    "sckf+lm": 0.0091,          # 0.0056 / 0.0070 / 0.0050
}


def test_paper_setup_every_method_within_its_measured_bound() -> None:
    outcomes, before = _paper()
    assert 1.8 < before < 2.8
    assert set(outcomes) == set(METHODS) == set(PAPER_TEST_RMSE_UM)
    got = {m: _test_rmse(o) * 1e3 for m, o in outcomes.items()}
    for o in outcomes.values():
        assert o.evaluation.residuals["before"]["test"]["rmse_mm"] == pytest.approx(before)
    over = {m: (round(v, 3), PAPER_TEST_RMSE_UM[m]) for m, v in got.items()
            if not v <= PAPER_TEST_RMSE_UM[m]}
    assert not over, over


def test_multi_face_every_method_within_its_measured_bounds() -> None:
    outcomes = _multi()
    assert set(outcomes) == set(MULTI_TEST_RMSE_UM) == set(MULTI_TRUE_ALIGNED_MM)
    over: dict[str, tuple[str, float, float]] = {}
    for m, o in outcomes.items():
        te = o.evaluation.true_error
        assert te is not None, m
        true = float(te["test_touches"]["after"]["aligned_rms_mm"])
        rmse = _test_rmse(o) * 1e3
        if not rmse <= MULTI_TEST_RMSE_UM[m]:
            over[m + " held-out"] = ("um", round(rmse, 3), MULTI_TEST_RMSE_UM[m])
        if not true <= MULTI_TRUE_ALIGNED_MM[m]:
            over[m + " true"] = ("mm", round(true, 4), MULTI_TRUE_ALIGNED_MM[m])
    assert not over, over


def test_m7_starts_lm_at_its_sckf_estimate_under_the_original_prior() -> None:
    """Issue 11 item 12: M7 without its SCKF start (plain LM) passed the suite.

    Start: M7's cost history is its SCKF pass (the same as M5's) and then LM's, which
    starts from the SCKF estimate, so no later cost exceeds the SCKF's end cost; an LM
    from the nominal model starts at the prior mean's cost (about 1e5 here).
    Prior: the original one, so M7 ends at M6's maximum a posteriori. Until 2026-12 it
    took the SCKF posterior as its prior, which holds the touches already: they counted
    twice and M7 ended 0.49/0.66/0.57 prior sigmas from M6 (paper set-up, seeds 1/2/3);
    asserted: within 0.01 sigma."""
    outcomes, _ = _paper()
    m5, m6, m7 = (outcomes[m].fit for m in ("sckf", "lm", "sckf+lm"))
    k = len(m5.cost_history)
    np.testing.assert_allclose(m7.cost_history[:k - 1], m5.cost_history[:k - 1], rtol=1e-9)
    assert max(m7.cost_history[k - 1:]) <= m5.cost_history[-1] * (1 + 1e-9), (
        m7.cost_history[k - 1:k + 2], m5.cost_history[-1])
    sc = scenario("single_face", 1, n_train=120, n_test=35, error_scale=0.5)
    space = Problem(sc.nominal, sc.gauge, part(sc.samples, "train")).space
    w6, w7 = space.z_from_x(m6.x), space.z_from_x(m7.x)
    assert np.linalg.norm(w7 - w6) < 0.01, np.linalg.norm(w7 - w6)


def test_paper_setup_ranking_m7_m6_m5() -> None:
    """M7 <= M6 <= M5 on the held-out RMSE, to the resolution 35 touches allow.

    On exact synthetic data all three reach the noise floor (about 2.2 um here: 1 um
    indicator noise + ~2 um repeatability). An RMSE from n = 35 touches has a standard
    error of about rmse / sqrt(2 n) = 0.27 um, while the three differ by 0.1-0.3 um
    (measured, seed 1: M6 2.24, M7 2.33, M5 2.53 um), so their order is not resolvable
    and is not asserted beyond that error; what is asserted is that none of them is
    worse than another by more than 3 standard errors, and that all sit at the noise
    floor."""
    outcomes, _ = _paper()
    m5, m6, m7 = (_test_rmse(outcomes[m]) for m in ("sckf", "lm", "sckf+lm"))
    n_test = outcomes["lm"].evaluation.residuals["after"]["test"]["n"]
    se = m6 / np.sqrt(2 * n_test)
    assert m6 <= m5 + 3 * se, (m5, m6, se)
    assert m7 <= m6 + 3 * se, (m6, m7, se)
    assert m7 <= m5 + 3 * se, (m5, m7, se)
    assert max(m5, m6, m7) < 0.004


def test_paper_setup_residuals_lie() -> None:
    """Residuals at the noise floor, but the true error stays far above it (NOTES.md)."""
    outcomes, _ = _paper()
    o = outcomes["sckf+lm"]
    assert o.evaluation.true_error is not None
    true = o.evaluation.true_error["test_touches"]["after"]["aligned_rms_mm"]
    assert true > 10 * _test_rmse(o)


def test_multi_face_true_error_of_every_method_and_lm_targets() -> None:
    outcomes = _multi()
    for m, o in outcomes.items():
        te = o.evaluation.true_error
        assert te is not None, m
        for where in ("test_touches", "workspace"):
            for k in ("aligned_rms_mm", "raw_rms_mm", "aligned_max_mm"):
                assert np.isfinite(te[where]["after"][k]), (m, where, k)
    for m in ("lm", "sckf+lm"):
        te = outcomes[m].evaluation.true_error
        assert te is not None
        assert te["test_touches"]["after"]["aligned_rms_mm"] <= 0.05, m


def test_filters_and_lm_converge_population_methods_say_when_not() -> None:
    outcomes = _multi()
    for m in ("ekf", "sckf", "lm", "sckf+lm"):
        assert outcomes[m].fit.converged, (m, outcomes[m].fit.message)
    for o in outcomes.values():
        assert o.fit.message
        assert len(o.fit.cost_history) >= 2
        assert o.fit.cost_history[-1] < o.fit.cost_history[0]


def test_a_starved_method_reports_non_convergence() -> None:
    sc = scenario("plate_block_angles", 1)
    train = Problem(sc.nominal, sc.gauge, part(sc.samples, "train"))
    ident = analyse(train)
    from calib.estimators import Context, fit_de, fit_pso

    ctx = Context(train, ident, train.noise)
    pso = fit_pso(ctx, 0, iterations=3)
    assert not pso.converged and "budget" in pso.message
    de = fit_de(ctx, 0, maxiter=2)
    assert not de.converged


@cache
def _perturbed() -> tuple[Problem, Identifiability, Problem, Identifiability, Identifiability]:
    """60 touches on one face: the problem and its analysis, the same touches in another
    order with theirs, and the analysis of a weighted Jacobian with 1e-13 relative noise."""
    from calib.objective import MapObjective

    sc = scenario("single_face", 1, n_train=60, n_test=0, error_scale=0.5)
    train = Problem(sc.nominal, sc.gauge, sc.samples)
    shuffled = train.with_samples(
        train.samples.subset(np.random.default_rng(0).permutation(len(train.samples))))
    exact = MapObjective.weighted_jacobian

    def noisy(self: MapObjective, x: np.ndarray) -> np.ndarray:
        j = exact(self, x)
        return j * (1.0 + 1e-13 * np.random.default_rng(5).standard_normal(j.shape))

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(MapObjective, "weighted_jacobian", noisy)
        ident_noisy = analyse(train)
    return train, analyse(train), shuffled, analyse(shuffled), ident_noisy


def _z(problem: Problem, f: Fit) -> np.ndarray:
    idx = problem.space.free_index
    return (f.x[idx] - problem.space.nominal[idx]) / problem.space.sigma[idx]


def _rel(problem: Problem, a: Fit, b: Fit) -> float:
    za, zb = _z(problem, a), _z(problem, b)
    return float(np.linalg.norm(zb - za) / np.linalg.norm(za))


@pytest.mark.parametrize("method", ["pso", "de", "sckf"])
def test_estimates_do_not_move_with_rounding_noise_in_the_jacobian(method: str) -> None:
    """Issue 11 item 10: the basis turned with rounding noise in the weighted Jacobian,
    and with it the +-4 sigma box (PSO, DE) and the cubature points (SCKF), moving their
    estimates by O(1) (a previous measurement: DE held-out 2.35 -> 2.96 mm). With 1e-13
    relative noise the subspace moves ~2.5e-10 and these estimates 1e-10 (measured).
    SA is not held to this: its L-BFGS-B local search, truncated at 200 iterations on
    this ill-conditioned cost, is itself chaotic (measured alone, same basis, touches
    reordered: iterates apart 4e-12 after 5 iterations, 6e-7 after 50, 4e-2 after 100),
    so SA moves ~0.1-0.2 relative whatever the basis; LM moves ~1.6e-7, its stopping
    tolerance (xtol 1e-10 on a poorly conditioned step)."""
    train, ident, _, _, ident_noisy = _perturbed()
    a = fit(train, method, seed=7, ident=ident)
    b = fit(train, method, seed=7, ident=ident_noisy)
    assert _rel(train, a, b) < 1e-8
    assert a.at_bound == b.at_bound


@pytest.mark.parametrize("method", ["pso", "de", "lm"])
def test_batch_estimates_do_not_depend_on_the_touch_order(method: str) -> None:
    """The batch methods see a set of touches, not a sequence: the same touches in
    another order give the same estimate (PSO, DE: 3e-13 measured, asserted 1e-8; LM to
    1e-6, its stopping tolerance: 1.6e-7 measured). SA is left out (see above)."""
    train, ident, shuffled, ident_shuffled, _ = _perturbed()
    a = fit(train, method, seed=7, ident=ident)
    b = fit(shuffled, method, seed=7, ident=ident_shuffled)
    assert _rel(train, a, b) < (1e-6 if method == "lm" else 1e-8)


@pytest.mark.parametrize("method", ["ekf", "sckf"])
def test_sequential_estimates_repeat_for_the_same_touch_order(method: str) -> None:
    """The filters depend on the order (one pass); the same order twice, with the
    analysis redone, gives the same estimate bit for bit."""
    train, ident, _, _, _ = _perturbed()
    a = fit(train, method, seed=7, ident=ident)
    b = fit(train, method, seed=7, ident=analyse(train))
    np.testing.assert_array_equal(a.x, b.x)


@pytest.mark.parametrize("method", ["pso", "de", "sa"])
def test_stochastic_methods_are_deterministic_for_a_seed(method: str) -> None:
    sc = scenario("single_face", 1, n_train=40, n_test=0, error_scale=0.5)
    train = Problem(sc.nominal, sc.gauge, sc.samples)
    ident = analyse(train)
    a = fit(train, method, seed=7, ident=ident)
    b = fit(train, method, seed=7, ident=ident)
    np.testing.assert_array_equal(a.x, b.x)


def test_compare_command_writes_tables_report_and_rrd(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cmp"
    example = ROOT / "examples" / "plate_block_angles"
    code = main(["compare", "--robot", str(ROBOT), "--gauge",
                 str(GAUGES / "plate_block_angles.yaml"), "--samples",
                 str(example / "samples.csv"), "--truth", str(example / "true_robot.yaml"),
                 "--out", str(out), "--methods", "ekf,sckf,lm,sckf+lm"])
    assert code == 0, capsys.readouterr().err
    md = (out / "comparison.md").read_text()
    assert "M5 SCKF" in md and "Table III" in md and "True 3-D" in md
    rows = json.loads((out / "comparison.json").read_text())
    assert [r["method"] for r in rows] == ["before", "ekf", "sckf", "lm", "sckf+lm"]
    report = json.loads((out / "report.json").read_text())
    assert set(report["methods"]) == {"ekf", "sckf", "lm", "sckf+lm"}
    from rerun.chunk import RrdReader

    chunks = RrdReader(str(out / "calibration.rrd")).stream().to_chunks()
    paths: dict[str, int] = {}
    for c in chunks:
        paths[str(c.entity_path)] = paths.get(str(c.entity_path), 0) + c.num_rows
    for m in ("ekf", "sckf", "lm", "sckf_lm"):
        assert paths.get(f"/fit/cost/{m}", 0) >= 2, sorted(paths)
        assert paths[f"/fit/residuals/{m}"] == report["inputs"]["n_test"]
    assert paths["/fit/residuals/before"] == report["inputs"]["n_test"]
    assert "/fit/metrics/test_rmse_mm" in paths


def test_unknown_method_is_a_one_line_error(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    example = ROOT / "examples" / "plate_block_angles"
    code = main(["compare", "--robot", str(ROBOT), "--gauge",
                 str(GAUGES / "plate_block_angles.yaml"), "--samples",
                 str(example / "samples.csv"), "--out", str(tmp_path), "--methods", "lm,ga"])
    err = capsys.readouterr().err
    assert code == 2 and "unknown method 'ga'" in err and len(err.strip().splitlines()) == 1


@cache
def _small() -> tuple[Problem, Identifiability]:
    """40 touches on one face: the truth lies well inside +-4 prior sigmas (max |w| 1.7)
    but outside +-0.3 sigma in most of the 23 identifiable directions."""
    sc = scenario("single_face", 1, n_train=40, n_test=0, error_scale=0.5)
    train = Problem(sc.nominal, sc.gauge, sc.samples)
    return train, analyse(train)


@pytest.mark.parametrize("method", ["pso", "de"])
def test_a_tight_box_is_reported_at_bound(method: str) -> None:
    """Issue 11 item 10: a box too tight for the truth shows in Fit.at_bound (the old
    code clipped silently); the default +-4 sigma box holds the optimum inside."""
    from calib.estimators import Context, fit_de, fit_pso

    train, ident = _small()
    ctx = Context(train, ident, train.noise)
    runs: dict[str, Callable[..., Fit]] = {"pso": fit_pso, "de": fit_de}
    run = runs[method]
    # 0.1 prior sigma: the truth is drawn about 1 sigma from nominal, so several
    # directions' optimum lies well outside such a box for any data draw (at 0.3 sigma,
    # DE's end point sat just inside the 5 % band on some draws: not a robust test)
    tight = run(ctx, 0, box=0.1)
    assert tight.at_bound, tight.message
    assert all(n.startswith("w") and "~" in n for n in tight.at_bound)
    assert run(ctx, 0).at_bound == []


def test_sa_convergence_is_scipys_success_not_its_message() -> None:
    """dual_annealing reports success when it ran its maxiter iterations (message
    'Maximum number of iteration reached': the old code's 'Maximum' match called that
    not converged) and failure when maxfun stopped it."""
    from calib.estimators import Context, fit_sa

    train, ident = _small()
    ctx = Context(train, ident, train.noise)
    done = fit_sa(ctx, 0, maxiter=2, maxfun=10**6)
    assert done.converged and "Maximum number of iteration" in done.message
    starved = fit_sa(ctx, 0, maxiter=1000, maxfun=50)
    assert not starved.converged and "function call" in starved.message


@pytest.mark.parametrize("method", ["ekf", "sckf"])
def test_a_filter_pass_over_too_few_touches_is_not_converged(method: str) -> None:
    """Issue 11 item 10: converged was True for any EKF/SCKF pass. Now computed
    (calib.estimators.filters.filter_converged): 5 or 30 of the example's 160 touches
    leave the state's share of the innovation variance at 4e5 and 7.5-50 (tol 1), the
    full 160 at 0.29-0.37."""
    sc = scenario("plate_block_angles", 1)
    s = part(sc.samples, "train")
    for n in (5, 30):
        few = Problem(sc.nominal, sc.gauge, s.subset(np.arange(len(s)) < n))
        out = fit(few, method)
        assert not out.converged and "still learning" in out.message, (n, out.message)
    assert _multi()[method].fit.converged, _multi()[method].fit.message


def test_the_package_init_only_re_exports_and_the_registry_holds_all_seven() -> None:
    """Issue 11 item 5: no implementation in calib/estimators/__init__.py; every method
    of METHODS is registered by its family module."""
    import ast

    from calib.estimators import ESTIMATORS

    tree = ast.parse((ROOT / "calib" / "estimators" / "__init__.py").read_text())
    defs = [n for n in tree.body if isinstance(n, ast.FunctionDef | ast.ClassDef)]
    assert not defs, [n.name for n in defs]
    assert set(ESTIMATORS) == set(METHODS)
    families = {m: ESTIMATORS[m].__module__ for m in METHODS}
    assert families == {"sa": "calib.estimators.population",
                        "pso": "calib.estimators.population",
                        "de": "calib.estimators.population",
                        "ekf": "calib.estimators.filters", "sckf": "calib.estimators.filters",
                        "lm": "calib.estimators.lm", "sckf+lm": "calib.estimators.lm"}


def test_a_method_at_its_search_box_bound_says_so_in_comparison_and_report() -> None:
    """README (The seven estimators): report.json and comparison.md list any direction a
    method ended on its search box (``at_bound``). A PSO fit marked at the bound in two
    directions: its table row, its comparison.md line and its report entry name them;
    the other methods' rows say nothing of a bound."""
    from dataclasses import replace

    from calib.compare import markdown, table_rows
    from calib.report import method_entry

    outcomes, _ = _paper()
    names = ["w3~theta2", "w7~a3"]
    marked = {m: (replace(o, fit=replace(o.fit, at_bound=names)) if m == "pso" else o)
              for m, o in outcomes.items()}
    rows = table_rows(marked)
    by = {r["method"]: r for r in rows}
    assert by["pso"]["at_bound"] == names
    assert all(not r["at_bound"] for m, r in by.items() if m not in ("pso", "before"))
    md = markdown(rows)
    pso = [ln for ln in md.splitlines() if ln.startswith(f"| {by['pso']['label']} |")]
    assert any("at the search-box bound: w3~theta2, w7~a3" in ln for ln in pso), md
    assert md.count("at the search-box bound:") == 1
    sc = scenario("single_face", 1, n_train=120, n_test=35, error_scale=0.5)
    train = Problem(sc.nominal, sc.gauge, part(sc.samples, "train"))
    entry = method_entry(train, marked["pso"].fit, marked["pso"].evaluation)
    assert entry["at_bound"] == names
