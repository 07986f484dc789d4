"""Workspace limits: a box in the robot's base frame that the flange and the stylus ball
must stay inside, on the nominal model, along a whole joint move (the rig YAML's
``limits.workspace_mm: {min: [x, y, z], max: [x, y, z]}``).

Joint, speed and acceleration limits are the robot link's (:class:`drivers.base.Limits`,
checked by :meth:`drivers.base.RobotLink.move_to` before any frame: the target, the
profile speed and the profile acceleration = deceleration every move commands, which
the CANopen link writes as 0x6081 / 0x6083 / 0x6084); this one needs the kinematics, so
the rig checks it before it asks the link to move.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.kinematics import FloatArray, chain, stylus
from calib.robot import Robot
from drivers.errors import SafetyError


@dataclass(frozen=True)
class Workspace:
    """Box (m) for the flange origin and the stylus ball."""

    lo: FloatArray
    hi: FloatArray

    def violation(self, nominal: Robot, q0: FloatArray, q1: FloatArray, samples: int = 11
                  ) -> str | None:
        """None if the joint-linear move q0 -> q1 stays inside, else what leaves (text)."""
        s = np.linspace(0.0, 1.0, samples)[:, None]
        path = np.asarray(q0, dtype=float) + s * (np.asarray(q1) - np.asarray(q0))
        kin = nominal.kin_vector()
        pts = {"flange": chain(kin, path).frames[:, -1, :3, 3],
               "stylus": stylus(kin, path, np.zeros(samples))}
        for name, p in pts.items():
            out = (p < self.lo) | (p > self.hi)
            if np.any(out):
                k, axis = np.argwhere(out)[0]
                return (f"the {name} would reach {'xyz'[axis]} = {p[k, axis] * 1e3:.1f} mm, "
                        f"outside the workspace {self.lo[axis] * 1e3:g}..{self.hi[axis] * 1e3:g}"
                        " mm (limits.workspace_mm)")
        return None

    def check(self, nominal: Robot, q0: FloatArray, q1: FloatArray, where: str) -> None:
        """Raise SafetyError (nothing sent) if the move leaves the box."""
        why = self.violation(nominal, q0, q1)
        if why is not None:
            raise SafetyError(f"{where}: refused, {why}; nothing was sent")
