"""Opening the rig's devices (and, for an emulated rig, the emulators behind them)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.base import Indicator, RobotLink
from drivers.registry import make_indicator, make_robot_link
from rig.config import RigConfig


@dataclass
class Devices:
    """The rig's indicator and robot link (unopened), and any emulators running."""

    indicator: Indicator
    robot: RobotLink
    emulators: list[Any]


def _resolve(base: Path, text: str) -> Path:
    """A path from a rig YAML: as written if it exists, else relative to the YAML, else
    relative to the repository root."""
    p = Path(text)
    for cand in (p, base / p, Path(__file__).resolve().parents[1] / p):
        if cand.exists():
            return cand
    return p


@contextlib.contextmanager
def rig_devices(rig: RigConfig, indicator_source: Any = None) -> Iterator[Devices]:
    """Devices of a rig. With a ``twin:`` key the twin is built and registered (for
    ``driver: sim``); with ``emulate: true`` the wire-level emulators are started first
    (and stopped last), fed by the twin when there is one (hardware-in-the-loop), else
    by ``indicator_source`` (default: a fixed 5 mm reading) and their own motion model."""
    emulators: list[Any] = []
    ind_opts, robot_opts = dict(rig.indicator), dict(rig.robot)
    try:
        twin = None
        if rig.twin is not None:
            from calib.gauge import load_gauge
            from calib.robot import load_robot
            from sim.backends import register_twin
            from sim.twin import Twin, load_profile

            base = rig.path.parent
            paths = {k: _resolve(base, rig.twin[k]) for k in ("robot", "gauge", "profile")}
            twin = Twin(load_robot(paths["robot"]), load_gauge(paths["gauge"]),
                        load_profile(paths["profile"]), seed=rig.twin.get("seed"))
            register_twin(str(rig.twin.get("name", "main")), twin)
        if rig.emulate:
            from sim.emulators.controller import ControllerEmulator
            from sim.emulators.indicator import IndicatorEmulator

            hooks: dict[str, Any] = {}
            source = indicator_source or (lambda: 0.005)
            if twin is not None:
                # hardware-in-the-loop: the emulators serve the twin's values
                from sim.emulators.twin_bridge import TwinBridge

                bridge = TwinBridge(twin, list(robot_opts["counts_per_rev"]),
                                    rig.limits.accel_max).start()
                emulators.append(bridge)
                source = bridge.indicator_source
                hooks = {"position_source": bridge.positions, "on_move": bridge.on_move,
                         "on_halt": bridge.on_halt, "fault_source": bridge.faulted}
            family = str(ind_opts["driver"]).removeprefix("serial-")
            emu = IndicatorEmulator(family, source,
                                    mode=str(ind_opts.get("mode", "request"))).start()
            emulators.append(emu)
            ind_opts["port"] = emu.port
            ctl = ControllerEmulator(channel=str(robot_opts.get("channel", "dialcal")),
                                     interface=str(robot_opts.get("interface", "virtual")),
                                     node_id=int(robot_opts.get("node_id", 1)),
                                     heartbeat_ms=int(robot_opts.get("heartbeat_ms", 100)),
                                     **hooks).start()
            emulators.append(ctl)
        indicator = make_indicator(ind_opts, where=f"{rig.path}: indicator")
        robot = make_robot_link(robot_opts, where=f"{rig.path}: robot", limits=rig.limits)
        devices = Devices(indicator, robot, emulators)
        try:
            yield devices
        finally:
            indicator.close()
            robot.close()
    finally:
        for e in reversed(emulators):
            e.stop()
