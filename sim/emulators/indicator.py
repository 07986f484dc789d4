"""A dial-indicator emulator behind a pty pair: the real serial driver opens a real tty.

It speaks the frame families of :mod:`drivers.frames` in request or stream mode, takes
its values from a pluggable source (a scripted sequence now, the twin later), and
follows an explicit fault plan. It charges wire time (10 bits per byte at the family's
baud rate, like pyserial's ``loop://``) so timeout paths are exercised.

What it does NOT model: line noise between bytes, RS-232 control lines, baud-rate or
parity mismatch (a pty carries bytes, not bits: 7E2 framing is accepted and ignored),
the instrument's own settling or its display.
"""

from __future__ import annotations

import os
import select
import termios
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field

from drivers.frames import (
    MITUTOYO_REQUEST,
    SYLVAC_REQUEST,
    SYLVAC_ZERO,
    encode_mitutoyo,
    encode_mitutoyo_error,
    encode_sylvac,
    encode_sylvac_error,
)

BAUD = {"mitutoyo": 9600, "sylvac": 4800}
FAULT_KINDS = ("drop", "garble", "split", "delay", "stall", "disconnect", "saturate", "error")


@dataclass(frozen=True)
class Fault:
    """One planned fault, applied to frame number ``at`` (0-based) and ``count`` after it.

    kinds: ``drop`` (frame not sent), ``garble`` (only garbage goes out in its place:
    stray bytes and the frame with a flipped byte, one CR-terminated line that does not
    decode; its value is lost, as on a noisy line), ``split`` (sent in two chunks with a
    pause), ``delay`` (sent ``seconds`` late), ``stall`` (nothing at all for
    ``seconds``), ``disconnect`` (the pty closes: the driver sees link lost),
    ``saturate`` (the value is past the plunger's travel), ``error`` (an error frame
    instead).
    """

    kind: str
    at: int
    count: int = 1
    seconds: float = 0.2

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind '{self.kind}' unknown (known: {', '.join(FAULT_KINDS)})")

    def applies(self, n: int) -> bool:
        return self.at <= n < self.at + self.count


@dataclass
class FaultPlan:
    """The faults of one emulator run."""

    faults: list[Fault] = field(default_factory=list)

    def active(self, n: int) -> list[str]:
        return [f.kind for f in self.faults if f.applies(n)]

    def seconds(self, n: int, kind: str) -> float:
        return max((f.seconds for f in self.faults if f.applies(n) and f.kind == kind),
                   default=0.0)


def scripted(values_m: list[float]) -> Callable[[], float]:
    """A value source that plays ``values_m`` (m) and then holds the last one."""
    state = {"i": 0}

    def source() -> float:
        i = min(state["i"], len(values_m) - 1)
        state["i"] += 1
        return float(values_m[i])

    return source


class IndicatorEmulator:
    """Run with ``start()``; connect the driver to ``port``; ``stop()`` when done.

    Args:
        family: 'mitutoyo' or 'sylvac'.
        source: callable returning the displacement in metres for each frame.
        mode: 'request' (answer each request) or 'stream' (send every ``period`` s).
        faults: the fault plan.
        saturate_m: the value sent for a 'saturate' fault (beyond a 12.7 mm travel).
    """

    def __init__(self, family: str, source: Callable[[], float], *, mode: str = "request",
                 period: float = 0.02, faults: FaultPlan | None = None,
                 saturate_m: float = 0.0135, unit: str = "mm") -> None:
        if family not in BAUD:
            raise ValueError(f"family '{family}' unknown")
        self.family = family
        self.source = source
        self.mode = mode
        self.period = period
        self.faults = faults or FaultPlan()
        self.saturate_m = saturate_m
        self.unit = unit
        self.frames_sent = 0
        self.requests = 0
        self.zeroed = 0
        self.offset = 0.0
        self._master: int | None = None
        self._slave: int | None = None
        self.port = ""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ---- lifecycle
    def start(self) -> IndicatorEmulator:
        master, slave = os.openpty()
        tty.setraw(slave)
        self._pristine = termios.tcgetattr(slave)
        self._master, self._slave = master, slave
        self.port = os.ttyname(slave)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"emu-{self.family}",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_fds()

    def __enter__(self) -> IndicatorEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _close_fds(self) -> None:
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None

    # ---- the wire
    def _frame(self, value: float) -> bytes:
        if self.family == "mitutoyo":
            return encode_mitutoyo(value)
        return encode_sylvac(value, self.unit)

    def _error_frame(self) -> bytes:
        return encode_mitutoyo_error(3) if self.family == "mitutoyo" else encode_sylvac_error(3)

    def _write(self, data: bytes) -> None:
        assert self._master is not None
        time.sleep(10 * len(data) / BAUD[self.family])  # wire time
        os.write(self._master, data)

    def _keep_raw(self) -> None:
        """A Linux pty left at 4800 baud 7E2 by a closed client refuses the same settings
        from the next open (EINVAL from tcsetattr): a pty carries bytes, not bits. Put
        the line back as it was created whenever it differs, so that a driver can close
        and reopen the port as on a real serial line (allow the emulator one poll, 2 ms,
        between a close and the next open)."""
        if self._slave is None:
            return
        if termios.tcgetattr(self._slave) != self._pristine:
            termios.tcsetattr(self._slave, termios.TCSANOW, self._pristine)

    def _send_next(self) -> None:
        n = self.frames_sent
        self.frames_sent += 1
        kinds = self.faults.active(n)
        value = self.source() - self.offset
        if "disconnect" in kinds:
            self._close_fds()
            self._stop.set()
            return
        if "stall" in kinds:
            time.sleep(self.faults.seconds(n, "stall"))
            return
        if "drop" in kinds:
            return
        if "delay" in kinds:
            time.sleep(self.faults.seconds(n, "delay"))
        if "saturate" in kinds:
            value = self.saturate_m
        frame = self._error_frame() if "error" in kinds else self._frame(value)
        if "garble" in kinds:
            bad = bytearray(frame)
            bad[len(bad) // 2] ^= 0x5A
            self._write(b"\x00\xff#~" + bytes(bad[:-1]) + b"\r")
            return
        if "split" in kinds:
            self._write(frame[:5])
            time.sleep(0.03)
            self._write(frame[5:])
            return
        self._write(frame)

    def _run(self) -> None:
        request = MITUTOYO_REQUEST if self.family == "mitutoyo" else SYLVAC_REQUEST
        pending = b""
        next_t = time.monotonic()
        while not self._stop.is_set() and self._master is not None:
            try:
                self._keep_raw()
                ready, _, _ = select.select([self._master], [], [], 0.002)
                if ready:
                    pending += os.read(self._master, 256)
                if self.mode == "stream":
                    if time.monotonic() >= next_t:
                        self._send_next()
                        next_t = time.monotonic() + self.period
                    pending = b""
                    continue
                while b"\r" in pending:
                    msg, pending = pending.split(b"\r", 1)
                    msg += b"\r"
                    if msg == request:
                        self.requests += 1
                        self._send_next()
                    elif msg == SYLVAC_ZERO and self.family == "sylvac":
                        self.zeroed += 1
                        self.offset = self.source()
            except OSError:
                break
