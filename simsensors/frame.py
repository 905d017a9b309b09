"""The Frame a sensor returns: measured depth with reasons for invalid pixels, images, and exact truth."""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._optional import open3d as o3d
from .geometry import backproject, transform_points
from ._lazy import lazy_getattribute
from .scene.camera import Intrinsics

__all__ = ["Invalid", "Provenance", "Truth", "Frame", "erode_mask"]


class Invalid(enum.IntFlag):
    """Bit flags of ``Frame.invalid_reason`` (uint16). A pixel may carry several."""

    NONE = 0
    NO_RETURN = 1 << 0        # nothing measured there (no surface hit, no signal at all)
    OUT_OF_RANGE = 1 << 1     # outside the sensor's working range or ambiguity interval
    SHADOW = 1 << 2           # the sensor's emitter does not light this pixel (no pattern / no signal)
    LOW_CONFIDENCE = 1 << 3   # confidence / amplitude / correlation under the threshold
    SATURATED = 1 << 4        # raw signal clipped
    NO_OVERLAP = 1 << 5       # stereo: outside the field both imagers see
    LR_CHECK = 1 << 6         # stereo: left-right consistency failed
    LOW_TEXTURE = 1 << 7      # stereo: texture under the threshold
    FILTERED = 1 << 8         # removed by the sensor's post-processing (speckle, spatial, temporal)
    UNIQUENESS = 1 << 9       # stereo / structured light: second-best match too close

    @classmethod
    def describe(cls, value: int) -> list[str]:
        return [f.name for f in cls if f.value and value & f.value]


class Provenance(enum.IntEnum):
    """Where each pixel's depth value comes from: ``Frame.provenance`` (uint8), ``provenance.png`` in datasets.

    Only ``MEASURED`` depth was measured at that pixel in that frame; every other non-zero code marks depth the
    device's processing put there without a measurement of its own (what a real device outputs too, which is
    why the depth map keeps it)."""

    NONE = 0            # no depth (NaN in depth_m; invalid_reason says why)
    MEASURED = 1        # measured at this pixel in this frame
    HOLE_FILLED = 2     # filled in by the device's hole filling from neighbouring pixels (e.g. the D415's)
    TEMPORAL_HELD = 3   # carried over from an earlier frame by the device's temporal filter (persistence)
    ESTIMATED = 4       # predicted by a learned model from an image, not measured (the monocular estimator)

    @classmethod
    def describe(cls, value: int) -> str:
        return cls(int(value)).name


@dataclass(eq=False)
class Truth:
    """Exact ground truth seen by the depth imager (the frame's camera).

    depth_m : (H, W) float32 z-depth, NaN where no surface
    range_m : (H, W) float32 distance along the pixel ray, NaN where no surface
    normals_cam : (H, W, 3) float32 unit normals in the camera frame, facing the camera
    instance_id : (H, W) int32, 0 background, k the k-th scene object (parts of composites after)
    material_id : (H, W) int32, 0 background, else ``simsensors.scene.material_index(name)``
    surface_id : (H, W) int32, 0 background, else ``1000 * instance_id + k``: which of its object's surfaces
        the pixel shows (a board's front face, a pocket's floor, one sphere), described in the object's
        ``truth["surfaces"]`` (:mod:`simsensors.scene.surfaces`)
    """

    depth_m: np.ndarray
    range_m: np.ndarray | None = None
    normals_cam: np.ndarray | None = None
    instance_id: np.ndarray | None = None
    material_id: np.ndarray | None = None
    surface_id: np.ndarray | None = None

    __getattribute__ = lazy_getattribute


def erode_mask(mask: np.ndarray, px: int = 1) -> np.ndarray:
    """``mask`` (H, W) bool shrunk by ``px`` pixels (8-neighbourhood: a pixel stays if every pixel within
    ``px`` in x and y is in the mask; the image border counts as outside). Drops the outline pixels whose
    footprint straddles an edge (mixed pixels of a real sensor, a noisy sensor's bleeding outline)."""
    m = np.asarray(mask, dtype=bool)
    px = int(px)
    if px < 0:
        raise ValueError(f"px must be >= 0, got {px}")
    if px == 0 or not m.any():
        return m.copy()
    H, W = m.shape
    pad = np.pad(m, px, constant_values=False)
    # a (2 px + 1)^2 box: all inside <=> the box sum equals its size (summed-area table)
    c = np.pad(np.cumsum(np.cumsum(pad, 0, dtype=np.int64), 1), ((1, 0), (1, 0)))
    k = 2 * px + 1
    box = c[k:k + H, k:k + W] - c[:H, k:k + W] - c[k:k + H, :W] + c[:H, :W]
    return m & (box == k * k)


#: the files :meth:`Frame.save_points` writes for a frame without valid points (no vertices)
_EMPTY_CLOUD = {
    ".ply": (b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty double x\nproperty double y\n"
             b"property double z\nend_header\n"),
    ".pcd": (b"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\n"
             b"COUNT 1 1 1\nWIDTH 0\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 0\nDATA binary\n"),
}


@dataclass(eq=False)
class Frame:
    """One capture.

    depth_m : (H, W) float32 z-depth in the camera frame, NaN where invalid
    invalid_reason : (H, W) uint16 :class:`Invalid` flags (0 where valid)
    intrinsics : Intrinsics of ``depth_m``
    T_world_cam : (4, 4) float64 camera-to-world pose
    truth : Truth on the same pixel grid
    confidence : (H, W) float32 in [0, 1] or None
    images : named extra images (IR, RGB, amplitude, disparity, ...)
    sensor, preset, seed : what produced the frame
    meta : free-form JSON-serialisable details (timings, parameters)
    provenance : (H, W) uint8 :class:`Provenance` codes; None when made gives MEASURED where depth is finite
        and NONE elsewhere (the sensors whose processing invents depth pass their own)
    """

    depth_m: np.ndarray
    invalid_reason: np.ndarray
    intrinsics: Intrinsics
    T_world_cam: np.ndarray
    truth: Truth
    confidence: np.ndarray | None = None
    images: dict = field(default_factory=dict)
    sensor: str = ""
    preset: str | None = None
    seed: int = 0
    meta: dict = field(default_factory=dict)
    provenance: np.ndarray | None = None

    def __post_init__(self):
        H, W = self.intrinsics.height, self.intrinsics.width
        self.depth_m = np.asarray(self.depth_m, dtype=np.float32)
        self.invalid_reason = np.asarray(self.invalid_reason, dtype=np.uint16)
        if self.depth_m.shape != (H, W) or self.invalid_reason.shape != (H, W):
            raise ValueError(f"depth_m {self.depth_m.shape} and invalid_reason {self.invalid_reason.shape} "
                             f"must match the intrinsics (H, W) = ({H}, {W})")
        self.T_world_cam = np.asarray(self.T_world_cam, dtype=np.float64)
        finite = np.isfinite(self.depth_m)
        if self.provenance is None:
            self.provenance = np.where(finite, np.uint8(Provenance.MEASURED), np.uint8(Provenance.NONE))
        else:
            prov = np.asarray(self.provenance)
            if prov.shape != (H, W):
                raise ValueError(f"provenance {prov.shape} must match the intrinsics (H, W) = ({H}, {W})")
            self.provenance = prov.astype(np.uint8)
            codes = {int(c) for c in Provenance}
            if not set(np.unique(self.provenance).tolist()) <= codes:
                raise ValueError(f"provenance holds codes outside {sorted(codes)} (simsensors.frame.Provenance)")
            if np.any((self.provenance == 0) == finite):
                raise ValueError("provenance must be NONE (0) exactly where depth_m is NaN")

    @property
    def valid(self) -> np.ndarray:
        """``(H, W)`` bool: finite depth."""
        return np.isfinite(self.depth_m)

    def surface_mask(self, surface_id: int, erode_px: int = 0) -> np.ndarray:
        """(H, W) bool: the pixels whose truth shows surface ``surface_id`` (``truth.surface_id``), eroded by
        ``erode_px`` pixels (:func:`erode_mask`)."""
        if self.truth.surface_id is None:
            raise ValueError("this frame has no per-surface truth (truth.surface_id)")
        return erode_mask(self.truth.surface_id == int(surface_id), erode_px)

    def within_band(self, mask: np.ndarray | None, band_m: float) -> np.ndarray:
        """``mask`` (all pixels if None) restricted to the pixels whose measured depth lies within ``band_m``
        of the truth depth (for noisy sensors: drops the outline pixels that read the background)."""
        if not band_m >= 0:
            raise ValueError(f"band_m must be >= 0, got {band_m!r}")
        err = np.abs(self.depth_m.astype(np.float64) - self.truth.depth_m)
        m = np.ones(self.depth_m.shape, bool) if mask is None else np.asarray(mask, dtype=bool)
        return m & np.isfinite(err) & (err <= band_m)

    def points_m(self, frame: str = "camera", mask: np.ndarray | None = None) -> np.ndarray:
        """Valid points ``(N, 3)`` float64 in raster order, in the ``"camera"`` or ``"world"`` frame.

        ``mask`` (H, W) bool selects pixels further (e.g. ``frame.truth.instance_id == 2``)."""
        if mask is not None and np.shape(mask) != np.shape(self.depth_m):
            raise ValueError(f"mask has shape {np.shape(mask)}, the frame's depth map {np.shape(self.depth_m)}")
        p = backproject(self.depth_m, self.intrinsics, mask)
        if frame == "camera":
            return p
        if frame == "world":
            return transform_points(self.T_world_cam, p)
        raise ValueError(f"frame must be 'camera' or 'world', got {frame!r}")

    def to_open3d(self, frame: str = "camera", mask: np.ndarray | None = None):
        """``open3d.geometry.PointCloud`` of :meth:`points_m`."""
        pc = o3d.geometry.PointCloud()
        pc.points = o3d.utility.Vector3dVector(self.points_m(frame, mask))
        return pc

    def save_points(self, path, frame: str = "camera") -> Path:
        """Write the valid points as ``.ply`` or ``.pcd`` (by suffix), atomically."""
        path = Path(path)
        if path.suffix.lower() not in (".ply", ".pcd"):
            raise ValueError(f"point cloud path must end in .ply or .pcd, got {path.name}")
        tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
        try:
            if not self.valid.any():
                # Open3D refuses to write an empty cloud; a frame with no valid pixel is a valid empty file
                tmp.write_bytes(_EMPTY_CLOUD[path.suffix.lower()])
            elif not o3d.io.write_point_cloud(str(tmp), self.to_open3d(frame), write_ascii=False):
                raise OSError(f"could not write {path}")
            tmp.replace(path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return path

    save_ply = save_points
    save_pcd = save_points

    def summary(self) -> dict:
        valid = self.valid
        d = self.depth_m[valid]
        td = self.truth.depth_m
        both = valid & np.isfinite(td)
        err = (self.depth_m - td)[both]
        return {"sensor": self.sensor, "preset": self.preset, "seed": self.seed,
                "size": [self.intrinsics.width, self.intrinsics.height],
                "valid_pct": float(100.0 * valid.mean()),
                "depth_min_m": float(d.min()) if d.size else None,
                "depth_max_m": float(d.max()) if d.size else None,
                "mean_error_mm": float(1e3 * err.mean()) if err.size else None,
                "rmse_mm": float(1e3 * np.sqrt(np.mean(err ** 2))) if err.size else None,
                "provenance_pct": {c.name.lower(): float(100.0 * np.mean(self.provenance == c))
                                   for c in Provenance if c and np.any(self.provenance == c)}}
