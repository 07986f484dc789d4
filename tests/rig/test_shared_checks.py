"""What the rig's commands share, checked through every command that uses it (issue 13
review: near-copies folded into one function each, so that a fix reaches all of them):

- the calibration check (:func:`rig.calibrated.require_calibrated`): a nominal robot as
  ``--robot`` is refused the same way by compensate, frame and validate, and with the
  calibrated file as ``--nominal`` the message asks whether the two were swapped.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from calib.robot import load_robot, save_robot
from rig.cli import main
from tests.conftest import ROBOT

ROOT = Path(__file__).resolve().parents[2]
RIG = ROOT / "configs" / "rigs" / "twin.yaml"
Q = [f"q{i + 1}_deg" for i in range(6)]


def _files(tmp: Path) -> dict[str, Path]:
    """A nominal robot, its calibration (the nominal with a calibration: block), a
    joints CSV and a points CSV for frame."""
    cal = tmp / "cal.yaml"
    save_robot(load_robot(ROBOT), cal, calibration={"method": "lm"})
    joints = tmp / "j.csv"
    joints.write_text("sample_id," + ",".join(Q) + "\np0,0,10,20,0,30,0\n")
    points = tmp / "f.csv"
    points.write_text("sample_id," + ",".join(Q) + ",x_mm,y_mm,z_mm\n"
                      "r0,0,10,20,0,30,0,0,0,0\n")
    return {"nominal": ROBOT, "cal": cal, "joints": joints, "points": points}


def _one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


CALIBRATED_CASES: dict[str, Callable[[dict[str, Path], Path, Path], list[str]]] = {
    "compensate": lambda f, robot, nominal: [
        "compensate", "--robot", str(robot), "--nominal", str(nominal), "--joints",
        str(f["joints"]), "--out", str(f["joints"].parent / "o.csv")],
    "validate": lambda f, robot, nominal: [
        "validate", "--rig", str(RIG), "--robot", str(robot), "--nominal", str(nominal),
        "--out", str(f["joints"].parent / "o")],
    "frame": lambda f, robot, nominal: [
        "frame", "--robot", str(robot), "--points", str(f["points"]), "--out",
        str(f["joints"].parent / "o.yaml")],
}


@pytest.mark.parametrize("command", sorted(CALIBRATED_CASES))
def test_a_nominal_robot_is_refused_the_same_way_by_every_command_that_takes_a_calibration(
        command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One message, the command named; with the calibration given as --nominal (the two
    swapped) the question whether they were swapped (compensate had it, validate said
    neither which flag nor what to do). Nothing is written."""
    f = _files(tmp_path)
    argv = CALIBRATED_CASES[command]
    want = (f"dialcal: error: --robot {ROBOT}: no calibration: block, so not a calibrated "
            f"robot ({command} takes as --robot the robot_calibrated.yaml a fit writes, "
            "dialcal calibrate or compare)")
    assert _one_line_exit_2(capsys, argv(f, ROBOT, ROBOT)) == want
    if command != "frame":          # frame takes no --nominal
        swapped = _one_line_exit_2(capsys, argv(f, ROBOT, f["cal"]))
        assert swapped == f"{want} (--nominal has one: are --robot and --nominal swapped?)"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.yaml", "f.csv", "j.csv"]
