"""Forward kinematics and analytic Jacobians, vectorised over samples.

Convention (DESIGN.md): standard (distal) D-H, one transform per joint

    T_i = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i),   T = T_1 ... T_6.

With ``beta_i = 0`` this is the classic D-H of the paper's eq. (1). For a joint whose
axis is (nearly) parallel to the next one, Hayati's modification estimates ``beta_i``
and keeps ``d_i`` fixed (which parameters are estimated is decided by the problem's
mask, not here), so one formula serves both.

The indicator (tool) model: the plunger axis is the flange z axis, offset
``(tx, ty)`` in the flange x-y plane. With a reading ``r`` (positive = plunger pushed
in) and an indicator gain error ``g`` (span error, dimensionless), the stylus-ball
centre is

    p = o6 + R6 [tx, ty, L0 - (1 + g) r]^T.

The gain error is a parameter because without it the few millimetres of reading
variation would act as a length standard for a metre-sized arm, which a dial
indicator's span accuracy (about 1e-4) does not justify.

The kinematic parameter vector ``kin`` (length :data:`N_KIN`, SI units) is laid out as
``[theta_1, d_1, a_1, alpha_1, beta_1, ..., theta_6, ..., beta_6, tx, ty, L0, g]``.

Shapes: ``N`` samples; ``q`` is ``(N, 6)`` rad; readings ``(N,)`` m; positions ``(N, 3)`` m;
frames ``(N, 4, 4)``. No per-sample Python loops: the only loop runs over the six joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

N_JOINTS = 6
DH_FIELDS = ("theta", "d", "a", "alpha", "beta")
TOOL_FIELDS = ("tool_x", "tool_y", "tool_length", "indicator_gain")
N_KIN = N_JOINTS * len(DH_FIELDS) + len(TOOL_FIELDS)
KIN_NAMES: tuple[str, ...] = tuple(
    f"{f}{i + 1}" for i in range(N_JOINTS) for f in DH_FIELDS
) + TOOL_FIELDS
#: Which kinematic parameters are lengths (m); the others are angles (rad) or the gain.
KIN_IS_LENGTH = np.array(
    [f in ("d", "a") for _ in range(N_JOINTS) for f in DH_FIELDS] + [True, True, True, False]
)
KIN_IS_ANGLE = np.array(
    [f in ("theta", "alpha", "beta") for _ in range(N_JOINTS) for f in DH_FIELDS]
    + [False, False, False, False]
)
I_TOOL = N_JOINTS * len(DH_FIELDS)


def kin_index(field: str, joint: int) -> int:
    """Index in ``kin`` of D-H ``field`` ('theta', 'd', 'a', 'alpha', 'beta') of joint 1..6."""
    return (joint - 1) * len(DH_FIELDS) + DH_FIELDS.index(field)


def _dh_constant(d: float, a: float, alpha: float, beta: float) -> FloatArray:
    """Tz(d) Tx(a) Rx(alpha) Ry(beta) as a 4x4 matrix."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    cb, sb = np.cos(beta), np.sin(beta)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    out = np.eye(4)
    out[:3, :3] = rx @ ry
    out[:3, 3] = (a, 0.0, d)
    return out


def _rz(angle: FloatArray) -> FloatArray:
    """Rotations about z, shape (N, 4, 4), for angles of shape (N,)."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((angle.shape[0], 4, 4))
    out[:, 0, 0] = c
    out[:, 0, 1] = -s
    out[:, 1, 0] = s
    out[:, 1, 1] = c
    out[:, 2, 2] = 1.0
    out[:, 3, 3] = 1.0
    return out


@dataclass(frozen=True)
class Chain:
    """Everything the Jacobians need from one forward pass.

    Attributes:
        frames: (N, 7, 4, 4) base frame (identity) and the frames after joints 1..6.
        x_a: (N, 6, 3) direction of the ``a`` translation (x after Rz) of each joint.
        o_a: (N, 6, 3) origin after ``Tz(d) Tx(a)`` of each joint (where alpha, beta act).
        y_b: (N, 6, 3) axis of the ``beta`` rotation (y after Rx(alpha)) of each joint.
    """

    frames: FloatArray
    x_a: FloatArray
    o_a: FloatArray
    y_b: FloatArray


def chain(kin: FloatArray, q: FloatArray) -> Chain:
    """Forward kinematics of the arm (no tool) for joint angles ``q`` (N, 6) rad."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = q.shape[0]
    frames = np.empty((n, N_JOINTS + 1, 4, 4))
    frames[:, 0] = np.eye(4)
    x_a = np.empty((n, N_JOINTS, 3))
    o_a = np.empty((n, N_JOINTS, 3))
    y_b = np.empty((n, N_JOINTS, 3))
    for i in range(N_JOINTS):
        theta, d, a, alpha, beta = kin[i * 5 : i * 5 + 5]
        rot = frames[:, i] @ _rz(theta + q[:, i])
        x_a[:, i] = rot[:, :3, 0]
        o_a[:, i] = rot[:, :3, 3] + d * rot[:, :3, 2] + a * rot[:, :3, 0]
        ca, sa = np.cos(alpha), np.sin(alpha)
        # y axis after Rx(alpha): cos(alpha) y + sin(alpha) z of the rotated frame
        y_b[:, i] = ca * rot[:, :3, 1] + sa * rot[:, :3, 2]
        frames[:, i + 1] = rot @ _dh_constant(d, a, alpha, beta)
    return Chain(frames=frames, x_a=x_a, o_a=o_a, y_b=y_b)


def flange(kin: FloatArray, q: FloatArray) -> FloatArray:
    """Flange frames T_06, shape (N, 4, 4)."""
    return chain(kin, q).frames[:, -1]


def tool_vector(kin: FloatArray, reading: FloatArray) -> FloatArray:
    """Stylus-ball centre in the flange frame, (N, 3) m, for readings (N,) m."""
    tx, ty, length, gain = kin[I_TOOL : I_TOOL + 4]
    reading = np.asarray(reading, dtype=float)
    out = np.empty((reading.shape[0], 3))
    out[:, 0] = tx
    out[:, 1] = ty
    out[:, 2] = length - (1.0 + gain) * reading
    return out


def stylus(kin: FloatArray, q: FloatArray, reading: FloatArray) -> FloatArray:
    """Stylus-ball centre in the base frame, (N, 3) m."""
    t = flange(kin, q)
    return t[:, :3, 3] + np.einsum("nij,nj->ni", t[:, :3, :3], tool_vector(kin, reading))


def stylus_jacobian(
    kin: FloatArray, q: FloatArray, reading: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Stylus-ball centre and its analytic derivatives.

    Returns:
        p: (N, 3) m, the stylus-ball centre in the base frame.
        j_kin: (N, 3, N_KIN), dp/dkin (m per m, m per rad, m per unit gain).
        j_q: (N, 3, 6), dp/dq (m/rad).
    """
    reading = np.asarray(reading, dtype=float)
    ch = chain(kin, q)
    t6 = ch.frames[:, -1]
    r6 = t6[:, :3, :3]
    p = t6[:, :3, 3] + np.einsum("nij,nj->ni", r6, tool_vector(kin, reading))
    n = p.shape[0]
    j_kin = np.zeros((n, 3, N_KIN))
    j_q = np.empty((n, 3, N_JOINTS))
    for i in range(N_JOINTS):
        z_prev = ch.frames[:, i, :3, 2]
        o_prev = ch.frames[:, i, :3, 3]
        d_theta = np.cross(z_prev, p - o_prev)
        j_q[:, :, i] = d_theta
        base = i * 5
        j_kin[:, :, base + 0] = d_theta
        j_kin[:, :, base + 1] = z_prev
        j_kin[:, :, base + 2] = ch.x_a[:, i]
        j_kin[:, :, base + 3] = np.cross(ch.x_a[:, i], p - ch.o_a[:, i])
        j_kin[:, :, base + 4] = np.cross(ch.y_b[:, i], p - ch.o_a[:, i])
    j_kin[:, :, I_TOOL + 0] = r6[:, :, 0]
    j_kin[:, :, I_TOOL + 1] = r6[:, :, 1]
    j_kin[:, :, I_TOOL + 2] = r6[:, :, 2]
    j_kin[:, :, I_TOOL + 3] = -reading[:, None] * r6[:, :, 2]
    return p, j_kin, j_q


def geometric_jacobian(kin: FloatArray, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Flange frames and the geometric Jacobian of the flange, for IK.

    Returns:
        t6: (N, 4, 4) flange frames.
        jac: (N, 6, 6): rows 0-2 linear velocity of the flange origin, rows 3-5 angular
        velocity, per unit joint rate (m/rad, rad/rad).
    """
    ch = chain(kin, q)
    t6 = ch.frames[:, -1]
    o6 = t6[:, :3, 3]
    jac = np.empty((o6.shape[0], 6, N_JOINTS))
    for i in range(N_JOINTS):
        z_prev = ch.frames[:, i, :3, 2]
        jac[:, :3, i] = np.cross(z_prev, o6 - ch.frames[:, i, :3, 3])
        jac[:, 3:, i] = z_prev
    return t6, jac
