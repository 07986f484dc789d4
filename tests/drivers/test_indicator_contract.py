"""One contract for every registered Indicator backend (python-can's back2back tests):
the twin in-process (``driver: sim``) and the pty emulators behind the real serial
drivers always; real hardware when DIALCAL_HW=1 (DIALCAL_HW_INDICATOR=family:port, e.g.
mitutoyo:/dev/ttyUSB0). Nothing here is skipped by default."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import partial

import pytest

from calib.errors import DataError
from drivers.base import Indicator
from drivers.errors import (
    DeviceError,
    DeviceTimeout,
    ErrorFrame,
    LinkLost,
    ProtocolError,
    RangeError,
    RetriesExhausted,
)
from drivers.registry import INDICATORS, make_indicator
from drivers.serial_indicator import SerialIndicator
from sim.emulators.indicator import Fault, FaultPlan, IndicatorEmulator, scripted

VALUES = [0.001234, 0.0050, 0.006789, 0.0031]


@dataclass
class Backend:
    indicator: Indicator
    driver: str                 # the registered name it was made from
    values: list[float] | None  # what it will read, where known
    frame_end: bytes = b"\r"    # how its raw frames end (the twin's are a description)


def _emulated(family: str, mode: str) -> Iterator[Backend]:
    with IndicatorEmulator(family, scripted(VALUES * 50), mode=mode) as emu:
        ind = make_indicator({"driver": f"serial-{family}", "port": emu.port, "mode": mode})
        yield Backend(ind, f"serial-{family}", VALUES if mode == "request" else None)
        ind.close()


def _twin() -> Iterator[Backend]:
    from sim.backends import register_twin
    from tests.sim.test_twin import _twin as build

    register_twin("indicator-contract", build("geometric-only"))
    ind = make_indicator({"driver": "sim", "twin": "indicator-contract"})
    # the arm at home is far from the gauge: a free plunger reads 0 (the display's 1 um)
    yield Backend(ind, "sim", [0.0] * 3, frame_end=b"no contact -")
    ind.close()


def _hardware() -> Iterator[Backend]:
    fam, _, port = os.environ["DIALCAL_HW_INDICATOR"].partition(":")
    ind = make_indicator({"driver": f"serial-{fam}", "port": port})
    yield Backend(ind, f"serial-{fam}", None)
    ind.close()


#: every registered driver name -> its cases (id -> backend factory)
CASES: dict[str, dict[str, Callable[[], Iterator[Backend]]]] = {
    "sim": {"sim": _twin},
    **{f"serial-{f}": {f"{f}-{m}": partial(_emulated, f, m) for m in ("request", "stream")}
       for f in ("mitutoyo", "sylvac")},
}
PARAMS = {k: f for cases in CASES.values() for k, f in cases.items()}
if os.environ.get("DIALCAL_HW") == "1":
    PARAMS["hardware"] = _hardware


def test_every_registered_indicator_backend_is_in_the_contract() -> None:
    assert set(CASES) == set(INDICATORS)


@pytest.fixture(params=list(PARAMS))
def backend(request: pytest.FixtureRequest) -> Iterator[Backend]:
    yield from PARAMS[request.param]()


def test_read_gives_metres_with_timestamps_and_raw_frame(backend: Backend) -> None:
    ind = backend.indicator
    with ind:
        t0 = ind.clock()
        readings = [ind.read(timeout=1.0) for _ in range(3)]
    for r in readings:
        assert -1e-4 <= r.value <= 0.0127
        assert r.host_time >= t0 and r.raw.endswith(backend.frame_end)
    assert readings[0].host_time <= readings[1].host_time <= readings[2].host_time
    if backend.values is not None:
        assert [r.value for r in readings] == pytest.approx(backend.values[:3], abs=1e-9)


def test_lifecycle_is_idempotent_and_reads_need_open(backend: Backend) -> None:
    ind = backend.indicator
    with pytest.raises(DeviceError, match="closed"):
        ind.read()
    ind.open()
    ind.open()
    assert ind.is_open
    ind.close()
    ind.close()
    assert not ind.is_open
    time.sleep(0.02)  # the pty emulator restores its line between clients (see its doc)
    with ind:  # reopen after close
        assert ind.read(1.0).value >= 0


def test_info_names_backend_and_port(backend: Backend) -> None:
    info = backend.indicator.info()
    assert info.backend == backend.driver and info.port
    assert info.details["range_mm"] == [-0.1, 12.7]  # a free plunger may read -0.001


@pytest.mark.parametrize("timeout", [float("nan"), float("inf"), 0.0, -1.0])
def test_a_timeout_that_is_not_finite_and_positive_is_refused(backend: Backend,
                                                               timeout: float) -> None:
    """issue 10 item 11: a NaN deadline was never reached (a silent port hung)."""
    with backend.indicator as ind, pytest.raises(DataError, match="finite, positive timeout"):
        ind.read(timeout=timeout)


# ---------------------------------------------------------------- faults (emulator only)
def _with_faults(family: str, faults: list[Fault], mode: str = "request",
                 values: list[float] | None = None) -> tuple[IndicatorEmulator, SerialIndicator]:
    emu = IndicatorEmulator(family, scripted(values or VALUES * 20), mode=mode,
                            faults=FaultPlan(faults)).start()
    return emu, SerialIndicator(emu.port, family, mode=mode)


@pytest.mark.parametrize("family", ["mitutoyo", "sylvac"])
def test_a_garbled_frame_is_requested_again(family: str) -> None:
    """issue 10 item 19: the garbled reply carries no value; the driver asks again."""
    emu, ind = _with_faults(family, [Fault("garble", at=0), Fault("split", at=1)])
    with ind:
        # frame 0 (VALUES[0]) was lost to the garble; the re-request gets frame 1, split
        assert ind.read(1.0).value == pytest.approx(VALUES[1])
        assert emu.requests == 2 and ind.garbage == 1
        assert ind.read(1.0).value == pytest.approx(VALUES[2])
        assert emu.requests == 3
    emu.stop()


@pytest.mark.parametrize(("family", "mode"), [("mitutoyo", "request"), ("sylvac", "request"),
                                              ("mitutoyo", "stream")])
def test_a_permanently_garbling_device_exhausts_the_retry_budget(family: str,
                                                                 mode: str) -> None:
    emu, ind = _with_faults(family, [Fault("garble", at=0, count=10_000)], mode=mode)
    with ind:
        t0 = time.monotonic()
        with pytest.raises(ProtocolError, match="3 frames in a row did not decode") as err:
            ind.read(5.0)
        # the budget ends it, not the 5 s timeout (margin for a loaded machine)
        assert time.monotonic() - t0 < 2.5
    emu.stop()
    assert isinstance(err.value, RetriesExhausted)
    frames = err.value.frames
    assert len(frames) == 1 + ind.retries == 3
    assert all(f.startswith(b"\x00\xff#~") and f.endswith(b"\r") for f in frames)
    assert repr(frames[0]) in str(err.value)  # the message shows what came
    if mode == "request":
        assert emu.requests == 3  # one request and two re-requests, no more


def test_garbage_then_silence_is_a_protocol_error_naming_the_frame() -> None:
    emu, ind = _with_faults("mitutoyo", [Fault("garble", at=0), Fault("drop", at=1, count=50)])
    with ind:
        with pytest.raises(ProtocolError, match="did not decode") as err:
            ind.read(0.3)
    emu.stop()
    assert isinstance(err.value, RetriesExhausted) and len(err.value.frames) == 1


@pytest.mark.parametrize("family", ["mitutoyo", "sylvac"])
def test_dropped_and_stalled_frames_time_out_then_recover(family: str) -> None:
    # the stall (1.5 s) outlasts the bound: a driver that waited for the stalled frame
    # instead of its 0.15 s timeout fails, with a margin for a loaded machine
    emu, ind = _with_faults(family, [Fault("drop", at=0), Fault("stall", at=1, seconds=1.5)])
    with ind:
        for _ in range(2):
            t0 = time.monotonic()
            with pytest.raises(DeviceTimeout):
                ind.read(timeout=0.15)
            assert time.monotonic() - t0 < 1.0
        time.sleep(1.5)
        assert ind.read(1.0).value == pytest.approx(VALUES[2])
    emu.stop()


def test_delayed_frame_within_timeout_is_read() -> None:
    emu, ind = _with_faults("mitutoyo", [Fault("delay", at=0, seconds=0.1)])
    with ind:
        assert ind.read(1.0).value == pytest.approx(VALUES[0])
    emu.stop()


def test_saturated_plunger_is_a_range_error_not_a_number() -> None:
    emu, ind = _with_faults("sylvac", [Fault("saturate", at=0)])
    with ind:
        with pytest.raises(RangeError, match="outside the range"):
            ind.read(1.0)
        assert ind.read(1.0).value == pytest.approx(VALUES[1])
    emu.stop()


def test_error_frame_is_raised_as_such() -> None:
    emu, ind = _with_faults("sylvac", [Fault("error", at=0)])
    with ind:
        with pytest.raises(ErrorFrame, match="ERR3"):
            ind.read(1.0)
    emu.stop()


@pytest.mark.parametrize("mode", ["request", "stream"])
def test_pulled_indicator_is_link_lost_and_driver_reopens(mode: str) -> None:
    emu, ind = _with_faults("mitutoyo", [Fault("disconnect", at=2)], mode=mode)
    ind.open()
    ind.read(1.0)
    t0 = time.monotonic()
    with pytest.raises(LinkLost, match="link lost"):
        for _ in range(5):
            ind.read(1.0)
    assert time.monotonic() - t0 < 3.0  # found at once, not after 5 reads of 1 s
    assert not ind.is_open  # the driver closed itself; nothing half-open
    emu.stop()
    # the device is plugged back in (a new pty): the same driver class reopens
    emu2 = IndicatorEmulator("mitutoyo", scripted(VALUES), mode=mode).start()
    ind2 = SerialIndicator(emu2.port, "mitutoyo", mode=mode)
    with ind2:
        assert ind2.read(1.0).value >= 0
    emu2.stop()


def test_stale_stream_frames_are_discarded() -> None:
    """Frames buffered before read() was called are not returned."""
    ticks = iter(range(10_000))
    emu = IndicatorEmulator("mitutoyo", lambda: next(ticks) * 1e-6, mode="stream",
                            period=0.01).start()
    ind = SerialIndicator(emu.port, "mitutoyo", mode="stream")
    with ind:
        ind.read(1.0)
        time.sleep(0.2)  # several frames pile up in the port
        sent = emu.frames_sent
        later = ind.read(1.0).value
    emu.stop()
    assert sent >= 6
    assert later >= (sent - 1) * 1e-6  # not one of the piled-up frames


def test_sylvac_zero_is_sent_and_mitutoyo_refuses() -> None:
    emu = IndicatorEmulator("sylvac", lambda: 0.004, mode="request").start()
    ind = SerialIndicator(emu.port, "sylvac")
    with ind:
        ind.zero()
        time.sleep(0.05)
        assert emu.zeroed == 1
        assert ind.read(1.0).value == pytest.approx(0.0)
    emu.stop()
    with pytest.raises(DeviceError, match="zeroed on the instrument"):
        m = SerialIndicator("loop://", "mitutoyo")
        with m:
            m.zero()


def test_unknown_driver_lists_the_known_ones() -> None:
    from calib.errors import ConfigError

    with pytest.raises(ConfigError, match="known: serial-mitutoyo, serial-sylvac"):
        make_indicator({"driver": "serial-keyence", "port": "x"})
    with pytest.raises(ConfigError,
                       match=r"indicator\.baud: unknown key 'baud'.*'serial-mitutoyo'"):
        make_indicator({"driver": "serial-mitutoyo", "port": "/dev/nonexistent", "baud": 1})
    with pytest.raises(ConfigError, match=r"indicator\.baudrate: .*integer.*'fast'"):
        make_indicator({"driver": "serial-mitutoyo", "port": "/dev/x", "baudrate": "fast"})
    ind = make_indicator({"driver": "serial-mitutoyo", "port": "/dev/nonexistent"})
    with pytest.raises(DeviceError, match="cannot open port '/dev/nonexistent'"):
        ind.open()
