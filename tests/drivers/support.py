"""What the camera driver tests share: a stepped clock and reading frames off a source."""

from __future__ import annotations

from typing import Any, TypeVar

T = TypeVar("T")


class StepClock:
    """A monotonic clock (ns) that moves only when a test sets `t`."""

    def __init__(self, t_ns: int) -> None:
        self.t = t_ns

    def __call__(self) -> int:
        return self.t


def read_frames(src: Any, clock: StepClock, n: int, period_ns: int, kind: type[T]
                ) -> list[T]:
    """Step the clock by `period_ns` `n` times, reading `src` each time; the payloads read,
    each checked to be a `kind`."""
    out = []
    for _ in range(n):
        clock.t += period_ns
        s = src.read(0.0)
        if s is not None:
            assert isinstance(s.payload, kind)
            out.append(s.payload)
    return out
