"""Compiled (numba) kernel of :func:`simsensors.geometry.register_depth`: the forward projection with a z-buffer,
one source pixel at a time.

The vectorised numpy version it replaced (the tests' oracle, ``tests/oracles/geometry_numpy.py``)
scattered with ``np.minimum.at``, which costs about 0.1 us per write and made registering a 1280 x 720
D415 depth map onto its colour camera about 0.7 s of every ``align_to_rgb`` capture. Same arithmetic in
float64 and in the same order as the numpy version (corners at -0.5 / +0.5 / 0 pixel, transform, projection,
box of destination centres widened by the slack, nearest centre when the box holds none), so the result is
the same but for the last bit of a coordinate that falls exactly on a pixel boundary.

Cached on disk like :mod:`simsensors.sensors.sgm_kernels` (``cache=True``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["register_depth_kernel"]


@njit(cache=True, nogil=True)
def _xform(T, has_T, x, y, z):
    if not has_T:
        return x, y, z
    return (x * T[0, 0] + y * T[0, 1] + z * T[0, 2] + T[0, 3],
            x * T[1, 0] + y * T[1, 1] + z * T[1, 2] + T[1, 3],
            x * T[2, 0] + y * T[2, 1] + z * T[2, 2] + T[2, 3])


@njit(cache=True, nogil=True)
def register_depth_kernel(d, src, dst, T, has_T, H, W, footprint, slack):
    """``d`` (Hs, Ws) float64 z-depth (NaN or <= 0 invalid); ``src`` / ``dst`` = (fx, fy, cx, cy) float64;
    ``T`` (4, 4) float64 destination-from-source (ignored unless ``has_T``). Returns (H * W,) float64 with
    +inf where nothing landed."""
    out = np.full(H * W, np.inf)
    fxs, fys, cxs, cys = src[0], src[1], src[2], src[3]
    fxd, fyd, cxd, cyd = dst[0], dst[1], dst[2], dst[3]
    Hs, Ws = d.shape
    for vs in range(Hs):
        for us in range(Ws):
            z = d[vs, us]
            if not (math.isfinite(z) and z > 0):
                continue
            if not footprint:
                x, y, zz = _xform(T, has_T, (us - cxs) / fxs * z, (vs - cys) / fys * z, z)
                if not zz > 0:
                    continue
                uf = np.rint(fxd * x / zz + cxd)
                vf = np.rint(fyd * y / zz + cyd)
                # NaN fails both tests (no int conversion of NaN or of a huge value)
                if 0.0 <= uf < W and 0.0 <= vf < H:
                    u, v = int(uf), int(vf)
                    k = v * W + u
                    if zz < out[k]:
                        out[k] = zz
                continue
            xa, ya, za = _xform(T, has_T, (us - 0.5 - cxs) / fxs * z, (vs - 0.5 - cys) / fys * z, z)
            xb, yb, zb = _xform(T, has_T, (us + 0.5 - cxs) / fxs * z, (vs + 0.5 - cys) / fys * z, z)
            xc, yc, zc = _xform(T, has_T, (us + 0.0 - cxs) / fxs * z, (vs + 0.0 - cys) / fys * z, z)
            if not (za > 0 and zb > 0 and zc > 0):
                continue
            ua, ub = fxd * xa / za + cxd, fxd * xb / zb + cxd
            va, vb = fyd * ya / za + cyd, fyd * yb / zb + cyd
            u0 = np.ceil(min(ua, ub) - slack)
            u1 = np.ceil(max(ua, ub) + slack) - 1
            v0 = np.ceil(min(va, vb) - slack)
            v1 = np.ceil(max(va, vb) + slack) - 1
            if u1 < u0:
                u0 = u1 = np.rint(0.5 * (ua + ub))
            if v1 < v0:
                v0 = v1 = np.rint(0.5 * (va + vb))
            # clip to the image before the int conversion (a far off-screen corner must not overflow)
            lo_v, hi_v = max(v0, 0.0), min(v1, H - 1.0)
            lo_u, hi_u = max(u0, 0.0), min(u1, W - 1.0)
            # written so that a NaN corner (a NaN in T, inf / inf) skips the pixel: max / min may pass NaN on
            if not (lo_v <= hi_v and lo_u <= hi_u):
                continue
            for v in range(int(lo_v), int(hi_v) + 1):
                for u in range(int(lo_u), int(hi_u) + 1):
                    k = v * W + u
                    if zc < out[k]:
                        out[k] = zc
    return out
