"""Touch samples: the CSV interchange format of docs/design.md, loaded to SI arrays.

Header: ``sample_id,face,q1_deg,...,q6_deg,reading_mm`` (+ optional ``timestamp_s``,
``split`` = ``train`` / ``test``). One row per touch; UTF-8 with or without a BOM.
Errors name the file, the line and the column; a column in another unit (``q1_rad``,
``reading_um``) or given twice is refused, and so (when loaded against a robot and a
gauge) is a reading outside the indicator's range, a joint outside its limits, or an
unknown face id.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import DataError
from calib.gauge import Gauge, unknown_face
from calib.io import read_text, unit_hint
from calib.kinematics import N_JOINTS, FloatArray
from calib.robot import Robot

Q_COLUMNS = tuple(f"q{i + 1}_deg" for i in range(N_JOINTS))
REQUIRED = ("sample_id", "face", *Q_COLUMNS, "reading_mm")
OPTIONAL = ("timestamp_s", "split", "contact")
SPLITS = ("train", "test")


@dataclass(frozen=True)
class Samples:
    """Touches in SI.

    Attributes:
        sample_id: (N,) str identifiers.
        face: (N,) str face ids.
        q: (N, 6) joint angles, rad.
        reading: (N,) indicator readings, m (positive = plunger pushed in).
        timestamp: (N,) s or None.
        split: (N,) 'train'/'test' or None (then a seeded split is drawn).
        contact: (N,) str or None: the contact each touch is a stop of (the sample_id of
            its first stop), where a session made several stops per contact; the
            gross-error screening rejects a contact whole (:func:`calib.fit.screen_outliers`).
    """

    sample_id: NDArray[np.str_]
    face: NDArray[np.str_]
    q: FloatArray
    reading: FloatArray
    timestamp: FloatArray | None = None
    split: NDArray[np.str_] | None = None
    contact: NDArray[np.str_] | None = None

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def subset(self, mask: NDArray[np.bool_] | NDArray[np.integer]) -> Samples:
        """The rows where ``mask`` is True, or (an index array) those rows in that order."""
        return Samples(
            sample_id=self.sample_id[mask],
            face=self.face[mask],
            q=self.q[mask],
            reading=self.reading[mask],
            timestamp=None if self.timestamp is None else self.timestamp[mask],
            split=None if self.split is None else self.split[mask],
            contact=None if self.contact is None else self.contact[mask],
        )

    def with_split(self, split: NDArray[np.str_]) -> Samples:
        """A copy with a train/test split column."""
        return replace(self, split=np.asarray(split, dtype=str))


HELD_OUT = 35
"""Touches a seeded split holds out when the samples carry no split column (the paper's 35)."""


def held_out(n: int, wanted: int = HELD_OUT) -> tuple[int, str]:
    """How many of ``n`` rows a seeded split holds out, and why, in words.

    ``wanted``, capped at ``n // 4``: at least three quarters of the touches are fitted
    (35 of N needs N >= 140; a 64-touch session holds out 16)."""
    if wanted <= n // 4:
        return wanted, f"{wanted} of {n} held out"
    return n // 4, (f"{n // 4} of {n} held out ({wanted} asked for, capped at N//4 so "
                    "that three quarters of the touches are fitted)")


def seeded_split(n: int, n_test: int = HELD_OUT, seed: int = 0,
                 groups: NDArray[Any] | None = None,
                 strata: NDArray[Any] | None = None) -> NDArray[np.str_]:
    """A reproducible train/test split: ``n_test`` of ``n`` rows held out ('test'),
    capped at n // 4 (see :func:`held_out`, which says so in words).

    ``groups`` (n,): rows of one group (the stops of one contact) go to the same side,
    so that no held-out touch has a twin in the training share: whole groups are held
    out, drawn in a seeded order, until the next would not fit within the count (so a
    group's chance does not depend on its size: taking any that still fits would fill
    the end with one-row groups, and on the twin that held out every touch of both
    gauge-block tops, which are one-stop contacts). With ``strata`` (n,) (the faces,
    one per group) each stratum holds out its share, floor(its rows x n_test / n), so
    that no face loses more than its quarter (a face of 2 contacts keeps both). Groups
    of one row each split exactly as without (strata then unused)."""
    count, _ = held_out(n, n_test)
    rng = np.random.default_rng(seed)
    split = np.full(n, "train", dtype="<U5")
    if groups is not None:
        groups = np.asarray(groups)
        if groups.shape != (n,):
            raise ValueError(f"split groups: expected {n} group ids, got shape "
                             f"{groups.shape}")
    if groups is None or np.unique(groups).size == n:
        split[rng.choice(n, size=count, replace=False)] = "test"
        return split
    ids, first, size = np.unique(groups, return_index=True, return_counts=True)
    order = rng.permutation(ids.size)
    layer = np.zeros(ids.size, dtype=int) if strata is None else np.unique(
        np.asarray(strata)[first], return_inverse=True)[1]
    for s_k in np.unique(layer):
        mine = order[layer[order] == s_k]
        quota = count if strata is None else int(size[mine].sum()) * count // n
        held = 0
        for k in mine:
            if held + size[k] > quota:
                break
            split[groups == ids[k]] = "test"
            held += int(size[k])
    return split


#: A number in a samples cell: plain ASCII decimal, optional sign, point and exponent
#: (what every spreadsheet and ``save_samples`` write). Python's ``float()`` also takes
#: ``0_3`` (= 3), ``1_000``, non-ASCII digits, ``infinity`` and ``nan``: none is a
#: reading or an angle a person meant.
DECIMAL = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")


def _number(text: str, where: str) -> float:
    cell = text.strip(" \t")
    if not cell:
        raise DataError(f"{where}: empty, expected a number")
    if not DECIMAL.fullmatch(cell):
        if cell.lower().lstrip("+-") in ("nan", "inf", "infinity"):
            raise DataError(f"{where}: expected a finite number, got {text!r}")
        raise DataError(f"{where}: expected a plain decimal number (digits, an optional "
                        f"sign, '.' and exponent, as 0.25 or -1.5e-3), got {text!r}")
    value = float(cell)
    if not math.isfinite(value):
        raise DataError(f"{where}: expected a finite number, got {text!r}")
    return value


def _header(reader: Any, path: Path, required: Sequence[str], allowed: Sequence[str] | None
            ) -> list[str]:
    """The checked header of a CSV: every column known (``allowed``; None: any other
    column is ignored), none twice, the ``required`` ones present."""
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise DataError(f"{path}: empty file, expected a header "
                        f"'{','.join(required)}'") from None
    except csv.Error as err:
        raise DataError(f"{path} line 1: not a CSV header ({err})") from None
    for i, h in enumerate(header):
        if not h and allowed is not None:
            raise DataError(f"{path} line 1, field {i + 1}: no column name (a stray or "
                            f"trailing comma?); expected {','.join(allowed)}")
        if allowed is not None and h not in allowed:
            hint = unit_hint(h, allowed)
            raise DataError(f"{path} line 1, column {h!r}: "
                            f"{hint or 'unknown column (expected ' + ','.join(allowed) + ')'}")
        if h in header[:i]:
            raise DataError(f"{path} line 1, column {h!r}: given twice (fields "
                            f"{header.index(h) + 1} and {i + 1}); each column once")
    missing = [c for c in required if c not in header]
    if missing:
        hint = next((unit_hint(h, required) for h in header if unit_hint(h, required)), None)
        raise DataError(f"{path} line 1: missing column(s) {', '.join(missing)} "
                        f"(header must hold {','.join(required)})"
                        + (f"; {hint}" if hint else ""))
    return header


def _unique_ids(ids: list[str], lines: list[int], path: Path) -> None:
    first: dict[str, int] = {}
    for k, sid in enumerate(ids):
        if sid in first:
            raise DataError(f"{path} line {lines[k]}, column sample_id: {sid!r} appears more "
                            f"than once (first on line {lines[first[sid]]})")
        first[sid] = k


def load_samples(path: str | Path, robot: Robot | None = None,
                 gauge: Gauge | None = None) -> Samples:
    """Read a samples CSV (mm, deg; UTF-8 with or without a BOM) into :class:`Samples` (SI).

    With ``robot`` and ``gauge`` every row is also checked against them
    (:func:`check_samples`), so a refusal names the file, line and column.
    """
    path = Path(path)
    reader = csv.reader(io.StringIO(read_text(path, "samples"), newline=""))
    header = _header(reader, path, REQUIRED, (*REQUIRED, *OPTIONAL))
    col = {h: i for i, h in enumerate(header)}
    ids: list[str] = []
    faces: list[str] = []
    qs: list[list[float]] = []
    readings: list[float] = []
    stamps: list[float] = []
    splits: list[str] = []
    contacts: list[str] = []
    lines: list[int] = []
    try:
        for row in reader:
            line_no = reader.line_num
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise DataError(f"{path} line {line_no}: expected {len(header)} fields, "
                                f"got {len(row)}")

            def cell(c: str, line_no: int = line_no, row: list[str] = row) -> float:
                return _number(row[col[c]], f"{path} line {line_no}, column {c}")

            lines.append(line_no)
            ids.append(_sample_id(row, col["sample_id"], path, line_no, "touch"))
            face = row[col["face"]].strip()
            if not face:
                raise DataError(f"{path} line {line_no}, column face: empty")
            faces.append(face)
            qs.append([cell(c) for c in Q_COLUMNS])
            readings.append(cell("reading_mm"))
            if "timestamp_s" in col:
                stamps.append(cell("timestamp_s"))
            if "split" in col:
                sp = row[col["split"]].strip()
                if sp not in SPLITS:
                    raise DataError(f"{path} line {line_no}, column split: expected train or "
                                    f"test, got {sp!r}")
                splits.append(sp)
            if "contact" in col:
                ct = row[col["contact"]].strip()
                if not ct or len(ct.splitlines()) > 1:
                    raise DataError(f"{path} line {line_no}, column contact: expected the "
                                    f"sample_id of the contact's first stop, got {ct!r}")
                contacts.append(ct)
    except csv.Error as err:
        raise DataError(f"{path} line {reader.line_num}: not valid CSV ({err})") from None
    if not ids:
        raise DataError(f"{path}: no sample rows after the header")
    _unique_ids(ids, lines, path)
    samples = Samples(
        sample_id=np.array(ids, dtype=str),
        face=np.array(faces, dtype=str),
        q=np.radians(np.array(qs, dtype=float)),
        reading=np.array(readings, dtype=float) / 1000.0,
        timestamp=np.array(stamps) if stamps else None,
        split=np.array(splits, dtype=str) if splits else None,
        contact=np.array(contacts, dtype=str) if contacts else None,
    )
    check_samples(samples, robot, gauge, where=lambda k, c: f"{path} line {lines[k]}, column {c}")
    return samples


def _outside_limits(q: FloatArray, robot: Robot, at: Callable[[int, str], str]
                    ) -> list[tuple[int, int, str]]:
    """(row, joint, message) of the first angle of each joint outside its limit."""
    lim = np.degrees(robot.joint_limits)
    deg = np.degrees(q)
    out = (deg < lim[:, 0]) | (deg > lim[:, 1])
    bad = []
    for j in range(N_JOINTS):
        rows = np.flatnonzero(out[:, j])
        if rows.size:
            k = int(rows[0])
            bad.append((k, j, f"{at(k, Q_COLUMNS[j])}: {deg[k, j]:.6g} deg is outside "
                              f"the joint limit [{lim[j, 0]:g}, {lim[j, 1]:g}] deg"))
    return bad


@dataclass(frozen=True)
class Poses:
    """Joint configurations with identifiers (a joints or a tracker CSV), SI.

    ``sample_id`` (N,) str, ``q`` (N, 6) rad, ``values`` (N, K) the further numeric
    columns asked for (in the file's units), ``lines`` (N,) the file's line numbers,
    ``optional`` the optional columns asked for that the file has (name -> (N,), the
    file's units)."""

    sample_id: NDArray[np.str_]
    q: FloatArray
    values: FloatArray
    lines: NDArray[np.int_]
    optional: dict[str, FloatArray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.q.shape[0])


POSE_COLUMNS = ("sample_id", *Q_COLUMNS)


@dataclass(frozen=True)
class Table:
    """The numeric columns of a CSV keyed by ``sample_id``: ``sample_id`` (N,) str,
    ``columns`` name -> (N,) float in the file's units (the required ones and the
    optional ones the file has), ``lines`` (N,) the file's line numbers."""

    sample_id: NDArray[np.str_]
    columns: dict[str, FloatArray]
    lines: NDArray[np.int_]

    def __len__(self) -> int:
        return int(self.sample_id.shape[0])

    def stack(self, names: Sequence[str]) -> FloatArray:
        """The columns ``names`` side by side, (N, len(names))."""
        return np.column_stack([self.columns[c] for c in names]) if names else \
            np.zeros((len(self), 0))


def _sample_id(row: list[str], k: int, path: str | Path, n: int, what: str) -> str:
    """The ``sample_id`` cell (column ``k``) of a CSV record that ends on line ``n``:
    a DataError when it is empty or holds a line break (every message names the row by
    it, on one line; the error names the line the record starts on)."""
    sid = row[k].strip()
    if not sid:
        raise DataError(f"{path} line {n}, column sample_id: empty (every {what} needs an "
                        "identifier)")
    if len(sid.splitlines()) > 1:
        start = n - sum(c.count("\n") for c in row)
        raise DataError(f"{path} line {start}, column sample_id: {sid!r} holds a line "
                        "break (every message names the row by it, on one line)")
    return sid


def load_table(path: str | Path, required: Sequence[str], optional: Sequence[str] = (),
               *, strict: bool = True, what: str = "CSV") -> Table:
    """Read a CSV with ``sample_id`` and the numeric ``required`` columns (+ the
    ``optional`` ones it has). With ``strict`` any other column is refused (named, with
    a unit hint for ``q1_rad``-like names); else ignored. Every cell is a plain finite
    decimal and ids are unique: else one DataError naming the file, line and column."""
    path = Path(path)
    reader = csv.reader(io.StringIO(read_text(path, what), newline=""))
    wanted = ("sample_id", *required)
    header = _header(reader, path, wanted, (*wanted, *optional) if strict else None)
    col = {h: i for i, h in enumerate(header)}
    names = (*required, *(c for c in optional if c in col))
    ids: list[str] = []
    rows: list[list[float]] = []
    lines: list[int] = []
    try:
        for row in reader:
            if not row or all(not c.strip() for c in row):
                continue
            n = reader.line_num
            if len(row) != len(header):
                raise DataError(f"{path} line {n}: expected {len(header)} fields, "
                                f"got {len(row)}")
            ids.append(_sample_id(row, col["sample_id"], path, n, "pose"))
            lines.append(n)
            rows.append([_number(row[col[c]], f"{path} line {n}, column {c}")
                         for c in names])
    except csv.Error as err:
        raise DataError(f"{path} line {reader.line_num}: not valid CSV ({err})") from None
    if not ids:
        raise DataError(f"{path}: no rows after the header")
    _unique_ids(ids, lines, path)
    table = np.array(rows, dtype=float).reshape(len(ids), len(names))
    return Table(np.array(ids, dtype=str), {c: table[:, k] for k, c in enumerate(names)},
                 np.array(lines, dtype=int))


def load_poses(path: str | Path, robot: Robot | None = None, values: Sequence[str] = (),
               what: str = "joints", *, optional: Sequence[str] = (),
               strict: bool = False) -> Poses:
    """Read a CSV with ``sample_id,q1_deg..q6_deg`` (+ the ``values`` columns, + the
    ``optional`` ones it has; any other column is ignored, so a samples CSV is a joints
    CSV too, or with ``strict`` refused) into :class:`Poses` (:func:`load_table`'s
    checks). With ``robot`` every angle is inside its joint limit: else one DataError
    naming the file, line and column."""
    path = Path(path)
    t = load_table(path, (*Q_COLUMNS, *values), optional, strict=strict, what=what)
    q = np.radians(t.stack(Q_COLUMNS))
    if robot is not None:
        bad = _outside_limits(q, robot, lambda k, c: f"{path} line {t.lines[k]}, column {c}")
        if bad:
            raise DataError(min(bad)[2])
    return Poses(t.sample_id, q, t.stack(values), t.lines,
                 {c: t.columns[c] for c in optional if c in t.columns})


def check_samples(samples: Samples, robot: Robot | None = None, gauge: Gauge | None = None,
                  where: Callable[[int, str], str] | None = None) -> None:
    """Refuse touches that cannot be: a reading outside the indicator's range
    (``tool.range_mm``), a joint angle outside ``joint_limits_deg``, a face the gauge does
    not have. One DataError for the first bad row (in file order); ``where(k, column)``
    names row k (default: by sample id)."""
    def at(k: int, c: str) -> str:
        return where(k, c) if where is not None else \
            f"sample {samples.sample_id[k]!s}, column {c}"

    n = len(samples)
    bad: list[tuple[int, int, str]] = []   # (row, column order, message)
    if robot is not None:
        bad += [(k, 2 + j, m) for k, j, m in _outside_limits(samples.q, robot, at)]
        lo, hi = robot.tool.range
        rows = np.flatnonzero((samples.reading < lo) | (samples.reading > hi))
        if rows.size:
            k = int(rows[0])
            bad.append((k, 2 + N_JOINTS, (
                f"{at(k, 'reading_mm')}: {samples.reading[k] * 1e3:.6g} mm is outside the "
                f"indicator's range [{lo * 1e3:g}, {hi * 1e3:g}] mm (tool.range_mm of robot "
                f"{robot.name}; readings are mm, plunger pushed in = positive)")))
    if gauge is not None:
        for k in range(n):
            fid = str(samples.face[k])
            if fid not in gauge.ids:
                bad.append((k, 1, f"{at(k, 'face')}: sample {samples.sample_id[k]!s}: "
                                  f"{unknown_face(fid, gauge)}"))
                break
    if bad:
        raise DataError(min(bad)[2])


def save_samples(samples: Samples, path: str | Path) -> None:
    """Write samples to the CSV format (mm, deg), atomically: a failure or a signal
    part-way leaves the previous file whole (:func:`calib.report.replacing`)."""
    from calib.report import replacing  # calib.report imports this module

    header = list(REQUIRED)
    if samples.timestamp is not None:
        header.append("timestamp_s")
    if samples.split is not None:
        header.append("split")
    if samples.contact is not None:
        header.append("contact")
    q_deg = np.degrees(samples.q)
    with replacing(path) as tmp, tmp.open("w", newline="") as handle:
        w = csv.writer(handle)
        w.writerow(header)
        for k in range(len(samples)):
            row = [samples.sample_id[k], samples.face[k]]
            row += [f"{v:.9f}" for v in q_deg[k]]
            row.append(f"{samples.reading[k] * 1000.0:.6f}")
            if samples.timestamp is not None:
                row.append(f"{samples.timestamp[k]:.6f}")
            if samples.split is not None:
                row.append(str(samples.split[k]))
            if samples.contact is not None:
                row.append(str(samples.contact[k]))
            w.writerow(row)
