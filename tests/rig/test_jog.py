"""Manual (jog) mode: keys in, the robot moves within its limits, a capture commits a
touch with the same stability check as the automatic session; and the whole program in
a real terminal (tmux send-keys)."""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from calib.gauge import load_gauge
from calib.robot import load_robot
from rig.config import load_rig
from rig.devices import rig_devices
from rig.jog import Jog
from rig.program import generate_program, save_program
from rig.store import SessionStore, TouchRecord
from tests.conftest import GAUGES, ROBOT, ROOT

RIG = ROOT / "configs" / "rigs" / "twin.yaml"


def _program(tmp: Path):  # type: ignore[no-untyped-def]
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    return nominal, gauge, generate_program(nominal, gauge, 3, seed=2, faces=["plate"],
                                            per_face=20)


def test_jog_keys_move_refuse_and_capture(tmp_path: Path) -> None:
    nominal, gauge, program = _program(tmp_path)
    rig = load_rig(RIG)
    with rig_devices(rig) as dev:
        store = SessionStore(tmp_path / "s.sqlite")
        jog = Jog(dev.indicator, dev.robot, nominal, gauge, store, rig.limits.speed_max,
                  program=program.touches)
        jog.start()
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
        assert abs(recs[0].reading - readings[-1]) < 5e-5  # type: ignore[operator]
        assert jog.key("q") == "quit" and jog.done


def test_manual_mode_in_a_real_terminal_captures_a_touch(tmp_path: Path) -> None:
    """The script in tmux, keys by send-keys: go to the planned stand-off, 1 mm steps
    along the tool axis into contact, capture, quit."""
    assert shutil.which("tmux"), "tmux is needed for this test; ./run test installs it"
    _, _, program = _program(tmp_path)
    prog = save_program(program, tmp_path / "p.yaml")
    out = tmp_path / "manual"
    sock = f"dialcal-test-{os.getpid()}"
    cmd = (f"cd {ROOT} && PYTHONPATH={ROOT} {sys.executable} scripts/jog_and_measure.py "
           f"--rig {RIG} --manual --program {prog} --out {out}; sleep 30")
    tmux = ["tmux", "-L", sock]
    subprocess.run([*tmux, "new-session", "-d", "-x", "200", "-y", "50", cmd], check=True)

    def pane() -> str:
        return subprocess.run([*tmux, "capture-pane", "-p", "-S", "-200"], check=True,
                              capture_output=True, text=True).stdout

    def wait_for(text: str, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            screen = pane()
            if text in screen:
                return screen
            time.sleep(0.2)
        raise AssertionError(f"'{text}' not shown; screen:\n{pane()}")

    def keys(*k: str) -> None:
        for key in k:
            subprocess.run([*tmux, "send-keys", key], check=True)
            time.sleep(0.15)

    try:
        wait_for("reading")
        keys("n")
        wait_for("at the stand-off")
        keys("[")
        for _ in range(14):
            keys("+")
        wait_for("jogged tool axis")
        keys("Space")
        screen = wait_for("captured m0000")
        keys("q")
        wait_for("manual session")
    finally:
        subprocess.run([*tmux, "kill-server"], check=False)
    con = sqlite3.connect(out / "session.sqlite")
    rows = con.execute("SELECT status, reading_mm FROM touches").fetchall()
    con.close()
    assert len(rows) == 1, (rows, screen)
    assert rows[0][0] in ("ok", "out of window") and rows[0][1] is not None, screen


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
