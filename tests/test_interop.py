"""Installable and interoperable datasets: shipped data, self-contained datasets (truth meshes and mesh files
copied in), the top-level intrinsics of registered depth, colour as 8-bit sRGB, per-pixel provenance of depth,
and trajectory sampling (stride, spread)."""
import json
import shutil

import cv2
import numpy as np
import pytest

import simsensors as ss
from simsensors.cli import main
from simsensors.colour import srgb8, srgb_to_linear
from simsensors.dataset import DatasetError, trajectory_indices, write_dataset
from simsensors.frame import Frame, Provenance, Truth
from simsensors.metrology.measures import point_to_mesh_distance
from simsensors.resources import data_dir
from simsensors.scene import Intrinsics
from simsensors.scene.models import object_model
from simsensors.sensors.stereo import register_depth, register_labels

PEDAL_SCENE = "thesis_pedal_multiview"


# -- shipped data ---------------------------------------------------------------------------------------
def test_shipped_data_is_found_where_it_is_and_the_scene_loader_uses_it():
    scenes, artefacts = data_dir("scenes"), data_dir("artefacts")
    assert (scenes / "board_demo.toml").is_file()
    assert (artefacts / "pedal_reference.ply").is_file() and (artefacts / "sphere_holder_layout.json").is_file()
    assert "board_demo" in ss.list_scenes()
    assert ss.load_scene("board_demo").source == str(scenes / "board_demo.toml")
    with pytest.raises(ValueError, match="unknown data folder"):
        data_dir("models")


def test_the_pedal_reference_mesh_is_the_rendered_mesh():
    """The truth's reference mesh file holds the triangles the renderer draws (its n_triangles is the file's)."""
    import trimesh
    scene = ss.load_scene(PEDAL_SCENE)
    pedal = next(o for o in scene.objects if o.kind == "pedal")
    ref = trimesh.load(pedal.truth["mesh_path"], force="mesh", process=False)
    assert len(ref.faces) == pedal.truth["n_triangles"] == len(object_model(pedal)["faces"])


# -- self-contained datasets ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pedal_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("pedal") / "ds"
    scene = ss.load_scene(PEDAL_SCENE)
    write_dataset(scene, ss.make_sensor("ideal", width=96, height=72), out, frames=2,
                  poses=trajectory_indices(len(scene.trajectory), 2, spread=True))
    return out


def test_a_copied_dataset_keeps_its_truth(pedal_dataset, tmp_path):
    copy = tmp_path / "elsewhere" / "ds"
    shutil.copytree(pedal_dataset, copy)
    ds = ss.open_dataset(copy)
    text = (copy / "manifest.json").read_text()
    assert str(pedal_dataset) not in text and str(data_dir("artefacts")) not in text   # no path outside itself
    # every file the truth names is the dataset's own, by relative path and content hash
    pedal = next(o for o in ds.manifest["truth"]["objects"] if o["kind"] == "pedal")
    ref = copy / pedal["mesh_path"]
    assert ref.is_file() and not pedal["mesh_path"].startswith("/")
    import hashlib
    assert hashlib.sha256(ref.read_bytes()).hexdigest() == pedal["mesh_path_sha256"]
    assert len(ds.scene.objects) == len(ss.load_scene(PEDAL_SCENE).objects)
    # the models are the rendered geometry: an ideal frame's points lie on them
    f = ds[0]
    for rec in ds.models:
        V, F = ds.model_mesh(rec["instance_id"])
        assert (len(V), len(F)) == (rec["n_vertices"], rec["n_triangles"])
        T = np.asarray(rec["T_world_model"])
        mask = np.isin(f.truth.instance_id, rec["instance_ids"]) & f.valid
        if mask.sum() < 20:
            continue
        d = point_to_mesh_distance(f.points_m("world", mask), V @ T[:3, :3].T + T[:3, 3], F)
        # float32 depth at about 0.5 m: 0.03 um; triangle meshes are exact (no tessellated sphere here)
        assert np.max(np.abs(d)) < 2e-5, (rec["kind"], np.max(np.abs(d)))


def test_a_damaged_model_is_refused_by_name(pedal_dataset, tmp_path):
    copy = tmp_path / "ds"
    shutil.copytree(pedal_dataset, copy)
    rec = ss.open_dataset(copy).models[0]
    p = copy / rec["file"]
    p.write_bytes(p.read_bytes()[:-8])
    with pytest.raises(DatasetError, match="damaged"):
        ss.open_dataset(copy).model_mesh(rec["instance_id"])


def test_a_mesh_object_s_file_travels_with_the_dataset(tmp_path):
    import trimesh
    mesh = tmp_path / "user" / "wedge.ply"
    mesh.parent.mkdir()
    trimesh.creation.box((0.1, 0.1, 0.1)).export(mesh)
    (tmp_path / "user" / "scene.toml").write_text(
        '[camera]\nposition_m = [0, 0, 0]\nlook_at_m = [0, 0, 1]\n'
        '[[objects]]\nkind = "mesh"\npath = "wedge.ply"\nposition_m = [0, 0, 0.6]\n')
    out = tmp_path / "ds"
    assert main(["render", str(tmp_path / "user" / "scene.toml"), "--sensor", "ideal", "--param", "width=32",
                 "--param", "height=24", "--out", str(out), "--quiet"]) == 0
    shutil.rmtree(tmp_path / "user")                       # the user's folder is gone
    ds = ss.open_dataset(out)
    obj = ds.manifest["scene"]["objects"][0]
    assert obj["path"].startswith("models/source/wedge-") and (out / obj["path"]).is_file()
    np.testing.assert_allclose(ds.scene.objects[0].local_bounds(), [[-0.05] * 3, [0.05] * 3], atol=1e-12)


# -- intrinsics of registered depth ---------------------------------------------------------------------
def test_top_level_intrinsics_describe_the_depth_as_written(tmp_path):
    """With align_to_rgb the depth is on the colour camera's grid: the top-level file says so."""
    s = ss.make_sensor("d415", align_to_rgb=True, width=160, height=120, rgb_width=128, rgb_height=96)
    out = tmp_path / "ds"
    write_dataset(ss.load_scene("board_demo"), s, out)
    ds = ss.open_dataset(out)
    f = ds[0]
    assert f.intrinsics == s.rgb_intrinsics != s.intrinsics
    top = json.loads((out / "intrinsics.json").read_text())
    assert top == f.intrinsics.to_open3d_json() == json.loads((out / "frames/000000/intrinsics.json").read_text())
    assert ds.intrinsics == f.intrinsics
    assert (f.depth_m.shape[1], f.depth_m.shape[0]) == (128, 96)


# -- colour ---------------------------------------------------------------------------------------------
def test_srgb_transfer_function_values():
    lin = np.array([[[0.0, 1.0, 0.5], [0.0031308, 2.0, -1.0]]])
    out = srgb8(lin)
    # IEC 61966-2-1: 0.5 -> 1.055 * 0.5^(1/2.4) - 0.055 = 0.7354 -> 188; 0.0031308 -> 12.92 x = 0.04045 -> 10
    assert out.tolist() == [[[0, 255, 188], [10, 255, 0]]]
    x = np.linspace(0, 1, 1001)
    enc = srgb8(np.stack([x, x, x], -1)[None])[0, :, 0]
    exact = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    assert np.max(np.abs(enc / 255.0 - exact)) <= 0.5 / 255 + 1e-12        # rounding to 8 bits, nothing more
    # and the inverse gives back the linear value of each code
    assert np.max(np.abs(srgb8(srgb_to_linear(np.arange(256, dtype=np.uint8))[None, :, None]
                               .repeat(3, 2))[0, :, 0].astype(int) - np.arange(256))) == 0


def test_rgb_png_is_the_documented_tone_mapping_of_the_linear_image(tmp_path):
    out = tmp_path / "ds"
    write_dataset(ss.load_scene("board_demo"), ss.make_sensor("ideal", width=64, height=48, rgb=True), out)
    d = out / "frames" / "000000"
    png = cv2.imread(str(d / "rgb.png"), cv2.IMREAD_UNCHANGED)[..., ::-1]
    lin = np.load(d / "image_rgb.npy")
    assert png.dtype == np.uint8 and png.shape == (48, 64, 3)
    np.testing.assert_array_equal(png, srgb8(lin))
    assert png.std() > 1.0                              # an image, not a constant
    meta = json.loads((d / "frame.json").read_text())
    assert meta["rgb"]["registered_to_depth"] is True
    # no colour, no rgb.png
    write_dataset(ss.load_scene("board_demo"), ss.make_sensor("ideal", width=64, height=48), tmp_path / "b")
    assert not (tmp_path / "b" / "frames" / "000000" / "rgb.png").exists()


# -- provenance -----------------------------------------------------------------------------------------
def test_provenance_defaults_to_measured_and_must_match_the_depth():
    K = Intrinsics.from_fov(4, 3, 60.0)
    d = np.full((3, 4), 1.0, np.float32)
    d[0, 0] = np.nan
    f = Frame(d, np.zeros((3, 4), np.uint16), K, np.eye(4), Truth(d))
    assert f.provenance[0, 0] == Provenance.NONE and (f.provenance.ravel()[1:] == Provenance.MEASURED).all()
    with pytest.raises(ValueError, match="exactly where"):
        Frame(d, np.zeros((3, 4), np.uint16), K, np.eye(4), Truth(d), provenance=np.ones((3, 4), np.uint8))
    with pytest.raises(ValueError, match="codes outside"):
        Frame(d, np.zeros((3, 4), np.uint16), K, np.eye(4), Truth(d),
              provenance=np.where(np.isfinite(d), 9, 0).astype(np.uint8))


@pytest.fixture(scope="module")
def d415_stream(tmp_path_factory):
    """Three frames of a D415 stream (defaults: hole filling and temporal filter on) written as a dataset."""
    out = tmp_path_factory.mktemp("d415") / "ds"
    scene = ss.load_scene(PEDAL_SCENE)
    write_dataset(scene, ss.make_sensor("d415", width=160, height=120), out, frames=3, stream=True)
    return out


def test_d415_provenance_marks_hole_filled_and_temporally_held_depth(d415_stream):
    ds = ss.open_dataset(d415_stream)
    frames = list(ds)
    for f in frames:
        prov = f.provenance
        assert ((prov == Provenance.NONE) == ~f.valid).all()
        if "hole_filled" in f.images:         # the post-processing's own record is inside what is marked
            assert (prov[f.images["hole_filled"]] != Provenance.MEASURED).all()
        if "temporal_held" in f.images:
            np.testing.assert_array_equal(prov == Provenance.TEMPORAL_HELD, f.images["temporal_held"])
        png = cv2.imread(str(d415_stream / "frames" / f"{frames.index(f):06d}" / "provenance.png"),
                         cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(png, prov)
    share = {c: np.mean([np.mean(f.provenance == c) for f in frames]) for c in Provenance}
    assert share[Provenance.HOLE_FILLED] > 0.01, share          # the defaults fill holes
    assert share[Provenance.MEASURED] > 0.2, share
    assert frames[0].summary()["provenance_pct"]["measured"] == pytest.approx(
        100 * np.mean(frames[0].provenance == Provenance.MEASURED))


def test_monocular_depth_is_marked_estimated():
    f = ss.make_sensor("monocular", width=64, height=48).capture(ss.load_scene("board_demo"))
    assert set(np.unique(f.provenance[f.valid]).tolist()) == {int(Provenance.ESTIMATED)}


def test_registered_labels_follow_the_depth_that_wins_each_pixel():
    """Two labelled depths (label 1 at 1 m, label 2 at 2 m) registered into a shifted camera: wherever a value
    lands, its label is the one of the source depth written there."""
    K = Intrinsics.from_fov(40, 30, 60.0)
    d = np.where(np.arange(40)[None, :] < 20, 1.0, 2.0).repeat(30, 0).astype(np.float32)
    d[:, 18:20] = np.nan
    labels = np.where(np.isfinite(d), np.where(d < 1.5, 1, 2), 0).astype(np.uint8)
    T = np.eye(4)
    T[0, 3] = -0.05                          # the destination camera 5 cm to the right
    out_d = register_depth(d, K, T, K)
    out_l = register_labels(d, labels, K, T, K)
    assert ((out_l == 0) == ~np.isfinite(out_d)).all()
    ok = np.isfinite(out_d)
    np.testing.assert_array_equal(out_l[ok], np.where(out_d[ok] < 1.5, 1, 2))
    assert (out_l == 1).any() and (out_l == 2).any()


# -- trajectory sampling --------------------------------------------------------------------------------
def test_trajectory_indices():
    assert trajectory_indices(10, 3) == [0, 1, 2]
    assert trajectory_indices(10, 3, stride=4) == [0, 4, 8]
    assert trajectory_indices(10, 3, spread=True) == [0, 4, 9]      # round(linspace(0, 9, 3)) = 0, 4.5 -> 4, 9
    assert trajectory_indices(10, 10, spread=True) == list(range(10))
    assert trajectory_indices(10, 1, spread=True) == [0]
    with pytest.raises(DatasetError, match="need 9"):
        trajectory_indices(8, 3, stride=4)
    with pytest.raises(DatasetError, match="cannot spread 11"):
        trajectory_indices(10, 11, spread=True)
    with pytest.raises(DatasetError, match="not both"):
        trajectory_indices(10, 2, stride=2, spread=True)


def test_render_spread_covers_the_trajectory_and_resume_keeps_the_choice(tmp_path, capsys):
    scene = ss.load_scene(PEDAL_SCENE)
    n = len(scene.trajectory)
    out = tmp_path / "ds"
    args = ["render", PEDAL_SCENE, "--sensor", "ideal", "--param", "width=32", "--param", "height=24",
            "--frames", "3", "--out", str(out), "--quiet"]
    assert main(args + ["--spread"]) == 0
    ds = ss.open_dataset(out)
    idx = ds.manifest["trajectory_indices"]
    assert idx[0] == 0 and idx[-1] == n - 1 and idx[0] < idx[1] < idx[2] and abs(idx[1] - (n - 1) / 2) <= 0.5
    for i, f in zip(idx, ds):
        np.testing.assert_array_equal(f.T_world_cam, scene.trajectory[i])
    # the same dataset with other poses is another dataset
    assert main(args + ["--stride", "2"]) == 2
    assert "different dataset" in capsys.readouterr().err
    assert main(args + ["--spread"]) == 0                    # the same choice resumes (all complete)
    assert main(["render", "board_demo", "--sensor", "ideal", "--stride", "2", "--out", str(tmp_path / "b")]) == 2
    assert "no trajectory" in capsys.readouterr().err
