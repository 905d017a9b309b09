"""Procedural textures (deterministic numpy arrays) referenced by name from materials.

Each generator takes ``(size_px, rng)`` and returns a ``(size_px, size_px)`` float32 modulation with
mean about 0 and unit-ish amplitude; the renderer maps it to ``reflectance * (1 + contrast * t)``.
Add a texture with :func:`register_texture`. A texture whose features are finer than the renderer's default
resolution allows registers a ``native_px``; :func:`texture_image` then returns at least that many texels per
side. Images are cached per ``(name, size, seed)`` and returned read-only.
"""
from __future__ import annotations

import functools
from typing import Callable

import numpy as np

from .._optional import scipy_fft as sfft, scipy_ndimage as ndimage

__all__ = ["register_texture", "texture_image", "prefiltered_texture_image", "quantise_sigma", "list_textures",
           "native_size_px"]

_TEXTURES: dict[str, Callable] = {}
_NATIVE_PX: dict[str, int] = {}


def register_texture(name: str, native_px: int | None = None):
    """Register ``fn(size_px, rng) -> (size_px, size_px)`` under ``name``; ``native_px`` is the least
    resolution the texture is generated at (its features need that many texels per tile)."""
    def deco(fn):
        _TEXTURES[name] = fn
        if native_px:
            _NATIVE_PX[name] = int(native_px)
        return fn
    return deco


def native_size_px(name: str, size_px: int = 512) -> int:
    """Texels per side that :func:`texture_image` gives for ``name`` when ``size_px`` is asked for."""
    return max(int(size_px), _NATIVE_PX.get(name, 0))


def list_textures() -> list[str]:
    return sorted(_TEXTURES)


def texture_image(name: str, size_px: int = 512, seed: int = 0) -> np.ndarray:
    """Modulation image ``(size_px, size_px)`` float32 of the named texture (fixed seed per name)."""
    if name not in _TEXTURES:
        raise KeyError(f"unknown texture {name!r}; known: {', '.join(list_textures())}")
    return _cached_texture(name, native_size_px(name, size_px), int(seed))


@functools.lru_cache(maxsize=32)
def _cached_texture(name: str, size_px: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng([seed, sum(map(ord, name))])
    t = np.asarray(_TEXTURES[name](size_px, rng), dtype=np.float32)
    t.flags.writeable = False
    return t


def quantise_sigma(sigma_texels: float, steps_per_octave: int = 4) -> float:
    """``sigma_texels`` rounded to a geometric grid (``steps_per_octave`` steps per factor of two), so that
    captures from nearby poses share one prefiltered image (cache hits); 0 below 0.25 texels."""
    if not np.isfinite(sigma_texels) or sigma_texels < 0.25:
        return 0.0
    return float(2.0 ** (np.round(np.log2(sigma_texels) * steps_per_octave) / steps_per_octave))


def prefiltered_texture_image(name: str, size_px: int = 512, seed: int = 0, sigma_texels: float = 0.0) -> np.ndarray:
    """:func:`texture_image` low-passed by a periodic Gaussian of ``sigma_texels`` (quantised by
    :func:`quantise_sigma`; 0 returns the unfiltered image). Cached and read-only."""
    sigma = quantise_sigma(sigma_texels)
    if sigma == 0.0:
        return texture_image(name, size_px, seed)
    if name not in _TEXTURES:
        raise KeyError(f"unknown texture {name!r}; known: {', '.join(list_textures())}")
    return _cached_prefiltered(name, native_size_px(name, size_px), int(seed), sigma)


@functools.lru_cache(maxsize=16)
def _cached_prefiltered(name: str, size_px: int, seed: int, sigma: float) -> np.ndarray:
    t = np.asarray(_periodic_blur(_cached_texture(name, size_px, seed), sigma), dtype=np.float32)
    t.flags.writeable = False
    return t


def _normalise(a: np.ndarray) -> np.ndarray:
    a = a - a.mean()
    s = a.std()
    return a / s if s > 0 else a


def fractal_noise(size_px: int, rng, octaves: int = 6, persistence: float = 0.6, wrap: bool = True) -> np.ndarray:
    """Sum of Gaussian-filtered white noise at dyadic scales (tileable with ``wrap``)."""
    out = np.zeros((size_px, size_px))
    amp, total = 1.0, 0.0
    mode = "wrap" if wrap else "reflect"
    for o in range(octaves):
        sigma = size_px / (4.0 * 2 ** o)
        n = ndimage.gaussian_filter(rng.standard_normal((size_px, size_px)), sigma, mode=mode)
        out += amp * _normalise(n)
        total += amp
        amp *= persistence
    return _normalise(out / total)


@register_texture("noise")
def _noise(size_px, rng):
    return fractal_noise(size_px, rng)


# ---------------------------------------------------------------------------------------------------
# Study textures. All are tileable (periodic filtering in the Fourier domain), zero mean, unit std.
def _periodic_blur(a: np.ndarray, sigma_rows: float, sigma_cols: float | None = None) -> np.ndarray:
    """Gaussian blur with wrap-around borders, done in the Fourier domain (fast at any sigma)."""
    sigma_cols = sigma_rows if sigma_cols is None else sigma_cols
    fr = np.fft.fftfreq(a.shape[0]).astype(np.float32)[:, None]
    fc = np.fft.rfftfreq(a.shape[1]).astype(np.float32)[None, :]
    g = np.exp(-2.0 * np.pi ** 2 * ((sigma_rows * fr) ** 2 + (sigma_cols * fc) ** 2)).astype(np.float32)
    return sfft.irfft2(sfft.rfft2(a.astype(np.float32)) * g, s=a.shape)


def _fractal_fft(n: int, rng, octaves: int = 6, persistence: float = 0.6) -> np.ndarray:
    """Tileable fractal noise (spectral synthesis): one white-noise field shaped by the sum of the
    octave filters of :func:`fractal_noise`, each octave weighted to unit variance."""
    fr = np.fft.fftfreq(n).astype(np.float32)[:, None]
    fc = np.fft.rfftfreq(n).astype(np.float32)[None, :]
    f2 = fr ** 2 + fc ** 2
    h = np.zeros(f2.shape, np.float32)
    amp = 1.0
    for o in range(octaves):
        g = np.exp(-2.0 * np.pi ** 2 * (n / (4.0 * 2 ** o)) ** 2 * f2)
        h += amp * g / np.sqrt(np.mean(g ** 2))
        amp *= persistence
    w = rng.standard_normal((n, n), dtype=np.float32)
    return _normalise(sfft.irfft2(sfft.rfft2(w) * h, s=(n, n)))


def _stamp_disks(mask: np.ndarray, rows: np.ndarray, cols: np.ndarray, radius_px: float) -> None:
    """Set disks of ``radius_px`` around (rows, cols) in ``mask`` (wrap-around), in place."""
    r = int(np.ceil(radius_px))
    dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
    keep = dy ** 2 + dx ** 2 <= radius_px ** 2
    dy, dx = dy[keep], dx[keep]
    n0, n1 = mask.shape
    mask[(rows[:, None] + dy[None, :]) % n0, (cols[:, None] + dx[None, :]) % n1] = True


@register_texture("wood_grain")
def _wood_grain(size_px, rng):
    """Flat-sawn wood: low-frequency growth-ring bands with fine fibre streaks, running along the image
    rows' axis (axis 0), i.e. along the longer side of a board's front face (v runs along x there).

    About 40 wavy ring bands per tile (with the 0.8 m tile of the 'wood' material: 20 mm apart, as on
    flat-sawn or rotary-cut plywood faces; estimate). Smooth, elongated features: few corners, hence few key points.
    """
    n = size_px
    cols = np.broadcast_to(np.arange(n, dtype=np.float32)[None, :] / n, (n, n))
    # wavy ring phase: a slow warp, longer along the grain (axis 0) than across it
    warp = _normalise(_periodic_blur(rng.standard_normal((n, n), dtype=np.float32), n / 5.0, n / 12.0))
    n_rings = 40
    phase = 2.0 * np.pi * (n_rings * cols + 2.0 * warp)
    rings = (0.5 + 0.5 * np.sin(phase)) ** 2           # darker latewood bands
    # fibre streaks: long along the grain (axis 0), fine across it
    streaks = _periodic_blur(rng.standard_normal((n, n), dtype=np.float32), n / 24.0, 0.8)
    blotch = _periodic_blur(rng.standard_normal((n, n), dtype=np.float32), n / 8.0)
    t = 0.7 * _normalise(rings) + 0.25 * _normalise(streaks) + 0.3 * _normalise(blotch)
    return _normalise(t)


@register_texture("concrete", native_px=2048)
def _concrete(size_px, rng):
    """Exposed (fair-faced) concrete: cm-scale mottling, sand/aggregate speckle at 0.5-4 mm and dark air
    pores ("bug holes") of 0.5-3 mm radius; many distinct corners, hence many key points.

    Scales assume a 1 m tile (2048 texels: 0.49 mm per texel; estimate from photographs of formwork
    concrete: pores of 1-6 mm diameter at several hundred to a few thousand per m^2).
    """
    n = size_px
    mm = n / 1000.0  # texels per millimetre for a 1 m tile
    mottling = _fractal_fft(n, rng, octaves=5, persistence=0.55)
    sand = _normalise(_periodic_blur(rng.standard_normal((n, n), dtype=np.float32), 0.6 * mm))
    agg = _periodic_blur(rng.standard_normal((n, n), dtype=np.float32), 2.0 * mm)
    agg = _normalise(np.tanh(2.0 * _normalise(agg)))  # blotchy aggregate grains of a few mm
    pores = np.zeros((n, n), dtype=bool)
    # (radius mm, pores per m^2): fewer large pores, many small ones (estimate)
    for r_mm, per_m2 in ((3.0, 150), (2.0, 400), (1.2, 1500), (0.6, 5000)):
        k = int(per_m2 * (n / (1000.0 * mm)) ** 2)
        _stamp_disks(pores, rng.integers(0, n, k), rng.integers(0, n, k), max(r_mm * mm, 0.75))
    t = 0.55 * mottling + 0.45 * sand + 0.5 * agg
    t = _normalise(t)
    t[pores] = -3.0  # pores are dark (shadowed cavities)
    return _normalise(t)


@register_texture("laminate")
def _laminate(size_px, rng):
    """Faint mottled laminate / melamine table top (low contrast, fine)."""
    return _normalise(0.6 * _fractal_fft(size_px, rng, octaves=6, persistence=0.7)
                      + 0.4 * _normalise(_periodic_blur(rng.standard_normal((size_px, size_px)), 1.0)))


@register_texture("wood_rings")
def _wood_rings(size_px, rng):
    """:func:`_wood_grain` turned by 90 degrees: on a sphere's (azimuth, polar) uv map the growth rings
    become circles about the pole, as on a turned ball seen along its turning axis."""
    return np.ascontiguousarray(_wood_grain(size_px, rng).T)
