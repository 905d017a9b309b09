"""Numpy oracles of the compiled Monte Carlo denoiser (:mod:`simsensors.render.denoise`).

The readable array versions the numba kernels replaced; the kernels must equal them bit for bit
(``tests/test_sgm_kernels.py``, ``tests/test_denoise.py``; timings: ``benchmarks/bench_stereo.py --denoise``).
The filter's scheme: demodulate by the albedo, an edge-avoiding a-trous wavelet on the shading (Dammertz
et al. 2010, "Edge-Avoiding A-Trous Wavelet Transform for fast Global Illumination Filtering", HPG),
remodulate.
"""
from __future__ import annotations

import numpy as np

from simsensors.render.denoise import _B3, denoise_demodulated, normal_power_exponent

__all__ = ["atrous_shading_filter", "denoise_aov_image"]


def _prepare(shading, points_cam, normals, shape_id, plane_tol, normal_power):
    """Validity, per-pixel normal / point components, tangent-plane constants (``denoise._prepare_kernel``)."""
    S = np.asarray(shading, np.float32)
    P = np.asarray(points_cam, np.float32)
    N = np.asarray(normals, np.float32)
    sid = np.asarray(shape_id)
    valid = np.isfinite(S) & np.all(np.isfinite(P), axis=-1) & np.all(np.isfinite(N), axis=-1)
    sid = np.where(valid, sid, -1)
    nx, ny, nz = (np.where(valid, N[..., k], 0.0).astype(np.float32) for k in range(3))
    px, py, pz = (np.where(valid, P[..., k], 0.0).astype(np.float32) for k in range(3))
    plane_c = nx * px + ny * py + nz * pz                         # n . p of each pixel's tangent plane
    inv_tol = np.where(valid, 1.0 / (plane_tol * np.maximum(np.sqrt(px * px + py * py + pz * pz), 1e-6)),
                       0.0).astype(np.float32)
    power = normal_power_exponent(normal_power)
    return S, valid, sid, nx, ny, nz, px, py, pz, plane_c, inv_tol, power


def atrous_shading_filter(shading, points_cam, normals, shape_id, iterations: int = 4,
                          plane_tol: float = 0.003, normal_power: float = 64.0):
    """``denoise.atrous_shading_filter``: the edge-aware a-trous filter of a shading image."""
    S, valid, sid, nx, ny, nz, px, py, pz, plane_c, inv_tol, power = _prepare(
        shading, points_cam, normals, shape_id, plane_tol, normal_power)
    H, W = S.shape
    cur = np.where(valid, S, 0.0).astype(np.float32)
    for it in range(int(iterations)):
        step = 2 ** it
        acc = np.zeros((H, W), np.float32)
        wsum = np.zeros((H, W), np.float32)
        for dy, ky in zip((-step, 0, step), _B3):
            for dx, kx in zip((-step, 0, step), _B3):
                k = np.float32(ky * kx)
                if dy == 0 and dx == 0:
                    acc += k * cur
                    wsum += k * valid
                    continue
                # c: centre pixels [y, x]; q: their neighbours [y + dy, x + dx]
                c = (slice(max(0, -dy), H - max(0, dy)), slice(max(0, -dx), W - max(0, dx)))
                q = (slice(max(0, dy), H - max(0, -dy)), slice(max(0, dx), W - max(0, -dx)))
                n0x, n0y, n0z = nx[c], ny[c], nz[c]
                dot = np.maximum(n0x * nx[q] + n0y * ny[q] + n0z * nz[q], 0.0)
                for _ in range(power):
                    dot *= dot
                dist = (n0x * px[q] + n0y * py[q] + n0z * pz[q] - plane_c[c]) * inv_tol[c]
                w = np.exp(-(dist * dist)) * dot * k
                w[sid[c] != sid[q]] = 0.0
                acc[c] += w * cur[q]
                wsum[c] += w
        cur = np.where(wsum > 0, acc / np.maximum(wsum, 1e-12), cur).astype(np.float32)
    return np.where(valid, cur, S).astype(np.float32)


def denoise_aov_image(img, rays_cam, inv_cos, near_clip_m: float, R_world_cam, shape_excluded=None,
                      centre_shape_index=None, iterations: int = 4, min_albedo: float = 0.02, **kw):
    """``denoise.denoise_aov_image``: demodulate one renderer output by its albedo, filter, remodulate."""
    img = np.asarray(img, np.float32)
    L, A = img[..., 0:3], img[..., 3:6]
    depth = img[..., 6]
    n_world = img[..., 7:10]
    sidx = img[..., 10]
    hit = depth > 0
    rng_m = depth + np.float32(near_clip_m) * np.asarray(inv_cos, np.float32)
    P = np.asarray(rays_cam, np.float32) * rng_m[..., None]
    R = np.asarray(R_world_cam, np.float32)[:3, :3]
    # n_cam = R^T n_world, summed in this order (``n_world @ R`` goes through BLAS, whose order differs in
    # the last float32 bit for a general rotation)
    n = np.stack([(n_world[..., 0] * R[0, j] + n_world[..., 1] * R[1, j]) + n_world[..., 2] * R[2, j]
                  for j in range(3)], axis=-1)
    norm = np.linalg.norm(n, axis=-1)
    pure = hit & (norm > 0.99) & (np.abs(sidx - np.round(sidx)) < 1e-3)
    if shape_excluded is not None:
        excl = np.asarray(shape_excluded, bool).reshape(-1)
        with np.errstate(invalid="ignore"):            # NaN casts to INT64_MIN, clipped to 0
            sid_i = np.clip(np.round(sidx).astype(np.int64), 0, len(excl) - 1)
        pure &= ~excl[sid_i]
    if centre_shape_index is not None:
        pure &= np.round(sidx) == np.round(np.asarray(centre_shape_index))
    n = n / np.maximum(norm, 1e-12)[..., None]
    n[~pure] = np.nan
    sid = np.where(pure, np.round(sidx), -1).astype(np.int64)
    return denoise_demodulated(L, np.where(pure[..., None], A, 0.0), P, n, sid, iterations, min_albedo, **kw)
