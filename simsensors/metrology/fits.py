"""Least-squares and RANSAC fits of spheres and planes to point clouds.

All coordinates are in metres. The RANSAC fitters draw every random number from the
``numpy.random.Generator`` passed in, so a fit is reproducible from its seed. Hypotheses are
generated and scored in batches (no Python loop over points).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._optional import scipy_optimize

__all__ = [
    "SphereFit",
    "PlaneFit",
    "fit_sphere_lsq",
    "fit_sphere_ransac",
    "fit_plane_lsq",
    "fit_plane_ransac",
    "fit_plane_lmeds",
]

# Upper bound on the number of (hypothesis, point) residuals scored at once.
_SCORE_BLOCK = 1_000_000
# A minimal sample is degenerate when its normalised volume/area falls below this.
_DEGENERATE_REL = 1e-9


# --------------------------------------------------------------------------- validation


def _as_points(points, name: str = "points", min_points: int = 1) -> np.ndarray:
    """Return ``points`` as a C-contiguous (N, 3) float64 array or raise ValueError."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    if arr.shape[0] < min_points:
        raise ValueError(f"{name} needs at least {min_points} points, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite coordinates (NaN or inf); filter them first")
    return np.ascontiguousarray(arr)


def _check_rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"rng must be a numpy.random.Generator (e.g. numpy.random.default_rng(seed)), got {type(rng).__name__}"
        )
    return rng


def _check_positive(value, name: str, allow_inf: bool = False) -> float:
    v = float(value)
    if not (v > 0.0) or (np.isinf(v) and not allow_inf) or np.isnan(v):
        raise ValueError(f"{name} must be a positive {'' if allow_inf else 'finite '}number, got {value!r}")
    return v


def _check_count(value, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or int(value) != value or int(value) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class SphereFit:
    """A fitted sphere.

    Attributes
    ----------
    centre_m : (3,) float64, metres
    radius_m : float, metres
    residuals_m : (N,) float64, metres
        Signed radial residuals ``|p - c| - r`` of every input point (positive outside).
    inliers : (N,) bool
        Points used for the final least-squares refinement (all True for a plain LSQ fit).
    rmse_m : float, metres
        Root mean square of the residuals over the inliers.
    """

    centre_m: np.ndarray
    radius_m: float
    residuals_m: np.ndarray
    inliers: np.ndarray
    rmse_m: float

    @property
    def diameter_m(self) -> float:
        return 2.0 * self.radius_m

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    def distance(self, points) -> np.ndarray:
        """Signed radial distance of ``points`` (M, 3) to the sphere, (M,) metres (positive outside)."""
        p = _as_points(points)
        return np.linalg.norm(p - self.centre_m, axis=1) - self.radius_m


@dataclass(frozen=True)
class PlaneFit:
    """A fitted plane ``normal . x = offset_m``.

    Attributes
    ----------
    normal : (3,) float64, unit length
        Oriented so that ``offset_m >= 0`` (pointing away from the origin, i.e. along the viewing
        direction for a camera-frame cloud); a plane through the origin gets its largest-magnitude
        component positive.
    offset_m : float, metres
    residuals_m : (N,) float64, metres
        Signed distances ``normal . p - offset_m`` of every input point.
    inliers : (N,) bool
    rmse_m : float, metres
        Root mean square of the residuals over the inliers.
    """

    normal: np.ndarray
    offset_m: float
    residuals_m: np.ndarray
    inliers: np.ndarray
    rmse_m: float

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    def distance(self, points) -> np.ndarray:
        """Signed distance of ``points`` (M, 3) to the plane, (M,) metres."""
        p = _as_points(points)
        return p @ self.normal - self.offset_m


def _freeze(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.setflags(write=False)


def _make_sphere_fit(points: np.ndarray, centre, radius: float, inliers: np.ndarray) -> SphereFit:
    centre = np.array(centre, dtype=np.float64)
    residuals = np.linalg.norm(points - centre, axis=1) - radius
    inliers = np.array(inliers, dtype=bool)
    rmse = float(np.sqrt(np.mean(residuals[inliers] ** 2)))
    _freeze(centre, residuals, inliers)
    return SphereFit(centre, float(radius), residuals, inliers, rmse)


def _orient_plane(normal: np.ndarray, offset: float) -> tuple[np.ndarray, float]:
    normal = normal / np.linalg.norm(normal)
    scale = max(1.0, float(np.abs(offset)))
    if offset < -1e-12 * scale or (abs(offset) <= 1e-12 * scale and normal[np.argmax(np.abs(normal))] < 0):
        normal, offset = -normal, -offset
    return normal, float(offset)


def _make_plane_fit(points: np.ndarray, normal, offset: float, inliers: np.ndarray) -> PlaneFit:
    normal, offset = _orient_plane(np.array(normal, dtype=np.float64), float(offset))
    residuals = points @ normal - offset
    inliers = np.array(inliers, dtype=bool)
    rmse = float(np.sqrt(np.mean(residuals[inliers] ** 2)))
    _freeze(normal, residuals, inliers)
    return PlaneFit(normal, offset, residuals, inliers, rmse)


# --------------------------------------------------------------------------- spheres


def _sphere_algebraic(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Linear (Kasa) sphere fit; exact for noiseless data, used to start the geometric fit."""
    origin = points.mean(axis=0)
    q = points - origin
    scale = float(np.sqrt(np.mean(np.sum(q * q, axis=1))))
    if scale == 0.0:
        raise ValueError("points are all identical; a sphere cannot be fitted")
    q = q / scale
    # |q|^2 = 2 c.q + (r^2 - |c|^2)  ->  linear in (c, k)
    a = np.hstack([2.0 * q, np.ones((q.shape[0], 1))])
    b = np.sum(q * q, axis=1)
    sol, _, rank, sv = np.linalg.lstsq(a, b, rcond=None)
    if rank < 4 or sv[-1] < 1e-10 * sv[0]:
        raise ValueError("points are degenerate for a sphere fit (coplanar or collinear)")
    c = sol[:3]
    r2 = sol[3] + c @ c
    if not r2 > 0:
        raise ValueError("points are degenerate for a sphere fit (no real sphere)")
    return origin + scale * c, scale * float(np.sqrt(r2))


def _sphere_geometric(points: np.ndarray, centre0: np.ndarray, radius0: float) -> tuple[np.ndarray, float]:
    """Refine a sphere by minimising the geometric residuals ``|p - c| - r`` (scipy least_squares)."""
    origin = centre0.copy()
    scale = max(radius0, 1e-12)
    q = (points - origin) / scale

    def residual(x):
        return np.linalg.norm(q - x[:3], axis=1) - x[3]

    def jacobian(x):
        diff = q - x[:3]
        dist = np.linalg.norm(diff, axis=1)
        dist = np.where(dist > 0, dist, 1.0)
        return np.hstack([-diff / dist[:, None], -np.ones((q.shape[0], 1))])

    x0 = np.array([0.0, 0.0, 0.0, radius0 / scale])
    sol = scipy_optimize.least_squares(residual, x0, jac=jacobian, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    if not sol.success or not np.all(np.isfinite(sol.x)):
        raise ValueError(f"least-squares sphere refinement did not converge (scipy status {sol.status}: "
                         f"{sol.message})")
    return origin + scale * sol.x[:3], float(abs(sol.x[3]) * scale)


def fit_sphere_lsq(points) -> SphereFit:
    """Least-squares sphere through all points (geometric residuals).

    An algebraic fit provides the start, scipy ``least_squares`` (Levenberg-Marquardt, analytic
    Jacobian) minimises the sum of squared radial residuals.

    Parameters
    ----------
    points : (N, 3) float64, metres, N >= 4, not coplanar

    Returns
    -------
    SphereFit
        ``inliers`` is all True.

    Raises
    ------
    ValueError
        Wrong shape, fewer than 4 points, non-finite values, coplanar points, or a refinement that did not
        converge.

    A nearly flat patch (a cap whose sagitta is within the noise) has a least-squares sphere of any size:
    on 20 x 20 mm of a plane with 0.1 mm noise it is metres across. The fit returns that optimum; bound the
    radius where the object's size is known (:func:`fit_sphere_ransac`'s ``radius_range_m``, and the study
    refuses radii outside half to twice the true one).
    """
    p = _as_points(points, min_points=4)
    c0, r0 = _sphere_algebraic(p)
    c, r = _sphere_geometric(p, c0, r0)
    return _make_sphere_fit(p, c, r, np.ones(p.shape[0], dtype=bool))


def _sphere_hypotheses(p: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Spheres through 4-point samples ``idx`` (K, 4); returns centres (K,3), radii (K,), valid (K,)."""
    p0 = p[idx[:, 0]]
    q = p[idx[:, 1:]] - p0[:, None, :]  # (K, 3, 3), rows q1..q3
    # 2 q_i . c' = |q_i|^2 with c' = c - p0
    rhs = 0.5 * np.sum(q * q, axis=2)
    det = np.linalg.det(q)
    norms = np.prod(np.linalg.norm(q, axis=2), axis=1)
    valid = np.abs(det) > _DEGENERATE_REL * np.maximum(norms, 1e-300)
    qs = np.where(valid[:, None, None], q, np.eye(3))
    c_rel = np.linalg.solve(qs, rhs[..., None])[..., 0]
    return p0 + c_rel, np.linalg.norm(c_rel, axis=1), valid


def _count_and_cost(res: np.ndarray, thr: float, count_out: np.ndarray, cost_out: np.ndarray) -> None:
    """Score a (k, N) block of signed residuals in place: inlier counts and truncated cost.

    The cost ``sum(min(|r|, thr))`` orders hypotheses with equal counts by their summed inlier
    residual.
    """
    np.abs(res, out=res)
    count_out[:] = np.count_nonzero(res <= thr, axis=1)
    np.minimum(res, thr, out=res)
    cost_out[:] = res.sum(axis=1)


def _score_planes(p: np.ndarray, normals: np.ndarray, offsets: np.ndarray, thr: float):
    """Inlier count and truncated cost of K plane hypotheses, in blocks of (k, N)."""
    count = np.empty(offsets.shape[0], dtype=np.int64)
    cost = np.empty(offsets.shape[0])
    block = max(1, _SCORE_BLOCK // p.shape[0])
    pt = np.ascontiguousarray(p.T)
    for s in range(0, offsets.shape[0], block):
        res = normals[s : s + block] @ pt
        res -= offsets[s : s + block, None]
        _count_and_cost(res, thr, count[s : s + block], cost[s : s + block])
    return count, cost


def _score_spheres(p: np.ndarray, centres: np.ndarray, radii: np.ndarray, thr: float):
    """Inlier count and truncated cost of K sphere hypotheses, in blocks of (k, N)."""
    origin = p.mean(axis=0)
    q = p - origin
    c = centres - origin
    q2 = np.sum(q * q, axis=1)[None, :]
    qt = np.ascontiguousarray(q.T)
    count = np.empty(radii.shape[0], dtype=np.int64)
    cost = np.empty(radii.shape[0])
    block = max(1, _SCORE_BLOCK // p.shape[0])
    for s in range(0, radii.shape[0], block):
        cb = c[s : s + block]
        res = cb @ qt  # (k, N)
        res *= -2.0
        res += q2
        res += np.sum(cb * cb, axis=1)[:, None]
        np.maximum(res, 0.0, out=res)
        np.sqrt(res, out=res)
        res -= radii[s : s + block, None]
        _count_and_cost(res, thr, count[s : s + block], cost[s : s + block])
    return count, cost


def _best_hypothesis(count: np.ndarray, cost: np.ndarray) -> int:
    """Most inliers; ties broken by the lower truncated cost."""
    best = np.flatnonzero(count == count.max())
    return int(best[np.argmin(cost[best])])


def _refine(refit, within, model, min_points: int, rounds: int = 3):
    """Alternate least-squares refits and inlier re-selection.

    Returns the final model and the inlier mask it was fitted on. ``refit(mask)`` may raise
    ValueError on a degenerate subset, in which case the previous model is kept.
    """
    inliers = within(model)
    used = None
    for _ in range(rounds):
        if np.count_nonzero(inliers) < min_points:
            break
        try:
            candidate = refit(inliers)
        except ValueError:
            break
        model, used = candidate, inliers
        new_inliers = within(model)
        if np.array_equal(new_inliers, inliers):
            break
        inliers = new_inliers
    if used is None:  # refinement impossible: report the hypothesis' own inliers
        used = within(model)
    return model, used


def fit_sphere_ransac(points, threshold_m: float, iterations: int, rng, radius_range_m=None) -> SphereFit:
    """RANSAC sphere fit refined by geometric least squares on the inliers.

    ``iterations`` minimal 4-point samples are drawn at once; each hypothesis is scored by the
    number of points within ``threshold_m`` of its surface (ties: smallest summed inlier
    residual). The winner's inliers are refitted with :func:`fit_sphere_lsq`, the inlier set is
    re-evaluated against the refined sphere and refitted once more.

    Parameters
    ----------
    points : (N, 3) float64, metres, N >= 4
    threshold_m : float, metres
        Inlier band half-width on the radial residual.
    iterations : int
        Number of random hypotheses.
    rng : numpy.random.Generator
    radius_range_m : (float, float), optional
        Hypotheses with radii outside ``[r_min, r_max]`` are discarded.

    Returns
    -------
    SphereFit
        ``inliers`` marks the points within ``threshold_m`` of the refined sphere that were used
        for the last refinement.

    Raises
    ------
    ValueError
        Bad shapes or parameters, or no valid hypothesis (e.g. every sample degenerate or outside
        ``radius_range_m``).
    TypeError
        ``rng`` is not a Generator.
    """
    p = _as_points(points, min_points=4)
    thr = _check_positive(threshold_m, "threshold_m")
    n_iter = _check_count(iterations, "iterations")
    rng = _check_rng(rng)
    if radius_range_m is not None:
        r_lo, r_hi = (float(v) for v in radius_range_m)
        if not (0.0 <= r_lo < r_hi):
            raise ValueError(f"radius_range_m must be (min, max) with 0 <= min < max, got {radius_range_m!r}")

    idx = rng.integers(0, p.shape[0], size=(n_iter, 4))
    centres, radii, valid = _sphere_hypotheses(p, idx)
    if radius_range_m is not None:
        valid &= (radii >= r_lo) & (radii <= r_hi)
    if not np.any(valid):
        raise ValueError("RANSAC found no valid sphere hypothesis (degenerate samples or radius_range_m)")
    centres, radii = centres[valid], radii[valid]

    count, cost = _score_spheres(p, centres, radii, thr)
    k = _best_hypothesis(count, cost)
    centre, radius = centres[k], radii[k]

    def refit(mask):
        sub = p[mask]
        try:
            c0, r0 = _sphere_algebraic(sub)
        except ValueError:
            c0, r0 = centre, radius
        return _sphere_geometric(sub, c0, r0)

    def within(model):
        return np.abs(np.linalg.norm(p - model[0], axis=1) - model[1]) <= thr

    (centre, radius), inliers = _refine(refit, within, (centre, radius), min_points=4)
    return _make_sphere_fit(p, centre, radius, inliers)


# --------------------------------------------------------------------------- planes


def _plane_svd(points: np.ndarray) -> tuple[np.ndarray, float]:
    centroid = points.mean(axis=0)
    q = points - centroid
    _, sv, vt = np.linalg.svd(q, full_matrices=False)
    if sv.shape[0] < 3 or sv[1] <= 1e-12 * max(sv[0], 1e-300):
        raise ValueError("points are degenerate for a plane fit (collinear or identical)")
    normal = vt[2]
    return normal, float(normal @ centroid)


def fit_plane_lsq(points) -> PlaneFit:
    """Total-least-squares plane (SVD of the centred points).

    Parameters
    ----------
    points : (N, 3) float64, metres, N >= 3, not collinear

    Returns
    -------
    PlaneFit
        ``inliers`` is all True.

    Raises
    ------
    ValueError
        Wrong shape, fewer than 3 points, non-finite values, or collinear points.
    """
    p = _as_points(points, min_points=3)
    n, d = _plane_svd(p)
    return _make_plane_fit(p, n, d, np.ones(p.shape[0], dtype=bool))


def _plane_hypotheses(p: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Planes through 3-point samples ``idx`` (K, 3); returns unit normals (K,3), offsets (K,), valid (K,)."""
    p0 = p[idx[:, 0]]
    e1 = p[idx[:, 1]] - p0
    e2 = p[idx[:, 2]] - p0
    n = np.cross(e1, e2)
    area = np.linalg.norm(n, axis=1)
    ref = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    valid = area > _DEGENERATE_REL * np.maximum(ref, 1e-300)
    n = n / np.where(valid, area, 1.0)[:, None]
    return n, np.sum(n * p0, axis=1), valid


def _sampled_planes(p: np.ndarray, n_iter: int, rng, method: str) -> tuple[np.ndarray, np.ndarray]:
    """Planes through ``n_iter`` random 3-point samples of ``p``, degenerate ones dropped: (normals, offsets)."""
    normals, offsets, valid = _plane_hypotheses(p, rng.integers(0, p.shape[0], size=(n_iter, 3)))
    if not np.any(valid):
        raise ValueError(f"{method} found no valid plane hypothesis (all samples degenerate)")
    return normals[valid], offsets[valid]


def fit_plane_ransac(points, threshold_m: float, iterations: int, rng) -> PlaneFit:
    """RANSAC plane fit refined by total least squares on the inliers.

    ``iterations`` 3-point samples are drawn at once and scored in batch by their number of
    points within ``threshold_m`` (ties: smallest summed inlier distance). The winner's inliers
    are refitted by SVD, the inlier set re-evaluated and refitted once more.

    Parameters
    ----------
    points : (N, 3) float64, metres, N >= 3
    threshold_m : float, metres
    iterations : int
    rng : numpy.random.Generator

    Returns
    -------
    PlaneFit

    Raises
    ------
    ValueError
        Bad shapes or parameters, or every sample degenerate.
    TypeError
        ``rng`` is not a Generator.
    """
    p = _as_points(points, min_points=3)
    thr = _check_positive(threshold_m, "threshold_m")
    n_iter = _check_count(iterations, "iterations")
    rng = _check_rng(rng)

    normals, offsets = _sampled_planes(p, n_iter, rng, "RANSAC")

    count, cost = _score_planes(p, normals, offsets, thr)
    k = _best_hypothesis(count, cost)
    normal, offset = normals[k], offsets[k]

    def refit(mask):
        return _plane_svd(p[mask])

    def within(model):
        return np.abs(p @ model[0] - model[1]) <= thr

    (normal, offset), inliers = _refine(refit, within, (normal, offset), min_points=3)
    return _make_plane_fit(p, normal, offset, inliers)


def fit_plane_lmeds(points, iterations: int, rng, max_points: int = 20_000) -> PlaneFit:
    """Least-median-of-squares plane (Rousseeuw 1984): of ``iterations`` 3-point planes, the one whose
    median absolute residual is smallest. It needs no inlier threshold and stays on the bulk of the points
    while up to half of them are outliers, so its residuals give a noise scale that a far cluster does not
    inflate (a least-squares plane tilts towards it).

    Parameters
    ----------
    points : (N, 3) float64, metres, N >= 3
    iterations : int, hypotheses
    rng : numpy.random.Generator
    max_points : int, the medians are taken over a random subset of at most this many points (the plane's
        residuals are then evaluated on all points)

    Returns
    -------
    PlaneFit
        No least-squares refit; ``inliers`` are the points within 2.5 robust sigmas of it (sigma = 1.4826
        x the median absolute residual, Rousseeuw & Leroy 1987).

    Raises
    ------
    ValueError
        Bad shapes or parameters, or every sample degenerate.
    TypeError
        ``rng`` is not a Generator.
    """
    p = _as_points(points, min_points=3)
    n_iter = _check_count(iterations, "iterations")
    rng = _check_rng(rng)
    m = _check_count(max_points, "max_points")
    normals, offsets = _sampled_planes(p, n_iter, rng, "LMedS")
    q = p if p.shape[0] <= m else p[rng.choice(p.shape[0], size=m, replace=False)]
    med = np.empty(normals.shape[0])
    step = max(1, _SCORE_BLOCK // q.shape[0])
    for a in range(0, normals.shape[0], step):
        r = np.abs(q @ normals[a:a + step].T - offsets[a:a + step])
        med[a:a + step] = np.median(r, axis=0)
    k = int(np.argmin(med))
    normal, offset = normals[k], offsets[k]
    # robust scale, floored at rounding level: on noiseless or depth-quantised points the median residual is
    # ~1e-16 m (or 0) and 2.5 sigma would cut inside the rounding noise, dropping half the exact points
    floor = 1e-12 * max(1.0, abs(float(offset)), float(np.ptp(p, axis=0).max()))
    sigma = max(1.4826 * med[k], floor)
    inliers = np.abs(p @ normal - offset) <= 2.5 * sigma
    return _make_plane_fit(p, normal, offset, inliers)
