"""Colour images as files: the one tone mapping from the renderer's linear radiance to 8-bit sRGB.

The sensors' colour images (``frame.images["rgb"]``) are linear float RGB as rendered (radiance in the
renderer's units, not clipped: bright highlights exceed 1). :func:`srgb8` maps them to what image tools
expect, with a fixed mapping (no per-frame auto exposure, so a stream does not flicker):

1. multiply by ``exposure`` (default 1: a linear value of 1.0 is white),
2. clip to [0, 1],
3. encode with the sRGB transfer function of IEC 61966-2-1:1999 (12.92 x below 0.0031308, else
   1.055 x^(1/2.4) - 0.055),
4. round to 8 bits.

Datasets write the result as ``rgb.png``; the lossless linear image stays in ``image_rgb.npy``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["srgb8", "srgb_to_linear"]


def srgb8(linear: np.ndarray, exposure: float = 1.0) -> np.ndarray:
    """(H, W, 3) uint8 sRGB of a linear RGB image (H, W, 3) or (H, W, C >= 3: the first three channels;
    (H, W): grey). Non-finite values are black."""
    x = np.asarray(linear, dtype=np.float64)
    if x.ndim == 2:
        x = np.repeat(x[..., None], 3, axis=2)
    if x.ndim != 3 or x.shape[2] < 3:
        raise ValueError(f"expected an (H, W, 3) linear RGB image, got shape {x.shape}")
    x = np.nan_to_num(x[..., :3] * float(exposure), nan=0.0, posinf=1.0, neginf=0.0)
    x = np.clip(x, 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


def srgb_to_linear(srgb: np.ndarray) -> np.ndarray:
    """The inverse of the transfer function: uint8 (or [0, 1] float) sRGB to linear float64 in [0, 1]."""
    s = np.asarray(srgb, dtype=np.float64)
    if np.issubdtype(np.asarray(srgb).dtype, np.integer):
        s = s / 255.0
    return np.where(s <= 0.04045, s / 12.92, np.power((s + 0.055) / 1.055, 2.4))
