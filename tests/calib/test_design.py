"""Optimal design of a touch program, the planner's collision geometry, and the
gross-error screening of a fit."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from calib.clearance import clearance, clearance_matrix, fixture_boxes, link_segments
from calib.design import Candidates, candidate_touches, check_program, greedy_design
from calib.fit import fit_lm, screen_outliers
from calib.metrics import position_error
from calib.problem import Problem
from calib.robot import Robot
from calib.samples import Samples
from calib.synthetic import Truth, make_truth, true_readings
from tests.conftest import fd_rows, gauge, part, scenario

EMPTY = Samples(np.array([], dtype=str), np.array([], dtype=str), np.zeros((0, 6)), np.zeros(0))


def _as_samples(truth: Truth, c: Candidates, rng: np.random.Generator) -> Samples:
    r = true_readings(truth, c.face, c.q, rng, noise=1e-6, repeatability=1.5e-6)
    return Samples(np.array([f"s{i:03d}" for i in range(len(c))]), c.face, c.q, r)


def test_designed_80_touches_match_160_random_ones(jr680: Robot) -> None:
    """The issue's target on synthetic data (the twin's figures are in
    benchmarks/design_study.py): 80 touches chosen by the aligned-error design reach
    the true accuracy of 160 drawn at random from the same candidates. Pooled over 3
    truths (one held-out set is a single draw); the design must also predict better
    than 80 random touches."""
    g = gauge("plate_block_angles")
    errs: dict[str, list[float]] = {"design": [], "random160": []}
    for seed in range(3):
        rng = np.random.default_rng(seed)
        truth = make_truth(jr680, g, rng)
        cand = candidate_touches(jr680, g, 100, rng, preload=(0.003, 0.008))
        held = candidate_touches(jr680, g, 30, np.random.default_rng(100 + seed),
                                 preload=(0.003, 0.008))
        held_r = true_readings(truth, held.face, held.q)
        prob = Problem(jr680, g, EMPTY, noise=1.5e-6)
        d = greedy_design(prob, cand, 80)
        assert len(set(d.picks)) == 80
        assert d.history[-1] <= min(d.history[:-1]) + 1e-12  # the exchange never worsens
        rand80 = rng.choice(len(cand), 80, replace=False)
        pred_design = check_program(prob, cand.subset(np.array(d.picks)).samples())
        pred_rand = check_program(prob, cand.subset(rand80).samples())
        assert pred_design.predicted_aligned_mm < pred_rand.predicted_aligned_mm
        for key, idx in (("design", np.array(d.picks)),
                         ("random160", rng.choice(len(cand), 160, replace=False))):
            s = _as_samples(truth, cand.subset(idx), rng)
            p = Problem(jr680, g, s, noise=1.5e-6)
            fit = fit_lm(p)
            e = position_error(p.robot_at(fit.x), truth.robot, held.q, held_r)
            errs[key].append(e["aligned_rms_mm"])
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in errs.items()}
    assert rms["design"] <= 1.2 * rms["random160"], (rms, errs)


def test_design_d_criterion_spreads_touches_over_faces(jr680: Robot) -> None:
    g = gauge("plate_block_angles")
    cand = candidate_touches(jr680, g, 60, np.random.default_rng(1))
    d = greedy_design(Problem(jr680, g, EMPTY), cand, 60, criterion="D")
    faces = cand.face[np.array(d.picks)]
    assert set(faces) == set(g.ids)          # the scale pair and every face are used


def test_d_design_takes_the_best_touch_at_every_step_and_beats_random_programs(
        jr680: Robot) -> None:
    """Issue 11 item 13: 'log det grows with every touch' holds for any picks. Here the
    information is recomputed from central differences of the residuals
    (tests.conftest.fd_rows), and by brute force over every candidate: each of the first
    picks must be the candidate that raises log det(I + J_S^T J_S) most given the
    earlier ones (a greedy that scored the candidates against a stale posterior, or
    the prior alone, picks others), the history must be that log det, and the 20-touch
    design must beat each of 200 random 20-touch programs from the same candidates."""
    g = gauge("plate_block_angles")
    cand = candidate_touches(jr680, g, 40, np.random.default_rng(1))
    prob = Problem(jr680, g, EMPTY)
    d = greedy_design(prob, cand, 20, criterion="D")
    rows = fd_rows(prob.with_samples(cand.samples()), prob.space.nominal)
    j, jc = rows[:len(cand)], rows[len(cand):]
    base = np.eye(j.shape[1]) + jc.T @ jc

    def logdet(picks: list[int]) -> float:
        return float(np.linalg.slogdet(base + j[picks].T @ j[picks])[1])

    for step in range(6):
        before = d.picks[:step]
        gains = [logdet([*before, c]) if c not in before else -np.inf for c in range(len(cand))]
        assert d.picks[step] == int(np.argmax(gains)), (step, d.picks[step], np.argmax(gains))
    want = [logdet(d.picks[:k + 1]) for k in range(len(d.picks))]
    np.testing.assert_allclose(d.history, want, rtol=1e-6)
    rng = np.random.default_rng(7)
    best_random = max(logdet(list(rng.choice(len(cand), 20, replace=False)))
                      for _ in range(200))
    assert logdet(d.picks) > best_random, (logdet(d.picks), best_random)


def test_check_program_names_what_a_one_face_program_loses(jr680: Robot) -> None:
    g = gauge("plate_block_angles")
    cand = candidate_touches(jr680, g, 40, np.random.default_rng(2))
    prob = Problem(jr680, g, EMPTY)
    from calib.identifiability import analyse

    ref = analyse(prob.with_samples(cand.samples()))
    plate = cand.subset(np.flatnonzero(cand.face == "plate"))
    chk = check_program(prob, plate.samples(), ref)
    assert chk.missing and chk.ident.rank < ref.rank
    assert any("scale" in m for m in chk.missing), chk.missing
    assert not check_program(prob, cand.samples(), ref).missing


def test_planner_geometry_agrees_with_the_twins_contacts() -> None:
    """One source of shapes: where calib.clearance says the arm or the indicator is
    more than 2 mm into a fixture box, MuJoCo reports a link-fixture contact, and where
    it says more than 2 mm clear, none (the twin's geoms are built from the same
    functions, at the true poses). Poses with a capsule's axis inside a box are left
    out: MuJoCo's capsule-box test can miss a capsule pushed right through a thin box
    (seen here), which a session never reaches (the twin stops at the first contact)."""
    import mujoco

    from calib.robot import load_robot
    from sim.profile import load_profile
    from sim.twin import Twin
    from tests.conftest import ROBOT, ROOT

    g = gauge("plate_block_angles")
    nominal = load_robot(ROBOT)
    twin = Twin(nominal, g, load_profile(ROOT / "configs/twins/geometric-only.yaml"), seed=4)
    rng = np.random.default_rng(4)
    cand = candidate_touches(nominal, g, 40, rng)
    q = cand.q + rng.normal(0, np.radians(6), cand.q.shape)   # some into the fixture
    boxes = fixture_boxes(g, twin.truth.planes)
    c = clearance(twin.truth.robot, q, boxes)
    _, _, radii = link_segments(twin.truth.robot, q[:1])
    deep = np.any(clearance_matrix(twin.truth.robot, q, boxes)
                  <= -radii[None, :, None] + 1e-9, axis=(1, 2))
    hit = np.zeros(q.shape[0], dtype=bool)
    for k in range(q.shape[0]):
        twin.data.qpos[:6] = q[k]
        mujoco.mj_forward(twin.model, twin.data)
        hit[k] = twin._link_collision() is not None
    sure = (np.abs(c) > 0.002) & ~deep
    assert np.sum(sure & (c < 0)) >= 5 and np.sum(sure & (c > 0)) >= 10
    np.testing.assert_array_equal(hit[sure], (c < 0)[sure])


def test_screening_rejects_a_touch_off_the_edge_and_nothing_else() -> None:
    sc = scenario("plate_block_angles", 3)
    train = part(sc.samples, "train")
    prob = Problem(sc.nominal, sc.gauge, train)
    clean = screen_outliers(prob)
    assert clean.rejected == ()                  # 6 sigma: no false alarm in 160 touches
    bad = train.reading.copy()
    bad[17] -= 0.4e-3   # what a ball slipping off the block's edge reads
    got = screen_outliers(prob.with_samples(Samples(train.sample_id, train.face, train.q, bad)))
    assert [r[0] for r in got.rejected] == [str(train.sample_id[17])]
    assert len(got.kept) == len(train) - 1


def test_screening_rejects_a_contact_whole_and_counts_its_budget_in_contacts() -> None:
    """Samples that say their contact (several stops of one contact): a gross error
    repeated in every stop of a contact (a ball on a block's edge reads the same wrong
    point each time) goes with all its stops once its worst is found, the good contacts
    stay, and the budget is 5 % of the contacts (here 2 of 40), not of the touches."""
    sc = scenario("plate_block_angles", 3)
    train = part(sc.samples, "train").subset(np.arange(160))
    contact = np.array([f"c{k // 4:02d}" for k in range(160)])     # 40 contacts of 4
    bad = train.reading.copy()
    bad[8:12] -= 0.7e-3                  # contact c02: every stop 0.7 mm off
    bad[100:104] += 1.9e-3               # contact c25
    bad[41] -= 0.4e-3                    # one stop of c10: a single gross reading
    prob = Problem(sc.nominal, sc.gauge, replace(train, reading=bad, contact=contact))
    ids = train.sample_id
    got = screen_outliers(prob, max_fraction=0.075)          # 3 of 40 contacts
    gone = {r[0] for r in got.rejected}
    assert gone == {str(i) for i in (*ids[8:12], *ids[100:104], *ids[40:44])}, sorted(gone)
    # the worst touch of each contact has its score, its mates none (NaN)
    scored = [r for r in got.rejected if not np.isnan(r[2])]
    assert len(scored) == 3 and all(r[2] > 6 for r in scored)
    # the default budget, 5 % of 40 contacts = 2: the worst two contacts, whole
    got = screen_outliers(prob)
    assert {r[0] for r in got.rejected} == {str(i) for i in (*ids[8:12], *ids[100:104])}
    # without the contact column each touch counts: 5 % of 160 = 8 touches, one at a time
    flat = screen_outliers(prob.with_samples(replace(train, reading=bad)))
    assert len(flat.rejected) == 8 and all(not np.isnan(r[2]) for r in flat.rejected)


def test_screening_of_few_contacts_may_still_reject_one() -> None:
    """16 contacts of 10 stops (a 160-touch session): 5 % of the contacts is none, so a
    contact 0.7 mm off in every stop (a ball on a block's edge) stayed in the fit and
    nothing said so; the budget of a screening by contact is at least one contact."""
    sc = scenario("plate_block_angles", 3)
    train = part(sc.samples, "train").subset(np.arange(160))
    contact = np.array([f"c{k // 10:02d}" for k in range(160)])
    bad = train.reading.copy()
    bad[20:30] -= 0.7e-3
    got = screen_outliers(Problem(sc.nominal, sc.gauge,
                                  replace(train, reading=bad, contact=contact)))
    assert {r[0] for r in got.rejected} == {str(i) for i in train.sample_id[20:30]}
