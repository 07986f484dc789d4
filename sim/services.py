"""What a rig asks of ``sim`` by name (through :func:`drivers.registry.start_services`),
so that ``rig`` never imports ``sim``: build and register the twin of a rig's ``twin:``
key, and start the wire-level emulators of ``emulate: true`` (fed by the twin when
there is one: hardware-in-the-loop).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from calib.errors import ConfigError
from calib.gauge import load_gauge
from calib.io import config_path
from calib.robot import load_robot
from drivers.base import Limits


@dataclass
class Services:
    """Running helpers of a rig: stop them last; ``truth_writer`` exists with a twin."""

    indicator_options: dict[str, Any]
    robot_options: dict[str, Any]
    running: list[Any] = field(default_factory=list)
    truth_writer: Callable[[Path], Path] | None = None
    #: the twin's per-touch reset (:meth:`sim.twin.Twin.rest`), for repeatable sessions
    begin_touch: Callable[[int], None] | None = None
    describe: dict[str, Any] = field(default_factory=dict)


@dataclass
class TrackerService:
    """The twin as a tracker (evaluation only, :mod:`sim.tracker`): ``measure(q)`` with
    commanded angles (N, 6) rad gives the physical stylus-ball centre (N, 3) m, the
    flange origin (N, 3) m and the flange quaternion (N, 4) (w, x, y, z), base frame;
    ``write_truth(folder)`` writes the twin's true_robot.yaml and true_faces.yaml."""

    measure: Callable[[Any], tuple[Any, Any, Any]]
    write_truth: Callable[[Path], tuple[Path, Path]]
    describe: dict[str, Any]


def tracker_for_rig(*, twin: dict[str, Any], base: Path) -> TrackerService:
    """The tracker of the twin a rig's ``twin:`` key builds (same truth draw, same
    model, same seed); no cell runs and nothing is registered."""
    from sim.profile import load_profile
    from sim.tracker import twin_tracker
    from sim.truth import write_truth

    paths = {k: config_path(base, twin[k]) for k in ("robot", "gauge", "profile")}
    profile = load_profile(paths["profile"])
    seed = profile.seed if twin.get("seed") is None else int(twin["seed"])
    tracker, truth = twin_tracker(load_robot(paths["robot"]), load_gauge(paths["gauge"]),
                                  profile, seed)

    def measure(q: Any) -> tuple[Any, Any, Any]:
        m = tracker.measure(q)
        return m.ball, m.flange_pos, m.flange_quat

    header = f"twin profile {profile.name} (seed {seed})"
    return TrackerService(measure, lambda folder: write_truth(truth, folder, header),
                          {"profile": profile.name, "seed": seed})


def start_for_rig(*, twin: dict[str, Any] | None, emulate: bool, indicator: dict[str, Any],
                  robot: dict[str, Any], limits: Limits, base: Path,
                  indicator_source: Callable[[], float] | None = None) -> Services:
    """Start the twin and/or the emulators of a rig; return the options to open with."""
    from sim.backends import register_twin
    from sim.profile import load_profile
    from sim.twin import Twin

    svc = Services(dict(indicator), dict(robot))
    cell = None
    if twin is not None:
        paths = {k: config_path(base, twin[k]) for k in ("robot", "gauge", "profile")}
        cell = Twin(load_robot(paths["robot"]), load_gauge(paths["gauge"]),
                    load_profile(paths["profile"]), seed=twin.get("seed"))
        register_twin(str(twin.get("name", "main")), cell)
        svc.truth_writer = lambda folder: cell.write_truth(folder)[0]
        svc.begin_touch = cell.rest
        svc.describe = cell.describe()
    if emulate:
        from sim.emulators.controller import ControllerEmulator
        from sim.emulators.indicator import IndicatorEmulator

        hooks: dict[str, Any] = {}
        source = indicator_source or (lambda: 0.005)
        if cell is not None:
            from sim.emulators.twin_bridge import LockstepBridge, TwinBridge

            kind = str(twin.get("bridge", "lockstep")) if twin else "lockstep"
            cpr = list(svc.robot_options["counts_per_rev"])
            family = str(svc.indicator_options["driver"]).removeprefix("serial-")
            if kind == "lockstep":
                bridge: TwinBridge = LockstepBridge(cell, cpr, frame_family=family).start()
            elif kind == "realtime":
                bridge = TwinBridge(cell, cpr).start()
            else:
                raise ConfigError(f"twin.bridge: expected 'lockstep' or 'realtime', got "
                                  f"{kind!r}")
            svc.running.append(bridge)
            svc.begin_touch = bridge.rest
            source = bridge.indicator_source
            hooks = {"position_source": bridge.positions, "on_move": bridge.on_move,
                     "on_halt": bridge.on_halt, "fault_source": bridge.faulted}
        ind, rob = svc.indicator_options, svc.robot_options
        family = str(ind["driver"]).removeprefix("serial-")
        emu = IndicatorEmulator(family, source, mode=str(ind.get("mode", "request"))).start()
        svc.running.append(emu)
        ind["port"] = emu.port
        ctl = ControllerEmulator(channel=str(rob.get("channel", "dialcal")),
                                 interface=str(rob.get("interface", "virtual")),
                                 node_id=int(rob.get("node_id", 1)),
                                 heartbeat_ms=int(rob.get("heartbeat_ms", 100)), **hooks).start()
        svc.running.append(ctl)
    return svc
