"""The study's artefacts: solved holder layout, truth contracts, and ideal-sensor captures that recover each
artefact's truth with the metrology fits (sphere radius/centre and spacing, board plane, pocket depth, pedal
surface)."""
import json

import numpy as np
import pytest

import simsensors as ss
from simsensors.scene import artefacts as A
from simsensors.metrology import fit_plane_lsq, fit_sphere_lsq

PAIRS = [(i, j) for i in range(5) for j in range(i + 1, 5)]


def _holder(sphere_set="iron", d=0.6, **kw):
    objs = [dict(kind="sphere_holder", sphere_set=sphere_set, position_m=[0.0, 0.0, d], **kw)]
    return ss.scene_from_dict({"name": "h", "objects": objs})


def _front_mask(frame, obj, normal_world, cos_min=0.999):
    n_cam = frame.T_world_cam[:3, :3].T @ np.asarray(normal_world, float)
    nrm = np.nan_to_num(frame.truth.normals_cam)
    return (frame.truth.instance_id == obj) & (nrm @ n_cam > cos_min)


# --------------------------------------------------------------------------------------------- holder
def test_holder_layout_solution_residuals_and_shipped_file():
    lay = A.solve_holder_layout()
    assert len(lay["pairs"]) == 10
    assert lay["max_abs_residual_mm"] < 0.4           # every distance of thesis table 3.1 within 0.4 mm
    # S1 -> S5 along +x, numbered left to right
    xs = [s["x_mm"] for s in lay["seats"]]
    assert xs == sorted(xs)
    shipped = json.loads((A.artefacts_dir() / A.HOLDER_LAYOUT_FILE).read_text())
    for a, b in zip(lay["seats"], shipped["seats"]):
        assert abs(a["x_mm"] - b["x_mm"]) < 1e-3 and abs(a["y_mm"] - b["y_mm"]) < 1e-3
    for p in shipped["pairs"]:
        assert abs(p["layout_mm"] - p["table_mm"] - p["residual_mm"]) < 1e-6
    assert shipped["max_abs_residual_mm"] == pytest.approx(max(abs(p["residual_mm"]) for p in shipped["pairs"]))


@pytest.mark.parametrize("sphere_set", ["iron", "wood"])
def test_holder_truth_reproduces_the_table(sphere_set):
    scene = _holder(sphere_set, d=0.7)
    tr = scene.objects[0].truth
    json.dumps(scene.truth)
    c = np.array([s["centre_m"] for s in tr["spheres"]])
    base = tr["base_plane"]
    heights = np.array(base["normal"]) @ c.T - base["offset_m"]
    np.testing.assert_allclose(heights * 1e3, A.HOLDER_HEIGHTS_MM, atol=1e-9)
    for i, j in PAIRS:
        d_mm = 1e3 * np.linalg.norm(c[i] - c[j])
        assert abs(d_mm - A.HOLDER_DISTANCES_MM[i, j]) < 0.4
        assert tr["centre_distances_m"][f"S{i + 1}-S{j + 1}"] == pytest.approx(d_mm / 1e3)
    assert [s["radius_m"] for s in tr["spheres"]] == [0.015] * 5
    # test-bed plane is z = d, the spheres rise towards the camera (smaller z)
    assert base["normal"] == pytest.approx([0.0, 0.0, -1.0]) and base["offset_m"] == pytest.approx(-0.7)
    assert np.all(c[:, 2] < 0.7)


def test_holder_sets_ids_and_aluminium_seat():
    scene = _holder("iron_aluminium", aluminium_seat=3)
    h = scene.objects[0]
    tr = h.truth
    assert [s["material"] for s in tr["spheres"]] == ["iron", "iron", "aluminium", "iron", "iron"]
    assert tr["spheres"][2]["radius_m"] == pytest.approx(0.020)
    ids = [s["instance_id"] for s in tr["spheres"]]
    assert ids == list(h.part_ids) == [2, 3, 4, 5, 6] and tr["body_instance_id"] == h.instance_id == 1
    # the larger sphere sits higher on the same rim: sqrt(r^2 - rp^2) - sqrt(r0^2 - rp^2)
    rp = h.post_radius_m
    lift = np.sqrt(0.02 ** 2 - rp ** 2) - np.sqrt(0.015 ** 2 - rp ** 2)
    z = 0.6 - np.array(tr["spheres"][2]["centre_m"])[2]
    assert z == pytest.approx(0.100 + lift)
    assert [s["material"] for s in _holder("wood").objects[0].truth["spheres"]] == ["wood_turned"] * 5
    with pytest.raises(ss.SceneError, match="sphere_set"):
        _holder("gold")


def test_holder_ideal_capture_recovers_spheres_and_spacing():
    scene = ss.load_scene("thesis_spheres_iron_600mm")
    h = scene.objects[0]
    f = ss.make_sensor("ideal", width=640, height=400, fov_x_deg=65.0).capture(scene, seed=0)
    centres = []
    for s in h.truth["spheres"]:
        p = f.points_m("world", mask=f.truth.instance_id == s["instance_id"])
        assert len(p) > 300
        fit = fit_sphere_lsq(p)
        assert abs(fit.radius_m - s["radius_m"]) < 2e-5
        assert np.linalg.norm(fit.centre_m - s["centre_m"]) < 5e-5
        centres.append(fit.centre_m)
    c = np.array(centres)
    for i, j in PAIRS:
        assert abs(1e3 * np.linalg.norm(c[i] - c[j]) - A.HOLDER_DISTANCES_MM[i, j]) < 0.5
    # the body (posts, plate) is its own instance and occludes the test bed
    assert (f.truth.instance_id == h.instance_id).sum() > 1000


# --------------------------------------------------------------------------------------------- cuboid
def test_cuboid_mesh_is_closed_and_pocket_faces_are_tagged():
    import trimesh
    c = A.CutoutCuboid(position_m=(0, 0, 0.5), pocket_m=(0.02, 0.03), pocket_depth_m=0.012)
    v, f, inp = c.mesh()
    m = trimesh.Trimesh(np.array(v), np.array(f), process=False)
    assert m.is_watertight and m.is_volume
    assert m.volume == pytest.approx(0.06 * 0.06 * 0.03 - 0.02 * 0.03 * 0.012, rel=1e-9)
    # pocket faces: floor (area w*l) and four walls (perimeter * depth)
    area = trimesh.Trimesh(np.array(v), np.array(f)[inp], process=False).area
    assert area == pytest.approx(0.02 * 0.03 + 2 * (0.02 + 0.03) * 0.012, rel=1e-9)
    with pytest.raises(ValueError, match="pocket"):
        A.CutoutCuboid(pocket_m=(0.059, 0.01))
    with pytest.raises(ValueError, match="pocket_depth_m"):
        A.CutoutCuboid(pocket_depth_m=0.03)


@pytest.mark.parametrize("name", ["thesis_cuboid_10x10_800mm", "thesis_cuboid_20x30_500mm"])
def test_cuboid_ideal_capture_recovers_top_face_and_pocket_depth(name):
    scene = ss.load_scene(name)
    cub = scene.objects[0]
    tr = cub.truth
    json.dumps(tr)
    assert tr["pocket"]["instance_id"] == cub.part_ids[0] != cub.instance_id
    f = ss.make_sensor("ideal", width=640, height=480, fov_x_deg=40.0).capture(scene, seed=0)
    n_top = tr["top_face"]["plane"]["normal"]
    top = f.points_m("world", mask=_front_mask(f, cub.instance_id, n_top))
    floor = f.points_m("world", mask=_front_mask(f, tr["pocket"]["instance_id"], n_top))
    # drop the few silhouette pixels where a grazing ray meets the block's bottom edge on the test bed
    top = top[np.abs(top[:, 2] - np.median(top[:, 2])) < 1e-3]
    assert len(top) > 500 and len(floor) > 30
    ft, ff = fit_plane_lsq(top), fit_plane_lsq(floor)
    assert abs(abs(ft.normal @ np.array(n_top)) - 1.0) < 1e-8
    # fitted planes are oriented with offset >= 0 (normal away from the origin): compare |offset|
    assert abs(ft.offset_m - abs(tr["top_face"]["plane"]["offset_m"])) < 1e-6
    depth = ff.offset_m - ft.offset_m
    assert depth == pytest.approx(tr["pocket"]["depth_m"], abs=1e-6)
    # pocket footprint from the truth corners matches the segmented floor
    corners = np.array(tr["pocket"]["floor_corners_m"])
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    assert np.all(floor[:, :2] >= lo[:2] - 1e-6) and np.all(floor[:, :2] <= hi[:2] + 1e-6)
    pts, inp = A.sample_cuboid_top(tr, spacing_m=0.001)
    assert inp.sum() == round(tr["pocket"]["width_m"] * 1e3) * round(tr["pocket"]["length_m"] * 1e3)
    assert np.allclose(pts[inp, 2], np.array(tr["pocket"]["floor_centre_m"])[2])


# --------------------------------------------------------------------------------------------- planar
@pytest.mark.parametrize("name", ["thesis_board_wood_1500mm_30deg", "thesis_wall_concrete_2500mm_60deg",
                                  "pepper_whiteboard_2.0m"])
def test_planar_ideal_capture_recovers_the_plane(name):
    scene = ss.load_scene(name)
    board = scene.objects[0]
    tr = board.truth
    f = ss.make_sensor("ideal", width=320, height=240, fov_x_deg=65.0).capture(scene, seed=0)
    p = f.points_m("world", mask=_front_mask(f, board.instance_id, tr["plane"]["normal"]))
    assert len(p) > 2000
    fit = fit_plane_lsq(p)
    n = np.array(tr["plane"]["normal"])
    assert abs(fit.normal @ n) > 1 - 1e-9
    assert np.sign(fit.normal @ n) * fit.offset_m == pytest.approx(tr["plane"]["offset_m"], abs=2e-6)
    assert fit.rmse_m < 2e-6
    # the front face centre lies on the optical axis at the scene's distance
    assert tr["front_centre_m"] == pytest.approx([0.0, 0.0, scene.meta["distance_mm"] / 1e3], abs=1e-12)


def test_board_support_is_beside_and_above_the_board():
    scene = ss.load_scene("thesis_board_wood_1000mm_0deg")
    board, support = scene.objects[:2]
    assert support.kind == "board_support" and support.material == "support"
    lo, hi = support.local_bounds()
    w, h, _ = board.size_m
    assert lo[0] < -w / 2 and hi[0] > w / 2 and lo[1] < -h / 2 and hi[1] == pytest.approx(1.0)
    f = ss.make_sensor("ideal", width=320, height=240, fov_x_deg=65.0).capture(scene, seed=0)
    assert (f.truth.instance_id == support.instance_id).sum() > 200   # visible in the shot


# --------------------------------------------------------------------------------------------- pedal
def test_pedal_reference_mesh_is_watertight_with_the_stated_size():
    import trimesh
    ref = trimesh.load(A.artefacts_dir() / A.PEDAL_MESH_FILE, force="mesh", process=False)
    assert ref.is_watertight and ref.is_volume and ref.euler_number == 2
    model = A.build_pedal()
    # the shipped mesh is the model's surface. Not compared face by face: manifold3d 4 drops a vertex that
    # lies on an edge (2020 vertices and 4036 faces against the file's 2021 / 4038), same surface
    built = trimesh.Trimesh(model.vertices_m, model.faces, process=False)
    assert built.is_watertight and built.is_volume
    assert built.volume == pytest.approx(ref.volume, rel=1e-6)
    assert built.area == pytest.approx(ref.area, rel=1e-6)
    np.testing.assert_allclose(built.bounds, ref.bounds, atol=1e-8)
    from scipy.spatial import cKDTree
    assert cKDTree(ref.vertices).query(model.vertices_m)[0].max() < 1e-8    # every built vertex is in the file
    # enclosure 112 x 60 x 31 mm (a Hammond 1590B-size box, PedalParams); jacks and switch protrude
    enc = model.vertices_m[np.unique(model.faces[model.part == model.part_names.index("enclosure")])]
    np.testing.assert_allclose(np.ptp(enc, axis=0) * 1e3, [112.0, 60.0, 31.0], atol=0.05)
    p = A.PedalParams()
    np.testing.assert_allclose(ref.extents * 1e3, [p.length + 2.5, p.width + 6.0, p.height + p.switch_height],
                               atol=0.05)
    assert set(np.unique(model.part)) == set(range(len(model.part_names)))


def test_pedal_truth_and_capture_lie_on_the_reference_mesh():
    import open3d as o3d
    scene = ss.load_scene("thesis_pedal_multiview")
    ped = scene.objects[0]
    tr = ped.truth
    json.dumps(tr)
    assert tr["instance_id"] == ped.instance_id == 1
    assert tr["size_m"][2] == pytest.approx(0.0485)
    mesh = o3d.io.read_triangle_mesh(tr["mesh_path"])
    mesh.transform(np.array(tr["T_world_obj"]))
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    cam = ss.make_sensor("ideal", width=320, height=240, fov_x_deg=30.0)
    for k in (0, 50, 99):
        f = cam.capture(scene, seed=0, pose=scene.trajectory[k])
        p = f.points_m("world", mask=f.truth.instance_id == ped.instance_id)
        assert len(p) > 2000
        dist = rc.compute_distance(o3d.core.Tensor(p.astype(np.float32))).numpy()
        assert np.quantile(dist, 0.99) < 2e-5
    # lying flat: the lowest vertex is on the test-bed plane z = 0.5
    v = np.asarray(mesh.vertices)
    assert v[:, 2].max() == pytest.approx(0.5, abs=1e-9)


def test_composite_kinds_round_trip_through_the_scene_schema():
    for name in ("thesis_spheres_iron_aluminium_700mm", "thesis_cuboid_20x10_600mm", "thesis_pedal_multiview",
                 "thesis_board_wood_2000mm_60deg"):
        s = ss.load_scene(name)
        back = ss.scene_from_dict(s.to_dict())
        assert json.dumps(back.truth, sort_keys=True) == json.dumps(s.truth, sort_keys=True)
