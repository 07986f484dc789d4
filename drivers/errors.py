"""The device and safety exceptions: what an indicator, a robot link or a limit check
raises.

All derive from :class:`calib.errors.DialcalError`, the project's root (so a front end
prints any of them as one line); the root and the data errors stay in :mod:`calib.errors`,
which imports nothing of ``drivers`` (the layer rule of docs/design.md).
"""

from __future__ import annotations

from calib.errors import DialcalError


class DeviceError(DialcalError):
    """A device (indicator, robot controller) failed or reported a fault."""


class DeviceTimeout(DeviceError, TimeoutError):
    """A device did not answer in time."""


class ProtocolError(DeviceError):
    """A frame that does not decode (garbled, truncated, unknown)."""


class ErrorFrame(ProtocolError):
    """The device sent a well-formed error frame (e.g. Sylvac ``ERR3``)."""

    def __init__(self, message: str, code: str = "") -> None:
        super().__init__(message)
        self.code = code


class BadFrame(ProtocolError):
    """A backend's report to the template: one complete frame that does not decode.

    ``frame`` holds the bytes as received. :meth:`drivers.base.Indicator.read` answers it
    by reading again (a request-mode device is asked again) within its retry budget."""

    def __init__(self, message: str, frame: bytes) -> None:
        super().__init__(message)
        self.frame = frame


class RetriesExhausted(ProtocolError):
    """Every attempt of one :meth:`drivers.base.Indicator.read` gave a bad frame;
    ``frames`` holds them, in the order they came."""

    def __init__(self, message: str, frames: list[bytes]) -> None:
        super().__init__(message)
        self.frames = frames


class RangeError(DeviceError):
    """A value outside the device's measuring range (e.g. plunger saturated)."""


class LinkLost(DeviceError):
    """The link to a device went away (unplugged, heartbeat missing, port closed)."""


class SafetyError(DialcalError):
    """A command refused before anything was sent (limit, state, speed)."""
