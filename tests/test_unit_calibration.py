"""Unit calibration as physics (issue 32, item 4): a stereo unit's baseline, focal length, principal point and
right-imager pitch as its calibration holds them, and the Xtion's reference distance and disparity offset,
each giving its depth error through the sensor's own disparity-to-depth chain; the defaults (a perfect unit)
leave every capture bit for bit as it was.

Each capture is small (160 px wide); the file takes about 40 s on two cores."""
from __future__ import annotations

import numpy as np
import pytest

import simsensors as ss
from conftest import flat_board, noise_texture_material
from simsensors.sensors.structured_light import disparity_to_depth as sl_disparity_to_depth

Z = 1.0
SIZES = {"d415": dict(width=320, height=180, num_disparities=64),
         "oak_d_lite": dict(width=160, height=120, num_disparities=48)}
STEREO_CALIB = {"calib_baseline_scale": 1.0, "calib_focal_scale": 1.0, "calib_cx_offset_px": 0.0,
                "calib_cy_offset_px": 0.0, "calib_right_pitch_deg": 0.0}
XTION_CALIB = {"calib_reference_distance_scale": 1.0, "calib_disparity_offset_px": 0.0}


@pytest.fixture(scope="module")
def textured():
    return noise_texture_material('test_unit_calibration_texture')


def _z(sensor):
    """The board's depth: 1 m, for the OAK-D-Lite (integer disparities) the depth of a whole level near it,
    so that the perfect unit reads the board without a quantisation bias."""
    if sensor != "oak_d_lite":
        return Z
    s = ss.make_sensor(sensor, **SIZES[sensor])
    fb = s.intrinsics.fx * s.params.baseline_m
    return fb / round(fb / Z)


def _scene(sensor, z, textured, size=(2.0, 1.5)):
    return flat_board(z, textured if sensor == "oak_d_lite" else "matte_white", size=size)


def _front(frame, scene, erode_px=3):
    """The board's front face (frame.truth.surface_id), its outline ring dropped, and the centre half only."""
    sid = next(s["surface_id"] for s in scene.objects[0].truth["surfaces"] if s["name"] == "front")
    m = frame.surface_mask(sid, erode_px=erode_px)
    H, W = m.shape
    box = np.zeros_like(m)
    box[H // 4: 3 * H // 4, W // 4: 3 * W // 4] = True
    return m & box


def _capture(sensor, textured, z=None, seed=0, size=(2.0, 1.5), **kw):
    sc = _scene(sensor, _z(sensor) if z is None else z, textured, size)
    return sc, ss.make_sensor(sensor, **SIZES[sensor], **kw).capture(sc, seed=seed)


# ------------------------------------------------------------------------------------------- defaults
@pytest.mark.parametrize("sensor", ["d415", "oak_d_lite"])
def test_stereo_defaults_are_a_perfect_unit_bit_for_bit(sensor, textured):
    s = ss.make_sensor(sensor, **SIZES[sensor])
    assert all(getattr(s.params, k) == v for k, v in STEREO_CALIB.items())
    assert s.device_intrinsics == s.intrinsics and s.device_baseline_m == s.params.baseline_m
    _, a = _capture(sensor, textured)
    _, b = _capture(sensor, textured, **STEREO_CALIB)
    assert np.array_equal(a.depth_m, b.depth_m, equal_nan=True)
    assert np.array_equal(a.invalid_reason, b.invalid_reason) and np.array_equal(a.provenance, b.provenance)
    assert a.intrinsics == b.intrinsics == s.intrinsics and "calibration" not in a.meta


def test_xtion_defaults_are_a_perfect_unit_bit_for_bit():
    sc = flat_board(1.2)
    a = ss.make_sensor("xtion", width=160, height=120).capture(sc, seed=0)
    b = ss.make_sensor("xtion", width=160, height=120, **XTION_CALIB).capture(sc, seed=0)
    assert np.array_equal(a.depth_m, b.depth_m, equal_nan=True)
    assert np.array_equal(a.invalid_reason, b.invalid_reason)


# ------------------------------------------------------------------------------------------- stereo
def _same_disparities_read_long(sensor, ratio):
    """The OAK-D-Lite converts its filtered disparity once, at the end: every pixel 1.05 x. The D415 converts
    to its 1 mm depth units before its filters (librealsense's disparity transform) and back after, so the
    rounding changes the filters' edge decisions a little: 1.05 x on the median, most pixels within 1 %."""
    if sensor == "oak_d_lite":
        assert np.allclose(ratio, 1.05, rtol=1e-6)
    else:
        assert np.median(ratio) == pytest.approx(1.05, abs=1e-3)
        assert np.mean(np.abs(ratio - 1.05) < 0.01) > 0.9


@pytest.mark.parametrize("sensor", ["d415", "oak_d_lite"])
def test_baseline_scale_reads_depth_long_and_scales_the_whole_cloud(sensor, textured):
    sc, perfect = _capture(sensor, textured)
    _, unit = _capture(sensor, textured, calib_baseline_scale=1.05)
    m = _front(perfect, sc) & perfect.valid & unit.valid
    assert m.sum() > 200
    # the same disparities (same seed), converted with 1.05 b: 5 % long
    _same_disparities_read_long(sensor, unit.depth_m[m] / perfect.depth_m[m])
    # against the truth: the mean over the board's front face reads 5 % long within the noise
    truth = float(np.mean(perfect.truth.depth_m[m]))
    assert np.mean(unit.depth_m[m]) / truth == pytest.approx(1.05, abs=0.01)
    assert np.mean(perfect.depth_m[m]) / truth == pytest.approx(1.0, abs=0.01)
    # the baseline scales the point cloud as a whole: lateral coordinates too
    pp, pu = perfect.points_m(mask=m), unit.points_m(mask=m)
    assert np.allclose(pu, 1.05 * pp, rtol=2e-3, atol=1e-4)


@pytest.mark.parametrize("sensor", ["d415", "oak_d_lite"])
def test_focal_scale_reads_depth_long_and_keeps_the_lateral_size(sensor, textured):
    """z' = (s_f f) b / d = s_f z; x' = (u - cx) z' / (s_f f) = x: the cloud is stretched along z only."""
    sc, perfect = _capture(sensor, textured)
    _, unit = _capture(sensor, textured, calib_focal_scale=1.05)
    assert unit.intrinsics.fx == pytest.approx(1.05 * perfect.intrinsics.fx)
    m = _front(perfect, sc) & perfect.valid & unit.valid
    _same_disparities_read_long(sensor, unit.depth_m[m] / perfect.depth_m[m])
    truth = float(np.mean(perfect.truth.depth_m[m]))
    assert np.mean(unit.depth_m[m]) / truth == pytest.approx(1.05, abs=0.01)
    pp, pu = perfect.points_m(mask=m), unit.points_m(mask=m)
    assert np.allclose(pu[:, :2], pp[:, :2], rtol=2e-3, atol=1e-4)
    # the truth's surfaces are still found with the true geometry
    assert _front(unit, sc).sum() == _front(perfect, sc).sum()


@pytest.mark.parametrize("sensor", ["d415", "oak_d_lite"])
def test_principal_point_offset_shifts_the_cloud_laterally_by_z_offset_over_f(sensor, textured):
    sc, perfect = _capture(sensor, textured)
    ox, oy = 4.0, -3.0
    _, unit = _capture(sensor, textured, calib_cx_offset_px=ox, calib_cy_offset_px=oy)
    assert np.array_equal(unit.depth_m, perfect.depth_m, equal_nan=True)     # the disparity is unchanged
    m = _front(perfect, sc) & perfect.valid
    pp, pu = perfect.points_m(mask=m), unit.points_m(mask=m)
    f = perfect.intrinsics.fx
    np.testing.assert_allclose(pu[:, 0] - pp[:, 0], -pp[:, 2] * ox / f, atol=1e-6)
    np.testing.assert_allclose(pu[:, 1] - pp[:, 1], -pp[:, 2] * oy / f, atol=1e-6)
    assert np.mean(pu[:, 0] - pp[:, 0]) == pytest.approx(-Z * ox / f, rel=0.02)


def test_principal_point_offset_moves_the_depth_registered_onto_the_colour_camera(textured):
    """The back-projection before the registration moves every point by -z ox / f, which the colour camera
    sees as a shift of ox * f_rgb / f pixels whatever the depth: the registered map of a board before a
    wall moves left by that much."""
    z = _z("oak_d_lite")
    sc = ss.scene_from_toml(f'''
name = "board_before_wall"
[[objects]]
kind = "board"
size_m = [0.5, 0.4, 0.02]
position_m = [0.0, 0.0, {z + 0.01}]
material = "{textured}"
[[objects]]
kind = "board"
size_m = [4.0, 3.0, 0.02]
position_m = [0.0, 0.0, {1.5 * z + 0.01}]
material = "{textured}"
[[lights]]
kind = "constant"
radiance = 0.3
''')
    kw = dict(SIZES["oak_d_lite"], align_to_rgb=True, rgb_width=160, rgb_height=120)
    perfect = ss.make_sensor("oak_d_lite", **kw).capture(sc, seed=0)
    unit = ss.make_sensor("oak_d_lite", calib_cx_offset_px=6.0, **kw).capture(sc, seed=0)
    shift = 6.0 * unit.intrinsics.fx / ss.make_sensor("oak_d_lite", **SIZES["oak_d_lite"]).intrinsics.fx

    def misfit(k):          # unit[:, u] against perfect[:, u + k], where both have depth
        a, b = unit.depth_m[:, 20:120], perfect.depth_m[:, 20 + k:120 + k]
        both = np.isfinite(a) & np.isfinite(b)
        return float(np.mean(np.abs(a - b)[both]))

    errs = [misfit(k) for k in range(0, 13)]
    assert int(np.argmin(errs)) == pytest.approx(shift, abs=1.0), errs
    assert errs[0] > 3 * min(errs), errs


@pytest.mark.parametrize("sensor", ["d415", "oak_d_lite"])
def test_right_imager_pitch_degrades_matching_monotonically(sensor, textured):
    """A pitch the rectification does not know moves the right image vertically (about f tan(angle)): the
    share of the board read within 2 % of the truth falls as the angle grows."""
    good = []
    for pitch in (0.0, 1.0, 2.0, 4.0):
        sc, f = _capture(sensor, textured, calib_right_pitch_deg=pitch)
        m = _front(f, sc)
        err = np.abs(f.depth_m[m] - f.truth.depth_m[m])
        good.append(float(np.mean(np.isfinite(err) & (err < 0.02 * Z))))
    assert all(a >= b for a, b in zip(good, good[1:])), good
    assert good[0] > 0.8 and good[-1] < good[0] - 0.3, good


# ------------------------------------------------------------------------------------------- Xtion
def _xtion(**kw):
    sc = flat_board(1.2)
    return ss.make_sensor("xtion", width=160, height=120, **kw).capture(sc, seed=0)


@pytest.mark.parametrize("kw", [{"calib_reference_distance_scale": 1.02}, {"calib_disparity_offset_px": -0.5},
                                {"calib_reference_distance_scale": 0.98, "calib_disparity_offset_px": 0.25}])
def test_xtion_reference_distance_and_disparity_offset_follow_the_triangulation(kw):
    """1/z' = 1/(s z0) + (d + delta)/(f b) = 1/z + (1/s - 1)/z0 + delta/(f b) (the module's own equation)."""
    perfect, unit = _xtion(), _xtion(**kw)
    p = ss.make_sensor("xtion", width=160, height=120).params
    s, delta = kw.get("calib_reference_distance_scale", 1.0), kw.get("calib_disparity_offset_px", 0.0)
    fb = ss.make_sensor("xtion", width=160, height=120).ir_intrinsics.fx * p.baseline_m
    m = (perfect.truth.instance_id == 1) & perfect.valid & unit.valid
    assert m.sum() > 0.5 * (perfect.truth.instance_id == 1).sum()
    # per pixel, from the perfect unit's own depth (same seed: the same measured shift)
    expect = 1.0 / (1.0 / perfect.depth_m[m].astype(np.float64) + (1.0 / s - 1.0) / p.ref_distance_m + delta / fb)
    np.testing.assert_allclose(unit.depth_m[m], expect, rtol=1e-5)
    # and on the mean against the truth: the analytic error of the board at its true depth, within the noise
    z = float(np.median(perfect.truth.depth_m[m]))
    z_pred = 1.0 / (1.0 / z + (1.0 / s - 1.0) / p.ref_distance_m + delta / fb)
    err_perfect = float(np.median(perfect.depth_m[m] - perfect.truth.depth_m[m]))
    assert float(np.median(unit.depth_m[m])) - z == pytest.approx(z_pred - z + err_perfect, abs=0.004)
    assert abs(z_pred - z) > 0.01                      # the effect is larger than the tolerance
    # the same conversion as the module's function
    assert sl_disparity_to_depth(fb * (1 / z - 1 / p.ref_distance_m) + delta, 160.0 / 160.0 * fb / p.baseline_m,
                                 p.baseline_m, s * p.ref_distance_m) == pytest.approx(z_pred, rel=1e-9)


def test_calibration_fields_are_refused_outside_their_rules():
    with pytest.raises(ValueError, match="calib_baseline_scale"):
        ss.make_sensor("d415", calib_baseline_scale=3.0)
    with pytest.raises(ValueError, match="calib_reference_distance_scale"):
        ss.make_sensor("xtion", calib_reference_distance_scale=0.1)
