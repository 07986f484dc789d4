"""One contract for every RobotLink backend: the CANopen driver against the controller
emulator on a python-can virtual bus always; real hardware when DIALCAL_HW=1
(DIALCAL_HW_CAN=interface:channel). The twin joins this list when it lands."""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Iterator

import can
import numpy as np
import pytest

from calib.errors import ConfigError, DeviceError, LinkLost, SafetyError
from drivers.base import Limits, LinkState, RobotLink
from drivers.canopen_link import CanopenRobotLink, limits_from_options
from drivers.registry import make_robot_link
from sim.emulators.controller import ControllerEmulator, ControllerFaults

CPR = [2**20] * 6
LIMITS = limits_from_options({
    "joint_limits_deg": [[-170, 170], [-120, 90], [-90, 220], [-180, 180], [-125, 125],
                         [-360, 360]],
    "speed_deg_s": [90] * 6, "accel_deg_s2": [300] * 6})
_channels = itertools.count()


def _channel() -> str:
    return f"dialcal-test-{os.getpid()}-{next(_channels)}"


class BusRecorder:
    """Every frame on a virtual channel, with the host time it was seen."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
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

    def close(self) -> None:
        self._stop.set()
        self._t.join(1.0)
        self.bus.shutdown()


@pytest.fixture
def rig() -> Iterator[tuple[RobotLink, ControllerEmulator | None, BusRecorder | None]]:
    if os.environ.get("DIALCAL_HW") == "1" and os.environ.get("DIALCAL_HW_CAN"):
        interface, _, channel = os.environ["DIALCAL_HW_CAN"].partition(":")
        link = CanopenRobotLink(limits=LIMITS, counts_per_rev=CPR, interface=interface,
                                channel=channel)
        yield link, None, None
        link.close()
        return
    ch = _channel()
    emu = ControllerEmulator(channel=ch, initial_counts=[0, 0, 0, 0, 2**18, 0]).start()
    rec = BusRecorder(ch)
    link = make_robot_link({"driver": "canopen", "channel": ch, "counts_per_rev": CPR},
                           limits=LIMITS)
    yield link, emu, rec
    link.close()
    rec.close()
    emu.stop()


def test_lifecycle_configured_reads_but_refuses_motion(rig: tuple) -> None:
    link, _, rec = rig
    with pytest.raises(DeviceError, match="before configure"):
        link.joint_state()
    link.configure()
    assert link.state is LinkState.CONFIGURED
    st = link.joint_state()
    assert st.q.shape == (6,) and np.all(np.isfinite(st.q))
    assert st.q[4] == pytest.approx(np.pi / 2, abs=1e-6)  # 2**18 of 2**20 counts
    t0 = time.monotonic()
    with pytest.raises(SafetyError, match="configured"):
        link.move_to(st.q + 0.01, 0.1)
    time.sleep(0.05)
    if rec is not None:
        assert rec.from_host(t0) == []
    link.close()
    link.close()
    assert link.state is LinkState.UNCONFIGURED


def test_move_reaches_target_and_is_stationary(rig: tuple) -> None:
    link, _, _ = rig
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


@pytest.mark.parametrize(("q_deg", "speed_deg", "match"), [
    ([0, 0, 0, 0, 0, 400], 10, "joint 6 target 400.000 deg is outside"),
    ([0, -130, 0, 0, 0, 0], 10, "joint 2 target -130.000 deg is outside"),
    ([0, 0, 0, 0, 0, 1], 120, "speed 120.000 deg/s exceeds"),
    ([0, 0, 0, float("nan"), 0, 0], 10, "finite joint angles"),
])
def test_limits_are_refused_before_any_frame(rig: tuple, q_deg: list[float], speed_deg: float,
                                             match: str) -> None:
    link, _, rec = rig
    link.activate()
    time.sleep(0.05)
    t0 = time.monotonic()
    with pytest.raises(SafetyError, match=match) as err:
        link.move_to(np.radians(q_deg), np.radians(speed_deg))
    assert "nothing was sent" in str(err.value) or "finite" in match
    time.sleep(0.05)
    if rec is not None:
        assert rec.from_host(t0) == [], "a refused move put frames on the bus"
    assert link.state is LinkState.ACTIVE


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
    link = CanopenRobotLink(limits=LIMITS, counts_per_rev=CPR, channel=_channel(),
                            heartbeat_ms=50)
    t0 = time.monotonic()
    with pytest.raises(LinkLost, match="no heartbeat from node 1"):
        link.configure()
    assert time.monotonic() - t0 < 0.5
    assert link.state is LinkState.UNCONFIGURED


def test_emcy_surfaces_as_fault_and_reactivation_resets_it() -> None:
    ch = _channel()
    emu = ControllerEmulator(channel=ch, faults=ControllerFaults(fault_on_move=1)).start()
    link = CanopenRobotLink(limits=LIMITS, counts_per_rev=CPR, channel=ch)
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
    assert isinstance(LIMITS, Limits)
