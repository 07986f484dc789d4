"""Rerun logging of a session (file sink; rerun imported lazily).

Entity paths (timeline ``touch`` = program index):

- ``session/gauge/<face>`` (static): the nominal face outlines;
  ``session/gauge/solids`` (static): the fixture boxes the planner keeps clear of.
- ``session/robot/links``: the arm's joint origins as a line strip, nominal model at the
  recorded joint angles; ``session/robot/arm``: the arm's collision capsules (links and
  indicator body, :mod:`calib.clearance`) at the same angles.
- ``session/robot/stylus``: the stylus-ball centre (nominal model, recorded reading).
- ``session/touches/<status>``: every touch point so far, one colour per status (none
  for a 'skipped' stop, which made no touch).
- ``session/reading_mm``, ``session/joints/q<k>_deg``: time series.

The recording carries a blueprint (:func:`session_blueprint`), sent first: the viewer
opens on the cell beside the reading and joint series, on the ``touch`` timeline (the
touches are coloured by status here; by residual in ``calibration.rrd``).

Positions are in metres (Rerun's 3-D view), readings and angles in the units in the
path. The file sink is always on; ``viewer`` (a Rerun gRPC URL, e.g.
``rerun+http://127.0.0.1:9876/proxy`` of a running ``rerun`` viewer; :func:`viewer_url`
checks one, by Rerun's own parser, before anything is created) streams the same
recording live.

A resumed session writes its recording afresh: the touches already in the store
(``history``) are logged first, in program order, then the new ones as they are made, so
``session.rrd`` always holds every touch of the session (a Rerun file sink cannot append,
and the store, not the recording, is the record: each logged entity is a function of the
touches so far, so the replay equals what the interrupted run had logged).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import ConfigError
from calib.gauge import Gauge
from calib.rerun_log import log_arm, log_fixture, send_blueprint
from calib.robot import Robot
from rig.store import TouchRecord

#: the form of a Rerun viewer's gRPC URL, as the messages name it
VIEWER_FORM = "rerun+http://host:port/proxy"


def grpc_sink(url: str) -> Any:
    """Rerun's gRPC sink for ``url`` (parsing only: it connects once a recording uses
    it). A URL Rerun cannot parse is a :class:`ConfigError` naming the expected form."""
    import rerun as rr

    try:
        return rr.GrpcSink(url)
    except RuntimeError as err:   # rerun raises RuntimeError("invalid endpoint ...")
        raise ConfigError(f"expected a Rerun viewer URL {VIEWER_FORM} (or rerun+https://, "
                          f"rerun://), got {url!r}: {err}") from err


def viewer_url(text: str) -> str:
    """argparse type of ``--viewer``: a URL :func:`grpc_sink` accepts (checked before any
    file or device is opened)."""
    import argparse

    try:
        grpc_sink(text)
    except ConfigError as err:
        raise argparse.ArgumentTypeError(str(err)) from err
    return text

COLOURS = {"ok": (40, 180, 60), "no contact": (120, 120, 120), "saturated": (220, 40, 40),
           "fault": (230, 140, 20), "refused": (150, 60, 200), "unstable": (230, 200, 30),
           "out of window": (60, 120, 230), "unexpected contact": (200, 0, 120),
           "slipped": (140, 70, 20), "skipped": (200, 200, 200)}
NO_TOUCH = frozenset({"skipped"})
"""Statuses of a touch that was not made (no motion): no touch point is drawn."""


def session_blueprint() -> Any:
    """The layout of session.rrd: the cell (fixture, arm, touches by status) beside the
    reading and joint series, on the 'touch' timeline."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="cell: fixture, arm, touches by status", origin="/",
                              contents=["+ /session/gauge/**", "+ /session/robot/**",
                                        "+ /session/touches/**"]),
            rrb.Vertical(rrb.TimeSeriesView(name="reading (mm)",
                                            origin="/session/reading_mm"),
                         rrb.TimeSeriesView(name="joints (deg)", origin="/session/joints")),
            column_shares=[3, 2]),
        rrb.TimePanel(timeline="touch"))


class SessionLogger:
    """Progress callback for :class:`rig.session.Session` that logs to an .rrd file.

    ``history``: the touches already stored (a resume), logged before any new one.
    ``viewer``: a Rerun gRPC URL to stream to as well; one Rerun cannot parse is a
    :class:`ConfigError`, raised before the file is opened."""

    def __init__(self, path: str | Path, nominal: Robot, gauge: Gauge,
                 viewer: str | None = None, history: Iterable[TouchRecord] = ()) -> None:
        import rerun as rr

        self.rr = rr
        # the viewer's URL first: a bad one is refused before the file is (re)written
        grpc = [grpc_sink(viewer)] if viewer else []
        self.rec = rr.RecordingStream("dialcal_session")
        self.rec.set_sinks(rr.FileSink(str(path)), *grpc)
        self.path, self.viewer = Path(path), viewer
        self.nominal = nominal
        self.warning: str | None = None
        self.points: dict[str, list[np.ndarray]] = {}
        send_blueprint(self.rec, session_blueprint())
        log_fixture(self.rec, "session/gauge", gauge)
        for rec in sorted(history, key=lambda r: r.program_index):
            self(rec)

    def __call__(self, rec: TouchRecord) -> None:
        rr = self.rr
        self.rec.set_time("touch", sequence=rec.program_index)
        reading = 0.0 if rec.reading is None else rec.reading
        tip = log_arm(self.rec, "session/robot", self.nominal, np.asarray(rec.q, dtype=float),
                      reading)
        if rec.status not in NO_TOUCH:   # a skipped stop's pose is where it waited
            self.points.setdefault(rec.status, []).append(tip)
            colour = COLOURS.get(rec.status, (0, 0, 0))
            key = rec.status.replace(" ", "_")
            self.rec.log(f"session/touches/{key}",
                         rr.Points3D(np.array(self.points[rec.status]), colors=[colour],
                                     radii=0.003))
        if rec.reading is not None:
            self.rec.log("session/reading_mm", rr.Scalars(rec.reading * 1e3))
        for k, v in enumerate(np.degrees(rec.q)):
            self.rec.log(f"session/joints/q{k + 1}_deg", rr.Scalars(float(v)))

    def close(self, timeout: float = 5.0) -> None:
        """Flush and close the file (disconnect writes the .rrd footer). A viewer that
        does not answer within ``timeout`` s is given up (the file has everything). A
        flush that fails without a viewer is the file's own (e.g. a full disk): the
        warning says so, and that a resume rewrites it from the session file."""
        try:
            self.rec.flush(timeout_sec=timeout)
        except Exception as err:  # rerun raises its own error type on a flush timeout
            if self.viewer:
                self.warning = f"Rerun viewer not reached ({err}); the .rrd file is complete"
            else:
                self.warning = (f"{self.path}: the recording could not be written ({err}); "
                                "the touches are in the session file, and --resume "
                                "rewrites the recording from it")
        self.rec.disconnect()


def chained(*callbacks: Any) -> Any:
    """One progress callback calling several."""
    def call(rec: TouchRecord) -> None:
        for cb in callbacks:
            cb(rec)
    return call
