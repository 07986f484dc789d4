"""Serial dial indicators over pyserial: Mitutoyo-style and Sylvac-style frames.

The port is a pyserial URL (``/dev/ttyUSB0``, a pty path, ``loop://``, ``socket://``),
so hardware, emulators and tests share one code path. Modes: ``request`` (send the
family's request, read the reply) and ``stream`` (the instrument sends continuously;
frames already buffered when ``read()`` is called are stale and discarded).

Robustness: frames are reassembled from any chunking (CR terminators, not readline);
one attempt returns the first complete frame after the request (or, streaming, after
the call); a frame that does not decode is reported to the template
(:class:`drivers.errors.BadFrame`), which asks again within its retry budget
(:meth:`drivers.base.Indicator.read`: ``retries`` re-requests, then RetriesExhausted
with the frames seen); error frames raise ErrorFrame at once; a port that goes away
raises LinkLost; silence raises DeviceTimeout.

Options (the rig YAML's ``indicator:`` block) are validated by :class:`SerialOptions`.
"""

from __future__ import annotations

import time
from typing import Annotated, Any, Literal

import serial
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StrictInt, StrictStr

from calib.errors import ConfigError
from calib.robot import INDICATOR_TRAVEL
from drivers.base import Clock, DeviceInfo, Indicator, Sleep
from drivers.errors import BadFrame, DeviceError, DeviceTimeout, LinkLost, ProtocolError
from drivers.frames import (
    MITUTOYO_REQUEST,
    SYLVAC_REQUEST,
    SYLVAC_ZERO,
    FrameSplitter,
    decode_mitutoyo,
    decode_sylvac,
)

FAMILIES: dict[str, dict[str, Any]] = {
    "mitutoyo": {"baudrate": 9600, "bytesize": serial.EIGHTBITS, "parity": serial.PARITY_NONE,
                 "stopbits": serial.STOPBITS_ONE, "request": MITUTOYO_REQUEST},
    "sylvac": {"baudrate": 4800, "bytesize": serial.SEVENBITS, "parity": serial.PARITY_EVEN,
               "stopbits": serial.STOPBITS_TWO, "request": SYLVAC_REQUEST},
}


def _standard_baudrate(v: int) -> int:
    """A baud rate pyserial knows as standard (``serial.Serial.BAUDRATES``); a dial
    indicator talks at one of them (Mitutoyo 9600, Sylvac 4800)."""
    if v not in serial.Serial.BAUDRATES:
        raise ValueError(f"expected a standard baud rate: "
                         f"{', '.join(map(str, serial.Serial.BAUDRATES))}")
    return v


class SerialOptions(BaseModel):
    """``indicator: {driver: serial-mitutoyo | serial-sylvac, ...}`` in a rig YAML
    (strict: ``baudrate: fast`` or a quoted number names its key)."""

    model_config = ConfigDict(extra="forbid")
    port: StrictStr
    mode: Literal["request", "stream"] = "request"
    unit: Literal["mm", "inch"] = "mm"
    baudrate: Annotated[StrictInt, AfterValidator(_standard_baudrate)] | None = None
    retries: Annotated[StrictInt, Field(ge=0, le=20)] = 2


class SerialIndicator(Indicator):
    """A dial indicator on a serial port (see the module docstring).

    Args:
        port: pyserial URL or device path.
        family: 'mitutoyo' or 'sylvac'.
        mode: 'request' or 'stream'.
        unit: 'mm' or 'inch' (Sylvac frames without a unit suffix).
        baudrate: override the family's default.
        retries: re-requests after a frame that does not decode (see
            :meth:`drivers.base.Indicator.read`).
        range_m: readings outside raise RangeError (default -0.1..12.7 mm: a free
            plunger zeroed at rest may show a few negative micrometres).
    """

    backend = "serial"

    def __init__(self, port: str, family: str, *, mode: str = "request", unit: str = "mm",
                 baudrate: int | None = None,
                 range_m: tuple[float, float] = (-1e-4, INDICATOR_TRAVEL),
                 resolution_m: float = 1e-6, retries: int = 2, clock: Clock = time.monotonic,
                 sleep: Sleep = time.sleep) -> None:
        if family not in FAMILIES:
            raise ConfigError(f"indicator family '{family}' unknown (known: "
                              f"{', '.join(FAMILIES)})")
        if mode not in ("request", "stream"):
            raise ConfigError(f"indicator mode '{mode}': expected request or stream")
        if unit not in ("mm", "inch"):
            raise ConfigError(f"indicator unit '{unit}': expected mm or inch")
        self.backend = f"serial-{family}"
        super().__init__(range_m=range_m, resolution_m=resolution_m, retries=retries,
                         clock=clock, sleep=sleep)
        self.port = port
        self.family = family
        self.mode = mode
        self.unit = unit
        self.settings = dict(FAMILIES[family])
        if baudrate is not None:
            self.settings["baudrate"] = int(baudrate)
        self._ser: Any = None
        self._split = FrameSplitter()

    def _open_device(self) -> None:
        try:
            self._ser = serial.serial_for_url(
                self.port, baudrate=self.settings["baudrate"], bytesize=self.settings["bytesize"],
                parity=self.settings["parity"], stopbits=self.settings["stopbits"], timeout=0.02)
        except (serial.SerialException, OSError, ValueError) as err:
            raise DeviceError(f"{self.name}: cannot open port {self.port!r}: {err}") from err
        self._split = FrameSplitter()

    def _close_device(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass

    def _decode(self, frame: bytes) -> float:
        if self.family == "mitutoyo":
            return decode_mitutoyo(frame)
        return decode_sylvac(frame, self.unit)

    def _io(self, what: str, fn: Any, *args: Any) -> Any:
        try:
            return fn(*args)
        except (serial.SerialException, OSError) as err:
            self._open = False
            self._close_device()
            raise LinkLost(f"{self.name} on {self.port}: link lost during {what} ({err}); "
                           "reopen when the device is back") from err

    def _read_frame(self, deadline: float) -> tuple[float, bytes, float | None]:
        ser = self._ser
        # stale input is discarded: only a frame completed after this call counts
        self._io("flush", ser.reset_input_buffer)
        self._split.clear()
        if self.mode == "request":
            self._io("request", ser.write, self.settings["request"])
        while True:
            data = self._io("read", ser.read, max(1, self._io("read", lambda: ser.in_waiting)))
            for frame in self._split.feed(data):
                try:
                    return self._decode(frame), frame, None
                except ProtocolError as err:
                    if type(err) is not ProtocolError:  # an ErrorFrame: the device says so
                        raise
                    # the template asks again (within its budget); the rest is stale
                    raise BadFrame(f"{self.name} on {self.port}: {err}", frame) from err
            if self.clock() >= deadline:
                why = "no reply to the request" if self.mode == "request" else "stream silent"
                raise DeviceTimeout(f"{self.name} on {self.port}: no frame within the "
                                    f"timeout ({why})")

    def _zero(self) -> None:
        if self.family != "sylvac":
            raise DeviceError(f"{self.name}: Mitutoyo-style indicators are zeroed on the "
                              "instrument, not from the host")
        self._io("zero", self._ser.write, SYLVAC_ZERO)

    def _info(self) -> DeviceInfo:
        return DeviceInfo(backend=self.backend, model=f"{self.family}-style dial indicator",
                          port=self.port, details={"mode": self.mode, "unit": self.unit,
                                                   "baudrate": self.settings["baudrate"],
                                                   "range_mm": [v * 1e3 for v in self.range_m]})


def mitutoyo(port: str, **kw: Any) -> SerialIndicator:
    """``driver: serial-mitutoyo``."""
    return SerialIndicator(port, "mitutoyo", **kw)


def sylvac(port: str, **kw: Any) -> SerialIndicator:
    """``driver: serial-sylvac``."""
    return SerialIndicator(port, "sylvac", **kw)
