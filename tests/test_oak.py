"""OAK-D-Lite model: passive matching needs texture; presets; sub-pixel bits; determinism."""
import numpy as np
import pytest

import simsensors as ss
from conftest import flat_board, noise_texture_material

SMALL = dict(width=320, height=240, num_disparities=48)


@pytest.fixture(scope="module")
def textured():
    return noise_texture_material('test_oak_noise_texture')


_plane = flat_board


def _roi(f):
    H, W = f.depth_m.shape
    m = np.zeros((H, W), bool)
    m[H // 4: 3 * H // 4, W // 4: 3 * W // 4] = True
    return m & (f.truth.instance_id == 1)


def test_registry_and_geometry():
    s = ss.make_sensor("oak_d_lite")
    K = s.intrinsics
    assert (K.width, K.height) == (640, 480)
    assert K.fov_x_deg == pytest.approx(73.0) and K.fov_y_deg == pytest.approx(58.0, abs=0.5)
    assert s.params.baseline_m == 0.075 and s.params.median_kernel == 5
    assert s.params.subpixel is False and s.params.subpixel_bits == 0 and s.params.subpixel_fractional_bits == 3
    assert ss.make_sensor("oak_d_lite", preset="high_accuracy").params.confidence_threshold_255 == 200


@pytest.fixture(scope="module")
def textured_plane_frame(textured):
    """The textured plane at 1 m (SMALL, seed 0), captured once for the tests that read it (none changes it)."""
    return ss.make_sensor("oak_d_lite", **SMALL).capture(_plane(1.0, textured), seed=0)


def test_textured_plane_matches(textured_plane_frame):
    f = textured_plane_frame
    err = (f.depth_m - f.truth.depth_m)[_roi(f)]
    assert np.isfinite(err).mean() > 0.9
    assert abs(np.nanmedian(err)) < 0.03
    d = f.images["disparity_px"]
    q = d[np.isfinite(d)]
    assert np.array_equal(q, np.round(q))               # DepthAI default: sub-pixel off, integer disparities


def test_textureless_plane_defeats_passive_matching(textured):
    s = ss.make_sensor("oak_d_lite", **SMALL)
    flat = s.capture(_plane(1.0, "matte_white"), seed=0)
    err = (flat.depth_m - flat.truth.depth_m)[_roi(flat)]
    good = np.isfinite(err) & (np.abs(err) < 0.03)
    assert good.mean() < 0.3


def test_high_accuracy_is_sparser(textured):
    sc = _plane(1.5, textured)
    ha = ss.make_sensor("oak_d_lite", preset="high_accuracy", **SMALL).capture(sc, seed=0)
    hd = ss.make_sensor("oak_d_lite", preset="high_density", **SMALL).capture(sc, seed=0)
    assert ha.valid.mean() <= hd.valid.mean()


def test_deterministic(textured):
    s = ss.make_sensor("oak_d_lite", **SMALL)
    sc = _plane(1.0, textured)
    a, b = s.capture(sc, seed=1), s.capture(sc, seed=1)
    assert np.array_equal(np.nan_to_num(a.depth_m, nan=-1), np.nan_to_num(b.depth_m, nan=-1))


def test_deterministic_on_a_scene_of_many_shapes():
    """The study board (board, support, floor, room walls): the denoiser groups pixels by Mitsuba's shape
    index, which varies between scene builds when shapes are loaded in parallel (the renderer loads them in
    order)."""
    # exact equality of three captures of every shape in the same field of view: independent of the image
    # size, so SMALL (a quarter of the default 640 x 480 pixels)
    s = ss.make_sensor("oak_d_lite", **SMALL)
    sc = ss.load_scene("thesis_board_wood_1000mm_0deg")
    imgs = [s.capture(sc, seed=0) for _ in range(3)]
    for f in imgs[1:]:
        np.testing.assert_array_equal(imgs[0].images["left"], f.images["left"])
        assert np.array_equal(np.nan_to_num(imgs[0].depth_m, nan=-1), np.nan_to_num(f.depth_m, nan=-1))


def test_denoised_pair_does_not_depend_on_the_process_history():
    """Mitsuba numbers shapes from a registry that reuses freed ids, so a scene built after others gets other
    shape indices. The denoiser must not depend on them: a capture before and after building and dropping
    other scenes is the same (a denoiser keyed on the indices made 16 pixels at a depth edge differ by up to
    2 DN)."""
    import gc

    import simsensors.render.mitsuba_backend as mb
    from simsensors.render import variant

    variant.activate()
    s = ss.make_sensor("oak_d_lite", preset="high_density")
    sc = ss.load_scene("thesis_board_wood_3000mm_60deg")
    a = s.capture(sc, seed=0)
    keep = []
    names = ["thesis_spheres_iron_500mm", "thesis_pedal_multiview", "thesis_cuboid_10x20_600mm",
             "thesis_wall_concrete_1000mm_0deg"]
    for k, name in enumerate(names * 3):
        built = mb.mitsuba_scene(ss.load_scene(name), "visible")
        if k % 3 == 0:
            keep.append(built)
        del built
        gc.collect()
    keep = keep[::2]
    gc.collect()
    b = s.capture(sc, seed=0)
    np.testing.assert_array_equal(a.images["left"], b.images["left"])
    np.testing.assert_array_equal(a.images["right"], b.images["right"])
    assert np.array_equal(np.nan_to_num(a.depth_m, nan=-1), np.nan_to_num(b.depth_m, nan=-1))


# --- DepthAI engine (engine="depthai"): documented links of the RVC2 stereo engine -------------------------
from simsensors.sensors import oak as oakmod  # noqa: E402


def test_penalty_tables_match_depthai_shared():
    # depthai-shared RawStereoDepthConfig.CostAggregation.defaultHorizontalPenaltyCosts (P2 << 8 | P1),
    # published entries at intensity steps 0..10, 17, 250 and 251..255
    published = {0: 0xfffa, 1: 0xfffa, 2: 0xfa7d, 3: 0xa653, 4: 0x7d3e, 5: 0x6432, 6: 0x5329, 7: 0x4723,
                 8: 0x3e1f, 9: 0x371b, 10: 0x3219, 17: 0x1d0e, 250: 0x0201, 251: 0x0100, 255: 0x0100}
    P1, P2 = oakmod.penalty_tables(250, 500)
    for dI, v in published.items():
        assert (int(P2[dI]), int(P1[dI])) == (v >> 8, v & 0xFF), dI
    assert np.all(np.diff(P1.astype(int)) <= 0) and np.all(P2 >= P1)


def test_mean_census_invariant_to_gain_and_offset():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 100, (20, 30)).astype(np.float32)
    a = oakmod.census_mean(img)
    assert np.array_equal(a, oakmod.census_mean(2.0 * img + 10.0))
    assert not oakmod.census_mean(np.full((20, 30), 7.0, np.float32)).any()   # flat: no pixel below the mean


def _pair(shift_bg, shift_fg=None, noise=1.0, seed=0):
    """Rectified 8-bit pair: random texture moved by shift_bg px; optionally a uniform grey square moved by
    shift_fg (a textureless object nearer than the textured background), plus sensor-like noise."""
    rng = np.random.default_rng(seed)
    H, W = 64, 128
    tex = rng.uniform(40, 200, (H, W + 80)).astype(np.float32)
    left = tex[:, 40:40 + W].copy()
    right = tex[:, 40 + shift_bg:40 + shift_bg + W].copy()
    if shift_fg is not None:
        y0, y1, x0, x1 = 16, 48, 56, 96
        left[y0:y1, x0:x1] = 20.0
        right[y0:y1, x0 - shift_fg:x1 - shift_fg] = 20.0
    left += rng.normal(0, noise, left.shape)
    right += rng.normal(0, noise, right.shape)
    return np.clip(left, 0, 255).astype(np.uint8), np.clip(right, 0, 255).astype(np.uint8)


def test_depthai_engine_recovers_shift_of_textured_pair():
    mp = ss.make_sensor("oak_d_lite", engine="depthai", num_disparities=32).matcher_params()
    L, R = _pair(12)
    d = oakmod.oak_match(L, R, mp).disparity_px[8:-8, 44:-8]
    ok = np.isfinite(d)
    assert ok.mean() > 0.9
    assert np.median(np.abs(d[ok] - 12.0)) <= 0.125            # within one 1/8 px step


def test_adaptive_penalties_let_an_object_outline_carry_its_disparity():
    """A uniform object in front of a textured background: only its outline tells its disparity. With the
    device's intensity-adaptive penalties a disparity jump at the strong outline is cheap, so the interior
    takes the object's disparity; constant P2 (500 = 16 fully mismatched pixels) carries the background's."""
    mp = ss.make_sensor("oak_d_lite", engine="depthai", num_disparities=32, confidence_threshold_255=255.0,
                        lr_check=False).matcher_params()
    L, R = _pair(8, 14)
    inner = (slice(22, 42), slice(62, 90))
    ada = oakmod.oak_match(L, R, mp, adaptive=True).raw_disparity_px[inner]
    fix = oakmod.oak_match(L, R, mp, adaptive=False).raw_disparity_px[inner]
    # (measured with seed 0: adaptive 5-95 % range 13.4-16.0 px, none at the background's 8 px; constant: all 8 px)
    assert np.mean(np.abs(ada - 14) <= 2) > 0.9 and np.mean(np.abs(ada - 8) < 1) < 0.05
    assert np.mean(np.abs(fix - 8) < 1) > 0.9


def test_depthai_engine_capture(textured):
    f = ss.make_sensor("oak_d_lite", engine="depthai", **SMALL).capture(_plane(1.0, textured), seed=0)
    err = (f.depth_m - f.truth.depth_m)[_roi(f)]
    assert np.isfinite(err).mean() > 0.8
    assert abs(np.nanmedian(err)) < 0.03
    with pytest.raises(ValueError):
        ss.make_sensor("oak_d_lite", engine="nope")


# --- DepthAI presets and sub-pixel (depthai-core StereoDepth::setDefaultProfilePreset, depthai-shared
# RawStereoDepthConfig.AlgorithmControl / PostProcessing defaults) -------------------------------------------
def test_presets_follow_depthai():
    assert oakmod.OakDLite.default_preset == "high_density"             # StereoDepth.hpp: presetMode HIGH_DENSITY
    for name, (conf, lr_thr) in {"high_accuracy": (200, 5), "high_density": (245, 10)}.items():
        p = ss.make_sensor("oak_d_lite", preset=name).params
        assert (p.confidence_threshold_255, p.lr_check, p.lr_max_diff_px) == (conf, True, lr_thr)
        # the presets leave sub-pixel (off, 3 fractional bits), median 5x5 and extended disparity alone
        assert (p.subpixel, p.subpixel_fractional_bits, p.median_kernel, p.num_disparities) == (False, 3, 5, 96)
        mp = ss.make_sensor("oak_d_lite", preset=name).matcher_params()
        assert (mp.subpixel_bits, mp.median_kernel, mp.confidence_threshold) == (0, 5, pytest.approx(1 - conf / 255))


def test_subpixel_switch_bits_and_median():
    on = ss.make_sensor("oak_d_lite", subpixel=True)
    assert on.params.subpixel_bits == 3 and on.matcher_params().subpixel_bits == 3
    assert on.matcher_params().median_kernel == 5
    for bits in (4, 5):       # DepthAI runs no median with 4 or 5 fractional bits
        mp = ss.make_sensor("oak_d_lite", subpixel=True, subpixel_fractional_bits=bits).matcher_params()
        assert (mp.subpixel_bits, mp.median_kernel) == (bits, 0)
    assert ss.make_sensor("oak_d_lite", subpixel_fractional_bits=5).matcher_params().subpixel_bits == 0
    for bad in (0, 2, 6):
        with pytest.raises(ValueError):
            ss.make_sensor("oak_d_lite", subpixel=True, subpixel_fractional_bits=bad)


def test_subpixel_off_integer_on_eighth_pixel():
    """Sub-pixel off: integer disparities after matching and post-processing; on: steps of 1/8 px, and
    the fractional levels are used (a shift of 12.4 px with its neighbour levels)."""
    import cv2
    rng = np.random.default_rng(3)
    H, W = 48, 160
    tex = cv2.GaussianBlur(rng.uniform(30, 220, (H, W + 64)).astype(np.float32), (0, 0), 1.2)
    x = np.arange(W + 64, dtype=np.float32)
    shifted = np.stack([np.interp(x + 12.4, x, row) for row in tex])
    L, R = tex[:, 32:32 + W].astype(np.uint8), shifted[:, 32:32 + W].astype(np.uint8)
    for sub, step in ((False, 1.0), (True, 0.125)):
        s = ss.make_sensor("oak_d_lite", subpixel=sub, num_disparities=32, engine="depthai")
        d = s.match_pair(L, R, s.matcher_params()).disparity_px[6:-6, 40:-8]
        depth, disp = s.postprocess(d, {})
        for arr in (d, disp):
            v = arr[np.isfinite(arr)]
            assert v.size > 0.8 * arr.size
            assert np.array_equal(v / step, np.round(v / step))
        assert abs(np.median(v) - 12.4) <= 0.5
        if sub:
            assert np.mean(np.abs(v - np.round(v)) > 0.05) > 0.3      # fractional levels in use


def test_stratified_sampler_reaches_the_renderer_and_lowers_render_noise(textured):
    """The default multi-jittered sampler must reach Mitsuba: two seeds of the same view differ less than
    with the independent sampler at the same spp (Monte Carlo noise only; the scene is identical)."""
    from simsensors.render import render

    sc = _plane(1.0, textured)

    def noise(sampler):
        s = ss.make_sensor("oak_d_lite", sampler=sampler, spp=4, **SMALL)
        a, b = (np.asarray(render(s.plan(sc, sc.T_world_cam, seed))["left"].radiance, np.float64)
                for seed in (0, 1))
        a, b = (x.mean(-1) if x.ndim == 3 else x for x in (a, b))
        m = np.zeros(a.shape, bool)
        m[a.shape[0] // 4: 3 * a.shape[0] // 4, a.shape[1] // 4: 3 * a.shape[1] // 4] = True
        return np.std((a - b)[m]) / np.sqrt(2) / np.mean(a[m])

    assert ss.make_sensor("oak_d_lite").params.sampler == "multijitter"
    n_ind, n_mj = noise("independent"), noise("multijitter")
    assert n_ind > 0 and n_mj < 0.8 * n_ind, (n_ind, n_mj)
    with pytest.raises(ValueError, match="sampler"):
        s = ss.make_sensor("oak_d_lite", sampler="sobol", **SMALL)
        s.plan(sc, sc.T_world_cam, 0)


def test_edge_band_carries_far_mismatches_unless_invalidated(textured):
    """Within f b / z of the reference edge (32 px here at 0.5 m) the true match lies outside the other
    image: the pixels the matcher keeps there all read too far (DepthAI default numInvalidateEdgePixels 0);
    invalidate_edge_px removes that band and changes nothing else."""
    scene = _plane(0.5, textured)
    f0 = ss.make_sensor("oak_d_lite", **SMALL).capture(scene, seed=0)
    f1 = ss.make_sensor("oak_d_lite", invalidate_edge_px=48, **SMALL).capture(scene, seed=0)
    e = f0.depth_m - f0.truth.depth_m
    W = e.shape[1]
    band_px = int(f0.intrinsics.fx * 0.075 / 0.5)
    assert band_px == pytest.approx(32, abs=1)
    band = np.zeros(e.shape, bool)
    band[:, :band_px - 1] = True
    kept = np.isfinite(e) & band
    assert kept.sum() > 500                                  # seen: 2059
    assert (e[kept] > 0.03 * 0.5).mean() > 0.95              # all far (seen: every one)
    rest = np.isfinite(e) & ~band
    assert (np.abs(e[rest]) > 0.03 * 0.5).mean() < 0.05      # the rest is right (seen: 0.8 % off)
    # removed before the filters: the spatial filter's hole filling (radius 2) may refill its edge
    assert not np.isfinite(f1.depth_m[:, :46]).any()
    assert (f1.invalid_reason[:, :46] != 0).all()
    e1 = f1.depth_m - f1.truth.depth_m
    assert not (np.abs(e1[np.isfinite(e1)]) > 0.03 * 0.5).mean() > 0.05
    np.testing.assert_array_equal(f1.depth_m[:, 64:], f0.depth_m[:, 64:])   # far from the band: unchanged
    for bad in (W, -1, 10.5, True):
        with pytest.raises(ValueError, match="invalidate_edge_px"):
            ss.make_sensor("oak_d_lite", invalidate_edge_px=bad, **SMALL)


def test_align_to_rgb_gives_depth_and_colour_on_the_colour_grid(textured, textured_plane_frame):
    """``align_to_rgb``: the depth registered onto the colour camera, its colour image on the same grid
    (what the thesis segmented its ROIs in), truth from the colour camera's view."""
    kw = dict(SMALL, align_to_rgb=True, rgb_width=200, rgb_height=150, rgb_spp=2)
    s = ss.make_sensor("oak_d_lite", **kw)
    f = s.capture(_plane(1.0, textured, size=(0.6, 0.4)), seed=0)
    assert f.depth_m.shape == (150, 200) and f.intrinsics.width == 200
    rgb = f.images["rgb"]
    assert rgb.shape == (150, 200, 3) and np.isfinite(rgb).all()
    board = f.truth.instance_id == 1
    assert 0.1 < board.mean() < 0.9
    # the uniform sky seen directly around the board; the textured board (albedo 0.5 under it) darker
    sky = rgb[~board].mean(axis=-1)
    assert sky.std() < 0.05 * sky.mean()
    assert rgb[board].mean() < 0.8 * sky.mean()
    err = (f.depth_m - f.truth.depth_m)[board]
    assert np.isfinite(err).mean() > 0.8 and np.nanmedian(np.abs(err)) < 0.03   # registered, not shifted
    assert "rgb" not in textured_plane_frame.images          # align_to_rgb off: no colour image
