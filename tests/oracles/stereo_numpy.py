"""Numpy oracles of the compiled stereo matching core (:mod:`simsensors.sensors.sgm_kernels`, used through
:mod:`simsensors.sensors.stereo_core` and the OAK-D-Lite's DepthAI engine in :mod:`simsensors.sensors.oak`).

Readable array code on plane-major ``(D, H, W)`` volumes (one disparity plane after the other), one step of
the algorithm at a time; the kernels work on pixel-major ``(H, W, D)`` volumes and must equal these bit for
bit, int16 wrapping included (``tests/test_sgm_kernels.py``; timings side by side:
``benchmarks/bench_sgm_kernels.py``). Semi-global matching after Hirschmueller 2008, "Stereo Processing by
Semiglobal Matching and Mutual Information", IEEE TPAMI 30(2); census transform after Zabih & Woodfill 1994,
"Non-parametric local transforms for computing visual correspondence", ECCV.
"""
from __future__ import annotations

import cv2
import numpy as np

from simsensors.sensors.oak import penalty_tables
from simsensors.sensors.sgm_kernels import INVALID_COST as _INVALID

__all__ = ["INVALID_COST", "census_transform", "census_mean", "cost_volume", "cost_volume_depthai", "sgm_aggregate",
           "invalidate_outside", "wta", "right_volume", "wta_pair", "census_sgm", "depthai_disparities"]

#: the cost of a candidate without a match (as the kernels' ``INVALID_COST``)
INVALID_COST = np.int16(_INVALID)


def census_transform(img: np.ndarray, window=(7, 9)) -> np.ndarray:
    """``stereo_core.census_transform``: bit k set where neighbour k of the window (row-major, centre skipped,
    edges replicated) is darker than the centre; ``(H, W)`` uint64."""
    h, w = window
    ry, rx = h // 2, w // 2
    H, W = img.shape
    src = np.asarray(img, dtype=np.int16)
    pimg = np.pad(src, ((ry, ry), (rx, rx)), mode="edge")
    out = np.zeros((H, W), np.uint64)
    bit = 0
    for dy in range(-ry, ry + 1):
        for dx in range(-rx, rx + 1):
            if dy == 0 and dx == 0:
                continue
            nb = pimg[ry + dy:ry + dy + H, rx + dx:rx + dx + W]
            out |= (nb < src).astype(np.uint64) << np.uint64(bit)
            bit += 1
    return out


def census_mean(img: np.ndarray, window=(7, 9)) -> np.ndarray:
    """``oak.census_mean``: DepthAI's mean-mode census, bit k set where pixel k of the window is darker than
    the window mean (all ``h * w`` pixels)."""
    h, w = window
    ry, rx = h // 2, w // 2
    H, W = img.shape
    src = np.asarray(img, dtype=np.float32)
    mean = cv2.boxFilter(src, cv2.CV_32F, (w, h), borderType=cv2.BORDER_REPLICATE)
    pimg = np.pad(src, ((ry, ry), (rx, rx)), mode="edge")
    out = np.zeros((H, W), np.uint64)
    bit = 0
    for dy in range(-ry, ry + 1):
        for dx in range(-rx, rx + 1):
            nb = pimg[ry + dy:ry + dy + H, rx + dx:rx + dx + W]
            out |= (nb < mean).astype(np.uint64) << np.uint64(bit)
            bit += 1
    return out


def cost_volume(cl, cr, D, d0, nbits):
    """Hamming cost ``(D, H, W)`` int16 of census images at disparities ``d0 .. d0 + D - 1`` (block size 1),
    ``nbits`` where the candidate lies outside the right image (a disparity at or beyond the width: all)."""
    H, W = cl.shape
    C = np.empty((D, H, W), np.int16)
    for k in range(D):
        d = d0 + k
        ck = C[k]
        if d >= W:
            ck[:] = nbits
            continue
        if d > 0:
            ck[:, d:] = np.bitwise_count(cl[:, d:] ^ cr[:, :W - d])
            ck[:, :d] = nbits
        else:
            ck[:] = np.bitwise_count(cl ^ cr)
    return C


def cost_volume_depthai(cl, cr, D):
    """DepthAI's matching cost ``min(CTC // 2, 127)`` ``(D, H, W)`` int16 (``D <= W``), worst CTC 63 where
    the candidate lies outside the right image."""
    H, W = cl.shape
    worst = np.int16(63)
    C = np.empty((D, H, W), np.int16)
    for d in range(D):
        ck = C[d]
        if d > 0:
            ck[:, d:] = np.bitwise_count(cl[:, d:] ^ cr[:, :W - d])
            ck[:, :d] = worst          # no candidate outside the right image: worst cost, excluded later
        else:
            ck[:] = np.bitwise_count(cl ^ cr)
        np.right_shift(ck * np.int16(16), 5, out=ck)       # beta 2: (2 * (CTC << 3)) >> 5
        np.minimum(ck, np.int16(127), out=ck)
    return C


def sgm_aggregate(C: np.ndarray, P1, P2, guide8: np.ndarray | None = None) -> np.ndarray:
    """4-path semi-global aggregation (left, right, up, down) of ``C`` ``(D, H, W)`` int16; returns the summed
    path costs ``(D, H, W)`` int16, every operation wrapping in int16.

    ``guide8`` None: constant penalties ``P1``, ``P2`` (numbers). Else ``P1``, ``P2`` are tables (256,) int16
    indexed by the intensity step ``|I(p) - I(p - r)|`` of the 8-bit ``guide8`` between a pixel and its
    predecessor on the path (``oak.penalty_tables``)."""
    D, H, W = C.shape
    g = None if guide8 is None else np.asarray(guide8).astype(np.int16)
    S = np.zeros((D, H, W), np.int16)
    Ct = np.ascontiguousarray(C.transpose(0, 2, 1))            # (D, W, H): a column is a contiguous row
    St = np.zeros((D, W, H), np.int16)
    for vol, acc, img in ((Ct, St, None if g is None else np.ascontiguousarray(g.T)), (C, S, g)):
        n = vol.shape[1]
        for order, step in ((range(n), -1), (range(n - 1, -1, -1), 1)):
            prev = None
            for i in order:
                c = vol[:, i, :]
                if prev is None:
                    cur = c.copy()
                else:
                    if img is None:
                        p1, p2 = np.int16(P1), np.int16(P2)
                    else:
                        dI = np.abs(img[i] - img[i + step])
                        p1, p2 = P1[dI], P2[dI]
                    m = prev.min(axis=0)
                    t = np.minimum(prev, m + p2)
                    np.minimum(t[1:], prev[:-1] + p1, out=t[1:])
                    np.minimum(t[:-1], prev[1:] + p1, out=t[:-1])
                    t -= m
                    cur = t
                    cur += c
                acc[:, i, :] += cur
                prev = cur
    S += St.transpose(0, 2, 1)
    return S


def invalidate_outside(S: np.ndarray, d0: int) -> np.ndarray:
    """``S`` with :data:`INVALID_COST` where the candidate lies outside the right image (``x < d``, ``d > 0``),
    in place; returns ``S``."""
    D, H, W = S.shape
    for k in range(D):
        d = d0 + k
        if d > 0:
            S[k, :, :min(d, W)] = INVALID_COST
    return S


def wta(S, uniqueness, d0):
    """Winner-take-all over axis 0 of ``(D, H, W)`` costs with parabola sub-pixel; -inf marks pixels rejected
    by the uniqueness test, NaN pixels without any candidate."""
    D, H, W = S.shape
    # running arg-min over the disparities (much faster than argmin along the outer axis)
    k = np.zeros((H, W), np.int16)
    cur = S[0].copy()
    for j in range(1, D):
        better = S[j] < cur
        np.copyto(cur, S[j], where=better)
        k[better] = j
    k = k.astype(np.intp)
    kk = k[None]
    best = np.take_along_axis(S, kk, 0)[0].astype(np.float32)
    if uniqueness > 0:
        S2 = S.copy()
        for off in (-1, 0, 1):
            np.put_along_axis(S2, np.clip(kk + off, 0, D - 1), INVALID_COST, 0)
        second = S2.min(axis=0).astype(np.float32)
        unique = second * (100.0 - uniqueness) / 100.0 > best
    else:
        unique = np.ones((H, W), bool)
    cm = np.take_along_axis(S, np.clip(kk - 1, 0, D - 1), 0)[0].astype(np.float32)
    cp = np.take_along_axis(S, np.clip(kk + 1, 0, D - 1), 0)[0].astype(np.float32)
    edge = (k == 0) | (k == D - 1) | (cm >= INVALID_COST) | (cp >= INVALID_COST)
    den = cm + cp - 2 * best
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where((den > 0) & ~edge, (cm - cp) / (2 * den), 0.0)
    d = (d0 + k + np.clip(off, -0.5, 0.5)).astype(np.float32)
    d[best >= INVALID_COST] = np.nan
    d[~unique & np.isfinite(d)] = -np.inf  # marker: rejected by uniqueness
    return d


def right_volume(S, d0):
    """The right-reference volume ``S_R(k, y, xr) = S(k, y, xr + d)`` (invalid beyond the image), ``d0 >= 0``."""
    D, H, W = S.shape
    SR = np.full_like(S, INVALID_COST)
    for k in range(D):
        d = d0 + k
        if d < W:
            SR[k, :, :W - d] = S[k, :, d:]
    return SR


def wta_pair(S, uniqueness=0.0, d0=0):
    """Left (with the uniqueness test) and right (without) disparities of an aggregated volume whose
    candidates outside the right image are already invalid."""
    return wta(S, uniqueness, d0), wta(right_volume(S, d0), 0.0, d0)


def census_sgm(left8, right8, p, uniqueness):
    """``stereo_core._census_sgm``: census -> Hamming cost box-summed over the block (OpenCV per plane) ->
    SGM with constant penalties ``p * block**2`` -> left / right WTA. Returns (left, right) disparities."""
    D, d0 = p.num_disparities, p.min_disparity
    cl = census_transform(left8, p.census_window)
    cr = census_transform(right8, p.census_window)
    nbits = p.census_window[0] * p.census_window[1] - 1
    C = cost_volume(cl, cr, D, d0, nbits)
    for k in range(D if p.block_size > 1 else 0):
        C[k] = cv2.boxFilter(C[k], cv2.CV_16S, (p.block_size, p.block_size), normalize=False,
                             borderType=cv2.BORDER_REPLICATE)
    bs = max(p.block_size, 1)
    S = invalidate_outside(sgm_aggregate(C, int(round(p.p1 * bs * bs)), int(round(p.p2 * bs * bs))), d0)
    return wta_pair(S, uniqueness, d0)


def depthai_disparities(left8, right8, mp, adaptive=True, mean_census=True):
    """``oak._depthai_disparities``: mean-mode (or centre) census -> DepthAI cost -> SGM with the penalties of
    ``oak.penalty_tables`` (or constant) on the left image's steps -> left / right WTA, no uniqueness test."""
    D = mp.num_disparities
    ct = census_mean if mean_census else census_transform
    cl, cr = ct(left8, mp.census_window), ct(right8, mp.census_window)
    C = cost_volume_depthai(cl, cr, D)
    if adaptive:
        P1t, P2t = penalty_tables(mp.p1, mp.p2)
    else:
        P1t, P2t = np.full(256, int(mp.p1), np.int16), np.full(256, int(mp.p2), np.int16)
    S = invalidate_outside(sgm_aggregate(C, P1t, P2t, guide8=left8), 0)
    return wta_pair(S)
