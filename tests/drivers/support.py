"""What the camera driver tests share: a stepped clock and reading frames off a source."""

from __future__ import annotations

from typing import Any

from safety.frames import ThermalFrame


class StepClock:
    """A monotonic clock (ns) that moves only when a test sets `t`."""

    def __init__(self, t_ns: int) -> None:
        self.t = t_ns

    def __call__(self) -> int:
        return self.t


def read_thermal_frames(src: Any, clock: StepClock, n: int, period_ns: int
                        ) -> list[ThermalFrame]:
    """Step the clock by `period_ns` `n` times, reading `src` each time; the frames read."""
    out = []
    for _ in range(n):
        clock.t += period_ns
        s = src.read(0.0)
        if s is not None:
            assert isinstance(s.payload, ThermalFrame)
            out.append(s.payload)
    return out
