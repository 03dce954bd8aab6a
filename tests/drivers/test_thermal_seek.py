"""The Seek Thermal driver against its pyusb backend stand-in (`usb.core.find(backend=)`).

Frames for the wire-level tests are built here from the protocol description (word 10 the
frame id, little-endian words), independently of the stand-in's frame generator.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator

import numpy as np
import pytest
import usb.core

from drivers.errors import DriverIOError, DriverTimeoutError, DriverUnavailableError
from drivers.sim.seek_usb import SeekUsbBackend
from drivers.thermal_seek import MODELS, SeekThermalSource
from safety.frames import ThermalFrame
from tests.drivers.support import StepClock, read_frames

PERIOD_NS = 112_000_000  # a little over 1/9 s


T0 = 1_000_000_000  # the clock's start, ns


@pytest.fixture
def clock() -> StepClock:
    return StepClock(T0)


@pytest.fixture
def backend(clock: StepClock) -> SeekUsbBackend:
    return SeekUsbBackend(0x0010, clock=clock, shutter_period_s=0.0)


@pytest.fixture
def src(backend: SeekUsbBackend, clock: StepClock) -> Iterator[SeekThermalSource]:
    s = SeekThermalSource("thermal0", backend=backend, clock=clock, ffc_max_s=1.0,
                          stall_timeout_s=1.5)
    s.open()
    yield s
    s.close()


def frames(src: SeekThermalSource, clock: StepClock, n: int) -> list[ThermalFrame]:
    return read_frames(src, clock, n, PERIOD_NS, ThermalFrame)


def test_pyusb_finds_the_emulated_camera(backend: SeekUsbBackend) -> None:
    dev = usb.core.find(idVendor=0x289D, idProduct=0x0010, backend=backend)
    assert dev is not None
    ep = dev[0][(0, 0)][0]
    assert ep.bEndpointAddress == 0x81
    usb.util.dispose_resources(dev)


def test_startup_sequence_uses_vendor_requests(backend: SeekUsbBackend,
                                               src: SeekThermalSource) -> None:
    types = {t for t, _, _ in backend.requests}
    assert types == {0x41, 0xC1}
    assert backend.requests[-1] == (0x41, 60, b"\x01\x00")  # SET_OPERATION_MODE run
    assert src.chip_id == b"SIMSEEK00001"
    assert src.model is MODELS[0x0010]


def test_first_and_shutter_frames_are_skipped_then_images_are_relative_counts(
        backend: SeekUsbBackend, src: SeekThermalSource, clock: StepClock) -> None:
    got = frames(src, clock, 5)
    assert src.skipped == {"first_frame": 1, "shutter": 1}
    assert len(got) == 3
    f = got[-1]
    assert not f.radiometric and f.temp_degc is None
    assert (f.width, f.height) == (206, 155)
    # the default stand-in scene: a 34 °C blob in a 21 °C room -> ~13 K * 40 counts
    warm = float(np.median(f.raw[60:90, 80:95]))
    cold = float(np.median(f.raw[5:20, 5:40]))
    assert warm - cold == pytest.approx(13 * 40, rel=0.1)
    assert float(f.relative_warmth()[70, 85]) > 0.9
    start = [r for r in backend.requests if r[1] == 83]
    assert start and start[0][2] == struct.pack("<I", 208 * 156)


def test_wire_frame_ids_and_little_endian_words(src: SeekThermalSource, clock: StepClock) -> None:
    m = MODELS[0x0010]

    def wire(frame_id: int, fill: int, ramp: bool = False) -> np.ndarray:
        """Raw words as the camera sends them; `ramp` adds the column index to each pixel."""
        words = [fill + (i % m.raw_width if ramp else 0) for i in range(m.pixels)]
        words[10] = frame_id
        data = struct.pack(f"<{m.pixels}H", *words)
        return np.frombuffer(data, "<u2").reshape(m.raw_height, m.raw_width)

    assert src.consume(wire(1, 0x2000), clock.t) is None  # a flat shutter frame: rejected
    assert src.counters.by_reason.get("flat_image") == 1
    assert src.consume(wire(1, 0x2000, ramp=True), clock.t) is None  # calibration
    assert src.skipped["shutter"] == 1
    # image = calibration + 0x100 everywhere: counts = 0x4000 + 0x100
    s = src.consume(wire(3, 0x2100, ramp=True), clock.t + 1)
    assert s is None and src.counters.by_reason["flat_image"] == 2  # flat after subtraction
    g = wire(3, 0x2100, ramp=True).copy()
    g[1:, :] += np.arange(m.raw_width, dtype=np.uint16)
    s = src.consume(g, clock.t + 2)
    assert s is not None and isinstance(s.payload, ThermalFrame)
    assert int(s.payload.raw[0, 5]) == 0x4000 + 0x100 + 5
    assert src.consume(wire(7, 0x2000), clock.t + 3) is None
    assert src.counters.by_reason["unknown_frame_id"] == 1


@pytest.mark.parametrize("fault, reason", [
    ("garbage", "implausible_counts"),
    ("short", "short_frame"),
    ("freeze", "frozen_identical"),
])
def test_bad_frames_are_rejected(backend: SeekUsbBackend, src: SeekThermalSource,
                                 clock: StepClock, fault: str, reason: str) -> None:
    assert len(frames(src, clock, 4)) == 2
    backend.set_fault(fault)
    assert frames(src, clock, 4) == []
    assert src.counters.by_reason[reason] >= 3
    if fault == "freeze":
        assert "frozen" in src.device_fault
    backend.set_fault("")
    if fault == "short":  # a half frame leaves the stream mid-transfer: restart cleanly
        src.close()
        src.open()
        frames(src, clock, 2)
    assert len(frames(src, clock, 2)) == 2
    assert src.device_fault == ""


def test_shutter_closed_too_long_is_a_device_fault(backend: SeekUsbBackend,
                                                   src: SeekThermalSource,
                                                   clock: StepClock) -> None:
    frames(src, clock, 3)
    backend.set_fault("ffc")
    assert frames(src, clock, 12) == []
    assert src.counters.bad_frames == 0  # shutter frames are stale, not bad
    assert "shutter" in src.device_fault and "ffc_max_s=1" in src.device_fault
    backend.set_fault("")
    assert frames(src, clock, 1)
    assert src.device_fault == ""


def test_unplug_raises_enodev_and_replug_reopens(backend: SeekUsbBackend,
                                                 src: SeekThermalSource,
                                                 clock: StepClock) -> None:
    frames(src, clock, 3)
    backend.set_fault("unplug")
    clock.t += PERIOD_NS
    with pytest.raises(DriverIOError, match="device gone"):
        src.read(0.0)
    src.close()
    with pytest.raises(DriverUnavailableError, match="no camera 289d:0010"):
        src.open()
    backend.set_fault("")
    src.open()
    assert len(frames(src, clock, 4)) == 2  # first frame and shutter again


def test_stalled_control_pipe_is_an_io_error(backend: SeekUsbBackend,
                                             src: SeekThermalSource, clock: StepClock) -> None:
    frames(src, clock, 3)
    backend.set_fault("stall")
    clock.t += PERIOD_NS
    with pytest.raises(DriverIOError, match="Pipe error"):
        src.read(0.0)


def test_silence_times_out(backend: SeekUsbBackend, src: SeekThermalSource,
                           clock: StepClock) -> None:
    frames(src, clock, 3)
    backend.set_fault("silence")
    with pytest.raises(DriverTimeoutError, match=r"within 1\.50 s"):
        frames(src, clock, 20)


def test_compact_pro_geometry(clock: StepClock) -> None:
    be = SeekUsbBackend(0x0011, clock=clock, shutter_period_s=0.0)
    s = SeekThermalSource("thermal0", backend=be, clock=clock)
    s.open()
    try:
        got = frames(s, clock, 3)
        assert got and (got[-1].width, got[-1].height) == (320, 240)
    finally:
        s.close()


def test_realtime_backend_waits_for_the_frame() -> None:
    be = SeekUsbBackend(0x0010, realtime=True, fps=30.0, shutter_period_s=0.0)
    s = SeekThermalSource("thermal0", backend=be)
    s.open()
    try:
        got = [s.read(0.5) for _ in range(3)]
        assert got[-1] is not None
    finally:
        s.close()


def test_without_a_camera_the_real_backend_says_what_to_plug() -> None:
    s = SeekThermalSource("thermal0")  # libusb (or no backend at all): no Seek here
    with pytest.raises(DriverUnavailableError, match=r"no camera 289d|libusb"):
        s.open()
