#!/usr/bin/env python3
"""Study (issue 6, target 2; issue 12 item 7): DESIGNED programs of 80 touches, designed
for the rig's accuracy workspace (the default) and at the touch poses (the design before
issue 12), against 160 and 80 random touches from the same feasible candidate set (each
target in ``--configurations`` arm configurations, default 1), each run as a session
on the twin (default profile: sag, scatter, noise, outliers) and calibrated with LM and
with SCKF+LM (M7, the main job's method, weighting 5 um per touch as ``compare`` does).

The figures are the true 3-D stylus error (mm RMS, after the best rigid alignment)
against the twin's PHYSICAL stylus (its tracker, :mod:`rig.track`: the arm at rest under
gravity, plunger free) at a common held-out set of feasible touch poses and over the
rig's accuracy workspace, with the GEOMETRIC error (the true D-H model) at the held-out
poses beside them, and the predicted workspace error of the program (geometric errors
only, 2 um per touch); medians over program seeds, the worst seed named. The baseline
(random 160) runs in the same process on the same twin truth.

    .venv/bin/python benchmarks/design_study.py [--seeds 5] [--n 80] [--configurations 1]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from calib.clearance import fixture_boxes
from calib.estimators import fit
from calib.fit import fit_lm, screen_outliers
from calib.gauge import load_gauge
from calib.metrics import physical_error, position_error
from calib.problem import Problem
from calib.robot import load_robot
from rig.cli import COMPARE_NOISE_MM
from rig.config import load_rig
from rig.devices import rig_devices
from rig.program import generate_program, program_check, reference_candidates
from rig.session import Session
from rig.store import SessionStore
from rig.track import tracker

ROOT = Path(__file__).resolve().parents[1]


def run(design: str, n: int, seed: int, rig_path: Path, eval_q: np.ndarray,
        eval_r: np.ndarray, physical: dict[str, tuple[np.ndarray, np.ndarray]],
        design_at: str = "workspace", configurations: int = 1) -> dict[str, float]:
    rig = load_rig(rig_path)
    assert rig.twin is not None
    nominal = load_robot(ROOT / rig.twin["robot"])
    gauge = load_gauge(ROOT / rig.twin["gauge"])
    program = generate_program(nominal, gauge, n, seed=seed, design=design,
                               accuracy=rig.accuracy, design_at=design_at,
                               configurations=configurations)
    check = program_check(nominal, gauge, program, workspace_q=physical["workspace"][0])
    predicted, predicted_ws = check.predicted_aligned_mm, check.predicted_workspace_mm
    with tempfile.TemporaryDirectory() as tmp, rig_devices(rig) as dev:
        store = SessionStore(Path(tmp) / "s.sqlite")
        t0 = time.perf_counter()
        counts = Session(dev.indicator, dev.robot, program, store,
                         speed=rig.limits.speed_max, begin_touch=dev.begin_touch).run()
        wall = time.perf_counter() - t0
        cell = dev.robot.clock()
        truth = load_robot(dev.truth_writer(Path(tmp)))  # type: ignore[misc]
        samples = store.export_samples(Path(tmp) / "samples.csv", n_test=0)
        store.close()
    # as dialcal calibrate does: gross errors (a touch off the block's edge) rejected first
    screened = screen_outliers(Problem(nominal, gauge, samples))
    problem = Problem(nominal, gauge, screened.kept)
    lm = fit_lm(problem, noise="auto")
    model = problem.robot_at(lm.x)
    geo = position_error(model, truth, eval_q, eval_r)
    held = physical_error(model, *physical["held"])
    ws = physical_error(model, *physical["workspace"])
    m7 = problem.robot_at(fit(problem, "sckf+lm", noise=COMPARE_NOISE_MM / 1e3).x)
    ws7 = physical_error(m7, *physical["workspace"])
    return {"ok": counts.get("ok", 0), "faults": counts.get("fault", 0),
            "rejected": len(screened.rejected),
            "aligned_mm": held["aligned_rms_mm"], "geometric_mm": geo["aligned_rms_mm"],
            "workspace_mm": ws["aligned_rms_mm"], "workspace_max_mm": ws["aligned_max_mm"],
            "predicted_mm": predicted, "predicted_ws_mm": float(predicted_ws or 0.0),
            "m7_held_mm": physical_error(m7, *physical["held"])["aligned_rms_mm"],
            "m7_workspace_mm": ws7["aligned_rms_mm"], "m7_workspace_max_mm": ws7["aligned_max_mm"],
            "cell_s": cell, "wall_s": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--n", type=int, default=80)
    ap.add_argument("--configurations", type=int, default=1,
                    help="arm configurations per candidate touch target")
    ap.add_argument("--rig", default=str(ROOT / "configs/rigs/twin.yaml"))
    args = ap.parse_args()
    rig = load_rig(args.rig)
    assert rig.twin is not None
    nominal = load_robot(ROOT / rig.twin["robot"])
    gauge = load_gauge(ROOT / rig.twin["gauge"])
    held = reference_candidates(nominal, gauge, seed=1000, per_face=60)
    ws = rig.accuracy.poses(nominal, fixture_boxes(gauge))
    cell = tracker(rig)
    physical = {"held": (held.q, cell.measure(held.q)[0]),
                "workspace": (ws, cell.measure(ws)[0])}
    print(f"held-out evaluation: {len(held)} feasible touch poses (seed 1000); workspace: "
          f"{rig.accuracy.describe()}; true error against the twin's physical stylus")
    cases = [("aligned", args.n, "workspace"), ("aligned", args.n, "touches"),
             ("random", 2 * args.n, "workspace"), ("random", args.n, "workspace")]
    results: dict[str, list[dict[str, float]]] = {}
    for design, n, at in cases:
        key = f"{design} {n}" + (f" @{at}" if design == "aligned" else "")
        for seed in range(args.seeds):
            r = run(design, n, seed + 1, Path(args.rig), held.q, held.reading + 0.0055,
                    physical, design_at=at, configurations=args.configurations)
            results.setdefault(key, []).append(r)
            print(f"{key:20s} seed {seed + 1}: ok {r['ok']:3.0f}, faults {r['faults']:2.0f}, "
                  f"rejected {r['rejected']:.0f}, "
                  f"LM: physical aligned {r['aligned_mm']:.4f} mm (geometric "
                  f"{r['geometric_mm']:.4f}, predicted {r['predicted_mm']:.4f}), workspace "
                  f"{r['workspace_mm']:.4f} RMS / {r['workspace_max_mm']:.4f} max "
                  f"(predicted {r['predicted_ws_mm']:.4f}); SCKF+LM: held-out "
                  f"{r['m7_held_mm']:.4f}, workspace {r['m7_workspace_mm']:.4f} RMS / "
                  f"{r['m7_workspace_max_mm']:.4f} max; cell {r['cell_s']:.0f} s, wall "
                  f"{r['wall_s']:.1f} s", flush=True)
    print("\nmedians over the seeds (mm; worst seed by workspace RMS in brackets)\n")
    print("| program | ok | LM held-out | LM workspace RMS / max | SCKF+LM held-out | "
          "SCKF+LM workspace RMS / max | predicted workspace | cell time (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for key, rs in results.items():
        def med(k: str, rs: list[dict[str, float]] = rs) -> float:
            return statistics.median(r[k] for r in rs)
        worst = max(range(len(rs)), key=lambda i: rs[i]["m7_workspace_mm"])
        print(f"| {key} | {med('ok'):.0f} | {med('aligned_mm'):.4f} | "
              f"{med('workspace_mm'):.3f} / {med('workspace_max_mm'):.3f} | "
              f"{med('m7_held_mm'):.4f} | {med('m7_workspace_mm'):.3f} / "
              f"{med('m7_workspace_max_mm'):.3f} (seed {worst + 1}: "
              f"{rs[worst]['m7_workspace_mm']:.3f} / {rs[worst]['m7_workspace_max_mm']:.3f}) | "
              f"{med('predicted_ws_mm'):.4f} | {med('cell_s'):.0f} |")

if __name__ == "__main__":
    main()
