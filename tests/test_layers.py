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


#: the product packages; the test-data generator is calib/synthetic.py
PRODUCT = ("calib", "drivers", "rig", "sim", "scripts")
SYNTHETIC = "calib.synthetic"
#: issue 11 item 1: where product code may use the generator, and which names. The
#: ``synth`` command imports it inside its function (so no other command loads it); the
#: twin's truth draw (sim/, whichever file holds it) takes the truth type and draw.
SYNTHETIC_ALLOWED = (
    ("rig/cli.py", "cmd_synth", frozenset({"make_scenario"})),
    ("sim/", None, frozenset({"Truth", "make_truth"})),
)


def _absolute(package: list[str], node: ast.ImportFrom) -> str:
    """The absolute module of a ``from ... import`` in ``package`` (relative resolved)."""
    if node.level == 0:
        return node.module or ""
    base = package[:len(package) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _synthetic_uses(path: Path, package: list[str]
                    ) -> list[tuple[int, str | None, frozenset[str]]]:
    """Each use of calib.synthetic in a file of ``package``: (line, enclosing top-level
    function or None, names imported; "<module>" for the module itself, "<string>" for
    its name as a string, e.g. for importlib)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: list[tuple[int, str | None, frozenset[str]]] = []

    def visit(node: ast.AST, scope: str | None) -> None:
        if isinstance(node, ast.Import):
            if any(a.name == SYNTHETIC or a.name.startswith(SYNTHETIC + ".")
                   for a in node.names):
                out.append((node.lineno, scope, frozenset({"<module>"})))
        elif isinstance(node, ast.ImportFrom):
            module = _absolute(package, node)
            names = frozenset(a.name for a in node.names)
            if module == SYNTHETIC:
                out.append((node.lineno, scope, names))
            elif module == "calib" and "synthetic" in names:
                out.append((node.lineno, scope, frozenset({"<module>"})))
        elif isinstance(node, ast.Constant) and node.value == SYNTHETIC:
            out.append((node.lineno, scope, frozenset({"<string>"})))
        for child in ast.iter_child_nodes(node):
            inner = scope
            if scope is None and isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                inner = child.name
            visit(child, inner)

    visit(tree, None)
    return out


def synthetic_offences(root: Path = ROOT) -> list[str]:
    """Product uses of calib.synthetic outside SYNTHETIC_ALLOWED, as 'file:line ...'."""
    bad = []
    for package in PRODUCT:
        for path in sorted((root / package).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            if rel == "calib/synthetic.py":
                continue
            parts = list(path.relative_to(root).parent.parts)
            for line, scope, names in _synthetic_uses(path, parts):
                if not any(rel.startswith(where) and (func is None or func == scope)
                           and names <= allowed for where, func, allowed in SYNTHETIC_ALLOWED):
                    where = f" in {scope}()" if scope else " at module level"
                    bad.append(f"{rel}:{line} imports {', '.join(sorted(names))} from "
                               f"{SYNTHETIC}{where}")
    return bad


def test_product_code_uses_the_test_data_generator_only_for_synth_and_the_truth() -> None:
    """Issue 11 item 1: touch targets (calib/targets.py), IK (calib/ik.py) and workspace
    poses (calib/poses.py) are product code; calib/synthetic.py is the test-data
    generator, imported only by the ``synth`` command and the twin's truth draw."""
    assert synthetic_offences() == []


def test_the_generator_check_names_file_and_line(tmp_path: Path) -> None:
    """The check above can fail: a product module importing the generator at module
    level, as the program planner did, is named with its line; so is one inside the
    wrong function, a relative import, importlib by name, and a twin file taking more
    than the truth draw."""
    (tmp_path / "rig").mkdir()
    (tmp_path / "calib").mkdir()
    (tmp_path / "sim").mkdir()
    (tmp_path / "rig" / "program.py").write_text(
        '"""doc"""\nimport numpy\nfrom calib.synthetic import touch_targets\n')
    (tmp_path / "rig" / "cli.py").write_text(
        "def cmd_synth():\n    from calib.synthetic import make_scenario\n\n"
        "def cmd_check():\n    from calib import synthetic\n")
    (tmp_path / "calib" / "design.py").write_text(
        "import importlib\nfrom .synthetic import draw_touch_targets\n"
        "m = importlib.import_module('calib.synthetic')\n")
    (tmp_path / "sim" / "truth.py").write_text(
        "from calib.synthetic import Truth, make_truth\n")
    (tmp_path / "sim" / "twin.py").write_text(
        "from calib.synthetic import make_truth, plan_touches\n")
    assert synthetic_offences(tmp_path) == [
        "calib/design.py:2 imports draw_touch_targets from calib.synthetic at module level",
        "calib/design.py:3 imports <string> from calib.synthetic at module level",
        "rig/cli.py:5 imports <module> from calib.synthetic in cmd_check()",
        "rig/program.py:3 imports touch_targets from calib.synthetic at module level",
        "sim/twin.py:1 imports make_truth, plan_touches from calib.synthetic at module level",
    ]


def test_no_command_but_synth_loads_the_generator() -> None:
    """A fresh interpreter that imports the command, the session runner, the program
    planner, jog mode and the optimal design has not loaded calib.synthetic (the synth
    command imports it when it runs)."""
    code = ("import sys, rig.cli, rig.runner, rig.program, rig.jog, calib.design; "
            f"print({SYNTHETIC!r} in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120, check=True)
    assert out.stdout.split() == ["False"]
