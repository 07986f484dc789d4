"""Acceptance 2 of issue 6: kill -9 the session process at random touches, resume, and
get exactly the samples of an uninterrupted run with the same seed.

The session runs as a real subprocess (``scripts/jog_and_measure.py`` on the twin rig);
the test watches the session file (SQLite WAL: a reader never blocks the writer) and
sends SIGKILL once a random number of touches is committed (the kernel drops the
session's lock with the process, so the resumes are not refused). Timestamps are not
compared: they are when a touch was made, which a crash legitimately changes.
"""

from __future__ import annotations

import csv
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from calib.gauge import load_gauge
from calib.robot import load_robot
from drivers.base import Reading
from rig.program import generate_program, save_program
from tests.conftest import GAUGES, ROBOT, ROOT, twin_of

SCRIPT = ROOT / "scripts" / "jog_and_measure.py"
RIG = ROOT / "configs" / "rigs" / "twin.yaml"


def _start(*args: str) -> subprocess.Popen[bytes]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), COLUMNS="120")
    return subprocess.Popen([sys.executable, str(SCRIPT), "--rig", str(RIG), *args],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)


def _committed(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1.0)
        try:
            return int(con.execute("SELECT COUNT(*) FROM touches").fetchone()[0])
        finally:
            con.close()
    except sqlite3.OperationalError:  # the schema is not there yet
        return 0


def _kill_at(proc: subprocess.Popen[bytes], db: Path, k: int, timeout: float = 120.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        n = _committed(db)
        if n >= k:
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
            return _committed(db)
        if proc.poll() is not None:
            assert proc.stdout is not None  # started with stdout=PIPE
            raise AssertionError(f"session ended before touch {k}: "
                                 f"{proc.stdout.read().decode()[-2000:]}")
        time.sleep(0.02)
    proc.kill()
    raise AssertionError(f"no {k} touches within {timeout} s")


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    for r in rows:
        r.pop("timestamp_s", None)
    return rows


def test_kill_9_and_resume_give_the_uninterrupted_samples(tmp_path: Path) -> None:
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    program = generate_program(nominal, gauge, 14, seed=5, per_face=40)
    prog = save_program(program, tmp_path / "program.yaml")
    n = len(program)
    ref = _start("--program", str(prog), "--force", "--out", str(tmp_path / "ref"))
    out_ref = ref.communicate(timeout=300)[0].decode()
    assert ref.returncode == 0, out_ref[-3000:]

    crash = tmp_path / "crash"
    db = crash / "session.sqlite"
    rng = np.random.default_rng(11)
    k1, k2 = sorted(rng.choice(np.arange(1, n - 1), 2, replace=False))
    p = _start("--program", str(prog), "--force", "--out", str(crash))
    got1 = _kill_at(p, db, int(k1))
    # the killed session's lock file stays behind, its lock does not (issue 10, item 1)
    assert (crash / "session.sqlite.lock").read_text() == str(p.pid)
    p = _start("--resume", str(db), "--force")
    got2 = _kill_at(p, db, int(k2))
    assert got1 >= k1 and got2 >= max(k2, got1)
    p = _start("--resume", str(db), "--force")
    out = p.communicate(timeout=300)[0].decode()
    assert p.returncode == 0, out[-3000:]

    con = sqlite3.connect(db)
    idx = [r[0] for r in con.execute("SELECT program_index FROM touches ORDER BY rowid")]
    con.close()
    assert sorted(idx) == list(range(n))      # every touch exactly once
    a, b = _rows(tmp_path / "ref" / "samples.csv"), _rows(crash / "samples.csv")
    assert len(a) >= n // 2
    assert a == b   # the same touches, joints, readings and split, digit for digit


def test_ctrl_c_stops_the_robot_then_saves(tmp_path: Path) -> None:
    """SIGINT mid-session: exit status 130, the robot halted before the store closes,
    every committed touch kept, and the session resumable to the end."""
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    prog = save_program(generate_program(nominal, gauge, 8, seed=6, per_face=30),
                        tmp_path / "program.yaml")
    db = tmp_path / "s" / "session.sqlite"
    p = _start("--program", str(prog), "--force", "--out", str(tmp_path / "s"))
    deadline = time.monotonic() + 120
    while _committed(db) < 3 and time.monotonic() < deadline:
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    out = p.communicate(timeout=60)[0].decode()
    assert p.returncode == 130, out[-2000:]
    assert "stopped by the operator: robot halted" in out, out[-2000:]
    kept = _committed(db)
    assert kept >= 3
    p = _start("--resume", str(db), "--force")
    out = p.communicate(timeout=300)[0].decode()
    assert p.returncode == 0, out[-2000:]
    assert _committed(db) == 8


def test_session_halts_the_robot_on_keyboard_interrupt(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """In-process: the interrupt lands inside a touch (an indicator read); the robot
    gets a stop before the exception leaves the session, nothing half-made is stored."""
    from rig.config import load_rig
    from rig.devices import rig_devices
    from rig.session import Session
    from rig.store import SessionStore

    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    program = generate_program(nominal, gauge, 4, seed=6, per_face=30)
    rig = load_rig(RIG)
    with rig_devices(rig) as dev:
        calls: list[str] = []
        reads = {"n": 0}
        real_read, real_stop = dev.indicator.read, dev.robot.stop

        def read(timeout: float = 1.0) -> Reading:
            reads["n"] += 1
            if reads["n"] == 30:
                calls.append("interrupt")
                raise KeyboardInterrupt
            return real_read(timeout)

        def stop() -> None:
            calls.append("stop")
            real_stop()

        monkeypatch.setattr(dev.indicator, "read", read)
        monkeypatch.setattr(dev.robot, "stop", stop)
        store = SessionStore(tmp_path / "s.sqlite")
        s = Session(dev.indicator, dev.robot, program, store, speed=rig.limits.speed_max)
        try:
            s.run()
            raise AssertionError("the interrupt did not propagate")
        except KeyboardInterrupt:
            pass
        assert calls == ["interrupt", "stop"] and s.interrupted
        assert not twin_of(dev.robot).moving
        n = len(store.records())
        assert 0 < n < len(program)
