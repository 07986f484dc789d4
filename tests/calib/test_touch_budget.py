"""Issue 10, item 13: ``--touches 40`` passed the program check, ran the whole session,
then the fit refused its 30 training touches. The check before motion counts the
touches the session export holds out and applies the fit's own rule
(:func:`calib.fit.require_touches`) to the rest."""

from __future__ import annotations

import importlib.util
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console

from calib.errors import ProblemError
from calib.fit import fit_lm, held_out_count, screening_budget, training_share
from calib.gauge import load_gauge
from calib.problem import Problem
from calib.robot import load_robot
from rig.program import Program, generate_program, program_check, save_program
from tests.conftest import GAUGES, ROBOT, ROOT

spec = importlib.util.spec_from_file_location("jog_and_measure_budget",
                                              ROOT / "scripts" / "jog_and_measure.py")
assert spec is not None and spec.loader is not None
jam = importlib.util.module_from_spec(spec)
spec.loader.exec_module(jam)

NOMINAL, GAUGE = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")


@cache
def _program(n: int) -> Program:
    return generate_program(NOMINAL, GAUGE, n, seed=1)


def test_a_40_touch_program_is_refused_before_any_device_opens(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    import rig.runner

    opened: list[str] = []

    def no_devices(*_a: Any, **_k: Any) -> Any:
        opened.append("devices")
        raise AssertionError("devices opened")

    monkeypatch.setattr(rig.runner, "rig_devices", no_devices)
    prog = save_program(_program(40), tmp_path / "p40.yaml")
    rc = jam.main(["--rig", str(ROOT / "configs" / "rigs" / "twin.yaml"), "--program",
                   str(prog), "--out", str(tmp_path / "o")])
    out = " ".join(capsys.readouterr().out.split())
    assert rc == 2 and not opened
    assert "refused" in out and "--force" in out
    assert ("holds out 10 of 40 touches, gross-error screening may reject 1 of the 30 "
            "training touches, and 29 touches cannot identify") in out, out
    # --force runs it anyway (the operator's call)
    p = rig.runner.plan(NOMINAL, GAUGE, program_path=prog, force=True,
                        console=Console(file=open("/dev/null", "w")))
    assert not p.refused


def test_the_check_refuses_exactly_what_the_fit_refuses() -> None:
    """Programs of 40-52 touches (prefixes of one design): the check passes a program
    iff the fit accepts the training share its session export makes (every touch ok)
    after gross-error screening rejected its budget of them (here the last ones)."""
    full = _program(52)
    verdicts = []
    for n in range(40, 53, 2):
        prog = Program(full.touches[:n], full.source)
        check = program_check(NOMINAL, GAUGE, prog, seed=1)
        samples = prog.samples()
        train = samples.subset(training_share(n, seed=1))
        assert len(samples) - len(train) == held_out_count(n)
        kept = np.arange(len(train)) < len(train) - screening_budget(len(train))
        try:
            fit_lm(Problem(NOMINAL, GAUGE, train.subset(kept)))
            accepted = True
        except ProblemError:
            accepted = False
        assert accepted == (not check.missing), (n, check.missing)
        verdicts.append(accepted)
    assert verdicts[0] is False and verdicts[-1] is True     # both sides are tested
