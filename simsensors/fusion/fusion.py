"""Fusion of a metric but distorted depth sensor (Pepper's Xtion) with dense monocular depth.

Both methods return the fused depth on the monocular (colour-camera) pixel grid, one source label per
pixel and the similarity that was applied to the monocular cloud. Inputs are :class:`~simsensors.Frame`
objects or depth images plus intrinsics; a depth image on another grid or seen from another pose is
first registered onto the monocular grid (:func:`register_depth`), as the Pepper driver registers its
320 x 240 depth onto the 640 x 480 colour image.

FusionV2 (Bauer et al. 2019, IEEE Access 7, "Refining the fusion of Pepper robot and estimated depth
maps", section IV):

1. Uniform sampling of the depth cloud (one point per ``sample_voxel_m`` voxel, the point nearest the
   voxel centre) and the monocular points at the same pixels; the monocular cloud is aligned to the
   depth cloud by a similarity (rotation, translation and scale, Umeyama SVD): a trimmed closed-form
   fit on the pixel pairs, then scaled ICP (:func:`simsensors.metrology.scaled_icp`, after Du et al.
   2007) between the two sampled clouds.
2. For every aligned monocular point, planarity = share of its neighbours within ``r_m`` that lie within
   ``d_m`` of their RANSAC plane (:mod:`simsensors.fusion.planarity`).
3. Selection: the monocular point where planarity > ``Tp``, else the depth sensor's point at that
   pixel, else nothing.

FusionV1 (the authors' earlier method, Bauer et al., WAF 2018) is described in the 2019 paper only by
its outcome: a strict filter that rejects many points (the density of the depth sensor) and keeps the
monocular scale error. :func:`fusion_v1` is this project's reconstruction of that behaviour: monocular
depth, *unscaled*, kept only at pixels where the depth sensor has a reading and where the two agree up to
one global factor (``|z_mono / z_depth / median - 1| <= ratio_tol``), which removes the monocular trailing
artefacts but cannot correct the scale.

Parameter defaults: the paper names r, d and Tp but gives no values. The defaults below are estimates
for 0.5 - 4 m indoor scenes, checked with the parameter sweep of the Pepper study
(``simsensors study pepper``, ``sweep.csv``).
"""
from __future__ import annotations

import dataclasses
import enum
import time
from dataclasses import dataclass, field

import numpy as np

from ..frame import Frame, Invalid, Provenance, Truth
from ..geometry import invert_transform, pixel_rays_cam, register_depth, rigid_transform_problem
from ..metrology.registration import Similarity, scaled_icp, similarity_from_correspondences
from ..scene.camera import Intrinsics
from .planarity import PlanarityParams, planarity_grid

__all__ = [
    "Source",
    "FusionV1Params",
    "FusionV2Params",
    "Alignment",
    "FusionResult",
    "register_depth",
    "uniform_sample",
    "estimate_similarity",
    "select_sources",
    "fusion_v1",
    "fusion_v2",
]


class Source(enum.IntEnum):
    """Per-pixel origin of a fused depth value (``FusionResult.source``, uint8)."""

    NONE = 0        # no fused value
    MONOCULAR = 1   # the (aligned) monocular point
    DEPTH = 2       # the depth sensor's point (Pepper)


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class FusionV2Params:
    """FusionV2 settings (metres).

    r_m : neighbourhood radius of the planarity measure (paper: r, no value given; estimate 0.05 m,
        a 10 cm patch: wide against monocular noise, narrow against the 0.6 - 1.2 m boards and edges).
    d_m : inlier distance to the local RANSAC plane (paper: d, no value; estimate 0.01 m, about three
        times the local roughness of smooth monocular depth at 1 - 3.5 m).
    Tp : planarity threshold, monocular point kept where planarity > Tp (paper: Tp, no value;
        estimate 0.8).
    sample_voxel_m : voxel of the uniform sampling used for the alignment (estimate 0.03 m).
    max_samples : cap on the sampled pairs (random subset beyond it; 4000 pairs fix 7 parameters well
        and keep the scaled ICP near 0.1 s).
    trim_sigmas : robust trimming of the closed-form pair fit (residuals beyond this many robust sigmas
        are dropped; two passes).
    icp : refine the pair fit by scaled ICP between the sampled clouds (as the paper does).
    icp_max_corr_m : correspondence gate of the scaled ICP.
    icp_iters : iteration cap of the scaled ICP.
    planarity : sampling / RANSAC settings of the planarity measure.
    seed : seeds the sampling subset and the RANSAC draws (results are deterministic).
    """

    r_m: float = 0.05
    d_m: float = 0.01
    Tp: float = 0.8
    sample_voxel_m: float = 0.03
    max_samples: int = 4000
    trim_sigmas: float = 3.0
    icp: bool = True
    icp_max_corr_m: float = 0.10
    icp_iters: int = 50
    planarity: PlanarityParams = field(default_factory=PlanarityParams)
    seed: int = 0

    def __post_init__(self):
        for name in ("r_m", "d_m", "sample_voxel_m", "trim_sigmas", "icp_max_corr_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and np.isfinite(v) and v > 0):
                raise ValueError(f"FusionV2Params.{name} must be a positive finite number, got {v!r}")
        if not (isinstance(self.Tp, (int, float, np.floating)) and 0.0 <= self.Tp <= 1.0):
            raise ValueError(f"FusionV2Params.Tp must be a share in [0, 1], got {self.Tp!r}")
        for name in ("max_samples", "icp_iters"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 3:
                raise ValueError(f"FusionV2Params.{name} must be an integer >= 3, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"FusionV2Params.seed must be a non-negative integer, got {self.seed!r}")
        if isinstance(self.planarity, dict):
            object.__setattr__(self, "planarity", PlanarityParams(**self.planarity))
        if not isinstance(self.planarity, PlanarityParams):
            raise TypeError("FusionV2Params.planarity must be a PlanarityParams")


@dataclass(frozen=True)
class FusionV1Params:
    """FusionV1 (reconstruction) settings.

    ratio_tol : largest relative deviation of ``z_mono / z_depth`` from its median over the image for a
        monocular point to be kept (estimate 0.1: passes the Pepper ripple, about 3 % RMS at 3.5 m,
        rejects trailing artefacts that pull the depth towards the background).
    """

    ratio_tol: float = 0.1

    def __post_init__(self):
        if not (isinstance(self.ratio_tol, (int, float, np.floating)) and self.ratio_tol > 0):
            raise ValueError(f"FusionV1Params.ratio_tol must be positive, got {self.ratio_tol!r}")


def _make_params(cls, params, overrides):
    if params is None:
        params = cls()
    elif isinstance(params, dict):
        params = cls(**params)
    elif not isinstance(params, cls):
        raise TypeError(f"params must be a {cls.__name__} or a dict, got {type(params).__name__}")
    if overrides:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} field(s) {', '.join(unknown)}; valid: {', '.join(sorted(names))}")
        params = dataclasses.replace(params, **overrides)
    return params


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class Alignment:
    """How the monocular cloud was brought onto the depth cloud.

    similarity : maps raw monocular camera-frame points to the metric (depth-sensor) scale, mono frame.
    n_pairs : sampled pixel pairs available; n_inliers : pairs kept by the trimmed fit.
    pair_rmse_m : RMSE of the kept pairs after the final similarity.
    icp_rmse_m, icp_converged, icp_iterations : of the scaled ICP (NaN / False / 0 without it).
    """

    similarity: Similarity
    n_pairs: int
    n_inliers: int
    pair_rmse_m: float
    icp_rmse_m: float = float("nan")
    icp_converged: bool = False
    icp_iterations: int = 0

    def as_dict(self) -> dict:
        s = self.similarity
        return {"scale": float(s.scale), "R": np.asarray(s.R).tolist(), "t_m": np.asarray(s.t).tolist(),
                "n_pairs": self.n_pairs, "n_inliers": self.n_inliers, "pair_rmse_m": self.pair_rmse_m,
                "icp_rmse_m": self.icp_rmse_m, "icp_converged": self.icp_converged,
                "icp_iterations": self.icp_iterations}


@dataclass(eq=False)
class FusionResult:
    """A fused depth map on the monocular grid.

    method : "fusion_v1" | "fusion_v2"
    depth_m : (H, W) float32 z-depth of the fused point of each pixel, NaN where none
    points_cam : (H, W, 3) float32 fused points (monocular camera frame), NaN rows where none. A
        monocular point moved by the similarity need not lie exactly on its pixel's ray; these are the
        exact fused points, ``depth_m`` their z.
    source : (H, W) uint8 :class:`Source` labels
    intrinsics : Intrinsics of the grid (the monocular camera)
    alignment : Alignment
    planarity : (H, W) float32 planarity of the aligned monocular points (FusionV2), else None
    registered_depth_m : (H, W) float32 the depth sensor's depth registered onto the grid
    params : dict of the settings used; timings_s : dict of stage timings
    """

    method: str
    depth_m: np.ndarray
    points_cam: np.ndarray
    source: np.ndarray
    intrinsics: Intrinsics
    alignment: Alignment
    planarity: np.ndarray | None
    registered_depth_m: np.ndarray
    params: dict = field(default_factory=dict)
    timings_s: dict = field(default_factory=dict)
    T_world_cam: np.ndarray | None = None
    truth: Truth | None = None

    @property
    def valid(self) -> np.ndarray:
        return self.source != Source.NONE

    def points_m(self, mask: np.ndarray | None = None) -> np.ndarray:
        """``(N, 3)`` float64 fused points in raster order (optionally within ``mask``)."""
        sel = self.valid if mask is None else (self.valid & np.asarray(mask, dtype=bool))
        return self.points_cam[sel].astype(np.float64)

    def density(self, mask: np.ndarray | None = None) -> float:
        """Share of pixels (within ``mask``) that have a fused value."""
        v = self.valid if mask is None else self.valid[np.asarray(mask, dtype=bool)]
        return float(v.mean()) if v.size else float("nan")

    def share(self, src: Source, mask: np.ndarray | None = None) -> float:
        """Share of pixels (within ``mask``) whose value comes from ``src``."""
        s = self.source if mask is None else self.source[np.asarray(mask, dtype=bool)]
        return float((s == int(src)).mean()) if s.size else float("nan")

    def to_frame(self) -> Frame:
        """The fused depth as a :class:`Frame` (sensor = method); truth from the monocular frame if known."""
        reason = np.where(self.valid, 0, int(Invalid.NO_RETURN)).astype(np.uint16)
        T = np.eye(4) if self.T_world_cam is None else self.T_world_cam
        truth = self.truth if self.truth is not None else Truth(np.full(self.depth_m.shape, np.nan, np.float32))
        # the depth sensor's points are its measurements; the monocular ones are predictions
        prov = np.select([self.source == int(Source.DEPTH), self.source == int(Source.MONOCULAR)],
                         [np.uint8(Provenance.MEASURED), np.uint8(Provenance.ESTIMATED)], np.uint8(Provenance.NONE))
        prov = np.where(np.isfinite(self.depth_m), np.maximum(prov, np.uint8(Provenance.MEASURED)), 0)
        f = Frame(self.depth_m, reason, self.intrinsics, T, truth, sensor=self.method, provenance=prov,
                  meta={"fusion": {"alignment": self.alignment.as_dict(), "params": self.params,
                                   "timings_s": self.timings_s,
                                   "source_share": {s.name.lower(): self.share(s) for s in Source}}})
        f.images["fusion_source"] = self.source.copy()
        if self.planarity is not None:
            f.images["planarity"] = self.planarity.copy()
        return f


# --------------------------------------------------------------------------- building blocks


def uniform_sample(points, voxel_m: float) -> np.ndarray:
    """Indices of a uniform sampling of ``points``: per occupied voxel, the point nearest its centre.

    Parameters
    ----------
    points : (N, 3) float, metres
    voxel_m : float, metres

    Returns
    -------
    (M,) int64 indices into ``points``, ascending (raster order is kept).
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {p.shape}")
    if not (voxel_m > 0 and np.isfinite(voxel_m)):
        raise ValueError(f"voxel_m must be positive, got {voxel_m!r}")
    if p.shape[0] == 0:
        return np.zeros(0, np.int64)
    cell = np.floor(p / voxel_m)
    ci = (cell - cell.min(axis=0)).astype(np.int64)
    span = ci.max(axis=0) + 1
    key = (ci[:, 0] * span[1] + ci[:, 1]) * span[2] + ci[:, 2]  # one integer per voxel
    _, group = np.unique(key, return_inverse=True)
    group = group.ravel()
    off = p - (cell + 0.5) * voxel_m
    dist = np.einsum("ij,ij->i", off, off)
    order = np.lexsort((dist, group))
    first = np.ones(order.size, bool)
    first[1:] = group[order[1:]] != group[order[:-1]]
    return np.sort(order[first])


def _robust_sigma(x: np.ndarray) -> float:
    med = np.median(x)
    return float(1.4826 * np.median(np.abs(x - med)))


def estimate_similarity(src, dst, *, trim_sigmas: float = 3.0, icp: bool = True, icp_max_corr_m: float = 0.1,
                        icp_iters: int = 50, src_cloud=None, dst_cloud=None) -> Alignment:
    """Similarity ``dst ~ s R src + t`` from pixel pairs, refined by scaled ICP.

    The closed-form Umeyama fit on the pairs is trimmed twice (pairs whose residual exceeds the median
    by ``trim_sigmas`` robust sigmas are dropped: monocular trailing artefacts, depth outliers); the
    result starts a scaled ICP of ``src_cloud`` onto ``dst_cloud`` (default: the paired points
    themselves) with correspondence gate ``icp_max_corr_m``.

    Parameters
    ----------
    src, dst : (N, 3) float, metres, paired row by row (N >= 3)
    trim_sigmas : float
    icp : bool
    icp_max_corr_m : float, metres
    icp_iters : int
    src_cloud, dst_cloud : (M, 3) float, optional
        Clouds for the ICP stage.

    Returns
    -------
    Alignment
    """
    a = np.asarray(src, dtype=np.float64)
    b = np.asarray(dst, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"src and dst must be paired (N, 3) arrays, got {a.shape} and {b.shape}")
    if a.shape[0] < 3:
        raise ValueError(f"need at least 3 point pairs to estimate a similarity, got {a.shape[0]}")
    keep = np.ones(a.shape[0], bool)
    sim = similarity_from_correspondences(a, b)
    for _ in range(2):
        res = np.linalg.norm(sim.apply(a) - b, axis=1)
        sig = _robust_sigma(res[keep])
        new_keep = res <= np.median(res[keep]) + trim_sigmas * max(sig, 1e-6)
        if new_keep.sum() < 3 or np.array_equal(new_keep, keep):
            break
        keep = new_keep
        sim = similarity_from_correspondences(a[keep], b[keep])
    icp_rmse, icp_conv, icp_it = float("nan"), False, 0
    if icp:
        sc = a[keep] if src_cloud is None else np.asarray(src_cloud, dtype=np.float64)
        dc = b[keep] if dst_cloud is None else np.asarray(dst_cloud, dtype=np.float64)
        try:
            r = scaled_icp(sc, dc, max_corr_m=icp_max_corr_m, init=sim.matrix, iters=icp_iters, tol=1e-9)
            sim = Similarity(np.array(r.R), np.array(r.t), float(r.scale))
            icp_rmse, icp_conv, icp_it = r.rmse_m, r.converged, r.n_iterations
        except ValueError:
            pass  # too few correspondences within the gate: keep the closed-form fit
    res = np.linalg.norm(sim.apply(a[keep]) - b[keep], axis=1)
    return Alignment(sim, int(a.shape[0]), int(keep.sum()), float(np.sqrt(np.mean(res ** 2))),
                     float(icp_rmse), bool(icp_conv), int(icp_it))


def select_sources(planarity, mono_valid, depth_valid, Tp: float) -> np.ndarray:
    """The FusionV2 selection rule, per pixel.

    ``MONOCULAR`` where the monocular point exists and its planarity > ``Tp``; otherwise ``DEPTH``
    where the depth sensor has a point; otherwise ``NONE``.

    Parameters
    ----------
    planarity : (H, W) float (NaN where no monocular point)
    mono_valid, depth_valid : (H, W) bool
    Tp : float in [0, 1]

    Returns
    -------
    (H, W) uint8 :class:`Source` labels
    """
    pl = np.asarray(planarity, dtype=np.float64)
    mv = np.asarray(mono_valid, dtype=bool)
    dv = np.asarray(depth_valid, dtype=bool)
    if not (pl.shape == mv.shape == dv.shape):
        raise ValueError(f"planarity {pl.shape}, mono_valid {mv.shape} and depth_valid {dv.shape} must match")
    with np.errstate(invalid="ignore"):
        take_mono = mv & (pl > Tp)
    out = np.full(pl.shape, int(Source.NONE), np.uint8)
    out[dv & ~take_mono] = int(Source.DEPTH)
    out[take_mono] = int(Source.MONOCULAR)
    return out


# --------------------------------------------------------------------------- inputs


def _depth_input(x, intrinsics, name):
    """(depth (H, W) float32, Intrinsics, T_world_cam or None, Frame or None)."""
    if isinstance(x, Frame):
        return np.asarray(x.depth_m, np.float32), x.intrinsics, x.T_world_cam, x
    if intrinsics is None:
        raise ValueError(f"{name} is a depth image: pass {name}_intrinsics (or give a Frame)")
    d = np.asarray(x, dtype=np.float32)
    if d.shape != intrinsics.shape:
        raise ValueError(f"{name} has shape {d.shape}, {name}_intrinsics expect (H, W) = {intrinsics.shape}")
    return d, intrinsics, None, None


def _prepare(depth, mono, depth_intrinsics, mono_intrinsics, T_mono_depth):
    m, Km, Tw_m, fm = _depth_input(mono, mono_intrinsics, "mono")
    if depth_intrinsics is None and not isinstance(depth, Frame):
        depth_intrinsics = Km  # a plain depth image defaults to the monocular grid
    d, Kd, Tw_d, _ = _depth_input(depth, depth_intrinsics, "depth")
    if T_mono_depth is None and Tw_d is not None and Tw_m is not None:
        T_mono_depth = invert_transform(Tw_m) @ Tw_d
    if T_mono_depth is not None:
        why = rigid_transform_problem(T_mono_depth)
        if why:
            raise ValueError(f"T_mono_depth must be a rigid transform (mono camera from depth camera): {why}")
    reg = register_depth(d, Kd, Km, T_mono_depth)
    mono_d = m.copy()
    with np.errstate(invalid="ignore"):
        mono_d[~(np.isfinite(mono_d) & (mono_d > 0))] = np.nan
    return reg, mono_d, Km, Tw_m, fm


def _grid_points(depth_m, intrinsics) -> np.ndarray:
    """(H, W, 3) float64 back-projected points, NaN where invalid."""
    rays = pixel_rays_cam(intrinsics, normalize=False)
    return rays * np.asarray(depth_m, dtype=np.float64)[..., None]


def _finish(method, fused_pts, source, Km, alignment, planarity, reg, params, timings, Tw_m, fm):
    fused_pts = fused_pts.astype(np.float32)
    fused_pts[source == int(Source.NONE)] = np.nan
    depth = fused_pts[..., 2].copy()
    return FusionResult(method, depth, fused_pts, source, Km, alignment, planarity, reg, params, timings,
                        None if Tw_m is None else np.array(Tw_m), None if fm is None else fm.truth)


def _params_dict(p) -> dict:
    out = {}
    for f in dataclasses.fields(p):
        v = getattr(p, f.name)
        out[f.name] = dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v
    return out


# --------------------------------------------------------------------------- the methods


def fusion_v2(depth, mono, *, depth_intrinsics: Intrinsics | None = None, mono_intrinsics: Intrinsics | None = None,
              T_mono_depth: np.ndarray | None = None, params: FusionV2Params | dict | None = None,
              alignment: Alignment | None = None, planarity_map: np.ndarray | None = None,
              **overrides) -> FusionResult:
    """FusionV2 of a depth sensor's map with a monocular depth map (see the module docstring).

    Parameters
    ----------
    depth : Frame or (Hd, Wd) float, metres
        The metric sensor (Pepper). NaN where invalid. Registered onto the monocular grid first.
    mono : Frame or (H, W) float, metres (any scale)
        The monocular estimate; its grid is the output grid.
    depth_intrinsics, mono_intrinsics : Intrinsics
        Needed for plain arrays (a plain depth image without ``depth_intrinsics`` is taken to lie on the
        monocular grid); taken from Frames otherwise.
    T_mono_depth : (4, 4) float64, optional
        Depth-camera to monocular-camera transform; from the Frames' poses by default, else identity.
    params : FusionV2Params or dict, optional
    alignment : Alignment, optional
        Reuse the alignment of an earlier call on the same inputs (parameter sweeps): step 1 is skipped.
    planarity_map : (H, W) float, optional
        Reuse the planarity map (``FusionResult.planarity``) of an earlier call with the same inputs,
        alignment, ``r_m`` and ``d_m``: step 2 is skipped (sweeps of ``Tp``).
    **overrides : FusionV2Params fields, e.g. ``r_m=0.03, Tp=0.9, planarity=PlanarityParams(threads=2)``.

    Returns
    -------
    FusionResult
        ``alignment.similarity`` maps raw monocular points to the fused (metric) frame.

    Raises
    ------
    ValueError
        Shapes that do not match their intrinsics, unknown parameters, or fewer than 3 pixels where both
        inputs have depth.
    """
    p = _make_params(FusionV2Params, params, overrides)
    rng = np.random.default_rng(p.seed)
    t0 = time.perf_counter()
    reg, mono_d, Km, Tw_m, fm = _prepare(depth, mono, depth_intrinsics, mono_intrinsics, T_mono_depth)
    t1 = time.perf_counter()

    # 1. uniform sampling of the depth cloud, monocular points at the same pixels, similarity
    both = np.isfinite(reg) & np.isfinite(mono_d)
    pix = np.flatnonzero(both)
    if pix.size < 3:
        raise ValueError(f"fusion_v2: only {pix.size} pixels where both the depth sensor and the monocular "
                         "map have depth; cannot align")
    mono_pts = _grid_points(mono_d, Km)
    dep_pts = _grid_points(reg, Km)
    if alignment is None:
        dst = dep_pts.reshape(-1, 3)[pix]
        sel = uniform_sample(dst, p.sample_voxel_m)
        if sel.size > p.max_samples:
            sel = np.sort(rng.choice(sel, p.max_samples, replace=False))
        if sel.size < 3:
            sel = np.arange(pix.size)
        src = mono_pts.reshape(-1, 3)[pix[sel]]
        alignment = estimate_similarity(src, dst[sel], trim_sigmas=p.trim_sigmas, icp=p.icp,
                                        icp_max_corr_m=p.icp_max_corr_m, icp_iters=p.icp_iters)
    elif not isinstance(alignment, Alignment):
        raise TypeError(f"alignment must be an Alignment, got {type(alignment).__name__}")
    sim = alignment.similarity
    aligned = (mono_pts @ (sim.scale * sim.R).T + sim.t).astype(np.float32)  # NaN rows stay NaN
    t2 = time.perf_counter()

    # 2. planarity of every aligned monocular point
    if planarity_map is None:
        plan = planarity_grid(aligned, Km.fx, Km.fy, p.r_m, p.d_m, params=p.planarity, seed=p.seed)
    else:
        plan = np.asarray(planarity_map, dtype=np.float32)
        if plan.shape != mono_d.shape:
            raise ValueError(f"planarity has shape {plan.shape}, the monocular grid is {mono_d.shape}")
    t3 = time.perf_counter()

    # 3. selection
    source = select_sources(plan, np.isfinite(mono_d), np.isfinite(reg), p.Tp)
    fused = np.where((source == int(Source.MONOCULAR))[..., None], aligned, dep_pts.astype(np.float32))
    t4 = time.perf_counter()
    timings = {"register": t1 - t0, "align": t2 - t1, "planarity": t3 - t2, "select": t4 - t3, "total": t4 - t0}
    return _finish("fusion_v2", fused, source, Km, alignment, plan, reg, _params_dict(p), timings, Tw_m, fm)


def fusion_v1(depth, mono, *, depth_intrinsics: Intrinsics | None = None, mono_intrinsics: Intrinsics | None = None,
              T_mono_depth: np.ndarray | None = None, params: FusionV1Params | dict | None = None,
              **overrides) -> FusionResult:
    """FusionV1 (reconstruction, see the module docstring): strict support filter, monocular scale kept.

    A pixel keeps its raw monocular depth where the depth sensor has a reading there and the ratio
    ``z_mono / z_depth`` lies within ``ratio_tol`` (relative) of its median over all such pixels; every
    other pixel is empty. No similarity is applied (``alignment.similarity`` is the identity).

    Parameters and returns as :func:`fusion_v2`.
    """
    p = _make_params(FusionV1Params, params, overrides)
    t0 = time.perf_counter()
    reg, mono_d, Km, Tw_m, fm = _prepare(depth, mono, depth_intrinsics, mono_intrinsics, T_mono_depth)
    both = np.isfinite(reg) & np.isfinite(mono_d)
    if both.sum() < 3:
        raise ValueError(f"fusion_v1: only {int(both.sum())} pixels where both inputs have depth")
    ratio = np.full(reg.shape, np.nan)
    ratio[both] = mono_d[both] / reg[both]
    med = float(np.median(ratio[both]))
    with np.errstate(invalid="ignore"):
        keep = both & (np.abs(ratio / med - 1.0) <= p.ratio_tol)
    source = np.where(keep, int(Source.MONOCULAR), int(Source.NONE)).astype(np.uint8)
    fused = _grid_points(mono_d, Km)
    ident = Similarity(np.eye(3), np.zeros(3), 1.0)
    alignment = Alignment(ident, int(both.sum()), int(keep.sum()), float("nan"))
    timings = {"total": time.perf_counter() - t0}
    params = {**_params_dict(p), "median_ratio": med}
    return _finish("fusion_v1", fused, source, Km, alignment, None, reg, params, timings, Tw_m, fm)
