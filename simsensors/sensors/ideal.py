"""Ideal depth sensor: the measurement equals the exact truth.

Physical chain: none; the depth of each pixel is the z-depth of the first surface along the ray through
the pixel centre (cast by the renderer). Pixels outside ``[min_range_m, max_range_m]`` (z-depth) are
flagged OUT_OF_RANGE; pixels that hit nothing are NO_RETURN. Use it as the reference in unit tests of
point-cloud and metrology algorithms.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..frame import Frame, Invalid, Truth
from ..render.request import Imager, RenderRequest, raw
from ..scene.camera import Intrinsics
from .base import Sensor, check_rules, finite, fov, image_side, non_negative, positive, samples

__all__ = ["IdealSensor"]


@dataclass(frozen=True)
class IdealParams:
    width: int = image_side(640)
    height: int = image_side(480)
    fov_x_deg: float = fov(60.0)      # arbitrary default; set any FOV or explicit intrinsics
    fov_y_deg: float | None = fov(None)   # None: square pixels
    fx: float | None = positive(None)
    fy: float | None = positive(None)
    cx: float | None = finite(None)
    cy: float | None = finite(None)
    min_range_m: float = non_negative(0.0, below="max_range_m")
    max_range_m: float = positive(float("inf"), inf_ok=True)   # inf: no far limit
    rgb: bool = False                  # also render a colour image (path tracer, scene lights)
    rgb_spp: int = samples(16)
    # the colour image through the renderer's Monte Carlo denoiser (simsensors.render.denoise), as the D415's
    # and the OAK-D-Lite's colour images are, so a colour ROI of the ideal sensor is cut from the same kind of
    # image as the cameras' (the ROI procedure's own share); False: the raw path trace (measured: 16 spp in
    # the study rooms leave tens of % noise per pixel)
    rgb_denoise: bool = True

    def __post_init__(self):
        check_rules(self)
        explicit = [self.fx, self.fy, self.cx, self.cy]
        if any(v is not None for v in explicit) and any(v is None for v in explicit):
            raise ValueError("give all of fx, fy, cx, cy or none of them")


class IdealSensor(Sensor):
    name = "ideal"
    Params = IdealParams
    presets = {}

    @property
    def intrinsics(self) -> Intrinsics:
        p = self.params
        if p.fx is not None:
            return Intrinsics(p.width, p.height, p.fx, p.fy, p.cx, p.cy)
        return Intrinsics.from_fov(p.width, p.height, p.fov_x_deg, p.fov_y_deg)

    def plan(self, scene, T_world_cam, seed):
        ch = ("depth", "range", "normals", "instance", "material")
        imagers = [Imager("depth", self.intrinsics, T_world_cam, channels=ch)]
        if self.params.rgb:
            imagers.append(Imager("rgb", self.intrinsics, T_world_cam, band="visible", channels=("radiance",),
                                  spp=self.params.rgb_spp, integrator="path", denoise=bool(self.params.rgb_denoise)))
        return RenderRequest(scene, tuple(imagers), seed=seed)

    def process(self, views, scene, T_world_cam, seed):
        v = views["depth"]
        truth = Truth(v.depth_m, v.range_m, raw(v, "normals_cam"), v.instance_id, v.material_id)
        depth = v.depth_m.copy()
        reason = np.zeros(depth.shape, np.uint16)
        reason[~np.isfinite(depth)] |= int(Invalid.NO_RETURN)
        p = self.params
        oor = np.isfinite(depth) & ((depth < p.min_range_m) | (depth > p.max_range_m))
        reason[oor] |= int(Invalid.OUT_OF_RANGE)
        depth[reason != 0] = np.nan
        images = {}
        if "rgb" in views:
            images["rgb"] = views["rgb"].radiance
        return Frame(depth, reason, self.intrinsics, T_world_cam, truth, images=images)
