"""The jog-and-measure session, automated: one ``Session`` drives any backend set.

The program (:mod:`rig.program`) is planned on the NOMINAL model. A touch is:

1. travel: via poses (if any), lift pose, stand-off (fast);
2. approach: along the stand-off -> end line in 1 mm steps (:data:`APPROACH_STEP`) while
   watching the indicator; at the first contact (> 0.2 mm) one move of the remaining
   distance to the target preload (inside the window, default 3-8 mm of the 12.7 mm
   travel);
3. settle: until the robot is stationary and k consecutive readings agree within a
   tolerance (else 'unstable'); a reading more than :data:`SLIP_TOL` off what the last
   move should have made of the reading before it is 'slipped' (the ball slid over an
   edge or something else took the load: no point on the face);
4. record: committed to the store before it is counted; then retract
   (:meth:`Session.retract_moves`: back along the approach line, stand-off and lift; off
   it, after a refusal or a fault in the travel, to the lift pose on a checked move).

A further stop of a contact (``TouchTarget.same_contact``, :func:`rig.program.with_stops`)
after an 'ok' one skips 1-2 and the retract between them: one move along the line to its
preload (:meth:`Session._next_stop`), then 3-4. After a stop that ended its contact
(:data:`ENDS_CONTACT`: slipped, no contact, saturated, unexpected contact, refused) the
contact's further stops are 'skipped' (no motion); after any other outcome the next stop
is approached afresh.

A reading at the stand-off (before the approach) is 'unexpected contact'.
No contact along the whole line is 'no contact'; an over-range reading is 'saturated';
a motion the limits refuse is 'refused' (nothing was sent);
a controller fault (e.g. the twin's protective stop on a collision) is 'fault' and the
link is re-activated. None of these stops the session, unless it leaves the robot where
no checked retract leads on (then a SafetyError stops it, as a refused retract does).
"""

from __future__ import annotations

import itertools
import math
import sqlite3
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from calib.errors import DataError, DialcalError
from calib.kinematics import FloatArray
from calib.robot import PRELOAD_WINDOW, Robot
from drivers.base import Indicator, LinkState, RobotLink
from drivers.errors import DeviceError, RangeError, SafetyError
from rig.program import OVERTRAVEL, STANDOFF, Program, TouchTarget, generate_program
from rig.safety import Workspace
from rig.store import SessionStore, TouchRecord

APPROACH_STEP = 0.001
"""The approach's step (m) between indicator reads: at most the preload window's low end
less the contact threshold, so the first contact reads below every preload. 2 mm saves
0.26 s per touch, but the faster impact doubled the twin's per-touch residual on its
geometric-only profile (0.1 -> 0.2 um after the fit; 64 touches, workspace 0.006 ->
0.039 mm), so the default stays 1 mm."""
APPROACH_STEP_MIN = 0.0001
"""The smallest approach step (m) a session takes: 0.1 mm is 220 moves along the 22 mm
line; 1e-12 m would be 2.2e10."""


class Session:
    """Run a program on an indicator and a robot link, into a store."""

    def __init__(self, indicator: Indicator, robot: RobotLink,
                 program: Program | list[TouchTarget],
                 store: SessionStore, *, speed: FloatArray, approach_speed: float = 0.05,
                 window: tuple[float, float] = PRELOAD_WINDOW, contact_mm: float = 0.2,
                 stable_k: int = 3, stable_tol: float = 2e-6, settle_timeout: float = 3.0,
                 progress: Callable[[TouchRecord], None] | None = None,
                 begin_touch: Callable[[int], None] | None = None,
                 home: FloatArray | None = None, workspace: Workspace | None = None,
                 nominal: Robot | None = None, max_faults: int = 3,
                 approach_step: float = APPROACH_STEP,
                 transit_clear: Callable[[FloatArray, FloatArray], np.ndarray] | None = None
                 ) -> None:
        self.indicator = indicator
        self.robot = robot
        self.program = list(program)
        self.store = store
        self.speed = np.asarray(speed, dtype=float)
        self.approach_speed = approach_speed
        self.window = window
        self.contact = contact_mm / 1000.0
        if not APPROACH_STEP_MIN <= approach_step <= window[0] - self.contact:
            raise ValueError(f"approach step {approach_step * 1e3:g} mm: expected "
                             f"{APPROACH_STEP_MIN * 1e3:g} mm to "
                             f"{(window[0] - self.contact) * 1e3:g} mm (at most the preload "
                             "window's low end less the contact threshold)")
        self.approach_step = float(approach_step)
        self.transit_clear = transit_clear
        self.stable_k = stable_k
        self.stable_tol = stable_tol
        self.settle_timeout = settle_timeout
        self.progress = progress
        self.begin_touch = begin_touch
        self.home = np.zeros(6) if home is None else np.asarray(home, dtype=float)
        self.interrupted = False
        if workspace is not None and nominal is None:
            raise ValueError("a workspace check needs the nominal robot")
        self.workspace = workspace
        self.nominal = nominal
        self.max_faults = max_faults
        self._stop_after: SafetyError | None = None
        #: the record of the touch whose contact the robot holds (it read ok; no retract
        #: yet): its settled reading is what the next stop must start from
        self._held: TouchRecord | None = None
        #: (the last touch, the status) of a contact that ended (:data:`ENDS_CONTACT`):
        #: its further stops are skipped
        self._ended: tuple[int, str] | None = None
        #: session time = robot clock + this, s (set by :meth:`run` on a resume)
        self.time_offset = 0.0

    def clock(self) -> float:
        """Session time, s: the robot's clock, shifted on a resume so that it continues
        from the last stored touch (a new process restarts the twin's clock at 0).
        Monotonic across resumes; the time between processes is not counted."""
        return self.robot.clock() + self.time_offset

    def run(self) -> dict[str, int]:
        """All touches not yet in the store (a resume continues where it stopped).

        On a resume the robot first goes to where the interrupted run was between
        touches (the lift pose of the last touch before the first missing one), so each
        touch starts from the same pose either way, and the session clock (:meth:`clock`,
        the stored ``timestamp``) continues from the last stored touch. Any exception
        that leaves the session stops the robot first: Ctrl-C (KeyboardInterrupt, also
        a SIGTERM or SIGHUP turned into one by the runner; ``interrupted`` is set), a
        device or safety error, a store that cannot take the touch. The touch in
        progress is not recorded, every committed one stays, and the exception is
        re-raised."""
        done = self.store.done()
        self.indicator.open()
        self.robot.activate()
        last = self.store.last_timestamp()
        if last is not None:
            self.time_offset = last - self.robot.clock()
        todo = [t for t in self.program if t.index not in done]
        faults = 0
        try:
            if todo:
                before = [t for t in self.program if t.index < todo[0].index]
                route = (self.resume_route(before[-1], todo[0]) if done and before
                         else self.start_route(todo[0]))
                for q in route:
                    self._move(q, self.speed)
            self._held = None
            self._ended = self._ended_before(todo[0]) if todo else None
            for i, t in enumerate(todo):
                if self.begin_touch is not None:
                    self.begin_touch(t.index)
                nxt = todo[i + 1] if i + 1 < len(todo) else None
                try:
                    rec = self._touch(t, hold=nxt is not None and nxt.same_contact
                                      and nxt.index == t.index + 1)
                except (DeviceError, SafetyError) as err:
                    # the link itself is gone (no joint state), or a retract was refused
                    raise _stopped(type(err)(f"session stopped at touch {t.index}: {err}; "
                                             f"{len(self.store.done())} touches saved in "
                                             f"{self.store.path}")) from err
                try:
                    self.store.add(rec)  # committed before it is counted or shown
                except sqlite3.DatabaseError as err:  # damaged, or the touch stored twice
                    try:
                        kept = f"; {len(self.store.done())} touches saved in it"
                    except sqlite3.DatabaseError:
                        kept = ""
                    raise _stopped(DataError(f"session stopped at touch {t.index}: "
                                             f"{self.store.path}: the touch was not saved "
                                             f"({err}){kept}")) from err
                if self.progress is not None:
                    self.progress(rec)
                if self._stop_after is not None:
                    raise _stopped(SafetyError(
                        f"session stopped after touch {t.index}: the retract was refused "
                        f"({self._stop_after}); {len(self.store.done())} touches saved in "
                        f"{self.store.path}"))
                faults = faults + 1 if rec.status == "fault" else 0
                if faults >= self.max_faults:
                    raise _stopped(DeviceError(
                        f"session stopped: {faults} touches in a row ended in a device fault "
                        f"(last, touch {t.index}: {', '.join(rec.flags) or 'fault'}); "
                        f"{len(self.store.done())} touches saved in {self.store.path}; fix "
                        "the device and resume"))
        except BaseException as err:
            self.interrupted = isinstance(err, KeyboardInterrupt)
            self._halt()   # motion first: the store has every committed touch already
            raise
        return self.store.counts()

    def _ended_before(self, first: TouchTarget) -> tuple[int, str] | None:
        """On a resume, whether the stored touch before ``first`` ended ``first``'s
        contact (:data:`ENDS_CONTACT`, or it was itself skipped for that): then ``first``
        and the contact's further stops are skipped, as without the interruption."""
        if not first.same_contact:
            return None
        prev = next((r for r in self.store.records() if r.program_index == first.index - 1),
                    None)
        if prev is None:
            return None
        if prev.status in ENDS_CONTACT:
            return (prev.program_index, prev.status)
        if prev.status == "skipped":
            why = [f.removeprefix(SKIPPED_FLAG) for f in prev.flags
                   if f.startswith(SKIPPED_FLAG)]
            return (prev.program_index, why[0] if why else "skipped")
        return None

    def resume_route(self, last: TouchTarget, first: TouchTarget) -> list[FloatArray]:
        """The moves (each (6,) rad) from where the robot stands to ``last``'s lift pose,
        where a resumed session starts (``first``: the first touch to make). The robot
        may stand anywhere an interruption left it: on a touch's approach line it first
        retracts along that line (stand-off, lift: moves the program was checked for);
        from there the move to ``last``'s lift pose, or else via home, must pass
        ``transit_clear`` (the planner's transit test); else, if the move to ``first``'s
        own first travel pose passes it, none (``first`` then travels as planned). A
        SafetyError before any motion if none does. Without ``transit_clear`` the one
        direct move, unchecked for the fixture (the workspace box is checked on every
        move)."""
        here = np.asarray(self.robot.joint_state().q, dtype=float)
        target = np.asarray(last.q_lift, dtype=float)
        if self.transit_clear is None:
            return [target]
        route: list[FloatArray] = []
        on = self._on_approach_line(here)
        if on is not None:
            route, here = on, on[-1]
        if np.allclose(here, target, rtol=0.0, atol=1e-9):
            return route
        for legs in ([target], [self.home, target]):
            if self._clear(here, *legs):
                return route + legs
        if self._clear(here, first.entry):
            return route
        raise SafetyError(
            f"resume: the move from the robot's pose (q = {_deg(here)} deg) to the lift pose of "
            f"touch {last.index} passes the fixture, directly and via home, and so does the "
            f"move to touch {first.index}'s first travel pose; nothing was sent: jog the "
            "robot clear (to home) and resume")

    def start_route(self, first: TouchTarget) -> list[FloatArray]:
        """The moves (each (6,) rad) before ``first``'s planned travel, which the planner
        made from home: none from home or where the move to its first travel pose passes
        ``transit_clear``; else back along a touch's approach line if the robot stands on
        one, and then home if that leg and home -> the first travel pose pass; a
        SafetyError before any motion if not. Without ``transit_clear``: none."""
        if self.transit_clear is None:
            return []
        here = np.asarray(self.robot.joint_state().q, dtype=float)
        if np.allclose(here, self.home, rtol=0.0, atol=1e-9) or self._clear(here, first.entry):
            return []
        route: list[FloatArray] = []
        on = self._on_approach_line(here)
        if on is not None:
            route, here = on, on[-1]
            if self._clear(here, first.entry):
                return route
        if self._clear(here, self.home, first.entry):
            return [*route, self.home.copy()]
        raise SafetyError(
            f"session start: the move from the robot's pose (q = {_deg(here)} deg) to touch "
            f"{first.index}'s first travel pose passes the fixture, directly and via home; "
            "nothing was sent: jog the robot clear (to home) and start again")

    def _clear(self, *poses: FloatArray) -> bool:
        """Whether every move of the chain ``poses[0] -> poses[1] -> ...`` passes
        ``transit_clear`` (each (6,) rad)."""
        assert self.transit_clear is not None
        return all(bool(self.transit_clear(a, b)[0])
                   for a, b in itertools.pairwise(poses))

    def _on_approach_line(self, q: FloatArray, touches: list[TouchTarget] | None = None,
                          tol: float = 1e-4) -> list[FloatArray] | None:
        """If ``q`` (6,) rad lies on a touch's lift -> stand-off -> end line (joint-linear,
        within ``tol`` rad; of ``touches``, default the program's), the retract along it:
        [stand-off, lift] or [lift]."""
        for t in self.program if touches is None else touches:
            for a, b, back in ((t.q_standoff, t.q_end, [t.q_standoff, t.q_lift]),
                               (t.q_lift, t.q_standoff, [t.q_lift])):
                d = b - a
                s = float(np.clip((q - a) @ d / max(float(d @ d), 1e-30), 0.0, 1.0))
                if np.max(np.abs(q - (a + s * d))) <= tol:
                    return [np.asarray(v, dtype=float) for v in back]
        return None

    def _halt(self) -> None:
        try:
            self.robot.stop()
        except DeviceError:
            pass  # the link is gone; its driver halts on link loss itself

    # ------------------------------------------------------------------ one touch
    def _move(self, q: FloatArray, speed: float | FloatArray) -> bool:
        if self.workspace is not None:
            assert self.nominal is not None
            self.workspace.check(self.nominal, self.robot.joint_state().q, q,
                                 "session move")
        res = self.robot.move_to(q, speed, timeout=60.0)
        return res.reached

    def _recover(self) -> None:
        if self.robot.state is LinkState.FAULT:
            self.robot.close()
            self.robot.activate()

    def _record(self, t: TouchTarget, status: str, reading: float | None, raw: bytes = b"",
                flags: tuple[str, ...] = ()) -> TouchRecord:
        st = self.robot.joint_state()
        return TouchRecord(program_index=t.index, sample_id=f"t{t.index:04d}", face=t.face,
                           q=st.q, reading=reading, status=status,
                           timestamp=st.time + self.time_offset, raw=raw,
                           flags=tuple(sorted(set(flags) | set(st.flags))))

    def _touch(self, t: TouchTarget, hold: bool = False) -> TouchRecord:
        """One touch, recorded, then the retract; with ``hold`` (the next touch is a
        further stop of this contact) an ``ok`` touch keeps the contact instead."""
        held, self._held = self._held, None
        if t.same_contact and self._ended is not None and self._ended[0] == t.index - 1:
            # the contact failed where it would fail again: no motion
            self._ended = (t.index, self._ended[1])
            return self._record(t, "skipped", None, flags=(SKIPPED_FLAG + self._ended[1],))
        try:
            if t.same_contact and held is not None and held.program_index == t.index - 1:
                rec = self._next_stop(t, held.reading)
            else:
                rec = self._approach(t)
        except RangeError as err:
            rec = self._record(t, "saturated", None, flags=(str(err)[:80],))
        except SafetyError as err:  # refused before any motion: the program is at fault
            rec = self._record(t, "refused", None, flags=(str(err)[:120],))
        except DeviceError as err:
            rec = self._record(t, "fault", None, flags=(type(err).__name__,))
        self._recover()
        self._ended = (t.index, rec.status) if rec.status in ENDS_CONTACT else None
        if hold and rec.status == "ok":
            self._held = rec     # the robot stays on the approach line, in contact
            return rec
        try:
            retract = self.retract_moves(t)
        except SafetyError as err:       # no checked way back: the session must stop
            self._stop_after = err
            return rec
        for q in retract:  # retract, whatever happened
            try:
                if not self._move(q, self.speed):
                    self._recover()
            except SafetyError as err:   # the robot stays put; the session must stop
                self._stop_after = err
                break
        return rec

    def retract_moves(self, t: TouchTarget) -> list[FloatArray]:
        """Where touch ``t``'s retract goes, whatever happened: back along its approach
        line (stand-off, lift) if the robot stands on it; else, as after a fault or a
        refusal in the travel, to its lift pose directly or via home, each leg passing
        ``transit_clear``; a SafetyError (the session stops, nothing sent) if neither
        does. Without ``transit_clear``: stand-off, lift."""
        if self.transit_clear is None:
            return [t.q_standoff, t.q_lift]
        here = np.asarray(self.robot.joint_state().q, dtype=float)
        on = self._on_approach_line(here, [t])
        if on is not None:
            return on
        for legs in ([t.q_lift], [self.home, t.q_lift]):
            if self._clear(here, *legs):
                return [np.asarray(q, dtype=float) for q in legs]
        raise SafetyError(
            f"retract of touch {t.index}: the robot stands off its approach line (q = "
            f"{_deg(here)} deg) and no move from there to its lift pose, directly or via "
            "home, keeps clear of the fixture; nothing was sent: jog the robot clear (to "
            "home) and resume")

    def _approach(self, t: TouchTarget) -> TouchRecord:
        for q in (*t.via, t.q_lift, t.q_standoff):
            if not self._move(q, self.speed):
                return self._record(t, "fault", None, flags=("travel",))
        r0 = self.indicator.read()
        if r0.value > self.contact:   # touching something 10 mm before the face should be
            return self._record(t, "unexpected contact", r0.value, r0.raw,
                                flags=("at the stand-off",))
        path = t.q_end - t.q_standoff
        length = STANDOFF + OVERTRAVEL  # q_standoff to q_end along the tool axis
        steps = math.ceil(length / self.approach_step - 1e-9)
        for k in range(1, steps + 1):
            s = k / steps
            if not self._move(t.q_standoff + s * path, self.approach_speed):
                return self._record(t, "fault", None, flags=("approach",))
            r = self.indicator.read()
            if r.value > self.contact:
                return self._to_preload(t, s, r.value)
        return self._record(t, "no contact", None)

    def _to_preload(self, t: TouchTarget, s: float, reading: float) -> TouchRecord:
        """From ``s`` along ``t``'s stand-off -> end line, where the indicator reads
        ``reading`` (m), one move of the rest of the way to ``t.preload`` (clipped to
        the line), then settle, checking the reading follows the move."""
        length = STANDOFF + OVERTRAVEL  # q_standoff to q_end along the tool axis
        s_target = _on_segment(s + (t.preload - reading) / length)
        if not self._move(t.q_standoff + s_target * (t.q_end - t.q_standoff),
                          self.approach_speed):
            return self._record(t, "fault", None, flags=("preload",))
        return self._settle(t, reading + (s_target - s) * length)

    def _next_stop(self, t: TouchTarget, held: float | None) -> TouchRecord:
        """A further stop of the contact the previous touch left the robot in (its
        settled reading ``held``, m): one move along ``t``'s approach line (the previous
        touch's) by the preload still to go, then settle. The reading first confirms the
        contact; without one (or off the line) the robot goes back along the line and
        ``t`` is approached afresh; one more than :data:`SLIP_TOL` off the held stop's
        settled reading is 'slipped' (the ball slid while held), with no move."""
        here = np.asarray(self.robot.joint_state().q, dtype=float)
        path = t.q_end - t.q_standoff
        s = float((here - t.q_standoff) @ path / max(float(path @ path), 1e-30))
        r = self.indicator.read()
        on_line = 0.0 <= s <= 1.0 and np.max(np.abs(here - (t.q_standoff + s * path))) <= 1e-4
        if not (on_line and r.value > self.contact):
            for q in self.retract_moves(t):
                if not self._move(q, self.speed):
                    return self._record(t, "fault", None, flags=("same contact",))
            return self._approach(t)
        if held is not None and abs(r.value - held) > SLIP_TOL:
            # in contact still, but not where the held stop settled: the ball slid while
            # held; measuring on from here would take a point off the face for one on it
            return self._record(t, "slipped", r.value, r.raw, flags=(
                f"read {r.value * 1e3:.3f} mm where the held stop settled at "
                f"{held * 1e3:.3f} mm",))
        return self._to_preload(t, s, r.value)

    def _settle(self, t: TouchTarget, expected: float | None = None) -> TouchRecord:
        """Settle and record; ``expected`` (m): what the reading should be if the plunger
        followed the last move (a ball on a plane stays put while the indicator moves
        along its axis). A settled reading off it by more than :data:`SLIP_TOL` is
        ``slipped``: the ball slid over an edge or something else took the load, and
        the reading is not a point on the face. Without ``expected``, no such check."""
        status, value, raw = settle(self.indicator, self.robot, k=self.stable_k,
                                    tol=self.stable_tol, timeout=self.settle_timeout,
                                    window=self.window)
        if (status in ("ok", "out of window") and value is not None and expected is not None
                and abs(value - expected) > SLIP_TOL):
            return self._record(t, "slipped", value, raw, flags=(
                f"read {value * 1e3:.3f} mm where the move made {expected * 1e3:.3f} mm",))
        return self._record(t, status, value, raw)


def _on_segment(s: float) -> float:
    """A fraction ``s`` of the stand-off -> end line clipped to it: the move to a preload
    is computed from a reading, and a spurious one (far above the preload) must not send
    the robot behind the stand-off, nor past the end, off the segment the program was
    checked for. The settled reading then misses what the move should have made of it
    (:data:`SLIP_TOL`)."""
    return min(max(s, 0.0), 1.0)


def _deg(q: FloatArray) -> str:
    """Joint angles (6,) rad as ``a, b, ...`` in degrees, for messages."""
    return ", ".join(f"{v:.1f}" for v in np.degrees(q))


SLIP_TOL = 0.1e-3
"""How far (m) a settled reading may be from what the last move along the approach line
should make of the reading before it (:meth:`Session._settle`), and the reading a
further stop starts from may be from the held stop's settled one. On the twin (670
touches, 67 contacts) a touch on a face is within 0.048 mm of it (99 % within 0.019);
a ball that slid off a block top's edge read 3.3-5.1 mm off."""

SKIPPED_FLAG = "its contact ended earlier: "
"""A 'skipped' touch's flag, before the status that ended its contact."""

ENDS_CONTACT = frozenset({"slipped", "no contact", "saturated", "unexpected contact",
                          "refused"})
"""Statuses that end a contact: its further stops would meet the same (the same line,
the same face) and are 'skipped' with no motion. After a fault, an unstable or an
out-of-window reading the next stop is approached afresh."""

_E = TypeVar("_E", bound=DialcalError)


def _stopped(err: _E) -> _E:
    """``err`` marked as a session stopped part-way (:attr:`DialcalError.resumable`)."""
    err.resumable = True
    return err


def settle(indicator: Indicator, robot: RobotLink, *, k: int, tol: float, timeout: float,
           window: tuple[float, float]) -> tuple[str, float | None, bytes]:
    """Wait until the robot is stationary and ``k`` consecutive readings agree within
    ``tol`` m (then their mean), at most ``timeout`` s on the robot's clock. Status
    'ok', 'out of window' (stable, outside the preload window) or 'unstable' (then the
    last reading); also the last raw frame."""
    t0 = robot.clock()
    values: list[float] = []
    raw = b""
    while robot.clock() - t0 < timeout:
        r = indicator.read()
        raw = r.raw
        values.append(r.value)
        recent = values[-k:]
        if len(recent) == k and max(recent) - min(recent) <= tol and robot.is_stationary():
            value = float(np.mean(recent))
            return ("ok" if window[0] <= value <= window[1] else "out of window"), value, raw
    return "unstable", (values[-1] if values else None), raw


__all__ = ["Session", "TouchTarget", "generate_program", "settle"]
