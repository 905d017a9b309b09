"""The one place for geometric conventions: pixels, rays, range vs z-depth, poses.

Conventions (docs/conventions.md)
---------------------------------
* Camera frame is OpenCV's: x right, y down, z forward (optical axis).
* Pixel ``(u, v)`` has its centre at image coordinates ``(u, v)``; a centred principal point of a
  640 x 480 image is ``cx = 319.5, cy = 239.5``.
* ``depth_m`` is z-depth (coordinate along the optical axis); ``range_m`` is the Euclidean distance
  from the optical centre along the ray. :func:`range_to_depth` / :func:`depth_to_range` are the only
  conversions between the two in the package (the renderer first corrects Mitsuba's near-clip offset of
  its ``aov`` depth, which is neither, by ``near / cos`` of the pixel ray).
* ``T_world_cam`` maps camera coordinates to world coordinates (4 x 4, float64).
"""
from __future__ import annotations

import functools

import numpy as np

__all__ = [
    "pixel_grid",
    "pixel_rays_cam",
    "range_to_depth",
    "depth_to_range",
    "backproject",
    "project",
    "look_at",
    "rotation_xyz_deg",
    "transform_points",
    "invert_transform",
    "register_depth",
    "camera_pose_problem",
    "MAX_COORDINATE_M",
]

#: the largest coordinate (metres, each axis) a scene object, its extent or a camera pose may reach: the
#: renderer computes in float32, whose spacing at 1e5 m is 2**-7 m (about 8 mm), and a camera or vertex at
#: 1e30 m rendered an empty frame without a word
MAX_COORDINATE_M = 1e5


def pixel_grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates ``u, v`` of an image, each ``(H, W)`` float64."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return u, v


def pixel_rays_cam(intrinsics, normalize: bool = True) -> np.ndarray:
    """Ray directions through every pixel centre in the camera frame.

    Parameters
    ----------
    intrinsics : Intrinsics
        Pinhole intrinsics (fx, fy, cx, cy, width, height). Distortion is not applied here.
    normalize : bool
        If True, unit vectors; otherwise directions with z = 1.

    Returns
    -------
    dirs : (H, W, 3) float64
    """
    u, v = pixel_grid(intrinsics.width, intrinsics.height)
    x = (u - intrinsics.cx) / intrinsics.fx
    y = (v - intrinsics.cy) / intrinsics.fy
    d = np.stack([x, y, np.ones_like(x)], axis=-1)
    if normalize:
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d


@functools.lru_cache(maxsize=16)
def _cos_theta(intrinsics) -> np.ndarray:
    """Cosine between each pixel's ray and the optical axis, ``(H, W)`` float32 (cached, read-only)."""
    c = pixel_rays_cam(intrinsics, normalize=True)[..., 2].astype(np.float32)
    c.flags.writeable = False
    return c


def range_to_depth(range_m: np.ndarray, intrinsics) -> np.ndarray:
    """Convert range along the pixel ray to z-depth. ``(H, W)`` in, same shape out; NaN stays NaN."""
    range_m = np.asarray(range_m)
    _check_image_shape(range_m, intrinsics, "range_m")
    return (range_m * _cos_theta(intrinsics)).astype(range_m.dtype, copy=False)


def depth_to_range(depth_m: np.ndarray, intrinsics) -> np.ndarray:
    """Convert z-depth to range along the pixel ray. ``(H, W)`` in, same shape out."""
    depth_m = np.asarray(depth_m)
    _check_image_shape(depth_m, intrinsics, "depth_m")
    return (depth_m / _cos_theta(intrinsics)).astype(depth_m.dtype, copy=False)


def _check_image_shape(img: np.ndarray, intrinsics, name: str) -> None:
    if img.shape[:2] != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"{name} has shape {img.shape[:2]}, intrinsics expect (H, W) = "
            f"({intrinsics.height}, {intrinsics.width})"
        )


def backproject(depth_m: np.ndarray, intrinsics, mask: np.ndarray | None = None) -> np.ndarray:
    """Back-project a z-depth image to camera-frame points.

    Parameters
    ----------
    depth_m : (H, W) float
        z-depth in metres, NaN (or non-finite) where invalid.
    intrinsics : Intrinsics
    mask : (H, W) bool, optional
        Extra selection of pixels.

    Returns
    -------
    points_m : (N, 3) float64
        Valid points in raster order (row-major), camera frame.
    """
    depth_m = np.asarray(depth_m, dtype=np.float64)
    _check_image_shape(depth_m, intrinsics, "depth_m")
    valid = np.isfinite(depth_m) & (depth_m > 0)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    v, u = np.nonzero(valid)
    z = depth_m[v, u]
    x = (u - intrinsics.cx) / intrinsics.fx * z
    y = (v - intrinsics.cy) / intrinsics.fy * z
    return np.stack([x, y, z], axis=-1)


def project(points_cam: np.ndarray, intrinsics) -> np.ndarray:
    """Project camera-frame points ``(N, 3)`` to pixel coordinates ``(N, 2)`` (u, v), pinhole."""
    p = np.asarray(points_cam, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points_cam must be (N, 3), got {p.shape}")
    u = intrinsics.fx * p[:, 0] / p[:, 2] + intrinsics.cx
    v = intrinsics.fy * p[:, 1] / p[:, 2] + intrinsics.cy
    return np.stack([u, v], axis=-1)


def look_at(position_m, target_m, up=(0.0, -1.0, 0.0)) -> np.ndarray:
    """Camera pose ``T_world_cam`` (4 x 4) for an OpenCV camera at ``position_m`` looking at ``target_m``.

    ``up`` is the world direction that should appear *up* in the image (i.e. opposite to the camera's
    +y axis). The default ``(0, -1, 0)`` gives the identity pose for a camera at the origin looking
    along +z.
    """
    p = np.asarray(position_m, dtype=np.float64)
    z = np.asarray(target_m, dtype=np.float64) - p
    nz = np.linalg.norm(z)
    if nz < 1e-12:
        raise ValueError("look_at: position and target coincide")
    z /= nz
    up = np.asarray(up, dtype=np.float64)
    x = np.cross(-up, z)  # image right = down x forward
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise ValueError("look_at: 'up' is parallel to the viewing direction")
    x /= nx
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, p
    return T


def rotation_xyz_deg(angles_deg) -> np.ndarray:
    """Rotation matrix for rotations about the world x, then y, then z axes (degrees): ``Rz @ Ry @ Rx``."""
    ax, ay, az = np.deg2rad(np.asarray(angles_deg, dtype=np.float64))
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4 x 4 transform to ``(N, 3)`` points."""
    p = np.asarray(points, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def rigid_transform_problem(T, tol: float = 1e-6) -> str | None:
    """Why ``T`` is not a finite rigid 4 x 4 transform (orthonormal rotation with det +1, last row
    0 0 0 1), or None when it is one. Camera poses must be rigid: Mitsuba refuses a scaled camera, and a NaN
    pose renders nothing."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        return f"expected a 4x4 matrix, got shape {T.shape}"
    if not np.all(np.isfinite(T)):
        return "expected finite numbers, got NaN or infinity"
    if np.max(np.abs(T[3] - [0.0, 0.0, 0.0, 1.0])) > tol:
        return f"last row must be [0, 0, 0, 1], got {T[3].tolist()}"
    R = T[:3, :3]
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err > tol:
        return f"rotation block is not orthonormal (max |R^T R - I| = {err:.3g}, tolerance {tol:g}): a scale or shear?"
    det = float(np.linalg.det(R))
    if det < 0:
        return f"rotation block has det {det:.6g} (a reflection); expected det +1"
    return None


def camera_pose_problem(T, tol: float = 1e-6) -> str | None:
    """Why ``T`` cannot be a camera pose ``T_world_cam``, or None: a finite rigid transform
    (:func:`rigid_transform_problem`) whose translation lies within +-:data:`MAX_COORDINATE_M` on every axis."""
    why = rigid_transform_problem(T, tol)
    if why:
        return why
    t = np.asarray(T, dtype=np.float64)[:3, 3]
    if float(np.max(np.abs(t))) > MAX_COORDINATE_M:
        return (f"translation {[float(f'{x:.6g}') for x in t]} m lies beyond +-{MAX_COORDINATE_M:g} m on an axis "
                f"(the renderer computes in float32)")
    return None


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4 x 4 transform."""
    R, t = T[:3, :3], T[:3, 3]
    Ti = np.eye(4)
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ t
    return Ti


#: widening of a source pixel's projected footprint in :func:`register_depth` (``footprint=True``), in
#: destination pixels: closes the slivers between neighbours on a sloped surface, not occlusion shadows
FOOTPRINT_SLACK_PX = 0.05


def register_depth(depth_m: np.ndarray, K_src, K_dst, T_dst_src: np.ndarray | None = None, *,
                   footprint: bool = False) -> np.ndarray:
    """Register a z-depth map onto another camera's pixel grid (forward projection, z-buffer).

    Every valid source pixel is back-projected, moved into the destination camera frame by ``T_dst_src`` and
    written to the destination pixel it falls in; where several land in one pixel the nearest wins. This is
    OpenNI's registration (the Pepper's Xtion): a 320 x 240 map of the same camera lands on a quarter of the
    pixels of a 640 x 480 grid.

    ``footprint=True`` writes each source pixel to every destination pixel whose centre lies inside the
    projection of the source pixel's area (its two opposite corners at its depth), or to the nearest one when
    no centre does, as librealsense's ``align`` does (``align_images`` fills the box between the projected
    corners): a source grid sparser than the destination leaves no holes, occlusion shadows stay empty.

    Parameters
    ----------
    depth_m : (Hs, Ws) float, metres, NaN (or <= 0) where invalid
    K_src, K_dst : Intrinsics of the source and destination cameras
    T_dst_src : (4, 4), optional
        Maps source-camera coordinates to destination-camera coordinates (identity when None).

    Returns
    -------
    (K_dst.height, K_dst.width) float32 z-depth in the destination camera, NaN where no source point landed.
    """
    d = np.asarray(depth_m, dtype=np.float64)
    if d.shape != (K_src.height, K_src.width):
        raise ValueError(f"depth_m has shape {d.shape}, the source intrinsics expect {(K_src.height, K_src.width)}")
    identity = T_dst_src is None or np.allclose(T_dst_src, np.eye(4), atol=1e-12)
    same_grid = all(getattr(K_src, k) == getattr(K_dst, k) for k in ("width", "height", "fx", "fy", "cx", "cy"))
    if identity and same_grid:
        out = d.astype(np.float32)
        out[~(np.isfinite(out) & (out > 0))] = np.nan
        return out
    T = None if identity else np.asarray(T_dst_src, dtype=np.float64)
    if T is not None and T.shape != (4, 4):
        raise ValueError(f"T_dst_src must be (4, 4), got {T.shape}")
    if T is not None and not np.all(np.isfinite(T)):
        raise ValueError("T_dst_src must be finite, got NaN or infinite entries")
    from ._geometry_kernels import register_depth_kernel  # deferred: numba (0.35 s) loads on first use
    out = register_depth_kernel(np.ascontiguousarray(d), np.array([K_src.fx, K_src.fy, K_src.cx, K_src.cy], float),
                                np.array([K_dst.fx, K_dst.fy, K_dst.cx, K_dst.cy], float),
                                np.eye(4) if T is None else np.ascontiguousarray(T), T is not None,
                                int(K_dst.height), int(K_dst.width), bool(footprint), float(FOOTPRINT_SLACK_PX))
    out[~np.isfinite(out)] = np.nan
    return out.reshape(K_dst.height, K_dst.width).astype(np.float32)
