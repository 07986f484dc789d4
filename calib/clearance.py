"""Simple collision geometry of the arm and the fixture, for planning on a model.

The arm is a chain of capsules between consecutive D-H frame origins (the middle 70 %
of each link, radius :data:`LINK_RADIUS_M`), plus the indicator body as a capsule from
the flange down the tool axis to :data:`TOOL_TIP_CLEARANCE_M` above the ball. Each gauge
face is a box: the face rectangle, :data:`FACE_THICKNESS_M` deep behind it, or the whole
block when a ``parallel`` pair with a separation describes a block standing on its root
face. The twin builds its MuJoCo geoms from the same functions, so the planner and the
twin agree on shapes; only the twin's are at the TRUE poses.

A transit (``tip=True``) also checks the free plunger and its ball: a capsule from the
indicator body's end to the ball centre, radius the ball's. A touch's own moves leave it
out (the ball is meant to meet the face), but a swing between lift poses must not drive
the ball into a face the body clears: one did, 11 mm into the raised plate's edge, and
the twin made a protective stop (three-station study, seed 17).

All lengths m; a clearance is the distance between surfaces (negative = overlap).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.gauge import Gauge
from calib.kinematics import N_JOINTS, FloatArray, chain
from calib.robot import Robot

#: capsule radius per link (m): the three big links, then the wrist
LINK_RADIUS_M = (0.08, 0.08, 0.08, 0.05, 0.05, 0.05)
#: the part of each link the capsule covers (fraction of the origin-to-origin segment)
LINK_SPAN = (0.15, 0.85)
#: a link shorter than this (origin to origin, m) gets no capsule, in the planner's
#: geometry and in the twin's MuJoCo model (:mod:`sim.mjcf`) alike. The nominal JR680's
#: wrist link (joint 5 to 6) has length 0, but a calibrated or the twin's true model has
#: ~1-2 mm there (the fitted / perturbed a and d): a threshold at rounding level would
#: grow a 50 mm-radius capsule there that the nominal lacks, and a compensated program
#: could fail the clearance check the nominal one passed. Every real link of the
#: shipped robot is >= 200 mm (200.6 mm the shortest), far above 10 mm; a calibration
#: moves a length by millimetres, far below it.
MIN_LINK_LENGTH_M = 0.01
#: the indicator: an 8 mm stem with its guide as one capsule (radius m, with 2 mm
#: margin) from the flange to this far above the ball centre (m) — the free plunger
#: length; at full travel (12.7 mm) the capsule's end is still 17 mm off the ball
TOOL_RADIUS_M = 0.006
TOOL_TIP_CLEARANCE_M = 0.03
FACE_THICKNESS_M = 0.01


@dataclass(frozen=True)
class Box:
    """An oriented box: centre (3,), rotation (3, 3) (columns u, v, n), half extents (3,)."""

    face: str
    centre: FloatArray
    rot: FloatArray
    half: FloatArray


def fixture_boxes(gauge: Gauge, planes: dict[str, tuple[FloatArray, float]] | None = None
                  ) -> list[Box]:
    """One box per face, behind the face plane; ``planes`` (face -> (normal, c) with
    n . p = c) places them at given (e.g. true) planes, else at the nominal ones."""
    boxes = []
    for face in gauge.faces:
        if planes is not None:
            n, c = planes[face.id]
            n = np.asarray(n, dtype=float)
        else:
            n, c = face.normal, float(face.normal @ face.point)
        centre = face.point + (c - float(n @ face.point)) * n
        u = face.u - n * float(n @ face.u)
        u = u / np.linalg.norm(u)
        rot = np.stack([u, np.cross(n, u), n], axis=1)
        half_uv = face.size / 2 if face.size is not None else np.array([0.05, 0.05])
        thick = FACE_THICKNESS_M
        for pair in gauge.parallel:
            a = gauge.faces[gauge.index(pair.a)]
            if pair.b == face.id and float(a.normal @ face.normal) > 0 and pair.separation > 0:
                thick = pair.separation / 2  # a block standing on its root face
        boxes.append(Box(face.id, centre - thick * n, rot,
                         np.array([half_uv[0], half_uv[1], thick])))
    return boxes


def link_segments(robot: Robot, q: FloatArray, *, tip: bool = False
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Capsules at joint angles q (N, 6): starts (N, K, 3), ends (N, K, 3), radii (K,).

    K = the links at least :data:`MIN_LINK_LENGTH_M` long (on the model's own lengths,
    which do not depend on q), then the indicator body, then with ``tip`` the free
    plunger down to the ball centre (radius the ball's)."""
    q = np.atleast_2d(q)
    kin = robot.kin_vector()
    frames = chain(kin, q).frames                       # (N, 7, 4, 4)
    o = frames[:, :, :3, 3]
    lo, hi = LINK_SPAN
    seg = o[:, 1:] - o[:, :-1]
    keep = np.linalg.norm(seg[0], axis=1) >= MIN_LINK_LENGTH_M
    starts = (o[:, :-1] + lo * seg)[:, keep]
    ends = (o[:, :-1] + hi * seg)[:, keep]
    radii = np.asarray(LINK_RADIUS_M)[:N_JOINTS][keep]
    r6 = frames[:, -1, :3, :3]
    tool_a = frames[:, -1, :3, 3] + r6 @ np.array([robot.tool.offset_x, robot.tool.offset_y, 0.0])
    tool_b = tool_a + (robot.tool.length - TOOL_TIP_CLEARANCE_M) * r6[:, :, 2]
    starts = np.concatenate([starts, tool_a[:, None]], axis=1)
    ends = np.concatenate([ends, tool_b[:, None]], axis=1)
    radii = np.append(radii, TOOL_RADIUS_M)
    if tip:
        ball = tool_a + robot.tool.length * r6[:, :, 2]
        starts = np.concatenate([starts, tool_b[:, None]], axis=1)
        ends = np.concatenate([ends, ball[:, None]], axis=1)
        radii = np.append(radii, robot.tool.ball_radius)
    return starts, ends, radii


def _box_distance2(p: FloatArray, box: Box) -> FloatArray:
    """Squared distance (...,) m^2 from points (..., 3) to a box (0 inside)."""
    outside = np.abs((p - box.centre) @ box.rot)
    outside -= box.half
    np.maximum(outside, 0.0, out=outside)
    return np.asarray(np.einsum("...i,...i->...", outside, outside))


def clearance_matrix(robot: Robot, q: FloatArray, boxes: list[Box],
                     samples_per_link: int = 9, *, tip: bool = False) -> FloatArray:
    """Surface distances (N, K, B) m of each capsule (links, then the indicator, with
    ``tip`` its plunger and ball: :func:`link_segments`) to each box. Each capsule axis
    is sampled at ``samples_per_link`` points; the error of that against the exact
    segment-box distance is below (segment length / samples)^2 / 8R, about 1 mm for the
    longest link — well inside the clearance a planner asks for."""
    starts, ends, radii = link_segments(robot, q, tip=tip)
    s = np.linspace(0.0, 1.0, samples_per_link)
    pts = starts[:, :, None] + s[None, None, :, None] * (ends - starts)[:, :, None]
    out = np.empty((pts.shape[0], pts.shape[1], len(boxes)))
    for b, box in enumerate(boxes):
        out[:, :, b] = np.sqrt(_box_distance2(pts, box).min(axis=2)) - radii[None, :]
    return out


def clearance(robot: Robot, q: FloatArray, boxes: list[Box], *,
              tool_skip: np.ndarray | None = None, tool_min: float = 0.0,
              tip: bool = False) -> FloatArray:
    """Smallest surface distance (N,) m between the arm (+ indicator, with ``tip`` its
    plunger and ball too) and the boxes.

    ``tool_skip`` (N, B) bool: boxes the indicator may come closer to (the face being
    touched); for those the indicator's distance counts only below ``tool_min``."""
    m = clearance_matrix(robot, q, boxes, tip=tip)
    n_tool = 2 if tip else 1
    links = m[:, :-n_tool, :].min(axis=(1, 2))
    tool = m[:, -n_tool:, :].min(axis=1)
    if tool_skip is not None:
        tool = np.where(tool_skip, np.where(tool < tool_min, -np.inf, np.inf), tool)
    return np.asarray(np.minimum(links, tool.min(axis=1)))


def path_clearance(robot: Robot, q0: FloatArray, q1: FloatArray, boxes: list[Box],
                   step: float = float(np.radians(2.0)), *,
                   tool_skip: np.ndarray | None = None, tool_min: float = 0.0,
                   tip: bool = False) -> FloatArray:
    """Smallest clearance (N,) m along joint-linear moves q0 -> q1 (both (N, 6)), sampled
    at most ``step`` rad apart on the joint that moves furthest (a synchronised move is
    linear in joint space): each move at its own number of samples (both ends and at
    least one between), all moves in one :func:`clearance` call (``tip``: the plunger
    and ball count too, as in a transit)."""
    q0, q1 = np.atleast_2d(q0), np.atleast_2d(q1)
    if q0.shape[0] == 0:
        return np.zeros(0)
    span = np.abs(q1 - q0).max(axis=1)
    k = np.maximum(3, np.ceil(span / step).astype(int) + 1)     # samples per move
    row = np.repeat(np.arange(k.size), k)
    first = np.cumsum(k) - k
    s = (np.arange(row.size) - first[row]) / (k[row] - 1)
    path = q0[row] + s[:, None] * (q1 - q0)[row]
    c = clearance(robot, path, boxes, tool_skip=None if tool_skip is None else tool_skip[row],
                  tool_min=tool_min, tip=tip)
    return np.asarray(np.minimum.reduceat(c, first))
