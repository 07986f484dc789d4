"""What a link writes in encoder counts never exceeds the limit it was checked against."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from drivers.base import accel_counts, speed_counts


@given(st.floats(1e-3, 10.0), st.floats(0.01, 100.0), st.integers(4096, 1 << 24))
def test_written_speed_and_acceleration_never_exceed_what_was_checked(
        speed: float, accel: float, cpr: int) -> None:
    to_rad = 2 * np.pi / cpr
    v = float(speed_counts(np.array([speed]), np.array([cpr]))[0])
    a = float(accel_counts(np.array([accel]), np.array([cpr]))[0])
    assert v == int(v) and a == int(a)
    if speed >= to_rad:                     # above the one-count floor
        assert v * to_rad <= speed * (1 + 1e-12)
        assert speed - v * to_rad < to_rad  # and within one count of it
    assert a * to_rad <= accel * (1 + 1e-12)
