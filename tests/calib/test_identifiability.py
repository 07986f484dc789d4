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
from tests.conftest import GAUGES, scenario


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


def test_rank_and_observability_are_consistent() -> None:
    pb, ident = _ident("plate_block_angles")
    n = len(pb.space.free_names)
    assert ident.rank + ident.null_basis.shape[1] == n
    assert ident.basis.shape == (n, ident.rank)
    # the two bases are orthonormal and complementary
    full = np.hstack([ident.basis, ident.null_basis])
    np.testing.assert_allclose(full.T @ full, np.eye(n), atol=1e-9)
    assert len(ident.base_parameters) == ident.rank
    o = ident.observability
    assert 0 < o["O4"] <= o["O3"] and 0 < o["O2"] <= 1
    assert ident.condition_number == pytest.approx(1 / o["O2"])
