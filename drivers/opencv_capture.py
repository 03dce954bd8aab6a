"""OpenCV, imported with a clear error, and `VideoCapture` release for the camera drivers."""

from __future__ import annotations

import logging
from typing import Any

from drivers.errors import DriverUnavailableError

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
