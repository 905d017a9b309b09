import numpy as np
import pytest

import simsensors as ss
from simsensors.scene import SceneError


def _objs(body: str) -> str:
    return 'name = "t"\n' + body


def test_minimum_schema_and_truth(demo_scene):
    board, sphere = demo_scene.objects
    assert (board.kind, sphere.kind) == ("board", "sphere")
    assert (board.instance_id, sphere.instance_id) == (1, 2)
    assert sphere.truth == {"centre_m": [0.05, 0.02, 0.6], "radius_m": 0.015, "instance_id": 2,
                            "surfaces": [{"surface_id": 2001, "name": "sphere", "kind": "sphere",
                                          "centre_m": [0.05, 0.02, 0.6], "radius_m": 0.015, "instance_id": 2}]}
    n = np.array(board.truth["plane"]["normal"])
    np.testing.assert_allclose(n, [-0.5, 0, -np.sqrt(3) / 2], atol=1e-12)  # towards the camera side
    # the front face centre lies on the plane and 9 mm in front of the object centre
    c = np.array(board.truth["front_centre_m"])
    assert n @ c == pytest.approx(board.truth["plane"]["offset_m"])
    assert np.linalg.norm(c - np.array(board.position_m)) == pytest.approx(0.009)


@pytest.mark.parametrize("body, field, words", [
    ('[[objects]]\nkind = "cone"\nposition_m=[0,0,1]\n', "kind", "unknown value 'cone'"),
    ('[[objects]]\nkind = "sphere"\nposition_m=[0,0,1]\n', "radius_m", "missing required field"),
    ('[[objects]]\nkind = "sphere"\nradius_m = "5 mm"\nposition_m=[0,0,1]\n', "radius_m", "expected a number"),
    ('[[objects]]\nkind = "sphere"\nradius_m = 0.1\nposition_m=[0,1]\n', "position_m", "list of 3 numbers"),
    ('[[objects]]\nkind = "sphere"\nradius_m = 0.1\nposition_m=[0,0,1]\nmaterial="unobtainium"\n', "material",
     "unknown value 'unobtainium'"),
    ('[[objects]]\nkind = "sphere"\nradius_m = 0.1\nposition_m=[0,0,1]\nradius_mm=3\n', "radius_mm",
     "unknown field"),
    ('[[objects]]\nkind = "sphere"\nradius_m = 0.1\nposition_m=[0,0,-2]\n', "position_m", "behind the camera"),
    ('[[objects]]\nkind = "box"\nsize_m=[1,1,1]\nposition_m=[0,0,0.2]\n', "position_m", "inside the object"),
    ('[[objects]]\nkind = "mesh"\npath = "nope.ply"\nposition_m=[0,0,1]\n', None, "not found"),
])
def test_errors_name_file_object_and_field(body, field, words):
    with pytest.raises(SceneError) as ei:
        ss.scene_from_toml(_objs(body), source="bad.toml")
    msg = str(ei.value)
    assert msg.startswith("bad.toml: objects[0]")
    assert words in msg
    if field:
        assert f"field '{field}'" in msg


def test_invalid_toml_and_missing_file(tmp_path):
    with pytest.raises(SceneError, match="invalid TOML"):
        ss.scene_from_toml("name = ", source="x.toml")
    with pytest.raises(SceneError, match="file not found"):
        ss.load_scene(tmp_path / "missing.toml")
    with pytest.raises(SceneError, match="no such scene"):
        ss.load_scene("no_such_builtin_scene")


def test_load_by_path_name_and_string_agree(tmp_path):
    text = (ss.scene_from_toml.__module__ and open(ss.scene.scenes_dir() / "board_demo.toml").read())
    p = tmp_path / "demo.toml"
    p.write_text(text)
    a, b, c = ss.load_scene(p), ss.load_scene("board_demo"), ss.scene_from_toml(text)
    assert "board_demo" in ss.list_scenes()
    assert a.truth == b.truth == c.truth


def test_scene_dict_round_trip(demo_scene):
    again = ss.scene_from_dict(demo_scene.to_dict())
    assert again.truth == demo_scene.truth


def test_mesh_object_loads_relative_to_scene_file(tmp_path):
    import trimesh
    trimesh.creation.box((0.1, 0.1, 0.1)).export(tmp_path / "cube.ply")
    (tmp_path / "s.toml").write_text(_objs('[[objects]]\nkind="mesh"\npath="cube.ply"\nposition_m=[0,0,1]\n'))
    sc = ss.load_scene(tmp_path / "s.toml")
    np.testing.assert_allclose(sc.objects[0].local_bounds(), [[-0.05] * 3, [0.05] * 3])
    (tmp_path / "broken.ply").write_text("ply\nthis is not a mesh\n")
    (tmp_path / "b.toml").write_text(_objs('[[objects]]\nkind="mesh"\npath="broken.ply"\nposition_m=[0,0,1]\n'))
    with pytest.raises(SceneError, match=r"b.toml: objects\[0\] \(kind 'mesh'\)"):
        ss.load_scene(tmp_path / "b.toml")


def test_trajectory_arc_poses_look_at_target():
    sc = ss.scene_from_toml(_objs('[[objects]]\nkind="sphere"\nradius_m=0.05\nposition_m=[0,0,0.5]\n'
                                  '[trajectory]\nkind="arc"\ncentre_m=[0,0,0.5]\nradius_m=0.5\nn_poses=5\n'))
    assert len(sc.trajectory) == 5
    for T in sc.trajectory:
        to_c = np.array([0, 0, 0.5]) - T[:3, 3]
        assert np.linalg.norm(to_c) == pytest.approx(0.5)
        np.testing.assert_allclose(T[:3, 2], to_c / 0.5, atol=1e-12)
