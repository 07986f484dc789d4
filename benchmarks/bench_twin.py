#!/usr/bin/env python3
"""Benchmark (issue 5, acceptance 5): a 120-touch session on the twin with the default
profile, run by the product's touch cycle (:class:`rig.session.Session` on the sim
backend: travel via the lift pose, stand-off, approach in 1 mm steps, preload, settle,
record, retract), on a program planned by :func:`rig.program.generate_program`.

Targets on a 2-core machine: >= 20x faster than real time and <= 30 s wall. Prints
steps/s, the real-time factor and the session's wall time (planning not counted), next
to an in-process baseline: raw ``mj_step`` on the same model (the ceiling the Python
control loop is measured against).

    .venv/bin/python benchmarks/bench_twin.py [--touches 120]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco

from calib.gauge import load_gauge
from calib.robot import load_robot
from rig.config import load_rig
from rig.program import generate_program
from rig.session import Session
from rig.store import SessionStore
from sim.backends import SimIndicator, SimRobotLink
from sim.profile import load_profile
from sim.twin import Twin

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--touches", type=int, default=120)
    args = ap.parse_args()
    robot = load_robot(ROOT / "configs/robots/hsr_jr680.yaml")
    gauge = load_gauge(ROOT / "configs/gauges/plate_block_angles.yaml")
    limits = load_rig(ROOT / "configs/rigs/twin.yaml").limits
    twin = Twin(robot, gauge, load_profile(ROOT / "configs/twins/default.yaml"), seed=1)
    program = generate_program(robot, gauge, args.touches, seed=0, design="random",
                               per_face=max(60, args.touches))
    with tempfile.TemporaryDirectory() as tmp:
        store = SessionStore(Path(tmp) / "session.sqlite")
        session = Session(SimIndicator(twin), SimRobotLink(twin, limits), program, store,
                          speed=limits.speed_max, begin_touch=twin.rest)
        t0, s0 = time.perf_counter(), twin.time
        outcomes = session.run()
        wall = time.perf_counter() - t0
        store.close()
    sim = twin.time - s0
    steps = sim / twin.dt
    # baseline: raw physics steps of the same model, no control loop
    d = mujoco.MjData(twin.model)
    tb = time.perf_counter()
    mujoco.mj_step(twin.model, d, nstep=20000)
    raw = 20000 / (time.perf_counter() - tb)
    print(f"touches: {len(program)}  outcomes: {outcomes}")
    print(f"simulated {sim:.1f} s in {wall:.2f} s wall: real-time factor {sim / wall:.1f}x "
          f"(target >= 20x), wall target <= 30 s")
    print(f"steps/s: {steps / wall:,.0f} in the session vs {raw:,.0f} raw mj_step "
          f"(control-loop overhead {raw / (steps / wall):.2f}x)")


if __name__ == "__main__":
    main()
