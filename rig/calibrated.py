"""The calibrated robot a command is given (``compensate``, ``frame``, ``validate``):
its ``--robot`` must be a calibration, a robot YAML with the ``calibration:`` block a
fit writes (:func:`require_calibrated`), and, where a ``--nominal`` comes with it, a
calibration of that nominal's robot (:func:`check_same_robot`). Refusals are one
ConfigError naming the files, before any other work.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from calib.errors import ConfigError
from calib.ik import wrap_angles
from calib.robot import Robot, load_robot


def require_calibrated(robot: Robot, path: str | Path, command: str,
                       nominal: Robot | None = None) -> None:
    """Refuse a ``--robot`` without the ``calibration:`` block: a ConfigError naming the
    file and what ``command`` takes; with the ``nominal`` model of the same command
    holding such a block, the message asks whether the two were swapped."""
    if robot.calibration is not None:
        return
    swapped = (" (--nominal has one: are --robot and --nominal swapped?)"
               if nominal is not None and nominal.calibration is not None else "")
    raise ConfigError(f"--robot {path}: no calibration: block, so not a calibrated robot "
                      f"({command} takes as --robot the robot_calibrated.yaml a fit writes, "
                      f"dialcal calibrate or compare){swapped}")


def load_calibrated(robot_path: str | Path, command: str) -> Robot:
    """The calibrated robot of ``--robot`` (:func:`require_calibrated`)."""
    robot = load_robot(robot_path)
    require_calibrated(robot, robot_path, command)
    return robot


def load_calibrated_pair(robot_path: str | Path, nominal_path: str | Path, command: str
                         ) -> tuple[Robot, Robot]:
    """The calibrated robot of ``--robot`` and the nominal of ``--nominal``, checked:
    ``--robot`` a calibration (:func:`require_calibrated`) of ``--nominal``'s robot
    (:func:`check_same_robot`)."""
    cal = load_robot(robot_path)
    nominal = load_robot(nominal_path)
    require_calibrated(cal, robot_path, command, nominal)
    check_same_robot(cal, robot_path, nominal, nominal_path)
    return cal, nominal


def check_same_robot(cal: Robot, robot_path: str | Path, nominal: Robot,
                     nominal_path: str | Path) -> None:
    """Refuse a calibrated robot that is not of the nominal's robot: another name, or a
    D-H or tool parameter further from the nominal's than a calibration may move it
    (:data:`calib.fit.PHYSICAL_RANGE`: 20 mm, 2 deg); a ConfigError naming both files.
    A nominal file that is not the one the fit started from (the calibration block's
    ``nominal_robot_sha256``) but of the same robot is one warning line on stderr (the
    targets are compensated as given). Joint limits may differ: the calibrated file's
    are the ones a corrected target must keep (a user may tighten them)."""
    from calib.fit import PHYSICAL_RANGE
    from calib.kinematics import KIN_IS_ANGLE, KIN_IS_LENGTH, KIN_NAMES

    if cal.name != nominal.name:
        raise ConfigError(f"--robot {robot_path} is robot '{cal.name}', --nominal "
                          f"{nominal_path} robot '{nominal.name}': a calibration corrects "
                          "the targets of its own robot's nominal model only")
    change = cal.kin_vector() - nominal.kin_vector()
    change[KIN_IS_ANGLE] = wrap_angles(change[KIN_IS_ANGLE])
    bound = np.where(KIN_IS_LENGTH, PHYSICAL_RANGE["length_change_m"],
                     np.where(KIN_IS_ANGLE, PHYSICAL_RANGE["angle_change_rad"], np.inf))
    far = np.flatnonzero(np.abs(change) > bound)
    if far.size:
        i = int(far[0])
        unit, scale = ("mm", 1e3) if KIN_IS_LENGTH[i] else ("deg", math.degrees(1.0))
        raise ConfigError(f"--robot {robot_path}: {KIN_NAMES[i]} is {change[i] * scale:+.6g} "
                          f"{unit} from --nominal {nominal_path}'s, beyond the "
                          f"{bound[i] * scale:g} {unit} a calibration may move it: not a "
                          "calibration of this nominal model")
    recorded = (cal.calibration or {}).get("nominal_robot_sha256")
    if recorded:
        from calib.io import sha256_file

        given = sha256_file(nominal_path)
        if given != recorded:
            print(f"dialcal: warning: --nominal {nominal_path} (sha256 "
                  f"{given[:12]}...) is not the nominal file the fit of --robot started "
                  f"from (sha256 {str(recorded)[:12]}...); its targets are compensated as "
                  "given", file=sys.stderr)


__all__ = ["check_same_robot", "load_calibrated", "load_calibrated_pair",
           "require_calibrated"]
