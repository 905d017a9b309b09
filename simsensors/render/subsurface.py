"""Subsurface light transport of translucent diffuse materials (wood in the near infrared), in screen space.

Light that enters a volume-scattering material such as wood leaves it again around the point of entry,
spread over millimetres (the "tracheid effect" that lumber scanners use to read the fibre direction from
a laser spot). Mitsuba's ``diffuse`` BSDF returns all light at the point it arrived, so a projected dot
stays as sharp on wood as on paint. Rendering the volume itself (a medium of albedo 0.996 inside the
board) would take hundreds of scattering events per path, far beyond a study's budget.

The model here is the one real-time renderers use for skin (screen-space subsurface scattering, Jimenez,
Sundstedt and Gutierrez 2009, ACM TAP 6(4)): the reflected radiance of a surface is redistributed over the
surface by the material's diffusion profile, evaluated in the image with the pixel footprint of the
surface. The profile is the classical dipole of Jensen, Marschner, Levoy and Hanrahan (2001, "A practical
model for subsurface light transport", SIGGRAPH), from the reduced scattering and absorption coefficients
of the material (:class:`~simsensors.scene.materials.Appearance` fields ``subsurface_mu_s_prime_per_mm``,
``subsurface_mu_a_per_mm``; index ``int_ior``).

What it changes and what it does not:

* the total reflected power of a surface is kept (the kernel sums to 1; the albedo stays the material's),
  only its spatial distribution changes: a projected dot or a laser speckle grain on wood gets a halo of a
  few millimetres and loses contrast, while a flood-lit board looks the same;
* light never crosses from one object instance to another (normalised convolution within the instance);
* the kernel of a region is built from its median depth and surface normal, per depth band of 10 %
  (a board at 60 deg spans several bands); over a sphere cap the normal's variation is ignored;
* the isotropic dipole has no fibre direction (real wood spreads further along the grain);
* the reflected light has travelled :func:`dipole_mean_path_mm` inside (4.2 mm for the study's wood);
  this screen-space step does not delay anything, the ToF integrator adds the delay to its paths
  (:mod:`simsensors.render.tof`, ``set_shape_delays``: the wood reads 3.1 mm far; other coefficients:
  ``tools/wood_tof_delay.py``).
"""
from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["dipole_profile", "dipole_total_reflectance", "dipole_mean_path_mm", "radius_for_fraction",
           "screen_kernel", "apply_subsurface"]

DEPTH_BAND = 0.10        # relative depth width of the regions that share one kernel (model choice)
MAX_RADIUS_PX = 48       # kernel half size cap in pixels (memory/time; the cut energy is renormalised)
ENERGY_FRACTION = 0.99   # the kernel covers this share of the profile's reflected power


def _dipole_constants(mu_s_prime, mu_a, eta):
    # Jensen et al. 2001, eqs. (4)-(7) and the diffuse Fresnel fit of Groenhuis et al. 1983
    s_t = mu_s_prime + mu_a
    alpha = mu_s_prime / s_t
    s_tr = math.sqrt(3.0 * mu_a * s_t)
    f_dr = -1.440 / eta ** 2 + 0.710 / eta + 0.668 + 0.0636 * eta
    A = (1.0 + f_dr) / (1.0 - f_dr)
    z_r = 1.0 / s_t
    z_v = z_r * (1.0 + 4.0 * A / 3.0)
    return alpha, s_tr, z_r, z_v, A


def dipole_profile(r_mm, mu_s_prime_per_mm: float, mu_a_per_mm: float, eta: float = 1.5):
    """Diffuse reflectance R_d(r) (per mm^2, for unit incident power) at distance ``r_mm`` from the point
    of entry: the dipole of Jensen et al. (2001, eq. 5)."""
    if not (mu_s_prime_per_mm > 0 and mu_a_per_mm > 0 and eta > 0):
        raise ValueError(f"dipole needs mu_s' > 0, mu_a > 0 and eta > 0, got {mu_s_prime_per_mm}, "
                         f"{mu_a_per_mm}, {eta}")
    alpha, s_tr, z_r, z_v, _ = _dipole_constants(mu_s_prime_per_mm, mu_a_per_mm, eta)
    r2 = np.asarray(r_mm, np.float64) ** 2
    d_r = np.sqrt(r2 + z_r * z_r)
    d_v = np.sqrt(r2 + z_v * z_v)
    return alpha / (4 * np.pi) * (z_r * (s_tr * d_r + 1) * np.exp(-s_tr * d_r) / d_r ** 3
                                  + z_v * (s_tr * d_v + 1) * np.exp(-s_tr * d_v) / d_v ** 3)


def dipole_total_reflectance(mu_s_prime_per_mm: float, mu_a_per_mm: float, eta: float = 1.5) -> float:
    """Integral of :func:`dipole_profile` over the plane (Jensen et al. 2001, eq. 6)."""
    alpha, _, _, _, A = _dipole_constants(mu_s_prime_per_mm, mu_a_per_mm, eta)
    s = math.sqrt(3.0 * (1.0 - alpha))
    return alpha / 2.0 * (1.0 + math.exp(-4.0 / 3.0 * A * s)) * math.exp(-s)


def dipole_mean_path_mm(mu_s_prime_per_mm: float, mu_a_per_mm: float, eta: float = 1.5) -> float:
    """Mean path length (mm, inside the medium) of the light the dipole reflects, over the whole surface.

    The time-resolved dipole (Patterson, Chance and Wilson 1989, Appl. Opt. 28(12); the sources of
    :func:`dipole_profile`) integrated over the surface is ``R(l) ~ l^-3/2 exp(-mu_a l) sum_i z_i
    exp(-z_i^2 / (4 D l))`` in the path ``l = c t``, with ``D = 1 / (3 (mu_s' + mu_a))`` and the real and
    virtual source depths ``z_r``, ``z_v``; its mean is ``sum_i z_i w_i / sum_i w_i / (2 sqrt(mu_a D))``
    with ``w_i = exp(-sigma_tr z_i)`` (the two terms of :func:`dipole_total_reflectance`). A time-of-flight
    camera sees this extra path as ``eta`` times as long (light travels at c / eta inside), i.e. a range
    bias of ``eta * l / 2``; it grows as ``1 / sqrt(mu_a)`` for weak absorption (long, diffuse paths)."""
    if not (mu_s_prime_per_mm > 0 and mu_a_per_mm > 0 and eta > 0):
        raise ValueError(f"dipole needs mu_s' > 0, mu_a > 0 and eta > 0, got {mu_s_prime_per_mm}, "
                         f"{mu_a_per_mm}, {eta}")
    _, s_tr, z_r, z_v, _ = _dipole_constants(mu_s_prime_per_mm, mu_a_per_mm, eta)
    D = 1.0 / (3.0 * (mu_s_prime_per_mm + mu_a_per_mm))
    w_r, w_v = math.exp(-s_tr * z_r), math.exp(-s_tr * z_v)
    return (z_r * w_r + z_v * w_v) / (w_r + w_v) / (2.0 * math.sqrt(mu_a_per_mm * D))


@functools.lru_cache(maxsize=64)
def radius_for_fraction(mu_s_prime_per_mm: float, mu_a_per_mm: float, eta: float = 1.5,
                        fraction: float = ENERGY_FRACTION) -> float:
    """Radius (mm) within which ``fraction`` of the dipole's reflected power leaves the surface."""
    s_tr = _dipole_constants(mu_s_prime_per_mm, mu_a_per_mm, eta)[1]
    r = np.linspace(0.0, 40.0 / s_tr, 20001)
    f = 2 * np.pi * r * dipole_profile(r, mu_s_prime_per_mm, mu_a_per_mm, eta)
    c = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(r))])
    return float(np.interp(fraction * c[-1], c, r))


def screen_kernel(J1_mm, J2_mm, mu_s_prime_per_mm, mu_a_per_mm, eta=1.5, supersample: int = 3):
    """Normalised image-space kernel of the dipole on a surface whose local map from pixel offsets to
    surface offsets (mm per pixel, 3-vectors) is ``du J1 + dv J2``. Each cell is integrated on a
    ``supersample`` x ``supersample`` grid; the half size covers :data:`ENERGY_FRACTION` of the power,
    capped at :data:`MAX_RADIUS_PX`."""
    J1 = np.asarray(J1_mm, np.float64)
    J2 = np.asarray(J2_mm, np.float64)
    step = min(np.linalg.norm(J1), np.linalg.norm(J2))
    if not step > 0:
        raise ValueError("screen_kernel: the pixel footprint must be positive")
    r99 = radius_for_fraction(float(mu_s_prime_per_mm), float(mu_a_per_mm), float(eta))
    h = int(min(MAX_RADIUS_PX, max(1, math.ceil(r99 / step))))
    o = (np.arange(supersample) + 0.5) / supersample - 0.5
    g = np.arange(-h, h + 1, dtype=np.float64)
    du = (g[None, :, None, None] + o[None, None, None, :])
    dv = (g[:, None, None, None] + o[None, None, :, None])
    P = du[..., None] * J1 + dv[..., None] * J2
    r = np.linalg.norm(P, axis=-1)
    k = dipole_profile(r, mu_s_prime_per_mm, mu_a_per_mm, eta).mean(axis=(2, 3))
    return (k / k.sum()).astype(np.float32)


def _jacobian_mm(K, u, v, n_cam, point_cam_m):
    """Surface offset (mm) per pixel step in u and in v on the plane through ``point_cam_m`` with normal
    ``n_cam``, at pixel (u, v): P = t d, t = (n . P0) / (n . d), d = ((u - cx) / fx, (v - cy) / fy, 1)."""
    d = np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
    nd = float(n_cam @ d)
    t = float(n_cam @ point_cam_m) / nd
    out = []
    for e, f in ((np.array([1.0, 0.0, 0.0]), K.fx), (np.array([0.0, 1.0, 0.0]), K.fy)):
        dP = t * (e - (n_cam @ e) / nd * d) / f
        out.append(dP * 1000.0)
    return out


def apply_subsurface(radiance, K, depth_m, normals_cam, instance_id, material_id, coeffs: dict):
    """Redistribute ``radiance`` (H x W or H x W x C) over the surfaces of subsurface materials.

    ``coeffs`` maps a material id to ``(mu_s_prime_per_mm, mu_a_per_mm, eta)``; pixels of other materials
    are returned unchanged. ``depth_m``, ``normals_cam``, ``instance_id`` and ``material_id`` are the
    pixel-centre truth of the same view. Returns a new array."""
    import cv2  # deferred: OpenCV is heavy; only translucent materials need it

    L = np.asarray(radiance, np.float32)
    out = L.copy()
    if not coeffs:
        return out
    H, W = depth_m.shape
    mat = np.asarray(material_id)
    inst = np.asarray(instance_id)
    z = np.asarray(depth_m, np.float32)
    n = np.asarray(normals_cam, np.float32)
    chans = L[..., None] if L.ndim == 2 else L
    res = out[..., None] if out.ndim == 2 else out
    for mid, (mus, mua, eta) in coeffs.items():
        sel = (mat == mid) & np.isfinite(z) & (z > 0)
        if not sel.any():
            continue
        for iid in np.unique(inst[sel]):
            M = sel & (inst == iid)
            if M.sum() < 4:
                continue
            Mf = M.astype(np.float32)
            band = np.floor(np.log(z[M]) / math.log(1.0 + DEPTH_BAND)).astype(np.int64)
            bands = np.full((H, W), np.iinfo(np.int64).min, np.int64)
            bands[M] = band
            for b in np.unique(band):
                B = bands == b
                ys, xs = np.nonzero(B)
                um, vm = float(np.median(xs)), float(np.median(ys))
                zm = float(np.median(z[ys, xs]))
                nm = np.median(n[ys, xs], axis=0).astype(np.float64)
                if not np.all(np.isfinite(nm)) or np.linalg.norm(nm) < 1e-6:
                    nm = np.array([0.0, 0.0, -1.0])
                nm /= np.linalg.norm(nm)
                P0 = zm * np.array([(um - K.cx) / K.fx, (vm - K.cy) / K.fy, 1.0])
                if abs(nm @ (P0 / np.linalg.norm(P0))) < 0.05:      # grazing: footprint undefined
                    continue
                J1, J2 = _jacobian_mm(K, um, vm, nm, P0)
                k = screen_kernel(J1, J2, mus, mua, eta)
                h = k.shape[0] // 2
                y0, y1 = max(0, ys.min() - h), min(H, ys.max() + h + 1)
                x0, x1 = max(0, xs.min() - h), min(W, xs.max() + h + 1)
                Mc = Mf[y0:y1, x0:x1]
                den = cv2.filter2D(Mc, -1, k, borderType=cv2.BORDER_CONSTANT)
                Bc = B[y0:y1, x0:x1]
                for c in range(chans.shape[-1]):
                    num = cv2.filter2D(chans[y0:y1, x0:x1, c] * Mc, -1, k, borderType=cv2.BORDER_CONSTANT)
                    with np.errstate(invalid="ignore", divide="ignore"):
                        val = num / den
                    rc = res[y0:y1, x0:x1, c]
                    rc[Bc] = val[Bc]
    return out
