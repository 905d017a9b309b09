"""A folder of depth captures of a flat target at several distances: reading it, writing a synthetic one, and
the plane measures taken on it (per distance: temporal noise and the distance the target is read at).

Layout (docs/calibration.md)::

    DIR/intrinsics.json          Open3D PinholeCameraIntrinsic JSON of the depth images (what `simsensors
                                 render` writes): width, height, intrinsic_matrix (column-major K)
    DIR/<distance_mm>/*.png      uint16 depth PNGs of the target at that nominal distance (mm, a whole
                                 number; 0 = invalid), several frames of the unmoved camera and target
    DIR/<label>/*.png            a folder whose name is not a whole number: a distance without a nominal
                                 value (noise only; its distance is the measured one)

The depth scale (PNG units per metre) is the caller's: 5000 (simsensors, TUM RGB-D) or 1000 (RealSense,
most ROS drivers).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._files import atomic_write_bytes, atomic_write_text
from ..geometry import backproject
from ..scene.camera import Intrinsics

__all__ = ["CalibrationError", "Captures", "read_captures", "plane_measures", "DistanceMeasure", "ROI_FRACTION",
           "TRIM_SHARE", "write_captures"]

#: share of the image (each axis, centred) the measures use: the target must fill it
ROI_FRACTION = 0.5
#: share of the worst plane residuals a trimmed fit drops (three passes)
TRIM_SHARE = 0.2


class CalibrationError(ValueError):
    """Bad input to the calibration (a missing or malformed file, too few frames): one line naming it."""


@dataclass
class Captures:
    """Depth frames per distance: ``frames[label]`` is a list of (H, W) float32 z-depth (m, NaN invalid);
    ``nominal_m[label]`` the nominal distance or None."""

    intrinsics: Intrinsics
    frames: dict = field(default_factory=dict)
    nominal_m: dict = field(default_factory=dict)
    source: str = ""


def _read_intrinsics(path: Path) -> Intrinsics:
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        K = np.asarray(d["intrinsic_matrix"], float).reshape(3, 3).T       # Open3D: column-major
        return Intrinsics(int(d["width"]), int(d["height"]), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]),
                          float(K[1, 2]))
    except FileNotFoundError:
        raise CalibrationError(f"{path}: no intrinsics.json (Open3D PinholeCameraIntrinsic JSON) in the folder") \
            from None
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise CalibrationError(f"{path}: not an Open3D intrinsics JSON ({type(e).__name__}: {e})") from None


def read_captures(directory, units_per_m: float = 5000.0, nominal: bool = True) -> Captures:
    """Read a capture folder (module docstring). ``nominal=False`` ignores the distances in folder names
    (noise only)."""
    import cv2  # deferred: OpenCV (PNG decoding) loads only when captures are read

    root = Path(directory)
    if not root.is_dir():
        raise CalibrationError(f"{root}: not a directory of captures")
    if not (isinstance(units_per_m, (int, float)) and math.isfinite(units_per_m) and units_per_m > 0):
        raise CalibrationError(f"depth scale must be a positive number of PNG units per metre, got {units_per_m!r}")
    K = _read_intrinsics(root / "intrinsics.json")
    caps = Captures(K, source=str(root))
    for sub in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        pngs = sorted(sub.glob("*.png"))
        if not pngs:
            continue
        frames = []
        for f in pngs:
            img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
            if img is None or img.dtype != np.uint16 or img.ndim != 2:
                raise CalibrationError(f"{f}: not a single-channel 16-bit depth PNG")
            if img.shape != (K.height, K.width):
                raise CalibrationError(f"{f}: {img.shape[1]} x {img.shape[0]} px, the intrinsics say "
                                       f"{K.width} x {K.height}")
            z = img.astype(np.float32) / np.float32(units_per_m)
            z[img == 0] = np.nan
            frames.append(z)
        caps.frames[sub.name] = frames
        caps.nominal_m[sub.name] = int(sub.name) / 1000.0 if nominal and sub.name.isdigit() else None
    if not caps.frames:
        raise CalibrationError(f"{root}: no <distance_mm>/*.png folders with depth PNGs")
    return caps


def write_captures(directory, frames_by_distance: dict, intrinsics: Intrinsics, units_per_m: float = 5000.0) -> Path:
    """Write ``{distance_mm: [depth_m, ...]}`` as a capture folder (refuses a folder that exists: it never
    writes over a user's files). Depth is rounded to the PNG units, 0 where invalid or unrepresentable."""
    import cv2  # deferred: OpenCV (PNG encoding)

    root = Path(directory)
    if root.exists():
        raise CalibrationError(f"{root} exists; captures are written into a new folder only")
    atomic_write_text(root / "intrinsics.json", json.dumps(intrinsics.to_open3d_json(), indent=1) + "\n")
    for dist, frames in frames_by_distance.items():
        for i, z in enumerate(frames):
            q = np.round(np.nan_to_num(np.asarray(z, np.float64), nan=0.0) * units_per_m)
            q = np.where((q > 0) & (q < 65536), q, 0).astype(np.uint16)
            ok, buf = cv2.imencode(".png", q)
            if not ok:
                raise CalibrationError(f"could not encode frame {i} at {dist} mm")
            atomic_write_bytes(root / str(int(dist)) / f"{i:06d}.png", buf.tobytes())
    return root


@dataclass
class DistanceMeasure:
    """The measures of one distance: ``distance_m`` the target's distance along the optical axis (median of
    the per-frame plane fits), ``noise_m`` the temporal noise (per-pixel std over the frames, median over the
    region), ``valid_fraction`` of the region's pixels over the frames, ``n_frames``."""

    label: str
    nominal_m: float | None
    distance_m: float
    noise_m: float
    valid_fraction: float
    n_frames: int

    @property
    def bias_m(self) -> float | None:
        return None if self.nominal_m is None else self.distance_m - self.nominal_m


def _region(K: Intrinsics, frac: float = ROI_FRACTION) -> np.ndarray:
    m = np.zeros((K.height, K.width), bool)
    h0, w0 = int(round(K.height * (1 - frac) / 2)), int(round(K.width * (1 - frac) / 2))
    m[h0:K.height - h0, w0:K.width - w0] = True
    return m


def plane_distance(depth_m: np.ndarray, K: Intrinsics, region: np.ndarray) -> float:
    """Distance along the optical axis of a trimmed least-squares plane through the region's valid points: the
    plane by SVD, then three passes dropping the :data:`TRIM_SHARE` largest residuals (robust to flying pixels
    and holes' edges). NaN with fewer than 10 points."""
    pts = backproject(depth_m, K, region & np.isfinite(depth_m)).astype(np.float64)
    if pts.shape[0] < 10:
        return float("nan")
    keep = np.ones(pts.shape[0], bool)
    for _ in range(4):
        c = pts[keep].mean(axis=0)
        n = np.linalg.svd(pts[keep] - c, full_matrices=False)[2][-1]
        r = np.abs((pts - c) @ n)
        keep = r <= np.quantile(r, 1.0 - TRIM_SHARE)
    if abs(n[2]) < 1e-6:
        return float("nan")
    return float(n @ c / n[2])          # the plane's point on the optical axis: t (0, 0, 1), n . (t e_z - c) = 0


def plane_measures(frames: list, K: Intrinsics, label: str = "", nominal_m: float | None = None,
                   frac: float = ROI_FRACTION) -> DistanceMeasure:
    """:class:`DistanceMeasure` of the frames of one distance (at least two for the temporal noise)."""
    if len(frames) < 2:
        raise CalibrationError(f"distance {label!r}: {len(frames)} frame(s); the temporal noise needs at least 2")
    region = _region(K, frac)
    stack = np.stack([np.asarray(f, np.float64) for f in frames])
    dists = [plane_distance(f, K, region) for f in frames]
    ok = np.isfinite(stack)
    # pixels valid in every frame carry a temporal std; the median over them is robust to a few bad ones
    full = ok.all(axis=0) & region
    noise = float(np.median(np.std(stack[:, full], axis=0, ddof=1))) if full.sum() >= 10 else float("nan")
    return DistanceMeasure(label, nominal_m, float(np.nanmedian(dists)) if np.isfinite(dists).any() else float("nan"),
                           noise, float(ok[:, region].mean()), len(frames))
