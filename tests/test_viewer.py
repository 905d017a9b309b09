"""``simsensors view`` / ``simsensors.viewer.view_dataset``: a dataset logged to Rerun, read back with Rerun's own
``.rrd`` reader (``rerun.chunk.RrdReader``); refusals (an existing ``--save`` file, no Rerun installed)."""
from __future__ import annotations

import sys

import numpy as np
import pytest

import simsensors as ss
from simsensors._optional import LazyModule
from simsensors.cli import main
from simsensors.colour import srgb8
from simsensors.dataset import write_dataset
from simsensors.geometry import rotation_xyz_deg
from simsensors.viewer import VIEW_EXTRA_MESSAGE, ViewError, ViewExtraMissing, log_dataset, rerun_log, view_dataset

W, H = 32, 24


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Two frames of board_demo by the ideal sensor at 32 x 24, with a colour image."""
    out = tmp_path_factory.mktemp("viewer") / "ds"
    sensor = ss.make_sensor("ideal", width=W, height=H, rgb=True, rgb_spp=2)
    write_dataset(ss.load_scene("board_demo"), sensor, out, frames=2, seed=3)
    return out


def _rerun():
    return pytest.importorskip("rerun", reason="Rerun is the optional 'view' extra (pip install 'simsensors[view]')")


def _chunks(path):
    from rerun.chunk import RrdReader
    return RrdReader(str(path)).stream().to_chunks()


def _rows(chunks, entity, component):
    """{frame index (None when static): value} of one component of an entity, over every chunk."""
    out = {}
    for c in chunks:
        if c.entity_path != entity:
            continue
        rb = c.to_record_batch()
        if component not in rb.schema.names:
            continue
        frames = rb.column("frame").to_pylist() if "frame" in rb.schema.names else [None] * rb.num_rows
        for f, v in zip(frames, rb.column(component).to_pylist()):
            out[f] = v
    return out


_DTYPES = {6: np.uint8, 8: np.uint16, 34: np.float32}    # Rerun's ChannelDatatype codes used here


def _image(chunks, entity, archetype, frame):
    buf = _rows(chunks, entity, f"{archetype}:buffer")[frame][0]
    fmt = _rows(chunks, entity, f"{archetype}:format")[frame][0]
    a = np.frombuffer(bytes(buf), dtype=_DTYPES[fmt["channel_datatype"]])
    return a.reshape(fmt["height"], fmt["width"], -1).squeeze(-1) if a.size == fmt["height"] * fmt["width"] \
        else a.reshape(fmt["height"], fmt["width"], -1)


def test_saved_recording_holds_every_entity_and_the_frames_depth(dataset, tmp_path):
    _rerun()
    rrd = tmp_path / "ds.rrd"
    assert view_dataset(dataset, save=rrd) == rrd
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds.rrd"]     # no temporary file left
    chunks = _chunks(rrd)
    entities = {c.entity_path for c in chunks}
    base = "/world/camera/image"
    for e in ("/world/camera", base, f"{base}/depth", f"{base}/rgb", f"{base}/instance", f"{base}/error_m",
              f"{base}/invalid_reason", f"{base}/provenance", "/world/points"):
        assert e in entities, f"{e} not logged; logged: {sorted(entities)}"
    ds = ss.open_dataset(dataset)
    for i in range(2):
        f = ds[i]
        depth = _image(chunks, f"{base}/depth", "DepthImage", i)
        np.testing.assert_array_equal(depth, np.where(f.valid, f.depth_m, 0.0).astype(np.float32))
        assert _rows(chunks, f"{base}/depth", "DepthImage:meter")[i] == [1.0]
        np.testing.assert_array_equal(_image(chunks, f"{base}/instance", "SegmentationImage", i),
                                      f.truth.instance_id)
        np.testing.assert_array_equal(_image(chunks, f"{base}/invalid_reason", "SegmentationImage", i),
                                      f.invalid_reason)
        np.testing.assert_array_equal(_image(chunks, f"{base}/error_m", "Image", i), f.depth_m - f.truth.depth_m)
        rgb8 = srgb8(f.images["rgb"])
        np.testing.assert_array_equal(_image(chunks, f"{base}/rgb", "Image", i), rgb8)
        colours = np.asarray(_rows(chunks, "/world/points", "Points3D:colors")[i], dtype=np.uint32)
        np.testing.assert_array_equal(colours >> 8, (rgb8[f.valid].astype(np.uint32) << [16, 8, 0]).sum(axis=1))
        pts = np.asarray(_rows(chunks, "/world/points", "Points3D:positions")[i])
        np.testing.assert_allclose(pts, f.points_m("world"), atol=1e-6)    # float32 in the recording
        K = np.asarray(_rows(chunks, base, "Pinhole:image_from_camera")[i][0]).reshape(3, 3, order="F")
        np.testing.assert_allclose(K, f.intrinsics.K, rtol=1e-6)
        assert _rows(chunks, base, "Pinhole:resolution")[i] == [[W, H]]


def test_pose_is_logged_camera_to_world(dataset, tmp_path):
    """A rotated, shifted pose: the Transform3D maps camera to world coordinates (T_world_cam)."""
    rr = _rerun()
    f = ss.open_dataset(dataset)[0]
    T = np.eye(4)
    T[:3, :3] = rotation_xyz_deg([10.0, -25.0, 40.0])
    T[:3, 3] = [0.1, -0.2, 0.3]
    f.T_world_cam = T
    rec = rr.RecordingStream("simsensors-test")
    rec.save(str(tmp_path / "pose.rrd"))
    rerun_log.log_frame(rec, f, 7, max_points=10)
    rec.flush()
    rec.disconnect()
    chunks = _chunks(tmp_path / "pose.rrd")
    R = np.asarray(_rows(chunks, "/world/camera", "Transform3D:mat3x3")[7][0]).reshape(3, 3, order="F")
    np.testing.assert_allclose(R, T[:3, :3], atol=1e-6)
    np.testing.assert_allclose(_rows(chunks, "/world/camera", "Transform3D:translation")[7][0], T[:3, 3],
                               atol=1e-7)
    assert len(_rows(chunks, "/world/points", "Points3D:positions")[7]) == 10      # max_points


def test_truth_meshes_of_ds_models_are_logged_once_posed(dataset, tmp_path):
    """``ds.models`` (instance_id, file relative to the dataset, T_world_model): static Mesh3D + Transform3D."""
    rr = _rerun()
    import trimesh
    ds = ss.open_dataset(dataset)
    root = tmp_path / "root"
    (root / "models").mkdir(parents=True)
    box = trimesh.creation.box(extents=[0.1, 0.2, 0.3])
    box.export(root / "models" / "box.ply")
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.05, 1.0]

    class WithModels:               # a dataset that lists its truth meshes, as datasets will
        path, manifest = root, ds.manifest
        models = [{"instance_id": 1, "file": "models/box.ply", "T_world_model": T.tolist()}]

        def __len__(self):
            return len(ds)

        def __getitem__(self, i):
            return ds[i]

    rec = rr.RecordingStream("simsensors-test")
    rec.save(str(tmp_path / "m.rrd"))
    assert log_dataset(rec, WithModels(), frames=1) == 1
    rec.flush()
    rec.disconnect()
    chunks = _chunks(tmp_path / "m.rrd")
    v = _rows(chunks, "/world/truth/instance_1", "Mesh3D:vertex_positions")
    assert list(v) == [None]                                    # static, once
    np.testing.assert_allclose(np.asarray(v[None]), box.vertices, atol=1e-7)
    np.testing.assert_allclose(_rows(chunks, "/world/truth/instance_1", "Transform3D:translation")[None][0],
                               [0.0, 0.05, 1.0], atol=1e-7)
    assert set(_rows(chunks, "/world/camera/image/depth", "DepthImage:buffer")) == {0}     # frames=1


def test_the_datasets_own_truth_meshes_are_logged(dataset, tmp_path):
    _rerun()
    ds = ss.open_dataset(dataset)
    assert [m["instance_id"] for m in ds.models] == [1, 2]       # board_demo: the board and the sphere
    chunks = _chunks(view_dataset(dataset, save=tmp_path / "x.rrd", frames=1))
    for m in ds.models:
        e = f"/world/truth/instance_{m['instance_id']}"
        v, f = ds.model_mesh(m["instance_id"])
        np.testing.assert_allclose(np.asarray(_rows(chunks, e, "Mesh3D:vertex_positions")[None]), v, atol=1e-6)
        np.testing.assert_array_equal(np.asarray(_rows(chunks, e, "Mesh3D:triangle_indices")[None]), f)
        np.testing.assert_allclose(_rows(chunks, e, "Transform3D:translation")[None][0],
                                   np.asarray(m["T_world_model"])[:3, 3], atol=1e-6)


def test_datasets_without_models_log_no_mesh(dataset, tmp_path):
    rr = _rerun()
    ds = ss.open_dataset(dataset)

    class Old:                      # a dataset written before models were: ``models`` is []
        path, manifest, models = ds.path, ds.manifest, []

        def __len__(self):
            return 1

        def __getitem__(self, i):
            return ds[i]

    rec = rr.RecordingStream("simsensors-test")
    rec.save(str(tmp_path / "x.rrd"))
    log_dataset(rec, Old())
    rec.flush()
    rec.disconnect()
    assert not [c for c in _chunks(tmp_path / "x.rrd") if c.entity_path.startswith("/world/truth/")]


def test_cli_saves_a_recording(dataset, tmp_path, capsys):
    _rerun()
    rrd = tmp_path / "cli.rrd"
    assert main(["view", str(dataset), "--save", str(rrd), "--frames", "1"]) == 0
    assert rrd.is_file() and f"wrote {rrd}" in capsys.readouterr().out
    assert set(_rows(_chunks(rrd), "/world/camera/image/depth", "DepthImage:buffer")) == {0}


def test_cli_refuses_an_existing_save_file_and_changes_nothing(dataset, tmp_path, capsys):
    _rerun()
    mine = tmp_path / "mine.rrd"
    mine.write_bytes(b"somebody's file")
    assert main(["view", str(dataset), "--save", str(mine)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "exists" in err and str(mine) in err
    assert mine.read_bytes() == b"somebody's file"
    assert [p.name for p in tmp_path.iterdir()] == ["mine.rrd"]
    with pytest.raises(ViewError, match="exists"):
        view_dataset(dataset, save=mine)


def test_a_file_that_appears_while_saving_is_not_replaced(dataset, tmp_path, monkeypatch):
    _rerun()
    dest = tmp_path / "late.rrd"
    real = rerun_log.log_dataset

    def log_then_someone_writes(rec, ds, **kw):
        n = real(rec, ds, **kw)
        dest.write_bytes(b"written meanwhile")
        return n

    monkeypatch.setattr(rerun_log, "log_dataset", log_then_someone_writes)
    with pytest.raises(ViewError, match="appeared"):
        view_dataset(dataset, save=dest)
    assert dest.read_bytes() == b"written meanwhile"
    assert [p.name for p in tmp_path.iterdir()] == ["late.rrd"]         # the temporary file is gone


@pytest.mark.parametrize("args, text", [(["--save", "x.txt"], ".rrd"), (["--save", "nodir/x.rrd"], "does not exist"),
                                        (["--frames", "0", "--save", "y.rrd"], "--frames")])
def test_cli_refuses_bad_requests_in_one_line(dataset, tmp_path, monkeypatch, capsys, args, text):
    _rerun()
    monkeypatch.chdir(tmp_path)
    assert main(["view", str(dataset), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and text in err
    assert list(tmp_path.iterdir()) == []


def test_cli_refuses_a_directory_that_is_no_dataset(tmp_path, capsys):
    _rerun()
    assert main(["view", str(tmp_path), "--save", str(tmp_path / "a.rrd")]) == 2
    assert "not a simsensors dataset" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_missing_extra_names_the_extra(dataset, tmp_path, monkeypatch, capsys):
    """Without Rerun (simulated: the import fails), the viewer says which extra to install; nothing written."""
    monkeypatch.setitem(sys.modules, "rerun", None)           # `import rerun` raises ImportError
    monkeypatch.setattr(rerun_log, "rr", LazyModule("rerun", "pip install 'simsensors[view]'"))
    with pytest.raises(ViewExtraMissing) as e:
        view_dataset(dataset, save=tmp_path / "a.rrd")
    assert str(e.value) == VIEW_EXTRA_MESSAGE == "the viewer needs the 'view' extra: pip install 'simsensors[view]'"
    assert isinstance(e.value, ImportError)
    assert main(["view", str(dataset), "--save", str(tmp_path / "a.rrd")]) == 2
    assert capsys.readouterr().err.strip() == f"simsensors: error: {VIEW_EXTRA_MESSAGE}"
    assert list(tmp_path.iterdir()) == []


def test_without_a_display_the_viewer_says_to_save(dataset, tmp_path, monkeypatch, capsys):
    """No viewer window can open (Linux, no DISPLAY / WAYLAND_DISPLAY): one line pointing to --save, exit 2,
    and no viewer process is started."""
    _rerun()
    monkeypatch.setattr(sys, "platform", "linux")
    for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(v, raising=False)
    with pytest.raises(ViewError, match="--save"):
        view_dataset(dataset)
    assert main(["view", str(dataset)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no display" in err


def test_importing_the_viewer_does_not_import_rerun():
    import subprocess
    code = "import sys, simsensors.viewer, simsensors.cli; print('rerun' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"
