"""Intel RealSense D415: active stereo (IR dot projector + IR imager pair), depth in the left imager frame.

Physical chain and which observed effect comes from which link
--------------------------------------------------------------
* **Emitter.** A semi-random dot pattern (about 67 x 41 deg) is rendered as a Mitsuba projector emitter
  placed between the two imagers, so the dots land on the real geometry and surfaces hidden from the
  projector stay dark (projector shadows beside steps). The scene lights add ambient light in the NIR
  band (their ``nir_fraction``). The dot pitch sets the smallest patch that carries enough pattern for a
  matching window: a narrow pocket (10 mm at 0.5-0.8 m is 12-20 px) holds two to three dots across at the
  modelled pitch (0.3 deg, about 6 px), which the model still resolves; the thesis' D415 did not
  (finding 7c; thesis section 5.4.1). The pitch is not calibrated (Intel gives about 5000 dots for the D435's
  projector and only "more" for the D415's two AMS Heptagon projectors).
* **Surface.** The materials' NIR appearance: matte surfaces return the dots diffusely; shiny metal
  (iron, aluminium spheres) returns them through a glossy lobe so the two imagers see different
  brightness (and highlights of the scene lights at different places); black PLA returns little light.
  Wood is translucent at 850 nm: the light of a dot leaves it spread around its point of entry (dipole diffusion
  profile, :mod:`simsensors.render.subsurface`; half the power within 0.39 mm, 90 % within 1.6 mm), so
  on the board and the wooden spheres the dots carry a halo and lose contrast, most where a pixel is small
  on the surface (near). Measured on the study board at 0 deg, high accuracy, seed 0, central half
  (``d415_subsurface_probe`` in docs/probes.md, mu_s' 5.5 /mm): depth sd 0.40 -> 0.48 mm at 0.5 m, 1.06 ->
  1.15 mm at 1 m (with the earlier, more translucent mu_s' 2 /mm: 0.70 and 1.49 mm). Concrete and paint are
  left opaque: in one full study the D415's E_f on the wall is 0.71 of that on the board at mu_s' 5.5 /mm
  (0.60 at mu_s' 2 /mm, 0.75 with wood opaque, 0.57 with the first translucent-wood coefficients), against
  finding 4a (thesis section 5.2.2; its criterion needs <= 0.67).
* **Imager.** Two NIR images (1280 x 720; the OV2740's rolling shutter is not modelled, the scenes are
  static): exposure (auto exposure on the mean intensity), gain, shot and read noise, saturation, 10-bit
  quantisation, lens blur. The projector is a laser, so each imager also sees its own speckle on the dots
  (:func:`~simsensors.sensors.stereo.laser_speckle`, grain about the PSF, contrast ``speckle_contrast``),
  fixed over the frames of a static scene. Image noise and speckle become disparity noise, hence depth noise growing
  with z^2 and more flat-form distortion with distance. The speckle contrast (0.15) is calibrated so that the converged
  render meets Intel's subpixel RMS of about 0.08 px (tools/d415_subpixel_rms.py; 0.039 px without speckle).
* **Rendering the pair.** A real pixel integrates the dot light over its area; the renderer estimates that
  integral from 4 samples per pixel (multi-jittered), and whatever it misses is image noise independent
  between the two imagers. Two terms of it would be far above the device's own noise: the light
  selection (with equal weights the direct integrator picks the projector, about 99 % of the IR signal,
  for only a third of the samples; ``projector_sampling_weight`` 100 fixes that: subpixel RMS 0.28 -> 0.096
  px at 4 spp without speckle) and the dots' shape (a dot as one 0.1 deg bitmap pixel under bilinear lookup
  is a tent with kinks: 0.104 px at 4 spp against 0.060 px with Gaussian spots of the same size,
  ``dot_fwhm_deg``, on a 0.025 deg bitmap). What remains at 4 spp: 0.090 px with the speckle against 0.080
  px converged, so the study's D415 is about 1.13x noisier than the device; raise ``spp`` for device-level
  noise.
* **Processing.** :func:`~simsensors.sensors.stereo.match`: a census cost (Hamming distance of 7 x 9
  census transforms, box-summed over the 9 x 9 block), semi-global aggregation, uniqueness (second
  peak), left-right check, texture threshold, sub-pixel, speckle removal. The census is the D4's: every
  librealsense preset sets a 9 x 9 census window (``presets.cpp``, ``census.uDiameter/vDiameter``). It
  compares each pixel with its neighbours only, so it is blind to a brightness difference between the two
  views, which glossy metal makes (the two imagers see its lobe from 55 mm apart). OpenCV's StereoSGBM
  cost (Birchfield-Tomasi differences of x-Sobel images; ``matcher_cost="sad"``, the earlier default) is
  misled by such a difference: with it the iron spheres at 0.8 m read partly as holder and the pedal scan
  drifted (the mechanism: ``tests/test_stereo.py::
  test_census_cost_ignores_a_brightness_change_between_the_views_sad_does_not``). The
  D4 combines its census with a windowed SAD (librealsense HDAD ``lambdaCensus`` / ``lambdaAD``, e.g. 6 /
  751 for High Accuracy, an AD-Census cost as in Mei et al. 2011) and aggregates over adaptive support
  regions (the RSVC / RCTC groups) before a scan-line optimisation with colour-dependent penalties (SLO);
  none of that is modelled: the cost's units are undocumented, and a prototype that read lambdaAD
  as the 9 x 9 SAD of 8-bit values made the wooden spheres at 0.8 m worse (measured: E_r 2.4 -> 6.3 mm) and
  was not kept.
  The presets map librealsense's visual presets onto these thresholds; then librealsense
  post-processing in the disparity domain (spatial, temporal) and hole filling in depth.
  The temporal filter keeps its state across the frames of a stream (``capture_stream``; one filter
  object fed every frame, as a pyrealsense2 pipeline does), also while the camera moves: on the pedal
  scan (0.83 deg and 7 mm between frames) it blends each frame with the last output wherever the
  disparity moved by less than its delta, so consecutive clouds share part of their noise and the
  frame-to-frame ICP drifts less (``metrology_pedal_cache`` in docs/probes.md, high accuracy, seed 0: end drift
  4.55 -> 3.27 deg, E_m 3.81 -> 3.22 mm). A single ``capture`` is a fresh device (``temporal_frames``
  frames of a static scene, 1 by default: pass-through).
  Sub-pixel: OpenCV's parabola on its aggregated cost locks disparities to integers (up to 0.3 px: a
  sphere cap or a tilted board comes out in terraces; at 0.8 m one pixel of disparity is 11.6 mm, so the
  terraces flattened or bulged the 30 mm spheres at random, the main cause of the old distance trend of
  E_r/E_s); the fraction is re-fitted on the block's SSD at half-pixel samples
  (``subpixel_ssd_step``), reported in 1/32 px like the D4 (Intel's subpixel-linearity white paper:
  the D4's linearity between integer disparities is tuned in firmware).
* **Sphere caps** (``d415_sphere_diag`` in docs/probes.md, iron and wood spheres at 0.5 and 0.8 m): the error
  splits into (1) a ring at the limb that reads the background (the window straddles the sphere and
  the brighter holder: edge fattening), removed by the RANSAC band; (2) the cap: the spatial filter's
  one-sided average at the cap's edge pulls the outer ring nearer and its centre slightly farther
  (+0.26 mm on the radius even on the exact disparity, more on measured ones: on the wood set, one
  seed, high-accuracy, E_r 1.44 mm without it and 3.02 mm with it at 0.8 m); (3) on iron the metal has no diffuse part,
  so the spheres carry only 1-4 specular glints (virtual images behind the surface) and SGM propagation or the
  background fills the rest: with the SGBM cost, at 0.8 m one iron sphere of five was read mostly as holder, which drove
  E_s there; the census cost reads the dim dots on the metal despite the brightness difference.
  The invalid band at the left edge (no overlap) and min-Z emerge from the disparity search range.
* **Closer than min-Z** (e.g. the near half of a 60 deg board at 500 mm, z 0.15-0.44 m): the true match
  lies beyond the search, so every winner there is a wrong minimum. Most fail the uniqueness and LR
  tests; the survivors are small coherent regions (40-400 px, 0.5-5 block areas, one spurious match
  spread over the pixels that share its window) at random, mostly far, disparities. The speckle
  filter sized in block areas removes them, and a winner at the last searched disparity (no cost
  neighbour beyond it, no verified minimum) is rejected, so the too-close part comes out invalid and
  the valid rest accurate (tools/d415_speckle_scale.py, tests/test_realsense.py). Hole filling
  (device default "farthest from around", on in the thesis) then floods that hole from its neighbours,
  including the far background above the board, so the filled part reads far: it is marked in
  ``frame.images["hole_filled"]`` (filled, not measured).
* **Flat windows** (black or saturated, e.g. the unlit far wall under a short exposure): the block
  cost at the winner is zero, the D4's score minimum threshold rejects it (``min_block_cost``);
  otherwise SGM propagates a neighbour's disparity into them.

Constants and their sources
---------------------------
* Resolution 1280 x 720, depth FOV 65 x 40 deg, baseline 55 mm, projector FOV 67 x 41 deg, the left
  imager as the depth origin: Intel RealSense D400 series datasheet (the FOV also in thesis table 2.1).
  Square pixels from the 65 deg HFOV give 39.4 deg vertically (datasheet tolerance +-1 deg).
* Presets (librealsense ``src/ds/advanced_mode/presets.cpp``): second-peak threshold default 325,
  High Accuracy 647, High Density 222; left-right agreement threshold 24 / 10 / 18; neighbour threshold
  7 / 108 / 12; texture-difference threshold 0 / 1722 / 2466; census window 9 x 9; exposure 33000 us,
  gain 16, auto exposure on, mean-intensity set point 400. How these ASIC units map onto our matcher
  (uniqueness percent, LR tolerance in px, speckle window, texture DN) is an estimate, proportional to
  the librealsense values (see :data:`PRESETS`).
* Post-processing defaults: librealsense filters (see :mod:`simsensors.sensors.postprocess`); the thesis
  used spatial, temporal and hole filling with defaults and no median (thesis section 4.1).
* Projector placement between the imagers: Intel "Projectors for D400 series" white paper (figure 1);
  offset 27.5 mm from the left imager is an estimate (half the baseline).
* Projector power, dot pitch and size, imager responsivity, full well, read noise, PSF: estimates
  (the D415 uses AMS Heptagon projectors with more dots than the D435's ~5000, Intel projector white
  paper); see the field comments.
* Unit calibration (``calib_baseline_scale``, ``calib_focal_scale``, ``calib_cx_offset_px``,
  ``calib_cy_offset_px``, ``calib_right_pitch_deg``): the unit's stored calibration, used in the disparity
  transform and the Z16 conversion of :meth:`D415.postprocess` and in the back-projection; the right imager's
  pitch is rendered into its pose (``stereo.py`` module docstring, link 5). Defaults: a perfect unit.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..render.request import ProjectorEmitter
from . import postprocess as pp
from .base import (Sensor, at_least, check_image_size, check_rules, count, fov, image_side, in_range, iterations,
                   non_negative, one_of, open_unit, percent, pixels, positive, samples, seed_sequence, unit_interval,
                   vector)
from .stereo import (ImagerModel, MatcherParams, StereoSensor, depth_to_disparity, disparity_to_depth, dot_pattern,
                     laser_speckle, offset_pose)

__all__ = ["D415", "D415Params", "PRESETS"]


@dataclass(frozen=True)
class D415Params:
    # -- geometry (Intel D400 datasheet) --
    width: int = image_side(1280)
    height: int = image_side(720)
    fov_x_deg: float = fov(65.0)
    baseline_m: float = positive(0.055)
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
    # -- projector --
    projector: bool = True                       # laser on (librealsense default laser_state 1)
    # estimate: between the imagers (Intel projector white paper fig. 1)
    projector_offset_m: tuple = vector(3, (0.0275, 0.0, 0.0))
    projector_fov_x_deg: float = fov(67.0)       # datasheet: projector FOV 67 x 41 deg
    projector_fov_y_deg: float = fov(41.0)
    # estimate: optical power of the dot field (D4xx class-1 VCSEL projectors, a few 100 mW)
    projector_power_w: float = non_negative(0.3)
    # estimate: one dot per 0.3 deg cell, ~3.0e4 dots over 67 x 41 deg (denser than the D435, whose ~5000 dots the Intel
    # white paper gives); not calibrated
    dot_pitch_deg: float = positive(0.3)
    # Tried and reverted: 0.57 deg, the effective pitch of the public D415 pattern imitation
    # HJS-HJS/ir-patterned-depth-image-generator (two 12.6 px lattices at fx 894 px), with the speckle
    # recalibrated to 0.08 px (contrast 0.077). With about one dot per 9 x 9 window this matcher loses the
    # far board: quick study, high accuracy, wood board at 0 deg, E_f 0.94 -> 10.8 mm at 1 m (outliers;
    # median 0.59 mm) and 10.6 -> 147 mm at 3 m (at 3 m 27 % of the board off by > 20 mm, against 7 %),
    # against the thesis' accurate D415 (< 2 % at 2 m). So with this matcher the board results bound the
    # pitch from above while the narrow pockets (item 7c) want it sparser: either the real pattern is
    # denser than that imitation, or the D4 ASIC matches sparse dots more robustly than this matcher (open)
    # the pattern bitmap: dots as Gaussian spots (a projector's far-field beamlet is a smooth spot) at
    # sub-pixel positions. A dot as one 0.1 deg bitmap pixel (position snapped to that grid, the earlier
    # pattern) under bilinear lookup is a tent with kinks whose pixel coverage 4 samples estimate poorly:
    # subpixel RMS at 4 spp 0.104 px against 0.060 px with these spots, same dot size
    # (tools/d415_subpixel_rms.py)
    pattern_px_per_deg: float = positive(40.0)   # bitmap resolution: 0.025 deg texels, about 0.5 image px at 1280
    # estimate: spot FWHM about 2 image px at 1280 (the size the tent had); not calibrated. At most 1 deg (over
    # three dot pitches: the dots merge into flood light), as the bitmap's blur kernel grows with it (2953 deg
    # crashed OpenCV's Gaussian blur)
    dot_fwhm_deg: float = in_range(0, 1, 0.1, lo_open=True, unit="deg")
    pattern_seed: int = in_range(0, 2 ** 32 - 1, 415)  # the pattern is fixed per device (a 32-bit seed)
    # renderer's light selection (noise only, not the mean): the direct integrator picks one light per
    # sample; with equal weights the projector, which brings about 99 % of the IR signal (ambient about 1 %,
    # d415_sphere_noise in docs/probes.md), got only 1 of 3 samples in the study rooms, and that selection noise
    # was most of the model's depth noise: subpixel RMS 0.28 px at 4 spp against Intel's 0.08 px
    # (tools/d415_subpixel_rms.py, with the old texel dots). Weight 100 (about the projector's share over
    # one ambient light's) gave 0.096 px at 4 spp without speckle; 1000 gave 0.099 (within seed noise)
    projector_sampling_weight: float = positive(100.0)
    # laser speckle (stereo.laser_speckle): the D400 projector is a laser (datasheet: class 1 laser product,
    # 850 nm), so each imager sees its own speckle on rough surfaces, multiplying the dot light. Grain: FWHM of
    # the PSF intensity, 1.03 lambda N / pixel pitch = 1.03 * 0.85 um * 2.0 / 1.4 um = 1.25 px (datasheet
    # f/2.0 depth lens, OV2740 1.4 um pixels; estimates from memory, unchecked). Contrast: calibrated so the
    # converged render (64 spp) meets Intel's subpixel RMS of about 0.08 px (librealsense issue 3904; the
    # board at 1 / 1.5 / 2 m, raw depth, central 20 % ROI, seed 0): contrast 0 / 0.14 / 0.18 give
    # 0.039 / 0.077 / 0.094 px, 0.08 at 0.147 (tools/d415_subpixel_rms.py --spp 64). At the study's
    # 4 spp the dots' pixel-coverage noise adds to it: 0.090 px with the speckle, 0.056 px without (seeds 0-1).
    # Those figures were on an opaque wooden board; wood being translucent, the target is
    # an opaque board of wall paint: 1 m, 64 spp, seed 0: 0.043 / 0.081 px at contrast 0 / 0.15, 0.08 at 0.145,
    # so 0.15 stands (on the translucent wood: 0.137 px)
    speckle_contrast: float = unit_interval(0.15)
    speckle_grain_px: float = pixels(1.25, lo_open=True)
    # -- rendering --
    band: str = "nir"
    # direct integrator. The pixel-coverage noise of the ~2 px dots sets much of the depth noise: board at
    # 1 / 2 / 3 m (high accuracy, seed 0) E_f median 2.0 / 9.2 / 22.6 mm at 4 spp, 1.0 / 4.3 / 11.4 at 16,
    # 0.9 / 2.9 / 7.8 at 64 (d415_units in docs/probes.md). A real pixel
    # integrates its area without sampling noise, so the excess is a rendering limit, not the device's.
    # 4 spp is kept for the study's time budget (16 spp: quick study 6.4 min instead of about 4, the
    # full study past 60 min); raise spp for noise figures
    spp: int = samples(4)
    integrator: str = "direct"
    # a pixel integrates the dot light over its area without sampling noise; 4 independent samples leave
    # 84 % (of the mean) Monte Carlo noise on the projector-lit pair of the 500 mm sphere shot, 210 % on the
    # iron spheres, the multi-jittered sampler about half that (d415_sphere_noise in docs/probes.md; the ambient
    # part is 1 % of the signal and its noise 0.2-0.5 %, so it is not denoised)
    sampler: str = "multijitter"
    # -- imagers (OmniVision OV2740 class, 1.4 um pixels; values are estimates) --
    # estimate: e-/(W m^-2 sr^-1 us): f/2.0, 1.4 um pixel, QE ~0.2 at 850 nm
    responsivity_e: float = positive(0.33)
    full_well_e: float = positive(4500.0)        # estimate for a 1.4 um pixel
    read_noise_e: float = non_negative(2.5)      # estimate
    adc_bits: int = in_range(1, 16, 10)          # D4 IR raw images are 10 bit (Y16 stream carries 10 significant bits)
    psf_sigma_px: float = pixels(0.7)            # estimate: lens blur
    exposure_us: float = positive(33000.0)       # librealsense presets.cpp default depth exposure
    gain: float = positive(16.0)                 # librealsense presets.cpp default depth gain (16 = unity)
    auto_exposure: bool = True                   # librealsense presets.cpp depth_auto_exposure = 1
    # presets.cpp meanIntensitySetPoint 400 (read as 12-bit scale: estimate)
    ae_setpoint: float = open_unit(400.0 / 4095.0)
    # estimate: up to one frame time at 30 fps
    exposure_limits_us: tuple = vector(2, (20.0, 33000.0), positive=True, ordered=True)
    # -- matcher --
    # the D4 ASIC's matching cost is built on a census transform (librealsense presets.cpp: census window
    # 9 x 9 in every preset, HDAD lambdaCensus / lambdaAD); "census" models that part (window (7, 9), the
    # largest that fits 64 bits, box-summed over the 9 x 9 block). "sad", the earlier default (OpenCV
    # StereoSGBM_3WAY's Birchfield-Tomasi cost on x-Sobel images), is misled by the view-dependent
    # brightness of glossy metal (see the module docstring, "Processing")
    matcher_cost: str = "census"
    # D4 searches 126 levels (min-Z ~0.45 m at 1280x720, datasheet); 128 for SGBM
    num_disparities: int = at_least(16, 128)
    block_size: int = count(9)                   # librealsense presets: census 9 x 9
    p1: float = non_negative(8.0)                # OpenCV's recommended SGBM penalties per block pixel (8, 32)
    p2: float = non_negative(32.0)
    # default preset (see PRESETS: second-peak 325 -> 10 %, estimate of scale)
    uniqueness_ratio: float = percent(10.0)
    lr_check: bool = True                        # the D4 always runs its left-right agreement test
    lr_max_diff_px: float = non_negative(1.5)    # default preset: lrAgreeThreshold 24 read as 1/16 px (estimate)
    texture_threshold: float = non_negative(0.0)  # default preset: textureDifferenceThreshold 0 (presets.cpp)
    confidence_threshold: float = non_negative(0.0)  # the D4 exposes no correlation-confidence gate
    # off: its linear-interpolation Gauss-Newton steps are noisy on 2 px dots (sd 0.2 px)
    subpixel_refine_iters: int = iterations(0)
    # sub-pixel: OpenCV's parabola on its aggregated cost locks to integer disparities (up to 0.3 px, i.e.
    # 1.4 mm at 0.5 m and 3.5 mm at 0.8 m: terraces on a sphere cap, MatcherParams.subpixel_ssd_step);
    # the D4 reports 1/32 px whose linearity between integer disparities Intel tunes in firmware (white
    # paper "Subpixel Linearity Improvement for Intel RealSense Depth Camera D400 Series", A-factor,
    # 3-5x better linearity), so the matcher's fraction is re-fitted on the block's SSD at half-pixel
    # samples (bias < 0.03 px; 0.5 px is the coarsest spacing that meets that, tests/test_stereo.py)
    subpixel_ssd_step: float = unit_interval(0.5, unit="px")
    subpixel_bits: int = in_range(0, 5, 5)       # the D4 reports 1/32 px (librealsense DISPARITY32: 5 fractional bits)
    # see _preset: 8 block areas (9 x 9), every preset (calibrated for the census cost, tools/d415_speckle_scale.py)
    speckle_window_px: int = non_negative(648)
    speckle_range_px: float = non_negative(1.0)  # estimate
    reject_range_edge: bool = True               # a winner at the last searched disparity is no verified minimum
    # D4 Depth Control "score minimum threshold" (scoreThreshA) read as: reject identical windows (estimate)
    min_block_cost: float = non_negative(1.0)
    median_kernel: int = one_of((0, 1, 3, 5, 7), 0)  # thesis 4.1: no median filter used
    # -- post-processing (librealsense defaults; the thesis used spatial, temporal and hole filling) --
    spatial_filter: bool = True                  # thesis 4.1: spatial, temporal and hole filling on, defaults
    spatial_alpha: float = unit_interval(pp.SPATIAL_DEFAULTS["alpha"])
    spatial_delta: float = non_negative(pp.SPATIAL_DEFAULTS["delta"])  # in 1/32 px disparity units
    spatial_iterations: int = iterations(pp.SPATIAL_DEFAULTS["iterations"])
    temporal_filter: bool = True
    temporal_alpha: float = unit_interval(pp.TEMPORAL_DEFAULTS["alpha"])
    temporal_delta: float = non_negative(pp.TEMPORAL_DEFAULTS["delta"])  # in 1/32 px disparity units
    temporal_persistence: int = non_negative(pp.TEMPORAL_DEFAULTS["persistence"])
    temporal_frames: int = iterations(1, lo=1)   # frames of a static scene fed to the temporal filter (1: pass-through)
    hole_filling: bool = True
    hole_filling_mode: int = one_of((0, 1, 2), pp.HOLE_FILLING_DEFAULT_MODE,
                                    what="a librealsense hole-filling mode (0 fill from left, 1 farest from "
                                         "around, 2 nearest from around)")
    disparity_units_per_px: float = positive(32.0)  # librealsense DISPARITY32: 5 fractional bits
    # the D400 Z16 depth stream's unit (librealsense default depth units 1 mm); 0: no Z16 step
    depth_units_m: float = positive(0.001)
    # -- range --
    min_range_m: float = non_negative(0.0, below="max_range_m")
    max_range_m: float = positive(10.0)          # datasheet: max range approx. 10 m (varies with conditions)
    # -- optional registration to the RGB camera --
    align_to_rgb: bool = False
    rgb_width: int = image_side(1280)            # datasheet RGB 1920 x 1080; 1280 x 720 mode default here (speed)
    rgb_height: int = image_side(720)
    rgb_fov_x_deg: float = fov(69.4)             # datasheet: RGB HFOV 69.4 deg
    rgb_offset_m: tuple = vector(3, (-0.015, 0.0, 0.0))  # estimate: RGB camera about 15 mm beside the left imager
    # render setting (not a device figure): samples of the colour image, which align_to_rgb renders as
    # frame.images["rgb"] (denoised direct light) for colour segmentation
    rgb_spp: int = samples(8)

    def __post_init__(self):
        check_rules(self)


# librealsense presets.cpp -> matcher thresholds. Second-peak threshold (325 default) scales our
# uniqueness ratio (10 % at default: estimate of the scale); LR agreement threshold read as 1/16 px
# (estimate); texture-difference threshold scaled by 1/1722 DN (estimate). The neighbour threshold
# (7 / 108 / 12) is not mapped: scaling the speckle window with it (sqrt(108/7) = 3.9x for High Accuracy)
# removed whole 30 mm spheres at 800 mm (~1100 px), which the thesis' D415 fitted with both presets.
# Speckle window: a spurious match is coherent over the pixels whose windows share most of their
# content, i.e. about one to a few block areas; measured on the 500 mm / 60 deg board (the near half
# closer than min-Z), the wrong-match regions left after 3 block areas are 1140 px (60 deg) and 1541 px
# (30 deg board at 500 mm, whose near part is also closer than min-Z), none after 5, with the same number of
# right pixels (375478 at 60 deg), while true surfaces are connected over 1e3-1e4+ px (a 30 mm sphere at
# 800 mm is about 1100 px) (tools/d415_speckle_scale.py, at the calibrated noise: projector weight 100,
# Gaussian dots, speckle contrast 0.15; with the render's light-selection noise the regions were 40..240 px).
# That was with the SGBM cost. The census cost (the default, with its penalties per block pixel)
# aggregates wrong matches over larger coherent regions: the same script and rule (the smallest window
# that leaves no wrong too-close pixel) on the wood board at 500 mm / 60 and 30 deg and the concrete wall
# at 500 mm / 60 deg leaves 2007 / 492 / 2561 wrong pixels after 5 block areas, 610 / 492 / 1717 after 6,
# 610 / 0 / 1205 after 7, none after 8, at a cost of 0.25 % of the right pixels at 60 deg (389820 ->
# 388857) and none at 30 deg. One surviving wrong region was enough for the hole filling ("farthest from
# around") to flood the rest of the too-close hole with its far depth: E_d_vs_truth -815 mm on the 30 deg
# board at 500 mm (high density), -2562 mm on the 60 deg wall (full study at a68ff2d, 5 block areas).
# With matcher_cost="sad" use speckle_window_px=405 (5 block areas), its calibration.
_SPECKLE_BLOCKS = 8.0


def _preset(second_peak, lr_agree, neighbour, texture_diff, block=9):
    return {"uniqueness_ratio": round(10.0 * second_peak / 325.0, 2),
            "lr_max_diff_px": lr_agree / 16.0,
            "speckle_window_px": int(round(_SPECKLE_BLOCKS * block * block)),
            "texture_threshold": texture_diff / 1722.0}


PRESETS = {
    "default": _preset(325, 24, 7, 0),
    "high_accuracy": _preset(647, 10, 108, 1722),
    "high_density": _preset(222, 18, 12, 2466),
}


@functools.lru_cache(maxsize=4)
def _pattern(wp: int, hp: int, pitch_texels: float, seed: int, sigma_texels: float) -> np.ndarray:
    """The device's fixed dot pattern (cached: it is a property of the device, and a 2680 x 1640 bitmap)."""
    pat = dot_pattern(wp, hp, pitch_texels, seed_sequence(seed, "d415_pattern"), dot_sigma_px=sigma_texels)
    pat.setflags(write=False)
    return pat


class D415(StereoSensor, Sensor):
    """Intel RealSense D415 (``"d415"``); presets ``default``, ``high_accuracy``, ``high_density``."""

    name = "d415"
    Params = D415Params
    presets = PRESETS
    default_preset = "default"

    def imager_model(self) -> ImagerModel:
        p = self.params
        return ImagerModel(p.responsivity_e, p.full_well_e, p.read_noise_e, p.adc_bits, unity_gain=16.0,
                           psf_sigma_px=p.psf_sigma_px * p.width / 1280.0)

    def matcher_params(self) -> MatcherParams:
        p = self.params
        return MatcherParams(cost=p.matcher_cost, num_disparities=p.num_disparities, block_size=p.block_size,
                             p1=p.p1, p2=p.p2, uniqueness_ratio=p.uniqueness_ratio, lr_check=p.lr_check,
                             lr_max_diff_px=p.lr_max_diff_px, texture_threshold=p.texture_threshold,
                             confidence_threshold=p.confidence_threshold, subpixel_bits=p.subpixel_bits,
                             speckle_window_px=p.speckle_window_px, speckle_range_px=p.speckle_range_px,
                             median_kernel=p.median_kernel, subpixel_refine_iters=p.subpixel_refine_iters,
                             reject_range_edge=p.reject_range_edge, min_block_cost=p.min_block_cost,
                             subpixel_ssd_step=p.subpixel_ssd_step)

    def _pattern_size(self) -> tuple[int, int]:
        p = self.params
        wp = int(round(p.projector_fov_x_deg * p.pattern_px_per_deg))
        # square bitmap pixels: the height that spans the vertical field
        hp = int(round(wp * math.tan(math.radians(p.projector_fov_y_deg / 2))
                       / math.tan(math.radians(p.projector_fov_x_deg / 2))))
        return wp, hp

    def check_params(self) -> None:
        """The stereo checks, and the projector's bitmap (``projector_fov_x_deg`` x ``pattern_px_per_deg``
        texels wide), which planning draws, within the image limits."""
        super().check_params()
        p = self.params
        if p.projector:
            check_image_size("its projector pattern (projector_fov_x_deg x pattern_px_per_deg texels wide)",
                             *self._pattern_size())
            pitch = p.dot_pitch_deg * p.pattern_px_per_deg
            if not 1.0 <= pitch <= max(self._pattern_size()):    # at most a dot a texel, at least one dot
                raise ValueError(f"dot_pitch_deg x pattern_px_per_deg = {pitch:g} texels: the dot pitch must span "
                                 f"at least one bitmap texel and at most the pattern ({max(self._pattern_size())})")

    def pattern(self) -> np.ndarray:
        """The projector's dot pattern ``(H, W)`` float32 (fixed per device: ``pattern_seed``)."""
        p = self.params
        wp, hp = self._pattern_size()
        return _pattern(wp, hp, p.dot_pitch_deg * p.pattern_px_per_deg, p.pattern_seed,
                        p.dot_fwhm_deg * p.pattern_px_per_deg / (2.0 * math.sqrt(2.0 * math.log(2.0))))

    def emitters(self, T_world_cam) -> tuple:
        p = self.params
        if not p.projector:
            return ()
        pat = self.pattern()
        # plane at 1 m perpendicular to the axis: area of the projected field; power spread over lit pixels
        area = (2 * math.tan(math.radians(p.projector_fov_x_deg / 2))) * \
               (2 * math.tan(math.radians(p.projector_fov_y_deg / 2)))
        scale = p.projector_power_w / (area * float(pat.mean()))
        return (ProjectorEmitter(pat, offset_pose(T_world_cam, p.projector_offset_m), p.projector_fov_x_deg,
                                 intensity=scale, band="nir", sampling_weight=p.projector_sampling_weight),)

    def speckle(self, shape, seed):
        """Independent laser speckle for the two imagers (projector on and ``speckle_contrast`` > 0)."""
        p = self.params
        if not p.projector or p.speckle_contrast <= 0:
            return None, None
        grain = p.speckle_grain_px * p.width / 1280.0
        rng = seed_sequence(seed, self.name, "laser_speckle")
        return (laser_speckle(shape, grain, p.speckle_contrast, rng),
                laser_speckle(shape, grain, p.speckle_contrast, rng))

    def postprocess(self, disparity_px, state):
        """librealsense chain: device Z16 depth -> disparity (1/32 px) -> spatial -> temporal -> Z16 depth ->
        hole filling.

        The device streams depth in Z16 units (``depth_units_m``); librealsense's ``disparity_transform``
        (src/proc/disparity-transform.cpp/.h) turns it into a DISPARITY32 frame, ``d = f b 32 / z`` (1/32 px),
        on which the spatial and temporal filters run with their ``delta`` in those units, and back to Z16
        (rounded). Hole filling runs on the depth frame (the order of librealsense's post-processing
        examples; the realsense-viewer runs it on the disparity frame instead, where "farest" takes the
        largest disparity, i.e. the nearest depth: see :func:`~simsensors.sensors.postprocess.hole_filling`)."""
        p = self.params
        K, b = self.device_intrinsics, self.device_baseline_m     # the unit's calibration (stereo.py, link 5)
        u = p.disparity_units_per_px
        du = float(p.depth_units_m)

        def z16(z):
            return (np.round(z / du) * du).astype(np.float32) if du > 0 else z

        if du > 0:
            disparity_px = depth_to_disparity(z16(disparity_to_depth(disparity_px, K.fx, b)),
                                              K.fx, b)
        d = disparity_px * u
        if p.spatial_filter:
            d = pp.spatial_filter(d, p.spatial_alpha, p.spatial_delta, p.spatial_iterations)
        if p.temporal_filter:
            tf = state.setdefault("temporal", pp.TemporalFilter(p.temporal_alpha, p.temporal_delta,
                                                                 p.temporal_persistence))
            d = tf.apply(d)
        depth = z16(disparity_to_depth((d / u).astype(np.float32), K.fx, b))
        if p.hole_filling:
            holes = ~np.isfinite(depth)
            depth = pp.hole_filling(depth, p.hole_filling_mode)
            # pixels that carry depth only by hole filling (not measured), exported as images["hole_filled"]
            state["hole_filled"] = holes & np.isfinite(depth)
        return depth, depth_to_disparity(depth, K.fx, b)
