"""One contract for every registered RobotLink backend (python-can's back2back tests):
the twin in-process (``driver: sim``) and the CANopen driver against the controller
emulator on a python-can virtual bus always; real hardware when DIALCAL_HW=1
(DIALCAL_HW_CAN=interface:channel). Nothing here is skipped by default.

Every case has a recorder of what reached the controller: every frame on the bus for
CANopen (the same recorder on a real SocketCAN bus), every command the twin received
in-process."""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol

import can
import numpy as np
import pytest

from calib.errors import ConfigError
from drivers.base import LinkState, RobotLink, limits_from_options
from drivers.canopen_link import EDS, CanopenRobotLink
from drivers.canopen_od import (
    PROFILE_ACCELERATION,
    PROFILE_DECELERATION,
    PROFILE_VELOCITY,
    build_eds,
    index,
)
from drivers.errors import DeviceError, LinkLost, SafetyError
from drivers.registry import ROBOT_LINKS, make_robot_link
from sim.emulators.controller import EDS as EMULATOR_EDS
from sim.emulators.controller import ControllerEmulator, ControllerFaults
from tests.conftest import ROOT

CPR = [2**20] * 6
LIMITS = limits_from_options({
    "joint_limits_deg": [[-170, 170], [-120, 90], [-90, 220], [-180, 180], [-125, 125],
                         [-360, 360]],
    "speed_deg_s": [90] * 6, "accel_deg_s2": [300] * 6})
COUNT = 2 * np.pi / CPR[0]  # one encoder count, rad
_channels = itertools.count()


def _channel() -> str:
    return f"dialcal-test-{os.getpid()}-{next(_channels)}"


class Recorder(Protocol):
    """What reached the controller since a mark."""

    def mark(self) -> float: ...

    def sent(self, since: float) -> list[Any]: ...

    def profile(self, since: float) -> tuple[np.ndarray, np.ndarray]:
        """The last profile acceleration and deceleration (6,) rad/s^2 commanded."""
        ...


class BusRecorder:
    """Every frame on a CAN channel, with the host time it was seen."""

    def __init__(self, channel: str, interface: str = "virtual") -> None:
        self.bus = can.Bus(interface=interface, channel=channel)
        self.frames: list[tuple[float, can.Message]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.01)
            if msg is not None:
                self.frames.append((time.monotonic(), msg))

    def from_host(self, since: float, node_id: int = 1) -> list[can.Message]:
        """Frames the driver would send: NMT, RPDOs, SDO requests."""
        ids = {0x000, 0x200 + node_id, 0x300 + node_id, 0x400 + node_id, 0x600 + node_id}
        return [m for t, m in self.frames if t >= since and m.arbitration_id in ids]

    def mark(self) -> float:
        return time.monotonic()

    def sent(self, since: float) -> list[Any]:
        time.sleep(0.05)  # let the recorder drain the bus
        return self.from_host(since)

    def sdo_writes(self, since: float, node_id: int = 1) -> dict[int, int]:
        """Expedited SDO downloads (index -> last value) the host sent since ``since``."""
        out: dict[int, int] = {}
        for m in self.sent(since):
            if m.arbitration_id == 0x600 + node_id and m.data[0] & 0xE3 == 0x23:
                size = 4 - ((m.data[0] >> 2) & 0x3)
                out[m.data[1] | m.data[2] << 8] = int.from_bytes(m.data[4:4 + size], "little")
        return out

    def profile(self, since: float) -> tuple[np.ndarray, np.ndarray]:
        w = self.sdo_writes(since)
        acc = [w[index(PROFILE_ACCELERATION, a)] for a in range(6)]
        dec = [w[index(PROFILE_DECELERATION, a)] for a in range(6)]
        return np.array(acc) * COUNT, np.array(dec) * COUNT

    def close(self) -> None:
        self._stop.set()
        self._t.join(1.0)
        self.bus.shutdown()


class TwinRecorder:
    """Every command the twin received (moves and halts), in-process."""

    def __init__(self, twin: Any) -> None:
        self.calls: list[tuple[str, tuple[Any, ...]]] = []
        command, halt = twin.command, twin.halt

        def rec_command(*args: Any) -> None:
            self.calls.append(("command", args))
            command(*args)

        def rec_halt() -> None:
            self.calls.append(("halt", ()))
            halt()

        twin.command, twin.halt = rec_command, rec_halt

    def mark(self) -> float:
        return float(len(self.calls))

    def sent(self, since: float) -> list[Any]:
        return self.calls[int(since):]

    def profile(self, since: float) -> tuple[np.ndarray, np.ndarray]:
        moves = [args for kind, args in self.sent(since) if kind == "command"]
        accel = np.asarray(moves[-1][2], dtype=float)
        return accel, accel  # the twin's trapezoid is symmetric


@dataclass
class Case:
    link: RobotLink
    rec: Recorder
    q0: np.ndarray | None       # the joint angles it starts at, where known
    emulator: ControllerEmulator | None = None


#: The heartbeat of the tests that are not about the heartbeat: 250 ms (loss after
#: 0.75 s) instead of the 100 ms default, because on a loaded machine (two cores, CI
#: beside other jobs) the emulator's heartbeat thread was starved for 0.35-0.44 s and
#: a move or fault-reset test failed with LinkLost. The heartbeat tests themselves run
#: at 50 ms (test_silent_heartbeat_is_link_lost_within_three_periods and below).
CALM_HEARTBEAT_MS = 250


def _canopen() -> Iterator[Case]:
    ch = _channel()
    emu = ControllerEmulator(channel=ch, initial_counts=[0, 0, 0, 0, 2**18, 0],
                             heartbeat_ms=CALM_HEARTBEAT_MS).start()
    rec = BusRecorder(ch)
    link = make_robot_link({"driver": "canopen", "channel": ch, "counts_per_rev": CPR,
                            "heartbeat_ms": CALM_HEARTBEAT_MS}, limits=LIMITS)
    yield Case(link, rec, np.array([0, 0, 0, 0, np.pi / 2, 0]), emu)
    link.close()
    rec.close()
    emu.stop()


def _twin() -> Iterator[Case]:
    from sim.backends import register_twin
    from tests.sim.test_twin import _twin as build

    twin = register_twin("link-contract", build("geometric-only"))
    rec = TwinRecorder(twin)
    # whole encoder counts, as on the CANopen link (configs/rigs/twin.yaml does the same),
    # and the CANopen link's default tolerance (more than half a count of 2**20)
    link = make_robot_link({"driver": "sim", "twin": "link-contract", "counts_per_rev": CPR,
                            "tolerance": 1e-5}, limits=LIMITS)
    yield Case(link, rec, np.zeros(6))
    link.close()


def _hardware() -> Iterator[Case]:
    interface, _, channel = os.environ["DIALCAL_HW_CAN"].partition(":")
    rec = BusRecorder(channel, interface)  # SocketCAN loops local frames back to it
    link = CanopenRobotLink(limits=LIMITS, counts_per_rev=CPR, interface=interface,
                            channel=channel)
    yield Case(link, rec, None)
    link.close()
    rec.close()


#: every registered driver name -> its case
CASES: dict[str, Callable[[], Iterator[Case]]] = {"sim": _twin, "canopen": _canopen}
PARAMS = dict(CASES)
if os.environ.get("DIALCAL_HW") == "1" and os.environ.get("DIALCAL_HW_CAN"):
    PARAMS["hardware"] = _hardware


def test_every_registered_robot_link_backend_is_in_the_contract() -> None:
    assert set(CASES) == set(ROBOT_LINKS)


@pytest.fixture(params=list(PARAMS))
def rig(request: pytest.FixtureRequest) -> Iterator[Case]:
    yield from PARAMS[request.param]()


def test_lifecycle_configured_reads_but_refuses_motion(rig: Case) -> None:
    link, rec = rig.link, rig.rec
    with pytest.raises(DeviceError, match="before configure"):
        link.joint_state()
    link.configure()
    assert link.state is LinkState.CONFIGURED
    st = link.joint_state()
    assert st.q.shape == (6,) and np.all(np.isfinite(st.q))
    if rig.q0 is not None:
        np.testing.assert_allclose(st.q, rig.q0, atol=1e-6)  # e.g. 2**18 of 2**20 counts
    t0 = rec.mark()
    with pytest.raises(SafetyError, match="configured"):
        link.move_to(st.q + 0.01, 0.1)
    assert rec.sent(t0) == []
    link.close()
    link.close()
    assert link.state is LinkState.UNCONFIGURED


def test_move_reaches_target_and_is_stationary(rig: Case) -> None:
    link = rig.link
    link.activate()
    q0 = link.joint_state().q
    target = q0 + np.radians([5, -3, 4, 10, -8, 15])
    res = link.move_to(target, np.radians(40), timeout=5.0)
    assert res.reached, res.message
    np.testing.assert_allclose(link.joint_state().q, target, atol=1e-5)
    assert link.is_stationary()
    res = link.jog(np.radians([0, 0, 0, 0, 0, -2]), np.radians(20), timeout=5.0)
    assert res.reached
    np.testing.assert_allclose(link.joint_state().q[5], target[5] - np.radians(2), atol=1e-5)


_ACC = np.radians([300, 300, 600, 300, 300, 300])


@pytest.mark.parametrize(("q_deg", "speed_deg", "accel", "match"), [
    ([0, 0, 0, 0, 0, 400], 10, None, "joint 6 target 400.000 deg is outside"),
    ([0, -130, 0, 0, 0, 0], 10, None, "joint 2 target -130.000 deg is outside"),
    ([0, 0, 0, 0, 0, 1], 120, None, "speed 120.000 deg/s exceeds"),
    ([0, 0, 0, float("nan"), 0, 0], 10, None, "finite joint angles"),
    # issue 10 item 17: the acceleration limit was never checked
    ([0, 0, 0, 0, 0, 1], 10, _ACC, r"joint 3 acceleration 600.000 deg/s\^2 exceeds its limit "
                                   r"300.000 deg/s\^2"),
    ([0, 0, 0, 0, 0, 1], 10, np.radians(301), "joint 1 acceleration 301.000 deg/s"),
    ([0, 0, 0, 0, 0, 1], 10, float("nan"), "acceleration must be positive and finite"),
    ([0, 0, 0, 0, 0, 1], 10, 0.0, "acceleration must be positive and finite"),
    ([0, 0, 0, 0, 0, 1], 10, 1e-9, "below one encoder count/s"),  # would be written as 0
])
def test_limits_are_refused_before_any_frame(rig: Case, q_deg: list[float], speed_deg: float,
                                             accel: Any, match: str) -> None:
    link, rec = rig.link, rig.rec
    link.activate()
    time.sleep(0.05)
    t0 = rec.mark()
    with pytest.raises(SafetyError, match=match) as err:
        link.move_to(np.radians(q_deg), np.radians(speed_deg), accel=accel)
    assert "nothing was sent" in str(err.value) or "finite joint" in match
    assert rec.sent(t0) == [], "a refused move reached the controller"
    assert link.state is LinkState.ACTIVE


@pytest.mark.parametrize("accel_deg", [None, 120.0, [50, 60, 70, 80, 90, 299.99]])
def test_a_move_commands_its_acceleration_and_deceleration(rig: Case, accel_deg: Any) -> None:
    """issue 10 item 17: the link never wrote 0x6083 / 0x6084. Every move commands its
    profile acceleration and deceleration: the rig's limit by default, the requested one
    where given, in whole counts/s^2 rounded down (never above the checked value)."""
    link, rec = rig.link, rig.rec
    link.activate()
    q0 = link.joint_state().q
    want = LIMITS.accel_max if accel_deg is None else np.broadcast_to(
        np.radians(accel_deg), (6,))
    t0 = rec.mark()
    res = link.move_to(q0 + np.radians([2, -1, 1, 3, -2, 4]), np.radians(40), timeout=5.0,
                       accel=None if accel_deg is None else np.radians(accel_deg))
    assert res.reached, res.message
    acc, dec = rec.profile(t0)
    assert np.all(acc <= want) and np.all(acc > want - COUNT * 1.000001), (acc, want)
    np.testing.assert_array_equal(acc, dec)
    if rig.emulator is not None:  # the controller took them
        counts = [ax.profile_acceleration for ax in rig.emulator.axes]
        np.testing.assert_array_equal(np.array(counts) * COUNT, acc)
        assert [ax.profile_deceleration for ax in rig.emulator.axes] == counts


def test_the_canopen_link_writes_0x6081_0x6083_0x6084_before_every_move() -> None:
    """README: "the CANopen link writes 0x6081, 0x6083 and 0x6084 before every move, in
    whole counts rounded down". Three moves in a row, the second at other speeds per
    joint and another acceleration, the third back at the first's: before each move's
    first target RPDO the host wrote all three objects on all six axes with that move's
    values (floor(deg/s / 360 * counts per rev)); the controller holds the last."""
    case = _canopen()
    c = next(case)
    link, rec, emu = c.link, c.rec, c.emulator
    assert isinstance(rec, BusRecorder) and emu is not None
    try:
        link.activate()
        q0 = link.joint_state().q
        moves = [(np.full(6, 40.0), 300.0, [2, 0, 0, 0, 0, 0]),
                 (np.array([10.0, 20.0, 30.0, 44.0, 50.0, 60.0]), 120.0, [2, 1, 1, 1, 1, 1]),
                 (np.full(6, 40.0), 300.0, [0, 0, 0, 0, 0, 0])]
        for speed_deg, accel_deg, dq_deg in moves:
            t0 = rec.mark()
            res = link.move_to(q0 + np.radians(dq_deg), np.radians(speed_deg), timeout=5.0,
                               accel=np.radians(accel_deg))
            assert res.reached, res.message
            frames = rec.sent(t0)
            first_rpdo = next(i for i, m in enumerate(frames) if m.arbitration_id == 0x201)
            writes: dict[int, int] = {}
            for m in frames[:first_rpdo]:
                if m.arbitration_id == 0x601 and m.data[0] & 0xE3 == 0x23:
                    size = 4 - ((m.data[0] >> 2) & 0x3)
                    writes[m.data[1] | m.data[2] << 8] = int.from_bytes(m.data[4:4 + size],
                                                                        "little")
            vel = [int(np.floor(v / 360 * CPR[a] + 1e-9)) for a, v in enumerate(speed_deg)]
            acc = int(np.floor(accel_deg / 360 * CPR[0] + 1e-9))
            for a in range(6):
                assert writes.get(index(PROFILE_VELOCITY, a)) == vel[a], (speed_deg, a, writes)
                assert writes.get(index(PROFILE_ACCELERATION, a)) == acc, (accel_deg, a)
                assert writes.get(index(PROFILE_DECELERATION, a)) == acc, (accel_deg, a)
            assert [ax.profile_velocity for ax in emu.axes] == vel
    finally:
        next(case, None)


def test_a_move_takes_the_time_of_its_acceleration(rig: Case) -> None:
    """The controller (twin or emulator) honours the profile acceleration: a 10 deg move
    at 40 deg/s takes 0.38 s at 300 deg/s^2 (trapezoid) and 1.41 s at 20 deg/s^2
    (triangle, 2 sqrt(d / a)), on the link's own clock."""
    link = rig.link
    link.activate()
    q0 = link.joint_state().q
    durations = []
    # out by 10 deg on joint 1 fast, back slowly
    for target, accel in ((q0 + np.radians([10, 0, 0, 0, 0, 0]), np.radians(300)),
                          (q0, np.radians(20))):
        t0 = link.clock()
        assert link.move_to(target, np.radians(40), timeout=10.0, accel=accel).reached
        durations.append(link.clock() - t0)
    fast, slow = durations
    assert fast >= 0.38 * 0.97 and slow >= 2 * np.sqrt(10 / 20) * 0.97, durations
    assert fast < 0.7 * slow, durations


def test_silent_heartbeat_is_link_lost_within_three_periods() -> None:
    ch = _channel()
    emu = ControllerEmulator(channel=ch, heartbeat_ms=50,
                             faults=ControllerFaults(silence_after=0.6)).start()
    rec = BusRecorder(ch)
    link = CanopenRobotLink(limits=LIMITS, counts_per_rev=CPR, channel=ch, heartbeat_ms=50)
    try:
        link.activate()
        q0 = link.joint_state().q
        with pytest.raises(LinkLost, match="no heartbeat") as err:
            # a long move: the controller falls silent in the middle of it
            link.move_to(q0 + np.radians([40, 0, 0, 0, 0, 0]), np.radians(20), timeout=10)
        raised = time.monotonic()
        last_hb = max(t for t, m in rec.frames if m.arbitration_id == 0x701)
        assert raised - last_hb <= 3 * 0.05 + 0.05, raised - last_hb
        assert "halt sent" in str(err.value)
        time.sleep(0.05)  # let the recorder drain the bus
        halts = [m for t, m in rec.frames if t >= last_hb and m.arbitration_id == 0x601
                 and m.data[4:6] == bytes([0x0F, 0x01])]
        assert len(halts) == 6  # a halt to every axis
        assert link.state is LinkState.FAULT
        with pytest.raises(SafetyError):
            link.move_to(q0, np.radians(10))
    finally:
        link.close()
        rec.close()
        emu.stop()
    # the controller comes back: the driver configures again
    emu2 = ControllerEmulator(channel=ch).start()
    link2 = CanopenRobotLink(limits=LIMITS, counts_per_rev=CPR, channel=ch)
    try:
        link2.activate()
        assert link2.state is LinkState.ACTIVE
    finally:
        link2.close()
        emu2.stop()


def test_no_controller_is_link_lost_on_configure() -> None:
    """Three missed 50 ms heartbeats (0.15 s) end configure(), not an SDO or state
    timeout: those are set to 5 s here, so a driver that waited on one fails the 2 s
    bound, while the heartbeat path keeps a wide margin on a loaded machine (0.5 s was
    once exceeded under two test workers)."""
    link = CanopenRobotLink(limits=LIMITS, counts_per_rev=CPR, channel=_channel(),
                            heartbeat_ms=50, sdo_timeout=5.0, state_timeout=5.0)
    t0 = time.monotonic()
    with pytest.raises(LinkLost, match="no heartbeat from node 1"):
        link.configure()
    assert time.monotonic() - t0 < 2.0
    assert link.state is LinkState.UNCONFIGURED


def test_emcy_surfaces_as_fault_and_reactivation_resets_it() -> None:
    ch = _channel()
    emu = ControllerEmulator(channel=ch, faults=ControllerFaults(fault_on_move=1),
                             heartbeat_ms=CALM_HEARTBEAT_MS).start()
    link = CanopenRobotLink(limits=LIMITS, counts_per_rev=CPR, channel=ch,
                            heartbeat_ms=CALM_HEARTBEAT_MS)
    try:
        link.activate()
        q0 = link.joint_state().q
        res = link.move_to(q0 + np.radians([10, 0, 0, 0, 0, 0]), np.radians(20), timeout=5)
        assert res.outcome == "fault"
        assert "emcy:0x8611" in res.state.flags and "fault" in res.state.flags
        assert link.state is LinkState.FAULT
        with pytest.raises(DeviceError, match="in fault"):
            link.activate()
        link.close()
        emu.faults.fault_on_move = None
        link.activate()  # configure again: the state machine does a fault reset
        assert "fault" not in link.joint_state().flags
        assert link.move_to(q0 + np.radians([1, 0, 0, 0, 0, 0]), np.radians(20), 5).reached
    finally:
        link.close()
        emu.stop()


def test_bad_configuration_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="counts_per_rev"):
        CanopenRobotLink(limits=LIMITS, counts_per_rev=[1000] * 5)
    with pytest.raises(ConfigError, match="missing key speed_deg_s"):
        limits_from_options({"joint_limits_deg": [[-1, 1]] * 6, "accel_deg_s2": [1] * 6})
    with pytest.raises(ConfigError, match="unknown robot driver 'ethercat'"):
        make_robot_link({"driver": "ethercat"}, limits=LIMITS)


def test_unit_conversion_round_trips() -> None:
    link = CanopenRobotLink(limits=LIMITS, counts_per_rev=[4096, 8192, 2**20, 2**20, 1000,
                                                            36000])
    q = np.array([0.5, -1.0, 2.0, -3.0, 0.25, 6.0])
    half_count = np.pi / np.array([4096, 8192, 2**20, 2**20, 1000, 36000])
    assert np.all(np.abs(link.to_rad(link.to_counts(q)) - q) <= half_count + 1e-15)


def test_limits_from_options_reads_degrees_and_checks_in_radians() -> None:
    """Issue 11 item 13 (was ``isinstance(LIMITS, Limits)``): the rig YAML's degrees
    arrive in radians, joint by joint, and a target just past a limit is refused while
    the limit itself is not (a degree left unconverted, or min and max swapped, fails)."""
    np.testing.assert_allclose(LIMITS.q_min, np.radians([-170, -120, -90, -180, -125, -360]))
    np.testing.assert_allclose(LIMITS.q_max, np.radians([170, 90, 220, 180, 125, 360]))
    np.testing.assert_allclose(LIMITS.speed_max, np.radians([90] * 6))
    np.testing.assert_allclose(LIMITS.accel_max, np.radians([300] * 6))
    at = np.zeros(6)
    at[2] = np.radians(220)
    LIMITS.check_target(at, "test")
    with pytest.raises(SafetyError, match=r"joint 3 target 220\.010 deg"):
        LIMITS.check_target(at + np.radians([0, 0, 0.01, 0, 0, 0]), "test")


def test_the_shipped_eds_is_what_the_generator_writes() -> None:
    """README (Devices): the controller's object dictionary is
    configs/canopen/robot_controller.eds, "regenerate with .venv/bin/python
    drivers/canopen_od.py": the file the link and the emulator load is the generator's
    output, so an object added to drivers/canopen_od.py cannot be missing from it."""
    assert EDS == EMULATOR_EDS == ROOT / "configs" / "canopen" / "robot_controller.eds"
    assert EDS.read_text() == build_eds()
