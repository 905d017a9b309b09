"""The imager of a stereo camera: radiance becomes digital numbers (exposure, shot and read noise, gain,
saturation, quantisation), with the lens blur before it and a laser projector's speckle on the irradiance.

Noise on the images becomes disparity noise in the matcher (:mod:`simsensors.sensors.stereo_core`): depth
noise grows about with z^2 because z = f b / d, so dz = z^2 / (f b) dd (Keselman et al. 2017, "Intel RealSense
Stereoscopic Depth Cameras", CVPR workshops). Each sensor sets an :class:`ImagerModel` with its sources.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .base import check_rules, in_range, non_negative, pixels, positive

__all__ = ["ImagerModel", "auto_exposure_us", "laser_speckle", "expose", "to_8bit"]


@dataclass(frozen=True)
class ImagerModel:
    """Radiometric and noise model of one imager (values are set by each sensor with their sources).

    responsivity_e : electrons per (radiance unit x microsecond of exposure) at the pixel
    full_well_e : electrons at saturation of the pixel
    read_noise_e : RMS read noise (electrons)
    adc_bits : ADC bit depth of the raw image
    unity_gain : gain setting that maps ``full_well_e`` onto the ADC full scale
    psf_sigma_px : Gaussian sigma of the lens blur applied to the radiance (px)
    """

    responsivity_e: float = positive()
    full_well_e: float = positive()
    read_noise_e: float = non_negative()
    adc_bits: int = in_range(1, 16)
    unity_gain: float = positive(1.0)
    psf_sigma_px: float = pixels(0.0)

    def __post_init__(self):
        check_rules(self)


def auto_exposure_us(radiance: np.ndarray, model: ImagerModel, gain: float, setpoint: float,
                     limits_us: tuple) -> float:
    """Exposure (us) that brings the mean raw signal to ``setpoint`` (fraction of ADC full scale),
    clipped to ``limits_us``. Mean-intensity auto exposure, as the D400 and DepthAI imagers run."""
    mean_rad = float(np.mean(radiance))
    full = 2 ** model.adc_bits - 1
    e_per_dn = model.full_well_e / full * (model.unity_gain / gain)
    if mean_rad <= 0:
        return float(limits_us[1])
    t = setpoint * full * e_per_dn / (mean_rad * model.responsivity_e)
    return float(np.clip(t, limits_us[0], limits_us[1]))


def laser_speckle(shape, grain_px: float, contrast: float, rng: np.random.Generator) -> np.ndarray:
    """Unit-mean multiplicative speckle of laser light on a rough surface, as one imager sees it.

    Coherent light scattered by a surface rough on the scale of the wavelength interferes at the image
    plane: the irradiance of a fully developed ("subjective") speckle pattern is exponentially distributed
    (contrast 1) with grains about the size of the imaging PSF, and two imagers a baseline apart (much
    larger than their apertures) see independent patterns. Drawn here as the squared modulus of a circular
    complex Gaussian field smoothed by a Gaussian amplitude kernel whose intensity autocovariance has a FWHM
    of ``grain_px``; ``contrast`` < 1 (pixel integration, several laser modes or wavelengths) mixes it with
    its mean: ``S = (1 - contrast) + contrast * E``, mean 1, standard deviation ``contrast``.

    Returns (H, W) float32 >= 0.
    """
    if not 0.0 <= contrast <= 1.0:
        raise ValueError(f"speckle contrast must be in [0, 1], got {contrast}")
    if grain_px <= 0:
        raise ValueError(f"speckle grain must be > 0 px, got {grain_px}")
    h, w = shape
    if contrast == 0.0:
        return np.ones((h, w), np.float32)
    # intensity autocovariance |Gamma_A|^2 of an amplitude kernel of sigma s is a Gaussian of sigma s
    s = grain_px / (2.0 * math.sqrt(2.0 * math.log(2.0)))
    k = max(1, int(math.ceil(3.0 * s)))
    g = cv2.getGaussianKernel(2 * k + 1, s, cv2.CV_32F)
    var = float(np.sum(g.astype(np.float64) ** 2)) ** 2       # variance of each smoothed unit-variance part
    re = cv2.sepFilter2D(rng.standard_normal((h, w), dtype=np.float32), -1, g, g, borderType=cv2.BORDER_REFLECT)
    im = cv2.sepFilter2D(rng.standard_normal((h, w), dtype=np.float32), -1, g, g, borderType=cv2.BORDER_REFLECT)
    e = (re * re + im * im) * np.float32(1.0 / (2.0 * var))
    return (np.float32(1.0 - contrast) + np.float32(contrast) * e).astype(np.float32)


def expose(radiance: np.ndarray, model: ImagerModel, exposure_us: float, gain: float,
           rng: np.random.Generator, modulation: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Raw image of an imager.

    Parameters
    ----------
    radiance : (H, W) float32, rendered radiance in the imager's band
    exposure_us, gain : exposure time and analogue gain (``gain == model.unity_gain`` maps the full well
        onto the ADC range)
    modulation : (H, W) float32, optional, multiplies the irradiance after the lens blur (laser speckle,
        :func:`laser_speckle`, which forms at the image plane with the PSF's grain size)

    Returns
    -------
    dn : (H, W) float32 digital numbers in [0, 2**adc_bits - 1], integer-valued (quantised)
    saturated : (H, W) bool, clipped at full scale
    """
    rad = np.asarray(radiance, dtype=np.float32)
    if model.psf_sigma_px > 0:
        rad = cv2.GaussianBlur(rad, (0, 0), model.psf_sigma_px, borderType=cv2.BORDER_REPLICATE)
    e = np.clip(rad, 0, None) * np.float32(model.responsivity_e * exposure_us)
    if modulation is not None:
        e = e * np.asarray(modulation, np.float32)
    e = np.minimum(e, np.float32(4 * model.full_well_e))
    # shot noise: Poisson, drawn as its normal limit (>= ~10 e- everywhere that matters; exact mean/var)
    noisy = e + np.sqrt(e) * rng.standard_normal(e.shape, dtype=np.float32)
    noisy += np.float32(model.read_noise_e) * rng.standard_normal(e.shape, dtype=np.float32)
    full = 2 ** model.adc_bits - 1
    dn_per_e = full / model.full_well_e * (gain / model.unity_gain)
    dn = np.rint(noisy * np.float32(dn_per_e))
    saturated = dn >= full
    return np.clip(dn, 0, full).astype(np.float32), saturated


def to_8bit(dn: np.ndarray, adc_bits: int) -> np.ndarray:
    """Drop the low bits of a raw image to the 8 bits the matcher works on."""
    shift = max(adc_bits - 8, 0)
    return np.clip(np.asarray(dn) / (1 << shift), 0, 255).astype(np.uint8)

