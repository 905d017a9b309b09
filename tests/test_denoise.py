"""Monte Carlo denoising of passive images (simsensors.render.denoise) and its renderer hook."""
import numpy as np
import pytest

import simsensors as ss
from simsensors.render.denoise import (atrous_linear_filter, atrous_linear_weights, atrous_shading_filter,
                                      denoise_demodulated)

H, W = 120, 160


def _plane_points(z_of_xy):
    """Camera-frame points of a depth map given as a function of the pixel grid, unit pinhole f = 100."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    x, y = (u - W / 2) / 100.0, (v - H / 2) / 100.0
    z = z_of_xy(u, v).astype(np.float32)
    return np.dstack([x * z, y * z, z]).astype(np.float32)


def _pocket():
    """A top face at 1.00 m with a 40 x 40 px pocket whose floor is 10 mm deeper (same normal, another plane):
    the pocket mask, camera-frame points and normals."""
    pocket = np.zeros((H, W), bool)
    pocket[40:80, 60:100] = True
    P = _plane_points(lambda u, v: np.where(pocket, 1.010, 1.000))
    N = np.broadcast_to(np.array([0.0, 0.0, -1.0], np.float32), (H, W, 3)).copy()
    return pocket, P, N


def test_filter_removes_noise_on_a_plane_and_keeps_a_pocket_apart():
    rng = np.random.default_rng(3)
    pocket, P, N = _pocket()
    truth = np.where(pocket, 0.3, 1.0).astype(np.float32)         # the floor is in shadow
    noisy = truth * (1.0 + 0.3 * rng.standard_normal((H, W)).astype(np.float32))
    out = atrous_shading_filter(noisy, P, N, np.zeros((H, W), int), iterations=4)
    inner_top = np.ones((H, W), bool)
    inner_top[30:90, 50:110] = False
    inner_top[:8], inner_top[-8:], inner_top[:, :8], inner_top[:, -8:] = False, False, False, False
    # noise on the top face falls by more than 10x (30 % -> under 3 %), mean kept within 1 %
    assert np.std(out[inner_top]) < 0.1 * np.std(noisy[inner_top])
    assert np.mean(out[inner_top]) == pytest.approx(1.0, rel=0.01)
    # the pocket floor does not take the top face's shading, even at its border pixels
    assert np.abs(np.mean(out[pocket]) - 0.3) < 0.01
    assert np.max(out[40:80, 60]) < 0.45 and np.max(out[40:80, 99]) < 0.45


def test_filter_follows_a_tilted_plane_and_its_shading_gradient():
    rng = np.random.default_rng(4)
    # plane tilted 60 degrees about the vertical axis: z grows along u
    P = _plane_points(lambda u, v: 1.0 / (1.0 - np.tan(np.radians(60)) * (u - W / 2) / 100.0 * 0.3))
    # exact normal of the plane z = 1 + 0.3 tan60 x z  ->  n ~ (-0.3 tan60, 0, 1) (normalised, sign free)
    n = np.array([-0.3 * np.tan(np.radians(60)), 0.0, 1.0], np.float32)
    N = np.broadcast_to(n / np.linalg.norm(n), (H, W, 3)).copy()
    u = np.broadcast_to(np.arange(W, dtype=np.float32)[None, :], (H, W))
    truth = 0.5 + 0.5 * u / W                                        # smooth lighting gradient
    noisy = truth * (1.0 + 0.3 * rng.standard_normal((H, W)).astype(np.float32))
    out = atrous_shading_filter(noisy, P, N, np.zeros((H, W), int), iterations=4)
    inner = (slice(16, -16), slice(16, -16))
    err = out[inner] - truth[inner]
    assert np.std(err) < 0.03 and abs(np.mean(err)) < 0.005


def test_linear_filter_is_linear_keeps_planes_and_shapes_apart_and_skips_invalid_pixels():
    # the time-of-flight integrator filters its indirect gates and their amplitude with one set of weights:
    # sums must stay sums, a pocket floor must not take the top face's values, invalid pixels stay out
    rng = np.random.default_rng(5)
    pocket, P, N = _pocket()
    valid = np.ones((H, W), bool)
    valid[10, 10] = False
    truth = np.where(pocket, 0.3, 1.0).astype(np.float32)
    x = truth * (1.0 + 0.3 * rng.standard_normal((H, W)).astype(np.float32))
    y = (2.0 * truth * (1.0 + 0.3 * rng.standard_normal((H, W)))).astype(np.float32)
    x[10, 10] = 1e6                                                # an invalid pixel: must not leak out
    fx, fy, fs = atrous_linear_filter([x, y, 2 * x + 3 * y], P, N, valid, iterations=5)
    assert np.allclose(fs, 2 * fx + 3 * fy, rtol=1e-5, atol=1e-4)
    assert fx[10, 10] == x[10, 10] and np.abs(fx[8:13, 8:13][valid[8:13, 8:13]] - 1.0).max() < 0.2
    inner_top = np.ones((H, W), bool)
    inner_top[30:90, 50:110] = False
    inner_top[:8], inner_top[-8:], inner_top[:, :8], inner_top[:, -8:] = False, False, False, False
    inner_top[5:16, 5:16] = False
    assert np.std(fx[inner_top]) < 0.1 * np.std(x[inner_top])
    assert np.mean(fx[inner_top]) == pytest.approx(1.0, rel=0.01)
    assert np.abs(np.mean(fx[pocket]) - 0.3) < 0.01
    assert np.max(fx[40:80, 60]) < 0.45 and np.max(fx[40:80, 99]) < 0.45
    # two shapes on one plane: each keeps its own value
    sid = np.where(np.arange(W)[None, :] < W // 2, 1, 2) * np.ones((H, 1), int)
    flat = _plane_points(lambda u, v: np.ones_like(u))
    two = np.where(sid == 1, 1.0, 3.0).astype(np.float32)
    out, = atrous_linear_filter([two], flat, N, np.ones((H, W), bool), iterations=5, shape_id=sid)
    assert np.array_equal(out, two)
    out, = atrous_linear_filter([two], flat, N, np.ones((H, W), bool), iterations=5)
    assert out[:, W // 2 - 1].min() > 1.1                           # without ids they do mix


def test_linear_filter_with_precomputed_weights_is_the_same_filter():
    rng = np.random.default_rng(6)
    P = _plane_points(lambda u, v: 1.0 + 0.01 * (u > W // 2))
    N = np.broadcast_to(np.array([0.0, 0.0, -1.0], np.float32), (H, W, 3)).copy()
    valid = rng.random((H, W)) > 0.1
    chans = [rng.random((H, W), dtype=np.float32) for _ in range(3)]
    direct = atrous_linear_filter(chans, P, N, valid, iterations=4)
    w = atrous_linear_weights(P, N, valid, iterations=4)
    assert all(np.array_equal(a, b) for a, b in zip(direct, atrous_linear_filter(chans, weights=w)))
    bad = chans[0].copy()
    bad[np.argwhere(valid)[0][0], np.argwhere(valid)[0][1]] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        atrous_linear_filter([bad], weights=w)


def test_linear_filter_rejects_bad_shapes():
    P = np.zeros((H, W, 3), np.float32)
    with pytest.raises(ValueError, match="does not match"):
        atrous_linear_filter([np.zeros((H, W + 1))], P, P, np.ones((H, W), bool))
    with pytest.raises(ValueError, match="plane_tol"):
        atrous_linear_filter([np.zeros((H, W))], P, P, np.ones((H, W), bool), plane_tol=0.0)


def test_demodulation_keeps_texture_and_rejects_bad_shapes():
    rng = np.random.default_rng(5)
    P = _plane_points(lambda u, v: np.ones_like(u))
    N = np.broadcast_to(np.array([0.0, 0.0, -1.0], np.float32), (H, W, 3)).copy()
    albedo = (0.5 + 0.2 * rng.standard_normal((H, W))).clip(0.05, 1).astype(np.float32)   # fine texture
    L = albedo * 2.0 * (1.0 + 0.3 * rng.standard_normal((H, W)).astype(np.float32))
    out = denoise_demodulated(L, albedo, P, N, np.zeros((H, W), int))
    inner = (slice(16, -16), slice(16, -16))
    # the texture (albedo) survives pixel by pixel; only the lighting noise goes
    assert np.corrcoef(out[inner].ravel(), albedo[inner].ravel())[0, 1] > 0.99
    np.testing.assert_allclose(out[inner] / albedo[inner], 2.0, rtol=0.08)
    with pytest.raises(ValueError, match="differ in shape"):
        denoise_demodulated(L, albedo[:10], P, N, np.zeros((H, W), int))


def test_denoised_render_is_close_to_a_converged_one():
    from simsensors.render import render
    from simsensors.render.request import Imager, RenderRequest
    from simsensors.scene.camera import Intrinsics
    scene = ss.load_scene("thesis_wall_concrete_1000mm_0deg")
    K = Intrinsics.from_fov(160, 120, 73.0)

    def img(spp, seed, denoise, sampler="independent"):
        im = Imager("v", K, np.eye(4), band="nir", channels=("radiance",), spp=spp, integrator="direct",
                    sampler=sampler, denoise=denoise)
        return render(RenderRequest(scene, (im,), seed=seed))["v"].radiance

    ref = img(256, 9, False, "multijitter")
    c = (slice(20, 100), slice(30, 130))
    m = ref[c].mean()
    raw = np.std(img(8, 1, False)[c] - ref[c]) / m
    den = np.std(img(8, 1, True)[c] - ref[c]) / m
    # measured: raw 8 spp about 35 % of the mean, denoised about 3 % (concrete texture std about 18 %)
    assert den < 0.25 * raw and den < 0.08
    with pytest.raises(ValueError, match="denoise"):
        render(RenderRequest(scene, (Imager("t", K, np.eye(4), band="nir", channels=("tof_depth",),
                                            integrator="tof", denoise=True),)))


def test_pixel_footprint_of_a_plane_and_the_prefiltered_texture():
    from simsensors.render import mitsuba_backend as mb
    from simsensors.render import variant
    from simsensors.render.request import Imager
    from simsensors.render.textures import prefiltered_texture_image, quantise_sigma, texture_image
    from simsensors.scene.camera import Intrinsics
    mi = variant.activate()
    scene = ss.scene_from_dict({"name": "fp", "objects": [
        {"kind": "board", "size_m": [4.0, 4.0, 0.02], "position_m": [0, 0, 2.01], "material": "concrete"}]})
    K = Intrinsics(160, 120, 100.0, 100.0, 79.5, 59.5)
    fp = mb.pixel_footprints(mi, scene, Imager("v", K, np.eye(4)))
    # a plane facing the camera at z = 2 m, f = 100 px: z / f = 2 cm at every pixel
    (only,) = fp.values()
    assert only == pytest.approx(0.020, rel=1e-3)
    assert quantise_sigma(0.1) == 0.0 and quantise_sigma(3.0) == pytest.approx(2 ** 1.5)
    raw = texture_image("concrete", 512)
    blurred = prefiltered_texture_image("concrete", 512, sigma_texels=4.0)
    assert blurred.shape == raw.shape and np.mean(blurred) == pytest.approx(np.mean(raw), abs=1e-4)
    assert np.std(blurred) < 0.8 * np.std(raw)                    # the finest (sub-pixel) detail is gone
    assert prefiltered_texture_image("concrete", 512, sigma_texels=0.1) is raw


def test_denoiser_points_from_the_aov_match_the_truth():
    """The camera-frame points the denoiser builds from Mitsuba's aov depth lie on the true surface."""
    from simsensors.geometry import backproject
    from simsensors.render import mitsuba_backend as mb
    from simsensors.render import variant
    from simsensors.render.request import Imager
    from simsensors.scene.camera import Intrinsics
    mi = variant.activate()
    scene = ss.scene_from_dict({"name": "pts", "objects": [
        {"kind": "board", "size_m": [6.0, 6.0, 0.02], "position_m": [0, 0, 1.51], "rotation_deg": [0, 30, 0],
         "material": "concrete"}]})
    K = Intrinsics(160, 120, 80.0, 80.0, 79.5, 59.5)                  # wide: 90 deg across
    im = Imager("v", K, np.eye(4), channels=("radiance",), spp=1)
    mis, _ = mb.mitsuba_scene(scene, "visible")
    sensor = mb._sensor(mi, im, 1, sampler={"type": "stratified", "jitter": False, "sample_count": 1})
    integ = mi.load_dict({"type": "aov", "aovs": "dd:depth", "integrator": {"type": "direct"}})
    img = np.asarray(mi.render(mis, sensor=sensor, integrator=integ, spp=1))
    P = mb._aov_points_cam(K, img[..., 3])
    truth = mb.render(mb.RenderRequest(scene, (Imager("t", K, np.eye(4), channels=("depth",)),)))["t"].depth_m
    Pt = backproject(truth, K).reshape(-1, 3)
    ok = np.isfinite(truth).ravel()
    assert ok.sum() > 0.9 * ok.size
    assert np.abs(P.reshape(-1, 3)[ok] - Pt).max() < 1e-4


def test_conductors_are_left_unfiltered():
    """A rough conductor's aov albedo depends on the view; demodulating by it would wreck a metal sphere."""
    from simsensors.render import render
    from simsensors.render.request import Imager, RenderRequest
    from simsensors.scene.camera import Intrinsics
    scene = ss.scene_from_dict({"name": "al", "objects": [
        {"kind": "sphere", "radius_m": 0.15, "position_m": [0, 0, 1.0], "material": "aluminium"},
        {"kind": "board", "size_m": [4.0, 4.0, 0.02], "position_m": [0, 0, 1.6], "material": "concrete"}],
        "lights": [{"kind": "constant", "radiance": 0.3},
                   {"kind": "area", "position_m": [0.4, -0.8, 0.0], "look_at_m": [0, 0, 1.0], "size_m": 0.5,
                    "radiance": 10.0}]})
    K = Intrinsics.from_fov(96, 72, 40.0)

    def img(spp, seed, denoise):
        im = Imager("v", K, np.eye(4), channels=("radiance", "instance"), spp=spp, denoise=denoise)
        return render(RenderRequest(scene, (im,), seed=seed))["v"]

    ref = img(128, 9, False)
    sphere = ref.instance_id == 1
    raw, den = img(8, 1, False).radiance, img(8, 1, True).radiance
    e_raw = np.mean(np.abs(raw[sphere] - ref.radiance[sphere]))
    e_den = np.mean(np.abs(den[sphere] - ref.radiance[sphere]))
    assert sphere.sum() > 500 and e_den < 1.2 * e_raw


@pytest.mark.parametrize("sampler,integrator", [("multijitter", "direct"), ("independent", "path")])
def test_features_rendered_apart_equal_the_wrapped_aov_render(sampler, integrator):
    """The denoiser's radiance and feature channels come from two renders (the integrator, then an aov-only
    one with the same sensor, sampler and seed); Mitsuba's aov integrator wrapped around the integrator gives
    the same radiance bit for bit (it draws no samples of its own) and the same features to rounding. A scene
    with a glossy sphere, a textured wall and a depth edge, so that the samples differ between pixels."""
    from simsensors.render import mitsuba_backend as mb
    from simsensors.render import variant
    from simsensors.render.request import Imager
    from simsensors.scene.camera import Intrinsics
    mi = variant.activate()
    scene = ss.scene_from_dict({"name": "aovs", "objects": [
        {"kind": "board", "size_m": [3.0, 3.0, 0.02], "position_m": [0, 0, 1.5], "material": "concrete"},
        {"kind": "sphere", "radius_m": 0.1, "position_m": [0.05, 0, 1.0], "material": "aluminium"}]})
    K = Intrinsics.from_fov(96, 72, 60.0)
    im = Imager("v", K, np.eye(4), channels=("radiance",), spp=4, integrator=integrator, sampler=sampler,
                denoise=True)
    mis, _ = mb.mitsuba_scene(scene, "visible")
    integ, _ = mb._INTEGRATORS[integrator](mi, im, None)
    sensor = mb._sensor(mi, im, 4, sampler={"type": sampler, "sample_count": 4})
    wrapped = np.asarray(mi.render(mis, sensor=sensor, integrator=mi.load_dict(
        {"type": "aov", "aovs": mb._DENOISE_AOVS, "integrator": integ}), spp=4, seed=123))
    L = np.asarray(mi.render(mis, sensor=sensor, integrator=integ, spp=4, seed=123))
    F = np.asarray(mi.render(mis, sensor=sensor, integrator=mi.load_dict({"type": "aov", "aovs": mb._DENOISE_AOVS}),
                             spp=4, seed=123))
    assert wrapped.shape[-1] == 11 and np.std(L[..., 0]) > 0
    np.testing.assert_array_equal(wrapped[..., :3], L[..., :3])
    # the features agree to float32 rounding (the two kernels are compiled apart: measured up to 4e-6 on
    # the textured albedo, one ulp on depth and normals), the shape index exactly
    np.testing.assert_allclose(wrapped[..., 3:-1], F[..., :-1], rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(wrapped[..., -1], F[..., -1])
    assert np.unique(np.round(F[..., -1])).size >= 2                      # more than one shape in view


def _aov_image(rng, inv_cos, R):
    """A synthetic renderer output (H, W, 11) of a camera (rotation ``R`` world-from-camera) facing a wall 1.2 m
    away: shapes 1 and 2 (left and right half), a conductor (shape 3), sky rows, a column of mixed pixels
    (fractional shape index), a row of short (averaged) normals, too-dark albedo, noisy radiance."""
    img = np.zeros((H, W, 11), np.float32)
    sid = np.ones((H, W), np.float32)
    sid[:, W // 2:] = 2.0
    sid[10:30, 10:30] = 3.0
    sid[:, W // 2] = 1.5                                             # a column of mixed pixels
    depth = ((1.2 - 1e-3) * inv_cos).astype(np.float32)             # aov depth: range less near / cos
    depth[:5] = 0.0                                                  # sky rows
    sid[:5] = 0.0
    n = np.broadcast_to(R @ np.array([0.0, 0.0, -1.0], np.float32), (H, W, 3)).astype(np.float32).copy()
    n[H // 2, :] *= 0.9                                              # a row of averaged (short) normals
    albedo = (0.4 + 0.1 * rng.random((H, W, 3))).astype(np.float32)
    albedo[60:70, 20:40] = 0.01                                      # too dark to demodulate
    img[..., 0:3] = albedo * (1.0 + 0.3 * rng.standard_normal((H, W, 3)).astype(np.float32))
    img[..., 3:6] = albedo
    img[..., 6] = depth
    img[..., 7:10] = n
    img[..., 10] = sid
    # edge cases on row 110 (columns 10, 12, ...): shape indices beyond the conductor table and negative,
    # NaN depth / normal / shape index / albedo / radiance, normal lengths and shape-index fractions at the
    # thresholds' either side, albedo exactly at the minimum
    row = img[110]
    cases = [(10, 10, 7.0), (12, 10, -2.0), (14, 6, np.nan), (16, 7, np.nan), (18, 10, np.nan), (20, 3, np.nan),
             (22, 0, np.nan), (24, 10, 1.0009), (26, 10, 1.0011), (28, 10, 0.9991), (30, 10, 0.9989)]
    for x, ch, v in cases:
        row[x, ch] = v
    for x, length in ((32, 0.9899), (34, 0.9901)):
        row[x, 7:10] = n[110, x] * length
    row[36, 3:6] = 0.02
    row[38, 3:6] = np.float32(0.02) * np.float32(0.9999)
    return img


def test_compiled_aov_denoiser_equals_its_numpy_reference():
    """The renderer's denoiser (compiled preparation and remodulation) gives the numpy glue's result bit for
    bit, with conductors left out, a centre shape index that disagrees on some pixels, sky, mixed pixels and
    too-dark albedo; and the filter really ran (the planes' noise fell)."""
    from simsensors.geometry import pixel_rays_cam
    from oracles.denoise_numpy import denoise_aov_image as denoise_aov_image_numpy

    from simsensors.render.denoise import denoise_aov_image
    from simsensors.scene.camera import Intrinsics
    K = Intrinsics(W, H, 100.0, 100.0, W / 2 - 0.5, H / 2 - 0.5)
    rays = pixel_rays_cam(K).astype(np.float32)
    inv_cos = (1.0 / rays[..., 2]).astype(np.float32)
    ang = np.radians(20.0)                                           # not axis-aligned: every normal term counts
    R = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1, 0], [-np.sin(ang), 0, np.cos(ang)]], np.float32)
    img = _aov_image(np.random.default_rng(11), inv_cos, R)
    excluded = np.array([False, False, False, True])                # shape 3 is a conductor
    centre = np.round(np.nan_to_num(img[..., 10])).astype(np.float32)
    centre[80:90, 100:120] = 1.0                                    # disagrees with the averaged index 2 there
    for ex, ce in ((excluded, centre), (None, None), (excluded, None)):
        a = denoise_aov_image(img, rays, inv_cos, 1e-3, R, ex, ce)
        b = denoise_aov_image_numpy(img, rays, inv_cos, 1e-3, R, ex, ce)
        assert a.shape == (H, W, 3) and a.dtype == np.float32
        assert np.array_equal(a, b, equal_nan=True)
    # the edge cases of row 110: which pixels were filtered (output differs from the raw radiance)
    a = denoise_aov_image(img, rays, inv_cos, 1e-3, R, excluded, None)
    changed = lambda x: not np.array_equal(a[110, x], img[110, x, 0:3], equal_nan=True)   # noqa: E731
    assert not changed(10)          # index 7 clips to the table's last entry: a conductor
    assert changed(12)              # index -2 clips to entry 0 (not a conductor): filtered
    assert not any(changed(x) for x in (14, 16, 18, 20))      # NaN depth, normal, shape index, albedo
    assert np.isnan(a[110, 22]).any()                          # NaN radiance stays NaN
    assert changed(24) and not changed(26) and changed(28) and not changed(30)   # shape index within 1e-3
    assert not changed(32) and changed(34)                     # normal length 0.99
    assert changed(36) and not changed(38)                     # albedo at least 0.02
    a = denoise_aov_image(img, rays, inv_cos, 1e-3, R, excluded, centre)
    L = img[..., 0:3]
    # left untouched: conductor, sky, mixed column, short-normal row, dark albedo, centre disagreement
    for sl in ((slice(10, 30), slice(10, 30)), (slice(0, 5), slice(None)), (slice(None), W // 2),
               (H // 2, slice(None)), (slice(60, 70), slice(20, 40)), (slice(80, 90), slice(100, 120))):
        assert np.array_equal(a[sl], L[sl])
    # filtered elsewhere: the shading (radiance / albedo) noise on plane 1 falls by more than 3x
    inner = (slice(35, 55), slice(45, 70))
    s_raw = (L / img[..., 3:6])[inner].mean(-1)
    s_out = (a / img[..., 3:6])[inner].mean(-1)
    assert np.std(s_out) < np.std(s_raw) / 3


def test_compiled_aov_denoiser_rejects_bad_shapes():
    from simsensors.render.denoise import denoise_aov_image
    img = np.zeros((H, W, 11), np.float32)
    rays = np.zeros((H, W, 3), np.float32)
    ic = np.ones((H, W), np.float32)
    with pytest.raises(ValueError, match="img must be"):
        denoise_aov_image(img[..., :7], rays, ic, 1e-3, np.eye(3))
    with pytest.raises(ValueError, match="rays_cam"):
        denoise_aov_image(img, rays[:10], ic, 1e-3, np.eye(3))
    with pytest.raises(ValueError, match="centre_shape_index"):
        denoise_aov_image(img, rays, ic, 1e-3, np.eye(3), None, np.zeros((3, 3)))
