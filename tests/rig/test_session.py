"""A short session on the twin: every touch committed once, resume repeats nothing,
the export feeds the calibration."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.gauge import load_gauge
from calib.robot import load_robot
from calib.samples import load_samples
from rig.config import load_rig
from rig.devices import rig_devices
from rig.rerun_session import SessionLogger, chained
from rig.session import Session, generate_program
from rig.store import SessionStore
from tests.conftest import GAUGES, ROBOT, ROOT


def test_session_commits_every_touch_once_and_resumes(tmp_path: Path) -> None:
    rig = load_rig(ROOT / "configs" / "rigs" / "twin.yaml")
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    program = generate_program(nominal, gauge, 12, seed=3, faces=["plate", "angle_b"])
    db = tmp_path / "s.sqlite"
    seen: list[int] = []
    logger = SessionLogger(tmp_path / "session.rrd", nominal, gauge)
    with rig_devices(rig) as dev:
        store = SessionStore(db, meta={"rig": rig.text})
        first = Session(dev.indicator, dev.robot, program.touches[:7], store,
                        speed=rig.limits.speed_max,
                        progress=chained(lambda r: seen.append(r.program_index), logger))
        first.run()
        assert store.done() == set(range(7)) and seen == list(range(7))
        store.close()
        # a crash after 7 touches: reopen the file and run the whole program
        store = SessionStore(db)
        again = Session(dev.indicator, dev.robot, program, store, speed=rig.limits.speed_max,
                        progress=chained(lambda r: seen.append(r.program_index), logger))
        counts = again.run()
    logger.close()
    assert seen == list(range(len(program)))  # nothing repeated, nothing lost
    assert sum(counts.values()) == len(program)
    assert counts.get("ok", 0) >= len(program) // 2, counts
    assert store.meta()["rig"] == rig.text
    ok = [r for r in store.records() if r.status == "ok"]
    for r in ok:
        assert r.reading is not None and 0.003 <= r.reading <= 0.008 and r.raw
    s = store.export_samples(tmp_path / "samples.csv", n_test=2)
    back = load_samples(tmp_path / "samples.csv")
    np.testing.assert_allclose(back.q, s.q, atol=1e-9)
    assert set(back.face) <= {"plate", "angle_b"} and back.split is not None
    # the .rrd holds the expected entities: one reading per ok touch, joints per touch
    from rig.cli import main as dialcal
    from rig.cli import review_rrd

    rows, timelines = review_rrd(tmp_path / "session.rrd")
    assert dialcal(["review", str(tmp_path / "session.rrd")]) == 0
    assert dialcal(["review", str(tmp_path / "nothing.rrd")]) == 2
    n = len(program)
    assert rows["/session/joints/q1_deg"] == n and rows["/session/robot/stylus"] == n
    assert rows["/session/robot/arm"] == n and "touch" in timelines
    assert rows["/session/reading_mm"] == sum(1 for r in store.records()
                                              if r.reading is not None)
    assert rows["/session/touches/ok"] == counts["ok"]
    assert {"/session/gauge/plate", "/session/gauge/angle_b", "/session/gauge/solids"} <= set(rows)


def test_an_unreachable_viewer_does_not_hold_the_session(tmp_path: Path) -> None:
    """--viewer streams beside the file sink; a viewer that never answers costs at most
    the flush timeout plus rerun's 5 s shutdown wait, and the file is complete."""
    import time

    from rig.cli import review_rrd
    from rig.store import TouchRecord

    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    logger = SessionLogger(tmp_path / "s.rrd", nominal, gauge,
                           viewer="rerun+http://127.0.0.1:9/proxy")
    for k in range(3):
        logger(TouchRecord(k, f"t{k:04d}", "plate", np.radians([0, 20, 30, 0, -50, 0]),
                           0.005, "ok", float(k), b"", ()))
    t0 = time.monotonic()
    logger.close(timeout=1.0)
    assert time.monotonic() - t0 < 12.0
    assert logger.warning and "viewer not reached" in logger.warning
    rows, _ = review_rrd(tmp_path / "s.rrd")
    assert rows["/session/robot/stylus"] == 3 and rows["/session/touches/ok"] == 3


def test_review_of_a_truncated_recording_is_one_line(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    """A recording cut short (a run killed while writing it) is one line naming it and
    exit 2: not that line plus the reader's warning about a missing footer and its
    source line."""
    import warnings

    import rerun as rr

    from rig.cli import main as dialcal

    path = tmp_path / "whole.rrd"
    rec = rr.RecordingStream("dialcal_test")
    rec.save(str(path))
    for i in range(50):
        rec.set_time("touch", sequence=i)
        rec.log("p", rr.Points3D(np.random.default_rng(i).random((100, 3))))
    rec.flush()
    rec.disconnect()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    capsys.readouterr()
    with warnings.catch_warnings(record=True) as shown:  # what python would print
        warnings.simplefilter("always")
        assert dialcal(["review", str(cut)]) == 2
    assert [str(w.message) for w in shown] == []
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"dialcal: error: {cut}: not a readable"), err


def test_the_session_files_meta_holds_the_rig_program_software_version_seed_and_devices(
        tmp_path: Path) -> None:
    """README: "The session file holds the rig YAML, the program, the software version,
    the seed and the devices' identities (`meta`)": a 3-touch session of the main job's
    :func:`rig.runner.run` on the twin, seed 5; the version is this package's."""
    import json

    from rich.console import Console

    from calib import __version__
    from rig.program import save_program
    from rig.runner import plan, run

    rig = load_rig(ROOT / "configs" / "rigs" / "twin.yaml")
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    prog = save_program(generate_program(nominal, gauge, 3, seed=3, faces=["plate"]),
                        tmp_path / "p.yaml")
    with open(tmp_path / "log.txt", "w") as log:
        console = Console(file=log)
        p = plan(nominal, gauge, program_path=prog, force=True, console=console)
        run(rig, nominal, gauge, p, tmp_path / "s", seed=5, console=console)
    store = SessionStore(tmp_path / "s" / "session.sqlite")
    try:
        meta = store.meta()
    finally:
        store.close()
    assert meta["software"] == f"dialcal {__version__}", meta.get("software")
    assert meta["rig"] == rig.text and meta["program"] == p.text
    assert json.loads(meta["seed"]) == 5
    backends = json.loads(meta["backends"])
    assert {k: v["backend"] for k, v in backends.items()} == {"indicator": "sim",
                                                              "robot": "sim"}, backends
    assert backends["indicator"]["model"].startswith("twin dial indicator"), backends
