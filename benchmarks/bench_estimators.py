#!/usr/bin/env python3
"""Benchmark (issue 3, acceptance 4): the seven estimators on 155 touches (the paper's
set-up: one face, 120 train + 35 test). The paper took 22-156 s per method.

Targets on a 2-core machine: SCKF <= 0.1 s, SCKF+LM <= 0.15 s, all seven <= 10 s.
In-process baseline: the same SCKF pass with the 2n cubature points of a touch evaluated
one by one (what batching saves). Prints medians and ratios; not a test.

    .venv/bin/python benchmarks/bench_estimators.py [--runs 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from calib.estimators import METHODS, Context, fit
from calib.estimators.filters import sckf_update
from calib.gauge import load_gauge
from calib.identifiability import analyse
from calib.problem import Problem
from calib.robot import load_robot
from calib.synthetic import make_scenario

ROOT = Path(__file__).resolve().parents[1]


def sckf_unbatched(ctx: Context) -> np.ndarray:
    pb = ctx.problem
    w, s = np.zeros(ctx.rank), np.eye(ctx.rank)
    for k in range(len(pb.samples)):
        one = pb.with_samples(pb.samples.subset(np.arange(len(pb.samples)) == k))

        def h(pts: np.ndarray, one: Problem = one) -> np.ndarray:
            return np.array([one.residuals(ctx.objective.x(p))[0] / ctx.noise for p in pts])

        w, s, _ = sckf_update(w, s, h, 0.0, 1.0)
    return w


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    robot = load_robot(ROOT / "configs/robots/hsr_jr680.yaml")
    gauge = load_gauge(ROOT / "configs/gauges/single_face.yaml")
    sc = make_scenario(robot, gauge, n_train=120, n_test=35, seed=1, sigma_length=0.5e-3,
                       sigma_angle=float(np.radians(0.05)), repeatability=1.5e-6)
    s = sc.samples
    train = Problem(robot, gauge, s.subset(np.asarray(s.split == "train", dtype=bool)))
    ident = analyse(train)
    print(f"touches: {len(s)} ({len(train.samples)} train), rank {ident.rank}, "
          f"{args.runs} runs each")
    med: dict[str, float] = {}
    for m in METHODS:
        times = []
        for _ in range(args.runs):
            t = time.perf_counter()
            fit(train, m, seed=0, ident=ident)
            times.append(time.perf_counter() - t)
        med[m] = statistics.median(times)
        print(f"  {m:8s} median {med[m]:7.3f} s   ({METHODS[m]})")
    ctx = Context(train, ident, train.noise)
    base = []
    for _ in range(max(1, args.runs // 2)):
        t = time.perf_counter()
        sckf_unbatched(ctx)
        base.append(time.perf_counter() - t)
    b = statistics.median(base)
    total = sum(med.values())
    print(f"all seven (sum of medians): {total:.2f} s   target <= 10 s")
    print(f"SCKF {med['sckf']:.3f} s (target 0.1), SCKF+LM {med['sckf+lm']:.3f} s (target 0.15)")
    print(f"baseline SCKF with unbatched cubature points: {b:.3f} s; "
          f"batched is {b / med['sckf']:.1f}x faster")


if __name__ == "__main__":
    main()
