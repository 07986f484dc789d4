"""The one MAP objective (issue 11 item 9): its analytic Jacobian against finite
differences, its batched cost against the per-member cost (constraint rows included),
the Cholesky posterior (item 10a), and that every consumer goes through it."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.errors import FitError
from calib.gauge import load_gauge
from calib.identifiability import analyse
from calib.objective import MapObjective, spd_inverse
from calib.problem import Problem
from tests.conftest import GAUGES, part, scenario

ROOT = Path(__file__).resolve().parents[2]


def _perpendicular_problem(tmp_path: Path, n: int = 40) -> Problem:
    """The reference set-up with angle_a turned to -x and held perpendicular to the
    plate by a stiff 1-urad row, on n training touches."""
    data = yaml.safe_load((GAUGES / "plate_block_angles.yaml").read_text())
    data["faces"][2]["normal"] = [-1, 0, 0]
    data["constraints"].append({"type": "perpendicular", "faces": ["plate", "angle_a"]})
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(data))
    sc = scenario("plate_block_angles", 1)
    train = part(sc.samples, "train")
    return Problem(sc.nominal, load_gauge(path), train.subset(np.arange(len(train)) < n),
                   noise=2e-6)


def _objective(tmp_path: Path, loss: str = "linear") -> tuple[MapObjective, np.ndarray]:
    pb = _perpendicular_problem(tmp_path)
    ident = analyse(pb)
    rng = np.random.default_rng(3)
    r = ident.rank
    lower = np.tril(rng.normal(0.0, 0.1, (r, r))) + np.eye(r)
    obj = MapObjective(pb, ident, 3e-6, loss=loss, weights=rng.uniform(0.2, 1.0, len(pb.samples)),
                       prior_w=(rng.normal(0.0, 0.3, r), lower))
    # a point off nominal where the constraint row is far from zero
    return obj, rng.normal(0.0, 0.5, r)


def test_analytic_jacobian_matches_finite_differences(tmp_path: Path) -> None:
    """dF/dw (data rows with IRLS weights, constraint rows, a non-trivial prior) is the
    derivative of F: central differences agree to 1e-6 of the row scale."""
    obj, w = _objective(tmp_path)
    jac = obj.jac(w)
    assert np.abs(obj.fun(w)[len(obj.problem.samples)]) > 1.0   # constraint row active
    h = 1e-6
    fd = np.empty_like(jac)
    for i in range(w.size):
        e = np.zeros(w.size)
        e[i] = h
        fd[:, i] = (obj.fun(w + e) - obj.fun(w - e)) / (2 * h)
    scale = np.abs(jac).max(axis=1, keepdims=True) + 1e-12
    assert np.max(np.abs(jac - fd) / scale) < 1e-6


def test_robust_gradient_matches_finite_differences(tmp_path: Path) -> None:
    """cost_and_grad (Cauchy loss on the touch rows) is the gradient of cost."""
    obj, w = _objective(tmp_path, loss="cauchy")
    value, grad = obj.cost_and_grad(w)
    assert value == pytest.approx(obj.cost(w), rel=1e-12)
    h = 1e-6
    fd = np.array([(obj.cost(w + h * e) - obj.cost(w - h * e)) / (2 * h)
                   for e in np.eye(w.size)])
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-6 * np.abs(grad).max())


@pytest.mark.parametrize("loss", ["linear", "cauchy"])
def test_batched_cost_equals_the_per_member_cost(tmp_path: Path, loss: str) -> None:
    """cost_many over a population is each member's cost, the stiff constraint rows
    included, without a loop over the members."""
    obj, _ = _objective(tmp_path, loss=loss)
    ws = np.random.default_rng(5).normal(0.0, 1.0, (9, obj.rank))
    batched = obj.cost_many(ws)
    # per member, from the one-point evaluation (residuals and constraint rows of
    # Problem.jacobian / constraint_residuals, not the batched kinematics)
    one_by_one, constraint = [], []
    for w in ws:
        x = obj.x(w)
        c = obj.constraints(x)[0]
        prior = obj.fun(w)[-obj.rank:]
        data = obj.data_terms(obj.residuals(x) / obj.noise)[0]
        one_by_one.append(0.5 * (np.sum(data) + c @ c + prior @ prior))
        constraint.append(0.5 * c @ c)
    np.testing.assert_allclose(batched, one_by_one, rtol=1e-10)
    assert [obj.cost(w) for w in ws] == pytest.approx(batched, rel=1e-12)
    # the constraint term of every member is far above the tolerance above: a batched
    # cost that dropped it would fail
    assert np.all(np.array(constraint) > 1e-6 * batched)


def test_posterior_is_a_cholesky_solve_that_names_a_bad_matrix(tmp_path: Path) -> None:
    """Item 10a: under 1-urad constraint rows the information matrix is stiff (condition
    ~1e8); its Cholesky inverse is symmetric to rounding and inverts it to 1e-7 (an
    explicit inv() here: asymmetric by 1e-9 relative, 4e-7 off the identity), and a
    matrix that is not positive definite is a FitError, not a silent NaN covariance."""
    obj, w = _objective(tmp_path)
    x = obj.x(w)
    _, h = obj.information(x)
    assert np.linalg.cond(h) > 1e7                               # stiff
    cov_w = spd_inverse(h, "test")
    assert np.abs(cov_w - cov_w.T).max() <= 1e-12 * np.abs(cov_w).max()
    assert np.abs(cov_w @ h - np.eye(h.shape[0])).max() < 1e-7
    cov, dof = obj.posterior(x)
    assert np.all(np.linalg.eigvalsh(cov[np.ix_(obj.idx, obj.idx)]) > 0)
    assert 0 < dof < obj.rank
    bad = x.copy()
    bad[obj.idx[0]] = np.nan
    with pytest.raises(FitError, match=r"posterior covariance.*not positive definite"):
        obj.posterior(bad)
    with pytest.raises(FitError, match="not positive definite"):
        spd_inverse(np.array([[1.0, 2.0], [2.0, 1.0]]), "indefinite")


# ----------------------------------------------------------------- structure
#: the modules whose figures come from the weighted Jacobian, and must build it through
#: the objective: LM and screening, the estimators, identifiability, design, reports
CONSUMERS = ("calib/fit.py", "calib/estimators/base.py", "calib/estimators/filters.py",
             "calib/estimators/population.py", "calib/estimators/lm.py",
             "calib/identifiability.py", "calib/design.py", "calib/report.py", "rig/cli.py")


def _calls(path: Path) -> set[str]:
    """Attribute and function names called in a module."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call):
            f = node.func
            out.add(f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", ""))
    return out


def test_only_the_objective_builds_the_weighted_jacobian() -> None:
    """Item 9: the residual Jacobian, the constraint rows, the stylus Jacobian and an
    explicit matrix inverse are called in calib/objective.py only (and the model that
    defines them), so there is one weighted Jacobian, one posterior, one predicted
    error."""
    own = {"jacobian", "constraint_residuals", "constraint_residuals_many", "inv",
           "stylus_jacobian"}
    allowed = {Path("calib/objective.py"), Path("calib/problem.py"),
               Path("calib/kinematics.py"), Path("calib/ik.py")}
    bad = []
    for package in ("calib", "rig", "scripts", "benchmarks"):
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT)
            if rel in allowed:
                continue
            bad += [f"{rel} calls {name}(" for name in sorted(_calls(path) & own)]
    assert not bad, bad


@pytest.mark.parametrize("module", CONSUMERS)
def test_each_consumer_uses_the_objective(module: str) -> None:
    """Each consumer names MapObjective or takes it from the estimators' Context."""
    text = (ROOT / module).read_text()
    assert "MapObjective" in text or ".objective" in text, module


def test_fit_lm_and_analyse_stay_short() -> None:
    """Issue 11 item 9: with the objective owning the model, the LM driver and the
    identifiability analysis are each under 60 lines (they were 96 and 84 when each
    built its own weighted Jacobian); a copy of the objective pasted back in fails this."""
    import ast

    for path, name in (("calib/fit.py", "fit_lm"), ("calib/identifiability.py", "analyse")):
        tree = ast.parse((ROOT / path).read_text())
        fn = next(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == name)
        assert fn.end_lineno is not None
        assert fn.end_lineno - fn.lineno + 1 < 60, (path, name)
