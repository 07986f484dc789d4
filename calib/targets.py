"""Touch targets: the flange poses that put the stylus ball on a gauge face.

A touch target is a point on a face (``su``, ``sv`` m along the face's u and v axes from
its point), a tool tilt from the face's inward normal (``tilt`` rad, 0 <= tilt < 90 deg)
towards an azimuth (rad from u), a wrist spin (rad), and the planned plunger
compression (``reading`` m). :func:`touch_targets` turns targets into flange frames on a
model (no IK); :func:`draw_touch_targets` draws random targets over a face with the IK
seed sets for them (:func:`ik_seeds`); :func:`calib.ik.solve_touch_ik` turns either into
joint angles. The program planner (``rig.program``) and the candidate set of an optimal
design (:func:`calib.design.candidate_touches`) plan with them; the synthetic data
generator (:mod:`calib.synthetic`) too.

Units: m and rad; frames (M, 4, 4) in the base frame.
"""

from __future__ import annotations

import numpy as np

from calib.errors import DialcalError
from calib.gauge import Face, Gauge
from calib.kinematics import FloatArray
from calib.robot import PRELOAD_WINDOW, Robot

#: the square (m) touch points are drawn over on a face whose size the gauge leaves open
DEFAULT_FACE_SIZE = 0.1


class TargetError(DialcalError, ValueError):
    """A touch target that cannot be planned: an unknown face, a tilt outside
    [0, 90) deg, a preload window or patch that is not one, or fewer reachable touches
    than asked for."""


def _tool_frames(normal: FloatArray, u: FloatArray, v: FloatArray, tilt: FloatArray,
                 azimuth: FloatArray, spin: FloatArray) -> FloatArray:
    """Flange rotations (N, 3, 3) whose z axis points into the face, tilted from -normal."""
    lateral = np.cos(azimuth)[:, None] * u + np.sin(azimuth)[:, None] * v
    z = -(np.cos(tilt)[:, None] * normal + np.sin(tilt)[:, None] * lateral)
    ref = np.where(np.abs(z[:, 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    x = np.cross(ref, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    c, s = np.cos(spin)[:, None], np.sin(spin)[:, None]
    x, y = c * x + s * y, -s * x + c * y
    return np.stack([x, y, z], axis=2)


def touch_targets(nominal: Robot, face: Face, su: FloatArray, sv: FloatArray,
                  tilt: FloatArray, azimuth: FloatArray, spin: FloatArray,
                  reading: FloatArray) -> FloatArray:
    """Flange poses (M, 4, 4) that put the nominal ball on ``face`` at (su, sv) m from
    its point along u and v, the tool axis tilted ``tilt`` rad from the inward normal
    towards ``azimuth`` (rad from u), the wrist spun by ``spin`` rad, with the plunger
    pushed in by ``reading`` m. All six inputs are (M,).

    Raises:
        TargetError: a tilt outside [0, 90) deg (at 90 the stylus lies in the face's
            plane and never meets it), or inputs of different lengths.
    """
    args = [np.asarray(a, dtype=float) for a in (su, sv, tilt, azimuth, spin, reading)]
    m = args[0].shape[0] if args[0].ndim == 1 else -1
    if any(a.shape != (m,) for a in args):
        raise TargetError("touch targets: su, sv, tilt, azimuth, spin and reading must "
                          f"be 1-D of one length, got shapes {[a.shape for a in args]}")
    su, sv, tilt, azimuth, spin, reading = args
    bad = ~((tilt >= 0) & (tilt < np.pi / 2))
    if np.any(bad):
        k = int(np.argmax(bad))
        raise TargetError(f"touch target {k} on face {face.id}: expected a tilt in "
                          f"[0, 90) deg, got {np.degrees(tilt[k]):g} deg")
    surface = face.point + su[:, None] * face.u + sv[:, None] * face.v
    rot = _tool_frames(face.normal, face.u, face.v, tilt, azimuth, spin)
    ball = surface + nominal.tool.ball_radius * face.normal
    t_tool = np.stack([np.full(m, nominal.tool.offset_x), np.full(m, nominal.tool.offset_y),
                       nominal.tool.length - reading], axis=1)
    target = np.tile(np.eye(4), (m, 1, 1))
    target[:, :3, :3] = rot
    target[:, :3, 3] = ball - np.einsum("nij,nj->ni", rot, t_tool)
    return target


def ik_seeds(nominal: Robot, rng: np.random.Generator, shape: tuple[int, ...]) -> FloatArray:
    """IK seeds (*shape, 6) rad, uniform within the joint limits clipped to +-pi."""
    lo, hi = nominal.joint_limits[:, 0], nominal.joint_limits[:, 1]
    return rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi), (*shape, 6))


def draw_touch_targets(nominal: Robot, gauge: Gauge, face_id: str, m: int,
                       rng: np.random.Generator, tilt_max: float = float(np.radians(40)),
                       preload: tuple[float, float] = PRELOAD_WINDOW,
                       patch: tuple[float, float] | None = None, n_seeds: int = 6,
                       margin: float = 0.0) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``m`` random touch targets on one face, before IK: flange frames (m, 4, 4),
    planned readings (m,) m and IK seed sets (n_seeds, m, 6) rad.

    Touch points are uniform over the face (or a centred ``patch`` of it, m; a face of
    unknown size counts as :data:`DEFAULT_FACE_SIZE` square), ``margin`` m inside its
    edges (robot errors move them); the tool tilt is uniform in solid angle up to
    ``tilt_max`` rad, with random azimuth and spin; the planned reading is uniform in
    the ``preload`` window (m). Drawn from ``rng`` in a fixed order, so a batch over
    faces draws the same as one face at a time.

    Raises:
        TargetError: an unknown face, ``tilt_max`` outside [0, 90) deg, a preload window
            with its ends reversed or below 0, a negative patch, margin or count.
    """
    if face_id not in gauge.ids:
        raise TargetError(f"touch targets: no face {face_id!r} in gauge {gauge.name} "
                          f"(faces: {', '.join(gauge.ids)})")
    if not 0 <= tilt_max < np.pi / 2:
        raise TargetError(f"touch targets on face {face_id}: expected tilt_max in [0, 90) "
                          f"deg, got {np.degrees(tilt_max):g} deg")
    if not 0 <= preload[0] <= preload[1]:
        raise TargetError(f"touch targets on face {face_id}: expected a preload window "
                          f"0 <= low <= high, got {preload[0] * 1e3:g}-{preload[1] * 1e3:g} mm")
    if m < 0 or n_seeds < 1 or margin < 0 or (patch is not None and min(patch) < 0):
        raise TargetError(f"touch targets on face {face_id}: expected m >= 0, n_seeds >= 1,"
                          f" margin >= 0 and patch >= 0, got m={m}, n_seeds={n_seeds}, "
                          f"margin={margin:g} m, patch={patch} m")
    face = gauge.faces[gauge.index(face_id)]
    size = face.size if face.size is not None else np.full(2, DEFAULT_FACE_SIZE)
    if patch is not None:
        size = np.minimum(size, np.asarray(patch))
    size = np.maximum(size - 2 * margin, 0.0)
    su = rng.uniform(-0.5, 0.5, m) * size[0]
    sv = rng.uniform(-0.5, 0.5, m) * size[1]
    cos_t = rng.uniform(np.cos(tilt_max), 1.0, m)
    azimuth = rng.uniform(-np.pi, np.pi, m)
    spin = rng.uniform(-np.pi, np.pi, m)
    reading = rng.uniform(preload[0], preload[1], m)
    target = touch_targets(nominal, face, su, sv, np.arccos(cos_t), azimuth, spin, reading)
    return target, reading, ik_seeds(nominal, rng, (n_seeds, m))


__all__ = ["DEFAULT_FACE_SIZE", "TargetError", "draw_touch_targets", "ik_seeds",
           "touch_targets"]
