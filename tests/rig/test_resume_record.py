"""Issue 10 items 2 and 6: what a resumed session records, in real subprocesses on the twin.

One session (``scripts/jog_and_measure.py``, twin rig) is killed with SIGKILL after a few
committed touches, resumed to the end, then resumed once more (a finished session: the
issue's "0 of 80"). After each resume:

- ``session.rrd``, read back with Rerun's own reader, holds one row per touch of the
  whole program on the ``touch`` timeline, in program order (item 2);
- the stored ``timestamp_s`` never goes backwards in program order, and the cell time the
  run prints covers every run of the session, not only the last process (item 6).
"""

from __future__ import annotations

import re
import sqlite3
from dataclasses import dataclass
from pathlib import Path

import pytest

from calib.gauge import load_gauge
from calib.robot import load_robot
from rig.program import generate_program, save_program
from tests.conftest import GAUGES, ROBOT
from tests.rig.test_crash import _kill_at, _start

N_TOUCHES = 8
KILL_AT = 5
#: entities the session logs once per touch (timeline ``touch`` = program index)
PER_TOUCH = ("/session/robot/stylus", "/session/robot/links", "/session/robot/arm",
             "/session/joints/q1_deg")


@dataclass
class Resumed:
    db: Path
    rrd: Path
    n: int
    killed_ts: list[float]          # stored timestamps when the first run was killed
    ts: list[float]                 # after the resume, in program order
    touch_rows: dict[str, list[int]]  # after the resume: entity -> its 'touch' values
    cell_time: float                # printed by the resume
    again_rows: dict[str, list[int]]  # after resuming the finished session
    again_cell_time: float


def _timestamps(db: Path) -> list[float]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return [float(r[0]) for r in
                con.execute("SELECT timestamp_s FROM touches ORDER BY program_index")]
    finally:
        con.close()


def _touch_rows(rrd: Path) -> dict[str, list[int]]:
    """Per entity path, the ``touch`` values of its rows, in file order."""
    from rerun.chunk import RrdReader

    out: dict[str, list[int]] = {}
    for c in RrdReader(str(rrd)).stream().to_chunks():
        if "touch" in c.timeline_names:
            col = c.to_record_batch().column("touch").to_pylist()
            out.setdefault(str(c.entity_path), []).extend(int(v) for v in col)
    return out


def _cell_time(output: str) -> float:
    m = re.search(r"in (\d+) s of simulated cell time", output)
    assert m, output[-2000:]
    return float(m.group(1))


def _finish(*args: str) -> str:
    p = _start(*args)
    out = p.communicate(timeout=300)[0].decode()
    assert p.returncode == 0, out[-3000:]
    return out


@pytest.fixture(scope="module")
def resumed(tmp_path_factory: pytest.TempPathFactory) -> Resumed:
    tmp = tmp_path_factory.mktemp("resume")
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    prog = save_program(generate_program(nominal, gauge, N_TOUCHES, seed=6, per_face=30),
                        tmp / "program.yaml")
    db, rrd = tmp / "s" / "session.sqlite", tmp / "s" / "session.rrd"
    p = _start("--program", str(prog), "--force", "--out", str(tmp / "s"))
    _kill_at(p, db, KILL_AT)
    killed_ts = _timestamps(db)
    out = _finish("--resume", str(db), "--force")
    ts, rows = _timestamps(db), _touch_rows(rrd)
    again = _finish("--resume", str(db), "--force")
    return Resumed(db, rrd, N_TOUCHES, killed_ts, ts, rows, _cell_time(out),
                   _touch_rows(rrd), _cell_time(again))


def test_a_resumed_recording_holds_every_touch_in_order(resumed: Resumed) -> None:
    assert len(resumed.killed_ts) < resumed.n   # the kill did interrupt the session
    for entity in PER_TOUCH:
        assert resumed.touch_rows.get(entity) == list(range(resumed.n)), entity
    # every touch point, whatever its status, is in the last row of its status entity
    statuses = [e for e in resumed.touch_rows if e.startswith("/session/touches/")]
    assert sum(len(resumed.touch_rows[e]) for e in statuses) == resumed.n


def test_resuming_a_finished_session_keeps_every_touch(
        resumed: Resumed, capsys: pytest.CaptureFixture[str]) -> None:
    for entity in PER_TOUCH:
        assert resumed.again_rows.get(entity) == list(range(resumed.n)), entity
    # and `dialcal review` reads the same file and says so
    from rig.cli import main as dialcal
    from rig.cli import recorded_touches, review_rrd

    rows, timelines = review_rrd(resumed.rrd)
    assert "touch" in timelines
    assert all(rows[e] == resumed.n for e in PER_TOUCH)
    assert recorded_touches(resumed.rrd) == list(range(resumed.n))
    capsys.readouterr()
    assert dialcal(["review", str(resumed.rrd)]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert (f"touches recorded: {resumed.n} (program index 0..{resumed.n - 1}, "
            "in program order; none missing)") in out, out


def test_session_time_is_monotonic_across_resumes(resumed: Resumed) -> None:
    k = len(resumed.killed_ts)
    assert len(resumed.ts) == resumed.n
    assert resumed.ts[:k] == resumed.killed_ts   # the stored touches are untouched
    assert all(b > a for a, b in zip(resumed.ts, resumed.ts[1:], strict=False)), resumed.ts
    assert resumed.ts[k] > resumed.killed_ts[-1]


def test_cell_time_covers_every_run_of_the_session(resumed: Resumed) -> None:
    k = len(resumed.killed_ts)
    # the killed run up to its last stored touch, plus the resumed run's own touches
    # (differences on one process's clock, whatever the stored offset)
    both = resumed.killed_ts[-1] + (resumed.ts[-1] - resumed.ts[k])
    # the printed time is the session clock after the last retract, in whole seconds
    assert both - 0.5 <= resumed.cell_time
    assert resumed.ts[-1] - 0.5 <= resumed.again_cell_time <= resumed.cell_time + 0.5
