"""Accuracy metrics: residual statistics and the true 3-D error.

Residual statistics (NOTES.md fixes the paper's eqs. 29-31): RMSE = sqrt(mean r^2),
MAE = mean |r|, STD = standard deviation of r, MAX = max |r|.

True 3-D error (where the truth is known): the distance between the model's stylus-ball
centre and the true one at the same joint angles: PHYSICAL (:func:`physical_error`:
against measured centres, e.g. the twin's tracker, :mod:`sim.tracker`) or GEOMETRIC
(:func:`position_error`: against the truth's D-H model, all that synthetic data has);
raw and after the best rigid alignment (Kabsch): a co-estimated fixture cannot pin the
base frame (theta1 and d1 trade against the fixture's pose), so only the aligned figure
measures what a calibration can deliver; the raw one is reported beside it.

The predicted 3-D error (the posterior covariance propagated to the stylus) is
:meth:`calib.objective.MapObjective.predicted_error`; :func:`rigid_basis` here gives it
the rigid motions it projects out.
"""

from __future__ import annotations

import numpy as np

from calib.compliance import robot_link_angles
from calib.kinematics import FloatArray, stylus
from calib.robot import Robot


def residual_metrics(r: FloatArray) -> dict[str, float]:
    """RMSE, MAE, STD, MAX (mm) and count of residuals r (N,) m."""
    r = np.asarray(r, dtype=float)
    if r.size == 0:
        return {"n": 0, "rmse_mm": float("nan"), "mae_mm": float("nan"),
                "std_mm": float("nan"), "max_mm": float("nan")}
    return {
        "n": int(r.size),
        "rmse_mm": float(np.sqrt(np.mean(r**2)) * 1e3),
        "mae_mm": float(np.mean(np.abs(r)) * 1e3),
        "std_mm": float(np.std(r) * 1e3),
        "max_mm": float(np.max(np.abs(r)) * 1e3),
    }


def kabsch(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rotation R (3, 3) and translation t (3,) minimising |R a_i + t - b_i| over points (N, 3).

    R is always a proper rotation (det +1), also for coplanar or collinear points."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ca).T @ (b - cb)
    u, _, vt = np.linalg.svd(h)
    # +1 unless V U^T is a reflection: np.sign would give 0 (a singular "rotation") for
    # a determinant of exactly 0; a planar or collinear set leaves an axis free, and
    # the sign only chooses the proper rotation among the equally good fits
    d = 1.0 if np.linalg.det(vt.T @ u.T) >= 0 else -1.0
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, cb - rot @ ca


def point_error(pm: FloatArray, pt: FloatArray) -> dict[str, float]:
    """3-D error of model points ``pm`` against true points ``pt`` (N, 3) m: RMS and
    max (mm), raw and after the best rigid alignment (Kabsch) of the point sets."""
    raw = np.linalg.norm(pm - pt, axis=1)
    rot, t = kabsch(pm, pt)
    aligned = np.linalg.norm(pm @ rot.T + t - pt, axis=1)
    return {
        "n": int(pm.shape[0]),
        "raw_rms_mm": float(np.sqrt(np.mean(raw**2)) * 1e3),
        "raw_max_mm": float(raw.max() * 1e3),
        "aligned_rms_mm": float(np.sqrt(np.mean(aligned**2)) * 1e3),
        "aligned_max_mm": float(aligned.max() * 1e3),
    }


def position_error(model: Robot, truth: Robot, q: FloatArray,
                   reading: FloatArray | None = None) -> dict[str, float]:
    """GEOMETRIC true 3-D stylus error of ``model`` against the truth's D-H model at
    joint angles q (N, 6) rad (see :func:`point_error`)."""
    reading = np.zeros(q.shape[0]) if reading is None else reading
    return point_error(stylus(model.kin_vector(), q, reading),
                       stylus(truth.kin_vector(), q, reading))


def physical_error(model: Robot, q: FloatArray, ball: FloatArray) -> dict[str, float]:
    """PHYSICAL true 3-D stylus error of ``model`` at joint angles q (N, 6) rad against
    the measured stylus-ball centres ``ball`` (N, 3) m there (a tracker, plunger free:
    the model at reading 0), see :func:`point_error`. A model with a mass model and
    compliance predicts the ball at its static equilibrium
    (:func:`calib.compliance.robot_link_angles`), where the sagging arm puts it."""
    return point_error(stylus(model.kin_vector(), robot_link_angles(model, q),
                              np.zeros(q.shape[0])), ball)


def rigid_basis(p: FloatArray) -> FloatArray:
    """Orthonormal basis (3N, 6) of the rigid motions of points p (N, 3): three
    translations and the rotations omega x (p - centroid), rows stacked x, y, z per
    point."""
    n = p.shape[0]
    c = p - p.mean(axis=0)
    rigid = np.zeros((3 * n, 6))
    for k in range(3):
        rigid[k::3, k] = 1.0
    rigid[0::3, 4], rigid[0::3, 5] = c[:, 2], -c[:, 1]
    rigid[1::3, 3], rigid[1::3, 5] = -c[:, 2], c[:, 0]
    rigid[2::3, 3], rigid[2::3, 4] = c[:, 1], -c[:, 0]
    qr, _ = np.linalg.qr(rigid)
    return np.asarray(qr)

