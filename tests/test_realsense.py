"""D415 model: presets, min-Z, active matching on a textureless plane, depth noise ~ z^2, left band, determinism.

Small images (320 x 180, same FOV) keep these fast; the physics is resolution independent."""
import numpy as np
import pytest

import simsensors as ss
from conftest import flat_board
from simsensors.frame import Invalid

# 640 x 360 (same FOV) still resolves the dot pattern (pitch ~3 px); at 320 px the dots merge
SMALL = dict(width=640, height=360, num_disparities=64, block_size=7)


_plane = flat_board


def _roi(frame, frac=0.5):
    m = frame.truth.instance_id == 1
    H, W = m.shape
    roi = np.zeros_like(m)
    roi[int(H * (0.5 - frac / 2)):int(H * (0.5 + frac / 2)), int(W * (0.5 - frac / 2)):int(W * (0.5 + frac / 2))] = True
    return m & roi


def test_registry_and_presets():
    assert "d415" in ss.list_sensors()
    ha = ss.make_sensor("d415", preset="high_accuracy").params
    hd = ss.make_sensor("d415", preset="high_density").params
    df = ss.make_sensor("d415").params
    assert ha.uniqueness_ratio > df.uniqueness_ratio > hd.uniqueness_ratio
    assert ha.lr_max_diff_px < hd.lr_max_diff_px < df.lr_max_diff_px
    with pytest.raises(ValueError):
        ss.make_sensor("d415", preset="nope")
    s = ss.make_sensor("d415")
    assert s.intrinsics.width == 1280 and s.intrinsics.height == 720
    assert s.intrinsics.fov_x_deg == pytest.approx(65.0)
    assert 0.42 < s.min_depth_m < 0.46


def test_textureless_plane_active_matching_works():
    f = ss.make_sensor("d415", **SMALL).capture(_plane(1.0), seed=0)
    roi = _roi(f)
    err = (f.depth_m - f.truth.depth_m)[roi]
    assert np.isfinite(err).mean() > 0.95
    assert abs(np.nanmean(err)) < 0.01           # 1 % of distance
    assert {"ir_left", "ir_right", "disparity_px"} <= set(f.images)
    assert f.confidence is not None and f.confidence.shape == f.depth_m.shape


def test_projector_off_textureless_plane_fails():
    s = ss.make_sensor("d415", projector=False, hole_filling=False, **SMALL)
    f = s.capture(_plane(1.0), seed=0)
    err = (f.depth_m - f.truth.depth_m)[_roi(f)]
    good = np.isfinite(err) & (np.abs(err) < 0.02)
    assert good.mean() < 0.3


def test_min_z_plane_closer_than_search_range():
    s = ss.make_sensor("d415", hole_filling=False, **SMALL)
    z_min = s.min_depth_m
    near = s.capture(_plane(0.7 * z_min, size=(1.0, 0.8)), seed=0)
    err = (near.depth_m - near.truth.depth_m)[_roi(near)]
    assert (np.isfinite(err) & (np.abs(err) < 0.01)).mean() < 0.1
    far = s.capture(_plane(1.5 * z_min, size=(1.0, 0.8)), seed=0)
    err = (far.depth_m - far.truth.depth_m)[_roi(far)]
    assert (np.isfinite(err) & (np.abs(err) < 0.01)).mean() > 0.9


def test_left_band_without_overlap_emerges():
    s = ss.make_sensor("d415", hole_filling=False, spatial_filter=False, **SMALL)
    f = s.capture(_plane(1.0), seed=0)
    d_true = s.intrinsics.fx * 0.055 / 1.0          # ~27.6 px at 640 px width
    rows = slice(80, 280)
    band = f.invalid_reason[rows, : int(d_true) - 2]
    assert (~np.isfinite(f.depth_m[rows, : int(d_true) - 2])).mean() > 0.9
    assert ((band & int(Invalid.NO_OVERLAP)) > 0).mean() > 0.7
    assert np.isfinite(f.depth_m[rows, int(d_true) + 8: 400]).mean() > 0.95


def test_depth_noise_grows_with_square_of_distance():
    kw = dict(SMALL, spatial_filter=False, temporal_filter=False, hole_filling=False, auto_exposure=False,
              exposure_us=8000.0)
    s = ss.make_sensor("d415", **kw)
    std = []
    for z in (0.8, 1.6):
        f = s.capture(_plane(z), seed=0)
        e = (f.depth_m - f.truth.depth_m)[_roi(f)]
        std.append(np.nanstd(e))
    ratio = std[1] / std[0]
    assert 2.5 < ratio < 8.0, ratio           # z^2 -> 4 (shot noise adds a little at the far plane)


def test_deterministic_for_seed():
    # bit-for-bit equality for a seed (and a difference for another): independent of the image size, so a
    # quarter of SMALL's pixels
    s = ss.make_sensor("d415", width=320, height=180, num_disparities=32, block_size=7)
    sc = _plane(1.2)
    a = s.capture(sc, seed=3)
    b = s.capture(sc, seed=3)
    c = s.capture(sc, seed=4)
    assert np.array_equal(np.nan_to_num(a.depth_m, nan=-1), np.nan_to_num(b.depth_m, nan=-1))
    assert np.array_equal(a.images["ir_left"], b.images["ir_left"])
    assert not np.array_equal(a.images["ir_left"], c.images["ir_left"])


def _tilted_board(z_centre, angle_deg, size=(0.8, 0.6)):
    return ss.scene_from_toml(f'''
name = "tilted"
[[objects]]
kind = "board"
size_m = [{size[0]}, {size[1]}, 0.02]
position_m = [0.0, 0.0, {z_centre}]
rotation_deg = [0.0, {angle_deg}, 0.0]
material = "matte_white"
[[lights]]
kind = "constant"
radiance = 0.3
''')


def test_tilted_plane_crossing_min_z_is_invalid_not_wrong():
    """A 45 deg board at 0.5 m: its near part (down to 0.22 m) lies closer than min-Z, where the true match
    is outside the search. Those pixels must come out invalid (no far-reading garbage), the rest accurate.
    (Before the range-edge / speckle-scale fix: 6.5 % of the near part valid, 7 % of valid pixels > 3 % off.)"""
    s = ss.make_sensor("d415", hole_filling=False, **SMALL)
    f = s.capture(_tilted_board(0.5, 45.0), seed=0)
    board = f.truth.instance_id == 1
    z = f.truth.depth_m
    v = board & f.valid
    rel = np.abs(f.depth_m - z)[v] / z[v]
    assert v.sum() > 1000
    assert np.mean(rel > 0.03) < 0.002, np.mean(rel > 0.03)          # no wrong matches beyond a few px
    assert np.max(rel) < 0.1
    near = board & (z < 0.9 * s.min_depth_m)
    far = board & (z > 1.1 * s.min_depth_m)
    assert near.sum() > 1000 and far.sum() > 1000
    assert f.valid[near].mean() < 0.02                                 # too close: invalid
    assert f.valid[far].mean() > 0.8                                   # the rest: measured
    assert (f.invalid_reason[near & ~f.valid] > 0).all()               # and flagged


def test_hole_filled_pixels_are_marked():
    s = ss.make_sensor("d415", **SMALL)
    f = s.capture(_tilted_board(0.5, 45.0), seed=0)
    hf = f.images["hole_filled"]
    assert hf.shape == f.depth_m.shape and hf.dtype == bool
    board = f.truth.instance_id == 1
    near = board & (f.truth.depth_m < 0.9 * s.min_depth_m)
    assert hf[near].mean() > 0.9                                       # too-close part is filled, not measured
    assert not hf[~f.valid].any()


def _locking_spread(frame, fx):
    """Spread (max - min, px) of the median disparity error binned by the true disparity's fractional part
    on a tilted board: a pixel-locked matcher reads fractions near integers, i.e. terraces on any slope."""
    from simsensors.sensors.stereo import depth_to_disparity
    td = depth_to_disparity(frame.truth.depth_m, fx, 0.055)
    d = frame.images["disparity_px"]
    ok = np.isfinite(d) & np.isfinite(td) & (frame.truth.instance_id == 1)
    e = (d - td)[ok]
    ft = (td - np.floor(td))[ok]
    good = np.abs(e) < 1.0
    med = [np.median(e[good & (ft >= a) & (ft < a + 0.125)]) for a in np.arange(0.0, 1.0, 0.125)]
    return float(np.max(med) - np.min(med))


def test_no_pixel_locking_terraces_on_a_slope():
    """A 40 deg board at 0.9 m spans many disparities. With the aggregator's own fraction
    (``subpixel_ssd_step = 0``) the binned error swings by 0.33 px with the true fraction (terraces); the SSD
    fit brings it to 0.18 px at this 640 px width, where a dot is about one pixel (0.11 px at 1280 px, before
    the half-pixel gate of the fit). Tolerances: old > 0.25 px, new < 0.7 x old (seed 0)."""
    kw = dict(SMALL, spatial_filter=False, temporal_filter=False, hole_filling=False)
    sc = _tilted_board(0.9, 40.0)
    s = ss.make_sensor("d415", **kw)
    spread = _locking_spread(s.capture(sc, seed=0), s.intrinsics.fx)
    old = ss.make_sensor("d415", subpixel_ssd_step=0.0, subpixel_bits=4, sampler="independent", **kw)
    spread_old = _locking_spread(old.capture(sc, seed=0), old.intrinsics.fx)
    assert spread_old > 0.25, spread_old
    assert spread < 0.7 * spread_old, (spread, spread_old)


def test_projector_light_selection_weight_changes_noise_not_mean():
    """The renderer picks one light per sample; weighting the projector (98 % of the IR signal) cuts the
    light-selection noise of the pair without moving its mean (an unbiased estimator either way)."""
    from simsensors.render import render
    scene = _plane(1.0)

    def left(w, seed):
        s = ss.make_sensor("d415", width=320, height=180, projector_sampling_weight=w)
        req = s.plan(scene, scene.T_world_cam, seed)
        return np.asarray(render(req)["left"].radiance, np.float64)

    a1, b1 = left(1.0, 0), left(1.0, 1)
    a100, b100 = left(100.0, 0), left(100.0, 1)
    c = (slice(45, 135), slice(80, 240))
    assert np.mean(a100[c]) == pytest.approx(np.mean(a1[c]), rel=0.03)
    noise1 = np.std((a1 - b1)[c]) / np.mean(a1[c])
    noise100 = np.std((a100 - b100)[c]) / np.mean(a100[c])
    assert noise100 < 0.7 * noise1


def test_laser_speckle_adds_depth_noise_and_differs_between_imagers():
    """The projector is a laser: each imager sees its own speckle on the dots, so the pair disagrees more and
    the depth gets noisier; contrast 0 switches it off. Fixed seed; tolerance: 1.3x more depth noise at
    contrast 1 (fully developed speckle) than at 0 (measured 11.1 / 6.7 mm = 1.64x, seeds 0 and 1 alike)."""
    kw = dict(SMALL, spatial_filter=False, temporal_filter=False, hole_filling=False, auto_exposure=False,
              exposure_us=8000.0)
    sc = _plane(1.0)
    std = {}
    for c in (0.0, 1.0):
        s = ss.make_sensor("d415", speckle_contrast=c, **kw)
        f = s.capture(sc, seed=0)
        std[c] = np.nanstd((f.depth_m - f.truth.depth_m)[_roi(f)])
        if c:
            spk_l, spk_r = s.speckle((360, 640), 0)
            assert spk_l.std() == pytest.approx(c, rel=0.05)
            assert abs(np.corrcoef(spk_l.ravel(), spk_r.ravel())[0, 1]) < 0.02
            assert np.array_equal(spk_l, s.speckle((360, 640), 0)[0])           # fixed for the capture's seed
    assert std[1.0] > 1.3 * std[0.0], std
    assert ss.make_sensor("d415", projector=False).speckle((4, 4), 0) == (None, None)


@pytest.mark.slow
def test_subpixel_rms_meets_intels_figure_when_converged():
    """Calibration check (tools/d415_subpixel_rms.py): the study board at 1 m made of opaque wall paint
    (Intel's figure is for a plain flat target; the study's wood is translucent), 1280 x 720, 64 spp, raw
    depth, central 20 % ROI gives about Intel's 0.08 px subpixel RMS (librealsense issue 3904). Measured
    0.081 px at the default contrast 0.15 (seed 0); tolerance 0.065-0.10 px for one seed. At 4 spp the render
    adds its dot-coverage noise."""
    import copy

    from simsensors.metrology.measures import subpixel_rms
    from simsensors.scene.studies import board_scene
    d = copy.deepcopy(board_scene(1000, 0))
    d["objects"][0]["material"] = "wall_paint"
    d["name"] = "board_wall_paint_1000mm"
    s = ss.make_sensor("d415", spp=64, spatial_filter=False, temporal_filter=False, hole_filling=False)
    f = s.capture(ss.scene_from_dict(d), seed=0)
    q = subpixel_rms(f.depth_m, s.intrinsics.fx, s.params.baseline_m, 0.2)
    assert 0.065 < q["subpixel_rms_px"] < 0.10, q
