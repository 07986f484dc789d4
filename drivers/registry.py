"""Backends chosen by name from the rig YAML, imported lazily (python-can's BACKENDS,
pyserial's ``serial_for_url``): a missing optional dependency only fails the backend
that needs it, with a message that says so.

Rig YAML (``configs/rigs/<name>.yaml``)::

    indicator: {driver: serial-mitutoyo, port: /dev/ttyUSB0, mode: request}
    robot:     {driver: canopen, interface: socketcan, channel: can0, node_id: 1,
                counts_per_rev: [...], heartbeat_ms: 100}
    limits:    {joint_limits_deg: [[-170, 170], ...], speed_deg_s: [...],
                accel_deg_s2: [...]}
"""

from __future__ import annotations

import importlib
from typing import Any

from calib.errors import ConfigError
from drivers.base import Indicator, RobotLink

#: name -> (module, factory). The factory takes the YAML options as keyword arguments.
INDICATORS: dict[str, tuple[str, str]] = {
    "serial-mitutoyo": ("drivers.serial_indicator", "mitutoyo"),
    "serial-sylvac": ("drivers.serial_indicator", "sylvac"),
    "sim": ("sim.backends", "sim_indicator"),
}
ROBOT_LINKS: dict[str, tuple[str, str]] = {
    "canopen": ("drivers.canopen_link", "from_options"),
    "sim": ("sim.backends", "sim_robot_link"),
}


#: services a rig may need behind its devices (the twin, the emulators), by name
SERVICES: dict[str, tuple[str, str]] = {"sim": ("sim.services", "start_for_rig")}


def _lookup(table: dict[str, tuple[str, str]], name: str, what: str, where: str) -> Any:
    """The callable registered under ``name``, imported lazily; one-line errors."""
    if name not in table:
        raise ConfigError(f"{where}: unknown {what} '{name}' (known: {', '.join(table)})")
    module, attr = table[name]
    try:
        mod = importlib.import_module(module)
    except ImportError as err:
        raise ConfigError(f"{where}: {what} '{name}' is not available here: "
                          f"{err} (install the package it needs)") from err
    return getattr(mod, attr)


def start_services(name: str, **options: Any) -> Any:
    """Start the named services of a rig (imported lazily, like the backends)."""
    return _lookup(SERVICES, name, "rig service", "rig")(**options)


def _factory(kind: str, table: dict[str, tuple[str, str]], options: dict[str, Any],
             where: str) -> Any:
    if not isinstance(options, dict) or "driver" not in options:
        raise ConfigError(f"{where}: expected a mapping with a 'driver' key "
                          f"(one of: {', '.join(table)})")
    return _lookup(table, options["driver"], f"{kind} driver", where)


def _make(kind: str, table: dict[str, tuple[str, str]], options: dict[str, Any], where: str,
          extra: dict[str, Any]) -> Any:
    factory = _factory(kind, table, options, where)
    opts = {k: v for k, v in options.items() if k != "driver"}
    try:
        return factory(**opts, **extra)
    except TypeError as err:
        raise ConfigError(f"{where}: bad options for '{options['driver']}': {err}") from err


def make_indicator(options: dict[str, Any], where: str = "indicator", **extra: Any
                   ) -> Indicator:
    """An (unopened) indicator from its rig-YAML options."""
    return _make("indicator", INDICATORS, options, where, extra)


def make_robot_link(options: dict[str, Any], where: str = "robot", **extra: Any) -> RobotLink:
    """An (unconfigured) robot link from its rig-YAML options."""
    return _make("robot", ROBOT_LINKS, options, where, extra)
