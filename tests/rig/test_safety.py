"""Safety in a session: the workspace box refuses a move before anything is sent, and a
device that keeps failing stops the session (robot halted, touches kept)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest

from calib.gauge import Gauge, load_gauge
from calib.kinematics import FloatArray, chain
from calib.robot import Robot, load_robot
from drivers.base import Indicator, JointState, Reading, RobotLink
from drivers.errors import DeviceError, LinkLost, SafetyError
from rig.config import load_rig
from rig.devices import rig_devices
from rig.jog import Jog
from rig.program import Program, generate_program
from rig.safety import Workspace
from rig.session import Session
from rig.store import SessionStore
from tests.conftest import GAUGES, ROBOT, ROOT, twin_of

RIG = ROOT / "configs" / "rigs" / "twin.yaml"


@pytest.fixture(scope="module")
def setup() -> tuple[Robot, Gauge, Program]:
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    return nominal, gauge, generate_program(nominal, gauge, 5, seed=8, per_face=25)


def test_workspace_refuses_before_any_motion(tmp_path: Path, setup: tuple[Robot, Gauge, Program],
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    nominal, gauge, program = setup
    rig = load_rig(RIG)
    # a box whose floor is above the faces: every approach must be refused
    box = Workspace(np.array([0.3, -1.2, 0.75]), np.array([2.6, 1.2, 2.6]))
    with rig_devices(rig) as dev:
        sent: list[np.ndarray] = []
        real = dev.robot._send_target

        def record(q: FloatArray, speed: FloatArray, accel: FloatArray) -> None:
            sent.append(np.array(q))
            real(q, speed, accel)

        monkeypatch.setattr(dev.robot, "_send_target", record)
        store = SessionStore(tmp_path / "s.sqlite")
        s = Session(dev.indicator, dev.robot, program.touches[:1], store,
                    speed=rig.limits.speed_max, workspace=box, nominal=nominal)
        with pytest.raises(SafetyError, match="retract was refused"):
            s.run()  # the retract is refused too: the session stops, it does not guess
        rec = store.records()
        assert [r.status for r in rec] == ["refused"] and "workspace" in rec[0].flags[0]
        assert sent == []   # the very first move left the box: no target was sent
        jog = Jog(dev.indicator, dev.robot, nominal, gauge, store, rig.limits.speed_max,
                  workspace=Workspace(np.array([0.3, -1.2, 0.37]), np.array([2.6, 1.2, 1.6])))
        jog.start()
        q0 = dev.robot.joint_state().q
        jog.key("z")
        jog.key("]")       # 10 mm steps: the flange sits at z 1559 mm, the ceiling 1600
        msgs = [jog.key("+") for _ in range(5)]
        assert all(m.startswith("jogged z +10 mm") for m in msgs[:4]), msgs
        assert msgs[4].startswith("refused") and "workspace" in msgs[4], msgs
        z = chain(nominal.kin_vector(), dev.robot.joint_state().q).frames[0, -1, 2, 3]
        z0 = chain(nominal.kin_vector(), q0).frames[0, -1, 2, 3]
        assert abs(z - z0 - 0.040) < 1e-5 and z < 1.6


def test_a_dead_indicator_stops_the_session(tmp_path: Path, setup: tuple[Robot, Gauge, Program],
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    _, _, program = setup
    rig = load_rig(RIG)
    with rig_devices(rig) as dev:
        real = dev.indicator.read
        calls = {"n": 0}

        def read(timeout: float = 1.0) -> Reading:
            calls["n"] += 1
            if calls["n"] > 12:
                raise LinkLost("indicator: port gone")
            return real(timeout)

        monkeypatch.setattr(dev.indicator, "read", read)
        store = SessionStore(tmp_path / "s.sqlite")
        s = Session(dev.indicator, dev.robot, program, store, speed=rig.limits.speed_max)
        with pytest.raises(DeviceError, match="3 touches in a row"):
            s.run()
        recs = store.records()
        assert [r.status for r in recs][-3:] == ["fault"] * 3
        assert all("LinkLost" in r.flags for r in recs[-3:])
        assert not twin_of(dev.robot).moving
        assert len(recs) < len(program)


def test_contact_before_the_approach_aborts_the_touch(
        tmp_path: Path, setup: tuple[Robot, Gauge, Program],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A reading at the stand-off (10 mm before the face) is an unexpected contact: the
    touch is aborted and recorded as such, no approach is made, the session goes on."""
    _, _, program = setup
    rig = load_rig(RIG)
    with rig_devices(rig) as dev:
        real = dev.indicator.read

        def read(timeout: float = 1.0) -> Reading:
            r = real(timeout)
            return type(r)(r.value + 0.002, r.host_time, r.raw, r.device_time)

        monkeypatch.setattr(dev.indicator, "read", read)
        store = SessionStore(tmp_path / "s.sqlite")
        Session(dev.indicator, dev.robot, program.touches[:2], store,
                speed=rig.limits.speed_max).run()
        recs = store.records()
        assert [r.status for r in recs] == ["unexpected contact"] * 2
        assert all(r.reading is not None and abs(r.reading - 0.002) < 1e-4 for r in recs)


def test_the_workspace_is_checked_along_the_whole_move_and_for_the_stylus() -> None:
    """README (Sessions, Safety): the workspace box holds 'the flange and the stylus,
    checked on the nominal model along every move'. A joint-1 swing from -60 to +60 deg
    starts and ends at x = 640 mm but passes x = 1280 mm half-way: a box with its x
    ceiling at 1200 mm refuses it (an end-points-only check would let it through). At
    the home pose the stylus ball hangs 120 mm below the flange: a floor between the two
    refuses the stylus while the flange is inside."""
    nominal = load_robot(ROBOT)
    box = Workspace(np.array([-2.0, -2.0, 0.0]), np.array([1.2, 2.0, 2.5]))
    q0, q1 = np.radians([-60.0, 0, 0, 0, 0, 0]), np.radians([60.0, 0, 0, 0, 0, 0])
    assert box.violation(nominal, q0, q0) is None and box.violation(nominal, q1, q1) is None
    why = box.violation(nominal, q0, q1)
    assert why is not None and why.startswith("the flange would reach x = 12"), why
    assert "outside the workspace -2000..1200 mm (limits.workspace_mm)" in why, why
    with pytest.raises(SafetyError, match=r"session move: refused, the flange .* nothing was "
                                          r"sent"):
        box.check(nominal, q0, q1, "session move")
    home = np.zeros(6)
    floor = Workspace(np.array([-2.0, -2.0, 1.5]), np.array([2.0, 2.0, 2.5]))
    why = floor.violation(nominal, home, home)
    assert why is not None and why.startswith("the stylus would reach z = 1439.4 mm"), why


def test_a_lost_robot_link_stops_the_session_at_once(
        tmp_path: Path, setup: tuple[Robot, Gauge, Program],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """README (Sessions): '... a lost robot link or a refused retract stop it (robot
    halted, touches kept, resumable)'. Unlike a controller fault (recorded, the session
    goes on until three in a row), a robot link that no longer answers (no joint state:
    the CANopen heartbeat gone) ends the session at the touch it happened in: no
    made-up 'fault' row with joints nobody read, the committed touch kept, the robot
    told to stop."""
    _, _, program = setup
    rig = load_rig(RIG)
    with rig_devices(rig) as dev:
        lost = {"now": False}
        real = dev.robot._read_state
        stops: list[str] = []
        real_stop = dev.robot._send_stop

        def read_state() -> Any:
            if lost["now"]:
                raise LinkLost("robot link (canopen): no heartbeat from node 1 for 0.3 s")
            return real()

        def send_stop() -> None:
            stops.append("stop")
            real_stop()

        def progress(rec: Any) -> None:
            lost["now"] = True   # the link goes away once the first touch is committed

        monkeypatch.setattr(dev.robot, "_read_state", read_state)
        monkeypatch.setattr(dev.robot, "_send_stop", send_stop)
        store = SessionStore(tmp_path / "s.sqlite")
        s = Session(dev.indicator, dev.robot, program, store, speed=rig.limits.speed_max,
                    progress=progress)
        with pytest.raises(LinkLost, match=r"session stopped at touch 1: .*no heartbeat.*"
                                           r"; 1 touches saved in "):
            s.run()
        assert [r.program_index for r in store.records()] == [0]   # kept, nothing made up
        assert stops, "the robot was not told to stop"
        lost["now"] = False
        assert not twin_of(dev.robot).moving
    resumed = SessionStore(tmp_path / "s.sqlite")
    assert resumed.done() == {0}


class _Bench:
    """A scripted indicator (readings in mm, one per read, 0.1 s of robot clock each) on
    a robot that is moving for the first ``moving`` reads, then stationary."""

    def __init__(self, readings_mm: list[float], moving: int = 0) -> None:
        self.readings = [v / 1e3 for v in readings_mm]
        self.moving = moving
        self.reads = 0

    # the indicator
    def read(self, timeout: float = 1.0) -> Reading:
        v = self.readings[min(self.reads, len(self.readings) - 1)]
        self.reads += 1
        return Reading(v, self.clock(), b"frame %d" % self.reads)

    # the robot
    def clock(self) -> float:
        return 0.1 * self.reads

    def is_stationary(self, speed_tol: float = 1e-4) -> bool:
        return self.reads > self.moving

    def joint_state(self) -> JointState:
        return JointState(np.zeros(6), np.zeros(6), self.clock())


def test_a_touch_settles_on_three_readings_within_2_um_while_stationary(
        tmp_path: Path, setup: tuple[Robot, Gauge, Program]) -> None:
    """README (Sessions): 'settle (stationary, 3 readings within 2 um)', the session's
    defaults. Readings (um above 5 mm) 0, 3, 6, 7, 7.9: no two before 6 agree within
    2 um, (3, 6, 7) spans 4 um, (6, 7, 7.9) 1.9 um: the touch is their mean. Readings
    that agree while the robot still moves do not count; readings that never agree are
    'unstable' after the 3 s settle time (robot clock); a stable reading outside the 3-8
    mm preload window is 'out of window'."""
    t = setup[2].touches[0]

    def settled(readings_mm: list[float], moving: int = 0) -> tuple[str, float | None, int]:
        bench = _Bench(readings_mm, moving)
        store = SessionStore(tmp_path / f"s{len(list(tmp_path.iterdir()))}.sqlite")
        s = Session(cast(Indicator, bench), cast(RobotLink, bench), [t], store,
                    speed=np.ones(6))
        rec = s._settle(t)
        return rec.status, rec.reading, bench.reads

    status, value, reads = settled([5.0, 5.003, 5.006, 5.007, 5.0079, 5.02])
    assert (status, reads) == ("ok", 5), (status, reads)
    assert value is not None and abs(value - (5.006 + 5.007 + 5.0079) / 3e3) < 1e-15, value
    # agreeing at 4 mm while moving, then stationary at 5 mm: only the stationary count
    status, value, reads = settled([4.0] * 4 + [5.0] * 5, moving=4)
    assert (status, value, reads) == ("ok", 5e-3, 7), (status, value, reads)
    status, value, reads = settled([5.0 + 0.003 * (k % 2) for k in range(100)])
    assert status == "unstable" and 29 <= reads <= 31, (status, reads)
    assert value in (5e-3, 5.003 / 1e3), value   # the last reading
    status, value, _ = settled([9.0] * 5)
    assert (status, value) == ("out of window", 9e-3)
