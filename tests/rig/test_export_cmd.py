"""Issue 13 item 3: ``dialcal export --robot R.yaml --format urdf|mdh|dh|json --out FILE``
for a nominal and a calibrated robot YAML, with and without compliance; bad input is one
line on stderr and exit 2, and an existing file is left as it was."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from calib import kinematics as K
from calib.compliance import Compliance
from calib.export import export_text
from calib.robot import Robot, load_robot, save_robot
from calib.synthetic import perturb_robot
from rig.cli import main as dialcal
from tests.conftest import ROBOT

FORMATS = ("urdf", "mdh", "dh", "json")


@pytest.fixture(scope="module")
def calibrated_yaml(tmp_path_factory: pytest.TempPathFactory, jr680: Robot) -> Path:
    """A calibrated robot file as a fit writes it: other parameters (beta2 too), an
    identified compliance with posterior sigmas, and a calibration block."""
    robot = perturb_robot(jr680, np.random.default_rng(11))
    robot = replace(robot, compliance=Compliance(
        c=np.array([0.0, 0.08, 0.2, 0.0, 0.0, 0.0]) * 1e-6,
        estimate=(False, True, True, False, False, False),
        sigma=np.array([0.0, 0.1, 0.1, 0.0, 0.0, 0.0]) * 1e-6,
        std=np.array([0.0, 0.01, 0.05, 0.0, 0.0, 0.0]) * 1e-6))
    path = tmp_path_factory.mktemp("cal") / "robot_calibrated.yaml"
    save_robot(robot, path, calibration={"method": "lm", "date": "2026-12-15",
                                         "converged": True})
    return path


@pytest.fixture(scope="module")
def rigid_yaml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The nominal JR680 without its mass model and compliance (a rigid arm)."""
    data = yaml.safe_load(ROBOT.read_text())
    for key in ("links", "payload", "compliance"):
        data.pop(key, None)
    path = tmp_path_factory.mktemp("rigid") / "rigid.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``dialcal export ARGS`` in this process: exit status, stdout, stderr."""
    try:
        status = dialcal(["export", *args])
    except SystemExit as stop:          # argparse's own errors
        status = int(stop.code or 0)
    out = capsys.readouterr()
    return status, out.out, out.err


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("which", ["nominal", "calibrated", "rigid"])
def test_export_writes_each_format(which: str, fmt: str, tmp_path: Path,
                                   calibrated_yaml: Path, rigid_yaml: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    source = {"nominal": ROBOT, "calibrated": calibrated_yaml, "rigid": rigid_yaml}[which]
    out = tmp_path / f"robot.{fmt}"
    status, stdout, err = run(capsys, "--robot", str(source), "--format", fmt,
                              "--out", str(out))
    assert (status, err) == (0, "")
    assert str(out) in stdout
    robot = load_robot(source)
    text = out.read_text()
    assert text == export_text(robot, fmt)
    if fmt == "json":
        doc = json.loads(text)
        assert ("calibration" in doc) == (which == "calibrated")
        assert ("compliance" in doc) == (which != "rigid")
        assert ("mass" in doc) == (which != "rigid")
    if fmt == "urdf":
        assert ("dialcal:compliance" in text) == (which != "rigid")
        assert ("<inertial>" in text) == (which != "rigid")


def test_exported_urdf_of_a_calibrated_file_is_its_kinematics(
        tmp_path: Path, calibrated_yaml: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The file the command writes, read by pinocchio, is the calibrated model (not the
    nominal one) at the stylus ball."""
    out = tmp_path / "cal.urdf"
    assert run(capsys, "--robot", str(calibrated_yaml), "--format", "urdf", "--out",
               str(out))[0] == 0
    robot = load_robot(calibrated_yaml)
    model = pin.buildModelFromUrdf(str(out))
    data = model.createData()
    ball = model.getFrameId("stylus_ball", pin.BODY)
    lo, hi = robot.joint_limits.T
    q = np.random.default_rng(0).uniform(lo, hi, (20, 6))
    want = K.stylus(robot.kin_vector(), q, np.zeros(len(q)))
    nominal = K.stylus(load_robot(ROBOT).kin_vector(), q, np.zeros(len(q)))
    for k in range(len(q)):
        pin.framesForwardKinematics(model, data, q[k])
        assert np.linalg.norm(data.oMf[ball].translation - want[k]) < 1e-9
    assert np.linalg.norm(want - nominal, axis=1).min() > 1e-4


def test_overwrite_replaces_an_existing_file(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "robot.json"
    out.write_text("old")
    status, _, err = run(capsys, "--robot", str(ROBOT), "--format", "json", "--out",
                         str(out), "--overwrite")
    assert (status, err) == (0, "")
    assert json.loads(out.read_text())["name"] == "hsr_jr680"


def _refused(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    status, stdout, err = run(capsys, *args)
    assert status == 2
    assert stdout == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_unknown_format_is_one_line_exit_2(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    line = _refused(capsys, "--robot", str(ROBOT), "--format", "sdf", "--out",
                    str(tmp_path / "x"))
    assert "--format" in line and "'urdf', 'mdh', 'dh', 'json'" in line
    assert not (tmp_path / "x").exists()


def test_missing_robot_file_is_one_line_exit_2(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    line = _refused(capsys, "--robot", str(tmp_path / "nope.yaml"), "--format", "urdf",
                    "--out", str(tmp_path / "x.urdf"))
    assert "nope.yaml" in line and "no such robot file" in line
    assert not (tmp_path / "x.urdf").exists()


def test_bad_robot_file_is_one_line_exit_2(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(ROBOT.read_text().replace("a_mm: 900.32123", "a_mm: 900.3.2"))
    line = _refused(capsys, "--robot", str(bad), "--format", "dh", "--out",
                    str(tmp_path / "x.csv"))
    assert "bad.yaml" in line and "a_mm" in line


def test_existing_out_is_refused_and_kept(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "robot.urdf"
    out.write_text("a URDF written by hand")
    line = _refused(capsys, "--robot", str(ROBOT), "--format", "urdf", "--out", str(out))
    assert "exists" in line and "--overwrite" in line
    assert out.read_text() == "a URDF written by hand"


def test_out_that_is_a_directory_or_the_input_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line = _refused(capsys, "--robot", str(ROBOT), "--format", "urdf", "--out",
                    str(tmp_path))
    assert "is a directory" in line
    copy = tmp_path / "robot.yaml"
    copy.write_text(ROBOT.read_text())
    line = _refused(capsys, "--robot", str(copy), "--format", "json", "--out", str(copy),
                    "--overwrite")
    assert "is an input (--robot" in line          # the one form of rig.output.check_out
    assert copy.read_text() == ROBOT.read_text()
    line = _refused(capsys, "--robot", str(ROBOT), "--format", "dh", "--out",
                    str(tmp_path / "missing" / "x.csv"))
    assert "does not exist" in line


def test_the_installed_command_exits_2_on_bad_input(tmp_path: Path) -> None:
    """The console entry point itself (not only main()): one line, status 2."""
    out = tmp_path / "x.urdf"
    out.write_text("keep")
    p = subprocess.run([sys.executable, "-m", "rig.cli", "export", "--robot", str(ROBOT),
                        "--format", "urdf", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and p.stderr.startswith("dialcal: error: --out")
    assert out.read_text() == "keep"


def test_an_unwritable_folder_is_one_line_and_exit_2(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch,
                                                     capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    """A folder the user may not write in (a read-only share; simulated, the tests may
    run as root) is one line naming --out and why, exit 2, no traceback, no file."""
    def refuse(self: Path, *args: object, **kwargs: object) -> int:
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "write_text", refuse)
    out = tmp_path / "robot.urdf"
    assert dialcal(["export", "--robot", str(ROBOT), "--format", "urdf", "--out",
                    str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--out {out}" in err[0] and "Permission denied" in err[0], err
    assert list(tmp_path.iterdir()) == []
