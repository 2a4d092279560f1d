"""Colour conventions: linear camera units.

An 8-bit frame is decoded with the sRGB transfer function to [0, 1] unless a camera response is
given; 1.0 is the sensor's clip level. Frames are BGR uint8 as OpenCV reads them; everything
linear in the pipeline is RGB float32.
"""

from __future__ import annotations

import numpy as np


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] to linear (IEC 61966-2-1)."""
    v = np.asarray(v, np.float32)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(v: np.ndarray) -> np.ndarray:
    """Linear values to sRGB encoding; input is clipped to [0, 1]."""
    v = np.clip(np.asarray(v, np.float32), 0.0, 1.0)
    return np.where(v <= 0.0031308, v * 12.92, 1.055 * v ** (1 / 2.4) - 0.055).astype(np.float32)


_SRGB_LUT = srgb_to_linear(np.arange(256, dtype=np.float32) / 255.0)


def decode_8bit(frame_bgr: np.ndarray, response: np.ndarray | None = None) -> np.ndarray:
    """BGR uint8 frame (H, W, 3) to linear RGB float32 in camera units.

    ``response`` is an optional (256, 3) or (256,) inverse camera response (RGB, linear units at
    each code), as recovered from brackets; default sRGB.
    """
    rgb = np.ascontiguousarray(frame_bgr[..., ::-1])
    if response is None:
        return _SRGB_LUT[rgb]
    lut = np.asarray(response, np.float32)
    if lut.ndim == 1:
        return lut[rgb]
    return np.stack([lut[rgb[..., c], c] for c in range(3)], axis=-1)


def encode_8bit(linear_rgb: np.ndarray) -> np.ndarray:
    """Linear RGB float (H, W, 3) to a BGR uint8 frame with the sRGB transfer function."""
    enc = linear_to_srgb(linear_rgb)
    return np.ascontiguousarray((enc * 255.0 + 0.5).astype(np.uint8)[..., ::-1])


LUMA_709 = np.array([0.2126, 0.7152, 0.0722], np.float32)  # Rec. 709 luminance weights of linear RGB
LUMA_709_F64 = LUMA_709.astype(np.float64)  # the same, for float64 sums


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of linear RGB (..., 3)."""
    return np.asarray(rgb) @ LUMA_709
