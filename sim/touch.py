"""Touch motions on the twin: stand-off poses and a move-approach-settle-read cycle.

Used by tests and the twin benchmark. The rig session (issue 6) owns the real logic
(approach while watching the indicator, preload window, stability checks); this is
the minimal honest version: plan on the NOMINAL model, run on the TRUE twin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.kinematics import FloatArray
from calib.poses import lift, standoff
from sim.twin import Twin

__all__ = ["TouchResult", "lift", "standoff", "touch"]


@dataclass(frozen=True)
class TouchResult:
    """One touch on the twin: reported joints, indicator value, contact status."""

    q: FloatArray
    reading: float
    status: str
    face: str | None
    time: float
    flags: frozenset[str] = frozenset()


def _go(twin: Twin, q: FloatArray, speed: FloatArray, accel: FloatArray) -> None:
    twin.command(q, speed, accel)
    twin.step(twin.traj.duration if twin.traj else 0.0)


def touch(twin: Twin, q_contact: FloatArray, q_standoff: FloatArray, *,
          speed: FloatArray, accel: FloatArray, q_lift: FloatArray | None = None,
          approach_speed: float = 0.02, settle: float = 0.3) -> TouchResult:
    """Via the lift pose (if given) to the stand-off, approach the contact pose slowly,
    settle, read, retract to the stand-off and the lift pose. ``flags`` name the
    protective stops (saturated, collision) that happened during this touch."""
    n_events = len(twin.events)
    if q_lift is not None:
        _go(twin, q_lift, speed, accel)
    _go(twin, q_standoff, speed, accel)
    twin.command(q_contact, np.full(6, approach_speed), accel)
    twin.step((twin.traj.duration if twin.traj else 0.0) + settle)
    value, c = twin.indicator_value()
    q, _ = twin.joint_state()
    result = TouchResult(q=q, reading=value, status=c.status, face=c.face, time=twin.time,
                         flags=frozenset(e[1] for e in twin.events[n_events:]))
    _go(twin, q_standoff, speed, accel)
    if q_lift is not None:
        _go(twin, q_lift, speed, accel)
    return result
