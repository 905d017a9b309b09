"""Monte Carlo noise removal for passive (scene-lit) images: demodulation by albedo, edge-aware filtering.

Why: a real camera's image noise is photon shot noise and read noise (a few DN); a path-traced image at the
few samples per pixel a study can afford carries far more Monte Carlo noise from light sampling (measured on
the study's wood board at 3 m, 640 x 480, 8 spp, direct light: 37 % of the mean per pixel, against 5 % of
texture contrast; ``render_noise_check`` in docs/probes.md). That noise differs between the two views of a stereo
pair and would dominate any passive matcher; it is not a property of the device.

How (the standard "demodulate, filter, remodulate" scheme of real-time denoisers, e.g. SVGF, Schied et al.
2017, and the edge-avoiding a-trous wavelet filter of Dammertz et al. 2010):

1. the renderer returns, with the radiance ``L``, the albedo ``A`` of the first hit (averaged over the
   pixel's samples, so texture detail stays sharp and anti-aliased), its shading normal and depth;
2. shading ``S = L / A`` holds the lighting only (smooth on a surface, apart from cast shadows);
3. ``S`` is filtered by an a-trous wavelet (3 x 3 B-spline taps, dilation 1, 2, 4, ...) whose weights keep
   only neighbours on the same surface: same shape, normals within a few degrees, and the neighbour's point
   within a small distance of the centre pixel's tangent plane (so tilted planes are filtered along
   themselves, and a 10 mm pocket floor is kept apart from the top face around it);
4. ``L' = A S'``.

What it changes: Monte Carlo variance on every surface (reduced by roughly the number of pixels the filter
averages), and what the shading holds besides smooth light: cast-shadow edges on one surface and the
specular highlights of a plastic surface itself (its albedo is the diffuse part) are blurred over the
filter's support (``2 (2^iterations - 1)`` pixels at most). Geometric edges and albedo texture are kept.
Pixels without a usable albedo keep their raw value: the sky, mixed pixels at depth edges, and conductors
(the renderer leaves them out: Mitsuba's albedo of a rough conductor depends on the view).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import _parallel as par
from .._arrays import empty_at as _empty_at

__all__ = ["atrous_shading_filter", "atrous_linear_filter", "atrous_linear_weights", "denoise_demodulated"]

_B3 = np.array([0.25, 0.5, 0.25], np.float32)


def atrous_shading_filter(shading, points_cam, normals, shape_id, iterations: int = 4,
                          plane_tol: float = 0.003, normal_power: float = 64.0):
    """Edge-aware a-trous filter of a shading image.

    Parameters
    ----------
    shading : (H, W) float32, NaN where no surface
    points_cam : (H, W, 3) float32 camera-frame points of the first hits (metres)
    normals : (H, W, 3) float32 unit normals (any frame consistent with ``points_cam``)
    shape_id : (H, W) int, the first hit's shape (neighbours on another shape get no weight)
    iterations : int, dilations 1, 2, 4, ... ``2 ** (iterations - 1)``
    plane_tol : float, distance to the centre's tangent plane, as a fraction of its range, at which a
        neighbour's weight falls to 1/e (0.003: 3 mm at 1 m)
    normal_power : float, weight ``max(0, n . n') ** normal_power`` (64: 1/e at about 10 degrees)

    Returns
    -------
    (H, W) float32 filtered shading (NaN kept).

    The a-trous steps run in compiled kernels (numba) with numpy's own ``exp`` on their weights' exponents,
    equal bit for bit to the numpy reference they replaced (``tests/oracles/denoise_numpy.py``, checked in
    ``tests/test_sgm_kernels.py``). ``plane_tol`` is taken in float32.
    """
    S, valid, sid, nx, ny, nz, px, py, pz, plane_c, inv_tol, power = _prepare(
        shading, points_cam, normals, shape_id, plane_tol, normal_power)
    cur = np.where(valid, S, 0.0).astype(np.float32)
    H, W = S.shape
    # the arrays the kernels store to start at other offsets within a 4 KiB page than the ones they load
    # (numpy's large arrays all start 16 bytes into a page; a load 4 KiB from a recent store stalls)
    a0 = nx.ctypes.data
    E = _empty_at((8, H, W), np.float32, a0 + 2048)
    acc, wsum = _empty_at((H, W), np.float32, a0 + 1024), _empty_at((H, W), np.float32, a0 + 3072)
    row = _empty_at(W, np.float32, a0 + 1536)
    validf = valid.astype(np.float32)
    sid = np.ascontiguousarray(sid)
    bands = _bands(H)
    rows = [row] + [_empty_at(W, np.float32, a0 + 1536 + 256 * k) for k in range(1, len(bands))]
    outs = [_empty_at((H, W), np.float32, a0 + 512 + 2048 * k) for k in range(2)]
    for it in range(int(iterations)):
        step = 2 ** it
        out = outs[it % 2]

        def band(k, y0, y1, cur=cur, out=out, step=step):
            # rows y0..y1 of this step: their exponents, exp and weighted sums read the previous step's image
            # only, so bands are independent and the result is the serial one bit for bit
            _atrous_exponents(E, step, nx, ny, nz, px, py, pz, plane_c, inv_tol, y0, y1)
            np.exp(E[:, y0:y1], out=E[:, y0:y1])   # numpy's exp, as the reference (its SIMD exp is not libm's)
            _atrous_accumulate(E, step, cur, validf, sid, nx, ny, nz, power, _B3, acc, wsum, rows[k], out, y0, y1)
        par.run_indexed(band, bands)
        cur = out
    return np.where(valid, cur, S).astype(np.float32)


def _bands(H: int) -> list:
    """Row bands for the a-trous steps: one per thread of OpenCV's setting (study workers: 1)."""
    return par.row_bands(H)


def _prepare(shading, points_cam, normals, shape_id, plane_tol, normal_power):
    """Validity, per-pixel normal / point components, tangent-plane constants: one kernel pass
    (:func:`_prepare_kernel`, float32 operations; ``plane_tol`` in float32)."""
    S = np.asarray(shading, np.float32)
    P = np.asarray(points_cam, np.float32)
    N = np.asarray(normals, np.float32)
    sid = np.asarray(shape_id)
    valid, nx, ny, nz, px, py, pz, plane_c, inv_tol = _prepare_kernel(
        np.ascontiguousarray(S), np.ascontiguousarray(P), np.ascontiguousarray(N), np.float32(plane_tol))
    sid = np.where(valid, sid, -1)
    power = normal_power_exponent(normal_power)
    return S, valid, sid, nx, ny, nz, px, py, pz, plane_c, inv_tol, power


def normal_power_exponent(normal_power) -> int:
    """``k`` with ``2 ** k == normal_power`` (the filters' normal weight is taken by ``k`` squarings);
    ValueError unless ``normal_power`` is a power of two >= 1."""
    if not normal_power >= 1:
        raise ValueError(f"normal_power must be a power of two >= 1, got {normal_power}")
    power = int(round(np.log2(normal_power)))
    if 2 ** power != normal_power:
        raise ValueError(f"normal_power must be a power of two >= 1, got {normal_power}")
    return power


@njit(cache=True, nogil=True)
def _prepare_kernel(S, P, N, tol):
    H, W = S.shape
    valid = np.empty((H, W), np.bool_)
    out = np.empty((8, H, W), np.float32)
    nx, ny, nz, px, py, pz, plane_c, inv_tol = out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7]
    zero = np.float32(0.0)
    for y in range(H):
        for x in range(W):
            ok = (np.isfinite(S[y, x]) and np.isfinite(P[y, x, 0]) and np.isfinite(P[y, x, 1])
                  and np.isfinite(P[y, x, 2]) and np.isfinite(N[y, x, 0]) and np.isfinite(N[y, x, 1])
                  and np.isfinite(N[y, x, 2]))
            valid[y, x] = ok
            a, b, c = (N[y, x, 0], N[y, x, 1], N[y, x, 2]) if ok else (zero, zero, zero)
            u, v, w = (P[y, x, 0], P[y, x, 1], P[y, x, 2]) if ok else (zero, zero, zero)
            nx[y, x], ny[y, x], nz[y, x] = a, b, c
            px[y, x], py[y, x], pz[y, x] = u, v, w
            plane_c[y, x] = np.float32(np.float32(np.float32(a * u) + np.float32(b * v)) + np.float32(c * w))
            r = np.float32(np.sqrt(np.float32(np.float32(np.float32(u * u) + np.float32(v * v)) + np.float32(w * w))))
            r = r if r >= np.float32(1e-6) or r != r else np.float32(1e-6)         # np.maximum(r, 1e-6)
            inv_tol[y, x] = np.float32(np.float32(1.0) / np.float32(tol * r)) if ok else zero
    return valid, nx, ny, nz, px, py, pz, plane_c, inv_tol


@njit(cache=True, nogil=True)
def _atrous_exponents(E, step, nx, ny, nz, px, py, pz, plane_c, inv_tol, y_lo, y_hi):
    """E[n, y, x] = -(dist^2) of pixel (y, x) and its n-th neighbour (the 8 off-centre taps, row-major),
    float32 in the reference's order of operations; 0 where the neighbour is outside the image. Rows
    ``y_lo .. y_hi - 1`` only."""
    H, W = nx.shape
    n = 0
    for dy in (-step, 0, step):
        for dx in (-step, 0, step):
            if dy == 0 and dx == 0:
                continue
            e = E[n]
            for y in range(y_lo, y_hi):
                yq = y + dy
                if yq < 0 or yq >= H:
                    for x in range(W):
                        e[y, x] = np.float32(0.0)
                    continue
                x0 = max(0, -dx)
                x1 = W - max(0, dx)
                for x in range(0, x0):
                    e[y, x] = np.float32(0.0)
                for x in range(x1, W):
                    e[y, x] = np.float32(0.0)
                ey = e[y, x0:x1]
                c_nx, c_ny, c_nz = nx[y, x0:x1], ny[y, x0:x1], nz[y, x0:x1]
                c_pc, c_it = plane_c[y, x0:x1], inv_tol[y, x0:x1]
                q_px, q_py, q_pz = px[yq, x0 + dx:x1 + dx], py[yq, x0 + dx:x1 + dx], pz[yq, x0 + dx:x1 + dx]
                for i in range(x1 - x0):
                    dist = np.float32(np.float32(np.float32(np.float32(np.float32(c_nx[i] * q_px[i])
                                                                       + np.float32(c_ny[i] * q_py[i]))
                                                            + np.float32(c_nz[i] * q_pz[i]))
                                                 - c_pc[i]) * c_it[i])
                    ey[i] = -np.float32(dist * dist)
            n += 1


@njit(cache=True, nogil=True)
def _atrous_accumulate(E, step, cur, validf, sid, nx, ny, nz, power, b3, acc, wsum, row, out, y_lo, y_hi):
    """One a-trous step given exp(E): the reference's weighted sums, tap by tap in its order, into ``out``
    (scratch ``acc``, ``wsum`` (H, W), ``row`` (W,)); rows ``y_lo .. y_hi - 1`` only."""
    H, W = cur.shape
    for y in range(y_lo, y_hi):
        for x in range(W):
            acc[y, x] = 0.0
            wsum[y, x] = 0.0
    n = 0
    for iy in range(3):
        dy = (iy - 1) * step
        for ix in range(3):
            dx = (ix - 1) * step
            k = np.float32(b3[iy] * b3[ix])
            if dy == 0 and dx == 0:
                for y in range(y_lo, y_hi):
                    for x in range(W):
                        acc[y, x] += np.float32(k * cur[y, x])
                        wsum[y, x] += np.float32(k * validf[y, x])
                continue
            e = E[n]
            y0, y1 = max(y_lo, -dy), min(y_hi, H - max(0, dy))
            x0, x1 = max(0, -dx), W - max(0, dx)
            for y in range(y0, y1):
                yq = y + dy
                # row by row in short loops over few arrays (so that they vectorise); the same float32
                # operations per pixel as the reference
                c_nx, c_ny, c_nz = nx[y, x0:x1], ny[y, x0:x1], nz[y, x0:x1]
                q_nx, q_ny, q_nz = nx[yq, x0 + dx:x1 + dx], ny[yq, x0 + dx:x1 + dx], nz[yq, x0 + dx:x1 + dx]
                r = row[x0:x1]
                for i in range(x1 - x0):
                    dot = np.float32(np.float32(np.float32(c_nx[i] * q_nx[i]) + np.float32(c_ny[i] * q_ny[i]))
                                     + np.float32(c_nz[i] * q_nz[i]))
                    r[i] = dot if dot >= np.float32(0.0) or dot != dot else np.float32(0.0)   # np.maximum(dot, 0)
                for _ in range(power):
                    for i in range(x1 - x0):
                        r[i] = np.float32(r[i] * r[i])
                ey = e[y, x0:x1]
                c_sid, q_sid = sid[y, x0:x1], sid[yq, x0 + dx:x1 + dx]
                for i in range(x1 - x0):
                    w = np.float32(np.float32(ey[i] * r[i]) * k)
                    r[i] = np.float32(0.0) if c_sid[i] != q_sid[i] else w
                a, q_cur = acc[y, x0:x1], cur[yq, x0 + dx:x1 + dx]
                for i in range(x1 - x0):
                    a[i] += np.float32(r[i] * q_cur[i])
                ws = wsum[y, x0:x1]
                for i in range(x1 - x0):
                    ws[i] += r[i]
            n += 1
    for y in range(y_lo, y_hi):
        for x in range(W):
            ws = wsum[y, x]
            out[y, x] = np.float32(acc[y, x] / max(ws, np.float32(1e-12))) if ws > 0 else cur[y, x]


def denoise_demodulated(radiance, albedo, points_cam, normals, shape_id, iterations: int = 4,
                        min_albedo: float = 0.02, **kw):
    """``albedo * filtered(radiance / albedo)`` where the albedo is at least ``min_albedo``; raw elsewhere.

    ``radiance`` and ``albedo`` are (H, W) or (H, W, C) float arrays. The shading is filtered once, on the
    channel means (the scene's lights are grey: shading has no colour), and remodulated per channel. The
    other arguments as in :func:`atrous_shading_filter`.
    """
    L = np.asarray(radiance, np.float32)
    A = np.asarray(albedo, np.float32)
    if L.shape != A.shape:
        raise ValueError(f"radiance {L.shape} and albedo {A.shape} differ in shape")
    Lm = L.mean(axis=-1) if L.ndim == 3 else L
    Am = A.mean(axis=-1) if A.ndim == 3 else A
    ok = Am >= min_albedo
    S = np.where(ok, Lm / np.maximum(Am, min_albedo), np.nan).astype(np.float32)
    Sf = atrous_shading_filter(S, points_cam, normals, np.where(ok, shape_id, -1), iterations, **kw)
    if L.ndim == 3:
        return np.where(ok[..., None], A * Sf[..., None], L).astype(np.float32)
    return np.where(ok, A * Sf, L).astype(np.float32)


def denoise_aov_image(img, rays_cam, inv_cos, near_clip_m: float, R_world_cam, shape_excluded=None,
                      centre_shape_index=None, iterations: int = 4, min_albedo: float = 0.02, **kw):
    """:func:`denoise_demodulated` on one renderer output with its features, the input preparation compiled.

    ``img`` is (H, W, 11) float32: radiance RGB, albedo RGB, aov depth (ray distance less
    ``near_clip_m / cos``), world shading normal, averaged shape index. The first hit's camera-frame point
    is ``rays_cam * (depth + near_clip_m * inv_cos)``, its normal ``n_world @ R_world_cam``. A pixel is
    filtered ("pure") where it hit something, its averaged normal is at least 0.99 long, its averaged
    shape index is within 1e-3 of an integer ``i`` (equal to ``centre_shape_index`` where given) and
    ``shape_excluded[i]`` is False (conductors), and its albedo mean is at least ``min_albedo``; every
    other pixel keeps its radiance. Returns (H, W, 3) float32.

    Same result, bit for bit, as the numpy reference it replaced (``tests/oracles/denoise_numpy.py``, checked
    in ``tests/test_denoise.py``), in half its time (0.05 s instead of 0.10 s per 640 x 480 view, filter
    included; ``benchmarks/bench_stereo.py --denoise``). The camera-frame normal is ``R^T n_world`` summed
    term by term in a fixed order (``n_world @ R`` through BLAS differs in the last float32 bit for a general
    rotation).
    """
    x = np.ascontiguousarray(img, np.float32)
    if x.ndim != 3 or x.shape[2] < 11:
        raise ValueError(f"img must be (H, W, 11) radiance + albedo + depth + normal + shape index, got {x.shape}")
    H, W = x.shape[:2]
    rays = np.ascontiguousarray(rays_cam, np.float32)
    ic = np.ascontiguousarray(inv_cos, np.float32)
    if rays.shape != (H, W, 3) or ic.shape != (H, W):
        raise ValueError(f"rays_cam {rays.shape} / inv_cos {ic.shape} do not match the image {(H, W)}")
    R = np.ascontiguousarray(R_world_cam, np.float32)[:3, :3]
    excl = (np.zeros(1, np.bool_) if shape_excluded is None
            else np.ascontiguousarray(shape_excluded, np.bool_).reshape(-1))
    if excl.size == 0:
        excl = np.zeros(1, np.bool_)
    has_centre = centre_shape_index is not None
    centre = (np.ascontiguousarray(centre_shape_index, np.float32) if has_centre
              else np.zeros((1, 1), np.float32))
    if has_centre and centre.shape != (H, W):
        raise ValueError(f"centre_shape_index {centre.shape} does not match the image {(H, W)}")
    S, P, N, sid, ok = _demodulate_aov_kernel(x, rays, ic, np.float32(near_clip_m), R, excl,
                                              shape_excluded is not None, centre, has_centre,
                                              np.float32(min_albedo))
    Sf = atrous_shading_filter(S, P, N, sid, iterations, **kw)
    return _remodulate_kernel(x, Sf, ok)


@njit(cache=True, nogil=True)
def _demodulate_aov_kernel(x, rays, ic, near, R, excl, use_excl, centre, has_centre, min_albedo):
    H, W = x.shape[0], x.shape[1]
    S = np.empty((H, W), np.float32)
    P = np.empty((H, W, 3), np.float32)
    N = np.empty((H, W, 3), np.float32)
    sid = np.empty((H, W), np.int64)
    ok = np.empty((H, W), np.bool_)
    nan = np.float32(np.nan)
    three = np.float32(3.0)
    n_excl = excl.shape[0]
    for y in range(H):
        for u in range(W):
            d = x[y, u, 6]
            rng = np.float32(d + np.float32(near * ic[y, u]))
            for k in range(3):
                P[y, u, k] = np.float32(rays[y, u, k] * rng)
            w0, w1, w2 = x[y, u, 7], x[y, u, 8], x[y, u, 9]
            c0 = np.float32(np.float32(np.float32(w0 * R[0, 0]) + np.float32(w1 * R[1, 0])) + np.float32(w2 * R[2, 0]))
            c1 = np.float32(np.float32(np.float32(w0 * R[0, 1]) + np.float32(w1 * R[1, 1])) + np.float32(w2 * R[2, 1]))
            c2 = np.float32(np.float32(np.float32(w0 * R[0, 2]) + np.float32(w1 * R[1, 2])) + np.float32(w2 * R[2, 2]))
            norm = np.float32(np.sqrt(np.float32(np.float32(np.float32(c0 * c0) + np.float32(c1 * c1))
                                                 + np.float32(c2 * c2))))
            si = x[y, u, 10]
            r_si = np.float32(np.rint(si))
            pure = ((d > np.float32(0.0)) and (norm > np.float32(0.99))
                    and (abs(np.float32(si - r_si)) < np.float32(1e-3)))
            if pure and use_excl:
                # clipped to the table in float first (an index beyond int64 has no defined conversion)
                fi = 0.0 if r_si < 0.0 else (float(n_excl - 1) if r_si > float(n_excl - 1) else float(r_si))
                pure = not excl[int(fi)]
            if pure and has_centre:
                pure = r_si == np.float32(np.rint(centre[y, u]))
            if pure:
                am = np.float32(np.float32(np.float32(x[y, u, 3] + x[y, u, 4]) + x[y, u, 5]) / three)
            else:
                am = np.float32(0.0)
            good = pure and am >= min_albedo
            ok[y, u] = good
            if good:
                lm = np.float32(np.float32(np.float32(x[y, u, 0] + x[y, u, 1]) + x[y, u, 2]) / three)
                S[y, u] = np.float32(lm / (am if am > min_albedo else min_albedo))
                sid[y, u] = np.int64(r_si)               # a whole float32 (Mitsuba: small indices >= 0)
                m = norm if norm > np.float32(1e-12) else np.float32(1e-12)
                N[y, u, 0] = np.float32(c0 / m)
                N[y, u, 1] = np.float32(c1 / m)
                N[y, u, 2] = np.float32(c2 / m)
            else:
                S[y, u] = nan
                sid[y, u] = -1
                for k in range(3):
                    N[y, u, k] = nan
    return S, P, N, sid, ok


@njit(cache=True, nogil=True)
def _remodulate_kernel(x, Sf, ok):
    H, W = x.shape[0], x.shape[1]
    out = np.empty((H, W, 3), np.float32)
    for y in range(H):
        for u in range(W):
            if ok[y, u]:
                s = Sf[y, u]
                for k in range(3):
                    out[y, u, k] = np.float32(x[y, u, 3 + k] * s)
            else:
                for k in range(3):
                    out[y, u, k] = x[y, u, k]
    return out


def atrous_linear_weights(points_cam, normals, valid, iterations: int = 5, plane_tol: float = 0.003,
                          normal_power: float = 64.0, shape_id=None):
    """The geometric weights of :func:`atrous_linear_filter`, computed once for any number of filterings
    over the same geometry (pass them as ``weights=``). ``valid`` as there; a pixel whose point or normal is
    not finite is invalid. Returns ``(valid, taps, wsum)``: (H, W) bool, (iterations, 9, H, W) and
    (iterations, H, W) float32 (0 for taps that do not count)."""
    V = np.ascontiguousarray(valid, np.bool_)
    if V.ndim != 2:
        raise ValueError(f"valid must be (H, W), got {V.shape}")
    H, W = V.shape
    P = np.ascontiguousarray(points_cam, np.float32)
    N = np.ascontiguousarray(normals, np.float32)
    if P.shape != (H, W, 3) or N.shape != (H, W, 3):
        raise ValueError(f"points_cam {P.shape} / normals {N.shape} must be {(H, W, 3)}")
    if not plane_tol > 0:
        raise ValueError(f"plane_tol must be positive, got {plane_tol}")
    power = normal_power_exponent(normal_power)
    if int(iterations) < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    V = V & np.all(np.isfinite(P), axis=-1) & np.all(np.isfinite(N), axis=-1)
    nrm = np.where(V[..., None], N, 0.0).astype(np.float32)
    pts = np.where(V[..., None], P, 0.0).astype(np.float32)
    inv_tol = np.where(V, 1.0 / (plane_tol * np.maximum(np.linalg.norm(pts, axis=-1), 1e-6)), 0.0).astype(np.float32)
    sid = (np.zeros((H, W), np.int64) if shape_id is None
           else np.ascontiguousarray(np.broadcast_to(np.asarray(shape_id), (H, W)), np.int64))
    n_it = int(iterations)
    taps = np.zeros((n_it, 9, H, W), np.float32)
    wsum = np.zeros((n_it, H, W), np.float32)
    bands = _bands(H)
    for it in range(n_it):
        def band(k, y0, y1, it=it):
            _atrous_weights_step(V, sid, pts, nrm, inv_tol, power, 2 ** it, taps[it], wsum[it], y0, y1)
        par.run_indexed(band, bands)
    return V, taps, wsum


def atrous_linear_filter(channels, points_cam=None, normals=None, valid=None, iterations: int = 5,
                         plane_tol: float = 0.003, normal_power: float = 64.0, shape_id=None, weights=None):
    """Edge-aware a-trous filter of several ``(H, W)`` channels with one set of geometric weights.

    The weights are those of :func:`atrous_shading_filter` (3 x 3 B-spline taps at dilations 1, 2, 4, ...;
    a neighbour counts by ``exp(-(dist / (plane_tol * range))^2) * max(0, n . n')^normal_power``, ``dist``
    its distance to the centre pixel's tangent plane), but they depend on the geometry only, never on the
    channels' values: the filter is linear, so sums of channels stay sums of the filtered channels (the
    time-of-flight gates and their amplitude). ``valid`` (H, W) bool marks the pixels whose point and normal
    are usable; the others neither contribute nor change, and so does a pixel where any channel or its point
    or normal is not finite (in every channel, so the relations between channels hold). ``normals`` must be
    unit vectors (they are not normalised here). ``shape_id`` (H, W) int, optional: neighbours on
    another shape get no weight. ``weights``: the result of :func:`atrous_linear_weights` for this geometry
    (then the geometry arguments are not read, and every channel must be finite on its valid pixels).
    Returns a list of (H, W) float32.

    Compiled (numba); the rows of each step run in bands on OpenCV's thread budget (same result as one band).
    """
    C = [np.ascontiguousarray(c, np.float32) for c in channels]
    if weights is None:
        V = np.ascontiguousarray(valid, np.bool_)
        for c in C:
            if c.shape != V.shape:
                raise ValueError(f"channel of shape {c.shape} does not match valid {V.shape}")
            V = V & np.isfinite(c)
        weights = atrous_linear_weights(points_cam, normals, V, iterations, plane_tol, normal_power, shape_id)
    V, taps, wsum = weights
    H, W = V.shape
    for c in C:
        if c.shape != (H, W):
            raise ValueError(f"channel of shape {c.shape} does not match the weights' {(H, W)}")
        if not np.all(np.isfinite(c[V])):
            raise ValueError("a channel is not finite on a valid pixel of the precomputed weights")
    if not C:
        return []
    cur = np.stack([np.where(V, c, 0.0) for c in C], axis=-1).astype(np.float32)      # (H, W, C)
    nxt = np.empty_like(cur)
    bands = _bands(H)
    for it in range(taps.shape[0]):
        def band(k, y0, y1, cur=cur, nxt=nxt, it=it):
            _atrous_apply_step(cur, nxt, V, taps[it], wsum[it], 2 ** it, y0, y1)
        par.run_indexed(band, bands)
        cur, nxt = nxt, cur
    return [np.where(V, cur[..., i], C[i]).astype(np.float32) for i in range(len(C))]


@njit(cache=True, nogil=True)
def _atrous_weights_step(V, sid, P, N, inv_tol, power, step, taps, wsum, y_lo, y_hi):
    """Tap weights (row-major 3 x 3, 0 where a tap does not count) and their sum for one dilation, rows
    ``y_lo .. y_hi - 1``; the normal term is ``dot ** (2 ** power)`` by ``power`` squarings."""
    H, W = V.shape
    b3 = (0.25, 0.5, 0.25)
    for y in range(y_lo, y_hi):
        for x in range(W):
            for t in range(9):
                taps[t, y, x] = np.float32(0.0)
            wsum[y, x] = np.float32(0.0)
            if not V[y, x]:
                continue
            n0, n1, n2 = N[y, x, 0], N[y, x, 1], N[y, x, 2]
            pc = n0 * P[y, x, 0] + n1 * P[y, x, 1] + n2 * P[y, x, 2]
            it = inv_tol[y, x]
            ws = np.float32(0.0)
            for iy in range(3):
                yq = y + (iy - 1) * step
                if yq < 0 or yq >= H:
                    continue
                for ix in range(3):
                    xq = x + (ix - 1) * step
                    if xq < 0 or xq >= W or not V[yq, xq] or sid[yq, xq] != sid[y, x]:
                        continue
                    k = np.float32(b3[iy] * b3[ix])
                    if iy == 1 and ix == 1:
                        w = k
                    else:
                        dot = n0 * N[yq, xq, 0] + n1 * N[yq, xq, 1] + n2 * N[yq, xq, 2]
                        if dot <= np.float32(0.0):
                            continue
                        dist = (n0 * P[yq, xq, 0] + n1 * P[yq, xq, 1] + n2 * P[yq, xq, 2] - pc) * it
                        for _ in range(power):
                            dot = dot * dot
                        w = k * np.float32(math.exp(-dist * dist)) * dot
                    ws += w
                    taps[iy * 3 + ix, y, x] = w
            wsum[y, x] = ws


@njit(cache=True, nogil=True)
def _atrous_apply_step(cur, out, V, taps, wsum, step, y_lo, y_hi):
    """One dilation with precomputed weights (:func:`_atrous_weights_step`), rows ``y_lo .. y_hi - 1``."""
    H, W, nc = cur.shape
    acc = np.empty(nc, np.float32)
    for y in range(y_lo, y_hi):
        for x in range(W):
            if not V[y, x]:
                for c in range(nc):
                    out[y, x, c] = cur[y, x, c]
                continue
            for c in range(nc):
                acc[c] = 0.0
            for iy in range(3):
                yq = y + (iy - 1) * step
                if yq < 0 or yq >= H:
                    continue
                for ix in range(3):
                    xq = x + (ix - 1) * step
                    w = taps[iy * 3 + ix, y, x]
                    if xq < 0 or xq >= W or w == np.float32(0.0):
                        continue
                    for c in range(nc):
                        acc[c] += w * cur[yq, xq, c]
            ws = wsum[y, x]
            for c in range(nc):
                out[y, x, c] = acc[c] / ws
