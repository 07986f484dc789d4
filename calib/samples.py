"""Touch samples: the CSV interchange format of DESIGN.md, loaded to SI arrays.

Header: ``sample_id,face,q1_deg,...,q6_deg,reading_mm`` (+ optional ``timestamp_s``,
``split`` = ``train`` / ``test``). One row per touch. Errors name the file, the line
and the column; a column in another unit (``q1_rad``, ``reading_um``) is refused with
the key that is expected.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calib.errors import DataError
from calib.io import unit_hint
from calib.kinematics import N_JOINTS, FloatArray

Q_COLUMNS = tuple(f"q{i + 1}_deg" for i in range(N_JOINTS))
REQUIRED = ("sample_id", "face", *Q_COLUMNS, "reading_mm")
OPTIONAL = ("timestamp_s", "split")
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
    """

    sample_id: NDArray[np.str_]
    face: NDArray[np.str_]
    q: FloatArray
    reading: FloatArray
    timestamp: FloatArray | None = None
    split: NDArray[np.str_] | None = None

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def subset(self, mask: NDArray[np.bool_]) -> Samples:
        """The rows where ``mask`` is True."""
        return Samples(
            sample_id=self.sample_id[mask],
            face=self.face[mask],
            q=self.q[mask],
            reading=self.reading[mask],
            timestamp=None if self.timestamp is None else self.timestamp[mask],
            split=None if self.split is None else self.split[mask],
        )

    def with_split(self, split: NDArray[np.str_]) -> Samples:
        """A copy with a train/test split column."""
        return replace(self, split=np.asarray(split, dtype=str))


def seeded_split(n: int, n_test: int = 35, seed: int = 0) -> NDArray[np.str_]:
    """A reproducible train/test split: ``n_test`` of ``n`` rows (the paper used 35)."""
    n_test = min(n_test, n // 4) if n < 4 * n_test else n_test
    rng = np.random.default_rng(seed)
    split = np.full(n, "train", dtype="<U5")
    split[rng.choice(n, size=n_test, replace=False)] = "test"
    return split


def _number(text: str, path: Path, line: int, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise DataError(
            f"{path}:{line}: column '{column}': expected a number, got {text!r}"
        ) from None
    if not math.isfinite(value):
        raise DataError(f"{path}:{line}: column '{column}': expected a finite number, got {text!r}")
    return value


def load_samples(path: str | Path) -> Samples:
    """Read a samples CSV (mm, deg) into :class:`Samples` (SI)."""
    path = Path(path)
    try:
        handle = path.open(newline="")
    except FileNotFoundError:
        raise DataError(f"{path}: no such samples file") from None
    with handle:
        reader = csv.reader(handle)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise DataError(f"{path}: empty file, expected a header "
                            f"'{','.join(REQUIRED)}'") from None
        allowed = (*REQUIRED, *OPTIONAL)
        for h in header:
            if h not in allowed:
                hint = unit_hint(h, allowed)
                raise DataError(f"{path}:1: column '{h}': "
                                f"{hint or 'unknown column (expected ' + ','.join(allowed) + ')'}")
        missing = [c for c in REQUIRED if c not in header]
        if missing:
            raise DataError(f"{path}:1: missing column(s) {', '.join(missing)} "
                            f"(header must hold {','.join(REQUIRED)})")
        col = {h: i for i, h in enumerate(header)}
        ids: list[str] = []
        faces: list[str] = []
        qs: list[list[float]] = []
        readings: list[float] = []
        stamps: list[float] = []
        splits: list[str] = []
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise DataError(f"{path}:{line_no}: expected {len(header)} fields, got {len(row)}")
            ids.append(row[col["sample_id"]].strip())
            face = row[col["face"]].strip()
            if not face:
                raise DataError(f"{path}:{line_no}: column 'face' is empty")
            faces.append(face)
            qs.append([_number(row[col[c]], path, line_no, c) for c in Q_COLUMNS])
            readings.append(_number(row[col["reading_mm"]], path, line_no, "reading_mm"))
            if "timestamp_s" in col:
                stamps.append(_number(row[col["timestamp_s"]], path, line_no, "timestamp_s"))
            if "split" in col:
                s = row[col["split"]].strip()
                if s not in SPLITS:
                    raise DataError(
                        f"{path}:{line_no}: column 'split': expected train or test, got {s!r}"
                    )
                splits.append(s)
    if not ids:
        raise DataError(f"{path}: no sample rows after the header")
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise DataError(f"{path}: sample_id {dup!r} appears more than once")
    return Samples(
        sample_id=np.array(ids, dtype=str),
        face=np.array(faces, dtype=str),
        q=np.radians(np.array(qs, dtype=float)),
        reading=np.array(readings, dtype=float) / 1000.0,
        timestamp=np.array(stamps) if stamps else None,
        split=np.array(splits, dtype=str) if splits else None,
    )


def save_samples(samples: Samples, path: str | Path) -> None:
    """Write samples to the CSV format (mm, deg)."""
    header = list(REQUIRED)
    if samples.timestamp is not None:
        header.append("timestamp_s")
    if samples.split is not None:
        header.append("split")
    q_deg = np.degrees(samples.q)
    with Path(path).open("w", newline="") as handle:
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
            w.writerow(row)
