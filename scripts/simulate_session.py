#!/usr/bin/env python3
"""The README's main job.

Until the MuJoCo twin lands (issue 5), this calibrates the example data set shipped in
``examples/plate_block_angles`` (synthetic touches with a known truth, made by
``dialcal synth``): identifiability check, the seven estimators of the paper side by
side, the report, the calibrated robot (from SCKF+LM) and the .rrd in ``out/demo``.
The twin session joins it later.

    ./run demo [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rig.cli import main as dialcal

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "out" / "demo"), help="output folder")
    args = ap.parse_args(argv)
    example = ROOT / "examples" / "plate_block_angles"
    print(f"dialcal demo: calibrating the example data set {example.relative_to(ROOT)} "
          "(synthetic touches, truth known)\n")
    return dialcal([
        "compare",
        "--robot", str(ROOT / "configs/robots/hsr_jr680.yaml"),
        "--gauge", str(ROOT / "configs/gauges/plate_block_angles.yaml"),
        "--samples", str(example / "samples.csv"),
        "--truth", str(example / "true_robot.yaml"),
        "--out", args.out,
    ])


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
