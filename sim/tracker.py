"""The twin as a tracker (evaluation only): the PHYSICAL stylus-ball centre and flange
pose of the twin's cell at commanded joint angles.

The cell is taken at rest under gravity: the joints are position servos of finite
stiffness ``kp`` (:mod:`sim.mjcf`), so the links settle where the servo torque holds the
gravity torque, ``kp (q_cmd - q) + qfrc_passive(q) = qfrc_bias(q)`` at zero velocity
(``qfrc_passive`` carries the gravity compensation of the plunger body). The equilibrium
is solved statically by fixed-point iteration on MuJoCo's own forces (``mj_forward``):
``q <- q + r(q) / kp`` with ``r`` the residual joint torque; the sag is ~1e-5 rad, so a
handful of iterations reach ``|r| / kp < 1e-13`` rad. The plunger is free (reading 0, at
its rest stop) and contacts are disabled (``mjDSBL_CONTACT``), so any pose of the
workspace can be measured, through the fixture or not.

What the fit never sees: a session reads only encoders and the indicator; this module
is for judging a calibration against what a laser tracker on the real cell would see.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from calib.gauge import Gauge
from calib.kinematics import N_JOINTS, FloatArray
from calib.robot import Robot
from calib.synthetic import Truth
from sim.profile import TwinProfile
from sim.twin import Twin

#: the static equilibrium is solved to this joint-angle step, rad (1e-13 rad at 2 m is
#: 2e-10 mm): far below what any figure shows
EQUILIBRIUM_TOL_RAD = 1e-13
MAX_ITERATIONS = 50


class EquilibriumError(RuntimeError):
    """The static equilibrium did not converge (a joint too soft for its load)."""


@dataclass(frozen=True)
class Tracked:
    """What the tracker measured at N commanded poses (base frame, SI).

    ``ball`` (N, 3) m: the stylus-ball centre; ``flange_pos`` (N, 3) m and
    ``flange_quat`` (N, 4) (w, x, y, z): the flange frame; ``link_q`` (N, 6) rad: the
    settled link angles; ``residual_Nm`` (N, 6): the joint torque left at equilibrium."""

    ball: FloatArray
    flange_pos: FloatArray
    flange_quat: FloatArray
    link_q: FloatArray
    residual_Nm: FloatArray


class Tracker:
    """Measure the twin's physical stylus at commanded joint angles (see the module)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = _copy(model)
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self.data = mujoco.MjData(self.model)
        # the servos' gains: the position actuators of joints 1..6, in joint order
        kp = np.zeros(N_JOINTS)
        for a in range(self.model.nu):
            j = int(self.model.actuator_trnid[a, 0])
            kp[int(self.model.jnt_dofadr[j])] = float(self.model.actuator_gainprm[a, 0])
        if np.any(kp <= 0):
            raise ValueError("tracker: every arm joint needs a position servo")
        self.kp = kp
        self.site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "ball_centre")
        self.flange = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "flange")

    def residual(self, q_cmd: FloatArray, q: FloatArray) -> FloatArray:
        """The joint torque (6,) N m left over at rest at link angles ``q`` with the
        servos commanded to ``q_cmd`` (rad): actuator + passive - bias (gravity)."""
        d = self.data
        d.qpos[:] = 0.0
        d.qvel[:] = 0.0
        d.qpos[:N_JOINTS] = q
        d.ctrl[:N_JOINTS] = q_cmd
        mujoco.mj_forward(self.model, d)
        return np.asarray(d.qfrc_actuator[:N_JOINTS] + d.qfrc_passive[:N_JOINTS]
                          - d.qfrc_bias[:N_JOINTS])

    def settle(self, q_cmd: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Link angles (6,) rad at rest for the command ``q_cmd`` (6,) rad and the
        residual torque (6,) N m there; mj_forward has been run at them."""
        q_cmd = np.asarray(q_cmd, dtype=float)
        q = q_cmd.copy()
        for _ in range(MAX_ITERATIONS):
            step = self.residual(q_cmd, q) / self.kp
            q = q + step
            if np.max(np.abs(step)) < EQUILIBRIUM_TOL_RAD:
                return q, self.residual(q_cmd, q)
        raise EquilibriumError(f"tracker: no static equilibrium at q_cmd {q_cmd} rad "
                               f"(last step {np.max(np.abs(step)):.3g} rad)")

    def measure(self, q_cmd: FloatArray) -> Tracked:
        """The physical stylus and flange at commanded angles ``q_cmd`` (N, 6) rad."""
        q_cmd = np.atleast_2d(np.asarray(q_cmd, dtype=float))
        n = q_cmd.shape[0]
        ball, pos, quat = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 4))
        link, res = np.zeros((n, N_JOINTS)), np.zeros((n, N_JOINTS))
        for k in range(n):
            link[k], res[k] = self.settle(q_cmd[k])
            ball[k] = self.data.site_xpos[self.site]
            pos[k] = self.data.xpos[self.flange]
            quat[k] = self.data.xquat[self.flange]
        return Tracked(ball, pos, quat, link, res)


def twin_tracker(nominal: Robot, gauge: Gauge, profile: TwinProfile,
                 seed: int | None = None) -> tuple[Tracker, Truth]:
    """The tracker of the twin (nominal, gauge, profile, seed) and its truth: the very
    model :class:`sim.twin.Twin` builds and runs (so the two cannot drift apart), in a
    copy with contacts off; the cell itself is not run."""
    twin = Twin(nominal, gauge, profile, seed=seed)
    return Tracker(twin.model), twin.truth


def _copy(model: mujoco.MjModel) -> mujoco.MjModel:
    """An independent copy of a model (the tracker changes its option flags)."""
    import copy

    return copy.deepcopy(model)
