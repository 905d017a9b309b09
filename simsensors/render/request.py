"""What a sensor asks the renderer for, and what it gets back (pure data; no mitsuba here).

A :class:`RenderRequest` names one or more :class:`Imager` (pose, intrinsics, band, channels, samples)
and extra sensor emitters (:class:`ProjectorEmitter`, :class:`PointEmitter`, :class:`SpotEmitter`). The
renderer returns one :class:`RenderedView` per imager with exact truth channels and the images asked for.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._lazy import lazy_getattribute, raw  # noqa: F401  (raw is part of this module's API)
from ..scene.camera import Intrinsics

__all__ = ["Imager", "ProjectorEmitter", "PointEmitter", "SpotEmitter", "RenderRequest", "RenderedView",
           "TRUTH_CHANNELS", "IMAGE_CHANNELS"]

TRUTH_CHANNELS = ("depth", "range", "normals", "instance", "material")
IMAGE_CHANNELS = ("radiance",)
BANDS = ("visible", "nir")
# Mitsuba 3 sampler plugins for image channels (Mitsuba 3 docs, "Samplers")
SAMPLERS = ("independent", "stratified", "multijitter", "orthogonal", "ldsampler")


@dataclass(frozen=True, eq=False)
class Imager:
    """One camera to render.

    Attributes
    ----------
    name : str
        Key of the returned view (e.g. ``"left"``, ``"ir"``, ``"rgb"``).
    intrinsics : Intrinsics
    T_world_cam : (4, 4) float64
        Camera-to-world pose, OpenCV axes.
    band : ``"visible"`` or ``"nir"``
        Which material appearance and which lights this imager sees.
    channels : tuple of str
        Subset of ``TRUTH_CHANNELS + IMAGE_CHANNELS`` or channels of a custom integrator.
    spp : int
        Samples per pixel of image channels.
    integrator : str
        ``"direct"``, ``"path"`` or a registered custom integrator (e.g. ``"tof"``).
    integrator_params : dict
        Passed to the integrator builder (e.g. ``max_depth``, modulation frequencies).
    sampler : str
        Mitsuba sampler of image channels: ``"independent"`` (default) or a stratified one
        (``"stratified"``, ``"multijitter"``, ...) for low-variance pixel-area integration of
        sub-pixel detail such as projected dot patterns.
    denoise : bool
        Remove Monte Carlo noise from the radiance of the ``direct`` / ``path`` integrators by demodulating
        with the first hit's albedo and filtering the shading along surfaces
        (:mod:`simsensors.render.denoise`). For scene-lit (passive) images; not for projected patterns,
        whose high-frequency light the filter would smooth away.
    """

    name: str
    intrinsics: Intrinsics
    T_world_cam: np.ndarray
    band: str = "visible"
    channels: tuple = TRUTH_CHANNELS
    spp: int = 16
    integrator: str = "direct"
    integrator_params: dict = field(default_factory=dict)
    sampler: str = "independent"
    denoise: bool = False

    def __post_init__(self):
        if self.band not in BANDS:
            raise ValueError(f"Imager.band must be one of {BANDS}, got {self.band!r}")
        T = np.asarray(self.T_world_cam, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"Imager.T_world_cam must be 4x4, got {T.shape}")
        object.__setattr__(self, "T_world_cam", T)
        if int(self.spp) < 1:
            raise ValueError(f"Imager.spp must be >= 1, got {self.spp}")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"Imager.sampler must be one of {SAMPLERS}, got {self.sampler!r}")


@dataclass(frozen=True, eq=False)
class ProjectorEmitter:
    """A pattern projector (e.g. an IR dot projector).

    pattern : (H, W) float32 in [0, 1], row 0 at the top of the projected image.
    T_world_emitter : (4, 4), OpenCV axes (z = projection axis, y down in the pattern).
    fov_x_deg : horizontal field of the pattern.
    intensity : radiant intensity scale (W/sr) of a fully lit pattern pixel.
    sampling_weight : relative probability with which the renderer's light sampling picks this emitter
        (Mitsuba's emitter ``sampling_weight``; the scene lights have 1). Changes the noise, not the mean.
    """

    pattern: np.ndarray
    T_world_emitter: np.ndarray
    fov_x_deg: float
    intensity: float = 1.0
    band: str = "nir"
    sampling_weight: float = 1.0


@dataclass(frozen=True, eq=False)
class PointEmitter:
    """Isotropic point source (e.g. a ToF LED ring approximated as one point)."""

    position_m: tuple
    intensity_w_sr: float = 1.0
    band: str = "nir"


@dataclass(frozen=True, eq=False)
class SpotEmitter:
    """Spot light aimed along the +z axis of ``T_world_emitter``."""

    T_world_emitter: np.ndarray
    intensity_w_sr: float = 1.0
    cutoff_deg: float = 30.0
    beam_width_deg: float = 25.0
    band: str = "nir"


@dataclass(frozen=True, eq=False)
class RenderRequest:
    """Everything the renderer needs for one capture.

    use_scene_lights : include the scene's own lights (room lighting) in image channels.
    seed : sampler seed of image channels.
    variant : Mitsuba variant, default from ``SIMSENSORS_VARIANT`` or ``llvm_ad_rgb``.
    texture_prefilter : low-pass each object's texture to the pixel footprint it has in the first image
        imager of its band (see :mod:`simsensors.render.mitsuba_backend`), so that texture detail finer
        than a pixel is integrated instead of left to Monte Carlo noise; False renders the raw texture.
    """

    scene: object
    imagers: tuple
    emitters: tuple = ()
    use_scene_lights: bool = True
    seed: int = 0
    variant: str | None = None
    texture_prefilter: bool = True

    def __post_init__(self):
        names = [i.name for i in self.imagers]
        if len(set(names)) != len(names):
            raise ValueError(f"imager names must be unique, got {names}")
        object.__setattr__(self, "imagers", tuple(self.imagers))
        object.__setattr__(self, "emitters", tuple(self.emitters))


@dataclass(eq=False)
class RenderedView:
    """Rendered output of one imager; absent channels are None.

    depth_m, range_m : (H, W) float32, NaN on a miss (exact, through pixel centres)
    normals_cam : (H, W, 3) float32, unit, camera frame, facing the camera
    instance_id, material_id : (H, W) int32, 0 = background
    radiance : (H, W, 3) float32 (visible) or (H, W) float32 (nir)
    extra : custom integrator channels
    """

    name: str
    intrinsics: Intrinsics
    T_world_cam: np.ndarray
    depth_m: np.ndarray | None = None
    range_m: np.ndarray | None = None
    normals_cam: "np.ndarray | None" = None   # or a zero-argument callable giving it (simsensors._lazy)
    instance_id: np.ndarray | None = None
    material_id: np.ndarray | None = None
    radiance: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    timings_s: dict = field(default_factory=dict)

    __getattribute__ = lazy_getattribute
