"""Hardware-in-the-loop rehearsal: the REAL serial and CANopen drivers, through the
wire-level emulators, drive the twin and read its indicator."""

from __future__ import annotations

import numpy as np

from calib.poses import lift, standoff
from calib.synthetic import plan_touches, true_readings
from drivers.canopen_link import CanopenRobotLink
from drivers.serial_indicator import SerialIndicator
from sim.emulators.controller import ControllerEmulator
from sim.emulators.indicator import IndicatorEmulator
from sim.emulators.twin_bridge import TwinBridge
from tests.sim.test_backends import LIMITS
from tests.sim.test_twin import _twin

CPR = [2**22] * 6


def test_real_drivers_drive_the_twin_through_the_emulators() -> None:
    twin = _twin("geometric-only")
    bridge = TwinBridge(twin, CPR).start()
    ind_emu = IndicatorEmulator("mitutoyo", bridge.indicator_source).start()
    ctl = ControllerEmulator(channel="dialcal-hil", position_source=bridge.positions,
                             on_move=bridge.on_move, on_halt=bridge.on_halt,
                             fault_source=bridge.faulted).start()
    link = CanopenRobotLink(limits=LIMITS, counts_per_rev=CPR, channel="dialcal-hil",
                            tolerance=2e-6)
    ind = SerialIndicator(ind_emu.port, "mitutoyo")
    try:
        rng = np.random.default_rng(4)
        # a gentle touch near the middle of the plate: the wrist stays clear of the
        # angle plates (collision-free programs are the pose program's job)
        q = plan_touches(twin.nominal, twin.gauge, "plate", 1, rng, truth=twin.truth,
                         margin=0.12, tilt_max=np.radians(10))
        so = standoff(twin.nominal, q, 0.01)
        li = lift(twin.nominal, q, twin.gauge.faces[0].normal, 0.3)
        link.activate()
        assert link.move_to(li[0], np.radians(60), timeout=20).reached, twin.events
        assert link.move_to(so[0], np.radians(60), timeout=20).reached, twin.events
        assert link.move_to(q[0], 0.05, timeout=20).reached
        with ind:
            import time

            time.sleep(0.4)  # let the plunger settle in real time
            r = ind.read(timeout=1.0)
        q_rep = link.joint_state().q
        ana = true_readings(twin.truth, np.array(["plate"]), q_rep[None])[0]
        assert 0.002 < r.value < 0.009
        # the Mitutoyo frame has 1 um resolution; encoder counts of 1.5 urad
        assert abs(r.value - ana) < 3e-6, (r.value, ana)
        assert link.move_to(so[0], np.radians(60), timeout=20).reached
    finally:
        link.close()
        ind.close()
        ctl.stop()
        ind_emu.stop()
        bridge.stop()


def test_a_protective_stop_of_the_twin_reaches_the_driver_as_emcy() -> None:
    from sim.mjcf import PLUNGER_RANGE

    twin = _twin("geometric-only")
    bridge = TwinBridge(twin, CPR).start()
    ctl = ControllerEmulator(channel="dialcal-hil-fault", position_source=bridge.positions,
                             on_move=bridge.on_move, on_halt=bridge.on_halt,
                             fault_source=bridge.faulted).start()
    link = CanopenRobotLink(limits=LIMITS, counts_per_rev=CPR, channel="dialcal-hil-fault",
                            tolerance=2e-6)
    try:
        rng = np.random.default_rng(4)
        q = plan_touches(twin.nominal, twin.gauge, "plate", 1, rng, truth=twin.truth,
                         margin=0.12, tilt_max=np.radians(10),
                         preload=(PLUNGER_RANGE + 0.004, PLUNGER_RANGE + 0.004))
        so = standoff(twin.nominal, q, 0.01)
        li = lift(twin.nominal, q, twin.gauge.faces[0].normal, 0.3)
        link.activate()
        assert link.move_to(li[0], np.radians(60), timeout=20).reached
        assert link.move_to(so[0], np.radians(60), timeout=20).reached
        res = link.move_to(q[0], 0.05, timeout=20)  # 4 mm past the plunger's travel
        assert res.outcome == "fault", res
        assert "emcy:0x8611" in res.state.flags
        assert "saturated" in twin.flags
    finally:
        link.close()
        ctl.stop()
        bridge.stop()
