"""The import rule of docs/design.md: calib imports nothing of ours; drivers never import
sim or mujoco; rig and scripts never import sim (the twin arrives through the registry);
sim implements drivers and never imports rig. The device and safety errors live in
drivers (issue 11 item 2); a backend's library is imported only by a rig that uses the
backend (item 3)."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {
    "calib": {"drivers", "sim", "rig", "mujoco", "serial", "can", "canopen"},
    "drivers": {"sim", "rig", "mujoco"},
    "rig": {"sim", "mujoco"},
    "sim": {"rig"},
    "scripts": {"sim", "mujoco"},
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_imports_point_down_the_layers(package: str) -> None:
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        allowed_rerun = package == "calib" and path.name == "rerun_log.py"
        for mod in _imports(path):
            if mod in FORBIDDEN[package] or (mod == "rerun" and package == "calib"
                                             and not allowed_rerun):
                bad.append(f"{path.relative_to(ROOT)} imports {mod}")
    assert not bad, bad


#: what a device or safety error is called (DeviceError, DeviceTimeout, ProtocolError,
#: ErrorFrame, BadFrame, RetriesExhausted, RangeError, LinkLost, SafetyError)
DEVICE_ERROR = re.compile(r"Device|Timeout|Protocol|Frame|Retries|Range|Link|Safety")


def test_calib_errors_defines_no_device_or_safety_error() -> None:
    """Issue 11 item 2: calib/errors.py keeps the root and the data / problem / fit
    errors; what belongs to devices and safety is defined in drivers/errors.py."""
    tree = ast.parse((ROOT / "calib" / "errors.py").read_text())
    classes = [n.name for n in ast.walk(tree) if isinstance(n, ast.ClassDef)]
    assert "DialcalError" in classes
    device = [c for c in classes if DEVICE_ERROR.search(c)]
    assert not device, f"calib/errors.py defines device/safety errors {device}"
    import drivers.errors
    from calib.errors import DialcalError
    for name in ("DeviceError", "DeviceTimeout", "ProtocolError", "ErrorFrame", "BadFrame",
                 "RetriesExhausted", "RangeError", "LinkLost", "SafetyError"):
        assert issubclass(getattr(drivers.errors, name), DialcalError), name


#: the libraries of the hardware backends: python-can, canopen, pyserial
BACKEND_LIBRARIES = ("can", "canopen", "serial")


def _libraries_loaded_by(rig: str) -> set[str]:
    """The backend libraries a fresh interpreter has imported after loading ``rig``."""
    code = ("import sys, rig.config; rig.config.load_rig(sys.argv[1]); "
            f"print(' '.join(m for m in {BACKEND_LIBRARIES!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code, rig], cwd=ROOT, capture_output=True,
                         text=True, timeout=120, check=True)
    return set(out.stdout.split())


def test_a_twin_only_rig_loads_no_backend_library() -> None:
    """Issue 11 item 3: rig.config imported drivers.canopen_link (for
    limits_from_options), so loading the twin rig imported python-can and canopen. A
    fresh interpreter loads configs/rigs/twin.yaml and must not have imported them."""
    assert _libraries_loaded_by("configs/rigs/twin.yaml") == set()


def test_a_hardware_rig_loads_its_backend_libraries() -> None:
    """The probe above can see an import: a rig with a serial indicator and a CANopen
    link imports their libraries when it loads (its option schemas live there)."""
    assert _libraries_loaded_by("configs/rigs/emulated.yaml") == set(BACKEND_LIBRARIES)
