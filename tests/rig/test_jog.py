"""Manual (jog) mode: keys in, the robot moves within its limits, a capture commits a
touch with the same stability check as the automatic session; and the whole program in
a pseudo-terminal (pexpect)."""

from __future__ import annotations

import json
import os
import re
import sqlite3
import sys
import termios
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pexpect

from calib import __version__
from calib.gauge import Gauge, load_gauge
from calib.kinematics import flange
from calib.robot import Robot, load_robot
from rig.config import load_rig
from rig.devices import rig_devices
from rig.jog import Jog
from rig.program import Program, generate_program, save_program
from rig.store import SessionStore, TouchRecord
from tests.conftest import GAUGES, ROBOT, ROOT

RIG = ROOT / "configs" / "rigs" / "twin.yaml"


def _program(tmp: Path) -> tuple[Robot, Gauge, Program]:
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    return nominal, gauge, generate_program(nominal, gauge, 3, seed=2, faces=["plate"],
                                            per_face=20)


@contextmanager
def _started_jog(tmp_path: Path) -> Iterator[tuple[Jog, Any, SessionStore]]:
    """A started jog on the twin rig's devices, with the planned program and a fresh
    store: (jog, devices, store); the nominal robot and gauge are the jog's own."""
    nominal, gauge, program = _program(tmp_path)
    rig = load_rig(RIG)
    with rig_devices(rig) as dev:
        store = SessionStore(tmp_path / "s.sqlite")
        jog = Jog(dev.indicator, dev.robot, nominal, gauge, store, rig.limits.speed_max,
                  program=program.touches)
        jog.start()
        yield jog, dev, store


def test_jog_keys_move_refuse_and_capture(tmp_path: Path) -> None:
    with _started_jog(tmp_path) as (jog, dev, store):
        q0 = dev.robot.joint_state().q
        assert "joint 2 +10 deg" in (jog.key("2"), jog.key("]"), jog.key("+"))[-1]
        np.testing.assert_allclose(dev.robot.joint_state().q - q0,
                                   [0, np.radians(10), 0, 0, 0, 0], atol=1e-6)
        # joint 5 limit is +-125 deg: 13 steps of 10 deg must be refused before motion
        jog.key("5")
        msgs = [jog.key("+") for _ in range(13)]
        assert msgs[-1].startswith("refused") and "limit" in msgs[-1], msgs[-1]
        assert np.degrees(dev.robot.joint_state().q[4]) <= 125.0
        assert jog.key("n").startswith("at the stand-off")
        assert jog.face == "plate" and jog.axis == "t"
        jog.key("[")                         # 1 mm steps along the tool axis
        readings = []
        for _ in range(16):
            jog.key("+")
            readings.append(dev.indicator.read().value)
            if readings[-1] > 0.004:
                break
        assert readings[-1] > 0.003, readings    # in contact, inside the window
        msg = jog.key(" ")
        assert msg.startswith("captured m0000 on plate: ok"), msg
        assert "reading" in jog.status() and "q_deg" in jog.status()
        recs = store.records()
        assert len(recs) == 1 and recs[0].status == "ok" and recs[0].flags == ("manual",)
        assert recs[0].reading is not None and abs(recs[0].reading - readings[-1]) < 5e-5
        assert jog.key("q") == "quit" and jog.done


def test_jog_step_sizes_run_from_0_01_to_10_and_f_picks_the_face(tmp_path: Path) -> None:
    """README: "`[`/`]` step size (0.01-10 mm or deg), `f` face". `[` pressed past the
    bottom stays at 0.01 and a step then moves joint 1 by 0.01 deg and the flange 0.01 mm
    along the tool axis; `]` past the top stays at 10 and a step moves the flange 10 mm
    along base x. `f` goes through the gauge's faces in order and back to the first,
    and a capture is recorded against the face it chose."""
    with _started_jog(tmp_path) as (jog, dev, store):

        def q() -> np.ndarray:
            return dev.robot.joint_state().q

        def xyz() -> np.ndarray:
            return flange(jog.nominal.kin_vector(), q()[None])[0, :3, 3] * 1e3   # mm

        assert [jog.key("[") for _ in range(4)][-2:] == ["step 0.01", "step 0.01"]
        q0 = q()
        assert jog.key("1") == "axis 1" and jog.key("+") == "jogged joint 1 +0.01 deg"
        np.testing.assert_allclose(np.degrees(q() - q0), [0.01, 0, 0, 0, 0, 0], atol=1e-3)
        p0 = xyz()
        tool = flange(jog.nominal.kin_vector(), q()[None])[0, :3, 2]
        assert jog.key("t") == "axis t" and jog.key("+") == "jogged tool axis +0.01 mm"
        moved = xyz() - p0
        assert abs(float(moved @ tool) - 0.01) < 0.003, moved   # towards the face
        assert np.linalg.norm(moved - (moved @ tool) * tool) < 0.003, moved
        assert [jog.key("]") for _ in range(5)][-2:] == ["step 10", "step 10"]
        p0 = xyz()
        assert jog.key("x") == "axis x" and jog.key("+") == "jogged x +10 mm"
        np.testing.assert_allclose(xyz() - p0, [10, 0, 0], atol=0.003)

        assert jog.face == jog.gauge.ids[0] and len(jog.gauge.ids) > 2
        seen = [jog.key("f") for _ in range(len(jog.gauge.ids))]
        assert seen == [f"face {f}" for f in (*jog.gauge.ids[1:], jog.gauge.ids[0])], seen
        jog.key("f")
        jog.key("f")
        assert jog.face == jog.gauge.ids[2]
        assert jog.key(" ").startswith(f"captured m0000 on {jog.gauge.ids[2]}: ")
        assert [r.face for r in store.records()] == [jog.gauge.ids[2]]


def _expect(child: pexpect.spawn, pattern: str) -> re.Match[str]:
    """Wait (the child's timeout) for ``pattern`` in the child's output; its match."""
    child.expect(pattern)
    assert isinstance(child.match, re.Match), child.match
    return child.match


def test_manual_mode_in_a_pseudo_terminal_captures_a_touch(tmp_path: Path) -> None:
    """The script on a pseudo-terminal (pexpect; nothing outside the venv): the terminal
    is in cbreak mode (a key acts without Enter, no echo), keys typed in one burst act at
    once and in order (none waits for the next key press): go to the planned stand-off,
    seventeen 1 mm steps along the tool axis into the preload window, capture, quit; the
    terminal's mode is restored and one good touch is in the store."""
    _, _, program = _program(tmp_path)
    prog = save_program(program, tmp_path / "p.yaml")
    out = tmp_path / "manual"
    script = [sys.executable, "scripts/jog_and_measure.py", "--rig", str(RIG), "--manual",
              "--program", str(prog), "--out", str(out)]
    # then stty -a on the same terminal: the modes the script leaves behind
    shell = '"$@"; status=$?; stty -a; exit $status'
    child = pexpect.spawn("/bin/sh", ["-c", shell, "sh", *script], cwd=str(ROOT),
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, encoding="utf-8",
                          timeout=30, dimensions=(50, 200))
    try:
        child.expect_exact("| reading ")          # the status line: jog mode is up
        # the pty's modes (Linux: the master's termios calls act on the slave)
        lflag = termios.tcgetattr(child.child_fd)[3]
        assert not lflag & termios.ICANON and not lflag & termios.ECHO, "not in cbreak mode"
        child.send("n")
        child.expect_exact("at the stand-off of planned touch 0 (plate)")
        # from the 10 mm stand-off, 17 mm in: about 5 mm of preload on this twin (measured
        # 2.05 mm after 14), inside the 3-8 mm window; in one write, as key repeat sends them
        child.send("+" * 17)
        for _ in range(17):                       # each key's own message line, in order
            child.expect_exact("\x1b[2Kjogged tool axis +1 mm\r")
        child.send(" ")
        message = _expect(child, r"captured m0000 on plate: ([^\r]*)\r").group(1)
        captured = re.fullmatch(r"ok \(([-+0-9.]+) mm\)", message)
        assert captured is not None, message
        shown = float(captured.group(1))
        child.send("q")
        child.expect_exact("manual session: {'ok': 1}")
        modes = _expect(child, r"(-?)icanon (?:\S+ )*?(-?)echo ")  # stty -a, after it
        assert modes.groups() == ("", ""), modes.group(0)
        child.expect(pexpect.EOF)
    finally:
        child.close(force=True)
    assert child.exitstatus == 0, child.before
    assert 3.0 <= shown <= 8.0, shown                        # the preload window, mm
    con = sqlite3.connect(out / "session.sqlite")
    rows = con.execute("SELECT status, reading_mm, flags FROM touches").fetchall()
    meta = dict(con.execute("SELECT key, value FROM meta").fetchall())
    con.close()
    # a manual session file holds the software version too (README: the session file)
    assert meta["software"] == f"dialcal {__version__}" and meta["mode"] == "manual", meta
    assert meta["rig"] == RIG.read_text() and meta["program"] == prog.read_text()
    # and who the devices said they were, as a program run records them
    backends = json.loads(meta["backends"])
    assert {k: v["backend"] for k, v in backends.items()} == {"indicator": "sim",
                                                              "robot": "sim"}, backends
    assert backends["robot"]["model"] == "twin robot controller"
    assert len(rows) == 1 and rows[0][0] == "ok" and rows[0][2] == '["manual"]', rows
    assert abs(rows[0][1] - shown) < 5e-5, (rows, shown)   # what the operator was shown


def test_a_manual_capture_after_a_resume_continues_the_session_clock(tmp_path: Path) -> None:
    """A manual resume on a store whose last touch was at 1000 s: the new capture's time
    is later (a new process restarts the twin's clock at 0, which ran time backwards)."""
    nominal, gauge, program = _program(tmp_path)
    rig = load_rig(RIG)
    store = SessionStore(tmp_path / "s.sqlite")
    store.add(TouchRecord(program_index=0, sample_id="t0000", face="plate", q=np.zeros(6),
                          reading=0.005, status="ok", timestamp=1000.0))
    with rig_devices(rig) as dev:
        jog = Jog(dev.indicator, dev.robot, nominal, gauge, store, rig.limits.speed_max,
                  program=program.touches)
        jog.start()
        assert jog.key("n").startswith("at the stand-off")
        jog.key(" ")
    stamps = [r.timestamp for r in store.records()]
    assert len(stamps) == 2 and stamps[1] > 1000.0, stamps
