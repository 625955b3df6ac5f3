"""Sizes written ``WxH`` on a command line (image resolutions, window sizes)."""

from __future__ import annotations

import argparse

__all__ = ["size_type"]


def size_type(text: str) -> tuple[int, int]:
    """argparse ``type=`` for image/window sizes written ``WxH`` (e.g. ``960x540``); returns (W, H) px."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH (e.g. 960x540), got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"sizes must be positive, got {text!r}")
    return w, h
