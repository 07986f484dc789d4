"""The session store: one SQLite file per session (WAL), crash-safe.

Tables:
- ``meta(key, value)``: configs as text, software version, seeds, backend identities.
- ``touches``: one row per attempted touch, committed before it is counted or shown:
  program index (unique: a resumed session never repeats a committed touch), sample id,
  face, joint angles (deg), reading (mm), status ('ok', 'no contact', 'saturated',
  'unstable', 'out of window', 'unexpected contact', 'slipped', 'skipped', 'refused',
  'fault': :mod:`rig.session`), sim/host time (s), raw device frames, flags.

Export (:meth:`SessionStore.export_samples`) writes the samples CSV of docs/design.md
with the 'ok' touches only.

A session holds its file with :class:`SessionLock` (an OS lock on a sidecar file, which
the kernel drops with the process, so even a SIGKILL leaves no stale lock); a resume
first runs :meth:`SessionStore.check_integrity` and compares what the file says it was
recorded with (:func:`first_difference`).
"""

from __future__ import annotations

import fcntl
import json
import os
import sqlite3
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import DataError
from calib.samples import Samples, save_samples, seeded_split

SCHEMA_VERSION = 1
_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS touches (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    program_index INTEGER NOT NULL UNIQUE,
    sample_id TEXT NOT NULL UNIQUE,
    face TEXT NOT NULL,
    q1_deg REAL, q2_deg REAL, q3_deg REAL, q4_deg REAL, q5_deg REAL, q6_deg REAL,
    reading_mm REAL,
    status TEXT NOT NULL,
    timestamp_s REAL NOT NULL,
    raw_indicator BLOB,
    flags TEXT NOT NULL DEFAULT '[]'
);
"""


@dataclass(frozen=True)
class TouchRecord:
    """One attempted touch as stored (SI in memory; the table holds deg and mm)."""

    program_index: int
    sample_id: str
    face: str
    q: np.ndarray
    reading: float | None
    status: str
    timestamp: float
    raw: bytes = b""
    flags: tuple[str, ...] = ()


class SessionStore:
    """Open (or create) a session file. ``meta`` is written once, on creation."""

    def __init__(self, path: str | Path, meta: dict[str, Any] | None = None) -> None:
        self.path = Path(path)
        new = not self.path.exists()
        try:
            self.db = sqlite3.connect(str(self.path), isolation_level=None)
        except sqlite3.DatabaseError as err:
            raise DataError(f"{self.path}: cannot open the session file ({err})") from err
        try:
            self._open(new, meta)
        except sqlite3.OperationalError as err:   # full disk, locked, read-only ...
            self.db.close()
            raise DataError(f"{self.path}: cannot "
                            f"{'create' if new else 'open'} the session file ({err})") from err
        except sqlite3.DatabaseError as err:
            self.db.close()
            raise DataError(f"{self.path}: not a dialcal session file ({err})") from err
        except BaseException:
            self.db.close()
            raise

    def _open(self, new: bool, meta: dict[str, Any] | None) -> None:
        if not new:   # never write the schema into an empty or another program's file
            tables = {str(r[0]) for r in self.db.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table'")}
            if not {"meta", "touches"} <= tables:
                held = f"tables {', '.join(sorted(tables))}" if tables else "an empty database"
                raise DataError(f"{self.path}: not a dialcal session file ({held}; no meta "
                                "and touches tables)")
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.executescript(_SCHEMA)
        if new:
            with self.db:
                self._put("schema_version", str(SCHEMA_VERSION))
                for k, v in (meta or {}).items():
                    self._put(k, v if isinstance(v, str) else json.dumps(v))
        elif self.meta().get("schema_version") != str(SCHEMA_VERSION):
            raise DataError(f"{self.path}: session schema "
                            f"{self.meta().get('schema_version')!r}, expected {SCHEMA_VERSION}")

    def _put(self, key: str, value: str) -> None:
        self.db.execute("INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)", (key, value))

    def meta(self) -> dict[str, str]:
        return dict(self.db.execute("SELECT key, value FROM meta").fetchall())

    def check_integrity(self) -> None:
        """SQLite's ``PRAGMA integrity_check`` over the file and its WAL; a damaged file
        is a :class:`DataError` naming the first problem (resume calls this before any
        device opens)."""
        try:
            rows = [str(r[0]) for r in self.db.execute("PRAGMA integrity_check")]
        except sqlite3.DatabaseError as err:
            rows = [str(err)]
        if rows != ["ok"]:
            raise DataError(f"{self.path}: the session file is damaged (SQLite integrity "
                            f"check: {rows[0]}{f'; {len(rows) - 1} more' if len(rows) > 1 else ''}"
                            "); copy it aside and start a new session")

    def check_writable(self, wait_s: float = 1.0) -> None:
        """That a touch could be committed now: a write transaction begun and rolled
        back, waiting at most ``wait_s`` s. Another program holding the file for
        writing (an SQLite browser with unsaved changes) is a :class:`DataError` before
        any device opens, not a touch made and then not saved (resume calls this)."""
        self.db.execute(f"PRAGMA busy_timeout = {int(wait_s * 1000)}")
        try:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute("ROLLBACK")
        except sqlite3.OperationalError as err:
            raise DataError(f"{self.path}: cannot write the session file ({err}; another "
                            "program holds it open for writing?); close that program and "
                            "resume again") from err

    def add(self, rec: TouchRecord) -> None:
        """Commit one touch (a single transaction, durable before this returns)."""
        q = np.degrees(np.asarray(rec.q, dtype=float))
        with self.db:
            self.db.execute(
                "INSERT INTO touches(program_index, sample_id, face, q1_deg, q2_deg, q3_deg, "
                "q4_deg, q5_deg, q6_deg, reading_mm, status, timestamp_s, raw_indicator, flags)"
                " VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (rec.program_index, rec.sample_id, rec.face, *map(float, q),
                 None if rec.reading is None else rec.reading * 1e3, rec.status,
                 rec.timestamp, rec.raw, json.dumps(list(rec.flags))))

    def done(self) -> set[int]:
        """Program indices already committed (a resume skips them)."""
        return {int(r[0]) for r in self.db.execute("SELECT program_index FROM touches")}

    def last_timestamp(self) -> float | None:
        """The latest stored touch time, s (None if no touch is stored): a resumed
        session's clock continues from here."""
        row = self.db.execute("SELECT MAX(timestamp_s) FROM touches").fetchone()
        return None if row[0] is None else float(row[0])

    def records(self) -> list[TouchRecord]:
        rows = self.db.execute(
            "SELECT program_index, sample_id, face, q1_deg, q2_deg, q3_deg, q4_deg, q5_deg, "
            "q6_deg, reading_mm, status, timestamp_s, raw_indicator, flags FROM touches "
            "ORDER BY program_index").fetchall()
        return [TouchRecord(int(r[0]), r[1], r[2], np.radians(np.array(r[3:9], dtype=float)),
                            None if r[9] is None else r[9] / 1e3, r[10], r[11], r[12] or b"",
                            tuple(json.loads(r[13]))) for r in rows]

    def counts(self) -> dict[str, int]:
        return dict(self.db.execute(
            "SELECT status, COUNT(*) FROM touches GROUP BY status").fetchall())

    def export_samples(self, path: str | Path, n_test: int = 0, seed: int = 0,
                       contact: dict[int, int] | None = None) -> Samples:
        """The 'ok' touches as a samples CSV (with a seeded split if ``n_test``;
        ``contact`` maps a program index to its contact's, so that the stops of one
        contact are held out together: :func:`calib.samples.seeded_split`)."""
        ok = [r for r in self.records() if r.status == "ok"]
        if not ok:
            raise DataError(f"{self.path}: no successful touches to export")
        s = Samples(sample_id=np.array([r.sample_id for r in ok]),
                    face=np.array([r.face for r in ok]),
                    q=np.array([r.q for r in ok]),
                    reading=np.array([r.reading for r in ok], dtype=float),
                    timestamp=np.array([r.timestamp for r in ok]))
        heads = None if contact is None else np.array(
            [contact.get(r.program_index, r.program_index) for r in ok])
        if heads is not None and np.unique(heads).size < heads.size:
            # several stops per contact: the file says which (the screening needs it)
            s = replace(s, contact=np.array([f"t{h:04d}" for h in heads]))
        if n_test:
            s = s.with_split(seeded_split(len(s), n_test, seed, heads, s.face))
        save_samples(s, path)
        return s

    def close(self) -> None:
        self.db.close()


class SessionInUse(DataError):
    """Another process holds the session file."""


class SessionLock:
    """An exclusive OS lock (``flock``) on ``<db>.lock`` while a session holds ``db``.

    The kernel releases it when the process ends, however it ends. The lock file holds
    the holder's process id (for the refusal message) and is removed on release; an
    acquire checks it still locks the file at that path (a release may have removed the
    file it opened), so two processes never both hold the session."""

    def __init__(self, db: str | Path) -> None:
        self.db = Path(db)
        self.path = self.db.with_name(self.db.name + ".lock")
        self._fd: int | None = None

    def acquire(self) -> SessionLock:
        """Take the lock or raise :class:`SessionInUse` (one line, nothing changed)."""
        while self._fd is None:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip()
                os.close(fd)
                raise SessionInUse(
                    f"{self.db}: in use by another session"
                    f"{f' (process {holder})' if holder else ''}; wait for it to end, "
                    "or stop it, before resuming or overwriting it") from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:   # released and removed meanwhile: lock the file there now
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
            self._fd = fd
        return self

    def release(self) -> None:
        """Remove the lock file and drop the lock (idempotent)."""
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> SessionLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def first_difference(stored: Any, now: Any, key: str = "") -> str | None:
    """The first place two parsed configs (mappings, lists, scalars) differ, as
    ``"<key> differs: stored <a>, now <b>"`` (``key`` dotted, list items ``[i]``);
    None if they are equal."""
    if isinstance(stored, dict) and isinstance(now, dict):
        for k in [*stored, *(k for k in now if k not in stored)]:
            sub = f"{key}.{k}" if key else str(k)
            if k not in now:
                return f"{sub} differs: stored {stored[k]!r}, now missing"
            if k not in stored:
                return f"{sub} differs: stored missing, now {now[k]!r}"
            diff = first_difference(stored[k], now[k], sub)
            if diff is not None:
                return diff
        return None
    if isinstance(stored, list) and isinstance(now, list) and len(stored) == len(now):
        for i, (a, b) in enumerate(zip(stored, now, strict=True)):
            diff = first_difference(a, b, f"{key}[{i}]")
            if diff is not None:
                return diff
        return None
    if stored != now:
        return f"{key or 'value'} differs: stored {stored!r}, now {now!r}"
    return None
