"""Dial-indicator frame families as pure functions on bytes (python-can's
``build_can_frame`` / ``dissect_can_frame`` style: easy to property-test and fuzz).

Sources: the formats noted in ``shared/reference/NOTES.md`` from manuals seen by the
project; VERIFY AGAINST THE INSTRUMENT YOU HAVE. Every frame ends with CR (``\\r``)
only — not LF — so ``readline()`` must not be used.

Mitutoyo-style (Digimatic through a serial interface, 9600 8N1)::

    data     b"01A+00012.345\\r"   channel "01", "A" = data, sign, 8 chars incl. the point, mm
    error    b"01E<code>\\r"        e.g. b"01E3\\r" (interface/gauge error)
    request  b"1\\r"                (request/response mode; in stream mode frames just come)

Sylvac-style (4800 7E2)::

    request  b"?\\r"
    data     b"+12.345\\r" (mm), b"+0.48602\\r" in inch mode; an optional unit suffix
             b" MM" / b" IN" overrides the configured unit
    error    b"ERR<n>\\r"
    zero     b"SET\\r" (sets the present position to zero)

Decoders return metres; they raise only :class:`drivers.errors.ProtocolError` (and its
subclass :class:`drivers.errors.ErrorFrame` for a well-formed error frame).
"""

from __future__ import annotations

import re

from drivers.errors import ErrorFrame, ProtocolError

CR = b"\r"
INCH = 0.0254
MAX_FRAME = 32  # longer runs without CR are garbage

_MITUTOYO_DATA = re.compile(rb"01A([+-])(\d{1,8}(?:\.\d{1,8})?)\Z")
_MITUTOYO_ERR = re.compile(rb"01E(\d{1,3})\Z")
_MITUTOYO_START = re.compile(rb"01[AE]")
_SYLVAC_DATA = re.compile(rb"([+-])(\d{1,6}(?:\.\d{1,6})?)(?: ?(MM|IN))?\Z")
_SYLVAC_ERR = re.compile(rb"ERR(\d{1,3})\Z")
_SYLVAC_START = re.compile(rb"[+-]\d|ERR")

MITUTOYO_REQUEST = b"1\r"
SYLVAC_REQUEST = b"?\r"
SYLVAC_ZERO = b"SET\r"


def encode_mitutoyo(value_m: float) -> bytes:
    """The Mitutoyo-style data frame of a value in metres (mm, 3 decimals)."""
    mm = value_m * 1000.0
    body = f"{abs(mm):09.3f}"
    if len(body) > 9:
        raise ValueError(f"{mm} mm does not fit a Mitutoyo frame")
    return b"01A" + (b"-" if mm < 0 else b"+") + body.encode() + CR


def encode_mitutoyo_error(code: int) -> bytes:
    """A Mitutoyo-style error frame."""
    return b"01E" + str(int(code)).encode() + CR


def encode_sylvac(value_m: float, unit: str = "mm", suffix: bool = False) -> bytes:
    """A Sylvac-style data frame (mm: 3 decimals, inch: 5), optionally with the unit."""
    if unit == "mm":
        text = f"{value_m * 1000.0:+.3f}"
    else:
        text = f"{value_m / INCH:+.5f}"
    tail = (b" MM" if unit == "mm" else b" IN") if suffix else b""
    return text.encode() + tail + CR


def encode_sylvac_error(code: int) -> bytes:
    """A Sylvac-style error frame."""
    return b"ERR" + str(int(code)).encode() + CR


def _strip(frame: bytes) -> bytes:
    if frame.endswith(CR):
        frame = frame[:-1]
    return frame.strip(b" \n\x00")


def decode_mitutoyo(frame: bytes) -> float:
    """Metres from a Mitutoyo-style frame (with or without its CR).

    Garbage before the frame start (``01A``/``01E``) is skipped."""
    body = _strip(frame)
    starts = [m.start() for m in _MITUTOYO_START.finditer(body)]
    if starts:
        body = body[starts[-1]:]
    m = _MITUTOYO_DATA.match(body)
    if m:
        mm = float(m.group(2))
        return (-mm if m.group(1) == b"-" else mm) / 1000.0
    e = _MITUTOYO_ERR.match(body)
    if e:
        code = e.group(1).decode()
        raise ErrorFrame(f"Mitutoyo-style indicator reported error {code} "
                         f"(frame {frame!r})", code=code)
    raise ProtocolError(f"not a Mitutoyo-style frame: expected b'01A+00012.345\\r', "
                        f"got {frame!r}")


def decode_sylvac(frame: bytes, unit: str = "mm") -> float:
    """Metres from a Sylvac-style frame; ``unit`` ('mm'/'inch') applies without suffix."""
    body = _strip(frame)
    starts = [m.start() for m in _SYLVAC_START.finditer(body)]
    if starts:
        body = body[starts[-1]:]
    m = _SYLVAC_DATA.match(body)
    if m:
        v = float(m.group(2)) * (-1.0 if m.group(1) == b"-" else 1.0)
        u = m.group(3)
        inch = (u == b"IN") if u else unit == "inch"
        return v * INCH if inch else v / 1000.0
    e = _SYLVAC_ERR.match(body)
    if e:
        code = e.group(1).decode()
        raise ErrorFrame(f"Sylvac-style indicator reported ERR{code} (frame {frame!r})",
                         code=code)
    raise ProtocolError(f"not a Sylvac-style frame: expected b'+12.345\\r' or b'ERR<n>\\r', "
                        f"got {frame!r}")


class FrameSplitter:
    """Reassembles CR-terminated frames from arbitrary chunks of bytes.

    ``feed(data)`` returns the complete frames (each with its CR). Partial frames wait
    for the rest; a run of more than ``MAX_FRAME`` bytes without CR is dropped as
    garbage (resync at the next CR), and counted in ``dropped``.
    """

    def __init__(self, max_frame: int = MAX_FRAME) -> None:
        self.max_frame = max_frame
        self.buffer = b""
        self.dropped = 0

    def feed(self, data: bytes) -> list[bytes]:
        self.buffer += data
        frames: list[bytes] = []
        while True:
            i = self.buffer.find(CR)
            if i < 0:
                if len(self.buffer) > self.max_frame:
                    self.dropped += len(self.buffer)
                    self.buffer = b""
                return frames
            frame, self.buffer = self.buffer[: i + 1], self.buffer[i + 1:]
            if len(frame) > self.max_frame + 1:
                # garbage with a CR at its end: keep only the tail that can be a frame
                self.dropped += len(frame) - self.max_frame - 1
                frame = frame[-(self.max_frame + 1):]
            frames.append(frame)

    def clear(self) -> None:
        """Forget a partial frame (after a flush of stale input)."""
        self.buffer = b""
