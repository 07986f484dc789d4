"""The dialcal exception tree.

Every error a user can cause or meet derives from :class:`DialcalError`, so a
command-line front end can print it as one line instead of a traceback.
Messages say what was expected, what came, and where (file, row, key).
"""

from __future__ import annotations


class DialcalError(Exception):
    """Root of every dialcal error."""


class DataError(DialcalError, ValueError):
    """A bad input file: CSV, YAML, or a value in one (NaN, wrong unit, unknown id)."""


class ConfigError(DataError):
    """A configuration file (robot, gauge, rig) that does not match its schema."""


class ProblemError(DialcalError, ValueError):
    """Inputs that are individually valid but cannot make a calibration problem
    (e.g. fewer touches than identifiable parameters)."""


class FitError(DialcalError, RuntimeError):
    """An estimator failed (did not converge, produced non-finite numbers)."""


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


class RangeError(DeviceError):
    """A value outside the device's measuring range (e.g. plunger saturated)."""


class LinkLost(DeviceError):
    """The link to a device went away (unplugged, heartbeat missing, port closed)."""


class SafetyError(DialcalError):
    """A command refused before anything was sent (limit, state, speed)."""
