"""The jog-and-measure session, automated: one ``Session`` drives any backend set.

A pose program is planned on the NOMINAL model only (the session never sees a truth):
for each touch, the pose where the nominal stylus just touches the nominal face, a
stand-off 10 mm back along the tool axis, an end pose 12 mm past the touch, and a lift
pose clear of the face. A touch then is:

1. travel: lift pose, stand-off (fast);
2. approach: along the stand-off -> end line in 1 mm steps while watching the
   indicator; at the first contact (> 0.2 mm) one move of the remaining distance to the
   target preload (inside the window, default 3-8 mm of the 12.7 mm travel);
3. settle: until the robot is stationary and k consecutive readings agree within a
   tolerance (else 'unstable');
4. record: committed to the store before it is counted; then retract (stand-off, lift).

No contact along the whole line is 'no contact'; an over-range reading is 'saturated';
a motion the limits refuse is 'refused' (nothing was sent);
a controller fault (e.g. the twin's protective stop on a collision) is 'fault' and the
link is re-activated. None of these stops the session.

This is the first slice of issue 6: no optimal design of the program yet (touches are
spread at random over each face), no manual jog mode, no live Rerun logging.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from calib.errors import DeviceError, RangeError, SafetyError
from calib.gauge import Gauge
from calib.kinematics import FloatArray
from calib.poses import lift, standoff
from calib.robot import Robot
from calib.synthetic import plan_touches
from drivers.base import Indicator, LinkState, RobotLink
from rig.store import SessionStore, TouchRecord


@dataclass(frozen=True)
class TouchTarget:
    """One planned touch (joint angles rad)."""

    index: int
    face: str
    q_touch: FloatArray
    q_standoff: FloatArray
    q_end: FloatArray
    q_lift: FloatArray
    preload: float


def generate_program(nominal: Robot, gauge: Gauge, n_touches: int, seed: int = 0, *,
                     faces: list[str] | None = None, tilt_max_deg: float = 40.0,
                     margin: float = 0.01, small_face_margin: float = 0.003,
                     window: tuple[float, float] = (0.003, 0.008)) -> list[TouchTarget]:
    """Touches spread over the faces (equal shares), planned on the nominal model."""
    rng = np.random.default_rng(seed)
    faces = faces or list(gauge.ids)
    per = [n_touches // len(faces) + (1 if i < n_touches % len(faces) else 0)
           for i in range(len(faces))]
    out: list[TouchTarget] = []
    for fid, k in zip(faces, per, strict=True):
        face = gauge.faces[gauge.index(fid)]
        small = face.size is not None and float(np.min(face.size)) < 4 * margin
        q = plan_touches(nominal, gauge, fid, k, rng, np.radians(tilt_max_deg),
                         preload=(0.0, 0.0), margin=small_face_margin if small else margin)
        so = standoff(nominal, q, 0.010)
        end = standoff(nominal, q, -0.012)
        li = lift(nominal, q, face.normal, 0.12)
        # every pose of a touch must be inside the joint limits, or the touch is dropped
        ok = (nominal.within_limits(so) & nominal.within_limits(end)
              & nominal.within_limits(li))
        q, so, end, li = q[ok], so[ok], end[ok], li[ok]
        for i in range(q.shape[0]):
            out.append(TouchTarget(len(out), fid, q[i], so[i], end[i], li[i],
                                   float(rng.uniform(window[0] + 0.0005, window[1] - 0.0005))))
    return out


class Session:
    """Run a program on an indicator and a robot link, into a store."""

    def __init__(self, indicator: Indicator, robot: RobotLink, program: list[TouchTarget],
                 store: SessionStore, *, speed: FloatArray, approach_speed: float = 0.05,
                 window: tuple[float, float] = (0.003, 0.008), contact_mm: float = 0.2,
                 stable_k: int = 3, stable_tol: float = 2e-6, settle_timeout: float = 3.0,
                 progress: Callable[[TouchRecord], None] | None = None) -> None:
        self.indicator = indicator
        self.robot = robot
        self.program = program
        self.store = store
        self.speed = np.asarray(speed, dtype=float)
        self.approach_speed = approach_speed
        self.window = window
        self.contact = contact_mm / 1000.0
        self.stable_k = stable_k
        self.stable_tol = stable_tol
        self.settle_timeout = settle_timeout
        self.progress = progress

    def run(self) -> dict[str, int]:
        """All touches not yet in the store (a resume continues where it stopped)."""
        done = self.store.done()
        self.indicator.open()
        self.robot.activate()
        for t in self.program:
            if t.index in done:
                continue
            rec = self._touch(t)
            self.store.add(rec)  # committed before it is counted or shown
            if self.progress is not None:
                self.progress(rec)
        return self.store.counts()

    # ------------------------------------------------------------------ one touch
    def _move(self, q: FloatArray, speed: float | FloatArray) -> bool:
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
                           q=st.q, reading=reading, status=status, timestamp=st.time, raw=raw,
                           flags=tuple(sorted(set(flags) | set(st.flags))))

    def _touch(self, t: TouchTarget) -> TouchRecord:
        try:
            rec = self._approach(t)
        except RangeError as err:
            rec = self._record(t, "saturated", None, flags=(str(err)[:80],))
        except SafetyError as err:  # refused before any motion: the program is at fault
            rec = self._record(t, "refused", None, flags=(str(err)[:120],))
        except DeviceError as err:
            rec = self._record(t, "fault", None, flags=(type(err).__name__,))
        self._recover()
        for q in (t.q_standoff, t.q_lift):  # retract, whatever happened
            if not self._move(q, self.speed):
                self._recover()
        return rec

    def _approach(self, t: TouchTarget) -> TouchRecord:
        for q in (t.q_lift, t.q_standoff):
            if not self._move(q, self.speed):
                return self._record(t, "fault", None, flags=("travel",))
        path = t.q_end - t.q_standoff
        length = 0.022  # stand-off 10 mm + 12 mm past the nominal touch
        steps = round(length / 0.001)
        for k in range(1, steps + 1):
            s = k / steps
            if not self._move(t.q_standoff + s * path, self.approach_speed):
                return self._record(t, "fault", None, flags=("approach",))
            r = self.indicator.read()
            if r.value > self.contact:
                # one move of the remaining distance to the target preload
                s_target = min(s + (t.preload - r.value) / length, 1.0)
                if not self._move(t.q_standoff + s_target * path, self.approach_speed):
                    return self._record(t, "fault", None, flags=("preload",))
                return self._settle(t)
        return self._record(t, "no contact", None)

    def _settle(self, t: TouchTarget) -> TouchRecord:
        t0 = self.robot.clock()
        values: list[float] = []
        raw = b""
        while self.robot.clock() - t0 < self.settle_timeout:
            r = self.indicator.read()
            raw = r.raw
            values.append(r.value)
            recent = values[-self.stable_k:]
            if (len(recent) == self.stable_k and max(recent) - min(recent) <= self.stable_tol
                    and self.robot.is_stationary()):
                value = float(np.mean(recent))
                lo, hi = self.window
                status = "ok" if lo <= value <= hi else "out of window"
                return self._record(t, status, value, raw)
        return self._record(t, "unstable", values[-1] if values else None, raw)
