"""The twin behind the driver interfaces: ``SimIndicator`` and ``SimRobotLink``
(registered as ``driver: sim``), the fast in-process path for CI.

Both run on SIMULATION time: their clock is the twin's, and waiting (``sleep``)
advances the physics, so a session is repeatable bit for bit for a seed. What they do
NOT model: serial or CAN latency and faults (use the emulators for those), a
controller's own trajectory generator beyond a synchronised trapezoid.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StrictFloat, StrictInt, StrictStr

from calib.errors import ConfigError
from drivers.base import (
    DeviceInfo,
    Indicator,
    JointState,
    Limits,
    RobotLink,
    accel_counts,
    speed_counts,
    to_counts,
    to_rad,
)
from drivers.frames import decode_mitutoyo, decode_sylvac, encode_mitutoyo, encode_sylvac
from sim.mjcf import PLUNGER_RANGE
from sim.twin import Twin

_Positive = Annotated[StrictFloat, Field(gt=0, allow_inf_nan=False)]


class SimIndicatorOptions(BaseModel):
    """``indicator: {driver: sim, ...}`` in a rig YAML."""

    model_config = ConfigDict(extra="forbid")
    twin: StrictStr = "main"
    sample_period: _Positive = 0.02
    frame_family: Literal["mitutoyo", "sylvac"] = "mitutoyo"


class SimRobotOptions(BaseModel):
    """``robot: {driver: sim, ...}`` in a rig YAML."""

    model_config = ConfigDict(extra="forbid")
    twin: StrictStr = "main"
    tolerance: _Positive = 1e-6
    poll: _Positive = 0.01
    counts_per_rev: list[Annotated[StrictInt, Field(gt=0)]] | None = Field(
        default=None, min_length=6, max_length=6)


#: the twin's protective stops, a controller fault on either path (in-process, CANopen)
PROTECTIVE_STOPS = frozenset({"collision", "saturated"})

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


def display_value(value: float, family: str = "mitutoyo") -> float:
    """What a digital indicator of ``family`` reports for ``value`` m: the value of its
    data frame (mm with 3 decimals), so that the in-process indicator and a serial
    driver reading the emulator agree to the last bit."""
    if family == "mitutoyo":
        return decode_mitutoyo(encode_mitutoyo(value))
    if family == "sylvac":
        return decode_sylvac(encode_sylvac(value))
    raise ConfigError(f"sim indicator: frame_family must be mitutoyo or sylvac, got {family!r}")


def twin_reading(twin: Twin, sample_period: float) -> tuple[float, str, str | None]:
    """One indicator reading of the twin: ``sample_period`` s of simulation, the last
    10 ms averaged (:meth:`Twin.indicator_value`). Value m, contact status, face."""
    window = max(1, round(0.01 / twin.dt))
    rest = sample_period - window * twin.dt
    if rest > 0:
        twin.step(rest)
    value, contact = twin.indicator_value(window)
    return value, contact.status, contact.face


def settle_move(twin: Twin, target: np.ndarray,
                read_q: Callable[[], tuple[np.ndarray, np.ndarray]], tolerance: float,
                poll: float, timeout: float = 60.0) -> str:
    """Step the twin in ``poll`` s until the encoders (``read_q()``) are within
    ``tolerance`` rad of ``target`` and stationary, or a protective stop, or
    ``timeout``: the loop of :meth:`drivers.base.RobotLink.move_to`, so that a move
    commanded through the CANopen emulator steps the twin exactly as in-process."""
    t_end = twin.time + timeout
    while True:
        q, dq = read_q()
        if twin.flags & PROTECTIVE_STOPS:
            return "fault"
        if np.max(np.abs(q - target)) <= tolerance and np.all(np.abs(dq) < 1e-4):
            return "reached"
        if twin.time >= t_end:
            twin.halt()
            return "timeout"
        twin.step(poll)


class SimIndicator(Indicator):
    """The twin's dial indicator. A reading takes ``sample_period`` s of simulation and
    reports what the display's data frame would carry (``frame_family``)."""

    backend = "sim"

    def __init__(self, twin: Twin, sample_period: float = 0.02,
                 frame_family: str = "mitutoyo") -> None:
        # a free plunger reads 0 +- noise: small negative values are real readings
        super().__init__(range_m=(-1e-4, PLUNGER_RANGE), resolution_m=1e-6,
                         clock=lambda: twin.time, sleep=twin.step)
        self.twin = twin
        self.sample_period = sample_period
        self.frame_family = frame_family
        display_value(0.0, frame_family)  # an unknown family fails at construction
        self.last_status = "no contact"

    def _open_device(self) -> None:
        pass

    def _close_device(self) -> None:
        pass

    def _read_frame(self, deadline: float) -> tuple[float, bytes, float | None]:
        value, status, face = twin_reading(self.twin, self.sample_period)
        value = display_value(value, self.frame_family)
        self.last_status = status
        # the twin knows which face the ball touches: kept in the raw frame (evaluation)
        raw = f"{value * 1e3:+.4f} {status} {face or '-'}".encode()
        return value, raw, self.twin.time

    def _info(self) -> DeviceInfo:
        return DeviceInfo(backend="sim", model="twin dial indicator (12.7 mm, 1.0-1.5 N)",
                          port="in-process",
                          details={"range_mm": [v * 1e3 for v in self.range_m],
                                   **self.twin.describe()})


class SimRobotLink(RobotLink):
    """The twin's robot controller: position servos following a trapezoidal move.

    With ``counts_per_rev`` it works in encoder counts like a real controller: targets,
    profile speeds and accelerations and the reported angles are whole counts (the
    CANopen link's arithmetic), so a session in-process and one through the CANopen
    emulator command the twin identically. The limits (acceleration included) are
    checked by :class:`drivers.base.RobotLink` before the twin gets a command, as on the
    CANopen link."""

    backend = "sim"

    def __init__(self, twin: Twin, limits: Limits, tolerance: float = 1e-6,
                 poll: float = 0.01, counts_per_rev: list[float] | None = None) -> None:
        super().__init__(limits=limits, tolerance=tolerance, clock=lambda: twin.time,
                         sleep=twin.step, poll=poll)
        self.twin = twin
        self.cpr = None if counts_per_rev is None else np.asarray(counts_per_rev, dtype=float)
        if self.cpr is not None and (self.cpr.shape != (6,) or np.any(self.cpr <= 0)):
            raise ConfigError(f"robot.counts_per_rev: expected 6 positive counts per "
                              f"revolution, got {counts_per_rev}")

    def _connect(self) -> None:
        pass

    def _disconnect(self) -> None:
        pass

    def _enable(self) -> None:
        pass

    def _disable(self) -> None:
        self.twin.halt()

    def encoder(self) -> tuple[np.ndarray, np.ndarray]:
        """Angles (rad, whole counts with ``counts_per_rev``) and rates of the motors."""
        q, dq = self.twin.joint_state()
        if self.cpr is not None:
            q = to_rad(to_counts(q, self.cpr), self.cpr)
        return q, dq

    def _read_state(self) -> JointState:
        q, dq = self.encoder()
        flags = set(self.twin.flags)
        if flags & PROTECTIVE_STOPS:
            flags.add("fault")
        return JointState(q=q, dq=dq, time=self.twin.time, flags=frozenset(flags))

    def _send_target(self, q: np.ndarray, speed: np.ndarray, accel: np.ndarray) -> None:
        if self.cpr is not None:
            q = to_rad(to_counts(q, self.cpr), self.cpr)
            speed = to_rad(speed_counts(speed, self.cpr), self.cpr)
            accel = to_rad(accel_counts(accel, self.cpr, f"{self.name}: move_to"), self.cpr)
        self.twin.command(q, speed, accel)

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
