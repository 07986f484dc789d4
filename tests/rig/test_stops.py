"""Several stops per contact (issue 12): a contact touched k times at preloads spread over
the window, without a retract between them, each stop a touch of its own.

Why it exists: on the twin a full touch (travel, 1 mm approach steps, retract) takes
about 2.8 s of cell time and a further stop of the same contact about 0.2 s, while each
stop draws the robot's scatter afresh; the main job's workspace error fell from 0.064
to 0.031 mm (medians of seeds 1-5) in the same cell time (docs/design.md §10, "Stops
per contact")."""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import cast

import numpy as np
import pytest
import yaml
from rich.console import Console

from calib.errors import ConfigError, DataError
from calib.gauge import Gauge, load_gauge
from calib.kinematics import FloatArray
from calib.robot import PRELOAD_WINDOW, Robot, load_robot
from calib.samples import load_samples, seeded_split
from drivers.base import Indicator, LinkState, Reading, RobotLink
from rig.config import load_rig
from rig.program import (
    STOPS_MAX,
    Program,
    TouchTarget,
    generate_program,
    load_program,
    planned_travel_s,
    program_check,
    program_yaml,
    with_stops,
)
from rig.runner import within_rig_limits
from rig.session import Session
from rig.store import SessionStore, TouchRecord
from tests.conftest import ROOT
from tests.rig.test_travel import _Line

RIG = ROOT / "configs" / "rigs" / "twin.yaml"


@pytest.fixture(scope="module")
def cell() -> tuple[Robot, Gauge, Program, Program]:
    """The twin rig's robot and gauge, a 12-touch program of 4 stops per contact and the
    same design with one stop each (3 contacts)."""
    rig = load_rig(RIG)
    assert rig.twin is not None and rig.limits is not None
    robot = within_rig_limits(load_robot(rig.twin["robot"]), rig.limits)
    gauge = load_gauge(rig.twin["gauge"])
    motion = (rig.limits.speed_max, rig.limits.accel_max)
    def make(n: int, stops: int) -> Program:
        return generate_program(robot, gauge, n, seed=2, workspace=rig.workspace,
                                motion=motion, faces=["plate", "angle_a"], per_face=40,
                                stops=stops)

    return robot, gauge, make(12, 4), make(3, 1)


def test_a_generated_contact_has_its_stops_in_a_row_at_rising_preloads(
        cell: tuple[Robot, Gauge, Program, Program]) -> None:
    """Each contact: k touches in a row with the first one's poses and travel, the
    further ones ``same_contact`` with no via; preloads one per k-th of the window (less
    0.5 mm at each end), rising (each stop reached towards the face, as the first);
    the planned travel counts a contact once."""
    robot, _, program, _ = cell
    touches = program.touches
    assert len(touches) == 12 and [t.index for t in touches] == list(range(12))
    assert [t.same_contact for t in touches] == [False, True, True, True] * 3
    lo, hi = PRELOAD_WINDOW[0] + 0.0005, PRELOAD_WINDOW[1] - 0.0005
    for c in range(3):
        stops = touches[4 * c:4 * c + 4]
        head = stops[0]
        for t in stops[1:]:
            for name in ("q_touch", "q_standoff", "q_end", "q_lift"):
                assert np.array_equal(getattr(t, name), getattr(head, name)), name
            assert t.face == head.face and t.lift == head.lift and t.via == ()
        pre = np.array([t.preload for t in stops])
        assert np.all(np.diff(pre) > 0)
        strata = np.floor((pre - lo) / (hi - lo) * 4)
        assert strata.tolist() == [0, 1, 2, 3], pre
        # each stop is planned where the nominal robot reads its own preload
        measured = [t.q_measure for t in stops]
        assert all(m is not None for m in measured)
        assert not np.allclose(np.asarray(measured[0]), np.asarray(measured[-1]))
    assert program.contacts() == {i: i - i % 4 for i in range(12)}
    speed, accel = np.radians([30.0] * 6), np.radians([100.0] * 6)
    heads = [t for t in touches if not t.same_contact]
    assert planned_travel_s(touches, speed, accel) == planned_travel_s(heads, speed, accel)
    # a touch on a small face (a block top) stays one touch
    block = replace(touches[0], face="block_top")
    kept = with_stops(robot, [block, touches[0]], 3, PRELOAD_WINDOW,
                      np.random.default_rng(0), single={"block_top"})
    f = touches[0].face
    assert [(t.face, t.same_contact, t.index) for t in kept] == [
        ("block_top", False, 0), (f, False, 1), (f, True, 2), (f, True, 3)]
    assert kept[0].preload == block.preload
    with pytest.raises(ConfigError, match=f"expected 1 to {STOPS_MAX} stops per contact"):
        generate_program(robot, cell[1], 4, stops=0)


def test_a_program_file_keeps_its_contacts_and_refuses_a_misplaced_same_contact(
        tmp_path: Path, cell: tuple[Robot, Gauge, Program, Program]) -> None:
    """``same_contact: true`` survives a round trip; on an entry without the same face,
    pose and lift before it, it is one error naming the file's line and the key."""
    robot, gauge, program, _ = cell
    text = program_yaml(program)
    back = load_program(tmp_path / "p.yaml", robot, gauge, text=text)
    assert [t.same_contact for t in back.touches] == [t.same_contact for t in program]
    assert [t.preload for t in back.touches] == [t.preload for t in program]
    assert back.contacts() == program.contacts()
    entries = yaml.safe_load(text)["touches"]
    first = dict(entries[0], same_contact=True)
    moved = dict(entries[4], same_contact=True)            # the next contact's head
    other_lift = dict(entries[1], lift_mm=entries[0]["lift_mm"] + 10.0)
    for bad, k in (([first, *entries[1:4]], 0), ([*entries[:4], moved], 4),
                   ([entries[0], other_lift], 1)):
        path = tmp_path / "bad.yaml"
        path.write_text(yaml.safe_dump({"touches": bad}, sort_keys=False))
        with pytest.raises(ConfigError) as err:
            load_program(path, robot, gauge)
        msg = str(err.value)
        assert msg.startswith(f"{path} line ") and f"touches[{k}]" in msg, msg
        assert "same_contact: true needs the touch before it" in msg, msg


class _Cell(_Line):
    """The approach-line fake of test_travel with what ``Session.run`` also asks."""

    state = LinkState.ACTIVE
    zero_once = False
    """The next reading shows no contact (the ball lost the face)."""

    def read(self, timeout: float = 1.0) -> Reading:
        r = super().read(timeout)
        if self._s() > self.slip_past:
            r = Reading(r.value - 0.003, r.host_time, r.raw)
        if self.zero_once:
            self.zero_once = False
            return Reading(0.0, r.host_time, r.raw)
        return r

    slip_past: float = float("inf")
    """Past this far (m) along the line the ball slides off the face's edge: the reading
    drops by 3 mm."""

    def _s(self) -> float:
        return super()._s()

    def s_of(self, q: FloatArray) -> float:
        """Where (m) pose q lies along the approach line from the stand-off."""
        here, self.q = self.q, np.asarray(q, dtype=float)
        try:
            return self._s()
        finally:
            self.q = here

    def open(self) -> None:
        pass

    def activate(self) -> None:
        pass

    def stop(self) -> None:
        pass


def _contact(t: TouchTarget, preloads: list[float]) -> list[TouchTarget]:
    return [replace(t, index=k, preload=p, same_contact=k > 0, via=t.via if k == 0 else ())
            for k, p in enumerate(preloads)]


def _hooked(tmp_path: Path, head: TouchTarget, preloads: list[float],
            before_stop: Callable[[_Cell, TouchTarget], None],
            monkeypatch: pytest.MonkeyPatch) -> tuple[Session, _Cell, SessionStore]:
    """A session on one contact of ``preloads`` (the face 9.3 mm past the stand-off)
    whose further stops first call ``before_stop(line, t)``: what a test does to the
    fake between two stops."""
    line = _Cell(head, contact_m=0.0093)
    store = SessionStore(tmp_path / "s.sqlite")
    session = Session(cast(Indicator, line), cast(RobotLink, line), _contact(head, preloads),
                      store, speed=np.ones(6))
    original = session._next_stop

    def next_stop(t: TouchTarget, held: float | None) -> TouchRecord:
        before_stop(line, t)
        return original(t, held)

    monkeypatch.setattr(session, "_next_stop", next_stop)
    return session, line, store


def test_a_contact_is_touched_at_each_stop_without_a_retract(
        tmp_path: Path, cell: tuple[Robot, Gauge, Program, Program]) -> None:
    """After the first stop each further one is a single move along the approach line
    by the preload still to go, with no retract in between: every commanded position
    from the first contact to the last stop lies past the face; then one retract."""
    head = cell[2].touches[0]
    program = _contact(head, [0.0035, 0.0047, 0.0061, 0.0072])
    line = _Cell(head, contact_m=0.0093)
    store = SessionStore(tmp_path / "s.sqlite")
    counts = Session(cast(Indicator, line), cast(RobotLink, line), program, store,
                     speed=np.ones(6)).run()
    assert counts == {"ok": 4}
    recs = store.records()
    np.testing.assert_allclose([float(r.reading or 0) for r in recs],
                               [0.0035, 0.0047, 0.0061, 0.0072], atol=1e-9)
    along = np.array(line.along)
    first = int(np.argmax(along > 0.0093))          # the approach step that met the face
    assert along[first] == pytest.approx(0.010, abs=1e-9)
    # the preload move, three stop moves, then the one retract
    np.testing.assert_allclose(along[first + 1:first + 5], 0.0093 + np.array(
        [0.0035, 0.0047, 0.0061, 0.0072]), atol=1e-9)
    np.testing.assert_allclose(along[first + 5:], [0.0, line.s_of(head.q_lift)], atol=1e-9)


def test_a_lost_contact_or_a_failed_stop_is_approached_afresh(
        tmp_path: Path, cell: tuple[Robot, Gauge, Program, Program],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A further stop whose contact is gone (the reading at or below the contact
    threshold) goes back along the line and approaches from the lift pose; a stop after
    one that did not read ``ok`` does not ride on it either."""
    head = cell[2].touches[0]
    program = _contact(head, [0.0035, 0.0047, 0.0061])

    def lose_contact(line: _Cell, t: TouchTarget) -> None:
        line.zero_once = t.index == 1

    session, line, store = _hooked(tmp_path, head, [0.0035, 0.0047, 0.0061], lose_contact,
                                   monkeypatch)
    assert session.run() == {"ok": 3}
    along = np.array(line.along)
    # touch 1: back to the stand-off and the lift, then a full approach from the lift
    # at the lift: touch 0's approach, touch 1's retract and fresh approach, the end
    assert np.sum(np.isclose(along, line.s_of(head.q_lift), atol=1e-9)) == 4
    np.testing.assert_allclose([float(r.reading or 0) for r in store.records()],
                               [0.0035, 0.0047, 0.0061], atol=1e-9)
    # a miss ends the contact: the face is not on this line, the further stops are
    # skipped with no motion
    line2 = _Cell(head, contact_m=0.030)                       # the face out of reach
    store2 = SessionStore(tmp_path / "s2.sqlite")
    out = Session(cast(Indicator, line2), cast(RobotLink, line2), program, store2,
                  speed=np.ones(6)).run()
    assert out == {"no contact": 1, "skipped": 2}
    assert np.sum(np.isclose(line2.along, 0.022, atol=1e-9)) == 1   # one approach
    assert store2.records()[2].flags == ("its contact ended earlier: no contact",)
    # after an out-of-window stop (the one that fails is not the contact) the next stop
    # is approached afresh
    line3 = _Cell(head, contact_m=0.0093)
    store3 = SessionStore(tmp_path / "s3.sqlite")
    wide = [replace(program[0], preload=0.0085), program[1], program[2]]
    out = Session(cast(Indicator, line3), cast(RobotLink, line3), wide, store3,
                  speed=np.ones(6)).run()
    assert out == {"out of window": 1, "ok": 2}
    assert np.sum(np.isclose(line3.along, 0.001, atol=1e-9)) == 2   # two fresh approaches


def test_a_resume_between_stops_approaches_the_next_stop_afresh(
        tmp_path: Path, cell: tuple[Robot, Gauge, Program, Program]) -> None:
    """Interrupted after the first stop (the robot left in contact), a resumed session
    retracts along the line and touches the rest as a fresh contact."""
    head = cell[2].touches[0]
    program = _contact(head, [0.0035, 0.0047, 0.0061])
    line = _Cell(head, contact_m=0.0093)
    store = SessionStore(tmp_path / "s.sqlite")
    Session(cast(Indicator, line), cast(RobotLink, line), program[:1], store,
            speed=np.ones(6)).run()
    line.q = head.q_standoff + (0.0093 + 0.0035) / 0.022 * (head.q_end - head.q_standoff)
    line.along.clear()
    assert Session(cast(Indicator, line), cast(RobotLink, line), program, store,
                   speed=np.ones(6), transit_clear=lambda a, b: np.ones(1, dtype=bool)
                   ).run() == {"ok": 3}
    along = np.array(line.along)
    assert along[0] == pytest.approx(0.0, abs=1e-9)       # first back to the stand-off
    assert np.sum(np.isclose(along, 0.001, atol=1e-9)) == 1      # one fresh approach
    np.testing.assert_allclose([float(r.reading or 0) for r in store.records()],
                               [0.0035, 0.0047, 0.0061], atol=1e-9)


def test_a_split_holds_out_whole_contacts() -> None:
    """With contacts, every stop of one is on the same side; the held-out count is
    within n // 4 and short of it by less than one contact; one-touch contacts split as
    without groups; a group vector of the wrong length is refused."""
    groups = np.repeat(np.arange(30), 6)[:-2]               # the last contact lost two
    n = groups.size
    for seed in range(5):
        split = seeded_split(n, n // 4, seed, groups)
        for g in np.unique(groups):
            assert np.unique(split[groups == g]).size == 1
        held = int(np.sum(split == "test"))
        assert n // 4 - 6 < held <= n // 4
    np.testing.assert_array_equal(seeded_split(40, 10, 3, np.arange(40)),
                                  seeded_split(40, 10, 3))
    # a one-touch contact (a block top's) is held out no more often than a ten-stop one:
    # taking whatever still fits would fill the count with them (every block-top touch
    # of two twin sessions was held out that way)
    mixed = np.concatenate([np.repeat(np.arange(12), 10), 100 + np.arange(8)])
    singles = [np.mean(seeded_split(mixed.size, mixed.size // 4, seed, mixed)[120:] == "test")
               for seed in range(200)]
    assert 0.1 < float(np.mean(singles)) < 0.4, np.mean(singles)
    with pytest.raises(ValueError, match="expected 40 group ids"):
        seeded_split(40, 10, 3, np.arange(39))


def test_a_stop_whose_reading_does_not_follow_the_move_is_slipped_and_its_contact_ends(
        tmp_path: Path, cell: tuple[Robot, Gauge, Program, Program],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A settled reading 3 mm off what the move along the line made of the one before it
    (the ball slid off the edge) is recorded 'slipped', naming both; the contact's
    further stops are 'skipped' with no motion, after one retract; the next contact is
    touched as usual. Within the tolerance (0.1 mm) a reading is 'ok'."""
    from rig.session import SLIP_TOL

    assert SLIP_TOL == pytest.approx(1e-4)
    head = cell[2].touches[0]
    program = [*_contact(head, [0.0035, 0.0047, 0.0061, 0.0072]),
               replace(head, index=4, preload=0.005)]
    line = _Cell(head, contact_m=0.0093)
    line.slip_past = 0.0093 + 0.0041                     # between stops 0 and 1
    store = SessionStore(tmp_path / "s.sqlite")
    counts = Session(cast(Indicator, line), cast(RobotLink, line), program, store,
                     speed=np.ones(6)).run()
    recs = store.records()
    assert [r.status for r in recs] == ["ok", "slipped", "skipped", "skipped", "slipped"]
    assert counts == {"ok": 1, "slipped": 2, "skipped": 2}
    assert recs[1].reading == pytest.approx(0.0047 - 0.003, abs=1e-9)
    assert "read 1.700 mm where the move made 4.700 mm" in recs[1].flags
    assert recs[2].reading is None and "its contact ended earlier: slipped" in recs[2].flags
    # touch 1's retract, then the fresh approach of touch 4: nothing for touches 2 and 3
    along = np.array(line.along)
    k = int(np.argmax(np.isclose(along, 0.0093 + 0.0047, atol=1e-9)))
    np.testing.assert_allclose(along[k + 1:k + 4], [0.0, line.s_of(head.q_lift),
                                                    line.s_of(head.q_lift)], atol=1e-9)
    # a slip within the tolerance is no slip
    line = _Cell(head, contact_m=0.0093)
    real = line.read

    def off_by(timeout: float = 1.0) -> Reading:
        r = real(timeout)
        return Reading(r.value + 0.9 * SLIP_TOL if r.value > 0.003 else r.value,
                       r.host_time, r.raw)

    monkeypatch.setattr(line, "read", off_by)
    store = SessionStore(tmp_path / "s2.sqlite")
    assert Session(cast(Indicator, line), cast(RobotLink, line), program[:2], store,
                   speed=np.ones(6)).run() == {"ok": 2}


def test_the_export_says_each_touchs_contact_and_holds_out_contacts_whole(
        tmp_path: Path, cell: tuple[Robot, Gauge, Program, Program]) -> None:
    """samples.csv gets a ``contact`` column (the sample_id of the contact's first stop)
    when a contact has several stops, which the loader reads back (an empty cell is an
    error naming the line); one-stop programs keep the old columns."""
    head = cell[2].touches[0]
    program = Program([replace(t, index=t.index + 3 * c) for c in range(4)
                       for t in _contact(head, [0.0035, 0.0047, 0.0061])], "test")
    line = _Cell(head, contact_m=0.0093)
    store = SessionStore(tmp_path / "s.sqlite")
    assert Session(cast(Indicator, line), cast(RobotLink, line), program, store,
                   speed=np.ones(6)).run() == {"ok": 12}
    path = tmp_path / "samples.csv"
    s = store.export_samples(path, n_test=2, seed=0, contact=program.contacts())
    back = load_samples(path)
    assert back.contact is not None and s.contact is not None
    assert back.contact.tolist() == [f"t{3 * (k // 3):04d}" for k in range(12)]
    # 2 is less than a contact: nothing can be held out whole
    assert back.split is not None and set(back.split.tolist()) == {"train"}
    store.export_samples(path, n_test=3, seed=0, contact=program.contacts())
    split = load_samples(path).split
    assert split is not None and sorted(split.tolist()) == ["test"] * 3 + ["train"] * 9
    assert all(len(set(split[3 * c:3 * c + 3].tolist())) == 1 for c in range(4))
    single = {k: k for k in range(12)}
    store.export_samples(path, contact=single)
    assert "contact" not in path.read_text().splitlines()[0]
    text = (tmp_path / "samples.csv")
    store.export_samples(text, contact=program.contacts())
    rows = text.read_text().splitlines()
    rows[2] = rows[2].rsplit(",", 1)[0] + ","
    text.write_text("\n".join(rows) + "\n")
    with pytest.raises(DataError, match=r"line 3, column contact: expected the sample_id"):
        load_samples(text)


def test_a_split_by_face_keeps_three_quarters_of_every_face() -> None:
    """With the faces as strata each face holds out at most its quarter, so a face of
    few one-stop contacts (a block top) is never held out whole."""
    faces = np.array(["plate"] * 200 + ["block_top"] * 3 + ["angle_a"] * 100)
    groups = np.concatenate([np.repeat(np.arange(20), 10), 50 + np.arange(3),
                             np.repeat(100 + np.arange(10), 10)])
    for seed in range(50):
        split = seeded_split(faces.size, faces.size // 4, seed, groups, faces)
        for f, n_f in (("plate", 200), ("block_top", 3), ("angle_a", 100)):
            held = int(np.sum((faces == f) & (split == "test")))
            assert held <= n_f // 4, (seed, f, held)
        assert np.sum(split[200:203] == "test") == 0
        assert int(np.sum(split == "test")) == 40 + 20     # 4 of 20 plate, 2 of 10 angle


def test_the_program_check_prints_the_compliance_words_and_the_stops_caveat(
        cell: tuple[Robot, Gauge, Program, Program]) -> None:
    """The program check, printed before any motion, carries the words of
    :func:`calib.identifiability.compliance_warnings` (12 touches on two faces: c2 and c3
    poorly separated; the 10-50 % tier's wording is tested in test_compliance.py), and a
    program with stops says what its prediction assumes of them."""
    from rig.runner import plan

    robot, gauge, program, single = cell
    lines = program_check(robot, gauge, program).lines()
    named = [ln for ln in lines if ln.startswith(("c2 is", "c3 is"))]
    assert {ln[:2] for ln in named} == {"c2", "c3"}, lines
    assert all("poorly separated" in ln for ln in named), named
    quiet = Console(file=io.StringIO())
    got = plan(robot, gauge, stored=program_yaml(program), force=True, console=quiet).lines
    assert any(ln.startswith("stops: 12 touches in 3 contacts; the prediction counts each "
                             "stop as a fresh draw") for ln in got), got
    got = plan(robot, gauge, stored=program_yaml(single), force=True, console=quiet).lines
    assert not any(ln.startswith("stops:") for ln in got), got
