"""The dialcal exception tree.

Every error a user can cause or meet derives from :class:`DialcalError`, so a
command-line front end can print it as one line instead of a traceback.
Messages say what was expected, what came, and where (file, row, key).

The errors of devices and safety checks (``DeviceError`` and its kinds, ``SafetyError``)
live with the drivers, in :mod:`drivers.errors`, under the same root.
"""

from __future__ import annotations


class DialcalError(Exception):
    """Root of every dialcal error."""

    #: set on an error that stopped a recording session part-way (every committed touch
    #: kept): a front end adds the resume command to its line
    resumable: bool = False


class DataError(DialcalError, ValueError):
    """A bad input file: CSV, YAML, or a value in one (NaN, wrong unit, unknown id)."""


class ConfigError(DataError):
    """A configuration file (robot, gauge, rig) that does not match its schema."""


class ProblemError(DialcalError, ValueError):
    """Inputs that are individually valid but cannot make a calibration problem
    (e.g. fewer touches than identifiable parameters)."""


class FitError(DialcalError, RuntimeError):
    """An estimator failed (did not converge, produced non-finite numbers)."""
