"""The twin behind the driver interfaces (driver: sim): the RobotLink and Indicator
contracts on simulation time."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import ConfigError
from calib.poses import standoff
from calib.synthetic import plan_touches
from drivers.base import LinkState, limits_from_options
from drivers.errors import SafetyError
from drivers.registry import make_indicator, make_robot_link
from sim.backends import SimIndicator, register_twin
from tests.sim.test_twin import _twin

LIMITS = limits_from_options({
    "joint_limits_deg": [[-170, 170], [-120, 90], [-90, 220], [-180, 180], [-125, 125],
                         [-360, 360]],
    "speed_deg_s": [60, 60, 60, 90, 90, 120], "accel_deg_s2": [200, 200, 200, 400, 400, 600]})


def test_sim_backends_move_touch_and_read_on_sim_time() -> None:
    twin = register_twin("contract", _twin("default"))
    link = make_robot_link({"driver": "sim", "twin": "contract"}, limits=LIMITS)
    ind = make_indicator({"driver": "sim", "twin": "contract"})
    with pytest.raises(SafetyError, match="unconfigured"):
        link.move_to(np.zeros(6), 0.1)
    link.configure()
    with pytest.raises(SafetyError, match="configured"):
        link.move_to(np.zeros(6), 0.1)
    link.activate()
    assert link.state is LinkState.ACTIVE
    with pytest.raises(SafetyError, match="joint 2 target"):
        link.move_to(np.radians([0, -150, 0, 0, 0, 0]), 0.1)
    rng = np.random.default_rng(2)
    q = plan_touches(twin.nominal, twin.gauge, "plate", 1, rng, truth=twin.truth, margin=0.02)
    so = standoff(twin.nominal, q, 0.01)
    t0 = link.clock()
    assert link.move_to(so[0], np.radians(60)).reached
    assert link.move_to(q[0], 0.05).reached
    assert link.clock() > t0  # simulation time advanced, no wall clock involved
    with ind:
        r = ind.read()
    assert 0.003 <= r.value <= 0.008 and b"contact" in r.raw
    assert isinstance(ind, SimIndicator) and ind.last_status == "contact"
    assert link.move_to(so[0], np.radians(60)).reached
    with ind:
        assert abs(ind.read().value) < 1e-5
    link.close()


def test_unknown_twin_name_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="no twin named 'nope'"):
        make_indicator({"driver": "sim", "twin": "nope"})
