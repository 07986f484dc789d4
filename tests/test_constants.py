"""Issue 11 item 7: one definition of each shared number, and no dead code.

The indicator's 12.7 mm travel and the 3-8 mm preload window are defined once, in
``calib/robot.py`` (``INDICATOR_TRAVEL``, ``PRELOAD_WINDOW``); the session's approach
length is ``STANDOFF + OVERTRAVEL`` of ``rig/program.py``, not a literal 0.022. The
check reads the numeric literals of the product code (prose in comments and docstrings
may still say "12.7 mm")."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("calib", "drivers", "rig", "sim", "scripts", "benchmarks")
HOME = ROOT / "calib" / "robot.py"          # where the two shared numbers are defined
DEAD = {"_dh_constant", "sckf_time_update", "with_noise", "log_cost_history",
        "hayati_beta_index", "wait_until"}


def _files() -> list[Path]:
    return sorted(p for pkg in PRODUCT for p in (ROOT / pkg).rglob("*.py"))


def _number(node: ast.AST) -> float | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
            and not isinstance(node.value, bool):
        return float(node.value)
    return None


def _literals(path: Path) -> list[tuple[int, str]]:
    """(line, what) of every literal travel, preload window or approach length."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text())):
        v = _number(node)
        if v is not None and any(abs(v - t) < 1e-12 for t in (0.0127, 12.7, 0.022, 22.0)):
            out.append((getattr(node, "lineno", 0), repr(v)))
        if isinstance(node, ast.Tuple) and len(node.elts) == 2:
            pair = tuple(_number(e) for e in node.elts)
            if pair in ((0.003, 0.008), (3.0, 8.0)):
                out.append((node.lineno, repr(pair)))
    return out


def test_shared_numbers_have_one_definition() -> None:
    found = {f"{p.relative_to(ROOT)}:{line}": what
             for p in _files() for line, what in _literals(p)}
    home = {k: v for k, v in found.items() if k.startswith("calib/robot.py:")}
    elsewhere = {k: v for k, v in found.items() if k not in home}
    assert not elsewhere, f"literal travel / preload window / approach length: {elsewhere}"
    assert sorted(home.values()) == ["(0.003, 0.008)", "0.0127"], home


def test_the_definitions_agree() -> None:
    from calib.robot import DEFAULT_RANGE_MM, INDICATOR_TRAVEL, PRELOAD_WINDOW, Tool
    from drivers.serial_indicator import SerialIndicator
    from rig.program import OVERTRAVEL, STANDOFF
    from sim.mjcf import PLUNGER_RANGE

    assert INDICATOR_TRAVEL == pytest.approx(0.0127, abs=1e-12)     # 0.5 in
    assert DEFAULT_RANGE_MM[1] == pytest.approx(12.7, abs=1e-9)
    default_range = Tool.__dataclass_fields__["range"].default
    assert isinstance(default_range, tuple)
    assert default_range[1] == pytest.approx(0.0127, abs=1e-12)
    assert PLUNGER_RANGE == INDICATOR_TRAVEL
    assert inspect.signature(SerialIndicator).parameters["range_m"].default[1] == \
        INDICATOR_TRAVEL
    lo, hi = PRELOAD_WINDOW
    assert 0.0 < lo < hi < INDICATOR_TRAVEL    # inside the travel, clear of both ends
    assert STANDOFF + OVERTRAVEL == pytest.approx(0.022, abs=1e-12)


@pytest.mark.parametrize("name", sorted(DEAD))
def test_dead_code_is_gone(name: str) -> None:
    """The six helpers the review found unused are not defined again."""
    defined = [f"{p.relative_to(ROOT)}:{n.lineno}" for p in _files()
               for n in ast.walk(ast.parse(p.read_text()))
               if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef) and n.name == name]
    assert not defined, defined
