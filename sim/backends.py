"""The twin behind the driver interfaces: ``SimIndicator`` and ``SimRobotLink``
(registered as ``driver: sim``), the fast in-process path for CI.

Both run on SIMULATION time: their clock is the twin's, and waiting (``sleep``)
advances the physics, so a session is repeatable bit for bit for a seed. What they do
NOT model: serial or CAN latency and faults (use the emulators for those), a
controller's own trajectory generator beyond a synchronised trapezoid.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from calib.errors import ConfigError
from drivers.base import DeviceInfo, Indicator, JointState, Limits, RobotLink
from sim.twin import PLUNGER_RANGE, Twin

#: twins by name, so that the indicator and the robot link of one rig share one cell
TWINS: dict[str, Twin] = {}


def register_twin(name: str, twin: Twin) -> Twin:
    """Make ``twin`` available to ``driver: sim`` backends under ``name``."""
    TWINS[name] = twin
    return twin


def _twin(name: str) -> Twin:
    if name not in TWINS:
        raise ConfigError(f"sim backend: no twin named '{name}' is running (known: "
                          f"{', '.join(TWINS) or 'none'}); start it with the rig's twin: key")
    return TWINS[name]


class SimIndicator(Indicator):
    """The twin's dial indicator. A reading takes ``sample_period`` s of simulation."""

    backend = "sim"

    def __init__(self, twin: Twin, sample_period: float = 0.02) -> None:
        # a free plunger reads 0 +- noise: small negative values are real readings
        super().__init__(range_m=(-1e-4, PLUNGER_RANGE), resolution_m=1e-6,
                         clock=lambda: twin.time, sleep=twin.step)
        self.twin = twin
        self.sample_period = sample_period
        self.last_status = "no contact"

    def _open_device(self) -> None:
        pass

    def _close_device(self) -> None:
        pass

    def _read_frame(self, deadline: float) -> tuple[float, bytes, float | None]:
        window = max(1, round(0.01 / self.twin.dt))
        rest = self.sample_period - window * self.twin.dt
        if rest > 0:
            self.twin.step(rest)
        value, contact = self.twin.indicator_value(window)
        self.last_status = contact.status
        # the twin knows which face the ball touches: kept in the raw frame (evaluation)
        raw = f"{value * 1e3:+.4f} {contact.status} {contact.face or '-'}".encode()
        return value, raw, self.twin.time

    def _info(self) -> DeviceInfo:
        return DeviceInfo(backend="sim", model="twin dial indicator (12.7 mm, 1.0-1.5 N)",
                          port="in-process", details=self.twin.describe())


class SimRobotLink(RobotLink):
    """The twin's robot controller: position servos following a trapezoidal move."""

    backend = "sim"

    def __init__(self, twin: Twin, limits: Limits, tolerance: float = 1e-6,
                 poll: float = 0.01) -> None:
        super().__init__(limits=limits, tolerance=tolerance, clock=lambda: twin.time,
                         sleep=twin.step, poll=poll)
        self.twin = twin

    def _connect(self) -> None:
        pass

    def _disconnect(self) -> None:
        pass

    def _enable(self) -> None:
        pass

    def _disable(self) -> None:
        self.twin.halt()

    def _read_state(self) -> JointState:
        q, dq = self.twin.joint_state()
        flags = set(self.twin.flags)
        if flags & {"collision"}:
            flags.add("fault")
        return JointState(q=q, dq=dq, time=self.twin.time, flags=frozenset(flags))

    def _send_target(self, q: np.ndarray, speed: np.ndarray) -> None:
        self.twin.command(q, speed, self.limits.accel_max)

    def _send_stop(self) -> None:
        self.twin.halt()

    def _info(self) -> DeviceInfo:
        return DeviceInfo(backend="sim", model="twin robot controller", port="in-process",
                          details=self.twin.describe())


def sim_indicator(twin: str = "main", **options: Any) -> SimIndicator:
    """``indicator: {driver: sim, twin: <name>}``."""
    return SimIndicator(_twin(twin), **options)


def sim_robot_link(*, limits: Limits, twin: str = "main", **options: Any) -> SimRobotLink:
    """``robot: {driver: sim, twin: <name>}``."""
    return SimRobotLink(_twin(twin), limits, **options)
