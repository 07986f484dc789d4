#!/usr/bin/env python3
"""Study (issue 12): the main job on the default twin with the shipped two-station gauge
(``configs/gauges/two_stations.yaml``, the twin rig's) and with the three-station option
(``configs/gauges/three_stations.yaml``: a third plate + block 700 mm in front, 550 mm
up), the same seeds, the same code.

For each gauge and seed the main job (``scripts/simulate_session.py --seed S --rig R``,
R = ``configs/rigs/twin.yaml`` with ``twin.gauge`` replaced) runs once; the figures are
its SCKF+LM result against the twin's PHYSICAL stylus: the workspace aligned RMS / max
(mm, 200 accuracy-workspace poses), the predicted workspace RMS, the held-out touch
poses' aligned RMS, and the session's cell time (s, the twin's clock). Medians over the
seeds, and the ratio three / two of the median workspace RMS.

    .venv/bin/python benchmarks/station_study.py [--seeds 1 2 3 4 5] [--keep DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sqlite3
import statistics
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import simulate_session  # noqa: E402

GAUGES = ("two_stations", "three_stations")
FIGURES = ("workspace", "max", "predicted", "held_out", "cell_s")


def rig_for(gauge: str, folder: Path) -> Path:
    """The twin rig with ``twin.gauge`` set to ``configs/gauges/<gauge>.yaml`` (paths made
    absolute, so the copy works from any folder)."""
    data = yaml.safe_load((ROOT / "configs" / "rigs" / "twin.yaml").read_text())
    for key in ("robot", "gauge", "profile"):
        data["twin"][key] = str(ROOT / data["twin"][key])
    data["twin"]["gauge"] = str(ROOT / "configs" / "gauges" / f"{gauge}.yaml")
    path = folder / f"rig_{gauge}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def figures(out: Path) -> dict[str, float]:
    """The main job's figures from its folder (report.json and the session store)."""
    m = json.loads((out / "report.json").read_text())["methods"]["sckf+lm"]
    after = m["true_error"]["workspace"]["after"]
    with contextlib.closing(sqlite3.connect(out / "session.sqlite")) as db:
        cell = db.execute("select max(timestamp_s) from touches").fetchone()[0]
    return {"workspace": after["aligned_rms_mm"], "max": after["aligned_max_mm"],
            "predicted": m["predicted_error"]["workspace"]["aligned_rms_mm"],
            "held_out": m["true_error"]["test_touches"]["after"]["aligned_rms_mm"],
            "cell_s": float(cell)}


def run(gauge: str, seed: int, work: Path) -> dict[str, float]:
    out = work / f"{gauge}_s{seed}"
    argv = ["--out", str(out), "--seed", str(seed), "--overwrite",
            "--rig", str(rig_for(gauge, work))]
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        status = simulate_session.main(argv)
    if status != 0:
        raise SystemExit(f"station_study: the main job exited {status} ({gauge}, seed {seed})")
    return figures(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--keep", type=Path, help="keep the sessions in this folder")
    args = ap.parse_args(argv)
    with contextlib.ExitStack() as stack:
        work = args.keep or Path(stack.enter_context(tempfile.TemporaryDirectory()))
        work.mkdir(parents=True, exist_ok=True)
        rows = {g: {s: run(g, s, work) for s in args.seeds} for g in GAUGES}
    print("main job, default twin, SCKF+LM, physical truth; mm (cell time s)")
    print("gauge            seed  workspace RMS / max  predicted  held-out  cell")
    for g in GAUGES:
        for s, r in rows[g].items():
            print(f"{g:15s} {s:5d}  {r['workspace']:9.4f} / {r['max']:6.4f}  "
                  f"{r['predicted']:9.4f}  {r['held_out']:8.4f}  {r['cell_s']:4.0f}")
    med = {g: {f: statistics.median(r[f] for r in rows[g].values()) for f in FIGURES}
           for g in GAUGES}
    for g in GAUGES:
        print(f"median {g}: workspace {med[g]['workspace']:.4f} / {med[g]['max']:.4f}, "
              f"predicted {med[g]['predicted']:.4f}, held-out {med[g]['held_out']:.4f}, "
              f"cell {med[g]['cell_s']:.0f} s")
    ratio = med["three_stations"]["workspace"] / med["two_stations"]["workspace"]
    print(f"three / two stations, median workspace RMS: {ratio:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
