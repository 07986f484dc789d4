"""The import rule of docs/design.md: calib imports nothing of ours; drivers never import
sim or mujoco; rig and scripts never import sim (the twin arrives through the registry);
sim implements drivers and never imports rig."""

from __future__ import annotations

import ast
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
