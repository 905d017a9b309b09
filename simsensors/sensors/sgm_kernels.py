"""Compiled (numba) kernels of the census / SGM stereo matching core (:mod:`simsensors.sensors.stereo_core`),
on pixel-major ``(H, W, D)`` volumes: a pixel's disparities are contiguous, so every path step (horizontal
and vertical alike) is one vectorised loop over ``D`` and no volume is ever transposed.

* :func:`census_bits`: census transform (neighbour darker than a reference: the centre pixel, or a mean
  image), edges replicated.
* :func:`census_cost_volume_hwd`: Hamming cost of two census images per disparity, with the worst cost where
  the candidate lies outside the right image, optionally mapped to DepthAI's cost ``min((CTC * 16) >> 5, 127)``.
* :func:`box_sum_hwd`: the block sum of the cost over (y, x), as OpenCV's per-plane ``boxFilter``.
* :func:`sgm_aggregate_hwd`: 4-path semi-global aggregation (left, right, up, down) with per-pixel,
  per-direction penalties ``P1, P2`` ``(4, H, W)`` int16 (direction 0: the step from ``x - 1`` to ``x``,
  1: from ``x + 1``, 2: from ``y - 1``, 3: from ``y + 1``): :func:`constant_penalties` for the constant case
  (the shared matcher), :func:`adaptive_penalties` for the intensity-adaptive one (the OAK-D-Lite's DepthAI
  engine: tables indexed by ``|I(p) - I(p - r)|``). Every int16 operation (``m + P2``, ``prev + P1``,
  ``t - m``, ``+ C``, the path sums) wraps in int16 as numpy's int16 arithmetic does.
* :func:`wta_hwd`: winner-take-all with the uniqueness (second-peak) test and parabola sub-pixel, left
  reference and right reference (``S_R(y, x, k) = S(y, x + d, k)``) from the same volume.

Each kernel equals, bit for bit, the readable numpy reference it replaced; those references live with the
tests as oracles (``tests/oracles/stereo_numpy.py``, checked in ``tests/test_sgm_kernels.py``; timings side by
side: ``benchmarks/bench_sgm_kernels.py``). On the OAK-D-Lite's 640 x 480 x 96 the pixel-major pipeline took
0.13 s where plane-major ``(D, H, W)`` kernels took 0.29 s (2 cores); those are gone.

The kernels are serial; the callers run them on bands of rows in threads (:mod:`simsensors._parallel`:
OpenCV's thread setting, 1 in study workers). They are cached on disk (``cache=True``: ``__pycache__`` next
to this file, or ``NUMBA_CACHE_DIR``), so worker processes load the compiled code instead of compiling it
again (measured on a 2-core host: about 17 s to compile all kernels of this module and of
``render/denoise.py`` into an empty cache; about 1 s for the first call of a process that loads them,
mostly LLVM start-up).

Trap (measured): the large arrays numpy allocates all start 16 bytes into a 4 KiB page, and a 640 x 480
int16 plane is exactly 150 pages, so a store and a later load at the same offset within a page stall the
CPU ("4K aliasing": a vertical SGM pass ran 5x slower with its two scratch rows at nearly the same page
offset). The output volumes and scratch buffers are therefore placed at chosen page offsets
(:func:`simsensors._arrays.empty_at`).
"""
from __future__ import annotations

import functools
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from .. import _parallel as par
from .._arrays import empty_at as _empty_at

__all__ = ["constant_penalties", "adaptive_penalties", "census_bits", "census_cost_volume_hwd", "box_sum_hwd",
           "sgm_aggregate_hwd", "wta_hwd", "INVALID_COST"]

#: the cost that marks a candidate without a match (above every path sum the matchers allow)
INVALID_COST = 30000


# --------------------------------------------------------------------------------------------- SGM
@njit(cache=True, nogil=True, inline="always")
def _step(prev, c, cur, p1, p2):
    """One path step over the disparities of a pixel, int16 wrapping as in numpy:
    ``cur = min(prev, prev[d - 1] + P1, prev[d + 1] + P1, min(prev) + P2) - min(prev) + c``."""
    D = prev.shape[0]
    m = prev[0]
    for d in range(1, D):
        v = prev[d]
        m = v if v < m else m
    mp2 = np.int16(m + p2)
    t = prev[0]
    t = mp2 if mp2 < t else t
    if D > 1:
        a = np.int16(prev[1] + p1)
        t = a if a < t else t
    cur[0] = np.int16(np.int16(t - m) + c[0])
    for d in range(1, D - 1):                       # interior: branch-free, vectorised over d
        t = prev[d]
        t = mp2 if mp2 < t else t
        a = np.int16(prev[d - 1] + p1)
        t = a if a < t else t
        a = np.int16(prev[d + 1] + p1)
        t = a if a < t else t
        cur[d] = np.int16(np.int16(t - m) + c[d])
    if D > 1:
        d = D - 1
        t = prev[d]
        t = mp2 if mp2 < t else t
        a = np.int16(prev[d - 1] + p1)
        t = a if a < t else t
        cur[d] = np.int16(np.int16(t - m) + c[d])


def constant_penalties(H: int, W: int, P1, P2):
    """``(P1, P2)`` arrays ``(4, H, W)`` int16 holding the constant penalties (``np.int16(P1)`` as in
    the shared matcher)."""
    return np.full((4, H, W), np.int16(P1), np.int16), np.full((4, H, W), np.int16(P2), np.int16)


def adaptive_penalties(guide8, P1t, P2t):
    """Per-pixel penalties ``(4, H, W)`` int16 from tables indexed by the intensity step ``|I(p) - I(p - r)|``
    between a pixel and its predecessor on each path (the DepthAI engine, ``oak.oak_match``). A path's first
    pixel has no predecessor: its entries are unused (0)."""
    g = np.asarray(guide8).astype(np.int16)
    P1t = np.asarray(P1t, np.int16)
    P2t = np.asarray(P2t, np.int16)
    H, W = g.shape
    dI = np.zeros((4, H, W), np.intp)
    dI[0, :, 1:] = np.abs(g[:, 1:] - g[:, :-1])
    dI[1, :, :-1] = np.abs(g[:, :-1] - g[:, 1:])
    dI[2, 1:, :] = np.abs(g[1:] - g[:-1])
    dI[3, :-1, :] = np.abs(g[:-1] - g[1:])
    P1 = P1t[dI]
    P2 = P2t[dI]
    for a in (P1, P2):
        a[0, :, 0] = a[1, :, W - 1] = 0
        a[2, 0, :] = a[3, H - 1, :] = 0
    return P1, P2


@functools.lru_cache(maxsize=4)
def _constant_penalties_cached(H: int, W: int, P1: int, P2: int):
    """:func:`constant_penalties`, read-only and kept for the next frame of the same size: building the two
    (4, H, W) arrays took 0.03 s of every D415 frame (1280 x 720)."""
    out = constant_penalties(H, W, P1, P2)
    for a in out:
        a.flags.writeable = False
    return out


def _penalty_arrays(P1, P2, H: int, W: int):
    """``(P1, P2)`` as contiguous ``(4, H, W)`` int16 arrays (scalars: constant penalties), checked."""
    if np.ndim(P1) == 0 and np.ndim(P2) == 0:
        P1, P2 = _constant_penalties_cached(int(H), int(W), int(np.int16(P1)), int(np.int16(P2)))
    P1 = np.ascontiguousarray(P1, dtype=np.int16)
    P2 = np.ascontiguousarray(P2, dtype=np.int16)
    if P1.shape != (4, H, W) or P2.shape != (4, H, W):
        raise ValueError(f"penalties must be (4, {H}, {W}), got {P1.shape} and {P2.shape}")
    return P1, P2


# --------------------------------------------------------------------------------------------- census
@intrinsic
def _popcount64(typingctx, v):
    """LLVM ``ctpop`` of a uint64 (one instruction with AVX-512 VPOPCNTDQ / POPCNT)."""
    if not isinstance(v, types.Integer):
        return None
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.ctpop(args[0])
    return sig, codegen


@njit(cache=True, nogil=True)
def _census_bits_rows(src, ref, ry, rx, skip_centre, y0, y1, out, prow):
    """Rows ``y0 .. y1 - 1`` of :func:`census_bits` into ``out``; ``prow`` (W + 2 rx,) scratch. The bit is
    OR-ed in without a branch, so the inner loop vectorises (2x faster on a 1280 x 720 image, one
    thread, than ``if below: set bit``)."""
    H, W = src.shape
    for y in range(y0, y1):
        r = ref[y]
        o = out[y]
        for x in range(W):
            o[x] = np.uint64(0)
        bit = 0
        for dy in range(-ry, ry + 1):
            row = src[min(max(y + dy, 0), H - 1)]
            for x in range(W):                                  # the row, edges replicated
                prow[rx + x] = row[x]
            for x in range(rx):
                prow[x] = row[0]
                prow[rx + W + x] = row[W - 1]
            for dx in range(-rx, rx + 1):
                if skip_centre and dy == 0 and dx == 0:
                    continue
                b = np.uint64(bit)
                for x in range(W):
                    o[x] |= np.uint64(prow[rx + dx + x] < r[x]) << b
                bit += 1


def census_bits(img, window=(7, 9), ref=None):
    """Census transform ``(H, W)`` uint64: bit k set where pixel k of the window (row-major, edges
    replicated) is below the reference. ``ref=None``: the centre pixel, which is skipped
    (``stereo_core.census_transform``, int16 compare); else ``ref`` (e.g. the float32 window mean of
    ``oak.census_mean``), all pixels counted, float32 compare. Rows in bands on
    :func:`simsensors._parallel.row_bands` threads (the same bits)."""
    h, w = (int(v) for v in window)
    if h < 1 or w < 1 or h % 2 == 0 or w % 2 == 0 or h * w - (1 if ref is None else 0) > 64:
        raise ValueError(f"census window {tuple(window)}: needs odd sides and at most 64 bits (uint64)")
    if ref is None:
        src = np.ascontiguousarray(img, dtype=np.int16)
        rr, skip = src, True
    else:
        src = np.ascontiguousarray(img, dtype=np.float32)
        rr, skip = np.ascontiguousarray(ref, dtype=np.float32), False
    if rr.shape != src.shape:
        raise ValueError(f"ref {rr.shape} must have the image's shape {src.shape}")
    H, W = src.shape
    out = np.empty((H, W), np.uint64)

    def rows(y0, y1):
        _census_bits_rows(src, rr, h // 2, w // 2, skip, y0, y1, out, np.empty(W + 2 * (w // 2), src.dtype))
    par.run_parallel(rows, par.row_bands(H))
    return out


# --------------------------------------------------------------------------------------------- WTA
@njit(cache=True, nogil=True, inline="always")
def _parabola(best, cm, cp, kx, D, d0):
    """Disparity ``d0 + kx`` plus the parabola's vertex offset through the costs ``cm, best, cp`` at
    ``kx - 1, kx, kx + 1`` (float32, clipped to +-0.5 px; none at the range ends or next to an invalid
    cost), as the numpy reference computes it."""
    inv = np.int16(INVALID_COST)
    edge = kx == 0 or kx == D - 1 or cm >= inv or cp >= inv
    den = np.float32(np.float32(cm + cp) - np.float32(np.float32(2.0) * best))
    off = np.float32(0.0)
    if den > 0 and not edge:
        off = np.float32(np.float32(cm - cp) / np.float32(np.float32(2.0) * den))
        if off < -0.5:
            off = np.float32(-0.5)
        elif off > 0.5:
            off = np.float32(0.5)
    return np.float32(np.float64(d0 + kx) + np.float64(off))


# ------------------------------------------------------------------- pixel-major pipeline (H, W, D)
# The four SGM paths run as two sweeps: rows top to bottom carrying the left -> right and top -> bottom paths,
# rows bottom to top carrying the other two. int16 sums wrap, and wrapping addition does not depend on the
# order of the terms, so the result is bit for bit that of the numpy reference, which sums the paths one by
# one (tests/test_sgm_kernels.py).

_POOL = threading.local()


def _pooled(tag: str, shape, dtype, page_offset: int):
    """A scratch volume kept between calls of this thread (a fresh 59 MB volume costs its page faults on
    every frame: about 0.05 s of the OAK-D-Lite's match). Only for volumes that never leave this module."""
    pool = getattr(_POOL, "arrays", None)
    if pool is None:
        pool = _POOL.arrays = {}
    a = pool.get(tag)
    shape = tuple(int(n) for n in shape)
    if a is None or a.shape != shape or a.dtype != np.dtype(dtype):
        pool[tag] = a = _empty_at(shape, dtype, page_offset)
    return a


@njit(cache=True, nogil=True, inline="always")
def _depthai_cost(v):
    """DepthAI's matching cost of a census distance: ``min((CTC * 16) >> 5, 127)`` in int16."""
    v = np.int16(np.int16(np.int16(v) * 16) >> 5)
    return v if v < 127 else np.int16(127)


@njit(cache=True, nogil=True)
def _census_cost_hwd_rows(cl, cr, D, d0, worst, depthai, C, y0, y1):
    """Rows ``y0 .. y1 - 1`` of :func:`census_cost_volume_hwd` into ``C``."""
    H, W = cl.shape
    wv = np.int16(worst)
    if depthai:
        wv = _depthai_cost(wv)
    for y in range(y0, y1):
        a = cl[y]
        b = cr[y]
        for x in range(W):
            c = C[y, x]
            ax = a[x]
            if d0 >= 0 and x >= d0 + D - 1 and d0 + D - 1 <= W:
                # every candidate lies inside the right image: no test per candidate
                base = x - d0
                if depthai:
                    for k in range(D):
                        c[k] = _depthai_cost(_popcount64(ax ^ b[base - k]))
                else:
                    for k in range(D):
                        c[k] = np.int16(_popcount64(ax ^ b[base - k]))
            else:
                for k in range(D):
                    d = min(max(d0 + k, 0), W)        # d <= 0 compares x with x (as the numpy reference)
                    if x < d:
                        c[k] = wv
                    elif depthai:
                        c[k] = _depthai_cost(_popcount64(ax ^ b[x - d]))
                    else:
                        c[k] = np.int16(_popcount64(ax ^ b[x - d]))


def census_cost_volume_hwd(cl, cr, num_disparities: int, d0: int = 0, worst: int = 63, pooled: bool = False,
                           depthai: bool = False):
    """Hamming cost ``(H, W, D)`` int16 of census images ``cl``, ``cr`` (uint64) at disparities
    ``d0 .. d0 + D - 1``; ``worst`` where ``x < d`` (no candidate in the right image; a disparity at or beyond
    the width is all ``worst``). ``depthai``: every entry mapped to ``min((c * 16) >> 5, 127)``
    (``oak.oak_match``). Block size 1 (:func:`box_sum_hwd` sums larger blocks). Rows in bands on
    :func:`simsensors._parallel.row_bands` threads. ``pooled``: into this thread's reused scratch volume
    (overwritten by the next pooled call)."""
    cl = np.ascontiguousarray(cl, dtype=np.uint64)
    cr = np.ascontiguousarray(cr, dtype=np.uint64)
    H, W = cl.shape
    D = int(num_disparities)
    shape = (H, W, D)
    C = _pooled("C", shape, np.int16, 0) if pooled else _empty_at(shape, np.int16, 0)
    par.run_parallel(lambda y0, y1: _census_cost_hwd_rows(cl, cr, D, int(d0), int(worst), bool(depthai), C, y0,
                                                          y1), par.row_bands(H))
    return C


@njit(cache=True, nogil=True)
def _box_hwd_rows(C, r, y0, y1, out, acc, row):
    """Rows ``y0 .. y1 - 1`` of the ``(2r+1) x (2r+1)`` box sum of ``C`` ``(H, W, D)`` over (y, x), edges
    replicated (cv2.boxFilter's BORDER_REPLICATE, unnormalised), into ``out``: a running vertical sum
    ``acc`` (W, D) int32 over the band, then a running horizontal sum ``row`` (D,) per output row. Integer
    sums: equal to OpenCV's per-plane box filter wherever the sums fit int16."""
    H, W, D = C.shape
    for x in range(W):
        for k in range(D):
            acc[x, k] = 0
    for j in range(-r, r + 1):
        src = C[min(max(y0 + j, 0), H - 1)]
        for x in range(W):
            a = acc[x]
            c = src[x]
            for k in range(D):
                a[k] += c[k]
    for y in range(y0, y1):
        o = out[y]
        for k in range(D):
            row[k] = 0
        for i in range(-r, r + 1):
            a = acc[min(max(i, 0), W - 1)]
            for k in range(D):
                row[k] += a[k]
        for x in range(W):
            ox = o[x]
            for k in range(D):
                ox[k] = np.int16(row[k])
            if x + 1 < W:
                aa = acc[min(x + 1 + r, W - 1)]
                asub = acc[max(x - r, 0)]
                for k in range(D):
                    row[k] += aa[k] - asub[k]
        if y + 1 < y1:
            ca = C[min(y + 1 + r, H - 1)]
            cs = C[max(y - r, 0)]
            for x in range(W):
                a = acc[x]
                pa = ca[x]
                ps = cs[x]
                for k in range(D):
                    a[k] += np.int32(pa[k]) - np.int32(ps[k])


def box_sum_hwd(C, block: int, pooled: bool = False):
    """``block x block`` box sum over (y, x) of an ``(H, W, D)`` int16 volume, edges replicated: per
    disparity plane what ``cv2.boxFilter(plane, CV_16S, (block, block), normalize=False,
    borderType=BORDER_REPLICATE)`` gives (the shared matcher's block cost), in row bands on
    :func:`simsensors._parallel.row_bands` threads. ``pooled``: into this thread's reused scratch volume."""
    C = np.ascontiguousarray(C, dtype=np.int16)
    if block < 1 or block % 2 == 0:
        raise ValueError(f"block must be odd and >= 1, got {block}")
    H, W, D = C.shape
    c0 = C.ctypes.data
    out = _pooled("B", (H, W, D), np.int16, c0 + 1024) if pooled else _empty_at((H, W, D), np.int16, c0 + 1024)
    bands = par.row_bands(H)
    scratch = [(_empty_at((W, D), np.int32, c0 + 2048 + 512 * k), _empty_at(D, np.int32, c0 + 3072 + 256 * k))
               for k in range(len(bands))]

    def run(k, y0, y1):
        _box_hwd_rows(C, block // 2, y0, y1, out, *scratch[k])
    par.run_indexed(run, bands)
    return out


@njit(cache=True, nogil=True)
def _sgm_hwd_sweep(C, P1, P2, S, forward, accumulate, hprev, hcur, vprev, vcur):
    """One sweep over the rows of ``C`` ``(H, W, D)``: forward (top to bottom) carries the paths of directions
    0 (from x - 1) and 2 (from y - 1), backward those of 1 and 3. Their sum is written into ``S``
    (``accumulate``: added). Scratch ``hprev, hcur`` (D,), ``vprev, vcur`` (W, D)."""
    H, W, D = C.shape
    hdir = 0 if forward else 1
    vdir = 2 if forward else 3
    for i in range(H):
        y = i if forward else H - 1 - i
        for j in range(W):
            x = j if forward else W - 1 - j
            c = C[y, x]
            s = S[y, x]
            if j == 0:
                for d in range(D):
                    hcur[d] = c[d]
            else:
                _step(hprev, c, hcur, P1[hdir, y, x], P2[hdir, y, x])
            vc = vcur[x]
            if i == 0:
                for d in range(D):
                    vc[d] = c[d]
            else:
                _step(vprev[x], c, vc, P1[vdir, y, x], P2[vdir, y, x])
            if accumulate:
                for d in range(D):
                    s[d] = np.int16(s[d] + np.int16(hcur[d] + vc[d]))
            else:
                for d in range(D):
                    s[d] = np.int16(hcur[d] + vc[d])
            hprev, hcur = hcur, hprev
        vprev, vcur = vcur, vprev


@njit(cache=True, nogil=True)
def _add_inplace(a, b):
    fa = a.reshape(-1)
    fb = b.reshape(-1)
    for i in range(fa.shape[0]):
        fa[i] = np.int16(fa[i] + fb[i])


def sgm_aggregate_hwd(C, P1, P2, threads: int = None, pooled: bool = False):
    """4-path SGM of ``C`` ``(H, W, D)`` int16 with penalties ``P1, P2``: ``(4, H, W)`` arrays (see the module
    docstring) or scalars (constant). Returns ``(H, W, D)`` int16. ``threads``: at most this many (default
    :func:`simsensors._parallel.thread_budget`). With two or more threads the two sweeps run at once into
    separate volumes that are then added. ``pooled``: the result is this thread's reused scratch volume
    (overwritten by the next pooled call)."""
    C = np.ascontiguousarray(C, dtype=np.int16)
    H, W, D = C.shape
    P1, P2 = _penalty_arrays(P1, P2, H, W)
    threads = par.thread_budget() if threads is None else int(threads)
    c0 = C.ctypes.data

    def scratch(k):
        return (_empty_at(D, np.int16, c0 + 512 + 256 * k), _empty_at(D, np.int16, c0 + 1536 + 256 * k),
                _empty_at((W, D), np.int16, c0 + 1024 + 64 + 256 * k),
                _empty_at((W, D), np.int16, c0 + 3072 + 64 + 256 * k))
    alloc = (lambda tag, off: _pooled(tag, (H, W, D), np.int16, off)) if pooled else \
        (lambda tag, off: _empty_at((H, W, D), np.int16, off))
    S = alloc("S", c0 + 2048)
    if threads < 2 or H < 2:
        _sgm_hwd_sweep(C, P1, P2, S, True, False, *scratch(0))
        _sgm_hwd_sweep(C, P1, P2, S, False, True, *scratch(0))
        return S
    S2 = alloc("S2", c0 + 2048 + 1024)
    with ThreadPoolExecutor(2) as ex:
        fa = ex.submit(_sgm_hwd_sweep, C, P1, P2, S, True, False, *scratch(0))
        fb = ex.submit(_sgm_hwd_sweep, C, P1, P2, S2, False, False, *scratch(1))
        fa.result()
        fb.result()
    par.run_parallel(lambda y0, y1: _add_inplace(S[y0:y1], S2[y0:y1]), par.split(H, max(1, min(threads, H // 32))))
    return S


@njit(cache=True, nogil=True, inline="always")
def _seg_min(s, j0, j1, cur):
    """``min(cur, s[j0:j1])`` as a branch-free loop (it vectorises)."""
    for j in range(j0, j1):
        v = s[j]
        cur = v if v < cur else cur
    return cur


@njit(cache=True, nogil=True, inline="always")
def _wta_pixel_prefix(s, jn, d0, uniqueness, strong64):
    """WTA of one pixel whose costs are ``s[j]`` for ``j < jn`` and the invalid cost beyond: the result of
    numpy reference's winner-take-all bit for bit (the first of equal costs wins, as its running strict "<";
    the same parabola and uniqueness arithmetic), computed as a vectorised minimum, then its first index,
    then the second minimum outside ``k - 1 .. k + 1`` as two vectorised minima (the left WTA 2x faster than
    a running arg-min with a test per candidate)."""
    D = s.shape[0]
    inv = np.int16(INVALID_COST)
    cur = _seg_min(s, 0, jn, inv if jn < D else s[0])
    kx = jn
    for j in range(jn):
        if s[j] == cur:
            kx = j
            break
    best = np.float32(cur)
    if best >= inv:
        return np.float32(np.nan)
    km, kp = max(kx - 1, 0), min(kx + 1, D - 1)
    cm = s[km] if km < jn else inv
    cp = s[kp] if kp < jn else inv
    v = _parabola(best, np.float32(cm), np.float32(cp), kx, D, d0)
    if uniqueness > 0:
        second = _seg_min(s, 0, min(max(kx - 1, 0), jn), inv)
        second = _seg_min(s, min(kx + 2, D), jn, second)
        if strong64:
            unique = np.float64(second) * (100.0 - uniqueness) / 100.0 > np.float64(best)
        else:
            unique = np.float32(np.float32(np.float32(second) * np.float32(100.0 - uniqueness))
                                / np.float32(100.0)) > best
        if not unique:
            return np.float32(-np.inf)
    return v


@njit(cache=True, nogil=True)
def _wta_hwd_rows(S, uniqueness, d0, strong64, want_left, want_right, out_left, out_right):
    """WTA on ``S`` ``(h, W, D)`` (a band of rows) into ``out_left`` / ``out_right`` ``(h, W)``. Left: the
    costs of candidates outside the right image (``x < d``, ``d > 0``) read as invalid (the numpy
    reference sets them to :data:`INVALID_COST`), uniqueness test with ``uniqueness``. Right: the right-reference costs
    ``S(y, x + d, k)``, no uniqueness test. A row's costs stay in cache between the two."""
    h, W, D = S.shape
    inv = np.int16(INVALID_COST)
    rmin = np.empty(W, np.int16)
    rk = np.empty(W, np.int64)
    for y in range(h):
        if want_left:
            for x in range(W):
                # candidates with x < d (d = d0 + j > 0) lie outside the right image; with d0 >= 0 they are
                # the j >= x + 1 - d0 (d grows with j), so the valid ones are a prefix
                out_left[y, x] = _wta_pixel_prefix(S[y, x], min(D, max(0, x + 1 - d0)), d0, uniqueness, strong64)
        if want_right:
            # S_R(x, j) = S(x + d_j, j) for a right pixel x. Gathering that column jumps a cache line per
            # candidate; instead the row is streamed once in left order: left pixel xl, candidate j feeds
            # right pixel xl - d_j, whose candidates then arrive in increasing j, so a strict "<" keeps the
            # first of equal costs, as _wta_pixel_prefix's does. Candidates beyond the image (x + d_j >= W) cost
            # ``inv`` and come last; a pixel with none inside (x >= W - d0) reads NaN, as there.
            for x in range(W):
                rmin[x] = inv
                rk[x] = -1
            for xl in range(W):
                s = S[y, xl]
                for j in range(D):
                    xr = xl - min(d0 + j, W)
                    if xr < 0:
                        break
                    v = s[j]
                    if v < rmin[xr]:
                        rmin[xr] = v
                        rk[xr] = j
            for x in range(W):
                kx = rk[x]
                if kx < 0:
                    out_right[y, x] = np.float32(np.nan)
                    continue
                km, kp = max(kx - 1, 0), min(kx + 1, D - 1)
                xm, xp = x + min(d0 + km, W), x + min(d0 + kp, W)
                cm = S[y, xm, km] if xm < W else inv
                cp = S[y, xp, kp] if xp < W else inv
                best = np.float32(rmin[x])
                out_right[y, x] = _parabola(best, np.float32(cm), np.float32(cp), kx, D, d0)


def wta_hwd(S, uniqueness: float = 0.0, d0: int = 0, left: bool = True, right: bool = True):
    """Winner-take-all of an aggregated volume ``S`` ``(H, W, D)`` over disparities ``d0 .. d0 + D - 1``:
    ``(left, right)`` disparities (None for one not asked for), float32 with parabola sub-pixel. Left
    reference: candidates outside the right image excluded, uniqueness test with ``uniqueness`` (percent;
    -inf marks a pixel it rejects). Right reference: ``S_R(y, x, k) = S(y, x + d, k)``, no uniqueness test.
    NaN where a pixel has no candidate. A numpy float64 ``uniqueness`` makes the test compare in float64,
    a Python number in float32 (numpy 2's promotion in the reference). Needs ``d0 >= 0``."""
    S = np.ascontiguousarray(S, dtype=np.int16)
    if d0 < 0:
        raise ValueError("wta_hwd needs d0 >= 0")
    strong64 = isinstance(uniqueness, (np.floating, np.integer)) and not isinstance(uniqueness, np.float32)
    H, W, D = S.shape
    outl = np.empty((H, W), np.float32)
    outr = np.empty((H, W), np.float32)

    def rows(y0, y1):
        _wta_hwd_rows(S[y0:y1], float(uniqueness), int(d0), bool(strong64), bool(left), bool(right),
                      outl[y0:y1], outr[y0:y1])
    par.run_parallel(rows, par.row_bands(H))
    return (outl if left else None), (outr if right else None)
