"""A robot model for other programs: URDF, modified (Craig) and standard D-H tables, JSON.

``dialcal export`` (:mod:`rig.export`) writes these from a nominal or a calibrated
robot YAML, so a controller, a planner or an IK solver gets the calibrated geometry.
Every number is written in full precision (``repr``: the shortest text that reads back
as the same double), so the files reproduce :mod:`calib.kinematics` to round-off
(``tests/calib/test_export.py``: 1e-9 m and 1e-9 rad at 100 poses, in practice 1e-15).

The chain being exported (:func:`calib.kinematics.joint_transforms`, SI):

    T_i = Rz(theta_i + q_i) C_i,   C_i = Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i),
    flange = T_1 ... T_6,   stylus ball at reading 0 = flange @ [tx, ty, L0].

**URDF** (:func:`urdf_text`). A URDF joint is ``origin`` (fixed) then a rotation by q
about ``axis``; the D-H joint rotates about z of frame i-1 *before* its constant part.
Regrouping the chain as

    flange = [Rz(theta_1)] Rz(q_1) [C_1 Rz(theta_2)] Rz(q_2) ... [C_5 Rz(theta_6)] Rz(q_6) [C_6]

gives joint ``jointi`` the origin ``C_(i-1) Rz(theta_i)`` (``C_0`` = identity), axis
``0 0 1``, no offset: the URDF's q is dialcal's encoder angle q, and ``theta_i`` sits in
the origin's rpy. The fixed joint ``flange_joint`` (``link6`` -> ``flange``) has origin
``C_6``, and ``stylus_ball_joint`` (``flange`` -> ``stylus_ball``) the translation
``[tx, ty, L0]`` (no rotation). Hayati's beta is part of ``C_(i-1)`` and so of the next
joint's rpy. Consequently the URDF link ``linki`` is NOT D-H frame i: it is frame i-1
turned by ``theta_i + q_i`` about its z, and D-H frame i is ``linki @ C_i``; only
``flange`` (= D-H frame 6) coincides. An origin's rotation is written as URDF rpy
(``R = Rz(yaw) Ry(pitch) Rx(roll)``) by :func:`rpy_from_matrix`, which stays exact at
pitch = +-90 deg: the JR680's joint 2 origin (``Rx(-90) Rz(-90)``) is exactly there.

Masses (when the robot has a mass model, :class:`calib.compliance.MassModel`): the
centre of mass of link i is given in D-H frame i, so its ``<inertial>`` origin in
``linki`` is ``C_i @ com_i``; the tool and the payload (flange frame) are one combined
body on ``flange``. dialcal's bodies are point masses: the rotational inertia is not
known, and the file gives each body that of a solid sphere of :data:`SPHERE_RADIUS`
(``0.4 m r^2``, small but positive definite), which says so in a comment. Gravity,
the compliance and the indicator are in elements of the namespace :data:`NAMESPACE`
(prefix ``dialcal``), which URDF parsers ignore (pinocchio's and yourdfpy's do, tested)::

    <dialcal:compliance joint="joint2" urad_per_Nm="0.1" estimate="true"
                        sigma_urad_per_Nm="0.1" std_urad_per_Nm="0.02"/>   inside joint2
    <dialcal:gravity m_per_s2="0 0 -9.81"/>                                under <robot>
    <dialcal:indicator ball_radius_mm="1" gain_error_ppm="0" range_mm="-0.1 12.7"/>

with the model ``q_link = q_encoder + c_i tau_i`` of :mod:`calib.compliance`. Joint
limits are the YAML's; ``effort`` and ``velocity`` (which URDF requires) are not known
to dialcal and written as 0.

**Modified (Craig) D-H** (:func:`mdh_rows`). Craig's frame i sits on joint i's axis:
``T_i = Rx(alpha_(i-1)) Tx(a_(i-1)) Rz(theta_i + q_i) Tz(d_i)``. It is not a per-row
relabelling of the standard table: because ``Rz`` commutes with ``Tz`` and ``Tx`` with
``Rx``, the standard chain regroups as

    flange = M_1 ... M_6 F,
    M_i = Rx(alpha_(i-1)) Tx(a_(i-1)) Ry(beta_(i-1)) Rz(theta_i + q_i) Tz(d_i),
    F = Rx(alpha_6) Tx(a_6) Ry(beta_6),

with the standard ``alpha_i, a_i, beta_i`` of row i moved to row i+1 (row 1 gets
``alpha_0 = a_0 = beta_0 = 0``: the base transform is the identity) and those of row 6
left over as the fixed flange transform F, the table's row ``flange`` (theta = d = 0).
Hayati's beta is a column ``beta_prev_deg``: ``Ry(beta_(i-1))`` right after
``Tx(a_(i-1))``, zero except after a Hayati joint. The stylus ball is
``[tx, ty, L0]`` in the flange frame, as in the robot YAML (the header's ``tool_mm``).

**Standard D-H** (:func:`dh_text`): the rows of the robot YAML (theta, d, a, alpha,
beta), ``T_i`` above, frame 6 the flange.

**JSON** (:func:`json_dict`): ``format: dialcal-robot-export``, ``format_version``
(:data:`FORMAT_VERSION`), the standard D-H rows with their joint limits, the tool, the
masses, the compliance and the ``calibration`` block when present, mm / deg / kg /
urad per N m with the unit in every key.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from typing import Any

import numpy as np

from calib import __version__
from calib.errors import DataError
from calib.io import json_safe
from calib.kinematics import N_JOINTS, FloatArray, joint_transforms
from calib.robot import Robot

FORMAT_VERSION = 1
"""Version of the JSON export (``format_version``) and of the D-H tables' header."""
NAMESPACE = "https://dialcal.example/urdf/1"
"""XML namespace of dialcal's URDF extension elements (prefix ``dialcal``)."""
SPHERE_RADIUS = 0.01
"""m: the URDF gives each point mass the inertia of a solid sphere this size."""
JOINT_NAMES = tuple(f"joint{i + 1}" for i in range(N_JOINTS))
LINK_NAMES = ("base_link", *(f"link{i + 1}" for i in range(N_JOINTS)), "flange", "stylus_ball")
MDH_COLUMNS = ("frame", "alpha_prev_deg", "a_prev_mm", "beta_prev_deg", "theta_deg", "d_mm",
               "q_min_deg", "q_max_deg")
DH_COLUMNS = ("frame", "theta_deg", "d_mm", "a_mm", "alpha_deg", "beta_deg", "q_min_deg",
              "q_max_deg")


def num(x: float) -> str:
    """A number in full precision: the shortest text that reads back as the same double
    (``-0.0`` written ``0.0``)."""
    x = float(x)
    if not math.isfinite(x):
        raise DataError(f"expected a finite number to export, got {x!r}")
    return repr(x + 0.0)


def _fewest_digits(value: float, exact: Callable[[float], bool]) -> float:
    """``value`` rounded to the fewest decimals for which ``exact`` still holds (e.g.
    -120.0, not -119.99999999999999, for degrees(radians(-120))); ``value`` itself
    when no rounding does."""
    for digits in range(17):
        cand = round(value, digits)
        if exact(cand):
            return cand + 0.0
    return value + 0.0


def deg(rad: float) -> float:
    """An angle (rad) in degrees for a file: the shortest number of degrees that
    ``np.radians`` (what :func:`calib.robot.load_robot` applies) turns back into exactly
    ``rad``, else ``degrees(rad)`` (1 ulp off)."""
    rad = float(rad)
    return _fewest_digits(math.degrees(rad), lambda v: float(np.radians(v)) == rad)


def mm(m: float) -> float:
    """A length (m) in mm for a file: the shortest number that ``/ 1000`` (what
    :func:`calib.robot.load_robot` applies) turns back into exactly ``m``, else
    ``1000 m``."""
    m = float(m)
    return _fewest_digits(m * 1e3, lambda v: v / 1000.0 == m)


def rpy_from_matrix(rot: FloatArray) -> FloatArray:
    """URDF roll, pitch, yaw (3,) rad of a rotation matrix (3, 3): ``R = Rz(yaw)
    Ry(pitch) Rx(roll)``, exact to round-off at every pitch, +-90 deg included.

    The pitch comes from ``atan2(-R20, hypot(R00, R10))``. Near pitch = +90 deg only
    ``roll - yaw`` is well determined by the matrix, near -90 deg only ``roll + yaw``;
    the textbook ``atan2(R10, R00)``, ``atan2(R21, R22)`` divide noise by cos(pitch)
    there. So the well-determined combination comes from entries that stay of order 1
    (``R01 -+ R12``, ``R02 +- R11``, scaled by ``1 +- sin(pitch)``), and the other from
    the textbook angles, whose error (eps / cos pitch) the matrix only feels times
    cos(pitch)."""
    r = np.asarray(rot, dtype=float)
    cp = math.hypot(r[0, 0], r[1, 0])
    pitch = math.atan2(-r[2, 0], cp)
    yaw0 = math.atan2(r[1, 0], r[0, 0])
    roll0 = math.atan2(r[2, 1], r[2, 2])
    if pitch >= 0:
        good = math.atan2(r[0, 1] - r[1, 2], r[0, 2] + r[1, 1])     # roll - yaw
        other, sign = roll0 + yaw0, 1.0
        good = (roll0 - yaw0) + math.remainder(good - (roll0 - yaw0), 2 * math.pi)
    else:
        good = math.atan2(-(r[0, 1] + r[1, 2]), r[1, 1] - r[0, 2])   # roll + yaw
        other, sign = roll0 - yaw0, -1.0
        good = (roll0 + yaw0) + math.remainder(good - (roll0 + yaw0), 2 * math.pi)
    # pitch >= 0: good = roll - yaw, other = roll + yaw; else good = roll + yaw, other =
    # roll - yaw
    roll = (good + other) / 2
    yaw = sign * (other - good) / 2
    return np.array([math.remainder(roll, 2 * math.pi), pitch, math.remainder(yaw, 2 * math.pi)])


def _rz(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    return out


def constant_parts(robot: Robot) -> FloatArray:
    """``C_i = Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)`` (6, 4, 4): the joint transforms
    of :func:`calib.kinematics.joint_transforms` at ``q = -theta`` (exactly zero angle)."""
    kin = robot.kin_vector()
    return joint_transforms(kin, -robot.dh[:, 0])


def urdf_origins(robot: Robot) -> list[tuple[str, str, str, FloatArray]]:
    """The URDF joints: (name, parent link, child link, origin (4, 4) in the parent link)
    for ``joint1``..``joint6`` (revolute about z), ``flange_joint`` and
    ``stylus_ball_joint`` (fixed); see the module for the split."""
    c = constant_parts(robot)
    out = []
    prev = np.eye(4)
    for i in range(N_JOINTS):
        out.append((JOINT_NAMES[i], LINK_NAMES[i], LINK_NAMES[i + 1],
                    prev @ _rz(float(robot.dh[i, 0]))))
        prev = c[i]
    out.append(("flange_joint", "link6", "flange", c[-1]))
    ball = np.eye(4)
    t = robot.tool
    ball[:3, 3] = [t.offset_x, t.offset_y, t.length]
    out.append(("stylus_ball_joint", "flange", "stylus_ball", ball))
    return out


def urdf_inertials(robot: Robot) -> dict[str, tuple[float, FloatArray]]:
    """Link name -> (mass kg, centre of mass (3,) m in that URDF link) of the mass
    model: link i's COM moved from D-H frame i into ``linki`` (``C_i @ com``), the tool
    and the payload as one body on ``flange``. Empty without a mass model; a body of
    zero mass is left out."""
    mass = robot.mass
    if mass is None:
        return {}
    c = constant_parts(robot)
    out: dict[str, tuple[float, FloatArray]] = {}
    on_flange = np.zeros(4)                       # sum m, sum m com (flange frame)
    for b in range(len(mass.mass)):
        m, frame, com = float(mass.mass[b]), int(mass.frame[b]), mass.com[b]
        if m <= 0:
            continue
        if mass.names[b].startswith("link") and frame <= N_JOINTS:
            cm = c[frame - 1, :3, :3] @ com + c[frame - 1, :3, 3]
            name = LINK_NAMES[frame]
            if name in out:                       # two bodies on one link: combine
                m0, cm0 = out[name]
                cm = (m0 * cm0 + m * cm) / (m0 + m)
                m += m0
            out[name] = (m, cm)
        else:                                     # the tool, the payload: flange frame
            on_flange += np.array([m, *(m * com)])
    if on_flange[0] > 0:
        out["flange"] = (float(on_flange[0]), on_flange[1:] / on_flange[0])
    return out


def _xyz(v: FloatArray) -> str:
    return " ".join(num(x) for x in v)


def _comment(text: str) -> Any:
    """An XML comment (``--`` is not allowed in one)."""
    return ET.Comment(" " + text.replace("--", "- -") + " ")


def _calibrated(robot: Robot) -> str:
    cal = robot.calibration
    if not cal:
        return "a nominal model (no calibration block)"
    what = ", ".join(f"{k} {cal[k]}" for k in ("method", "date", "software") if k in cal)
    return f"a calibrated model ({what or 'calibration block present'})"


def urdf_text(robot: Robot) -> str:
    """The URDF of ``robot`` (see the module): links ``base_link``, ``link1``..``link6``,
    ``flange``, ``stylus_ball``; joints ``joint1``..``joint6`` (revolute, the YAML's
    limits), ``flange_joint`` and ``stylus_ball_joint`` (fixed)."""
    ET.register_namespace("dialcal", NAMESPACE)
    root = ET.Element("robot", {"name": robot.name})
    root.append(_comment(f"written by dialcal {__version__} export from {_calibrated(robot)}"))
    root.append(_comment(
        "joint i turns link i about z of D-H frame i-1; its origin is C_(i-1) Rz(theta_i), "
        "C = Tz(d) Tx(a) Rx(alpha) Ry(beta), so q here is the encoder angle, no offset. "
        "flange = D-H frame 6; stylus_ball = the indicator's ball centre at reading 0."))
    inertials = urdf_inertials(robot)
    if inertials:
        root.append(_comment(
            "inertial: dialcal's mass model has point masses only; the inertia written is "
            f"a solid sphere of radius {SPHERE_RADIUS * 1e3:g} mm (0.4 m r^2), NOT a "
            "measured one"))
    for name in LINK_NAMES:
        link = ET.SubElement(root, "link", {"name": name})
        if name in inertials:
            m, com = inertials[name]
            i = 0.4 * m * SPHERE_RADIUS**2
            inertial = ET.SubElement(link, "inertial")
            ET.SubElement(inertial, "origin", {"xyz": _xyz(com), "rpy": "0 0 0"})
            ET.SubElement(inertial, "mass", {"value": num(m)})
            ET.SubElement(inertial, "inertia", {"ixx": num(i), "ixy": "0", "ixz": "0",
                                                "iyy": num(i), "iyz": "0", "izz": num(i)})
    comp = robot.compliance
    for k, (name, parent, child, origin) in enumerate(urdf_origins(robot)):
        revolute = k < N_JOINTS
        joint = ET.SubElement(root, "joint", {"name": name,
                                              "type": "revolute" if revolute else "fixed"})
        ET.SubElement(joint, "parent", {"link": parent})
        ET.SubElement(joint, "child", {"link": child})
        ET.SubElement(joint, "origin", {"xyz": _xyz(origin[:3, 3]),
                                        "rpy": _xyz(rpy_from_matrix(origin[:3, :3]))})
        if not revolute:
            continue
        ET.SubElement(joint, "axis", {"xyz": "0 0 1"})
        lo, hi = robot.joint_limits[k]
        ET.SubElement(joint, "limit", {"lower": num(lo), "upper": num(hi), "effort": "0",
                                       "velocity": "0"})
        if comp is not None:
            attrs = {"joint": name, "urad_per_Nm": num(comp.c[k] * 1e6),
                     "estimate": "true" if comp.estimate[k] else "false"}
            if comp.sigma[k] > 0:
                attrs["sigma_urad_per_Nm"] = num(comp.sigma[k] * 1e6)
            if comp.std is not None and comp.std[k] > 0:
                attrs["std_urad_per_Nm"] = num(comp.std[k] * 1e6)
            ET.SubElement(joint, f"{{{NAMESPACE}}}compliance", attrs)
    if robot.mass is not None:
        ET.SubElement(root, f"{{{NAMESPACE}}}gravity", {"m_per_s2": _xyz(robot.mass.gravity)})
    t = robot.tool
    ET.SubElement(root, f"{{{NAMESPACE}}}indicator", {
        "ball_radius_mm": _mm(t.ball_radius), "gain_error_ppm": num(t.gain_error * 1e6),
        "range_mm": " ".join(_mm(v) for v in t.range)})
    ET.indent(root)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def mdh_rows(robot: Robot) -> FloatArray:
    """The modified (Craig) D-H table (7, 5): rows frames 1..6 and the fixed flange,
    columns alpha_prev, a_prev, beta_prev, theta, d (rad, m, rad, rad, m); see the
    module for the conversion."""
    dh = robot.dh
    out = np.zeros((N_JOINTS + 1, 5))
    out[1:, 0] = dh[:, 3]          # alpha_(i-1)
    out[1:, 1] = dh[:, 2]          # a_(i-1)
    out[1:, 2] = dh[:, 4]          # beta_(i-1)
    out[:N_JOINTS, 3] = dh[:, 0]   # theta_i
    out[:N_JOINTS, 4] = dh[:, 1]   # d_i
    return out


def _header(robot: Robot, title: str, formula: list[str]) -> list[str]:
    t = robot.tool
    lines = [f"dialcal {title} of {robot.name!r}, format {FORMAT_VERSION}, written by dialcal "
             f"{__version__} export from {_calibrated(robot)}", *formula,
             "q_i: the encoder angle (no offset: theta_i is the joint's zero); limits "
             "q_min_deg, q_max_deg from the robot YAML",
             "the stylus-ball centre at reading 0 in the flange frame (x, y, z), the tool:",
             f"tool_mm: {_mm(t.offset_x)}, {_mm(t.offset_y)}, {_mm(t.length)}"]
    return [f"# {line}\n" for line in lines]


def _deg(x: float) -> str:
    return num(deg(x))


def _mm(x: float) -> str:
    return num(mm(x))


def _table(header: list[str], columns: tuple[str, ...], rows: list[list[str]]) -> str:
    return "".join(header) + ",".join(columns) + "\n" + "".join(",".join(r) + "\n"
                                                                 for r in rows)


def mdh_text(robot: Robot) -> str:
    """The modified (Craig) D-H table as text: ``#`` header lines (the formula, the
    tool), then CSV with :data:`MDH_COLUMNS`: rows ``1``..``6`` and ``flange``."""
    rows = []
    table = mdh_rows(robot)
    for k, (alpha, a, beta, theta, d) in enumerate(table):
        frame = str(k + 1) if k < N_JOINTS else "flange"
        lim = ([_deg(v) for v in robot.joint_limits[k]] if k < N_JOINTS else ["", ""])
        rows.append([frame, _deg(alpha), _mm(a), _deg(beta), _deg(theta), _mm(d), *lim])
    formula = ["modified (Craig) D-H: frame i in frame i-1 is "
               "T_i = Rx(alpha_prev) Tx(a_prev) Ry(beta_prev) Rz(theta + q_i) Tz(d)",
               "base: frame 0 is the robot base (identity); row flange: the flange in "
               "frame 6 (same formula, q = 0)",
               "beta_prev: Hayati's rotation of the previous joint (0 unless it is Hayati)"]
    return _table(_header(robot, "modified D-H table", formula), MDH_COLUMNS, rows)


def dh_text(robot: Robot) -> str:
    """The standard D-H table as text: ``#`` header lines, then CSV with
    :data:`DH_COLUMNS`, rows ``1``..``6`` (frame 6 is the flange)."""
    rows = [[str(k + 1), _deg(theta), _mm(d), _mm(a), _deg(alpha), _deg(beta),
             *(_deg(v) for v in robot.joint_limits[k])]
            for k, (theta, d, a, alpha, beta) in enumerate(robot.dh)]
    formula = ["standard D-H (Hayati's beta included): frame i in frame i-1 is "
               "T_i = Rz(theta + q_i) Tz(d) Tx(a) Rx(alpha) Ry(beta)",
               "base: frame 0 is the robot base (identity); frame 6 is the flange"]
    return _table(_header(robot, "standard D-H table", formula), DH_COLUMNS, rows)


def json_dict(robot: Robot) -> dict[str, Any]:
    """The JSON export (see the module) as a mapping of plain numbers."""
    t = robot.tool
    joints = []
    for k, (theta, d, a, alpha, beta) in enumerate(robot.dh):
        joints.append({"name": JOINT_NAMES[k], "theta_deg": deg(theta), "d_mm": mm(d),
                       "a_mm": mm(a), "alpha_deg": deg(alpha), "beta_deg": deg(beta),
                       "hayati": bool(robot.hayati[k]),
                       "limits_deg": [deg(v) for v in robot.joint_limits[k]]})
    out: dict[str, Any] = {
        "format": "dialcal-robot-export", "format_version": FORMAT_VERSION,
        "software": f"dialcal {__version__}", "name": robot.name,
        "convention": "standard_dh",
        "formula": "T_i = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i); "
                   "flange = T_1 ... T_6; stylus ball = flange @ [offset_x, offset_y, "
                   "length - (1 + gain_error) reading]",
        "joints": joints,
        "tool": {"length_mm": mm(t.length), "offset_x_mm": mm(t.offset_x),
                 "offset_y_mm": mm(t.offset_y), "ball_radius_mm": mm(t.ball_radius),
                 "gain_error_ppm": t.gain_error * 1e6,
                 "range_mm": [mm(v) for v in t.range]},
    }
    mass = robot.mass
    if mass is not None:
        out["mass"] = {
            "gravity_m_per_s2": [float(v) for v in mass.gravity],
            "com_frame": "bodies link1..link6: D-H frame i; tool, payload: the flange",
            "bodies": [{"name": mass.names[b], "frame": int(mass.frame[b]),
                        "mass_kg": float(mass.mass[b]),
                        "com_mm": [mm(v) for v in mass.com[b]]}
                       for b in range(len(mass.mass))]}
    comp = robot.compliance
    if comp is not None:
        entries = []
        for k in range(N_JOINTS):
            e: dict[str, Any] = {"joint": JOINT_NAMES[k], "urad_per_Nm": comp.c[k] * 1e6,
                                 "estimate": bool(comp.estimate[k])}
            if comp.sigma[k] > 0:
                e["sigma_urad_per_Nm"] = comp.sigma[k] * 1e6
            if comp.std is not None and comp.std[k] > 0:
                e["std_urad_per_Nm"] = comp.std[k] * 1e6
            entries.append(e)
        out["compliance"] = {"model": "q_link = q_encoder + c tau_gravity", "joints": entries}
    if robot.calibration is not None:
        out["calibration"] = robot.calibration
    return dict(json_safe(out))


def json_text(robot: Robot) -> str:
    """The JSON export as strict JSON text (full precision)."""
    return json.dumps(json_dict(robot), indent=2, allow_nan=False) + "\n"


FORMATS: dict[str, Callable[[Robot], str]] = {"urdf": urdf_text, "mdh": mdh_text,
                                              "dh": dh_text, "json": json_text}
"""The export formats by name (``dialcal export --format``)."""


def export_text(robot: Robot, fmt: str) -> str:
    """``robot`` in format ``fmt`` (a key of :data:`FORMATS`); a DataError otherwise."""
    if fmt not in FORMATS:
        raise DataError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    return FORMATS[fmt](robot)
