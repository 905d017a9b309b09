"""Per-point planarity of a point cloud, as FusionV2 uses it (Pepper paper, section IV step 2).

For every point p: take the points within a radius ``r`` of p (radius search), fit a plane to them
with RANSAC, and report the share of those neighbours that lie within ``d`` of the plane. A point in
the middle of a flat patch scores 1; a point on a surface curved on the scale of ``r`` (a small
sphere, an edge, a trailing artefact) scores low.

Two neighbour searches feed the same vectorised RANSAC:

* :func:`planarity_grid` for an *organised* cloud (one 3-D point per pixel of a depth map, NaN where
  missing), the case of the fused monocular cloud. The r-ball around p is sampled by a fixed
  ``n_neighbours``-point pattern (a Vogel / golden-angle spiral, uniform over the disk) scaled to the
  ball's pixel footprint at p's depth (``r * fx / z`` by ``r * fy / z`` pixels); a sample counts as a
  neighbour only if its 3-D distance to p is at most ``r``. The planarity is a *share*, so a fixed-size
  uniform sample of the neighbourhood estimates it without visiting every neighbour (at 1 m and
  r = 5 cm the footprint holds about 2000 pixels). Every array operation runs over all points at
  once (chunked), no Python loop over points.
* :func:`planarity_points` for an unorganised cloud: Open3D's ``o3d.core.nns`` hybrid search gives
  the ``n_neighbours`` nearest points within ``r`` (practical for small clouds and tests; on a dense
  300k-point cloud the grid search is two orders of magnitude faster).

RANSAC (Fischler & Bolles 1981) per point: plane hypotheses through 3 neighbours, each scored by the
number of scoring neighbours within ``d``; the first ``n_initial`` hypotheses use the same well-shaped
triangles of the sampling pattern for every point, further hypotheses (up to ``n_hypotheses``) draw 3
distinct valid neighbours per point and run only where the adaptive RANSAC stopping rule
``k >= log(1 - p) / log(1 - w^3)`` (w the best inlier share so far, p = ``confidence``) asks for more.
The planarity is the share of *all* sampled neighbours within ``d`` of the best hypothesis.

The query point itself is not counted among its neighbours. Points with fewer than
``min_neighbours`` neighbours get planarity 0 (no plane can be judged); missing points get NaN.
"""
from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .._optional import open3d as o3d
__all__ = ["PlanarityParams", "planarity_grid", "planarity_points", "spiral_pattern"]

_MAX_FOOTPRINT_PX = 128  # cap on the pattern radius in pixels (r * f / z); beyond it the ball is undersampled


@dataclass(frozen=True)
class PlanarityParams:
    """Sampling and RANSAC settings of the planarity measure (the paper's r and d live in the caller).

    n_neighbours : neighbours sampled per point (estimate: 24 gives the share to about +-0.1 at
        p = 0.5 and keeps a 640 x 480 map near one second; the paper uses every neighbour).
    n_hypotheses : most RANSAC plane hypotheses per point.
    n_initial : hypotheses every point gets before the adaptive stopping rule is applied.
    n_score : neighbours that score the hypotheses (the final share uses all ``n_neighbours``).
    confidence : RANSAC success probability p of the adaptive stopping rule.
    min_neighbours : fewer valid neighbours than this gives planarity 0.
    chunk : points processed per vectorised block (memory ~ 40 bytes x n_neighbours x chunk).
    threads : worker threads over the blocks (NumPy releases the GIL inside its loops); the result does
        not depend on it (each block has its own random stream).
    """

    n_neighbours: int = 24
    n_hypotheses: int = 16
    n_initial: int = 4
    n_score: int = 12
    confidence: float = 0.99
    min_neighbours: int = 6
    chunk: int = 8192
    threads: int = 1

    def __post_init__(self):
        for name in ("n_neighbours", "n_hypotheses", "n_initial", "n_score", "min_neighbours", "chunk", "threads"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"PlanarityParams.{name} must be a positive integer, got {v!r}")
        if self.n_neighbours < 3:
            raise ValueError(f"PlanarityParams.n_neighbours must be >= 3, got {self.n_neighbours}")
        if self.n_score > self.n_neighbours:
            raise ValueError(f"PlanarityParams.n_score ({self.n_score}) cannot exceed n_neighbours "
                             f"({self.n_neighbours})")
        if self.n_initial > self.n_hypotheses:
            raise ValueError(f"PlanarityParams.n_initial ({self.n_initial}) cannot exceed n_hypotheses "
                             f"({self.n_hypotheses})")
        if not 0.0 < self.confidence < 1.0:
            raise ValueError(f"PlanarityParams.confidence must be in (0, 1), got {self.confidence!r}")


def _check_rd(r_m: float, d_m: float) -> tuple[float, float]:
    r, d = float(r_m), float(d_m)
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"r_m must be a positive finite radius in metres, got {r_m!r}")
    if not (math.isfinite(d) and d > 0):
        raise ValueError(f"d_m must be a positive finite distance in metres, got {d_m!r}")
    return r, d


def spiral_pattern(n: int) -> np.ndarray:
    """``(n, 2)`` float64 points spread uniformly over the unit disk (Vogel's golden-angle spiral)."""
    k = np.arange(n, dtype=np.float64) + 0.5
    rad = np.sqrt(k / n)
    ang = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])


def _initial_triples(pattern: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` random triples of pattern indices whose triangles are well shaped (area >= 0.15 of the disk)."""
    K = pattern.shape[0]
    out = []
    for _ in range(200 * n):
        t = rng.choice(K, 3, replace=False)
        a, b, c = pattern[t]
        area = 0.5 * abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
        if area >= 0.15:
            out.append(t)
            if len(out) == n:
                break
    while len(out) < n:  # tiny patterns: accept any distinct triple
        out.append(rng.choice(K, 3, replace=False))
    return np.array(out, dtype=np.intp)


def _plane_from_rows(ax, ay, az, bx, by, bz, cx, cy, cz, ok):
    """Planes through 3 points (arrays of one shape); unit normals, offsets and a usable mask."""
    e1x, e1y, e1z = bx - ax, by - ay, bz - az
    e2x, e2y, e2z = cx - ax, cy - ay, cz - az
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    length = np.sqrt(nx * nx + ny * ny + nz * nz)
    ref = np.sqrt((e1x * e1x + e1y * e1y + e1z * e1z) * (e2x * e2x + e2y * e2y + e2z * e2z))
    good = ok & (length > 0.05 * ref)  # reject slivers (sine of the corner angle < 0.05)
    length = np.where(good, length, np.inf)
    nx, ny, nz = nx / length, ny / length, nz / length
    c0 = nx * ax + ny * ay + nz * az
    return nx, ny, nz, c0, good


def _count_inliers(sx, sy, sz, sok, nx, ny, nz, c0, d):
    """Inliers among scoring neighbours (S, C) for hypotheses (T, C); returns (T, C) int32."""
    dist = sx[None] * nx[:, None]
    dist += sy[None] * ny[:, None]
    dist += sz[None] * nz[:, None]
    dist -= c0[:, None]
    np.abs(dist, out=dist)
    return ((dist <= d) & sok[None]).sum(axis=1, dtype=np.int32)


def _ransac_share(qx, qy, qz, ok, d, prm: PlanarityParams, triples, rng) -> np.ndarray:
    """Planarity of C points from neighbour offsets ``q* (K, C)`` (neighbour minus query) and ``ok (K, C)``."""
    K, C = qx.shape
    n_valid = ok.sum(axis=0, dtype=np.int32)
    cols = np.unique(np.linspace(0, K - 1, prm.n_score).round().astype(np.intp))
    ar = np.arange(C)

    # stage 1: the same well-shaped pattern triangles for every point, scored on n_score neighbours
    a, b, c = triples[:, 0], triples[:, 1], triples[:, 2]
    nx, ny, nz, c0, good = _plane_from_rows(qx[a], qy[a], qz[a], qx[b], qy[b], qz[b], qx[c], qy[c], qz[c],
                                            ok[a] & ok[b] & ok[c])
    cnt = _count_inliers(qx[cols], qy[cols], qz[cols], ok[cols], nx, ny, nz, c0, d)
    cnt[~good] = -1
    k = cnt.argmax(axis=0)
    has_plane = cnt[k, ar] >= 0
    bnx, bny, bnz, bc = (np.where(has_plane, v[k, ar], 0.0).astype(np.float32) for v in (nx, ny, nz, c0))
    dist = qx * bnx
    dist += qy * bny
    dist += qz * bnz
    dist -= bc
    np.abs(dist, out=dist)
    best = np.where(has_plane, ((dist <= d) & ok).sum(axis=0, dtype=np.int32), -1)

    # stage 2: per-point random triples of valid neighbours, scored on all neighbours, where the
    # adaptive stopping rule asks for more hypotheses
    n_more = prm.n_hypotheses - triples.shape[0]
    if n_more > 0:
        w = np.clip(best / np.maximum(n_valid, 1), 0.0, 1.0)
        need = math.log(1.0 - prm.confidence) / np.log(np.clip(1.0 - w ** 3, 1e-12, 1.0 - 1e-12))
        act = np.flatnonzero((need > triples.shape[0]) & (n_valid >= 3))
        if act.size:
            okA = ok[:, act]
            order = np.argsort(~okA, axis=0, kind="stable")  # valid neighbours first
            nv = n_valid[act]
            CA = act.size
            # three distinct ranks in [0, nv) per hypothesis and point
            u = rng.random((3, n_more, CA))
            r0 = (u[0] * nv).astype(np.intp)
            r1 = (u[1] * (nv - 1)).astype(np.intp)
            r1 += r1 >= r0
            r2 = (u[2] * (nv - 2)).astype(np.intp)
            lo, hi = np.minimum(r0, r1), np.maximum(r0, r1)
            r2 += r2 >= lo
            r2 += r2 >= hi
            arA = np.arange(CA)
            qxA, qyA, qzA = qx[:, act], qy[:, act], qz[:, act]
            pts = []
            for rr in (r0, r1, r2):
                ci = order[rr, arA]  # (n_more, CA) neighbour rows
                pts += [qxA[ci, arA], qyA[ci, arA], qzA[ci, arA]]
            nx2, ny2, nz2, c02, good2 = _plane_from_rows(*pts, np.ones((n_more, CA), bool))
            cnt2 = _count_inliers(qxA, qyA, qzA, okA, nx2, ny2, nz2, c02, d)
            cnt2[~good2] = -1
            best[act] = np.maximum(best[act], cnt2.max(axis=0))

    share = np.maximum(best, 0) / np.maximum(n_valid, 1)
    share[n_valid < prm.min_neighbours] = 0.0
    return share.astype(np.float32)


def _run_blocks(n: int, prm: PlanarityParams, seed: int, block) -> np.ndarray:
    """``block(slice, rng) -> (len,) float32`` over ``n`` points in chunks, optionally threaded."""
    share = np.empty(n, np.float32)
    starts = list(range(0, n, prm.chunk))

    def job(i):
        s = slice(starts[i], min(starts[i] + prm.chunk, n))
        share[s] = block(s, np.random.default_rng([int(seed), 1 + i]))

    if prm.threads > 1 and len(starts) > 1:
        with ThreadPoolExecutor(prm.threads) as ex:
            list(ex.map(job, range(len(starts))))
    else:
        for i in range(len(starts)):
            job(i)
    return share


def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def planarity_grid(points_hw3, fx: float, fy: float, r_m: float, d_m: float, *,
                   params: PlanarityParams | None = None, seed: int = 0) -> np.ndarray:
    """Planarity of every point of an organised cloud.

    Parameters
    ----------
    points_hw3 : (H, W, 3) float, metres
        One camera-frame point per pixel (NaN rows where missing). The pixel layout must be that of
        a depth map with focal lengths ``fx``, ``fy`` (the points need not lie exactly on their pixel
        rays, e.g. after a similarity transform).
    fx, fy : float, pixels
        Focal lengths that size the r-ball's pixel footprint ``r * f / z``.
    r_m : float, metres
        Radius of the neighbourhood (the paper's r).
    d_m : float, metres
        Inlier distance to the RANSAC plane (the paper's d).
    params : PlanarityParams, optional
    seed : int
        Seeds the RANSAC samples (the result is deterministic for a seed, whatever ``params.threads``).

    Returns
    -------
    (H, W) float32
        Planarity in [0, 1], NaN where the point is missing.
    """
    r, d = _check_rd(r_m, d_m)
    prm = params or PlanarityParams()
    seed = _check_seed(seed)
    P = np.asarray(points_hw3, dtype=np.float32)
    if P.ndim != 3 or P.shape[2] != 3:
        raise ValueError(f"points_hw3 must have shape (H, W, 3), got {P.shape}")
    if not (fx > 0 and fy > 0):
        raise ValueError(f"fx and fy must be positive, got {fx}, {fy}")
    H, W = P.shape[:2]
    out = np.full((H, W), np.nan, np.float32)
    Z = P[..., 2]
    valid = np.isfinite(P).all(axis=2) & (Z > 0)
    if not valid.any():
        return out

    levels_per_px = 4  # pattern radius quantised to 1/4 pixel
    with np.errstate(divide="ignore", invalid="ignore"):
        rho_x = np.minimum(r * float(fx) / Z, _MAX_FOOTPRINT_PX)
    pad = int(math.ceil(max(float(np.nanmax(np.where(valid, rho_x, 0.0))), 1.0) * max(1.0, fy / fx))) + 1
    Wp = W + 2 * pad
    Pp = np.full((H + 2 * pad, Wp, 3), np.nan, np.float32)
    Pp[pad:pad + H, pad:pad + W][valid] = P[valid]
    Xp, Yp, Zp = (np.ascontiguousarray(Pp[..., i]).ravel() for i in range(3))

    vi, ui = np.nonzero(valid)
    qidx = ((vi + pad) * Wp + (ui + pad)).astype(np.intp)
    level = np.rint(rho_x[vi, ui] * levels_per_px).astype(np.intp)
    pattern = spiral_pattern(prm.n_neighbours)
    rx = np.arange(int(level.max()) + 1) / levels_per_px
    ry = rx * (fy / fx)
    offsets = (np.rint(pattern[:, 1:2] * ry[None]) * Wp + np.rint(pattern[:, 0:1] * rx[None])).astype(np.intp)
    triples = _initial_triples(pattern, min(prm.n_initial, prm.n_hypotheses), np.random.default_rng([seed, 0]))
    r2 = np.float32(r * r)

    def block(s, rng):
        q = qidx[s]
        off = offsets[:, level[s]]
        idx = off + q
        qx = Xp.take(idx)
        qx -= Xp[q]
        qy = Yp.take(idx)
        qy -= Yp[q]
        qz = Zp.take(idx)
        qz -= Zp[q]
        d2 = qx * qx
        d2 += qy * qy
        d2 += qz * qz
        ok = (d2 <= r2) & (off != 0)  # NaN compares False: missing pixels drop out
        return _ransac_share(qx, qy, qz, ok, np.float32(d), prm, triples, rng)

    out[vi, ui] = _run_blocks(qidx.size, prm, seed, block)
    return out


def planarity_points(points, r_m: float, d_m: float, *, params: PlanarityParams | None = None,
                     seed: int = 0) -> np.ndarray:
    """Planarity of every point of an unorganised cloud (Open3D fixed-radius search).

    All neighbours within ``r_m`` come from ``o3d.core.nns`` fixed-radius search; ``params.n_neighbours``
    of them are drawn per point by stratified sampling over the distance-sorted list (uniform over
    the ball, all of them when there are fewer), the query itself excluded. Memory grows with the total
    number of neighbours, so this suits clouds up to some 10^5 points at moderate density; use
    :func:`planarity_grid` for depth-map clouds.

    Parameters
    ----------
    points : (N, 3) float, metres, finite
    r_m, d_m : float, metres
    params : PlanarityParams, optional
    seed : int

    Returns
    -------
    (N,) float32 in [0, 1]
    """
    r, d = _check_rd(r_m, d_m)
    prm = params or PlanarityParams()
    seed = _check_seed(seed)
    p = np.asarray(points, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points contains non-finite coordinates; filter them first")
    N = p.shape[0]
    if N == 0:
        return np.zeros(0, np.float32)
    K = prm.n_neighbours
    t = o3d.core.Tensor(np.ascontiguousarray(p))
    nns = o3d.core.nns.NearestNeighborSearch(t)
    nns.fixed_radius_index(r)
    res = [x.numpy() for x in nns.fixed_radius_search(t, r, sort=True)]
    # the order of (indices, splits, distances) differs between Open3D releases: tell them apart
    ints = [x for x in res if np.issubdtype(x.dtype, np.integer)]
    splits = next(x for x in ints if x.shape[0] == N + 1 and x[0] == 0 and x[-1] == max(y.shape[0] for y in ints))
    nbr = next(x for x in ints if x is not splits).astype(np.intp)
    start, count = splits[:-1].astype(np.intp), np.diff(splits).astype(np.intp)

    triples = _initial_triples(spiral_pattern(K), min(prm.n_initial, prm.n_hypotheses),
                               np.random.default_rng([seed, 0]))
    j = np.arange(K)[:, None]

    def block(sl, rng):
        st, cn = start[sl][None], count[sl][None]
        rank = np.floor((j + rng.random((K, st.shape[1]))) / K * cn).astype(np.intp)  # stratified ranks
        rank = np.minimum(rank, np.maximum(cn - 1, 0))
        distinct = np.ones(rank.shape, bool)
        distinct[1:] = rank[1:] != rank[:-1]
        idx = nbr[np.minimum(st + rank, nbr.shape[0] - 1)] if nbr.size else np.zeros(rank.shape, np.intp)
        own = np.arange(sl.start, sl.stop)[None]
        ok = (cn > 0) & distinct & (idx != own)
        q = p[idx] - p[own[0]][None]
        return _ransac_share(np.ascontiguousarray(q[..., 0]), np.ascontiguousarray(q[..., 1]),
                             np.ascontiguousarray(q[..., 2]), ok, np.float32(d), prm, triples, rng)

    return _run_blocks(N, prm, seed, block)
