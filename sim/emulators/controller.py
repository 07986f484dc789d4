"""A robot-controller emulator: one CANopen node (canopen ``LocalNode``) on a python-can
bus, CiA 402 multi-axis, with a simple joint motion model, heartbeat and EMCY.

Wire behaviour (see :mod:`drivers.canopen_od`): TPDO1-3 send the six position actual
values every ``period`` s; RPDO1-3 receive the six target positions; controlwords,
modes, profile velocities, accelerations and decelerations (0x6081 / 0x6083 / 0x6084)
arrive by SDO and drive a CiA 402 state machine per axis
(switch on disabled -> ready to switch on -> switched on -> operation enabled, fault and
fault reset). In profile-position mode a rising new-set-point bit (controlword bit 4)
starts a move to the target at the profile velocity; bit 8 (halt) stops.

Motion model: each axis moves at its profile velocity, speeding up at its profile
acceleration and braking at its profile deceleration (counts/s^2, as last written;
``accel`` until a master writes them), trapezoidal, no overshoot. The position source is
pluggable: ``position_source(axis_positions_counts) -> counts`` replaces the model's
positions, ``on_move(targets, velocities, accelerations)`` (counts, counts/s, counts/s^2;
the acceleration is the smaller of an axis's profile acceleration and deceleration, for a
symmetric trapezoid) / ``on_halt()`` hand the commands on, and
``fault_source()`` true (a protective stop of the twin) faults every axis with an EMCY
(see :mod:`sim.emulators.twin_bridge`).

Fault plan: ``silence_after`` s (heartbeat and PDOs stop: the link is lost),
``fault_on_move`` n (the n-th move, 1-based, ends in an EMCY and axis fault).

What it does NOT model: bus-off and error frames (python-can's virtual bus has none),
SYNC, node guarding, drive dynamics beyond the trapezoid, homing.
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import canopen

from drivers.canopen_od import (
    CONTROLWORD,
    MODE,
    MODE_DISPLAY,
    N_AXES,
    POSITION_ACTUAL,
    PROFILE_ACCELERATION,
    PROFILE_DECELERATION,
    PROFILE_POSITION,
    PROFILE_VELOCITY,
    STATUSWORD,
    TARGET_POSITION,
    VELOCITY_ACTUAL,
)

EDS = Path(__file__).resolve().parents[2] / "configs" / "canopen" / "robot_controller.eds"

SW_SWITCH_ON_DISABLED = 0x0040
SW_READY = 0x0021
SW_SWITCHED_ON = 0x0023
SW_OPERATION_ENABLED = 0x0027
SW_FAULT = 0x0008
SW_TARGET_REACHED = 0x0400
SW_SETPOINT_ACK = 0x1000


@dataclass
class ControllerFaults:
    """Faults of one emulator run (None = off)."""

    silence_after: float | None = None
    fault_on_move: int | None = None
    emcy_code: int = 0x8611  # following error


class _Axis:
    def __init__(self, accel: float) -> None:
        self.status = SW_SWITCH_ON_DISABLED
        self.control = 0
        self.mode = 0
        self.pos = 0.0
        self.vel = 0.0
        self.target = 0.0
        self.profile_velocity = 0.0
        self.profile_acceleration = accel
        self.profile_deceleration = accel
        self.moving = False


class ControllerEmulator:
    """Run with ``start()``; the driver connects to the same ``interface``/``channel``."""

    def __init__(self, *, channel: str = "dialcal", interface: str = "virtual",
                 node_id: int = 1, heartbeat_ms: int = 100, period: float = 0.005,
                 accel: float = 2.0e6, initial_counts: list[int] | None = None,
                 faults: ControllerFaults | None = None,
                 position_source: Callable[[list[float]], list[float]] | None = None,
                 on_move: Callable[[list[float], list[float], list[float]], None] | None = None,
                 on_halt: Callable[[], None] | None = None,
                 fault_source: Callable[[], bool] | None = None) -> None:
        self.channel = channel
        self.interface = interface
        self.node_id = node_id
        self.heartbeat_ms = heartbeat_ms
        self.period = period
        self.accel = accel
        self.faults = faults or ControllerFaults()
        self.position_source = position_source
        self.on_move = on_move
        self.on_halt = on_halt
        self.fault_source = fault_source
        self.axes = [_Axis(accel) for _ in range(N_AXES)]
        for a, c in zip(self.axes, initial_counts or [0] * N_AXES, strict=True):
            a.pos = a.target = float(c)
        self.moves = 0
        self.emcy_sent = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.network: canopen.Network | None = None
        self.node: canopen.LocalNode | None = None
        self._t0 = 0.0

    # ---- lifecycle
    def start(self) -> ControllerEmulator:
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.05
        self.network.connect(interface=self.interface, channel=self.channel)
        od = canopen.import_od(str(EDS), node_id=self.node_id)
        self.node = canopen.LocalNode(self.node_id, od)
        self.network.add_node(self.node)
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)
        for k in range(3):
            self.network.subscribe(0x200 + 0x100 * k + self.node_id, self._on_rpdo(k))
        self._t0 = time.monotonic()
        self._stop.clear()
        for fn in (self._heartbeat_loop, self._motion_loop):
            t = threading.Thread(target=fn, daemon=True, name=f"emu-can-{fn.__name__}")
            t.start()
            self._threads.append(t)
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()
        if self.network is not None:
            self.network.disconnect()
            self.network = None

    def __enter__(self) -> ControllerEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def silent(self) -> bool:
        s = self.faults.silence_after
        return s is not None and time.monotonic() - self._t0 >= s

    # ---- object dictionary access
    def _axis_of(self, idx: int) -> tuple[int, int] | None:
        for a in range(N_AXES):
            base = idx - 0x800 * a
            if base in (CONTROLWORD, STATUSWORD, MODE, MODE_DISPLAY, POSITION_ACTUAL,
                        VELOCITY_ACTUAL, TARGET_POSITION, PROFILE_VELOCITY,
                        PROFILE_ACCELERATION, PROFILE_DECELERATION):
                return a, base
        return None

    def _on_read(self, index: int, subindex: int, od: object) -> int | None:
        hit = self._axis_of(index)
        if hit is None:
            return None
        a, base = hit
        ax = self.axes[a]
        with self._lock:
            if base == STATUSWORD:
                return ax.status
            if base == MODE_DISPLAY:
                return ax.mode
            if base == POSITION_ACTUAL:
                return round(ax.pos)
            if base == VELOCITY_ACTUAL:
                return round(ax.vel)
            if base == TARGET_POSITION:
                return round(ax.target)
            if base == PROFILE_VELOCITY:
                return round(ax.profile_velocity)
            if base == PROFILE_ACCELERATION:
                return round(ax.profile_acceleration)
            if base == PROFILE_DECELERATION:
                return round(ax.profile_deceleration)
            if base == MODE:
                return ax.mode
            if base == CONTROLWORD:
                return ax.control
        return None

    def _on_write(self, index: int, subindex: int, od: object, data: bytes) -> None:
        hit = self._axis_of(index)
        if hit is None:
            return
        a, base = hit
        ax = self.axes[a]
        value = int.from_bytes(data, "little", signed=base in (MODE, TARGET_POSITION))
        with self._lock:
            if base == CONTROLWORD:
                self._control(a, ax, value)
            elif base == MODE:
                ax.mode = value
            elif base == TARGET_POSITION:
                ax.target = float(value)
            elif base == PROFILE_VELOCITY:
                ax.profile_velocity = float(value)
            elif base == PROFILE_ACCELERATION:
                ax.profile_acceleration = float(value)
            elif base == PROFILE_DECELERATION:
                ax.profile_deceleration = float(value)

    def _on_rpdo(self, k: int) -> Callable[[int, bytearray, float], None]:
        def handler(can_id: int, data: bytearray, timestamp: float) -> None:
            t1, t2 = struct.unpack("<ii", bytes(data[:8]))
            with self._lock:
                self.axes[2 * k].target = float(t1)
                self.axes[2 * k + 1].target = float(t2)
        return handler

    def _control(self, a: int, ax: _Axis, cw: int) -> None:
        """CiA 402 state machine of one axis (called with the lock held)."""
        rising = cw & ~ax.control
        ax.control = cw
        state = ax.status & 0x006F
        if ax.status & SW_FAULT:
            if rising & 0x0080:
                ax.status = SW_SWITCH_ON_DISABLED
            return
        cmd = cw & 0x008F
        if cmd & 0x0002 == 0:                         # disable voltage
            ax.status = SW_SWITCH_ON_DISABLED
            ax.moving = False
        elif cmd & 0x000F == 0x0006:                  # shutdown
            ax.status = SW_READY
            ax.moving = False
        elif cmd & 0x000F == 0x0007 and state in (SW_READY & 0x6F, SW_SWITCHED_ON & 0x6F,
                                                   SW_OPERATION_ENABLED & 0x6F):
            ax.status = SW_SWITCHED_ON
            ax.moving = False
        elif cmd & 0x000F == 0x000F and state in (SW_SWITCHED_ON & 0x6F,
                                                   SW_OPERATION_ENABLED & 0x6F):
            ax.status = (ax.status & ~0x006F) | SW_OPERATION_ENABLED
        if ax.status & 0x006F == SW_OPERATION_ENABLED:
            if cw & 0x0100:                           # halt
                ax.target = ax.pos
                ax.moving = False
                if a == N_AXES - 1 and self.on_halt is not None:
                    self.on_halt()
            elif rising & 0x0010 and ax.mode == PROFILE_POSITION:
                ax.moving = True
                ax.status = (ax.status | SW_SETPOINT_ACK) & ~SW_TARGET_REACHED
                if a == 0:
                    self.moves += 1
                if a == N_AXES - 1 and self.on_move is not None:
                    # the last axis got its set-point: the whole move is known
                    self.on_move([x.target for x in self.axes],
                                 [x.profile_velocity for x in self.axes],
                                 [min(x.profile_acceleration, x.profile_deceleration)
                                  for x in self.axes])
            elif not cw & 0x0010:
                ax.status &= ~SW_SETPOINT_ACK

    # ---- loops
    def _heartbeat_loop(self) -> None:
        while not self._stop.is_set():
            if not self.silent() and self.network is not None:
                self.network.send_message(0x700 + self.node_id, bytes([0x05]))  # operational
            self._stop.wait(self.heartbeat_ms / 1000.0)

    def _motion_loop(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            dt, last = now - last, now
            fault_now = False
            with self._lock:
                for ax in self.axes:
                    self._step(ax, dt)
                source_fault = self.fault_source is not None and self.fault_source()
                if not self.emcy_sent and (source_fault or (
                        self.faults.fault_on_move is not None
                        and self.moves >= self.faults.fault_on_move)):
                    for ax in self.axes:
                        ax.status = SW_FAULT
                        ax.moving = False
                        ax.vel = 0.0
                    fault_now = True
                if self.position_source is not None:
                    for ax, p in zip(self.axes, self.position_source([a.pos for a in self.axes]),
                                     strict=True):
                        ax.pos = p
                positions = [round(ax.pos) for ax in self.axes]
            if fault_now and self.node is not None:
                self.emcy_sent += 1
                self.node.emcy.send(self.faults.emcy_code, 0x01)
            if not self.silent() and self.network is not None:
                for k in range(3):
                    self.network.send_message(
                        0x180 + 0x100 * k + self.node_id,
                        struct.pack("<ii", positions[2 * k], positions[2 * k + 1]))
            self._stop.wait(self.period)

    def _step(self, ax: _Axis, dt: float) -> None:
        """Advance one axis by ``dt`` s on its trapezoid (speeds in counts/s toward the
        target): the fastest speed that is within the profile velocity, reachable from
        the present speed at the profile acceleration / deceleration, and still stops on
        the target at the profile deceleration after this step; the position advances at
        the mean speed of the step (exact for a constant acceleration)."""
        if not ax.moving:
            ax.vel = 0.0
            return
        err = ax.target - ax.pos
        sign = 1.0 if err > 0 else -1.0
        dist, u = abs(err), ax.vel * sign
        vmax = max(ax.profile_velocity, 1.0)
        acc = max(ax.profile_acceleration, 1.0) * dt
        dec = max(ax.profile_deceleration, 1.0) * dt
        # u_new^2 = 2 dec_s2 (dist - (u + u_new) dt / 2): the braking curve after the step
        disc = dec * dec - 4.0 * (dec * u - 2.0 * dec / dt * dist)
        u_brake = max(0.0, 0.5 * (-dec + disc ** 0.5)) if disc > 0 else 0.0
        u_new = max(0.0, u - dec, min(u + acc, vmax, u_brake))
        step = 0.5 * (u + u_new) * dt
        if step >= dist or dist < 0.5:
            ax.pos = ax.target
            ax.vel = 0.0
            ax.moving = False
            ax.status |= SW_TARGET_REACHED
        else:
            ax.pos += sign * step
            ax.vel = sign * u_new
