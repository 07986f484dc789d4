"""The twin's MuJoCo model (MJCF text) for a TRUE robot and TRUE face planes.

- one body per joint, in the frames of :mod:`calib.kinematics` (whose
  :func:`calib.kinematics.joint_transforms` is the code's one D-H definition,
  ``T_i = Rz(theta_i + q_i) C_i`` with the constant part ``C_i = Tz(d) Tx(a) Rx(alpha)
  Ry(beta)``): body i is the JOINT frame i, frame i-1 turned by ``theta_i + q_i`` about
  its z axis, i.e. ``T_1 ... T_i C_i^-1``; its hinge is that z axis, at its origin.
  Frame i is ``C_i`` in it, and the flange body is frame 6. Links are capsules from the
  origin of frame i-1 to that of frame i, with the TRUE robot's mass model (its
  ``mass``: masses and centres of mass in frame i, :mod:`calib.compliance`; by default
  the ASSUMED masses of an 80 kg-class arm, :data:`sim.profile.LINK_MASS_KG`, at each
  link's middle) and capsule inertias.
- joints are position servos (MuJoCo position actuators) whose gain is the joint
  stiffness of the profile, so the arm sags under gravity by torque / stiffness. With
  ``compliance: false`` gravity is compensated and the joints are very stiff.
- the indicator: a plunger on a slide joint along the flange axis at (tx, ty), range
  :data:`PLUNGER_RANGE`, a spring giving 1.0 N at rest and 1.5 N at full travel, a
  ball stylus (site ``ball_centre``: :func:`calib.kinematics.stylus` at the reading
  ``q_plunger / (1 + g)``).
- the fixture: one slab per gauge face (:func:`calib.clearance.fixture_boxes`), its top
  surface on the TRUE plane.
- contact (docs/design.md): solref time constant 2 dt; the arm and the indicator body
  on the fixture near-hard (solimp d = 0.9999); the stylus ball on a face through
  explicit frictionless pairs (condim 1; the faces' own geoms have MuJoCo's default
  condim 3, which gave the ball friction 1), softer (:data:`BALL_SOLIMP`, d = 0.99): on
  the near-hard contact with friction the 20 g plunger chattered at 30-50 deg of tilt
  and never settled.

No rotation or D-H formula here (``tests/sim/test_one_dh_definition.py``): the
frames come from :mod:`calib.kinematics` (``C_i`` is ``T_i`` at ``theta_i + q_i = 0``),
and a rotation matrix becomes an MJCF quaternion through ``mujoco.mju_mat2Quat``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from calib.clearance import (
    LINK_RADIUS_M,
    LINK_SPAN,
    MIN_LINK_LENGTH_M,
    TOOL_RADIUS_M,
    TOOL_TIP_CLEARANCE_M,
    fixture_boxes,
)
from calib.gauge import Gauge
from calib.kinematics import I_TOOL, N_JOINTS, FloatArray, joint_transforms, kin_index
from calib.robot import INDICATOR_TRAVEL, Robot
from sim.profile import TwinProfile
from sim.truth import link_midpoint_mass

PLUNGER_RANGE = INDICATOR_TRAVEL
SPRING_FORCE_REST = 1.0
SPRING_FORCE_FULL = 1.5
#: the stylus ball / face contact impedance (MuJoCo solimp d0 d_width width mid power)
BALL_SOLIMP = "0.99 0.99 0.001 0.5 2"


def _quat(rot: FloatArray) -> str:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(rot, dtype=float).reshape(-1))
    return " ".join(f"{v:.15g}" for v in q)


def _v(x: FloatArray) -> str:
    return " ".join(f"{float(v):.15g}" for v in np.ravel(x))


def build_mjcf(robot: Robot, gauge: Gauge, planes: dict[str, tuple[FloatArray, float]],
               profile: TwinProfile) -> str:
    """The MJCF text of the twin for a TRUE robot and TRUE face planes."""
    dt = profile.physics.timestep_s
    eff = profile.effects
    mass = robot.mass or link_midpoint_mass(robot, profile.physics.link_mass_kg)
    grav = "0 0 0" if not eff.compliance else _v(mass.gravity)
    # position servos: stiffness = kp; critically damped against the armature + link
    lines = [f'<mujoco model="dialcal_twin_{profile.name}">',
             f'  <option timestep="{dt}" integrator="implicitfast" gravity="{grav}"/>',
             '  <default><geom contype="0" conaffinity="0" density="0"/></default>',
             "  <worldbody>"]
    solref = f"{2 * dt:.6g} 1"
    solimp = "0.9999 0.9999 0.001 0.5 2"
    boxes = fixture_boxes(gauge, planes)
    for box in boxes:
        lines.append(f'    <geom name="face_{box.face}" type="box" size="{_v(box.half)}" '
                     f'pos="{_v(box.centre)}" quat="{_quat(box.rot)}" '
                     f'contype="0" conaffinity="3" solref="{solref}" solimp="{solimp}" '
                     'rgba="0.6 0.6 0.7 1"/>')
    kin = robot.kin_vector()
    theta = kin[[kin_index("theta", j + 1) for j in range(N_JOINTS)]]
    at_zero = joint_transforms(kin, np.zeros(N_JOINTS))  # T_i at q = 0
    const = joint_transforms(kin, -theta)  # T_i with Rz = 1: C_i = Tz Tx Rx Ry
    indent = "    "
    gravcomp = "0" if eff.compliance else "1"
    before = np.eye(4)  # C_(i-1): frame i-1 in joint frame i-1 (the world for i = 1)
    for i in range(N_JOINTS):
        # joint frame i (frame i-1 turned by theta_i + q_i) in joint frame i-1
        place = before @ at_zero[i] @ np.linalg.inv(const[i])
        seg = const[i, :3, 3]  # the link: from joint frame i's origin to frame i's
        m = float(mass.mass[i])
        com = const[i] @ np.r_[mass.com[i], 1.0]  # link i's centre of mass in joint frame i
        length = max(float(np.linalg.norm(seg)), 0.15)
        r = LINK_RADIUS_M[i]
        inertia = m * (3 * r * r + length * length) / 12.0
        lines += [f'{indent}<body name="link{i + 1}" pos="{_v(place[:3, 3])}" '
                  f'quat="{_quat(place[:3, :3])}" gravcomp="{gravcomp}">',
                  f'{indent}  <joint name="j{i + 1}" type="hinge" axis="0 0 1" '
                  f'armature="{profile.physics.armature_kgm2[i]}"/>',
                  f'{indent}  <inertial pos="{_v(com[:3])}" mass="{m}" '
                  f'diaginertia="{inertia:.6g} {inertia:.6g} {m * r * r / 2:.6g}"/>']
        if np.linalg.norm(seg) >= MIN_LINK_LENGTH_M:  # the planner's capsules, no more
            lines.append(f'{indent}  <geom name="link{i + 1}_geom" type="capsule" size="{r}" '
                         f'fromto="{_v(seg * LINK_SPAN[0])} {_v(seg * LINK_SPAN[1])}" contype="2" '
                         'rgba="0.9 0.5 0.1 1"/>')
        indent += "  "
        before = const[i]
    tx, ty, length, _g = kin[I_TOOL: I_TOOL + 4]
    rb = robot.tool.ball_radius
    k = (SPRING_FORCE_FULL - SPRING_FORCE_REST) / PLUNGER_RANGE
    springref = -SPRING_FORCE_REST / k
    lines += [f'{indent}<body name="flange" pos="{_v(before[:3, 3])}" '
              f'quat="{_quat(before[:3, :3])}">',
              f'{indent}  <geom name="tool_geom" type="capsule" size="{TOOL_RADIUS_M}" '
              f'fromto="{tx:.9g} {ty:.9g} 0 {tx:.9g} {ty:.9g} '
              f'{length - TOOL_TIP_CLEARANCE_M:.9g}" contype="2" rgba="0.3 0.3 0.3 1"/>',
              f'{indent}  <body name="plunger" pos="{_v(np.array([tx, ty, 0.0]))}" gravcomp="1">',
              f'{indent}    <joint name="plunger" type="slide" axis="0 0 -1" limited="true" '
              f'range="0 {PLUNGER_RANGE}" stiffness="{k:.9g}" springref="{springref:.9g}" '
              f'damping="5" solreflimit="{solref}" solimplimit="{solimp}"/>',
              f'{indent}    <inertial pos="0 0 {length * 0.5:.9g}" mass="0.02" '
              'diaginertia="1e-6 1e-6 1e-7"/>',
              f'{indent}    <geom name="ball" type="sphere" size="{rb}" pos="0 0 {length:.12g}" '
              'rgba="0.8 0.1 0.1 1"/>',
              f'{indent}    <site name="ball_centre" pos="0 0 {length:.12g}"/>',
              f"{indent}  </body>",
              f"{indent}</body>"]
    for _ in range(N_JOINTS):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines.append("  </worldbody>")
    # the stylus meets the faces through explicit pairs only (the ball collides with
    # nothing else): frictionless (the face geoms' default condim 3 gave it friction 1),
    # and softer than the arm/fixture contact: with both friction and a near-hard
    # contact the 20 g plunger chatters at tilts of 30-50 deg
    lines.append("  <contact>")
    lines += [f'    <pair geom1="ball" geom2="face_{box.face}" condim="1" solref="{solref}" '
              f'solimp="{BALL_SOLIMP}"/>' for box in boxes]
    lines.append("  </contact>")
    lines.append("  <actuator>")
    for i in range(N_JOINTS):
        kp = eff.joint_stiffness_Nm_rad[i]
        inertia = profile.physics.armature_kgm2[i] + profile.physics.link_mass_kg[i] * 0.5
        kv = 2.0 * np.sqrt(kp * inertia)
        lines.append(f'    <position name="servo{i + 1}" joint="j{i + 1}" kp="{kp:.9g}" '
                     f'kv="{kv:.9g}"/>')
    lines += ["  </actuator>", "</mujoco>"]
    return "\n".join(lines) + "\n"
