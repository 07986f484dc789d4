"""The MuJoCo twin: a TRUE HSR-JR680 (nominal + injected errors) pressing a dial
indicator on a gauge fixture at its TRUE pose.

:class:`Twin` is the cell: it composes the profile (:mod:`sim.profile`), the truth
draw (:mod:`sim.truth`), the model (:mod:`sim.mjcf`), the commanded motion
(:mod:`sim.trajectory`) and the indicator's readout (:mod:`sim.readout`), and owns the
servo loop: set-points at :attr:`Twin.control_period`, physics at the profile's time
step, protective stops on plunger over-travel and fixture collisions. The encoder
reports the motor side (the servo target), as on a geared arm; with repeatability on,
every stop adds a fresh unobserved motor-to-link offset.

Time is simulation time: nothing here reads the wall clock; a twin is bit-for-bit
repeatable for a seed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from calib.gauge import Gauge
from calib.kinematics import I_TOOL, N_JOINTS, FloatArray
from calib.robot import Robot
from sim.mjcf import build_mjcf
from sim.profile import TwinProfile
from sim.readout import Contact, Probe, display
from sim.trajectory import Trajectory
from sim.truth import draw_truth, write_truth


class Twin:
    """The simulated cell. Advance it with :meth:`step`; command it with :meth:`command`."""

    control_period = 0.01  # servo set-points at 100 Hz; physics at 2 kHz

    def __init__(self, nominal: Robot, gauge: Gauge, profile: TwinProfile,
                 seed: int | None = None, initial_q: FloatArray | None = None) -> None:
        self.nominal = nominal
        self.gauge = gauge
        self.profile = profile
        self.seed = profile.seed if seed is None else seed
        self.truth = draw_truth(nominal, gauge, profile, self.seed)
        self.rng = np.random.default_rng(self.seed + 1_000_003)
        self.xml = build_mjcf(self.truth.robot, gauge, self.truth.planes, profile)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.dt = self.model.opt.timestep
        self.probe = Probe(self.model, gauge.ids)
        q0 = np.zeros(N_JOINTS) if initial_q is None else np.asarray(initial_q, dtype=float)
        self.motor = q0.copy()
        self.offset = np.zeros(N_JOINTS)  # repeatability: unobserved motor-to-link offset
        self.data.qpos[:N_JOINTS] = q0
        self.data.ctrl[:] = q0
        self.traj: Trajectory | None = None
        self.halted = False
        self._sat_guard = True
        self._col_guard = True
        self.flags: set[str] = set()
        self.collisions: list[str] = []
        #: (sim time s, kind, text) of protective stops: 'saturated', 'collision'
        self.events: list[tuple[float, str, str]] = []
        mujoco.mj_forward(self.model, self.data)
        self._settle_static()

    # ---- time
    @property
    def time(self) -> float:
        """Simulation time, s."""
        return float(self.data.time)

    def _settle_static(self) -> None:
        # start at rest, sagged: the servo equilibrium under gravity
        for _ in range(2000):
            mujoco.mj_step(self.model, self.data)
        self.data.time = 0.0

    def rest(self, key: int) -> None:
        """Put the cell at rest at the present motor command, as if it had waited there
        long (plunger free, sagged servo equilibrium), and re-seed the twin's random
        effects from (seed, key). A session calls this at the start of touch ``key`` so
        that every touch is a function of the program and the seed only: a session
        resumed after a crash gives the samples of an uninterrupted one. Simulation time
        runs on (it is not part of a sample)."""
        if self.traj is not None:
            # a finished move ends at its target; an unfinished one (the retract after a
            # fault did not complete) stops where the motors are
            if self.time >= self.traj.end - 1e-9:
                self.motor = self.traj.at(self.traj.end)[0]
            self.traj = None
        t = self.time
        self.rng = np.random.default_rng([self.seed, 1_000_003, int(key)])
        rep = np.radians(self.profile.effects.repeatability_deg)
        self.offset = self.rng.normal(0.0, rep, N_JOINTS) if rep > 0 else np.zeros(N_JOINTS)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:N_JOINTS] = self.motor + self.offset
        self.data.ctrl[:N_JOINTS] = self.motor + self.offset
        mujoco.mj_forward(self.model, self.data)
        self._settle_static()
        self.data.time = t
        self.halted = False
        self._sat_guard = True
        self._col_guard = True
        self.flags.clear()

    def step(self, duration: float) -> None:
        """Advance by ``duration`` s of simulation, following the commanded trajectory."""
        end = self.time + duration
        n_sub = max(1, round(self.control_period / self.dt))
        while self.time < end - 1e-12:
            if self.traj is not None and not self.halted:
                q, _ = self.traj.at(self.time)
                self.motor = q
                if self.time >= self.traj.end:
                    self.traj = None
            self.data.ctrl[:N_JOINTS] = self.motor + self.offset
            steps = min(n_sub, max(1, round((end - self.time) / self.dt)))
            mujoco.mj_step(self.model, self.data, nstep=steps)
            if not np.all(np.isfinite(self.data.qpos)):
                raise FloatingPointError("twin: the simulation became unstable (NaN)")
            self._watch()

    def _watch(self) -> None:
        """Protective stop on plunger over-travel; report fixture collisions."""
        c = self.contact(fresh=False)
        if c.status == "saturated":
            if self._sat_guard and not self.halted:
                self.halt()
                self.flags.add("saturated")
                self.events.append((self.time, "saturated",
                                    f"plunger at its travel on {c.face}: protective stop"))
        else:
            self._sat_guard = True
        hit = self._link_collision()
        if hit is None:
            self._col_guard = True
        elif self._col_guard and not self.halted:
            self.collisions.append(f"t={self.time:.3f}s {hit}")
            self.events.append((self.time, "collision", hit))
            self.flags.add("collision")
            self.halt()

    def _link_collision(self) -> str | None:
        return self.probe.link_collision(self.data)

    # ---- commands
    def command(self, q: FloatArray, speed: FloatArray, accel: FloatArray) -> None:
        """Start a joint move of the motors to q (rad) within speed / accel limits."""
        self.halted = False
        self.flags.discard("saturated")
        # a command issued while saturated (the retract) must not be stopped at once
        self._sat_guard = self.contact(fresh=False).status != "saturated"
        self._col_guard = self._link_collision() is None
        self.flags.discard("collision")
        rep = np.radians(self.profile.effects.repeatability_deg)
        # a new stop: the link ends where the motor says, give or take the scatter
        self.offset = self.rng.normal(0.0, rep, N_JOINTS) if rep > 0 else np.zeros(N_JOINTS)
        self.traj = Trajectory.plan(self.motor.copy(), np.asarray(q, dtype=float), self.time,
                                    np.asarray(speed, dtype=float),
                                    np.asarray(accel, dtype=float))

    def halt(self) -> None:
        """Stop where the motors are now."""
        self.traj = None
        self.halted = True

    @property
    def moving(self) -> bool:
        return self.traj is not None

    # ---- sensing
    def joint_state(self) -> tuple[FloatArray, FloatArray]:
        """Encoder angles (motor side, rad) and their rates."""
        if self.traj is not None:
            q, dq = self.traj.at(self.time)
            return q, dq
        return self.motor.copy(), np.zeros(N_JOINTS)

    def link_angles(self) -> FloatArray:
        """The TRUE link angles (evaluation only)."""
        return self.data.qpos[:N_JOINTS].copy()

    def contact(self, fresh: bool = True) -> Contact:
        """What the stylus touches and the geometric displacement (penetration added).

        Contacts in MjData belong to the state before the last step; ``fresh``
        recomputes them for the present positions, so that dist and q_plunger describe
        one instant (the watchdog between steps skips that)."""
        if fresh:
            mujoco.mj_forward(self.model, self.data)
        return self.probe.contact(self.data)

    def indicator_value(self, window: int = 20) -> tuple[float, Contact]:
        """What the indicator displays (m): physics, then the device's own effects.

        Like a real digital indicator, the display integrates: the geometric
        displacement is averaged over ``window`` physics steps (10 ms at 0.5 ms); a
        settled plunger reads one number over it (below 1 nm of spread at 30-55 deg of
        tilt, ``tests/sim/test_twin.py``). The status is the one seen most often in the
        window (:func:`sim.readout.display`)."""
        samples: list[Contact] = []
        for _ in range(window):
            self.step(self.dt)
            samples.append(self.contact())
        gain = float(self.truth.robot.kin_vector()[I_TOOL + 3])
        return display(samples, self.profile.effects, gain, self.time, self.rng)

    # ---- truth (evaluation only)
    def write_truth(self, folder: str | Path) -> tuple[Path, Path]:
        """``true_robot.yaml`` and ``true_faces.yaml`` for ``dialcal compare --truth``."""
        return write_truth(self.truth, folder,
                           f"twin profile {self.profile.name} (seed {self.seed})")

    def describe(self) -> dict[str, Any]:
        """Identity of the twin for session metadata (no truth in it)."""
        return {"profile": self.profile.name, "seed": self.seed, "dt_s": self.dt,
                "mujoco": mujoco.__version__}
