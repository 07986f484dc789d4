"""Gauge constraints and known faces in the problem."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from calib.fit import fit_lm
from calib.gauge import load_gauge
from calib.kinematics import N_KIN
from calib.problem import SIGMA_PERPENDICULAR, Problem
from calib.samples import Samples
from tests.conftest import GAUGES, part, scenario


def _gauge_with(tmp_path: Path, edit: Callable[[dict[str, Any]], None]) -> Path:
    data = yaml.safe_load((GAUGES / "plate_block_angles.yaml").read_text())
    edit(data)
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _vertical_pair(data: dict) -> None:
    # angle_a turned to face -x exactly, so that it is perpendicular to the plate
    data["faces"][2]["normal"] = [-1, 0, 0]
    data["constraints"].append({"type": "perpendicular", "faces": ["plate", "angle_a"]})


def test_perpendicular_row_and_jacobian(tmp_path: Path) -> None:
    g = load_gauge(_gauge_with(tmp_path, _vertical_pair))
    empty = Samples(np.array([], dtype=str), np.array([], dtype=str), np.zeros((0, 6)),
                    np.zeros(0))
    pb = Problem(scenario("plate_block_angles", 1).nominal, g, empty)
    x = pb.space.nominal.copy()
    res, jac = pb.constraint_residuals(x)
    assert res.shape == (1,) and abs(res[0]) < 1e-12
    rng = np.random.default_rng(0)
    x[N_KIN:] += rng.normal(0, 1e-3, x.size - N_KIN)
    res, jac = pb.constraint_residuals(x)
    n = {fid: nc[0] for fid, nc in pb.face_planes(x).items()}
    assert res[0] == pytest.approx(float(n["plate"] @ n["angle_a"]) / SIGMA_PERPENDICULAR)
    h = 1e-7
    for i in range(N_KIN, x.size):
        e = np.zeros(x.size)
        e[i] = h
        fd = (pb.constraint_residuals(x + e)[0] - pb.constraint_residuals(x - e)[0]) / (2 * h)
        np.testing.assert_allclose(jac[:, i], fd, rtol=1e-5, atol=1e-3)


def test_perpendicularity_holds_after_a_fit(tmp_path: Path) -> None:
    """The stiff row keeps the two estimated normals at 90 deg to ~1 urad."""
    g = load_gauge(_gauge_with(tmp_path, _vertical_pair))
    sc = scenario("plate_block_angles", 1)
    pb = Problem(sc.nominal, g, part(sc.samples, "train"))
    fit = fit_lm(pb)
    n = {fid: nc[0] for fid, nc in pb.face_planes(fit.x).items()}
    assert abs(float(n["plate"] @ n["angle_a"])) < 1e-5


def test_known_face_is_held_at_nominal(tmp_path: Path) -> None:
    def known(data: dict) -> None:
        data["faces"][0]["known"] = True

    g = load_gauge(_gauge_with(tmp_path, known))
    sc = scenario("plate_block_angles", 1)
    pb = Problem(sc.nominal, g, part(sc.samples, "train"))
    assert not any(name.startswith("plate.") for name in pb.space.free_names)
    fit = fit_lm(pb)
    i = pb.space.names.index("plate.offset")
    assert fit.x[i] == 0.0
    # a known plate pins d1 (no longer traded against the fixture)
    assert not fit.ident.unidentifiable("d1")


def test_opposite_faces_of_a_block(tmp_path: Path) -> None:
    """A tied face whose normal opposes its root's is scored on its own outward side."""
    def ends(data: dict) -> None:
        data["faces"].append({"id": "underside", "normal": [0, 0, -1],
                              "point_mm": [1400, 0, 300]})
        data["constraints"].append({"type": "parallel", "faces": ["plate", "underside"],
                                    "separation_mm": -100})

    g = load_gauge(_gauge_with(tmp_path, ends))
    q = np.radians([[0, 20, -10, 0, -60, 0]])
    s = Samples(np.array(["a", "b"]), np.array(["plate", "underside"]), np.repeat(q, 2, 0),
                np.zeros(2))
    pb = Problem(scenario("plate_block_angles", 1).nominal, g, s)
    r = pb.residuals(pb.space.nominal)
    rb = pb.robot.tool.ball_radius
    # plate: d - rb; underside at plate - 100 mm, outward down: -(d + 0.1) - rb
    d = r[0] + rb
    assert r[1] == pytest.approx(-(d + 0.1) - rb, abs=1e-12)
