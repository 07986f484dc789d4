"""Batched IK (calib.ik) and batched path clearance: the same answers as one pose at a
time, with the work following the slow rows (issue 11 item 18)."""

from __future__ import annotations

from collections.abc import Callable
from unittest import mock

import numpy as np
import pytest

from calib import clearance as cl
from calib import ik
from calib.errors import DialcalError
from calib.kinematics import FloatArray, flange, geometric_jacobian
from calib.poses import standoff
from calib.robot import Robot
from calib.targets import draw_touch_targets
from tests.conftest import gauge


def _counting() -> tuple[list[int], Callable[[FloatArray, FloatArray],
                                             tuple[FloatArray, FloatArray]]]:
    rows: list[int] = []

    def spy(kin: FloatArray, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        rows.append(int(np.atleast_2d(q).shape[0]))
        return geometric_jacobian(kin, q)
    return rows, spy


def test_converged_rows_stop_costing(jr680: Robot) -> None:
    """99 reachable poses and one 10 m away: the far pose (and any that stalls) alone
    runs to the iteration limit. Stepping every row until all converge (the loop before) evaluates
    100 x 80 = 8000 Jacobians; freezing converged rows needs a few per reachable pose."""
    rng = np.random.default_rng(3)
    q_true = rng.uniform(-1.0, 1.0, (100, 6))
    q_true[:, 4] = rng.uniform(0.5, 1.5, 100)        # off the wrist singularity
    target = flange(jr680.kin_vector(), q_true).copy()
    target[-1, :3, 3] += 10.0
    rows, spy = _counting()
    with mock.patch.object(ik, "geometric_jacobian", spy):
        q, ok = ik.solve_ik(jr680.kin_vector(), target, q_true + 0.05)
    assert ok[:-1].sum() >= 95 and not ok[-1]
    assert len(rows) == 80
    # a few iterations per converged pose, the limit for each pose that does not
    assert sum(rows) < ok.sum() * 15 + (~ok).sum() * 80, sum(rows)
    err = ik.pose_error(target[ok], flange(jr680.kin_vector(), q[ok]))
    assert np.linalg.norm(err, axis=1).max() < 1e-9


def test_touch_ik_is_the_first_acceptable_seed_pose_by_pose(jr680: Robot) -> None:
    """Seed sets tried only on the poses not yet solved give, pose by pose, what solving
    each pose alone with every seed set and taking the first acceptable one gives."""
    g = gauge("plate_block_angles")
    target, _, seeds = draw_touch_targets(jr680, g, g.ids[0], 40, np.random.default_rng(5))
    q, found = ik.solve_touch_ik(jr680, target, seeds)
    assert 0 < found.sum() < found.size or found.all()
    kin = jr680.kin_vector()
    for m in range(target.shape[0]):
        ref = None
        for k in range(seeds.shape[0]):
            s = seeds[k, m].copy()
            s[0] = np.arctan2(target[m, 1, 3], target[m, 0, 3])
            qk, ok = ik.solve_ik(kin, target[m:m + 1], s[None])
            qk = (qk + np.pi) % (2 * np.pi) - np.pi
            if ok[0] and jr680.within_limits(qk)[0] and abs(np.sin(qk[0, 4])) > 0.05:
                ref = qk[0]
                break
        assert found[m] == (ref is not None), m
        if ref is not None:
            np.testing.assert_allclose(q[m], ref, atol=1e-6)


def test_unreachable_standoff_is_an_ik_error(jr680: Robot) -> None:
    with pytest.raises(ik.IKError) as err:
        standoff(jr680, np.zeros((1, 6)), 10.0)
    assert isinstance(err.value, DialcalError)


def test_path_clearance_samples_each_move_for_its_own_length(jr680: Robot) -> None:
    """One long move beside 50 short ones: each move sampled at most 2 deg apart, so the
    short ones cost a few poses each, not the long one's count; the clearances agree with
    each move checked alone."""
    g = gauge("plate_block_angles")
    boxes = cl.fixture_boxes(g)
    rng = np.random.default_rng(2)
    q0 = rng.uniform(-0.5, 0.5, (51, 6)) + np.array([0, 0.3, 0, 0, 1.2, 0])
    q1 = q0 + rng.uniform(-0.01, 0.01, (51, 6))
    q1[0] = q0[0] + np.array([2.0, 0.0, 0.0, 0.0, 0.0, 0.0])        # 115 deg on joint 1
    seen: list[int] = []
    real = cl.clearance

    def spy(robot: Robot, q: FloatArray, b: list[cl.Box], *,
            tool_skip: np.ndarray | None = None, tool_min: float = 0.0,
            tip: bool = False) -> FloatArray:
        seen.append(int(np.atleast_2d(q).shape[0]))
        return real(robot, q, b, tool_skip=tool_skip, tool_min=tool_min, tip=tip)
    with mock.patch.object(cl, "clearance", spy):
        c = cl.path_clearance(jr680, q0, q1, boxes)
    assert seen == [int(np.ceil(2.0 / np.radians(2.0))) + 1 + 50 * 3]
    alone = [cl.path_clearance(jr680, q0[k:k + 1], q1[k:k + 1], boxes)[0] for k in range(51)]
    np.testing.assert_allclose(c, alone, atol=1e-12)
    # and the long move is sampled finely: its minimum is no more than the coarse
    # 5-point estimate
    s = np.linspace(0.0, 1.0, 5)[:, None]
    coarse = real(jr680, q0[0] + s * (q1[0] - q0[0]), boxes).min()
    assert c[0] <= coarse + 1e-12


def test_the_planning_benchmark_stands_in_for_path_clearance_with_the_tip(
        jr680: Robot) -> None:
    """``benchmarks/bench_plan.py`` times the planner with its ``_old_path_clearance``
    patched in for :func:`calib.clearance.path_clearance`; the planner's transits pass
    ``tip=True`` (0a93068), which the stand-in refused (TypeError: the benchmark the
    README names did not run). It takes ``tip`` and gives the same clearances."""
    import importlib.util

    from tests.conftest import ROOT

    spec = importlib.util.spec_from_file_location(
        "bench_plan", ROOT / "benchmarks" / "bench_plan.py")
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    boxes = cl.fixture_boxes(gauge("plate_block_angles"))
    rng = np.random.default_rng(3)
    q0 = rng.uniform(-0.5, 0.5, (20, 6)) + np.array([0, 0.3, 0, 0, 1.2, 0])
    q1 = q0 + rng.uniform(-0.3, 0.3, (20, 6))
    old = {tip: bench._old_path_clearance(jr680, q0, q1, boxes, tip=tip)
           for tip in (False, True)}
    for tip, c in old.items():
        # the old sampling is at least as fine as the new (2 deg on the longest move)
        np.testing.assert_allclose(c, cl.path_clearance(jr680, q0, q1, boxes, tip=tip),
                                   atol=2e-3)
    assert np.any(old[True] < old[False])
