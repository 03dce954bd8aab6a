"""The RealSense depth driver against its `software_device` stand-in.

The real `DepthSource` finds the stand-in by serial, opens its Z16 profile, reads the
depth scale and intrinsics from the device and consumes frames from a `frame_queue`,
exactly as with a camera. Faults are injected at the stand-in.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import numpy as np
import pytest

from daemon.source_runner import SourceRunner
from drivers.depth_realsense import DepthSource
from drivers.errors import DriverIOError, DriverTimeoutError, DriverUnavailableError
from drivers.frame_checks import DepthPlausibility, check_depth
from drivers.sim.depth_device import SimDepthDevice
from safety.frames import DepthFrame, Intrinsics
from tests.drivers.support import StepClock

W, H = 64, 48
PERIOD_NS = 33_400_000  # a little over 1/30 s, so every tick is due


T0 = 5_000_000_000  # the clock's start, ns


@pytest.fixture
def clock() -> StepClock:
    return StepClock(T0)


@pytest.fixture
def intr() -> Intrinsics:
    return Intrinsics(W, H, 50.0, 51.0, 31.5, 23.0)


@pytest.fixture
def sim(clock: StepClock, intr: Intrinsics) -> Iterator[SimDepthDevice]:
    dev = SimDepthDevice("SN123", intr, fps=30, clock=clock)
    yield dev
    dev.close()


@pytest.fixture
def src(sim: SimDepthDevice, clock: StepClock) -> Iterator[DepthSource]:
    s = DepthSource("depth0", serial="SN123", width=W, height=H, fps=30, provider=sim,
                    clock=clock, max_frozen_frames=3, stall_timeout_s=1.0)
    s.open()
    yield s
    s.close()


def step(sim: SimDepthDevice, src: DepthSource, clock: StepClock, n: int = 1) -> list[DepthFrame]:
    out = []
    for _ in range(n):
        clock.t += PERIOD_NS
        sim.tick(clock.t)
        s = src.read(0.0)
        if s is not None:
            assert isinstance(s.payload, DepthFrame)
            out.append(s.payload)
    return out


def test_frames_carry_device_scale_intrinsics_and_increasing_stamps(
        sim: SimDepthDevice, src: DepthSource, clock: StepClock, intr: Intrinsics) -> None:
    frames = step(sim, src, clock, 5)
    assert len(frames) == 5
    assert src.depth_scale_m == pytest.approx(0.001)
    f = frames[-1]
    assert (f.width, f.height) == (W, H)
    assert f.intrinsics.fx == pytest.approx(intr.fx)
    assert f.intrinsics.fy == pytest.approx(intr.fy)
    assert f.intrinsics.cx == pytest.approx(intr.cx)
    assert f.raw is not None and f.raw.dtype == np.uint16
    # the default stand-in scene: a box at 1.8 m in the centre
    assert float(np.median(f.depth_m[H // 2 - 3:H // 2 + 3, W // 2 - 3:W // 2 + 3])) == (
        pytest.approx(1.8, abs=0.01))
    seqs = [x.seq for x in frames]
    assert seqs == sorted(seqs) and len(set(seqs)) == 5
    ts = [x.t_ns for x in frames]
    assert all(b > a for a, b in itertools.pairwise(ts))
    assert all(t <= clock.t for t in ts)  # never from the future
    assert src.counters.samples == 5 and src.counters.bad_frames == 0


def test_metres_scale_follows_the_device_depth_units(clock: StepClock, intr: Intrinsics) -> None:
    dev = SimDepthDevice("SN9", intr, clock=clock, depth_scale_m=0.0001)
    s = DepthSource("depth0", serial="SN9", width=W, height=H, provider=dev, clock=clock)
    try:
        s.open()
        frames = step(dev, s, clock, 2)
        assert s.depth_scale_m == pytest.approx(0.0001)
        assert float(frames[-1].depth_m[H // 2, W // 2]) == pytest.approx(1.8, abs=0.01)
        assert frames[-1].depth_mm[H // 2, W // 2] == pytest.approx(1800, abs=10)
    finally:
        s.close()
        dev.close()


def test_unknown_serial_names_it_and_the_connected_ones(sim: SimDepthDevice,
                                                        clock: StepClock) -> None:
    s = DepthSource("depth0", serial="NOPE", width=W, height=H, provider=sim, clock=clock)
    with pytest.raises(DriverUnavailableError, match=r'depth "depth0".*serial NOPE.*SN123'):
        s.open()


def test_missing_profile_lists_what_the_camera_offers(sim: SimDepthDevice,
                                                      clock: StepClock) -> None:
    s = DepthSource("depth0", serial="SN123", width=1280, height=720, provider=sim,
                    clock=clock)
    with pytest.raises(DriverUnavailableError, match=r"1280x720@30.*offers 64x48@30 z16"):
        s.open()


def test_repeated_frame_numbers_are_frozen_then_device_fault(
        sim: SimDepthDevice, src: DepthSource, clock: StepClock) -> None:
    step(sim, src, clock, 2)
    sim.set_fault("freeze")
    assert step(sim, src, clock, 2) == []
    assert src.device_fault == ""  # two in a row: rejected, not yet a fault
    step(sim, src, clock, 1)
    assert "stream frozen" in src.device_fault and "max_frozen_frames=3" in src.device_fault
    assert src.counters.by_reason["frozen_frame_number"] == 3
    sim.set_fault("")
    assert len(step(sim, src, clock, 1)) == 1
    assert src.device_fault == ""


def test_identical_images_with_new_frame_numbers_are_frozen(
        sim: SimDepthDevice, src: DepthSource, clock: StepClock) -> None:
    step(sim, src, clock, 2)
    sim.set_fault("identical")
    assert step(sim, src, clock, 4) == []
    assert src.counters.by_reason["frozen_identical"] == 4
    assert "identical" in src.device_fault


@pytest.mark.parametrize("fault, reason", [
    ("zeros", "too_few_returns"),
    ("garbage", "out_of_range"),
    ("wrong_resolution", "wrong_resolution"),
])
def test_implausible_frames_are_rejected_and_counted(
        sim: SimDepthDevice, src: DepthSource, clock: StepClock, fault: str, reason: str) -> None:
    step(sim, src, clock, 1)
    sim.set_fault(fault)
    assert step(sim, src, clock, 2) == []
    c = src.snapshot_counters()
    assert c.by_reason[reason] >= 1
    assert c.bad_in_row == 2
    sim.set_fault("")
    assert len(step(sim, src, clock, 1)) == 1
    assert src.snapshot_counters().bad_in_row == 0


def test_in_range_noise_is_garbage() -> None:
    rng = np.random.default_rng(0)
    noise = rng.uniform(0.5, 5.0, (48, 64)).astype(np.float32)
    v = check_depth(noise, DepthPlausibility())
    assert v is not None and v[0] == "garbage"
    plane = np.full((48, 64), 2.0, np.float32)
    plane[10:30, 10:30] = 1.0  # an object edge is not garbage
    assert check_depth(plane, DepthPlausibility()) is None


def test_device_timestamp_must_advance_and_gaps_count_as_dropped(
        src: DepthSource, clock: StepClock) -> None:
    img = np.full((H, W), 1500, np.uint16)
    assert src.check_image(10, 100.0, img, clock.t) is not None
    img2 = img + 1
    assert src.check_image(11, 100.0, img2, clock.t) is None
    assert src.counters.by_reason["device_timestamp_not_increasing"] == 1
    assert src.check_image(15, 133.0, img + 2, clock.t) is not None
    assert src.frames_dropped == 4  # 11..14: none of them accepted
    assert src.check_image(12, 200.0, img + 3, clock.t) is None
    assert src.counters.by_reason["frame_number_backwards"] == 1


def test_unplug_raises_then_reopen_waits_for_the_camera(
        sim: SimDepthDevice, src: DepthSource, clock: StepClock) -> None:
    step(sim, src, clock, 3)
    last_seq = src._last_seq
    sim.set_fault("unplug")
    with pytest.raises(DriverIOError, match="disconnected"):  # once frames are late
        for _ in range(5):
            clock.t += PERIOD_NS
            src.read(0.0)
    src.close()
    with pytest.raises(DriverUnavailableError, match="connected: none"):
        src.open()
    sim.set_fault("")  # plugged in again: a new software device, frame numbers restart
    assert sim.plugs == 2
    src.open()
    frames = step(sim, src, clock, 3)
    assert len(frames) == 3
    assert last_seq is not None and frames[0].seq > last_seq  # seq keeps increasing


def test_silent_stream_times_out(sim: SimDepthDevice, src: DepthSource, clock: StepClock) -> None:
    step(sim, src, clock, 1)
    sim.set_fault("silence")
    with pytest.raises(DriverTimeoutError, match=r"within 1.00 s"):
        for _ in range(40):
            step(sim, src, clock, 1)


def test_runner_reopens_after_replug(sim: SimDepthDevice, src: DepthSource,
                                     clock: StepClock) -> None:
    src.close()
    runner = SourceRunner(src, backoff_s=0.1)
    got = 0
    late = 0
    for i in range(60):
        clock.t += PERIOD_NS
        if i == 10:
            sim.set_fault("unplug")
        if i == 25:
            sim.set_fault("")
        sim.tick(clock.t)
        n = runner.pump(clock.t)
        got += n
        late += n if i >= 50 else 0
        if 12 <= i < 25:
            assert runner.device_fault()  # the loop sees a device fault while unplugged
    assert src.counters.reopens == 1
    assert runner.device_fault() == ""
    assert got >= 30 and late == 10  # every tick delivers again after the re-open


def test_close_twice_and_read_after_close(src: DepthSource) -> None:
    src.close()
    src.close()
    with pytest.raises(DriverIOError, match="read before open"):
        src.read(0.0)


def test_threaded_feeder_streams_on_the_wall_clock(intr: Intrinsics) -> None:
    dev = SimDepthDevice("SNT", intr, fps=60)
    s = DepthSource("depth0", serial="SNT", width=W, height=H, fps=60, provider=dev)
    try:
        s.open()
        dev.start()
        got = [s.read(0.5) for _ in range(3)]
        assert all(g is not None for g in got)
    finally:
        dev.stop()
        s.close()
        dev.close()


def test_without_a_camera_the_real_context_names_the_serial() -> None:
    s = DepthSource("depth0", serial="000000000000")  # real librealsense context
    with pytest.raises(DriverUnavailableError, match=r"serial 000000000000.*connected: none"):
        s.open()
