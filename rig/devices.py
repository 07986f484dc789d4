"""Opening the rig's devices (and, for a twin or an emulated rig, what runs behind them)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.base import Indicator, RobotLink
from drivers.registry import make_indicator, make_robot_link, start_services
from rig.config import RigConfig


@dataclass
class Devices:
    """The rig's indicator and robot link (unopened), and the services running."""

    indicator: Indicator
    robot: RobotLink
    services: Any = None

    @property
    def truth_writer(self) -> Callable[[Path], Path] | None:
        """Writes the twin's truth (evaluation only), where the rig has a twin."""
        return getattr(self.services, "truth_writer", None)

    @property
    def begin_touch(self) -> Callable[[int], None] | None:
        """A twin's per-touch reset (repeatable sessions); None on hardware."""
        return getattr(self.services, "begin_touch", None)


@contextlib.contextmanager
def rig_devices(rig: RigConfig, indicator_source: Any = None) -> Iterator[Devices]:
    """Devices of a rig. A ``twin:`` key builds and registers the twin (``driver:
    sim``); ``emulate: true`` starts the wire-level emulators first (stopped last), fed
    by the twin when there is one (hardware-in-the-loop), else by ``indicator_source``
    (default: a fixed 5 mm reading) and their own motion model. Both come from ``sim``
    through the driver registry, by name."""
    services = None
    ind_opts, robot_opts = dict(rig.indicator), dict(rig.robot)
    try:
        if rig.twin is not None or rig.emulate:
            services = start_services("sim", twin=rig.twin, emulate=rig.emulate,
                                      indicator=ind_opts, robot=robot_opts,
                                      limits=rig.limits, base=rig.path.parent,
                                      indicator_source=indicator_source)
            ind_opts, robot_opts = services.indicator_options, services.robot_options
        indicator = make_indicator(ind_opts, where=f"{rig.path}: indicator")
        robot = make_robot_link(robot_opts, where=f"{rig.path}: robot", limits=rig.limits)
        try:
            yield Devices(indicator, robot, services)
        finally:
            indicator.close()
            robot.close()
    finally:
        for running in reversed(getattr(services, "running", [])):
            running.stop()
