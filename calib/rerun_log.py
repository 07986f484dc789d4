"""Rerun logging of fits (the only module of ``calib`` that imports rerun, lazily).

Entity paths written (timelines in brackets):

- ``fit/cost/<method>`` [iteration]: 0.5 |F|^2 per iteration, live through
  :class:`RerunObserver` (the paper's Fig. 4); ``fit/log10_cost/<method>`` likewise.
  ``sckf+lm`` is written ``sckf_lm`` (a '+' would need escaping).
- ``fit/metrics/<part>_<metric>`` (static): bar charts over the methods in the order
  of ``fit/metrics/methods`` (Fig. 3); ``<part>`` is train, test or true_*.
- ``fit/residuals/<method>`` [touch]: signed held-out residuals in mm, touch by touch,
  with ``before`` for the nominal model (Fig. 5).

Open a file with ``rerun out/calibration.rrd`` (the viewer ships with rerun-sdk).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from calib.kinematics import FloatArray

PREFIX = "fit"


def entity_name(label: str) -> str:
    """A method name as an entity-path part ('sckf+lm' -> 'sckf_lm': '+' needs escaping)."""
    return label.replace("+", "_")


def open_recording(path: str | Path, application_id: str = "dialcal") -> Any:
    """A rerun RecordingStream writing to the .rrd file ``path`` (no viewer needed)."""
    import rerun as rr

    rec = rr.RecordingStream(application_id)
    rec.set_sinks(rr.FileSink(str(path)))
    return rec


class RerunObserver:
    """An estimator observer that logs the cost of every iteration as it happens."""

    def __init__(self, rec: Any) -> None:
        self.rec = rec

    def __call__(self, method: str, iteration: int, cost: float, x: FloatArray) -> None:
        import rerun as rr

        self.rec.set_time("iteration", sequence=int(iteration))
        name = entity_name(method)
        self.rec.log(f"{PREFIX}/cost/{name}", rr.Scalars(float(cost)))
        self.rec.log(f"{PREFIX}/log10_cost/{name}",
                     rr.Scalars(float(np.log10(max(cost, 1e-300)))))


def log_metric_bars(rec: Any, methods: list[str], table: dict[str, dict[str, float]]) -> None:
    """Bar charts (static), one per metric: ``table[metric][method]`` values."""
    import rerun as rr

    rec.log(f"{PREFIX}/metrics/methods", rr.TextDocument("\n".join(
        f"{i}: {m}" for i, m in enumerate(methods))), static=True)
    for metric, values in table.items():
        bars = np.array([values.get(m, np.nan) for m in methods], dtype=float)
        rec.log(f"{PREFIX}/metrics/{metric}", rr.BarChart(bars), static=True)


def log_residuals(rec: Any, label: str, residuals_m: FloatArray) -> None:
    """Signed residuals (N,) m touch by touch on the 'touch' timeline, in mm."""
    import rerun as rr

    for k, r in enumerate(np.asarray(residuals_m) * 1e3):
        rec.set_time("touch", sequence=k)
        rec.log(f"{PREFIX}/residuals/{entity_name(label)}", rr.Scalars(float(r)))
