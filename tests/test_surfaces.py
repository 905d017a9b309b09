"""Truth per surface (frame.truth.surface_id, objects' truth["surfaces"]) and the mask helpers."""
import numpy as np
import pytest

import simsensors as ss
from simsensors.dataset import write_dataset
from simsensors.frame import erode_mask
from simsensors.scene.surfaces import SURFACE_STRIDE


def _names(scene):
    return {s["surface_id"]: s for o in scene.objects for s in o.truth["surfaces"]}


def _fit_plane(P):
    c = P.mean(axis=0)
    n = np.linalg.svd(P - c, full_matrices=False)[2][2]
    return n, c


def test_a_plane_fit_on_the_front_face_mask_of_the_ideal_sensor_is_exact():
    """The instance mask of a board holds its side faces too; the front face's mask holds only the front."""
    scene = ss.load_scene("board_demo")
    f = ss.make_sensor("ideal", width=320, height=240).capture(scene)
    board = scene.objects[0]
    front = next(s for s in board.truth["surfaces"] if s["name"] == "front")
    assert front["surface_id"] == SURFACE_STRIDE * board.instance_id + 5
    np.testing.assert_allclose(front["normal"], board.truth["plane"]["normal"], atol=1e-15)
    n, c = _fit_plane(f.points_m("world", f.surface_mask(front["surface_id"])))
    n = n * np.sign(n @ front["normal"])
    assert np.degrees(np.arccos(min(1.0, n @ np.asarray(front["normal"])))) < 1e-4
    assert abs(n @ c - front["offset_m"]) < 1e-6
    # the side faces the camera sees are labelled as such, on the instance
    inst = f.truth.instance_id == board.instance_id
    assert (f.truth.surface_id[inst] // SURFACE_STRIDE == board.instance_id).all()
    side = inst & (f.truth.surface_id != front["surface_id"])
    assert side.sum() > 50                              # board_demo's board is turned 30 deg: a side shows


def test_every_pixel_of_an_artefact_is_on_the_surface_it_is_labelled_with():
    """Cut-out cuboid tilted so its pocket walls show, and the sphere holder: every object pixel gets a surface,
    its truth point lies on that surface's analytic description and its truth normal is the surface's."""
    toml = '''
[camera]
position_m = [0, -0.25, 0]
look_at_m = [0, 0, 0.45]
[[objects]]
kind = "cutout_cuboid"
position_m = [0, 0, 0.45]
rotation_deg = [-60, 0, 20]
pocket_m = [0.02, 0.03]
[[objects]]
kind = "board"
position_m = [0, 0, 0.6]
size_m = [2, 2, 0.02]
'''
    for scene in (ss.scene_from_toml(toml), ss.load_scene("thesis_spheres_iron_500mm")):
        f = ss.make_sensor("ideal", width=320, height=240).capture(scene)
        sid, inst = f.truth.surface_id, f.truth.instance_id
        assert ((sid == 0) == (inst == 0)).all()
        table = _names(scene)
        T = f.T_world_cam
        seen = set()
        for k in np.unique(sid[sid > 0]):
            s = table[int(k)]
            m = sid == k
            P = f.points_m("world", m)
            N = f.truth.normals_cam[m] @ T[:3, :3].T
            if s["kind"] == "plane":
                assert np.max(np.abs(P @ np.asarray(s["normal"]) - s["offset_m"])) < 5e-5, s["name"]
                assert np.min(N @ np.asarray(s["normal"])) > 0.999, s["name"]
            elif s["kind"] == "sphere":
                r = np.linalg.norm(P - np.asarray(s["centre_m"]), axis=1)
                assert np.max(np.abs(r - s["radius_m"])) < 5e-5, s["name"]
            seen.add(s["name"])
        if scene.objects[0].kind == "cutout_cuboid":
            assert {"top", "pocket floor"} <= seen and any(n.startswith("pocket wall") for n in seen), seen
        else:
            assert {f"sphere S{i}" for i in range(1, 6)} <= seen and "plate top" in seen, seen


def test_surface_ids_travel_through_a_dataset(tmp_path):
    scene = ss.load_scene("board_demo")
    s = ss.make_sensor("ideal", width=64, height=48)
    write_dataset(scene, s, tmp_path / "ds")
    f = ss.open_dataset(tmp_path / "ds")[0]
    np.testing.assert_array_equal(f.truth.surface_id, s.capture(scene).truth.surface_id)
    assert f.truth.surface_id.dtype == np.int32


def test_erode_mask():
    m = np.zeros((12, 14), bool)
    m[1:11, 2:12] = True                             # a 10 x 10 square
    e = erode_mask(m, 2)
    assert e.sum() == 36 and e[3:9, 4:10].all()
    assert (erode_mask(m, 0) == m).all()
    full = np.ones((5, 5), bool)
    assert erode_mask(full, 1).sum() == 9            # the image border counts as outside
    with pytest.raises(ValueError):
        erode_mask(m, -1)


def test_within_band_drops_pixels_that_read_another_depth():
    scene = ss.load_scene("board_demo")
    f = ss.make_sensor("d415", width=160, height=120).capture(scene)
    m = f.truth.instance_id > 0
    b = f.within_band(m, 0.01)
    err = np.abs(f.depth_m - f.truth.depth_m)
    assert b.sum() > 0 and (err[b] <= 0.01).all() and not (b & ~m).any()
    assert b.sum() == int((m & (err <= 0.01)).sum())
