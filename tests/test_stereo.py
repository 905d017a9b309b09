"""Shared stereo core: disparity <-> depth, min-Z, the matcher on synthetic pairs, post-processing filters."""
import numpy as np
import pytest
from oracles import postprocess_numpy

from simsensors.frame import Invalid
from simsensors.sensors import postprocess as pp
from simsensors.sensors.stereo import (ImagerModel, MatcherParams, assign_reasons, census_transform,
                                       depth_to_disparity, disparity_to_depth, dot_pattern, expose,
                                       laser_speckle, match, min_depth_m)


def _pair(disp_px, H=120, W=200, seed=0):
    """Random texture and its copy shifted by a constant disparity (right image at +x baseline)."""
    import cv2
    rng = np.random.default_rng(seed)
    Wb = W + 64
    base = cv2.GaussianBlur(rng.random((H, Wb)).astype(np.float32) * 255, (0, 0), 1.2)
    x = np.arange(W, dtype=np.float32)
    mapy = np.repeat(np.arange(H, dtype=np.float32)[:, None], W, 1)
    left = cv2.remap(base, np.repeat((x + 32)[None], H, 0), mapy, cv2.INTER_LINEAR)
    right = cv2.remap(base, np.repeat((x + 32 + disp_px)[None], H, 0), mapy, cv2.INTER_LINEAR)
    return np.clip(left, 0, 255).astype(np.uint8), np.clip(right, 0, 255).astype(np.uint8)


def test_disparity_depth_round_trip():
    z = np.array([[0.5, 1.0], [2.0, np.nan]], np.float32)
    d = depth_to_disparity(z, 1000.0, 0.05)
    assert np.allclose(d[0], [100.0, 50.0])
    back = disparity_to_depth(d, 1000.0, 0.05)
    assert np.allclose(back[np.isfinite(z)], z[np.isfinite(z)], rtol=1e-6)
    assert np.isnan(back[1, 1])
    assert np.isnan(disparity_to_depth(np.array([0.0, -1.0]), 1000.0, 0.05)).all()


def test_min_depth_geometry():
    # D415: fx from 65 deg over 1280 px, b = 55 mm, 128 disparities (0..127) -> min-Z ~0.44 m (datasheet ~0.45 m)
    fx = 1280 / (2 * np.tan(np.radians(32.5)))
    assert min_depth_m(fx, 0.055, 127) == pytest.approx(1004.6 * 0.055 / 127, abs=1e-3)
    # OAK-D-Lite: 73 deg over 640 px, b = 75 mm, 96 levels -> ~0.34 m
    fx = 640 / (2 * np.tan(np.radians(36.5)))
    assert min_depth_m(fx, 0.075, 95) == pytest.approx(0.3414, abs=2e-3)


@pytest.mark.parametrize("cost", ["sad", "census"])
def test_matcher_recovers_constant_disparity_and_left_band(cost):
    d_true = 20.25
    left, right = _pair(d_true)
    # census: the fraction from the block-SSD refit. The parabola on its SGM-aggregated cost locks to
    # integers once the penalties scale with the block area (20.06 here for 20.25; docs/traps.md, sub-pixel
    # parabola)
    p = MatcherParams(cost=cost, num_disparities=48, block_size=7, uniqueness_ratio=5, lr_check=True,
                      lr_max_diff_px=1.0, subpixel_bits=4, subpixel_ssd_step=0.5 if cost == "census" else 0.0)
    res = match(left, right, p)
    inner = res.disparity_px[10:-10, 40:-10]
    ok = np.isfinite(inner)
    assert ok.mean() > 0.95
    assert np.median(inner[ok]) == pytest.approx(d_true, abs=0.15)
    # the band u < d has no correct match: rejected by the matcher's own tests, attributed NO_OVERLAP
    band = res.disparity_px[10:-10, :18]
    assert np.isfinite(band).mean() < 0.2
    reasons = assign_reasons(res.invalid_reason, res.disparity_px, res.raw_disparity_px)
    assert ((reasons[10:-10, :18] & int(Invalid.NO_OVERLAP)) > 0).mean() > 0.7
    # sub-pixel output is quantised to the fractional bits
    q = inner[ok] * 16
    assert np.allclose(q, np.round(q))


def test_census_cost_ignores_a_brightness_change_between_the_views_sad_does_not():
    """A glossy surface shows the two imagers different brightness. Census bits only compare a pixel with its
    neighbours, so a strictly increasing brightness map of the right image (here 1.5 x + 20 DN, no
    clipping) leaves the census matcher's disparities unchanged, pixel for pixel; the SGBM cost (absolute
    differences of x-gradients) changes on a share of the pixels (the D415's default is census)."""
    left, right = _pair(12.0, seed=3)
    right = (right.astype(np.float32) * 0.5 + 40).astype(np.uint8)     # a dimmer, offset right view ...
    brighter = np.round(right.astype(np.float32) * 1.5 + 20).astype(np.uint8)   # ... and a brighter copy
    assert brighter.max() < 255 and len(np.unique(brighter)) == len(np.unique(right))   # order kept, no ties
    for cost, same in (("census", True), ("sad", False)):
        p = MatcherParams(cost=cost, num_disparities=32, block_size=7, uniqueness_ratio=5, lr_check=True,
                          lr_max_diff_px=1.0)
        a = match(left, right, p).raw_disparity_px
        b = match(left, brighter, p).raw_disparity_px
        inner = (slice(10, -10), slice(40, -10))
        if same:
            assert np.array_equal(a, b, equal_nan=True)
        else:
            assert np.mean(~np.isclose(a[inner], b[inner], atol=0.05, equal_nan=True)) > 0.05


def test_textureless_pair_is_rejected():
    rng = np.random.default_rng(1)
    left = np.clip(100 + rng.normal(0, 1.0, (100, 160)), 0, 255).astype(np.uint8)
    right = np.clip(100 + rng.normal(0, 1.0, (100, 160)), 0, 255).astype(np.uint8)
    p = MatcherParams(num_disparities=32, block_size=7, uniqueness_ratio=10, texture_threshold=2.0)
    res = match(left, right, p)
    assert np.isfinite(res.disparity_px).mean() < 0.05
    assert ((res.invalid_reason & int(Invalid.LOW_TEXTURE)) > 0).mean() > 0.9


def test_census_transform_bits():
    img = np.zeros((5, 5), np.uint8)
    img[2, 2] = 10
    c = census_transform(img, (3, 3))
    assert int(c[2, 2]) == 0xFF            # all 8 neighbours darker than the centre
    assert int(c[0, 0]) == 0


def test_expose_noise_statistics():
    model = ImagerModel(responsivity_e=1.0, full_well_e=10000.0, read_noise_e=0.0, adc_bits=16)
    rng = np.random.default_rng(0)
    rad = np.full((200, 200), 1000.0, np.float32)        # x 1 e-/us x 1 us = 1000 e-
    dn, sat = expose(rad, model, 1.0, 1.0, rng)
    e = dn * model.full_well_e / (2 ** 16 - 1)
    assert e.mean() == pytest.approx(1000, rel=0.01)
    assert e.var() == pytest.approx(1000, rel=0.1)       # shot noise: variance = mean
    assert not sat.any()
    dn2, sat2 = expose(rad * 100, model, 1.0, 1.0, rng)
    assert sat2.all()


def _autocov_fwhm(img):
    """FWHM (px) of the normalised autocovariance of ``img`` along x (FFT, periodic)."""
    a = img - img.mean()
    F = np.fft.rfft2(a)
    ac = np.fft.irfft2(F * np.conj(F), s=a.shape)
    row = ac[0] / ac[0, 0]
    k = int(np.argmax(row < 0.5))
    x0, x1 = k - 1, k                                   # interpolate the half crossing
    return 2.0 * (x0 + (row[x0] - 0.5) / (row[x0] - row[x1]))


def test_laser_speckle_statistics():
    """Fully developed speckle: exponential irradiance (mean 1, std 1) with the asked grain; a lower contrast
    is its mix with the mean (std = contrast); the two imagers' draws are independent."""
    rng = np.random.default_rng(0)
    full = laser_speckle((512, 512), 3.0, 1.0, rng).astype(np.float64)
    assert full.min() >= 0
    assert full.mean() == pytest.approx(1.0, abs=0.03)
    assert full.std() == pytest.approx(1.0, abs=0.05)
    assert np.mean(full > 2.0) == pytest.approx(np.exp(-2.0), abs=0.01)     # exponential tail
    assert _autocov_fwhm(full) == pytest.approx(3.0, rel=0.1)
    part = laser_speckle((512, 512), 1.25, 0.14, rng).astype(np.float64)
    assert part.mean() == pytest.approx(1.0, abs=0.01)
    assert part.std() == pytest.approx(0.14, rel=0.05)
    other = laser_speckle((512, 512), 1.25, 0.14, rng).astype(np.float64)
    assert abs(np.corrcoef(part.ravel(), other.ravel())[0, 1]) < 0.01
    assert np.array_equal(laser_speckle((8, 8), 2.0, 0.0, rng), np.ones((8, 8), np.float32))
    with pytest.raises(ValueError, match="contrast"):
        laser_speckle((8, 8), 2.0, 1.5, rng)
    with pytest.raises(ValueError, match="grain"):
        laser_speckle((8, 8), 0.0, 0.5, rng)


def test_expose_modulation_multiplies_the_signal():
    model = ImagerModel(responsivity_e=1.0, full_well_e=1e6, read_noise_e=0.0, adc_bits=16)
    rad = np.full((100, 100), 1000.0, np.float32)
    mod = np.where(np.arange(100)[None, :] < 50, 0.5, 1.5).astype(np.float32).repeat(100, 0)
    dn, _ = expose(rad, model, 1.0, 1.0, np.random.default_rng(0), mod)
    e = dn * model.full_well_e / (2 ** 16 - 1)
    assert e[:, :50].mean() == pytest.approx(500, rel=0.02)
    assert e[:, 50:].mean() == pytest.approx(1500, rel=0.02)


def test_dot_pattern_density():
    rng = np.random.default_rng(0)
    pat = dot_pattern(300, 200, 4.0, rng)
    assert pat.shape == (200, 300)
    assert abs(pat.sum() / (300 * 200 / 16) - 1) < 0.05
    # Gaussian spots (the D415's spacing: pitch 12, sigma 1.7 bitmap px): same layout (same draws), peak about
    # 1, one unit-peak spot of integral 2 pi sigma^2 per dot (measured 0.6 % less: rare overlaps clip)
    sparse = dot_pattern(300, 200, 12.0, np.random.default_rng(0))
    spots = dot_pattern(300, 200, 12.0, np.random.default_rng(0), dot_sigma_px=1.7)
    assert spots.max() == pytest.approx(1.0, abs=0.15) and spots.min() >= 0
    assert spots.sum() / (2 * np.pi * 1.7 ** 2) == pytest.approx(sparse.sum(), rel=0.03)


def test_spatial_filter_smooths_but_keeps_edges():
    rng = np.random.default_rng(0)
    img = np.full((40, 80), 100.0, np.float32)
    img[:, 40:] = 300.0
    noisy = img + rng.normal(0, 2.0, img.shape).astype(np.float32)
    out = pp.spatial_filter(noisy, alpha=0.5, delta=20.0, iterations=2)
    assert out[:, 5:35].std() < 0.6 * noisy[:, 5:35].std()
    assert np.abs(out[:, 38] - 100).max() < 10 and np.abs(out[:, 42] - 300).max() < 10


def test_temporal_filter_persistence():
    tf = pp.TemporalFilter(alpha=0.4, delta=20.0, persistence=3)       # valid in 2 of the last 4
    a = np.array([[10.0, 10.0]], np.float32)
    tf.apply(a)
    tf.apply(a)
    out = tf.apply(np.array([[np.nan, 15.0]], np.float32))
    assert out[0, 0] == pytest.approx(10.0)                  # kept: valid 2 of the last 4
    assert out[0, 1] == pytest.approx(0.4 * 15 + 0.6 * 10)   # smoothed
    tf2 = pp.TemporalFilter(persistence=0)
    tf2.apply(a)
    assert np.isnan(tf2.apply(np.array([[np.nan, 1.0]], np.float32))[0, 0])


def test_hole_filling_farthest():
    # librealsense hole-filling-filter.h: rows 1..H-2 and columns 1..W-1 take the farthest (mode 1) or
    # nearest (mode 2) of above, above-left, left, below-left and below; no right neighbour
    d = np.array([[5.0, 1.0, 1.0, 1.0],
                  [1.0, np.nan, np.nan, 9.0],
                  [1.0, 2.0, 1.0, 1.0]], np.float32)
    out = pp.hole_filling(d, mode=1)
    assert out[1, 1] == pytest.approx(5.0)        # above-left (5) wins over the below pixels (2, 1)
    assert out[1, 2] == pytest.approx(5.0)        # carried from the filled left neighbour; 9 is to the right
    out = pp.hole_filling(d, mode=2)
    assert out[1, 1] == pytest.approx(1.0) and out[1, 2] == pytest.approx(1.0)
    out = pp.hole_filling(d, mode=0)
    assert out[1, 1] == pytest.approx(1.0) and out[1, 2] == pytest.approx(1.0)
    edge = np.array([[1.0, np.nan, 2.0], [1.0, 1.0, 1.0]], np.float32)
    assert np.isnan(pp.hole_filling(edge, mode=1)[0, 1])      # the first row is not filled


@pytest.mark.parametrize("shape", [(20, 30), (6, 1280)])
def test_hole_filling_matches_sequential_reference(shape):
    # the compiled pass equals a literal transcription of librealsense's raster loops (0 = empty), also on a
    # full D415 row width (the earlier vectorised version rounded there)
    rng = np.random.default_rng(5)
    d = (0.4 + 3 * rng.random(shape)).astype(np.float32)
    d[rng.random(d.shape) < 0.35] = np.nan
    H, W = shape
    ref = np.nan_to_num(d, nan=0.0).copy()
    raw = ref.copy()
    for j in range(1, H - 1):
        for i in range(1, W):
            if raw[j, i] == 0:
                ref[j, i] = max(ref[j - 1, i], ref[j - 1, i - 1], ref[j, i - 1], raw[j + 1, i - 1], raw[j + 1, i])
    assert np.array_equal(np.nan_to_num(pp.hole_filling(d, mode=1), nan=0.0), ref)
    ref = raw.copy()
    for j in range(1, H - 1):
        for i in range(1, W):
            if raw[j, i] == 0:
                t = ref[j - 1, i]                    # librealsense: starts from above; an empty one wins
                for q in (ref[j - 1, i - 1], ref[j, i - 1], raw[j + 1, i - 1], raw[j + 1, i]):
                    if q < t and q != 0:
                        t = q
                ref[j, i] = t
    assert np.array_equal(np.nan_to_num(pp.hole_filling(d, mode=2), nan=0.0), ref)


@pytest.mark.parametrize("reverse", [False, True])
@pytest.mark.parametrize("fill", [0, 3])
@pytest.mark.parametrize("alpha,delta", [(0.5, 20.0), (0.3, np.float64(0.7))])
def test_spatial_pass_kernel_is_the_numpy_recursion_bit_for_bit(reverse, fill, alpha, delta):
    rng = np.random.default_rng(11)
    img = (rng.random((40, 64)) * 60).astype(np.float32)
    img[20:] += 200                                  # a step along the scan (axis 0): the chain restarts there
    img[rng.random(img.shape) < 0.15] = np.nan
    img[5, :8] = img[4, :8] + np.float32(0.7)        # steps of exactly float32(delta) where delta = 0.7
    a, b = img.copy(), img.copy()
    pp._recursive_pass(a, alpha, delta, reverse, fill)
    postprocess_numpy.recursive_pass(b, alpha, delta, reverse, fill)
    assert np.array_equal(a, b, equal_nan=True)
    assert not np.array_equal(a, img, equal_nan=True)   # it did filter
    with pytest.raises(ValueError, match="float32"):
        pp._recursive_pass(img.astype(np.float64), 0.5, 20.0, reverse, fill)


def test_register_depth_identity_and_shift():
    from simsensors.scene.camera import Intrinsics
    from simsensors.sensors.stereo import register_depth
    K = Intrinsics.from_fov(64, 48, 60.0)
    d = np.full((48, 64), 2.0, np.float32)
    same = register_depth(d, K, np.eye(4), K)
    assert np.allclose(same, 2.0)
    T = np.eye(4)
    T[2, 3] = 0.5                                 # destination camera 0.5 m behind: depth grows by 0.5
    back = register_depth(d, K, T, K)
    assert np.nanmedian(back) == pytest.approx(2.5)


@pytest.mark.parametrize("fill", [0, 2])
def test_spatial_filter_closed_form_matches_recursion(fill):
    rng = np.random.default_rng(3)
    img = (rng.random((30, 50)) * 60).astype(np.float32)
    img[:, 25:] += 200
    img[rng.random(img.shape) < 0.1] = np.nan
    fast = pp.spatial_filter(img, 0.5, 20.0, 2, fill, exact=False)
    ref = pp.spatial_filter(img, 0.5, 20.0, 2, fill, exact=True)
    assert np.array_equal(np.isnan(fast), np.isnan(ref))
    assert np.nanmax(np.abs(fast - ref)) < 0.05


def _dot_pair(H, W, disparity, sigma, rng, pitch=6.0, amp=150.0, bg=10.0, noise=1.0):
    """Rectified 8-bit pair of pixel-integrated Gaussian dots (erf over each pixel), the right image an exact
    shift of the left by ``disparity`` px (no resampling), with Gaussian read noise."""
    from scipy.special import erf
    n = int(H * W / pitch ** 2)
    xs = rng.uniform(-30, W + 30, n)
    ys = rng.uniform(-5, H + 5, n)
    s2 = np.sqrt(2.0) * sigma
    edges_x = np.arange(W + 1) - 0.5
    edges_y = np.arange(H + 1) - 0.5

    def img(shift):
        gx = 0.5 * np.diff(erf((edges_x[None, :] - (xs - shift)[:, None]) / s2), axis=1)    # (n, W)
        gy = 0.5 * np.diff(erf((edges_y[None, :] - ys[:, None]) / s2), axis=1)              # (n, H)
        im = bg + amp * (gy.T @ gx)
        im = im + noise * rng.standard_normal(im.shape)
        return np.clip(np.rint(im), 0, 255).astype(np.uint8)
    return img(0.0), img(disparity)


def test_subpixel_ssd_removes_pixel_locking():
    """OpenCV's parabola on the aggregated cost locks to integer disparities (a true fraction of 0.25 reads
    near 0.06); the SSD fit at half-pixel samples is unbiased within 0.05 px on the same pairs (seeded)."""
    import dataclasses
    from simsensors.sensors.stereo import MatcherParams, match
    base = MatcherParams(num_disparities=64, block_size=9, uniqueness_ratio=10.0, lr_max_diff_px=1.5,
                         subpixel_bits=5)
    fine = dataclasses.replace(base, subpixel_ssd_step=0.5)
    locked, fitted = [], []
    for frac in (0.25, 0.375, 0.625, 0.75):
        L, R = _dot_pair(48, 160, 30.0 + frac, 1.0, np.random.default_rng(1))
        for p, out in ((base, locked), (fine, fitted)):
            d = match(L, R, p).disparity_px[:, 70:150]
            out.append(float(np.nanmedian(d - (30.0 + frac))))
    assert max(abs(b) for b in locked) > 0.15, locked           # the aggregator's fraction is locked
    assert max(abs(b) for b in fitted) < 0.05, fitted
    with pytest.raises(ValueError):
        MatcherParams(subpixel_ssd_step=1.5)


def test_register_depth_footprint_fills_a_denser_grid_and_keeps_geometry():
    """librealsense-style alignment (``footprint``): a depth grid sparser than the colour grid leaves no
    regular holes, unlike nearest-pixel registration (OpenNI, the Pepper), and a tilted plane lands on
    its analytic depth in the colour camera."""
    from simsensors.geometry import register_depth as reg
    from simsensors.scene.camera import Intrinsics
    K, K2 = Intrinsics.from_fov(80, 60, 60.0), Intrinsics.from_fov(160, 120, 60.0)
    flat = np.full((60, 80), 1.0)
    assert np.isfinite(reg(flat, K, K2)).mean() == pytest.approx(0.25)
    assert np.isfinite(reg(flat, K, K2, footprint=True)).all()
    Kd, Kc = Intrinsics.from_fov(160, 120, 73.0), Intrinsics.from_fov(160, 120, 69.0)
    u, v = np.meshgrid(np.arange(160.0), np.arange(120.0))
    z = 1.0 / (1.0 - 0.3 * (u - Kd.cx) / Kd.fx)             # the plane z = 1 + 0.3 X in the depth camera
    T = np.eye(4)
    T[0, 3] = -0.0375                                        # colour camera 37.5 mm to the right
    got = reg(z, Kd, Kc, T, footprint=True)
    want = (1.0 + 0.3 * 0.0375) / (1.0 - 0.3 * (u - Kc.cx) / Kc.fx)
    inner = (slice(3, -3), slice(3, -3))
    assert np.isfinite(got[inner]).all()
    assert np.nanmax(np.abs(got - want)[inner]) < 0.003      # within one source pixel's depth step
    assert np.isfinite(reg(z, Kd, Kc, T)[inner]).mean() < 0.95   # nearest-pixel: holes where the grid is denser
