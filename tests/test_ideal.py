import math

import numpy as np
import pytest

import simsensors as ss


def test_list_and_make_sensor_errors():
    assert ss.list_sensors()[0] == "ideal"
    with pytest.raises(ValueError, match="unknown sensor 'nope'; available: ideal"):
        ss.make_sensor("nope")
    with pytest.raises(ValueError, match="unknown parameter"):
        ss.make_sensor("ideal", widht=10)
    with pytest.raises(ValueError, match="no preset"):
        ss.make_sensor("ideal", preset="fast")


def test_parameter_of_the_wrong_type_is_refused_by_every_sensor():
    """A string "false" for a bool parameter used to be truthy and left the feature on without a word."""
    import dataclasses

    checked = 0
    for name in ss.list_sensors():
        cls = ss.sensors.sensor_class(name)
        for f in dataclasses.fields(cls.Params):
            d = f.default
            if isinstance(d, bool):
                wrong = "false"
            elif isinstance(d, int):
                wrong = d + 0.5
            elif isinstance(d, float):
                wrong = "1.0"
            else:
                continue
            with pytest.raises(ValueError, match=f"{name}.*wrong type.*{f.name}="):
                ss.make_sensor(name, **{f.name: wrong})
            checked += 1
        # the right types still pass (an int where a float is expected too: the default's own value as an int, so
        # the configuration stays one the sensor accepts)
        floats = [f for f in dataclasses.fields(cls.Params)
                  if type(f.default) is float and math.isfinite(f.default) and f.default == int(f.default)
                  and f.default != 0]
        if floats:
            ss.make_sensor(name, **{floats[0].name: int(floats[0].default)})
    assert checked > 50
    # None where the annotation allows it (``fx: float | None``: intrinsics from the field of view)
    assert ss.make_sensor("pepper_xtion", fx=None, fy=None, cx=None, cy=None).params.fx is None
    with pytest.raises(ValueError, match="spp=None"):
        ss.make_sensor("d415", spp=None)


@pytest.mark.parametrize("name, params, field", [
    ("ideal", {"width": 0}, "width"), ("ideal", {"fov_x_deg": 0.0}, "fov_x_deg"),
    ("ideal", {"fov_y_deg": 200.0}, "fov_y_deg"), ("ideal", {"max_range_m": float("nan")}, "max_range_m"),
    ("ideal", {"min_range_m": 5.0, "max_range_m": 1.0}, "min_range_m"),
    ("basler_tof", {"width": -3}, "width"), ("basler_tof", {"max_range_m": -1.0}, "max_range_m"),
    ("d415", {"spp": 0}, "spp"), ("d415", {"rgb_spp": 0}, "rgb_spp"),
    ("d415", {"max_range_m": float("inf")}, "max_range_m"),
    ("d415", {"confidence_threshold": -5.0}, "confidence_threshold"),
    ("oak_d_lite", {"baseline_m": 0.0}, "baseline_m"), ("oak_d_lite", {"width": 0}, "width"),
    ("xtion", {"baseline_m": 0.0}, "baseline_m"), ("pepper_xtion", {"fx": -3.0}, "fx"),
    ("monocular", {"width": 0}, "width"),
])
def test_out_of_range_parameters_are_refused_when_the_sensor_is_made(name, params, field):
    """Values no device can have used to be accepted and failed (or rendered nothing) only at capture."""
    with pytest.raises(ValueError, match=f"sensor '{name}'.*{field}"):
        ss.make_sensor(name, **params)


_SMALL_D415 = dict(width=128, height=72, num_disparities=32, rgb_width=128, rgb_height=72)


@pytest.mark.parametrize("name, params, field", [
    # without the checks these would render first and fail in the matcher (block size, cost, census window),
    # in the renderer (band, integrator, sampler), with a ZeroDivisionError or a numpy error (gain, dot pitch,
    # offsets, seeds, frequency), or give 0 % valid depth without a word (negative gain, responsivity, full
    # well, reversed exposure limits)
    ("d415", {"block_size": 8}, "block_size"), ("d415", {"matcher_cost": "foo"}, "cost"),
    ("d415", {"band": "uv"}, "band"), ("d415", {"integrator": "foo"}, "integrator"),
    ("d415", {"sampler": "foo"}, "sampler"), ("d415", {"gain": 0.0}, "gain"), ("d415", {"gain": -16.0}, "gain"),
    ("d415", {"dot_pitch_deg": 0.0}, "dot_pitch_deg"), ("d415", {"exposure_limits_us": "auto"}, "exposure_limits_us"),
    ("d415", {"exposure_limits_us": (33000.0, 20.0)}, "exposure_limits_us"),
    ("d415", {"projector_offset_m": (0.0275, 0.0)}, "projector_offset_m"),
    ("d415", {"pattern_seed": -1}, "pattern_seed"),
    ("d415", {"hole_filling_mode": 7}, "hole_filling_mode"), ("d415", {"responsivity_e": -0.33}, "responsivity_e"),
    ("d415", {"spatial_alpha": -1.0}, "spatial_alpha"), ("d415", {"read_noise_e": -2.5}, "read_noise_e"),
    ("d415", {"speckle_contrast": -1.0}, "speckle_contrast"), ("d415", {"depth_units_m": 0.0}, "depth_units_m"),
    ("d415", {"temporal_alpha": 5.0}, "temporal_alpha"), ("d415", {"adc_bits": 64}, "adc_bits"),
    ("basler_tof", {"scatter_sigma_frac": 0.0}, "scatter_sigma_frac"),
    ("basler_tof", {"led_half_power_deg": 90.0}, "led_half_power_deg"),
    ("basler_tof", {"exposure_min_ms": 5.0, "exposure_max_ms": 4.0}, "exposure_min_ms"),
    ("basler_tof", {"cw_freq_mhz": 0.0, "scheme": "cw"}, "cw_freq_mhz"),
    ("basler_tof", {"led_bank_size_m": "big"}, "led_bank_size_m"),
    ("basler_tof", {"led_bank_size_m": (-0.01, 0.04)}, "led_bank_size_m"),
    ("basler_tof", {"auto_exposure_percentile": 150.0}, "auto_exposure_percentile"),
    ("basler_tof", {"rr_survival": 2.0}, "rr_survival"),
    ("basler_tof", {"indirect_fraction": -1.0}, "indirect_fraction"),
    ("basler_tof", {"full_well_e": 0.0}, "full_well_e"), ("basler_tof", {"read_noise_e": -30.0}, "read_noise_e"),
    ("oak_d_lite", {"census_window": (6, 8)}, "census_window"), ("oak_d_lite", {"gain": 0.0}, "gain"),
    ("xtion", {"dot_fill": 2.0}, "dot_fill"), ("xtion", {"min_ncc": 5.0}, "min_ncc"),
    ("xtion", {"ref_distance_m": -1.5}, "ref_distance_m"),
])
def test_settings_the_processing_would_refuse_are_refused_when_the_sensor_is_made(name, params, field):
    extra = {k: v for k, v in _SMALL_D415.items() if k not in params} if name == "d415" else {}
    with pytest.raises(ValueError, match=f"sensor '{name}'.*{field}"):
        ss.make_sensor(name, **extra, **params)
    # the sensor at sound values is accepted (the check is on the value, not the name)
    ss.make_sensor(name, **(_SMALL_D415 if name == "d415" else {}))


def test_legitimate_edge_values_are_accepted():
    """Values at the edge of a rule that a user may want: a pinned exposure, a dark projector, filters off,
    no read noise, a matcher as wide as its disparity range."""
    ss.make_sensor("basler_tof", exposure_min_ms=5.0, exposure_max_ms=5.0)
    ss.make_sensor("d415", projector_power_w=0.0, projector=False)
    ss.make_sensor("d415", projector_power_w=0.0, speckle_contrast=0.0, read_noise_e=0.0, spatial_alpha=0.0,
                   temporal_persistence=0, uniqueness_ratio=100.0, adc_bits=16, hole_filling_mode=2)
    ss.make_sensor("d415", width=96, height=54, rgb_width=96, rgb_height=54)       # narrower than 128 disparities


def test_capture_refuses_a_seed_that_is_not_a_whole_number(demo_scene):
    s = ss.make_sensor("ideal", width=32, height=24)
    for bad in (-1, 1.7, "7", True, None, float("nan"), 2 ** 63):
        with pytest.raises(ValueError, match="seed must be a whole number"):
            s.capture(demo_scene, seed=bad)
    with pytest.raises(TypeError, match="scene must be a Scene"):
        s.capture("board_demo")
    assert s.capture(demo_scene, seed=np.int64(3)).seed == 3


def test_points_refuse_a_mask_of_another_shape(ideal_frame):
    f = ideal_frame
    with pytest.raises(ValueError, match="mask has shape"):
        f.points_m(mask=[[True]])         # used to broadcast silently
    assert len(f.points_m(mask=np.ones(f.depth_m.shape, bool))) == np.count_nonzero(f.valid)


def test_every_default_and_preset_passes_the_range_checks():
    for name in ss.list_sensors():
        cls = ss.sensors.sensor_class(name)
        for preset in [None, *sorted(cls.presets)]:
            ss.make_sensor(name, preset=preset)
    assert ss.make_sensor("ideal").params.max_range_m == float("inf")     # an infinite default stays allowed


def test_capture_refuses_a_pose_that_is_not_rigid(demo_scene):
    s = ss.make_sensor("ideal", width=32, height=24)
    T = np.array(demo_scene.T_world_cam, float)
    scaled = T.copy()
    scaled[:3, :3] *= 2.0
    for bad, why in ((np.full((4, 4), np.nan), "finite"), (scaled, "orthonormal"), (T[:3], "4x4")):
        with pytest.raises(ValueError, match=f"not a rigid camera pose.*{why}"):
            s.capture(demo_scene, pose=bad)
    inside = T.copy()
    inside[:3, 3] = demo_scene.objects[0].position_m        # at an object's centre: it sees the inside
    with pytest.raises(ValueError, match="is inside object 0"):
        s.capture(demo_scene, pose=inside)
    assert s.capture(demo_scene, pose=T).valid.any()


def test_save_points_of_a_frame_without_valid_points(ideal_frame, tmp_path):
    import open3d as o3d
    f = ideal_frame
    empty = type(f)(np.full_like(f.depth_m, np.nan), np.ones_like(f.invalid_reason), f.intrinsics, f.T_world_cam,
                    f.truth)
    for suffix in (".ply", ".pcd"):
        p = empty.save_points(tmp_path / f"e{suffix}")
        assert p.is_file() and len(o3d.io.read_point_cloud(str(p)).points) == 0
    assert not list(tmp_path.glob(".*"))


def test_ideal_measurement_equals_truth(ideal_frame):
    f = ideal_frame
    np.testing.assert_array_equal(f.depth_m, f.truth.depth_m)
    assert f.depth_m.dtype == np.float32 and f.invalid_reason.dtype == np.uint16
    assert f.truth.instance_id.dtype == np.int32
    assert f.T_world_cam.shape == (4, 4)
    assert f.intrinsics.K.shape == (3, 3)


def test_explicit_intrinsics_and_range_limits(demo_scene):
    s = ss.make_sensor("ideal", width=320, height=240, fx=262.5, fy=262.5, cx=159.75, cy=119.75,
                       max_range_m=0.9)
    f = s.capture(demo_scene)
    assert f.depth_m.shape == (240, 320)
    far = np.isfinite(f.truth.depth_m) & (f.truth.depth_m > 0.9)
    assert far.any() and np.isnan(f.depth_m[far]).all()
    assert (f.invalid_reason[far] & int(ss.Invalid.OUT_OF_RANGE)).all()


def test_points_and_open3d_and_pose(demo_scene, ideal_frame, tmp_path):
    f = ideal_frame
    p = f.points_m()
    assert p.shape == (np.isfinite(f.depth_m).sum(), 3)
    pc = f.to_open3d()
    assert len(pc.points) == len(p)
    # world points of a moved camera land on the same surface
    T = np.eye(4)
    T[:3, 3] = [0.02, 0.0, -0.1]
    f2 = ss.make_sensor("ideal", width=320, height=240).capture(demo_scene, pose=T)
    sph = f2.truth.instance_id == 2
    pw = f2.points_m("world", mask=sph)
    r = np.linalg.norm(pw - np.array([0.05, 0.02, 0.6]), axis=1)
    assert np.max(np.abs(r - 0.015)) < 1e-5
    import open3d as o3d
    for ext in ("ply", "pcd"):
        out = f.save_points(tmp_path / f"c.{ext}")
        back = o3d.io.read_point_cloud(str(out))
        assert len(back.points) == len(p)
    with pytest.raises(ValueError, match=".ply or .pcd"):
        f.save_points(tmp_path / "c.xyz")


def test_capture_deterministic(demo_scene):
    s = ss.make_sensor("ideal", width=160, height=120, rgb=True, rgb_spp=4)
    a, b = s.capture(demo_scene, seed=3), s.capture(demo_scene, seed=3)
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    np.testing.assert_array_equal(a.images["rgb"], b.images["rgb"])


def test_rgb_image_is_denoised_like_the_cameras_colour_images(demo_scene):
    """The ideal sensor's colour image goes through the renderer's Monte Carlo denoiser by default (as the
    D415's and the OAK-D-Lite's colour images do), so a colour ROI of the ideal is cut from the same kind of
    image; ``rgb_denoise=False`` gives the raw path trace. Against a 256 spp reference at 4 spp (measured:
    raw 5.7 %, denoised 0.9 % mean error), same mean."""
    ref = ss.make_sensor("ideal", width=160, height=120, rgb=True, rgb_spp=256, rgb_denoise=False) \
        .capture(demo_scene, seed=1).images["rgb"].astype(float)
    m = ref.mean(axis=-1) > 0.02
    err, rgb = {}, {}
    for dn in (False, True):
        rgb[dn] = ss.make_sensor("ideal", width=160, height=120, rgb=True, rgb_spp=4, rgb_denoise=dn) \
            .capture(demo_scene, seed=2).images["rgb"]
        img = rgb[dn].astype(float)
        err[dn] = np.abs(img - ref)[m].mean() / ref[m].mean()
        assert img[m].mean() == pytest.approx(ref[m].mean(), rel=0.02)
    assert err[True] < 0.4 * err[False], err
    # the default is the denoised image (the rgb_denoise=True capture of the loop, not captured again)
    np.testing.assert_array_equal(
        ss.make_sensor("ideal", width=160, height=120, rgb=True, rgb_spp=4).capture(demo_scene, seed=2).images["rgb"],
        rgb[True])
