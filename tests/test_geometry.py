import numpy as np
import pytest

from simsensors.geometry import (backproject, depth_to_range, look_at, pixel_rays_cam, project, range_to_depth,
                                 rotation_xyz_deg)
from simsensors.scene import Intrinsics


def test_centred_principal_point_convention():
    K = Intrinsics.from_fov(640, 480, 60.0)
    assert (K.cx, K.cy) == (319.5, 239.5)
    assert K.fx == pytest.approx(320 / np.tan(np.radians(30)))
    assert K.fov_x_deg == pytest.approx(60.0)


def test_ray_through_principal_point_is_optical_axis():
    K = Intrinsics(5, 3, 10.0, 10.0, 2.0, 1.0)
    d = pixel_rays_cam(K)
    np.testing.assert_allclose(d[1, 2], [0, 0, 1])
    assert d[1, 4, 0] > 0 and d[2, 2, 1] > 0  # x right, y down


def test_range_depth_round_trip():
    K = Intrinsics.from_fov(64, 48, 70.0, 50.0)
    rng = np.random.default_rng(1)
    r = rng.uniform(0.3, 5.0, (48, 64)).astype(np.float32)
    r[3, 4] = np.nan
    z = range_to_depth(r, K)
    assert np.isnan(z[3, 4])
    np.testing.assert_allclose(depth_to_range(z, K), r, rtol=1e-6)
    # corner pixel: z < range, centre: equal
    assert z[0, 0] < r[0, 0]


def test_range_to_depth_rejects_wrong_shape():
    K = Intrinsics.from_fov(64, 48, 70.0)
    with pytest.raises(ValueError, match="shape"):
        range_to_depth(np.ones((10, 10)), K)


def test_backproject_project_round_trip():
    K = Intrinsics(320, 240, 262.5, 262.5, 159.75, 119.75)
    rng = np.random.default_rng(2)
    z = rng.uniform(0.5, 3.0, (240, 320))
    p = backproject(z, K)
    uv = project(p, K)
    u, v = np.meshgrid(np.arange(320), np.arange(240))
    np.testing.assert_allclose(uv[:, 0], u.ravel(), atol=1e-9)
    np.testing.assert_allclose(uv[:, 1], v.ravel(), atol=1e-9)
    np.testing.assert_allclose(p[:, 2], z.ravel())


def test_look_at_default_is_identity_and_orthonormal():
    np.testing.assert_allclose(look_at((0, 0, 0), (0, 0, 1)), np.eye(4), atol=1e-12)
    T = look_at((0.3, -0.5, 0.1), (0, 0, 0.6))
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    fwd = np.array([0, 0, 0.6]) - np.array([0.3, -0.5, 0.1])
    np.testing.assert_allclose(R[:, 2], fwd / np.linalg.norm(fwd))


def test_rotation_order_x_then_y_then_z():
    R = rotation_xyz_deg((90, 90, 0))
    # x first: y-axis -> z; then y by 90: z -> x
    np.testing.assert_allclose(R @ [0, 1, 0], [1, 0, 0], atol=1e-12)


def test_intrinsics_validation_and_scaling():
    with pytest.raises(ValueError, match="fx"):
        Intrinsics(640, 480, -1.0, 1.0, 0, 0)
    K = Intrinsics(640, 480, 525.0, 525.0, 319.5, 239.5)
    K2 = K.scaled(0.5)
    # pixel-centre aware: new pixel 0 covers old pixels 0 and 1 (centre 0.5). Pepper's published
    # 320x240 intrinsics (cx = 159.75) are the naive halving; sensors that need them give them explicitly.
    assert (K2.width, K2.fx, K2.cx, K2.cy) == (320, 262.5, 159.5, 119.5)
    j = K.to_open3d_json()
    assert j["intrinsic_matrix"][6] == 319.5  # column-major


def test_register_depth_moves_a_plane_by_its_disparity_and_keeps_the_nearest():
    from simsensors.geometry import register_depth
    K = Intrinsics(200, 100, 150.0, 150.0, 99.5, 49.5)
    z = 1.25
    d = np.full((100, 200), z)
    same = register_depth(d, K, K)
    np.testing.assert_array_equal(same, d.astype(np.float32))
    # a camera 0.05 m to the right sees the plane shifted left by f b / z = 6 px, at the same depth
    T = np.eye(4)
    T[0, 3] = -0.05
    moved = register_depth(d, K, K, T)
    assert np.all(np.isnan(moved[:, -6:])) and np.allclose(moved[:, :-6], z)
    # two source pixels landing on one destination pixel: the nearer wins (z-buffer)
    d2 = np.full((100, 200), np.nan)
    d2[50, 100], d2[50, 101] = 2.0, 1.0
    K2 = Intrinsics(20, 10, 15.0, 15.0, 9.5, 4.5)            # 10x coarser grid: both fall in one pixel
    reg = register_depth(d2, K, K2)
    assert np.nanmin(reg) == pytest.approx(1.0) and np.count_nonzero(np.isfinite(reg)) == 1
    with pytest.raises(ValueError, match="shape"):
        register_depth(d[:50], K, K2)


@pytest.mark.parametrize("footprint", [True, False])
def test_register_depth_kernel_matches_the_numpy_version(footprint):
    """The compiled z-buffer gives the numpy version's map value for value: a D415-like depth map with holes and
    a near occluder onto a wider colour grid, rotated and shifted; a coarse map onto a 2x finer grid (Pepper);
    a camera so close that some footprints reach far outside the destination image."""
    from scipy.spatial.transform import Rotation

    from oracles.geometry_numpy import register_depth as register_depth_numpy

    from simsensors.geometry import register_depth
    rng = np.random.default_rng(3)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [0.3, -0.5, 0.2], degrees=True).as_matrix()
    T[:3, 3] = [-0.015, 0.001, 0.002]
    Ks, Kd = Intrinsics.from_fov(320, 180, 65.0), Intrinsics.from_fov(480, 270, 69.0)
    d = 0.8 + 0.4 * rng.random((180, 320))
    d[rng.random(d.shape) < 0.1] = np.nan
    d[:, 150:175] = 0.45                                     # occluder: its shadow must stay empty
    d[5, 5] = -1.0                                           # invalid by sign
    near = np.full((40, 60), 0.02)                           # 2 cm away: huge footprints, many off-screen
    Kc, Kf = Intrinsics.from_fov(160, 120, 58.0), Intrinsics.from_fov(320, 240, 58.0)
    coarse = 1.0 + 0.5 * rng.random((120, 160))
    for dep, K1, K2, TT in ((d, Ks, Kd, T), (d, Ks, Kd, None), (coarse, Kc, Kf, None), (coarse, Kc, Kf, T),
                            (near, Intrinsics.from_fov(60, 40, 60.0), Intrinsics.from_fov(60, 40, 60.0), T)):
        got = register_depth(dep, K1, K2, TT, footprint=footprint)
        ref = register_depth_numpy(np.asarray(dep, float), K1, K2, TT, footprint)
        assert got.dtype == np.float32 and got.shape == (K2.height, K2.width)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
        np.testing.assert_array_equal(got[~np.isnan(got)], ref[~np.isnan(ref)])
        assert np.count_nonzero(np.isfinite(got)) > 0
    Tn = T.copy()
    Tn[0, 1] = np.nan
    with pytest.raises(ValueError, match="T_dst_src must be finite"):
        register_depth(d, Ks, Kd, Tn, footprint=footprint)
    # depths so large that the projected corners overflow (inf / inf = NaN): skipped, nothing written out of
    # bounds (the kernel's box test is written so that NaN fails it)
    huge = np.full((4, 6), 1e308)
    Kh = Intrinsics.from_fov(6, 4, 60.0)
    T2 = np.eye(4)
    T2[0, 3] = 1e308
    got = register_depth(huge, Kh, Kh, T2, footprint=footprint)
    assert got.shape == (4, 6)
