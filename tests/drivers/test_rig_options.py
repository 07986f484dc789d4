"""Issue 10 item 11 (rig parts): bad driver options and option values are one line on
stderr naming the rig file and the key, exit status 2, before any device opens (they
were tracebacks, or a hang: ``--timeout nan`` on a silent port). Each backend declares
its option schema (drivers.registry); rig.config validates against it at load."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from rig.cli import main
from tests.conftest import ROOT, forbid

RIGS = ROOT / "configs" / "rigs"


def _rig(tmp: Path, name: str, edit: Callable[[str], str]) -> Path:
    text = (RIGS / name).read_text()
    new = edit(text)
    assert new != text, "the edit did not apply"
    if "twin:" in new:  # make the twin's paths absolute: the copy lives elsewhere
        for key in ("configs/robots/", "configs/gauges/", "configs/twins/"):
            new = new.replace(f" {key}", f" {ROOT}/{key}")
    path = tmp / "rig.yaml"
    path.write_text(new)
    return path


@pytest.fixture
def no_devices(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Fails the test if any device (or emulator, or twin) would be started."""
    import rig.devices

    return forbid(monkeypatch, rig.devices, "rig_devices", "devices")


def _one_line(capsys: pytest.CaptureFixture[str], code: int) -> str:
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _sub(text: str, old: str, new: str) -> str:
    return text.replace(old, new)


@pytest.mark.parametrize(("rig", "edit", "key", "what"), [
    ("emulated.yaml", lambda t: _sub(t, "mode: request", "mode: request\n  baudrate: fast"),
     "indicator.baudrate", "integer"),
    ("emulated.yaml", lambda t: _sub(t, "node_id: 1", "node_id: one"), "robot.node_id",
     "integer"),
    ("emulated.yaml", lambda t: _sub(t, "node_id: 1", "node_id: 200"), "robot.node_id",
     "less than or equal to 127"),
    ("emulated.yaml", lambda t: _sub(t, "interface: virtual", "interface: socketcan"),
     "robot.interface", "emulate: true runs the controller emulator on a python-can "
                        "virtual bus; expected 'virtual', got 'socketcan'"),
    ("emulated.yaml", lambda t: _sub(t, "driver: serial-mitutoyo", "driver: sim"),
     "indicator.driver", "emulate: true emulates serial-mitutoyo or serial-sylvac"),
    ("emulated.yaml", lambda t: _sub(t, "heartbeat_ms: 100", "heartbeat_ms: 0"),
     "robot.heartbeat_ms", "greater than or equal to 1"),
    ("emulated.yaml", lambda t: _sub(t, "heartbeat_ms: 100", "heartbeat_ms: -100"),
     "robot.heartbeat_ms", "greater than or equal to 1"),
    # W3d: -1 said "no heartbeat ... -0.001 s"; 0x1017 is UNSIGNED16 ms
    ("emulated.yaml", lambda t: _sub(t, "heartbeat_ms: 100", "heartbeat_ms: -1"),
     "robot.heartbeat_ms", "greater than or equal to 1"),
    ("emulated.yaml", lambda t: _sub(t, "heartbeat_ms: 100", "heartbeat_ms: 70000"),
     "robot.heartbeat_ms", "less than or equal to 65535"),
    # W3d: node ids are 1..127 (0 was a TypeError in the controller emulator)
    ("emulated.yaml", lambda t: _sub(t, "node_id: 1", "node_id: 0"), "robot.node_id",
     "greater than or equal to 1"),
    # W3d: emulate must be a YAML boolean, not the text 'yes'
    ("emulated.yaml", lambda t: _sub(t, "emulate: true", 'emulate: "yes"'), "emulate",
     "valid boolean"),
    ("emulated.yaml", lambda t: _sub(t, "emulate: true", "emulate: 1"), "emulate",
     "valid boolean"),
    # W3d: CAN bit rates of CiA 301, standard serial baud rates, counts fit INTEGER32
    ("hardware_example.yaml", lambda t: _sub(t, "bitrate: 1000000", "bitrate: 1000"),
     "robot.bitrate", "expected a CAN bit rate of CiA 301"),
    ("hardware_example.yaml", lambda t: _sub(t, "bitrate: 1000000", "bitrate: -500000"),
     "robot.bitrate", "expected a CAN bit rate of CiA 301"),
    ("emulated.yaml", lambda t: _sub(t, "mode: request", "mode: request\n  baudrate: 9601"),
     "indicator.baudrate", "expected a standard baud rate"),
    ("emulated.yaml", lambda t: _sub(t, "mode: request", "mode: request\n  baudrate: 0"),
     "indicator.baudrate", "expected a standard baud rate"),
    ("emulated.yaml", lambda t: _sub(t, "counts_per_rev: [1048576,", "counts_per_rev: [0,"),
     "robot.counts_per_rev[0]", "greater than 0"),
    ("emulated.yaml", lambda t: _sub(t, "counts_per_rev: [1048576,",
                                     "counts_per_rev: [1048576.5,"),
     "robot.counts_per_rev[0]", "integer"),
    ("emulated.yaml", lambda t: _sub(t, "counts_per_rev: [1048576,",
                                     "counts_per_rev: [10000000000,"),
     "robot.counts_per_rev[0]", "less than or equal to 536870912"),
    # T5 (re-checked): these were tracebacks on an older main
    ("emulated.yaml", lambda t: _sub(t, "driver: serial-mitutoyo", "driver: serial-foo"),
     "indicator", "unknown indicator driver 'serial-foo'"),
    # the strict loader leaves YAML 1.1's base-60, hex and '_' forms as text
    ("hardware_example.yaml", lambda t: _sub(t, "bitrate: 1000000", "bitrate: 1_000_000"),
     "robot.bitrate", "integer"),
    ("emulated.yaml", lambda t: _sub(t, "heartbeat_ms: 100", "heartbeat_ms: 1:40"),
     "robot.heartbeat_ms", "integer"),
    ("emulated.yaml", lambda t: _sub(t, "node_id: 1", "node_id: 0x10"), "robot.node_id",
     "integer"),
    ("emulated.yaml", lambda t: _sub(t, "heartbeat_ms: 100", "heartbeat_ms: 1.5"),
     "robot.heartbeat_ms", "integer"),
    ("emulated.yaml", lambda t: _sub(t, "heartbeat_ms: 100", "heartbeat_ms: .nan"),
     "robot.heartbeat_ms", "integer"),
    ("emulated.yaml", lambda t: _sub(t, "heartbeat_ms: 100", "heartbeat_ms: yes"),
     "robot.heartbeat_ms", "integer"),
    ("emulated.yaml", lambda t: _sub(t, "heartbeat_ms: 100", "heartbeat_ms: '100'"),
     "robot.heartbeat_ms", "integer"),
    ("hardware_example.yaml", lambda t: _sub(t, "bitrate: 1000000", "bitrate: fast"),
     "robot.bitrate", "integer"),
    ("hardware_example.yaml", lambda t: _sub(t, "counts_per_rev: [1048576, 1048576, ",
                                             "counts_per_rev: ["),
     "robot.counts_per_rev", "at least 6"),
    ("hardware_example.yaml", lambda t: _sub(t, "mode: request", "mode: poll"),
     "indicator.mode", "'request' or 'stream'"),
    ("twin.yaml", lambda t: _sub(t, "{driver: sim, twin: main}",
                                 "{driver: sim, twin: main, sample_period: 0}"),
     "indicator.sample_period", "greater than 0"),
    ("twin.yaml", lambda t: _sub(t, "robot: {driver: sim, twin: main,",
                                 "robot: {driver: sim, twin: main, poll: .nan,"),
     "robot.poll", "finite"),
])
def test_bad_driver_option_is_one_line_naming_file_and_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], no_devices: list[str], rig: str,
        edit: Callable[[str], str], key: str, what: str) -> None:
    path = _rig(tmp_path, rig, edit)
    err = _one_line(capsys, main(["devices", "--rig", str(path)]))
    assert re.search(rf"{re.escape(str(path))} line \d+: {re.escape(key)}(?!\w)", err), err
    assert what in err, err
    assert not no_devices


@pytest.mark.parametrize("timeout", ["nan", "inf", "0", "-1"])
def test_devices_timeout_must_be_finite_and_positive(
        capsys: pytest.CaptureFixture[str], no_devices: list[str], timeout: str) -> None:
    try:   # refused by the option parser (SystemExit) or by the command (return code)
        code = main(["devices", "--rig", str(RIGS / "emulated.yaml"), "--timeout", timeout])
    except SystemExit as stop:
        code = int(stop.code or 0)
    err = _one_line(capsys, code)
    assert "--timeout: expected a positive number" in err, err
    assert not no_devices


@pytest.mark.parametrize(("args", "edit", "match"), [
    # a NaN deadline is never reached: on a silent port this waited forever
    (["--timeout", "nan"], None, "--timeout: expected a positive number, got 'nan'"),
    ([], lambda t: _sub(t, "node_id: 1", "node_id: one"), "robot.node_id"),
    # T5, re-checked in a real process: each was a traceback on an older main
    ([], lambda t: _sub(t, "mode: request", "mode: request\n  baudrate: fast"),
     "indicator.baudrate"),
    ([], lambda t: _sub(t, "heartbeat_ms: 100", "heartbeat_ms: .nan"), "robot.heartbeat_ms"),
    ([], lambda t: _sub(t, "driver: serial-mitutoyo", "driver: serial-foo"),
     "unknown indicator driver 'serial-foo'"),
    ([], lambda t: _sub(t, "interface: virtual", "interface: socketcan"), "robot.interface"),
    # W3d: node 0 was a TypeError in the controller emulator
    ([], lambda t: _sub(t, "node_id: 1", "node_id: 0"), "robot.node_id"),
])
def test_dialcal_devices_process_prints_one_line_and_exits_2(
        tmp_path: Path, args: list[str], edit: Callable[[str], str] | None,
        match: str) -> None:
    rig = RIGS / "emulated.yaml" if edit is None else _rig(tmp_path, "emulated.yaml", edit)
    env = {k: v for k, v in os.environ.items() if k != "DIALCAL_DEBUG"}
    proc = subprocess.run([sys.executable, "-m", "rig.cli", "devices", "--rig", str(rig),
                           *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=60)
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, err)
    assert len(err.splitlines()) == 1 and match in err, err
    assert "devices closed" not in proc.stdout


def test_driver_option_message_names_its_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], no_devices: list[str]) -> None:
    path = _rig(tmp_path, "emulated.yaml",
                lambda t: _sub(t, "heartbeat_ms: 100", "heartbeat_ms: 70000"))
    line = path.read_text().splitlines().index("  heartbeat_ms: 70000") + 1
    err = _one_line(capsys, main(["devices", "--rig", str(path)]))
    assert f"{path} line {line}: robot.heartbeat_ms: Input should be less than or equal to " \
           "65535 (got 70000)" in err, err
    assert not no_devices


@pytest.mark.parametrize("kind, driver, options", [
    ("indicator", "serial-mitutoyo", {"port": "/dev/null"}),
    ("robot", "canopen", {"counts_per_rev": [4096] * 6}),
])
def test_a_type_error_inside_a_backend_is_not_called_bad_options(
        monkeypatch: pytest.MonkeyPatch, kind: str, driver: str, options: dict[str, Any]
) -> None:
    """Issue 11 item 8: the options are validated by the backend's schema before the
    factory runs, so a TypeError the factory raises is a bug in the backend and must
    propagate as itself (the registry used to turn it into "bad options", a
    ConfigError blaming the rig file)."""
    import importlib

    from calib.errors import ConfigError
    from drivers import registry

    table = registry.INDICATORS if kind == "indicator" else registry.ROBOT_LINKS
    module, factory, _schema = table[driver]

    def broken(**kw: Any) -> Any:
        raise TypeError("a bug inside the backend's constructor")

    monkeypatch.setattr(importlib.import_module(module), factory, broken)
    make = registry.make_indicator if kind == "indicator" else registry.make_robot_link
    extra: dict[str, Any] = {} if kind == "indicator" else {"limits": None}
    with pytest.raises(TypeError, match="a bug inside the backend") as err:
        make({"driver": driver, **options}, **extra)
    assert not isinstance(err.value, ConfigError)
    # the validation path itself still names the option: a bad one is a ConfigError
    with pytest.raises(ConfigError, match="no_such_option"):
        make({"driver": driver, **options, "no_such_option": 1}, **extra)
