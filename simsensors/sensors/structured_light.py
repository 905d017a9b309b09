"""Structured-light depth cameras of the PrimeSense family: the standalone ASUS Xtion and the Xtion
behind the lens cover of the Pepper 1.8a robot.

Physical chain and where each observed effect comes from
--------------------------------------------------------
1. **Emitter.** An IR laser behind a diffractive element projects a *fixed* pseudo-random dot pattern
   (:func:`speckle_pattern`, a property of the device, not of the capture) from a point offset by the
   baseline ``b`` (about 75 mm, Khoshelham & Elberink 2012) along +x of the IR camera frame. It is rendered
   by Mitsuba as a ``projector`` emitter in the ``nir`` band with the direct integrator, so

   * surfaces the projector cannot see get no dots: **shadows** lie on the side of an object away from
     the projector (the left side of objects in the image, +x projector), as on every Kinect-class
     device;
   * dot brightness falls with distance squared and with albedo, and a specular surface sends the
     dots away from (or straight into) the camera: **holes on dark and specular surfaces** come from
     too little (or clipped) signal, not from a material rule.

2. **Surface.** Materials' NIR appearance (``Material.nir``) decides how much of the pattern comes
   back. The IR image is rendered with the projector as the only light: the camera sits behind a
   narrow 830 nm band-pass filter and indoor lights put little power there (estimate), and with a
   second emitter the direct integrator would split its samples between the lights, adding
   Monte-Carlo noise far larger than the photon noise of the dots.

3. **Imager.** The IR camera integrates radiance over each pixel (box filter, ``spp`` samples of a
   multi-jittered sampler, so the sub-pixel dots are integrated with little sampling noise),
   an optical blur (Gaussian PSF) spreads it, and the sensor adds photon shot noise and read noise,
   clips at full well and quantises with its ADC (:meth:`Xtion._expose`). On Pepper the lens cover in
   front of the sensor is an extra optic in this link: it *warps* the image the IR camera sees by a
   smooth, wave-like displacement field (:class:`CoverParams`, :func:`cover_displacement`).

4. **Processing** (the PrimeSense principle, Khoshelham & Elberink 2012, Sensors 12(2) 1437, cited
   by the Pepper paper as [9]). The observed IR image is compared against a *stored reference image*
   of the pattern on a plane at a known distance ``z0`` (computed analytically here from the
   projector/camera geometry, :func:`reference_image`, over a field wider than the depth map). The
   reference is the factory one, recorded without any cover. Normalised cross-correlation over a 9 x 9
   window along the baseline gives the shift ``d`` of the pattern relative to the reference,
   refined by a parabola through the correlation peak and quantised to 1/8 pixel; then
   ``1 / z = 1 / z0 + d / (f b)`` (:func:`disparity_to_depth`). From this link come

   * the **depth step** ``z^2 / (8 f b)`` (1/8-pixel quantisation; about 2.9 mm at 1 m and 26 mm at
     3 m for f = 577 px, b = 75 mm),
   * **edge errors**: a window straddling a depth edge matches the dominant surface, so foreground
     depth spreads over the background by up to half a window, and mixed windows fail the
     correlation threshold,
   * the invalid **band** of half a window at the image border (incomplete correlation windows),
   * a **pixel-locking** bias of the parabola sub-pixel step (up to about 0.06 px, periodic in the
     disparity) that shows as faint fringes on slanted planes,
   * the **Pepper ripple**: the cover's horizontal displacement ``dx(u, v)`` adds directly to the
     measured shift, so ``1 / z`` is off by ``dx / (f b)`` and the depth error is about
     ``-z^2 dx / (f b)``: a ripple fixed in the image whose amplitude grows with the square of the
     distance (it follows from the disparity equation above; the Pepper paper, section III, reports the
     waves on planes growing with distance). The vertical component misaligns the rows that the 1-D search
     compares and costs correlation (a few more holes).

   **Unit calibration** (a property of each unit; the defaults are a perfect unit and change no bit). The
   reference image is recorded at the true ``z0`` (``ref_distance_m``); the conversion assumes
   ``s z0`` (``calib_reference_distance_scale`` s) and the measured shift carries a constant error
   ``delta`` (``calib_disparity_offset_px``, e.g. a drift of the projector against the camera since the
   factory calibration). With the true shift ``d = f b (1/z - 1/z0)`` the device reads::

       1 / z' = 1 / (s z0) + (d + delta) / (f b) = 1 / z + (1/s - 1) / z0 + delta / (f b)

   so both add a constant to ``1/z``: the depth error ``z' - z ~ -z^2 ((1/s - 1) / z0 + delta / (f b))``
   grows with the square of the distance and vanishes for neither at any z (a reference scale s > 1 and a
   negative offset read long).

Invalid pixels carry :class:`~simsensors.frame.Invalid` flags. The decision is always the
processing's (too little pattern signal, saturation, low or ambiguous correlation, outside the search
range, no reference, small speckle blobs); the renderer's truth is used only to *name* the cause
of a pixel that the processing already rejected: ``SHADOW`` when the projector does not see the
surface (shadow map from a depth render at the projector), ``NO_RETURN`` when there is no surface.

Pepper 1.8a (:class:`PepperXtion`): internal VGA processing with the intrinsics NaoQi publishes
(fx = fy = 525, cx = 319.5, cy = 239.5; the Pepper paper, Bauer et al. 2019, section V), depth
delivered at 320 x 240 by keeping every second pixel (fx = fy = 262.5, cx = 159.75, cy = 119.75: pixel
(u, v) of the QVGA map is pixel (2u, 2v) of the VGA map, which is exactly what those published
numbers describe), and registered onto the 640 x 480 colour grid where the paper's measures are
taken (:func:`register_depth`); a 320 x 240 map fills at most a quarter of that grid, which is why
the published density is about 23 %. The cover's field parameters are fitted by
``tools/calibrate_pepper.py`` and read from ``pepper_cover.py`` next to this module.
"""
from __future__ import annotations

import ast
import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.ndimage import maximum_filter

from ..frame import Frame, Invalid, Truth
from ..geometry import backproject, project, register_depth
from ..render.request import Imager, ProjectorEmitter, RenderRequest
from ..scene.camera import Intrinsics
from .base import (Sensor, check_image_size, check_rules, count, finite, fov, image_side, in_range, non_negative,
                   one_of, open_unit, pixels, positive, samples, seed_sequence, unit_interval, vector)

__all__ = ["Xtion", "PepperXtion", "XtionParams", "CoverParams", "speckle_pattern", "reference_image",
           "match_pattern", "SpeckleMatch", "disparity_to_depth", "depth_to_disparity", "quantise_disparity",
           "cover_displacement", "register_depth", "load_pepper_cover", "read_pepper_cover_file",
           "PEPPER_COVER_FILE"]

PEPPER_COVER_FILE = Path(__file__).with_name("pepper_cover.py")


# ---------------------------------------------------------------------------------------------------
# parameters
@dataclass(frozen=True)
class CoverParams:
    """Displacement field of a cover optic in front of the IR camera, in pixels of a 640-px-wide image
    (scaled with the image width for other resolutions).

    The field is a circular ripple about the principal point (the "waves or circular ripples" of
    structural noise in Mallick et al. 2014, cited by the Pepper paper as [6]) plus a uniform
    horizontal deviation (a slight wedge between the cover's faces)::

        rho = |(u, v) - (cx, cy)|,   s = amplitude_px * sin(2 pi rho / wavelength_px + phase_rad)
        dx = s (u - cx) / rho + prism_px,   dy = s (v - cy) / rho

    Image content that would fall at (u, v) without the cover falls at (u + dx, v + dy).
    """

    amplitude_px: float = finite(0.0)
    wavelength_px: float = positive(200.0)
    phase_rad: float = finite(0.0)
    prism_px: float = finite(0.0)
    source: str = "none"

    def __post_init__(self):
        check_rules(self)

    @property
    def is_zero(self) -> bool:
        return self.amplitude_px == 0.0 and self.prism_px == 0.0


@dataclass(frozen=True)
class XtionParams:
    """Parameters of a PrimeSense-type structured-light camera (defaults: standalone ASUS Xtion)."""

    # --- IR camera (the depth map is computed on its grid) ---
    width: int = image_side(640)        # ASUS Xtion specifications (depth 640 x 480)
    height: int = image_side(480)
    fov_x_deg: float = fov(58.0)        # ASUS Xtion specifications (58 x 45 deg); square pixels give 45.1 deg V
    fx: float | None = positive(None)   # explicit IR intrinsics override the FOV (all four or none)
    fy: float | None = positive(None)
    cx: float | None = finite(None)
    cy: float | None = finite(None)
    output_step: int = one_of((1, 2), 1)  # 1: depth on the IR grid; 2: every second pixel (QVGA mode)
    # --- emitter ---
    baseline_m: float = positive(0.075)  # about 75 mm projector-camera (Khoshelham & Elberink 2012, Kinect v1)
    projector_side: int = one_of((-1, 1), 1)  # +1: projector at +x of the camera frame (Kinect-style layout; estimate)
    pattern_oversample: int = count(2)  # pattern cells per camera pixel and axis (estimate: dots smaller than a pixel)
    # share of lit pattern cells: ~1 dot per 7 camera px (estimate, Kinect-like density)
    dot_fill: float = open_unit(0.035)
    # the diffractive element is fixed: one pattern per device model (arbitrary; a 32-bit seed)
    pattern_seed: int = in_range(0, 2 ** 32 - 1, 1354)
    projector_intensity: float = positive(1.0)  # Mitsuba projector scale: a facing Lambertian plane at z returns
                                        # albedo * scale * pattern / z^2 (test_ir_radiometry)
    render_near_m: float = positive(0.4)  # nearest depth the projected pattern margin covers (estimate)
    # --- imager ---
    spp: int = samples(16)              # samples per pixel of the IR render (pixel-area integration; ~0.1 px
                                        # disparity noise floor, measured while writing this module)
    psf_sigma_px: float = pixels(0.8)        # optical blur of the IR lens, Gaussian sigma (estimate)
    signal_e_1m: float = positive(60000.0)  # electrons a pixel would collect if fully lit by the pattern on an albedo-1
                                        # Lambertian plane at 1 m (a dot covers ~1/4 pixel and is blurred, so dot
                                        # peaks on a white board reach full well near 0.45 m: estimate)
    full_well_e: float = positive(10000.0)  # (estimate, small-pixel CMOS)
    read_noise_e: float = non_negative(12.0)  # (estimate)
    adc_bits: int = in_range(1, 16, 10)  # (estimate; OpenNI's IR stream of PrimeSense devices carries 10-bit values)
    # --- processing ---
    # stored reference plane z0 (value: estimate; principle: Khoshelham & Elberink 2012)
    ref_distance_m: float = positive(1.5)
    # -- unit calibration (module docstring, link 4 "Unit calibration"; defaults: a perfect unit) --
    # reference-plane distance the depth conversion assumes / the true z0 the reference was recorded at
    calib_reference_distance_scale: float = in_range(0.5, 2.0, 1.0)
    # constant error of the measured pattern shift (px, e.g. a projector drifted since the factory calibration)
    calib_disparity_offset_px: float = in_range(-20.0, 20.0, 0.0)
    window_px: int = pixels(9, lo=3.0)  # correlation window, 9 x 9 (issue 5; Kinect literature)
    subpixel_steps: int = count(8)      # 1/8-pixel disparity quantisation (Khoshelham & Elberink 2012)
    search_min_m: float = positive(0.45, below="search_max_m")  # depth range of the disparity search (estimate)
    search_max_m: float = positive(8.0)  # (estimate)
    # reported depth range (estimate; ASUS specifies 0.8-3.5 m as the range of use, devices report somewhat
    # beyond it)
    min_range_m: float = non_negative(0.5, below="max_range_m")
    max_range_m: float = positive(4.5)
    # window pattern contrast (noise removed) over expected noise (estimate)
    min_contrast_snr: float = non_negative(2.0)
    max_saturated_share: float = unit_interval(0.25)  # window share of clipped pixels (estimate)
    min_ncc: float = in_range(-1, 1, 0.5, what="a correlation")  # correlation threshold (estimate)
    min_ncc_margin: float = non_negative(0.06)  # best minus second-best distinct peak (estimate)
    speckle_max_px: int = non_negative(60)  # blobs smaller than this are removed (estimate; VGA)
    speckle_max_diff_px: float = non_negative(1.0)  # disparity step that separates blobs (estimate)
    cover: CoverParams | None = None    # lens cover in front of the IR camera (Pepper)

    def __post_init__(self):
        check_rules(self)
        explicit = [self.fx, self.fy, self.cx, self.cy]
        if any(v is not None for v in explicit) and any(v is None for v in explicit):
            raise ValueError("give all of fx, fy, cx, cy or none of them")
        if self.window_px % 2 == 0:
            raise ValueError(f"window_px must be odd, got {self.window_px}")
        if isinstance(self.cover, dict):
            object.__setattr__(self, "cover", CoverParams(**self.cover))


# ---------------------------------------------------------------------------------------------------
# pattern, reference, disparity <-> depth
@functools.lru_cache(maxsize=8)
def speckle_pattern(width: int, height: int, fill: float, seed: int) -> np.ndarray:
    """Fixed pseudo-random binary dot pattern ``(height, width)`` float32 in {0, 1} (read-only).

    Dots are single cells whose share is ``fill``; the same arguments always give the same pattern."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EC1]))
    pat = (rng.random((height, width)) < fill).astype(np.float32)
    pat.flags.writeable = False
    return pat


def _projector_geometry(K: Intrinsics, p: XtionParams):
    """Pattern size, projector focal length (pattern cells) and FOV covering the camera at all depths."""
    k = p.pattern_oversample
    margin = int(math.ceil(K.fx * p.baseline_m / p.render_near_m)) + 2 * p.window_px + 4
    wp = k * (K.width + 2 * margin + 2 * int(math.ceil(abs(K.cx - (K.width - 1) / 2))))
    hp = k * (K.height + 2 + 2 * int(math.ceil(abs(K.cy - (K.height - 1) / 2))))
    fp = k * K.fx
    fov = math.degrees(2.0 * math.atan(wp / (2.0 * fp)))
    return wp, hp, fp, fov


def _box_resample_rows(cum: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Mean of a piecewise-constant signal over [lo, hi] per output sample, from its cumulative sum.

    ``cum`` : (..., N + 1) with cum[..., j] = integral over cells 0..j-1 (cell j spans [j - 0.5, j + 0.5]).
    """
    n = cum.shape[-1] - 1
    grid = np.arange(n + 1, dtype=np.float64) - 0.5

    def at(x):
        x = np.clip(x, grid[0], grid[-1])
        i = np.clip(np.floor(x + 0.5).astype(np.int64), 0, n - 1)
        t = x - grid[i]
        return cum[..., i] * (1 - t) + cum[..., i + 1] * t

    return (at(hi) - at(lo)) / (hi - lo)


def reference_image(K: Intrinsics, p: XtionParams, margin_px: int = 0) -> np.ndarray:
    """The stored reference: the pattern as the IR camera sees it on a fronto-parallel plane at
    ``p.ref_distance_m``, pixel-area integrated and blurred by the same PSF.

    Returns ``(H, W + 2 margin_px)`` float32; column ``j`` belongs to camera column ``j - margin_px``
    (the reference is stored over a field wider than the delivered depth map, as the imager's active
    area is larger than the VGA crop; estimate).

    Analytic: camera pixel (u, v) spans projector cells ``k (u - cx) - s fp b / z0 + cxp +- k / 2``
    (s = projector side), rows alike without the shift."""
    return _reference_cached(K, p.baseline_m, p.projector_side, p.pattern_oversample, p.dot_fill, p.pattern_seed,
                             p.render_near_m, p.window_px, p.ref_distance_m, p.psf_sigma_px,
                             int(margin_px)).copy()


@functools.lru_cache(maxsize=8)
def _reference_cached(K, baseline_m, side, k, fill, seed, near, window, z0, psf, margin):
    p = XtionParams(baseline_m=baseline_m, projector_side=side, pattern_oversample=k, dot_fill=fill,
                    pattern_seed=seed, render_near_m=near, window_px=window, ref_distance_m=z0,
                    psf_sigma_px=psf)
    wp, hp, fp, _ = _projector_geometry(K, p)
    pat = speckle_pattern(wp, hp, fill, seed).astype(np.float64)
    cxp, cyp = (wp - 1) / 2.0, (hp - 1) / 2.0
    v = np.arange(K.height, dtype=np.float64)
    u = np.arange(-margin, K.width + margin, dtype=np.float64)
    vc = k * (v - K.cy) * (K.fx / K.fy) + cyp
    vk = k * K.fx / K.fy / 2.0
    # rows: integrate the pattern over each camera row's footprint (cumulative over axis 0)
    cum_r = np.concatenate([np.zeros((1, wp)), np.cumsum(pat, axis=0)], axis=0).T  # (wp, hp + 1)
    rows = _box_resample_rows(cum_r, vc - vk, vc + vk).T  # (H, wp)
    uc = k * (u - K.cx) - side * fp * baseline_m / z0 + cxp
    cum_c = np.concatenate([np.zeros((K.height, 1)), np.cumsum(rows, axis=1)], axis=1)  # (H, wp + 1)
    ref = _box_resample_rows(cum_c, uc - k / 2.0, uc + k / 2.0)
    ref = _blur(ref.astype(np.float32), psf)
    ref.flags.writeable = False
    return ref


def _blur(img: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return img.astype(np.float32, copy=True)
    return cv2.GaussianBlur(img.astype(np.float32), (0, 0), sigmaX=float(sigma), sigmaY=float(sigma),
                            borderType=cv2.BORDER_REFLECT)


def disparity_to_depth(disparity_px, focal_px: float, baseline_m: float, ref_distance_m: float):
    """PrimeSense depth from the pattern shift relative to the reference plane:
    ``1 / z = 1 / z0 + d / (f b)``; ``d > 0`` for surfaces nearer than ``z0``. NaN stays NaN; shifts that
    put the surface at or beyond infinity give NaN."""
    d = np.asarray(disparity_px, dtype=np.float64)
    inv = 1.0 / ref_distance_m + d / (focal_px * baseline_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(inv > 0, 1.0 / inv, np.nan)
    return z


def depth_to_disparity(depth_m, focal_px: float, baseline_m: float, ref_distance_m: float):
    """Inverse of :func:`disparity_to_depth`: ``d = f b (1 / z - 1 / z0)``."""
    z = np.asarray(depth_m, dtype=np.float64)
    return focal_px * baseline_m * (1.0 / z - 1.0 / ref_distance_m)


def quantise_disparity(disparity_px, steps: int = 8):
    """Round a sub-pixel disparity to the nearest ``1 / steps`` pixel (PrimeSense: 1/8)."""
    return np.round(np.asarray(disparity_px, dtype=np.float64) * steps) / steps


# ---------------------------------------------------------------------------------------------------
# matching
@dataclass(eq=False)
class SpeckleMatch:
    """Output of :func:`match_pattern` on the IR grid.

    disparity_px : (H, W) float64, sub-pixel, quantised, NaN where the search found nothing usable
    peak, second : (H, W) float32 best NCC and best NCC at least 2 px away from it
    integer_px : (H, W) int32 best integer shift
    no_reference : (H, W) bool, the reference window at the best shift (or at every shift) lies outside
        the stored reference image
    at_limit : (H, W) bool, the best shift is the first or last of the search range
    """

    disparity_px: np.ndarray
    peak: np.ndarray
    second: np.ndarray
    integer_px: np.ndarray
    no_reference: np.ndarray
    at_limit: np.ndarray


def match_pattern(ir: np.ndarray, ref: np.ndarray, d_min: int, d_max: int, window_px: int = 9,
                  subpixel_steps: int = 8, ref_margin_px: int = 0) -> SpeckleMatch:
    """Block correlation of the observed IR image against the reference along rows.

    For every pixel and integer shift ``d`` in ``[d_min, d_max]`` the zero-mean normalised
    cross-correlation of the ``window_px`` square windows ``ir(u, v)`` and ``ref(u - d, v)`` is
    computed with box filters (one product and one box filter per shift); the best shift is refined by
    a parabola through its neighbours and quantised to ``1 / subpixel_steps`` pixel.

    Parameters
    ----------
    ir : (H, W) float
    ref : (H, W + 2 ref_margin_px) float, column ``j`` belongs to image column ``j - ref_margin_px``
    d_min, d_max : int, search range of ``d`` (the observed pattern lies ``d`` pixels right of the
        reference)
    subpixel_steps : int, quantisation of the sub-pixel disparity (8: 1/8 px)
    ref_margin_px : int

    Pixels within half a window of the image border, and pixels whose reference window falls outside
    the stored reference at every shift, get no match (``no_reference``).
    """
    ir = np.ascontiguousarray(ir, dtype=np.float32)
    ref = np.ascontiguousarray(ref, dtype=np.float32)
    M = int(ref_margin_px)
    if ir.ndim != 2 or ref.shape != (ir.shape[0], ir.shape[1] + 2 * M):
        raise ValueError(f"ref {ref.shape} must be ir {ir.shape} widened by 2 x ref_margin_px = {2 * M} columns")
    if d_max < d_min:
        raise ValueError(f"empty search range [{d_min}, {d_max}]")
    H, W = ir.shape
    h = int(window_px) // 2
    out = [np.empty((H, W), np.int32), np.empty((H, W), np.float32), np.empty((H, W), np.float32),
           np.empty((H, W), np.float32), np.empty((H, W), np.float32)]
    rows = max(16, int(2 ** 22 // max(1, (d_max - d_min + 1) * W)))  # strip height: volume of ~16 MB
    for r0 in range(0, H, rows):
        r1 = min(H, r0 + rows)
        a0, a1 = max(0, r0 - h), min(H, r1 + h)
        res = _match_strip(ir[a0:a1], ref[a0:a1], int(d_min), int(d_max), int(window_px), M)
        for o, x in zip(out, res):
            o[r0:r1] = x[r0 - a0:r1 - a0]
    best_s, c0, cl, cr, second = out
    have = (cl > -1.5) & (cr > -1.5) & (c0 > -1.5)
    c0d, cld, crd = c0.astype(np.float64), cl.astype(np.float64), cr.astype(np.float64)
    den = cld - 2.0 * c0d + crd
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(have & (den < 0), 0.5 * (cld - crd) / den, 0.0)
    off = np.clip(off, -0.5, 0.5)
    d = quantise_disparity(best_s + off, subpixel_steps)
    no_ref = c0 < -1.5
    h = int(window_px) // 2
    no_ref[:h] = True
    no_ref[H - h:] = True
    d[no_ref] = np.nan
    at_limit = ((best_s <= d_min) | (best_s >= d_max)) & ~no_ref
    return SpeckleMatch(d, c0, second, best_s, no_ref, at_limit)


def _match_strip(ir, ref, d_min, d_max, window_px, M):
    """NCC cost volume of one strip of rows; returns best shift, its NCC, the NCC of its left and
    right neighbours and the best NCC at least 2 shifts away (-2 where undefined)."""
    H, W = ir.shape
    We = ref.shape[1]
    w = window_px
    h = w // 2

    def box(a):
        return cv2.boxFilter(a, cv2.CV_32F, (w, w), normalize=True, borderType=cv2.BORDER_REFLECT)

    muI = box(ir)
    inv_sdI = 1.0 / (np.sqrt(np.maximum(box(ir * ir) - muI * muI, 0.0)) + 1e-6)
    muR = box(ref)
    inv_sdR = 1.0 / (np.sqrt(np.maximum(box(ref * ref) - muR * muR, 0.0)) + 1e-6)
    n = d_max - d_min + 1
    vol = np.full((n, H, W), -2.0, np.float32)
    prod = np.zeros((H, W), np.float32)
    for i, s in enumerate(range(d_min, d_max + 1)):
        # image column u meets reference column u - s + M; both windows must lie inside their images
        lo, hi = max(h, s - M + h), min(W - 1 - h, We - 1 - h + s - M)
        if hi < lo:
            continue
        a, b = max(0, s - M), min(W, We + s - M)  # columns whose reference column exists
        prod.fill(0.0)
        np.multiply(ir[:, a:b], ref[:, a - s + M:b - s + M], out=prod[:, a:b])
        cross = box(prod)
        c, cr = slice(lo, hi + 1), slice(lo - s + M, hi + 1 - s + M)
        t = vol[i, :, c]
        np.multiply(muI[:, c], muR[:, cr], out=t)
        np.subtract(cross[:, c], t, out=t)
        np.multiply(t, inv_sdI[:, c], out=t)
        np.multiply(t, inv_sdR[:, cr], out=t)
    k = np.argmax(vol, axis=0)
    kk = k[None]
    c0 = np.take_along_axis(vol, kk, 0)[0]
    cl = np.where(k > 0, np.take_along_axis(vol, np.maximum(kk - 1, 0), 0)[0], -2.0).astype(np.float32)
    cr = np.where(k < n - 1, np.take_along_axis(vol, np.minimum(kk + 1, n - 1), 0)[0], -2.0).astype(np.float32)
    for dk in (-1, 0, 1):
        np.put_along_axis(vol, np.clip(kk + dk, 0, n - 1), -2.0, axis=0)
    second = vol.max(axis=0)
    return (k + d_min).astype(np.int32), c0, cl, cr, second


# ---------------------------------------------------------------------------------------------------
# cover, registration
def cover_displacement(K: Intrinsics, cover: CoverParams | None) -> tuple[np.ndarray, np.ndarray]:
    """Displacement ``(dx, dy)``, each ``(H, W)`` float32 pixels, of the image seen through the cover."""
    H, W = K.height, K.width
    if cover is None or cover.is_zero:
        z = np.zeros((H, W), np.float32)
        return z, z.copy()
    scale = W / 640.0
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    du, dv = u - K.cx, v - K.cy
    rho = np.hypot(du, dv)
    s = cover.amplitude_px * scale * np.sin(2 * np.pi * rho / (cover.wavelength_px * scale) + cover.phase_rad)
    with np.errstate(invalid="ignore", divide="ignore"):
        cu = np.where(rho > 0, du / rho, 0.0)
        cv = np.where(rho > 0, dv / rho, 0.0)
    return (s * cu + cover.prism_px * scale).astype(np.float32), (s * cv).astype(np.float32)


def read_pepper_cover_file(path: Path | None = None) -> dict | None:
    """``{"cover": {...}, "provenance": {...}}`` from the fitted-parameter module (None if absent).

    The file is a small Python module (so that it ships with the package) holding two literal dicts,
    ``COVER`` and ``PROVENANCE``; it is parsed, not imported."""
    path = Path(path) if path else PEPPER_COVER_FILE
    if not path.is_file():
        return None
    out = {}
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            if node.targets[0].id in ("COVER", "PROVENANCE"):
                out[node.targets[0].id.lower()] = ast.literal_eval(node.value)
    if "cover" not in out:
        raise ValueError(f"{path}: no COVER dict")
    return out


def load_pepper_cover(path: Path | None = None) -> CoverParams:
    """Fitted cover parameters written by ``tools/calibrate_pepper.py --install`` (zero field if absent)."""
    data = read_pepper_cover_file(path)
    name = Path(path).name if path else PEPPER_COVER_FILE.name
    if data is None:
        return CoverParams(source=f"missing {name}: zero field; run tools/calibrate_pepper.py --install")
    c = data["cover"]
    return CoverParams(amplitude_px=float(c["amplitude_px"]), wavelength_px=float(c["wavelength_px"]),
                       phase_rad=float(c["phase_rad"]), prism_px=float(c.get("prism_px", 0.0)),
                       source=f"{name}: {data.get('provenance', {}).get('summary', 'fitted')}")


# ---------------------------------------------------------------------------------------------------
# sensors
class Xtion(Sensor):
    """Standalone ASUS Xtion (PrimeSense structured light), 640 x 480, 58 x 45 deg."""

    name = "xtion"
    Params = XtionParams
    presets = {}

    # -- geometry ----------------------------------------------------------------------------------
    @property
    def ir_intrinsics(self) -> Intrinsics:
        """Intrinsics of the IR camera (the grid on which the pattern is matched)."""
        p = self.params
        if p.fx is not None:
            return Intrinsics(p.width, p.height, p.fx, p.fy, p.cx, p.cy)
        return Intrinsics.from_fov(p.width, p.height, p.fov_x_deg)

    @property
    def intrinsics(self) -> Intrinsics:
        K = self.ir_intrinsics
        s = self.params.output_step
        if s == 1:
            return K
        # pixel (u, v) of the decimated map is pixel (s u, s v) of the IR grid
        return Intrinsics(int(math.ceil(K.width / s)), int(math.ceil(K.height / s)), K.fx / s, K.fy / s,
                          K.cx / s, K.cy / s)

    @property
    def T_cam_projector(self) -> np.ndarray:
        T = np.eye(4)
        T[0, 3] = self.params.projector_side * self.params.baseline_m
        return T

    def _projector_intrinsics(self) -> Intrinsics:
        K = self.ir_intrinsics
        wp, hp, _, _ = _projector_geometry(K, self.params)
        k = self.params.pattern_oversample
        w, h = wp // k, hp // k
        return Intrinsics(w, h, K.fx, K.fx, (w - 1) / 2.0, (h - 1) / 2.0)

    def check_params(self) -> None:
        """The projector pattern that planning draws (``pattern_oversample`` cells a pixel over the IR grid,
        widened by the margin ``render_near_m`` needs) within the image limits."""
        wp, hp, _, _ = _projector_geometry(self.ir_intrinsics, self.params)
        check_image_size("its projector pattern (pattern_oversample x the IR grid, widened for render_near_m)",
                         wp, hp)
        fb = self.ir_intrinsics.fx * self.params.baseline_m
        span = fb * abs(1 / self.params.search_min_m - 1 / self.params.ref_distance_m) + \
            fb * abs(1 / self.params.search_max_m - 1 / self.params.ref_distance_m)
        if not span <= wp:       # a shift beyond the pattern finds nothing (1e-306 m overflowed the search)
            raise ValueError(f"the disparity search (search_min_m, search_max_m against ref_distance_m) spans "
                             f"{span:.4g} px, more than the projector pattern's {wp} px")

    def processing_bytes(self, request) -> int:
        """The base's share a pixel plus the reference image (float64) and the matcher's correlation volume of one
        strip of rows (:func:`match_pattern`: at least 16 rows x the width x the disparities, float32)."""
        K = self.ir_intrinsics
        wp, hp, _, _ = _projector_geometry(K, self.params)
        lo, hi = self._disparity_range()
        n = hi - lo + 1
        rows = max(16, 2 ** 22 // max(1, n * K.width))
        return super().processing_bytes(request) + 8 * wp * hp + 2 * 4 * n * rows * K.width

    def _disparity_range(self) -> tuple[int, int]:
        p, K = self.params, self.ir_intrinsics
        fb = K.fx * p.baseline_m
        d_hi = fb * (1 / p.search_min_m - 1 / p.ref_distance_m)
        d_lo = fb * (1 / p.search_max_m - 1 / p.ref_distance_m)
        return int(math.floor(d_lo)) - 1, int(math.ceil(d_hi)) + 1

    # -- plan ----------------------------------------------------------------------------------------
    def plan(self, scene, T_world_cam, seed):
        p = self.params
        K = self.ir_intrinsics
        wp, hp, _, fov = _projector_geometry(K, p)
        pattern = speckle_pattern(wp, hp, p.dot_fill, p.pattern_seed)
        T_proj = T_world_cam @ self.T_cam_projector
        proj = ProjectorEmitter(np.asarray(pattern), T_proj, fov, intensity=p.projector_intensity, band="nir")
        imagers = [
            Imager("ir", K, T_world_cam, band="nir", channels=("radiance",), spp=p.spp, integrator="direct",
                   sampler="multijitter"),
            Imager("depth", self.intrinsics, T_world_cam, channels=("depth", "range", "normals", "instance",
                                                                    "material")),
            # depth seen from the projector: only to name shadowed pixels (SHADOW), never to decide validity
            Imager("projector_view", self._projector_intrinsics(), T_proj, channels=("depth",)),
        ]
        imagers += self._extra_imagers(scene, T_world_cam)
        return RenderRequest(scene, tuple(imagers), emitters=(proj,), use_scene_lights=False, seed=seed)

    def _extra_imagers(self, scene, T_world_cam) -> list:
        return []

    # -- imager --------------------------------------------------------------------------------------
    def _optics(self, radiance: np.ndarray) -> np.ndarray:
        """Cover warp (if any) then lens blur, on the radiance image."""
        K = self.ir_intrinsics
        img = np.nan_to_num(np.asarray(radiance, np.float32), nan=0.0)
        cover = self.params.cover
        if cover is not None and not cover.is_zero:
            dx, dy = cover_displacement(K, cover)
            u, v = np.meshgrid(np.arange(K.width, dtype=np.float32), np.arange(K.height, dtype=np.float32))
            img = cv2.remap(img, u - dx, v - dy, interpolation=cv2.INTER_CUBIC, borderMode=cv2.BORDER_CONSTANT,
                            borderValue=0.0)
            img = np.maximum(img, 0.0)
        return _blur(img, self.params.psf_sigma_px)

    def _expose(self, radiance: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Radiance -> electrons (shot + read noise, full well) -> ADC counts. Returns (counts, saturated)."""
        p = self.params
        gain = p.signal_e_1m / p.projector_intensity       # electrons per unit radiance (see XtionParams)
        e = self._optics(radiance).astype(np.float64) * gain
        e = (e + np.sqrt(np.maximum(e, 0.0)) * rng.standard_normal(e.shape)
             + p.read_noise_e * rng.standard_normal(e.shape))
        sat = e >= p.full_well_e
        e = np.clip(e, 0.0, p.full_well_e)
        levels = 2 ** p.adc_bits - 1
        counts = np.round(e / p.full_well_e * levels).astype(np.float32)
        return counts, sat

    # -- process -------------------------------------------------------------------------------------
    def process(self, views, scene, T_world_cam, seed):
        p = self.params
        K = self.ir_intrinsics
        rng = seed_sequence(seed, self.name, "ir_noise")
        counts, sat = self._expose(views["ir"].radiance, rng)
        d_min, d_max = self._disparity_range()
        margin = max(abs(d_min), abs(d_max)) + p.window_px
        ref = reference_image(K, p, margin)
        m = match_pattern(counts, ref, d_min, d_max, p.window_px, p.subpixel_steps, margin)
        H, W = K.height, K.width
        reason = np.zeros((H, W), np.uint16)
        # pattern signal in the window: contrast against the noise expected at that brightness
        w = p.window_px
        e_per_count = p.full_well_e / (2 ** p.adc_bits - 1)
        c64 = counts.astype(np.float32)
        mu = cv2.boxFilter(c64, cv2.CV_32F, (w, w), borderType=cv2.BORDER_REFLECT)
        sd = np.sqrt(np.maximum(cv2.boxFilter(c64 * c64, cv2.CV_32F, (w, w), borderType=cv2.BORDER_REFLECT)
                                - mu * mu, 0.0))
        noise_counts = np.sqrt(np.maximum(mu * e_per_count, 0.0) + p.read_noise_e ** 2 + e_per_count ** 2 / 12) \
            / e_per_count
        contrast = np.sqrt(np.maximum(sd * sd - noise_counts * noise_counts, 0.0))
        weak = contrast < p.min_contrast_snr * noise_counts
        sat_share = cv2.boxFilter(sat.astype(np.float32), cv2.CV_32F, (w, w), borderType=cv2.BORDER_REFLECT)
        saturated = sat_share > p.max_saturated_share
        reason[m.no_reference] |= int(Invalid.NO_OVERLAP)
        reason[weak] |= int(Invalid.LOW_CONFIDENCE)
        reason[saturated] |= int(Invalid.SATURATED)
        reason[m.peak < p.min_ncc] |= int(Invalid.LOW_CONFIDENCE)
        reason[(m.peak - m.second) < p.min_ncc_margin] |= int(Invalid.UNIQUENESS)
        reason[m.at_limit] |= int(Invalid.OUT_OF_RANGE)
        disp = m.disparity_px.copy()
        disp[reason != 0] = np.nan
        # speckle filter on the valid disparities (fixed point, 1/steps px)
        if p.speckle_max_px > 0:
            steps = p.subpixel_steps
            fixed = np.where(np.isfinite(disp), np.round(disp * steps), -32768).astype(np.int16)
            before = fixed != -32768
            scale = (W / 640.0) ** 2
            cv2.filterSpeckles(fixed, -32768, max(1, int(round(p.speckle_max_px * scale))),
                               int(round(p.speckle_max_diff_px * steps)))
            removed = before & (fixed == -32768)
            reason[removed] |= int(Invalid.FILTERED)
            disp[removed] = np.nan
        # the unit's calibration (module docstring, link 4): the shift is off by a constant, the conversion
        # assumes its own z0; both skipped for a perfect unit so that its depth keeps its bits
        z0 = p.ref_distance_m if p.calib_reference_distance_scale == 1.0 else \
            p.ref_distance_m * p.calib_reference_distance_scale
        if p.calib_disparity_offset_px != 0.0:
            disp = disp + p.calib_disparity_offset_px
        depth = disparity_to_depth(disp, K.fx, p.baseline_m, z0)
        oor = np.isfinite(depth) & ((depth < p.min_range_m) | (depth > p.max_range_m))
        reason[oor] |= int(Invalid.OUT_OF_RANGE)
        reason[~np.isfinite(depth) & (reason == 0)] |= int(Invalid.OUT_OF_RANGE)
        depth[reason != 0] = np.nan
        # output grid
        st = p.output_step
        depth_o = depth[::st, ::st].astype(np.float32)
        reason_o = reason[::st, ::st].copy()
        peak_o = np.clip(m.peak[::st, ::st], 0.0, 1.0).astype(np.float32)
        tv = views["depth"]
        truth = Truth(tv.depth_m, tv.range_m, tv.normals_cam, tv.instance_id, tv.material_id)
        self._name_causes(reason_o, truth, views["projector_view"], T_world_cam)
        images = {"ir": counts, "ir_reference": ref, "disparity_px": m.disparity_px.astype(np.float32),
                  "ncc": m.peak.astype(np.float32)}
        meta = {"ir_intrinsics": [K.fx, K.fy, K.cx, K.cy, K.width, K.height],
                "disparity_search_px": [d_min, d_max], "cover": None if p.cover is None else vars(p.cover)}
        frame = Frame(depth_o, reason_o, self.intrinsics, T_world_cam, truth, confidence=peak_o, images=images,
                      meta=meta)
        self._post(frame, views, scene, T_world_cam)
        return frame

    def _post(self, frame, views, scene, T_world_cam) -> None:
        pass

    def _name_causes(self, reason: np.ndarray, truth: Truth, proj_view, T_world_cam) -> None:
        """Add SHADOW / NO_RETURN to pixels the processing rejected, from the renderer's geometry."""
        invalid = reason != 0
        no_surface = ~np.isfinite(truth.depth_m)
        reason[invalid & no_surface] |= int(Invalid.NO_RETURN)
        lit = self._projector_sees(truth.depth_m, proj_view)
        reason[invalid & ~no_surface & ~lit] |= int(Invalid.SHADOW)

    def _projector_sees(self, depth_m: np.ndarray, proj_view) -> np.ndarray:
        """Shadow map: True where the surface seen by an output pixel is also the first surface the
        projector sees along its own ray (tolerance 1 % + 5 mm)."""
        Ko = self.intrinsics
        valid = np.isfinite(depth_m)
        out = np.ones(depth_m.shape, bool)
        if not valid.any():
            return out
        pts = backproject(depth_m, Ko)  # camera frame, raster order of valid pixels
        pts_p = pts - self.T_cam_projector[:3, 3]
        Kp = proj_view.intrinsics
        uv = project(pts_p, Kp)
        ui = np.round(uv[:, 0]).astype(np.int64)
        vi = np.round(uv[:, 1]).astype(np.int64)
        inside = (ui >= 0) & (ui < Kp.width) & (vi >= 0) & (vi < Kp.height)
        zmap = np.where(np.isfinite(proj_view.depth_m), proj_view.depth_m, np.inf)
        # the nearest-pixel sample can hit a neighbour at edges: take the farthest of the 3 x 3 neighbourhood
        zmax = maximum_filter(zmap, size=3, mode="nearest")
        zp = np.full(len(pts), np.inf)
        zp[inside] = zmax[vi[inside], ui[inside]]
        lit = (pts_p[:, 2] <= zp * 1.01 + 0.005) | ~inside
        v, u = np.nonzero(valid)
        out[v, u] = lit
        return out


def _pepper_cover_default() -> CoverParams:
    return load_pepper_cover()


@dataclass(frozen=True)
class PepperXtionParams(XtionParams):
    """Pepper 1.8a head Xtion: published intrinsics, QVGA delivery, lens cover (fitted)."""

    fx: float | None = positive(525.0)  # NaoQi intrinsics for 640 x 480 (Pepper paper sec. V)
    fy: float | None = positive(525.0)
    cx: float | None = finite(319.5)
    cy: float | None = finite(239.5)
    # delivered 320 x 240 (NAOqi's depth stream; fits the 23-24 % density of Bauer et al. 2019, table 3)
    output_step: int = one_of((1, 2), 2)
    cover: CoverParams | None = field(default_factory=_pepper_cover_default)   # pepper_cover.py (fitted)
    register: bool = True               # also register the depth onto the 640 x 480 colour grid
    colour_offset_m: tuple = vector(3, (0.0, 0.0, 0.0))  # colour camera relative to the depth camera; the published
                                        # measures use one set of intrinsics for both (Pepper paper sec. V)


class PepperXtion(Xtion):
    """The Xtion in Pepper 1.8a's head: QVGA depth through the lens cover, registered to 640 x 480.

    ``frame.images["depth_registered_m"]`` (480, 640) is the depth on the colour grid (NaN where no
    depth pixel lands); ``frame.images["colour_instance_id"]`` / ``["colour_depth_m"]`` are the truth
    on that grid, and ``frame.meta["colour_intrinsics"]`` its intrinsics."""

    name = "pepper_xtion"
    Params = PepperXtionParams
    presets = {"no_cover": {"cover": None}}

    @property
    def colour_intrinsics(self) -> Intrinsics:
        K = self.ir_intrinsics
        return Intrinsics(2 * self.intrinsics.width, 2 * self.intrinsics.height, K.fx, K.fy, K.cx, K.cy)

    def _T_colour_depth(self):
        T = np.eye(4)
        T[:3, 3] = -np.asarray(self.params.colour_offset_m, float)
        return T

    def _extra_imagers(self, scene, T_world_cam):
        if not self.params.register:
            return []
        T = T_world_cam @ np.linalg.inv(self._T_colour_depth())
        return [Imager("colour_truth", self.colour_intrinsics, T, channels=("depth", "instance"))]

    def _post(self, frame, views, scene, T_world_cam):
        if not self.params.register:
            return
        Kc = self.colour_intrinsics
        frame.images["depth_registered_m"] = register_depth(frame.depth_m, self.intrinsics, Kc,
                                                            self._T_colour_depth())
        ct = views["colour_truth"]
        frame.images["colour_depth_m"] = ct.depth_m
        frame.images["colour_instance_id"] = ct.instance_id
        frame.meta["colour_intrinsics"] = [Kc.fx, Kc.fy, Kc.cx, Kc.cy, Kc.width, Kc.height]
