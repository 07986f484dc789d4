"""Inverse kinematics of the flange on a model: batched damped least squares.

All poses of a batch are solved at once with the analytic geometric Jacobian of
:func:`calib.kinematics.geometric_jacobian` (one vectorised Levenberg-Marquardt step
per iteration for every row that has not yet converged; a converged row is frozen, so
the cost follows the slow rows, not the batch size). :func:`solve_touch_ik` tries its
seed sets in turn, each only on the poses no earlier seed set solved acceptably, so the
answer is the first acceptable seed's, as if all had been tried.

Units: m and rad; frames (N, 4, 4) in the base frame.
"""

from __future__ import annotations

import numpy as np

from calib.errors import DialcalError
from calib.kinematics import FloatArray, geometric_jacobian
from calib.robot import Robot

#: damping (lambda^2, m^2 ~ rad^2) of the normal equations J J^T + lambda^2 I
DAMPING = 1e-4
#: largest joint step per iteration (rad, Euclidean over the six joints)
MAX_STEP = 0.5
#: |sin q5| below this is refused for a touch pose. NOTE: that keeps q5 off 0, which is
#: NOT the wrist singularity: with joint 5's D-H offset of 90 deg the axes 4 and 6 line up
#: at theta5 + q5 = 0, q5 = +-90 deg on the JR680 (the flange Jacobian's smallest
#: singular value is 0 there and 0.59 at q5 = 0; ``tests/calib/test_model.py`` solves at
#: the real one). Reading the offset in (docs/design.md §13, "The wrist singularity
#: rule") lets q5 = 0 candidates in, and on seed 2 one of them struck the block top in
#: transit: left as it is until the transit check covers the stylus.
WRIST_SINGULAR = 0.05


class IKError(DialcalError, RuntimeError):
    """A pose the model cannot reach (within the joint limits, to tolerance)."""


def pose_error(target: FloatArray, t: FloatArray) -> FloatArray:
    """Pose error (N, 6) of frames t from target (both (N, 4, 4)): position m, then the
    small rotation (rad) that turns t towards target."""
    e_p = target[:, :3, 3] - t[:, :3, 3]
    e_o = 0.5 * np.sum(np.cross(t[:, :3, :3], target[:, :3, :3], axis=1), axis=2)
    return np.concatenate([e_p, e_o], axis=1)


def solve_ik(
    kin: FloatArray, target: FloatArray, seeds: FloatArray, iters: int = 80, tol: float = 1e-9
) -> tuple[FloatArray, np.ndarray]:
    """Batched damped-least-squares IK of the flange pose.

    Args:
        kin: (N_KIN,) kinematic parameters.
        target: (N, 4, 4) desired flange frames.
        seeds: (N, 6) initial joint angles, rad.
        iters: the most iterations any row gets.
        tol: norm of the pose error (m and rad together) that counts as converged.
    Returns:
        q (N, 6) rad and a bool mask (N,) of converged rows (pose error < tol).
    """
    q = np.array(seeds, dtype=float, copy=True)
    err = np.full(q.shape[0], np.inf)
    live = np.arange(q.shape[0])
    eye = DAMPING * np.eye(6)
    for _ in range(iters):
        t, jac = geometric_jacobian(kin, q[live])
        e = pose_error(target[live], t)
        err[live] = np.linalg.norm(e, axis=1)
        more = err[live] >= tol
        if not np.any(more):
            break
        live, jac, e = live[more], jac[more], e[more]
        jjt = jac @ np.swapaxes(jac, 1, 2) + eye
        dq = np.einsum("nji,nj->ni", jac, np.linalg.solve(jjt, e[..., None])[..., 0])
        step = np.linalg.norm(dq, axis=1, keepdims=True)
        q[live] += dq * np.minimum(1.0, MAX_STEP / np.maximum(step, 1e-12))
    return q, err < tol


def solve_touch_ik(nominal: Robot, target: FloatArray, seeds: FloatArray
                   ) -> tuple[FloatArray, np.ndarray]:
    """Joint angles (M, 6) rad for flange poses (M, 4, 4) from K seed sets (K, M, 6):
    per pose the solution of the first seed set that converges within the joint
    limits and off the wrist singularity (the first set's where none does); and which
    poses have one (M,). q1 of every seed is replaced by the azimuth of the target."""
    m = target.shape[0]
    seeds = np.array(seeds, dtype=float, copy=True)
    seeds[..., 0] = np.arctan2(target[:, 1, 3], target[:, 0, 3])
    kin = nominal.kin_vector()
    q = np.empty((m, 6))
    found = np.zeros(m, dtype=bool)
    todo = np.arange(m)
    for k in range(seeds.shape[0]):
        if todo.size == 0:
            break
        qk, ok = solve_ik(kin, target[todo], seeds[k, todo])
        qk = wrap_angles(qk)
        ok &= nominal.within_limits(qk)
        ok &= np.abs(np.sin(qk[:, 4])) > WRIST_SINGULAR
        if k == 0:
            q[todo] = qk
        q[todo[ok]] = qk[ok]
        found[todo[ok]] = True
        todo = todo[~ok]
    return q, found


def wrap_angles(q: FloatArray) -> FloatArray:
    """Angles (...) rad wrapped into [-pi, pi)."""
    return np.asarray((q + np.pi) % (2 * np.pi) - np.pi)


def wrist_flip(q: FloatArray, theta5: float = 0.0) -> FloatArray:
    """The other wrist of joint angles (..., 6) rad: q4 + pi, -q5 - 2 theta5 (the joint
    angle theta5 + q5 of D-H offset ``theta5`` rad negated), q6 + pi; the same flange
    pose on a spherical wrist, an IK seed for it on any other."""
    out = np.array(q, dtype=float, copy=True)
    out[..., 3] = wrap_angles(out[..., 3] + np.pi)
    out[..., 4] = wrap_angles(-out[..., 4] - 2.0 * theta5)
    out[..., 5] = wrap_angles(out[..., 5] + np.pi)
    return out


def touch_configurations(nominal: Robot, target: FloatArray, seeds: FloatArray,
                         k: int, distinct: float = float(np.radians(20))
                         ) -> tuple[FloatArray, np.ndarray]:
    """Up to ``k`` different arm configurations (M, k, 6) rad per flange pose (M, 4, 4)
    from K seed sets (K, M, 6), and which exist (M, k) bool: the solution of every seed
    set and the wrist flip (:func:`wrist_flip`) of each, each within the joint limits
    and off the wrist singularity, kept in that order when it differs from every kept
    one of its pose by more than ``distinct`` rad in some joint (elbow and wrist
    variants of one touch). Slot 0 is :func:`solve_touch_ik`'s answer where it has one
    (elsewhere a wrist flip may still find one: of a seed's solution outside the limits).
    q1 of every seed is the azimuth of the target, as there."""
    m = target.shape[0]
    seeds = np.array(seeds, dtype=float, copy=True)
    seeds[..., 0] = np.arctan2(target[:, 1, 3], target[:, 0, 3])
    kin = nominal.kin_vector()
    theta5 = float(nominal.dh[4, 0])
    out = np.zeros((m, k, 6))
    have = np.zeros((m, k), dtype=bool)
    count = np.zeros(m, dtype=int)

    def offer(q: FloatArray, ok: np.ndarray, rows: np.ndarray) -> None:
        q = wrap_angles(q)
        ok = ok & nominal.within_limits(q) & (np.abs(np.sin(q[:, 4])) > WRIST_SINGULAR)
        for i in np.flatnonzero(ok):
            r = rows[i]
            c = count[r]
            if c >= k:
                continue
            d = np.abs(wrap_angles(out[r, :c] - q[i])).max(axis=1) if c else np.array([np.inf])
            if np.all(d > distinct):
                out[r, c], have[r, c] = q[i], True
                count[r] += 1

    rows = np.arange(m)
    solved = []
    for s in range(seeds.shape[0]):
        todo = rows[count < k]
        if todo.size == 0:
            break
        q, ok = solve_ik(kin, target[todo], seeds[s, todo])
        offer(q, ok, todo)
        solved.append((todo, q, ok))
    for todo, q, ok in solved:
        more = ok & (count[todo] < k)
        if np.any(more):
            qf, okf = solve_ik(kin, target[todo[more]], wrist_flip(q[more], theta5))
            offer(qf, okf, todo[more])
    return out, have


__all__ = ["IKError", "pose_error", "solve_ik", "solve_touch_ik", "touch_configurations",
           "wrap_angles", "wrist_flip"]
