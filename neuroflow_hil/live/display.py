"""The optional live window (`--show`).

It opens only when there is a display *and* the installed OpenCV has a GUI backend; the
default `opencv-python-headless` has none, so the run says so once and stays headless.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

import cv2
import numpy as np
from numpy.typing import NDArray

WINDOW = "neuroflow-hil live"


def display_problem() -> str | None:
    """Why no window can open here, or None when one can."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no display (DISPLAY/WAYLAND_DISPLAY unset)"
    try:
        cv2.namedWindow(WINDOW, cv2.WINDOW_NORMAL)
    except cv2.error:
        return (
            "this OpenCV build has no GUI (opencv-python-headless); "
            "install opencv-python for a window"
        )
    return None


class Display:
    """Shows annotated frames in a window when possible; otherwise does nothing."""

    def __init__(self, wanted: bool, say: Callable[[str], None]) -> None:
        self.enabled = False
        if wanted:
            problem = display_problem()
            if problem:
                say(f"--show: {problem}; running headless (the MP4 is still written)")
            else:
                self.enabled = True

    def show(self, image: NDArray[np.uint8]) -> None:
        if self.enabled:
            cv2.imshow(WINDOW, image)
            cv2.waitKey(1)

    def close(self) -> None:
        if self.enabled:
            cv2.destroyWindow(WINDOW)
            self.enabled = False
