"""The stereo matching core shared by the stereo cameras: a rectified 8-bit pair in, disparities and
the reasons of rejected pixels out.

Cost (SAD/Birchfield-Tomasi on the x-gradient image via OpenCV's StereoSGBM, or a census transform with
Hamming cost: blind to a brightness difference between the views, e.g. from a glossy surface), semi-global
aggregation over 4 paths (Hirschmueller 2008, "Stereo Processing by Semiglobal Matching and Mutual
Information", IEEE TPAMI 30(2)), winner-take-all with a parabola sub-pixel fit, uniqueness (second-peak)
test, left-right consistency, texture and confidence thresholds, sub-pixel refinement and quantisation to the
device's fractional bits, speckle and median filtering (:func:`match`). The census path (cost, block sum,
SGM, winner-take-all) is :func:`sgm_disparities`, on the compiled kernels of
:mod:`simsensors.sensors.sgm_kernels`; the D415 and the OAK-D-Lite's shared engine reach it through
:func:`match`, the OAK-D-Lite's DepthAI engine (:func:`simsensors.sensors.oak.oak_match`) with its own
cost mapping and intensity-adaptive penalties. The matcher's settings are
:class:`simsensors.sensors.stereo.MatcherParams`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .._optional import scipy_ndimage
from ..frame import Invalid

if TYPE_CHECKING:                                # the settings live with the stereo camera's parameters
    from .stereo import MatcherParams

__all__ = ["MatchResult", "match", "census_transform", "sgm_disparities", "assign_reasons", "median_disparity"]


@dataclass(eq=False)
class MatchResult:
    """Output of :func:`match`.

    disparity_px : (H, W) float32, NaN where rejected
    confidence : (H, W) float32 in [0, 1] (normalised cross-correlation of the matched windows)
    invalid_reason : (H, W) uint16 :class:`Invalid` flags of rejected pixels
    raw_disparity_px : (H, W) float32 winner-take-all disparity before any check (NaN outside the search)
    timings_s : dict
    """

    disparity_px: np.ndarray
    confidence: np.ndarray
    invalid_reason: np.ndarray
    raw_disparity_px: np.ndarray
    timings_s: dict = field(default_factory=dict)


def _sgbm(left8, right8, p: MatcherParams, uniqueness: float):
    """OpenCV StereoSGBM_3WAY disparity (float px, NaN invalid) of the left image, no LR check.

    The right image is padded on the left with black so that the search covers every column: a left
    pixel whose true match lies outside the right image then finds no consistent candidate."""
    pad = p.num_disparities + max(p.min_disparity, 0)
    L = cv2.copyMakeBorder(left8, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
    R = cv2.copyMakeBorder(right8, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
    bs = p.block_size
    m = cv2.StereoSGBM_create(minDisparity=p.min_disparity, numDisparities=p.num_disparities, blockSize=bs,
                              P1=int(round(p.p1 * bs * bs)), P2=int(round(p.p2 * bs * bs)), disp12MaxDiff=-1,
                              preFilterCap=p.pre_filter_cap, uniquenessRatio=int(round(uniqueness)),
                              speckleWindowSize=0, speckleRange=0, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    d16 = m.compute(L, R)[:, pad:]
    d = d16.astype(np.float32) / 16.0
    d[d16 < p.min_disparity * 16] = np.nan
    return d


def census_transform(img: np.ndarray, window=(7, 9)) -> np.ndarray:
    """Census transform: bit k set where neighbour k of the window is darker than the centre.
    ``(H, W)`` in, ``(H, W)`` uint64 out (edges replicated). Compiled (``sgm_kernels.census_bits``)."""
    from .sgm_kernels import census_bits        # deferred: numba (0.35 s) and its cached kernels load on use
    return census_bits(img, window)


def sgm_disparities(cl, cr, num_disparities: int, d0: int, worst: int, P1, P2, uniqueness: float = 0.0,
                    block: int = 1, depthai_cost: bool = False):
    """Left and right disparities of a census pair ``cl``, ``cr`` (uint64) over ``d0 .. d0 + D - 1``.

    Hamming cost per pixel (``worst`` where the candidate lies outside the right image; ``depthai_cost``:
    DepthAI's ``min((CTC * 16) >> 5, 127)``), summed over the ``block x block`` window, 4-path SGM with
    penalties ``P1, P2`` (scalars, or ``(4, H, W)`` int16 per pixel and direction), winner-take-all with the
    uniqueness test on the left disparity (-inf marks a pixel it rejects) and parabola sub-pixel; the right
    (right-reference) disparity from the same volume. NaN where a pixel has no candidate. The search is
    limited to candidates inside the other image. Volumes are pixel-major ``(H, W, D)`` scratch volumes of
    this thread (:mod:`simsensors.sensors.sgm_kernels`)."""
    from .sgm_kernels import (  # deferred: numba (0.35 s) and its cached kernels load on use
        box_sum_hwd, census_cost_volume_hwd, sgm_aggregate_hwd, wta_hwd)
    if d0 < 0:
        raise ValueError(f"the census matcher searches disparities >= 0, got min_disparity {d0}")
    C = census_cost_volume_hwd(cl, cr, num_disparities, d0, worst, pooled=True, depthai=depthai_cost)
    if block > 1:
        C = box_sum_hwd(C, block, pooled=True)
    S = sgm_aggregate_hwd(C, P1, P2, pooled=True)
    return wta_hwd(S, uniqueness, d0)


def _census_sgm(left8, right8, p: MatcherParams, uniqueness: float):
    """Census/Hamming cost (box-summed over the block), SGM over 4 paths, WTA with parabola sub-pixel
    (:func:`sgm_disparities`). Returns (left disparity, right disparity from the same volume), NaN invalid.

    int16 path sums: 4 x (block cost <= nbits * bs^2 plus P2) stays below 32767 for the D415's 62 bits, 9 x 9
    and p2 = 32 (4 x (5022 + 2592) = 30456; :class:`~simsensors.sensors.stereo.MatcherParams` refuses more);
    a loser's sum above the invalid cost reads as invalid."""
    cl = census_transform(left8, p.census_window)
    cr = census_transform(right8, p.census_window)
    nbits = p.census_window[0] * p.census_window[1] - 1
    bs = max(p.block_size, 1)
    return sgm_disparities(cl, cr, p.num_disparities, p.min_disparity, nbits, int(round(p.p1 * bs * bs)),
                           int(round(p.p2 * bs * bs)), uniqueness, block=bs)


def _texture(left8, block):
    gx = cv2.Sobel(left8, cv2.CV_32F, 1, 0, ksize=3) / 4.0   # |dI/dx| in DN per px (Sobel gain 4)
    return cv2.boxFilter(np.abs(gx), cv2.CV_32F, (block, block), borderType=cv2.BORDER_REPLICATE)


def _block_sad(left8, right8, disp, block):
    """Sum of absolute differences (8-bit DN) over the block between each left pixel's window and its
    match in the right image at disparity ``disp`` (linear interpolation; NaN disparity -> 0 shift)."""
    H, W = left8.shape
    u = np.arange(W, dtype=np.float32)[None, :] - np.nan_to_num(disp, nan=0.0).astype(np.float32)
    v = np.repeat(np.arange(H, dtype=np.float32)[:, None], W, axis=1)
    Rw = cv2.remap(right8.astype(np.float32), u.astype(np.float32), v, cv2.INTER_LINEAR,
                   borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return cv2.boxFilter(np.abs(left8.astype(np.float32) - Rw), cv2.CV_32F, (block, block), normalize=False,
                         borderType=cv2.BORDER_REPLICATE)


def _zncc(left8, right8, disp, block):
    """Normalised cross-correlation of the block around each left pixel and its match in the right image."""
    H, W = left8.shape
    L = left8.astype(np.float32)
    R = right8.astype(np.float32)
    u = np.arange(W, dtype=np.float32)[None, :] - np.nan_to_num(disp, nan=0.0)
    v = np.repeat(np.arange(H, dtype=np.float32)[:, None], W, axis=1)
    Rw = cv2.remap(R, u.astype(np.float32), v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    k = (block, block)

    def bf(a):
        return cv2.boxFilter(a, cv2.CV_32F, k, borderType=cv2.BORDER_REPLICATE)
    mL, mR = bf(L), bf(Rw)
    cov = bf(L * Rw) - mL * mR
    vL = bf(L * L) - mL * mL
    vR = bf(Rw * Rw) - mR * mR
    with np.errstate(invalid="ignore", divide="ignore"):
        z = cov / np.sqrt(np.maximum(vL, 1e-6) * np.maximum(vR, 1e-6))
    z[(vL < 1e-3) | (vR < 1e-3)] = 0.0
    return np.clip(np.nan_to_num(z, nan=0.0), 0.0, 1.0).astype(np.float32)


def _refine_subpixel(left8, right8, disp, block, iters):
    """Refine accepted disparities by minimising the zero-mean SSD of the block between the left image and
    the right image shifted by the disparity (Lucas-Kanade along the epipolar line)."""
    H, W = left8.shape
    L = left8.astype(np.float32)
    R = right8.astype(np.float32)
    Rx = cv2.Sobel(R, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    k = (block, block)

    def bf(a):
        return cv2.boxFilter(a, cv2.CV_32F, k, borderType=cv2.BORDER_REPLICATE)
    valid = np.isfinite(disp)
    d = np.where(valid, disp, 0.0).astype(np.float32)
    v = np.repeat(np.arange(H, dtype=np.float32)[:, None], W, axis=1)
    u0 = np.arange(W, dtype=np.float32)[None, :]
    mL = bf(L)
    for _ in range(int(iters)):
        mapx = (u0 - d).astype(np.float32)
        Rw = cv2.remap(R, mapx, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        Gw = cv2.remap(Rx, mapx, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        mR, mG = bf(Rw), bf(Gw)
        # zero-mean residual e = (L - mL) - (Rw - mR); dRw/dd = -Gw
        num = bf(L * Gw) - mL * mG - (bf(Rw * Gw) - mR * mG)
        den = bf(Gw * Gw) - mG * mG
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(den > 1e-3, -num / den, 0.0)
        # L(x) = R(x - d - delta) ~ Rw - delta * Gw, so e ~ -delta * Gw and delta = -sum(e G) / sum(G G)
        d = d + np.clip(step, -0.5, 0.5).astype(np.float32)
    out = np.where(valid & (np.abs(d - np.nan_to_num(disp)) <= 1.0), d, disp)
    return out.astype(np.float32)


def _subpixel_ssd(left8, right8, disp, block, step):
    """Sub-pixel disparity of accepted pixels from the block's zero-mean SSD between the left image and the
    right image shifted by ``disp + o`` for ``o`` in ``-1, -1 + step, ..., 1`` (cubic interpolation), with a
    parabola through the lowest interior sample and its two neighbours. Zero-mean: the two imagers see a
    glossy surface with different brightness. NaN stays NaN; returns float32."""
    H, W = left8.shape
    L = left8.astype(np.float32)
    R = right8.astype(np.float32)
    ksz = (block, block)

    def bf(a):
        return cv2.boxFilter(a, cv2.CV_32F, ksz, borderType=cv2.BORDER_REPLICATE)
    valid = np.isfinite(disp)
    d0 = np.where(valid, disp, 0.0).astype(np.float32)
    v = np.repeat(np.arange(H, dtype=np.float32)[:, None], W, axis=1)
    u0 = np.arange(W, dtype=np.float32)[None, :] - d0
    n = int(round(2.0 / step))
    offs = np.linspace(-1.0, 1.0, n + 1).astype(np.float32)
    Lz = L - bf(L)
    cost = np.empty((n + 1, H, W), np.float32)
    for i, o in enumerate(offs):
        Rw = cv2.remap(R, u0 - o, v, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
        e = Lz - (Rw - bf(Rw))
        cost[i] = bf(e * e)
    k = np.clip(np.argmin(cost, axis=0), 1, n - 1)[None]
    cm = np.take_along_axis(cost, k - 1, 0)[0]
    c0 = np.take_along_axis(cost, k, 0)[0]
    cp = np.take_along_axis(cost, k + 1, 0)[0]
    den = cm + cp - 2 * c0
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(den > 0, (cm - cp) / (2 * den), 0.0)
    out = d0 + offs[k[0]] + np.clip(frac, -0.5, 0.5) * np.float32(step)
    # the aggregator's value is off by at most half a pixel (its rounding interval) where the SSD has a real
    # minimum; a fit farther away comes from a window without texture of its own (noise, or a neighbour's
    # texture at another disparity), so the aggregator's value is kept there
    out = np.where(np.abs(out - d0) <= 0.5, out, d0)
    return np.where(valid, out, np.nan).astype(np.float32)


def _lr_consistent(dl, dr, tol):
    """|d_L(x) - d_R(x - d_L(x))| <= tol (right disparity sampled at the nearest pixel)."""
    H, W = dl.shape
    x = np.arange(W)[None, :]
    xr = np.rint(x - np.nan_to_num(dl, nan=-1e6)).astype(np.int64)
    ok = np.isfinite(dl) & (xr >= 0) & (xr < W)
    rows = np.repeat(np.arange(H)[:, None], W, axis=1)
    drs = np.full(dl.shape, np.nan, np.float32)
    drs[ok] = dr[rows[ok], xr[ok]]
    with np.errstate(invalid="ignore"):
        return ok & np.isfinite(drs) & (np.abs(dl - drs) <= tol)


def median_disparity(disparity_px: np.ndarray, kernel: int) -> np.ndarray:
    """The devices' median post-filter of a disparity map: invalid (NaN) pixels count as 0, so the median of a
    pixel next to holes is pulled down (and may become invalid, <= 0); OpenCV's median up to 5 x 5, SciPy's
    (edges repeated) beyond. Returns float32, 0 or less where the median is invalid."""
    dz = np.nan_to_num(disparity_px, nan=0.0).astype(np.float32)
    if kernel <= 5:
        return cv2.medianBlur(dz, kernel)
    return scipy_ndimage.median_filter(dz, size=kernel, mode="nearest")


def match(left8: np.ndarray, right8: np.ndarray, p: MatcherParams) -> MatchResult:
    """Match a rectified 8-bit pair; the left image is the reference.

    Parameters
    ----------
    left8, right8 : (H, W) uint8, rectified (rows are epipolar lines; the right imager is at +x)
    p : MatcherParams

    Returns
    -------
    MatchResult
    """
    t0 = time.perf_counter()
    left8 = np.ascontiguousarray(left8, dtype=np.uint8)
    right8 = np.ascontiguousarray(right8, dtype=np.uint8)
    H, W = left8.shape
    tim = {}
    reason = np.zeros((H, W), np.uint16)
    if p.cost == "sad":
        # OpenCV's SGBM rejects only by its uniqueness test here (LR check and speckles are ours)
        dl = _sgbm(left8, right8, p, p.uniqueness_ratio)
        reason[~np.isfinite(dl)] |= int(Invalid.UNIQUENESS)
        raw = dl.copy()
        tim["cost_aggregate"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        if p.lr_check:
            # right-reference disparity: match the mirrored pair (mirrored right image as reference)
            drf = _sgbm(np.ascontiguousarray(right8[:, ::-1]), np.ascontiguousarray(left8[:, ::-1]), p, 0.0)
            dr = np.ascontiguousarray(drf[:, ::-1])
        tim["right_reference"] = time.perf_counter() - t1
    else:
        dl, dr = _census_sgm(left8, right8, p, p.uniqueness_ratio)
        rej = np.isneginf(dl)
        reason[rej] |= int(Invalid.UNIQUENESS)
        raw = dl.copy()
        raw[rej] = np.nan
        dl[rej] = np.nan
        tim["cost_aggregate"] = time.perf_counter() - t0
    t2 = time.perf_counter()
    if p.lr_check:
        ok = _lr_consistent(dl, dr, p.lr_max_diff_px)
        fail = np.isfinite(dl) & ~ok
        reason[fail] |= int(Invalid.LR_CHECK)
        dl[fail] = np.nan
    # pixels the search never produced a candidate for (nothing matched at all)
    reason[~np.isfinite(raw) & (reason == 0)] |= int(Invalid.LOW_CONFIDENCE)
    win = p.confidence_window or max(p.block_size, 5)
    if p.texture_threshold > 0:
        low = _texture(left8, win) < p.texture_threshold
        reason[low] |= int(Invalid.LOW_TEXTURE)
        dl[low] = np.nan
    if p.reject_range_edge:
        with np.errstate(invalid="ignore"):
            edge = np.isfinite(dl) & ((dl >= p.max_disparity - 0.5) | (dl <= p.min_disparity + 0.5))
        reason[edge] |= int(Invalid.LOW_CONFIDENCE)
        dl[edge] = np.nan
    if p.min_block_cost > 0:
        flat = np.isfinite(dl) & (_block_sad(left8, right8, dl, p.block_size) < p.min_block_cost)
        reason[flat] |= int(Invalid.LOW_CONFIDENCE)
        dl[flat] = np.nan
    conf = _zncc(left8, right8, np.where(np.isfinite(raw), raw, 0.0).astype(np.float32), win)
    if p.confidence_threshold > 0:
        lowc = np.isfinite(dl) & (conf < p.confidence_threshold)
        reason[lowc] |= int(Invalid.LOW_CONFIDENCE)
        dl[lowc] = np.nan
    tim["checks"] = time.perf_counter() - t2
    t3 = time.perf_counter()
    if p.subpixel_ssd_step > 0:
        dl = _subpixel_ssd(left8, right8, dl, p.block_size, p.subpixel_ssd_step)
    if p.subpixel_refine_iters > 0:
        dl = _refine_subpixel(left8, right8, dl, p.block_size, p.subpixel_refine_iters)
    t4 = time.perf_counter()
    tim["subpixel"] = t4 - t3
    # sub-pixel quantisation to the device's fractional bits
    q = float(1 << p.subpixel_bits)
    dl = np.round(dl * q) / q
    if p.speckle_window_px > 0:
        scale = 16
        d16 = np.where(np.isfinite(dl), np.round(dl * scale), -scale).astype(np.int16)
        before = d16 >= 0
        cv2.filterSpeckles(d16, -scale, p.speckle_window_px, max(1, int(round(p.speckle_range_px * scale))))
        removed = before & (d16 < 0)
        reason[removed] |= int(Invalid.FILTERED)
        dl[removed] = np.nan
    if p.median_kernel and p.median_kernel > 1:
        med = median_disparity(dl, p.median_kernel)
        newly_invalid = np.isfinite(dl) & (med <= 0)
        reason[newly_invalid] |= int(Invalid.FILTERED)
        filled = ~np.isfinite(dl) & (med > 0)
        reason[filled] = 0
        dl = np.where(med > 0, med, np.nan).astype(np.float32)
        dl = np.round(dl * q) / q
    tim["filters"] = time.perf_counter() - t4
    reason[np.isfinite(dl)] = 0
    return MatchResult(dl.astype(np.float32), conf, reason, raw, tim)


def assign_reasons(reason: np.ndarray, disparity_px: np.ndarray, raw_disparity_px: np.ndarray,
                   truth_depth_m: np.ndarray | None = None) -> np.ndarray:
    """Attribute why rejected pixels failed (does not reject anything).

    * ``NO_OVERLAP``: the disparity the pixel's row carries just to its right (nearest accepted pixel)
      would put its match left of the right image (``u - d < 0``): the left band without overlap.
    * ``NO_RETURN``: nothing is there (the exact truth has no surface), so no light and no texture.

    Returns a new uint16 array.
    """
    out = np.asarray(reason, dtype=np.uint16).copy()
    H, W = disparity_px.shape
    valid = np.isfinite(disparity_px)
    # nearest accepted disparity to the right in the same row (backward fill)
    idx = np.where(valid, np.arange(W)[None, :], W)
    nxt = np.minimum.accumulate(idx[:, ::-1], axis=1)[:, ::-1]
    has = nxt < W
    rows = np.repeat(np.arange(H)[:, None], W, axis=1)
    dnext = np.full((H, W), np.nan, np.float32)
    dnext[has] = disparity_px[rows[has], nxt[has]]
    u = np.arange(W)[None, :]
    band = ~valid & has & (u - dnext < 0)
    out[band] |= np.uint16(int(Invalid.NO_OVERLAP))
    if truth_depth_m is not None:
        out[~valid & ~np.isfinite(truth_depth_m)] |= np.uint16(int(Invalid.NO_RETURN))
    out[valid] = 0
    return out

