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
