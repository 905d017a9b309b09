"""Numpy oracle of the compiled spatial-filter pass (:func:`simsensors.sensors.filter_kernels.recursive_pass`).

The recursion librealsense runs (IntelRealSense/librealsense ``src/proc/spatial-filter.cpp``,
``recursive_filter_horizontal_fp`` / ``recursive_filter_vertical_fp``), all lines of the image at once; the
kernel equals it bit for bit in float32 (``tests/test_stereo.py``; timings:
``benchmarks/bench_stereo.py --filters``).
"""
from __future__ import annotations

import numpy as np

__all__ = ["recursive_pass"]


def recursive_pass(img: np.ndarray, alpha: float, delta: float, reverse: bool, fill_radius: int) -> None:
    """``postprocess._recursive_pass``: one directional pass of the domain-transform recursive filter along
    axis 0, in place.

    ``img`` is C-contiguous with the scan direction first, so each step works on a contiguous line and
    all lines are filtered at once. A valid pixel whose raw value differs from the previous raw value
    by less than ``delta`` becomes ``alpha * value + (1 - alpha) * state``; otherwise the state
    restarts. An invalid pixel (NaN) breaks the chain; with ``fill_radius`` > 0 it takes the state of a
    valid pixel at most that many pixels back (librealsense's in-pass hole filling)."""
    n = img.shape[0]
    order = range(n - 1, -1, -1) if reverse else range(n)
    state = np.full(img.shape[1], np.nan, img.dtype)
    prev = state.copy()
    gap = np.zeros(img.shape[1], np.int32)
    a = img.dtype.type(alpha)
    delta = img.dtype.type(delta)                # compared in the image's precision, as the kernel does
    diff = np.empty_like(state)
    for j in order:
        x = img[j].copy()                        # raw input of this step (img[j] is overwritten)
        np.subtract(prev, x, out=diff)
        np.abs(diff, out=diff)
        small = diff < delta                     # False wherever prev or x is NaN
        filt = np.where(small, state + a * (x - state), x)
        valid = ~np.isnan(x)
        if fill_radius > 0:
            gap = np.where(valid, 0, gap + 1)
            fill = ~valid & ~np.isnan(state) & (gap <= fill_radius)
            img[j] = np.where(fill, state, filt)
        else:
            img[j] = filt
        np.copyto(state, filt, where=valid)
        prev = x
