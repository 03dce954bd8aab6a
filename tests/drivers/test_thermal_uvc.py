"""The UVC Y16 (Lepton on PureThermal) driver's frame path, against the capture stand-in.

V4L2 itself is not emulated: the capture object is replaced (`capture_factory`), and the
OpenCV property order is checked against a recording fake of `cv2.VideoCapture`.
Recorded FFV1/PNG files through real OpenCV are in test_thermal_recorded.py.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import cv2
import numpy as np
import pytest

from drivers.errors import DriverIOError, DriverTimeoutError, DriverUnavailableError
from drivers.sim.uvc_capture import SimLeptonCapture
from drivers.thermal_uvc import Telemetry, ThermalUvcSource, open_v4l2_y16
from safety.frames import ThermalFrame, degc_to_centikelvin
from tests.drivers.support import StepClock, read_frames

PERIOD_NS = 115_000_000  # just over 1/8.7 s


T0 = 2_000_000_000  # the clock's start, ns


@pytest.fixture
def clock() -> StepClock:
    return StepClock(T0)


def make(clock: StepClock, **kw: Any) -> tuple[SimLeptonCapture, ThermalUvcSource]:
    cap_kw = {k: kw.pop(k) for k in ("telemetry", "flatten", "render") if k in kw}
    cap = SimLeptonCapture(clock=clock, **cap_kw)
    src = ThermalUvcSource("thermal0", capture_factory=cap.factory, clock=clock,
                           ffc_max_s=1.0, stall_timeout_s=1.0, **kw)
    src.open()
    return cap, src


@pytest.fixture
def rig(clock: StepClock) -> Iterator[tuple[SimLeptonCapture, ThermalUvcSource]]:
    cap, src = make(clock)
    yield cap, src
    src.close()


def frames(src: ThermalUvcSource, clock: StepClock, n: int) -> list[ThermalFrame]:
    return read_frames(src, clock, n, PERIOD_NS, ThermalFrame)


def test_centikelvin_frames_become_degrees(rig: tuple[SimLeptonCapture, ThermalUvcSource],
                                          clock: StepClock) -> None:
    _cap, src = rig
    got = frames(src, clock, 3)
    assert len(got) == 3
    f = got[-1]
    assert f.radiometric and f.temp_degc is not None and not f.ffc
    assert (f.width, f.height) == (160, 120)  # telemetry rows split off
    assert float(np.median(f.temp_degc[:20, :40])) == pytest.approx(21.0, abs=0.1)
    assert float(np.median(f.temp_degc[60:, 82:98])) == pytest.approx(33.0, abs=0.1)
    assert src.last_telemetry is not None and src.last_telemetry.frame_counter == 3


def test_telemetry_words_low_word_first() -> None:
    rows = np.zeros((2, 160), np.uint16)
    rows[0, 3], rows[0, 4] = 0x0020, 0x0001  # status: FFC state 2 (bits 4-5), bit 16
    rows[0, 20], rows[0, 21] = 0x5678, 0x1234
    t = Telemetry.parse(rows)
    assert t.ffc_state == 2
    assert t.status == 0x00010020
    assert t.frame_counter == 0x12345678


def test_flattened_frames_are_reshaped(clock: StepClock) -> None:
    _cap, src = make(clock, flatten=True)
    try:
        got = frames(src, clock, 2)
        assert len(got) == 2 and got[0].raw.shape == (120, 160)
        assert src.consume(np.zeros(1000, np.uint16), clock.t) is None
        assert src.counters.by_reason["flattened_frame_size"] == 1
    finally:
        src.close()


def test_ffc_frames_are_stale_not_bad_and_too_long_is_a_fault(
        rig: tuple[SimLeptonCapture, ThermalUvcSource], clock: StepClock) -> None:
    cap, src = rig
    frames(src, clock, 2)
    cap.set_fault("ffc")
    assert frames(src, clock, 8) == []
    assert src.counters.bad_frames == 0
    assert src.skipped["ffc"] == 8
    assert src.device_fault == ""  # 0.8 s: stale, not yet a fault
    frames(src, clock, 3)
    assert "flat-field correction" in src.device_fault and "ffc_max_s=1" in src.device_fault
    cap.set_fault("")
    assert len(frames(src, clock, 1)) == 1
    assert src.device_fault == ""


def test_renderer_ffc_flag_reaches_the_telemetry(clock: StepClock) -> None:
    calls = {"n": 0}

    def render(t_ns: int) -> tuple[np.ndarray, bool]:
        calls["n"] += 1
        img = degc_to_centikelvin(np.full((120, 160), 22.0) + np.random.default_rng(
            calls["n"]).normal(0, 0.05, (120, 160)))
        return img, 3 <= calls["n"] <= 5

    _cap, src = make(clock, render=render)
    try:
        assert len(frames(src, clock, 7)) == 4
        assert src.skipped["ffc"] == 3
    finally:
        src.close()


def test_repeated_frame_counter_is_frozen(rig: tuple[SimLeptonCapture, ThermalUvcSource],
                                          clock: StepClock) -> None:
    cap, src = rig
    frames(src, clock, 2)
    cap.set_fault("freeze")
    assert frames(src, clock, 3) == []
    assert src.counters.by_reason["frozen_frame_number"] == 3
    assert "frozen" in src.device_fault


def test_without_telemetry_identical_frames_count_as_ffc(clock: StepClock) -> None:
    cap, src = make(clock, telemetry=False)
    try:
        frames(src, clock, 2)
        cap.set_fault("freeze")
        assert frames(src, clock, 3) == []
        assert src.skipped["ffc_or_frozen"] == 3 and src.counters.bad_frames == 0
        frames(src, clock, 10)
        assert "frozen image" in src.device_fault
    finally:
        src.close()


@pytest.mark.parametrize("fault, reason", [
    ("garbage", "implausible_temperature"),
    ("wrong_resolution", "wrong_resolution"),
    ("rgb", "not_y16"),
])
def test_implausible_frames_are_rejected(rig: tuple[SimLeptonCapture, ThermalUvcSource],
                                         clock: StepClock, fault: str, reason: str) -> None:
    cap, src = rig
    frames(src, clock, 1)
    cap.set_fault(fault)
    assert frames(src, clock, 3) == []
    assert src.counters.by_reason[reason] == 3
    assert src.snapshot_counters().bad_in_row == 3


def test_startup_range_refuses_non_radiometric_values(clock: StepClock) -> None:
    def agc(t_ns: int) -> np.ndarray:  # ~8000 counts: radiometry off
        return np.random.default_rng(t_ns).integers(7900, 8300, (120, 160)).astype(np.uint16)

    _cap, src = make(clock, render=agc)
    try:
        clock.t += PERIOD_NS
        with pytest.raises(DriverIOError, match=r"not centikelvin.*TLinear.*radiometric: false"):
            src.read(0.0)
    finally:
        src.close()
    _cap2, src2 = make(clock, render=agc, radiometric=False)
    try:
        got = frames(src2, clock, 2)
        assert got and not got[0].radiometric and got[0].temp_degc is None
    finally:
        src2.close()


def test_silence_times_out(rig: tuple[SimLeptonCapture, ThermalUvcSource],
                           clock: StepClock) -> None:
    cap, src = rig
    frames(src, clock, 1)
    cap.set_fault("silence")
    with pytest.raises(DriverTimeoutError, match=r"within 1\.00 s"):
        frames(src, clock, 12)


class FakeCapture:
    """Records the property calls a real `cv2.VideoCapture` would get."""

    calls: list[tuple[int, float]]

    def __init__(self, dev: Any, api: int) -> None:
        self.dev, self.api = dev, api
        self.calls = []
        FakeCapture.last = self

    def isOpened(self) -> bool:  # OpenCV's name
        return True

    def set(self, prop: int, value: float) -> bool:
        self.calls.append((prop, value))
        return True

    last: FakeCapture


def test_v4l2_open_sets_fourcc_before_convert_rgb(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cv2, "VideoCapture", FakeCapture)
    open_v4l2_y16("2", 160, 122, 500)
    cap = FakeCapture.last
    assert cap.dev == 2 and cap.api == cv2.CAP_V4L2
    props = [p for p, _ in cap.calls]
    assert props.index(cv2.CAP_PROP_FOURCC) < props.index(cv2.CAP_PROP_CONVERT_RGB)
    assert (cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*"Y16 ")) in cap.calls
    assert (cv2.CAP_PROP_CONVERT_RGB, 0) in cap.calls
    assert (cv2.CAP_PROP_FRAME_HEIGHT, 122) in cap.calls


def test_missing_v4l2_device_names_sensor_and_fix() -> None:
    src = ThermalUvcSource("thermal3", device="/dev/video-cellguard-none")
    with pytest.raises(DriverUnavailableError, match=r'"thermal3".*sensors\.thermal3\.url'):
        src.open()


class StampedCapture:
    """A capture whose buffers carry a V4L2 timestamp (ms) via CAP_PROP_POS_MSEC."""

    def __init__(self, clock: StepClock, lag_ms: float) -> None:
        self.clock, self.lag_ms, self.n = clock, lag_ms, 0

    def read(self) -> tuple[bool, np.ndarray]:
        self.n += 1
        img = degc_to_centikelvin(np.full((120, 160), 22.0) + np.random.default_rng(
            self.n).normal(0, 0.05, (120, 160)))
        return True, img

    def get(self, prop: int) -> float:
        assert prop == cv2.CAP_PROP_POS_MSEC
        return self.clock() / 1e6 - self.lag_ms

    def release(self) -> None:
        pass


@pytest.mark.parametrize("lag_ms, expect_lag_ns", [(20.0, 20_000_000), (900.0, 0),
                                                   (-5.0, 0)])
def test_buffer_timestamp_used_when_plausible(clock: StepClock, lag_ms: float,
                                              expect_lag_ns: int) -> None:
    cap = StampedCapture(clock, lag_ms)
    src = ThermalUvcSource("thermal0", capture_factory=lambda: cap, clock=clock)
    src.use_buffer_time = True
    src.open()
    clock.t += PERIOD_NS
    s = src.read(0.0)
    assert s is not None
    assert clock.t - s.t_ns == pytest.approx(expect_lag_ns, abs=1000)
    src.close()
