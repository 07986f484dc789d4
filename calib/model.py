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

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from calib.compliance import gravity_torque, robot_link_angles
from calib.configuration import configuration, matches
from calib.ik import pose_error, solve_ik, wrap_angles, wrist_flip
from calib.kinematics import (
    FloatArray,
    chain,
    cross,
    flange,
    geometric_jacobian,
    kin_index,
    tool_vector,
)
from calib.robot import Robot
from calib.targets import ik_seeds

#: Levenberg-Marquardt iterations of the compensation solve (it starts within a few mm
#: and converges in 3-5; rows near a singularity take longer).
LM_ITERATIONS = 60
#: Random seed sets (within the joint limits) of the nominal IK that join the
#: configuration seeds of :func:`compensate_poses`, all at once, on the rows its first
#: pass leaves not ok or not in the configuration aimed at.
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


def _flange_targets(robot: Robot, target: FloatArray, tcp: FloatArray | None) -> FloatArray:
    """The flange frames (N, 4, 4) m that put ``robot``'s tool centre point (``tcp`` or
    its stylus ball, :func:`_tcp`) at tool frames ``target`` (N, 4, 4) m."""
    want = np.array(target, dtype=float, copy=True)
    want[:, :3, 3] -= want[:, :3, :3] @ _tcp(robot, tcp)
    return want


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
        in_configuration: (N,) bool, q in the arm configuration asked for
            (:func:`compensate_poses` with ``require``), else None.
    """

    q: FloatArray
    position_residual: FloatArray
    rotation_residual: FloatArray
    reached: np.ndarray
    within_limits: np.ndarray
    in_configuration: np.ndarray | None = None

    @property
    def ok(self) -> np.ndarray:
        """(N,) bool: reached, within the joint limits and, where a configuration was
        required, in it."""
        ok = self.reached & self.within_limits
        return ok if self.in_configuration is None else ok & self.in_configuration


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
    q_link = solve_pose(robot.kin_vector(), _flange_targets(robot, target, tcp), seeds)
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


def configuration_seeds(nominal: Robot, flange_target: FloatArray,
                        iterations: int = 40) -> FloatArray:
    """IK seeds (4, N, 6) rad for flange frames ``flange_target`` (N, 4, 4), one per arm
    configuration front-up, front-down, back-up, back-down (:mod:`calib.configuration`):
    q1 at the wrist centre's azimuth (+ pi for back), q3 a quarter turn either side of the
    stretched elbow, then joints 1-3 put the wrist centre (frame 4's origin, taken where
    the zero pose has it in the flange frame: exact on a spherical wrist) in place and
    joints 4-6 turn the flange to the target's orientation, each by damped least squares
    from there, so that the full solve that follows starts in the configuration. Where a
    configuration cannot reach the pose the seed ends wherever its solve stalls."""
    kin = nominal.kin_vector()
    n = flange_target.shape[0]
    zero = chain(kin, np.zeros((1, 6))).frames[0]
    in_flange = np.linalg.solve(zero[6], np.r_[zero[4, :3, 3], 1.0])
    wc = (flange_target @ in_flange)[:, :3]
    w = zero[4, :3, 3] - zero[2, :3, 3]
    stretched = -np.arctan2(zero[2, :3, 1] @ w, zero[2, :3, 0] @ w)
    azimuth = np.arctan2(wc[:, 1], wc[:, 0])
    out = np.zeros((4, n, 6))
    for k, (shoulder, elbow) in enumerate(((0.0, 1), (0.0, -1), (np.pi, 1), (np.pi, -1))):
        q = np.zeros((n, 6))
        q[:, 0] = azimuth + shoulder
        q[:, 2] = stretched + elbow * np.pi / 2
        q = into_limits(nominal, q)
        for _ in range(iterations):               # joints 1-3: the wrist centre
            frames = chain(kin, q).frames
            o4 = frames[:, 4, :3, 3]
            e = wc - o4
            jac = np.stack([cross(frames[:, i, :3, 2], o4 - frames[:, i, :3, 3])
                            for i in range(3)], axis=2)
            q[:, :3] += _damped_step(jac, e, 0.3)
        for _ in range(iterations):               # joints 4-6: the orientation
            t, jac6 = geometric_jacobian(kin, q)
            q[:, 3:] += _damped_step(jac6[:, 3:, 3:], pose_error(flange_target, t)[:, 3:], 0.5)
        out[k] = q
    return out


def _damped_step(jac: FloatArray, e: FloatArray, max_step: float) -> FloatArray:
    """A damped least-squares step (N, 3) for Jacobians (N, 3, 3) and errors (N, 3),
    at most ``max_step`` rad long."""
    dq = np.linalg.solve(np.swapaxes(jac, 1, 2) @ jac + 1e-8 * np.eye(3),
                         np.einsum("nji,nj->ni", jac, e)[..., None])[..., 0]
    step = np.linalg.norm(dq, axis=1, keepdims=True)
    return np.asarray(dq * np.minimum(1.0, max_step / np.maximum(step, 1e-12)))


def nearest_turns(robot: Robot, q: FloatArray, near: FloatArray) -> FloatArray:
    """Joint angles (N, 6) rad moved joint by joint by whole turns to the angle inside the
    joint limits nearest ``near`` (6,) rad (a q6 of +-360 deg has two or three); a joint
    no turn brings inside its limits is left as :func:`into_limits` has it."""
    q = into_limits(robot, q)
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    turns = 2 * np.pi * np.arange(-2, 3)
    cand = q[..., None] + turns                                  # (N, 6, 5)
    inside = (cand >= lo[:, None]) & (cand <= hi[:, None])
    dist = np.where(inside, np.abs(cand - np.asarray(near)[:, None]), np.inf)
    best = np.take_along_axis(cand, dist.argmin(axis=-1)[..., None], axis=-1)[..., 0]
    return np.where(inside.any(axis=-1), best, q)


def compensate_poses(calibrated: Robot, nominal: Robot, target: FloatArray,
                     tcp: FloatArray | None = None, seed: int = 0, *,
                     near: FloatArray | None = None,
                     require: np.ndarray | None = None) -> Compensation:
    """Encoder angles that put the CALIBRATED model's tool frame at Cartesian targets
    ``target`` (N, 4, 4) (base frame; tool frame as in the module docstring), solved
    from scratch, in the arm configuration the user asks for.

    Candidates, per row: the nominal model's IK of the tool frame from one seed per arm
    configuration (front/back x up/down, :func:`configuration_seeds`) and the wrist flip
    of each (:func:`calib.ik.wrist_flip`), each moved by whole turns to the angles inside
    the limits nearest ``near`` (:func:`nearest_turns`). They are ranked, in this order:
    solved, in the ``require``d configuration (flags (3,) of :mod:`calib.configuration`,
    0 = any) and inside the limits; solved in it, outside the limits; solved in another
    configuration, inside the limits, then outside; among equals, in the configuration
    of ``near`` (6,) rad (default the zero pose: front, up, noflip on the JR680) on the
    most flags, then the nearest ``near`` in joint space; unsolved ones last (on the
    calibrated model, by their position residual). Each row's first is refined on the
    calibrated model (:func:`compensate`).
    Where that is not ok, or not in the configuration aimed at (the required flags, the
    others ``near``'s), :data:`POSE_SEED_SETS` random seed sets join (one draw for every
    row, ``seed`` draws it; q1 at the target's azimuth, at the azimuth + pi, or as
    drawn, in turn) with their flips, and so do the configuration seeds on the
    calibrated model's own geometry with their flips, as they are (near a singularity
    the nominal solution of a configuration may lie far off, or not exist: the
    calibrated arm reaches further); all of the row's candidates are refined and ranked
    again on the calibrated model. A row's answer depends on that row alone.
    ``in_configuration`` says, with ``require``, which rows have their answer in it.
    Poses at or near the wrist singularity (theta5 + q5 = 0, axes 4 and 6 in line; q5 =
    +-90 deg on the JR680), which the touch planner's IK refuses, are solved too."""

    target = np.asarray(target, dtype=float).reshape(-1, 4, 4)
    n = target.shape[0]
    near = np.zeros(6) if near is None else np.asarray(near, dtype=float).reshape(6)
    if not np.all(np.isfinite(near)):
        raise ValueError(f"compensate_poses: near must be finite joint angles, got {near}")
    want = _flange_targets(nominal, target, tcp)
    kin = nominal.kin_vector()
    theta5 = float(kin[kin_index("theta", 5)])
    # the candidates, in blocks: their rows, joint angles (rad), solved by the nominal IK
    rows: list[np.ndarray] = []
    cands: list[FloatArray] = []
    solved: list[np.ndarray] = []

    def add(which: np.ndarray, q: FloatArray, ok: np.ndarray) -> None:
        """Candidates q (len(which), 6) rad of rows ``which``, solved where ``ok``."""
        rows.append(which)
        cands.append(q)
        solved.append(ok)

    def offer(seeds: FloatArray, which: np.ndarray) -> None:
        """Solve rows ``which`` from ``seeds`` (len(which), 6) rad on the nominal model,
        and from the wrist flip of each converged solution: every solve is a candidate
        (``solved`` where it converged), a flip only where it converges."""
        q_nominal, converged = solve_ik(kin, want[which], seeds)
        add(which, q_nominal, converged)
        flip, flipped = solve_ik(kin, want[which[converged]],
                                 wrist_flip(q_nominal[converged], theta5))
        add(which[converged][flipped], flip[flipped], np.ones(int(flipped.sum()), bool))

    preferred = configuration(nominal, near[None])[0]

    def best(model: Robot, row: np.ndarray, q: FloatArray, reached: np.ndarray,
             within: np.ndarray, residual: FloatArray) -> np.ndarray:
        """Index of each row's best candidate (in the order of the docstring), by row."""
        flags = configuration(model, q)
        fits = matches(flags, require) if require is not None else np.ones(row.size, bool)
        mismatch = np.sum(flags != preferred, axis=1)
        dist = np.linalg.norm(q - near, axis=1)
        tier = np.where(reached, np.where(within, 0, 1) + np.where(fits, 0, 2), 4)
        # one key each, compared exactly (a sum of scaled keys let a large distance from
        # near outweigh the tier)
        order = np.lexsort((np.where(reached, dist, residual), np.where(reached, mismatch, 0),
                            tier, row))
        # the first of each row's run (order is by row already)
        return np.asarray(order[np.r_[True, row[order][1:] != row[order][:-1]]])

    def refine(target: FloatArray, seeds: FloatArray) -> Compensation:
        """:func:`compensate` on the calibrated model, its answers turned again (a
        refined angle may leave the limits where another turn of it does not)."""
        done = compensate(calibrated, target, seeds, tcp)
        q = nearest_turns(calibrated, done.q, near)
        return replace(done, q=q, within_limits=calibrated.within_limits(q))

    every = np.arange(n)
    for arm in configuration_seeds(nominal, want):     # front/back x up/down
        offer(arm, every)
    # rank on the nominal solutions, refine each row's best on the calibrated model; only
    # where that is not ok, or not in the configuration aimed at, do the row's random seed
    # sets join, and all of its candidates are refined and ranked again on the calibrated
    # model
    q_cand = nearest_turns(nominal, np.concatenate(cands), near)
    first = best(nominal, np.concatenate(rows), q_cand, np.concatenate(solved),
                 nominal.within_limits(q_cand), np.full(q_cand.shape[0], np.inf))
    c = refine(target, q_cand[first])
    # the configuration each row should end in: the required flags, the rest as near's
    aim = preferred if require is None else np.where(np.asarray(require) != 0, require,
                                                     preferred)
    flags = configuration(calibrated, c.q)
    again = np.flatnonzero(~(c.ok & matches(flags, aim)))
    if again.size:
        # one draw for every row (a pose's answer must not hang on the file's length or
        # its row); q1 at the target's azimuth, at the azimuth + pi, and as drawn
        seeds = np.repeat(ik_seeds(nominal, np.random.default_rng(seed),
                                   (POSE_SEED_SETS, 1)), again.size, axis=1)
        azimuth = np.arctan2(want[again, 1, 3], want[again, 0, 3])
        seeds[0::3, :, 0] = azimuth
        seeds[1::3, :, 0] = into_limits(nominal, np.column_stack(
            [azimuth + np.pi, np.zeros((again.size, 5))]))[:, 0]
        for k in range(POSE_SEED_SETS):
            offer(seeds[k], again)
        # the configuration seeds on the calibrated model's own geometry, as they are
        # (near a singularity the two models' solutions of one configuration lie far
        # apart, or the nominal one does not exist: a longer calibrated arm reaches
        # further)
        for arm in configuration_seeds(calibrated, _flange_targets(calibrated, target[again],
                                                                   tcp)):
            for q_seed in (arm, wrist_flip(arm, theta5)):
                add(again, q_seed, np.zeros(again.size, bool))
        row = np.concatenate(rows)
        q_cand = nearest_turns(nominal, np.concatenate(cands), near)
        sel = np.flatnonzero(np.isin(row, again))
        ca = refine(target[row[sel]], q_cand[sel])
        pick = best(calibrated, row[sel], ca.q, ca.reached, ca.within_limits,
                    ca.position_residual)
        c = _put_rows(c, again, ca, pick)
        flags = configuration(calibrated, c.q)
    return replace(c, in_configuration=None if require is None else matches(flags, require))


def _put_rows(c: Compensation, rows: np.ndarray, new: Compensation,
              pick: np.ndarray) -> Compensation:
    """``c`` (N rows) with its rows ``rows`` (M,) replaced by ``new``'s rows ``pick``
    (M,), every field (``in_configuration`` dropped: it is the caller's to set)."""
    def put(old: np.ndarray, got: np.ndarray) -> np.ndarray:
        out = np.array(old)
        out[rows] = got[pick]
        return out

    return Compensation(q=put(c.q, new.q),
                        position_residual=put(c.position_residual, new.position_residual),
                        rotation_residual=put(c.rotation_residual, new.rotation_residual),
                        reached=put(c.reached, new.reached),
                        within_limits=put(c.within_limits, new.within_limits))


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
    "compensate_poses", "configuration_seeds",
    "encoder_angles", "into_limits", "nearest_turns", "predict", "quaternions", "rotations",
    "solve_pose", "tool_frames",
]
