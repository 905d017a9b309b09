"""Subsurface transport (render.subsurface): the dipole against its closed form, the screen-space kernel, power
conservation and confinement to the instance, and its effect on the D415 (dots lose contrast on wood)."""
import numpy as np
import pytest

import simsensors as ss
from conftest import flat_board
from simsensors.render.subsurface import (apply_subsurface, dipole_profile, dipole_total_reflectance,
                                          radius_for_fraction, screen_kernel)
from simsensors.scene.camera import Intrinsics
from simsensors.scene.materials import Appearance, Material, get_material, register_material
from simsensors.scene.study_materials import WOOD_NIR_MU_A, WOOD_NIR_MU_S_PRIME

MUS, MUA, ETA = WOOD_NIR_MU_S_PRIME, WOOD_NIR_MU_A, 1.49
# A more translucent wood than the study's (mu_s' 2 /mm, the study's earlier value, with its albedo-consistent
# mu_a), so its spread is a few pixels in the tests below (a 640 x 360 D415 at 0.6 m has 1.2 mm pixels).
TRANSLUCENT_MUS, TRANSLUCENT_MUA = 2.0, 0.0181


@pytest.mark.parametrize("mus,mua", [(2.0, 0.007), (1.0, 0.005), (4.0, 0.01)])
def test_dipole_integrates_to_its_closed_form(mus, mua):
    r = np.linspace(0.0, 300.0, 600001)
    f = 2 * np.pi * r * dipole_profile(r, mus, mua, ETA)
    numeric = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(r)))
    assert numeric == pytest.approx(dipole_total_reflectance(mus, mua, ETA), rel=2e-3)
    # more absorption: less light comes back, and closer to the point of entry
    assert dipole_total_reflectance(mus, 2 * mua, ETA) < dipole_total_reflectance(mus, mua, ETA)
    assert radius_for_fraction(mus, 2 * mua, ETA, 0.9) < radius_for_fraction(mus, mua, ETA, 0.9)


def test_dipole_rejects_bad_coefficients():
    with pytest.raises(ValueError, match="mu_s'"):
        dipole_profile(1.0, 0.0, 0.01)
    with pytest.raises(ValueError, match="both"):
        Appearance("diffuse", (0.5, 0.5, 0.5), subsurface_mu_s_prime_per_mm=1.0)
    with pytest.raises(ValueError, match="diffuse"):
        Appearance("roughplastic", (0.5, 0.5, 0.5), subsurface_mu_s_prime_per_mm=1.0, subsurface_mu_a_per_mm=0.01)


def test_kernel_normalised_symmetric_and_scaled_by_the_footprint():
    fine = screen_kernel([0.5, 0, 0], [0, 0.5, 0], MUS, MUA, ETA)
    coarse = screen_kernel([2.0, 0, 0], [0, 2.0, 0], MUS, MUA, ETA)
    for k in (fine, coarse):
        assert k.sum() == pytest.approx(1.0, abs=1e-5)
        np.testing.assert_allclose(k, k[::-1, ::-1], atol=1e-7)
    def c(k):
        return k[k.shape[0] // 2, k.shape[1] // 2]

    assert c(fine) < c(coarse)                      # the same millimetres cover more pixels when nearer
    # a surface tilted about the image's y axis: one pixel step in u covers twice the surface -> narrower in u
    tilt = screen_kernel([2.0, 0, 0], [0, 1.0, 0], MUS, MUA, ETA)
    h = tilt.shape[0] // 2
    assert tilt[h, h + 2] < tilt[h + 2, h]


def _two_instances(L, mat_ss=1, mat_other=2):
    H, W = L.shape
    inst = np.ones((H, W), np.int32)
    inst[:, W // 2:] = 2
    mat = np.where(inst == 1, mat_ss, mat_other).astype(np.int32)
    K = Intrinsics.from_fov(W, H, 60.0)
    z = np.full((H, W), 0.25, np.float32)
    n = np.zeros((H, W, 3), np.float32)
    n[..., 2] = -1.0
    return K, z, n, inst, mat


def test_power_kept_inside_the_instance_and_nothing_leaks():
    H, W = 240, 480
    L = np.zeros((H, W), np.float32)
    L[120, 120] = 1.0                                # a dot on the translucent half
    L[120, 360] = 1.0                                # a dot on the other material
    K, z, n, inst, mat = _two_instances(L)
    # the more translucent test wood (r50 1.1 mm, almost 2 px here; the study's wood has 0.39 mm)
    mus, mua = TRANSLUCENT_MUS, TRANSLUCENT_MUA
    out = apply_subsurface(L, K, z, n, inst, mat, {1: (mus, mua, ETA)})
    assert out[inst == 1].sum() == pytest.approx(1.0, rel=1e-4)
    np.testing.assert_array_equal(out[inst == 2], L[inst == 2])
    # the dipole's 50 % and 90 % radii hold those shares (pixel footprint 0.25 m / f = 0.6 mm)
    vv, uu = np.mgrid[0:H, 0:W]
    for frac in (0.5, 0.9):
        r_px = radius_for_fraction(mus, mua, ETA, frac) / (250.0 / K.fx)
        inside = np.hypot(uu - 120, vv - 120) <= r_px
        assert out[inside].sum() == pytest.approx(frac, abs=0.07), (frac, r_px)
    # a uniform surface stays uniform, up to its edge (normalised convolution)
    U = np.ones((H, W), np.float32)
    np.testing.assert_allclose(apply_subsurface(U, K, z, n, inst, mat, {1: (mus, mua, ETA)}), U, rtol=1e-5)
    # RGB radiance: each channel on its own, the same as the single-channel result
    rgb = np.stack([L, 2 * L, U], axis=-1)
    out3 = apply_subsurface(rgb, K, z, n, inst, mat, {1: (mus, mua, ETA)})
    np.testing.assert_allclose(out3[..., 0], out, rtol=1e-6)
    np.testing.assert_allclose(out3[..., 1], 2 * out, rtol=1e-6)
    np.testing.assert_allclose(out3[..., 2], U, rtol=1e-5)


@pytest.fixture(scope="module")
def wood_pair():
    names = ("test_wood_translucent", "test_wood_opaque", "test_wood_study")
    coeffs = ((TRANSLUCENT_MUS, TRANSLUCENT_MUA), None, (MUS, MUA))
    for name, c in zip(names, coeffs):
        try:
            get_material(name)
        except KeyError:
            kw = dict(subsurface_mu_s_prime_per_mm=c[0], subsurface_mu_a_per_mm=c[1]) if c else {}
            app = Appearance("diffuse", (0.6, 0.6, 0.6), **kw)
            register_material(Material(name, visible=Appearance("diffuse", (0.5, 0.5, 0.5)), nir=app,
                                       source="test material"))
    return names


_plane = flat_board


def test_d415_dots_lose_contrast_and_depth_gets_noisier_on_translucent_wood(wood_pair):
    """Same albedo, same light: only the subsurface spread differs. The dots' contrast falls and the
    matcher's depth noise on the plane rises (finding 4a, thesis section 5.2.2: D415 far better on concrete
    than wood)."""
    out = {}
    for name in wood_pair:
        f = ss.make_sensor("d415", width=640, height=360, num_disparities=64).capture(_plane(0.6, name), seed=0)
        m = f.truth.instance_id == 1
        H, W = m.shape
        c = np.zeros_like(m)
        c[H // 4:3 * H // 4, W // 4:3 * W // 4] = True
        ir = f.images["ir_left"][m & c].astype(np.float64)
        e = (f.depth_m - f.truth.depth_m)[m & c]
        out[name] = (ir.std() / ir.mean(), float(np.nanstd(e)), float(ir.mean()))
    (c_t, s_t, m_t), (c_o, s_o, m_o), (c_s, s_s, m_s) = (out[n] for n in wood_pair)
    assert c_t < 0.8 * c_o, out
    assert s_t > 1.2 * s_o, out
    assert m_t == pytest.approx(m_o, rel=0.05)      # the total reflected power is unchanged
    # the study's wood (r50 0.39 mm, a third of a pixel here) still blurs the dots (seen: contrast 1.34 -> 1.06)
    assert c_t < c_s < 0.9 * c_o, out
    assert m_s == pytest.approx(m_o, rel=0.05)


@pytest.mark.parametrize("mus,mua,eta", [(2.0, 0.007, 1.49), (1.0, 0.05, 1.3), (4.0, 0.002, 1.5)])
def test_mean_path_matches_the_integrated_time_resolved_dipole(mus, mua, eta):
    """dipole_mean_path_mm against a quadrature of the surface-integrated time-resolved dipole
    (l^-3/2 exp(-mu_a l) sum z_i exp(-z_i^2 / 4 D l), l = c t), on a log grid of path lengths."""
    from simsensors.render.subsurface import _dipole_constants, dipole_mean_path_mm
    _, _, z_r, z_v, _ = _dipole_constants(mus, mua, eta)
    D = 1.0 / (3.0 * (mus + mua))
    lg = np.linspace(np.log(1e-5), np.log(50.0 / mua), 200001)
    l = np.exp(lg)
    R = l ** -1.5 * np.exp(-mua * l) * sum(z * np.exp(-z * z / (4 * D * l)) for z in (z_r, z_v))
    w = R * l                                             # d l = l d(log l)
    mean = np.trapezoid(w * l, lg) / np.trapezoid(w, lg)
    assert dipole_mean_path_mm(mus, mua, eta) == pytest.approx(mean, rel=2e-3)
    # weaker absorption, longer paths
    assert dipole_mean_path_mm(mus, mua / 2, eta) > dipole_mean_path_mm(mus, mua, eta)
    with pytest.raises(ValueError, match="mu_a"):
        dipole_mean_path_mm(mus, 0.0, eta)


def test_study_wood_profile_reflects_the_woods_albedo():
    """The study's wood: its dipole (mu_s', mu_a, index) reflects in total what its 850 nm albedo says, so
    the spread of the light and its power describe one material (mu_a is set by that inversion)."""
    from simsensors.render.subsurface import dipole_total_reflectance
    from simsensors.scene.materials import get_material
    for name in ("wood", "wood_turned"):
        app = get_material(name).appearance("nir")
        rd = dipole_total_reflectance(app.subsurface_mu_s_prime_per_mm, app.subsurface_mu_a_per_mm, app.int_ior)
        assert rd == pytest.approx(np.mean(app.reflectance), abs=0.005)
