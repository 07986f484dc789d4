"""Consistent readings (issue 11 item 10c): a touch whose tool axis lies in its face has
no reading that zeroes its residual; the analysis names it instead of keeping it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.errors import DataError
from calib.gauge import load_gauge
from calib.identifiability import analyse, consistent
from calib.kinematics import N_KIN, flange
from calib.problem import Problem
from tests.conftest import GAUGES, part, scenario


def test_a_touch_with_the_tool_axis_in_its_face_is_named(tmp_path: Path) -> None:
    """angle_a turned so that its normal is perpendicular to the tool axis of one of its
    touches: analyse (and consistent) raise a DataError with that touch's id; before,
    the touch kept its reading and a residual of millimetres, silently."""
    sc = scenario("plate_block_angles", 1)
    train = part(sc.samples, "train")
    pb = Problem(sc.nominal, sc.gauge, train)
    k = int(np.flatnonzero(train.face == "angle_a")[0])
    z_tool = flange(pb.space.nominal[:N_KIN], train.q[k:k + 1])[0, :3, 2]
    normal = np.cross(z_tool, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    data = yaml.safe_load((GAUGES / "plate_block_angles.yaml").read_text())
    data["faces"][2]["normal"] = [float(v) for v in normal]
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(data))
    bad = Problem(sc.nominal, load_gauge(path), train)
    sid = str(train.sample_id[k])
    with pytest.raises(DataError, match=rf"touch {sid}: the tool axis lies in the touched face"):
        analyse(bad)
    with pytest.raises(DataError, match=sid):
        consistent(bad, bad.space.nominal)
    # the other touches of that face are fine: without the one, the analysis runs
    keep = np.arange(len(train)) != k
    assert analyse(bad.with_samples(train.subset(keep))).rank > 0


def test_consistent_readings_zero_every_residual() -> None:
    sc = scenario("plate_block_angles", 1)
    pb = Problem(sc.nominal, sc.gauge, part(sc.samples, "train"))
    x = pb.space.nominal
    assert np.abs(pb.residuals(x)).max() > 1e-4
    assert np.abs(consistent(pb, x).residuals(x)).max() < 1e-12
