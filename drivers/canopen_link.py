"""The robot-controller link over CANopen (python-can + canopen), CiA 402 multi-axis.

- Joint positions arrive by TPDO1-3 (:mod:`drivers.canopen_od`); velocities are the
  difference of successive position PDOs over host time.
- Targets go by RPDO1-3; profile velocities, accelerations, decelerations (0x6081,
  0x6083, 0x6084, all written before every move), modes and controlwords by SDO. A move
  is the CiA 402 profile-position handshake: targets, then controlword new-set-point
  (bit 4, with bit 5 "change immediately") set and cleared on every axis.
- The heartbeat is consumed: no heartbeat for 3 periods = link lost: the driver sends
  a halt (best effort), goes to FAULT and raises :class:`drivers.errors.LinkLost`.
- EMCY messages surface as a 'fault' flag (and their codes) in the joint state.
- ``activate()`` walks the CiA 402 state machine of every axis (fault reset if needed,
  shutdown, switch on, enable operation), checking the statusword at each step.

Units: ``counts_per_rev`` per axis, converted in :meth:`CanopenRobotLink.to_counts` /
:meth:`CanopenRobotLink.to_rad` only; accelerations in whole counts/s^2, rounded down
(:func:`drivers.base.accel_counts`), so the written value never exceeds the checked limit.

Options (the rig YAML's ``robot:`` block) are validated by :class:`CanopenOptions`.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path
from typing import Annotated, Any

import canopen
import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StrictFloat,
    StrictInt,
    StrictStr,
)

from calib.errors import ConfigError
from drivers.base import (
    Clock,
    DeviceInfo,
    JointState,
    Limits,
    RobotLink,
    Sleep,
    accel_counts,
    speed_counts,
    to_counts,
    to_rad,
)
from drivers.canopen_od import (
    CONTROLWORD,
    MODE,
    N_AXES,
    PROFILE_ACCELERATION,
    PROFILE_DECELERATION,
    PROFILE_POSITION,
    PROFILE_VELOCITY,
    STATUSWORD,
    index,
)
from drivers.errors import DeviceError, DeviceTimeout, LinkLost

PositiveSeconds = Annotated[StrictFloat, Field(gt=0, allow_inf_nan=False)]

#: CAN bit rates of CiA 301 (and CiA 102's bit timing table), bit/s; a CANopen node
#: runs at one of these (a typo such as 1_000_000 or 100000 0 is caught at load).
CAN_BITRATES = (10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000,
                1_000_000)
#: 0x1017 producer heartbeat time is UNSIGNED16 ms; 0 would switch it off, and the
#: link needs it (3 missed periods = link lost).
HEARTBEAT_MS_MAX = 0xFFFF
#: Target position 0x607A is INTEGER32 counts: a joint two turns either way (the robot
#: file's joint-limit bound, 720 deg) must fit, so counts_per_rev <= 2**29.
COUNTS_PER_REV_MAX = 2**29


def _can_bitrate(v: int) -> int:
    if v not in CAN_BITRATES:
        raise ValueError(f"expected a CAN bit rate of CiA 301 (bit/s): "
                         f"{', '.join(map(str, CAN_BITRATES))}")
    return v


class CanopenOptions(BaseModel):
    """``robot: {driver: canopen, ...}`` in a rig YAML (strict: a quoted or boolean
    number is refused, so ``node_id: one`` or ``heartbeat_ms: yes`` name their key)."""

    model_config = ConfigDict(extra="forbid")
    counts_per_rev: list[Annotated[StrictInt, Field(gt=0, le=COUNTS_PER_REV_MAX)]] = Field(
        min_length=N_AXES, max_length=N_AXES)
    interface: StrictStr = "virtual"
    channel: StrictStr = "dialcal"
    node_id: Annotated[StrictInt, Field(ge=1, le=127)] = 1
    heartbeat_ms: Annotated[StrictInt, Field(ge=1, le=HEARTBEAT_MS_MAX)] = 100
    bitrate: Annotated[StrictInt, AfterValidator(_can_bitrate)] | None = None
    sdo_timeout: PositiveSeconds = 0.5
    state_timeout: PositiveSeconds = 1.0
    tolerance: PositiveSeconds = 1e-5  # rad; the same constraints as a duration
    eds: StrictStr | None = None

EDS = Path(__file__).resolve().parents[1] / "configs" / "canopen" / "robot_controller.eds"
CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE, CW_FAULT_RESET = 0x0006, 0x0007, 0x000F, 0x0080
CW_NEW_SETPOINT, CW_IMMEDIATE, CW_HALT = 0x0010, 0x0020, 0x0100
STATE_MASK = 0x006F
SW_READY, SW_SWITCHED_ON, SW_ENABLED = 0x0021, 0x0023, 0x0027
SW_FAULT = 0x0008


class CanopenRobotLink(RobotLink):
    """A six-axis CiA 402 controller on a CAN bus.

    Args:
        limits: motion limits (checked in :class:`drivers.base.RobotLink`).
        counts_per_rev: encoder counts per joint revolution, six values.
        interface, channel, bitrate: python-can bus ('virtual' in tests).
        node_id: the controller's node id.
        heartbeat_ms: the controller's heartbeat period (0x1017); 3 missed = link lost.
        sdo_timeout: s per SDO transfer.
        state_timeout: s for each CiA 402 state transition on activate.
    """

    backend = "canopen"

    def __init__(self, *, limits: Limits, counts_per_rev: list[int], interface: str = "virtual",
                 channel: str = "dialcal", node_id: int = 1, heartbeat_ms: int = 100,
                 bitrate: int | None = None, sdo_timeout: float = 0.5,
                 state_timeout: float = 1.0, tolerance: float = 1e-5,
                 eds: str | None = None, clock: Clock = time.monotonic,
                 sleep: Sleep = time.sleep) -> None:
        super().__init__(limits=limits, tolerance=tolerance, clock=clock, sleep=sleep)
        cpr = np.asarray(counts_per_rev, dtype=float)
        if cpr.shape != (N_AXES,) or np.any(cpr <= 0):
            raise ConfigError(f"robot.counts_per_rev: expected {N_AXES} positive counts per "
                              f"revolution, got {counts_per_rev}")
        self.counts_per_rev = cpr
        self.interface, self.channel, self.bitrate = interface, channel, bitrate
        self.node_id = int(node_id)
        self.heartbeat_s = heartbeat_ms / 1000.0
        self.sdo_timeout = sdo_timeout
        self.state_timeout = state_timeout
        self.eds = eds or str(EDS)
        self.network: Any = None
        self.node: Any = None
        self._lock = threading.Lock()
        self._counts = np.zeros(N_AXES)
        self._fresh = np.zeros(3, dtype=bool)
        self._pdo_time = 0.0
        self._prev: tuple[float, np.ndarray] | None = None
        self._dq = np.zeros(N_AXES)
        self._last_heartbeat: float | None = None
        self._emcy: list[int] = []
        self.where = f"node {self.node_id} on {interface}:{channel}"

    # ---- unit conversion, in one place
    def to_counts(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (6,) rad -> encoder counts (rounded)."""
        return to_counts(q, self.counts_per_rev)

    def to_rad(self, counts: np.ndarray) -> np.ndarray:
        """Encoder counts (6,) -> joint angles rad."""
        return to_rad(counts, self.counts_per_rev)

    # ---- callbacks (notifier thread)
    def _on_tpdo(self, k: int) -> Any:
        def handler(can_id: int, data: bytearray, timestamp: float) -> None:
            a, b = struct.unpack("<ii", bytes(data[:8]))
            now = self.clock()
            with self._lock:
                self._counts[2 * k], self._counts[2 * k + 1] = a, b
                self._fresh[k] = True
                if self._fresh.all():
                    self._fresh[:] = False
                    if self._prev is not None and now > self._prev[0]:
                        self._dq = (self.to_rad(self._counts) - self.to_rad(self._prev[1])) \
                            / (now - self._prev[0])
                    self._prev = (now, self._counts.copy())
                    self._pdo_time = now
        return handler

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self._last_heartbeat = self.clock()

    def _on_emcy(self, entry: Any) -> None:
        with self._lock:
            if entry.code:
                self._emcy.append(int(entry.code))

    # ---- RobotLink hooks
    def _connect(self) -> None:
        try:
            od = canopen.import_od(self.eds, node_id=self.node_id)
        except Exception as err:  # the EDS is a configuration file
            raise ConfigError(f"robot.eds {self.eds}: cannot load: {err}") from err
        net = canopen.Network()
        net.NOTIFIER_CYCLE = 0.05  # so that a disconnect does not wait a whole second
        kwargs: dict[str, Any] = {"interface": self.interface, "channel": self.channel}
        if self.bitrate:
            kwargs["bitrate"] = self.bitrate
        try:
            net.connect(**kwargs)
        except Exception as err:
            raise DeviceError(f"robot link: cannot open CAN bus {self.interface}:{self.channel}: "
                              f"{err}") from err
        self.network = net
        self.node = net.add_node(self.node_id, od)
        self.node.sdo.RESPONSE_TIMEOUT = self.sdo_timeout
        for k in range(3):
            net.subscribe(0x180 + 0x100 * k + self.node_id, self._on_tpdo(k))
        net.subscribe(0x700 + self.node_id, self._on_heartbeat)
        self.node.emcy.add_callback(self._on_emcy)
        # the controller must be alive: a heartbeat and a full set of positions
        deadline = self.clock() + 3 * self.heartbeat_s + 0.05
        while self._last_heartbeat is None or self._pdo_time == 0.0:
            if self.clock() >= deadline:
                self._disconnect()
                got = "no heartbeat" if self._last_heartbeat is None else "no position PDOs"
                raise LinkLost(f"robot link: {got} from {self.where} within "
                               f"{3 * self.heartbeat_s:.2f} s (3 heartbeat periods)")
            self.sleep(0.005)

    def _disconnect(self) -> None:
        net, self.network = self.network, None
        if net is not None:
            try:
                net.disconnect()
            except Exception:  # already gone
                pass

    def _sdo_write(self, obj: int, axis: int, value: int) -> None:
        try:
            self.node.sdo[index(obj, axis)].raw = int(value)
        except canopen.SdoCommunicationError as err:
            self._check_heartbeat()
            raise DeviceTimeout(f"robot link: SDO write 0x{index(obj, axis):04X} (axis "
                                f"{axis + 1}) to {self.where}: {err}") from err
        except canopen.SdoAbortedError as err:
            raise DeviceError(f"robot link: {self.where} refused 0x{index(obj, axis):04X} "
                              f"(axis {axis + 1}) = {value}: {err}") from err

    def _sdo_read(self, obj: int, axis: int) -> int:
        try:
            return int(self.node.sdo[index(obj, axis)].raw)
        except canopen.SdoCommunicationError as err:
            self._check_heartbeat()
            raise DeviceTimeout(f"robot link: SDO read 0x{index(obj, axis):04X} (axis "
                                f"{axis + 1}) from {self.where}: {err}") from err

    def _walk(self, axis: int, command: int, want: int, what: str) -> None:
        self._sdo_write(CONTROLWORD, axis, command)
        deadline = self.clock() + self.state_timeout
        while True:
            sw = self._sdo_read(STATUSWORD, axis)
            if sw & STATE_MASK == want:
                return
            if self.clock() >= deadline:
                raise DeviceError(f"robot link: axis {axis + 1} did not reach '{what}' "
                                  f"(statusword 0x{sw:04X}, expected 0x{want:04X} in mask "
                                  f"0x{STATE_MASK:04X}) within {self.state_timeout} s")
            self.sleep(0.002)

    def _enable(self) -> None:
        with self._lock:
            self._emcy.clear()
        for a in range(N_AXES):
            self._sdo_write(MODE, a, PROFILE_POSITION)
            if self._sdo_read(STATUSWORD, a) & SW_FAULT:
                self._sdo_write(CONTROLWORD, a, 0)
                self._sdo_write(CONTROLWORD, a, CW_FAULT_RESET)
            self._walk(a, CW_SHUTDOWN, SW_READY, "ready to switch on")
            self._walk(a, CW_SWITCH_ON, SW_SWITCHED_ON, "switched on")
            self._walk(a, CW_ENABLE, SW_ENABLED, "operation enabled")

    def _disable(self) -> None:
        if self.network is None:
            return
        for a in range(N_AXES):
            try:
                self._sdo_write(CONTROLWORD, a, CW_SWITCH_ON)
            except DeviceError:
                break

    def _check_heartbeat(self) -> None:
        with self._lock:
            last = self._last_heartbeat
        if last is not None and self.clock() - last > 3 * self.heartbeat_s:
            age = self.clock() - last
            try:
                if self.network is not None:
                    self._halt_frames()
            finally:
                from drivers.base import LinkState

                self.state = LinkState.FAULT
            raise LinkLost(f"robot link: no heartbeat from {self.where} for {age:.3f} s "
                           f"(> 3 periods of {self.heartbeat_s:.3f} s); halt sent, motion "
                           "stopped")

    def _read_state(self) -> JointState:
        self._check_heartbeat()
        with self._lock:
            counts = self._counts.copy()
            dq = self._dq.copy()
            emcy = list(self._emcy)
        flags = {"fault"} | {f"emcy:0x{c:04X}" for c in emcy} if emcy else set()
        return JointState(q=self.to_rad(counts), dq=dq, time=self.clock(),
                          flags=frozenset(flags))

    def _send_target(self, q: np.ndarray, speed: np.ndarray, accel: np.ndarray) -> None:
        counts = self.to_counts(q).astype(np.int64)
        vel = speed_counts(speed, self.counts_per_rev).astype(np.int64)
        acc = accel_counts(accel, self.counts_per_rev, f"{self.name}: move_to").astype(np.int64)
        self._check_heartbeat()
        for a in range(N_AXES):
            self._sdo_write(PROFILE_VELOCITY, a, int(vel[a]))
            self._sdo_write(PROFILE_ACCELERATION, a, int(acc[a]))
            self._sdo_write(PROFILE_DECELERATION, a, int(acc[a]))
        for k in range(3):
            self.network.send_message(0x200 + 0x100 * k + self.node_id,
                                      struct.pack("<ii", int(counts[2 * k]),
                                                  int(counts[2 * k + 1])))
        for a in range(N_AXES):
            self._sdo_write(CONTROLWORD, a, CW_ENABLE | CW_NEW_SETPOINT | CW_IMMEDIATE)
        for a in range(N_AXES):
            self._sdo_write(CONTROLWORD, a, CW_ENABLE | CW_IMMEDIATE)
        # the controller starts moving at once; wait for the velocity estimate to follow
        with self._lock:
            self._prev = None

    def _halt_frames(self) -> None:
        # expedited SDO downloads of the halt bit, without waiting for answers
        for a in range(N_AXES):
            i = index(CONTROLWORD, a)
            self.network.send_message(0x600 + self.node_id,
                                      bytes([0x2B, i & 0xFF, i >> 8, 0]) +
                                      struct.pack("<H", CW_ENABLE | CW_HALT) + b"\0\0")

    def _send_stop(self) -> None:
        if self.network is None:
            return
        for a in range(N_AXES):
            self._sdo_write(CONTROLWORD, a, CW_ENABLE | CW_HALT)

    def _info(self) -> DeviceInfo:
        details: dict[str, Any] = {"node_id": self.node_id, "heartbeat_ms": self.heartbeat_s * 1e3,
                                   "counts_per_rev": self.counts_per_rev.tolist()}
        if self.node is not None and self.network is not None:
            try:
                details["vendor_id"] = hex(int(self.node.sdo[0x1018][1].raw))
                details["product_code"] = int(self.node.sdo[0x1018][2].raw)
            except Exception as err:
                details["identity_error"] = str(err)
        return DeviceInfo(backend="canopen", model="CiA 402 6-axis controller",
                          port=f"{self.interface}:{self.channel}", details=details)


def from_options(*, limits: Limits, **options: Any) -> CanopenRobotLink:
    """``driver: canopen`` (the registry validates ``options`` with
    :class:`CanopenOptions` and passes the rig's limits)."""
    return CanopenRobotLink(limits=limits, **options)
