"""Frame parsers: fuzzing with hypothesis, and reassembly at every byte boundary."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.errors import DeviceTimeout, ErrorFrame, ProtocolError
from drivers.frames import (
    FrameSplitter,
    decode_mitutoyo,
    decode_sylvac,
    encode_mitutoyo,
    encode_mitutoyo_error,
    encode_sylvac,
    encode_sylvac_error,
)
from drivers.serial_indicator import SerialIndicator

values_mm = st.integers(min_value=-99_999_999, max_value=99_999_999).map(lambda u: u / 1000.0)


@settings(max_examples=2000, deadline=None)
@given(st.lists(st.binary(max_size=40), max_size=12))
def test_arbitrary_bytes_only_raise_protocol_errors(chunks: list[bytes]) -> None:
    split = FrameSplitter()
    for chunk in chunks:
        for frame in split.feed(chunk):
            assert frame.endswith(b"\r") and len(frame) <= split.max_frame + 1
            for decode in (decode_mitutoyo, decode_sylvac):
                try:
                    value = decode(frame)
                except ProtocolError:
                    continue
                assert abs(value) < 1e6


@settings(max_examples=1000, deadline=None)
@given(values_mm, st.data())
def test_valid_frame_split_anywhere_decodes_the_same(mm: float, data: st.DataObject) -> None:
    for frame, decode in ((encode_mitutoyo(mm / 1000), decode_mitutoyo),
                          (encode_sylvac(mm / 1000), decode_sylvac)):
        if decode is decode_sylvac and abs(mm) >= 1e6:
            continue
        for cut in range(len(frame) + 1):
            split = FrameSplitter()
            got = split.feed(frame[:cut]) + split.feed(frame[cut:])
            assert got == [frame]
            assert decode(got[0]) == pytest.approx(mm / 1000, abs=5e-10)
        # garbage before the frame is skipped with a resync
        prefix = data.draw(st.binary(max_size=10).filter(lambda b: b"\r" not in b))
        split = FrameSplitter()
        frames = split.feed(prefix + frame)
        assert decode(frames[-1]) == pytest.approx(mm / 1000, abs=5e-10)


def test_error_frames_and_units() -> None:
    with pytest.raises(ErrorFrame) as e:
        decode_sylvac(encode_sylvac_error(7))
    assert e.value.code == "7"
    with pytest.raises(ErrorFrame):
        decode_mitutoyo(encode_mitutoyo_error(3))
    assert decode_sylvac(b"+0.50000\r", unit="inch") == pytest.approx(0.0127)
    assert decode_sylvac(b"+0.50000 IN\r") == pytest.approx(0.0127)
    assert decode_sylvac(b"+12.700 MM\r", unit="inch") == pytest.approx(0.0127)
    assert decode_mitutoyo(b"01A-00000.250\r") == pytest.approx(-0.00025)
    with pytest.raises(ProtocolError, match="expected b'01A"):
        decode_mitutoyo(b"01A+12x.3\r")


class _FakeClock:
    """Simulated time: a wait or a silent port read advances it, nothing really sleeps
    (so a loaded machine cannot make the timing test flaky)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += max(dt, 0.0)


class _FakePort:
    """Hands out given chunks, then silence (what a misbehaving device does); each read
    takes 2 ms of the fake clock."""

    def __init__(self, chunks: list[bytes], clock: _FakeClock) -> None:
        self.chunks = list(chunks)
        self.in_waiting = 0
        self.clock = clock

    def reset_input_buffer(self) -> None:
        pass

    def write(self, data: bytes) -> int:
        return len(data)

    def read(self, n: int) -> bytes:
        self.clock.sleep(0.002)
        if self.chunks:
            return self.chunks.pop(0)
        return b""

    def close(self) -> None:
        pass


@settings(max_examples=150, deadline=None)
@given(st.lists(st.binary(max_size=30), max_size=8), st.sampled_from(["mitutoyo", "sylvac"]))
def test_driver_never_hangs_past_its_timeout(chunks: list[bytes], family: str) -> None:
    """Whatever bytes come, a read (with its re-requests) ends within its timeout plus
    one port read, on the injected clock: one deadline for the whole read."""
    clock = _FakeClock()
    ind = SerialIndicator("fake://", family, range_m=(-1e3, 1e3), clock=clock,
                          sleep=clock.sleep)
    ind._ser = _FakePort(chunks, clock)
    ind._open = True
    try:
        ind.read(timeout=0.05)
    except (ProtocolError, DeviceTimeout):
        pass
    assert clock() <= 0.05 + 0.002 + 1e-9, clock()
    ind._open = False
