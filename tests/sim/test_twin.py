"""The twin: physics readings against the analytic oracle, saturation, misses,
compliance, determinism. Touches are made by the product's touch cycle,
:class:`rig.session.Session`, on the sim backend (:mod:`sim.backends`)."""

from __future__ import annotations

import tempfile
from functools import cache
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from calib.gauge import Gauge, load_gauge
from calib.ik import solve_ik
from calib.kinematics import FloatArray, flange
from calib.robot import PRELOAD_WINDOW
from calib.synthetic import plan_touches, true_readings
from drivers.errors import RangeError
from rig.config import load_rig
from rig.program import Program, TouchTarget, assemble, feasible, generate_program
from rig.session import Session
from rig.store import SessionStore, TouchRecord
from sim.backends import SimIndicator, SimRobotLink
from sim.mjcf import PLUNGER_RANGE
from sim.profile import load_profile
from sim.twin import Twin
from tests.conftest import GAUGES, ROOT, gauge

PROFILES = ROOT / "configs" / "twins"
RIG = ROOT / "configs" / "rigs" / "twin.yaml"
SPEED = np.radians([60, 60, 60, 90, 90, 120])
ACCEL = np.radians([200, 200, 200, 400, 400, 600])


def _open_fixture() -> Gauge:
    """The reference faces without the gauge block and with the angle plates 150 mm
    further out: the oracle tests readings, not collision-free pose planning (that is
    the pose program's job, issue 6), so the wrist is given room."""
    data = yaml.safe_load((GAUGES / "plate_block_angles.yaml").read_text())
    data["faces"] = [f for f in data["faces"] if f["id"] != "block_top"]
    data["constraints"] = []
    for f in data["faces"]:
        if f["id"].startswith("angle"):
            f["point_mm"][1] *= 1.6
    path = Path(tempfile.mkdtemp()) / "open_fixture.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_gauge(path)


def _twin(profile: str = "geometric-only", seed: int = 1, open_fixture: bool = False) -> Twin:
    from calib.robot import load_robot

    g = _open_fixture() if open_fixture else gauge("plate_block_angles")
    return Twin(load_robot(ROOT / "configs/robots/hsr_jr680.yaml"), g,
                load_profile(PROFILES / f"{profile}.yaml"), seed=seed)


def _feasible(twin: Twin, face: str, q: FloatArray) -> FloatArray:
    """Those of the touch poses ``q`` (N, 6) on ``face`` a program may make: stand-off,
    end and lift poses within the limits and clear of the fixture on the nominal model
    (:func:`rig.program.feasible`)."""
    return q[feasible(twin.nominal, twin.gauge, np.full(q.shape[0], face), q)[0]]


def _targets(twin: Twin, face: str, q: FloatArray, preload: FloatArray) -> list[TouchTarget]:
    """Touch targets at the feasible touch poses ``q`` (N, 6) on ``face`` with preloads
    ``preload`` (N,) m, made by the program's own functions, in the given order
    (:func:`rig.program.assemble`)."""
    faces = np.full(q.shape[0], face)
    ok, poses, reasons = feasible(twin.nominal, twin.gauge, faces, q)
    assert ok.all(), reasons
    targets, dropped = assemble(twin.nominal, twin.gauge, faces, poses, preload, order=False)
    assert dropped == 0
    return targets


def _run(twin: Twin, program: Program | list[TouchTarget],
         window: tuple[float, float] = PRELOAD_WINDOW
         ) -> tuple[list[TouchRecord], SimIndicator, SimRobotLink]:
    """A session on the twin as the twin rig runs it: the sim backends, the rig's
    limits, ``Twin.rest`` at the start of every touch; ``window`` the preload window
    (m). The records, and the devices (left open)."""
    limits = load_rig(RIG).limits
    ind, robot = SimIndicator(twin), SimRobotLink(twin, limits)
    store = SessionStore(Path(tempfile.mkdtemp()) / "session.sqlite")
    Session(ind, robot, program, store, speed=limits.speed_max, begin_touch=twin.rest,
            window=window).run()
    records = store.records()
    store.close()
    return records, ind, robot


def _raw(record: TouchRecord) -> tuple[str, str]:
    """What the twin's indicator frame says it touched: (contact status, face)."""
    words = record.raw.decode().split()
    return " ".join(words[1:-1]), words[-1]


def _watch(twin: Twin, monkeypatch: pytest.MonkeyPatch) -> tuple[list[float], set[str]]:
    """From now on, the deepest plunger position (m, in a one-element list) and the
    stylus contact statuses seen at any control step."""
    j = twin.model.jnt_qposadr[mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_JOINT,
                                                 "plunger")]
    deepest, seen = [-np.inf], set()
    watch = twin._watch

    def watched() -> None:
        deepest[0] = max(deepest[0], float(twin.data.qpos[j]))
        seen.add(twin.contact(fresh=False).status)
        watch()

    monkeypatch.setattr(twin, "_watch", watched)
    return deepest, seen


#: the oracle's faces: the plate (tool axis near vertical) and both angle plates (tilted)
ORACLE_FACES = ("plate", "angle_a", "angle_b")
#: the oracle asks for readings over the whole 3-8 mm preload window: the program draws
#: preloads 0.5 mm inside the window it is given, so it and the session get one 0.5 mm
#: wider at each end
ORACLE_WINDOW = (PRELOAD_WINDOW[0] - 5e-4, PRELOAD_WINDOW[1] + 5e-4)


@cache
def _oracle_run() -> tuple[list[TouchRecord], Twin]:
    twin = _twin(open_fixture=True)
    program = generate_program(twin.nominal, twin.gauge, 90, seed=3, design="random",
                               faces=list(ORACLE_FACES), per_face=60, window=ORACLE_WINDOW)
    return _run(twin, program, window=ORACLE_WINDOW)[0], twin


def test_readings_match_the_analytic_oracle() -> None:
    """Acceptance 1: geometric-only, noise off, touches on three faces: the reading a
    session records equals the analytic one (true model, true face, at the recorded
    joints) within 1 um RMS, 3 um max, over at least 60 clean readings, at least 15 on
    each face.

    The program is the product's (:func:`rig.program.generate_program`, planned on
    the nominal model, clear of the fixture), run by :class:`rig.session.Session` on
    the sim backend: approach, preload, settle on three agreeing readings of the
    indicator's 1 um data frame. A touch that ends in a protective stop is not a
    reading and must not be counted 'ok' (nothing silently wrong).

    With noise off the difference is the display's 1 um step (the mean of three frames)
    plus the contact's physics, and it does not depend on the pose (measured over 216
    clean readings of the former stand-alone cycle: 0.47 um RMS, 1.23 um max, without
    the frame's step). A broken contact or readout is off by far more than 3 um on
    every reading, and the RMS of 60 readings is known to about 0.05 um, well inside
    the 0.5 um to the bound."""
    records, twin = _oracle_run()
    print(f"oracle: {len(records)} attempted, {sum(r.status == 'ok' for r in records)} ok")
    for r in records:
        if {"collision", "saturated", "fault"} & set(r.flags):
            assert r.status != "ok", r
    clean = [r for r in records if r.status == "ok" and not r.flags]
    assert len(clean) >= 60, len(clean)
    per_face = {f: sum(r.face == f for r in clean) for f in ORACLE_FACES}
    assert min(per_face.values()) >= 15, per_face
    for r in clean:
        assert _raw(r) == ("contact", r.face), r.raw
    ana = np.array([true_readings(twin.truth, np.array([r.face]), r.q[None])[0]
                    for r in clean])
    got = np.array([r.reading for r in clean], dtype=float)
    depth = got * 1e3
    assert depth.min() <= 3.5 and depth.max() >= 7.5, (depth.min(), depth.max())
    err = (got - ana) * 1e6
    print(f"oracle: {len(clean)} clean, {per_face}: {np.sqrt(np.mean(err**2)):.3f} um RMS, "
          f"{np.max(np.abs(err)):.3f} um max")
    assert np.sqrt(np.mean(err**2)) <= 1.0, err
    assert np.max(np.abs(err)) <= 3.0, err


def test_over_travel_is_saturation_not_a_number(monkeypatch: pytest.MonkeyPatch) -> None:
    """Acceptance 2a: a touch pressed past the plunger's travel ends in the twin's
    protective stop: the touch is a fault flagged 'saturated' with no reading, the
    plunger never passes its range, and the session goes on (the next touch is ok).
    At that pose the indicator reports over-range (the driver refuses the reading)."""
    twin = _twin()
    rng = np.random.default_rng(0)
    # the approach line ends 12 mm past the touch pose, inside the 12.7 mm travel: the
    # touch poses here are 2 mm into the TRUE plate (a face nearer than planned), so the
    # line ends 14 mm in, and the preload asked of the first is 5 mm past the travel
    q = plan_touches(twin.nominal, twin.gauge, "plate", 8, rng, truth=twin.truth,
                     margin=0.02, preload=(0.002, 0.002))
    program = _targets(twin, "plate", _feasible(twin, "plate", q)[:2],
                       np.array([PLUNGER_RANGE + 0.005, 0.005]))
    deepest, _ = _watch(twin, monkeypatch)
    (over, ok), ind, robot = _run(twin, program)
    assert over.status == "fault" and "saturated" in over.flags and over.reading is None
    assert [kind for _, kind, _ in twin.events] == ["saturated"]
    assert ok.status == "ok" and ok.reading is not None and abs(ok.reading - 0.005) < 2e-4
    assert robot.move_to(program[0].q_standoff, robot.limits.speed_max).reached
    assert not robot.move_to(program[0].q_end, 0.05).reached  # the protective stop
    with pytest.raises(RangeError, match="outside the range"):
        ind.read()
    assert PLUNGER_RANGE - 5e-5 <= deepest[0] <= PLUNGER_RANGE + 2e-4  # at the stop, no further


def test_a_touch_that_misses_the_face_is_no_contact(monkeypatch: pytest.MonkeyPatch) -> None:
    """Acceptance 2b: aim 30 mm beside the block top: the stylus touches nothing at any
    control step of the session (travel, the whole 22 mm approach line, retract), and
    the touch is 'no contact'."""
    twin = _twin()
    rng = np.random.default_rng(1)
    q = plan_touches(twin.nominal, twin.gauge, "block_top", 1, rng, truth=twin.truth)
    kin = twin.nominal.kin_vector()
    t = flange(kin, q).copy()
    t[:, :3, 3] += np.array([0.0, 0.030, 0.0])  # beside the 9 mm wide block, above the plate
    q_off, ok = solve_ik(kin, t, q)
    assert ok.all()
    _, seen = _watch(twin, monkeypatch)
    (r,), _, _ = _run(twin, _targets(twin, "block_top", q_off, np.array([0.005])))
    assert r.status == "no contact" and r.reading is None and not r.flags, r
    assert seen == {"no contact"} and not twin.events


def test_gravity_sag_matches_the_static_estimate() -> None:
    """Acceptance 3: at a stretched pose the link sags by gravity torque / stiffness
    (within 5 %), while the encoders report the commanded angles."""
    twin = _twin("default")
    q = np.radians([0.0, 60.0, -60.0, 0.0, 30.0, 0.0])  # forearm stretched forward
    twin.command(q, SPEED, ACCEL)
    twin.step(twin.traj.duration + 2.0 if twin.traj else 2.0)
    reported, _ = twin.joint_state()
    np.testing.assert_allclose(reported, q, atol=1e-12)
    sag = twin.link_angles() - (q + twin.offset)
    # static estimate: gravity torque at the sagged pose over the joint stiffness
    d = mujoco.MjData(twin.model)
    d.qpos[:] = twin.data.qpos
    d.qvel[:] = 0
    mujoco.mj_forward(twin.model, d)
    tau_g = d.qfrc_bias[:6]  # gravity (no velocity): the servos must hold it
    stiff = np.array(twin.profile.effects.joint_stiffness_Nm_rad)
    est = -tau_g / stiff
    big = np.abs(est) > 1e-6
    assert big[1] and big[2]  # shoulder and elbow carry the arm
    np.testing.assert_allclose(sag[big], est[big], rtol=0.05)
    assert np.abs(sag[1]) > 1e-5  # a real sag: tens of micro-radians


def _readings(twin: Twin, program: Program) -> list[float | None]:
    return [r.reading for r in _run(twin, program)[0]]


def test_same_seed_same_readings() -> None:
    """Acceptance 4: two sessions of one program on twins with one seed record identical
    readings; another seed (another truth and noise) gives others."""
    twin = _twin("default", seed=5)
    program = generate_program(twin.nominal, twin.gauge, 4, seed=9, design="random",
                               faces=["plate"], per_face=20)
    assert len(program) == 4
    a = _readings(twin, program)
    b = _readings(_twin("default", seed=5), program)
    assert None not in a and a == b
    c = _readings(_twin("default", seed=6), program)
    assert a != c


def test_the_truth_is_written_for_evaluation(tmp_path: Path) -> None:
    from calib.robot import load_robot

    twin = _twin()
    rob, faces = twin.write_truth(tmp_path)
    truth = load_robot(rob)
    np.testing.assert_allclose(truth.kin_vector(), twin.truth.robot.kin_vector(), atol=1e-9)
    assert "plate" in faces.read_text()
    assert "truth" not in str(twin.describe()).lower()
