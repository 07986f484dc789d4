"""Issue 13 item 3 (``calib.export``): the URDF, the modified and standard D-H tables and
the JSON reproduce dialcal's kinematics; acceptance "the URDF and MDH round trips hold
to 1e-9 m".

The URDF is read by two independent parsers, pinocchio (urdfdom underneath) and
yourdfpy, and their forward kinematics of ``flange`` and ``stylus_ball`` is compared
with :func:`calib.kinematics.flange` and :func:`calib.kinematics.stylus` (reading 0) at
100 random poses within the joint limits, for the nominal JR680 (joint 2's origin is
exactly at rpy pitch -90 deg) and a perturbed one (Hayati beta2 = 0.05 deg, every
other parameter off by its prior). The D-H tables are read back from their text and
evaluated with formulas written out here, not with the code under test. Measured
(this file, 2026-12-15): every position error below 3e-15 m, rotation below 3e-15.
"""

from __future__ import annotations

import csv
import io
import json
import math
import xml.etree.ElementTree as ET
from dataclasses import replace
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from calib import kinematics as K
from calib.compliance import Compliance, body_positions, gravity_torque
from calib.errors import DataError
from calib.export import (
    DH_COLUMNS,
    MDH_COLUMNS,
    NAMESPACE,
    dh_text,
    export_text,
    json_text,
    mdh_text,
    rpy_from_matrix,
    urdf_text,
)
from calib.robot import Robot
from calib.synthetic import perturb_robot

TOL_M = 1e-9
TOL_ROT = 1e-9
N_POSES = 100


@pytest.fixture(scope="module")
def perturbed(jr680: Robot) -> Robot:
    """A calibrated-like JR680: every parameter off by its prior, Hayati beta2 != 0, and
    a compliance with posterior sigmas (the URDF parsers must ignore its element)."""
    robot = perturb_robot(jr680, np.random.default_rng(7))
    assert jr680.hayati[1] and abs(robot.dh[1, 4]) > 1e-4      # beta2 really acts
    assert robot.tool.offset_x != 0 and robot.tool.offset_y != 0
    comp = Compliance(c=np.array([0.0, 0.12, 0.31, 0.0, 2.5, 0.0]) * 1e-6,
                      estimate=(False, True, True, False, False, False),
                      sigma=np.array([0.0, 0.1, 0.1, 0.0, 0.0, 0.0]) * 1e-6,
                      std=np.array([0.0, 0.013, 0.071, 0.0, 0.0, 0.0]) * 1e-6)
    return replace(robot, compliance=comp)


def poses(robot: Robot, seed: int = 0) -> np.ndarray:
    """N_POSES joint vectors (N, 6) rad uniform within the joint limits."""
    lo, hi = robot.joint_limits.T
    return np.random.default_rng(seed).uniform(lo, hi, (N_POSES, 6))


def reference(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """dialcal's flange frames (N, 4, 4) and stylus-ball centres at reading 0 (N, 3)."""
    kin = robot.kin_vector()
    return K.flange(kin, q), K.stylus(kin, q, np.zeros(len(q)))


def rot_error(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (rad) of a^T b for rotations (3, 3)."""
    return float(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1.0, 1.0))
                 if np.trace(a.T @ b) < 2.999999 else np.linalg.norm(a - b))


def robots(jr680: Robot, perturbed: Robot) -> dict[str, Robot]:
    return {"nominal": jr680, "perturbed": perturbed}


@pytest.mark.parametrize("which", ["nominal", "perturbed"])
def test_urdf_forward_kinematics_in_pinocchio(which: str, jr680: Robot,
                                              perturbed: Robot) -> None:
    robot = robots(jr680, perturbed)[which]
    model = pin.buildModelFromXML(urdf_text(robot))
    data = model.createData()
    # q maps one to one: six revolute joints named joint1..joint6, one coordinate each,
    # in chain order, and no offset (pinocchio reads no URDF calibration tag)
    assert model.nq == 6 and model.nv == 6
    assert list(model.names)[1:] == [f"joint{i}" for i in range(1, 7)]
    assert [model.joints[k].idx_q for k in range(1, 7)] == list(range(6))
    np.testing.assert_allclose(model.lowerPositionLimit, robot.joint_limits[:, 0], rtol=0,
                               atol=0)
    np.testing.assert_allclose(model.upperPositionLimit, robot.joint_limits[:, 1], rtol=0,
                               atol=0)
    fl = model.getFrameId("flange", pin.BODY)
    ball = model.getFrameId("stylus_ball", pin.BODY)
    q = poses(robot)
    t6, p = reference(robot, q)
    pos, rot = [], []
    for k in range(len(q)):
        pin.framesForwardKinematics(model, data, q[k])
        f = data.oMf[fl]
        pos.append(max(np.linalg.norm(f.translation - t6[k, :3, 3]),
                       np.linalg.norm(data.oMf[ball].translation - p[k])))
        rot.append(max(rot_error(f.rotation, t6[k, :3, :3]),
                       rot_error(data.oMf[ball].rotation, t6[k, :3, :3])))
    print(f"{which}: pinocchio max position error {max(pos):.2e} m, rotation {max(rot):.2e}")
    assert max(pos) < TOL_M
    assert max(rot) < TOL_ROT


@pytest.mark.parametrize("which", ["nominal", "perturbed"])
def test_urdf_forward_kinematics_in_yourdfpy(which: str, jr680: Robot,
                                             perturbed: Robot) -> None:
    robot = robots(jr680, perturbed)[which]
    urdf = yourdfpy.URDF.load(io.StringIO(urdf_text(robot)), load_meshes=False)
    assert urdf.actuated_joint_names == [f"joint{i}" for i in range(1, 7)]
    q = poses(robot, seed=1)
    t6, p = reference(robot, q)
    pos, rot = [], []
    for k in range(len(q)):
        urdf.update_cfg(q[k])
        f = urdf.get_transform("flange", "base_link")
        b = urdf.get_transform("stylus_ball", "base_link")
        pos.append(max(np.linalg.norm(f[:3, 3] - t6[k, :3, 3]),
                       np.linalg.norm(b[:3, 3] - p[k])))
        rot.append(rot_error(f[:3, :3], t6[k, :3, :3]))
    print(f"{which}: yourdfpy max position error {max(pos):.2e} m, rotation {max(rot):.2e}")
    assert max(pos) < TOL_M
    assert max(rot) < TOL_ROT


def test_urdf_masses_and_centre_of_mass_in_pinocchio(perturbed: Robot) -> None:
    """The inertials carry the mass model: pinocchio's total mass, centre of mass and
    gravity torque equal dialcal's (calib.compliance), so each COM is in the right
    frame (link i's COM is given in D-H frame i, which is not URDF link i)."""
    mass = perturbed.mass
    assert mass is not None
    # a tool and a payload on the flange too, so the combined flange body is tested
    m = mass.mass.copy()
    com = mass.com.copy()
    m[6], com[6] = 0.5, [0.01, -0.02, 0.06]
    m[7], com[7] = 2.0, [0.0, 0.03, 0.15]
    bodies = replace(mass, mass=m, com=com)
    robot = replace(perturbed, mass=bodies)
    model = pin.buildModelFromXML(urdf_text(robot))
    data = model.createData()
    assert pin.computeTotalMass(model) == pytest.approx(float(m.sum()), rel=1e-14)
    q = poses(robot, seed=2)[:20]
    frames = K.chain(robot.kin_vector(), q).frames
    want_com = (m[None, :, None] * body_positions(frames, bodies)).sum(axis=1) / m.sum()
    tau = gravity_torque(robot.kin_vector(), q, bodies)
    for k in range(len(q)):
        np.testing.assert_allclose(pin.centerOfMass(model, data, q[k]), want_com[k],
                                   rtol=0, atol=1e-12)
        # pinocchio's g(q) holds the arm; dialcal's tau is the torque gravity exerts
        np.testing.assert_allclose(pin.computeGeneralizedGravity(model, data, q[k]),
                                   -tau[k], rtol=1e-9, atol=1e-9)


def test_urdf_without_mass_model_has_no_inertial(jr680: Robot) -> None:
    bare = replace(jr680, mass=None, compliance=None)
    text = urdf_text(bare)
    assert "<inertial" not in text and "compliance" not in text
    assert pin.computeTotalMass(pin.buildModelFromXML(text)) == 0.0


def test_urdf_compliance_element(perturbed: Robot) -> None:
    """Each revolute joint holds one namespaced compliance element with the YAML's
    values (urad per N m, full precision); a rigid robot has none."""
    root = ET.fromstring(urdf_text(perturbed))
    comp = perturbed.compliance
    assert comp is not None and comp.std is not None
    for k in range(6):
        joint = root.find(f"joint[@name='joint{k + 1}']")
        assert joint is not None
        found = joint.findall(f"{{{NAMESPACE}}}compliance")
        assert len(found) == 1
        e = found[0].attrib
        assert e["joint"] == f"joint{k + 1}"
        assert float(e["urad_per_Nm"]) == pytest.approx(comp.c[k] * 1e6, rel=1e-15)
        assert e["estimate"] == ("true" if comp.estimate[k] else "false")
        if comp.std[k] > 0:
            assert float(e["std_urad_per_Nm"]) == pytest.approx(comp.std[k] * 1e6, rel=1e-15)
        else:
            assert "std_urad_per_Nm" not in e
    third = root.find(f"joint[@name='joint3']/{{{NAMESPACE}}}compliance")
    assert third is not None
    assert float(third.attrib["urad_per_Nm"]) == pytest.approx(0.31, rel=1e-15)
    gravity = root.find(f"{{{NAMESPACE}}}gravity")
    assert gravity is not None and [float(v) for v in gravity.attrib["m_per_s2"].split()] \
        == [0.0, 0.0, -9.81]


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF's rpy: R = Rz(yaw) Ry(pitch) Rx(roll), written out."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


@pytest.mark.parametrize("pitch_sign", [1.0, -1.0])
def test_rpy_exact_at_and_near_gimbal_lock(pitch_sign: float) -> None:
    """A rotation that is a product (as an origin ``C_(i-1) Rz(theta_i)`` is) carries
    round-off of ~eps in every entry; the textbook atan2(R10, R00), atan2(R21, R22) then
    miss by ~eps / cos(pitch) near pitch = +-90 deg (measured: 2e-8 at 1e-8 from it,
    2.0 at it). The conversion stays at round-off there, at every distance, and away."""
    rng = np.random.default_rng(5)
    worst = 0.0
    for gap in [0.0, 1e-16, 1e-12, 1e-9, 1e-8, 1e-6, 1e-3, 0.3, 1.5]:
        for _ in range(20):
            roll, yaw = rng.uniform(-math.pi, math.pi, 2)
            exact = _rpy_matrix(np.array([roll, pitch_sign * (math.pi / 2 - gap), yaw]))
            turn = _rpy_matrix(rng.uniform(-math.pi, math.pi, 3))
            want = turn @ (turn.T @ exact)            # the same rotation, with round-off
            got = _rpy_matrix(rpy_from_matrix(want))
            worst = max(worst, float(np.abs(got - want).max()))
    assert worst < 1e-15


def _table(text: str, columns: tuple[str, ...]) -> tuple[dict[str, dict[str, float]],
                                                           np.ndarray]:
    """Rows of an exported D-H table by frame, and its header's tool_mm (3,) m."""
    lines = text.splitlines()
    tool = [ln for ln in lines if ln.startswith("# tool_mm:")]
    assert len(tool) == 1
    tool_m = np.array([float(v) for v in tool[0].split(":")[1].split(",")]) / 1e3
    reader = csv.DictReader([ln for ln in lines if not ln.startswith("#")])
    assert tuple(reader.fieldnames or ()) == columns
    rows = {r["frame"]: {k: float(v) for k, v in r.items() if k != "frame" and v != ""}
            for r in reader}
    return rows, tool_m


def _rx(a: float) -> np.ndarray:
    t = np.eye(4)
    t[1:3, 1:3] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    return t


def _ry(a: float) -> np.ndarray:
    t = np.eye(4)
    t[0, 0], t[0, 2], t[2, 0], t[2, 2] = math.cos(a), math.sin(a), -math.sin(a), math.cos(a)
    return t


def _rz(a: float) -> np.ndarray:
    t = np.eye(4)
    t[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    return t


def _tr(x: float = 0.0, z: float = 0.0) -> np.ndarray:
    t = np.eye(4)
    t[0, 3], t[2, 3] = x, z
    return t


def _mdh_row(r: dict[str, float], q: float) -> np.ndarray:
    """Craig: Rx(alpha_(i-1)) Tx(a_(i-1)) [Ry(beta_(i-1))] Rz(theta_i + q) Tz(d_i)."""
    return (_rx(math.radians(r["alpha_prev_deg"])) @ _tr(x=r["a_prev_mm"] / 1e3)
            @ _ry(math.radians(r["beta_prev_deg"])) @ _rz(math.radians(r["theta_deg"]) + q)
            @ _tr(z=r["d_mm"] / 1e3))


def _dh_row(r: dict[str, float], q: float) -> np.ndarray:
    """Standard: Rz(theta_i + q) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)."""
    return (_rz(math.radians(r["theta_deg"]) + q) @ _tr(z=r["d_mm"] / 1e3)
            @ _tr(x=r["a_mm"] / 1e3) @ _rx(math.radians(r["alpha_deg"]))
            @ _ry(math.radians(r["beta_deg"])))


def _check_table_fk(robot: Robot, text: str, columns: tuple[str, ...], mdh: bool) -> None:
    rows, tool = _table(text, columns)
    assert set(rows) == {*(str(i) for i in range(1, 7)), *(["flange"] if mdh else [])}
    q = poses(robot, seed=3)
    t6, p = reference(robot, q)
    pos, rot = [], []
    for k in range(len(q)):
        t = np.eye(4)
        for i in range(6):
            t = t @ (_mdh_row if mdh else _dh_row)(rows[str(i + 1)], q[k, i])
        if mdh:
            t = t @ _mdh_row(rows["flange"], 0.0)
        ball = t[:3, :3] @ tool + t[:3, 3]
        pos.append(max(np.linalg.norm(t[:3, 3] - t6[k, :3, 3]), np.linalg.norm(ball - p[k])))
        rot.append(rot_error(t[:3, :3], t6[k, :3, :3]))
    assert max(pos) < TOL_M
    assert max(rot) < TOL_ROT
    for i in range(6):
        np.testing.assert_allclose(np.radians([rows[str(i + 1)]["q_min_deg"],
                                               rows[str(i + 1)]["q_max_deg"]]),
                                   robot.joint_limits[i], rtol=1e-15)


@pytest.mark.parametrize("which", ["nominal", "perturbed"])
def test_mdh_table_forward_kinematics(which: str, jr680: Robot, perturbed: Robot) -> None:
    robot = robots(jr680, perturbed)[which]
    _check_table_fk(robot, mdh_text(robot), MDH_COLUMNS, mdh=True)


@pytest.mark.parametrize("which", ["nominal", "perturbed"])
def test_dh_table_forward_kinematics(which: str, jr680: Robot, perturbed: Robot) -> None:
    robot = robots(jr680, perturbed)[which]
    _check_table_fk(robot, dh_text(robot), DH_COLUMNS, mdh=False)


def test_mdh_is_not_a_relabelled_standard_table(jr680: Robot) -> None:
    """The JR680's standard and modified tables differ (alpha and a move down a row):
    the standard rows read with Craig's formula miss the flange by far."""
    rows, _ = _table(dh_text(jr680), DH_COLUMNS)
    relabelled = {f: {"alpha_prev_deg": r["alpha_deg"], "a_prev_mm": r["a_mm"],
                      "beta_prev_deg": r["beta_deg"], "theta_deg": r["theta_deg"],
                      "d_mm": r["d_mm"]} for f, r in rows.items()}
    q = poses(jr680, seed=4)[:5]
    t6, _ = reference(jr680, q)
    for k in range(len(q)):
        t = np.eye(4)
        for i in range(6):
            t = t @ _mdh_row(relabelled[str(i + 1)], q[k, i])
        assert np.linalg.norm(t[:3, 3] - t6[k, :3, 3]) > 0.05


def _robot_from_json(doc: dict[str, Any], like: Robot) -> Robot:
    """The parameters of the JSON export read back into a Robot (written here from the
    documented keys, not with the code under test)."""
    dh = np.array([[math.radians(j["theta_deg"]), j["d_mm"] / 1e3, j["a_mm"] / 1e3,
                    math.radians(j["alpha_deg"]), math.radians(j["beta_deg"])]
                   for j in doc["joints"]])
    t = doc["tool"]
    tool = replace(like.tool, length=t["length_mm"] / 1e3, offset_x=t["offset_x_mm"] / 1e3,
                   offset_y=t["offset_y_mm"] / 1e3, ball_radius=t["ball_radius_mm"] / 1e3,
                   gain_error=t["gain_error_ppm"] * 1e-6,
                   range=tuple(v / 1e3 for v in t["range_mm"]))
    return replace(like, name=doc["name"], dh=dh, tool=tool,
                   hayati=tuple(j["hayati"] for j in doc["joints"]),
                   joint_limits=np.radians([j["limits_deg"] for j in doc["joints"]]))


@pytest.mark.parametrize("which", ["nominal", "perturbed"])
def test_json_round_trip(which: str, jr680: Robot, perturbed: Robot) -> None:
    calibration = {"method": "lm", "date": "2026-12-15", "metrics": {"rmse_mm": 0.004}}
    robot = replace(robots(jr680, perturbed)[which], calibration=calibration)
    doc = json.loads(json_text(robot))
    assert doc["format"] == "dialcal-robot-export" and doc["format_version"] == 1
    back = _robot_from_json(doc, robot)
    np.testing.assert_allclose(back.kin_vector(), robot.kin_vector(), rtol=1e-15, atol=1e-18)
    np.testing.assert_allclose(back.joint_limits, robot.joint_limits, rtol=1e-15)
    assert back.hayati == robot.hayati and back.tool.range == pytest.approx(robot.tool.range)
    assert doc["calibration"] == calibration
    mass = robot.mass
    assert mass is not None
    bodies = doc["mass"]["bodies"]
    assert [b["name"] for b in bodies] == list(mass.names)
    np.testing.assert_allclose([b["mass_kg"] for b in bodies], mass.mass, rtol=1e-15)
    np.testing.assert_allclose([b["com_mm"] for b in bodies], mass.com * 1e3, rtol=1e-15,
                               atol=1e-15)
    assert [b["frame"] for b in bodies] == list(mass.frame)
    assert doc["mass"]["gravity_m_per_s2"] == list(mass.gravity)
    comp = robot.compliance
    assert comp is not None
    entries = doc["compliance"]["joints"]
    np.testing.assert_allclose([e["urad_per_Nm"] for e in entries], comp.c * 1e6, rtol=1e-15)
    assert [e["estimate"] for e in entries] == list(comp.estimate)


def test_json_without_mass_compliance_or_calibration(jr680: Robot) -> None:
    doc = json.loads(json_text(replace(jr680, mass=None, compliance=None)))
    assert not {"mass", "compliance", "calibration"} & set(doc)


def test_files_name_their_units_in_every_column(jr680: Robot) -> None:
    for cols in (MDH_COLUMNS, DH_COLUMNS):
        assert all(c == "frame" or c.endswith(("_deg", "_mm")) for c in cols)
    doc = json.loads(json_text(jr680))
    for j in doc["joints"]:
        assert set(j) == {"name", "theta_deg", "d_mm", "a_mm", "alpha_deg", "beta_deg",
                          "hayati", "limits_deg"}


def test_unknown_format_is_refused(jr680: Robot) -> None:
    with pytest.raises(DataError, match="expected one of urdf, mdh, dh, json"):
        export_text(jr680, "sdf")


def test_numbers_for_files_by_hand() -> None:
    """The shortest decimals that read back exactly: 63.7 mm for 0.0637 m (1000 m is
    63.70000000000001), 30 and -120 deg for their radians (degrees() gives
    29.999999999999996); -0.0 written 0.0; a non-finite number refused by name."""
    from calib.export import deg, mm, num
    assert mm(0.0637) == 63.7 and 0.0637 * 1e3 != 63.7
    assert deg(float(np.radians(30.0))) == 30.0
    assert deg(float(np.radians(-120.0))) == -120.0
    assert math.copysign(1.0, mm(-0.0)) == 1.0 and math.copysign(1.0, deg(-0.0)) == 1.0
    assert num(-0.0) == "0.0" and num(0.1) == "0.1"
    with pytest.raises(DataError, match="expected a finite number to export, got nan"):
        num(float("nan"))


def test_urdf_fixed_joint_names(jr680: Robot) -> None:
    """The fixed joints a consumer looks the flange and the stylus ball up by."""
    root = ET.fromstring(urdf_text(jr680))
    for name, parent, child in (("flange_joint", "link6", "flange"),
                                ("stylus_ball_joint", "flange", "stylus_ball")):
        assert root.find(f"joint[@name='{name}']/parent[@link='{parent}']") is not None
        assert root.find(f"joint[@name='{name}']/child[@link='{child}']") is not None
    origin = root.find("joint[@name='stylus_ball_joint']/origin")
    assert origin is not None
    t = jr680.tool
    assert np.allclose([float(v) for v in str(origin.get("xyz")).split()],
                       [t.offset_x, t.offset_y, t.length], atol=1e-15)


def test_urdf_effort_and_velocity_limits_are_written_0(jr680: Robot) -> None:
    """README: "URDF effort and velocity limits are written 0 (dialcal does not know
    them)": each of the six revolute joints has one <limit> whose effort and velocity
    are the literal 0 (a consumer reads no invented torque or speed), its lower/upper
    the robot file's joint limits; pinocchio reads them as 0 too."""
    text = urdf_text(jr680)
    root = ET.fromstring(text)
    revolute = root.findall("joint[@type='revolute']")
    assert [j.get("name") for j in revolute] == [f"joint{i}" for i in range(1, 7)]
    for k, joint in enumerate(revolute):
        limits = joint.findall("limit")
        assert len(limits) == 1, joint.get("name")
        limit = limits[0]
        assert limit.get("effort") == "0" and limit.get("velocity") == "0", limit.attrib
        assert [float(str(limit.get(a))) for a in ("lower", "upper")] == pytest.approx(
            list(jr680.joint_limits[k]), rel=1e-15)
    model = pin.buildModelFromXML(text)
    assert np.all(model.effortLimit == 0.0) and np.all(model.velocityLimit == 0.0)


def test_urdf_inertials_combine_bodies_by_the_mass_weighted_mean(jr680: Robot) -> None:
    """Two bodies on link 3 are one URDF inertial of their summed mass at the
    mass-weighted mean of their centres (each body's own inertial alone); a body of
    zero mass is left out; the tool and payload make the flange's, none when massless."""
    from calib.export import urdf_inertials
    assert jr680.mass is not None
    base = jr680.mass
    a, b = np.array([0.1, -0.05, 0.02]), np.array([-0.2, 0.03, 0.07])

    def with_bodies(masses: list[float], frames: list[int], coms: list[np.ndarray],
                    names: tuple[str, ...]) -> Robot:
        return replace(jr680, mass=replace(base, mass=np.array(masses),
                                           frame=np.array(frames), com=np.array(coms),
                                           names=names))

    two = urdf_inertials(with_bodies([30.0, 0.0, 90.0], [3, 4, 3], [a, a, b],
                                     ("link3", "link4", "link3")))
    only_a = urdf_inertials(with_bodies([30.0], [3], [a], ("link3",)))["link3"]
    only_b = urdf_inertials(with_bodies([90.0], [3], [b], ("link3",)))["link3"]
    assert set(two) == {"link3"}
    assert two["link3"][0] == pytest.approx(120.0)
    assert np.allclose(two["link3"][1], (30.0 * only_a[1] + 90.0 * only_b[1]) / 120.0,
                       atol=1e-15)
    tool = urdf_inertials(with_bodies([2.0, 6.0, 5.0], [6, 6, 6], [a, b, a],
                                      ("tool", "payload", "link6")))
    assert tool["flange"][0] == pytest.approx(8.0)
    assert np.allclose(tool["flange"][1], (2.0 * a + 6.0 * b) / 8.0, atol=1e-15)
    assert "link6" in tool
    none = urdf_inertials(with_bodies([0.0, 0.0, 5.0], [6, 6, 6], [a, b, a],
                                      ("tool", "payload", "link6")))
    assert "flange" not in none and none["link6"][0] == pytest.approx(5.0)
    light = urdf_inertials(with_bodies([0.3], [6], [a], ("tool",)))   # a 300 g indicator
    assert light["flange"][0] == pytest.approx(0.3) and np.allclose(light["flange"][1], a)


def test_the_calibration_block_in_the_files(jr680: Robot) -> None:
    """The URDF names the calibration (method, date, software; or that a block is
    there) in a comment; the JSON holds the block as strict JSON: the date as ISO
    text, NaN as null, numpy integers as numbers, other objects as text."""
    import datetime as dt
    from pathlib import Path
    cal = replace(jr680, calibration={"method": "lm", "date": dt.date(2026, 12, 15),
                                      "software": "dialcal 0.1", "extra": [np.int64(3),
                                      float("nan"), Path("a/b"), None, True]})
    text = urdf_text(cal)
    assert "a calibrated model (method lm, date 2026-12-15, software dialcal 0.1)" in text
    assert "a calibrated model (calibration block present)" in urdf_text(
        replace(jr680, calibration={"residual_mm": 0.1}))
    assert "a nominal model (no calibration block)" in urdf_text(jr680)
    # "--" may not appear in an XML comment: written "- -", the file still parses
    dashed = urdf_text(replace(jr680, calibration={"method": "lm--irls"}))
    assert "a calibrated model (method lm- -irls)" in dashed
    assert ET.fromstring(dashed) is not None
    block = json.loads(json_text(cal))["calibration"]
    assert block == {"method": "lm", "date": "2026-12-15", "software": "dialcal 0.1",
                     "extra": [3, None, "a/b", None, True]}



def test_the_report_and_the_export_make_the_same_values_json_safe(jr680: Robot) -> None:
    """One conversion (calib.io.json_safe) under report.json and the JSON export: a
    calibration block's dates and numpy arrays became text in one and a TypeError (a
    date) in the other, an array as '[1 2]' text in the export."""
    import datetime as dt
    from pathlib import Path

    from calib.report import to_json

    block = {"date": dt.date(2026, 12, 15), "at": dt.datetime(2026, 12, 15, 8, 30),
             "array": np.array([[1.5, np.nan], [2.0, np.inf]]), "f32": np.float32(0.5),
             "i64": np.int64(3), "flag": np.bool_(True), "tuple": (1, -math.inf),
             "path": Path("a/b"), "none": None}
    want = {"date": "2026-12-15", "at": "2026-12-15T08:30:00",
            "array": [[1.5, None], [2.0, None]], "f32": 0.5, "i64": 3, "flag": True,
            "tuple": [1, None], "path": "a/b", "none": None}
    assert json.loads(to_json(block)) == want
    assert json.loads(json_text(replace(jr680, calibration=block)))["calibration"] == want

def _with_uncertainty(robot: Robot) -> Robot:
    """``robot`` with a prior sigma on joints 2, 3 and a fitted std on joints 3, 5 only
    (rad per N m)."""
    comp = robot.compliance
    assert comp is not None
    return replace(robot, compliance=replace(
        comp, sigma=np.array([0.0, 2e-7, 1e-7, 0.0, 0.0, 0.0]),
        std=np.array([0.0, 0.0, 3e-8, 0.0, 5e-9, 0.0])))


def test_compliance_prior_and_std_in_urdf_and_json(jr680: Robot) -> None:
    """The prior sigma and the fitted std (urad per N m) are written where they are
    positive and only there, in the URDF's compliance elements and the JSON alike."""
    robot = _with_uncertainty(jr680)
    sigma = {2: 0.2, 3: 0.1}                       # urad per N m, by hand
    std = {3: 0.03, 5: 0.005}
    root = ET.fromstring(urdf_text(robot))
    entries = json.loads(json_text(robot))["compliance"]["joints"]
    assert [e["joint"] for e in entries] == [f"joint{k}" for k in range(1, 7)]
    for k in range(1, 7):
        e = root.find(f"joint[@name='joint{k}']/{{{NAMESPACE}}}compliance")
        assert e is not None
        for attrs in (e.attrib, entries[k - 1]):
            for key, want in (("sigma_urad_per_Nm", sigma), ("std_urad_per_Nm", std)):
                if k in want:
                    assert float(attrs[key]) == pytest.approx(want[k], rel=1e-12)
                else:
                    assert key not in attrs


def test_urdf_indicator_and_inertia_by_hand(jr680: Robot) -> None:
    """The indicator element holds the tool's ball radius, gain error and range in the
    units of its keys; each link's inertia, read back by yourdfpy, is the solid sphere
    the file's comment names: 2/5 m r^2 on the diagonal, 0 off it."""
    import re
    robot = replace(jr680, tool=replace(jr680.tool, ball_radius=0.0025, gain_error=3e-4,
                                        range=(0.0, 0.0125)))
    text = urdf_text(robot)
    ind = ET.fromstring(text).find(f"{{{NAMESPACE}}}indicator")
    assert ind is not None
    assert float(ind.attrib["ball_radius_mm"]) == 2.5
    assert float(ind.attrib["gain_error_ppm"]) == pytest.approx(300.0, rel=1e-12)
    assert [float(v) for v in ind.attrib["range_mm"].split(" ")] == [0.0, 12.5]
    said = re.search(r"a solid sphere of radius ([0-9.]+) mm", text)
    assert said is not None
    radius = float(said.group(1)) * 1e-3
    model = yourdfpy.URDF.load(io.StringIO(text), load_meshes=False).robot
    assert robot.mass is not None
    masses = dict(zip(robot.mass.names, robot.mass.mass, strict=True))
    seen = 0
    for link in model.links:
        if link.inertial is None or link.name not in masses:
            continue
        m = masses[link.name]
        assert link.inertial.mass == pytest.approx(m)
        np.testing.assert_allclose(link.inertial.inertia, 0.4 * m * radius**2 * np.eye(3),
                                   rtol=1e-12, atol=0.0)
        np.testing.assert_allclose(link.inertial.origin[:3, :3], np.eye(3), atol=0.0)
        seen += 1
    assert seen == 6


def test_json_header_fields(jr680: Robot) -> None:
    """What a reader identifies the file by: the software and version that wrote it,
    the convention, and the documentation fields; strict JSON, indented."""
    from calib import __version__
    text = json_text(jr680)
    doc = json.loads(text)
    assert doc["software"] == f"dialcal {__version__}"
    assert doc["convention"] == "standard_dh"
    assert "Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)" in doc["formula"]
    assert "D-H frame i" in doc["mass"]["com_frame"]
    assert doc["compliance"]["model"] == "q_link = q_encoder + c tau_gravity"
    assert text.startswith('{\n  "format": "dialcal-robot-export",\n')


@pytest.mark.parametrize("fmt", ["urdf", "mdh", "dh", "json"])
def test_export_text_is_the_named_format(fmt: str, jr680: Robot) -> None:
    want = {"urdf": urdf_text, "mdh": mdh_text, "dh": dh_text, "json": json_text}[fmt]
    assert export_text(jr680, fmt) == want(jr680)
