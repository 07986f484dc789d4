#!/usr/bin/env python3
"""Study (issue 12): is the workspace error left on the default twin MODEL error (sag the
compliance model gets wrong) or NOISE (what 80 touches at a few um each can pin down)?

For each seed the main job's session (``scripts/simulate_session.py --seed S``, the
default twin rig) is run once; its touches are then fitted (``dialcal calibrate``, LM)
with three robot files that differ only in their mass and compliance model:

- ``rigid``: ``configs/robots/hsr_jr680.yaml`` (no compliance);
- ``shipped``: ``configs/robots/hsr_jr680_compliant.yaml`` (nominal masses, c2 and c3
  estimated: what a user has);
- ``exact``: the shipped file with the twin's TRUE link masses and all six TRUE c_i held
  (read from the session's ``true_robot.yaml``): a model of the sag with no error at all.

The figure is the physical workspace error (aligned RMS / max, mm, against the twin's
tracker at the 200 accuracy-workspace poses) with the predicted one (posterior
covariance). If ``exact`` is hardly better than ``shipped``, what is left is noise and
not the compliance model: more information (touches, leverage) is the only lever.

    .venv/bin/python benchmarks/model_error_study.py [--seeds 1 2 3 4 5] [--keep DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import simulate_session  # noqa: E402

from rig.cli import run_calibrate  # noqa: E402

GAUGE = ROOT / "configs" / "gauges" / "two_stations.yaml"
RIGID = ROOT / "configs" / "robots" / "hsr_jr680.yaml"
SHIPPED = ROOT / "configs" / "robots" / "hsr_jr680_compliant.yaml"


def exact_robot(true_robot: Path, out: Path) -> Path:
    """The shipped compliant file with the truth's link masses and every c_i held at the
    truth's (its geometry stays the nominal one: the fit still has to find that)."""
    data: dict[str, Any] = yaml.safe_load(SHIPPED.read_text())
    truth: dict[str, Any] = yaml.safe_load(true_robot.read_text())
    for link, true_link in zip(data["links"], truth["links"], strict=True):
        link["mass_kg"] = float(true_link["mass_kg"])
    data["compliance"] = [{"urad_per_Nm": float(c["urad_per_Nm"]), "estimate": False}
                          for c in truth["compliance"]]
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def workspace_figures(report: Path) -> tuple[float, float, float]:
    """(aligned RMS, aligned max, predicted aligned RMS) mm over the workspace."""
    m = json.loads(report.read_text())["methods"]["lm"]
    after = m["true_error"]["workspace"]["after"]
    return (after["aligned_rms_mm"], after["aligned_max_mm"],
            m["predicted_error"]["workspace"]["aligned_rms_mm"])


def study(seed: int, work: Path) -> dict[str, tuple[float, float, float]]:
    session = work / f"s{seed}"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        simulate_session.main(["--out", str(session), "--seed", str(seed), "--overwrite"])
        robots = {"rigid": RIGID, "shipped": SHIPPED,
                  "exact": exact_robot(session / "true_robot.yaml", work / f"exact{seed}.yaml")}
        for name, robot in robots.items():
            run_calibrate(robot, GAUGE, session / "samples.csv", work / f"s{seed}_{name}",
                          truth_positions=session / "truth_positions.csv")
    return {name: workspace_figures(work / f"s{seed}_{name}" / "report.json")
            for name in robots}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--keep", type=Path, help="keep the sessions and fits in this folder")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        rows = {s: study(s, work) for s in args.seeds}
    names = ("rigid", "shipped", "exact")
    print("physical workspace error, aligned (mm): RMS / max (predicted RMS)")
    print("seed  " + "  ".join(f"{n:>24}" for n in names))
    for s, r in rows.items():
        print(f"{s:>4}  " + "  ".join(f"{r[n][0]:7.4f} / {r[n][1]:6.4f} ({r[n][2]:.4f})"
                                      for n in names))
    med = {n: statistics.median(r[n][0] for r in rows.values()) for n in names}
    print("median RMS: " + ", ".join(f"{n} {med[n]:.4f}" for n in names)
          + f"; exact / shipped {med['exact'] / med['shipped']:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
