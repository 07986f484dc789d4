"""`dialcal devices` against the emulators, and rig YAML errors."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from rig.cli import main
from tests.conftest import ROOT

RIGS = ROOT / "configs" / "rigs"


def test_devices_against_the_emulators(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["devices", "--rig", str(RIGS / "emulated.yaml")])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "serial-mitutoyo" in out and "reading: 5.0000 mm" in out
    assert "canopen" in out and "0xd1a1" in out and "joints (deg)" in out
    assert "devices closed" in out


@pytest.mark.parametrize(("edit", "match"), [
    (lambda t: t.replace("speed_deg_s", "speed_rad_s"), "speed_rad_s' is in radians per second"),
    (lambda t: t.replace("driver: canopen", "driver: profinet"), "unknown robot driver"),
    (lambda t: t.replace("  driver: serial-mitutoyo\n", ""), "indicator: missing key 'driver'"),
    (lambda t: t.replace("[-170, 170], [-120, 90]", "[-170, 170]"), "six [min, max]"),
])
def test_bad_rig_yaml_is_one_line_before_any_device(tmp_path: Path, edit: Callable[[str], str],
                                                    match: str,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    rig = tmp_path / "rig.yaml"
    rig.write_text(edit((RIGS / "emulated.yaml").read_text()))
    code = main(["devices", "--rig", str(rig)])
    err = capsys.readouterr().err
    assert code == 2
    assert match in err and "rig.yaml" in err and len(err.strip().splitlines()) == 1


def test_devices_on_the_twin_in_process_and_through_the_emulators(
        capsys: pytest.CaptureFixture[str]) -> None:
    for rig in ("twin.yaml", "twin_emulated.yaml"):
        code = main(["devices", "--rig", str(RIGS / rig)])
        out = capsys.readouterr().out
        assert code == 0, out
        assert "reading:" in out and "joints (deg)" in out and "devices closed" in out
