"""Issue 11 item 15: the twin registry (``sim.backends.TWINS``) does not leak between tests.

The first two tests run in file order (also under ``--dist loadfile``: one file, one
worker): the first registers a twin, the second must not see it."""

from __future__ import annotations

from typing import cast

import pytest

from sim.backends import TWINS, register_twin
from sim.twin import Twin
from tests.conftest import twins_restored

#: the registry keys names; what it holds is not looked at here
PROBE = cast(Twin, object())


def test_a_test_registers_a_twin() -> None:
    register_twin("leak-probe", PROBE)
    assert TWINS["leak-probe"] is PROBE


def test_the_next_test_does_not_see_it() -> None:
    assert "leak-probe" not in TWINS, sorted(TWINS)


def test_the_registry_is_restored_after_a_replacement_and_an_error() -> None:
    before = cast(Twin, object())
    register_twin("kept", before)
    with pytest.raises(RuntimeError), twins_restored():
        register_twin("kept", PROBE)
        register_twin("added", PROBE)
        raise RuntimeError("a test failing half-way")
    assert TWINS["kept"] is before and "added" not in TWINS
