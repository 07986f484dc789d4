"""Pose programs: what a session touches, in which order, and by which path.

A program is planned on the NOMINAL model only (the session never sees a truth). For
each touch: the pose where the nominal stylus just touches the nominal face, a stand-off
10 mm back along the tool axis, an end pose 12 mm past the touch (the end of the
approach search), a lift pose off the face (120 mm, or as low as 30 mm where the
transits allow: :data:`LIFTS`), and via poses for the travel from the previous touch
when the direct joint move would pass too close to the fixture. A generated program's
tour and lift heights are chosen for the cell time (:func:`assemble`).

Programs come from:

- :func:`generate_program`: candidates spread over every face (tilt up to 40 deg,
  varied azimuth and wrist spin), filtered for joint limits and clearance, then chosen
  by :func:`calib.design.greedy_design` (``design="aligned"``: the predicted aligned
  3-D error; ``"D"``; or ``"random"``: a uniform draw from the same feasible set, the
  baseline);
- :func:`load_program`: a YAML list of touches, each a joint configuration (``face``,
  ``q_deg``: the pose where the nominal ball just meets the face) or a touch target
  (``face``, ``at_mm: [u, v]`` from the face's point along its u and v axes,
  ``tilt_deg`` of the tool from the inward normal towards ``azimuth_deg`` (from u),
  ``spin_deg`` of the wrist; solved by IK on the nominal model), with an optional
  ``preload_mm`` and ``lift_mm`` (default 120). Written by :func:`save_program` or by
  hand; every entry is checked the same way (:func:`feasible`, which the generator and
  the check's reference set ask too) and an unreachable one is a one-line error naming
  it, before any motion.

Clearance (m) is the surface distance of the arm's capsules (and the indicator body)
to the fixture boxes of :mod:`calib.clearance` on the nominal model; travel asks for
:data:`TRAVEL_CLEARANCE`, the approach line for :data:`APPROACH_CLEARANCE`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field

from calib.clearance import Box, clearance, fixture_boxes, path_clearance
from calib.design import (
    FACE_MARGIN,
    Candidates,
    ProgramCheck,
    candidate_touches,
    check_program,
    greedy_design,
)
from calib.errors import ConfigError, ProblemError
from calib.fit import require_touches, screening_budget, training_share
from calib.gauge import Gauge, unknown_face
from calib.identifiability import analyse
from calib.ik import IKError, solve_touch_ik
from calib.io import load_yaml_mapping, read_text, validate
from calib.kinematics import FloatArray, flange, stylus
from calib.poses import AccuracyWorkspace, moved, standoff_shift
from calib.problem import Problem
from calib.report import write_text
from calib.robot import PRELOAD_WINDOW, Robot
from calib.samples import Samples
from calib.targets import ik_seeds, touch_targets
from drivers.base import move_time
from rig.safety import Workspace

STANDOFF = 0.010
OVERTRAVEL = 0.012
LIFT = 0.12
"""Lift (m) off the face a touch retracts to between touches, where the program says no
other (``lift_mm``): it clears the 100 mm gauge blocks. Candidates are checked at it."""
LIFTS = (0.03, 0.05, 0.08, LIFT)
"""Lift heights (m) a generated program chooses from per touch, the lowest its transits
allow: the 110 mm each way of a 120 mm lift were 28 % of an 80-touch session's cell time."""
LIFT_MM_RANGE = (20.0, 300.0)
"""A program file's ``lift_mm`` bounds: clear of the 10 mm stand-off, within the reach."""
SMALL_FACE_TOUCHES = 4
"""Touches a program with stops makes on each small face at least
(:func:`_with_small_faces`)."""
STOPS_MAX = 20
"""Most stops per contact a generated program makes (:func:`with_stops`)."""
PLAN_SPEED = np.radians([30.0] * 6)
PLAN_ACCEL = np.radians([100.0] * 6)
"""Joint speed (rad/s) and acceleration (rad/s^2) a tour is timed at when no rig limits
are given (:func:`assemble`)."""
TRAVEL_CLEARANCE = 0.015
TRANSIT_STEP = float(np.radians(0.5))
"""The joint step (rad, on the joint that moves furthest) a transit's clearance is sampled
at: a swing between low lifts skims the faces, and at 2 deg (up to 50 mm of the arm's far
end between samples) one passed the check at 15 mm and went 1 mm into the fixture."""
COARSE_STEP = float(np.radians(2.0))
"""The sampling step (rad) the lift-height programme screens its many candidate transits
at (4x fewer samples for the 16 candidates per touch). The screen can err either way
(its samples are not the fine test's), so it only proposes: every leg of the answer,
and the direct move wherever the answer goes via home, is settled by the fine test
(:data:`TRANSIT_STEP`), and the programme runs again until the answer is the fine test's."""
APPROACH_CLEARANCE = 0.005
#: the rejection of a touch whose stand-off, end or lift pose has no IK solution
UNREACHED = "stand-off or lift pose unreachable"
DESIGNS = ("aligned", "D", "random")
#: where the 'aligned' design predicts the error it minimises: over the rig's accuracy
#: workspace (default) or at the candidate touch poses themselves
DESIGN_AT = ("workspace", "touches")


@dataclass(frozen=True)
class TouchTarget:
    """One planned touch (joint angles rad); ``via``: poses passed before ``q_lift``;
    ``q_measure``: where the nominal robot reads ``preload`` (m), the planned sample."""

    index: int
    face: str
    q_touch: FloatArray
    q_standoff: FloatArray
    q_end: FloatArray
    q_lift: FloatArray
    preload: float
    via: tuple[FloatArray, ...] = ()
    q_measure: FloatArray | None = None
    lift: float = LIFT
    """How far (m) ``q_lift`` is off the face, along its normal."""
    same_contact: bool = False
    """A further stop of the previous touch's contact (the same face and poses, its own
    ``preload``): where that touch read ``ok`` the session does not retract between them
    but moves along the approach line to this preload (:func:`with_stops`)."""

    @property
    def entry(self) -> FloatArray:
        """The first pose (6,) rad its travel goes to: the first via pose, else the lift."""
        return np.asarray((*self.via, self.q_lift)[0], dtype=float)


@dataclass
class Program:
    """A planned program and how it was made."""

    touches: list[TouchTarget]
    source: str
    dropped: dict[str, int] = field(default_factory=dict)
    n_candidates: int = 0
    name: str = "program"
    """The program file's ``name:`` (what a program written from it keeps)."""

    def __len__(self) -> int:
        return len(self.touches)

    def contacts(self) -> dict[int, int]:
        """Each touch's index -> the index of the first touch of its contact (itself
        unless ``same_contact``)."""
        out: dict[int, int] = {}
        head = -1
        for t in self.touches:
            head = head if t.same_contact and head >= 0 else t.index
            out[t.index] = head
        return out

    def __iter__(self) -> Iterator[TouchTarget]:
        return iter(self.touches)

    def samples(self) -> Samples:
        """The planned touches as samples: the poses that read the planned preload
        (the plunger's travel varies the stylus length, which the design relies on)."""
        return Samples(np.array([f"t{t.index:04d}" for t in self.touches]),
                       np.array([t.face for t in self.touches]),
                       np.array([t.q_touch if t.q_measure is None else t.q_measure
                                 for t in self.touches]).reshape(-1, 6),
                       np.array([t.preload for t in self.touches]))


@dataclass(frozen=True)
class _Poses:
    """Touch poses (N, 6) rad and their stand-off, end and lift poses (N, 6) rad by IK;
    ``reached`` (N, 3) bool: which of those three converged (a row that did not holds
    the last iterate, no pose)."""

    q: FloatArray
    so: FloatArray
    end: FloatArray
    li: FloatArray
    reached: np.ndarray

    def subset(self, idx: np.ndarray) -> _Poses:
        return _Poses(self.q[idx], self.so[idx], self.end[idx], self.li[idx],
                      self.reached[idx])

    def unreached(self, k: int) -> str:
        """Which of touch ``k``'s stand-off, end and lift poses have no IK solution."""
        return " and ".join(n for n, r in zip(POSE_NAMES, self.reached[k], strict=True)
                            if not r)


#: the poses of :class:`_Poses` that are solved by IK, in the column order of ``reached``
POSE_NAMES = ("stand-off", "end", "lift")


def _poses(nominal: Robot, gauge: Gauge, face: np.ndarray, q: FloatArray,
           lift: float | FloatArray = LIFT) -> _Poses:
    """The stand-off, end and lift poses of touches ``q`` (N, 6) rad on faces ``face``
    (N,), as :func:`calib.poses.standoff` and :func:`calib.poses.lift` solve them, but a
    pose without an IK solution is marked in ``reached`` instead of raising; ``lift``
    (m, scalar or (N,)): each lift pose's height off its face."""
    so, so_ok = moved(nominal, q, standoff_shift(nominal, q, STANDOFF))
    end, end_ok = moved(nominal, q, standoff_shift(nominal, q, -OVERTRAVEL))
    li, li_ok = _lift_poses(nominal, gauge, face, q, lift)
    return _Poses(q, so, end, li, np.stack([so_ok, end_ok, li_ok], axis=1))


def _lift_poses(nominal: Robot, gauge: Gauge, face: np.ndarray, q: FloatArray,
                lift: float | FloatArray) -> tuple[FloatArray, np.ndarray]:
    """Touch poses ``q`` (N, 6) rad moved ``lift`` m (scalar or (N,)) off their faces
    along the face normal, by IK, and which converged (N,)."""
    normal = np.array([gauge.faces[gauge.index(str(f))].normal for f in face]).reshape(-1, 3)
    return moved(nominal, q, np.reshape(np.asarray(lift, dtype=float), (-1, 1)) * normal)


def measure_poses(nominal: Robot, q: FloatArray, preload: FloatArray
                  ) -> tuple[FloatArray, np.ndarray]:
    """The poses (N, 6) rad where the nominal robot reads ``preload`` (N,) m (the touch
    poses ``q`` (N, 6) rad moved on along the tool axis), and which have one (N,)."""
    return moved(nominal, q, standoff_shift(nominal, q, -np.asarray(preload, dtype=float)))


def file_exact(q: FloatArray) -> FloatArray:
    """Joint angles (..., 6) rad moved by at most a few ulps to values a program file
    keeps exactly: ``radians(degrees(q)) == q``, so a program saved by
    :func:`program_yaml` (degrees in full precision) and loaded again holds the very
    angles it was planned and checked at, and its stand-off, end and lift poses (by IK
    from them) come out the same to the bit. One conversion alone moves about 1 angle
    in 7 by an ulp; two or three passes reach a fixed point."""
    return _fixed_point(q, np.degrees, np.radians)


def file_exact_mm(x: FloatArray) -> FloatArray:
    """Lengths (...) m moved by at most an ulp to values a program file's mm keep
    exactly (``x * 1e3 / 1e3 == x``): the preloads, as :func:`file_exact` the angles."""
    return _fixed_point(x, lambda v: v * 1e3, lambda v: v / 1e3)


def _fixed_point(x: FloatArray, out: Callable[[FloatArray], FloatArray],
                 back: Callable[[FloatArray], FloatArray]) -> FloatArray:
    x = np.asarray(x, dtype=float)
    for _ in range(8):
        y = np.asarray(back(out(x)))
        if np.array_equal(y, x):
            break
        x = y
    return x


def feasible(nominal: Robot, gauge: Gauge, face: np.ndarray, q: FloatArray,
             boxes: list[Box] | None = None, workspace: Workspace | None = None,
             lift: float | FloatArray = LIFT
             ) -> tuple[np.ndarray, _Poses, dict[str, int]]:
    """Which touches (N,) can be made: every pose within the joint limits (and the
    workspace box, if any), the touch pose, lift -> stand-off and the approach line
    clear of the fixture, the lift poses ``lift`` m (scalar or (N,)) off the faces. Also the
    poses and the count of rejections per reason. A stand-off, end or lift pose without an
    IK solution is a rejection (the first reason), never an error: the generator, the
    program check's reference set and the loader all ask this one function."""
    boxes = boxes if boxes is not None else fixture_boxes(gauge)
    p = _poses(nominal, gauge, face, q, lift)
    reached = np.asarray(p.reached.all(axis=1))
    lim = (reached & nominal.within_limits(p.so) & nominal.within_limits(p.end)
           & nominal.within_limits(p.li))
    # the indicator comes close to the face it touches by design: there it only has to
    # stay APPROACH_CLEARANCE off; everything else keeps TRAVEL_CLEARANCE
    own = _own_boxes(face, boxes)
    near = APPROACH_CLEARANCE
    lim_ws = lim
    if workspace is not None:
        lim_ws = lim & _inside(workspace, nominal, p.li, p.so) & _inside(workspace, nominal,
                                                                         p.so, p.end)
    c_touch = clearance(nominal, q, boxes, tool_skip=own, tool_min=near) >= TRAVEL_CLEARANCE
    # each later check only on the touches still in (the counts below need no more)
    c_travel = np.zeros_like(c_touch)
    k = np.flatnonzero(lim_ws & c_touch)
    c_travel[k] = _lift_line_clear(nominal, p.li[k], p.so[k], boxes, own[k])
    c_approach = np.zeros_like(c_touch)
    k = np.flatnonzero(lim_ws & c_touch & c_travel)
    c_approach[k] = path_clearance(nominal, p.so[k], p.end[k], boxes, tool_skip=own[k],
                                   tool_min=near) >= APPROACH_CLEARANCE
    return (lim_ws & c_touch & c_travel & c_approach, p,
            rejections(lim, lim_ws, c_touch, c_travel, c_approach, reached))


def _own_boxes(face: np.ndarray, boxes: list[Box]) -> np.ndarray:
    """(N, B) bool: which fixture boxes are the face each touch (N,) touches."""
    return np.array([[b.face == f for b in boxes] for f in face]).reshape(len(face), len(boxes))


def _lift_line_clear(nominal: Robot, li: FloatArray, so: FloatArray, boxes: list[Box],
                     own: np.ndarray) -> np.ndarray:
    """Which lift -> stand-off lines (both (N, 6) rad) keep TRAVEL_CLEARANCE, the
    indicator allowed APPROACH_CLEARANCE to its own face (``own`` (N, B)): (N,) bool."""
    return np.asarray(path_clearance(nominal, li, so, boxes, tool_skip=own,
                                     tool_min=APPROACH_CLEARANCE) >= TRAVEL_CLEARANCE)


def rejections(lim: np.ndarray, lim_ws: np.ndarray, c_touch: np.ndarray,
               c_travel: np.ndarray, c_approach: np.ndarray,
               reached: np.ndarray | None = None) -> dict[str, int]:
    """The count of touches (N,) rejected per reason, each by the first check it fails
    in the order IK (``reached``, (N,) bool, which ``lim`` already includes), joint
    limits, workspace, touch pose, lift -> stand-off, approach."""
    reached = np.ones_like(lim) if reached is None else reached
    return {UNREACHED: int(np.sum(~reached)),
            "joint limits": int(np.sum(reached & ~lim)),
            "outside the workspace": int(np.sum(lim & ~lim_ws)),
            "touch pose near the fixture": int(np.sum(lim_ws & ~c_touch)),
            "lift -> stand-off near the fixture": int(np.sum(lim_ws & c_touch & ~c_travel)),
            "approach line near the fixture": int(np.sum(lim_ws & c_touch & c_travel
                                                         & ~c_approach))}


def _inside(workspace: Workspace, nominal: Robot, q0: FloatArray, q1: FloatArray,
            samples: int = 11) -> np.ndarray:
    """Which joint-linear moves q0 -> q1 (both (N, 6)) keep the flange and the stylus
    ball in the workspace box, sampled as :meth:`rig.safety.Workspace.violation` does:
    (N,) bool, all moves in one batch."""
    s = np.linspace(0.0, 1.0, samples)[:, None, None]
    path = (q0[None] + s * (q1 - q0)[None]).reshape(-1, 6)       # (samples * N, 6)
    kin = nominal.kin_vector()
    ok = np.ones(path.shape[0], dtype=bool)
    for pts in (flange(kin, path)[:, :3, 3], stylus(kin, path, np.zeros(path.shape[0]))):
        ok &= np.all((pts >= workspace.lo) & (pts <= workspace.hi), axis=1)
    return np.asarray(ok.reshape(samples, -1).all(axis=0))


BLOCKED_S = 1e6
"""The tour's cost (s) of a transit blocked even via home: never taken while another is."""


def transit_check(nominal: Robot, boxes: list[Box], workspace: Workspace | None = None,
                  step: float = TRANSIT_STEP
                  ) -> Callable[[FloatArray, FloatArray], np.ndarray]:
    """The planner's test of a transit, as a function: which joint-linear moves q0 -> q1
    (both (K, 6) or (6,) rad) keep the arm and the whole indicator, plunger and ball
    included, :data:`TRAVEL_CLEARANCE` off the fixture ``boxes`` (sampled every ``step``
    rad on the joint that moves furthest, default :data:`TRANSIT_STEP`) and, with
    ``workspace``, the flange and the ball inside the box: (K,) bool. :func:`assemble`
    routes with it, and a resumed session checks its first move with it
    (:meth:`rig.session.Session.resume_route`)."""

    def clear(q0: FloatArray, q1: FloatArray) -> np.ndarray:
        q0, q1 = np.atleast_2d(q0), np.atleast_2d(q1)
        if q0.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        ok = path_clearance(nominal, q0, q1, boxes, step, tip=True) >= TRAVEL_CLEARANCE
        return ok if workspace is None else ok & _inside(workspace, nominal, q0, q1)

    return clear


def nearest_neighbour_order(start: FloatArray, q: FloatArray) -> list[int]:
    """The order (indices of ``q`` (N, 6) rad) a program's touches had before the travel
    was planned for time: nearest neighbour from ``start`` (6,) rad on the largest joint
    change, the baseline :mod:`benchmarks.bench_plan` and the tests compare with."""
    left, cur, order = list(range(q.shape[0])), np.asarray(start, dtype=float), []
    while left:
        k = left.pop(int(np.argmin(np.abs(q[left] - cur).max(axis=1))))
        order.append(k)
        cur = q[k]
    return order


def _two_opt(cost: FloatArray, start: list[int] | None = None) -> list[int]:
    """An open tour from node 0 through every other node of the symmetric ``cost``
    (M, M): ``start`` (nodes 1..M-1 in some order) or the nearest-neighbour tour, then
    2-opt (segment reversals) until none shortens it. Returns the nodes 1..M-1 in tour
    order."""
    m = cost.shape[0]
    tour: list[int] = []
    if start is not None:
        tour = list(start)
    else:
        left = list(range(1, m))
        cur = 0
        while left:
            k = left.pop(int(np.argmin(cost[cur, left])))
            tour.append(k)
            cur = k
    path = np.array([0, *tour])
    better = True
    while better:
        better = False
        for i in range(1, m - 1):
            a, b = path[i - 1], path[i]
            # reversing path[i..j]: edges (a, b) and (c, d) become (a, c) and (b, d)
            c = path[i + 1:]
            d = np.append(path[i + 2:], -1)
            gain = cost[a, b] + np.where(d >= 0, cost[c, d], 0.0) \
                - cost[a, c] - np.where(d >= 0, cost[b, d], 0.0)
            j = int(np.argmax(gain))
            if gain[j] > 1e-9:
                path[i:i + j + 2] = path[i:i + j + 2][::-1].copy()
                better = True
    return [int(k) for k in path[1:]]


def assemble(nominal: Robot, gauge: Gauge, face: np.ndarray, p: _Poses, preload: FloatArray,
             *, home: FloatArray | None = None, order: bool = True,
             boxes: list[Box] | None = None, workspace: Workspace | None = None,
             lift: float | FloatArray = LIFT, motion: tuple[FloatArray, FloatArray] | None = None
             ) -> tuple[list[TouchTarget], int]:
    """Touch targets in travel order, with a via-home where the direct transit between
    lift poses is too close to the fixture (the arm, the indicator and its ball:
    :func:`calib.clearance.path_clearance` with ``tip``) or (with ``workspace``, the rig's
    ``limits.workspace_mm``) leaves the workspace box, as a swing between two stations
    can; touches whose transit is blocked even via home are dropped (their count
    returned). ``p.li`` are the lift poses at ``lift`` m (scalar or (N,)) off the faces.

    With ``order`` the travel is planned for time, on the synchronised trapezoid
    (:func:`drivers.base.move_time`) at ``motion`` = (speed (6,) rad/s, accel (6,)
    rad/s^2), the rig's limits (default :data:`PLAN_SPEED`, :data:`PLAN_ACCEL`): a tour
    through the lift poses (nearest neighbour, then 2-opt), then each touch's lift
    height from :data:`LIFTS` where its lift -> stand-off line, its transits and the
    move from home keep clear of the fixture, the one that makes the travel quickest,
    chosen along the tour by dynamic programming over the transit, via-home and lift
    times (``p.li`` at ``lift`` is one of the choices, so nothing is dropped
    that the tour at ``lift`` keeps). Without ``order`` the touches keep their order and
    lifts (a program file's)."""
    boxes = boxes if boxes is not None else fixture_boxes(gauge)
    home = np.zeros(6) if home is None else np.asarray(home, dtype=float)
    n = p.q.shape[0]
    heights = np.broadcast_to(np.asarray(lift, dtype=float), (n,)).copy()
    measured, reads = measure_poses(nominal, p.q, preload)
    if not np.all(reads):
        k = int(np.argmin(reads))
        raise IKError(f"touch {k} (face {face[k]}): no pose reads the preload "
                      f"{float(preload[k]) * 1e3:g} mm (its IK does not converge)")

    clear = transit_check(nominal, boxes, workspace)
    li = p.li
    if order and n:
        speed, accel = motion if motion is not None else (PLAN_SPEED, PLAN_ACCEL)
        seq, li, heights, vias = _plan_travel(nominal, gauge, face, p, heights, home, boxes,
                                              workspace, clear, speed, accel,
                                              transit_check(nominal, boxes, workspace,
                                                            COARSE_STEP))
        dropped = n - len(seq)
    else:
        seq, vias, dropped = [], [], 0
        prev = home
        for k in range(n):
            via: tuple[FloatArray, ...] = ()
            if not clear(prev, li[k])[0]:
                if not (clear(prev, home)[0] and clear(home, li[k])[0]):
                    dropped += 1
                    continue
                via = (home.copy(),)
            seq.append(k)
            vias.append(via)
            prev = li[k]
    out = [TouchTarget(i, str(face[k]), p.q[k], p.so[k], p.end[k], li[k], float(preload[k]),
                       via, q_measure=measured[k], lift=float(heights[k]))
           for i, (k, via) in enumerate(zip(seq, vias, strict=True))]
    return out, dropped


def _plan_travel(nominal: Robot, gauge: Gauge, face: np.ndarray, p: _Poses,
                 lift: FloatArray, home: FloatArray, boxes: list[Box],
                 workspace: Workspace | None,
                 clear: Callable[[FloatArray, FloatArray], np.ndarray],
                 speed: FloatArray, accel: FloatArray,
                 coarse: Callable[[FloatArray, FloatArray], np.ndarray] | None = None
                 ) -> tuple[list[int], FloatArray, FloatArray, list[tuple[FloatArray, ...]]]:
    """:func:`assemble`'s timed travel: the touch order (dropping the touches blocked
    even via home), every touch's lift pose (N, 6) and height (N,) m, and each kept
    touch's via poses. ``clear`` is the transit test the answer passes; ``coarse`` (a
    faster one, default ``clear``) screens the lift-height programme's candidates: it
    may err either way, and every leg the answer uses (and the direct move wherever it
    goes via home) is settled by ``clear`` before the programme answers."""
    coarse = clear if coarse is None else coarse
    n = p.q.shape[0]

    def dur(q0: FloatArray, q1: FloatArray) -> FloatArray:
        return move_time(q0, q1, speed, accel)

    # the tour, on the given lift poses (node 0 is home), timed on the direct moves; a
    # transit is checked for clearance only once a tour uses it (a blocked one then
    # costs its way via home), until the tour's transits are all checked
    nodes = np.vstack([home[None], p.li])
    i, j = np.triu_indices(n + 1, 1)
    t = np.zeros((n + 1, n + 1))
    t[i, j] = dur(nodes[i], nodes[j])
    t += t.T
    from_home = np.concatenate([[False], clear(np.repeat(home[None], n, 0), p.li)])
    known = np.eye(n + 1, dtype=bool)
    direct = np.zeros((n + 1, n + 1), dtype=bool)
    via_ok = from_home[:, None] & from_home[None, :]
    cost = t.copy()
    tour: list[int] | None = None
    for _ in range(50):
        tour = _two_opt(cost, tour)
        u, w = np.array([0, *tour[:-1]]), np.array(tour)
        new = ~known[u, w]
        if not new.any():
            break
        u, w = u[new], w[new]
        ok = np.where(u == 0, from_home[w], clear(nodes[u], nodes[w]))
        direct[u, w] = direct[w, u] = ok
        known[u, w] = known[w, u] = True
        blocked = np.where(via_ok[u, w], t[u, 0] + t[0, w], BLOCKED_S)
        cost[u, w] = cost[w, u] = np.where(ok, t[u, w], blocked)
    assert tour is not None
    # drop what is blocked even via home from the touch kept before it
    seq: list[int] = []
    prev = 0
    for k in tour:
        if not known[prev, k]:
            fine = bool(from_home[k]) if prev == 0 else bool(clear(nodes[prev], nodes[k])[0])
            direct[prev, k] = direct[k, prev] = fine
            known[prev, k] = known[k, prev] = True
        if direct[prev, k] or via_ok[prev, k]:
            seq.append(k - 1)
            prev = k
    # the lift heights: the given one and every lower one in LIFTS, where feasible
    sk = np.array(seq, dtype=int)
    m = sk.size
    if m == 0:          # every touch blocked even via home: all dropped
        return seq, p.li.copy(), lift.copy(), []
    options = sorted({*(h for h in LIFTS), *lift.tolist()})
    hs = np.array(options)
    cand = np.zeros((hs.size, m, 6))
    usable = np.zeros((hs.size, m), dtype=bool)
    given_at = np.zeros((hs.size, m), dtype=bool)
    own = _own_boxes(face[sk], boxes)
    for a, h in enumerate(hs.tolist()):
        given = np.isclose(lift[sk], h, rtol=0.0, atol=1e-12)
        q_li, ok = _lift_poses(nominal, gauge, face[sk], p.q[sk], h)
        q_li[given] = p.li[sk[given]]
        ok = (ok | given) & nominal.within_limits(q_li)
        if workspace is not None:
            ok &= _inside(workspace, nominal, q_li, p.so[sk])
        ok &= _lift_line_clear(nominal, q_li, p.so[sk], boxes, own)
        ok &= (h <= lift[sk] + 1e-12)    # never higher than asked
        ok |= given                      # the given lift stays a choice (the tour's)
        cand[a], usable[a], given_at[a] = q_li, ok, given
    na = hs.size
    flat = cand.reshape(-1, 6)
    home_in = coarse(np.repeat(home[None], na * m, 0), flat).reshape(na, m)
    lift_t = 2 * np.stack([dur(p.so[sk], cand[a]) for a in range(na)])   # down and up
    home_t = dur(home, flat).reshape(na, m)
    a_i, b_i = (g.ravel() for g in np.meshgrid(np.arange(na), np.arange(na), indexing="ij"))
    d_ok = np.ones((m, na, na), dtype=bool)          # d_ok[c]: from touch c-1 into c
    d_t = np.zeros((m, na, na))
    for c in range(1, m):
        q0, q1 = cand[a_i, c - 1], cand[b_i, c]
        d_ok[c] = coarse(q0, q1).reshape(na, na)
        d_t[c] = dur(q0, q1).reshape(na, na)
    # checked with ``clear``: -1 not yet, 0 blocked, 1 clear
    home_fine = np.full((na, m), -1)
    d_fine = np.full((m, na, na), -1)
    # the given lifts' route is the tour's, already checked with ``clear``: it stays
    # open whatever the screen says, so the programme always has an answer
    g = np.argmax(given_at, axis=0)                  # the given lift's option per touch
    for c in range(m):
        k = int(sk[c]) + 1
        home_fine[g[c], c] = int(from_home[k])
        home_in[g[c], c] = bool(from_home[k])
        if c:
            kp = int(sk[c - 1]) + 1
            d_fine[c, g[c - 1], g[c]] = int(direct[kp, k])
            d_ok[c, g[c - 1], g[c]] = bool(direct[kp, k])
    for _ in range(na * m * (na + 1) + 1):
        # a resumed session moves from home straight to the last stored touch's lift
        # pose (Session.resume_route): a lowered lift must keep that move clear too
        ok_lift = usable & (home_in | given_at)
        pick, via_home = _lift_programme(ok_lift, lift_t, home_in, home_t, d_ok, d_t)
        legs: list[tuple[str, int, int, int]] = []    # (kind, c, a, b) still unchecked
        for c in range(m):
            a = int(pick[c])
            b = int(pick[c - 1]) if c else -1
            if (c == 0 or via_home[c] or not given_at[a, c]) and home_fine[a, c] < 0:
                legs.append(("home", c, a, a))
            if c and via_home[c] and home_fine[b, c - 1] < 0:
                legs.append(("home", c - 1, b, b))
            # the direct move: the answer's, or (via home) the one the loader would take
            # if the fine test passed it
            if c and d_fine[c, b, a] < 0:
                legs.append(("direct", c, b, a))
        if not legs:
            break
        q0 = np.array([home if k == "home" else cand[a, c - 1] for k, c, a, _ in legs])
        q1 = np.array([cand[a, c] if k == "home" else cand[b, c] for k, c, a, b in legs])
        checked = clear(q0, q1)
        for (kind, c, a, b), f in zip(legs, checked, strict=True):
            if kind == "home":
                home_fine[a, c] = int(f)
                home_in[a, c] = bool(f)
            else:
                d_fine[c, a, b] = int(f)
                d_ok[c, a, b] = bool(f)
    else:  # pragma: no cover - each pass settles at least one leg
        raise AssertionError("the lift-height programme did not settle")
    li = p.li.copy()
    heights = lift.copy()
    li[sk] = cand[pick, np.arange(m)]
    heights[sk] = hs[pick]
    vias: list[tuple[FloatArray, ...]] = [(home.copy(),) if v else () for v in via_home]
    return seq, li, heights, vias


def _lift_programme(usable: np.ndarray, lift_t: FloatArray, home_in: np.ndarray,
                    home_t: FloatArray, d_ok: np.ndarray, d_t: FloatArray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The cheapest lift per touch along the tour (dynamic programming): options (H, M)
    ``usable``, each costing ``lift_t`` (H, M) s; into touch c from option a of touch
    c-1 to option b the direct move ``d_t[c, a, b]`` where ``d_ok[c, a, b]``, else via
    home (``home_t``, where ``home_in`` both ways), else impossible; touch 0 from home.
    Returns the picked option per touch (M,) and which transits go via home (M,)."""
    na, m = usable.shape
    lift = np.where(usable, lift_t, np.inf)
    best = np.where(home_in[:, 0], home_t[:, 0], np.inf) + lift[:, 0]
    back: list[tuple[np.ndarray, np.ndarray]] = []
    cols = np.arange(na)
    for c in range(1, m):
        v_ok = home_in[:, c - 1][:, None] & home_in[:, c][None, :]
        step = np.where(d_ok[c], d_t[c],
                        np.where(v_ok, home_t[:, c - 1][:, None] + home_t[:, c][None, :],
                                 np.inf))
        total = best[:, None] + step
        arg = np.argmin(total, axis=0)
        back.append((arg, ~d_ok[c][arg, cols]))
        best = total[arg, cols] + lift[:, c]
    pick = np.zeros(m, dtype=int)
    via_home = np.zeros(m, dtype=bool)
    pick[-1] = int(np.argmin(best))
    for c in range(m - 1, 0, -1):
        arg, through_home = back[c - 1]
        via_home[c] = bool(through_home[pick[c]])
        pick[c - 1] = int(arg[pick[c]])
    return pick, via_home


def planned_travel_s(touches: list[TouchTarget], speed: FloatArray, accel: FloatArray,
                     home: FloatArray | None = None) -> float:
    """Seconds (planned, :func:`drivers.base.move_time` at ``speed`` (6,) rad/s and
    ``accel`` (6,) rad/s^2) a program's travel takes: from ``home`` (default the zero
    pose) through every touch's via poses to its lift pose, and its lift <-> stand-off
    both ways. The approach, settling and reading are not in it."""
    prev = np.zeros(6) if home is None else np.asarray(home, dtype=float)
    total = 0.0
    for t in touches:
        if t.same_contact:   # the previous touch's contact: no travel, no lift
            continue
        for q in (*t.via, t.q_lift):
            total += float(move_time(prev, q, speed, accel)[0])
            prev = q
        total += 2 * float(move_time(t.q_lift, t.q_standoff, speed, accel)[0])
    return total


def generate_program(nominal: Robot, gauge: Gauge, n_touches: int, seed: int = 0, *,
                     design: str = "aligned", faces: list[str] | None = None,
                     tilt_max_deg: float = 40.0, per_face: int = 150, noise: float = 2e-6,
                     window: tuple[float, float] = PRELOAD_WINDOW,
                     progress: Callable[[str], None] | None = None,
                     workspace: Workspace | None = None,
                     accuracy: AccuracyWorkspace | None = None,
                     design_at: str = "touches", configurations: int = 1,
                     motion: tuple[FloatArray, FloatArray] | None = None,
                     stops: int = 1) -> Program:
    """A program of up to ``n_touches`` feasible touches (see the module docstring).
    Its travel is planned for time at ``motion`` (speed, accel), the rig's limits
    (:func:`assemble`). With ``stops`` k > 1 the design picks ceil(n_touches / k)
    contacts and each is touched k times without a retract (:func:`with_stops`): the
    robot stops at k preloads spread over the window, ascending, each a touch of its
    own (``same_contact``), for a fraction of a full touch's cell time.

    The 'aligned' design minimises the predicted aligned 3-D error after calibration
    over ``accuracy`` (the rig's ``accuracy_workspace:``; default
    :class:`calib.poses.AccuracyWorkspace`) with ``design_at="workspace"``, or at the
    feasible candidate touch poses with ``design_at="touches"`` (the default: on the
    geometric model the workspace design predicts 30 % less workspace error, but the
    twin's physical workspace error did not follow (main job, seeds 1-5, SCKF+LM:
    median 0.209 against 0.200 mm, held-out 0.035 against 0.020 mm) and it puts about
    twice as many touches on the 35 x 9 mm block top, where more of them miss; on the
    two-station gauge ``configs/gauges/two_stations.yaml`` it pays off only with the
    compliance c2, c3 estimated: seeds 1-5 median 0.067 mm against 0.099 at the touch
    poses, while a rigid fit got 0.168 against 0.123 mm).
    ``configurations`` > 1 offers each touch target in up to that many arm configurations
    (:func:`calib.design.candidate_touches`); the default is 1: on the geometric model
    the wrist-flip variants did not lower the twin's physical workspace error (main
    job, seeds 1-5: medians of 0.18 to 0.31 mm over development versions of the
    candidate set, against 0.20 mm), since they vary the gravity sag the model cannot
    represent; with c2, c3 estimated on the two-station gauge they did not either
    (0.068 against 0.067 mm): the wrist flip hardly changes the joint-3 torque
    (docs/design.md §10 "Varying the gravity torques"). ``tilt_max_deg`` above 40
    made it worse (main job, default twin, seeds 1-5: median 0.087 mm at 50 deg, 0.080
    at 55, against 0.067 at 40; 0.31 mm at 55 before the twin's high-tilt touches were
    fixed, docs/design.md §13)."""
    if design not in DESIGNS:
        raise ConfigError(f"program design must be one of {', '.join(DESIGNS)}, got "
                          f"'{design}'")
    if design_at not in DESIGN_AT:
        raise ConfigError(f"program design_at must be one of {', '.join(DESIGN_AT)}, got "
                          f"'{design_at}'")
    if not 1 <= stops <= STOPS_MAX:
        raise ConfigError(f"program stops: expected 1 to {STOPS_MAX} stops per contact, got "
                          f"{stops}")
    say = progress or (lambda _msg: None)
    rng = np.random.default_rng(seed)
    n_contacts = -(-n_touches // stops)
    small = {f.id for f in gauge.faces if f.size is not None and float(np.min(f.size))
             < 4 * FACE_MARGIN} if stops > 1 else set()
    say(f"planning candidates on the nominal model ({per_face} per face)")
    # touch poses where the nominal ball just meets the face (reading 0); the approach
    # line runs from the stand-off through them
    cand = candidate_touches(nominal, gauge, per_face, rng, tilt_max=np.radians(tilt_max_deg),
                             faces=faces, configurations=configurations)
    # planned and checked at the angles the program file will hold, so that loading
    # it again (what the session runs) checks the very same poses
    cand = Candidates(cand.face, file_exact(cand.q), cand.reading)
    boxes = fixture_boxes(gauge)
    # a wide candidate set reaches poses whose stand-off or lift IK does not converge
    # (near a joint limit or the wrist singularity): feasible counts them as rejected
    ok, poses, reasons = feasible(nominal, gauge, cand.face, cand.q, boxes, workspace)
    idx = np.flatnonzero(ok)
    preload = file_exact_mm(rng.uniform(window[0] + 0.0005, window[1] - 0.0005, idx.size))
    # the design sees the touches as they will be measured: at the preload (a touch
    # with no pose that reads it is no candidate either: the loader would refuse it)
    measured, reads = measure_poses(nominal, cand.q[idx], preload)
    reasons[UNREACHED] += int(np.sum(~reads))
    idx, preload, measured = idx[reads], preload[reads], measured[reads]
    say(f"{idx.size} of {len(cand)} candidates feasible")
    pz = poses.subset(idx)
    feas = Candidates(cand.face[idx], measured, preload)
    eval_q = None
    if design == "aligned" and design_at == "workspace":
        eval_q = design_poses(nominal, gauge, accuracy, boxes)
    order = rng.permutation(idx.size)
    # a pick whose transit is blocked even via home is dropped by assemble: then it is
    # no candidate, and the design is made again, so the program has the touches asked
    # for (a program with none blocked is the design's first answer)
    usable = np.ones(idx.size, dtype=bool)
    blocked = 0
    for _ in range(4):
        if design == "random":
            picks = order[usable[order]][:n_contacts]
        else:
            say(f"choosing {n_contacts} {'contacts' if stops > 1 else 'touches'} "
                f"({design}-optimal design)")
            # k stops of one contact count as k touches of independent scatter; a
            # contact on a small face makes one stop (with_stops)
            prob = Problem(nominal, gauge, _empty(), noise=noise / np.sqrt(stops))
            keep = np.flatnonzero(usable)
            weight = np.where(np.isin(feas.face[keep], sorted(small)), 1.0 / stops, 1.0)
            picks = keep[np.array(greedy_design(prob, feas.subset(keep), n_contacts,
                                                criterion=design, eval_q=eval_q,
                                                weight=weight).picks, dtype=int)]
            picks = _with_small_faces(prob, feas, keep, weight, picks, small)
        sub = pz.subset(picks)
        say(f"planning the travel of {len(picks)} touches")
        touches, n_blocked = assemble(nominal, gauge, feas.face[picks], sub, preload[picks],
                                      boxes=boxes, workspace=workspace, motion=motion)
        blocked += n_blocked
        if n_blocked == 0:
            break
        made = {t.q_touch.tobytes() for t in touches}
        usable[[k for k in picks if pz.q[k].tobytes() not in made]] = False
    reasons["transit blocked"] = blocked
    if stops > 1:
        touches = with_stops(nominal, touches, stops, window, rng, single=small)[:n_touches]
    return Program(touches, f"generated ({design}, seed {seed})", reasons, len(cand))


def _with_small_faces(prob: Problem, feas: Candidates, keep: np.ndarray, weight: FloatArray,
                      picks: np.ndarray, small: set[str]) -> np.ndarray:
    """``picks`` (indices into ``feas``) with at least :data:`SMALL_FACE_TOUCHES` on each
    face of ``small`` (the one-stop faces of a program with stops), the further ones
    chosen D-optimally among that face's candidates in ``keep``: the design, which sees
    them as a tenth of a contact, picked one or two a block top, and a block's scale then
    rested on a touch the hold-out or the screening could take (40 contacts of 5 stops,
    seed 1: both block tops one touch each, 0.92 mm over the workspace)."""
    for f in sorted(small):
        need = SMALL_FACE_TOUCHES - int(np.sum(feas.face[picks] == f))
        pool = np.union1d(picks, keep[feas.face[keep] == f])
        if need <= 0 or pool.size == picks.size:
            continue
        w = weight[np.searchsorted(keep, pool)]
        req = [int(i) for i in np.searchsorted(pool, picks)]
        more = greedy_design(prob, feas.subset(pool), min(picks.size + need, pool.size),
                             criterion="D", required=req, weight=w).picks
        picks = np.concatenate([picks, pool[np.array(more[len(req):], dtype=int)]])
    return picks


def with_stops(nominal: Robot, touches: list[TouchTarget], stops: int,
               window: tuple[float, float], rng: np.random.Generator,
               single: set[str] | None = None) -> list[TouchTarget]:
    """Each touch as ``stops`` touches of one contact: the same poses and travel, the
    preloads (m) stratified over ``window`` less 0.5 mm at each end, ascending (each
    stop approached the way the first was, towards the face), the further ones
    ``same_contact``; indices renumbered in order. A touch on a face in ``single`` stays
    one touch: on a small face (a gauge block's 35 x 9 mm top) the robot's millimetres
    of error put some balls on an edge, where every stop reads the same wrong point
    (on the twin, 4 of 8 block-top contacts of one program, 0.035-1.9 mm off)."""
    lo, hi = window[0] + 0.0005, window[1] - 0.0005
    out: list[TouchTarget] = []
    for t in touches:
        if t.face in (single or set()):
            out.append(replace(t, index=len(out)))
            continue
        pre = file_exact_mm(lo + (hi - lo) * (np.arange(stops) + rng.uniform(0, 1, stops))
                            / stops)
        q = np.repeat(t.q_touch[None], stops, axis=0)
        measured, reads = measure_poses(nominal, q, pre)
        for m, j in enumerate(np.flatnonzero(reads)):
            first = m == 0
            out.append(replace(t, index=len(out), preload=float(pre[j]),
                               q_measure=measured[j], via=t.via if first else (),
                               same_contact=not first))
    return out


def design_poses(nominal: Robot, gauge: Gauge, accuracy: AccuracyWorkspace | None,
                 boxes: list[Box] | None = None) -> FloatArray:
    """The accuracy workspace's poses (E, 6) rad on the nominal model (default
    :class:`calib.poses.AccuracyWorkspace`); a ConfigError when the box yields too few."""
    accuracy = accuracy if accuracy is not None else AccuracyWorkspace()
    try:
        return accuracy.poses(nominal, boxes if boxes is not None else fixture_boxes(gauge))
    except ValueError as err:
        raise ConfigError(f"{accuracy.source} ({accuracy.describe()}): {err}") from err


def _empty() -> Samples:
    return Samples(np.array([], dtype=str), np.array([], dtype=str), np.zeros((0, 6)),
                   np.zeros(0))


def reference_candidates(nominal: Robot, gauge: Gauge, seed: int = 0, per_face: int = 60
                         ) -> Candidates:
    """A feasible spread of touches: what the gauge can identify at best."""
    cand = candidate_touches(nominal, gauge, per_face, np.random.default_rng(seed + 7),
                             preload=PRELOAD_WINDOW)
    q, reads = moved(nominal, cand.q, standoff_shift(nominal, cand.q, cand.reading))
    ok, _, _ = feasible(nominal, gauge, cand.face, q)
    return cand.subset(np.flatnonzero(ok & reads))


def program_check(nominal: Robot, gauge: Gauge, program: Program, *, noise: float = 2e-6,
                  reference: Candidates | None = None, seed: int = 1,
                  workspace_q: FloatArray | None = None) -> ProgramCheck:
    """Identifiability and predicted accuracy of a program (with ``workspace_q`` (E, 6)
    rad also over those poses: the accuracy workspace); with ``reference``, what it
    cannot identify that the reference set can.

    Also what the fit will do with it: the session export holds out
    :func:`calib.fit.held_out_count` touches (split by ``seed``, as the export does),
    and a training share the fit would refuse (:func:`calib.fit.require_touches`, the
    fit's own rule), counted after gross-error screening rejected its maximum
    (:func:`calib.fit.screening_budget`), is named in ``missing``, so the program is
    refused before motion."""
    prob = Problem(nominal, gauge, _empty(), noise=noise)
    ref = None
    if reference is not None and len(reference):
        ref = analyse(prob.with_samples(reference.samples()))
    samples = program.samples()
    check = check_program(prob, samples, ref, eval_q=workspace_q)
    n = len(samples)
    contact = program.contacts()
    heads = np.array([contact[t.index] for t in program.touches])
    share = training_share(n, seed, heads, np.array([t.face for t in program.touches]))
    train = samples.subset(share)
    # gross-error screening may then reject up to its budget of the training touches
    # (of their contacts, whole, where a contact has several stops): the fit must still
    # accept what is left (the rank of the full training share bounds the rank of any
    # part of it)
    _, size = np.unique(heads[share], return_counts=True)
    screened = (screening_budget(len(train)) if np.all(size == 1)
                else screening_budget(size.size, contacts=True) * int(size.max(initial=1)))
    try:
        require_touches(len(train) - screened, len(prob.space.free_names),
                        analyse(prob.with_samples(train)).rank if len(train) else 0)
    except ProblemError as err:
        why = (f"the fit would refuse it: the session export holds out {n - len(train)} of "
               f"{n} touches, gross-error screening may reject {screened} of the "
               f"{len(train)} training touches, and {err}")
        check = replace(check, missing=(*check.missing, why))
    return check


# ---------------------------------------------------------------- YAML programs
_Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Touch(BaseModel):
    """One program entry (see the module docstring). The tilt of the tool from the
    face's inward normal is 0 <= tilt_deg < 90 (at 90 the stylus lies in the face's
    plane; what synth's ``--tilt-deg`` takes); every number is finite."""

    model_config = ConfigDict(extra="forbid")
    face: str
    q_deg: list[_Finite] | None = Field(default=None, min_length=6, max_length=6)
    at_mm: tuple[_Finite, _Finite] | None = None
    tilt_deg: float = Field(default=0.0, ge=0.0, lt=90.0, allow_inf_nan=False)
    azimuth_deg: _Finite = 0.0
    spin_deg: _Finite = 0.0
    preload_mm: _Finite | None = None
    lift_mm: float = Field(default=LIFT * 1e3, ge=LIFT_MM_RANGE[0], le=LIFT_MM_RANGE[1],
                           allow_inf_nan=False)
    same_contact: bool = False


class _ProgramFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = "program"
    touches: list[_Touch] = Field(min_length=1)


def load_program(path: str | Path, nominal: Robot, gauge: Gauge,
                 window: tuple[float, float] = PRELOAD_WINDOW, text: str | None = None,
                 workspace: Workspace | None = None, what: str = "program") -> Program:
    """A program YAML (``touches: [{face, q_deg: [6], preload_mm}]``; ``q_deg`` is the
    pose where the nominal ball just meets the face) checked like a generated one; the
    first unreachable entry is a one-line ConfigError. With ``text`` the YAML is that
    text and ``path`` only names it in messages (e.g. a session file's stored program:
    then ``what`` = "stored program" says so). An entry with ``same_contact: true`` is a
    further stop of the entry before: the same face, pose and lift_mm, a higher preload.
    """
    path = Path(path)
    text = read_text(path, what) if text is None else text
    if all(not ln.strip() or ln.lstrip().startswith(("#", "---", "..."))
           for ln in text.splitlines()):
        raise ConfigError(f"{path}: the {what} is empty (expected touches: a list of "
                          "{face, q_deg} or {face, at_mm, tilt_deg, ...})")
    raw = load_yaml_mapping(path, what, text=text)
    data: _ProgramFile = validate(_ProgramFile, raw, path)
    face = np.array([t.face for t in data.touches])
    for k, f in enumerate(face):
        if str(f) not in gauge.ids:
            raise ConfigError(f"{raw.where(('touches', k, 'face'))}: touches[{k}]: "
                              f"{unknown_face(str(f), gauge)}")
    poses_of: list[FloatArray] = []
    for k, t in enumerate(data.touches):
        # a further stop of a contact given as a target reuses its solution (the IK of
        # another entry starts from other seeds)
        same = k and t.same_contact and _pose_fields(t) == _pose_fields(data.touches[k - 1])
        poses_of.append(poses_of[-1] if same else _touch_pose(nominal, gauge, t, k, path))
    q = np.array(poses_of)
    lim = nominal.within_limits(q)
    if not np.all(lim):
        k = int(np.argmin(lim))
        lo, hi = np.degrees(nominal.joint_limits).T
        deg = np.degrees(q[k])
        j = int(np.argmax((deg < lo) | (deg > hi)))
        raise ConfigError(f"{path}: touches[{k}] (face {face[k]}): q{j + 1} {deg[j]:.4g} deg "
                          f"is outside the joint limits [{lo[j]:g}, {hi[j]:g}] deg (the robot "
                          "file's, narrowed to the rig's limits.joint_limits_deg)")
    # planned at the values the file's units keep exactly (a file this tool wrote holds
    # them already), so that saving the program again and loading that plans the same
    # poses
    q = file_exact(q)
    # a touch pose puts the nominal stylus ball on the nominal face, inside its edges
    ball = stylus(nominal.kin_vector(), q, np.zeros(q.shape[0]))
    for k, f in enumerate(face):
        fc = gauge.faces[gauge.index(str(f))]
        off = float(fc.normal @ (ball[k] - fc.point)) - nominal.tool.ball_radius
        d = ball[k] - fc.point
        half = fc.size / 2 if fc.size is not None else np.array([np.inf, np.inf])
        inside = abs(float(d @ fc.u)) <= half[0] and abs(float(d @ fc.v)) <= half[1]
        if abs(off) > 0.002 or not inside:
            raise ConfigError(f"{path}: touches[{k}]: not a touch of face {f}: the nominal "
                              f"stylus is {off * 1e3:.1f} mm from its plane"
                              + ("" if inside else " and outside its edges")
                              + " (expected on the face, within 2 mm)")
    lift = file_exact_mm(np.array([t.lift_mm / 1e3 for t in data.touches]))
    for k, t in enumerate(data.touches):
        if t.same_contact and not (k and face[k] == face[k - 1]
                                   and np.array_equal(q[k], q[k - 1])
                                   and lift[k] == lift[k - 1]):
            raise ConfigError(f"{raw.where(('touches', k, 'same_contact'))}: touches[{k}] "
                              f"(face {face[k]}): same_contact: true needs the touch before it"
                              " on the same face with the same pose (q_deg or at_mm, tilt, "
                              "azimuth, spin) and lift_mm: it is a further stop of that "
                              "touch's contact, at its own preload_mm")
    ok, poses, _ = feasible(nominal, gauge, face, q, workspace=workspace, lift=lift)
    if not np.all(ok):
        k = int(np.argmin(ok))
        # the reason of touch k itself (the counts name the first reason of any touch)
        _, _, mine = feasible(nominal, gauge, face[k:k + 1], q[k:k + 1], workspace=workspace,
                              lift=lift[k:k + 1])
        why = next(r for r, n in mine.items() if n)
        if why == UNREACHED:
            why = (f"its {poses.unreached(k)} pose has no IK solution on the nominal model"
                   " (out of reach, or across the wrist singularity)")
        if "lift_mm" in data.touches[k].model_fields_set:   # the lift the file asks for
            why += f" (at its lift_mm {data.touches[k].lift_mm:g})"
        raise ConfigError(f"{path}: touches[{k}] (face {face[k]}): unreachable: {why}")
    mid = 0.5 * (window[0] + window[1])
    preload = np.array([mid if t.preload_mm is None else t.preload_mm / 1e3
                        for t in data.touches])
    bad = (preload < window[0]) | (preload > window[1])
    if np.any(bad):
        k = int(np.argmax(bad))
        given = data.touches[k].preload_mm
        raise ConfigError(f"{path}: touches[{k}] (face {face[k]}): preload_mm {given!r} is "
                          f"outside the window {window[0] * 1e3:g}-{window[1] * 1e3:g} mm")
    preload = file_exact_mm(preload)
    for k, t in enumerate(data.touches):
        # k >= 1: a first entry with same_contact was refused above
        if t.same_contact and not preload[k] > preload[k - 1]:
            key = "preload_mm" if t.preload_mm is not None else "same_contact"
            raise ConfigError(
                f"{raw.where(('touches', k, key))}: touches[{k}] (face {face[k]}): "
                f"same_contact with preload_mm {preload[k] * 1e3:g}: a further stop needs "
                f"a preload above the stop before's, {preload[k - 1] * 1e3:g} mm (the "
                "session moves on from it towards the face, as the first stop was "
                "approached; at the same preload it would re-read the same pose)")
    _, reads = measure_poses(nominal, q, preload)
    if not np.all(reads):
        k = int(np.argmin(reads))
        raise ConfigError(f"{path}: touches[{k}] (face {face[k]}): unreachable: no pose "
                          f"reads its preload_mm {preload[k] * 1e3:g} (the IK along the tool "
                          "axis does not converge)")
    touches, blocked = assemble(nominal, gauge, face, poses, preload, order=False,
                                workspace=workspace, lift=lift)
    if blocked:
        # the first touch assemble dropped (the kept ones keep the file's order)
        k = next((i for i, t in enumerate(touches) if not np.array_equal(t.q_touch, q[i])),
                 len(touches))
        at = (f"touches[{k - 1}]'s lift pose" if k else "home")
        raise ConfigError(f"{raw.where(('touches', k))}: touches[{k}] (face {face[k]}): "
                          f"lift_mm {lift[k] * 1e3:g}: the transit from {at} to its lift "
                          "pose passes the fixture, even via home (a higher lift_mm here"
                          + (" or at the touch before" if k else "") + f" may clear it; "
                          f"{blocked} of the {len(face)} touches are blocked)")
    touches = [replace(t, same_contact=data.touches[k].same_contact)
               for k, t in enumerate(touches)]
    return Program(touches, f"file {path}", {}, len(touches), name=data.name)


def _pose_fields(t: _Touch) -> tuple[Any, ...]:
    """What an entry's pose is made of (face, joints or target)."""
    return (t.face, t.q_deg, t.at_mm, t.tilt_deg, t.azimuth_deg, t.spin_deg)


def _touch_pose(nominal: Robot, gauge: Gauge, t: _Touch, k: int, path: Path) -> FloatArray:
    """Joint angles (6,) rad of one program entry: given, or by IK on the nominal model
    from a touch target (``at_mm`` on the face, tilt, azimuth, spin)."""
    if (t.q_deg is None) == (t.at_mm is None):
        raise ConfigError(f"{path}: touches[{k}]: give either q_deg (a joint configuration)"
                          " or at_mm (a touch target [u, v] on the face, with tilt_deg, "
                          "azimuth_deg, spin_deg)")
    if t.q_deg is not None:
        return np.radians(np.asarray(t.q_deg, dtype=float))
    face = gauge.faces[gauge.index(t.face)]
    u, v = np.asarray(t.at_mm) / 1e3
    # a target absurdly far (at_mm 1e300) overflows inside the IK: it is unreachable,
    # which the error says; numpy's warnings would only add lines to it
    with np.errstate(all="ignore"):
        target = touch_targets(nominal, face, np.array([u]), np.array([v]),
                               np.radians([t.tilt_deg]), np.radians([t.azimuth_deg]),
                               np.radians([t.spin_deg]), np.zeros(1))
        q, ok = solve_touch_ik(nominal, target,
                               ik_seeds(nominal, np.random.default_rng(k), (12, 1)))
    if not ok[0]:
        raise ConfigError(f"{path}: touches[{k}] (face {t.face}): no joint configuration "
                          "within the limits "
                          f"reaches u, v = {u * 1e3:g}, {v * 1e3:g} mm (at_mm) "
                          "with tilt "
                          f"{t.tilt_deg:g} deg, azimuth {t.azimuth_deg:g} deg, spin "
                          f"{t.spin_deg:g} deg")
    return np.asarray(q[0])


def program_entry(t: TouchTarget, q: FloatArray | None = None) -> dict[str, Any]:
    """One touch as a program file's entry (degrees, mm): its touch pose, or ``q`` (6,)
    rad in its place (a compensated program's)."""
    return {"face": t.face,
            "q_deg": [float(v) for v in np.degrees(t.q_touch if q is None else q)],
            "preload_mm": float(t.preload * 1e3), "lift_mm": float(t.lift * 1e3),
            **({"same_contact": True} if t.same_contact else {})}


def program_yaml(program: Program) -> str:
    """A program as YAML text (degrees, mm), loadable by :func:`load_program`. The
    joint angles and preloads are written in full (repr) precision and were planned at
    values those convert back to exactly (:func:`file_exact`), so a loaded program
    plans the very same poses, to the bit."""
    doc: dict[str, Any] = {"name": program.source,
                           "touches": [program_entry(t) for t in program.touches]}
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=200)


def save_program(program: Program, path: str | Path) -> Path:
    """Write :func:`program_yaml` to ``path``, atomically (the previous file stays whole
    if it fails: :func:`calib.report.write_text`)."""
    path = Path(path)
    write_text(path, program_yaml(program))
    return path
