"""Colour conversions shared by the renderer and the estimators (IEC 61966-2-1 sRGB transfer
function; values in [0, 1])."""

from __future__ import annotations

import numpy as np

__all__ = ["linear_to_srgb", "srgb8_to_linear", "srgb_to_linear"]


def srgb_to_linear(c):
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


#: :func:`srgb_to_linear` of every 8-bit value ``k / 255``
_SRGB8_LINEAR = srgb_to_linear(np.arange(256) / 255.0)


def srgb8_to_linear(img):
    """``srgb_to_linear(img / 255)`` of an 8-bit image, by table (the same values; a
    12-megapixel photograph in a few milliseconds instead of seconds)."""
    img = np.asarray(img)
    if img.dtype != np.uint8:
        raise TypeError(f"expected an 8-bit image, got {img.dtype}")
    return _SRGB8_LINEAR[img]
