"""Issue 13 item 6: calibration.rrd and session.rrd carry a blueprint (the viewer opens
on the cell, the residual / reading series, the cost curves and the metric bars) whose
views all show entities the recording holds; calibration.rrd holds the error field, one
arrow per workspace pose from the nominal prediction to the calibrated one and to the
physical truth. Everything is read back from the files with Rerun's own reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.gauge import load_gauge
from calib.kinematics import stylus
from calib.model import compensate_joints, predict
from calib.poses import workspace_poses
from calib.rerun_log import (
    ARROW_COLOURS,
    ERROR_FIELD_MAGNIFY,
    RESIDUAL_RED_SIGMA,
    BlueprintView,
    log_error_field,
    open_recording,
    quat_xyzw,
    read_blueprint,
    residual_colours,
    send_blueprint,
)
from calib.robot import load_robot
from calib.samples import load_samples
from rig.cli import main, review_rrd
from rig.rerun_session import SessionLogger
from rig.store import TouchRecord
from rig.track import Tracked, save_tracked
from tests.conftest import ROOT, rrd_entities

ROBOT = ROOT / "configs" / "robots" / "hsr_jr680.yaml"
GAUGE = ROOT / "configs" / "gauges" / "plate_block_angles.yaml"
IO = ["--robot", str(ROBOT), "--gauge", str(GAUGE)]
N_WORKSPACE = 40


def _views(path: Path) -> list[BlueprintView]:
    """The blueprint's views, each checked to show an entity of the recording."""
    bp = read_blueprint(path)
    assert bp is not None, f"{path} holds no blueprint"
    assert bp.timeline == "touch"
    rows, _ = review_rrd(path)
    empty = {v.name: v.missing(list(rows)) for v in bp.views if v.missing(list(rows))}
    assert not empty, f"views on no entity: {empty}"
    return list(bp.views)


@pytest.fixture(scope="module")
def compared(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``dialcal compare --methods lm`` on a synthetic set with --truth-positions: a
    T.csv of the truth's stylus at every touch and at N_WORKSPACE workspace poses."""
    d = tmp_path_factory.mktemp("bp")
    assert main(["synth", *IO, "--out", str(d), "--n-train", "50", "--n-test", "15",
                 "--seed", "5"]) == 0
    s = load_samples(d / "samples.csv")
    truth = load_robot(d / "true_robot.yaml")
    ws = workspace_poses(load_robot(ROBOT), N_WORKSPACE, seed=11)
    q = np.vstack([s.q, ws])
    ids = np.array([*s.sample_id, *(f"workspace-{k:04d}" for k in range(N_WORKSPACE))])
    ball = stylus(truth.kin_vector(), q, np.zeros(len(q)))
    save_tracked(Tracked(ids, q, ball, ball, np.tile([1.0, 0, 0, 0], (len(q), 1))),
                 d / "T.csv")
    np.save(d / "ws.npy", ws)
    out = d / "out"
    assert main(["compare", *IO, "--samples", str(d / "samples.csv"), "--out", str(out),
                 "--methods", "lm", "--method", "lm", "--truth-positions", str(d / "T.csv"),
                 "--seed", "2"]) == 0
    return d


def test_calibration_rrd_opens_on_cell_series_costs_and_bars(compared: Path) -> None:
    """The blueprint is in calibration.rrd and every view shows something: a 3-D view of
    the cell (fixture, arm, touches), one of the error field, the held-out residual and
    reading series, the cost curves and one bar chart per metric logged."""
    rrd = compared / "out" / "calibration.rrd"
    views = _views(rrd)
    ents = rrd_entities(rrd)
    by_kind: dict[str, list[BlueprintView]] = {}
    for v in views:
        by_kind.setdefault(v.kind, []).append(v)
    cell = [v for v in by_kind["3D"] if v.includes("/cell/touches/held_out")]
    assert cell and all(cell[0].includes(e) for e in (
        "/cell/gauge/solids", "/cell/gauge/plate", "/cell/robot/arm", "/cell/touches/training"))
    assert any(v.includes("/error_field/before/truth") for v in by_kind["3D"])
    series = {v.origin for v in by_kind["TimeSeries"]}
    assert {"/fit/residuals", "/fit/readings_mm", "/fit/log10_cost", "/fit/cost"} <= series
    metrics = {e for e in ents if e.startswith("/fit/metrics/") and e != "/fit/metrics/methods"}
    assert len(metrics) >= 4
    assert {v.origin for v in by_kind["BarChart"]} == metrics
    # the touches are coloured by their residual, with the residual beside them
    n_test = int(np.sum(load_samples(compared / "samples.csv").split == "test"))
    held = ents["/cell/touches/held_out"]
    r = np.array(held["residual_mm"]) / 1e3
    assert len(held["Points3D:positions"]) == len(r) == n_test
    noise = 0.005e-3  # dialcal compare's default --noise-mm
    np.testing.assert_array_equal(
        np.array(held["Points3D:colors"], dtype=np.uint32),
        [int.from_bytes(bytes([*c, 255]), "big") for c in
         residual_colours(r, RESIDUAL_RED_SIGMA * noise)])


def test_error_field_is_one_arrow_per_workspace_pose_to_calibrated_and_truth(
        compared: Path) -> None:
    """error_field/before/calibrated: from the nominal stylus centre to the calibrated
    model's at each workspace pose of T.csv; before/truth: to T.csv's centre;
    after/calibrated: to the calibrated model at the compensated joints. Arrows are
    magnified ERROR_FIELD_MAGNIFY times, ``error_mm`` holds the true lengths."""
    rrd = compared / "out" / "calibration.rrd"
    ents = rrd_entities(rrd)
    field = [v for v in _views(rrd) if v.includes("/error_field/before/calibrated")]
    assert len(field) == 1 and field[0].kind == "3D"
    nominal = load_robot(ROBOT)
    calibrated = load_robot(compared / "out" / "robot_calibrated.yaml")
    ws = np.load(compared / "ws.npy")
    truth = stylus(load_robot(compared / "true_robot.yaml").kin_vector(), ws,
                   np.zeros(len(ws)))
    intent = predict(nominal, ws).ball
    comp = compensate_joints(calibrated, nominal, ws)
    for path, tips in (("before/calibrated", predict(calibrated, ws).ball),
                       ("before/truth", truth),
                       ("after/calibrated", predict(calibrated, comp.q).ball)):
        e = ents[f"/error_field/{path}"]
        origins, vectors = np.array(e["Arrows3D:origins"]), np.array(e["Arrows3D:vectors"])
        assert origins.shape == vectors.shape == (N_WORKSPACE, 3), path
        assert field[0].includes(f"/error_field/{path}")
        assert e["magnify"] == [ERROR_FIELD_MAGNIFY]
        np.testing.assert_allclose(origins, intent, atol=1e-9)
        np.testing.assert_allclose(origins + vectors / ERROR_FIELD_MAGNIFY, tips, atol=1e-8)
        np.testing.assert_allclose(e["error_mm"],
                                   np.linalg.norm(tips - intent, axis=1) * 1e3, atol=1e-5)
    # the field is not trivial: the nominal model is millimetres off, the fit is not
    before = np.array(ents["/error_field/before/truth"]["error_mm"])
    assert np.sqrt(np.mean(before ** 2)) > 0.5


def test_log_error_field_is_ready_for_the_validation(tmp_path: Path) -> None:
    """The function the validation calls for its after-compensation arrows: any path
    under error_field/, failed poses red, and the error-field view shows it."""
    from calib.rerun_log import error_field_view

    rrd = tmp_path / "v.rrd"
    rec = open_recording(rrd)
    o = np.array([[1.0, 0.0, 0.5], [1.2, 0.1, 0.4], [0.9, -0.2, 0.6]])
    tips = o + np.array([[1e-3, 0, 0], [0, -2e-3, 0], [0, 0, 5e-5]])
    log_error_field(rec, "after/truth", o, tips, colour=ARROW_COLOURS["truth"],
                    failed=[False, True, False], magnify=50.0)
    import rerun.blueprint as rrb

    send_blueprint(rec, rrb.Blueprint(error_field_view(fixture=None),
                                      rrb.TimePanel(timeline="touch")))
    rec.flush()
    rec.disconnect()
    e = rrd_entities(rrd)["/error_field/after/truth"]
    np.testing.assert_allclose(np.array(e["Arrows3D:vectors"]), (tips - o) * 50.0, atol=1e-12)
    np.testing.assert_allclose(e["error_mm"], [1.0, 2.0, 0.05], atol=1e-9)
    red = int.from_bytes(bytes([*ARROW_COLOURS["failed"], 255]), "big")
    assert [c == red for c in e["Arrows3D:colors"]] == [False, True, False]
    assert [v.kind for v in _views(rrd)] == ["3D"]


def _records(n: int) -> list[TouchRecord]:
    """n touch records at distinct joints: ok ones with a reading, every third one a
    'no contact' without."""
    rng = np.random.default_rng(3)
    out = []
    for k in range(n):
        ok = k % 3 != 2
        out.append(TouchRecord(k, f"t{k:04d}", "plate",
                               np.radians([0, 30, 20, 0, -40, 0]) + rng.normal(0, 0.05, 6),
                               5e-3 if ok else None, "ok" if ok else "no contact",
                               float(k)))
    return out


def test_session_rrd_opens_on_cell_readings_and_joints(tmp_path: Path) -> None:
    """session.rrd's blueprint: the cell (fixture, arm, touches) and the reading and
    joint series, every view on entities the session logged; also after a resume (the
    history replayed first)."""
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGE)
    records = _records(6)
    for name, history, new in (("s.rrd", [], records), ("resumed.rrd", records[:4],
                                                        records[4:])):
        logger = SessionLogger(tmp_path / name, nominal, gauge, history=history)
        for r in new:
            logger(r)
        logger.close()
        views = _views(tmp_path / name)
        cell = [v for v in views if v.kind == "3D"]
        assert len(cell) == 1 and all(cell[0].includes(e) for e in (
            "/session/gauge/solids", "/session/robot/arm", "/session/touches/ok",
            "/session/touches/no_contact"))
        assert {v.origin for v in views if v.kind == "TimeSeries"} == {
            "/session/reading_mm", "/session/joints"}


def test_review_lists_the_views_and_names_a_view_on_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``dialcal review`` prints the blueprint's views; a view whose origin or content
    matches no entity of the recording is shown as NOTHING (what the tests above refuse)."""
    import rerun as rr
    import rerun.blueprint as rrb

    rrd = tmp_path / "x.rrd"
    rec = open_recording(rrd)
    rec.log("fit/cost/lm", rr.Scalars(1.0))
    send_blueprint(rec, rrb.Blueprint(rrb.Horizontal(
        rrb.TimeSeriesView(name="cost", origin="/fit/cost"),
        rrb.TimeSeriesView(name="typo", origin="/fit/costs"))))
    rec.flush()
    rec.disconnect()
    bp = read_blueprint(rrd)
    assert bp is not None
    rows, _ = review_rrd(rrd)
    assert {v.name: v.missing(list(rows)) for v in bp.views} == {
        "cost": [], "typo": ["origin /fit/costs", "/fit/costs/**"]}
    capsys.readouterr()
    assert main(["review", str(rrd)]) == 0
    printed = capsys.readouterr().out
    assert "cost" in printed and "NOTHING: origin /fit/costs" in printed
    # a recording without a blueprint says so
    bare = tmp_path / "bare.rrd"
    rec = open_recording(bare)
    rec.log("a", rr.Scalars(1.0))
    rec.flush()
    rec.disconnect()
    assert read_blueprint(bare) is None
    assert main(["review", str(bare)]) == 0
    assert "no blueprint" in capsys.readouterr().out


@pytest.mark.parametrize(("order", "says"), [
    ([0, 1, 2], "3 (program index 0..2, in program order; none missing)"),
    ([0, 2, 1], "3 (program index 0..2, NOT in program order; none missing)"),
    ([0, 1, 4, 3], "4 (program index 0..4, NOT in program order; missing [2])"),
], ids=["in-order", "out-of-order", "missing"])
def test_review_says_which_touches_a_session_holds_and_how_to_open_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        order: list[int], says: str) -> None:
    """README (Commands): `review` lists which touches a session recording holds (index
    range, order, any missing) and prints how to open it (`.venv/bin/rerun FILE` on a
    desktop, `.venv/bin/rerun --serve-web FILE` for a browser): the rerun beside the
    python that runs dialcal, which is there."""
    import sys

    import rerun as rr

    import rig.cli

    rrd = tmp_path / "session.rrd"
    rec = open_recording(rrd)
    for k in order:
        rec.set_time("touch", sequence=k)
        rec.log("session/robot/stylus", rr.Points3D([[0.0, 0.0, float(k)]]))
    rec.flush()
    rec.disconnect()
    monkeypatch.setattr(rig.cli.console, "width", 1000)   # a long tmp path on one line
    capsys.readouterr()
    assert main(["review", str(rrd)]) == 0
    printed = capsys.readouterr().out
    assert f"touches recorded: {says}" in printed, printed
    rerun_bin = Path(sys.executable).with_name("rerun")
    assert rerun_bin.is_file(), rerun_bin
    assert f"on a desktop: {rerun_bin} {rrd}" in " ".join(printed.split()), printed
    assert f"in a browser: {rerun_bin} --serve-web {rrd}" in " ".join(printed.split())


def test_no_held_out_touches_no_series_views_and_the_drawn_workspace(
        compared: Path, tmp_path: Path) -> None:
    """A samples file whose split holds every touch for training: no residual or reading
    series are logged, and the blueprint has no view on them; without truth positions
    the error field is over the 500 drawn workspace poses, with no truth arrows."""
    text = (compared / "samples.csv").read_text().replace(",test\n", ",train\n")
    (tmp_path / "all_train.csv").write_text(text)
    out = tmp_path / "out"
    assert main(["compare", *IO, "--samples", str(tmp_path / "all_train.csv"), "--out",
                 str(out), "--methods", "lm", "--method", "lm"]) == 0
    rrd = out / "calibration.rrd"
    views = _views(rrd)
    assert not any(v.origin in ("/fit/residuals", "/fit/readings_mm") for v in views)
    assert any(v.includes("/error_field/before/calibrated") for v in views)
    ents = rrd_entities(rrd)
    assert len(ents["/error_field/before/calibrated"]["Arrows3D:vectors"]) == 500
    assert "/error_field/before/truth" not in ents and "/cell/touches/held_out" not in ents


def test_quat_xyzw_is_rerun_order_of_the_hamilton_quaternion() -> None:
    """Rerun takes (x, y, z, w): a 90 deg turn about base z is (0, 0, s, s), s = 1/sqrt 2,
    and a half turn about x is (1, 0, 0, 0) (a scalar-first or a transposed matrix would
    give another vector)."""
    c = np.cos(np.pi / 2)
    rz = np.array([[c, -1.0, 0.0], [1.0, c, 0.0], [0.0, 0.0, 1.0]])
    assert np.allclose(quat_xyzw(rz), [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-15)
    rx = np.diag([1.0, -1.0, -1.0])
    assert np.allclose(np.abs(quat_xyzw(rx)), [1.0, 0.0, 0.0, 0.0], atol=1e-15)
