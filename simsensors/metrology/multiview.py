"""Multi-view scanning: fuse a sequence of depth frames into one point cloud, and score it.

Three pipelines, so the cost of the pipeline itself can be told apart from the sensor's:

``"thesis"`` (:func:`thesis_fusion`)
    The thesis' procedure: each frame is registered to the previous one by ICP started from the
    identity (no initial guess, no odometry), the poses are chained, and a frame's artefact points
    are appended only where the scan has no point yet within ``append_radius_m``. Drift accumulates.
``"open3d"`` (:func:`open3d_fusion` without poses)
    A stronger pipeline built from Open3D: coarse-to-fine point-to-plane odometry, loop-closure
    edges to frames further back, pose-graph optimisation (multiway registration), then TSDF
    integration of the artefact's depth with the optimised poses and extraction of the surface.
``"true_poses"`` (:func:`open3d_fusion` with the true trajectory)
    TSDF integration with the exact poses: the floor that registration could reach.

The fused scan is then registered to the reference mesh (:func:`evaluate_scan`) and E_m is the
thesis' mean nearest-neighbour distance to a dense sampling of the mesh.

What the thesis pipeline's numbers are made of (metrology_pedal_study in docs/probes.md, on cached frames):

* the scan's size: every frame's ROI points (thinned to ``append_radius_m``) that land farther than
  ``append_radius_m`` from the scan are appended, so besides new surface the scan collects every point a
  frame puts off the surface: sensor noise and edge outliers beyond the radius, and whole frames shifted
  by drift. ``thesis_fusion(..., poses=true)`` applies the append rule alone, with no drift;
* drift: the chained poses carry the error of every frame-to-frame ICP step. On simulated D415 clouds of
  the pedal (high accuracy, 0.84 deg / 7 mm per step) the error is not a stall towards the identity: the
  component about the true axis is right (0.85 deg), and ICP started from the true step converges to the
  same wrong pose. Point-to-plane adds a spurious rotation about the optical axis (+0.46 deg mean, sd 0.61,
  frames 30-60; the test bed alone +0.85), point-to-point a smaller one (-0.05 deg, sd 0.15), yet both
  leave the pedal 13-20 mm off after 100 frames. With the same pixels at their true depth the step error is
  0.04 deg, and dropping every point more than 3-10 mm off the truth (edge fattening, hole filling) does
  not help: the cause is the depth noise itself, about 1 mm robust sd on the bed at 0.5 m (0.21 px of
  disparity) and spatially correlated (0.58 at 8 px along rows, 0.41 along columns), uncorrelated between
  frames (0.09). More iterations, 1-4 mm voxels, 5-20 mm gates, coarse-to-fine gates, normals from 10-25 mm,
  a Tukey kernel, generalized ICP, random or shifted voxel grids and a larger crop do not fix it
  (step errors: metrology_pedal_steps in docs/probes.md).

Frames are the library's :class:`~simsensors.frame.Frame`; each comes with an ROI mask of the
artefact (see :mod:`simsensors.metrology.roi`). Poses are 4x4 matrices; ``T_ref_k`` maps frame ``k``'s
camera coordinates to the first frame's camera frame (``ref``). Metres throughout.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from scipy.spatial import cKDTree

from .._optional import open3d as o3d
from ..scene.models import primitives_mesh
from .fits import _as_points, _check_positive, _check_rng
from .measures import DistanceStats, point_to_mesh_distance, sample_mesh_surface
from .registration import apply_transform, icp

__all__ = [
    "PIPELINES",
    "ScanResult",
    "ScanEvaluation",
    "primitives_mesh",
    "object_mesh",
    "frame_cloud",
    "thesis_fusion",
    "open3d_fusion",
    "evaluate_scan",
]

PIPELINES = ("thesis", "open3d", "true_poses")

# Parameter defaults (estimates, chosen for a ~100 x 60 x 30 mm artefact scanned from ~0.5 m):
ICP_VOXEL_M = 0.002          # frame clouds are thinned to this grid before frame-to-frame ICP
THESIS_MAX_CORR_M = 0.02     # ICP correspondence gate; consecutive poses of the scan are < 1 cm apart
APPEND_RADIUS_M = 0.002      # a point is "new" when the scan has none this close; chosen (estimate) so a
                             # simulated D415 scan of the stomp-box pedal has a few thousand points, the
                             # order the thesis reports (4993 and 5561 points for the D415's two
                             # presets, thesis section 5.5)
TSDF_VOXEL_M = 0.001         # TSDF voxel of the Open3D pipeline
TSDF_MARGIN_M = 0.01        # the TSDF volume extends this far beyond the artefact's points
TSDF_MAX_RESOLUTION = 256   # voxels per side of the uniform TSDF volume (memory: 8 bytes each)
# Frame-to-frame ICP objective of the thesis pipeline. The thesis writes ICP as the mean point-to-point
# distance (its eq. 1.6, also Open3D's default estimation) but its implementation is not given. Kept at
# point-to-plane: on clean clouds of a block on a board point-to-point stalls in-plane (0.3 deg error per
# 1 deg step, tests/test_multiview.py), point-to-plane 0.006 deg. On simulated D415 pedal clouds neither is
# good enough (see the module docstring: point-to-plane 0.64 deg mean step error, point-to-point 0.20 deg,
# both leave the pedal 13-20 mm off after 100 frames).
THESIS_ICP_METHOD = "point_to_plane"
LOW_FITNESS = 0.3            # an ICP step with fewer overlapping points than this is counted as lost


# --------------------------------------------------------------------------- meshes of scene objects


def object_mesh(obj):
    """Reference triangle mesh of a scene object (all its parts), world frame: ``(V, F, face_instance)``.

    Built from the same primitives the renderer draws, so it is the exact modelled surface.
    """
    return primitives_mesh(obj.primitives())


# --------------------------------------------------------------------------- frame clouds


def frame_cloud(frame, roi_mask, max_depth_m: float | None = None, crop: float | None = 0.3):
    """Valid points of a frame around the artefact (camera frame, raster order) and which are in the ROI.

    Parameters
    ----------
    frame : Frame (or any object with ``depth_m``, ``intrinsics`` and ``points_m(frame, mask)``)
    roi_mask : (H, W) bool
    max_depth_m : float, optional
        Points farther than this are dropped (default: twice the median ROI depth).
    crop : float or None
        Keep only the pixels of the ROI's bounding box grown by this share of its size on every side
        (the artefact and the surface around it, which is what constrains ICP); an empty ROI then
        gives an empty cloud. None keeps the whole image.

    Returns
    -------
    points : (N, 3) float64
    in_roi : (N,) bool
    """
    d = frame.depth_m
    valid = np.isfinite(d)
    roi = np.asarray(roi_mask, dtype=bool) & valid
    if max_depth_m is None:
        max_depth_m = 2.0 * float(np.median(d[roi])) if roi.any() else np.inf
    with np.errstate(invalid="ignore"):
        keep = valid & (d <= max_depth_m)
    if crop is not None and not roi.any():
        return np.empty((0, 3)), np.empty(0, dtype=bool)
    if crop is not None:
        vv, uu = np.nonzero(roi)
        gv = int(np.ceil(crop * (vv.max() - vv.min() + 1))) + 2
        gu = int(np.ceil(crop * (uu.max() - uu.min() + 1))) + 2
        box = np.zeros_like(keep)
        box[max(0, vv.min() - gv):vv.max() + gv + 1, max(0, uu.min() - gu):uu.max() + gu + 1] = True
        keep &= box
    pts = frame.points_m("camera", mask=keep)
    v, u = np.nonzero(keep)
    return pts, roi[v, u]


def _o3d_cloud(points, voxel_m: float, normals_radius_m: float | None = None):
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    if voxel_m > 0:
        pc = pc.voxel_down_sample(voxel_m)
    if normals_radius_m is not None and len(pc.points) >= 3:
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=normals_radius_m, max_nn=16))
        pc.orient_normals_towards_camera_location(np.zeros(3))
    return pc


def _voxel_thin(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point (the centroid) per occupied voxel, in first-seen order."""
    if points.shape[0] == 0 or voxel_m <= 0:
        return points
    keys = np.floor(points / voxel_m).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    sums = np.zeros((first.shape[0], 3))
    np.add.at(sums, inverse, points)
    counts = np.bincount(inverse, minlength=first.shape[0])
    cent = sums / counts[:, None]
    return cent[np.argsort(first, kind="stable")]


@dataclass
class ScanResult:
    """A fused scan.

    Attributes
    ----------
    pipeline : str
    points_m : (M, 3) float64
        The artefact's fused points in the first frame's camera coordinates.
    poses : (K, 4, 4) float64
        ``T_ref_k`` used for every frame.
    n_frames : int
    n_lost : int
        Registration steps whose ICP fitness fell under ``LOW_FITNESS`` (0 for true poses); the thesis
        pipeline keeps the previous pose for those frames.
    fitness : (K - 1,) float64
        ICP fitness of each frame-to-frame step (empty for true poses).
    elapsed_s : float
    info : dict
    """

    pipeline: str
    points_m: np.ndarray
    poses: np.ndarray
    n_frames: int
    n_lost: int
    fitness: np.ndarray
    elapsed_s: float
    info: dict = field(default_factory=dict)

    @property
    def n_points(self) -> int:
        return int(self.points_m.shape[0])


def thesis_fusion(
    clouds,
    *,
    icp_voxel_m: float = ICP_VOXEL_M,
    max_corr_m: float = THESIS_MAX_CORR_M,
    append_radius_m: float = APPEND_RADIUS_M,
    method: str = THESIS_ICP_METHOD,
    max_iter: int = 30,
    poses=None,
) -> ScanResult:
    """The thesis' fusion: frame-to-frame ICP without an initial guess, append only new points.

    Parameters
    ----------
    clouds : sequence of (points (N, 3), in_roi (N,) bool), camera frames in capture order
        (see :func:`frame_cloud`). The whole cloud is registered; only ROI points are fused.
    icp_voxel_m : float
        Grid the clouds are thinned to for ICP.
    max_corr_m : float
        ICP correspondence gate.
    append_radius_m : float
        A frame's ROI point (thinned to this grid) joins the scan only when no scan point lies
        within this distance.
    method : {"point_to_plane", "point_to_point"}
        ICP objective (default ``THESIS_ICP_METHOD``).
    poses : (K, 4, 4), optional
        ``T_ref_k`` to use instead of the ICP chain (e.g. the true trajectory): the append rule alone,
        to tell what registration drift adds to the scan.

    Returns
    -------
    ScanResult
        Points in the first frame's camera coordinates.
    """
    t0 = time.perf_counter()
    clouds = list(clouds)
    if not clouds:
        raise ValueError("thesis_fusion needs at least one frame")
    if method not in ("point_to_plane", "point_to_point"):
        raise ValueError(f"method must be 'point_to_plane' or 'point_to_point', got {method!r}")
    icp_voxel_m = _check_positive(icp_voxel_m, "icp_voxel_m")
    max_corr_m = _check_positive(max_corr_m, "max_corr_m")
    append_radius_m = _check_positive(append_radius_m, "append_radius_m")
    checked = []
    for k, item in enumerate(clouds):
        try:
            pts, in_roi = item
        except (TypeError, ValueError):
            raise ValueError(f"clouds[{k}] must be a pair (points (N, 3), in_roi (N,) bool)") from None
        pts = _as_points(pts, f"clouds[{k}] points", min_points=0)   # drop invalid pixels first (frame_cloud does)
        in_roi = np.asarray(in_roi)
        if in_roi.shape != (pts.shape[0],) or in_roi.dtype != bool:
            raise ValueError(f"clouds[{k}] in_roi must be a bool array of shape ({pts.shape[0]},), got "
                             f"{in_roi.dtype} {in_roi.shape}")
        checked.append((pts, in_roi))
    clouds = checked
    fixed = None if poses is None else np.asarray(poses, dtype=np.float64)
    if fixed is not None and fixed.shape != (len(clouds), 4, 4):
        raise ValueError(f"poses must have shape ({len(clouds)}, 4, 4), got {fixed.shape}")
    poses = [np.eye(4) if fixed is None else fixed[0]]
    fitness = []
    prev = None
    scan = np.empty((0, 3))
    for k, (pts, in_roi) in enumerate(clouds):
        pts = np.asarray(pts, dtype=np.float64)
        in_roi = np.asarray(in_roi, dtype=bool)
        if fixed is not None:
            if k > 0:
                poses.append(fixed[k])
            cur = None
        else:
            nr = 3.0 * icp_voxel_m if method == "point_to_plane" else None
            cur = _o3d_cloud(pts, icp_voxel_m, normals_radius_m=nr) if pts.shape[0] >= 3 else None
        if k > 0 and fixed is None:
            T_step, fit = np.eye(4), 0.0
            if cur is not None and prev is not None and len(cur.points) >= 3 and len(prev.points) >= 3:
                res = icp(cur, prev, method, max_corr_m=max_corr_m, init=None, max_iter=max_iter)
                T_step, fit = np.asarray(res.T), res.fitness
                if fit < LOW_FITNESS:
                    # a lost step is not chained: the frame keeps the previous pose (point-to-plane on the
                    # simulated OAK-D-Lite pedal clouds ends with fitness 0 on all 99 steps, cause not known;
                    # chaining those put the poses 1e8 m away)
                    T_step = np.eye(4)
            fitness.append(fit)
            poses.append(poses[-1] @ T_step)
        if cur is not None:
            prev = cur
        roi_pts = _voxel_thin(pts[in_roi], append_radius_m)
        if roi_pts.shape[0]:
            moved = apply_transform(poses[-1], roi_pts)
            if scan.shape[0]:
                d, _ = cKDTree(scan).query(moved, distance_upper_bound=append_radius_m)
                moved = moved[~np.isfinite(d)]
            scan = np.vstack([scan, moved])
    fitness = np.asarray(fitness, dtype=np.float64)
    return ScanResult("thesis", scan, np.asarray(poses), len(clouds), int(np.count_nonzero(fitness < LOW_FITNESS)),
                        fitness, time.perf_counter() - t0,
                        {"icp_voxel_m": icp_voxel_m, "max_corr_m": max_corr_m, "append_radius_m": append_radius_m,
                         "method": method})


def _multiway_poses(clouds, voxel_m: float, loop_steps=(5,)):
    """Pose graph over odometry and loop edges, optimised by Open3D; returns (poses, odometry fitness)."""
    reg = o3d.pipelines.registration
    pcs = [_o3d_cloud(p, voxel_m, normals_radius_m=3.0 * voxel_m) for p, _ in clouds]
    n = len(pcs)
    coarse, fine = 5.0 * voxel_m, 1.5 * voxel_m

    def pair(src, tgt, init, stages):
        T = np.asarray(init, dtype=np.float64)
        fit = 0.0
        for g in stages:
            if len(pcs[src].points) < 3 or len(pcs[tgt].points) < 3:
                return T, 0.0, np.eye(6)
            r = icp(pcs[src], pcs[tgt], "point_to_plane", max_corr_m=g, init=T, max_iter=30)
            T, fit = np.asarray(r.T), r.fitness
        info = reg.get_information_matrix_from_point_clouds(pcs[src], pcs[tgt], stages[-1], T)
        return T, fit, info

    graph = reg.PoseGraph()
    graph.nodes.append(reg.PoseGraphNode(np.eye(4)))
    odo = [np.eye(4)]
    fitness = []
    for k in range(1, n):
        T, fit, info = pair(k, k - 1, np.eye(4), (coarse, fine))
        fitness.append(fit)
        odo.append(odo[-1] @ T)
        graph.nodes.append(reg.PoseGraphNode(odo[-1].copy()))
        graph.edges.append(reg.PoseGraphEdge(k, k - 1, T, info, uncertain=False))
    for k in range(n):
        for s in loop_steps:
            j = k - s
            if j < 0:
                continue
            init = np.linalg.inv(odo[j]) @ odo[k]
            T, fit, info = pair(k, j, init, (fine,))
            if fit >= LOW_FITNESS:
                graph.edges.append(reg.PoseGraphEdge(k, j, T, info, uncertain=True))
    option = reg.GlobalOptimizationOption(max_correspondence_distance=fine, edge_prune_threshold=0.25,
                                          preference_loop_closure=1.0, reference_node=0)
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        reg.global_optimization(graph, reg.GlobalOptimizationLevenbergMarquardt(),
                                reg.GlobalOptimizationConvergenceCriteria(), option)
    poses = np.array([np.asarray(node.pose) for node in graph.nodes])
    return poses, np.asarray(fitness, dtype=np.float64)


def open3d_fusion(
    frames,
    roi_masks,
    *,
    poses=None,
    clouds=None,
    icp_voxel_m: float = 1.5 * ICP_VOXEL_M,
    tsdf_voxel_m: float = TSDF_VOXEL_M,
    sdf_trunc_m: float | None = None,
    loop_steps=(5,),
) -> ScanResult:
    """Multiway registration (when ``poses`` is None) and TSDF integration of the ROI depth.

    Registration: each frame to the previous one (coarse-to-fine point-to-plane ICP from the identity),
    plus a loop-closure edge to the frame ``loop_steps`` back (started from the chained odometry), then
    Open3D's pose-graph optimisation (Levenberg-Marquardt, uncertain loop edges pruned).

    Parameters
    ----------
    frames : sequence of Frame
    roi_masks : sequence of (H, W) bool
        The artefact's pixels per frame; only those are integrated.
    poses : (K, 4, 4), optional
        ``T_ref_k`` to integrate with (e.g. the true trajectory expressed in the first camera frame);
        skips registration (pipeline ``"true_poses"``).
    clouds : sequence of (points, in_roi), optional
        Precomputed :func:`frame_cloud` results (computed here otherwise).
    icp_voxel_m, tsdf_voxel_m, sdf_trunc_m : float
        ICP grid, TSDF voxel and truncation (default 4 voxels).
    loop_steps : tuple of int
        Frame offsets of the loop-closure edges.

    Returns
    -------
    ScanResult
    """
    t0 = time.perf_counter()
    frames = list(frames)
    masks = [np.asarray(m, dtype=bool) for m in roi_masks]
    if len(frames) != len(masks) or not frames:
        raise ValueError("open3d_fusion needs one ROI mask per frame and at least one frame")
    if poses is None:
        if clouds is None:
            clouds = [frame_cloud(f, m) for f, m in zip(frames, masks)]
        poses, fitness = _multiway_poses(clouds, icp_voxel_m, loop_steps)
        pipeline = "open3d"
    else:
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape != (len(frames), 4, 4):
            raise ValueError(f"poses must have shape ({len(frames)}, 4, 4), got {poses.shape}")
        fitness = np.empty(0)
        pipeline = "true_poses"
    # The artefact's extent in the reference frame sets a cubic uniform volume (Open3D's scalable volume
    # extracts nothing in the Open3D 0.20 wheel).
    roi_ref = []
    for f, m, T in zip(frames, masks, poses):
        p = f.points_m("camera", mask=m)
        if p.shape[0]:
            roi_ref.append(apply_transform(T, p))
    if not roi_ref:
        return ScanResult(pipeline, np.empty((0, 3)), poses, len(frames),
                            int(np.count_nonzero(fitness < LOW_FITNESS)), fitness, time.perf_counter() - t0,
                            {"note": "no ROI points"})
    allp = np.vstack(roi_ref)
    lo = np.percentile(allp, 0.5, axis=0) - TSDF_MARGIN_M
    hi = np.percentile(allp, 99.5, axis=0) + TSDF_MARGIN_M
    length = float(np.max(hi - lo))
    res = int(min(TSDF_MAX_RESOLUTION, max(16, np.ceil(length / tsdf_voxel_m))))
    voxel = length / res
    trunc = 4.0 * voxel if sdf_trunc_m is None else float(sdf_trunc_m)
    centre = 0.5 * (lo + hi)
    vol = o3d.pipelines.integration.UniformTSDFVolume(
        length=length, resolution=res, sdf_trunc=trunc,
        color_type=o3d.pipelines.integration.TSDFVolumeColorType.NoColor, origin=centre - length / 2.0)
    for f, m, T in zip(frames, masks, poses):
        d = np.where(m & np.isfinite(f.depth_m), f.depth_m, 0.0).astype(np.float32)
        if not np.any(d > 0):
            continue
        K = f.intrinsics
        intr = o3d.camera.PinholeCameraIntrinsic(K.width, K.height, K.fx, K.fy, K.cx, K.cy)
        colour = o3d.geometry.Image(np.zeros(d.shape + (3,), np.uint8))
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            colour, o3d.geometry.Image(d), depth_scale=1.0, depth_trunc=float(d.max()) + 1.0,
            convert_rgb_to_intensity=False)
        vol.integrate(rgbd, intr, np.linalg.inv(T))
    pts = np.asarray(vol.extract_point_cloud().points, dtype=np.float64)
    return ScanResult(pipeline, pts, poses, len(frames), int(np.count_nonzero(fitness < LOW_FITNESS)), fitness,
                        time.perf_counter() - t0,
                        {"icp_voxel_m": icp_voxel_m, "tsdf_voxel_m": voxel, "sdf_trunc_m": trunc,
                         "loop_steps": list(loop_steps)})


# --------------------------------------------------------------------------- evaluation


@dataclass(frozen=True)
class ScanEvaluation:
    """A fused scan scored against the reference mesh.

    Attributes
    ----------
    e_m_m : float, metres
        E_m: mean distance of the registered scan points to the reference surface. The thesis takes
        the nearest neighbour in a dense sampling of the mesh; this is that definition's limit for an
        infinitely dense sampling (exact point-to-triangle distances, Open3D), free of the sampling
        bias of about half the sample spacing.
    stats : DistanceStats
        Of the exact distances.
    sampled_mean_m : float, metres
        The thesis' finite version: mean distance to the nearest of ``n_samples`` uniform mesh samples
        (:func:`~simsensors.metrology.measures.multiview_fusion_error` on the registration samples).
    errors_m : (M,) float64
        Per-point exact distances (for histograms).
    T_ref_world : (4, 4)
        Final transform of the scan's coordinates into the mesh (world) frame.
    fitness : float
        Share of the registered scan points within the last ICP gate of the mesh surface (exact
        distances: the distance to the nearest mesh sample would, on a mesh larger than the samples'
        spacing allows, mark even a perfect scan as unregistered).
    registered : bool
        ``fitness >= 0.5``; False means the scan could not be registered to the reference.
    """

    e_m_m: float
    stats: DistanceStats
    sampled_mean_m: float
    errors_m: np.ndarray
    T_ref_world: np.ndarray
    fitness: float
    registered: bool


def evaluate_scan(
    points_m,
    mesh_vertices,
    mesh_faces,
    init,
    rng,
    *,
    gates_m=(0.01, 0.005, 0.0025),
    n_samples: int = 60_000,
) -> ScanEvaluation:
    """Register a fused scan to the reference mesh (coarse-to-fine point-to-plane ICP) and compute E_m.

    Parameters
    ----------
    points_m : (M, 3) float64, scan coordinates
    mesh_vertices : (V, 3) float64, world frame
    mesh_faces : (F, 3) int
    init : (4, 4)
        Initial scan -> world transform (e.g. the true pose of the first frame: the scan starts where
        the sensor stood, as when a scan is placed on its reference by hand before ICP).
    rng : numpy.random.Generator
        For the mesh sampling.
    gates_m : tuple of float
        ICP correspondence gates, coarse to fine.
    n_samples : int
        Uniform mesh samples (with their normals) used as the ICP target and for ``sampled_mean_m``.

    Returns
    -------
    ScanEvaluation
    """
    rng = _check_rng(rng)
    pts = np.asarray(points_m, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 3:
        raise ValueError(f"the scan needs at least 3 points, got shape {pts.shape}")
    pts = _as_points(pts, "the scan")
    gates = [_check_positive(g, "gates_m entry") for g in gates_m]
    if not gates:
        raise ValueError("gates_m must hold one or more positive distances, got none")
    samples, normals = sample_mesh_surface(mesh_vertices, mesh_faces, n_samples, rng)
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(samples))
    target.normals = o3d.utility.Vector3dVector(normals)
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    T = np.asarray(init, dtype=np.float64)
    for g in gates:
        r = icp(source, target, "point_to_plane", max_corr_m=g, init=T, max_iter=50)
        if r.fitness > 0:
            T = np.asarray(r.T)
    moved = apply_transform(T, pts)
    nn, _ = cKDTree(samples).query(moved)
    exact = point_to_mesh_distance(moved, mesh_vertices, mesh_faces)
    fit = float(np.mean(exact <= gates[-1]))
    return ScanEvaluation(float(exact.mean()), DistanceStats.of(exact), float(nn.mean()), exact, T, fit,
                          bool(fit >= 0.5))
