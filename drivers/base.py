"""The hardware interfaces: :class:`Indicator` and :class:`RobotLink`.

Template methods (python-can's ``BusABC.recv`` / ``_recv_internal``): the public methods
here own the lifecycle checks, timeouts, retries after a bad frame, range checks, the
joint / speed / acceleration limits and time-stamping once; a backend implements only
the small ``_``-methods that move bytes. Time is passed in:
every device takes a ``clock`` (seconds, monotonic) and a ``sleep``, so the twin can run
them on simulation time and tests are deterministic.

Lifecycle (ros2_control): a device is created closed; ``open()`` (indicator) or
``configure()`` (robot link) brings the link up; a robot link then refuses motion until
``activate()``. ``close()`` is idempotent; ``with`` works; a device garbage-collected
while open warns.
"""

from __future__ import annotations

import enum
import math
import time
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import ConfigError, DataError
from calib.robot import INDICATOR_TRAVEL
from drivers.errors import (
    BadFrame,
    DeviceError,
    DeviceTimeout,
    ErrorFrame,
    RangeError,
    RetriesExhausted,
    SafetyError,
)

FloatArray = NDArray[np.float64]
Clock = Callable[[], float]
Sleep = Callable[[float], None]
#: joints of the robots dialcal drives (limits, joint states)
N_JOINTS = 6


@dataclass(frozen=True)
class Reading:
    """One indicator reading.

    Attributes:
        value: displacement in metres (positive = plunger pushed in).
        host_time: s, the clock of the host when the frame was complete.
        device_time: s from the device, if it sends one.
        raw: the frame bytes as received.
    """

    value: float
    host_time: float
    raw: bytes
    device_time: float | None = None


def check_timeout(timeout: float, where: str) -> float:
    """``timeout`` (s) if finite and positive, else DataError naming ``where`` (a NaN
    deadline is never reached: a silent device would be waited for forever)."""
    try:
        value = float(timeout)
    except (TypeError, ValueError):
        raise DataError(f"{where}: expected a timeout in seconds, got {timeout!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise DataError(f"{where}: expected a finite, positive timeout in seconds, got "
                        f"{timeout!r}")
    return value


@dataclass(frozen=True)
class DeviceInfo:
    """What a device says about itself (plus what its configuration says)."""

    backend: str
    model: str
    port: str
    details: dict[str, Any] = field(default_factory=dict)


class _Lifecycle:
    """Idempotent close, context manager, warning when dropped open."""

    _open = False
    name = "device"

    def __enter__(self) -> Any:
        self.open()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def open(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def close(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def __del__(self) -> None:
        if getattr(self, "_open", False):
            warnings.warn(f"{self.name} was not closed", ResourceWarning, stacklevel=1)


class Indicator(_Lifecycle, ABC):
    """A dial indicator. Backends implement ``_open``, ``_close``, ``_read_frame``.

    Args:
        range_m: (min, max) measuring range in metres; readings outside raise RangeError.
        resolution_m: the display resolution (m).
        retries: how many times one :meth:`read` reads again after a frame that does
            not decode (a request-mode device is asked again), within its timeout.
        clock, sleep: time source and wait (default: wall clock).
    """

    backend = "abstract"

    def __init__(self, *, range_m: tuple[float, float] = (0.0, INDICATOR_TRAVEL),
                 resolution_m: float = 1e-6, retries: int = 2,
                 clock: Clock = time.monotonic, sleep: Sleep = time.sleep) -> None:
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise DataError(f"indicator retries: expected a whole number >= 0, got {retries!r}")
        self.range_m = (float(range_m[0]), float(range_m[1]))
        self.resolution_m = float(resolution_m)
        self.retries = retries
        #: frames that did not decode, over the life of the device (diagnostics)
        self.garbage = 0
        self.clock = clock
        self.sleep = sleep
        self._open = False
        self.name = f"indicator ({self.backend})"

    # ---- lifecycle
    def open(self) -> None:
        """Bring the link up (no-op when already open)."""
        if not self._open:
            self._open_device()
            self._open = True

    def close(self) -> None:
        """Close the link; safe to call twice."""
        if self._open:
            self._open = False
            self._close_device()

    @property
    def is_open(self) -> bool:
        return self._open

    # ---- the template
    def read(self, timeout: float = 1.0) -> Reading:
        """The next fresh reading (stale frames already buffered are discarded).

        A frame that does not decode (the backend raises :class:`BadFrame`) is answered
        by reading again, at most ``retries`` times and within ``timeout`` s in all
        (python-can's ``BusABC.recv`` and pyserial's read loops own their timeouts the
        same way); an error frame of the device (ErrorFrame) is raised at once.

        Raises DeviceTimeout past ``timeout`` s with no frame at all, RetriesExhausted
        (a ProtocolError, with the frames seen) when no attempt gave a valid frame,
        ErrorFrame on the device's error frames, RangeError outside ``range_m``,
        LinkLost when the port goes away, DataError for a timeout that is not a finite,
        positive number of seconds.
        """
        if not self._open:
            raise DeviceError(f"{self.name}: read() on a closed device: call open() first")
        timeout = check_timeout(timeout, f"{self.name}: read(timeout)")
        deadline = self.clock() + timeout
        bad: list[bytes] = []
        while True:
            try:
                value, raw, device_time = self._read_frame(deadline)
                break
            except ErrorFrame:
                raise
            except BadFrame as err:
                self.garbage += 1
                bad.append(err.frame)
                if len(bad) > self.retries:
                    raise RetriesExhausted(
                        f"{self.name}: {len(bad)} frames in a row did not decode (1 read + "
                        f"{self.retries} retries): {bad!r}", bad) from err
            except DeviceTimeout as err:
                if not bad:
                    raise
                raise RetriesExhausted(
                    f"{self.name}: no valid frame within {timeout:g} s; the "
                    f"{len(bad)} frame(s) that came did not decode: {bad!r}", bad) from err
        lo, hi = self.range_m
        if not lo <= value <= hi:
            raise RangeError(f"{self.name}: reading {value * 1e3:.4f} mm outside the range "
                             f"{lo * 1e3:g}..{hi * 1e3:g} mm (plunger saturated or free?)")
        return Reading(value=value, host_time=self.clock(), raw=raw, device_time=device_time)

    def zero(self) -> None:
        """Set the present position as zero, where the device supports it."""
        if not self._open:
            raise DeviceError(f"{self.name}: zero() on a closed device")
        self._zero()

    def info(self) -> DeviceInfo:
        """Identity of the device and the link."""
        return self._info()

    # ---- backend hooks
    @abstractmethod
    def _open_device(self) -> None: ...

    @abstractmethod
    def _close_device(self) -> None: ...

    @abstractmethod
    def _read_frame(self, deadline: float) -> tuple[float, bytes, float | None]:
        """One attempt: (value m, raw frame, device time or None) of the first frame
        completed before ``deadline``; :class:`BadFrame` if that frame does not decode,
        ErrorFrame for the device's error frame, DeviceTimeout for none at all. Retries
        are the template's (:meth:`read`), not the backend's."""

    def _zero(self) -> None:
        raise DeviceError(f"{self.name}: this device cannot be zeroed from the host")

    @abstractmethod
    def _info(self) -> DeviceInfo: ...


# ------------------------------------------------------------------------------ robot
class LinkState(enum.Enum):
    """ros2_control-like states of a robot link."""

    UNCONFIGURED = "unconfigured"
    CONFIGURED = "configured"   # link up, state readable, motion refused
    ACTIVE = "active"           # motion accepted
    FAULT = "fault"


@dataclass(frozen=True)
class JointState:
    """Joint angles (6,) rad, velocities (6,) rad/s, host time s, status flags."""

    q: FloatArray
    dq: FloatArray
    time: float
    flags: frozenset[str] = frozenset()


@dataclass(frozen=True)
class Limits:
    """Motion limits, checked before anything is sent (rad, rad/s, rad/s^2).

    ``accel_max`` bounds the profile acceleration AND deceleration of every move (the
    CiA 402 objects 0x6083 / 0x6084 a link writes per axis)."""

    q_min: FloatArray
    q_max: FloatArray
    speed_max: FloatArray
    accel_max: FloatArray

    def check_target(self, q: FloatArray, where: str) -> None:
        """SafetyError naming the joint if a target is outside the joint range."""
        q = np.asarray(q, dtype=float)
        if q.shape != self.q_min.shape or not np.all(np.isfinite(q)):
            raise SafetyError(f"{where}: expected {self.q_min.size} finite joint angles, "
                              f"got {np.asarray(q).tolist()}")
        bad = np.flatnonzero((q < self.q_min) | (q > self.q_max))
        if bad.size:
            j = int(bad[0])
            raise SafetyError(
                f"{where}: joint {j + 1} target {np.degrees(q[j]):.3f} deg is outside its "
                f"limits [{np.degrees(self.q_min[j]):.3f}, {np.degrees(self.q_max[j]):.3f}] "
                "deg; nothing was sent")

    def check_speed(self, speed: FloatArray, where: str) -> None:
        """SafetyError if a speed (per joint or scalar, rad/s) exceeds the limits."""
        sp = np.broadcast_to(np.asarray(speed, dtype=float), self.speed_max.shape)
        if not np.all(np.isfinite(sp)) or np.any(sp <= 0):
            raise SafetyError(f"{where}: speed must be positive and finite, got {sp.tolist()}")
        bad = np.flatnonzero(sp > self.speed_max * (1 + 1e-12))
        if bad.size:
            j = int(bad[0])
            raise SafetyError(
                f"{where}: joint {j + 1} speed {np.degrees(sp[j]):.3f} deg/s exceeds its limit "
                f"{np.degrees(self.speed_max[j]):.3f} deg/s; nothing was sent")

    def profile_accel(self, accel: float | FloatArray | None, where: str) -> FloatArray:
        """The acceleration (6,) rad/s^2 a move commands, checked: ``accel`` (scalar or
        per joint) where given, else the limit itself (the rig's ``accel_deg_s2``).
        SafetyError naming the joint if it is not positive and finite or exceeds its
        limit."""
        if accel is None:
            return self.accel_max.astype(float).copy()
        acc = np.broadcast_to(np.asarray(accel, dtype=float), self.accel_max.shape)
        if not np.all(np.isfinite(acc)) or np.any(acc <= 0):
            raise SafetyError(f"{where}: acceleration must be positive and finite, got "
                              f"{np.degrees(acc).tolist()} deg/s^2; nothing was sent")
        bad = np.flatnonzero(acc > self.accel_max * (1 + 1e-12))
        if bad.size:
            j = int(bad[0])
            raise SafetyError(
                f"{where}: joint {j + 1} acceleration {np.degrees(acc[j]):.3f} deg/s^2 "
                f"exceeds its limit {np.degrees(self.accel_max[j]):.3f} deg/s^2; nothing "
                "was sent")
        return acc.astype(float).copy()


def move_time(q0: FloatArray, q1: FloatArray, speed: FloatArray, accel: FloatArray
              ) -> FloatArray:
    """Duration (N,) s of synchronised trapezoidal joint moves q0 -> q1 ((N, 6) or (6,)
    rad) within per-joint ``speed`` (6,) rad/s and ``accel`` (6,) rad/s^2: every joint
    takes the time of the slowest one's trapezoid (a triangle when the move is too short
    to reach the speed). What the twin's controller does (:mod:`sim.trajectory`), and
    what a program's tour is planned on (:func:`rig.program.assemble`)."""
    dq = np.abs(np.atleast_2d(np.asarray(q1, dtype=float) - np.asarray(q0, dtype=float)))
    t_acc = speed / accel
    t_j = np.where(dq > speed * t_acc, dq / speed + t_acc, 2 * np.sqrt(dq / accel))
    return np.asarray(t_j.max(axis=1) if dq.shape[1] else np.zeros(dq.shape[0]))


def limits_from_options(options: dict[str, Any], where: str = "limits") -> Limits:
    """Limits from rig-YAML degrees: ``joint_limits_deg`` (six [min, max] pairs),
    ``speed_deg_s`` and ``accel_deg_s2`` (six each); ConfigError naming ``where``.

    Here, not in a backend module: loading a rig must not import any backend's library
    (python-can, canopen, pyserial) that the rig does not use."""
    try:
        lim = np.radians(np.asarray(options["joint_limits_deg"], dtype=float))
        speed = np.radians(np.asarray(options["speed_deg_s"], dtype=float))
        accel = np.radians(np.asarray(options["accel_deg_s2"], dtype=float))
    except KeyError as err:
        raise ConfigError(f"{where}: missing key {err.args[0]} (needs joint_limits_deg, "
                          "speed_deg_s, accel_deg_s2)") from None
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{where}: {err}") from None
    if lim.shape != (N_JOINTS, 2) or speed.shape != (N_JOINTS,) or accel.shape != (N_JOINTS,):
        raise ConfigError(f"{where}: expected six [min, max] pairs and six speeds and "
                          "accelerations")
    return Limits(q_min=lim[:, 0], q_max=lim[:, 1], speed_max=speed, accel_max=accel)


@dataclass(frozen=True)
class MoveResult:
    """How a move ended: 'reached', 'fault' or 'timeout', with the last state."""

    outcome: str
    state: JointState
    message: str = ""

    @property
    def reached(self) -> bool:
        return self.outcome == "reached"


class RobotLink(_Lifecycle, ABC):
    """The robot controller. Backends implement ``_connect``, ``_disconnect``,
    ``_enable``, ``_disable``, ``_read_state``, ``_send_target``, ``_send_stop``.

    Args:
        limits: joint range, speed and acceleration limits (checked here, before
            sending; a backend gets only a checked target, speed and acceleration).
        tolerance: joint distance (rad) that counts as the target reached.
        clock, sleep: time source and wait.
    """

    backend = "abstract"

    def __init__(self, *, limits: Limits, tolerance: float = 1e-5,
                 clock: Clock = time.monotonic, sleep: Sleep = time.sleep,
                 poll: float = 0.01) -> None:
        self.limits = limits
        self.tolerance = tolerance
        self.clock = clock
        self.sleep = sleep
        self.poll = poll
        self.state = LinkState.UNCONFIGURED
        self._open = False
        self.name = f"robot link ({self.backend})"

    # ---- lifecycle
    def configure(self) -> None:
        """Link up: joint state readable, motion still refused."""
        if self.state is LinkState.UNCONFIGURED:
            self._connect()
            self._open = True
            self.state = LinkState.CONFIGURED

    def activate(self) -> None:
        """Enable the drives: motion accepted from now on."""
        self.configure()
        if self.state is LinkState.FAULT:
            raise DeviceError(f"{self.name}: in fault; close and configure again")
        if self.state is not LinkState.ACTIVE:
            self._enable()
            self.state = LinkState.ACTIVE

    def deactivate(self) -> None:
        """Disable the drives (motion refused again)."""
        if self.state is LinkState.ACTIVE:
            self._disable()
            self.state = LinkState.CONFIGURED

    def open(self) -> None:
        self.configure()

    def close(self) -> None:
        """Stop, disable and disconnect; safe to call twice."""
        if self.state is LinkState.UNCONFIGURED:
            return
        try:
            if self.state is LinkState.ACTIVE:
                try:
                    self._send_stop()
                finally:
                    self._disable()
        finally:
            self.state = LinkState.UNCONFIGURED
            self._open = False
            self._disconnect()

    # ---- state
    def joint_state(self) -> JointState:
        """Joint angles, velocities, time and flags."""
        if self.state is LinkState.UNCONFIGURED:
            raise DeviceError(f"{self.name}: joint_state() before configure()")
        return self._read_state()

    def is_stationary(self, speed_tol: float = 1e-4) -> bool:
        """All joint speeds below ``speed_tol`` rad/s."""
        return bool(np.all(np.abs(self.joint_state().dq) < speed_tol))

    # ---- motion (checks first, then the backend)
    def move_to(self, q: FloatArray, speed: float | FloatArray, timeout: float = 60.0,
                wait: bool = True, accel: float | FloatArray | None = None) -> MoveResult:
        """Move to joint angles q (6,) rad at ``speed`` rad/s and ``accel`` rad/s^2
        (each scalar or per joint; ``accel`` None = the limits' ``accel_max``), the
        acceleration used for both speeding up and braking.

        Refused with SafetyError before anything is sent when the link is not active or
        a target, speed or acceleration breaks a limit. With ``wait``, returns when the
        target is reached (within ``tolerance`` and stationary), on a fault, or at
        ``timeout`` s.
        """
        where = f"{self.name}: move_to"
        if self.state is not LinkState.ACTIVE:
            raise SafetyError(f"{where}: refused, the link is {self.state.value} "
                              "(activate() first); nothing was sent")
        try:
            timeout = check_timeout(timeout, f"{where}(timeout)")
        except DataError as err:
            raise SafetyError(f"{err}; nothing was sent") from None
        q = np.asarray(q, dtype=float)
        self.limits.check_target(q, where)
        self.limits.check_speed(np.asarray(speed, dtype=float), where)
        acc = self.limits.profile_accel(accel, where)
        self._send_target(q, np.broadcast_to(np.asarray(speed, dtype=float),
                                             q.shape).astype(float), acc)
        if not wait:
            return MoveResult("sent", self._read_state())
        deadline = self.clock() + timeout
        while True:
            st = self._read_state()
            if "fault" in st.flags:
                self.state = LinkState.FAULT
                return MoveResult("fault", st, f"{where}: controller fault {sorted(st.flags)}")
            if np.max(np.abs(st.q - q)) <= self.tolerance and np.all(np.abs(st.dq) < 1e-4):
                return MoveResult("reached", st)
            if self.clock() >= deadline:
                self._send_stop()
                return MoveResult("timeout", st, f"{where}: target not reached in {timeout} s")
            self.sleep(self.poll)

    def jog(self, dq: FloatArray, speed: float | FloatArray, timeout: float = 30.0,
            accel: float | FloatArray | None = None) -> MoveResult:
        """Relative move by dq (6,) rad from the present angles (see :meth:`move_to`)."""
        return self.move_to(self.joint_state().q + np.asarray(dq, dtype=float), speed, timeout,
                            accel=accel)

    def stop(self) -> None:
        """Stop motion now (allowed in any configured state)."""
        if self.state is not LinkState.UNCONFIGURED:
            self._send_stop()

    def info(self) -> DeviceInfo:
        return self._info()

    # ---- backend hooks
    @abstractmethod
    def _connect(self) -> None: ...

    @abstractmethod
    def _disconnect(self) -> None: ...

    @abstractmethod
    def _enable(self) -> None: ...

    @abstractmethod
    def _disable(self) -> None: ...

    @abstractmethod
    def _read_state(self) -> JointState: ...

    @abstractmethod
    def _send_target(self, q: FloatArray, speed: FloatArray, accel: FloatArray) -> None:
        """Command the move: targets q (6,) rad, profile speeds (6,) rad/s, profile
        acceleration = deceleration (6,) rad/s^2, all already checked."""

    @abstractmethod
    def _send_stop(self) -> None: ...

    @abstractmethod
    def _info(self) -> DeviceInfo: ...


def to_counts(q: FloatArray, counts_per_rev: FloatArray) -> FloatArray:
    """Joint angles (6,) rad -> whole encoder counts (as floats). The one formula every
    counts-based backend and emulator uses, so that a twin behind the CANopen link and
    the twin in-process see bit-identical commands."""
    return np.round(np.asarray(q, dtype=float) * counts_per_rev / (2 * np.pi))


def to_rad(counts: FloatArray, counts_per_rev: FloatArray) -> FloatArray:
    """Encoder counts (6,) -> joint angles rad (see :func:`to_counts`)."""
    return np.asarray(counts, dtype=float) * (2 * np.pi) / counts_per_rev


def speed_counts(speed: FloatArray, counts_per_rev: FloatArray) -> FloatArray:
    """Joint speeds rad/s -> whole counts/s, at least 1 (a profile velocity), rounded
    DOWN so that what a link writes never exceeds a checked speed limit."""
    return np.maximum(1, np.floor(np.asarray(speed, dtype=float) * counts_per_rev
                                  / (2 * np.pi)))


def accel_counts(accel: FloatArray, counts_per_rev: FloatArray, where: str = "move"
                 ) -> FloatArray:
    """Joint accelerations rad/s^2 -> whole counts/s^2 (a profile acceleration or
    deceleration), rounded DOWN so that what a link writes never exceeds a checked
    limit. SafetyError if that leaves less than one count/s^2 (below the controller's
    resolution)."""
    counts = np.floor(np.asarray(accel, dtype=float) * counts_per_rev / (2 * np.pi))
    if np.any(counts < 1):
        j = int(np.flatnonzero(counts < 1)[0])
        raise SafetyError(f"{where}: joint {j + 1} acceleration "
                          f"{np.degrees(np.asarray(accel, dtype=float)[j]):.3g} deg/s^2 is "
                          "below one encoder count/s^2; nothing was sent")
    return counts
