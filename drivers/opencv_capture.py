"""OpenCV for the camera drivers: imported with a clear error, and `CaptureOwner`, the
part of a source that owns a `cv2.VideoCapture` (release on close, no read before open)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from drivers.errors import DriverIOError, DriverUnavailableError

log = logging.getLogger(__name__)


def import_cv2(what: str = "camera") -> Any:
    """The `cv2` module; `DriverUnavailableError` naming `what` needs it when missing."""
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - the venv has it
        raise DriverUnavailableError(f"{what}: OpenCV is not installed; install it with "
                                     "`pip install opencv-python-headless`") from exc
    return cv2


def release_capture(cap: Any, where: str) -> None:
    """Release a `cv2.VideoCapture` (None: nothing); a failing release is only logged."""
    if cap is None:
        return
    try:
        cap.release()
    except Exception as exc:  # pragma: no cover - OpenCV rarely fails here
        log.debug("%s: release failed: %s", where, exc)


class CaptureOwner:
    """Mixin for a `Source` whose device is the `cv2.VideoCapture` in `_cap` (None while
    closed); list it before `Source` so `close` releases the capture, then closes the
    source."""

    _cap: Any
    where: Callable[[], str]  # from the Source base

    def close(self) -> None:
        cap, self._cap = self._cap, None
        release_capture(cap, self.where())
        super().close()  # type: ignore[misc]

    def _open_capture(self) -> Any:
        """The capture, or `DriverIOError` when the source is not open."""
        if self._cap is None:
            raise DriverIOError(f"{self.where()}: read before open (or after close)")
        return self._cap
