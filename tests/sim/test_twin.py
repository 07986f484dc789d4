"""The twin: physics readings against the analytic oracle, saturation, misses,
compliance, determinism."""

from __future__ import annotations

import tempfile
from functools import cache
from pathlib import Path

import mujoco
import numpy as np
import yaml

from calib.clearance import clearance, fixture_boxes, path_clearance
from calib.gauge import Gauge, load_gauge
from calib.synthetic import plan_touches, true_readings
from sim.mjcf import PLUNGER_RANGE
from sim.profile import load_profile
from sim.touch import TouchResult, lift, standoff, touch
from sim.twin import Twin
from tests.conftest import GAUGES, ROOT, gauge

PROFILES = ROOT / "configs" / "twins"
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


def _session(twin: Twin, faces: list[str], per_face: int, seed: int,
             margin: float = 0.010, clear: bool = False) -> list[tuple[str, TouchResult]]:
    rng = np.random.default_rng(seed)
    out = []
    for f in faces:
        normal = twin.gauge.faces[twin.gauge.index(f)].normal
        q = plan_touches(twin.nominal, twin.gauge, f, per_face, rng, truth=twin.truth,
                         margin=margin)
        so, li = standoff(twin.nominal, q, 0.02), lift(twin.nominal, q, normal, 0.15)
        if clear:
            # keep the arm and the indicator body 15 mm off the fixture (nominal model)
            boxes = fixture_boxes(twin.gauge)
            own = np.array([[b.face == f for b in boxes]] * q.shape[0])
            keep = ((clearance(twin.nominal, q, boxes, tool_skip=own, tool_min=0.005) >= 0.015)
                    & (path_clearance(twin.nominal, li, so, boxes, tool_skip=own,
                                      tool_min=0.005) >= 0.015))
            q, so, li = q[keep], so[keep], li[keep]
        for k in range(q.shape[0]):
            out.append((f, touch(twin, q[k], so[k], speed=SPEED, accel=ACCEL, q_lift=li[k],
                                 settle=0.25)))
    return out


#: the oracle's faces: the plate (tool axis near vertical) and both angle plates (tilted)
ORACLE_FACES = ("plate", "angle_a", "angle_b")


@cache
def _oracle_run() -> tuple[list[tuple[str, TouchResult]], Twin]:
    twin = _twin(open_fixture=True)
    return _session(twin, list(ORACLE_FACES), 30, seed=3, clear=True), twin


def test_readings_match_the_analytic_oracle() -> None:
    """Acceptance 1: geometric-only, noise off, touches on three faces: the physics
    reading equals the analytic one (true model, true face) within 1 um RMS, 3 um max,
    over at least 60 clean readings, at least 15 on each face.

    The poses come from the synthetic planner, kept 15 mm clear of the fixture on the
    nominal model (:mod:`calib.clearance`); a touch that still ends in a protective
    stop is not a reading and must carry its flag (nothing silently wrong).

    30 poses a face, not 90 (issue 11 item 19): with noise off the difference is the
    display's 1 um step plus the contact's physics, and it does not depend on the pose
    (measured over 216 clean readings of 90 a face: 0.47 um RMS, 1.23 um max, correlation
    with the preload depth 0.04-0.11; the first 30 a face: the same 1.23 um max). The
    planner spreads the poses over the face and the whole 3-8 mm preload window, so 30 a
    face meet every depth and tilt the 90 did; a broken contact or readout is off by far
    more than 3 um on every reading, and the RMS of 60 readings is known to about
    0.05 um, well inside the 0.5 um to the bound."""
    results, twin = _oracle_run()
    print(f"oracle: {len(results)} attempted")
    ok = [r.status == "contact" and not r.flags for _, r in results]
    clean = [fr for fr, good in zip(results, ok, strict=True) if good]
    for (_f, r), good in zip(results, ok, strict=True):
        if not good:
            assert r.flags or r.status != "contact", r
    assert len(clean) >= 60, len(clean)
    per_face = {f: sum(cf == f for cf, _ in clean) for f in ORACLE_FACES}
    assert min(per_face.values()) >= 15, per_face
    for f, r in clean:
        assert r.face == f
    ana = np.array([true_readings(twin.truth, np.array([f]), r.q[None])[0] for f, r in clean])
    got = np.array([r.reading for _, r in clean])
    depth = got * 1e3
    assert depth.min() <= 3.5 and depth.max() >= 7.5, (depth.min(), depth.max())
    err = (got - ana) * 1e6
    assert np.sqrt(np.mean(err**2)) <= 1.0, err
    assert np.max(np.abs(err)) <= 3.0, err


def test_over_travel_is_saturation_not_a_number() -> None:
    """Acceptance 2a: a target 5 mm past the travel stops the arm, flags saturation and
    the indicator reports over-range; the plunger never passes its range."""
    twin = _twin()
    rng = np.random.default_rng(0)
    q = plan_touches(twin.nominal, twin.gauge, "plate", 1, rng, truth=twin.truth,
                     margin=0.02, preload=(PLUNGER_RANGE + 0.005, PLUNGER_RANGE + 0.005))
    so = standoff(twin.nominal, q, 0.02)
    r = touch(twin, q[0], so[0], speed=SPEED, accel=ACCEL, settle=0.2)
    assert "saturated" in r.flags
    assert r.status == "saturated" and r.reading > PLUNGER_RANGE
    j = twin.model.jnt_qposadr[mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_JOINT,
                                                 "plunger")]
    assert twin.data.qpos[j] <= PLUNGER_RANGE + 2e-4


def test_a_touch_that_misses_the_face_is_no_contact() -> None:
    """Acceptance 2b: aim 30 mm outside the block top: nothing is touched."""
    twin = _twin()
    rng = np.random.default_rng(1)
    q = plan_touches(twin.nominal, twin.gauge, "block_top", 1, rng, truth=twin.truth)
    from calib.kinematics import flange
    from calib.synthetic import solve_ik

    t = flange(twin.nominal.kin_vector(), q).copy()
    t[:, :3, 3] += np.array([0.0, 0.030, 0.0])  # beside the 9 mm wide block, above the plate
    q_off, ok = solve_ik(twin.nominal.kin_vector(), t, q)
    assert ok.all()
    so = standoff(twin.nominal, q_off, 0.02)
    r = touch(twin, q_off[0], so[0], speed=SPEED, accel=ACCEL, settle=0.2)
    assert r.status == "no contact" and abs(r.reading) < 1e-6 and not r.flags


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


def test_same_seed_same_readings() -> None:
    """Acceptance 4: two runs with one seed give identical readings."""
    a = _session(_twin("default", seed=5), ["plate"], 4, seed=9)
    b = _session(_twin("default", seed=5), ["plate"], 4, seed=9)
    assert [r.reading for _, r in a] == [r.reading for _, r in b]
    c = _session(_twin("default", seed=6), ["plate"], 4, seed=9)
    assert [r.reading for _, r in a] != [r.reading for _, r in c]


def test_the_truth_is_written_for_evaluation(tmp_path: Path) -> None:
    from calib.robot import load_robot

    twin = _twin()
    rob, faces = twin.write_truth(tmp_path)
    truth = load_robot(rob)
    np.testing.assert_allclose(truth.kin_vector(), twin.truth.robot.kin_vector(), atol=1e-9)
    assert "plate" in faces.read_text()
    assert "truth" not in str(twin.describe()).lower()
