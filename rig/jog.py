"""Manual (jog) mode: the operator moves the robot from the keyboard, watches the live
reading and joint state, and captures touches; the same limits and stability checks as
the automatic session apply.

Keys (a plain terminal; no mouse, no curses)::

    1-6     jog joint 1-6                 x y z   jog the flange along base x, y, z
    t       jog along the tool axis (+ = towards the face)
    + / -   one step in the chosen axis   [ / ]   step smaller / larger
    f       next face (what a capture is recorded against)
    n       go to the stand-off of the next planned touch (with a program)
    space   capture: wait for the robot stationary and k stable readings, commit
    q       quit (the store is closed; every capture is already committed)

Steps: 0.01, 0.1, 1, 10 (mm for x/y/z/t, degrees for joints). A jog the limits refuse
is reported and nothing moves. Cartesian jogs solve IK on the nominal model.

:class:`Jog` is the logic (keys in, messages out) and is tested directly;
:func:`run_terminal` puts it on a TTY in cbreak mode and redraws a status line.
"""

from __future__ import annotations

import codecs
import os
import select
import sys
import termios
import tty
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TextIO

import numpy as np

from calib.gauge import Gauge
from calib.ik import solve_ik
from calib.kinematics import flange
from calib.poses import standoff
from calib.robot import PRELOAD_WINDOW, Robot
from drivers.base import Indicator, RobotLink
from drivers.errors import DeviceError, SafetyError
from rig.program import TouchTarget
from rig.safety import Workspace
from rig.session import settle
from rig.store import SessionStore, TouchRecord

STEPS = (0.01, 0.1, 1.0, 10.0)
AXES = ("1", "2", "3", "4", "5", "6", "x", "y", "z", "t")
MANUAL_INDEX0 = 100_000  # program indices of manual captures start here


@dataclass
class Jog:
    """Keyboard jog logic on a robot link and an indicator, capturing into a store."""

    indicator: Indicator
    robot: RobotLink
    nominal: Robot
    gauge: Gauge
    store: SessionStore
    speed: np.ndarray
    program: list[TouchTarget] = field(default_factory=list)
    jog_speed: float = 0.05
    stable_k: int = 3
    stable_tol: float = 2e-6
    settle_timeout: float = 3.0
    window: tuple[float, float] = PRELOAD_WINDOW
    on_capture: Callable[[TouchRecord], None] | None = None
    workspace: Workspace | None = None
    axis: str = "t"
    step_index: int = 2
    face_index: int = 0
    next_target: int = 0
    message: str = "ready"
    done: bool = False
    #: session time = robot clock + this, s: continues a resumed store's clock
    time_offset: float = 0.0

    def start(self) -> None:
        self.indicator.open()
        self.robot.activate()
        last = self.store.last_timestamp()
        if last is not None:
            self.time_offset = last - self.robot.clock()

    @property
    def step(self) -> float:
        return STEPS[self.step_index]

    @property
    def face(self) -> str:
        return self.gauge.ids[self.face_index]

    def status(self) -> str:
        """One status line: axis, step, face, reading, joints."""
        try:
            r = self.indicator.read()
            reading = f"{r.value * 1e3:+8.4f} mm"
        except DeviceError as err:
            reading = f"({type(err).__name__})"
        q = self.robot.joint_state().q
        unit = "deg" if self.axis.isdigit() else "mm"
        joints = " ".join(f"{v:8.3f}" for v in np.degrees(q))
        return (f"axis {self.axis} step {self.step:g} {unit} | face {self.face} | "
                f"reading {reading} | q_deg [{joints}] | {self.message}")

    # ------------------------------------------------------------------ keys
    def key(self, k: str) -> str:
        """Handle one key; returns (and keeps) a message for the operator."""
        if k in AXES:
            self.axis = k
            self.message = f"axis {k}"
        elif k in "+=-":
            self.message = self._jog(1.0 if k in "+=" else -1.0)
        elif k == "[":
            self.step_index = max(0, self.step_index - 1)
            self.message = f"step {self.step:g}"
        elif k == "]":
            self.step_index = min(len(STEPS) - 1, self.step_index + 1)
            self.message = f"step {self.step:g}"
        elif k == "f":
            self.face_index = (self.face_index + 1) % len(self.gauge.ids)
            self.message = f"face {self.face}"
        elif k == "n":
            self.message = self._goto_next()
        elif k in (" ", "\r", "\n"):
            self.message = self._capture()
        elif k == "q":
            self.done = True
            self.message = "quit"
        else:
            self.message = f"unknown key {k!r} (1-6 x y z t, + -, [ ], f, n, space, q)"
        return self.message

    def _move(self, q: np.ndarray, speed: float | np.ndarray) -> str | None:
        try:
            if self.workspace is not None:
                self.workspace.check(self.nominal, self.robot.joint_state().q, q, "jog")
            res = self.robot.move_to(q, speed, timeout=60.0)
        except SafetyError as err:
            return f"refused: {err}"
        if not res.reached:
            return f"move {res.outcome}: {res.message}"
        return None

    def _jog(self, sign: float) -> str:
        q = self.robot.joint_state().q
        if self.axis.isdigit():
            target = q.copy()
            target[int(self.axis) - 1] += sign * np.radians(self.step)
            what = f"joint {self.axis} {sign * self.step:+g} deg"
        elif self.axis == "t":
            target = standoff(self.nominal, q, -sign * self.step / 1e3)[0]
            what = f"tool axis {sign * self.step:+g} mm"
        else:
            t = flange(self.nominal.kin_vector(), q[None]).copy()
            t[0, "xyz".index(self.axis), 3] += sign * self.step / 1e3
            sol, ok = solve_ik(self.nominal.kin_vector(), t, q[None])
            if not ok[0]:
                return f"refused: no IK solution for {self.axis} {sign * self.step:+g} mm"
            target = sol[0]
            what = f"{self.axis} {sign * self.step:+g} mm"
        err = self._move(target, self.jog_speed)
        return err or f"jogged {what}"

    def _goto_next(self) -> str:
        if self.next_target >= len(self.program):
            return "no more planned touches"
        t = self.program[self.next_target]
        for q in (*t.via, t.q_lift, t.q_standoff):
            err = self._move(q, self.speed)
            if err:
                return err
        self.next_target += 1
        self.face_index = self.gauge.ids.index(t.face)
        self.axis = "t"
        return f"at the stand-off of planned touch {t.index} ({t.face}); jog t + to touch"

    def _capture(self) -> str:
        status, value, raw = settle(self.indicator, self.robot, k=self.stable_k,
                                    tol=self.stable_tol, timeout=self.settle_timeout,
                                    window=self.window)
        st = self.robot.joint_state()
        index = MANUAL_INDEX0 + len([i for i in self.store.done() if i >= MANUAL_INDEX0])
        rec = TouchRecord(program_index=index, sample_id=f"m{index - MANUAL_INDEX0:04d}",
                          face=self.face, q=st.q, reading=value, status=status,
                          timestamp=st.time + self.time_offset, raw=raw,
                          flags=("manual",))
        self.store.add(rec)
        if self.on_capture is not None:
            self.on_capture(rec)
        shown = "no stable reading" if value is None else f"{value * 1e3:.4f} mm"
        return f"captured {rec.sample_id} on {self.face}: {status} ({shown})"


def run_terminal(jog: Jog, stdin: TextIO | None = None, stdout: TextIO | None = None,
                 refresh: float = 0.5) -> None:
    """Drive ``jog`` from a TTY: cbreak mode, one key at a time, a status line redrawn
    after each key and every ``refresh`` s. Ctrl-C stops the robot and returns.

    Keys are read from the file descriptor that ``select`` watches, every byte that has
    arrived at once: a read through ``stdin``'s buffer would hold keys typed together
    (a fast typist, key repeat) until the next key press, then run them late."""
    stdin = stdin or sys.stdin
    stdout = stdout or sys.stdout
    fd = stdin.fileno()
    old = termios.tcgetattr(fd) if stdin.isatty() else None
    decoder = codecs.getincrementaldecoder(stdin.encoding or "utf-8")(errors="replace")
    print(__doc__.split("Keys")[1].split("Steps:")[0].strip(": \n"), file=stdout)
    try:
        if old is not None:
            tty.setcbreak(fd)
        jog.start()
        while not jog.done:
            stdout.write("\r\x1b[2K" + jog.status())
            stdout.flush()
            ready, _, _ = select.select([fd], [], [], refresh)
            if not ready:
                continue
            data = os.read(fd, 1024)
            if not data:
                break
            for k in decoder.decode(data):
                stdout.write("\r\x1b[2K" + jog.key(k) + "\n")
                stdout.flush()
                if jog.done:
                    break
    except KeyboardInterrupt:
        jog.robot.stop()
        stdout.write("\ninterrupted: robot stopped\n")
    finally:
        if old is not None:
            termios.tcsetattr(fd, termios.TCSADRAIN, old)
        stdout.write("\n")
        stdout.flush()
