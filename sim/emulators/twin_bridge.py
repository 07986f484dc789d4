"""The twin as the value source of the wire-level emulators (hardware-in-the-loop
rehearsal): the REAL serial and CANopen drivers talk to emulators whose indicator value
and joint positions come from a twin.

Two ways to run the twin behind them:

- :class:`LockstepBridge` (default): the twin advances only when the rig asks something
  of it, exactly as in-process: a move the CANopen emulator receives is simulated to its
  end on a worker thread with the in-process backend's own loop
  (:func:`sim.backends.settle_move`), and the encoders the emulator publishes jump from
  the start to the end of the move once it is done; an indicator request simulates one
  reading (:func:`sim.backends.twin_reading`). A session through the drivers and one
  in-process then give the same samples, bit for bit, for one seed (the wall-clock
  side — latencies, timeouts, heartbeats — is still exercised for real).
- :class:`TwinBridge` (``bridge: realtime``): the twin steps in wall-clock real time on a
  thread; physically honest timing, not repeatable.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

import numpy as np

from drivers.base import to_counts, to_rad
from sim.backends import display_value, settle_move, twin_reading
from sim.twin import Twin


class TwinBridge:
    """Steps a twin in real time and serves the emulators' hooks.

    A move takes the target, profile velocity and profile acceleration the controller
    emulator received (counts, counts/s, counts/s^2: what the CANopen link wrote).

    Args:
        twin: the twin.
        counts_per_rev: the encoder resolution the CANopen link is configured with.
        period: wall seconds between twin steps.
    """

    def __init__(self, twin: Twin, counts_per_rev: Sequence[float], period: float = 0.005) -> None:
        self.twin = twin
        self.cpr = np.asarray(counts_per_rev, dtype=float)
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

    def _command(self, targets: list[float], velocities: list[float],
                 accelerations: list[float]) -> np.ndarray:
        """Start the twin's move (caller holds the lock); the target, rad."""
        q = to_rad(np.asarray(targets), self.cpr)
        self.twin.command(q, to_rad(np.asarray(velocities), self.cpr),
                          to_rad(np.asarray(accelerations), self.cpr))
        return q

    def on_move(self, targets: list[float], velocities: list[float],
                accelerations: list[float]) -> None:
        with self.lock:
            self._command(targets, velocities, accelerations)

    def faulted(self) -> bool:
        """A protective stop (collision, plunger over-travel) since the last command."""
        with self.lock:
            return bool(self.twin.flags & {"collision", "saturated"})

    def on_halt(self) -> None:
        with self.lock:
            self.twin.halt()

    def rest(self, key: int) -> None:
        """:meth:`sim.twin.Twin.rest` under the bridge's lock."""
        with self.lock:
            self.twin.rest(key)


class LockstepBridge(TwinBridge):
    """The twin behind the emulators on SIMULATION time (see the module docstring).

    ``tolerance`` and ``poll`` are those of the in-process robot link
    (:class:`sim.backends.SimRobotLink` defaults), ``sample_period`` that of its
    indicator, so both paths step the twin the same way."""

    def __init__(self, twin: Twin, counts_per_rev: list[float], tolerance: float = 1e-6,
                 poll: float = 0.01, sample_period: float = 0.02,
                 frame_family: str = "mitutoyo") -> None:
        super().__init__(twin, counts_per_rev)
        self.tolerance = tolerance
        self.poll = poll
        self.sample_period = sample_period
        self.frame_family = frame_family
        self._worker: threading.Thread | None = None
        self._halt = threading.Event()
        # what the emulator's threads read (under their own lock): never the twin's lock,
        # which a move being simulated holds for a while
        self._snap = threading.Lock()
        self._shown = self._encoder()[0]
        self._fault = False

    def _publish(self) -> None:
        q = self._encoder()[0]
        fault = bool(self.twin.flags & {"collision", "saturated"})
        with self._snap:
            self._shown, self._fault = q, fault

    def start(self) -> LockstepBridge:
        return self

    def stop(self) -> None:
        self._halt.set()
        if self._worker is not None:
            self._worker.join(5.0)

    def _encoder(self) -> tuple[np.ndarray, np.ndarray]:
        q, dq = self.twin.joint_state()
        return to_rad(to_counts(q, self.cpr), self.cpr), dq

    def busy(self) -> bool:
        """A move is being simulated."""
        return self._worker is not None and self._worker.is_alive()

    def indicator_source(self) -> float:
        self._wait_idle()
        with self.lock:
            value, _, _ = twin_reading(self.twin, self.sample_period)
        # what the in-process indicator reports; the emulator frames it the same way
        return display_value(value, self.frame_family)

    def positions(self, _model_positions: list[float]) -> list[float]:
        """The encoders as the emulator publishes them: the start of a move until it has
        been simulated to its end, then the end."""
        with self._snap:
            q = self._shown.copy()
        return list(to_counts(q, self.cpr))

    def faulted(self) -> bool:
        """A protective stop at the end of the last simulated move."""
        with self._snap:
            return self._fault

    def on_move(self, targets: list[float], velocities: list[float],
                accelerations: list[float]) -> None:
        self._wait_idle()
        self._halt.clear()
        with self.lock:
            q = self._command(targets, velocities, accelerations)
        with self._snap:
            self._fault = False
        # simulate off the emulator's thread: its SDO answer must not wait for the move
        self._worker = threading.Thread(target=self._simulate, args=(q,), daemon=True,
                                        name="twin-lockstep")
        self._worker.start()

    def _simulate(self, target: np.ndarray) -> None:
        def read_q() -> tuple[np.ndarray, np.ndarray]:
            if self._halt.is_set():
                self.twin.halt()
            return self._encoder()

        with self.lock:
            settle_move(self.twin, target, read_q, self.tolerance, self.poll)
            self._publish()

    def on_halt(self) -> None:
        self._halt.set()
        self._wait_idle()
        with self.lock:
            self.twin.halt()
            self._publish()

    def rest(self, key: int) -> None:
        self._wait_idle()
        with self.lock:
            self.twin.rest(key)
            self._publish()

    def _wait_idle(self) -> None:
        if self._worker is not None and self._worker is not threading.current_thread():
            self._worker.join()
