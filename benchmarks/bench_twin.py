#!/usr/bin/env python3
"""Benchmark (issue 5, acceptance 5): a 120-touch session on the twin (travel via a
lift pose, stand-off, slow approach, settle, read, retract) with the default profile.

Targets on a 2-core machine: >= 20x faster than real time and <= 30 s wall. Prints
steps/s, the real-time factor and wall time, next to an in-process baseline: raw
``mj_step`` on the same model (the ceiling the Python control loop is measured against).

    .venv/bin/python benchmarks/bench_twin.py [--touches 120]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import mujoco
import numpy as np

from calib.gauge import load_gauge
from calib.robot import load_robot
from calib.synthetic import plan_touches
from sim.profile import load_profile
from sim.touch import lift, standoff, touch
from sim.twin import Twin

ROOT = Path(__file__).resolve().parents[1]
SPEED = np.radians([60, 60, 60, 90, 90, 120])  # travel; the approach is slow (20 mrad/s)
ACCEL = np.radians([200, 200, 200, 400, 400, 600])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--touches", type=int, default=120)
    args = ap.parse_args()
    robot = load_robot(ROOT / "configs/robots/hsr_jr680.yaml")
    gauge = load_gauge(ROOT / "configs/gauges/plate_block_angles.yaml")
    twin = Twin(robot, gauge, load_profile(ROOT / "configs/twins/default.yaml"), seed=1)
    rng = np.random.default_rng(0)
    faces = ["plate", "angle_a", "angle_b", "block_top"]
    per = args.touches // len(faces)
    plans = []
    for f in faces:
        q = plan_touches(robot, gauge, f, per, rng, truth=twin.truth, margin=0.003)
        n = gauge.faces[gauge.index(f)].normal
        plans += [(f, q[k], s, li) for k, (s, li) in enumerate(zip(
            standoff(robot, q, 0.01), lift(robot, q, n, 0.12), strict=True))]
    t0, s0 = time.perf_counter(), twin.time
    statuses: dict[str, int] = {}
    for _f, q, so, li in plans:
        r = touch(twin, q, so, speed=SPEED, accel=ACCEL, q_lift=li, settle=0.3,
                  approach_speed=0.05)
        key = r.status + "".join(f" [{f}]" for f in sorted(r.flags))
        statuses[key] = statuses.get(key, 0) + 1
    wall = time.perf_counter() - t0
    sim = twin.time - s0
    steps = sim / twin.dt
    # baseline: raw physics steps of the same model, no control loop
    d = mujoco.MjData(twin.model)
    tb = time.perf_counter()
    mujoco.mj_step(twin.model, d, nstep=20000)
    raw = 20000 / (time.perf_counter() - tb)
    print(f"touches: {len(plans)}  outcomes: {statuses}")
    print(f"simulated {sim:.1f} s in {wall:.2f} s wall: real-time factor {sim / wall:.1f}x "
          f"(target >= 20x), wall target <= 30 s")
    print(f"steps/s: {steps / wall:,.0f} in the session vs {raw:,.0f} raw mj_step "
          f"(control-loop overhead {raw / (steps / wall):.2f}x)")


if __name__ == "__main__":
    main()
