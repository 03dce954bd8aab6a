"""Recorded depth (16-bit PNG in mm, 16-bit FFV1 in mm, float TIFF in m) through the
live driver's checks, paced on the injected clock."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from drivers.errors import DriverUnavailableError
from drivers.recorded import RecordedDepthSource
from safety.frames import DepthFrame
from tests.drivers.support import StepClock, read_frames

W, H = 64, 48


T0 = 3_000_000_000  # the clock's start, ns


def scene_mm(i: int) -> np.ndarray:
    rng = np.random.default_rng(i)
    img = np.full((H, W), 2500.0) + rng.normal(0, 3, (H, W))
    img[10:30, 20:40] = 1200 + i  # a box, moving a millimetre per frame
    return np.rint(img).astype(np.uint16)


def read_all(src: RecordedDepthSource, clock: StepClock, n: int, dt_ns: int) -> list[DepthFrame]:
    return read_frames(src, clock, n, dt_ns, DepthFrame)


def test_png_sequence_with_sidecar_intrinsics(tmp_path: Path) -> None:
    for i in range(4):
        assert cv2.imwrite(str(tmp_path / f"d_{i:04d}.png"), scene_mm(i))
    (tmp_path / "camera.json").write_text(json.dumps(
        {"fps": 10, "fx": 40.0, "fy": 41.0, "cx": 31.5, "cy": 23.5}))
    clock = StepClock(T0)
    src = RecordedDepthSource("depth0", f"file://{tmp_path}", width=W, height=H, clock=clock)
    src.open()
    got = read_all(src, clock, 8, 100_000_000)
    assert len(got) == 4 and src.ended
    assert got[0].intrinsics.fx == 40.0 and got[0].intrinsics.fy == 41.0
    assert float(got[2].depth_m[20, 30]) == pytest.approx(1.202)
    assert got[1].t_ns - got[0].t_ns == 100_000_000  # stamped at the recording's rate
    assert all(f.t_ns <= clock.t for f in got)
    src.close()


def test_pacing_holds_frames_until_due(tmp_path: Path) -> None:
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"{i}.png"), scene_mm(i))
    clock = StepClock(T0)
    src = RecordedDepthSource("depth0", f"file://{tmp_path}", width=W, height=H, fps=10,
                              clock=clock)
    src.open()
    assert src.read(0.0) is not None  # frame 0 is due at open
    clock.t += 50_000_000
    assert src.read(0.0) is None  # frame 1 due at +100 ms
    clock.t += 50_000_000
    assert src.read(0.0) is not None
    src.close()


def test_ffv1_video_in_millimetres_loops(tmp_path: Path) -> None:
    path = tmp_path / "depth.mkv"
    w = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"), 30.0,
                        (W, H), [cv2.VIDEOWRITER_PROP_DEPTH, cv2.CV_16U,
                                 cv2.VIDEOWRITER_PROP_IS_COLOR, 0])
    assert w.isOpened()
    for i in range(3):
        w.write(scene_mm(i))
    w.release()
    clock = StepClock(T0)
    src = RecordedDepthSource("depth0", f"file://{path}", width=W, height=H, loop=True,
                              clock=clock)
    src.open()
    got = read_all(src, clock, 7, 34_000_000)
    assert len(got) == 7  # 3 frames, looped
    assert np.array_equal(got[0].raw, scene_mm(0))  # lossless 16-bit round trip
    assert np.array_equal(got[3].raw, scene_mm(0))
    seqs = [f.seq for f in got]
    assert seqs == sorted(set(seqs))
    src.close()


def test_float_tiff_in_metres(tmp_path: Path) -> None:
    for i in range(2):
        m = scene_mm(i).astype(np.float32) / 1000.0
        m[0, 0] = np.nan  # no return
        assert cv2.imwrite(str(tmp_path / f"{i}.tiff"), m)
    clock = StepClock(T0)
    src = RecordedDepthSource("depth0", f"file://{tmp_path}", width=W, height=H, fps=30,
                              clock=clock)
    src.open()
    got = read_all(src, clock, 2, 34_000_000)
    assert len(got) == 2 and got[0].raw is None
    assert got[0].depth_m[0, 0] == 0.0
    assert float(got[1].depth_m[20, 30]) == pytest.approx(1.201, abs=1e-6)
    src.close()


def test_recorded_frames_meet_the_same_checks(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "0.png"), scene_mm(0))
    cv2.imwrite(str(tmp_path / "1.png"), scene_mm(0))  # identical: frozen
    cv2.imwrite(str(tmp_path / "2.png"), np.zeros((H, W), np.uint16))  # blind
    cv2.imwrite(str(tmp_path / "3.png"), np.full((H // 2, W // 2), 1000, np.uint16))
    clock = StepClock(T0)
    src = RecordedDepthSource("depth0", f"file://{tmp_path}", width=W, height=H, fps=30,
                              clock=clock)
    src.open()
    assert len(read_all(src, clock, 4, 34_000_000)) == 1
    assert src.counters.by_reason == {"frozen_identical": 1, "too_few_returns": 1,
                                      "wrong_resolution": 1}
    src.close()


def test_missing_recording_names_the_path(tmp_path: Path) -> None:
    src = RecordedDepthSource("depth0", f"file://{tmp_path}/nope", width=W, height=H)
    with pytest.raises(DriverUnavailableError, match=r"nope.*no such file"):
        src.open()
    (tmp_path / "empty").mkdir()
    src = RecordedDepthSource("depth0", f"file://{tmp_path}/empty", width=W, height=H)
    with pytest.raises(DriverUnavailableError, match="no images"):
        src.open()
