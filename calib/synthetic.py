"""Synthetic touches with a known truth, independent of MuJoCo (for tests and demos).

A perturbed ("true") robot and gauge (:func:`make_truth`), touch poses planned on the
NOMINAL model within the joint limits and the indicator's range, as a real pose program
would be (targets from :mod:`calib.targets`, IK by :mod:`calib.ik`), then corrected
along the tool axis to the planned reading on the TRUE model (:func:`plan_touches`, what
a session's approach to contact does), and readings computed exactly on the TRUE model
plus noise and joint repeatability (:func:`true_readings`). This is not the twin: there
is no dynamics or contact here; a truth whose robot has a mass model and compliance
sags at its static equilibrium (:func:`calib.compliance.robot_link_angles`).

Product code uses this module in two places only (``tests/test_layers.py``): the
``synth`` command (``rig.cli.cmd_synth``) and the twin's truth draw
(:func:`make_truth`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.compliance import robot_link_angles
from calib.gauge import Gauge
from calib.ik import solve_ik, solve_touch_ik
from calib.kinematics import (
    I_TOOL,
    KIN_IS_ANGLE,
    KIN_IS_LENGTH,
    N_KIN,
    FloatArray,
    flange,
    kin_index,
)
from calib.problem import Problem, kinematic_mask
from calib.robot import INDICATOR_TRAVEL, PRELOAD_WINDOW, Robot
from calib.samples import Samples
from calib.targets import TargetError, draw_touch_targets


@dataclass(frozen=True)
class Truth:
    """The true robot and the true full parameter vector (kinematics + faces)."""

    robot: Robot
    x: FloatArray
    planes: dict[str, tuple[FloatArray, float]]


@dataclass(frozen=True)
class Scenario:
    """A synthetic data set: nominal models, the truth, and the touches (with a split)."""

    nominal: Robot
    gauge: Gauge
    truth: Truth
    samples: Samples


def perturb_robot(
    nominal: Robot,
    rng: np.random.Generator,
    sigma_length: float = 1e-3,
    sigma_angle: float = float(np.radians(0.1)),
    axis_misalignment: float = float(np.radians(0.05)),
    sigma_gain: float = 1e-4,
) -> Robot:
    """A 'true' robot: nominal + Gaussian errors on the parameters a real arm has.

    ``axis_misalignment`` (rad) is applied as beta on every Hayati joint (the parallel
    pair is in truth not parallel).
    """
    kin = nominal.kin_vector()
    mask = kinematic_mask(nominal)
    sig = np.where(KIN_IS_LENGTH, sigma_length, np.where(KIN_IS_ANGLE, sigma_angle, sigma_gain))
    kin = kin + np.where(mask, rng.normal(0.0, 1.0, N_KIN) * sig, 0.0)
    for j, hay in enumerate(nominal.hayati):
        if hay:
            kin[kin_index("beta", j + 1)] = axis_misalignment
    return nominal.with_kin_vector(kin)


def plan_touches(
    nominal: Robot,
    gauge: Gauge,
    face_id: str,
    n: int,
    rng: np.random.Generator,
    tilt_max: float = float(np.radians(40)),
    preload: tuple[float, float] = PRELOAD_WINDOW,
    patch: tuple[float, float] | None = None,
    n_seeds: int = 6,
    truth: Truth | None = None,
    margin: float = 0.0,
) -> FloatArray:
    """Joint angles (<= n, 6) rad for touches spread over a face, by IK on the nominal model.

    Touch points are uniform over the face (or a centred ``patch`` of it, m), tool tilt
    uniform in solid angle up to ``tilt_max``, random azimuth and spin; the planned
    reading is uniform in the ``preload`` window (m); ``margin`` keeps the points that
    far inside the face's edges. Poses that IK cannot reach within
    the joint limits are skipped, so fewer than n may come back. With ``truth``, each
    pose is then corrected along the tool axis until the TRUE reading equals the planned
    one (what a session's approach-to-contact does), so the touches stay inside the
    indicator's range whatever the errors.

    Raises:
        TargetError: bad target arguments (:func:`calib.targets.draw_touch_targets`),
            or a reached pose whose TRUE stylus line is parallel to the face, so it has
            no true reading to correct to.
    """
    target, reading, seeds = draw_touch_targets(nominal, gauge, face_id, 3 * n, rng,
                                                tilt_max, preload, patch, n_seeds, margin)
    q, reach = solve_touch_ik(nominal, target, seeds)
    q = q[reach]
    if truth is not None and q.shape[0]:
        target, reading = target[reach], reading[reach]
        face_ids = np.full(q.shape[0], face_id)
        for _ in range(2):
            err = true_readings(truth, face_ids, q) - reading
            if not np.all(np.isfinite(err)):
                k = int(np.argmax(~np.isfinite(err)))
                raise TargetError(
                    f"face {face_id}: the TRUE stylus line of planned touch {k} is "
                    "parallel to the face (no true reading), so it cannot be brought to "
                    "its planned reading; the truth's face tilt or indicator gain is "
                    "beyond any touch")
            target = target.copy()
            target[:, :3, 3] -= err[:, None] * target[:, :3, 2]
            q, ok2 = solve_ik(nominal.kin_vector(), target, q)
            keep = ok2 & nominal.within_limits(q)
            q, target, reading, face_ids = q[keep], target[keep], reading[keep], face_ids[keep]
    return q[:n]


def true_readings(
    truth: Truth, face: np.ndarray, q: FloatArray, rng: np.random.Generator | None = None,
    noise: float = 0.0, repeatability: float = 0.0,
) -> FloatArray:
    """Readings (N,) m of the indicator at joint angles q on the TRUE robot and faces.

    ``repeatability`` (rad, per joint) scatters the actual joint angles about the
    recorded ones; ``noise`` (m) is added to the reading. NaN where the stylus line
    misses the plane (parallel to it).
    """
    kin = truth.robot.kin_vector()
    q_act = q if rng is None or repeatability == 0 else q + rng.normal(0, repeatability, q.shape)
    q_act = robot_link_angles(truth.robot, q_act)
    t = flange(kin, q_act)
    tool0 = np.array([kin[I_TOOL], kin[I_TOOL + 1], kin[I_TOOL + 2]])
    p_free = t[:, :3, 3] + t[:, :3, :3] @ tool0
    z6 = t[:, :3, 2]
    n = np.array([truth.planes[str(f)][0] for f in face]).reshape(-1, 3)
    c = np.array([truth.planes[str(f)][1] for f in face], dtype=float)
    d_free = np.sum(n * p_free, axis=1) - c - truth.robot.tool.ball_radius
    denom = (1.0 + kin[I_TOOL + 3]) * np.sum(n * z6, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(np.abs(denom) > 1e-9, d_free / denom, np.nan)
    if rng is not None and noise > 0:
        r = r + rng.normal(0.0, noise, r.shape)
    return r


def make_truth(nominal: Robot, gauge: Gauge, rng: np.random.Generator,
               face_offset: float = 0.003, face_tilt: float = float(np.radians(0.3)),
               **robot_errors: float) -> Truth:
    """Draw a true robot and true face placements (constraints hold exactly)."""
    true_robot = perturb_robot(nominal, rng, **robot_errors)
    empty = Samples(np.array([], dtype=str), np.array([], dtype=str), np.zeros((0, 6)),
                    np.zeros(0))
    prob = Problem(nominal, gauge, empty)
    x = prob.space.nominal.copy()
    x[:N_KIN] = true_robot.kin_vector()
    for k, i in enumerate(prob.roots):
        if gauge.faces[i].known:
            continue
        x[N_KIN + 3 * k: N_KIN + 3 * k + 2] = rng.normal(0.0, face_tilt, 2)
        x[N_KIN + 3 * k + 2] = rng.normal(0.0, face_offset)
    if prob.has_compliance and true_robot.compliance is not None:
        x[prob.i_comp:] = true_robot.compliance.c
    return Truth(robot=true_robot, x=x, planes=prob.face_planes(x))


def make_scenario(
    nominal: Robot,
    gauge: Gauge,
    *,
    n_train: int,
    n_test: int,
    seed: int = 0,
    tilt_max_deg: float = 40.0,
    patch_mm: tuple[float, float] | None = None,
    noise: float = 1e-6,
    repeatability: float = 1e-6,
    faces: tuple[str, ...] | None = None,
    truth: Truth | None = None,
    **truth_args: float,
) -> Scenario:
    """A complete synthetic data set with a train/test split.

    Touches are spread equally over ``faces`` (default: all of the gauge's faces);
    test touches are drawn the same way as train touches (held out, not reused).

    Raises:
        TargetError: a face on which fewer touches than asked for are reachable within
            the joint limits and the indicator's range (after six rounds of planning),
            or bad target arguments.
    """
    rng = np.random.default_rng(seed)
    if truth is None:
        truth = make_truth(nominal, gauge, rng, **truth_args)
    faces = faces or gauge.ids
    total = n_train + n_test
    per = [total // len(faces) + (1 if i < total % len(faces) else 0) for i in range(len(faces))]
    qs, fs = [], []
    patch = None if patch_mm is None else (patch_mm[0] / 1000.0, patch_mm[1] / 1000.0)
    rs = []
    for fid, k in zip(faces, per, strict=True):
        got, got_r = np.zeros((0, 6)), np.zeros(0)
        for _ in range(6):
            more = plan_touches(nominal, gauge, fid, k, rng, np.radians(tilt_max_deg),
                                patch=patch, truth=truth)
            r = true_readings(truth, np.full(more.shape[0], fid), more, rng, noise=noise,
                              repeatability=repeatability)
            keep = np.isfinite(r) & (r > 0) & (r < INDICATOR_TRAVEL)
            got = np.concatenate([got, more[keep]])
            got_r = np.concatenate([got_r, r[keep]])
            if got.shape[0] >= k:
                break
        if got.shape[0] < k:
            raise TargetError(f"face {fid}: only {got.shape[0]} of {k} touches reachable "
                               "within the joint limits and the indicator's range")
        qs.append(got[:k])
        rs.append(got_r[:k])
        fs += [fid] * k
    q = np.concatenate(qs)
    face = np.array(fs, dtype=str)
    reading = np.concatenate(rs)
    order = rng.permutation(q.shape[0])
    q, face, reading = q[order], face[order], reading[order]
    n = q.shape[0]
    split = np.array(["train"] * n, dtype="<U5")
    split[n - min(n_test, n // 2):] = "test"
    samples = Samples(
        sample_id=np.array([f"s{i:04d}" for i in range(n)]),
        face=face,
        q=q,
        reading=reading,
        split=split,
    )
    return Scenario(nominal=nominal, gauge=gauge, truth=truth, samples=samples)

