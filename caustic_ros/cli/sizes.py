"""Image sizes on the command line (``640x480``, or ``640x480,1280x960`` for lists).

These are argparse ``type=`` functions, so a bad size is one usage line and exit
status 2 before any work starts.
"""

from __future__ import annotations

import argparse

#: Smallest side any command accepts; below it no network or renderer gives a useful image.
MIN_SIDE_PX = 16


def image_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)``."""
    try:
        width, height = (int(part) for part in text.strip().lower().split("x"))
    except ValueError:
        msg = f"size must be WIDTHxHEIGHT, e.g. 640x480, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None
    if width < MIN_SIDE_PX or height < MIN_SIDE_PX:
        msg = f"size {text} is too small (both sides must be at least {MIN_SIDE_PX} px)"
        raise argparse.ArgumentTypeError(msg)
    return width, height


def image_sizes(text: str) -> list[tuple[int, int]]:
    """``"640x480,1280x960"`` -> ``[(640, 480), (1280, 960)]``."""
    return [image_size(item) for item in text.split(",")]
