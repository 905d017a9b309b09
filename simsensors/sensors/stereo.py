"""A stereo depth camera as a sensor: the rectified pair's plan, the matcher's settings, disparity <-> depth.

Where the parts live: the imager model (exposure, noise, speckle) in :mod:`simsensors.sensors.imager`, the
matching core shared by the stereo cameras in :mod:`simsensors.sensors.stereo_core` (its compiled kernels in
:mod:`simsensors.sensors.sgm_kernels`), the pipeline that joins them (:class:`StereoSensor`) and the
matcher's settings (:class:`MatcherParams`) here. The names of the imager and matcher modules are
re-exported here, so ``simsensors.sensors.stereo`` stays the one import for a stereo camera's parts.

Physical chain of a stereo depth camera and where each observed effect comes from
----------------------------------------------------------------------------------
1. **Emitter** (the scene lights; for active cameras also a dot projector, rendered by the renderer as a
   Mitsuba ``projector`` emitter beside the imagers). Surfaces the projector cannot see get no dots
   (projector shadows); the dot pitch limits how small a surface patch can carry enough pattern for a
   matching window (narrow pockets are not resolved).
2. **Surface** (the materials of the scene, rendered per band): a uniform albedo gives no texture for a
   passive camera; glossy/specular surfaces reflect a highlight whose position differs between the two
   views, so the two images disagree there; dark surfaces return little light (low signal-to-noise).
3. **Imager** (:func:`~simsensors.sensors.imager.expose`): radiance becomes electrons (exposure time x
   responsivity), shot noise and read noise, analogue gain, clipping at full scale (saturation) and
   quantisation to the ADC bit depth; a small optical blur (lens PSF) precedes it; a laser projector's light
   also carries speckle, different in each imager (:func:`~simsensors.sensors.imager.laser_speckle`). Noise
   on the images becomes disparity noise in the matcher: depth noise grows about with z^2 because
   z = f b / d (Keselman et al. 2017, "Intel RealSense Stereoscopic Depth Cameras", CVPR workshops).
4. **Processing** (:func:`~simsensors.sensors.stereo_core.match`): a rectified pair is matched along rows.
   Cost (SAD/Birchfield-Tomasi on the x-gradient image via OpenCV's StereoSGBM, or a census transform with
   Hamming cost: blind to a brightness difference between the views, e.g. from a glossy surface),
   semi-global aggregation, winner-take-all, uniqueness (second-peak) test, left-right consistency, texture and
   confidence thresholds, sub-pixel interpolation quantised to the device's fractional bits, speckle and
   median filtering. The band at the left edge without depth emerges from the disparity search: a left
   pixel whose match lies left of the right image has no correct candidate and fails the checks
   (Intel D400 datasheet, "left invalid depth band"). Closer than f b / d_max nothing can match (min-Z):
   the winners there are wrong minima; optional tests catch those that pass uniqueness and LR:
   ``reject_range_edge`` (a winner at the first/last searched disparity has no cost neighbour on one
   side, so it is no verified minimum and has no sub-pixel fit), ``min_block_cost`` (identical, i.e. flat
   windows carry no information) and the speckle filter (wrong matches are coherent over about one to
   a few block areas, true surfaces over far more). Both tests default off (the OAK-D-Lite keeps its
   behaviour); the D415 turns them on.
5. **Unit calibration** (the device's stored calibration, a property of each unit; the defaults describe a
   perfect unit and leave every capture bit for bit as without them). The pair is always rendered with the
   true geometry; the device converts with what its calibration holds:

   * ``calib_baseline_scale`` s_b and ``calib_focal_scale`` s_f (assumed / true): depth ``z' = (s_f f)
     (s_b b) / d = s_f s_b z`` (:func:`disparity_to_depth` with :attr:`StereoSensor.device_baseline_m` and
     :attr:`StereoSensor.device_intrinsics`), so a scale of 1.05 reads depth 5 % long. The baseline scales the
     whole point cloud (``x' = (u - c_x) z' / (s_f f) = s_b x``); the focal length only its depth (the
     lateral coordinates keep their true size, the cloud is stretched along z). min-Z reported alike.
   * ``calib_cx_offset_px`` / ``calib_cy_offset_px``: the principal point the calibration holds is
     ``(c_x + o_x, c_y + o_y)``. Common to both imagers, so the disparity is unchanged; it enters at the
     back-projection (``frame.intrinsics``, so ``frame.points_m()``) and at the registration onto the colour
     camera (``align_to_rgb``): a point moves laterally by ``-z o / f``.
   * ``calib_right_pitch_deg``: a rotation of the right imager about its x axis that the rectification does
     not know, rendered into the right view's pose (:meth:`StereoSensor.plan`): the right image moves
     vertically by about ``f tan(angle)`` (more away from the centre), so the rows the matcher compares no
     longer show the same points; matching degrades (fewer valid pixels, more noise) as the angle grows.

Invalid pixels carry :class:`~simsensors.frame.Invalid` flags assigned from the test that rejected them
(``LR_CHECK``, ``UNIQUENESS``, ``LOW_TEXTURE``, ``LOW_CONFIDENCE``, ``FILTERED``); ``NO_OVERLAP`` and
``NO_RETURN`` are attributions of why a rejected pixel failed (its match would lie outside the right image;
nothing is there), never a rule that invalidates a pixel.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cv2
import numpy as np

from ..frame import Frame, Invalid, Provenance, Truth
from ..geometry import register_depth as _register_depth
from ..geometry import rotation_xyz_deg
from ..render.integrators import get_integrator
from ..render.request import Imager, RenderRequest
from ..scene.camera import Intrinsics
from ..scene.surfaces import surface_ids
from .base import (at_least, check_rules, count, finite, in_range, iterations, non_negative, one_of, percent, pixels,
                   seed_sequence, unit_interval, vector)
from .imager import ImagerModel, auto_exposure_us, expose, laser_speckle, to_8bit
from .stereo_core import MatchResult, assign_reasons, census_transform, match

__all__ = ["MatcherParams", "MatchResult", "ImagerModel", "match", "disparity_to_depth", "depth_to_disparity",
           "min_depth_m", "offset_pose", "expose", "auto_exposure_us", "dot_pattern", "register_depth",
           "assign_reasons", "census_transform", "to_8bit", "laser_speckle", "StereoSensor"]


# ---------------------------------------------------------------------------------------------------
# geometry
def offset_pose(T_world_cam: np.ndarray, offset_cam_m) -> np.ndarray:
    """Pose of a rigidly attached element shifted by ``offset_cam_m`` (3,) in the camera frame, same axes."""
    T = np.asarray(T_world_cam, dtype=np.float64).copy()
    T[:3, 3] = T[:3, 3] + T[:3, :3] @ np.asarray(offset_cam_m, dtype=np.float64)
    return T


def disparity_to_depth(disparity_px: np.ndarray, fx_px: float, baseline_m: float) -> np.ndarray:
    """z-depth ``f b / d`` (m); NaN where the disparity is NaN or <= 0. Same shape, float32."""
    d = np.asarray(disparity_px, dtype=np.float32)
    with np.errstate(all="ignore"):
        z = np.where(d > 0, np.float32(fx_px * baseline_m) / d, np.nan)
    return z.astype(np.float32)


def depth_to_disparity(depth_m: np.ndarray, fx_px: float, baseline_m: float) -> np.ndarray:
    """Disparity ``f b / z`` (px); NaN where the depth is NaN or <= 0."""
    z = np.asarray(depth_m, dtype=np.float32)
    with np.errstate(all="ignore"):
        d = np.where(z > 0, np.float32(fx_px * baseline_m) / z, np.nan)
    return d.astype(np.float32)


def min_depth_m(fx_px: float, baseline_m: float, max_disparity_px: float) -> float:
    """Minimum z-depth a matcher searching disparities up to ``max_disparity_px`` can report (min-Z)."""
    return float(fx_px * baseline_m / max_disparity_px)


# ---------------------------------------------------------------------------------------------------
# projector pattern
def dot_pattern(width: int, height: int, pitch_px: float, rng: np.random.Generator,
                dot_radius_px: float = 0.0, jitter: float = 0.45, dot_sigma_px: float = 0.0) -> np.ndarray:
    """Semi-random dot pattern ``(height, width)`` float32 in [0, 1]: one dot per cell of a grid of pitch
    ``pitch_px`` with its position jittered by up to ``jitter * pitch`` (a VCSEL array behind a diffractive
    element gives such a locally random, globally even dot field). A dot is one bitmap pixel; ``dot_radius_px``
    > 0 draws discs, ``dot_sigma_px`` > 0 a Gaussian spot of that sigma (a projector's far-field beamlet is a
    smooth spot, peak about 1)."""
    ny, nx = int(math.ceil(height / pitch_px)), int(math.ceil(width / pitch_px))
    gy, gx = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    cx = (gx + 0.5 + rng.uniform(-jitter, jitter, gx.shape)) * pitch_px
    cy = (gy + 0.5 + rng.uniform(-jitter, jitter, gy.shape)) * pitch_px
    pat = np.zeros((height, width), np.float32)
    ix, iy = np.floor(cx).astype(int), np.floor(cy).astype(int)
    keep = (ix >= 0) & (ix < width) & (iy >= 0) & (iy < height)
    ix, iy = ix[keep], iy[keep]
    pat[iy, ix] = 1.0
    if dot_radius_px > 0:
        k = int(2 * math.ceil(dot_radius_px) + 1)
        ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        pat = cv2.dilate(pat, ker)
    if dot_sigma_px > 0:
        pat = cv2.GaussianBlur(pat, (0, 0), dot_sigma_px, borderType=cv2.BORDER_CONSTANT)
        pat *= np.float32(2.0 * math.pi * dot_sigma_px ** 2)     # unit-integral spot -> peak about 1
        np.clip(pat, 0.0, 1.0, out=pat)
    return pat


# ---------------------------------------------------------------------------------------------------
# matcher
@dataclass(frozen=True)
class MatcherParams:
    """Knobs of the stereo matcher (the devices expose equivalents; each sensor cites its values).

    cost : ``"sad"`` (OpenCV StereoSGBM_3WAY: Birchfield-Tomasi absolute differences of the clipped
        x-gradient image summed over the block) or ``"census"`` (census transform of ``census_window``
        with Hamming cost and our own semi-global aggregation over 4 paths, box-summed over the block).
    num_disparities : disparity search range (multiple of 16 for ``"sad"``); min-Z = f b / (min + num - 1)
    min_disparity : first disparity searched (a disparity shift)
    block_size : odd matching window (px)
    p1, p2 : SGM penalties for disparity changes of 1 and of more than 1, per pixel of the block: the
        aggregation uses ``p * block_size**2`` for either cost, as OpenCV recommends for its block SAD
        (``8 * blockSize**2``, ``32 * blockSize**2``). Scaling them by ``block_size`` only for the census
        cost (the earlier rule) would leave a 9 x 9 census block with 1/9 of the smoothing of the same
        block's SAD (both per-pixel costs span about 0-62); for block size 1 (the OAK-D-Lite) the two agree
    uniqueness_ratio : percent margin by which the best cost must beat any other (non-adjacent) candidate
    lr_check, lr_max_diff_px : left-right consistency check and its tolerance
    texture_threshold : minimum mean |dI/dx| (8-bit DN) over the block; below it LOW_TEXTURE
    confidence_threshold : minimum normalised cross-correlation (0..1) of the two matched windows
    subpixel_bits : fractional bits of the output disparity (0 = integer disparities)
    speckle_window_px, speckle_range_px : remove connected regions smaller than the window whose
        disparity differs by more than the range from the surroundings (0 = off)
    median_kernel : median filter on the disparity map (0, 3, 5 or 7), invalid pixels count as 0
    pre_filter_cap : clip of the x-gradient pre-filter (``"sad"``)
    census_window : (height, width) of the census transform (``"census"``), at most 63 bits
    subpixel_refine_iters : Gauss-Newton iterations of a windowed (zero-mean) intensity alignment that
        refines the sub-pixel disparity of accepted pixels (0 = the aggregator's parabola fit only, which
        is biased towards integer disparities: "pixel locking")
    confidence_window : window of the texture measure and of the confidence correlation (0: the block
        size, at least 5)
    reject_range_edge : reject a winner at the first or last searched disparity: it has no cost
        neighbour on one side, so it is no verified minimum (the cost keeps falling beyond the search:
        the true disparity lies outside the range, e.g. closer than min-Z) and has no sub-pixel fit
    min_block_cost : minimum block SAD (8-bit DN summed over the block) of the matched windows; below
        it the two windows are identical to the last bit, i.e. flat (black or saturated), so the match
        carries no information (the D4's "score minimum threshold"). 0 = off
    subpixel_ssd_step : > 0: replace the aggregator's sub-pixel fraction by a fit of the block's zero-mean
        SSD between the two images, sampled at this spacing (px) from -1 to +1 px around the matcher's
        disparity (right image shifted with cubic interpolation), parabola through the lowest sample and
        its neighbours (:func:`_subpixel_ssd`); a fit more than half a pixel from the matcher's value
        (a window without texture of its own) keeps the matcher's value. OpenCV's parabola on its aggregated
        Birchfield-Tomasi cost locks to integers (a true fraction of 0.25 reads about 0.06, 0.625 about 0.94:
        up to 0.3 px, on pixel-integrated dots without any render noise, tests/test_stereo.py); the SSD fit at
        0.5 px spacing keeps the bias below 0.03 px there (test tolerance 0.05 px). 0 = off (the aggregator's
        fraction)
    """

    cost: str = "sad"
    num_disparities: int = at_least(16, 128)
    min_disparity: int = finite(0)
    block_size: int = count(7)
    p1: float = non_negative(8.0)
    p2: float = non_negative(32.0)
    uniqueness_ratio: float = percent(10.0)
    lr_check: bool = True
    lr_max_diff_px: float = non_negative(1.0)
    texture_threshold: float = non_negative(0.0)
    confidence_threshold: float = non_negative(0.0)
    subpixel_bits: int = in_range(0, 5, 4)
    speckle_window_px: int = non_negative(0)
    speckle_range_px: float = non_negative(1.0)
    median_kernel: int = one_of((0, 1, 3, 5, 7), 0)
    pre_filter_cap: int = count(31)     # OpenCV StereoSGBM raises anything below 15 to 15
    census_window: tuple = vector(2, (7, 9), positive=True)
    subpixel_refine_iters: int = iterations(0)
    confidence_window: int = pixels(0)
    reject_range_edge: bool = False
    min_block_cost: float = non_negative(0.0)
    subpixel_ssd_step: float = unit_interval(0.0, unit="px")

    def __post_init__(self):
        check_rules(self)
        if self.cost not in ("sad", "census"):
            raise ValueError(f"MatcherParams.cost must be 'sad' or 'census', got {self.cost!r}")
        if self.block_size % 2 == 0:
            raise ValueError(f"MatcherParams.block_size must be odd and >= 1, got {self.block_size}")
        if self.cost == "sad" and self.num_disparities % 16:
            raise ValueError(f"MatcherParams.num_disparities must be >= 16 (a multiple of 16 for 'sad'), "
                             f"got {self.num_disparities}")
        h, w = self.census_window
        if h % 2 == 0 or w % 2 == 0 or h * w - 1 > 63:
            raise ValueError(f"MatcherParams.census_window must be odd x odd with at most 63 bits, got {h}x{w}")
        a = self.block_size * self.block_size
        for name, pen in (("p1", self.p1), ("p2", self.p2)):
            if int(round(pen * a)) > 32767:      # both aggregations keep penalties and path costs in int16
                raise ValueError(f"MatcherParams.{name}={pen:g} x block_size^2 ({a}) = {pen * a:.6g} does not fit the "
                                 f"int16 path costs (32767)")
        if self.cost == "census":
            # the aggregation runs in int16: four paths of at most (block cost + P2) each must stay below the
            # invalid mark, or sums wrap and rejected candidates read as valid (docs/traps.md, "int16
            # aggregation can overflow")
            a = self.block_size * self.block_size
            worst = 4 * ((h * w - 1) * a + int(round(self.p2 * a)))
            if worst > 32767:
                raise ValueError(f"MatcherParams: census block {self.block_size} x {self.block_size} with "
                                 f"p2={self.p2} can reach a summed path cost of {worst}, beyond int16 (32767); "
                                 f"use a smaller block, p2 or census_window")

    @property
    def max_disparity(self) -> int:
        return self.min_disparity + self.num_disparities - 1


# ---------------------------------------------------------------------------------------------------
# registration to another camera
def register_depth(depth_m: np.ndarray, K_src, T_dst_src: np.ndarray, K_dst, footprint: bool = True) -> np.ndarray:
    """Reproject a depth map into another camera, as librealsense's ``align`` does (each depth pixel fills
    the colour pixels its area covers): the one registration of the project
    (:func:`simsensors.geometry.register_depth`), with this module's argument order."""
    return _register_depth(depth_m, K_src, K_dst, T_dst_src, footprint=footprint)


def register_labels(depth_m: np.ndarray, labels: np.ndarray, K_src, T_dst_src: np.ndarray, K_dst,
                    footprint: bool = True) -> np.ndarray:
    """The per-pixel labels (uint8, 0 where ``depth_m`` is invalid) that :func:`register_depth` of the same
    arguments carries to the destination grid: each destination pixel takes the label of the source depth that
    won its z-buffer. Exact because the nearest of all source depths landing there is the nearest of the
    per-label nearests: each label's depths are registered alone and the label whose depth equals the winner's
    is taken (on a tie the larger code, so depth is never called measured when an invented value ties it)."""
    labels = np.asarray(labels, np.uint8)
    out = np.zeros((K_dst.height, K_dst.width), np.uint8)
    best = register_depth(depth_m, K_src, T_dst_src, K_dst, footprint)
    for code in np.unique(labels[np.isfinite(depth_m)]):
        reg = register_depth(np.where(labels == code, depth_m, np.nan), K_src, T_dst_src, K_dst, footprint)
        out[np.isfinite(best) & (reg == best)] = code          # ascending codes: the larger wins a tie
    return out


# ---------------------------------------------------------------------------------------------------
# a stereo camera as a Sensor: plan the pair, expose, match, post-process, flag
class StereoSensor:
    """Mix-in with the pipeline shared by the stereo cameras (used with :class:`~simsensors.sensors.base.Sensor`).

    A subclass provides ``params`` with at least: ``width, height, fov_x_deg, baseline_m, band, spp,
    integrator, exposure_us, gain, auto_exposure, ae_setpoint, exposure_limits_us, min_range_m,
    max_range_m, temporal_frames, align_to_rgb, rgb_width, rgb_height, rgb_fov_x_deg, rgb_offset_m`` (optionally
    ``rgb_spp``: with ``align_to_rgb`` the frame is on the colour camera's grid and carries its rendered image as
    ``images["rgb"]``) and
    implements :meth:`imager_model`, :meth:`matcher_params`, :meth:`emitters`, :meth:`postprocess`.
    Optional unit-calibration fields (module docstring, link 5): ``calib_baseline_scale``,
    ``calib_focal_scale``, ``calib_cx_offset_px``, ``calib_cy_offset_px``, ``calib_right_pitch_deg``; a
    ``params`` without them is a perfect unit.
    """

    TRUTH = ("depth", "range", "normals", "instance", "material")

    # -- hooks -------------------------------------------------------------------------------------
    def imager_model(self) -> ImagerModel:
        raise NotImplementedError

    def matcher_params(self) -> MatcherParams:
        raise NotImplementedError

    def emitters(self, T_world_cam) -> tuple:
        return ()

    def speckle(self, shape, seed) -> tuple:
        """Multiplicative irradiance fields ``(left, right)`` of a coherent projector (laser speckle), or
        ``(None, None)``. Fixed over the frames of one capture, and over the frames of a stream while the
        pose stays the same: a static scene keeps its speckle, so the temporal filter does not average it
        away. A moving camera (projector with it) sees a new speckle at every pose: a shift of the
        illumination by far more than the speckle's correlation angle (about lambda / aperture,
        0.85 um / 1 mm = 0.05 deg, the aperture an estimate from the D415 imager lens, f/2.0 at about 1.9 mm
        focal length; the pedal scan moves 0.83 deg per frame) decorrelates it."""
        return None, None

    def postprocess(self, disparity_px: np.ndarray, state: dict) -> tuple[np.ndarray, np.ndarray]:
        """Filters after matching: returns (depth_m, disparity_px) with NaN invalid."""
        d = disparity_px
        return disparity_to_depth(d, self.device_intrinsics.fx, self.device_baseline_m), d

    def check_params(self) -> None:
        """The matcher's settings (:class:`MatcherParams` checks them) and the render choices (band, sampler,
        integrator) of the pair, at construction, so that a bad ``block_size`` or ``matcher_cost`` does not
        surface only after both images have been rendered."""
        p = self.params
        self.matcher_params()
        Imager("check", self.intrinsics, np.eye(4), band=p.band, spp=p.spp, integrator=p.integrator,
               sampler=str(getattr(p, "sampler", "independent")))
        get_integrator(p.integrator)   # ValueError for an unknown name, the import error of a broken plugin
        if p.integrator == "tof":
            raise ValueError("integrator 'tof' renders time-of-flight gates, not the radiance a stereo pair needs; "
                             "use 'direct' or 'path'")

    def processing_bytes(self, request) -> int:
        """The base's share a pixel plus the matcher's volumes: the census cost, its block sum and the SGM path
        sums, each H x W x D int16 (:func:`~simsensors.sensors.stereo_core.sgm_disparities`)."""
        K = self.intrinsics
        return super().processing_bytes(request) + 3 * K.width * K.height * self.matcher_params().num_disparities * 2

    # -- geometry ----------------------------------------------------------------------------------
    @property
    def intrinsics(self):
        p = self.params
        return Intrinsics.from_fov(p.width, p.height, p.fov_x_deg)

    @property
    def device_intrinsics(self):
        """The left imager's intrinsics as the unit's calibration holds them (focal length x
        ``calib_focal_scale``, principal point + ``calib_cx_offset_px`` / ``calib_cy_offset_px``): what the
        device converts and back-projects with. :attr:`intrinsics` itself (the true ones, rendered) for a
        perfect unit."""
        p, K = self.params, self.intrinsics
        sf = float(getattr(p, "calib_focal_scale", 1.0))
        ox, oy = float(getattr(p, "calib_cx_offset_px", 0.0)), float(getattr(p, "calib_cy_offset_px", 0.0))
        if sf == 1.0 and ox == 0.0 and oy == 0.0:
            return K
        return Intrinsics(K.width, K.height, K.fx * sf, K.fy * sf, K.cx + ox, K.cy + oy)

    @property
    def device_baseline_m(self) -> float:
        """The baseline the unit's calibration holds: ``baseline_m x calib_baseline_scale``."""
        p = self.params
        s = float(getattr(p, "calib_baseline_scale", 1.0))
        return p.baseline_m if s == 1.0 else p.baseline_m * s

    @property
    def depth_intrinsics(self):
        """The colour camera's intrinsics when the depth is aligned to it (``align_to_rgb``), else the left
        imager's as the unit's calibration holds them (:attr:`device_intrinsics`)."""
        return self.rgb_intrinsics if self.params.align_to_rgb else self.device_intrinsics

    @property
    def rgb_intrinsics(self):
        p = self.params
        return Intrinsics.from_fov(p.rgb_width, p.rgb_height, p.rgb_fov_x_deg)

    @property
    def min_depth_m(self) -> float:
        """min-Z: the closest depth the disparity search reaches, as the device reports it (its calibration)."""
        return min_depth_m(self.device_intrinsics.fx, self.device_baseline_m, self.matcher_params().max_disparity)

    def plan(self, scene, T_world_cam, seed):
        p = self.params
        K = self.intrinsics
        # denoise: passive (scene-lit) pairs only; a projected pattern is high-frequency light the
        # shading filter would smooth away (simsensors.render.denoise)
        # sampler: a stratified one integrates sub-pixel projected dots over the pixel area with far less
        # Monte Carlo noise than independent samples (a real pixel integrates its area without sampling noise)
        common = dict(band=p.band, spp=p.spp, integrator=p.integrator, denoise=bool(getattr(p, "denoise", False)),
                      sampler=str(getattr(p, "sampler", "independent")))
        T_right = offset_pose(T_world_cam, (p.baseline_m, 0.0, 0.0))
        pitch = float(getattr(p, "calib_right_pitch_deg", 0.0))
        if pitch != 0.0:
            # the right imager turned about its own x axis, unknown to the rectification (module docstring, 5)
            T_right[:3, :3] = T_right[:3, :3] @ rotation_xyz_deg((pitch, 0.0, 0.0))
        imagers = [Imager("left", K, T_world_cam, channels=self.TRUTH + ("radiance",), **common),
                   Imager("right", K, T_right, channels=("radiance",), **common)]
        if p.align_to_rgb:
            # the colour camera's own image (visible band, scene lights) on the grid the depth is aligned to,
            # e.g. for HSV segmentation of the artefact as the thesis did (simsensors.metrology.roi)
            imagers.append(Imager("rgb", self.rgb_intrinsics, offset_pose(T_world_cam, p.rgb_offset_m),
                                  band="visible", channels=self.TRUTH + ("radiance",),
                                  spp=int(getattr(p, "rgb_spp", 8)), integrator="direct", denoise=True))
        return RenderRequest(scene, tuple(imagers), emitters=self.emitters(T_world_cam), use_scene_lights=True,
                             seed=int(seed))

    # -- processing --------------------------------------------------------------------------------
    def match_pair(self, left8, right8, mp):
        """The device's matcher on one rectified 8-bit pair (the shared :func:`match`; a camera whose
        engine differs overrides this)."""
        return match(left8, right8, mp)

    streams_state = True

    def process(self, views, scene, T_world_cam, seed, stream=None):
        p = self.params
        K = self.intrinsics
        model = self.imager_model()
        mp = self.matcher_params()
        vl, vr = views["left"], views["right"]
        rl = np.asarray(vl.radiance, np.float32)
        rr = np.asarray(vr.radiance, np.float32)
        if rl.ndim == 3:
            rl, rr = rl[..., :3].mean(-1), rr[..., :3].mean(-1)
        tim = {}
        exposure = (auto_exposure_us(rl, model, p.gain, p.ae_setpoint, p.exposure_limits_us)
                    if p.auto_exposure else float(p.exposure_us))
        state = {} if stream is None else stream     # post-processing state (temporal filter) of the stream
        state.pop("hole_filled", None)
        n = max(1, int(p.temporal_frames))
        ts = time.perf_counter()
        held = state.get("speckle")
        if held is not None and held[0] == rl.shape and np.array_equal(held[1], T_world_cam):
            spk_l, spk_r = held[2]                   # same pose in this stream: the same speckle
        else:
            spk_l, spk_r = self.speckle(rl.shape, seed)
            if stream is not None:
                state["speckle"] = (rl.shape, np.array(T_world_cam, copy=True), (spk_l, spk_r))
        tim.update(speckle=time.perf_counter() - ts, expose=0.0, match=0.0, filters=0.0)
        for k in range(n):
            ta = time.perf_counter()
            rng = seed_sequence(seed, self.name, "imager_noise", k)
            dn_l, sat_l = expose(rl, model, exposure, p.gain, rng, spk_l)
            dn_r, sat_r = expose(rr, model, exposure, p.gain, rng, spk_r)
            l8, r8 = to_8bit(dn_l, model.adc_bits), to_8bit(dn_r, model.adc_bits)
            tb = time.perf_counter()
            res = self.match_pair(l8, r8, mp)
            tc = time.perf_counter()
            depth, disp = self.postprocess(res.disparity_px, state)
            td = time.perf_counter()
            tim["expose"] += tb - ta
            tim["match"] += tc - tb
            tim["filters"] += td - tc
        t1 = time.perf_counter()
        reason = res.invalid_reason.copy()
        removed = np.isfinite(res.disparity_px) & ~np.isfinite(depth)
        reason[removed] |= np.uint16(int(Invalid.FILTERED))
        reason = assign_reasons(reason, np.where(np.isfinite(depth), disp, np.nan), res.raw_disparity_px,
                                vl.depth_m)
        invalid = ~np.isfinite(depth)
        reason[invalid & sat_l] |= np.uint16(int(Invalid.SATURATED))
        if self.emitters(T_world_cam):
            # no pattern reaches the pixel: the brightest pixel of its window stays in the noise floor
            win = np.ones((mp.block_size, mp.block_size), np.uint8)
            floor_dn = (4.0 * model.read_noise_e * (2 ** model.adc_bits - 1) / model.full_well_e
                        * (p.gain / model.unity_gain))
            dark = cv2.dilate(dn_l, win) <= max(floor_dn, 2.0)
            reason[invalid & dark & np.isfinite(vl.depth_m)] |= np.uint16(int(Invalid.SHADOW))
        oor = np.isfinite(depth) & ((depth < p.min_range_m) | (depth > p.max_range_m))
        reason[oor] |= np.uint16(int(Invalid.OUT_OF_RANGE))
        depth = np.where(oor, np.nan, depth).astype(np.float32)
        reason[np.isfinite(depth)] = 0
        reason[~np.isfinite(depth) & (reason == 0)] = np.uint16(int(Invalid.LOW_CONFIDENCE))
        tim["flags"] = time.perf_counter() - t1
        truth = Truth(vl.depth_m, vl.range_m, vl.normals_cam, vl.instance_id, vl.material_id)
        images = {"ir_left" if p.band == "nir" else "left": dn_l.astype(np.uint16),
                  "ir_right" if p.band == "nir" else "right": dn_r.astype(np.uint16),
                  "disparity_px": np.where(np.isfinite(depth), disp, np.nan).astype(np.float32),
                  "saturated_left": sat_l}
        if "hole_filled" in state:
            images["hole_filled"] = state["hole_filled"] & np.isfinite(depth)
        tf = state.get("temporal")
        if tf is not None and getattr(tf, "held", None) is not None and tf.held.any():
            # depth the temporal filter's persistence carried over from the previous frame (not measured here)
            images["temporal_held"] = tf.held & np.isfinite(depth)
        # where each output depth comes from (simsensors.frame.Provenance): measured where the matcher gave a
        # disparity this frame; held where the temporal filter's persistence carried it over; filled elsewhere
        # (the D415's hole-filling filter, the spatial filter's hole filling of the OAK-D-Lite)
        prov = np.where(np.isfinite(depth), np.uint8(Provenance.MEASURED), np.uint8(Provenance.NONE))
        prov[np.isfinite(depth) & ~np.isfinite(res.disparity_px)] = Provenance.HOLE_FILLED
        if tf is not None and getattr(tf, "held", None) is not None:
            prov[tf.held & np.isfinite(depth)] = Provenance.TEMPORAL_HELD
        meta = {"exposure_us": exposure, "gain": float(p.gain), "min_depth_m": self.min_depth_m,
                "baseline_m": float(p.baseline_m), "timings_s": {f"process_{k}": v for k, v in tim.items()},
                "match_timings_s": res.timings_s}
        Kd = self.device_intrinsics
        if Kd == K:
            Kd = K
        else:
            # the truth's surfaces are found with the true geometry, not with the unit's calibration
            tr, Tt = truth, np.asarray(T_world_cam)
            tr.surface_id = lambda: surface_ids(scene, tr.depth_m, tr.normals_cam, tr.instance_id, K, Tt)
        if Kd is not K or self.device_baseline_m != p.baseline_m:
            meta["calibration"] = {"fx": Kd.fx, "fy": Kd.fy, "cx": Kd.cx, "cy": Kd.cy,
                                   "baseline_m": self.device_baseline_m}
        intr, T_out, conf = Kd, T_world_cam, res.confidence
        if p.align_to_rgb and "rgb" in views:
            vc = views["rgb"]
            Kc = self.rgb_intrinsics
            T_rgb_left = np.linalg.inv(vc.T_world_cam) @ np.asarray(T_world_cam)
            images["depth_left_m"] = depth
            prov = register_labels(depth, prov, Kd, T_rgb_left, Kc)
            depth = register_depth(depth, Kd, T_rgb_left, Kc)
            reason = np.where(np.isfinite(depth), 0, int(Invalid.NO_RETURN)).astype(np.uint16)
            truth = Truth(vc.depth_m, vc.range_m, vc.normals_cam, vc.instance_id, vc.material_id)
            if getattr(vc, "radiance", None) is not None:
                images["rgb"] = np.asarray(vc.radiance, np.float32)
            intr, T_out, conf = Kc, vc.T_world_cam, None
        return Frame(depth, reason, intr, T_out, truth, confidence=conf, images=images, meta=meta, provenance=prov)
