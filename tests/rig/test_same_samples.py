"""Acceptance 3 of issue 6: one session, two backend sets — the twin in-process
(``driver: sim``) and the twin behind the wire-level emulators driven by the REAL serial
(Mitutoyo) and CANopen drivers (``configs/rigs/twin_emulated.yaml``, lockstep bridge) —
gives the same samples for one seed: touches, statuses, joint angles and readings to
the last digit. Only the timestamps differ (wall clock against simulation time)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from rich.console import Console

from calib.gauge import load_gauge
from calib.robot import load_robot
from rig.config import load_rig
from rig.program import generate_program, save_program
from rig.runner import plan, run
from rig.store import SessionStore
from tests.conftest import GAUGES, ROBOT, ROOT


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r.pop("timestamp_s")
    return rows


def test_in_process_and_through_the_real_drivers_give_the_same_samples(tmp_path: Path) -> None:
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    prog = save_program(generate_program(nominal, gauge, 10, seed=4, per_face=30),
                        tmp_path / "p.yaml")
    console = Console(file=open(tmp_path / "log.txt", "w"))
    results = {}
    for name in ("twin", "twin_emulated"):
        rig = load_rig(ROOT / "configs" / "rigs" / f"{name}.yaml")
        p = plan(nominal, gauge, program_path=prog, force=True, console=console)
        results[name] = run(rig, nominal, gauge, p, tmp_path / name, console=console,
                            n_test=3)
    assert results["twin"].counts == results["twin_emulated"].counts
    assert results["twin"].counts.get("ok", 0) >= 8, results["twin"].counts
    a = _rows(tmp_path / "twin" / "samples.csv")
    b = _rows(tmp_path / "twin_emulated" / "samples.csv")
    assert a == b
    # the emulated session really went over the wire: Mitutoyo frames in the store
    store = SessionStore(tmp_path / "twin_emulated" / "session.sqlite")
    raw = [r.raw for r in store.records() if r.status == "ok"]
    assert raw and all(x.startswith(b"01A") for x in raw), raw[:3]
    backends = json.loads(store.meta()["backends"])   # the identities are recorded
    assert backends["indicator"]["backend"].startswith("serial")
    assert backends["robot"]["backend"] == "canopen"
