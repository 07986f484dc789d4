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
from calib.ik import solve_ik, solve_touch_ik
from calib.kinematics import FloatArray, flange, stylus
from calib.robot import PRELOAD_WINDOW
from calib.synthetic import plan_touches, true_readings
from calib.targets import ik_seeds, touch_targets
from drivers.errors import RangeError
from rig.config import load_rig
from rig.program import Program, TouchTarget, assemble, feasible, generate_program
from rig.session import Session
from rig.store import SessionStore, TouchRecord
from sim.backends import SimIndicator, SimRobotLink
from sim.mjcf import BALL_SOLIMP, PLUNGER_RANGE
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
    joints) within 0.35 um RMS, 0.6 um max, over at least 60 clean readings, at least 15
    on each face.

    The program is the product's (:func:`rig.program.generate_program`, planned on
    the nominal model, clear of the fixture), run by :class:`rig.session.Session` on
    the sim backend: approach, preload, settle on three agreeing readings of the
    indicator's 1 um data frame. A touch that ends in a protective stop is not a
    reading and must not be counted 'ok' (nothing silently wrong).

    With noise off the difference is the data frame's 1 um step (the mean of three
    frames) plus the contact's physics. The physics is below 0.1 um at any tilt up to
    55 deg (:func:`test_touches_up_to_55_deg_fit_the_true_model`), so what is left is the
    rounding: uniform in +-0.5 um, 0.289 um RMS, 0.5 um at most. Measured (this
    program, 90 clean): 0.270 um RMS, 0.509 um max. Asserted: RMS <= 0.35 um (the RMS
    of 60 or more such roundings is 0.289 um to about 0.015 um, so 0.35 is 4 of those
    above it) and max <= 0.6 um (the step's half plus 0.1 um of physics). Before the
    high-tilt fix (the readout took the normal penetration as plunger travel, and the
    plunger chattered at 30-40 deg) this program read 0.446 um RMS, 1.380 um max; a
    broken contact or readout is off by far more on every reading."""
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
    assert np.sqrt(np.mean(err**2)) <= 0.35, err
    assert np.max(np.abs(err)) <= 0.6, err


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


@pytest.mark.parametrize(("start_deg", "lower", "part", "face"), [
    ([-8.0, 58.3, 49.0, -93.6, 53.1, 62.8], 20.0, "link4_geom", "plate"),
    ([-7.0, 8.7, 14.1, 87.4, -73.6, -103.7], 20.0, "tool_geom", "angle_a"),
], ids=["link", "indicator-stem"])
def test_a_link_or_the_stem_hitting_the_fixture_is_a_protective_stop(
        start_deg: list[float], lower: float, part: str, face: str) -> None:
    """README (The twin): a collision of a link or the indicator stem with the fixture
    triggers a protective stop, a controller fault. From a pose clear of the fixture
    (stylus free), joint 2 lowers the arm by ``lower`` deg into a face: the move is a
    fault short of its target at the first contact of link 4 (or the stem,
    ``tool_geom``), the twin logs one 'collision' naming the part and the face (not an
    over-travel: the stylus touched nothing), the joint state carries 'collision' and
    'fault', and the arm stays where it stopped."""
    from calib.robot import load_robot

    start = np.radians(start_deg)
    twin = Twin(load_robot(ROOT / "configs/robots/hsr_jr680.yaml"), gauge("plate_block_angles"),
                load_profile(PROFILES / "geometric-only.yaml"), seed=1, initial_q=start)
    assert twin.contact().status == "no contact" and twin._link_collision() is None
    robot = SimRobotLink(twin, load_rig(RIG).limits)
    robot.activate()
    target = start + np.radians([0.0, lower, 0.0, 0.0, 0.0, 0.0])
    res = robot.move_to(target, np.radians(10), timeout=20.0)
    assert res.outcome == "fault", res
    assert [kind for _, kind, _ in twin.events] == ["collision"], twin.events
    assert twin.events[0][2] == f"{part} hit face {face}", twin.events
    state = robot.joint_state()
    assert {"collision", "fault"} <= state.flags, state.flags
    assert np.max(np.abs(state.q - target)) > np.radians(0.5)
    twin.step(0.5)
    np.testing.assert_allclose(robot.joint_state().q, state.q, atol=1e-12)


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


# ---- high tilts (docs/design.md §13 "High tilts on the twin")

def _geometric_displacement(twin: Twin, face: str, q: FloatArray) -> float:
    """The plunger displacement (m) that puts the stylus ball on ``face``'s TRUE plane at
    the TRUE link angles ``q`` (6,): the free ball centre (plunger out) to the plane,
    along the plunger's axis, from the twin's true geometry (not from MuJoCo)."""
    kin = twin.truth.robot.kin_vector()
    t = flange(kin, q[None])[0]
    free = stylus(kin, q[None], np.zeros(1))[0]  # reading 0: the plunger fully out
    n, c = twin.truth.planes[face]
    axis = -t[:3, 2]  # the plunger slides towards the flange, along -z6
    return float((twin.truth.robot.tool.ball_radius - (n @ free - c)) / (n @ axis))


def _tilted_touch(twin: Twin, face: str, tilt_deg: float, preload: float,
                  seed: int = 0) -> tuple[FloatArray, FloatArray]:
    """Joint angles (6,) rad of a touch on the middle of ``face`` with the tool axis
    ``tilt_deg`` from the face's inward normal, pressed ``preload`` m on the TRUE model
    (corrected along the tool axis as :func:`calib.synthetic.plan_touches` does), and a
    stand-off 10 mm back along the axis (6,)."""
    nom, g = twin.nominal, twin.gauge
    f = g.faces[g.index(face)]
    rng = np.random.default_rng(seed)
    m = 16
    tilt = np.full(m, np.radians(tilt_deg))
    az, spin = rng.uniform(-np.pi, np.pi, m), rng.uniform(-np.pi, np.pi, m)
    target = touch_targets(nom, f, np.zeros(m), np.zeros(m), tilt, az, spin,
                           np.full(m, preload))
    q, ok = solve_touch_ik(nom, target, ik_seeds(nom, rng, (6, m)))
    k = int(np.argmax(ok))
    assert ok[k], f"no IK solution at {tilt_deg} deg"
    t, qk = target[k:k + 1].copy(), q[k:k + 1]
    for _ in range(3):
        err = true_readings(twin.truth, np.array([face]), qk) - preload
        t[:, :3, 3] -= err[:, None] * t[:, :3, 2]
        qk, ok = solve_ik(nom.kin_vector(), t, qk)
        assert ok.all()
    back = t.copy()
    back[:, :3, 3] -= (preload + 0.010) * back[:, :3, 2]
    q_so, ok = solve_ik(nom.kin_vector(), back, qk)
    assert ok.all()
    return qk[0], q_so[0]


@pytest.mark.parametrize(("tilt_deg", "preload", "status"),
                         [(20.0, 0.005, "contact"), (40.0, 0.005, "contact"),
                          (55.0, 0.005, "contact"),
                          (40.0, PLUNGER_RANGE - 1e-5, "saturated")])
def test_the_readout_is_the_displacement_along_the_plunger_axis(
        tilt_deg: float, preload: float, status: str) -> None:
    """The probe's geometric displacement equals the plunger travel that puts the ball
    on the TRUE plane (:func:`_geometric_displacement`, from the twin's true geometry)
    whatever the ball's penetration, at a tilted touch: the penetration ``dist`` is
    along the contact normal n, the plunger moves along its axis a, so ``q_plunger -
    dist / |n . a|``. Static states (joints and plunger set, one forward pass), so the
    contact's dynamics play no part: the plunger 0.5, 2 and 20 um deeper than the
    geometric position (a settled ball sits about 0.2-0.5 um in; a bouncing one
    deeper). Taking ``dist`` as plunger travel was off by ``e (1 - cos tilt)`` for a
    penetration e along the axis: 1.2 / 4.7 / 8.5 um at 20 / 40 / 55 deg for 20 um.
    The identity is exact but for MuJoCo's frames against ``calib.kinematics`` (1e-9,
    ``tests/sim/test_one_dh_definition.py``), so 10 nm bounds it; the 'saturated' row
    (the plunger within 50 um of its travel) takes the same branch."""
    twin = _twin(open_fixture=True)
    q, _ = _tilted_touch(twin, "plate", tilt_deg, preload)
    geo = _geometric_displacement(twin, "plate", q)
    for deeper in (0.5e-6, 2e-6, 20e-6):
        d = mujoco.MjData(twin.model)
        d.qpos[:6] = q
        d.qpos[twin.probe.plunger_q] = geo - deeper
        mujoco.mj_forward(twin.model, d)
        c = twin.probe.contact(d)
        assert (c.status, c.face) == (status, "plate"), (deeper, c)
        assert abs(c.displacement - geo) <= 1e-8, (deeper, (c.displacement - geo) * 1e6)


def test_the_ball_meets_the_faces_without_friction() -> None:
    """Every ball/face contact of the compiled twin is frictionless (condim 1, one
    constraint row) and has the softer impedance :data:`sim.mjcf.BALL_SOLIMP`. The face
    geoms have MuJoCo's default condim 3 and a contact takes the larger of its geoms'
    condims, so without the explicit pairs the ball had friction 1; with friction on the
    near-hard contact the plunger chattered at 45-50 deg
    (:func:`test_the_plunger_settles_at_high_tilt` fails then)."""
    twin = _twin(open_fixture=True)
    q, _ = _tilted_touch(twin, "plate", 45.0, 0.005)
    d = mujoco.MjData(twin.model)
    d.qpos[:6] = q
    d.qpos[twin.probe.plunger_q] = _geometric_displacement(twin, "plate", q) - 1e-6
    mujoco.mj_forward(twin.model, d)
    ball = [d.contact[i] for i in range(d.ncon)
            if twin.probe.ball in (int(d.contact[i].geom1), int(d.contact[i].geom2))]
    assert ball, "the ball touches nothing"
    want = np.array([float(v) for v in BALL_SOLIMP.split()])
    for con in ball:
        assert con.dim == 1, con.dim
        assert np.allclose(con.solimp, want), con.solimp


@pytest.mark.parametrize("tilt_deg", [30.0, 45.0, 50.0, 55.0])
def test_the_plunger_settles_at_high_tilt(tilt_deg: float) -> None:
    """At 30-55 deg of tilt the plunger comes to rest: six touches on the plate (one
    azimuth and wrist spin each), approached from a stand-off 10 mm back like a touch;
    1 s after the move, over 100 ms (ten of the indicator's 10 ms read windows) the ball
    stays in contact, the displacement's spread is below 0.05 um (a twentieth of the
    display's 1 um step, so a settled reading is one number: the arm is stopped and the
    contact frictionless, nothing should move it; measured below 1 nm) and its mean is
    the geometric one (:func:`_geometric_displacement`) within 0.3 um (measured below 1
    nm). On the near-hard contact (solimp d = 0.9999) the 20 g plunger chattered at all
    six poses at 45 deg and three of six at 50 (3-100 um of spread, the contact lost
    within the window, the mean 0.2-10 um off)."""
    twin = _twin(open_fixture=True)
    for seed in range(6):
        q, q_so = _tilted_touch(twin, "plate", tilt_deg, 0.005, seed=seed)
        twin.motor = q_so.copy()
        twin.rest(seed)
        twin.command(q, SPEED, ACCEL)
        assert twin.traj is not None
        twin.step(twin.traj.duration + 1.0)
        samples = []
        for _ in range(200):
            twin.step(twin.dt)
            samples.append(twin.contact())
        status = {c.status for c in samples}
        disp = np.array([c.displacement for c in samples])
        geo = _geometric_displacement(twin, "plate", twin.link_angles())
        print(f"{tilt_deg} deg, pose {seed}: {status}, spread {np.ptp(disp) * 1e6:.4f} um, "
              f"mean - geometric {(disp.mean() - geo) * 1e6:+.4f} um")
        assert status == {"contact"} and not twin.events, (seed, status, twin.events)
        assert np.ptp(disp) <= 0.05e-6, (seed, np.ptp(disp))
        assert abs(disp.mean() - geo) <= 0.3e-6, (seed, disp.mean() - geo)


def test_touches_up_to_55_deg_fit_the_true_model(monkeypatch: pytest.MonkeyPatch) -> None:
    """A session of 24 random touches at tilts up to 55 deg
    (:func:`rig.program.generate_program`'s ``tilt_max_deg``) on the geometric-only
    twin: every clean reading equals the true model's prediction at the recorded joints
    (:func:`calib.synthetic.true_readings`) within 0.2 um, at least 6 of them above 45
    deg. The data frame's 1 um step is taken out (``display_value`` the identity; the
    profile has no noise or quantisation), so what is left is the contact's physics:
    the readout adds the penetration back exactly and the arm's deflection under the
    1-1.5 N of the plunger is below 0.1 um (joints of 1e7-1e8 N m/rad); measured 0.08 um
    at most (seed 4, 23 clean touches, 7 above 45 deg). With the readout taking the
    penetration as plunger travel and the near-hard contact, the same session read up
    to 1.8 um short at 40-52 deg and 11.5 um at 54.5 deg."""
    monkeypatch.setattr("sim.backends.display_value",
                        lambda value, family="mitutoyo": value)
    twin = _twin()
    program = generate_program(twin.nominal, twin.gauge, 24, seed=4, design="random",
                               tilt_max_deg=55.0)
    records = _run(twin, program)[0]
    clean = [r for r in records if r.status == "ok" and not r.flags]
    q = np.array([r.q for r in clean])
    faces = np.array([r.face for r in clean])
    got = np.array([r.reading for r in clean], dtype=float)
    err = (got - true_readings(twin.truth, faces, q)) * 1e6
    kin = twin.truth.robot.kin_vector()
    normal = np.array([twin.truth.planes[str(f)][0] for f in faces])
    tilt = np.degrees(np.arccos(np.einsum("ni,ni->n", -normal, flange(kin, q)[:, :3, 2])))
    for t, e in sorted(zip(tilt, err, strict=True)):
        print(f"tilt {t:5.1f} deg: {e:+.3f} um")
    assert len(clean) >= 18 and np.sum(tilt > 45.0) >= 6, (len(clean), np.sort(tilt))
    assert np.max(np.abs(err)) <= 0.2, err
