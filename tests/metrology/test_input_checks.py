"""Bad input to the standalone metrology API gives a clear error instead of a wrong answer (without the
checks, each case below passes silently or crashes deep inside numpy / Open3D)."""
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from simsensors.metrology import fits, measures, multiview, registration, roi


def _plane_cloud(n=400, seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-0.1, 0.1, (n, 2))
    z = 0.5 + 0.2 * xy[:, 0] + 0.05 * np.sin(20 * xy[:, 1])     # curved enough for ICP to lock
    return np.column_stack([xy, z])


def test_thesis_fusion_refuses_non_finite_points_and_bad_parameters():
    pts = _plane_cloud()
    good = [(pts, np.ones(len(pts), bool)), (pts, np.ones(len(pts), bool))]
    assert multiview.thesis_fusion(good).n_points > 0
    bad = pts.copy()
    bad[7] = np.nan                      # outside the ROI: it used to corrupt the downsampled ICP cloud
    roi_mask = np.ones(len(pts), bool)
    roi_mask[7] = False
    with pytest.raises(ValueError, match=r"clouds\[0\] points contains non-finite"):
        multiview.thesis_fusion([(bad, roi_mask), good[1]])
    with pytest.raises(ValueError, match="in_roi must be a bool array"):
        multiview.thesis_fusion([(pts, np.ones(len(pts) - 1, bool))])
    with pytest.raises(ValueError, match="append_radius_m must be a positive"):
        multiview.thesis_fusion(good, append_radius_m=0.0)
    with pytest.raises(ValueError, match="method must be"):
        multiview.thesis_fusion(good[:1], method="x")


def test_icp_refuses_a_non_rigid_init_and_non_unit_normals():
    pts = _plane_cloud()
    scaled = np.diag([1.01, 1.01, 1.01, 1.0])
    with pytest.raises(ValueError, match="init must be a rigid transform.*orthonormal"):
        registration.icp(pts, pts, "point_to_point", init=scaled)
    with pytest.raises(ValueError, match="normals must be unit vectors"):
        registration.icp(pts, pts, "point_to_plane", target_normals=np.zeros_like(pts))
    import open3d as o3d
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.vstack([pts, [np.nan, 0, 0]])))
    with pytest.raises(ValueError, match="non-finite"):
        registration.icp(pc, pts, "point_to_point")
    with pytest.raises(ValueError, match="init must be finite, got 1 NaN"):
        registration.icp(pts, pts, "point_to_point",
                         init=np.where(np.eye(4) == 1, np.eye(4), 0) + np.diag([np.nan, 0, 0, 0]))
    nan_normals = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    nan_normals[3] = np.nan
    with pytest.raises(ValueError, match="normals must be finite: 1 of"):
        registration.icp(pts, pts, "point_to_plane", target_normals=nan_normals)
    r = registration.icp(pts, pts, "point_to_point")          # the good case still converges on itself
    assert r.converged and np.allclose(r.T, np.eye(4), atol=1e-9)


def test_scaled_icp_refuses_a_sheared_init_and_a_tree_of_other_points():
    pts = _plane_cloud()
    shear = np.eye(4)
    shear[0, 1] = 0.3
    with pytest.raises(ValueError, match="similarity"):
        registration.scaled_icp(pts, pts, 0.05, init=shear)
    stale = cKDTree(_plane_cloud(seed=1))
    with pytest.raises(ValueError, match="target_tree is not built over target"):
        registration.scaled_icp(pts * 1.05, pts, 0.05, target_tree=stale)
    ok = registration.scaled_icp(pts * 1.05, pts, 0.05, target_tree=cKDTree(pts))
    assert abs(ok.scale - 1 / 1.05) < 1e-6


def test_evaluate_scan_marks_a_perfect_scan_on_a_large_mesh_as_registered():
    """Fitness counts scan points near the mesh SURFACE; near a mesh sample, a 2 m x 2 m plate sampled 60 000
    times (samples about 8 mm apart) left a perfect scan at fitness 0.25, 'not registered'."""
    V = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]])
    F = np.array([[0, 1, 2], [0, 2, 3]])
    rng = np.random.default_rng(0)
    scan = np.column_stack([rng.uniform(-0.9, 0.9, (3000, 2)), np.zeros(3000)])
    ev = multiview.evaluate_scan(scan, V, F, np.eye(4), np.random.default_rng(1))
    assert ev.e_m_m < 1e-6 and ev.fitness == 1.0 and ev.registered
    with pytest.raises(ValueError, match="gates_m"):
        multiview.evaluate_scan(scan, V, F, np.eye(4), np.random.default_rng(1), gates_m=())


def test_lmeds_plane_keeps_every_point_of_an_exact_plane():
    p = _plane_cloud()
    p[:, 2] = 0.5 + 0.2 * p[:, 0]
    fit = fits.fit_plane_lmeds(p, 50, np.random.default_rng(0))
    assert int(np.count_nonzero(fit.inliers)) == len(p)


def test_masks_and_normals_of_the_roi_helpers_are_checked():
    depth = np.full((4, 5), 1.0, np.float32)
    frame = SimpleNamespace(depth_m=depth)
    with pytest.raises(ValueError, match="window must be a bool mask"):
        roi.segment_depth_band(frame, np.ones((4, 5), int), 0.5, 1.5)
    with pytest.raises(ValueError, match=r"window has shape \(4, 4\)"):
        roi.segment_depth_band(frame, np.ones((4, 4), bool), 0.5, 1.5)
    assert roi.segment_depth_band(frame, np.ones((4, 5), bool), 0.5, 1.5).all()
    normals = np.zeros((4, 5, 3), np.float32)
    normals[..., 2] = -1.0
    fr = SimpleNamespace(depth_m=depth, truth=SimpleNamespace(normals_cam=normals), T_world_cam=np.eye(4))
    with pytest.raises(ValueError, match="normal_world must be a finite non-zero"):
        roi.facing_mask(fr, [0.0, 0.0, 0.0])
    assert roi.facing_mask(fr, [0.0, 0.0, -2.0]).all()


def test_measures_refuse_impossible_values():
    with pytest.raises(ValueError, match="positive"):
        measures.sphere_radius_error([-0.02], 0.02)
    with pytest.raises(ValueError, match="at least one distance"):
        measures.DistanceStats.of([])
    with pytest.raises(ValueError, match="fx_px must be a positive finite number"):
        measures.subpixel_rms(np.ones((10, 10)), float("nan"), 0.05)
