"""Planning time of the main job's program: today's batched IK against the loop before it.

    .venv/bin/python benchmarks/bench_plan.py [--runs 3] [--touches 800] [--stops 10] [--seed 1]

Times :func:`rig.program.generate_program` on the twin rig (JR680, the shipped gauge and
workspace) as the main job calls it, in one process: once as it is, once with the
planning of issue 11 before item 18 patched back in (kept below, verbatim in effect):

- IK iterated every row of a batch for all 80 iterations until *every* row converged,
  and solved all six seed sets of each face for every target (``_old_solve_ik``,
  ``_old_solve_touch_ik``), one batch per face (``_old_candidates``);
- feasibility checked the workspace one candidate and one move at a time, and the
  travel and approach clearance on every candidate, also those already rejected
  (``_old_feasible``), sampling every move of a batch as finely as its longest move
  needed (``_old_path_clearance``).

Prints the median wall and CPU time of each and the ratio, and whether both chose the
same number of touches; then the same for the whole planning stage of the main job
(:func:`rig.runner.plan`: generate, reload and check, with the reference candidates).
The clearance of a single pose is today's in both (the old distance kernel differed
only in taking a square root before the minimum), so the ratio understates the change
a little.
"""

from __future__ import annotations

import argparse
import io
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from unittest import mock

import numpy as np
from rich.console import Console

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calib.clearance import Box, clearance, fixture_boxes  # noqa: E402
from calib.design import Candidates  # noqa: E402
from calib.gauge import Gauge, load_gauge  # noqa: E402
from calib.ik import pose_error  # noqa: E402
from calib.kinematics import FloatArray, geometric_jacobian  # noqa: E402
from calib.robot import Robot, load_robot  # noqa: E402
from calib.targets import draw_touch_targets  # noqa: E402
from rig import program, runner  # noqa: E402
from rig.config import RigConfig, load_rig  # noqa: E402
from rig.safety import Workspace  # noqa: E402


def _old_solve_ik(kin: FloatArray, target: FloatArray, seeds: FloatArray, iters: int = 80,
                  tol: float = 1e-9) -> tuple[FloatArray, np.ndarray]:
    """The IK before: every row stepped each iteration until all rows converged."""
    q = seeds.copy()
    err = np.full(q.shape[0], np.inf)
    for _ in range(iters):
        t, jac = geometric_jacobian(kin, q)
        e = pose_error(target, t)
        err = np.linalg.norm(e, axis=1)
        if np.all(err < tol):
            break
        jjt = jac @ np.swapaxes(jac, 1, 2) + 1e-4 * np.eye(6)
        dq = np.einsum("nji,nj->ni", jac, np.linalg.solve(jjt, e[..., None])[..., 0])
        step = np.linalg.norm(dq, axis=1, keepdims=True)
        q = q + dq * np.minimum(1.0, 0.5 / np.maximum(step, 1e-12))
    return q, err < tol


def _old_solve_touch_ik(nominal: Robot, target: FloatArray, seeds: FloatArray
                        ) -> tuple[FloatArray, np.ndarray]:
    """All K seed sets solved for every pose, then the first acceptable one taken."""
    n_seeds, m = seeds.shape[0], target.shape[0]
    seeds = seeds.copy()
    seeds[..., 0] = np.arctan2(target[:, 1, 3], target[:, 0, 3])
    q_all, ok = _old_solve_ik(nominal.kin_vector(), np.tile(target, (n_seeds, 1, 1)),
                              seeds.reshape(-1, 6))
    q_all = (q_all + np.pi) % (2 * np.pi) - np.pi
    ok &= nominal.within_limits(q_all)
    ok &= np.abs(np.sin(q_all[:, 4])) > 0.05
    ok = ok.reshape(n_seeds, m)
    q_all = q_all.reshape(n_seeds, m, 6)
    first = np.argmax(ok, axis=0)
    return q_all[first, np.arange(m)], np.asarray(ok.any(axis=0))


def _old_candidates(nominal: Robot, gauge: Gauge, per_face: int, rng: np.random.Generator,
                    *, tilt_max: float = float(np.radians(40)), margin: float = 0.01,
                    small_face_margin: float = 0.003,
                    preload: tuple[float, float] = (0.0, 0.0),
                    faces: list[str] | None = None, configurations: int = 1
                    ) -> Candidates:
    """Candidates one face (one IK batch) at a time, the same draws."""
    fs, qs = [], []
    for fid in faces or list(gauge.ids):
        face = gauge.faces[gauge.index(fid)]
        small = face.size is not None and float(np.min(face.size)) < 4 * margin
        target, _, seeds = draw_touch_targets(nominal, gauge, fid, 3 * per_face, rng,
                                              tilt_max, preload=preload,
                                              margin=small_face_margin if small else margin)
        q, reach = _old_solve_touch_ik(nominal, target, seeds)
        q = q[reach][:per_face]
        fs.append(np.full(q.shape[0], fid))
        qs.append(q)
    face_ids = np.concatenate(fs)
    return Candidates(face_ids, np.concatenate(qs).reshape(-1, 6),
                      np.full(face_ids.shape[0], 0.5 * (preload[0] + preload[1])))


def _old_path_clearance(robot: Robot, q0: FloatArray, q1: FloatArray, boxes: list[Box],
                        step: float = float(np.radians(2.0)), *,
                        tool_skip: np.ndarray | None = None, tool_min: float = 0.0,
                        tip: bool = False) -> FloatArray:
    """Path clearance before: every move sampled as finely as the longest one needs
    (``tip`` as :func:`calib.clearance.path_clearance`'s: the transits pass it)."""
    q0, q1 = np.atleast_2d(q0), np.atleast_2d(q1)
    span = np.abs(q1 - q0).max(axis=1)
    k = int(max(2, np.ceil(span.max() / step) + 1)) if span.size else 2
    s = np.linspace(0.0, 1.0, k)
    path = q0[None] + s[:, None, None] * (q1 - q0)[None]       # (k, N, 6)
    skip = None if tool_skip is None else np.broadcast_to(
        tool_skip[None], (k, *tool_skip.shape)).reshape(-1, tool_skip.shape[-1])
    c = clearance(robot, path.reshape(-1, 6), boxes, tool_skip=skip,
                  tool_min=tool_min, tip=tip).reshape(k, -1)
    return np.asarray(c.min(axis=0))


def _old_feasible(nominal: Robot, gauge: Gauge, face: np.ndarray, q: FloatArray,
                  boxes: list[Box] | None = None, workspace: Workspace | None = None,
                  lift: float | FloatArray = program.LIFT
                  ) -> tuple[np.ndarray, program._Poses, dict[str, int]]:
    """Feasibility before: every check on every candidate, the workspace in a loop (the
    lift heights a program file now keeps taken as given)."""
    boxes = boxes if boxes is not None else fixture_boxes(gauge)
    p = program._poses(nominal, gauge, face, q, lift)
    lim = (nominal.within_limits(p.so) & nominal.within_limits(p.end)
           & nominal.within_limits(p.li))
    own = np.array([[b.face == f for b in boxes] for f in face]).reshape(len(face), len(boxes))
    near = program.APPROACH_CLEARANCE
    travel = program.TRAVEL_CLEARANCE
    c_touch = clearance(nominal, q, boxes, tool_skip=own, tool_min=near) >= travel
    c_travel = _old_path_clearance(nominal, p.li, p.so, boxes, tool_skip=own,
                                   tool_min=near) >= travel
    c_approach = _old_path_clearance(nominal, p.so, p.end, boxes, tool_skip=own,
                                     tool_min=near) >= program.APPROACH_CLEARANCE
    lim_ws = lim
    if workspace is not None:
        inside = np.array([all(workspace.violation(nominal, a[k], b[k]) is None
                               for a, b in ((p.li, p.so), (p.so, p.end)))
                           for k in range(q.shape[0])], dtype=bool)
        lim_ws = lim & inside
    return (lim_ws & c_touch & c_travel & c_approach, p,
            program.rejections(lim, lim_ws, c_touch, c_travel, c_approach))


def _timed(fn: Callable[[], program.Program], runs: int
           ) -> tuple[float, float, program.Program]:
    walls, cpus = [], []
    out = None
    for _ in range(runs):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    assert out is not None
    return statistics.median(walls), statistics.median(cpus), out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--touches", type=int, default=runner.DEFAULT_TOUCHES)
    ap.add_argument("--stops", type=int, default=runner.DEFAULT_STOPS)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    rig = load_rig(str(ROOT / "configs" / "rigs" / "twin.yaml"))
    assert rig.twin is not None
    nominal = load_robot(ROOT / rig.twin["robot"])
    gauge = load_gauge(ROOT / rig.twin["gauge"])

    def run() -> program.Program:
        return program.generate_program(nominal, gauge, args.touches, seed=args.seed,
                                        workspace=rig.workspace, accuracy=rig.accuracy,
                                        stops=args.stops)

    def at_touches() -> program.Program:
        """The design before issue 12 item 7: at the touch poses, one arm per target."""
        return program.generate_program(nominal, gauge, args.touches, seed=args.seed,
                                        workspace=rig.workspace, design_at="touches",
                                        configurations=1, stops=args.stops)

    def whole() -> program.Program:
        """What the main job does before the session: generate, reload, check."""
        runner.plan(nominal, gauge, touches=args.touches, seed=args.seed,
                    workspace=rig.workspace, accuracy=rig.accuracy, stops=args.stops,
                    console=Console(file=io.StringIO()))
        return program.Program([], "")

    def old(fn: Callable[[], program.Program]) -> Callable[[], program.Program]:
        def patched() -> program.Program:
            with mock.patch.object(program, "candidate_touches", _old_candidates), \
                    mock.patch.object(program, "feasible", _old_feasible), \
                    mock.patch.object(program, "path_clearance", _old_path_clearance), \
                    mock.patch("calib.poses.solve_ik", _old_solve_ik):
                return fn()
        return patched

    run()  # warm up imports and caches
    old_w, old_c, old_p = _timed(old(run), args.runs)
    new_w, new_c, new_p = _timed(run, args.runs)
    t_w, t_c, t_p = _timed(at_touches, args.runs)
    all_old_w, all_old_c, _ = _timed(old(whole), args.runs)
    all_new_w, all_new_c, _ = _timed(whole, args.runs)
    print(f"generate_program, {args.touches} touches from {new_p.n_candidates} candidates, "
          f"seed {args.seed}, median of {args.runs} runs:")
    print(f"  per-face loop (before): {old_w:6.2f} s wall {old_c:6.2f} s CPU "
          f"({len(old_p)} touches, rejected {old_p.dropped})")
    print(f"  batched (now):          {new_w:6.2f} s wall {new_c:6.2f} s CPU "
          f"({len(new_p)} touches, rejected {new_p.dropped})")
    print(f"  ratio: {old_w / new_w:.1f}x wall, {old_c / new_c:.1f}x CPU")
    print(f"  designed at the touch poses, one arm per target (before issue 12 item 7): "
          f"{t_w:6.2f} s wall {t_c:6.2f} s CPU ({len(t_p)} touches from {t_p.n_candidates} "
          "candidates)")
    print("the main job's planning (rig.runner.plan: generate, reload, check against the "
          "reference candidates):")
    print(f"  before: {all_old_w:6.2f} s wall {all_old_c:6.2f} s CPU")
    print(f"  now:    {all_new_w:6.2f} s wall {all_new_c:6.2f} s CPU")
    print(f"  ratio: {all_old_w / all_new_w:.1f}x wall, {all_old_c / all_new_c:.1f}x CPU")
    _travel(nominal, gauge, rig, args)
    return 0


def _travel(nominal: Robot, gauge: Gauge, rig: RigConfig, args: argparse.Namespace) -> None:
    """The travel of the main job's program planned for time against the same touches
    with 120 mm lifts in the nearest-neighbour order of their lift poses (the planner
    before): the planned seconds of travel, and the planning's own wall time."""
    assert rig.limits is not None
    motion = (rig.limits.speed_max, rig.limits.accel_max)
    robot = runner.within_rig_limits(nominal, rig.limits)
    prog = program.generate_program(robot, gauge, args.touches, seed=args.seed,
                                     workspace=rig.workspace, accuracy=rig.accuracy,
                                     design_at="workspace", motion=motion, stops=args.stops)
    # the travel is the contacts': a further stop of one has none
    heads = [t for t in prog.touches if not t.same_contact]
    face = np.array([t.face for t in heads])
    q = np.array([t.q_touch for t in heads])
    preload = np.array([t.preload for t in heads])
    p = program._poses(robot, gauge, face, q)
    idx = np.array(program.nearest_neighbour_order(np.zeros(6), p.li))

    def planned() -> program.Program:
        touches, _ = program.assemble(robot, gauge, face, p, preload,
                                      workspace=rig.workspace, motion=motion)
        return program.Program(touches, "planned")

    def before() -> program.Program:
        touches, _ = program.assemble(robot, gauge, face[idx], p.subset(idx), preload[idx],
                                      order=False, workspace=rig.workspace)
        return program.Program(touches, "nearest neighbour, 120 mm")

    new_w, _, new_p = _timed(planned, args.runs)
    old_w, _, old_p = _timed(before, args.runs)
    new_s, old_s = (program.planned_travel_s(x.touches, *motion) for x in (new_p, old_p))
    lifts = np.array([t.lift * 1e3 for t in new_p.touches])
    print(f"travel of the main job's {len(heads)} contacts ({len(prog)} touches, seed "
          f"{args.seed}), planned on the "
          "rig's speed and acceleration limits:")
    print(f"  nearest neighbour, 120 mm lifts (before): {old_s:6.1f} s of travel, "
          f"{sum(len(t.via) for t in old_p.touches)} via home; assembled in {old_w:.2f} s")
    print(f"  tour and lifts planned for time (now):    {new_s:6.1f} s of travel, "
          f"{sum(len(t.via) for t in new_p.touches)} via home; planned in {new_w:.2f} s")
    print(f"  ratio: {new_s / old_s:.2f}x the travel time; lifts (mm, count): "
          + ", ".join(f"{h:g} {n}" for h, n in zip(*np.unique(lifts, return_counts=True),
                                                      strict=True)))


if __name__ == "__main__":
    raise SystemExit(main())
