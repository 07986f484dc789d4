"""Design evaluation poses (issue 11 item 11): ``greedy_design(eval_q=...)`` without
``eval_reading`` once raised (the candidates' readings, of the wrong length, were used
for the evaluation poses)."""

from __future__ import annotations

import numpy as np
import pytest

from calib.design import candidate_touches, greedy_design
from calib.errors import ProblemError
from calib.identifiability import consistent
from calib.objective import MapObjective
from calib.poses import workspace_poses
from calib.problem import Problem
from calib.robot import Robot
from calib.samples import Samples
from tests.conftest import gauge

EMPTY = Samples(np.array([], dtype=str), np.array([], dtype=str), np.zeros((0, 6)), np.zeros(0))


def test_eval_poses_without_readings_default_to_reading_zero(jr680: Robot) -> None:
    """Evaluation poses given alone are judged at reading 0 (as the workspace figures
    are): the design runs, and its criterion is the predicted aligned error at those
    poses, at reading 0, of the posterior of its picks (at consistent readings, as
    the design scores them)."""
    g = gauge("plate_block_angles")
    cand = candidate_touches(jr680, g, 15, np.random.default_rng(0), preload=(0.003, 0.008))
    prob = Problem(jr680, g, EMPTY, noise=1.5e-6)
    ws = workspace_poses(jr680, 25, seed=1)
    assert ws.shape[0] != len(cand)
    d = greedy_design(prob, cand, 40, eval_q=ws, exchange=0)
    assert len(d.picks) == 40
    given = greedy_design(prob, cand, 40, eval_q=ws, eval_reading=np.zeros(ws.shape[0]),
                          exchange=0)
    assert d.picks == given.picks and d.history == pytest.approx(given.history, rel=1e-12)
    # the figure is the predicted error of the picked program, at the workspace poses
    picked = prob.with_samples(cand.subset(np.array(d.picks)).samples())
    obj = MapObjective(consistent(picked, prob.space.nominal))
    cov, _ = obj.posterior(prob.space.nominal)
    pred = obj.predicted_error(cov, ws)["aligned_rms_mm"]
    assert d.history[-1] == pytest.approx(pred, rel=1e-3)


def test_eval_readings_of_the_wrong_length_are_refused(jr680: Robot) -> None:
    g = gauge("plate_block_angles")
    cand = candidate_touches(jr680, g, 10, np.random.default_rng(0), preload=(0.003, 0.008))
    prob = Problem(jr680, g, EMPTY, noise=1.5e-6)
    ws = workspace_poses(jr680, 25, seed=1)
    with pytest.raises(ProblemError, match=r"eval_reading has shape \(3,\), expected \(25,\)"):
        greedy_design(prob, cand, 10, eval_q=ws, eval_reading=np.zeros(3))
