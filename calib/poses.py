"""Pose helpers on a robot model (pure kinematics): stand-off and lift poses by IK, and
the workspace poses accuracy is predicted and judged at: :class:`AccuracyWorkspace`
(the rig's ``accuracy_workspace:``, a box or a list of joint configurations) and the
plain uniform joint-space draw :func:`workspace_poses` of synthetic data."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.clearance import Box, clearance
from calib.ik import IKError, solve_ik
from calib.kinematics import FloatArray, flange, stylus
from calib.robot import Robot


def moved(nominal: Robot, q: FloatArray, shift: FloatArray) -> tuple[FloatArray, np.ndarray]:
    """Joint angles (N, 6) rad with the flange moved by ``shift`` (N, 3) or (3,) m at the
    same orientation, by IK seeded at ``q`` (N, 6) rad, and which rows converged (N,)
    bool (:func:`calib.ik.solve_ik`'s tolerance). Never raises: a row that did not
    converge holds the last iterate; :func:`standoff` and :func:`lift` raise for it."""
    q = np.atleast_2d(q)
    t = flange(nominal.kin_vector(), q).copy()
    t[:, :3, 3] += np.asarray(shift, dtype=float)
    return solve_ik(nominal.kin_vector(), t, q)


def standoff_shift(nominal: Robot, q: FloatArray, distance: float | FloatArray) -> FloatArray:
    """The flange shift (N, 3) m that moves it back ``distance`` m (scalar or (N,))
    along its own axis at joint angles ``q`` (N, 6) rad: :func:`standoff`'s move."""
    q = np.atleast_2d(q)
    axis = flange(nominal.kin_vector(), q)[:, :3, 2]
    return -np.reshape(np.asarray(distance, dtype=float), (-1, 1)) * axis


def standoff(nominal: Robot, q: FloatArray, distance: float | FloatArray) -> FloatArray:
    """Joint angles (N, 6) with the flange moved back ``distance`` m (scalar or (N,))
    along its axis; an IKError when a row has none (:func:`moved` says which)."""
    out, ok = moved(nominal, q, standoff_shift(nominal, q, distance))
    if not np.all(ok):
        raise IKError("stand-off pose not reachable")
    return out


def lift(nominal: Robot, q: FloatArray, normal: FloatArray, distance: float) -> FloatArray:
    """Joint angles (N, 6) with the flange moved ``distance`` m along a face normal
    (same orientation): the travel pose between touches, clear of the face; an IKError
    when a row has none (:func:`moved` says which)."""
    out, ok = moved(nominal, q, distance * np.asarray(normal, dtype=float))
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


#: the default accuracy workspace (base frame, m): in front of the robot, from a stylus
#: 0.6 m out to 2.2 m, 1.2 m either side, 0.7-2.0 m up (the table top is at 0.4 m)
DEFAULT_BOX = (np.array([0.6, -1.2, 0.7]), np.array([2.2, 1.2, 2.0]))
#: default number of workspace poses, and their least clearance from the fixture (m)
DEFAULT_POSES = 200
DEFAULT_FIXTURE_CLEARANCE = 0.1


@dataclass(frozen=True)
class AccuracyWorkspace:
    """Where accuracy is judged and predicted (the rig's ``accuracy_workspace:``).

    Either ``joints`` (M, 6) rad, the poses themselves, or ``n`` random poses (from
    ``seed``) whose stylus-ball centre (nominal model, reading 0) lies in the box
    ``lo``..``hi`` (3,) m of the base frame with arm and indicator at least
    ``fixture_clearance`` m from the fixture."""

    lo: FloatArray = field(default_factory=lambda: DEFAULT_BOX[0].copy())
    hi: FloatArray = field(default_factory=lambda: DEFAULT_BOX[1].copy())
    n: int = DEFAULT_POSES
    seed: int = 0
    fixture_clearance: float = DEFAULT_FIXTURE_CLEARANCE
    joints: FloatArray | None = None
    #: where it was set, for messages (the rig's ``<file> line <n>: accuracy_workspace``)
    source: str = "accuracy_workspace"

    def poses(self, nominal: Robot, fixture: list[Box]) -> FloatArray:
        """The workspace poses (M, 6) rad on the nominal model and fixture boxes."""
        if self.joints is not None:
            return np.array(self.joints, dtype=float)
        return poses_in_box(nominal, self.lo, self.hi, self.n, fixture,
                            seed=self.seed, fixture_clearance=self.fixture_clearance)

    def describe(self) -> str:
        """One line: what the workspace is, in mm."""
        if self.joints is not None:
            return f"{len(self.joints)} joint configurations (accuracy_workspace.joints_deg)"
        lo, hi = (", ".join(f"{v * 1e3:g}" for v in b) for b in (self.lo, self.hi))
        return (f"{self.n} random poses with the stylus in the box [{lo}]..[{hi}] mm, "
                f">= {self.fixture_clearance * 1e3:g} mm from the fixture (seed {self.seed})")


def poses_in_box(robot: Robot, lo: FloatArray, hi: FloatArray, n: int, fixture: list[Box],
                 *, seed: int = 0, fixture_clearance: float = DEFAULT_FIXTURE_CLEARANCE,
                 margin: float = float(np.radians(10)), max_draws: int = 400_000
                 ) -> FloatArray:
    """``n`` random joint configurations (n, 6) rad, uniform within the joint limits
    less ``margin`` rad, kept when the stylus-ball centre (reading 0) lies in the box
    ``lo``..``hi`` (3,) m and the arm and indicator clear the ``fixture`` boxes by
    ``fixture_clearance`` m; in the order drawn from ``seed``. A ValueError when fewer
    than ``n`` are found in ``max_draws`` draws (a box the arm cannot reach)."""
    rng = np.random.default_rng(seed)
    lim_lo, lim_hi = robot.joint_limits[:, 0] + margin, robot.joint_limits[:, 1] - margin
    kept: list[FloatArray] = []
    found = drawn = 0
    batch = max(256, 8 * n)
    while found < n and drawn < max_draws:
        q = rng.uniform(lim_lo, lim_hi, (batch, 6))
        drawn += batch
        p = stylus(robot.kin_vector(), q, np.zeros(batch))
        ok = np.all((p >= lo) & (p <= hi), axis=1)
        if fixture and np.any(ok):
            ok[ok] = clearance(robot, q[ok], fixture) >= fixture_clearance
        kept.append(q[ok])
        found += int(ok.sum())
    if found < n:
        raise ValueError(f"only {found} of {n} workspace poses found in {drawn} draws: the "
                         "box is (mostly) out of reach or inside the fixture")
    return np.concatenate(kept)[:n]
