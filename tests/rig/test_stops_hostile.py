"""Hostile tests of several stops per contact (tests/rig/test_stops.py): a resume after a
contact ended, a slide while a contact is held, a spurious reading at the first contact,
the recording of skipped stops, the split's group check and a program file's further
stops that do not rise. Kept in a file of their own beside test_stops.py (its fixture
and fakes are imported from there)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import cast

import numpy as np
import pytest
import yaml

from calib.errors import ConfigError
from calib.gauge import Gauge
from calib.robot import Robot, load_robot
from calib.samples import seeded_split
from drivers.base import Indicator, Reading, RobotLink
from rig.program import Program, TouchTarget, load_program, program_yaml
from rig.session import Session
from rig.store import SessionStore, TouchRecord
from tests.rig.test_stops import _Cell, _contact, _hooked, cell

__all__ = ["cell"]   # the module-scoped fixture, shared with test_stops.py


def test_a_resumed_session_still_skips_the_stops_of_a_contact_that_ended(
        tmp_path: Path, cell: tuple[Robot, Gauge, Program, Program]) -> None:
    """Interrupted right after a stop that ended its contact (or after one of the stops
    it skipped), a resumed session skips the contact's remaining stops with no motion,
    as the uninterrupted session does: the rule must not depend on where Ctrl-C came."""
    head = cell[2].touches[0]
    program = _contact(head, [0.0035, 0.0047, 0.0061, 0.0072])
    for first_run in (1, 2):
        line = _Cell(head, contact_m=0.030)                    # the face out of reach
        store = SessionStore(tmp_path / f"s{first_run}.sqlite")
        Session(cast(Indicator, line), cast(RobotLink, line), program[:first_run], store,
                speed=np.ones(6)).run()
        line.along.clear()
        counts = Session(cast(Indicator, line), cast(RobotLink, line), program, store,
                         speed=np.ones(6)).run()
        assert counts == {"no contact": 1, "skipped": 3}
        assert not np.any(np.isclose(line.along, 0.022, atol=1e-9))   # no approach
        assert store.records()[3].flags == ("its contact ended earlier: no contact",)


def test_a_reading_that_changed_while_the_contact_was_held_is_slipped(
        tmp_path: Path, cell: tuple[Robot, Gauge, Program, Program],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The ball slides off between stops (after the settle, before the next move) and
    still reads past the contact threshold: the next stop must not measure from the
    changed reading as if nothing happened (it would read 'ok', 3 mm off the face). The
    reading before the move is compared with the held stop's: 'slipped', and the
    contact's further stops are skipped."""
    head = cell[2].touches[0]

    def slide(line: _Cell, t: TouchTarget) -> None:
        if t.index == 1:
            line.slip_past = line._s() - 1e-6           # it slid while held: -3 mm

    session, line, store = _hooked(tmp_path, head, [0.0047, 0.0061, 0.0072], slide,
                                   monkeypatch)
    assert session.run() == {"ok": 1, "slipped": 1, "skipped": 1}
    recs = store.records()
    assert recs[1].reading == pytest.approx(0.0017, abs=1e-9)
    # no move past the held stop: the slip was seen before the move
    assert max(line.along) == pytest.approx(0.0093 + 0.0047, abs=1e-9)


def test_the_recording_draws_no_touch_point_for_a_skipped_stop(tmp_path: Path) -> None:
    """A 'skipped' stop made no motion and no touch: session.rrd must not draw a touch
    point for it (its recorded pose is the lift pose, the tip in the air); 'slipped' and
    'skipped' have colours of their own like every other status (not the fallback
    black)."""
    from calib.gauge import load_gauge
    from rig.cli import review_rrd
    from rig.rerun_session import COLOURS, SessionLogger
    from rig.session import ENDS_CONTACT
    from tests.conftest import GAUGES, ROBOT

    assert ENDS_CONTACT | {"ok", "skipped", "fault", "unstable", "out of window"} <= set(
        COLOURS)
    nominal, gauge = load_robot(ROBOT), load_gauge(GAUGES / "plate_block_angles.yaml")
    logger = SessionLogger(tmp_path / "s.rrd", nominal, gauge)
    q = np.radians([0, 20, 30, 0, -50, 0])
    for k, (status, reading) in enumerate((("ok", 0.004), ("slipped", 0.0017),
                                          ("skipped", None), ("skipped", None))):
        logger(TouchRecord(k, f"t{k:04d}", "plate", q, reading, status, float(k), b"", ()))
    logger.close()
    rows, _ = review_rrd(tmp_path / "s.rrd")
    assert rows["/session/touches/ok"] == 1 and rows["/session/touches/slipped"] == 1
    assert "/session/touches/skipped" not in rows
    assert rows["/session/joints/q1_deg"] == 4        # the timeline still has every touch


def test_a_spurious_reading_never_moves_the_robot_off_the_checked_approach_line(
        tmp_path: Path, cell: tuple[Robot, Gauge, Program, Program],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The one move to the preload is computed from a reading: a glitch (a frame that
    reads 12 mm at the first contact, 1 mm past the stand-off) must not send the robot
    back past the stand-off, off the stand-off -> end segment the program was checked
    for (the line's extension behind the stand-off is not the lift leg)."""
    head = cell[2].touches[0]
    line = _Cell(head, contact_m=0.0005)            # the face 0.5 mm past the stand-off
    real = line.read

    def glitch(timeout: float = 1.0) -> Reading:
        r = real(timeout)
        return Reading(0.012, r.host_time, r.raw) if r.value > 0.0002 else r

    monkeypatch.setattr(line, "read", glitch)
    store = SessionStore(tmp_path / "s.sqlite")
    session = Session(cast(Indicator, line), cast(RobotLink, line), [replace(
        head, index=0, preload=0.004)], store, speed=np.ones(6))
    line.q = np.asarray(head.q_standoff, dtype=float)
    rec = session._approach(head)
    assert rec.status == "slipped"            # the settled reading is not the glitch's
    on_line = np.array(line.along[1:])                      # after the stand-off move
    assert np.all(on_line >= -1e-12) and np.all(on_line <= 0.022 + 1e-12), on_line


def test_a_split_refuses_groups_of_the_wrong_length_whatever_their_values() -> None:
    """A group vector that does not match the rows is a caller's mix-up (another
    session's contacts, an off-by-one): refused even when it happens to hold n distinct
    ids (the one-row-per-group shortcut must not look at the values first)."""
    with pytest.raises(ValueError, match="expected 40 group ids"):
        seeded_split(40, 10, 3, np.r_[np.arange(40), 0])
    with pytest.raises(ValueError, match="expected 40 group ids"):
        seeded_split(40, 10, 3, np.arange(40).reshape(2, 20))


def test_a_program_file_refuses_a_further_stop_that_does_not_rise(
        tmp_path: Path, cell: tuple[Robot, Gauge, Program, Program]) -> None:
    """The session moves a further stop from the stop before along the line: a preload
    below it is approached away from the face (the plunger's other hysteresis branch,
    unlike the first stop's), one equal to it re-reads the same pose without moving (no
    fresh draw of the robot's scatter, yet counted as a touch of its own). Either is
    one error naming the file's line, the entry and both preloads."""
    robot, gauge, program, _ = cell
    entries = yaml.safe_load(program_yaml(program))["touches"][:2]
    assert entries[1]["same_contact"] and entries[1]["preload_mm"] > entries[0]["preload_mm"]
    for pre in (entries[0]["preload_mm"] - 0.5, entries[0]["preload_mm"]):
        path = tmp_path / "fall.yaml"
        path.write_text(yaml.safe_dump({"touches": [entries[0], dict(entries[1],
                                                                     preload_mm=pre)]},
                                       sort_keys=False))
        with pytest.raises(ConfigError) as err:
            load_program(path, robot, gauge)
        msg = str(err.value)
        assert msg.startswith(f"{path} line ") and "touches[1]" in msg, msg
        assert f"preload_mm {pre:g}" in msg and f"{entries[0]['preload_mm']:g} mm" in msg, msg


def test_a_samples_file_with_contacts_and_no_split_is_split_by_contact() -> None:
    """``dialcal calibrate`` on a samples file that says each touch's contact but has no
    split column (dropped, or an export without a hold-out) draws its seeded split by
    contact, as the export does; before, it split the rows one by one and every contact
    had stops on both sides (held-out touches with twins in training). The verification
    check of a fit's training rows draws the same split."""
    from calib.samples import Samples
    from rig.cli import _split
    from rig.validate import training_rows

    n = 120
    s = Samples(np.array([f"t{k:04d}" for k in range(n)]), np.array(["plate"] * n),
                np.zeros((n, 6)), np.full(n, 0.005))
    s = replace(s, contact=np.array([f"t{10 * (k // 10):04d}" for k in range(n)]))
    train, test, why = _split(s, 1)
    assert train.contact is not None and test.contact is not None
    assert len(test) and not set(train.contact.tolist()) & set(test.contact.tolist()), why
    assert "whole contacts" in why, why
    rows = training_rows(s, {"split": why})
    assert set(s.sample_id[rows].tolist()) == set(train.sample_id.tolist())


def test_a_program_with_stops_makes_its_minimum_of_touches_on_each_small_face() -> None:
    """The design sees a block top's one-stop contact as a fifth of a contact here and
    picks two or none a top (seeds 1, 2: 2 on one top, 0 on the other); each small face
    gets SMALL_FACE_TOUCHES one-stop contacts all the same (``_with_small_faces``), so a
    station's scale does not rest on a touch the hold-out or the screening could take.
    No test failed with ``_with_small_faces`` left out before this one."""
    from collections import Counter

    from calib.gauge import load_gauge
    from rig.config import load_rig
    from rig.program import SMALL_FACE_TOUCHES, generate_program
    from rig.runner import within_rig_limits
    from tests.rig.test_stops import RIG

    rig = load_rig(RIG)
    assert rig.twin is not None and rig.limits is not None
    robot = within_rig_limits(load_robot(rig.twin["robot"]), rig.limits)
    gauge = load_gauge(rig.twin["gauge"])
    for seed in (1, 2):
        p = generate_program(robot, gauge, 60, seed=seed, workspace=rig.workspace,
                             motion=(rig.limits.speed_max, rig.limits.accel_max),
                             per_face=30, stops=5)
        heads = Counter(t.face for t in p.touches if not t.same_contact)
        for top in ("block_top", "block_top_hi"):
            assert heads[top] >= SMALL_FACE_TOUCHES, (seed, heads)
            assert not any(t.same_contact for t in p.touches if t.face == top)


def test_the_export_holds_out_at_most_a_quarter_of_each_face(tmp_path: Path) -> None:
    """The session export stratifies its held-out contacts by face: a block top's three
    one-stop contacts beside 20 ten-stop contacts on the plate are never held out (its
    quarter is under one touch). Drawn without the faces (the export's ``s.face``
    left out) a block-top touch is held out on some seeds; no test saw that."""
    store = SessionStore(tmp_path / "s.sqlite")
    contact: dict[int, int] = {}
    k = 0
    for c in range(23):
        face, stops = ("plate", 10) if c < 20 else ("block_top", 1)
        for _ in range(stops):
            contact[k] = k - k % 10 if face == "plate" else k
            store.add(TouchRecord(program_index=k, sample_id=f"t{k:04d}", face=face,
                                  q=np.zeros(6), reading=0.005, status="ok",
                                  timestamp=float(k), raw=b"", flags=()))
            k += 1
    for seed in range(20):
        s = store.export_samples(tmp_path / "samples.csv", n_test=k // 4, seed=seed,
                                 contact=contact)
        assert s.split is not None
        assert not np.any(s.split[s.face == "block_top"] == "test"), seed
        assert int(np.sum(s.split == "test")) == 40     # the plate: 4 contacts in its 49
