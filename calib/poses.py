"""Pose helpers on a robot model (pure kinematics): stand-off and lift poses by IK, and
the random workspace poses accuracy is predicted and judged at."""

from __future__ import annotations

import numpy as np

from calib.ik import IKError, solve_ik
from calib.kinematics import FloatArray, flange
from calib.robot import Robot


def standoff(nominal: Robot, q: FloatArray, distance: float | FloatArray) -> FloatArray:
    """Joint angles (N, 6) with the flange moved back ``distance`` m (scalar or (N,))
    along its axis."""
    q = np.atleast_2d(q)
    t = flange(nominal.kin_vector(), q).copy()
    t[:, :3, 3] -= np.reshape(np.asarray(distance, dtype=float), (-1, 1)) * t[:, :3, 2]
    out, ok = solve_ik(nominal.kin_vector(), t, q)
    if not np.all(ok):
        raise IKError("stand-off pose not reachable")
    return out


def lift(nominal: Robot, q: FloatArray, normal: FloatArray, distance: float) -> FloatArray:
    """Joint angles (N, 6) with the flange moved ``distance`` m along a face normal
    (same orientation): the travel pose between touches, clear of the face."""
    q = np.atleast_2d(q)
    t = flange(nominal.kin_vector(), q).copy()
    t[:, :3, 3] += distance * np.asarray(normal)
    out, ok = solve_ik(nominal.kin_vector(), t, q)
    if not np.all(ok):
        raise IKError("lift pose not reachable")
    return out


def workspace_poses(robot: Robot, n: int, seed: int = 0,
                    margin: float = float(np.radians(10))) -> FloatArray:
    """Random joint angles (n, 6) rad, uniform within the joint limits less ``margin``
    rad, from ``seed``: the workspace of the predicted and the true 3-D error."""
    rng = np.random.default_rng(seed)
    lo = robot.joint_limits[:, 0] + margin
    hi = robot.joint_limits[:, 1] - margin
    return rng.uniform(lo, hi, (n, 6))
