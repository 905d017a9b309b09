"""Compiled (numba) kernels of the librealsense-style post-processing filters of
:mod:`simsensors.sensors.postprocess`: the same loops librealsense runs, one pixel at a time.

* :func:`recursive_pass`: one directional pass of the spatial filter's recursive (domain-transform) filter
  along axis 0 of a C-contiguous float32 image, every line at once. Bit for bit the numpy reference
  it replaced (``tests/oracles/postprocess_numpy.py``; float32 throughout, ``alpha`` and ``delta`` too).
* :func:`hole_fill`: hole-filling modes 1 ("farest from around") and 2 ("nearest from around"), the
  sequential raster passes of librealsense ``holes_fill_farest`` / ``holes_fill_nearest``. Exact
  neighbour values; the former vectorised numpy version encoded the left-to-right running maximum in
  float64 with a large per-segment offset and so rounded a filled value by up to about 1e-6 of its size.

Cached on disk like :mod:`simsensors.sensors.sgm_kernels` (``cache=True``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["recursive_pass", "hole_fill"]


@njit(cache=True, nogil=True)
def recursive_pass(img, alpha, delta, reverse, fill_radius):
    """In place. ``img`` (n, m) float32 C-contiguous, scanned along axis 0; ``alpha``, ``delta`` float32.

    A valid pixel whose raw value differs from the previous raw value by less than ``delta`` becomes
    ``state + alpha * (value - state)``, otherwise the state restarts at the raw value; NaN breaks the chain;
    with ``fill_radius`` > 0 a NaN takes the state of a valid pixel at most that many steps back."""
    n, m = img.shape
    state = np.full(m, np.nan, np.float32)
    prev = np.full(m, np.nan, np.float32)
    gap = np.zeros(m, np.int32)
    for s in range(n):
        j = n - 1 - s if reverse else s
        row = img[j]
        for c in range(m):
            x = row[c]
            st = state[c]
            if abs(prev[c] - x) < delta:             # False wherever prev or x is NaN
                filt = np.float32(st + np.float32(alpha * np.float32(x - st)))
            else:
                filt = x
            valid = not math.isnan(x)
            if fill_radius > 0:
                g = 0 if valid else gap[c] + 1
                gap[c] = g
                if (not valid) and (not math.isnan(st)) and g <= fill_radius:
                    row[c] = st
                else:
                    row[c] = filt
            else:
                row[c] = filt
            if valid:
                state[c] = filt
            prev[c] = x


@njit(cache=True, nogil=True)
def hole_fill(d, orig, farest):
    """In place on ``d`` (H, W) float32, a copy of ``orig``: rows 1 .. H-2, columns 1 .. W-1, one raster pass.

    ``farest`` (mode 1, librealsense ``holes_fill_farest``): a hole takes the largest finite value among
    above, above-left, left (already filled) and below-left, below (raw). Otherwise (mode 2,
    ``holes_fill_nearest``): a hole whose pixel above is valid takes the smallest finite value of the same
    five; a hole under a hole stays a hole."""
    H, W = d.shape
    for i in range(1, H - 1):
        up = d[i - 1]
        row = d[i]
        dn = orig[i + 1]
        for j in range(1, W):
            if math.isfinite(orig[i, j]):
                continue
            t = up[j]
            if farest:
                found = math.isfinite(t)
                for q in (up[j - 1], row[j - 1], dn[j - 1], dn[j]):
                    if math.isfinite(q) and (not found or q > t):
                        t = q
                        found = True
                if found:
                    row[j] = t
            elif math.isfinite(t):
                for q in (up[j - 1], row[j - 1], dn[j - 1], dn[j]):
                    if math.isfinite(q) and q < t:
                        t = q
                row[j] = t
