"""The study's error measures.

Inputs and outputs are in metres; reports convert to millimetres. Notation follows the thesis (F. Čacký,
"Creation of 3D model using common depth sensors and its limitations", bachelor's thesis, Czech Technical
University in Prague, 2022, sections 3.3-3.7): E_r sphere radius, E_s sphere spacing, E_d distance, E_f flat
form, E_p concave profile, E_m multi-view fusion; plus the Pepper paper's planarity, distance-to-truth RMSE
and density (Bauer et al. 2019, IEEE Access 7, section V).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .._optional import open3d as o3d
from .fits import (
    PlaneFit,
    SphereFit,
    _as_points,
    _check_count,
    _check_positive,
    _check_rng,
    _plane_hypotheses,
    fit_plane_lmeds,
    fit_plane_lsq,
    fit_plane_ransac,
)
from .registration import IcpResult, apply_transform, icp

__all__ = [
    "FlatFormResult",
    "ConcaveProfileResult",
    "DistanceStats",
    "sphere_radius_error",
    "sphere_spacing_error",
    "distance_error",
    "flat_form_error",
    "concave_profile_error",
    "points_in_polygon",
    "sample_mesh_surface",
    "point_to_mesh_distance",
    "multiview_fusion_error",
    "register_to_mesh",
    "planarity_rmse",
    "plane_rmse_to_truth",
    "density",
    "subpixel_rms",
]


# --------------------------------------------------------------------------- helpers


def _pair_distances(centres: np.ndarray) -> np.ndarray:
    """Distances between all pairs i < j of (K, 3) centres, (K*(K-1)/2,) in row-major pair order."""
    i, j = np.triu_indices(centres.shape[0], k=1)
    return np.linalg.norm(centres[i] - centres[j], axis=1)


def _robust_sigma(values: np.ndarray) -> float:
    """1.4826 * median absolute deviation."""
    return float(1.4826 * np.median(np.abs(values - np.median(values))))


@dataclass(frozen=True)
class DistanceStats:
    """Summary of non-negative per-point errors (metres), with box-plot figures.

    Attributes
    ----------
    mean_m, std_m, rmse_m : float, metres
    quartiles_m : (3,) float64, metres
        25th, 50th and 75th percentiles.
    max_m : float, metres
    n_points : int
    """

    mean_m: float
    std_m: float
    rmse_m: float
    quartiles_m: np.ndarray
    max_m: float
    n_points: int

    @classmethod
    def of(cls, errors: np.ndarray) -> DistanceStats:
        errors = np.asarray(errors, dtype=np.float64).ravel()
        if errors.size == 0:
            raise ValueError("DistanceStats.of needs at least one distance, got none")
        q = np.percentile(errors, [25.0, 50.0, 75.0])
        q.setflags(write=False)
        return cls(
            mean_m=float(np.mean(errors)),
            std_m=float(np.std(errors)),
            rmse_m=float(np.sqrt(np.mean(errors**2))),
            quartiles_m=q,
            max_m=float(np.max(errors)),
            n_points=int(errors.shape[0]),
        )

    @property
    def median_m(self) -> float:
        return float(self.quartiles_m[1])


# --------------------------------------------------------------------------- spheres


def sphere_radius_error(fits, true_radii) -> float:
    """Sphere shape error E_r: mean ``|R_true - R_fit|`` over the spheres of a shot.

    Parameters
    ----------
    fits : sequence of SphereFit, or (K,) float64 fitted radii in metres
    true_radii : float or (K,) float64, metres

    Returns
    -------
    float, metres

    Raises
    ------
    ValueError
        Empty input, a missing fit (None), mismatched lengths or non-finite/non-positive radii.
    """
    if isinstance(fits, SphereFit):
        fits = [fits]
    if isinstance(fits, Sequence) and any(f is None for f in fits):
        raise ValueError("fits contains None (a failed sphere fit); drop it or report the failure")
    fitted = np.array([f.radius_m if isinstance(f, SphereFit) else f for f in fits], dtype=np.float64).ravel()
    if fitted.size == 0:
        raise ValueError("fits is empty")
    true = np.asarray(true_radii, dtype=np.float64)
    true = np.full(fitted.shape, float(true)) if true.ndim == 0 else true.ravel()
    if true.shape != fitted.shape:
        raise ValueError(f"true_radii has {true.size} values for {fitted.size} fits")
    if not (np.all(np.isfinite(fitted)) and np.all(np.isfinite(true)) and np.all(true > 0) and np.all(fitted > 0)):
        raise ValueError("radii must be finite and positive (fitted and true)")
    return float(np.mean(np.abs(true - fitted)))


def sphere_spacing_error(fitted_centres, true_centres) -> float:
    """Sphere spacing error E_s: mean over pairs i < j of ``|d_true(i,j) - d_fit(i,j)|``.

    Parameters
    ----------
    fitted_centres, true_centres : (K, 3) float64, metres, K >= 2, same sphere order

    Returns
    -------
    float, metres
    """
    fit = _as_points(fitted_centres, "fitted_centres", min_points=2)
    true = _as_points(true_centres, "true_centres", min_points=2)
    if fit.shape != true.shape:
        raise ValueError(f"fitted_centres {fit.shape} and true_centres {true.shape} differ in shape")
    return float(np.mean(np.abs(_pair_distances(true) - _pair_distances(fit))))


# --------------------------------------------------------------------------- planes


def distance_error(points_cam, true_distance_m: float) -> float:
    """Distance estimation error E_d: mean of ``d - z`` over the ROI points (signed).

    Positive when the sensor reads too short, negative when it overestimates the distance.

    Parameters
    ----------
    points_cam : (N, 3) float64, metres, camera frame (z forward)
    true_distance_m : float, metres

    Returns
    -------
    float, metres
    """
    p = _as_points(points_cam, "points_cam", min_points=1)
    d = _check_positive(true_distance_m, "true_distance_m")
    return float(d - np.mean(p[:, 2]))


@dataclass(frozen=True)
class FlatFormResult:
    """Outcome of :func:`flat_form_error`.

    Attributes
    ----------
    mean_abs_m : float, metres
        E_f, the mean absolute distance of all points to the best-fit plane.
    stats : DistanceStats
        Spread of the absolute distances (std, quartiles, max) for box plots.
    residuals_m : (N,) float64, metres
        Signed distances of every point (measured as ``along`` says).
    fit : PlaneFit
    threshold_m : float, metres
        RANSAC inlier threshold that was used.
    """

    mean_abs_m: float
    stats: DistanceStats
    residuals_m: np.ndarray
    fit: PlaneFit
    threshold_m: float

    @property
    def std_m(self) -> float:
        return self.stats.std_m

    @property
    def quartiles_m(self) -> np.ndarray:
        return self.stats.quartiles_m


def flat_form_error(
    points,
    rng,
    threshold_m: float | None = None,
    iterations: int = 500,
    along: str = "normal",
) -> FlatFormResult:
    """Flat-form distortion error E_f: mean absolute distance to the best-fit plane.

    The plane comes from :func:`fit_plane_ransac` (RANSAC, then least squares on the inliers);
    the error is averaged over ALL points, so outliers count against the sensor.

    Parameters
    ----------
    points : (N, 3) float64, metres, N >= 3
    rng : numpy.random.Generator
    threshold_m : float, metres, optional
        RANSAC inlier threshold. Default: 3 robust sigmas (1.4826 MAD) of the residuals to a
        least-median-of-squares plane (:func:`~simsensors.metrology.fits.fit_plane_lmeds`, ``iterations``
        hypotheses, same ``rng``), at least 1 micrometre. A plain least-squares plane would not do: a far
        cluster tilts it, and with 1 % of a board's points read 2-3 m behind (the D415 census matcher at
        3 m) it gave a 0.67 m threshold, RANSAC then took a plane through the board's edge and E_f read
        149 mm instead of about 11 mm (``tests/metrology/test_measures.py::
        test_flat_form_error_default_threshold_survives_a_far_cluster``).
    iterations : int
        RANSAC hypotheses.
    along : {"normal", "z"}
        ``"normal"``: perpendicular distance. ``"z"``: distance along the z axis,
        ``|z - Z(x, y)|`` as in the thesis' formula (equal to the former divided by ``|n_z|``).

    Returns
    -------
    FlatFormResult
    """
    p = _as_points(points, min_points=3)
    rng = _check_rng(rng)
    if along not in ("normal", "z"):
        raise ValueError(f"along must be 'normal' or 'z', got {along!r}")
    if threshold_m is None:
        threshold_m = max(3.0 * _robust_sigma(fit_plane_lmeds(p, iterations, rng).residuals_m), 1e-6)
    fit = fit_plane_ransac(p, threshold_m, iterations, rng)
    residuals = fit.residuals_m
    if along == "z":
        nz = abs(float(fit.normal[2]))
        if nz < 1e-6:
            raise ValueError("the fitted plane contains the z axis; distance along z is undefined")
        residuals = residuals / nz
    residuals = np.array(residuals)
    residuals.setflags(write=False)
    abs_r = np.abs(residuals)
    return FlatFormResult(float(abs_r.mean()), DistanceStats.of(abs_r), residuals, fit, float(threshold_m))


def _best_trial_rmse(p: np.ndarray, trials: int, rng: np.random.Generator) -> float:
    """Smallest RMSE of all points over ``trials`` random 3-point planes, evaluated in O(N + trials).

    For a unit normal n and offset d, mean((n.p - d)^2) = n^T C n + (n.mu - d)^2 with mu the
    centroid and C the covariance of the points.
    """
    mu = p.mean(axis=0)
    q = p - mu
    cov = q.T @ q / p.shape[0]
    idx = rng.integers(0, p.shape[0], size=(trials, 3))
    normals, offsets, valid = _plane_hypotheses(p, idx)
    if not np.any(valid):
        raise ValueError("planarity_rmse: every 3-point trial was degenerate")
    n, d = normals[valid], offsets[valid]
    ms = np.einsum("ki,ij,kj->k", n, cov, n) + (n @ mu - d) ** 2
    return float(np.sqrt(max(float(ms.min()), 0.0)))


def planarity_rmse(points, trials: int, rng, refine: bool = True) -> float:
    """Pepper planarity: RMSE of all points to the best plane (infinite inlier threshold).

    ``trials`` random 3-point planes are scored by the RMSE over all points (in closed form from
    the point moments, so cost does not grow with points x trials); the best one is then refined
    by least squares over all points. With ``refine`` (default) the result therefore equals the
    total-least-squares plane RMSE, the minimum the trials approach; ``refine=False`` returns
    the best trial itself, as the paper describes (60000 trials).

    Parameters
    ----------
    points : (N, 3) float64, metres, N >= 3
    trials : int
    rng : numpy.random.Generator
    refine : bool

    Returns
    -------
    float, metres
    """
    p = _as_points(points, min_points=3)
    n_trials = _check_count(trials, "trials")
    rng = _check_rng(rng)
    best = _best_trial_rmse(p, n_trials, rng)
    if not refine:
        return best
    return min(best, fit_plane_lsq(p).rmse_m)


def plane_rmse_to_truth(points, normal, offset_m: float) -> float:
    """RMSE of the points to the TRUE plane ``normal . x = offset_m`` (Pepper distance precision).

    Parameters
    ----------
    points : (N, 3) float64, metres
    normal : (3,) float64, any non-zero length (normalised here together with the offset)
    offset_m : float, metres

    Returns
    -------
    float, metres
    """
    p = _as_points(points, min_points=1)
    n = np.asarray(normal, dtype=np.float64)
    if n.shape != (3,) or not np.all(np.isfinite(n)):
        raise ValueError(f"normal must be a finite (3,) vector, got shape {n.shape}")
    length = float(np.linalg.norm(n))
    if length == 0.0:
        raise ValueError("normal must be non-zero")
    if not np.isfinite(offset_m):
        raise ValueError("offset_m must be finite")
    r = (p @ n - float(offset_m)) / length
    return float(np.sqrt(np.mean(r * r)))


def density(depth_m) -> float:
    """Share of valid depth values (finite and > 0) over all pixels of the map.

    Parameters
    ----------
    depth_m : array_like of any shape, metres (NaN, inf, 0 or negative mark missing depth)

    Returns
    -------
    float in [0, 1]
    """
    if depth_m is None:
        raise ValueError("depth_m is None: expected a depth map")
    d = np.asarray(depth_m, dtype=np.float64)
    if d.size == 0:
        raise ValueError("depth_m is empty")
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(d) & (d > 0)
    return float(np.count_nonzero(valid) / d.size)


def subpixel_rms(depth_m, fx_px: float, baseline_m: float, roi_fraction: float = 0.2) -> dict:
    """Stereo "subpixel RMS" of a depth map of a flat target, as Intel's Depth Quality Tool reports it.

    A plane ``z = a u + b v + c`` is fitted by least squares to the valid depth of a central ROI
    (``roi_fraction`` of the image width and height); the depth RMS about it becomes a disparity RMS by the
    stereo noise model ``rms_z = z^2 s / (f b)`` (Intel, "Tuning depth cameras for best performance").

    Parameters
    ----------
    depth_m : (H, W) z-depth in metres, NaN (or <= 0) invalid
    fx_px, baseline_m : focal length (px) and stereo baseline (m)
    roi_fraction : side of the central ROI as a share of the image sides, in (0, 1]

    Returns
    -------
    dict with ``subpixel_rms_px``, ``depth_rms_m``, ``mean_z_m`` and ``valid_share`` (of the ROI)
    """
    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth_m must be (H, W), got shape {d.shape}")
    if not 0 < roi_fraction <= 1:
        raise ValueError(f"roi_fraction must be in (0, 1], got {roi_fraction}")
    fx_px, baseline_m = _check_positive(fx_px, "fx_px"), _check_positive(baseline_m, "baseline_m")
    h, w = d.shape
    hh, hw = max(1, int(round(h * roi_fraction / 2))), max(1, int(round(w * roi_fraction / 2)))
    cy, cx = h // 2, w // 2
    z = d[cy - hh:cy + hh, cx - hw:cx + hw]
    vv, uu = np.mgrid[cy - hh:cy + hh, cx - hw:cx + hw]
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(z) & (z > 0)
    if ok.sum() < 10:
        raise ValueError(f"fewer than 10 valid depth values in the central ROI ({int(ok.sum())})")
    A = np.c_[uu[ok], vv[ok], np.ones(int(ok.sum()))]
    coef, *_ = np.linalg.lstsq(A, z[ok], rcond=None)
    rms = float(np.sqrt(np.mean((z[ok] - A @ coef) ** 2)))
    zm = float(np.mean(z[ok]))
    return {"subpixel_rms_px": rms * fx_px * baseline_m / zm ** 2, "depth_rms_m": rms, "mean_z_m": zm,
            "valid_share": float(ok.mean())}


# --------------------------------------------------------------------------- concave profile


def points_in_polygon(xy, polygon) -> np.ndarray:
    """Even-odd test of (M, 2) points against a simple polygon (K, 2); returns (M,) bool."""
    pts = np.asarray(xy, dtype=np.float64)
    poly = np.asarray(polygon, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"xy must have shape (M, 2), got {pts.shape}")
    if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3 or not np.all(np.isfinite(poly)):
        raise ValueError(f"polygon must be a finite (K, 2) array with K >= 3, got {poly.shape}")
    x, y = pts[:, 0], pts[:, 1]
    inside = np.zeros(pts.shape[0], dtype=bool)
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0)):
        if y0 == y1:
            continue
        crosses = (y0 > y) != (y1 > y)
        x_at = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (x < x_at)
    return inside


@dataclass(frozen=True)
class ConcaveProfileResult:
    """Outcome of :func:`concave_profile_error`.

    Attributes
    ----------
    mean_m : float, metres
        E_p.
    stats : DistanceStats
    errors_m : (M,) float64, metres
        3-D distance of each scanned pocket point to the model point nearest in (x, y).
    in_pocket : (N,) bool
        Which scan points (after registration) fell inside the pocket.
    registered_scan_m : (N, 3) float64, metres
        Scan points in the model frame.
    registration : IcpResult or None
    """

    mean_m: float
    stats: DistanceStats
    errors_m: np.ndarray
    in_pocket: np.ndarray
    registered_scan_m: np.ndarray
    registration: IcpResult | None


def concave_profile_error(
    scan_top_points,
    model_top_points,
    pocket: Callable[[np.ndarray], np.ndarray] | np.ndarray,
    *,
    register: bool = True,
    init=None,
    max_corr_m: float = 0.005,
    icp_method: str = "point_to_point",
    max_iter: int = 50,
    dense_limit: bool = False,
) -> ConcaveProfileResult:
    """Concave profile error E_p of a cut-out.

    The scan of the top face (including the pocket) is registered to the model's top face by
    ICP; for each registered scan point inside the pocket outline (x-y in the model frame) the
    model point nearest in (x, y) is found, and the error is the 3-D distance to it.

    Every scan point whose registered (x, y) lies inside the outline counts, whatever its height:
    floor points, wall points and mixed (flying) pixels between the top face and the floor alike;
    that is the thesis' definition, and it is how a sensor that blurs a narrow pocket shows a large
    E_p. With a finite model sampling the 3-D distance also contains the (x, y) gap to the nearest
    sample (on average about 0.38 x the spacing for a square grid); ``dense_limit=True`` takes the
    definition's limit for an infinitely dense model instead: the model point directly at the scan
    point's (x, y), whose height is that of the nearest sample, so the error is the height difference.

    Registration: the model is a height field seen from above, so nearest-neighbour ICP pins the
    height and the tilt of the scan but hardly an in-plane shift (top-face and floor points match
    the model point straight below them; the pocket's edges give almost no lateral pull). A scan that
    starts laterally displaced stays so, and the points it moves across the outline count as well.

    Parameters
    ----------
    scan_top_points : (N, 3) float64, metres
    model_top_points : (M, 3) float64, metres
        Dense sampling of the model's top face and pocket, bottom face parallel to x-y.
    pocket : callable or (K, 2) float64
        ``pocket(xy) -> bool mask`` for (P, 2) x-y coordinates in metres, or the outline polygon.
    register : bool
        Run ICP (``False``: the scan is already in the model frame, ``init`` still applied).
    init : (4, 4) float64, optional
        Initial scan -> model transform.
    max_corr_m, icp_method, max_iter
        Passed to :func:`icp`.
    dense_limit : bool
        Height difference to the nearest-in-(x, y) model point instead of the 3-D distance (see above).

    Returns
    -------
    ConcaveProfileResult

    Raises
    ------
    ValueError
        Bad shapes, or no scan point inside the pocket.
    """
    scan = _as_points(scan_top_points, "scan_top_points", min_points=3)
    model = _as_points(model_top_points, "model_top_points", min_points=3)
    if callable(pocket):
        mask_fn = pocket
    else:
        polygon = np.asarray(pocket, dtype=np.float64)

        def mask_fn(xy):
            return points_in_polygon(xy, polygon)

    registration = None
    T = np.eye(4) if init is None else init
    if register:
        registration = icp(scan, model, icp_method, max_corr_m=max_corr_m, init=init, max_iter=max_iter)
        T = registration.T
    moved = apply_transform(T, scan)
    inside = np.array(mask_fn(moved[:, :2]), dtype=bool)
    if inside.shape != (scan.shape[0],):
        raise ValueError(f"pocket mask must return ({scan.shape[0]},) booleans, got {inside.shape}")
    if not np.any(inside):
        raise ValueError("no scanned point lies inside the pocket outline")
    _, nearest = cKDTree(model[:, :2]).query(moved[inside, :2])
    if dense_limit:
        errors = np.abs(moved[inside, 2] - model[nearest, 2])
    else:
        errors = np.linalg.norm(moved[inside] - model[nearest], axis=1)
    for a in (errors, inside, moved):
        a.setflags(write=False)
    return ConcaveProfileResult(float(errors.mean()), DistanceStats.of(errors), errors, inside, moved, registration)


# --------------------------------------------------------------------------- multi-view fusion


def _as_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    v = _as_points(vertices, "mesh_vertices", min_points=3)
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise ValueError(f"mesh_faces must have shape (F, 3) with F >= 1, got {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        raise ValueError("mesh_faces must hold integer vertex indices")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise ValueError("mesh_faces index vertices out of range")
    return v, f.astype(np.int64)


def sample_mesh_surface(vertices, faces, n_samples: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Uniform area-weighted random samples on a triangle mesh.

    Parameters
    ----------
    vertices : (V, 3) float64, metres
    faces : (F, 3) int
    n_samples : int
    rng : numpy.random.Generator

    Returns
    -------
    points : (n_samples, 3) float64, metres
    normals : (n_samples, 3) float64
        Unit face normals (winding order) of the sampled triangles.
    """
    v, f = _as_mesh(vertices, faces)
    n = _check_count(n_samples, "n_samples")
    rng = _check_rng(rng)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cross, axis=1)
    total = area2.sum()
    if not total > 0:
        raise ValueError("mesh has zero surface area")
    tri = rng.choice(f.shape[0], size=n, p=area2 / total)
    u, w = rng.random(n), rng.random(n)
    flip = u + w > 1.0
    u[flip], w[flip] = 1.0 - u[flip], 1.0 - w[flip]
    pts = a[tri] + u[:, None] * (b[tri] - a[tri]) + w[:, None] * (c[tri] - a[tri])
    normals = cross[tri] / np.where(area2[tri] > 0, area2[tri], 1.0)[:, None]
    return pts, normals


def point_to_mesh_distance(points, vertices, faces) -> np.ndarray:
    """Exact unsigned distance of each point to a triangle mesh (Open3D RaycastingScene, float32).

    Parameters
    ----------
    points : (N, 3) float64, metres
    vertices : (V, 3) float64, metres
    faces : (F, 3) int

    Returns
    -------
    (N,) float64, metres
    """
    p = _as_points(points, min_points=1)
    v, f = _as_mesh(vertices, faces)
    scene = o3d.t.geometry.RaycastingScene()
    # Shift to the mesh centroid so float32 keeps sub-micrometre resolution far from the origin.
    origin = v.mean(axis=0)
    scene.add_triangles(
        o3d.core.Tensor((v - origin).astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32))
    )
    d = scene.compute_distance(o3d.core.Tensor((p - origin).astype(np.float32)))
    return d.numpy().astype(np.float64)


def multiview_fusion_error(scan_points, mesh_vertices, mesh_faces, n_samples: int, rng) -> DistanceStats:
    """Multi-view fusion error E_m: mean distance of scan points to their nearest mesh sample.

    The reference mesh is sampled densely and uniformly (``n_samples`` points); each scan point
    is matched to its nearest sample (cKDTree). The scan must already be registered to the mesh
    (see :func:`register_to_mesh`). The sampling adds a small positive bias of the order of the
    sample spacing; :func:`point_to_mesh_distance` gives the exact distances for comparison.

    Parameters
    ----------
    scan_points : (N, 3) float64, metres
    mesh_vertices : (V, 3) float64, metres
    mesh_faces : (F, 3) int
    n_samples : int
    rng : numpy.random.Generator

    Returns
    -------
    DistanceStats
        ``mean_m`` is E_m.
    """
    scan = _as_points(scan_points, "scan_points", min_points=1)
    samples, _ = sample_mesh_surface(mesh_vertices, mesh_faces, n_samples, rng)
    dist, _ = cKDTree(samples).query(scan)
    return DistanceStats.of(dist)


def register_to_mesh(
    scan_points,
    mesh_vertices,
    mesh_faces,
    rng,
    *,
    max_corr_m: float = 0.005,
    init=None,
    n_samples: int = 100_000,
    method: str = "point_to_plane",
    max_iter: int = 50,
) -> IcpResult:
    """Register a scan to a reference mesh by ICP against a dense surface sampling.

    Point-to-plane uses the sampled triangles' normals.

    Parameters
    ----------
    scan_points : (N, 3) float64, metres
    mesh_vertices : (V, 3) float64, metres
    mesh_faces : (F, 3) int
    rng : numpy.random.Generator
        For the surface sampling.
    max_corr_m, init, method, max_iter
        Passed to :func:`icp`.
    n_samples : int

    Returns
    -------
    IcpResult
        ``T`` maps scan coordinates to mesh coordinates.
    """
    samples, normals = sample_mesh_surface(mesh_vertices, mesh_faces, n_samples, rng)
    return icp(
        scan_points,
        samples,
        method,
        max_corr_m=max_corr_m,
        init=init,
        max_iter=max_iter,
        target_normals=normals if method == "point_to_plane" else None,
    )
