"""Hostile test, sessions: how a recorded session could be lost or a wrong one kept.

In-process (``scripts/jog_and_measure.py``'s ``main`` on the twin, a one- or two-touch
program), each case once:

- a session file that cannot be made (the disk full while it is created) is one line
  saying so, not "not a dialcal session file", and leaves nothing behind that would
  block the next run;
- a recording that could not be written is not reported as "the .rrd file is complete";
- a file the disk cannot take at the end (the twin's truth, the samples) is one line
  naming the file and the kept session, not a traceback;
- a session file another program holds a write lock on (an SQLite browser) is refused
  before any device opens, not after the robot made a touch it then cannot save;
- an empty or foreign SQLite file given to ``--resume`` is named as not a session file,
  and is not written to.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.rig.test_bad_config import _no_devices, jam
from tests.rig.test_session_options import ONE_TOUCH, RIG

TWO_TOUCHES = {"touches": [ONE_TOUCH["touches"][0],
                           {**ONE_TOUCH["touches"][0], "at_mm": [-60, 30]}]}


def _main(*argv: str) -> int:
    return int(jam.main(["--rig", str(RIG), *argv]))


def _program(tmp_path: Path, data: dict[str, Any] = ONE_TOUCH) -> Path:
    path = tmp_path / "program.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_a_session_file_the_disk_cannot_take_is_one_line_and_leaves_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    import rig.store

    def full(*_a: Any, **_k: Any) -> None:
        raise sqlite3.OperationalError("database or disk is full")

    out = tmp_path / "o"
    argv = ["--program", str(_program(tmp_path)), "--force", "--out", str(out)]
    with monkeypatch.context() as m:
        m.setattr(rig.store.SessionStore, "_put", full)
        assert _main(*argv) == 2
    line = _one_line(capsys.readouterr().err)
    assert "disk is full" in line and "not a dialcal session file" not in line, line
    assert str(out / "session.sqlite") in line
    # nothing was recorded: the next run into the folder is not refused
    assert not out.exists() or not any(out.iterdir()), sorted(out.iterdir())
    assert _main(*argv) == 0


def test_a_recording_that_could_not_be_written_is_not_called_complete(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from calib.gauge import load_gauge
    from calib.robot import load_robot
    from rig.rerun_session import SessionLogger
    from tests.conftest import GAUGES, ROBOT

    log = SessionLogger(tmp_path / "session.rrd", load_robot(ROBOT),
                        load_gauge(GAUGES / "plate_block_angles.yaml"))

    def broken(**_k: Any) -> None:
        raise RuntimeError("File-writer thread shut down prematurely")

    monkeypatch.setattr(log.rec, "flush", broken)
    log.close()
    assert log.warning is not None
    assert "viewer" not in log.warning and "is complete" not in log.warning, log.warning
    assert "session.rrd" in log.warning and "--resume" in log.warning, log.warning


def test_a_full_disk_at_the_end_is_one_line_naming_the_kept_session(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    import rig.store

    def full(*_a: Any, **_k: Any) -> None:
        raise OSError(28, "No space left on device", "samples.csv")

    out = tmp_path / "o"
    with monkeypatch.context() as m:
        m.setattr(rig.store, "save_samples", full)
        rc = _main("--program", str(_program(tmp_path)), "--force", "--out", str(out))
    line = _one_line(capsys.readouterr().err)
    assert rc == 2, line
    assert "No space left on device" in line and "samples.csv" in line, line
    assert "--resume" in line and str(out / "session.sqlite") in line, line
    con = sqlite3.connect(out / "session.sqlite")
    assert con.execute("SELECT COUNT(*) FROM touches").fetchone()[0] == 1
    con.close()


def test_a_session_file_another_program_writes_is_refused_before_any_device(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "o"
    assert _main("--program", str(_program(tmp_path, TWO_TOUCHES)), "--force",
                 "--out", str(out)) == 0
    db = out / "session.sqlite"
    con = sqlite3.connect(db, isolation_level=None)
    con.execute("DELETE FROM touches WHERE program_index = 1")   # an unfinished session
    con.execute("BEGIN IMMEDIATE")   # e.g. an SQLite browser with unsaved changes
    capsys.readouterr()
    opened = _no_devices(monkeypatch)
    try:
        rc = _main("--resume", str(db), "--force")
    finally:
        con.execute("ROLLBACK")
        con.close()
    line = _one_line(capsys.readouterr().err)
    assert rc == 2 and not opened, line
    assert str(db) in line and "locked" in line, line


@pytest.mark.parametrize("content", ["empty", "foreign"])
def test_resuming_an_empty_or_foreign_sqlite_file_names_it_and_leaves_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch, content: str) -> None:
    db = tmp_path / "s" / "session.sqlite"
    db.parent.mkdir()
    db.touch()
    if content == "foreign":
        con = sqlite3.connect(db)
        con.execute("CREATE TABLE parts (id INTEGER)")
        con.commit()
        con.close()
    before = db.read_bytes()
    opened = _no_devices(monkeypatch)
    assert _main("--resume", str(db), "--force") == 2
    line = _one_line(capsys.readouterr().err)
    assert not opened and str(db) in line and "not a dialcal session file" in line, line
    assert db.read_bytes() == before
    assert sorted(p.name for p in db.parent.iterdir()) == ["session.sqlite"]


def test_hints_print_a_path_with_brackets_as_it_is(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """rich read ``[old]`` in ``--out 'run[old] x'`` as markup and dropped it: the store
    line, the stop message's resume command and the closing hints named another folder."""
    import shlex

    import rig.runner

    out = tmp_path / "run[old] x"
    db = shlex.quote(str(out / "session.sqlite"))
    program = str(_program(tmp_path, TWO_TOUCHES))
    real_run = rig.runner.Session.run

    def one_then_ctrl_c(self: Any) -> Any:
        self.program = self.program[:1]
        real_run(self)
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(rig.runner.Session, "run", one_then_ctrl_c)
        assert _main("--program", program, "--force", "--out", str(out)) == 130
    printed = " ".join(capsys.readouterr().out.split())
    assert f"store {out / 'session.sqlite'}" in printed, printed
    assert f"--resume {db}" in printed and "stopped by the operator" in printed, printed
    assert _main("--resume", str(out / "session.sqlite"), "--force") == 0
    printed = " ".join(capsys.readouterr().out.split())
    assert f"--samples {shlex.quote(str(out / 'samples.csv'))}" in printed, printed
    assert f"review {shlex.quote(str(out / 'session.rrd'))}" in printed, printed


def test_an_out_that_is_a_dangling_symlink_is_named_as_such(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Before: 'cannot write the session folder here (File exists)', of a path that
    does not exist."""
    out = tmp_path / "link"
    out.symlink_to(tmp_path / "gone" / "s")
    opened = _no_devices(monkeypatch)
    assert _main("--program", str(_program(tmp_path)), "--force", "--out", str(out)) == 2
    line = _one_line(capsys.readouterr().err)
    assert not opened and "symbolic link" in line and str(tmp_path / "gone" / "s") in line
    assert "File exists" not in line, line


def test_a_resume_with_another_out_is_refused_not_ignored(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Before: ``--resume S --out D`` ran, wrote samples.csv next to S and nothing in D."""
    db = tmp_path / "s" / "session.sqlite"
    db.parent.mkdir()
    db.touch()
    opened = _no_devices(monkeypatch)
    assert _main("--resume", str(db), "--force", "--out", str(tmp_path / "d")) == 2
    line = _one_line(capsys.readouterr().err)
    assert not opened and "--out" in line and str(db.parent) in line, line
    assert not (tmp_path / "d").exists()


def test_a_session_stopped_by_an_error_names_what_is_kept_and_how_to_resume(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The disk filling after one touch: before, one line 'the touch was not saved
    (database or disk is full)', with neither the touches kept nor how to continue."""
    import shlex

    import rig.store

    out = tmp_path / "o"
    real_add = rig.store.SessionStore.add

    def full_after_one(self: Any, rec: Any) -> None:
        if rec.program_index >= 1:
            raise sqlite3.OperationalError("database or disk is full")
        real_add(self, rec)

    program = str(_program(tmp_path, TWO_TOUCHES))
    with monkeypatch.context() as m:
        m.setattr(rig.store.SessionStore, "add", full_after_one)
        assert _main("--program", program, "--force", "--out", str(out)) == 2
    line = _one_line(capsys.readouterr().err)
    db = out / "session.sqlite"
    assert "disk is full" in line and "1 touches saved" in line, line
    assert f"--resume {shlex.quote(str(db))} --force" in line, line
    assert _main("--resume", str(db), "--force") == 0
    con = sqlite3.connect(db)
    assert [r[0] for r in con.execute("SELECT program_index FROM touches")] == [0, 1]
    con.close()


def test_an_emulated_session_prints_no_host_uptime_as_simulated_cell_time(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Behind the emulators the drivers' clock is the host's monotonic clock: a 4-touch
    session printed 'in 5057 s of simulated cell time' (the machine's uptime)."""
    import re
    import time

    rig = RIG.with_name("twin_emulated.yaml")
    out = tmp_path / "o"
    assert int(jam.main(["--rig", str(rig), "--program", str(_program(tmp_path)),
                         "--force", "--out", str(out)])) == 0
    printed = " ".join(capsys.readouterr().out.split())
    m = re.search(r"in (\d+) s of simulated cell time", printed)
    assert m is None, (m.group(0), time.monotonic())


def test_overwrite_moves_the_old_calibration_aside_with_its_session(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The closing hint calibrates into the session folder (``--out <session folder>``);
    before, ``--overwrite`` moved the session's files aside but left that calibration's
    robot_calibrated.yaml and report.json beside the new session's samples, and a fresh
    run into a folder holding only a calibration went ahead."""
    out = tmp_path / "o"
    out.mkdir()
    for name in ("robot_calibrated.yaml", "report.json"):
        (out / name).write_text(f"of the earlier session: {name}\n")
    argv = ["--program", str(_program(tmp_path)), "--force", "--out", str(out)]
    assert _main(*argv) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--overwrite" in line and "--resume" not in line, line   # nothing to resume
    assert _main(*argv, "--overwrite") == 0
    assert not (out / "robot_calibrated.yaml").exists()
    assert not (out / "report.json").exists()
    aside = sorted(p.name for p in out.glob("robot_calibrated.*.yaml"))
    assert len(aside) == 1, sorted(p.name for p in out.iterdir())
    assert (out / aside[0]).read_text() == "of the earlier session: robot_calibrated.yaml\n"


def _unfinished_session(tmp_path: Path, *drop_meta: str) -> Path:
    """A two-touch session recorded into tmp_path/o, its second touch deleted again (as
    an interrupted run leaves it), and the meta keys ``drop_meta`` removed: the file."""
    out = tmp_path / "o"
    assert _main("--program", str(_program(tmp_path, TWO_TOUCHES)), "--force",
                 "--out", str(out)) == 0
    db = out / "session.sqlite"
    con = sqlite3.connect(db)
    con.execute("DELETE FROM touches WHERE program_index = 1")
    con.executemany("DELETE FROM meta WHERE key = ?", [(k,) for k in drop_meta])
    con.commit()
    con.close()
    return db


def test_a_stored_program_that_no_longer_loads_names_the_session_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A resume with another gauge file (one without the program's face): before, the
    line said 'the session file: touches[0]: ...', naming no file."""
    from tests.conftest import GAUGES

    # as a file recorded before the nominal models were stored (else their comparison
    # refuses the resume first)
    db = _unfinished_session(tmp_path, "robot", "gauge")
    capsys.readouterr()
    opened = _no_devices(monkeypatch)
    assert _main("--resume", str(db), "--force", "--gauge",
                 str(GAUGES / "single_face.yaml")) == 2
    line = _one_line(capsys.readouterr().err)
    assert not opened and f"{db}" in line and "plate" in line, line


def test_resume_with_another_nominal_robot_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A program's touch targets are solved by IK on the nominal robot: before, a resume
    with ``--robot`` a file with a 15 mm longer tool silently ran its remaining touch at
    other joint angles (a 'no contact' where the uninterrupted session had 'ok')."""
    robot = RIG.parents[1] / "robots" / "hsr_jr680_compliant.yaml"   # the rig's nominal
    db = _unfinished_session(tmp_path)
    longer = tmp_path / "robot.yaml"
    longer.write_text(robot.read_text().replace("length_mm: 120.0", "length_mm: 135.0"))
    capsys.readouterr()
    opened = _no_devices(monkeypatch)
    assert _main("--resume", str(db), "--force", "--robot", str(longer)) == 2
    line = _one_line(capsys.readouterr().err)
    assert not opened and str(db) in line and "robot: tool.length_mm differs" in line, line
    # the same model by another path (and comments aside) resumes
    same = tmp_path / "same.yaml"
    same.write_text("# a copy\n" + robot.read_text())
    monkeypatch.undo()
    assert _main("--resume", str(db), "--force", "--robot", str(same)) == 0


def test_a_session_without_a_good_touch_says_no_samples_were_written(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Before: only 'session: {"unstable": 1}' and no word that samples.csv was not
    written (the next step, calibrate, then failed on a missing file)."""
    import dataclasses

    import rig.store

    real_add = rig.store.SessionStore.add

    def unstable(self: Any, rec: Any) -> None:
        real_add(self, dataclasses.replace(rec, status="unstable"))

    monkeypatch.setattr(rig.store.SessionStore, "add", unstable)
    out = tmp_path / "o"
    assert _main("--program", str(_program(tmp_path)), "--force", "--out", str(out)) == 0
    line = _one_line(capsys.readouterr().err)
    assert "no good touch" in line and "no samples.csv" in line, line
    assert str(out / "session.sqlite") in line and not (out / "samples.csv").exists()


def test_an_automatic_resume_of_a_manual_session_says_to_add_manual(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A --manual session stores no program; before, resuming it without --manual said
    'the stored program is empty (expected touches: ...)', as if the file were broken."""
    import numpy as np

    from rig.config import load_rig
    from rig.store import SessionStore, TouchRecord

    db = tmp_path / "m" / "session.sqlite"
    db.parent.mkdir()
    store = SessionStore(db, meta={"software": "dialcal", "rig": load_rig(RIG).text,
                                   "mode": "manual", "program": "", "backends": {}})
    store.add(TouchRecord(100_000, "m0000", "plate", np.radians([0, 20, 30, 0, -50, 0]),
                          0.005, "ok", 1.0))
    store.close()
    opened = _no_devices(monkeypatch)
    assert _main("--resume", str(db), "--force") == 2
    line = _one_line(capsys.readouterr().err)
    assert not opened and str(db) in line and "--manual" in line, line
