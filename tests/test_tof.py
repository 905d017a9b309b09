"""Basler ToF model: light-transport integrator and camera, against analytic expectations and statistics.

Small images (160 x 120, 57 deg FOV) and few samples keep the default tests fast; the study-scene checks
are marked slow.
"""
import math

import numpy as np
import pytest

import simsensors as ss
from simsensors.render import Imager, RenderRequest, render
from simsensors.render.tof import C_M_PER_NS, gate_response
from simsensors.scene import Intrinsics
from simsensors.scene.materials import Appearance, Material, register_material

W, H = 160, 120
SMALL = {"width": W, "height": H, "spp": 8}
FIXED = {"exposure_auto": False, "exposure_ms": 10.0}


def _wall(z_m=1.0, material="matte_white", lights=()):
    # centred 13 mm off the axis: a pixel-centre ray exactly along the diagonal of the box's front face can
    # slip between its two triangles and hit the back face (truth glitch of exactly symmetric set-ups)
    return ss.scene_from_dict({"name": "wall", "lights": list(lights), "objects": [
        {"kind": "board", "size_m": [6.0, 6.0, 0.02], "position_m": [0.013, 0.007, z_m + 0.01],
         "material": material}]})


def _centre(a, half_w=40, half_h=30):
    return a[H // 2 - half_h:H // 2 + half_h, W // 2 - half_w:W // 2 + half_w]


# ------------------------------------------------------------------------------------------ integrator
def test_gate_response_splits_a_pulse_linearly_between_two_gates():
    T = 40.0
    tau = np.linspace(0.0, T, 9)
    g0, g1 = gate_response(tau, T, 0.0, T), gate_response(tau, T, T, T)
    assert np.allclose(g0 + g1, 1.0)
    assert np.allclose(g1, tau / T)                       # ratio = delay / pulse width
    assert gate_response(1.5 * T, T, 0.0, T) == 0.0       # beyond the window nothing falls in gate 0


def test_integrator_matches_lambertian_radiometry_and_path_length():
    scene = _wall(1.0)
    K = Intrinsics.from_fov(W, H, 57.0)
    leds = ({"centre_m": (-0.035, 0.0, 0.0), "size_m": (0.01, 0.01), "intensity_w_sr": 0.5},
            {"centre_m": (0.035, 0.0, 0.0), "size_m": (0.01, 0.01), "intensity_w_sr": 0.5})
    im = Imager("tof", K, scene.T_world_cam, band="nir", channels=("range", "tof"), spp=16, integrator="tof",
                integrator_params={"max_depth": 1, "leds": leds, "profile_exponent": 1.0})
    v = render(RenderRequest(scene, (im,), use_scene_lights=False, seed=1))["tof"]
    # centre pixel: radiance = rho / pi * sum_b I0 cos(theta_b) cos(theta_i) / d_b^2 with the banks at +-35 mm
    d2 = 1.0 + 0.035 ** 2
    cos = 1.0 / math.sqrt(d2)
    expected = 0.8 / math.pi * 2 * 0.5 * cos * cos / d2
    amp = v.extra["amplitude"][H // 2 - 1:H // 2 + 1, W // 2 - 1:W // 2 + 1].mean()
    assert amp == pytest.approx(expected, rel=0.01)
    # the mean optical path is camera -> wall -> LED bank; half of it is the range plus the bank offset term
    # (pixel-area mean range ``hit_range`` instead of the pixel-centre truth: same footprint)
    half_path = v.extra["pathlen_w"] / v.extra["amplitude"] / 2
    offset = (math.sqrt(1.0 + 0.035 ** 2) - 1.0) / 2
    err = _centre(half_path - v.extra["hit_range"])
    assert np.abs(err - offset).max() < 0.6e-3
    assert np.abs(_centre(v.extra["hit_range"] - v.range_m)).max() < 1e-3
    # a plane cannot light itself: no indirect light at all
    assert np.all(v.extra["indirect_amplitude"] == 0)


def test_mirror_sphere_shows_the_led_glint_through_bsdf_sampling():
    register_material(Material("test_mirror", visible=Appearance("conductor", eta=(0.2,) * 3, k=(3.9,) * 3),
                               nir=Appearance("conductor", eta=(0.2,) * 3, k=(3.9,) * 3), source="test"), replace=True)
    scene = ss.scene_from_dict({"name": "mirror", "lights": [], "objects": [
        {"kind": "sphere", "radius_m": 0.05, "position_m": [0.0, 0.0, 0.5], "material": "test_mirror"}]})
    K = Intrinsics.from_fov(W, H, 57.0)
    im = Imager("tof", K, scene.T_world_cam, band="nir", channels=("instance", "tof"), spp=32, integrator="tof",
                integrator_params={"max_depth": 2})
    v = render(RenderRequest(scene, (im,), use_scene_lights=False, seed=0))["tof"]
    amp = v.extra["amplitude"]
    sph = v.instance_id == 1
    # a smooth conductor returns light only where it mirrors an LED bank: a small bright glint, dark elsewhere
    glint = amp > 0
    assert 0 < glint.sum() < 0.25 * sph.sum()
    assert glint[H // 2 - 3:H // 2 + 3, W // 2 - 6:W // 2 + 6].any()


# ------------------------------------------------------------------------------------------ camera
@pytest.fixture(scope="module")
def wall_raw():
    s = ss.make_sensor("basler_tof", preset="direct_only", spatial_filter=False, temporal_filter=False,
                       **SMALL, **FIXED)
    return s, s.capture(_wall(1.0), seed=0)


def test_matte_wall_at_1m_no_bias_and_predicted_noise(wall_raw):
    s, f = wall_raw
    err = _centre(f.depth_m - f.truth.depth_m)
    assert np.isfinite(err).all()
    # noise predicted from the measured amplitude (shot + read noise propagated through the depth formula)
    p = s.params
    amp = _centre(f.images["amplitude_e"])
    rng_m = _centre(f.truth.range_m)
    sigma_range = s._predicted_sigma_m(amp, np.zeros_like(amp), rng_m)
    cos = _centre(f.truth.depth_m / f.truth.range_m)
    z = err / (sigma_range * cos)
    assert np.std(z) == pytest.approx(1.0, abs=0.06)
    # a white wall at 1 m returns tens of thousands of electrons: raw noise of the order of 1-3 cm
    assert 0.005 < np.std(err) < 0.04
    # mean bias: consistent with zero within 3 standard errors plus 1 mm (LED offset, stray light)
    n = err.size
    assert abs(np.mean(err)) < 3 * np.std(err) / math.sqrt(n) + 1e-3
    assert f.meta["tof"]["scheme"] == "pulsed"
    assert f.meta["tof"]["unambiguous_range_m"] == pytest.approx(13.32)
    assert p.pulse_ns == pytest.approx(2 * 13.32 / C_M_PER_NS)


def test_temporal_and_spatial_filters_reduce_the_noise(wall_raw):
    _, f_raw = wall_raw
    s = ss.make_sensor("basler_tof", preset="direct_only", **SMALL, **FIXED)
    f = s.capture(_wall(1.0), seed=0)
    e_raw = np.std(_centre(f_raw.depth_m - f_raw.truth.depth_m))
    e = np.std(_centre(f.depth_m - f.truth.depth_m))
    vt = s.temporal_variance_factor()
    assert vt == pytest.approx((1 - 190 / 256) / (1 + 190 / 256))
    # temporal alone: sqrt(vt) = 0.38; the 3 x 3 spatial filter takes it down further
    assert e < 0.9 * math.sqrt(vt) * e_raw
    assert abs(np.mean(_centre(f.depth_m - f.truth.depth_m))) < 1.5e-3


def test_mixed_pixels_at_a_foreground_edge_lie_between_foreground_and_background():
    scene = ss.scene_from_dict({"name": "edge", "lights": [], "objects": [
        {"kind": "board", "size_m": [6.0, 6.0, 0.02], "position_m": [0.0, 0.0, 1.51], "material": "matte_white"},
        {"kind": "board", "size_m": [1.0, 2.0, 0.02], "position_m": [-0.5, 0.0, 0.76], "material": "matte_white"}]})
    f = ss.make_sensor("basler_tof", **SMALL, **FIXED).capture(scene, seed=0)
    inst = f.truth.instance_id
    edge = np.zeros_like(inst, bool)
    edge[:, 1:] |= inst[:, 1:] != inst[:, :-1]
    edge[:, :-1] |= inst[:, :-1] != inst[:, 1:]
    rows = slice(20, H - 20)                     # away from the board's top/bottom ends
    fg_z, bg_z = 0.75, 1.5
    d = f.depth_m[rows][edge[rows]]
    d = d[np.isfinite(d)]
    assert d.size >= 100
    between = (d > fg_z + 0.1 * (bg_z - fg_z)) & (d < bg_z - 0.1 * (bg_z - fg_z))
    assert between.mean() > 0.3                  # flying pixels: neither surface
    assert np.all((d > fg_z - 0.05) & (d < bg_z + 0.1))
    # away from the edge nothing lies in between
    far = np.ones_like(edge)
    for k in range(1, 4):
        far[:, k:] &= ~edge[:, :-k]
        far[:, :-k] &= ~edge[:, k:]
    far &= ~edge
    dfar = f.depth_m[rows][far[rows]]
    dfar = dfar[np.isfinite(dfar)]
    mid = (dfar > fg_z + 0.1 * (bg_z - fg_z)) & (dfar < bg_z - 0.1 * (bg_z - fg_z))
    assert dfar.size > 5000 and mid.mean() < 0.002


def _corner():
    return ss.scene_from_dict({"name": "corner", "lights": [], "objects": [
        {"kind": "board", "size_m": [1.5, 2.0, 0.02], "position_m": [-0.5, 0.0, 1.7], "rotation_deg": [0, -45, 0],
         "material": "matte_white"},
        {"kind": "board", "size_m": [1.5, 2.0, 0.02], "position_m": [0.5, 0.0, 1.7], "rotation_deg": [0, 45, 0],
         "material": "matte_white"}]})


def test_multipath_changes_depth_only_where_light_can_interreflect():
    kw = dict(SMALL, **FIXED)
    one, three = (ss.make_sensor("basler_tof", max_bounces=b, **kw) for b in (1, 3))
    # a single plane cannot send light to itself: identical frames
    wall = _wall(1.0)
    fa, fb = one.capture(wall, seed=5), three.capture(wall, seed=5)
    both = fa.valid & fb.valid
    assert both.mean() > 0.95
    assert np.max(np.abs(fa.depth_m - fb.depth_m)[both]) < 1e-4
    # a concave corner: the walls light each other, paths get longer, depth grows
    corner = _corner()
    fa, fb = one.capture(corner, seed=5), three.capture(corner, seed=5)
    both = fa.valid & fb.valid & (fa.truth.instance_id > 0)
    delta = (fb.depth_m - fa.depth_m)[both]
    assert np.mean(delta) > 0.01
    assert np.percentile(delta, 10) > 0.0          # multipath only lengthens the measured distance


def _board_in_room(closed: bool):
    # a 0.8 x 0.6 m board at 2 m; "closed": inside a 6 x 2.6 m room (floor, ceiling, side and back walls),
    # open behind the camera - the study room of simsensors.scene.studies (white walls, albedo 0.8)
    objs = [{"kind": "board", "size_m": [0.8, 0.6, 0.018], "position_m": [0.013, 0.007, 2.009],
             "material": "matte_white"}]
    if closed:
        objs += [{"kind": "box", "size_m": [6.0, 0.02, 7.0], "position_m": [0.0, y, 2.0], "material": "matte_white"}
                 for y in (1.01, -1.61)]
        objs += [{"kind": "box", "size_m": [0.1, 2.6, 7.0], "position_m": [x, -0.3, 2.0], "material": "matte_white"}
                 for x in (-3.05, 3.05)]
        objs += [{"kind": "box", "size_m": [6.0, 2.6, 0.1], "position_m": [0.0, -0.3, 5.55], "material": "matte_white"}]
    return ss.scene_from_dict({"name": "room", "lights": [], "objects": objs})


def test_a_closed_room_lengthens_a_small_boards_distance_by_multipath():
    # LED light that misses the board reaches the walls and comes back to the board on longer paths;
    # alone in the open, a plane cannot send light to itself (lens stray light off: it would mix the
    # walls' own returns into the board's pixels even with one-bounce transport)
    kw = {**SMALL, **FIXED, "exposure_ms": 30.0, "scatter_fraction": 0.0}
    bias = {}
    for closed in (False, True):
        for b in (1, 3, 6):
            sc = _board_in_room(closed)
            f = ss.make_sensor("basler_tof", max_bounces=b, **kw).capture(sc, seed=3)
            m = (f.truth.instance_id == sc.objects[0].instance_id) & f.valid
            m &= ~_grow_edge(f.truth.instance_id == sc.objects[0].instance_id)   # skip mixed edge pixels
            assert m.sum() > 300
            bias[(closed, b)] = float(np.mean((f.depth_m - f.truth.depth_m)[m]))
    # open scene: no multipath at any depth (shot noise only, 8 spp at 160 x 120)
    assert abs(bias[(False, 3)] - bias[(False, 1)]) < 0.003
    assert abs(bias[(True, 1)] - bias[(False, 1)]) < 0.003          # the room adds no direct light
    # closed room: overestimation, growing with each order of inter-reflection that is followed
    assert bias[(True, 3)] > bias[(True, 1)] + 0.02
    assert bias[(True, 6)] > bias[(True, 3)] + 0.01
    # the Russian roulette past the third vertex (on by default) is unbiased: same mean without it
    sc = _board_in_room(True)
    f = ss.make_sensor("basler_tof", max_bounces=6, rr_survival=1.0, **kw).capture(sc, seed=4)
    m = (f.truth.instance_id == sc.objects[0].instance_id) & f.valid
    m &= ~_grow_edge(f.truth.instance_id == sc.objects[0].instance_id)
    assert abs(float(np.mean((f.depth_m - f.truth.depth_m)[m])) - bias[(True, 6)]) < 0.1 * bias[(True, 6)]


@pytest.mark.parametrize("yaw_deg, pitch_deg", [(0.0, 0.0), (15.0, 10.0)])
def test_edge_aware_denoiser_follows_the_board_closer_than_the_guided_filter(yaw_deg, pitch_deg):
    # the indirect light of a board in a closed room, at 8 spp, against a 64-spp render: filtering along
    # the surface (normals and tangent planes of the first hits) leaves less Monte Carlo noise in both the
    # returned indirect light and its mean path than the range-guided filter, and keeps their means. The
    # camera also turned 15 deg about its y axis and 10 deg about its x axis (the board off the axis): the
    # first hits' normals must come out in the camera frame of the points, or the tangent-plane test rejects
    # most neighbours (with the rotation transposed the amplitude error was 0.063 against the guided 0.078)
    sc = _board_in_room(True)
    K = Intrinsics.from_fov(W, H, 57.0)
    a, b = math.radians(yaw_deg), math.radians(pitch_deg)
    T = (np.asarray(sc.T_world_cam, float)
         @ np.array([[math.cos(a), 0, math.sin(a), 0], [0, 1, 0, 0], [-math.sin(a), 0, math.cos(a), 0], [0, 0, 0, 1]])
         @ np.array([[1, 0, 0, 0], [0, math.cos(b), -math.sin(b), 0], [0, math.sin(b), math.cos(b), 0], [0, 0, 0, 1]]))

    def indirect(spp, seed, **ip):
        im = Imager("tof", K, T, band="nir", channels=("instance", "tof"), spp=spp,
                    integrator="tof", integrator_params={"max_depth": 3, "profile_exponent": 2.4, **ip})
        v = render(RenderRequest(sc, (im,), use_scene_lights=False, seed=seed))["tof"]
        a = v.extra["indirect_amplitude"]
        assert not any(k.startswith("hit_normal") or k == "hit_shape" for k in v.extra)
        return v, a, v.extra["indirect_pathlen_w"] / np.maximum(a, 1e-30)

    ref, a_ref, l_ref = indirect(64, 7, denoise_radius_px=6)
    board = ref.instance_id == sc.objects[0].instance_id
    core = board & ~_grow_edge(board)
    for _ in range(2):
        core &= ~_grow_edge(core)
    assert core.sum() > 1000
    err = {}
    for filt in ("guided", "edge_aware"):
        _, a, l = indirect(8, 1, denoise_radius_px=2, denoise_filter=filt, denoise_iterations=4)
        assert a[core].mean() == pytest.approx(a_ref[core].mean(), rel=0.02)
        err[filt] = (np.sqrt(np.mean((a[core] / a_ref[core] - 1) ** 2)), np.sqrt(np.mean((l - l_ref)[core] ** 2)))
    # measured: amplitude 0.086 -> 0.032 (relative rms), mean path 0.16 -> 0.064 m
    assert err["edge_aware"][0] < 0.6 * err["guided"][0]
    assert err["edge_aware"][1] < 0.6 * err["guided"][1]


def _grow_edge(mask):
    inner = mask.copy()
    inner[1:, :] &= mask[:-1, :]
    inner[:-1, :] &= mask[1:, :]
    inner[:, 1:] &= mask[:, :-1]
    inner[:, :-1] &= mask[:, 1:]
    return mask & ~inner


def test_determinism_for_a_fixed_seed():
    s = ss.make_sensor("basler_tof", **SMALL)
    scene = _corner()
    a, b, c = s.capture(scene, seed=3), s.capture(scene, seed=3), s.capture(scene, seed=4)
    assert np.array_equal(a.depth_m, b.depth_m, equal_nan=True)
    assert np.array_equal(a.invalid_reason, b.invalid_reason)
    assert np.array_equal(a.confidence, b.confidence)
    assert not np.array_equal(a.depth_m, c.depth_m, equal_nan=True)


def test_invalid_reasons_saturated_weak_out_of_range_filtered_and_no_return():
    kw = dict(SMALL, **FIXED, max_bounces=1)
    s = ss.make_sensor("basler_tof", **kw)
    # a white wall at 15 cm fills the full well
    f = s.capture(_wall(0.15), seed=0)
    sat = (f.invalid_reason & int(ss.Invalid.SATURATED)) != 0
    assert sat.mean() > 0.5 and np.isnan(f.depth_m[sat]).all()
    # a grey wall at 8 m returns too little light for the confidence threshold
    f = s.capture(_wall(8.0, "matte_grey"), seed=0)
    low = (f.invalid_reason & int(ss.Invalid.LOW_CONFIDENCE)) != 0
    assert low.mean() > 0.9 and np.isnan(f.depth_m[low]).all()
    assert f.confidence[low].max() < 2048 / 65535
    # pulses delayed beyond the gate window: out of range (a 1 m window, wall at 1.5 m)
    f = ss.make_sensor("basler_tof", max_range_m=1.0, **kw).capture(_wall(1.5), seed=0)
    oor = (f.invalid_reason & int(ss.Invalid.OUT_OF_RANGE)) != 0
    low = (f.invalid_reason & int(ss.Invalid.LOW_CONFIDENCE)) != 0
    assert oor[~low].mean() > 0.99 and f.valid.mean() < 0.01
    # the camera's outlier filter with a tight tolerance on a raw (noisy) frame
    f = ss.make_sensor("basler_tof", preset="raw", outlier_tolerance_mm=5.0, **kw).capture(_wall(1.0), seed=0)
    filt = (f.invalid_reason & int(ss.Invalid.FILTERED)) != 0
    assert 0.01 < filt.mean() < 0.9 and np.isnan(f.depth_m[filt]).all()
    # nothing in view: no return
    sky = ss.scene_from_dict({"name": "sky", "lights": [], "objects": [
        {"kind": "board", "size_m": [0.2, 0.2, 0.02], "position_m": [0.0, 0.0, 1.0], "material": "matte_white"}]})
    f = s.capture(sky, seed=0)
    nr = (f.invalid_reason & int(ss.Invalid.NO_RETURN)) != 0
    assert nr[f.truth.instance_id == 0].mean() > 0.95
    assert f.valid[f.truth.instance_id == 1].mean() > 0.8


def test_cw_variant_wraps_at_the_unambiguous_range():
    s = ss.make_sensor("basler_tof", scheme="cw", cw_freq_mhz=100.0, max_bounces=1, **SMALL, **FIXED)
    R = s.params.unambiguous_range_m
    assert R == pytest.approx(C_M_PER_NS * 1e3 / 200.0)
    f = s.capture(_wall(2.0), seed=0)
    # the range (along the ray) wraps: measured = true - R
    rng_meas = f.depth_m * (f.truth.range_m / f.truth.depth_m)
    assert np.nanmedian(_centre(rng_meas - (f.truth.range_m - R))) == pytest.approx(0.0, abs=0.005)


def test_frame_has_intensity_confidence_and_meta():
    s = ss.make_sensor("basler_tof", **SMALL)
    f = s.capture(_wall(1.0, lights=[{"kind": "constant", "radiance": 0.3, "nir_fraction": 0.05}]), seed=0)
    assert f.intrinsics.width == W and f.depth_m.shape == (H, W)
    for k in ("intensity", "amplitude_e", "returned_e", "ambient_e"):
        assert f.images[k].shape == (H, W) and f.images[k].dtype == np.float32
    assert f.confidence.dtype == np.float32 and 0.0 <= f.confidence.min() and f.confidence.max() <= 1.0
    # the intensity falls off towards the corners (LED beam, 1 / d^2, vignetting)
    I = f.images["intensity"]
    assert I[H // 2, W // 2] > 2 * I[2, 2]
    assert f.images["ambient_e"].mean() > 0
    assert 0.3 <= f.meta["tof"]["exposure_ms"] <= 30.0
    assert ss.make_sensor("basler_tof").intrinsics.width == 640
    with pytest.raises(ValueError):
        ss.make_sensor("basler_tof", scheme="fmcw")


# ------------------------------------------------------------------------------------------ study scenes
@pytest.mark.slow
def test_study_iron_spheres_distort_wood_spheres_do_not():
    from simsensors.studies.thesis import measure as S
    out = {}
    for st in ("iron", "wood"):
        name = f"thesis_spheres_{st}_500mm"
        scene = ss.load_scene(name)
        unit = S.Unit("spheres", "basler_tof", None, name, name, dict(scene.meta))
        rows, _, _ = S.measure_spheres(unit, scene, ss.make_sensor("basler_tof"), S.StudyConfig(),
                                       np.random.default_rng(0))
        out[st] = {r["metric"]: r["value"] for r in rows}
    assert out["iron"]["E_s"] > 4 * out["wood"]["E_s"]
    assert out["wood"]["E_s"] < 6.0


@pytest.mark.slow
def test_study_board_distance_overestimation_grows_with_distance_and_incidence():
    s = ss.make_sensor("basler_tof")
    bias = {}
    for d, a in ((1000, 0), (3000, 0), (3000, 60)):
        scene = ss.load_scene(f"thesis_board_wood_{d}mm_{a}deg")
        f = s.capture(scene, seed=0)
        m = (f.truth.instance_id == scene.objects[0].instance_id) & f.valid
        bias[(d, a)] = float(np.median((f.depth_m - f.truth.depth_m)[m]))
    assert bias[(1000, 0)] < bias[(3000, 0)] < bias[(3000, 60)]
    # thesis: about +700 mm at 60 deg and 3 m; the closed study room gives about +580 mm
    assert bias[(3000, 60)] > 0.7 / 3
    assert bias[(3000, 60)] > 2 * bias[(3000, 0)]


def test_translucent_material_reads_far_by_its_mean_subsurface_path():
    """Light a translucent wall reflects has travelled the dipole's mean path inside at c / n: the ToF
    reads the wall n x mean path / 2 farther than the same wall opaque (the pulsed gates are linear in
    the delay), at the same noise seed; an opaque wall is not moved."""
    from simsensors.render.subsurface import dipole_mean_path_mm
    mus, mua, eta = 2.0, 0.01, 1.45
    register_material(Material("test_translucent_tof", visible=Appearance("diffuse", (0.6,) * 3),
                               nir=Appearance("diffuse", (0.6,) * 3, int_ior=eta, subsurface_mu_s_prime_per_mm=mus,
                                              subsurface_mu_a_per_mm=mua)), replace=True)
    register_material(Material("test_opaque_tof", visible=Appearance("diffuse", (0.6,) * 3),
                               nir=Appearance("diffuse", (0.6,) * 3, int_ior=eta)), replace=True)
    kw = {**SMALL, **FIXED, "max_bounces": 1, "scatter_fraction": 0.0}
    z = {}
    for m in ("test_translucent_tof", "test_opaque_tof"):
        f = ss.make_sensor("basler_tof", **kw).capture(_wall(1.0, m), seed=5)
        z[m] = _centre(f.depth_m)
    expected = eta * dipole_mean_path_mm(mus, mua, eta) / 2 * 1e-3           # 12.0 mm here
    d = z["test_translucent_tof"] - z["test_opaque_tof"]
    assert np.nanmedian(d) == pytest.approx(expected, rel=0.03)
    assert np.nanstd(d) < 0.1 * expected                                    # a shift, the same noise
    truth = _centre(ss.make_sensor("basler_tof", **kw).capture(_wall(1.0, "test_opaque_tof"), seed=5).truth.depth_m)
    assert abs(np.nanmedian(z["test_opaque_tof"] - truth)) < 0.003


def test_denoise_filter_settings_are_checked_when_the_sensor_is_made():
    with pytest.raises(ValueError, match="denoise_filter"):
        ss.make_sensor("basler_tof", denoise_filter="gaussian")
    with pytest.raises(ValueError, match="denoise_iterations"):
        ss.make_sensor("basler_tof", denoise_iterations=0)
    p = ss.make_sensor("basler_tof", width=160, height=120).integrator_params()
    assert p["denoise_filter"] == "edge_aware" and p["denoise_iterations"] == 3 and p["denoise_radius_px"] == 2


def test_pixels_split_between_two_parallel_shapes_are_not_filtered_as_one_surface():
    # a board at 1 m covering the left of the image in front of a parallel wall at 2 m: the edge pixels'
    # samples hit two shapes with the same normal, so only the per-sample shape count can tell them from
    # a surface (a mean shape id can come out whole); the raw channels before the post-processing drops them
    from simsensors.render import mitsuba_backend as MB, variant
    mi = variant.activate()
    sc = ss.scene_from_dict({"name": "split", "lights": [], "objects": [
        {"kind": "board", "size_m": [1.0, 2.0, 0.02], "position_m": [-0.5 + 0.0021, 0.0, 1.01],
         "material": "matte_white"},
        {"kind": "board", "size_m": [6.0, 6.0, 0.02], "position_m": [0.0, 0.0, 2.01], "material": "matte_white"}]})
    K = Intrinsics.from_fov(W, H, 57.0)
    im = Imager("tof", K, sc.T_world_cam, band="nir", channels=("tof",), spp=9, integrator="tof",
                integrator_params={"max_depth": 1, "denoise_radius_px": 2, "denoise_filter": "edge_aware"})
    req = RenderRequest(sc, (im,), use_scene_lights=False, seed=1)
    mis, _ = MB.mitsuba_scene(sc, "nir", (), False)
    integ, _ = MB._INTEGRATORS["tof"](mi, im, req)
    img = np.asarray(mi.render(mis, sensor=MB._sensor(mi, im, 9), integrator=integ, spp=9, seed=1))
    ch = {n: img[..., i] for i, n in enumerate(integ.aov_names())}
    rng = ch["hit_range"] / np.maximum(ch["coverage"], 1e-12)
    ray_z = ss.geometry.pixel_rays_cam(K)[..., 2]
    z = rng * ray_z
    mixed = (z > 1.01) & (z < 1.99)
    assert 50 < mixed.sum() < 400                               # the column of edge pixels
    assert np.all(ch["hit_shape_mixed"][mixed] > 0)
    assert np.all(ch["hit_shape_mixed"][(np.abs(z - 1.0) < 1e-3) | (np.abs(z - 2.0) < 1e-3)] == 0)
    n = np.stack([ch[c] for c in ("hit_normal_x", "hit_normal_y", "hit_normal_z")], axis=-1)
    assert np.allclose(np.linalg.norm(n[mixed], axis=-1), 1.0, atol=1e-4)   # same normal: no clue there
