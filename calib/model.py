"""The robot model as a function: prediction and compensation (issue 13).

*Prediction* is where a robot model puts the stylus-ball centre and the flange at
encoder angles: its own geometry, and, when the model has a mass model and compliance,
the link angles the sagging arm settles at (:func:`calib.compliance.robot_link_angles`).

*Compensation* turns a target into encoder angles on the calibrated model. A target is
a TOOL frame in the base frame: origin at the tool centre point, axes those of the
flange. The tool centre point is, by default, each model's own stylus-ball centre at
reading 0 (what the twin's tracker measures); ``tcp`` gives one point in the flange frame
used on both models instead (the production tool that replaces the indicator).

The base frame: a co-estimated fixture does not pin it, so the calibrated model's base is
its nominal one up to what the fit could not see. Compensation corrects the robot's
shape; the work-object frame stays the user's frame teaching (docs/design.md).

Shapes: ``N`` targets; joint angles ``(N, 6)`` rad; positions ``(N, 3)`` m; frames
``(N, 4, 4)`` m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from calib.compliance import gravity_torque, robot_link_angles
from calib.ik import pose_error, solve_ik, wrap_angles
from calib.kinematics import FloatArray, flange, geometric_jacobian, tool_vector
from calib.robot import Robot
from calib.targets import ik_seeds

#: Levenberg-Marquardt iterations of the compensation solve (it starts within a few mm
#: and converges in 3-5; rows near a singularity take longer).
LM_ITERATIONS = 60
#: Seed sets of the nominal IK that starts a Cartesian target's compensation
#: (:func:`compensate_poses`): random within the joint limits, tried in turn.
POSE_SEED_SETS = 12
#: A compensated target whose model pose misses by more than this is not reached.
POSITION_TOL_M = 1e-6
ROTATION_TOL_RAD = 1e-6


@dataclass(frozen=True)
class Prediction:
    """Where a model puts the arm.

    Attributes:
        ball: (N, 3) m, stylus-ball centre (at the given readings).
        flange: (N, 4, 4) flange frames.
    """

    ball: FloatArray
    flange: FloatArray


def predict(robot: Robot, q: FloatArray, reading: FloatArray | None = None) -> Prediction:
    """The model's stylus-ball centres and flange frames at encoder angles q (N, 6) rad
    and readings (N,) m (default 0), compliance included when the model has it."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    reading = np.zeros(q.shape[0]) if reading is None else np.asarray(reading, dtype=float)
    kin = robot.kin_vector()
    t = flange(kin, robot_link_angles(robot, q))
    ball = t[:, :3, 3] + np.einsum("nij,nj->ni", t[:, :3, :3], tool_vector(kin, reading))
    return Prediction(ball=ball, flange=t)


def _tcp(robot: Robot, tcp: FloatArray | None) -> FloatArray:
    """The tool centre point (3,) m in the flange frame: ``tcp`` or the stylus ball."""
    if tcp is not None:
        return np.asarray(tcp, dtype=float).reshape(3)
    return tool_vector(robot.kin_vector(), np.zeros(1))[0]


def tool_frames(robot: Robot, q: FloatArray, tcp: FloatArray | None = None) -> FloatArray:
    """Tool frames (N, 4, 4) of a model at encoder angles q (N, 6) rad: the flange frame
    moved to the tool centre point (see the module docstring)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    t = flange(robot.kin_vector(), robot_link_angles(robot, q))
    t[:, :3, 3] += t[:, :3, :3] @ _tcp(robot, tcp)
    return t


def encoder_angles(robot: Robot, q_link: FloatArray) -> FloatArray:
    """Encoder angles (N, 6) rad at which the model's arm settles at link angles q_link
    (N, 6) rad: the inverse of :func:`calib.compliance.robot_link_angles`. At rest
    ``q_link = q + c tau(q_link)`` (the gravity torque of the sagged arm), so the inverse
    is closed-form: ``q = q_link - c tau(q_link)``."""
    q_link = np.atleast_2d(np.asarray(q_link, dtype=float))
    if robot.mass is None or robot.compliance is None:
        return q_link.copy()
    return q_link - robot.compliance.c * gravity_torque(robot.kin_vector(), q_link, robot.mass)


@dataclass(frozen=True)
class Compensation:
    """Joint targets on the calibrated model and how well they reach their targets.

    Attributes:
        q: (N, 6) rad, encoder angles to command.
        position_residual: (N,) m, model tool position minus target, norm.
        rotation_residual: (N,) rad, angle of the model tool rotation from the target.
        reached: (N,) bool, both residuals within tolerance.
        within_limits: (N,) bool, q inside the model's joint limits.
    """

    q: FloatArray
    position_residual: FloatArray
    rotation_residual: FloatArray
    reached: np.ndarray
    within_limits: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        """(N,) bool: reached and within the joint limits."""
        return self.reached & self.within_limits


def solve_pose(kin: FloatArray, target: FloatArray, seeds: FloatArray,
               iterations: int = LM_ITERATIONS, tol: float = 1e-12) -> FloatArray:
    """Joint angles (N, 6) rad putting the flange of ``kin`` at ``target`` (N, 4, 4),
    from ``seeds`` (N, 6) rad: batched Levenberg-Marquardt with a damping per row
    (a step is kept only where it lowers that row's pose error, else the damping grows),
    so a row near a singularity stays near its seed instead of jumping to another
    branch, as plain damped least squares does (issue 13: 4 of 1000 rows jumped)."""
    q = np.array(np.atleast_2d(seeds), dtype=float, copy=True)
    lam = np.full(q.shape[0], 1e-6)
    t, jac = geometric_jacobian(kin, q)
    e = pose_error(target, t)
    cost = np.sum(e**2, axis=1)
    eye = np.eye(6)
    for _ in range(iterations):
        live = cost > tol**2
        if not np.any(live):
            break
        jl, el = jac[live], e[live]
        jtj = np.swapaxes(jl, 1, 2) @ jl
        jte = np.einsum("nji,nj->ni", jl, el)
        dq = np.linalg.solve(jtj + lam[live, None, None] * eye, jte[..., None])[..., 0]
        q_try = q[live] + dq
        t_try, jac_try = geometric_jacobian(kin, q_try)
        e_try = pose_error(target[live], t_try)
        cost_try = np.sum(e_try**2, axis=1)
        better = cost_try < cost[live]
        rows = np.flatnonzero(live)
        keep = rows[better]
        q[keep], jac[keep], e[keep], cost[keep] = (q_try[better], jac_try[better],
                                                  e_try[better], cost_try[better])
        lam[keep] = np.maximum(lam[keep] / 3.0, 1e-12)
        lam[rows[~better]] *= 10.0
    return q


def _rotation_angle(a: FloatArray, b: FloatArray) -> FloatArray:
    """Angle (N,) rad of the rotation between rotation matrices a and b (N, 3, 3)."""
    # |a - b|_F = 2 sqrt(2) sin(angle / 2): exact to round-off at small angles, where
    # arccos of the trace loses half the digits (a floor of ~2e-8 rad)
    chord = np.linalg.norm(a - b, axis=(1, 2)) / (2.0 * np.sqrt(2.0))
    return np.asarray(2.0 * np.arcsin(np.clip(chord, 0.0, 1.0)))


def compensate(robot: Robot, target: FloatArray, seeds: FloatArray,
               tcp: FloatArray | None = None) -> Compensation:
    """Encoder angles that put ``robot``'s tool frame at ``target`` (N, 4, 4), by batched
    damped-least-squares IK from ``seeds`` (N, 6) rad, compliance undone when present."""
    target = np.asarray(target, dtype=float)
    seeds = np.atleast_2d(np.asarray(seeds, dtype=float))
    want_flange = target.copy()
    want_flange[:, :3, 3] -= target[:, :3, :3] @ _tcp(robot, tcp)
    q_link = solve_pose(robot.kin_vector(), want_flange, seeds)
    q = encoder_angles(robot, q_link)
    got = tool_frames(robot, q, tcp)
    pos = np.linalg.norm(got[:, :3, 3] - target[:, :3, 3], axis=1)
    rot = _rotation_angle(got[:, :3, :3], target[:, :3, :3])
    return Compensation(q=q, position_residual=pos, rotation_residual=rot,
                        reached=(pos <= POSITION_TOL_M) & (rot <= ROTATION_TOL_RAD),
                        within_limits=robot.within_limits(q))


def compensate_joints(calibrated: Robot, nominal: Robot, q_nominal: FloatArray,
                      tcp: FloatArray | None = None) -> Compensation:
    """Joint targets (N, 6) rad made on the nominal model, corrected: the encoder angles
    that put the CALIBRATED model's tool where the nominal model meant it (position and
    orientation), seeded at the nominal targets."""
    q_nominal = np.atleast_2d(np.asarray(q_nominal, dtype=float))
    return compensate(calibrated, tool_frames(nominal, q_nominal, tcp), q_nominal, tcp)


def into_limits(robot: Robot, q: FloatArray) -> FloatArray:
    """Joint angles (N, 6) rad moved by whole turns to inside the joint limits where a
    turn does it (q wrapped to [-pi, pi), then +-2 pi joint by joint); elsewhere
    wrapped."""
    q = wrap_angles(np.asarray(q, dtype=float))
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    for turn in (2 * np.pi, -2 * np.pi):
        moved = q + turn
        q = np.where(((q < lo) | (q > hi)) & (moved >= lo) & (moved <= hi), moved, q)
    return q


def compensate_poses(calibrated: Robot, nominal: Robot, target: FloatArray,
                     tcp: FloatArray | None = None, seed: int = 0) -> Compensation:
    """Encoder angles that put the CALIBRATED model's tool frame at Cartesian targets
    ``target`` (N, 4, 4) (base frame; tool frame as in the module docstring), seeded
    from scratch: for each of :data:`POSE_SEED_SETS` random seed sets in turn (the same
    for every row, so each row's answer is its own; q1 at the
    target's azimuth as :func:`calib.ik.solve_touch_ik` has it, at the azimuth + pi, or
    as drawn, in turn; ``seed`` draws them), on the
    rows not yet ok, the nominal model's IK of the same tool frames, moved into the
    joint limits by whole turns (:func:`into_limits`), refined on the calibrated model
    by :func:`compensate`. Per row the first ok answer, else the first reached one,
    else the one of least position residual. Poses at or near the wrist singularity
    (theta5 + q5 = 0, axes 4 and 6 in line; q5 = +-90 deg on the JR680), which the touch
    planner's IK refuses, are solved too."""
    target = np.asarray(target, dtype=float).reshape(-1, 4, 4)
    n = target.shape[0]
    want = target.copy()
    want[:, :3, 3] -= target[:, :3, :3] @ _tcp(nominal, tcp)
    # one seed set for every row: a pose's answer (its arm configuration) must not hang
    # on the file's length or the pose's row
    seeds = np.repeat(ik_seeds(nominal, np.random.default_rng(seed), (POSE_SEED_SETS, 1)),
                      n, axis=1)
    # q1 at the target's azimuth, at the azimuth + pi (an arm reaching over its back,
    # elbow past the vertical), and as drawn, in turn
    azimuth = np.arctan2(want[:, 1, 3], want[:, 0, 3])
    seeds[0::3, :, 0] = azimuth
    seeds[1::3, :, 0] = into_limits(nominal, np.column_stack(
        [azimuth + np.pi, np.zeros((n, 5))]))[:, 0]
    kin = nominal.kin_vector()
    q, pos, rot = np.zeros((n, 6)), np.full(n, np.inf), np.full(n, np.inf)
    reached, within = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    score = np.full(n, 3)                       # 0 ok, 1 reached, 2 neither
    for k in range(POSE_SEED_SETS):
        todo = np.flatnonzero(score > 0)
        if todo.size == 0:
            break
        q_nominal, _ = solve_ik(kin, want[todo], seeds[k, todo])
        c = compensate(calibrated, target[todo], into_limits(nominal, q_nominal), tcp)
        s = np.where(c.ok, 0, np.where(c.reached, 1, 2))
        better = (s < score[todo]) | ((s == 2) & (score[todo] == 2)
                                      & (c.position_residual < pos[todo]))
        rows = todo[better]
        q[rows], pos[rows], rot[rows] = (c.q[better], c.position_residual[better],
                                         c.rotation_residual[better])
        reached[rows], within[rows], score[rows] = (c.reached[better],
                                                    c.within_limits[better], s[better])
    return Compensation(q=q, position_residual=pos, rotation_residual=rot, reached=reached,
                        within_limits=within)


def quaternions(rot: FloatArray) -> FloatArray:
    """Unit quaternions (N, 4) ``w, x, y, z`` of rotation matrices (N, 3, 3): Hamilton
    convention, scalar first, ``w >= 0``; the rotation maps a vector's coordinates in
    the rotated (flange or tool) frame to the base frame's."""
    return np.asarray(Rotation.from_matrix(np.asarray(rot).reshape(-1, 3, 3))
                      .as_quat(canonical=True, scalar_first=True))


#: how far from 1 a quaternion's norm may be and still be taken for a unit one (input
#: files: compensate's X.csv, frame's FRAME.yaml)
QUATERNION_TOL = 1e-6


def rotations(quat: FloatArray) -> FloatArray:
    """Rotation matrices (N, 3, 3) of quaternions (N, 4) ``w, x, y, z`` (the convention
    of :func:`quaternions`; scipy normalises them, so check the norm first)."""
    return np.asarray(Rotation.from_quat(np.asarray(quat, dtype=float).reshape(-1, 4),
                                         scalar_first=True).as_matrix())


__all__ = [
    "QUATERNION_TOL", "Compensation", "Prediction", "compensate", "compensate_joints",
    "compensate_poses",
    "encoder_angles", "into_limits", "predict", "quaternions", "rotations",
    "solve_pose", "tool_frames",
]
