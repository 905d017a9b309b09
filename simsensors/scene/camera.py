"""Camera intrinsics and lens distortion (pure data).

Pinhole model with OpenCV's pixel convention (pixel centre at integer coordinates, see
:mod:`simsensors.geometry`) and Brown-Conrady distortion coefficients in OpenCV's order
``(k1, k2, p1, p2, k3)``. Distortion is carried as data; sensors that need it resample the rendered
pinhole image.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Intrinsics", "Distortion", "MAX_IMAGE_SIDE_PX", "MAX_IMAGE_PIXELS", "image_size_problem"]

#: the widest or tallest image (pixels) a sensor may render: OpenCV's remap (the lens, cover and alignment models
#: of the sensors) refuses images of SHRT_MAX = 32767 px a side or more, and 2**14 leaves room for the grids of
#: twice the output size some sensors render (the Pepper's colour grid, the Xtion's oversampled pattern).
#: Unbounded, 10000000 x 1 px rendered for 14 s and failed only when the frame was written (issue 28)
MAX_IMAGE_SIDE_PX = 16384
#: the most pixels of one image: 2**26 (64 MP, e.g. 8192 x 8192). The truth render alone peaks at about 170 bytes
#: a pixel (measured: 7.9 GB at 100000 x 480), so 64 MP is about 11 GB, the most a 24 GB machine renders and
#: processes; and an image of up to 16 float32 channels keeps its element count within 2**30, below the int32
#: element limit (2**31 - 1) of OpenCV's Mat and of 32-bit array indices
MAX_IMAGE_PIXELS = 2 ** 26


def image_size_problem(width, height) -> str | None:
    """Why an image of ``width`` x ``height`` pixels is too large to render (:data:`MAX_IMAGE_SIDE_PX` a side,
    :data:`MAX_IMAGE_PIXELS` in all), or None."""
    w, h = int(width), int(height)
    if min(w, h) < 1:
        return f"{w} x {h} px, with no pixel"
    if max(w, h) > MAX_IMAGE_SIDE_PX:
        return f"{w} x {h} px, a side above the {MAX_IMAGE_SIDE_PX} px an image may have"
    if w * h > MAX_IMAGE_PIXELS:
        return (f"{w} x {h} px, {w * h / 2 ** 20:.1f} MP: more than the {MAX_IMAGE_PIXELS // 2 ** 20} MP an image "
                f"may have")
    return None


@dataclass(frozen=True)
class Distortion:
    """Brown-Conrady coefficients in OpenCV order; all zero means an ideal pinhole."""

    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    @property
    def coeffs(self) -> np.ndarray:
        """``(5,)`` float64 in OpenCV order ``(k1, k2, p1, p2, k3)``."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3], dtype=np.float64)

    @property
    def is_zero(self) -> bool:
        return not np.any(self.coeffs)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an imager.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (OpenCV convention: centred is ``(width - 1) / 2``).
    distortion : Distortion
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: Distortion = field(default_factory=Distortion)

    def __post_init__(self):
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v <= 0:
                raise ValueError(f"Intrinsics.{name} must be a positive integer, got {v!r}")
        for name in ("fx", "fy"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0):
                raise ValueError(f"Intrinsics.{name} must be a positive finite number, got {v!r}")
        for name in ("cx", "cy"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v)):
                raise ValueError(f"Intrinsics.{name} must be a finite number, got {v!r}")

    @classmethod
    def from_fov(cls, width: int, height: int, fov_x_deg: float, fov_y_deg: float | None = None,
                 distortion: Distortion | None = None) -> "Intrinsics":
        """Intrinsics with a centred principal point from horizontal (and optionally vertical) FOV.

        With only ``fov_x_deg`` the pixels are square (fy = fx).
        """
        if not (0 < fov_x_deg < 180):
            raise ValueError(f"fov_x_deg must be in (0, 180), got {fov_x_deg}")
        fx = width / (2.0 * math.tan(math.radians(fov_x_deg) / 2.0))
        if fov_y_deg is None:
            fy = fx
        else:
            if not (0 < fov_y_deg < 180):
                raise ValueError(f"fov_y_deg must be in (0, 180), got {fov_y_deg}")
            fy = height / (2.0 * math.tan(math.radians(fov_y_deg) / 2.0))
        return cls(int(width), int(height), fx, fy, (width - 1) / 2.0, (height - 1) / 2.0,
                   distortion or Distortion())

    @property
    def K(self) -> np.ndarray:
        """``(3, 3)`` float64 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def fov_x_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.width / (2.0 * self.fx)))

    @property
    def fov_y_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.height / (2.0 * self.fy)))

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``."""
        return (self.height, self.width)

    def scaled(self, factor: float) -> "Intrinsics":
        """Intrinsics of the same camera resampled by ``factor`` (e.g. 0.5 for 640x480 -> 320x240).

        Pixel centres follow the OpenCV convention: ``c' = (c + 0.5) * factor - 0.5``.
        """
        w, h = int(round(self.width * factor)), int(round(self.height * factor))
        return Intrinsics(w, h, self.fx * factor, self.fy * factor,
                          (self.cx + 0.5) * factor - 0.5, (self.cy + 0.5) * factor - 0.5, self.distortion)

    def to_dict(self) -> dict:
        d = {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
             "cx": self.cx, "cy": self.cy}
        if not self.distortion.is_zero:
            d["distortion"] = self.distortion.coeffs.tolist()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Intrinsics":
        dist = Distortion(*d["distortion"]) if "distortion" in d else Distortion()
        return cls(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]),
                   float(d["cx"]), float(d["cy"]), dist)

    def to_open3d_json(self) -> dict:
        """The JSON layout Open3D's ``read_pinhole_camera_intrinsic`` reads (column-major K)."""
        return {"width": self.width, "height": self.height,
                "intrinsic_matrix": self.K.T.reshape(-1).tolist()}
