"""Numpy oracle of the compiled depth registration (:func:`simsensors.geometry.register_depth`, kernel in
:mod:`simsensors._geometry_kernels`).

The vectorised version the kernel replaced (``np.minimum.at`` costs about 0.1 us per write: 0.7 s for a
1280 x 720 D415 depth map onto its colour camera). Same float64 arithmetic in the same order, so the two
agree but for the last bit of a coordinate that falls exactly on a pixel boundary (``tests/test_geometry.py``;
timings: ``benchmarks/bench_register.py``). The footprint rule is librealsense's ``align``
(IntelRealSense/librealsense ``src/proc/align.cpp``, ``align_images``).
"""
from __future__ import annotations

import numpy as np

from simsensors.geometry import FOOTPRINT_SLACK_PX, backproject, transform_points

__all__ = ["register_depth"]


def register_depth(d, K_src, K_dst, T, footprint):
    """``geometry.register_depth`` past its argument checks (``T`` None for the identity): forward projection
    of every source pixel (``footprint``: its area's two opposite corners, each at its own depth) with a
    z-buffer, scattered by ``np.minimum.at``."""
    H, W = K_dst.height, K_dst.width
    out = np.full(H * W, np.inf)
    if footprint:
        vv, uu = np.nonzero(np.isfinite(d) & (d > 0))
        z = d[vv, uu]
        corners = []
        for off in (-0.5, 0.5, 0.0):
            q = np.stack([(uu + off - K_src.cx) / K_src.fx * z, (vv + off - K_src.cy) / K_src.fy * z, z], axis=1)
            if T is not None:
                q = transform_points(T, q)
            corners.append(q)
        front = (corners[0][:, 2] > 0) & (corners[1][:, 2] > 0) & (corners[2][:, 2] > 0)
        qa, qb, qc = (c[front] for c in corners)
        zc = qc[:, 2]
        ua, ub = K_dst.fx * qa[:, 0] / qa[:, 2] + K_dst.cx, K_dst.fx * qb[:, 0] / qb[:, 2] + K_dst.cx
        va, vb = K_dst.fy * qa[:, 1] / qa[:, 2] + K_dst.cy, K_dst.fy * qb[:, 1] / qb[:, 2] + K_dst.cy
        # destination pixel centres (integers) inside [lo, hi), widened by FOOTPRINT_SLACK_PX so that the
        # sliver between two neighbours' footprints (each projected at its own depth) leaves no hole; none
        # inside: the nearest one. Overlaps go to the nearest depth (z-buffer)
        e = FOOTPRINT_SLACK_PX
        u0, u1 = np.ceil(np.minimum(ua, ub) - e), np.ceil(np.maximum(ua, ub) + e) - 1
        v0, v1 = np.ceil(np.minimum(va, vb) - e), np.ceil(np.maximum(va, vb) + e) - 1
        uc, vc = np.rint(0.5 * (ua + ub)), np.rint(0.5 * (va + vb))
        u0, u1 = np.where(u1 < u0, uc, u0), np.where(u1 < u0, uc, u1)
        v0, v1 = np.where(v1 < v0, vc, v0), np.where(v1 < v0, vc, v1)
        span_u = int(np.max(u1 - u0, initial=0)) + 1
        span_v = int(np.max(v1 - v0, initial=0)) + 1
        for dv in range(span_v):
            for du in range(span_u):
                u, v = (u0 + du).astype(np.int64), (v0 + dv).astype(np.int64)
                ok = (u <= u1) & (v <= v1) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
                np.minimum.at(out, v[ok] * W + u[ok], zc[ok])
        out[~np.isfinite(out)] = np.nan
        return out.reshape(H, W).astype(np.float32)
    p = backproject(d, K_src)
    if T is not None:
        p = transform_points(T, p)
    p = p[p[:, 2] > 0]
    u = np.rint(K_dst.fx * p[:, 0] / p[:, 2] + K_dst.cx).astype(np.int64)
    v = np.rint(K_dst.fy * p[:, 1] / p[:, 2] + K_dst.cy).astype(np.int64)
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    np.minimum.at(out, v[inside] * W + u[inside], p[inside, 2])
    out[~np.isfinite(out)] = np.nan
    return out.reshape(H, W).astype(np.float32)
