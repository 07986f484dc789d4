"""The twin as the value source of the wire-level emulators (hardware-in-the-loop
rehearsal): the REAL serial and CANopen drivers talk to emulators whose indicator value
and joint positions come from a twin running in wall-clock real time.

The emulators run on threads and the wall clock, so this path is NOT bit-for-bit
repeatable (the in-process ``driver: sim`` path is); it exercises the wire protocols,
latencies and timeouts with physically honest values.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from calib.kinematics import FloatArray
from sim.twin import Twin


class TwinBridge:
    """Steps a twin in real time and serves the emulators' hooks.

    Args:
        twin: the twin.
        counts_per_rev: the encoder resolution the CANopen link is configured with.
        accel: joint acceleration limits (rad/s^2) for the twin's trajectories.
        period: wall seconds between twin steps.
    """

    def __init__(self, twin: Twin, counts_per_rev: list[float], accel: FloatArray,
                 period: float = 0.005) -> None:
        self.twin = twin
        self.cpr = np.asarray(counts_per_rev, dtype=float)
        self.accel = np.asarray(accel, dtype=float)
        self.period = period
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> TwinBridge:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, daemon=True, name="twin-bridge")
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            with self.lock:
                self.twin.step(max(now - last, self.twin.dt))
            last = now
            self._stop.wait(self.period)

    # ---- indicator emulator
    def indicator_source(self) -> float:
        """The displayed value now (m)."""
        with self.lock:
            value, _ = self.twin.indicator_value(window=20)
        return float(value)

    # ---- controller emulator
    def positions(self, _model_positions: list[float]) -> list[float]:
        """Encoder counts of the twin's motors."""
        with self.lock:
            q, _ = self.twin.joint_state()
        return list(q * self.cpr / (2 * np.pi))

    def on_move(self, targets: list[float], velocities: list[float]) -> None:
        with self.lock:
            q = np.asarray(targets) * 2 * np.pi / self.cpr
            v = np.maximum(np.asarray(velocities) * 2 * np.pi / self.cpr, 1e-6)
            self.twin.command(q, v, self.accel)

    def faulted(self) -> bool:
        """A protective stop (collision, plunger over-travel) since the last command."""
        with self.lock:
            return bool(self.twin.flags & {"collision", "saturated"})

    def on_halt(self) -> None:
        with self.lock:
            self.twin.halt()
