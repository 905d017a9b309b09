"""Rendered truth against analytic ray-plane / ray-sphere intersections (float64 oracles in conftest)."""
import numpy as np
import pytest

import simsensors as ss
from simsensors.geometry import look_at, range_to_depth
from simsensors.render import Imager, ProjectorEmitter, RenderRequest, render
from simsensors.scene import Intrinsics

from conftest import ray_plane_range, ray_sphere_range, world_rays


def _front_face_mask(frame, board):
    n_cam = frame.T_world_cam[:3, :3].T @ np.array(board.truth["plane"]["normal"])
    nrm = np.nan_to_num(frame.truth.normals_cam)
    return (frame.truth.instance_id == board.instance_id) & (nrm @ n_cam > 0.999)


def test_board_and_sphere_depth_match_analytic_surfaces(demo_scene, ideal_frame):
    f = ideal_frame
    board, sphere = demo_scene.objects
    d, o = world_rays(f.intrinsics, f.T_world_cam)
    t_plane = ray_plane_range(d, o, board.truth["plane"]["normal"], board.truth["plane"]["offset_m"])
    t_sph = ray_sphere_range(d, o, sphere.truth["centre_m"], sphere.truth["radius_m"])
    z_plane, z_sph = range_to_depth(t_plane, f.intrinsics), range_to_depth(t_sph, f.intrinsics)
    front = _front_face_mask(f, board)
    sph = f.truth.instance_id == sphere.instance_id
    assert front.sum() > 100_000 and sph.sum() > 500
    assert np.max(np.abs(f.depth_m[front] - z_plane[front])) < 1e-5
    assert np.max(np.abs(f.depth_m[sph] - z_sph[sph])) < 1e-5
    # the sphere mask is exactly where the analytic sphere is nearest (up to silhouette pixels)
    analytic_sph = np.isfinite(t_sph) & (t_sph < t_plane)
    assert (analytic_sph ^ sph).sum() <= 0.02 * sph.sum() + 8
    # no surface -> NaN and flagged
    miss = f.truth.instance_id == 0
    assert miss.any() and np.isnan(f.depth_m[miss]).all()
    assert (f.invalid_reason[miss] & int(ss.Invalid.NO_RETURN)).all()


def test_truth_normals_face_camera_and_are_exact_on_sphere(demo_scene, ideal_frame):
    f = ideal_frame
    sphere = demo_scene.objects[1]
    sph = f.truth.instance_id == sphere.instance_id
    p = f.points_m(mask=sph)
    n_true = (p - np.array(sphere.truth["centre_m"])) / sphere.radius_m
    n = f.truth.normals_cam[sph]
    assert np.max(np.linalg.norm(n - n_true, axis=1)) < 1e-3
    assert np.all(np.sum(n * p, axis=1) < 0)


def test_least_squares_sphere_fit_on_points_recovers_truth(demo_scene, ideal_frame):
    from simsensors.metrology import fit_sphere_lsq
    sphere = demo_scene.objects[1]
    p = ideal_frame.points_m(mask=ideal_frame.truth.instance_id == sphere.instance_id)
    fit = fit_sphere_lsq(p)
    c, r = fit.centre_m, fit.radius_m
    assert abs(r - sphere.radius_m) < 0.05e-3
    assert np.linalg.norm(c - sphere.truth["centre_m"]) < 0.05e-3


def test_plane_fit_on_rotated_board(demo_scene, ideal_frame):
    board = demo_scene.objects[0]
    p = ideal_frame.points_m(mask=_front_face_mask(ideal_frame, board))
    c = p.mean(axis=0)
    n = np.linalg.svd(p - c, full_matrices=False)[2][-1]
    n *= np.sign(n @ board.truth["plane"]["normal"])
    assert np.degrees(np.arccos(min(1, n @ board.truth["plane"]["normal"]))) < 1e-3
    assert abs(n @ c - board.truth["plane"]["offset_m"]) < 1e-6


def test_instance_and_material_ids(demo_scene, ideal_frame):
    from simsensors.scene import material_index
    ids = set(np.unique(ideal_frame.truth.instance_id))
    assert ids == {0, 1, 2}
    assert set(np.unique(ideal_frame.truth.material_id)) == {0, material_index("matte_white")}


def test_off_centre_principal_point_and_moved_camera_match_oracle():
    """Non-centred principal point, non-square pixels and a general pose (truth path)."""
    sc = ss.scene_from_toml('[[objects]]\nkind="sphere"\nradius_m=0.1\nposition_m=[0.2,0.1,1.5]\n')
    K = Intrinsics(200, 150, 180.0, 170.0, 90.3, 80.7)
    T = look_at((0.1, -0.2, 0.05), (0.2, 0.1, 1.5), up=(0, -1, 0.1))
    v = render(RenderRequest(sc, (Imager("c", K, T, channels=("depth", "range")),)))["c"]
    d, o = world_rays(K, T)
    t = ray_sphere_range(d, o, (0.2, 0.1, 1.5), 0.1)
    hit = np.isfinite(t)
    assert hit.sum() > 300
    np.testing.assert_array_equal(np.isfinite(v.range_m), hit)
    assert np.max(np.abs(v.range_m[hit] - t[hit])) < 1e-5


def test_radiance_image_is_registered_with_truth():
    """The rendered image (Mitsuba perspective sensor) and the truth rays share the pixel grid, also
    with an off-centre principal point: the bright sphere's silhouette matches its instance mask."""
    sc = ss.scene_from_toml('[[objects]]\nkind="sphere"\nradius_m=0.05\nposition_m=[0.05,-0.03,0.8]\n'
                            '[[lights]]\nkind="point"\nposition_m=[0,0,0]\nintensity_w_sr=1.0\n')
    K = Intrinsics(160, 120, 150.0, 150.0, 70.0, 66.0)
    v = render(RenderRequest(sc, (Imager("c", K, np.eye(4), channels=("instance", "radiance"), spp=64),)))["c"]
    lum = v.radiance.mean(axis=-1)
    mask = v.instance_id == 1
    yy, xx = np.mgrid[:K.height, :K.width]
    w = lum / lum.sum()
    # same centre within a small fraction of a pixel (a 0.5 px convention slip would show as 0.5)
    assert abs((w * xx).sum() - xx[mask].mean()) < 0.15
    assert abs((w * yy).sum() - yy[mask].mean()) < 0.15
    lit = lum > 0
    assert lit[mask].all()                      # every pixel-centre hit is lit
    assert (lit & ~mask).sum() < 2 * np.pi * np.sqrt(mask.sum() / np.pi) + 8  # only a silhouette ring


def test_projector_pattern_lands_where_projected():
    """A co-located projector with the imager's FOV maps pattern pixel (u, v) onto image pixel (u, v)."""
    sc = ss.scene_from_toml('[[objects]]\nkind="board"\nsize_m=[3,3,0.01]\nposition_m=[0,0,1]\n'
                            '[[lights]]\nkind="constant"\nradiance=0.0\n')
    pat = np.zeros((48, 64), np.float32)
    pat[:12, :16] = 1.0  # top-left block
    K = Intrinsics.from_fov(64, 48, 60.0)
    req = RenderRequest(sc, (Imager("ir", K, np.eye(4), band="nir", channels=("radiance",), spp=4),),
                        emitters=(ProjectorEmitter(pat, np.eye(4), 60.0, 1.0),))
    r = render(req)["ir"].radiance
    assert r.ndim == 2
    lit = r > 0.5 * r.max()
    vv, uu = np.nonzero(lit)
    assert (uu.min(), uu.max(), vv.min(), vv.max()) == (0, 15, 0, 11)


def test_projector_texture_is_cached_per_read_only_pattern_and_renders_as_rgb():
    """The one-channel projector texture gives the image of the RGB bitmap it replaced, bit for bit; a
    read-only pattern reuses its texture across renders, a writable one (which may change) does not."""
    import simsensors.render.mitsuba_backend as mb
    sc = ss.scene_from_toml('[[objects]]\nkind="board"\nsize_m=[3,3,0.01]\nposition_m=[0,0,1]\n'
                            '[[lights]]\nkind="constant"\nradiance=0.05\n')
    rng = np.random.default_rng(3)
    pat = rng.random((60, 80)).astype(np.float32)
    K = Intrinsics.from_fov(80, 60, 60.0)
    T_proj = look_at((0.03, 0.0, 0.0), (0.0, 0.0, 1.0))
    req = RenderRequest(sc, (Imager("ir", K, np.eye(4), band="nir", channels=("radiance",), spp=4),),
                        emitters=(ProjectorEmitter(pat, T_proj, 62.0, 1.0),), seed=5)
    mono = render(req)["ir"].radiance
    mi = mb._mi()
    def rgb_tex(m, p):
        return m.load_dict({"type": "bitmap", "raw": True, "filter_type": "nearest",
                            "bitmap": m.Bitmap(np.repeat(np.asarray(p, np.float32)[..., None], 3, 2))})

    orig = mb._projector_texture
    try:
        mb._projector_texture = rgb_tex
        rgb = render(req)["ir"].radiance
    finally:
        mb._projector_texture = orig
    assert mono.max() > 0 and np.array_equal(mono, rgb)
    ro = pat.copy()
    ro.setflags(write=False)
    assert mb._projector_texture(mi, ro) is mb._projector_texture(mi, ro)
    assert mb._projector_texture(mi, pat) is not mb._projector_texture(mi, pat)
    view = pat[:]                                   # read-only view of a writable array: may still change
    view.setflags(write=False)
    assert mb._projector_texture(mi, view) is not mb._projector_texture(mi, view)
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        mb._projector_texture(mi, np.zeros((4, 4, 3), np.float32))


def test_scene_lights_in_bands():
    """An LED-like room light (nir_fraction 0) lights the visible band only."""
    sc = ss.scene_from_toml('[[objects]]\nkind="board"\nsize_m=[2,2,0.01]\nposition_m=[0,0,1]\n'
                            '[[lights]]\nkind="constant"\nradiance=1.0\nnir_fraction=0.0\n')
    K = Intrinsics.from_fov(32, 24, 40.0)
    req = RenderRequest(sc, (Imager("vis", K, np.eye(4), band="visible", channels=("radiance",), spp=4),
                             Imager("ir", K, np.eye(4), band="nir", channels=("radiance",), spp=4)))
    out = render(req)
    assert out["vis"].radiance.mean() == pytest.approx(0.8, rel=0.02)  # albedo 0.8 under unit radiance
    assert out["ir"].radiance.max() == 0.0
