"""Luxonis OAK-D-Lite: passive stereo (global-shutter mono pair, no projector), depth in the left imager frame.

Physical chain and which observed effect comes from which link
--------------------------------------------------------------
* **Emitter.** Only the scene lights. There is no pattern: whatever the matcher finds must come from the
  surfaces' own texture and shading.
* **Surface.** The materials' *visible* appearance. The OV7251 mono sensors respond from the visible into
  the NIR, but under room lighting (LED lamps, ``nir_fraction`` ~0.02) almost all of their signal is
  visible light, so the imagers render in the ``visible`` band and convert to luminance (mean of RGB).
  A uniform surface (black PLA, a plain board) gives no texture; concrete gives plenty; a glossy surface
  shows highlights of the lamps at different places in the two views.
* **Imager.** 640 x 480 mono, global shutter: exposure (auto exposure on the mean), gain, shot and read
  noise, 10-bit ADC, lens blur. On a textureless surface the two images differ only by noise, so the
  matcher either rejects the pixels (low confidence, uniqueness, LR check) or, through the semi-global
  aggregation and the median, carries the disparity of the surface's outline across it: noisy near,
  uniform ("perfectly flat") far away where the outline spans few pixels.
* **Processing.** DepthAI's stereo engine: census cost, semi-global aggregation, confidence threshold, LR check,
  integer disparities (DepthAI's default; ``subpixel=True`` gives 3 fractional bits), 5 x 5 median; then
  DepthAI's spatial (with hole filling radius 2) and temporal filters (ported from librealsense) in the
  output's disparity units (1 px, or 1/8 px with sub-pixel on). Last the unit's own calibration converts
  disparity to depth (``calib_baseline_scale``, ``calib_focal_scale``) and back-projects it
  (``calib_cx_offset_px``, ``calib_cy_offset_px``); ``calib_right_pitch_deg`` turns the right imager in the
  render, unknown to the rectification (``stereo.py`` module docstring, link 5). Defaults: a perfect unit.

Constants and their sources
---------------------------
* 640 x 480, HFOV 73 deg (VFOV 58 deg), baseline 75 mm, global-shutter mono pair: Luxonis OAK-D-Lite
  documentation (the FOV also in thesis table 2.1). Square pixels from 73 deg give 58.0 deg vertically.
* Versions: the presets came with the post-processing filters in depthai-core PR 274 (merged December 2021)
  and kept their values until PR 1121 (September 2024); the thesis (2022, presets and filters) ran a 2.x
  release in between. The stored sources bracket it: a depthai-shared ``RawStereoDepthConfig.hpp`` from
  before PR 274 and one from 2.21 or later (April 2023: it has ``disparityShift`` and
  ``numInvalidateEdgePixels``) give the same defaults below. DepthAI v3 changed them (sub-pixel on with 5
  bits, median off, left alignment): not the thesis' device.
* Presets (depthai-core ``src/pipeline/node/StereoDepth.cpp``, ``StereoDepth::setDefaultProfilePreset``, the
  2.x releases with two presets; the node's default is HIGH_DENSITY, ``StereoDepth.hpp``): HIGH_ACCURACY
  confidence threshold 200, LR check on, LR threshold 5; HIGH_DENSITY confidence threshold 245, LR check on,
  LR threshold 10. A preset sets nothing else. DepthAI's confidence is a cost-based score 0..255 where a
  pixel passes when its score is at most the threshold (lower = stricter; depthai-python
  ``docs/source/components/nodes/stereo_depth.rst``); we map it onto the normalised cross-correlation c of
  the matched windows as ``255 * (1 - c) <= threshold`` (estimate of the scale). The LR threshold is the
  allowed |d_LR(x) - d_RL(x - d)| in disparity px (same page).
* Config defaults (depthai-shared ``include/depthai-shared/datatype/RawStereoDepthConfig.hpp``; two stored
  versions, one from before and one from after the post-processing filters were added, agree): ``AlgorithmControl``
  enableLeftRightCheck true, leftRightCheckThreshold 10, enableExtended false (96 levels, 0..95), enableSubpixel
  **false**, subpixelFractionalBits 3 (valid 3..5), depthUnit MILLIMETER, depthAlign RECTIFIED_RIGHT;
  ``CostMatching.confidenceThreshold`` 245; ``PostProcessing.median`` KERNEL_5x5 ("supported only for 3
  fractional bits": no median with 4 or 5 bits, ``effective_median_kernel``); spatial filter (off unless
  enabled) alpha 0.5, delta 0 = auto = 3 disparity levels ("3 * number of subpixel levels" with sub-pixel),
  1 iteration, hole filling radius 2; temporal filter (off unless enabled) alpha 0.4, delta auto as above,
  persistency VALID_2_IN_LAST_4; speckle filter off. Until depthai 2.29 (November 2024: "disparity is first
  scaled to 13 bit before going through filtering") the filters ran in the output's disparity units,
  i.e. whole levels with sub-pixel off, as :meth:`OakDLite.postprocess` does; the median runs after the LR
  check (depthai-core release 2.6.0 notes). The thesis ran the OAK with temporal and spatial
  filters on with defaults and says no median filter was used (section 4.3): whether that means
  ``MEDIAN_OFF`` or only no extra host-side blur is not stated; the model keeps DepthAI's 5 x 5.
* Edge band (``invalidate_edge_px``, DepthAI ``numInvalidateEdgePixels``, default 0): next to the reference
  image's edge the true match of a pixel lies outside the other image when the disparity exceeds the
  column (the band is about f b / z wide: 65 px at 0.5 m). The matcher still picks a winner among the
  disparities it can search there, so the band carries wrong, mostly far depth that the LR and
  confidence checks let through on weak texture (Luxonis advises cropping it: luxonis/depthai issue
  853). On the study's wooden board at 0.5 m (high accuracy, seed 0) 2941 such pixels (1 % of the board,
  x < 62 px) read about 2.5 m too far, which moves the mean depth 27.5 mm (5.5 %) far while the median
  error is -1 mm; ``invalidate_edge_px=95`` (the search range; applied to the engine's disparity, before
  the spatial filter, whose 2 px hole filling may then reach back into the band) removes them (mean error 0.5 mm). The
  study keeps the device default; this band is why the OAK-D-Lite's E_d at 0.5 m misses finding 5a (thesis
  section 5.3.1).
* Depth from disparity: ``z = f b / d`` (depthai-python ``stereo_depth.rst``, "Calculate depth using
  disparity map"), output as uint16 millimetres. The model uses its own exact f and b (a perfectly
  calibrated unit). DepthAI as of January 2022 took f from the *spec* HFOV and b from the spec
  translation (depthai-core issue 358, opened 2022-01-30; depthai-core PR 426 then made the calibrated
  focal length the default; OAK-D-Lite spec
  mono HFOV 72.9 deg, luxonis/depthai ``resources/boards/OAK-D-LITE.json``): a per-unit scale error of a
  few percent (issue 358: 5.7 % on one OAK-D), the same at every distance and on every target, so it
  cannot give the thesis' wall-only 10-25 % at 2-3 m with good board distances; not modelled.
* Matcher (``engine="shared"``, the default): census 7 x 9 (centre-pixel bits), per-pixel Hamming cost,
  4-path SGM with constant P1 125 / P2 250 (Hamming units). Constant penalties this strong carry the
  disparity of a textured surround across a textureless object (measured: the black cuboid top reads the
  test bed's disparity), and leave a board that fills the view noisy.
* Matcher (``engine="depthai"``, :func:`oak_match`): the links depthai-core documents for the RVC2 engine:
  census in mean mode (``CensusTransform.enableMeanMode``, default true), matching cost
  ``CLAMP((alpha AD + beta (CTC << 3)) >> 5, 127)`` with alpha 0, beta 2, i.e. CTC / 2
  (``CostMatching.LinearEquationParameters``), and SGM penalties that fall with the intensity step between
  neighbouring pixels, ``P1 = min(250, 250 / dI)``, ``P2 = min(255, 500 / dI)`` (the 256-entry
  ``default{Horizontal,Vertical}PenaltyCosts`` tables of depthai-shared 2.1x; later versions expose the
  numerators P1 250 / P2 500 as scalars). The shared engine's P1 125 / P2 250 above come from an earlier
  conversion ("beta 2 -> 2 x Hamming") that misreads the shift: in Hamming units the constant-penalty
  equivalent is P1 500 / P2 1000. Estimates kept: 4 paths, parabola sub-pixel on the aggregated cost,
  confidence = ZNCC of the matched windows (DepthAI does not document its confidence formula). Measured
  (oak_units in docs/probes.md, 6 cuboid shots x 2 presets, 8 spp): the adaptive penalties keep the cuboid
  top (pocket points in 10 of 12 shots, shared engine 5 of 12) but then measure the 10 mm pocket at 7-10 mm
  in 8 of 12 (shared: 9-19 mm in 5 of 12): the device link makes the pocket *more* separable, so it is opt-in
  until the cuboid scene (pocket depth not stated in the thesis, section 3.2.3) is settled.
* Sub-pixel (``subpixel``, default off as in DepthAI; ``subpixel_fractional_bits`` 3 when on): with sub-pixel
  off the matcher's winner is output as an integer and the filters work in whole levels. Measured
  (oak_units in docs/probes.md, high density, seed 0, 8 spp; on -> off): board 0 deg at 2 m E_f 7.1 -> 0.0 mm (one
  level), at 3 m 29.8 -> 22.7 mm (92 % of the ROI on one level, 8 % on the next); wall 0 deg at 1-3 m
  E_f 0.0-0.4 -> 0.0 mm (wall E_d -27 mm at 2 m, +51 mm at 3 m both ways: the rounding of 16.22 / 10.81 px
  to 16 / 11); high accuracy alike (board 3 m E_f 31.1 -> 26.8 mm); on the black cuboids (10 x 10,
  20 x 30 at 500 mm) the study's measures find no top-face or pocket points either way (E_p and pocket
  depth NaN), although 94 % of the cuboid's pixels have depth. With the median off as well
  (``median_kernel=0``, one reading of thesis 4.3) the 20 x 30 shot gives E_p 2.8 mm and 21 pocket points
  at 10.4 mm depth, and the board at 3 m E_f 48.1 mm. The sub-pixel fit of both
  engines is a parabola on the SGM-aggregated cost, which the strong penalties make V-shaped: it is
  locked to integers (a textured pair shifted by 12.25 / 12.4 px reads 12.03 / 12.10 px raw), so the
  wall already read one level with 3 bits.

Render noise (measured: oak_view_noise, render_noise_check in docs/probes.md)
---------------------------------------------------------------------------------
The passive pair is lit by the room lights only, and a path tracer at a study's few samples per pixel leaves
Monte Carlo noise of light sampling far above the device's own image noise (the path tracer without the
denoiser and the prefiltered textures below: left vs the right image warped by the true disparity 101 DN
(10-bit) on the wood board at 0.5 m at 8 spp and 51 DN at 32 spp, against 8.7 DN of sensor shot + read
noise; 37 % of the mean per pixel on the board at 3 m). That noise differs between the views and dominated
every OAK figure (E_f high density, 0 deg, board 0.5 / 3 m, wall 0.5 / 1 m: 280 / 182 / 121 / 3.5 mm at 8
spp, 109 / 30 / 19 / 1.2 mm at 128 spp). The pair is therefore rendered with ``denoise`` (albedo demodulation and an
edge-aware shading filter, :mod:`simsensors.render.denoise`) and textures prefiltered to the pixel footprint: per-pixel
Monte Carlo noise about 2-3 % of the mean at 8 spp (was 37-50 %), so the sensor's shot and read noise and the scene's
texture decide the matching, as on the device. A multi-jittered sampler (one jittered sample per
stratum, so the sub-pixel texture and the light's area are integrated with less variance) at 4 spp leaves
less noise than the independent sampler at 8 spp in about half the render time (``tools/oak_sampler_noise.py``,
left image against a 128 spp render, central half of the artefact):

=============================  ==================  ===================  ==================
scene                          independent 8 spp   multijitter 4 spp    multijitter 8 spp
=============================  ==================  ===================  ==================
wood board, 1 m, 0 deg         2.03 %              1.36 %               0.72 %
wood board, 3 m, 0 deg         5.95 %              3.75 %               3.34 %
concrete wall, 1 m, 0 deg      3.83 %              2.07 %               0.95 %
pair render time               2.1-2.2 s           1.24-1.29 s          2.0-2.2 s
=============================  ==================  ===================  ==================

The imager's own shot noise at the auto-exposure set point is 1.7 %; at 4 spp the render adds about as much
again near and more at 3 m, where the board is dim. The default is 4 spp multi-jittered (faster and closer to
the device than the old default); ``spp=8`` halves the render noise again for studies of image noise.
* Imager responsivity, full well, read noise, PSF: estimates for the OV7251 (3 um pixels); see fields.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from ..frame import Invalid
from . import postprocess as pp
from .base import (Sensor, at_least, check_rules, count, finite, fov, image_side, in_range, iterations, non_negative,
                   one_of, open_unit, percent, pixels, positive, samples, unit_interval, vector)
from .imager import ImagerModel
from .stereo import MatcherParams, StereoSensor, disparity_to_depth
from .stereo_core import (MatchResult, _lr_consistent, _zncc, census_transform, match, median_disparity,
                          sgm_disparities)

__all__ = ["OakDLite", "OakDLiteParams", "PRESETS", "oak_match", "census_mean", "penalty_tables"]


@dataclass(frozen=True)
class OakDLiteParams:
    # -- geometry (Luxonis OAK-D-Lite docs) --
    width: int = image_side(640)
    height: int = image_side(480)
    fov_x_deg: float = fov(73.0)
    baseline_m: float = positive(0.075)
    # -- unit calibration (stereo.py module docstring, link 5; defaults: a perfect unit) --
    # baseline the unit's calibration assumes / the true one: depth (and the whole cloud) reads x this
    calib_baseline_scale: float = in_range(0.5, 2.0, 1.0)
    # focal length (fx and fy) the calibration assumes / the true one: depth reads x this, lateral size kept
    calib_focal_scale: float = in_range(0.5, 2.0, 1.0)
    # principal point error of the calibration (px of this image): the back-projection uses cx + this
    calib_cx_offset_px: float = in_range(-100.0, 100.0, 0.0)
    # principal point error of the calibration (px of this image): the back-projection uses cy + this
    calib_cy_offset_px: float = in_range(-100.0, 100.0, 0.0)
    # right imager turned about its x axis by this, unknown to the rectification (deg): vertical disparity
    calib_right_pitch_deg: float = in_range(-5.0, 5.0, 0.0)
    # -- rendering --
    band: str = "visible"                        # see module docstring: room light is visible light
    # direct integrator with the renderer's Monte Carlo denoiser and a multi-jittered sampler at 4 spp
    # (module docstring "Render noise": render noise 1.4 / 3.8 / 2.1 % of the mean on the board at 1 / 3 m
    # and the wall at 1 m, against 2.0 / 6.0 / 3.8 % for the independent sampler at 8 spp, in 0.57 x the
    # render time; tools/oak_sampler_noise.py)
    spp: int = samples(4)
    integrator: str = "direct"
    denoise: bool = True
    sampler: str = "multijitter"
    # -- imagers (OmniVision OV7251, 3 um pixels; values are estimates) --
    responsivity_e: float = positive(2.0)        # estimate: e-/(W m^-2 sr^-1 us): f/2.2, 3 um pixel, QE ~0.4 visible
    full_well_e: float = positive(10000.0)       # estimate for a 3 um pixel
    read_noise_e: float = non_negative(6.0)      # estimate
    adc_bits: int = in_range(1, 16, 10)          # OV7251 10-bit raw
    psf_sigma_px: float = pixels(0.6)            # estimate: lens blur
    exposure_us: float = positive(20000.0)       # used when auto_exposure is off (estimate)
    gain: float = positive(1.0)                  # unity analogue gain (auto exposure adjusts the exposure time)
    auto_exposure: bool = True                   # DepthAI mono cameras run auto exposure by default
    ae_setpoint: float = open_unit(0.35)         # estimate: mean at about a third of full scale
    # estimate: up to one frame time at 30 fps
    exposure_limits_us: tuple = vector(2, (20.0, 33000.0), positive=True, ordered=True)
    # -- matcher --
    # "shared": stereo.match (census, centre-pixel bits, Hamming cost, constant P1/P2);
    # "depthai": oak_match (mean-mode census, cost CTC/2, intensity-adaptive penalties; see oak_match)
    engine: str = "shared"
    matcher_cost: str = "census"                 # DepthAI: census transform + Hamming cost + SGM (our census SGM)
    # DepthAI census kernel sizes 5x5 / 7x7 / 7x9 (7x9: estimate of AUTO)
    census_window: tuple = vector(2, (7, 9), positive=True)
    num_disparities: int = at_least(16, 96)      # DepthAI: 96 levels without extended disparity
    block_size: int = count(1)                   # DepthAI matches per pixel (census cost, no block sum)
    # shared engine, Hamming units. The value comes from a misread of depthai-core's cost equation (the cost is
    # CTC/2, so P1 250 / P2 500 would be 500 / 1000 here; see the module docstring); kept: not re-validated
    p1: float = non_negative(125.0)
    p2: float = non_negative(250.0)
    # depthai engine: penalty numerators in device cost units (depthai-core CostAggregation P1 250, P2 500)
    penalty_p1: float = non_negative(250.0)
    penalty_p2: float = non_negative(500.0)
    uniqueness_ratio: float = percent(0.0)       # DepthAI has no second-peak test (it thresholds confidence)
    # LR check, its threshold and the confidence threshold: both presets set all three
    # (depthai-core src/pipeline/node/StereoDepth.cpp, StereoDepth::setDefaultProfilePreset; the node's
    # default preset is HIGH_DENSITY: include/depthai/pipeline/node/StereoDepth.hpp, presetMode)
    lr_check: bool = True                        # HIGH_ACCURACY and HIGH_DENSITY: setLeftRightCheck(true)
    lr_max_diff_px: float = non_negative(10.0)   # HIGH_DENSITY: setLeftRightCheckThreshold(10) (integer disparity px)
    texture_threshold: float = non_negative(0.0)  # DepthAI has no texture gate (confidence covers it)
    confidence_threshold_255: float = in_range(0, 255, 245.0)  # HIGH_DENSITY: setConfidenceThreshold(245)
    # sub-pixel: depthai-shared include/depthai-shared/datatype/RawStereoDepthConfig.hpp,
    # AlgorithmControl.enableSubpixel = false and subpixelFractionalBits = 3 (valid 3, 4, 5); neither
    # preset touches them, so the presets give integer disparities (see the module docstring)
    subpixel: bool = False                       # StereoDepth::setSubpixel / AlgorithmControl.enableSubpixel
    # AlgorithmControl.subpixelFractionalBits, used when subpixel
    subpixel_fractional_bits: int = one_of((3, 4, 5), 3, what="DepthAI subpixelFractionalBits")
    # DepthAI: software interpolation on the engine's cost volume (no image refinement)
    subpixel_refine_iters: int = iterations(0)
    # DepthAI speckle filter disabled by default (PostProcessing.speckleFilter)
    speckle_window_px: int = non_negative(0)
    speckle_range_px: float = non_negative(1.0)  # unused while the speckle window is 0
    # RawStereoDepthConfig.PostProcessing.median = MedianFilter::KERNEL_5x5 (options 0/3/5/7); applied on
    # the disparity with invalid pixels as 0, and skipped with 4 or 5 fractional bits ("Median filter
    # postprocessing is supported only for 3 fractional bits", same header; depthai-python
    # docs/source/components/nodes/stereo_depth.rst, Limitations)
    median_kernel: int = one_of((0, 1, 3, 5, 7), 5, what="DepthAI MedianFilter")
    # -- post-processing (DepthAI StereoDepthConfig.PostProcessing; thesis: temporal + spatial on) --
    spatial_filter: bool = True
    spatial_alpha: float = unit_interval(0.5)
    spatial_delta_px: float = non_negative(3.0)  # DepthAI delta 0 = auto: 3 disparity levels
    spatial_iterations: int = iterations(1)
    spatial_hole_fill_radius: int = finite(2)
    temporal_filter: bool = True
    temporal_alpha: float = unit_interval(0.4)
    temporal_delta_px: float = non_negative(3.0)
    temporal_persistence: int = non_negative(3)  # VALID_2_IN_LAST_4
    temporal_frames: int = iterations(1, lo=1)
    # columns invalidated at the reference image's edge (depthai-shared RawStereoDepthConfig
    # AlgorithmControl.numInvalidateEdgePixels, default 0: "for left alignment from the left edge"). With 0,
    # as on the device, the band where the true match lies outside the other image keeps the matcher's
    # wrong, mostly far winners (Luxonis in luxonis/depthai issue 853: crop that band); set it to the
    # disparity search (95) to drop them
    invalidate_edge_px: int = non_negative(0, below="width")
    # -- range --
    min_range_m: float = non_negative(0.0, below="max_range_m")
    max_range_m: float = positive(19.1)          # thesis table 2.1: ideal range 0.20-19.1 m
    # -- optional registration to the RGB camera --
    align_to_rgb: bool = False
    rgb_width: int = image_side(640)
    rgb_height: int = image_side(480)
    rgb_fov_x_deg: float = fov(69.0)             # Luxonis docs: IMX214 colour camera HFOV ~69 deg
    rgb_offset_m: tuple = vector(3, (0.0375, 0.0, 0.0))  # Luxonis docs: colour camera centred between the mono pair
    # render setting (not a device figure): samples of the colour image, which align_to_rgb renders as
    # frame.images["rgb"] (denoised direct light) for colour segmentation
    rgb_spp: int = samples(8)

    def __post_init__(self):
        check_rules(self)
        if self.engine not in ("shared", "depthai"):
            raise ValueError(f"engine must be 'shared' or 'depthai', got {self.engine!r}")
        if isinstance(self.invalidate_edge_px, bool) or not isinstance(self.invalidate_edge_px, (int, np.integer)):
            raise ValueError(f"invalidate_edge_px must be an integer number of columns, "
                             f"got {self.invalidate_edge_px!r}")

    @property
    def subpixel_bits(self) -> int:
        """Fractional bits of the output disparity: ``subpixel_fractional_bits`` with sub-pixel on, else 0."""
        return int(self.subpixel_fractional_bits) if self.subpixel else 0

    @property
    def effective_median_kernel(self) -> int:
        """The median DepthAI runs: ``median_kernel``, but none with 4 or 5 fractional bits."""
        return 0 if self.subpixel_bits > 3 else int(self.median_kernel)


# depthai-core src/pipeline/node/StereoDepth.cpp, StereoDepth::setDefaultProfilePreset (2.x, two-preset
# version): HIGH_ACCURACY setConfidenceThreshold(200), setLeftRightCheck(true), setLeftRightCheckThreshold(5);
# HIGH_DENSITY 245, true, 10. Nothing else (sub-pixel, median, extended disparity, filters) is set by a preset.
# ``thesis_unit``: see its comment.
PRESETS = {
    "high_accuracy": {"confidence_threshold_255": 200.0, "lr_check": True, "lr_max_diff_px": 5.0},
    "high_density": {"confidence_threshold_255": 245.0, "lr_check": True, "lr_max_diff_px": 10.0},
    # the thesis' unit, FITTED (not predicted): calib_baseline_scale 0.9759 fitted by tools/fit_oak_unit.py on
    # thesis experiment 5 (finding 5e, board E_d_vs_truth at >= 30 deg and >= 1.5 m, high density, seed 0,
    # 640 x 480) to a 2 % underestimate, the tool's reading of the thesis' "slightly underestimates" (the
    # thesis gives no number). Held out, it predicts 2.4 % mean |E_d| / d on the wall at 2-3 m (6b; perfect
    # unit 0.5 %) against the thesis' 10-25 %: a baseline error does not explain 6b. High density otherwise
    "thesis_unit": {"confidence_threshold_255": 245.0, "lr_check": True, "lr_max_diff_px": 10.0,
                    "calib_baseline_scale": 0.9759},
}


class OakDLite(StereoSensor, Sensor):
    """Luxonis OAK-D-Lite (``"oak_d_lite"``); presets ``high_accuracy`` and ``high_density`` (default), and
    ``thesis_unit`` (high density with the thesis unit's fitted baseline scale, see :data:`PRESETS`)."""

    name = "oak_d_lite"
    Params = OakDLiteParams
    presets = PRESETS
    default_preset = "high_density"

    def imager_model(self) -> ImagerModel:
        p = self.params
        return ImagerModel(p.responsivity_e, p.full_well_e, p.read_noise_e, p.adc_bits, unity_gain=1.0,
                           psf_sigma_px=p.psf_sigma_px * p.width / 640.0)

    def matcher_params(self) -> MatcherParams:
        p = self.params
        p1, p2 = (p.penalty_p1, p.penalty_p2) if p.engine == "depthai" else (p.p1, p.p2)
        return MatcherParams(cost=p.matcher_cost, num_disparities=p.num_disparities, block_size=p.block_size,
                             p1=p1, p2=p2, uniqueness_ratio=p.uniqueness_ratio, lr_check=p.lr_check,
                             lr_max_diff_px=p.lr_max_diff_px, texture_threshold=p.texture_threshold,
                             confidence_threshold=1.0 - p.confidence_threshold_255 / 255.0,
                             subpixel_bits=p.subpixel_bits, speckle_window_px=p.speckle_window_px,
                             speckle_range_px=p.speckle_range_px, median_kernel=p.effective_median_kernel,
                             subpixel_refine_iters=p.subpixel_refine_iters, census_window=tuple(p.census_window))

    def match_pair(self, left8, right8, mp):
        """The matcher of ``engine``: ``"depthai"`` -> :func:`oak_match`, ``"shared"`` -> ``stereo_core.match``."""
        if self.params.engine == "depthai":
            return oak_match(left8, right8, mp)
        return match(left8, right8, mp)

    def postprocess(self, disparity_px, state):
        """DepthAI order after the on-chip median: spatial (with hole filling) -> temporal, in the output's
        disparity units (whole levels with sub-pixel off, 1/2^bits px with it on), rounded back to them."""
        p = self.params
        u = float(1 << p.subpixel_bits)
        d = disparity_px * u
        if p.invalidate_edge_px:
            # a stereo-engine setting (AlgorithmControl): the band is gone before the filters see it
            d = d.copy()
            d[:, :p.invalidate_edge_px] = np.nan
        if p.spatial_filter:
            d = pp.spatial_filter(d, p.spatial_alpha, p.spatial_delta_px * u, p.spatial_iterations,
                                  p.spatial_hole_fill_radius)
        if p.temporal_filter:
            tf = state.setdefault("temporal", pp.TemporalFilter(p.temporal_alpha, p.temporal_delta_px * u,
                                                                 p.temporal_persistence))
            d = tf.apply(d)
        disp = (np.round(d) / u).astype(np.float32)
        # the unit's calibration (stereo.py module docstring, link 5)
        return disparity_to_depth(disp, self.device_intrinsics.fx, self.device_baseline_m), disp


# ---------------------------------------------------------------------------------------------------
# DepthAI (RVC2) stereo engine: census in mean mode, cost CTC/2, intensity-adaptive SGM penalties
def census_mean(img: np.ndarray, window=(7, 9)) -> np.ndarray:
    """Census transform in DepthAI's mean mode (``CensusTransform.enableMeanMode``, default true in
    depthai-core 2.2x): bit k is set where pixel k of the window is darker than the window mean.
    All ``h * w`` pixels contribute (63 bits for 7 x 9). ``(H, W)`` in, ``(H, W)`` uint64 out.
    Compiled compare (:func:`simsensors.sensors.sgm_kernels.census_bits`)."""
    from .sgm_kernels import census_bits        # deferred: numba (0.35 s) and its cached kernels load on use
    h, w = window
    src = np.asarray(img, dtype=np.float32)
    mean = cv2.boxFilter(src, cv2.CV_32F, (w, h), borderType=cv2.BORDER_REPLICATE)
    return census_bits(src, window, ref=mean)


def penalty_tables(p1: float, p2: float) -> tuple[np.ndarray, np.ndarray]:
    """SGM penalties as functions of the 8-bit intensity step between neighbouring pixels of a path.

    depthai-shared 2.1x ``RawStereoDepthConfig.CostAggregation.default{Horizontal,Vertical}PenaltyCosts``
    holds 256 entries (P2 << 8 | P1) equal to ``min(255, floor(500 / dI))`` and ``min(250, floor(250 / dI))``
    (e.g. dI = 3: 0xa653 -> 166, 83; dI = 17: 0x1d0e -> 29, 14): Hirschmueller's intensity-adaptive
    penalties with the numerators P2 500, P1 250 that later depthai-core exposes as scalars. Returns
    ``(P1[256], P2[256])`` int16 in the units of the matching cost."""
    dI = np.maximum(np.arange(256), 1).astype(np.float64)
    P1 = np.minimum(250, np.floor(p1 / dI)).astype(np.int16)
    P2 = np.minimum(255, np.floor(p2 / dI)).astype(np.int16)
    P2 = np.maximum(P2, P1)
    P1[0], P2[0] = min(250, int(p1)), min(255, int(p2))
    return P1, P2


def _depthai_disparities(left8, right8, mp, adaptive: bool = True, mean_census: bool = True):
    """Left and right disparities of DepthAI's engine (no uniqueness test): census (mean mode), cost
    ``min(CTC // 2, 127)`` (worst CTC 63 where the candidate lies outside the right image), 4-path SGM with
    penalties from :func:`penalty_tables` indexed by the left image's intensity steps (constant with
    ``adaptive=False``), winner-take-all with parabola sub-pixel: the shared core
    (:func:`simsensors.sensors.stereo_core.sgm_disparities`)."""
    from .sgm_kernels import adaptive_penalties  # deferred: numba (0.35 s) and its cached kernels load on use
    ct = census_mean if mean_census else census_transform
    cl, cr = ct(left8, mp.census_window), ct(right8, mp.census_window)
    if adaptive:
        P1t, P2t = penalty_tables(mp.p1, mp.p2)
    else:
        P1t, P2t = np.full(256, int(mp.p1), np.int16), np.full(256, int(mp.p2), np.int16)
    P1, P2 = adaptive_penalties(left8, P1t, P2t)
    return sgm_disparities(cl, cr, mp.num_disparities, 0, 63, P1, P2, 0.0, depthai_cost=True)


def oak_match(left8, right8, mp, adaptive: bool = True, mean_census: bool = True):
    """Match a rectified 8-bit pair the way DepthAI's RVC2 stereo engine is documented to (left reference).

    census (mean mode, ``mp.census_window``) -> cost ``min(CTC // 2, 127)`` (depthai-core
    ``CostMatching.LinearEquationParameters``: ``COMB_COST = alpha AD + beta (CTC << 3)``, ``>> 5``, clamp at
    ``threshold``; alpha 0, beta 2, threshold 127) -> 4-path SGM with the intensity-adaptive penalties of
    :func:`penalty_tables` (numerators ``mp.p1``, ``mp.p2`` in cost units) -> winner-take-all with parabola
    sub-pixel -> LR check (``mp.lr_max_diff_px``) -> confidence threshold (same estimate as the shared
    matcher: ZNCC of the matched windows) -> ``mp.subpixel_bits`` quantisation -> median ``mp.median_kernel``.
    ``adaptive=False`` uses constant penalties, ``mean_census=False`` the centre-pixel census (probes).

    Returns a :class:`~simsensors.sensors.stereo_core.MatchResult`.
    """
    t0 = time.perf_counter()
    left8 = np.ascontiguousarray(left8, dtype=np.uint8)
    right8 = np.ascontiguousarray(right8, dtype=np.uint8)
    H, W = left8.shape
    dl, dr = _depthai_disparities(left8, right8, mp, adaptive, mean_census)
    raw = dl.copy()
    tim = {"cost_aggregate": time.perf_counter() - t0}
    t1 = time.perf_counter()
    reason = np.zeros((H, W), np.uint16)
    reason[~np.isfinite(raw)] |= int(Invalid.LOW_CONFIDENCE)
    if mp.lr_check:
        fail = np.isfinite(dl) & ~_lr_consistent(dl, dr, mp.lr_max_diff_px)
        reason[fail] |= int(Invalid.LR_CHECK)
        dl[fail] = np.nan
    conf = _zncc(left8, right8, np.nan_to_num(raw, nan=0.0).astype(np.float32),
                 mp.confidence_window or max(mp.block_size, 5))
    if mp.confidence_threshold > 0:
        lowc = np.isfinite(dl) & (conf < mp.confidence_threshold)
        reason[lowc] |= int(Invalid.LOW_CONFIDENCE)
        dl[lowc] = np.nan
    q = float(1 << mp.subpixel_bits)
    dl = np.round(dl * q) / q
    if mp.median_kernel and mp.median_kernel > 1:
        med = median_disparity(dl, mp.median_kernel)
        reason[np.isfinite(dl) & (med <= 0)] |= int(Invalid.FILTERED)
        dl = np.where(med > 0, np.round(med * q) / q, np.nan)
    reason[np.isfinite(dl)] = 0
    tim["checks_filters"] = time.perf_counter() - t1
    return MatchResult(dl.astype(np.float32), conf, reason, raw, tim)
