"""Structured-light cameras (PrimeSense principle): formula, matching, physics that must emerge, Pepper."""
from __future__ import annotations

import numpy as np
import pytest

import simsensors as ss
from simsensors.frame import Invalid
from simsensors.metrology import fit_plane_lsq
from simsensors.scene.camera import Intrinsics
from simsensors.scene.materials import Appearance, Material, register_material
from simsensors.sensors.structured_light import (CoverParams, XtionParams, cover_displacement,
                                                 depth_to_disparity, disparity_to_depth, load_pepper_cover,
                                                 match_pattern, quantise_disparity, reference_image,
                                                 register_depth)

SMALL = dict(width=160, height=120)          # 58 deg at 160 px: f = 144 px, f b = 10.8 px m

MIRROR = "zz_test_sl_mirror"


@pytest.fixture
def mirror_material():
    """A polished mirror for the specular-hole test, registered only while the test runs."""
    from simsensors.scene import materials
    a = Appearance("conductor", (1.0, 1.0, 1.0), eta=(1.5, 1.5, 1.5), k=(8.0, 8.0, 8.0))
    register_material(Material(MIRROR, visible=a, nir=a, source="test: smooth aluminium-like mirror"), replace=True)
    yield MIRROR
    materials._REGISTRY.pop(MIRROR, None)


def board_scene(d, material="matte_white", size=(1.6, 1.2), extra=""):
    return ss.scene_from_toml(f"""
name = "sl_board_{d}"
[[objects]]
kind = "board"
size_m = [{size[0]}, {size[1]}, 0.02]
position_m = [0.0, 0.0, {d + 0.01}]
material = "{material}"
{extra}
""")


# --------------------------------------------------------------------------------------------- formula
def test_disparity_depth_formula_and_round_trip():
    f, b, z0 = 577.3, 0.075, 1.5
    z = np.array([0.5, 1.0, 1.5, 2.0, 3.5])
    d = depth_to_disparity(z, f, b, z0)
    np.testing.assert_allclose(d, f * b * (1 / z - 1 / z0))
    assert d[2] == pytest.approx(0.0) and d[0] > 0 > d[-1]      # nearer than z0: positive shift
    np.testing.assert_allclose(disparity_to_depth(d, f, b, z0), z, rtol=1e-12)
    # a shift putting the surface beyond infinity gives NaN, NaN stays NaN
    assert np.isnan(disparity_to_depth(np.array([-f * b / z0 - 1.0, np.nan]), f, b, z0)).all()


def test_quantisation_steps_follow_z2_over_8fb():
    f, b, z0 = 577.3, 0.075, 1.5
    q = quantise_disparity([0.01, 0.07, 0.0625001, -0.19, 3.33])
    np.testing.assert_allclose(q, [0.0, 0.125, 0.125, -0.25, 3.375])
    assert np.all(np.abs(q * 8 - np.round(q * 8)) < 1e-12)
    for z in (1.0, 2.0, 3.0):
        d = quantise_disparity(depth_to_disparity(z, f, b, z0))
        step = disparity_to_depth(d - 0.125, f, b, z0) - disparity_to_depth(d, f, b, z0)
        assert step == pytest.approx(z * z / (8 * f * b), rel=0.03)
    # (1/8-pixel steps: about 2.9 mm at 1 m and 26 mm at 3 m for the Xtion)


# --------------------------------------------------------------------------------------------- matching
def test_match_pattern_recovers_the_shift_of_an_analytic_plane():
    """The observed image of a plane at z is the reference computed for z: the matcher must find
    d = f b (1/z - 1/z0), quantised to 1/8 pixel."""
    K = Intrinsics.from_fov(160, 120, 58.0)
    p = XtionParams(**SMALL)
    margin = 40
    ref = reference_image(K, p, margin)
    for z in (0.9, 1.5, 2.7):
        obs = reference_image(K, XtionParams(**SMALL, ref_distance_m=z), 0)
        m = match_pattern(obs, ref, -30, 30, 9, 8, margin)
        truth = depth_to_disparity(z, K.fx, p.baseline_m, p.ref_distance_m)
        d = m.disparity_px[np.isfinite(m.disparity_px)]
        assert d.size > 0.9 * (120 - 8) * (160 - 8)
        assert np.median(np.abs(d - truth)) < 0.15        # parabola peak bias (pixel locking) + 1/16 px rounding
        assert abs(np.mean(d - truth)) < 0.1
        assert np.all(np.abs(d * 8 - np.round(d * 8)) < 1e-9)
        assert np.mean(m.peak[np.isfinite(m.disparity_px)]) > 0.95


def test_cover_prism_shifts_disparity_by_its_size():
    K = Intrinsics.from_fov(160, 120, 58.0)
    dx, dy = cover_displacement(K, None)
    assert not dx.any() and not dy.any()
    dx, dy = cover_displacement(K, CoverParams(prism_px=0.5))     # 640-px units: 0.125 px at 160 px
    np.testing.assert_allclose(dx, 0.125, atol=1e-6)
    cov = CoverParams(amplitude_px=1.0, wavelength_px=100.0)
    dx, dy = cover_displacement(Intrinsics.from_fov(640, 480, 58.0), cov)
    assert np.hypot(dx, dy).max() == pytest.approx(1.0, abs=1e-3)   # radial ripple of 1 px
    with pytest.raises(ValueError, match="wavelength"):
        CoverParams(wavelength_px=0.0)


def test_register_depth_onto_colour_grid():
    Kd = Intrinsics(320, 240, 262.5, 262.5, 159.75, 119.75)
    Kc = Intrinsics(640, 480, 525.0, 525.0, 319.5, 239.5)
    d = np.full((240, 320), 2.0, np.float32)
    d[0, 0] = np.nan
    reg = register_depth(d, Kd, Kc)
    assert reg.shape == (480, 640)
    v, u = np.nonzero(np.isfinite(reg))
    assert np.all(u % 2 == 0) and np.all(v % 2 == 0)          # depth pixel (u, v) -> colour (2u, 2v)
    assert np.isfinite(reg).sum() == 320 * 240 - 1
    np.testing.assert_allclose(reg[np.isfinite(reg)], 2.0)


# --------------------------------------------------------------------------------------------- rendered
@pytest.fixture(scope="module")
def small_xtion():
    return ss.make_sensor("xtion", **SMALL)


def test_ir_radiometry(small_xtion):
    """Mitsuba's projector on a facing Lambertian plane: radiance = albedo x pattern / z^2 (mean over dots)."""
    from simsensors.render import render
    sc = board_scene(1.0)
    v = render(small_xtion.plan(sc, sc.T_world_cam, 0))["ir"]
    mean = float(v.radiance[20:100, 20:140].mean())
    assert mean == pytest.approx(0.8 * small_xtion.params.dot_fill / 1.0 ** 2, rel=0.05)


def test_xtion_plane_depth_and_frame_contract(small_xtion):
    f = small_xtion.capture(board_scene(1.2), seed=0)
    assert f.depth_m.shape == (120, 160) and f.depth_m.dtype == np.float32
    assert f.invalid_reason.dtype == np.uint16
    assert np.all(np.isnan(f.depth_m) == (f.invalid_reason != 0))
    board = f.truth.instance_id == 1
    valid = board & np.isfinite(f.depth_m)
    assert valid.sum() > 0.85 * board.sum()
    err = (f.depth_m - f.truth.depth_m)[valid]
    assert abs(np.median(err)) < 0.01
    assert np.percentile(np.abs(err), 90) < 0.04        # ~0.1 px disparity noise: 13 mm at 1.2 m, 160 px
    assert {"ir", "disparity_px", "ncc", "ir_reference"} <= set(f.images)


def test_shadow_lies_on_the_side_away_from_the_projector():
    extra = """
[[objects]]
kind = "box"
size_m = [0.2, 0.3, 0.1]
position_m = [0.0, 0.0, 0.8]
material = "matte_white"
"""
    sc = board_scene(2.0, size=(4.0, 3.0), extra=extra)
    for side in (+1, -1):
        f = ss.make_sensor("xtion", **SMALL, projector_side=side).capture(sc, seed=0)
        box = f.truth.instance_id == 2
        shadow = (f.invalid_reason & int(Invalid.SHADOW)) != 0
        assert shadow.sum() > 20
        assert np.all(np.isnan(f.depth_m[shadow]))
        cols_box = np.nonzero(box.any(axis=0))[0]
        cols_shadow = np.nonzero(shadow.any(axis=0))[0]
        # projector at +x (right): shadow left of the box, and the other way round
        if side > 0:
            assert np.median(cols_shadow) < cols_box.min()
        else:
            assert np.median(cols_shadow) > cols_box.max()
        # geometric width f b (1/z_box - 1/z_wall) px; the 9 x 9 window fills part of it from both sides
        K = f.intrinsics
        width = K.fx * 0.075 * (1 / 0.75 - 1 / 2.0)
        rows = np.nonzero(box.any(axis=1))[0]
        per_row = shadow[rows[len(rows) // 2 - 5:len(rows) // 2 + 5]].sum(axis=1)
        assert 0.4 * width < np.median(per_row) <= width + 1.0


def test_holes_on_dark_and_specular_surfaces_emerge(mirror_material):
    s = ss.make_sensor("xtion", **SMALL)
    white = s.capture(board_scene(3.5), seed=0)
    dark = s.capture(board_scene(3.5, material="pla_black"), seed=0)
    mirror = s.capture(board_scene(1.0, material=mirror_material), seed=0)

    def valid_share(f):
        m = f.truth.instance_id == 1
        return np.isfinite(f.depth_m[m]).mean()

    assert valid_share(white) > 0.9
    assert valid_share(dark) < 0.5 * valid_share(white)
    assert valid_share(mirror) < 0.5
    m = mirror.truth.instance_id == 1
    flags = mirror.invalid_reason[m & np.isnan(mirror.depth_m)]
    assert np.mean((flags & int(Invalid.LOW_CONFIDENCE | Invalid.SATURATED | Invalid.UNIQUENESS)) != 0) > 0.9


def test_capture_is_deterministic(small_xtion):
    sc = board_scene(1.5)
    a = small_xtion.capture(sc, seed=3)
    b = small_xtion.capture(sc, seed=3)
    c = small_xtion.capture(sc, seed=4)
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    np.testing.assert_array_equal(a.invalid_reason, b.invalid_reason)
    assert not np.array_equal(np.nan_to_num(a.images["ir"]), np.nan_to_num(c.images["ir"]))


def test_params_validation():
    with pytest.raises(ValueError, match="window_px"):
        ss.make_sensor("xtion", window_px=8)
    with pytest.raises(ValueError, match="unknown parameter"):
        ss.make_sensor("xtion", baseline=0.1)
    s = ss.make_sensor("xtion", cover={"amplitude_px": 0.5, "wavelength_px": 100.0})
    assert isinstance(s.params.cover, CoverParams)


# --------------------------------------------------------------------------------------------- Pepper
def _ripple_rms_mm(frame):
    """RMS of the smoothed (15 x 15 box, noise removed) depth error on the board after a plane fit."""
    import cv2
    board = (frame.truth.instance_id == 1) & np.isfinite(frame.depth_m)
    err = np.where(board, frame.depth_m - frame.truth.depth_m, 0.0).astype(np.float32)
    w = cv2.boxFilter(board.astype(np.float32), -1, (15, 15), normalize=False)
    s = cv2.boxFilter(err, -1, (15, 15), normalize=False)
    inner = board & (w > 150)
    sm = s[inner] / w[inner]
    v, u = np.nonzero(inner)
    A = np.stack([np.ones_like(u), u, v], axis=1).astype(float)
    res = sm - A @ np.linalg.lstsq(A, sm, rcond=None)[0]
    return 1e3 * float(np.sqrt(np.mean(res ** 2)))


@pytest.fixture(scope="module")
def pepper_frames():
    pep = ss.make_sensor("pepper_xtion")
    xt = ss.make_sensor("xtion")
    out = {}
    for d in (1.0, 3.0):
        sc = board_scene(d)
        out[d] = (pep.capture(sc, seed=0), xt.capture(sc, seed=0))
    return out


def test_pepper_geometry_registration_and_density(pepper_frames):
    f, _ = pepper_frames[1.0]
    K = f.intrinsics
    assert (K.width, K.height, K.fx, K.fy, K.cx, K.cy) == (320, 240, 262.5, 262.5, 159.75, 119.75)
    reg = f.images["depth_registered_m"]
    assert reg.shape == (480, 640)
    assert f.meta["colour_intrinsics"] == [525.0, 525.0, 319.5, 239.5, 640, 480]
    np.testing.assert_array_equal(reg[::2, ::2], f.depth_m)
    for d, (fr, _) in pepper_frames.items():
        roi = fr.images["colour_instance_id"] == 1
        dens = np.isfinite(fr.images["depth_registered_m"][roi]).mean()
        assert 0.20 <= dens <= 0.26, (d, dens)


def test_pepper_ripple_grows_with_distance_and_xtion_has_none(pepper_frames):
    cover = load_pepper_cover()
    assert not cover.is_zero, "pepper_cover.py missing: run tools/calibrate_pepper.py --out DIR --install"
    r1 = _ripple_rms_mm(pepper_frames[1.0][0])
    r3 = _ripple_rms_mm(pepper_frames[3.0][0])
    x3 = _ripple_rms_mm(pepper_frames[3.0][1])
    assert r3 > 4.0 * r1                 # ~z^2 growth (9x for the pure ripple)
    # the standalone Xtion on the same board: no ripple, only its smoothed noise (about 15 mm at 3 m). The bar
    # was 0.25 for the cover fitted to all of tables 1-3; the held-out fit (planarity at 1, 2, 3 m, issue 32)
    # gives a longer ripple (211 px, 0.86 px) whose smoothed RMS at 3 m is about 55 mm: ratio 0.26
    assert x3 < 0.33 * r3
    # the planarity of the Pepper board follows the published growth (12 mm at 1 m, 70 mm at 3 m)
    for d, lo, hi in ((1.0, 6.0, 25.0), (3.0, 40.0, 120.0)):
        f = pepper_frames[d][0]
        pts = f.points_m(mask=f.truth.instance_id == 1)
        assert lo < 1e3 * fit_plane_lsq(pts).rmse_m < hi


def test_pepper_no_cover_preset_is_flat(pepper_frames):
    f = ss.make_sensor("pepper_xtion", preset="no_cover").capture(board_scene(3.0), seed=0)
    f_cov = pepper_frames[3.0][0]                    # the default Pepper on board_scene(3.0), seed 0: the same view
    assert _ripple_rms_mm(f) < 0.25 * _ripple_rms_mm(f_cov)
