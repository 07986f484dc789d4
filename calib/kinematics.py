"""Forward kinematics and analytic Jacobians, vectorised over samples.

Convention (docs/design.md): standard (distal) D-H, one transform per joint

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


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross product of (..., 3) arrays (numpy's np.cross costs ~50 us of
    overhead per call, which dominated the fit)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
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


def _dh_constants(kin: FloatArray) -> FloatArray:
    """Tz(d) Tx(a) Rx(alpha) Ry(beta) of all six joints: (6, 4, 4) for kin (N_KIN,),
    (M, 6, 4, 4) for kin (M, N_KIN)."""
    dh = kin[..., : 5 * N_JOINTS].reshape(*kin.shape[:-1], N_JOINTS, 5)
    d, a, alpha, beta = dh[..., 1], dh[..., 2], dh[..., 3], dh[..., 4]
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    out = np.zeros((*dh.shape[:-1], 4, 4))
    # Rx(alpha) Ry(beta) and the translation (a, 0, d)
    out[..., 0, 0] = cb
    out[..., 0, 2] = sb
    out[..., 1, 0] = sa * sb
    out[..., 1, 1] = ca
    out[..., 1, 2] = -sa * cb
    out[..., 2, 0] = -ca * sb
    out[..., 2, 1] = sa
    out[..., 2, 2] = ca * cb
    out[..., 0, 3] = a
    out[..., 2, 3] = d
    out[..., 3, 3] = 1.0
    return out


def _rotate_z(cos: FloatArray, sin: FloatArray, consts: FloatArray) -> FloatArray:
    """``Rz(t) C`` for each joint, from cos t, sin t (..., 6) and C (..., 6, 4, 4):
    the rotation mixes only the first two rows of C."""
    local = np.empty((*cos.shape, 4, 4))
    c, s = cos[..., None], sin[..., None]
    local[..., 0, :] = c * consts[..., 0, :] - s * consts[..., 1, :]
    local[..., 1, :] = s * consts[..., 0, :] + c * consts[..., 1, :]
    local[..., 2:, :] = consts[..., 2:, :]
    return local


def joint_transforms(kin: FloatArray, q: FloatArray) -> FloatArray:
    """The per-joint transforms ``T_i = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)
    Ry(beta_i)`` (frame i in frame i-1): (6, 4, 4) for kin (N_KIN,) and q (6,) rad, with
    leading batch shapes that broadcast as in :func:`chain`. The one D-H definition of
    the code: :func:`chain` composes these, and the twin's MJCF places its bodies with
    them (:mod:`sim.mjcf`)."""
    ang = kin[..., 0 : 5 * N_JOINTS : 5] + np.asarray(q, dtype=float)
    return _rotate_z(np.cos(ang), np.sin(ang), _dh_constants(kin))


def chain(kin: FloatArray, q: FloatArray) -> Chain:
    """Forward kinematics of the arm (no tool).

    ``q`` is (N, 6) rad and ``kin`` one vector (N_KIN,) for all rows; or any leading
    batch shapes that broadcast, e.g. kin (K, 1, N_KIN) with q (N, 6) gives (K, N, ...)
    for K parameter vectors at once. Outputs carry the batch shape in front.

    ``Rz(t) C`` for the constant part ``C = Tz(d) Tx(a) Rx(alpha) Ry(beta)`` mixes only
    the first two rows of C: one batched product per joint. The axes the Jacobian needs
    come for free: the origin after Tz Tx is the frame's origin (Rx, Ry do not move it)
    and the y axis after Rx(alpha) is the frame's y (Ry keeps y).
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[None]
    ang = kin[..., 0 : 5 * N_JOINTS : 5] + q
    batch = ang.shape[:-1]
    frames = np.empty((*batch, N_JOINTS + 1, 4, 4))
    frames[..., 0, :, :] = np.eye(4)
    cos, sin = np.cos(ang), np.sin(ang)
    consts = _dh_constants(kin)                      # (..., 6, 4, 4)
    # the six local transforms at once (few numpy calls: small batches are
    # call-overhead bound)
    local = _rotate_z(cos, sin, consts)
    c, s = cos[..., None], sin[..., None]
    for i in range(N_JOINTS):
        np.matmul(frames[..., i, :, :], local[..., i, :, :], out=frames[..., i + 1, :, :])
    prev = frames[..., :-1, :3, :]
    x_a = c * prev[..., 0] + s * prev[..., 1]
    o_a = frames[..., 1:, :3, 3]
    y_b = frames[..., 1:, :3, 1]
    return Chain(frames=frames, x_a=x_a, o_a=o_a, y_b=y_b)


def flange(kin: FloatArray, q: FloatArray) -> FloatArray:
    """Flange frames T_06, shape (N, 4, 4)."""
    return chain(kin, q).frames[..., -1, :, :]


def tool_vector(kin: FloatArray, reading: FloatArray) -> FloatArray:
    """Stylus-ball centre in the flange frame, (N, 3) m, for readings (N,) m
    (kin (N_KIN,) or one per row (N, N_KIN))."""
    tx, ty, length, gain = (kin[..., I_TOOL + k] for k in range(4))
    reading = np.asarray(reading, dtype=float)
    z = length - (1.0 + gain) * reading
    out = np.empty((*z.shape, 3))
    out[..., 0] = tx
    out[..., 1] = ty
    out[..., 2] = z
    return out


def stylus(kin: FloatArray, q: FloatArray, reading: FloatArray) -> FloatArray:
    """Stylus-ball centre in the base frame, (N, 3) m."""
    t = flange(kin, q)
    return t[..., :3, 3] + np.einsum("...ij,...j->...i", t[..., :3, :3],
                                     tool_vector(kin, reading))


def stylus_many(kins: FloatArray, q: FloatArray, reading: FloatArray) -> FloatArray:
    """Stylus-ball centres for K parameter vectors at once: kins (K, N_KIN), q (N, 6),
    reading (N,) -> (K, N, 3) m, in one batched chain (populations, cubature points)."""
    return stylus(kins[:, None, :], q, reading)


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
    j_kin = np.empty((n, 3, N_KIN))
    z_prev = ch.frames[:, :-1, :3, 2]                      # (N, 6, 3)
    o_prev = ch.frames[:, :-1, :3, 3]
    d_theta = cross(z_prev, p[:, None, :] - o_prev)        # (N, 6, 3)
    lever = p[:, None, :] - ch.o_a
    j_q = np.swapaxes(d_theta, 1, 2)                        # (N, 3, 6)
    j_kin[:, :, 0:I_TOOL:5] = j_q
    j_kin[:, :, 1:I_TOOL:5] = np.swapaxes(z_prev, 1, 2)
    j_kin[:, :, 2:I_TOOL:5] = np.swapaxes(ch.x_a, 1, 2)
    j_kin[:, :, 3:I_TOOL:5] = np.swapaxes(cross(ch.x_a, lever), 1, 2)
    j_kin[:, :, 4:I_TOOL:5] = np.swapaxes(cross(ch.y_b, lever), 1, 2)
    j_kin[:, :, I_TOOL + 0] = r6[:, :, 0]
    j_kin[:, :, I_TOOL + 1] = r6[:, :, 1]
    j_kin[:, :, I_TOOL + 2] = r6[:, :, 2]
    j_kin[:, :, I_TOOL + 3] = -reading[:, None] * r6[:, :, 2]
    return p, j_kin, j_q


def stylus_jacobian_c(kin: FloatArray, q: FloatArray, reading: FloatArray, tau: FloatArray,
                      c: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Stylus-ball centre at the link angles ``q + c tau`` of the joint compliance model
    (:mod:`calib.compliance`) and its analytic Jacobians.

    Args:
        kin: (N_KIN,) kinematic parameters; q: (N, 6) encoder angles rad; reading (N,) m;
        tau: (N, 6) N m gravity torques (held fixed: the first-order model); c: (6,)
        rad/(N m).

    Returns:
        p: (N, 3) m; j_kin: (N, 3, N_KIN) dp/dkin; j_c: (N, 3, 6) dp/dc in m per
        rad/(N m), ``(dp/dq_i)(q_link) tau_i``.
    """
    p, j_kin, j_q = stylus_jacobian(kin, q + np.asarray(c, dtype=float) * tau, reading)
    return p, j_kin, j_q * tau[:, None, :]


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
        jac[:, :3, i] = cross(z_prev, o6 - ch.frames[:, i, :3, 3])
        jac[:, 3:, i] = z_prev
    return t6, jac
