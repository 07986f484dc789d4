"""The twin controller's motion: a synchronised trapezoidal joint move, evaluated at
simulation time (the set-points the servos follow)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.kinematics import FloatArray
from drivers.base import move_time


@dataclass
class Trajectory:
    """A synchronised trapezoidal joint move from q0 to q1 (6,) rad starting at t0 (sim s)."""

    q0: FloatArray
    q1: FloatArray
    t0: float
    duration: float
    t_acc: float

    @staticmethod
    def plan(q0: FloatArray, q1: FloatArray, t0: float, speed: FloatArray,
             accel: FloatArray) -> Trajectory:
        """The move within per-joint ``speed`` (rad/s) and ``accel`` (rad/s^2): every
        joint takes the time of the slowest one's trapezoid."""
        t_acc_j = speed / accel
        duration = float(move_time(q0, q1, speed, accel)[0]) if np.size(q0) else 0.0
        t_acc = float(min(np.max(t_acc_j), duration / 2)) if duration > 0 else 0.0
        return Trajectory(q0.copy(), q1.copy(), t0, duration, t_acc)

    def at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Position (rad) and velocity (rad/s) at sim time t."""
        if self.duration <= 0 or t >= self.t0 + self.duration:
            return self.q1.copy(), np.zeros_like(self.q1)
        tau = max(t - self.t0, 0.0)
        ta, big_t = self.t_acc, self.duration
        vpk = 1.0 / (big_t - ta)  # peak of the normalised profile s(t) in [0, 1]
        if tau < ta:
            s, ds = 0.5 * vpk / ta * tau**2, vpk / ta * tau
        elif tau < big_t - ta:
            s, ds = 0.5 * vpk * ta + vpk * (tau - ta), vpk
        else:
            rem = big_t - tau
            s, ds = 1.0 - 0.5 * vpk / ta * rem**2, vpk / ta * rem
        return self.q0 + s * (self.q1 - self.q0), ds * (self.q1 - self.q0)

    @property
    def end(self) -> float:
        """Sim time at which the move ends, s."""
        return self.t0 + self.duration
