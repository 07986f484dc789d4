"""Backends chosen by name from the rig YAML, imported lazily (python-can's BACKENDS,
pyserial's ``serial_for_url``): a missing optional dependency only fails the backend
that needs it, with a message that says so.

Each backend declares the schema of its options (a pydantic model beside its factory);
:func:`check_options` validates a rig's ``indicator:`` / ``robot:`` block against it, so a
bad option (``node_id: one``, ``heartbeat_ms: 0``, ``baudrate: fast``) is one
:class:`calib.errors.ConfigError` naming the file and the key, before anything opens.

Rig YAML (``configs/rigs/<name>.yaml``)::

    indicator: {driver: serial-mitutoyo, port: /dev/ttyUSB0, mode: request}
    robot:     {driver: canopen, interface: socketcan, channel: can0, node_id: 1,
                counts_per_rev: [...], heartbeat_ms: 100}
    limits:    {joint_limits_deg: [[-170, 170], ...], speed_deg_s: [...],
                accel_deg_s2: [...]}
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from pydantic import BaseModel, ValidationError

from calib.errors import ConfigError
from calib.io import error_loc, pydantic_message
from drivers.base import Indicator, RobotLink

#: name -> (module, factory, option schema). The factory takes the validated options as
#: keyword arguments; the schema is a pydantic model in the same module.
INDICATORS: dict[str, tuple[str, str, str]] = {
    "serial-mitutoyo": ("drivers.serial_indicator", "mitutoyo", "SerialOptions"),
    "serial-sylvac": ("drivers.serial_indicator", "sylvac", "SerialOptions"),
    "sim": ("sim.backends", "sim_indicator", "SimIndicatorOptions"),
}
ROBOT_LINKS: dict[str, tuple[str, str, str]] = {
    "canopen": ("drivers.canopen_link", "from_options", "CanopenOptions"),
    "sim": ("sim.backends", "sim_robot_link", "SimRobotOptions"),
}


#: services a rig may need behind its devices (the twin, the emulators), by name
SERVICES: dict[str, tuple[str, str]] = {"sim": ("sim.services", "start_for_rig"),
                                        "sim-tracker": ("sim.services", "tracker_for_rig")}


def _import(module: str, name: str, what: str, where: str) -> Any:
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise ConfigError(f"{where}: {what} '{name}' is not available here: "
                          f"{err} (install the package it needs)") from err


def _lookup(table: dict[str, tuple[str, str, str]], name: str, what: str, where: str
            ) -> tuple[Any, type[BaseModel]]:
    """The factory and option schema registered under ``name``, imported lazily."""
    if not isinstance(name, str) or name not in table:
        raise ConfigError(f"{where}: unknown {what} '{name}' (known: {', '.join(table)})")
    module, factory, schema = table[name]
    mod = _import(module, name, what, where)
    return getattr(mod, factory), getattr(mod, schema)


def start_services(name: str, **options: Any) -> Any:
    """Start the named services of a rig (imported lazily, like the backends)."""
    if name not in SERVICES:
        raise ConfigError(f"rig: unknown rig service '{name}' (known: {', '.join(SERVICES)})")
    module, attr = SERVICES[name]
    return getattr(_import(module, name, "rig service", "rig"), attr)(**options)


#: ``locate(loc)``: the prefix of a message about the option at ``loc`` (a tuple of keys
#: inside the block), e.g. ``"rig.yaml line 12: robot"``.
Locate = Callable[[tuple[Any, ...]], str]


def _validated(kind: str, table: dict[str, tuple[str, str, str]], options: Any, where: str,
               locate: Locate | None = None) -> tuple[Any, dict[str, Any]]:
    def at(loc: tuple[Any, ...]) -> str:
        return where if locate is None else locate(loc)

    if not isinstance(options, dict) or "driver" not in options:
        raise ConfigError(f"{where}: expected a mapping with a 'driver' key "
                          f"(one of: {', '.join(table)})")
    factory, schema = _lookup(table, options["driver"], f"{kind} driver", at(("driver",)))
    opts = {k: v for k, v in options.items() if k != "driver"}
    try:
        model = schema.model_validate(opts)
    except ValidationError as err:
        raise ConfigError(f"{at(error_loc(err))}.{pydantic_message(err, schema)} (driver "
                          f"'{options['driver']}')") from err
    # only the keys the file gave: a backend's own defaults stay the backend's
    return factory, model.model_dump(include=set(opts))


def check_options(kind: str, options: Any, where: str, locate: Locate | None = None
                  ) -> dict[str, Any]:
    """The options of a rig's ``indicator`` or ``robot`` block (``kind``), validated
    against the schema of their ``driver``; ConfigError naming ``where`` (or, with
    ``locate``, the file line of the bad option) and the key."""
    table = INDICATORS if kind == "indicator" else ROBOT_LINKS
    return _validated(kind, table, options, where, locate)[1]


def _make(kind: str, table: dict[str, tuple[str, str, str]], options: dict[str, Any],
          where: str, extra: dict[str, Any]) -> Any:
    factory, opts = _validated(kind, table, options, where)
    # no except here: the options passed their schema, so whatever the factory raises
    # (a TypeError included) is the backend's own error or bug, not "bad options"
    return factory(**opts, **extra)


def make_indicator(options: dict[str, Any], where: str = "indicator", **extra: Any
                   ) -> Indicator:
    """An (unopened) indicator from its rig-YAML options."""
    return _make("indicator", INDICATORS, options, where, extra)


def make_robot_link(options: dict[str, Any], where: str = "robot", **extra: Any) -> RobotLink:
    """An (unconfigured) robot link from its rig-YAML options."""
    return _make("robot", ROBOT_LINKS, options, where, extra)
