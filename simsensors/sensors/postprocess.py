"""Depth post-processing filters after librealsense (also the filters DepthAI ported): edge-preserving
spatial filter, temporal filter, hole filling. Reusable by any depth sensor.

Physical chain: these are the **processing** link only. They change which pixels carry depth and how
smooth it is, not the geometry: the spatial filter smooths disparity noise along rows and columns but
stops at steps larger than ``delta`` (edges survive); the temporal filter averages a static scene over
frames and keeps a pixel alive through short dropouts (persistence); hole filling copies a neighbour's
depth into holes (the farthest neighbour by default, so holes at depth edges take the background).

Units: the spatial and temporal filters work on whatever array they are given, with ``delta`` in the
same units; librealsense applies them to disparity in 1/32 px (``DISPARITY32``, 5 fractional bits;
librealsense ``disparity-transform.cpp``) so ``delta = 20`` means 0.625 px. Invalid = NaN.

Defaults (librealsense ``spatial-filter.cpp``, ``temporal-filter.cpp``, ``hole-filling-filter.cpp`` and
the "Post-processing filters" documentation): spatial alpha 0.5, delta 20, 2 iterations, its own hole
filling off; temporal alpha 0.4, delta 20, persistence index 3 ("valid in 2 of the last 4");
hole filling mode 1 ("farest from around").

Checked against librealsense's source (IntelRealSense/librealsense ``src/proc/spatial-filter.cpp``,
``spatial-filter.h``, ``disparity-transform.cpp/.h``, ``hole-filling-filter.h``):

* spatial: on a disparity (float) frame ``dxf_smooth`` runs, per iteration, ``recursive_filter_horizontal_fp``
  (each row left-to-right, then right-to-left on the result) and ``recursive_filter_vertical_fp`` (each
  column top-down, then bottom-up); the test ``|previous raw - raw| < delta`` uses the unfiltered
  neighbour, a failed test restarts the state at the raw value, an invalid (0) pixel breaks the chain and
  the next valid one restarts it. ``delta`` is ``_spatial_edge_threshold = _spatial_delta_param`` in the
  frame's own units (the disparity-scaled variant is commented out there), i.e. 20/32 px on a DISPARITY32
  frame (``d2d_convert_factor = baseline * fx * 32 / depth_units``). The filter here is the same.
* hole filling: one raster pass over rows 1..H-2, columns 1..W-1, with the five neighbours above,
  above-left, left, below-left and below (see :func:`hole_filling`); an earlier version here also read
  the right neighbour and filled the first and last rows.

The sequential loops (the spatial filter's recursive passes, hole-filling modes 1 and 2) run as numba
kernels (:mod:`simsensors.sensors.filter_kernels`), the spatial pass bit for bit the numpy recursion it
replaced (the tests' oracle, ``tests/oracles/postprocess_numpy.py``). On the D415's 1280 x 720 frame the
benchmark's "filters" went from 0.33 s (then also counting the sub-pixel step, about 0.04 s) to 0.04 s
(``benchmarks/bench_stereo.py --filters``; the frame 2.23 -> 2.03 s).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["spatial_filter", "TemporalFilter", "hole_filling", "SPATIAL_DEFAULTS", "TEMPORAL_DEFAULTS",
           "HOLE_FILLING_DEFAULT_MODE", "PERSISTENCE_RULES"]

# librealsense spatial-filter.cpp: alpha_default_val 0.5, delta_default_val 20, filter_iter_def 2,
# holes_fill_def = disabled
SPATIAL_DEFAULTS = {"alpha": 0.5, "delta": 20.0, "iterations": 2, "hole_fill_radius": 0}
# librealsense temporal-filter.cpp: alpha 0.4, delta 20, persistence control 3
TEMPORAL_DEFAULTS = {"alpha": 0.4, "delta": 20.0, "persistence": 3}
# librealsense hole-filling-filter.cpp: default mode 1 = farest from around
HOLE_FILLING_DEFAULT_MODE = 1

# persistence index -> (required valid frames, window of most recent frames) (librealsense temporal
# filter options: 0 disabled, 1 valid in 8/8, 2 valid in 2/last 3, 3 valid in 2/last 4, 4 valid in 2/8,
# 5 valid in 1/last 2, 6 valid in 1/last 5, 7 valid in 1/8, 8 always on)
PERSISTENCE_RULES = {0: None, 1: (8, 8), 2: (2, 3), 3: (2, 4), 4: (2, 8), 5: (1, 2), 6: (1, 5), 7: (1, 8),
                     8: (0, 8)}


def _recursive_pass(img: np.ndarray, alpha: float, delta: float, reverse: bool, fill_radius: int) -> None:
    """One directional pass of the recursive filter along axis 0 of a C-contiguous float32 image, in place
    (compiled: :func:`simsensors.sensors.filter_kernels.recursive_pass`)."""
    from .filter_kernels import recursive_pass   # deferred: numba (0.35 s) loads on first use

    if img.dtype != np.float32 or not img.flags.c_contiguous:
        raise ValueError("the recursive pass needs a C-contiguous float32 image")
    recursive_pass(img, np.float32(alpha), np.float32(delta), bool(reverse), int(fill_radius))


def _recursive_rows(x: np.ndarray, alpha: float, delta: float, fill_radius: int, taps: int = 12) -> np.ndarray:
    """The left-to-right pass of :func:`_recursive_pass` for all rows at once, in closed form.

    Within a run of pixels whose raw neighbours differ by less than ``delta`` the recursion
    ``s_j = s_{j-1} + alpha (x_j - s_{j-1})`` started at ``s_start = x_start`` equals
    ``(1-alpha)^L x_start + sum_{k<L} alpha (1-alpha)^k x_{j-k}`` (L = j - start); terms older than
    ``taps`` pixels are lumped into the oldest kept one (weight (1-alpha)^taps, 1e-4 of the total for
    the default alpha 0.5). Same result as the sequential pass to that tolerance."""
    H, W = x.shape
    a = np.float32(alpha)
    valid = ~np.isnan(x)
    small = np.zeros((H, W), bool)
    with np.errstate(invalid="ignore"):
        small[:, 1:] = np.abs(x[:, 1:] - x[:, :-1]) < delta
    idx = np.broadcast_to(np.arange(W), (H, W))
    start = np.maximum.accumulate(np.where(small, 0, idx), axis=1)
    L = idx - start
    x0 = np.nan_to_num(x, nan=0.0)
    out = np.zeros((H, W), np.float32)
    for k in range(min(taps, W - 1) + 1):
        xs = x0 if k == 0 else np.pad(x0[:, :W - k], ((0, 0), (k, 0)))
        w_inside = a * (1 - a) ** k                          # k < L: a recursive term
        w_start = (1 - a) ** k                               # k == L: the run's first pixel
        if k < taps:
            w = np.where(L > k, w_inside, np.where(L == k, w_start, 0.0)).astype(np.float32)
        else:
            w = np.where(L >= k, w_start, 0.0).astype(np.float32)   # lumped tail
        out += w * xs
    out[~valid] = np.nan
    if fill_radius > 0:
        last = np.maximum.accumulate(np.where(valid, idx, -1), axis=1)
        gap = idx - last
        fill = ~valid & (last >= 0) & (gap <= fill_radius)
        rows = np.broadcast_to(np.arange(H)[:, None], (H, W))
        out[fill] = out[rows[fill], last[fill]]
    return out


def _spatial_recursive(img, alpha, delta, iterations, hole_fill_radius, pass_fn):
    """The exact spatial filter on a float32 copy ``img`` with the directional pass ``pass_fn``
    (:func:`_recursive_pass`, or the numpy oracle for the benchmark's baseline)."""
    for _ in range(int(iterations)):
        t = np.ascontiguousarray(img.T)          # rows as columns: scan along x
        pass_fn(t, alpha, delta, False, hole_fill_radius)
        pass_fn(t, alpha, delta, True, hole_fill_radius)
        img = np.ascontiguousarray(t.T)
        pass_fn(img, alpha, delta, False, 0)
        pass_fn(img, alpha, delta, True, 0)
    return img


def spatial_filter(values: np.ndarray, alpha: float = 0.5, delta: float = 20.0, iterations: int = 2,
                   hole_fill_radius: int = 0, exact: bool = True) -> np.ndarray:
    """librealsense edge-preserving spatial filter.

    values : (H, W) float (disparity or depth), NaN invalid; ``delta`` in the same units.
    Each iteration filters the rows left-to-right and right-to-left, then the columns top-down and
    bottom-up. ``exact`` runs the sequential recursion (the compiled kernel, in float32: ``alpha`` and
    ``delta`` are rounded to float32); ``exact=False`` its truncated closed form in numpy (same result
    within 1e-4 relative, slower than the kernel; kept as an independent check).
    Returns a new float32 array.
    """
    img = np.array(values, dtype=np.float32, copy=True)
    if exact:
        return _spatial_recursive(img, alpha, delta, iterations, hole_fill_radius, _recursive_pass)
    for _ in range(int(iterations)):
        img = _recursive_rows(img, alpha, delta, hole_fill_radius)
        img = _recursive_rows(img[:, ::-1], alpha, delta, hole_fill_radius)[:, ::-1]
        t = np.ascontiguousarray(img.T)
        t = _recursive_rows(t, alpha, delta, 0)
        t = _recursive_rows(t[:, ::-1], alpha, delta, 0)[:, ::-1]
        img = np.ascontiguousarray(t.T)
    return img


@dataclass
class TemporalFilter:
    """librealsense temporal filter with state across frames (feed frames in order with :meth:`apply`).

    alpha : weight of the new frame; delta : largest change that is smoothed (same units as the data);
    persistence : index into :data:`PERSISTENCE_RULES` deciding when an invalid pixel keeps its last value.
    """

    alpha: float = 0.4
    delta: float = 20.0
    persistence: int = 3
    _last: np.ndarray | None = field(default=None, repr=False)
    _history: np.ndarray | None = field(default=None, repr=False)
    #: pixels of the last output that are invalid in their own frame and carry the previous output
    #: (persistence): depth held over, not measured in that frame
    held: np.ndarray | None = field(default=None, repr=False)

    def reset(self):
        self._last = None
        self._history = None
        self.held = None

    def apply(self, values: np.ndarray) -> np.ndarray:
        cur = np.asarray(values, dtype=np.float32)
        valid = np.isfinite(cur)
        if self._last is None or self._last.shape != cur.shape:
            self._last = cur.copy()
            self._history = valid.astype(np.uint8)
            self.held = np.zeros(cur.shape, bool)
            return cur.copy()
        last = self._last
        both = valid & np.isfinite(last)
        small = both & (np.abs(cur - last) < self.delta)
        out = np.where(small, self.alpha * cur + (1 - self.alpha) * last, cur).astype(np.float32)
        hist = ((self._history.astype(np.uint16) << 1) | valid).astype(np.uint8)
        rule = PERSISTENCE_RULES.get(int(self.persistence))
        self.held = np.zeros(cur.shape, bool)
        if rule is not None:
            need, window = rule
            mask = np.uint8((1 << window) - 1)
            recent = np.bitwise_count(hist & mask)
            keep = ~valid & np.isfinite(last) & (recent >= need)
            out[keep] = last[keep]
            self.held = keep
        self._history = hist
        self._last = out.copy()
        return out


def hole_filling(depth_m: np.ndarray, mode: int = HOLE_FILLING_DEFAULT_MODE) -> np.ndarray:
    """librealsense hole filling (NaN = hole), one raster pass in place, as ``hole-filling-filter.h``
    (``holes_fill_left``, ``holes_fill_farest``, ``holes_fill_nearest``) does it.

    mode 0 "fill from left": every row from its second pixel on takes the left neighbour (already filled),
    so a hole takes the nearest valid value to its left;
    mode 1 "farest from around": rows 1 .. H-2, columns 1 .. W-1 take the largest of the five neighbours
    above, above-left, left (these three already filled), below-left and below (raw); a hole whose five
    neighbours are all holes stays a hole. No right neighbour: librealsense reads only those five;
    mode 2 "nearest from around": same rows and neighbours, the smallest valid one, but only where the
    pixel above is valid (librealsense starts from the value above, an empty one (0) wins every ``<``).
    The first and last rows (modes 1, 2) and the first column stay as they are.

    The largest value is the farthest for depth; librealsense applies the same code to whatever frame it
    gets (on a disparity frame, "farest" takes the largest disparity, i.e. the nearest depth).
    Returns a new float32 array.
    """
    d = np.array(depth_m, dtype=np.float32, copy=True)
    H, W = d.shape
    if mode == 0:
        for i in range(H):
            row = d[i]
            v = np.isfinite(row)
            idx = np.where(v, np.arange(W), -1)
            last = np.maximum.accumulate(idx)
            ok = ~v & (last >= 0)
            row[ok] = row[last[ok]]
        return d
    if mode not in (1, 2):
        raise ValueError(f"hole filling mode must be 0, 1 or 2, got {mode}")
    from .filter_kernels import hole_fill        # deferred: numba (0.35 s) loads on first use

    hole_fill(d, d.copy(), mode == 1)
    return d
