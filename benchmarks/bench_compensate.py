"""Compensation time of a whole program: the batched solve against a per-pose loop.

    .venv/bin/python benchmarks/bench_compensate.py [--runs 3] [--poses 1000] [--seed 1]
        [--cartesian]

Issue 13's acceptance: compensating a whole 1,000-pose program takes <= 2 s. The poses
are a program-like spread on the JR680: uniform within the joint limits less 10 deg,
kept off the singularities (|sin(theta5 + q5)| > 0.2, the smallest singular value of the flange
Jacobian above 0.05). The calibrated model is the nominal perturbed as the synthetic
truth is (:func:`calib.synthetic.perturb_robot`, 2-4 mm at the tool) with a joint
compliance of 0.05-1 urad/(N m), so the sag is undone too.

Both sides run :func:`calib.model.compensate_joints` (the solve the ``dialcal
compensate`` command runs) in one process: once on all poses in one batch, once one pose
per call. Prints the median wall and CPU time of each over ``--runs``, their ratio,
whether both gave the same joint targets, and whether the 2 s target is met.

With ``--cartesian`` both sides run :func:`calib.model.compensate_poses` instead (what
``dialcal compensate --poses`` runs) on the tool frames of the same poses, solved from
scratch in the default arm configuration; it also prints how many answers came out in
each configuration (:mod:`calib.configuration`) beside the configurations the poses
were made in.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from rich.console import Console

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calib.configuration import configuration, describe  # noqa: E402
from calib.kinematics import FloatArray, geometric_jacobian  # noqa: E402
from calib.model import compensate_joints, compensate_poses, tool_frames  # noqa: E402
from calib.robot import Robot, load_robot  # noqa: E402
from calib.synthetic import perturb_robot  # noqa: E402

TARGET_S = 2.0
"""Issue 13: a whole 1,000-pose program compensated within 2 s."""
TARGET_POSES = 1000
ROBOT = ROOT / "configs" / "robots" / "hsr_jr680.yaml"
COMPLIANCE = np.array([0.05, 0.05, 0.1, 0.5, 0.5, 1.0]) * 1e-6
"""Joint compliance of the calibrated model, rad/(N m)."""
MARGIN = float(np.radians(10.0))


@dataclass(frozen=True)
class Result:
    """Median times (s) of the batched and the per-pose solve, and their agreement."""

    n_poses: int
    runs: int
    batched_s: float
    loop_s: float
    batched_cpu_s: float
    loop_cpu_s: float
    ok_batched: int
    ok_loop: int
    max_q_difference_rad: float
    configurations: dict[str, tuple[int, int]] | None = None
    """--cartesian: per configuration, (answers in it, poses made in it)."""

    @property
    def ratio(self) -> float:
        return self.loop_s / self.batched_s

    @property
    def per_1000_s(self) -> float:
        """The batched time scaled to 1,000 poses (s)."""
        return self.batched_s * TARGET_POSES / self.n_poses


def models() -> tuple[Robot, Robot]:
    """The nominal JR680 and a calibrated one (perturbed, compliant)."""
    nominal = load_robot(ROBOT)
    assert nominal.compliance is not None
    cal = perturb_robot(nominal, np.random.default_rng(3))
    return nominal, replace(cal, compliance=replace(nominal.compliance, c=COMPLIANCE))


def program_poses(robot: Robot, n: int, seed: int) -> FloatArray:
    """``n`` joint targets (n, 6) rad of a program-like spread (see the module)."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.joint_limits[:, 0] + MARGIN, robot.joint_limits[:, 1] - MARGIN
    kept: list[FloatArray] = []
    count = 0
    while count < n:
        q = rng.uniform(lo, hi, (4 * n, 6))
        _, jac = geometric_jacobian(robot.kin_vector(), q)
        ok = ((np.abs(np.sin(q[:, 4] + robot.dh[4, 0])) > 0.2)
              & (np.linalg.svd(jac, compute_uv=False)[:, -1] > 0.05))
        kept.append(q[ok])
        count += int(ok.sum())
    return np.vstack(kept)[:n]


def measure(n_poses: int = TARGET_POSES, runs: int = 3, seed: int = 1,
            cartesian: bool = False) -> Result:
    """Time both ways ``runs`` times on ``n_poses`` poses (medians)."""
    nominal, cal = models()
    q = program_poses(nominal, n_poses, seed)
    frames = tool_frames(nominal, q)

    def solve(k: slice) -> tuple[FloatArray, np.ndarray]:
        c = (compensate_poses(cal, nominal, frames[k]) if cartesian
             else compensate_joints(cal, nominal, q[k]))
        return c.q, c.ok

    def batched() -> tuple[FloatArray, np.ndarray]:
        return solve(slice(0, n_poses))

    def loop() -> tuple[FloatArray, np.ndarray]:
        out = [solve(slice(k, k + 1)) for k in range(n_poses)]
        return np.vstack([c[0] for c in out]), np.concatenate([c[1] for c in out])

    times: dict[str, list[tuple[float, float]]] = {"batched": [], "loop": []}
    answers: dict[str, tuple[FloatArray, np.ndarray]] = {}
    for _ in range(runs):
        for name, fn in (("batched", batched), ("loop", loop)):
            wall, cpu = time.perf_counter(), time.process_time()
            answers[name] = fn()
            times[name].append((time.perf_counter() - wall, time.process_time() - cpu))
    qb, okb = answers["batched"]
    ql, okl = answers["loop"]

    def med(name: str, i: int) -> float:
        return statistics.median(t[i] for t in times[name])

    counts = None
    if cartesian:
        got, made = describe(configuration(cal, qb)), describe(configuration(nominal, q))
        counts = {name: (got.count(name), made.count(name))
                  for name in sorted(set(got) | set(made), key=lambda w: -got.count(w))}
    return Result(n_poses, runs, med("batched", 0), med("loop", 0), med("batched", 1),
                  med("loop", 1), int(np.sum(okb)), int(np.sum(okl)),
                  float(np.max(np.abs(qb - ql))), counts)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--poses", type=int, default=TARGET_POSES)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--cartesian", action="store_true",
                   help="time compensate_poses (tool frames, from scratch) instead")
    args = p.parse_args(argv)
    console = Console(highlight=False)
    r = measure(args.poses, args.runs, args.seed, args.cartesian)
    what = "compensate_poses" if args.cartesian else "compensate_joints"
    console.print(f"{what} on {r.n_poses} program-like poses (JR680, perturbed "
                  f"and compliant), median of {r.runs} runs, one process:")
    console.print(f"  batched:  wall {r.batched_s:.3f} s  cpu {r.batched_cpu_s:.3f} s  "
                  f"({r.ok_batched} ok)")
    console.print(f"  per pose: wall {r.loop_s:.3f} s  cpu {r.loop_cpu_s:.3f} s  "
                  f"({r.ok_loop} ok)")
    console.print(f"  ratio {r.ratio:.1f}x; largest joint difference between the two "
                  f"{r.max_q_difference_rad:.2g} rad")
    if r.configurations is not None:
        console.print("  arm configurations: answers (poses made in it)")
        for name, (got, made) in r.configurations.items():
            console.print(f"    {name:18s} {got:5d} ({made})")
    met = r.per_1000_s <= TARGET_S
    console.print(f"target: a 1,000-pose program in <= {TARGET_S:g} s: batched "
                  f"{r.per_1000_s:.3f} s per 1,000 poses: {'met' if met else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
