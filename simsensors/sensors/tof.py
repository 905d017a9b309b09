"""Basler ToF 640 (tof640-20gm_850nm): a pulsed time-of-flight camera built from rendered light transport.

Physical chain and where each observed effect comes from
--------------------------------------------------------
1. Emitter. Eight 850 nm LEDs in two banks beside the lens (thesis section 2.7.2) send rectangular
   light pulses of width ``T_p``. The banks are small area sources with a ``cos^m`` beam profile, so
   the illumination falls off towards the image corners and with 1 / d^2, and a mirror-like surface
   shows the banks as glints of finite size.
   -> illumination falloff; specular glints on metal (size of the LED banks).
2. Surfaces. Mitsuba's BSDFs of the scene materials in the NIR band reflect the pulses; the ToF
   integrator (:mod:`simsensors.render.tof`) follows up to ``max_bounces`` vertices per path. Light
   that reaches the pixel after inter-reflections travelled further.
   -> multipath interference (overestimated distance where light can inter-reflect: corners, a board
   standing on a floor in front of walls, a sphere in its holder); on shiny metal spheres a glint of
   the LED banks that saturates at the centre, while towards the rim the glossy lobe sends the pulse
   away from the camera and the sphere instead mirrors the lit holder and test bed, whose longer paths
   push the rim back (together: the cone-like distortion and the spacing error); distortion on glossy
   parts of the pedal at high incidence; weak direct returns at high incidence on a board, where the
   light coming back via the floor and walls weighs more.
   Room multipath is the main cause of the distance overestimation on the hung board (findings 5b, 5c;
   thesis section 5.3.1). The LED beam (``cos^m``, half power at 35 deg) is wider than a board at 1-3 m: at
   3 m the board intercepts a few per cent of the LED power, the rest lights the room (floor, ceiling, side and
   back walls of :func:`simsensors.scene.studies._room`), which lights the board again on paths metres
   longer. The board's direct return falls with d^2 and with cos(incidence), the room's light on it far
   less, so the share of late light - and the bias - grows with distance and incidence: measured
   (``tof_room_probe``, ``tof_study_check`` in docs/probes.md) mean(z - z_true) on the board about
   +4 / +17 / +43 / +90 / +161 / +245 mm at 0.5 / 1 / 1.5 / 2 / 2.5 / 3 m and 0 deg, +580 to +595 mm at
   60 deg and 3 m (one-bounce transport: under +25 mm; thesis: about +700 mm). The concrete wall
   intercepts nearly all of the beam itself, so there the room adds little (+20 mm at 3 m; finding 6a,
   thesis section 5.3.2). The flat-form error does not follow (findings 3a and 4a, thesis sections 5.2.1
   and 5.2.2, not reproduced): the room's extra delay varies smoothly over the board, mostly as a tilt that
   the plane fit absorbs, and the rest of E_f is shot noise along the rays, which projects onto the board
   normal by cos(incidence). The series of inter-reflections in a closed white room converges slowly, hence
   ``max_bounces = 8`` (with unbiased Russian roulette past the third vertex to keep it affordable).
   Subsurface scattering in wood: light reflected by a translucent material has travelled a mean path
   inside it (the time-resolved dipole integrated over the surface,
   :func:`simsensors.render.subsurface.dipole_mean_path_mm`; Patterson, Chance and Wilson 1989), at
   c / n, so the integrator adds ``n x mean path`` to every path at such a vertex
   (``set_shape_delays``, from the material's subsurface coefficients): the study's wood reads 3.1 mm far
   at every distance and angle (4.2 mm inside, n 1.49; tests/test_tof.py). The gates are linear in the
   delay, so the mean is exact for the pulsed scheme; the delay's spread (its long tail) is not modelled
   for CW phasors. The lateral spread blurs projected dots in the radiance images
   (:mod:`simsensors.render.subsurface`); under the LEDs' flood light it changes nothing.
3. Imager. Each pixel integrates the returned light over its area (jittered camera rays), through a
   lens with natural ``cos^4`` vignetting, a small blur and a stray-light (scatter) halo, into two
   gates per pulse (``G0 = [0, T_p]``, ``G1 = [T_p, 2 T_p]``) plus a background exposure ``GB``
   without pulses, over the exposure time (auto exposure by default). Each gate has shot noise
   (Poisson, Gaussian approximation), read noise and a full-well limit.
   -> mixed (flying) pixels at depth edges (one pixel sees foreground and background, and the lens
   mixes neighbours); noise that falls with the returned amplitude (sigma ~ 1 / sqrt(signal));
   saturation at glints or very near bright surfaces; dim distant regions biased by stray light from
   bright ones.
4. Processing (as the camera does it): background subtraction, distance ``d = (c T_p / 2) S1 /
   (S0 + S1)``, amplitude ``S0 + S1`` as intensity and confidence, confidence threshold, saturation
   and range checks, temporal filter (recursive average of the raw gates over the stream of frames of
   the static scene, applied as its steady-state variance factor: every frame, also of a moving
   ``capture_stream``, gets the noise of a converged static stream; the filter's lag while the camera
   moves is not modelled), spatial filter (3 x 3 edge-preserving), outlier removal, range -> z-depth.
   -> invalid pixels (saturated / too weak / out of range / filtered); smoothing that keeps the
   board flat (the least flat-form distortion at 0 deg).

Why pulsed and not continuous-wave: the thesis (section 2.7.2) states that the camera "operates on the
principle of pulsed ToF". With gates of the pulse width the measured
distance is the amplitude-weighted mean delay of everything that returned within the window, so
there is no phase wrap: light delayed beyond ``T_p`` leaves gate G0 and the pixel saturates at the
window end and is flagged OUT_OF_RANGE. The window ``c T_p / 2`` is set to the 13.32 m maximum range
of the datasheet (thesis table 2.1: ideal range 0-5 m, 13 320 mm at most), i.e. ``T_p = 88.9 ns``.
A continuous-wave variant (``scheme="cw"``, four-bucket phase at ``cw_freq_mhz``, wrapping at
``c / (2 f)``) is available for comparison; 11.25 MHz gives the same 13.32 m unambiguous range.

Every parameter below cites its source or is marked an estimate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..frame import Frame, Invalid, Truth
from ..geometry import range_to_depth
from ..render.request import Imager, RenderRequest
from ..scene.camera import Intrinsics
from .base import (Sensor, check_rules, finite, fov, image_side, in_range, iterations, non_negative, open_unit,
                   percent, pixels, positive, samples, seed_sequence, vector)

__all__ = ["BaslerToF", "BaslerToFParams"]

C_M_PER_NS = 0.299792458  # speed of light, m/ns (SI)


@dataclass(frozen=True)
class BaslerToFParams:
    # --- geometry -------------------------------------------------------------------------------
    width: int = image_side(640)        # thesis table 2.1 (480p; 640 x 480 depth resolution)
    height: int = image_side(480)
    fov_x_deg: float = fov(57.0)        # thesis table 2.1 (57 x 43 deg); square pixels -> 44.3 deg vertical
    # --- emitter (thesis section 2.7.2: 8 NIR LEDs; positions/sizes estimates) ---------------------
    led_offset_x_m: float = finite(0.035)  # estimate: LED banks left and right of the lens (product photos)
    led_bank_size_m: tuple = vector(2, (0.012, 0.040), positive=True)  # estimate: 4 LEDs in a column per bank
    led_intensity_w_sr: float = positive(4.0)  # estimate: peak on-axis radiant intensity of all 8 LEDs (~0.5 W/sr each)
    # estimate: beam sized to the FOV (half diagonal ~35 deg); from 0.01 deg (narrower, the cos^m exponent
    # overflows: 1e-308 deg divided by zero)
    led_half_power_deg: float = in_range(0.01, 90, 35.0, hi_open=True, what="a beam's half-power angle", unit="deg")
    # --- modulation -------------------------------------------------------------------------------
    scheme: str = "pulsed"              # thesis section 2.7.2: pulsed ToF
    max_range_m: float = positive(13.32)  # thesis table 2.1: 13 320 mm maximum -> T_p = 2 R / c
    cw_freq_mhz: float = positive(11.25)  # only for scheme="cw" (estimate; c / 2f = 13.32 m)
    # --- light transport (rendering) --------------------------------------------------------------
    max_bounces: int = iterations(8, lo=1)         # surface vertices per path (1 = no multipath). In a closed room
    # (wall albedo 0.8) the inter-reflection series converges slowly: on the board at 60 deg / 3 m the
    # multipath bias is 306 / 416 / 489 / 584 / 601 mm with 3 / 4 / 5 / 8 / 12 vertices
    # (tof_room_probe in docs/probes.md), so 8 leaves about 3 % of it; light transport itself has no limit
    spp: int = samples(12)              # samples per pixel (pixel-area integration), see the benchmark
    indirect_fraction: float = open_unit(0.5)  # share of paths continued past the first vertex (unbiased;
                                        # the integrator divides by it)
    rr_after_bounces: int = iterations(3)    # Russian roulette past this many vertices (rendering only, unbiased)
    rr_survival: float = open_unit(0.5)  # ... continuing with this probability at each further vertex
    denoise_radius_px: int | None = pixels(None)        # guided filter on indirect light; None -> 8 px at 640 wide
    denoise_filter: str = "edge_aware"  # rendering only: "guided" alone, or "edge_aware" (then an a-trous
    # pass along flat surfaces, :func:`simsensors.render.tof._edge_aware`; docs/physics.md, Basler ToF,
    # "Rendering-only"); both need denoise_radius_px > 0 (0 leaves the indirect light unfiltered)
    # edge_aware: dilations 1 .. 2^(n-1) px, at most 2^14 (the largest image side); None -> 5 at 640 wide
    # (measured choice on the study board: 6 flattened the 60 deg / 3 m board, 4 left more noise)
    denoise_iterations: int | None = in_range(1, 15, None)
    ambient: bool = True                # room light in the NIR band (scene lights' nir_fraction)
    ambient_spp: int = samples(2)       # (rendered at half resolution: it only adds shot noise)
    # --- imager -----------------------------------------------------------------------------------
    exposure_auto: bool = True          # uos/basler_tof driver default (ExposureAuto Continuous)
    exposure_ms: float = positive(15.0)  # uos/basler_tof driver default exposure (15000 us) when not auto
    exposure_min_ms: float = positive(0.3, at_most="exposure_max_ms")  # uos/basler_tof driver: 300 - 30000 us
    exposure_max_ms: float = positive(30.0)
    # estimate: AE brings the 98th percentile gate charge to 70 % full well
    auto_exposure_target: float = open_unit(0.7)
    auto_exposure_percentile: float = percent(98.0)  # estimate
    # estimate: e- (G0 + G1) from a white (rho = 1) Lambertian at 1 m on axis, 15 ms
    signal_e_at_1m: float = positive(80000.0)
    full_well_e: float = positive(60000.0)  # estimate: per gate (typical of CCD/CMOS ToF pixels, 10 - 20 um)
    read_noise_e: float = non_negative(30.0)  # estimate: per gate read-out
    vignetting_exponent: float = non_negative(4.0)  # natural cos^4 relative illumination (textbook radiometry)
    psf_sigma_px: float = pixels(0.5)        # estimate: lens blur (Gaussian core)
    # estimate: share of light spread by in-lens/sensor scattering
    scatter_fraction: float = in_range(0, 1, 0.02, hi_open=True)
    scatter_sigma_frac: float = open_unit(0.15)  # estimate: scatter halo width as a share of the image width
    # (mechanism: Mure-Dubois & Hugli 2007, "Real-time scattering compensation for time-of-flight camera";
    #  Karel, Ghuffar & Pfeifer 2012, Photogramm. Rec. 27(138) - amounts for the Basler are not published)
    # --- processing (camera firmware; defaults from the uos/basler_tof driver config) --------------
    # uos/basler_tof BaslerToF.cfg default, 16-bit confidence (0..65535)
    confidence_threshold: int = in_range(0, 65535, 2048)
    spatial_filter: bool = True         # uos/basler_tof default on; thesis 4.2: spatial filter on
    temporal_filter: bool = True        # uos/basler_tof default on; thesis 4.2: temporal filter on
    # uos/basler_tof default FilterStrength 190 (50..240)
    temporal_strength: int = in_range(50, 240, 190, what="Basler FilterStrength")
    outlier_tolerance_mm: float = non_negative(2000.0)  # uos/basler_tof default OutlierTolerance 2000 mm
    # estimate: neighbours within k predicted sigma are averaged (at most 1000: beyond, every neighbour is; 1e300
    # overflowed float32)
    spatial_sigma_k: float = in_range(0, 1000, 3.0)

    def __post_init__(self):
        check_rules(self)
        if self.scheme not in ("pulsed", "cw"):
            raise ValueError(f"scheme must be 'pulsed' or 'cw', got {self.scheme!r}")
        if self.denoise_filter not in ("guided", "edge_aware"):
            raise ValueError(f"denoise_filter must be 'guided' or 'edge_aware', got {self.denoise_filter!r}")

    # derived quantities -------------------------------------------------------------------------
    @property
    def pulse_ns(self) -> float:
        """Pulse width (= gate width) whose window c T_p / 2 is the maximum range."""
        return 2.0 * self.max_range_m / C_M_PER_NS

    @property
    def profile_exponent(self) -> float:
        return math.log(0.5) / math.log(math.cos(math.radians(self.led_half_power_deg)))

    @property
    def unambiguous_range_m(self) -> float:
        if self.scheme == "cw":
            return C_M_PER_NS * 1e3 / (2.0 * self.cw_freq_mhz)
        return self.max_range_m


class BaslerToF(Sensor):
    """Basler ToF 640 camera; see the module docstring for the model and its sources.

    Presets: ``direct_only`` (no multipath: one-bounce light transport), ``raw`` (temporal and spatial
    filters off), ``fast`` (fewer samples, for previews and tests).
    """

    name = "basler_tof"
    Params = BaslerToFParams
    presets = {
        "direct_only": {"max_bounces": 1},
        "raw": {"temporal_filter": False, "spatial_filter": False},
        "fast": {"spp": 4},
    }

    @property
    def intrinsics(self) -> Intrinsics:
        p = self.params
        return Intrinsics.from_fov(p.width, p.height, p.fov_x_deg)

    # ---------------------------------------------------------------------------------------------
    def _leds(self):
        p = self.params
        per_bank = 0.5 * p.led_intensity_w_sr
        return tuple({"centre_m": (sx * p.led_offset_x_m, 0.0, 0.0), "size_m": tuple(p.led_bank_size_m),
                      "intensity_w_sr": per_bank} for sx in (-1.0, 1.0))

    def integrator_params(self) -> dict:
        p = self.params
        T = p.pulse_ns
        ip = {"max_depth": p.max_bounces, "leds": self._leds(), "profile_exponent": p.profile_exponent,
              "pulse_ns": T, "indirect_fraction": p.indirect_fraction,
              "rr_depth": p.rr_after_bounces, "rr_survival": p.rr_survival,
              "denoise_radius_px": (max(1, round(8 * p.width / 640)) if p.denoise_radius_px is None
                                    else p.denoise_radius_px),
              "denoise_filter": p.denoise_filter,
              "denoise_iterations": (max(1, 5 + round(math.log2(p.width / 640))) if p.denoise_iterations is None
                                     else p.denoise_iterations)}
        if p.scheme == "pulsed":
            ip["gates"] = ((0.0, T), (T, T))
            ip["cw_freqs_mhz"] = ()
        else:
            ip["gates"] = ()
            ip["cw_freqs_mhz"] = (p.cw_freq_mhz,)
        return ip

    def plan(self, scene, T_world_cam, seed):
        p = self.params
        K = self.intrinsics
        ch = ("depth", "range", "normals", "instance", "material", "tof")
        imagers = [Imager("tof", K, T_world_cam, band="nir", channels=ch, spp=p.spp, integrator="tof",
                          integrator_params=self.integrator_params())]
        has_nir_light = any(light.nir_fraction > 0 for light in scene.lights)
        if p.ambient and has_nir_light:
            # room light only adds shot noise and is smooth: half resolution is enough
            Ka = Intrinsics.from_fov(max(p.width // 2, 1), max(p.height // 2, 1), p.fov_x_deg)
            imagers.append(Imager("ambient", Ka, T_world_cam, band="nir", channels=("radiance",),
                                  spp=p.ambient_spp, integrator="direct"))
        return RenderRequest(scene, tuple(imagers), use_scene_lights=True, seed=seed)

    # ---------------------------------------------------------------------------------------------
    def _electrons_per_radiance(self) -> float:
        """e- per unit rendered radiance at 15 ms: a rho = 1 Lambertian at 1 m on axis returns
        radiance I / pi (I = on-axis LED intensity) and ``signal_e_at_1m`` electrons."""
        p = self.params
        return p.signal_e_at_1m / (p.led_intensity_w_sr / math.pi)

    def _optics(self, imgs: list) -> list:
        """Lens blur and stray light applied to every image of light through the lens."""
        p = self.params
        out = []
        for a in imgs:
            a = a.astype(np.float32)
            if p.psf_sigma_px > 0:
                a = cv2.GaussianBlur(a, (0, 0), p.psf_sigma_px, borderType=cv2.BORDER_REFLECT)
            if p.scatter_fraction > 0:
                s = p.scatter_sigma_frac * p.width
                # wide Gaussian on a 1/8 grid (cheap); zero padding: light scattered off the sensor is lost
                small = cv2.resize(a, (max(p.width // 8, 1), max(p.height // 8, 1)), interpolation=cv2.INTER_AREA)
                halo = cv2.GaussianBlur(small, (0, 0), s / 8.0, borderType=cv2.BORDER_CONSTANT)
                halo = cv2.resize(halo, (p.width, p.height), interpolation=cv2.INTER_LINEAR)
                a = (1.0 - p.scatter_fraction) * a + p.scatter_fraction * halo
            out.append(a)
        return out

    def _exposure_ms(self, gates_e15: list) -> float:
        p = self.params
        if not p.exposure_auto:
            return float(p.exposure_ms)
        peak = np.maximum.reduce(gates_e15)
        ref = float(np.percentile(peak, p.auto_exposure_percentile))
        if ref <= 0:
            return float(p.exposure_max_ms)
        t = 15.0 * p.auto_exposure_target * p.full_well_e / ref
        return float(np.clip(t, p.exposure_min_ms, p.exposure_max_ms))

    def temporal_variance_factor(self) -> float:
        """Noise variance of the temporally filtered raw gates relative to one frame.

        The filter is modelled as the recursive average ``y_k = a x_k + (1 - a) y_(k-1)`` of the raw
        gate charges with ``a = 1 - strength / 256`` (estimate: Basler documents only that higher
        strength reaches further back). On a static scene in steady state it leaves the mean unchanged
        and scales the variance of independent frame noise by ``a / (2 - a)``."""
        p = self.params
        if not p.temporal_filter:
            return 1.0
        a = 1.0 - p.temporal_strength / 256.0
        return a / (2.0 - a)

    def process(self, views, scene, T_world_cam, seed):
        p = self.params
        K = self.intrinsics
        v = views["tof"]
        e = v.extra
        truth = Truth(v.depth_m, v.range_m, v.normals_cam, v.instance_id, v.material_id)
        H, W = K.height, K.width

        # -- radiance -> electrons at 15 ms (vignetting, lens blur, stray light) -------------------
        x = ((np.arange(W, dtype=np.float32) - np.float32(K.cx)) / np.float32(K.fx))[None, :]
        y = ((np.arange(H, dtype=np.float32) - np.float32(K.cy)) / np.float32(K.fy))[:, None]
        cos = 1.0 / np.sqrt(1.0 + x * x + y * y)
        k_e = (np.float32(self._electrons_per_radiance()) * cos ** np.float32(p.vignetting_exponent)).astype(np.float32)
        if "ambient" in views:
            amb = cv2.resize(views["ambient"].radiance.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
        else:
            amb = np.zeros((H, W), np.float32)
        if p.scheme == "pulsed":
            sig = [e["gate0"], e["gate1"]]
        else:
            # four buckets of a sinusoidally modulated CW pixel: Q_k = (S + Re(P exp(-i k pi/2))) / 4
            S, Pr, Pi = e["amplitude"], e["cw0_re"], e["cw0_im"]
            sig = [(S + Pr) / 4, (S + Pi) / 4, (S - Pr) / 4, (S - Pi) / 4]
        # room light in one gate of width T_p: the same share as a pulse of the LEDs' peak intensity;
        # CW buckets each integrate a quarter of the period
        amb_gate = np.maximum(amb, 0.0) if p.scheme == "pulsed" else np.maximum(amb, 0.0) / 4
        lit = self._optics([s * k_e for s in sig] + [amb_gate * k_e])
        sig_e15, amb_e15 = [np.maximum(s, 0.0) for s in lit[:-1]], np.maximum(lit[-1], 0.0)
        t_exp = self._exposure_ms([s + amb_e15 for s in sig_e15])
        f = np.float32(t_exp / 15.0)
        sig_e = [s * f for s in sig_e15]
        amb_e = amb_e15 * f
        returned_e = sum(sig_e)

        # -- raw gates: full well, shot and read noise (temporally filtered: variance scaled) ---------
        rng = seed_sequence(seed, "basler_tof", "noise")
        fw, rn = np.float32(p.full_well_e), np.float32(p.read_noise_e)
        vt = np.float32(self.temporal_variance_factor())
        means = [s + amb_e for s in sig_e] + ([amb_e] if p.scheme == "pulsed" else [])
        sat = np.zeros((H, W), bool)
        for m_ in means:
            sat |= m_ >= fw
        noise = rng.standard_normal((len(means), H, W), dtype=np.float32)
        raw = [np.minimum(m_, fw) + noise[i] * np.sqrt(vt * (m_ + rn * rn)) for i, m_ in enumerate(means)]

        # -- depth from the gates ------------------------------------------------------------------------
        R = np.float32(p.unambiguous_range_m)
        with np.errstate(divide="ignore", invalid="ignore"):
            if p.scheme == "pulsed":
                s0, s1 = raw[0] - raw[2], raw[1] - raw[2]
                amp = s0 + s1
                ratio = s1 / amp
                rng_m = R * ratio
                # the pulse left gate G0 (within 3 sigma of the window end) or came before it
                sig_r = self._predicted_sigma_m(amp, amb_e, rng_m) * np.sqrt(vt) / R
                oor = ~(ratio < 1.0 - 3.0 * sig_r) | (ratio < 0.0)
            else:
                I_, Q_ = raw[0] - raw[2], raw[1] - raw[3]
                amp = 2.0 * np.sqrt(I_ * I_ + Q_ * Q_)
                phase = np.mod(np.arctan2(Q_, I_), 2 * np.pi).astype(np.float32)
                rng_m = R * phase / np.float32(2 * np.pi)
                oor = np.zeros((H, W), bool)
        thr_e = np.float32(p.confidence_threshold / 65535.0 * p.full_well_e)
        conf_dn = np.clip(np.nan_to_num(amp) / fw * 65535.0, 0, 65535).astype(np.float32)

        reason = np.zeros((H, W), np.uint16)
        low = ~sat & ~(amp >= thr_e)
        reason[sat] |= int(Invalid.SATURATED)
        reason[low] |= int(Invalid.LOW_CONFIDENCE)
        reason[~sat & ~low & oor] |= int(Invalid.OUT_OF_RANGE)
        # no surface in the pixel's footprint (only stray light reached it) and no usable signal
        reason[(e["coverage"] <= 0) & (reason != 0)] |= int(Invalid.NO_RETURN)
        ok = (reason == 0) & np.isfinite(rng_m)
        rng_m = np.where(ok, rng_m, np.nan).astype(np.float32)

        # -- spatial filter (3 x 3 edge-preserving, confidence weighted) and outlier removal -----------
        if p.spatial_filter:
            sigma = self._predicted_sigma_m(amp, amb_e, rng_m) * np.sqrt(vt)
            rng_m = _sigma_filter(rng_m, ok, np.maximum(amp, 0.0), np.float32(p.spatial_sigma_k) * sigma)
        out_l = _outliers(rng_m, ok, p.outlier_tolerance_mm * 1e-3)
        reason[out_l] |= int(Invalid.FILTERED)
        ok &= ~out_l
        depth = range_to_depth(np.where(ok, rng_m, np.nan).astype(np.float32), K)

        images = {"intensity": conf_dn, "amplitude_e": np.nan_to_num(amp).astype(np.float32),
                  "returned_e": returned_e.astype(np.float32)}
        if "ambient" in views:
            images["ambient_e"] = amb_e.astype(np.float32)
        frame = Frame(depth, reason, K, T_world_cam, truth, confidence=(conf_dn / 65535.0).astype(np.float32),
                      images=images)
        frame.meta["tof"] = {"scheme": p.scheme, "exposure_ms": t_exp, "pulse_ns": p.pulse_ns,
                             "unambiguous_range_m": p.unambiguous_range_m, "spp": p.spp,
                             "max_bounces": p.max_bounces, "temporal_variance_factor": float(vt)}
        return frame

    def _predicted_sigma_m(self, amp, amb_e, ratio_range):
        """Shot + read noise (metres) of one unfiltered frame's range, predicted from its amplitude
        ``amp`` (e-), room-light charge per gate ``amb_e`` and range (pulsed) - first-order error
        propagation through the depth formula. Used by the spatial filter and checked in the tests."""
        p = self.params
        R = p.unambiguous_range_m
        a = np.maximum(amp, 1.0)
        if p.scheme == "pulsed" and ratio_range is not None:
            r = np.clip(np.nan_to_num(ratio_range / R), 0.0, 1.0)
            # r = S1 / (S0 + S1), S_j = G_j - B: dr = (-r dG0 + (1 - r) dG1 + (2 r - 1) dB) / A
            rn2 = p.read_noise_e ** 2
            var = (r * r * (a * (1 - r) + amb_e + rn2) + (1 - r) ** 2 * (a * r + amb_e + rn2)
                   + (2 * r - 1) ** 2 * (amb_e + rn2)) / (a * a)
            return (R * np.sqrt(var)).astype(np.float32)
        return (R / (2 * np.pi) * np.sqrt(2.0 * (a + 4 * amb_e + 4 * p.read_noise_e ** 2)) / a).astype(np.float32)


def _shifts(a):
    """The 9 views of ``a`` shifted by -1..1 in y and x (edge-replicated), as a list."""
    pad = np.pad(a, 1, mode="edge")
    H, W = a.shape
    return [pad[1 + dy:1 + dy + H, 1 + dx:1 + dx + W] for dy in (-1, 0, 1) for dx in (-1, 0, 1)]


def _sigma_filter(d, ok, w, tol):
    """Edge-preserving 3 x 3 mean: neighbours that are valid and within ``tol`` of the centre pixel's
    value are averaged with weights ``w`` (confidence). Invalid pixels stay as they are."""
    dz = np.where(ok, d, 0.0).astype(np.float32)
    ws = np.where(ok, w, 0.0).astype(np.float32)
    num = np.zeros_like(dz)
    den = np.zeros_like(dz)
    for dn, wn in zip(_shifts(dz), _shifts(ws)):
        m = (wn > 0) & (np.abs(dn - dz) <= tol)
        num += np.where(m, wn * dn, 0.0)
        den += np.where(m, wn, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(ok & (den > 0), num / den, d)
    return out.astype(np.float32)


def _outliers(d, ok, tol_m):
    """Pixels that differ from every valid 3 x 3 neighbour by more than ``tol_m`` (isolated outliers)."""
    dz = np.where(ok, d, np.nan).astype(np.float32)
    nearest = np.full(d.shape, np.inf, np.float32)
    for i, s in enumerate(_shifts(dz)):
        if i != 4:
            diff = np.abs(s - dz)
            nearest = np.where(np.isfinite(diff), np.minimum(nearest, diff), nearest)
    return ok & np.isfinite(nearest) & (nearest > tol_m)
