"""The study's measures (E_r, E_s, E_d, E_f, E_p, E_m, Pepper planarity / truth RMSE / density)."""

import time

import numpy as np
import pytest
import trimesh

from simsensors.metrology import (
    apply_transform,
    concave_profile_error,
    density,
    distance_error,
    fit_sphere_lsq,
    flat_form_error,
    multiview_fusion_error,
    planarity_rmse,
    plane_rmse_to_truth,
    point_to_mesh_distance,
    points_in_polygon,
    register_to_mesh,
    sample_mesh_surface,
    sphere_radius_error,
    sphere_spacing_error,
)


def checkerboard_plane(n=40, pitch=0.01, z=1.0, a=0.002):
    """An even n x n grid at height z whose points alternate +a / -a (LSQ plane is exactly z)."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    sign = np.where((i + j) % 2 == 0, 1.0, -1.0).ravel()
    x = (i.ravel() - (n - 1) / 2) * pitch
    y = (j.ravel() - (n - 1) / 2) * pitch
    return np.column_stack([x, y, z + a * sign])


def rot_x(deg):
    c, s = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


# --------------------------------------------------------------------------- E_r, E_s


def sphere_points(centre, radius, n=200, seed=0):
    u = np.random.default_rng(seed).normal(size=(n, 3))
    return centre + radius * u / np.linalg.norm(u, axis=1, keepdims=True)


def test_sphere_radius_error_from_fits_and_radii():
    radii = [0.015, 0.0152, 0.0147]
    fits = [fit_sphere_lsq(sphere_points(np.zeros(3) + k, r, seed=k)) for k, r in enumerate(radii)]
    # |0.015 - 0.015| + |0.015 - 0.0152| + |0.015 - 0.0147| = 0.0005 over 3
    assert sphere_radius_error(fits, 0.015) == pytest.approx(0.0005 / 3, abs=1e-12)
    assert sphere_radius_error(np.array(radii), [0.015, 0.015, 0.0147]) == pytest.approx(0.0002 / 3, abs=1e-15)


def test_sphere_radius_error_bad_inputs():
    with pytest.raises(ValueError, match="None"):
        sphere_radius_error([None], 0.015)
    with pytest.raises(ValueError, match="2 fits"):
        sphere_radius_error([0.01, 0.02], [0.01, 0.02, 0.03])
    with pytest.raises(ValueError, match="empty"):
        sphere_radius_error([], 0.015)


def test_sphere_spacing_error_hand_computed():
    true = np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.5], [0.0, 0.1, 0.5]])
    fitted = true.copy()
    fitted[1, 0] += 0.002  # only sphere 2 moves, 2 mm along x
    # pairs: (1,2) 0.100 -> 0.102: 0.002; (1,3) unchanged; (2,3) sqrt(2)*0.1 -> sqrt(0.102^2 + 0.1^2)
    expected = (0.002 + 0.0 + abs(np.hypot(0.102, 0.1) - np.sqrt(2) * 0.1)) / 3
    assert sphere_spacing_error(fitted, true) == pytest.approx(expected, abs=1e-15)
    # a rigid motion of all centres leaves E_s at zero
    moved = true @ rot_x(20).T + [0.3, -0.2, 0.1]
    assert sphere_spacing_error(moved, true) < 1e-15


def test_sphere_spacing_error_bad_inputs():
    with pytest.raises(ValueError, match="at least 2"):
        sphere_spacing_error(np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="differ in shape"):
        sphere_spacing_error(np.zeros((3, 3)), np.zeros((4, 3)))


# --------------------------------------------------------------------------- E_d


def test_distance_error_plane_at_known_z():
    p = checkerboard_plane(z=1.02, a=0.0)
    assert distance_error(p, 1.0) == pytest.approx(-0.02, abs=1e-12)  # sensor reads 20 mm too far
    tilted = checkerboard_plane(z=0.0, a=0.0) @ rot_x(30).T + [0, 0, 2.0]  # symmetric about the axis
    assert distance_error(tilted, 2.0) == pytest.approx(0.0, abs=1e-12)


def test_distance_error_bad_inputs():
    with pytest.raises(ValueError, match="true_distance_m"):
        distance_error(np.ones((3, 3)), 0.0)
    with pytest.raises(ValueError, match="points_cam"):
        distance_error(np.ones((3, 2)), 1.0)


# --------------------------------------------------------------------------- E_f


def test_flat_form_error_exact_plane_is_zero():
    p = checkerboard_plane(a=0.0) @ rot_x(25).T + [0, 0, 1.5]
    res = flat_form_error(p, np.random.default_rng(0))
    assert res.mean_abs_m < 1e-12
    assert res.std_m < 1e-12


def test_flat_form_error_alternating_offsets_give_a():
    a = 0.0015
    p = checkerboard_plane(a=a)
    res = flat_form_error(p, np.random.default_rng(1))
    assert res.mean_abs_m == pytest.approx(a, abs=1e-12)
    assert res.std_m < 1e-12
    np.testing.assert_allclose(res.quartiles_m, [a, a, a], atol=1e-12)
    np.testing.assert_allclose(np.abs(res.residuals_m), a, atol=1e-12)
    assert res.fit.inliers.all()


def test_flat_form_error_along_z_on_tilted_plane():
    a, tilt = 0.001, 30.0
    p = checkerboard_plane(z=0.0, a=a) @ rot_x(tilt).T + [0, 0, 1.0]
    normal_res = flat_form_error(p, np.random.default_rng(2))
    z_res = flat_form_error(p, np.random.default_rng(2), along="z")
    assert normal_res.mean_abs_m == pytest.approx(a, abs=1e-12)
    assert z_res.mean_abs_m == pytest.approx(a / np.cos(np.deg2rad(tilt)), abs=1e-12)


def test_flat_form_error_robust_plane_but_outliers_count():
    a = 0.001
    p = checkerboard_plane(a=a)
    outliers = np.column_stack([np.zeros(16), np.linspace(-0.1, 0.1, 16), np.full(16, 1.05)])
    res = flat_form_error(np.vstack([p, outliers]), np.random.default_rng(3), threshold_m=0.003)
    np.testing.assert_allclose(res.fit.normal, [0, 0, 1], atol=1e-12)
    assert res.fit.offset_m == pytest.approx(1.0, abs=1e-12)
    expected = (p.shape[0] * a + 16 * 0.05) / (p.shape[0] + 16)
    assert res.mean_abs_m == pytest.approx(expected, abs=1e-12)
    assert res.stats.max_m == pytest.approx(0.05, abs=1e-12)


def test_flat_form_error_default_threshold_survives_a_far_cluster():
    """1 % of a board's points 2.5 m behind it (a stereo matcher's background bleeding in at the edges): the
    default threshold comes from a least-median-of-squares plane, so the plane stays on the board and E_f is
    the noise plus the cluster's share of 2.5 m. A least-squares scale (the earlier default) gave a
    threshold of tens of cm here and a plane through the board's edge."""
    rng = np.random.default_rng(5)
    xy = rng.uniform(-0.4, 0.3, size=(20000, 2))
    sigma = 0.004
    board = np.column_stack([xy, 3.0 + rng.normal(scale=sigma, size=20000)])
    edge = np.column_stack([np.full(200, 0.3), rng.uniform(-0.4, 0.3, 200), np.full(200, 5.5)])
    p = np.vstack([board, edge])
    res = flat_form_error(p, np.random.default_rng(6))
    assert abs(res.fit.normal[2]) > 0.9999
    assert res.threshold_m < 6 * sigma
    expected = (20000 * sigma * np.sqrt(2 / np.pi) + 200 * 2.5) / 20200
    assert res.mean_abs_m == pytest.approx(expected, rel=0.05)


def test_flat_form_error_bad_inputs():
    with pytest.raises(ValueError, match="along"):
        flat_form_error(checkerboard_plane(), np.random.default_rng(0), along="x")
    with pytest.raises(TypeError):
        flat_form_error(checkerboard_plane(), 0)


# --------------------------------------------------------------------------- E_p


POCKET_HALF = np.array([0.010, 0.005])  # a 20 x 10 mm pocket
DEPTH = 0.010


def in_pocket(xy):
    return np.all(np.abs(xy) < POCKET_HALF, axis=1)


def cuboid_top(pocket_depth, pitch=0.001):
    """Top face of a 60 x 60 mm cuboid at z = 0 with the pocket floor at z = -pocket_depth."""
    g = (np.arange(60) - 29.5) * pitch
    x, y = np.meshgrid(g, g, indexing="ij")
    xy = np.column_stack([x.ravel(), y.ravel()])
    z = np.where(in_pocket(xy), -pocket_depth, 0.0)
    return np.column_stack([xy, z])


def test_concave_profile_error_known_pocket_depth_error():
    model = cuboid_top(DEPTH)
    scan = cuboid_top(DEPTH - 0.002)  # the scan sees the pocket 2 mm too shallow
    polygon = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * POCKET_HALF
    for pocket in (in_pocket, polygon):
        res = concave_profile_error(scan, model, pocket, register=False)
        assert res.mean_m == pytest.approx(0.002, abs=1e-12)
        assert res.stats.n_points == 20 * 10
        assert res.in_pocket.sum() == 200


def test_concave_profile_error_registers_the_scan():
    model = cuboid_top(DEPTH)
    T = np.eye(4)
    T[:3, :3] = rot_x(0.5)
    T[:3, 3] = [0.0004, -0.0003, 0.001]
    scan = apply_transform(np.linalg.inv(T), model)  # a perfect scan, slightly displaced
    res = concave_profile_error(scan, model, in_pocket, max_corr_m=0.003)
    assert res.registration.converged
    assert res.mean_m < 1e-6
    unregistered = concave_profile_error(scan, model, in_pocket, register=False)
    assert unregistered.mean_m > 5e-4


def _sensor_grid(pitch, offset, sigma=0.0, shift=(0.0, 0.0, 0.0), seed=0, mixed_height=None):
    """A top-down 'scan' of the cuboid_top profile on its own pixel grid (not the model's), with
    Gaussian height noise, a rigid shift, and optionally the pocket-edge pixels at a mixed height."""
    g = np.arange(-0.028 + offset, 0.028, pitch)
    x, y = np.meshgrid(g, g, indexing="ij")
    xy = np.column_stack([x.ravel(), y.ravel()])
    inside = in_pocket(xy)
    z = np.where(inside, -DEPTH, 0.0)
    if mixed_height is not None:
        edge = inside & ~np.all(np.abs(xy) < POCKET_HALF - pitch, axis=1)
        z = np.where(edge, mixed_height, z)
    z = z + np.random.default_rng(seed).normal(0.0, sigma, z.shape)
    return np.column_stack([xy, z]) + np.asarray(shift)


def test_concave_profile_error_dense_limit_removes_the_sampling_gap():
    spacing = 0.0002
    g = (np.arange(300) - 149.5) * spacing
    x, y = np.meshgrid(g, g, indexing="ij")
    xy = np.column_stack([x.ravel(), y.ravel()])
    model = np.column_stack([xy, np.where(in_pocket(xy), -DEPTH, 0.0)])
    scan = _sensor_grid(0.00085, 0.00031)          # an exact scan on another grid
    exact = concave_profile_error(scan, model, in_pocket, register=False, dense_limit=True)
    finite = concave_profile_error(scan, model, in_pocket, register=False)
    assert exact.mean_m < 1e-12
    # mean distance of a uniform point in a square cell to the cell's centre: 0.3826 x the side
    assert finite.mean_m == pytest.approx(0.3826 * spacing, rel=0.15)


def test_concave_profile_error_of_noisy_offset_scan_is_the_noise():
    """Gaussian height noise sigma on a scan 3 mm too far: ICP removes the offset and E_p (dense limit)
    is the mean absolute noise sigma sqrt(2 / pi)."""
    spacing = 0.0002
    g = (np.arange(300) - 149.5) * spacing
    x, y = np.meshgrid(g, g, indexing="ij")
    xy = np.column_stack([x.ravel(), y.ravel()])
    model = np.column_stack([xy, np.where(in_pocket(xy), -DEPTH, 0.0)])
    sigma = 0.001
    scan = _sensor_grid(0.00085, 0.00031, sigma=sigma, shift=(0.0, 0.0, -0.003), seed=3)
    res = concave_profile_error(scan, model, in_pocket, max_corr_m=0.005, dense_limit=True)
    assert np.asarray(res.registration.T)[2, 3] == pytest.approx(0.003, abs=1e-4)
    assert res.mean_m == pytest.approx(sigma * np.sqrt(2 / np.pi), rel=0.1)


def test_concave_profile_error_counts_mixed_pixels_inside_the_outline():
    """Pocket-edge pixels read half-way between top face and floor (mixed pixels): they are inside the
    outline, so they count, each with an error of half the depth."""
    model = cuboid_top(DEPTH)
    scan = _sensor_grid(0.001, 0.0005, mixed_height=-DEPTH / 2)
    res = concave_profile_error(scan, model, in_pocket, register=False, dense_limit=True)
    inside = in_pocket(scan[:, :2])
    edge = inside & ~np.all(np.abs(scan[:, :2]) < POCKET_HALF - 0.001, axis=1)
    assert res.in_pocket.sum() == inside.sum()
    assert res.mean_m == pytest.approx(edge.sum() / inside.sum() * DEPTH / 2, rel=1e-9)


def test_concave_profile_error_no_point_in_pocket():
    model = cuboid_top(DEPTH)
    with pytest.raises(ValueError, match="inside the pocket"):
        concave_profile_error(model + [1.0, 0, 0], model, in_pocket, register=False)


def test_points_in_polygon_l_shape():
    poly = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    xy = np.array([[0.5, 0.5], [1.5, 0.5], [0.5, 1.5], [1.5, 1.5], [-0.1, 0.5]])
    np.testing.assert_array_equal(points_in_polygon(xy, poly), [True, True, True, False, False])
    with pytest.raises(ValueError, match="polygon"):
        points_in_polygon(xy, poly[:2])


# --------------------------------------------------------------------------- E_m


@pytest.fixture(scope="module")
def pedal_box():
    box = trimesh.creation.box(extents=[0.112, 0.060, 0.031])
    return np.asarray(box.vertices, float), np.asarray(box.faces)


def offset_face_points(vertices, faces, delta, n, seed):
    """Points ``delta`` outside the box faces, kept away from edges (exact distance = delta)."""
    pts, normals = sample_mesh_surface(vertices, faces, n, np.random.default_rng(seed))
    half = np.abs(vertices).max(axis=0)
    tangential = np.abs(pts) * (1 - np.abs(normals))
    keep = np.all(tangential < half - 2 * delta, axis=1)
    return pts[keep] + delta * normals[keep]


def test_sample_mesh_surface_on_the_surface(pedal_box):
    v, f = pedal_box
    pts, normals = sample_mesh_surface(v, f, 2000, np.random.default_rng(0))
    assert pts.shape == (2000, 3)
    assert np.max(point_to_mesh_distance(pts, v, f)) < 1e-7
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    # area weighting: share on the two 112 x 60 faces is 2*112*60 / total area
    area = 2 * (112 * 60 + 112 * 31 + 60 * 31)
    share = np.mean(np.abs(normals[:, 2]) > 0.5)
    assert share == pytest.approx(2 * 112 * 60 / area, abs=0.03)


def test_multiview_fusion_error_known_offset(pedal_box):
    v, f = pedal_box
    delta = 0.001
    scan = offset_face_points(v, f, delta, 3000, seed=1)
    np.testing.assert_allclose(point_to_mesh_distance(scan, v, f), delta, atol=1e-7)
    res = multiview_fusion_error(scan, v, f, 200_000, np.random.default_rng(2))
    # nearest-sample distances exceed the exact ones by a little (sample spacing ~0.35 mm)
    assert delta <= res.mean_m < delta + 5e-5
    assert res.n_points == scan.shape[0]


def test_register_to_mesh_recovers_offset(pedal_box):
    v, f = pedal_box
    scan_true, _ = sample_mesh_surface(v, f, 3000, np.random.default_rng(3))
    T = np.eye(4)
    T[:3, :3] = rot_x(1.0)
    T[:3, 3] = [0.002, -0.001, 0.0015]
    scan = apply_transform(np.linalg.inv(T), scan_true)
    res = register_to_mesh(scan, v, f, np.random.default_rng(4), max_corr_m=0.01, n_samples=50_000)
    err = np.linalg.norm(apply_transform(res.T, scan) - scan_true, axis=1)
    assert err.max() < 1e-4
    stats = multiview_fusion_error(apply_transform(res.T, scan), v, f, 100_000, np.random.default_rng(5))
    assert stats.mean_m < 3e-4


def test_mesh_bad_inputs(pedal_box):
    v, f = pedal_box
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="out of range"):
        multiview_fusion_error(v, v, f + 100, 100, rng)
    with pytest.raises(ValueError, match="integer"):
        sample_mesh_surface(v, f.astype(float), 10, rng)
    with pytest.raises(ValueError, match="n_samples"):
        sample_mesh_surface(v, f, 0, rng)


# --------------------------------------------------------------------------- Pepper measures


def test_planarity_rmse_alternating_offsets():
    a = 0.004
    p = checkerboard_plane(a=a) @ rot_x(10).T
    assert planarity_rmse(p, 200, np.random.default_rng(0)) == pytest.approx(a, abs=1e-12)
    best_trial = planarity_rmse(p, 200, np.random.default_rng(0), refine=False)
    assert best_trial >= a - 1e-12


def test_planarity_rmse_noise_and_speed():
    rng = np.random.default_rng(1)
    n, sigma = 50_000, 0.012
    xy = rng.uniform(-0.4, 0.4, size=(n, 2))
    p = np.column_stack([xy, 1.5 + 0.2 * xy[:, 0] + rng.normal(scale=sigma, size=n)])
    t0 = time.perf_counter()
    rmse = planarity_rmse(p, 1000, rng)
    elapsed = time.perf_counter() - t0
    # vertical noise sigma on a plane of slope 0.2 is sigma / sqrt(1.04) perpendicular
    assert rmse == pytest.approx(sigma / np.sqrt(1.04), rel=0.02)
    assert elapsed < 2.0


def test_plane_rmse_to_truth():
    a = 0.003
    p = checkerboard_plane(z=1.0, a=a)
    assert plane_rmse_to_truth(p, [0, 0, 1], 1.0) == pytest.approx(a, abs=1e-12)
    flat = checkerboard_plane(z=1.0, a=0.0)
    # an unnormalised normal is normalised with its offset: 2 z = 2.02 is z = 1.01
    assert plane_rmse_to_truth(flat, [0, 0, 2], 2.02) == pytest.approx(0.01, abs=1e-12)
    with pytest.raises(ValueError, match="non-zero"):
        plane_rmse_to_truth(flat, [0, 0, 0], 1.0)
    with pytest.raises(ValueError, match="normal"):
        plane_rmse_to_truth(flat, [0, 1], 1.0)


def test_density():
    d = np.array([[1.0, np.nan, 2.0, 0.0], [np.inf, 1.5, -1.0, 3.0]])
    assert density(d) == pytest.approx(4 / 8)
    assert density(np.full((240, 320), 1.2)) == 1.0
    with pytest.raises(ValueError, match="empty"):
        density(np.array([]))
    with pytest.raises(ValueError, match="None"):
        density(None)                     # used to read as a 0 % dense map


def test_subpixel_rms_on_a_noisy_tilted_plane():
    """A tilted plane with 2 mm Gaussian depth noise at 1 m: the plane is removed, the RMS is the noise and
    the subpixel RMS is rms f b / z^2 (f 1000 px, b 55 mm: 0.11 px)."""
    from simsensors.metrology.measures import subpixel_rms
    rng = np.random.default_rng(0)
    h, w = 720, 1280
    vv, uu = np.mgrid[0:h, 0:w]
    z = 1.0 + 1e-4 * (uu - w / 2) - 5e-5 * (vv - h / 2) + rng.normal(0, 0.002, (h, w))
    z[::7, ::5] = np.nan                                  # holes are skipped
    q = subpixel_rms(z, 1000.0, 0.055, roi_fraction=0.2)
    assert q["depth_rms_m"] == pytest.approx(0.002, rel=0.03)
    assert q["subpixel_rms_px"] == pytest.approx(0.002 * 1000.0 * 0.055, rel=0.03)
    assert q["mean_z_m"] == pytest.approx(1.0, abs=1e-3)
    assert 0.9 < q["valid_share"] < 1.0
    with pytest.raises(ValueError, match="roi_fraction"):
        subpixel_rms(z, 1000.0, 0.055, roi_fraction=0.0)
    with pytest.raises(ValueError, match="valid"):
        subpixel_rms(np.full((100, 100), np.nan), 1000.0, 0.055)
