"""Elastostatic joint compliance: the gravity torque of a mass model and the link angles.

Model (docs/design.md, "Joint compliance"). Each joint is a torsion spring between the
motor (whose encoder the controller reads) and the link:

    q_link = q_encoder + c * tau(q),                        c (6,) rad/(N m),

with ``tau_i`` the torque GRAVITY exerts about joint axis i (the generalised gravity
force: positive about ``z_(i-1)`` by the right-hand rule, i.e. it turns the link in
+q_i). MuJoCo's ``qfrc_bias`` at zero velocity is the force that holds the arm against
gravity, so ``tau = -qfrc_bias`` (``tests/calib/test_compliance.py``). A servo of
stiffness ``k_i`` at rest satisfies ``k_i (q_link - q_cmd) = tau(q_link)``, so the true
``c_i = 1 / k_i``.

The torque is evaluated at the ENCODER angles, ``tau(q_encoder)``: first order in the
sag. The neglected term ``c (dtau/dq) c tau`` is at most 0.04 um, 8e-5 of the sag, at
the JR680's compliances (``test_first_order_is_enough`` measures it); the first-order form makes
the residual linear in c through a fixed torque, so the Jacobian columns of the c_i are
exact: ``dp/dc_i = (dp/dq_i)(q_link) tau_i``.

Mass model (:class:`MassModel`): point masses ("bodies") rigid with a D-H frame of
:mod:`calib.kinematics`: link i with frame i (it turns with joint i), the tool and the
payload with frame 6 (the flange). The centre of mass is in that frame, SI. Gravity is a
vector in the base frame (default ``(0, 0, -9.81)`` m/s^2).

Shapes: ``N`` touches; ``q`` (N, 6) rad; torques (N, 6) N m. No loop over touches.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from calib.kinematics import N_JOINTS, FloatArray, chain, cross

if TYPE_CHECKING:
    from calib.robot import Robot

#: Gravity (m/s^2) when the robot file gives none: 9.81 along base -z (the twin's value).
GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class MassModel:
    """Point masses rigid with the D-H frames (SI).

    Attributes:
        mass: (B,) kg.
        frame: (B,) int in 1..6, the D-H frame each body is rigid with.
        com: (B, 3) m, centre of mass in that frame.
        gravity: (3,) m/s^2 in the base frame.
        names: (B,) 'link1'..'link6', 'tool', 'payload'.
    """

    mass: FloatArray
    frame: np.ndarray
    com: FloatArray
    gravity: FloatArray
    names: tuple[str, ...]

    def scaled(self, factors: FloatArray) -> MassModel:
        """A copy with each body's mass times ``factors`` (B,)."""
        return MassModel(self.mass * np.asarray(factors, dtype=float), self.frame, self.com,
                         self.gravity, self.names)

    def with_gravity(self, gravity: FloatArray) -> MassModel:
        """A copy under another gravity vector (3,) m/s^2 (zero: gravity compensated)."""
        return MassModel(self.mass, self.frame, self.com, np.asarray(gravity, dtype=float),
                         self.names)


@dataclass(frozen=True)
class Compliance:
    """Per-joint compliance (SI) and what a fit does with it.

    Attributes:
        c: (6,) rad/(N m), the nominal (prior mean) or identified values.
        estimate: (6,) bool, estimated by the fit or held at ``c``.
        sigma: (6,) rad/(N m), the prior standard deviation of an estimated c_i.
        std: (6,) rad/(N m) or None, the posterior standard deviation of a fitted file.
    """

    c: FloatArray
    estimate: tuple[bool, ...]
    sigma: FloatArray
    std: FloatArray | None = None


def body_positions(frames: FloatArray, mass: MassModel) -> FloatArray:
    """Centres of mass (N, B, 3) m in the base frame from the chain's frames (N, 7, 4, 4)."""
    f = frames[:, mass.frame]                                      # (N, B, 4, 4)
    return np.einsum("nbij,bj->nbi", f[..., :3, :3], mass.com) + f[..., :3, 3]


def gravity_torque_from_frames(frames: FloatArray, mass: MassModel) -> FloatArray:
    """Gravity torque (N, 6) N m about each joint axis, from the frames (N, 7, 4, 4) of
    :func:`calib.kinematics.chain` (see the module for the sign).

    Joint i carries every body rigid with frame i or beyond; its torque is
    ``z_(i-1) . sum_b (p_b - o_(i-1)) x m_b g``, accumulated from the tip."""
    p = body_positions(frames, mass)                               # (N, B, 3)
    force = mass.mass[:, None] * mass.gravity[None, :]             # (B, 3)
    moment = cross(p, force[None])                                 # (N, B, 3) about base
    n = frames.shape[0]
    m_k = np.zeros((n, N_JOINTS, 3))
    f_k = np.zeros((N_JOINTS, 3))
    for k in range(N_JOINTS):
        on = mass.frame == k + 1
        m_k[:, k] = moment[:, on].sum(axis=1)
        f_k[k] = force[on].sum(axis=0)
    # suffix sums: what joint i (index i-1) carries
    m_s = np.cumsum(m_k[:, ::-1], axis=1)[:, ::-1]
    f_s = np.cumsum(f_k[::-1], axis=0)[::-1]
    z = frames[:, :-1, :3, 2]                                      # (N, 6, 3)
    o = frames[:, :-1, :3, 3]
    about = m_s - cross(o, f_s[None])
    return np.asarray(np.sum(z * about, axis=2))


def gravity_torque(kin: FloatArray, q: FloatArray, mass: MassModel) -> FloatArray:
    """Gravity torque (N, 6) N m about each joint at joint angles q (N, 6) rad of the
    arm with kinematic parameters kin (N_KIN,)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    return gravity_torque_from_frames(chain(kin, q).frames, mass)


def link_angles(kin: FloatArray, q: FloatArray, mass: MassModel, c: FloatArray,
                iterations: int = 0) -> FloatArray:
    """Link angles (N, 6) rad of encoder angles q (N, 6) rad: ``q + c tau(q)`` (first
    order, ``iterations=0``), or the static equilibrium ``q_l = q + c tau(q_l)`` by
    ``iterations`` fixed-point steps (a contraction: ``|c dtau/dq|`` is ~1e-4)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    c = np.asarray(c, dtype=float)
    q_link = q + c * gravity_torque(kin, q, mass)
    for _ in range(iterations):
        q_link = q + c * gravity_torque(kin, q_link, mass)
    return q_link


#: Fixed-point steps of the static equilibrium when a TRUE arm is evaluated: the
#: contraction factor |c dtau/dq| is ~1e-4, so 3 steps leave ~1e-12 of the sag.
EQUILIBRIUM_STEPS = 3


def robot_link_angles(robot: Robot, q: FloatArray,
                      iterations: int = EQUILIBRIUM_STEPS) -> FloatArray:
    """Link angles (N, 6) rad of a robot (its own geometry, masses and compliance) at
    encoder angles q (N, 6) rad; q itself for a robot without compliance."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if robot.mass is None or robot.compliance is None:
        return q
    return link_angles(robot.kin_vector(), q, robot.mass, robot.compliance.c, iterations)
