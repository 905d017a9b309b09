"""Rigid and similarity registration of point clouds.

* :func:`icp` wraps Open3D's point-to-point / point-to-plane ICP.
* :func:`similarity_from_correspondences` is the closed-form Umeyama (1991) SVD solution for
  rotation, translation and scale between paired points.
* :func:`scaled_icp` alternates nearest-neighbour matching (scipy ``cKDTree``) with that closed
  form, so it solves rotation, translation AND scale (used to align monocular depth, whose scale
  is unknown, to a metric cloud).

Transforms are 4x4 homogeneous matrices mapping source coordinates to target coordinates
(``x_target = T @ [x_source, 1]``), metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from .._optional import open3d as o3d
from ..geometry import rigid_transform_problem
from .fits import _as_points, _check_count, _check_positive

__all__ = [
    "IcpResult",
    "Similarity",
    "ScaledIcpResult",
    "icp",
    "similarity_from_correspondences",
    "scaled_icp",
    "apply_transform",
]

_ICP_METHODS = ("point_to_plane", "point_to_point")


def _reg():
    """Open3D's registration module (Open3D loads on first use)."""
    return o3d.pipelines.registration


# --------------------------------------------------------------------------- helpers


def _check_transform(T, name: str = "init") -> np.ndarray:
    if T is None:
        return np.eye(4)
    arr = np.array(T, dtype=np.float64)
    if arr.shape != (4, 4):
        raise ValueError(f"{name} must be a (4, 4) matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {int(np.count_nonzero(~np.isfinite(arr)))} NaN or "
                         f"infinite entries")
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"{name} must have last row [0, 0, 0, 1]")
    return arr


def _check_rigid(T, name: str = "init") -> np.ndarray:
    """``T`` (None: identity) as a rigid transform; a scale, shear or reflection is refused (ICP composes
    its updates onto it, so it would stay in the 'rigid' result)."""
    arr = _check_transform(T, name)
    why = rigid_transform_problem(arr)
    if why:
        raise ValueError(f"{name} must be a rigid transform: {why}")
    return arr


def apply_transform(T, points) -> np.ndarray:
    """Apply a 4x4 transform ``T`` to ``points`` (N, 3) metres; returns (N, 3)."""
    T = _check_transform(T, "T")
    p = _as_points(points)
    return p @ T[:3, :3].T + T[:3, 3]


def _to_o3d(points, name: str, normals=None) -> o3d.geometry.PointCloud:
    if isinstance(points, o3d.geometry.PointCloud):
        if len(points.points) < 3:
            raise ValueError(f"{name} needs at least 3 points, got {len(points.points)}")
        if not np.all(np.isfinite(np.asarray(points.points))):
            raise ValueError(f"{name} contains non-finite (NaN or infinite) points")
        if normals is None:
            return points
        p = np.asarray(points.points)
    else:
        p = _as_points(points, name, min_points=3)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    if normals is not None:
        n = np.asarray(normals, dtype=np.float64)
        if n.shape != p.shape:
            raise ValueError(f"{name} normals must have the points' shape {p.shape}, got {n.shape}")
        if not np.all(np.isfinite(n)):
            raise ValueError(f"{name} normals must be finite: {int(np.count_nonzero(~np.isfinite(n).all(axis=1)))} "
                             f"of {len(n)} hold NaN or infinite values")
        lengths = np.linalg.norm(n, axis=1)
        if not np.all(np.abs(lengths - 1.0) <= 1e-3):
            bad = int(np.count_nonzero(np.abs(lengths - 1.0) > 1e-3))
            raise ValueError(f"{name} normals must be unit vectors: {bad} of {len(n)} have a length off 1 by more "
                             f"than 1e-3 (min {lengths.min():.3g}, max {lengths.max():.3g})")
        pcd.normals = o3d.utility.Vector3dVector(n)
    return pcd


# --------------------------------------------------------------------------- ICP (Open3D)


@dataclass(frozen=True)
class IcpResult:
    """Outcome of :func:`icp`.

    Attributes
    ----------
    T : (4, 4) float64
        Rigid transform source -> target.
    fitness : float
        Share of source points with a correspondence within ``max_corr_m``.
    inlier_rmse_m : float, metres
        RMSE over those correspondences (point-to-point distances, as Open3D reports them).
    converged : bool
        True when one further ICP iteration changes fitness and RMSE by less than the stopping
        tolerances (Open3D does not report whether it stopped early), and fitness > 0.
    """

    T: np.ndarray
    fitness: float
    inlier_rmse_m: float
    converged: bool


def icp(
    source,
    target,
    method: str = "point_to_plane",
    max_corr_m: float = 0.01,
    init=None,
    max_iter: int = 50,
    *,
    target_normals=None,
    normal_knn: int = 30,
    tol: float = 1e-7,
) -> IcpResult:
    """Rigid ICP of ``source`` onto ``target`` (Open3D).

    Parameters
    ----------
    source, target : (N, 3) / (M, 3) float64, metres, or ``open3d.geometry.PointCloud``
    method : {"point_to_plane", "point_to_point"}
        Point-to-plane needs target normals: taken from ``target_normals``, from the target
        PointCloud if it has them, or estimated from the ``normal_knn`` nearest neighbours.
    max_corr_m : float, metres
        Maximum correspondence distance.
    init : (4, 4) float64, optional
        Initial source -> target transform (identity by default).
    max_iter : int
        Iteration cap.
    target_normals : (M, 3) float64, optional
    normal_knn : int
        Neighbours used when normals have to be estimated.
    tol : float
        Stopping tolerance on the change of fitness and of RMSE (metres) between iterations.

    Returns
    -------
    IcpResult

    Raises
    ------
    ValueError
        Unknown ``method``, bad shapes, non-positive ``max_corr_m`` or ``max_iter``.
    """
    if method not in _ICP_METHODS:
        raise ValueError(f"method must be one of {_ICP_METHODS}, got {method!r}")
    max_corr = _check_positive(max_corr_m, "max_corr_m")
    n_iter = _check_count(max_iter, "max_iter")
    tol = _check_positive(tol, "tol")
    T0 = _check_rigid(init)
    src = _to_o3d(source, "source")
    tgt = _to_o3d(target, "target", normals=target_normals)

    if method == "point_to_plane":
        if not tgt.has_normals():
            tgt = o3d.geometry.PointCloud(tgt)  # do not modify the caller's cloud
            tgt.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(_check_count(normal_knn, "normal_knn", 3)))
        estimation = _reg().TransformationEstimationPointToPlane()
    else:
        estimation = _reg().TransformationEstimationPointToPoint(with_scaling=False)

    def run(T, iters):
        crit = _reg().ICPConvergenceCriteria(relative_fitness=tol, relative_rmse=tol, max_iteration=iters)
        return _reg().registration_icp(src, tgt, max_corr, T, estimation, crit)

    res = run(T0, n_iter)
    probe = run(res.transformation, 1)
    converged = (
        res.fitness > 0
        and abs(probe.fitness - res.fitness) < tol
        and abs(probe.inlier_rmse - res.inlier_rmse) < tol
    )
    T = np.array(res.transformation, dtype=np.float64)
    T.setflags(write=False)
    return IcpResult(T, float(res.fitness), float(res.inlier_rmse), bool(converged))


# --------------------------------------------------------------------------- Umeyama


class Similarity(NamedTuple):
    """Similarity transform ``x_dst = scale * R @ x_src + t``.

    Unpacks as ``R, t, scale``; ``matrix`` gives the 4x4 form.
    """

    R: np.ndarray
    t: np.ndarray
    scale: float

    @property
    def matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.scale * self.R
        T[:3, 3] = self.t
        return T

    def apply(self, points) -> np.ndarray:
        """Transform ``points`` (N, 3), metres."""
        p = _as_points(points)
        return self.scale * (p @ self.R.T) + self.t


def similarity_from_correspondences(src, dst, with_scale: bool = True) -> Similarity:
    """Least-squares similarity between paired points (Umeyama SVD).

    Minimises ``sum |dst_i - (s R src_i + t)|^2`` over rotations R (det +1), translations t and
    scales s > 0 (s fixed to 1 when ``with_scale`` is False, i.e. Kabsch).

    Parameters
    ----------
    src, dst : (N, 3) float64, metres, N >= 3, paired row by row, ``src`` not collinear

    Returns
    -------
    Similarity
        ``(R (3, 3), t (3,) metres, scale)``.

    Raises
    ------
    ValueError
        Mismatched or bad shapes, fewer than 3 pairs, or degenerate (collinear / coincident)
        source points.
    """
    a = _as_points(src, "src", min_points=3)
    b = _as_points(dst, "dst", min_points=3)
    if a.shape != b.shape:
        raise ValueError(f"src and dst must have the same shape, got {a.shape} and {b.shape}")
    mu_a, mu_b = a.mean(axis=0), b.mean(axis=0)
    qa, qb = a - mu_a, b - mu_b
    var_a = float(np.mean(np.sum(qa * qa, axis=1)))
    cov = qb.T @ qa / a.shape[0]
    u, sv, vt = np.linalg.svd(cov)
    if var_a <= 0.0 or sv[1] <= 1e-12 * max(sv[0], 1e-300):
        raise ValueError("correspondences are degenerate (collinear or coincident points)")
    d = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        d[2] = -1.0
    R = (u * d) @ vt
    scale = float(np.sum(sv * d) / var_a) if with_scale else 1.0
    t = mu_b - scale * (R @ mu_a)
    return Similarity(R, t, scale)


# --------------------------------------------------------------------------- scaled ICP


@dataclass(frozen=True)
class ScaledIcpResult:
    """Outcome of :func:`scaled_icp`.

    Attributes
    ----------
    T : (4, 4) float64
        Similarity source -> target; the upper-left block is ``scale * R``.
    R : (3, 3) float64
    t : (3,) float64, metres
    scale : float
    rmse_m : float, metres
        RMSE of the correspondences used in the last update, evaluated after it.
    fitness : float
        Share of source points matched within ``max_corr_m`` at the end.
    n_iterations : int
    converged : bool
        The RMSE changed by less than ``tol`` between the last two iterations.
    """

    T: np.ndarray
    R: np.ndarray
    t: np.ndarray
    scale: float
    rmse_m: float
    fitness: float
    n_iterations: int
    converged: bool


def _split_similarity(T: np.ndarray) -> Similarity:
    a = T[:3, :3]
    scale = float(np.cbrt(np.linalg.det(a)))
    if not scale > 0:
        raise ValueError("init must be a similarity with positive determinant")
    return Similarity(a / scale, T[:3, 3].copy(), scale)


def _moment_similarity(src: np.ndarray, tgt: np.ndarray) -> Similarity:
    """Scale and translation matching centroids and RMS spreads; rotation identity."""
    mu_s, mu_t = src.mean(axis=0), tgt.mean(axis=0)
    spread_s = np.sqrt(np.mean(np.sum((src - mu_s) ** 2, axis=1)))
    spread_t = np.sqrt(np.mean(np.sum((tgt - mu_t) ** 2, axis=1)))
    if spread_s <= 0 or spread_t <= 0:
        raise ValueError("init='moments' needs clouds with non-zero spread")
    scale = float(spread_t / spread_s)
    return Similarity(np.eye(3), mu_t - scale * mu_s, scale)


def scaled_icp(
    source,
    target,
    max_corr_m: float,
    init=None,
    iters: int = 100,
    tol: float = 1e-10,
    *,
    target_tree: cKDTree | None = None,
) -> ScaledIcpResult:
    """ICP solving rotation, translation and scale.

    Each iteration maps the source with the current similarity, pairs every source point with
    its nearest target point (scipy ``cKDTree``), keeps pairs closer than ``max_corr_m`` and
    re-solves the whole similarity from the original source points by
    :func:`similarity_from_correspondences`.

    Exact (to rounding) when the target contains the transformed source points. Against a
    different sampling of the same surface point-to-point matching stalls within about one
    target sample spacing of the answer (tangential offsets between samples drag the fit), so
    the precision is set by the target density.

    Parameters
    ----------
    source : (N, 3) float64, metres
    target : (M, 3) float64, metres
    max_corr_m : float, metres
        Correspondence gate (``numpy.inf`` to keep every pair).
    init : (4, 4) float64 or "moments", optional
        Initial similarity (identity by default). ``"moments"`` starts from the translation and
        scale that match the centroids and RMS spreads of the two clouds (rotation identity),
        which is good when both clouds cover the same surface. ICP is local: start within the
        basin of the answer.
    iters : int
        Iteration cap.
    tol : float, metres
        Stop when the correspondence RMSE changes by less than this.
    target_tree : scipy.spatial.cKDTree, optional
        Prebuilt tree over ``target`` (reuse across calls).

    Returns
    -------
    ScaledIcpResult

    Raises
    ------
    ValueError
        Bad shapes or parameters, or fewer than 3 correspondences at some iteration.
    """
    src = _as_points(source, "source", min_points=3)
    tgt = _as_points(target, "target", min_points=3)
    gate = _check_positive(max_corr_m, "max_corr_m", allow_inf=True)
    n_iter = _check_count(iters, "iters")
    tol = _check_positive(tol, "tol")
    if isinstance(init, str):
        if init != "moments":
            raise ValueError(f"init must be None, a (4, 4) matrix or 'moments', got {init!r}")
        sim = _moment_similarity(src, tgt)
    else:
        T0 = _check_transform(init)
        A = T0[:3, :3]
        s2 = float(np.cbrt(np.linalg.det(A))) ** 2
        if not np.allclose(A.T @ A, s2 * np.eye(3), rtol=0.0, atol=1e-6 * max(s2, 1e-12)):
            raise ValueError("init must be a similarity (rotation times one scale, plus translation); it has a "
                             "shear or unequal scales")
        sim = _split_similarity(T0)
    if target_tree is not None and (target_tree.n != tgt.shape[0] or target_tree.m != 3
                                    or not np.array_equal(target_tree.data[:: max(1, tgt.shape[0] // 64)],
                                                          tgt[:: max(1, tgt.shape[0] // 64)])):
        raise ValueError(f"target_tree is not built over target ({target_tree.n} points against {tgt.shape[0]}, "
                         f"or other points)")
    tree = target_tree if target_tree is not None else cKDTree(tgt)

    prev_rmse = np.inf
    rmse, fitness, converged, it = np.inf, 0.0, False, 0
    for it in range(1, n_iter + 1):
        moved = sim.apply(src)
        dist, idx = tree.query(moved, distance_upper_bound=gate)
        keep = np.isfinite(dist)
        if np.count_nonzero(keep) < 3:
            raise ValueError(
                f"scaled_icp: only {np.count_nonzero(keep)} correspondences within max_corr_m={gate}"
            )
        sim = similarity_from_correspondences(src[keep], tgt[idx[keep]])
        resid = sim.apply(src[keep]) - tgt[idx[keep]]
        rmse = float(np.sqrt(np.mean(np.sum(resid * resid, axis=1))))
        fitness = float(np.count_nonzero(keep) / src.shape[0])
        if abs(prev_rmse - rmse) < tol:
            converged = True
            break
        prev_rmse = rmse

    T = sim.matrix
    for a in (T, sim.R, sim.t):
        a.setflags(write=False)
    return ScaledIcpResult(T, sim.R, sim.t, sim.scale, rmse, fitness, it, converged)
