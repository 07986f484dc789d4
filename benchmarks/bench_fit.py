#!/usr/bin/env python3
"""Benchmark (issue 2, acceptance 5): LM with the analytic Jacobian on 120 touches, against
scipy least_squares with a finite-difference Jacobian on the same problem, same process.

Target: <= 15 ms median and >= 3x faster than the finite-difference baseline.
Issue 12: LM with the joint compliance (c2, c3 estimated, the robot file's default)
next to LM on the rigid model (the same file without ``compliance:``), same touches,
same process; target ratio <= 2x.
Prints medians of 20 runs and the ratios. Not a test: machines here are shared and noisy.

    .venv/bin/python benchmarks/bench_fit.py [--runs 20]
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from calib.fit import fit_lm
from calib.gauge import load_gauge
from calib.identifiability import analyse
from calib.problem import Problem
from calib.robot import load_robot
from calib.synthetic import make_scenario

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    args = ap.parse_args()
    robot = load_robot(ROOT / "configs/robots/hsr_jr680.yaml")
    gauge = load_gauge(ROOT / "configs/gauges/plate_block_angles.yaml")
    comp = robot.compliance
    assert comp is not None, "the JR680 file carries compliance entries"
    # touches of a truth that sags like the default twin (c = 1 / stiffness)
    sagging = replace(robot, compliance=replace(
        comp, c=1.0 / np.array([2.0e7, 2.0e7, 1.0e7, 2.0e6, 2.0e6, 1.0e6])))
    sc = make_scenario(sagging, gauge, n_train=120, n_test=0, seed=1)
    # the model: the file with c2, c3 switched on as its comment says
    on = replace(robot, compliance=replace(
        comp, estimate=(False, True, True, False, False, False)))
    problem = Problem(on, gauge, sc.samples, noise=5e-6)
    ident = analyse(problem)
    rigid = Problem(replace(robot, compliance=None), gauge, sc.samples, noise=5e-6)
    ident_rigid = analyse(rigid)
    basis, idx = ident.basis, problem.space.free_index
    sig = problem.space.sigma[idx]

    def fun(w: np.ndarray) -> np.ndarray:
        x = problem.space.x_from_z(basis @ w)
        return np.concatenate([problem.residuals(x) / problem.noise, basis @ w])

    def fd_fit() -> np.ndarray:
        return least_squares(fun, np.zeros(basis.shape[1]), method="lm", jac="2-point",
                             xtol=1e-10, ftol=1e-10, gtol=1e-10).x

    lm_t, fd_t, ident_t, rigid_t = [], [], [], []
    for _ in range(args.runs):
        t = time.perf_counter()
        fit = fit_lm(problem, ident=ident, noise=problem.noise)
        lm_t.append(time.perf_counter() - t)
        t = time.perf_counter()
        fit_rigid = fit_lm(rigid, ident=ident_rigid, noise=rigid.noise)
        rigid_t.append(time.perf_counter() - t)
        t = time.perf_counter()
        w_fd = fd_fit()
        fd_t.append(time.perf_counter() - t)
        t = time.perf_counter()
        analyse(problem)
        ident_t.append(time.perf_counter() - t)
    same = np.abs(problem.space.x_from_z(basis @ w_fd) - fit.x)[idx] / sig
    lm_med, fd_med = statistics.median(lm_t), statistics.median(fd_t)
    print(f"touches: {len(sc.samples)}, estimated parameters: {len(idx)}, rank: {ident.rank}")
    print(f"LM analytic Jacobian : median {lm_med * 1e3:7.2f} ms over {args.runs} runs "
          f"({fit.iterations} iterations, {fit.nfev} evaluations)")
    print(f"LM finite differences: median {fd_med * 1e3:7.2f} ms over {args.runs} runs")
    print(f"ratio (FD / analytic): {fd_med / lm_med:.1f}x   target: <= 15 ms and >= 3x")
    rigid_med = statistics.median(rigid_t)
    print(f"LM rigid model       : median {rigid_med * 1e3:7.2f} ms over {args.runs} runs "
          f"({fit_rigid.iterations} iterations, {len(rigid.space.free_index)} parameters)")
    print(f"ratio (compliance / rigid): {lm_med / rigid_med:.2f}x   target: <= 2x")
    print(f"identifiability analysis: median {statistics.median(ident_t) * 1e3:.2f} ms")
    print(f"max difference of the two solutions: {same.max():.2e} prior sigmas")


if __name__ == "__main__":
    main()
