"""The gauge fixture: faces (planes) and the constraints between them; YAML loading.

File schema (``configs/gauges/<name>.yaml``, mm and degrees)::

    name: plate_block_angles
    faces:
      - {id: plate, normal: [0, 0, 1], point_mm: [1400, 0, 500], size_mm: [600, 400],
         u_axis: [1, 0, 0], known: false}
      ...
    constraints:
      - {type: parallel, faces: [plate, block_top], separation_mm: 100}
      - {type: perpendicular, faces: [plate, angle_a]}
    prior: {offset_mm: 5, tilt_deg: 0.5}     # nominal placement uncertainty (1 sigma)

``normal`` points out of the material, in the robot base frame; it is normalised on
load. ``size_mm`` is the usable extent of the face along ``u_axis`` and ``n x u_axis``
(``u_axis`` defaults to the base x axis projected on the face, or y if x is normal).
``parallel``: face b is parallel to face a and lies ``separation_mm`` from it along a's
normal (b's own normal may point either way). ``perpendicular``: the two normals are
at 90 deg.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, field_validator

from calib.errors import ConfigError
from calib.io import load_yaml_mapping, validate, within
from calib.kinematics import FloatArray

#: Nominal positions of a parallel pair may disagree with its separation by this much
#: before the file is refused as inconsistent (likely a sign or unit slip).
PAIR_TOLERANCE_M = 0.002


CELL_MAX_MM = 100_000.0
"""Every position and length of a gauge file lies within 100 m of the robot base (no
cell is larger), so ``point_mm: [1.4e6, ...]`` (metres typed as micrometres) or a
``1e300`` is refused at load, naming file, line and key, not overflowed in the fit."""

CellMm = Annotated[float, within(-CELL_MAX_MM, CELL_MAX_MM, "mm",
                                 "a gauge lies within 100 m of the robot base")]
SizeMm = Annotated[float, within(0.0, CELL_MAX_MM, "mm",
                                 "a face's usable extent is positive, within 100 m",
                                 open_lo=True)]


class _Face(BaseModel):
    model_config = ConfigDict(extra="forbid")
    id: str
    normal: tuple[float, float, float]
    point_mm: tuple[CellMm, CellMm, CellMm]
    size_mm: tuple[SizeMm, SizeMm] | None = None
    u_axis: tuple[float, float, float] | None = None
    known: bool = False


class _Constraint(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: Literal["parallel", "perpendicular"]
    faces: tuple[str, str]
    separation_mm: CellMm | None = None


class _Prior(BaseModel):
    model_config = ConfigDict(extra="forbid")
    offset_mm: Annotated[float, within(0.0, CELL_MAX_MM, "mm", "a placement uncertainty "
                                       "is positive, within 100 m", open_lo=True)] = 5.0
    tilt_deg: Annotated[float, within(0.0, 180.0, "deg", "a tilt uncertainty is positive, "
                                      "within half a turn", open_lo=True)] = 0.5


class _GaugeFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    faces: list[_Face]
    constraints: list[_Constraint] = []
    prior: _Prior = _Prior()

    @field_validator("faces")
    @classmethod
    def _nonempty(cls, v: list[_Face]) -> list[_Face]:
        if not v:
            raise ValueError("expected at least one face")
        return v


@dataclass(frozen=True)
class Face:
    """One nominal gauge face (SI): the plane n . (x - point) = 0.

    Attributes:
        id: face name used in sample files.
        normal: (3,) unit normal, out of the material, base frame.
        point: (3,) m, a point on the face (its centre where size is given).
        u: (3,) unit in-plane axis; v = normal x u.
        size: (2,) m usable extent along u and v, or None.
        known: True if its pose is known (not co-estimated).
    """

    id: str
    normal: FloatArray
    point: FloatArray
    u: FloatArray
    size: FloatArray | None
    known: bool

    @property
    def v(self) -> FloatArray:
        """Second in-plane axis, normal x u."""
        return np.cross(self.normal, self.u)


@dataclass(frozen=True)
class Parallel:
    """Face ``b`` is parallel to face ``a`` at ``separation`` (m) along a's normal."""

    a: str
    b: str
    separation: float


@dataclass(frozen=True)
class Perpendicular:
    """The normals of faces ``a`` and ``b`` are perpendicular."""

    a: str
    b: str


@dataclass(frozen=True)
class Gauge:
    """A gauge fixture: faces, constraints and the placement prior (SI)."""

    name: str
    faces: tuple[Face, ...]
    parallel: tuple[Parallel, ...]
    perpendicular: tuple[Perpendicular, ...]
    prior_offset: float
    prior_tilt: float

    def index(self, face_id: str) -> int:
        """Position of a face by id (KeyError if unknown)."""
        for i, f in enumerate(self.faces):
            if f.id == face_id:
                return i
        raise KeyError(face_id)

    @property
    def ids(self) -> tuple[str, ...]:
        """Face ids in file order."""
        return tuple(f.id for f in self.faces)


def unknown_face(fid: str, gauge: Gauge) -> str:
    """The message for a face id the gauge does not have. The id is shown escaped
    (``'pl\\x00ate'``, ``'\\ufeffplate'``) so invisible characters are seen, with a hint
    when only they or the case differ (face ids are case-sensitive)."""
    visible = "".join(ch for ch in fid if ch.isprintable())
    hints = []
    if visible != fid:
        hints.append("it holds invisible characters")
    same = [g for g in gauge.ids if g.lower() == visible.lower()]
    if same:
        hints.append(f"did you mean '{same[0]}'?"
                     + (" face ids are case-sensitive" if visible != same[0] else ""))
    hint = "".join(f"{h}; " for h in hints)
    return f"unknown face {fid!r} ({hint}gauge {gauge.name} has: {', '.join(gauge.ids)})"


def default_u_axis(normal: FloatArray) -> FloatArray:
    """Base x projected onto the plane (or y if x is nearly normal), unit."""
    for axis in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        u = axis - normal * float(normal @ axis)
        if np.linalg.norm(u) > 0.1:
            return u / np.linalg.norm(u)
    raise AssertionError("unreachable: x and y cannot both be parallel to a unit normal")


def load_gauge(path: str | Path) -> Gauge:
    """Load ``configs/gauges/<name>.yaml`` (mm, deg) into a :class:`Gauge` (SI)."""
    data = load_yaml_mapping(path, "gauge")
    if "faces" not in data:
        what = "a robot file (it has 'joints')" if "joints" in data else "not a gauge file"
        raise ConfigError(f"{path}: {what}: expected keys name, faces, constraints")
    g: _GaugeFile = validate(_GaugeFile, data, path)
    faces = []
    seen: set[str] = set()
    for i, f in enumerate(g.faces):
        where = f"{data.where(('faces', i))}: faces[{i}] ({f.id})"
        if f.id in seen:
            raise ConfigError(f"{where}: duplicate face id")
        seen.add(f.id)
        n = np.array(f.normal, dtype=float)
        if not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
            raise ConfigError(f"{where}: normal must be a non-zero vector, got {list(f.normal)}")
        n = n / np.linalg.norm(n)
        if f.u_axis is not None:
            u = np.array(f.u_axis, dtype=float)
            if np.linalg.norm(u) < 1e-9:
                raise ConfigError(f"{where}: u_axis must be a non-zero vector, got "
                                  f"{list(f.u_axis)}")
            u = u - n * float(n @ u)
            if np.linalg.norm(u) < 1e-6 * np.linalg.norm(f.u_axis):
                raise ConfigError(f"{where}: u_axis {list(f.u_axis)} is parallel to the "
                                  f"normal {list(f.normal)}: it must lie in the face")
            u = u / np.linalg.norm(u)
        else:
            u = default_u_axis(n)
        size = None if f.size_mm is None else np.array(f.size_mm, dtype=float) / 1000.0
        faces.append(Face(f.id, n, np.array(f.point_mm, dtype=float) / 1000.0, u, size, f.known))
    by_id = {f.id: f for f in faces}
    parallel, perpendicular = [], []
    tied: set[str] = set()
    for i, c in enumerate(g.constraints):
        where = f"{data.where(('constraints', i))}: constraints[{i}]"
        for fid in c.faces:
            if fid not in by_id:
                raise ConfigError(
                    f"{where}: unknown face '{fid}' (faces are: {', '.join(by_id)})"
                )
        a, b = by_id[c.faces[0]], by_id[c.faces[1]]
        if a.id == b.id:
            raise ConfigError(f"{where}: a face cannot be constrained to itself")
        if c.type == "parallel":
            if c.separation_mm is None:
                raise ConfigError(f"{where}: parallel constraint needs separation_mm")
            if abs(abs(float(a.normal @ b.normal)) - 1.0) > 1e-6:
                raise ConfigError(f"{where}: faces {a.id} and {b.id} are not parallel nominally")
            sep = c.separation_mm / 1000.0
            nominal = float(a.normal @ (b.point - a.point))
            if abs(nominal - sep) > PAIR_TOLERANCE_M:
                raise ConfigError(
                    f"{where}: {b.id} lies {nominal * 1000:.3f} mm from {a.id} along {a.id}'s "
                    f"normal, but separation_mm is {c.separation_mm} (sign or unit slip?)"
                )
            if b.id in tied:
                raise ConfigError(f"{where}: face {b.id} is already tied by a parallel constraint")
            if a.id in tied:
                raise ConfigError(
                    f"{where}: face {a.id} is itself tied; tie {b.id} to the root face instead"
                )
            tied.add(b.id)
            parallel.append(Parallel(a.id, b.id, sep))
        else:
            if c.separation_mm is not None:
                raise ConfigError(f"{where}: separation_mm only applies to parallel constraints")
            if abs(float(a.normal @ b.normal)) > 1e-6:
                raise ConfigError(
                    f"{where}: faces {a.id} and {b.id} are not perpendicular nominally"
                )
            perpendicular.append(Perpendicular(a.id, b.id))
    for p in parallel:
        if p.a in tied:
            raise ConfigError(f"{path}: face {p.a} is tied and also the root of {p.b}")
    return Gauge(
        name=g.name,
        faces=tuple(faces),
        parallel=tuple(parallel),
        perpendicular=tuple(perpendicular),
        prior_offset=g.prior.offset_mm / 1000.0,
        prior_tilt=np.radians(g.prior.tilt_deg),
    )
