"""FusionV1 / FusionV2, the scaled-ICP alignment, the planarity measure and the selection rule.

TEST FIXTURES ONLY: the "Pepper-like" and "monocular-like" inputs below are ideal-sensor captures of a
board scene with synthetic errors added here (a wave-like ripple growing with z^2 and noise on a
quarter-density registered grid; a global scale error, a gentle bend and edge-trailing artefacts on a
dense grid). They exercise the fusion code without the physical sensor models and are not used by the
library.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import simsensors as ss
from simsensors.fusion import (FusionV2Params, PlanarityParams, Source, estimate_similarity, fusion_v1, fusion_v2,
                               planarity_grid, planarity_points, register_depth, select_sources, uniform_sample)
from simsensors.geometry import pixel_rays_cam
from simsensors.metrology import plane_rmse_to_truth
from simsensors.scene.camera import Intrinsics

# --------------------------------------------------------------------------- fixtures (synthetic)

BOARD_SCENE = """
name = "fusion_fixture_board"
[[objects]]
kind = "board"
size_m = [1.2, 0.9, 0.02]
position_m = [0.0, 0.0, {z_board}]
material = "matte_white"
[[objects]]
kind = "box"
size_m = [0.25, 0.25, 0.25]
position_m = [0.45, 0.3, {z_box}]
material = "matte_grey"
[[objects]]
kind = "box"
size_m = [6.0, 4.0, 0.1]
position_m = [0.0, 0.0, {z_wall}]
material = "matte_grey"
"""

MONO_SCALE = 1.25          # fixture: the monocular map is 25 % too deep
W_FIX, H_FIX = 320, 240    # fixture grid (half of Pepper's colour grid keeps the tests fast)
K_FIX = Intrinsics(W_FIX, H_FIX, 262.5, 262.5, 159.75, 119.75)
K_HALF = Intrinsics(W_FIX // 2, H_FIX // 2, 131.25, 131.25, 159.75 / 2, 119.75 / 2)


def make_fixture_pair(z_board: float = 1.5, seed: int = 0, wall_gap_m: float = 0.0) -> dict:
    """Ideal capture + synthetic errors. Returns frames, arrays and the board's truth plane (camera frame).

    The wall's front face is ``wall_gap_m`` behind the board's back face (the board is 2 cm thick)."""
    scene = ss.scene_from_toml(BOARD_SCENE.format(z_board=z_board + 0.01, z_box=z_board - 0.35,
                                                  z_wall=z_board + 0.07 + wall_gap_m), source="fixture.toml")
    f = ss.make_sensor("ideal", width=W_FIX, height=H_FIX, fx=K_FIX.fx, fy=K_FIX.fy, cx=K_FIX.cx,
                       cy=K_FIX.cy).capture(scene, seed=seed)
    rng = np.random.default_rng(seed)
    z = f.truth.depth_m.astype(np.float64)
    u, v = np.meshgrid(np.arange(W_FIX), np.arange(H_FIX))

    # Pepper-like: a ripple fixed in the image, error ~ z^2 (disparity-type), 1 mm noise, every second pixel
    dx = 0.25 * np.sin(2 * np.pi * u / 90.0) * np.cos(2 * np.pi * v / 70.0)  # pixels
    dep = z - z ** 2 * dx / (525.0 * 0.075) + rng.normal(0, 0.001, z.shape)
    dep_half = dep[::2, ::2].astype(np.float32)

    # monocular-like: scale error, gentle radial bend, edge trailing towards the background
    x_n, y_n = (u - K_FIX.cx) / K_FIX.fx, (v - K_FIX.cy) / K_FIX.fy
    mono = MONO_SCALE * z * (1.0 + 0.01 * (x_n ** 2 + y_n ** 2))
    inst = f.truth.instance_id
    box = (inst == 2).astype(np.float64)
    trail = np.zeros_like(box)
    for s in range(1, 13):  # ramps leaving the box towards the right and below
        trail = np.maximum(trail, np.roll(box, s, axis=1) * (1 - s / 13))
        trail = np.maximum(trail, np.roll(box, s, axis=0) * (1 - s / 13))
    trail[box > 0] = 0
    z_box = np.nanmedian(z[inst == 2])
    mono = np.where(trail > 0, (1 - trail) * mono + trail * MONO_SCALE * z_box, mono)
    mono = (mono + rng.normal(0, 0.0003, z.shape)).astype(np.float32)

    n_w = np.array(scene.objects[0].truth["plane"]["normal"])
    off_w = scene.objects[0].truth["plane"]["offset_m"]
    T = f.T_world_cam
    plane = (T[:3, :3].T @ n_w, off_w - n_w @ T[:3, 3])
    from simsensors.frame import Frame
    dframe = Frame(dep_half, np.where(np.isfinite(dep_half), 0, 1).astype(np.uint16), K_HALF, T,
                   ss.Truth(z[::2, ::2].astype(np.float32)), sensor="fixture_pepper")
    mframe = Frame(mono, np.zeros(mono.shape, np.uint16), K_FIX, T, f.truth, sensor="fixture_mono")
    return {"scene": scene, "depth_frame": dframe, "mono_frame": mframe, "dep_half": dep_half, "mono": mono,
            "board": inst == 1, "box": inst == 2, "trail": trail > 0, "plane": plane, "truth": z}


@pytest.fixture(scope="module")
def pair():
    return make_fixture_pair()


def organised(depth, K):
    return pixel_rays_cam(K, normalize=False) * np.asarray(depth, np.float64)[..., None]


def board_rmse_mm(points, plane):
    return 1e3 * plane_rmse_to_truth(points, plane[0], plane[1])


# --------------------------------------------------------------------------- building blocks


def test_register_depth_half_grid_lands_on_even_pixels(pair):
    reg = register_depth(pair["dep_half"], K_HALF, K_FIX)
    ok = np.isfinite(reg)
    assert ok[::2, ::2].all() and not ok[1::2].any() and not ok[:, 1::2].any()
    np.testing.assert_allclose(reg[::2, ::2], pair["dep_half"], atol=1e-6)
    # same grid and no motion: a copy with invalid values as NaN
    d = pair["mono"].copy()
    d[0, 0] = 0.0
    r2 = register_depth(d, K_FIX, K_FIX)
    assert np.isnan(r2[0, 0]) and np.array_equal(r2[1:], d[1:])
    # a translated camera: the registered depth is the depth seen from the new pose
    T = np.eye(4)
    T[2, 3] = 0.1  # destination camera 10 cm behind the source
    r3 = register_depth(pair["dep_half"], K_HALF, K_FIX, T)
    centre = r3[100:140, 140:180]
    assert np.nanmedian(centre) == pytest.approx(np.nanmedian(pair["dep_half"][50:70, 70:90]) + 0.1, abs=0.01)


def test_uniform_sample_one_point_per_voxel():
    rng = np.random.default_rng(1)
    p = rng.uniform(0, 1, (20000, 3))
    idx = uniform_sample(p, 0.1)
    assert np.all(np.diff(idx) > 0)
    cells = np.floor(p[idx] / 0.1).astype(int)
    assert len(np.unique(cells, axis=0)) == len(idx) == len(np.unique(np.floor(p / 0.1).astype(int), axis=0))
    # the chosen point is the nearest to its voxel centre
    c = (cells + 0.5) * 0.1
    all_cells = np.floor(p / 0.1).astype(int)
    k = 17
    members = np.all(all_cells == cells[k], axis=1)
    assert np.linalg.norm(p[idx[k]] - c[k]) == pytest.approx(np.min(np.linalg.norm(p[members] - c[k], axis=1)))
    with pytest.raises(ValueError, match="voxel_m"):
        uniform_sample(p, 0.0)


def test_scaled_icp_recovers_known_similarity(pair):
    """estimate_similarity (pair fit + scaled ICP) recovers rotation, translation and scale."""
    pts = organised(pair["truth"], K_FIX).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    src = pts[uniform_sample(pts, 0.03)]
    R = Rotation.from_rotvec(np.deg2rad(4.0) * np.array([0.3, 1.0, -0.2])
                             / np.linalg.norm([0.3, 1.0, -0.2])).as_matrix()
    t, s = np.array([0.05, -0.03, 0.12]), 0.8
    dst = s * src @ R.T + t
    al = estimate_similarity(src, dst, icp=True, icp_max_corr_m=0.2)
    assert al.similarity.scale == pytest.approx(s, rel=1e-6)
    np.testing.assert_allclose(al.similarity.R, R, atol=1e-6)
    np.testing.assert_allclose(al.similarity.t, t, atol=1e-6)
    assert al.pair_rmse_m < 1e-6
    # pairs with gross outliers (trailing artefacts) and noise: the trimmed fit still recovers it
    rng = np.random.default_rng(2)
    noisy = dst + rng.normal(0, 0.002, dst.shape)
    bad = rng.random(len(dst)) < 0.1
    noisy[bad] += rng.normal(0, 0.3, (bad.sum(), 3))
    al2 = estimate_similarity(src, noisy, icp=False)
    assert al2.similarity.scale == pytest.approx(s, rel=5e-3)
    assert al2.n_inliers < al2.n_pairs
    np.testing.assert_allclose(al2.similarity.t, t, atol=0.01)
    with pytest.raises(ValueError, match="at least 3"):
        estimate_similarity(src[:2], dst[:2])


# --------------------------------------------------------------------------- planarity


def test_planarity_one_on_plane_low_on_small_sphere():
    K = Intrinsics(160, 120, 131.25, 131.25, 79.5, 59.5)
    u, v = np.meshgrid(np.arange(160), np.arange(120))
    rays = pixel_rays_cam(K, normalize=False)
    # tilted plane z = 1 + 0.4 x (exact)
    z = 1.0 / (1.0 - 0.4 * rays[..., 0])
    plane = rays * z[..., None]
    pl = planarity_grid(plane, K.fx, K.fy, r_m=0.05, d_m=0.002)
    interior = pl[10:-10, 10:-10]
    assert np.all(interior == 1.0)
    # a sphere of radius 2 cm (smaller than r) seen up close: far from planar
    centre, R = np.array([0.0, 0.0, 0.5]), 0.02
    dirs = pixel_rays_cam(K)
    b = dirs @ -centre
    disc = b ** 2 - (centre @ centre - R ** 2)
    hit = disc > 0
    tt = -b - np.sqrt(np.where(hit, disc, 0))
    sph = np.where(hit[..., None], dirs * tt[..., None], np.nan)
    ps = planarity_grid(sph, K.fx, K.fy, r_m=0.05, d_m=0.002)
    assert np.isnan(ps[~hit]).all()
    assert np.nanmedian(ps) < 0.5
    # unorganised backend agrees: 1 on a plane, low on the sphere
    rng = np.random.default_rng(0)
    flat = np.column_stack([rng.uniform(-0.3, 0.3, (5000, 2)), np.ones(5000)])
    assert np.all(planarity_points(flat, 0.05, 0.002) == 1.0)
    n = rng.normal(size=(1500, 3))  # every point of this ball neighbours every other: keep it small
    ball = centre + R * n / np.linalg.norm(n, axis=1, keepdims=True)
    assert np.median(planarity_points(ball, 0.05, 0.002)) < 0.5


def test_planarity_edges_noise_and_validation():
    K = Intrinsics(160, 120, 131.25, 131.25, 79.5, 59.5)
    rays = pixel_rays_cam(K, normalize=False)
    z = np.full((120, 160), 1.0)
    z[:, 80:] = 1.2  # a 20 cm step
    z[5, 5] = np.nan
    P = rays * z[..., None]
    pl = planarity_grid(P, K.fx, K.fy, r_m=0.05, d_m=0.005)
    assert np.isnan(pl[5, 5])
    assert np.all(pl[20:-20, 20:60] == 1.0) and np.all(pl[20:-20, 100:140] == 1.0)
    # points whose r-ball straddles the step see neighbours off their plane (or none across it)
    assert np.all(np.isfinite(pl[20:-20, 76:84]))
    rng = np.random.default_rng(3)
    noisy = P + rng.normal(0, 0.002, P.shape)
    pn = planarity_grid(noisy, K.fx, K.fy, r_m=0.05, d_m=0.005)
    assert 0.8 < np.nanmedian(pn[20:-20, 20:60]) <= 1.0
    assert np.nanmedian(planarity_grid(noisy, K.fx, K.fy, r_m=0.05, d_m=0.001)[20:-20, 20:60]) < 0.6
    again = planarity_grid(noisy, K.fx, K.fy, r_m=0.05, d_m=0.005, params=PlanarityParams(chunk=1000, threads=2))
    assert np.nanmean(np.abs(pn - again)) < 0.02  # other blocks, other random streams: same statistics
    np.testing.assert_array_equal(again, planarity_grid(noisy, K.fx, K.fy, r_m=0.05, d_m=0.005,
                                                        params=PlanarityParams(chunk=1000, threads=1)))
    with pytest.raises(ValueError, match="r_m"):
        planarity_grid(P, K.fx, K.fy, r_m=0.0, d_m=0.01)
    with pytest.raises(ValueError, match="shape"):
        planarity_grid(P[..., :2], K.fx, K.fy, r_m=0.05, d_m=0.01)
    with pytest.raises(ValueError, match="n_score"):
        PlanarityParams(n_neighbours=8, n_score=12)


# --------------------------------------------------------------------------- selection rule


def test_selection_rule():
    pl = np.array([[0.9, 0.8, 0.5, np.nan], [1.0, 0.81, 0.0, np.nan]])
    mono = np.isfinite(pl)
    depth = np.array([[True, True, False, True], [False, False, True, False]])
    s = select_sources(pl, mono, depth, Tp=0.8)
    M, D, N = int(Source.MONOCULAR), int(Source.DEPTH), int(Source.NONE)
    np.testing.assert_array_equal(s, [[M, D, N, D], [M, M, D, N]])  # strictly greater than Tp
    assert s.dtype == np.uint8
    assert np.all(select_sources(pl, mono, depth, Tp=1.0)[mono & depth] == D)
    assert np.all(select_sources(pl, mono, depth, Tp=0.0)[mono & (pl > 0)] == M)
    with pytest.raises(ValueError, match="must match"):
        select_sources(pl, mono[:1], depth, 0.5)


# --------------------------------------------------------------------------- the two methods


def test_fusion_v2_keeps_depth_accuracy_and_mono_density(pair):
    res = fusion_v2(pair["depth_frame"], pair["mono_frame"])
    board, plane = pair["board"], pair["plane"]
    assert res.depth_m.shape == (H_FIX, W_FIX) and res.source.shape == (H_FIX, W_FIX)
    assert res.intrinsics == K_FIX
    # the similarity undoes the monocular scale error (bend and trailing artefacts are not in it)
    assert res.alignment.similarity.scale == pytest.approx(1.0 / MONO_SCALE, rel=0.01)
    dep_pts = organised(res.registered_depth_m, K_FIX)[board & np.isfinite(res.registered_depth_m)]
    mono_pts = organised(pair["mono"], K_FIX)[board]
    e_dep, e_mono = board_rmse_mm(dep_pts, plane), board_rmse_mm(mono_pts, plane)
    e_fused = board_rmse_mm(res.points_m(board), plane)
    assert e_mono > 300 and e_fused < 1.5 * e_dep + 3.0
    assert res.density(board) > 0.97
    assert res.share(Source.MONOCULAR, board) > 0.9
    # trailing artefacts are not planar: there the depth sensor (or nothing) is used
    trail = pair["trail"]
    assert res.share(Source.MONOCULAR, trail) < 0.3
    assert np.all(res.source[~np.isfinite(res.registered_depth_m) & (res.source != Source.MONOCULAR)] == Source.NONE)
    # bookkeeping
    assert set(res.timings_s) >= {"register", "align", "planarity", "select", "total"}
    assert res.params["r_m"] == FusionV2Params().r_m
    f = res.to_frame()
    assert f.sensor == "fusion_v2" and np.array_equal(np.isfinite(f.depth_m), res.valid)
    assert f.truth.instance_id is not None and "fusion_source" in f.images


def test_fusion_v2_arrays_match_frames_and_overrides(pair):
    a = fusion_v2(pair["dep_half"], pair["mono"], depth_intrinsics=K_HALF, mono_intrinsics=K_FIX)
    b = fusion_v2(pair["depth_frame"], pair["mono_frame"])
    np.testing.assert_array_equal(a.source, b.source)
    np.testing.assert_allclose(a.depth_m, b.depth_m, equal_nan=True)
    strict = fusion_v2(pair["depth_frame"], pair["mono_frame"], Tp=1.0)
    assert strict.share(Source.MONOCULAR) == 0.0 and strict.params["Tp"] == 1.0
    # Tp = 1 gives back the depth sensor's points exactly where it has them
    ok = np.isfinite(strict.registered_depth_m)
    np.testing.assert_allclose(strict.depth_m[ok], strict.registered_depth_m[ok], rtol=1e-6)
    with pytest.raises(ValueError, match="unknown FusionV2Params"):
        fusion_v2(pair["depth_frame"], pair["mono_frame"], radius=0.1)
    with pytest.raises(ValueError, match="Tp"):
        FusionV2Params(Tp=1.5)
    with pytest.raises(ValueError, match="mono_intrinsics"):
        fusion_v2(pair["dep_half"], pair["mono"])
    for bad, why in ((np.full((4, 4), np.nan), "finite"), (np.diag([2.0, 2.0, 2.0, 1.0]), "orthonormal")):
        with pytest.raises(ValueError, match=f"T_mono_depth must be a rigid transform.*{why}"):
            fusion_v2(pair["depth_frame"], pair["mono_frame"], T_mono_depth=bad)
    with pytest.raises(ValueError, match="shape"):
        fusion_v2(pair["dep_half"], pair["mono"], mono_intrinsics=K_FIX)  # depth defaults to the mono grid
    empty = np.full(pair["mono"].shape, np.nan, np.float32)
    with pytest.raises(ValueError, match="cannot align"):
        fusion_v2(empty, pair["mono"], mono_intrinsics=K_FIX)


def test_fusion_v1_is_raw_monocular_depth_on_the_depth_sensors_valid_pixels(pair):
    """FusionV1's definition; its scale error and low density in the Pepper study follow from it by
    construction (stated in the report, not scored: simsensors.studies.pepper.report.BY_CONSTRUCTION)."""
    res = fusion_v1(pair["depth_frame"], pair["mono_frame"])
    board, plane = pair["board"], pair["plane"]
    assert res.alignment.similarity.scale == 1.0
    assert res.params["median_ratio"] == pytest.approx(MONO_SCALE, rel=0.02)
    dens_dep = np.isfinite(res.registered_depth_m[board]).mean()
    assert res.density(board) == pytest.approx(dens_dep, abs=0.01) and res.density(board) < 0.3
    mono_pts = organised(pair["mono"], K_FIX)[board]
    e_mono = board_rmse_mm(mono_pts, plane)
    assert board_rmse_mm(res.points_m(board), plane) == pytest.approx(e_mono, rel=0.05)
    # the monocular values themselves are kept, unscaled
    keep = res.source == Source.MONOCULAR
    np.testing.assert_allclose(res.depth_m[keep], pair["mono"][keep], rtol=1e-6)
    assert np.isfinite(res.registered_depth_m[keep]).all()   # only where the depth sensor has a reading
    # trailing artefacts disagree with the depth sensor and are filtered
    assert res.share(Source.MONOCULAR, pair["trail"] & np.isfinite(res.registered_depth_m)) < 0.5
