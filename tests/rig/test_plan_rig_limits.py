"""A program is planned and checked within the RIG's joint limits, not only the robot
file's: a touch whose pose (or stand-off, or lift pose) the link would refuse is refused
before any motion, naming the entry, instead of stopping the session part-way (a hostile
test: joint 1 narrowed to [-20, 170] deg, the shipped program started and stopped after
touch 1 at a refused retract)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from calib.errors import ConfigError
from calib.gauge import load_gauge
from calib.robot import load_robot
from rig.config import load_rig
from rig.runner import plan, within_rig_limits
from tests.conftest import ROOT

RIG = ROOT / "configs" / "rigs" / "twin.yaml"
PROGRAM = ROOT / "configs" / "programs" / "jr680_two_stations_80.yaml"


def _tight_rig(tmp_path: Path) -> Path:
    text = RIG.read_text().replace("joint_limits_deg: [[-170, 170],",
                                   "joint_limits_deg: [[-20, 170],")
    assert "[[-20, 170]," in text
    for key in ("robot:", "gauge:", "profile:"):   # the twin's files, absolute
        text = text.replace(f"  {key} configs/", f"  {key} {ROOT}/configs/")
    path = tmp_path / "tight.yaml"
    path.write_text(text)
    return path


def test_the_rig_limits_narrow_the_planning_robot(tmp_path: Path) -> None:
    rig = load_rig(_tight_rig(tmp_path))
    assert rig.twin is not None
    nominal = load_robot(ROOT / rig.twin["robot"])
    narrowed = within_rig_limits(nominal, rig.limits)
    assert np.isclose(np.degrees(narrowed.joint_limits[0, 0]), -20.0)
    assert np.allclose(narrowed.joint_limits[1:], nominal.joint_limits[1:])
    assert within_rig_limits(nominal, None) is nominal


def test_a_program_outside_the_rig_limits_is_refused_before_any_motion(tmp_path: Path
                                                                        ) -> None:
    rig = load_rig(_tight_rig(tmp_path))
    assert rig.twin is not None
    nominal = load_robot(ROOT / rig.twin["robot"])
    gauge = load_gauge(ROOT / rig.twin["gauge"])
    quiet = Console(file=io.StringIO())
    # the robot file's limits alone accept it (what the loader checked before)
    plan(nominal, gauge, program_path=PROGRAM, workspace=rig.workspace, console=quiet,
         accuracy=rig.accuracy)
    with pytest.raises(ConfigError, match=r"touches\[\d+\] \(face \w+\)") as err:
        plan(nominal, gauge, program_path=PROGRAM, workspace=rig.workspace, console=quiet,
             accuracy=rig.accuracy, limits=rig.limits)
    assert str(PROGRAM) in str(err.value)
