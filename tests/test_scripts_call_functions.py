"""Issue 11 item 6: scripts call functions; the CLI is a thin layer over the same ones.

The main job (``scripts/simulate_session.py``) used to build a ``dialcal compare`` argv,
run the CLI, and read the result back from report.json under a hard-coded "sckf+lm".
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Any

import pytest

import rig.cli
from rig.cli import COMPARE_METHOD, CompareResult, main
from tests.rig.test_session_safety import demo

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "simulate_session.py"
COMMANDS = {"check", "calibrate", "compare", "devices", "review", "synth"}


def _tree() -> ast.Module:
    return ast.parse(SCRIPT.read_text(), filename=str(SCRIPT))


def test_the_main_job_does_not_run_the_cli() -> None:
    """No import of rig.cli.main, no list that starts with a dialcal command word."""
    for node in ast.walk(_tree()):
        if isinstance(node, ast.ImportFrom) and node.module == "rig.cli":
            assert "main" not in {a.name for a in node.names}, ast.unparse(node)
        if isinstance(node, ast.List) and node.elts:
            first = node.elts[0]
            assert not (isinstance(first, ast.Constant) and first.value in COMMANDS), \
                f"line {node.lineno}: a dialcal argv {ast.unparse(node)[:60]}"


def test_the_main_job_does_not_reread_its_report_or_name_a_method() -> None:
    """The figures come from the returned result, of the method the job asked for:
    "report.json" is named only in OUTPUTS (what a fresh run refuses to overwrite)."""
    tree = _tree()
    outputs = {id(n) for a in ast.walk(tree) if isinstance(a, ast.Assign)
               and any(isinstance(t, ast.Name) and t.id == "OUTPUTS" for t in a.targets)
               for n in ast.walk(a.value)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            assert node.value != "report.json" or id(node) in outputs, \
                f"line {node.lineno}: reads report.json back"
            assert node.value.lower() != "sckf+lm", f"line {node.lineno}: a hard-coded method"
    calls = {n.func.id for n in ast.walk(tree)
             if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert "run_compare" in calls


def test_the_summary_reports_the_method_it_was_given(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A result for 'lm' only (no 'sckf+lm' entry, no report.json on disk): the summary
    prints lm's figures under its name."""
    split_b, split_a = {"rmse_mm": 0.0421, "n": 20}, {"rmse_mm": 0.0033, "n": 20}
    report = {"methods": {"lm": {
        "residuals": {"before": {"test": split_b}, "after": {"test": split_a}},
        "true_error": {"test_touches": {"before": {"aligned_rms_mm": 0.9},
                                        "after": {"aligned_rms_mm": 0.0123}}},
        "predicted_error": {"test_touches": {"aligned_rms_mm": 0.0111}}}}}
    demo.summary(CompareResult(0, "lm", report, {}, tmp_path), {"ok": 20}, 10.0, 2.0)
    printed = " ".join(capsys.readouterr().out.split())
    assert "0.0421 mm before -> 0.0033 mm after (LM, 20 touches)" in printed, printed
    assert "0.0123 mm RMS (predicted 0.0111 mm)" in printed, printed
    assert not (tmp_path / "report.json").exists()


def test_dialcal_compare_is_run_compare_with_the_parsed_options(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The CLI parses and hands typed values to run_compare; its status is the exit."""
    seen: dict[str, Any] = {}

    def fake(*args: Any, **kw: Any) -> CompareResult:
        seen.update(args=args, **kw)
        return CompareResult(3, kw["method"], {}, {}, Path(args[3]))

    monkeypatch.setattr(rig.cli, "run_compare", fake)
    rc = main(["compare", "--robot", "r.yaml", "--gauge", "g.yaml", "--samples", "s.csv",
               "--out", "o", "--methods", "lm, sckf", "--method", "lm", "--noise-mm", "0.002",
               "--reject-sigma", "0"])
    assert rc == 3
    assert seen["args"][:3] == ("r.yaml", "g.yaml", "s.csv")
    assert seen["methods"] == ["lm", "sckf"] and seen["method"] == "lm"
    assert seen["noise_mm"] == 0.002 and seen["reject_sigma"] == 0.0
    rc = main(["compare", "--robot", "r.yaml", "--gauge", "g.yaml", "--samples", "s.csv",
               "--out", "o"])
    assert seen["methods"] is None and seen["method"] == COMPARE_METHOD


def test_dialcal_calibrate_is_run_calibrate_with_the_parsed_options(
        monkeypatch: pytest.MonkeyPatch) -> None:
    seen: dict[str, Any] = {}

    def fake(*args: Any, **kw: Any) -> int:
        seen.update(args=args, **kw)
        return 3

    monkeypatch.setattr(rig.cli, "run_calibrate", fake)
    assert main(["calibrate", "--robot", "r.yaml", "--gauge", "g.yaml", "--samples", "s.csv",
                 "--out", "o", "--noise-mm", "0.004", "--loss", "linear"]) == 3
    assert seen["args"][:3] == ("r.yaml", "g.yaml", "s.csv")
    assert seen["noise_mm"] == 0.004 and seen["loss"] == "linear" and seen["method"] == "lm"


def test_run_calibrate_refuses_an_unknown_method(tmp_path: Path) -> None:
    from calib.errors import DataError

    with pytest.raises(DataError, match="--method sckf: expected one of lm"):
        rig.cli.run_calibrate("r.yaml", "g.yaml", "s.csv", tmp_path, method="sckf")
    assert not any(tmp_path.iterdir())
