"""Identifiability on synthetic touches: the combinations NOTES.md predicts are named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.gauge import load_gauge
from calib.identifiability import Identifiability, analyse, warnings_for
from calib.problem import Problem
from calib.robot import Robot
from tests.conftest import GAUGES, fd_rows, scenario


def _ident(name: str, seed: int = 1, hayati: bool = True) -> tuple[Problem, Identifiability]:
    sc = scenario(name, seed, n_train=120, n_test=0, hayati=hayati)
    pb = Problem(sc.nominal, sc.gauge, sc.samples)
    return pb, analyse(pb)


def test_standard_dh_flags_d2_d3_as_one_combination() -> None:
    _, ident = _ident("plate_block_angles", hayati=False)
    pairs = [c for c in ident.combinations if "d2" in c and "d3" in c]
    assert pairs in (["d3 - d2"], ["d2 - d3"]), ident.combinations


def test_hayati_removes_the_d2_d3_combination(jr680: Robot) -> None:
    pb, ident = _ident("plate_block_angles")
    assert "beta2" in pb.space.free_names and "d2" not in pb.space.free_names
    assert not any("d2" in c or "d3" in c for c in ident.combinations), ident.combinations
    assert "beta2" in ident.base_parameters and "d3" in ident.base_parameters


def test_one_face_names_scale_theta1_d1_and_warns() -> None:
    pb, ident = _ident("single_face")
    for label in ("scale", "theta1", "d1"):
        assert ident.unidentifiable(label), (label, ident.combinations)
    words = " ".join(warnings_for(pb, ident))
    assert "one face only" in words and "scale" in words


def test_parallel_pair_with_known_separation_fixes_scale(tmp_path: Path) -> None:
    pb, ident = _ident("plate_block_angles")
    assert not ident.unidentifiable("scale"), ident.combinations
    assert ident.unidentifiable("theta1") and ident.unidentifiable("d1")
    # the same faces without the known separation: scale is lost again
    data = yaml.safe_load((GAUGES / "plate_block_angles.yaml").read_text())
    data["constraints"] = []
    path = tmp_path / "no_pair.yaml"
    path.write_text(yaml.safe_dump(data))
    free = Problem(pb.robot, load_gauge(path), pb.samples)
    ident_free = analyse(free)
    assert ident_free.unidentifiable("scale"), ident_free.combinations
    assert any("scale" in w for w in warnings_for(free, ident_free))


def test_rank_singular_values_and_null_space_match_a_finite_difference_svd() -> None:
    """Issue 11 item 13: rank + null = n, orthonormality and cond = 1/O2 held by
    construction. Here every figure is recomputed from central differences of
    Problem.residuals and its constraint rows (tests.conftest.fd_rows, not the analytic
    Jacobian the analysis uses), columns scaled to unit norm, one SVD: the rank (with a
    clear gap), the kept singular values, the condition number and O2, and the null
    basis must be directions (per prior sigma) that change no residual."""
    pb, ident = _ident("plate_block_angles")
    x = pb.space.nominal
    j = fd_rows(pb, x)
    norms = np.linalg.norm(j, axis=0)
    js = j / np.where(norms > 1e-10 * norms.max(), norms, np.inf)
    s = np.linalg.svd(js, compute_uv=False)
    rank = int(np.sum(s > ident.rtol * s[0]))
    assert s[rank - 1] / s[0] > 1e2 * ident.rtol and s[rank] / s[0] < 1e-3 * ident.rtol, (
        s[rank - 1] / s[0], s[rank] / s[0])                 # an unambiguous rank
    assert ident.rank == rank
    np.testing.assert_allclose(ident.singular_values[:rank], s[:rank], rtol=1e-5)
    assert ident.condition_number == pytest.approx(s[0] / s[rank - 1], rel=1e-5)
    assert ident.observability["O2"] == pytest.approx(s[rank - 1] / s[0], rel=1e-5)
    # the null basis (per prior sigma) moves no residual; the basis moves every direction
    n = j.shape[1]
    assert ident.null_basis.shape == (n, n - rank)
    scale = np.linalg.norm(j, 2)
    assert np.linalg.norm(j @ ident.null_basis, 2) < 1e-7 * scale
    assert np.linalg.svd(j @ ident.basis, compute_uv=False)[-1] > 1e-5 * scale


def test_standard_dh_null_space_holds_the_parallel_axes_combination() -> None:
    """A known analytic case: with joints 2 and 3 parallel (standard D-H), d2 + e and
    d3 - e give the same kinematics for any e, so that direction (per prior sigma) lies in
    the null basis, and it changes no finite-difference residual."""
    pb, ident = _ident("plate_block_angles", hayati=False)
    names = list(pb.space.free_names)
    sig = pb.space.sigma[pb.space.free_index]
    dz = np.zeros(len(names))
    dz[names.index("d2")] = 1.0 / sig[names.index("d2")]
    dz[names.index("d3")] = -1.0 / sig[names.index("d3")]
    dz /= np.linalg.norm(dz)
    j = fd_rows(pb, pb.space.nominal)
    assert np.linalg.norm(j @ dz) < 1e-7 * np.linalg.norm(j, 2)
    assert np.linalg.norm(ident.null_basis.T @ dz) == pytest.approx(1.0, abs=1e-9)
    assert np.linalg.norm(ident.basis.T @ dz) < 1e-6


def _noisy_jacobian(monkeypatch: pytest.MonkeyPatch, rel: float) -> None:
    """Make MapObjective.weighted_jacobian return its matrix times (1 + rel * N(0, 1))."""
    from calib.objective import MapObjective

    exact = MapObjective.weighted_jacobian

    def noisy(self: MapObjective, x: np.ndarray) -> np.ndarray:
        j = exact(self, x)
        return j * (1.0 + rel * np.random.default_rng(5).standard_normal(j.shape))

    monkeypatch.setattr(MapObjective, "weighted_jacobian", noisy)


@pytest.mark.parametrize("name", ["single_face", "plate_block_angles"])
def test_basis_does_not_turn_with_rounding_noise_or_touch_order(
        name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 11 item 10 (numerics): the basis came from an SVD of a projector whose
    eigenvalues are all 1, so a change of the weighted Jacobian at the rounding level
    turned it inside the identifiable subspace by O(1) (measured: max |dB| 1.1 for the
    touches in another order; it moved DE's held-out error 2.35 -> 2.96 mm). The
    subspace moves by noise / gap (measured 2.5e-10 for a relative 1e-13 here, 3e-13
    for a reordering); the basis and the null basis must follow it, no more."""
    pb, ident = _ident(name)
    perm = np.random.default_rng(0).permutation(len(pb.samples))
    shuffled = analyse(pb.with_samples(pb.samples.subset(perm)))
    _noisy_jacobian(monkeypatch, 1e-13)
    noisy = analyse(pb)
    for other in (shuffled, noisy):
        assert other.rank == ident.rank
        assert np.abs(other.basis - ident.basis).max() < 1e-8
        assert np.abs(other.null_basis - ident.null_basis).max() < 1e-8
        assert other.basis_axes == ident.basis_axes
        # the identifiable set the report lists is the basis' axes, not a QR pivot
        # order that rounding noise can swap between identical columns (d6, tool_length)
        assert other.base_parameters == ident.base_parameters
        assert set(ident.base_parameters) == set(ident.basis_axes)


@pytest.mark.parametrize("name", ["single_face", "plate_block_angles"])
def test_basis_spans_the_svd_subspace_and_follows_the_parameter_axes(name: str) -> None:
    """The basis spans the subspace the SVD finds (its projector to 1e-10, recomputed here
    from the column-scaled weighted Jacobian at consistent readings), is orthonormal,
    orthogonal to the null basis, and is the orthonormal basis of that subspace closest
    to the axes of ``basis_axes`` (orthogonal Procrustes: ``B^T E`` symmetric positive
    definite, E those axes; a Gram-Schmidt or an SVD basis fails it), so the +-4 sigma
    box of the population methods is as near a per-parameter box as the subspace allows."""
    from calib.identifiability import consistent
    from calib.objective import MapObjective

    pb, ident = _ident(name)
    x = pb.space.nominal
    j = MapObjective(consistent(pb, x)).weighted_jacobian(x)
    norms = np.linalg.norm(j, axis=0)
    scale = np.zeros_like(norms)
    np.divide(1.0, norms, out=scale, where=norms > 1e-10 * norms.max())
    _, s, vt = np.linalg.svd(j * scale)
    s = np.concatenate([s, np.zeros(j.shape[1] - s.shape[0])])
    rank = int(np.sum(s > ident.rtol * s[0]))
    null = np.hstack([vt[rank:].T * scale[:, None], np.eye(j.shape[1])[:, scale == 0]])
    u, sv, _ = np.linalg.svd(null, full_matrices=False)
    q = u[:, sv > 1e-9]
    n = j.shape[1]
    b, nb = ident.basis, ident.null_basis
    assert b.shape == (n, rank) and nb.shape == (n, n - rank)
    np.testing.assert_allclose(b @ b.T, np.eye(n) - q @ q.T, atol=1e-10)
    np.testing.assert_allclose(b.T @ b, np.eye(rank), atol=1e-12)
    np.testing.assert_allclose(nb.T @ nb, np.eye(n - rank), atol=1e-12)
    assert np.abs(b.T @ nb).max() < 1e-12
    axes = [ident.names.index(a) for a in ident.basis_axes]
    assert axes == sorted(axes) and len(set(axes)) == rank
    bte = b[axes]                                            # B^T E, (rank, rank)
    np.testing.assert_allclose(bte, bte.T, atol=1e-12)
    assert np.linalg.eigvalsh(bte).min() > 0.0


def _printed(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """What ``dialcal check`` prints, its line breaks (the console's wrapping) undone."""
    from rig.cli import main

    capsys.readouterr()
    assert main(["check", *argv]) == 0
    return " ".join(capsys.readouterr().out.split())


def test_check_prints_rank_condition_observability_combinations_warnings_prediction(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """README (Commands): `check` prints, before any fit, the rank, the condition number,
    the observability indices O1-O4, the unidentifiable combinations by name (e.g.
    `d1 + fixture translation along base z`, `d6 - tool_length`), plain warnings ("one
    face only: scale, theta1 and d1 are not identifiable — add a second face or a gauge
    block of known length") and the predicted 3-D accuracy. Each figure is the
    analysis' own (:func:`calib.identifiability.analyse`, the objective's prediction)."""
    from calib.objective import MapObjective
    from calib.poses import workspace_poses
    from calib.robot import load_robot
    from calib.samples import load_samples, save_samples
    from tests.conftest import ROBOT, ROOT

    samples_path = ROOT / "examples" / "plate_block_angles" / "samples.csv"
    gauge_path = GAUGES / "plate_block_angles.yaml"
    robot = load_robot(ROBOT)
    samples = load_samples(samples_path)
    pb = Problem(robot, load_gauge(gauge_path), samples, noise=5e-6)
    ident = analyse(pb)
    out = _printed(capsys, ["--robot", str(ROBOT), "--gauge", str(gauge_path),
                            "--samples", str(samples_path)])
    assert (f"of {len(ident.names)} estimated parameters from {len(samples)} touches: "
            f"rank {ident.rank}") in out, out
    assert f"condition number (column-scaled): {ident.condition_number:.3g}" in out, out
    o = ident.observability
    assert ("observability: " + " ".join(f"O{k} {o[f'O{k}']:.3g}" for k in range(1, 5))
            in out), out
    assert "not identifiable (held at nominal): - " + " - ".join(ident.combinations) in out
    assert {"d1 + fixture translation along base z", "d6 - tool_length"} <= set(
        ident.combinations), ident.combinations
    obj = MapObjective(pb, ident)
    cov, _ = obj.posterior(pb.space.nominal)
    at = obj.predicted_error(cov, samples.q, samples.reading)
    ws = obj.predicted_error(cov, workspace_poses(robot, 300, seed=0))
    assert "Predicted 3-D stylus error after calibration" in out, out
    assert f"at these touch poses: {at['aligned_rms_mm']:.4f} mm RMS aligned" in out, out
    assert f"over the workspace: {ws['aligned_rms_mm']:.4f} mm RMS aligned" in out, out
    # one face: the plain warning the README quotes
    plate = samples.subset(samples.face == "plate")
    save_samples(plate, tmp_path / "plate.csv")
    out = _printed(capsys, ["--robot", str(ROBOT), "--gauge", str(gauge_path),
                            "--samples", str(tmp_path / "plate.csv")])
    assert ("warning: one face only: scale, theta1 and d1 are not identifiable — add a "
            "second face or a gauge block of known length") in out, out
