"""``simsensors export`` / ``simsensors.export``: a dataset as BOP, TUM RGB-D and ROS 2 bag, each read back by a
reader that is not ours (Open3D's TUM reader, rosbags' AnyReader, Open3D's ray caster for the BOP poses) and
compared with the dataset's own frames and truth; the output rule (new or empty, nothing left on failure)."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import simsensors as ss
from simsensors._optional import LazyModule
from simsensors.cli import main
from simsensors.dataset import trajectory_indices, write_dataset
from simsensors.export import (ROS_EXTRA_MESSAGE, ExportError, ExportExtraMissing, export_bop, export_dataset,
                               export_rosbag2, export_tum)
from simsensors.export import _raster, rosbag2 as rosbag2_mod, tum as tum_mod

W, H = 160, 120


def _render(tmp_path_factory, name, scene, frames=1, rgb=False, spread=False):
    out = tmp_path_factory.mktemp(name) / "ds"
    sc = ss.load_scene(scene)
    params = {"rgb": True, "rgb_spp": 2} if rgb else {}
    sensor = ss.make_sensor("ideal", width=W, height=H, **params)
    poses = trajectory_indices(len(sc.trajectory), frames, spread=True) if spread else None
    write_dataset(sc, sensor, out, frames=frames, seed=1, poses=poses)
    return out


@pytest.fixture(scope="module")
def pedal(tmp_path_factory):
    """Three frames spread over the pedal scene's trajectory (pedal, table, wall), with colour."""
    return _render(tmp_path_factory, "pedal", "thesis_pedal_multiview", frames=3, rgb=True, spread=True)


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    """board_demo (a board and a small sphere in front of it, a tessellated analytic sphere), with colour."""
    return _render(tmp_path_factory, "board", "board_demo", rgb=True)


@pytest.fixture(scope="module")
def holder(tmp_path_factory):
    """A sphere holder (one object of six instance ids: the holder and its five spheres), no colour."""
    return _render(tmp_path_factory, "holder", "thesis_spheres_wood_500mm")


def _imread(path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None, path
    return img


def _matrix_xyzw(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w), written out (Hamilton convention)."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _lines(path) -> list[list[str]]:
    text = Path(path).read_text(encoding="utf-8").splitlines()
    return [ln.split() for ln in text if ln and not ln.startswith("#")]


# --------------------------------------------------------------------------- TUM RGB-D


def test_tum_read_back_by_open3d(pedal, tmp_path):
    o3d = pytest.importorskip("open3d")
    out = tmp_path / "tum"
    res = export_tum(pedal, out, fps=30.0)
    ds = ss.open_dataset(pedal)
    assert res["rgb"] and res["frames"] == len(ds) == 3
    for name, head in (("rgb.txt", "# color images"), ("depth.txt", "# depth maps"),
                       ("groundtruth.txt", "# ground truth trajectory")):
        first = (out / name).read_text().splitlines()[:3]
        assert first[0] == head and all(ln.startswith("# ") for ln in first), first
    assert (out / "groundtruth.txt").read_text().splitlines()[2] == "# timestamp tx ty tz qx qy qz qw"
    rgb_list, depth_list, gt = _lines(out / "rgb.txt"), _lines(out / "depth.txt"), _lines(out / "groundtruth.txt")
    assert len(rgb_list) == len(depth_list) == len(gt) == 3
    K = o3d.io.read_pinhole_camera_intrinsic(str(out / "intrinsics.json"))
    assert np.allclose(K.intrinsic_matrix, ds.intrinsics.K)
    for i, frame in enumerate(ds):
        t = float(depth_list[i][0])
        assert t == pytest.approx(i / 30.0, abs=1e-6) and rgb_list[i][0] == depth_list[i][0] == gt[i][0]
        assert depth_list[i][1] == f"depth/{depth_list[i][0]}.png" and rgb_list[i][1] == f"rgb/{rgb_list[i][0]}.png"
        color = o3d.io.read_image(str(out / rgb_list[i][1]))
        depth = o3d.io.read_image(str(out / depth_list[i][1]))
        rgbd = o3d.geometry.RGBDImage.create_from_tum_format(color, depth, convert_rgb_to_intensity=False)
        z = np.asarray(rgbd.depth)                    # metres (value / 5000), 0 beyond Open3D's 4 m truncation
        d = frame.depth_m
        near = np.isfinite(d) & (d < 3.9)
        assert near.mean() > 0.9
        assert np.max(np.abs(z[near] - d[near])) <= 1e-4 + 1e-6       # the PNG's 0.2 mm steps: at most 0.1 mm
        assert np.all(z[~np.isfinite(d)] == 0)
        # the depth PNG is the dataset's depth.png, the colour PNG its rgb.png (8-bit sRGB)
        fdir = pedal / "frames" / f"{i:06d}"
        assert np.array_equal(_imread(out / depth_list[i][1]), _imread(fdir / "depth.png"))
        assert np.array_equal(np.asarray(rgbd.color), _imread(fdir / "rgb.png")[..., ::-1])
        # groundtruth: camera-to-world, metres, qx qy qz qw
        vals = np.array(gt[i][1:], float)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = _matrix_xyzw(vals[3:] / np.linalg.norm(vals[3:])), vals[:3]
        assert np.allclose(T, frame.T_world_cam, atol=1e-8)
        # Open3D's own back-projection of the TUM pair, moved by the groundtruth pose, lands on the dataset's
        # world points (the camera axes and the pose direction)
        pc = o3d.geometry.PointCloud.create_from_rgbd_image(rgbd, K, extrinsic=np.linalg.inv(T))
        ours = frame.points_m("world", mask=z > 0)
        assert len(pc.points) == len(ours)
        assert np.max(np.abs(np.asarray(pc.points) - ours)) < 2e-4
    assert len(_lines(out / "associations.txt")) == 3


def test_tum_without_colour_writes_depth_only(holder, tmp_path):
    res = export_tum(holder, tmp_path / "tum", fps=10.0, t0=1.5)
    assert res["rgb"] is False
    names = sorted(p.name for p in (tmp_path / "tum").iterdir())
    assert names == ["depth", "depth.txt", "groundtruth.txt", "intrinsics.json"]
    assert _lines(tmp_path / "tum" / "depth.txt") == [["1.500000", "depth/1.500000.png"]]


# --------------------------------------------------------------------------- ROS 2 bag


def _read_bag(path):
    """{topic: [(bag time ns, message)]} through rosbags' own reader."""
    from rosbags.highlevel import AnyReader

    got = {}
    with AnyReader([Path(path)]) as reader:
        for conn, t, raw in reader.messages():
            got.setdefault(conn.topic, []).append((t, conn.msgtype, reader.deserialize(raw, conn.msgtype)))
    return got


def test_rosbag2_read_back_by_rosbags(pedal, tmp_path):
    pytest.importorskip("rosbags", reason="rosbags is the optional 'ros' extra (pip install 'simsensors[ros]')")
    out = tmp_path / "bag"
    export_rosbag2(pedal, out, fps=20.0)
    assert (out / "metadata.yaml").is_file() and (out / "bag.db3").is_file()
    ds = ss.open_dataset(pedal)
    got = _read_bag(out)
    assert set(got) == {"/camera/depth/image_raw", "/camera/depth/camera_info", "/camera/color/image_raw",
                        "/camera/color/camera_info", "/tf"}
    assert all(len(v) == 3 for v in got.values())
    for i, frame in enumerate(ds):
        t_ns = round(i * 1e9 / 20.0)
        t, typ, img = got["/camera/depth/image_raw"][i]
        assert t == t_ns and typ == "sensor_msgs/msg/Image"
        assert (img.header.stamp.sec * 10**9 + img.header.stamp.nanosec) == t_ns
        assert img.header.frame_id == "camera_depth_optical_frame"
        assert (img.encoding, img.height, img.width, img.step, img.is_bigendian) == ("16UC1", H, W, 2 * W, 0)
        mm = np.frombuffer(img.data.tobytes(), "<u2").reshape(H, W)
        d = frame.depth_m
        ok = np.isfinite(d)
        assert np.all(mm[~ok] == 0)
        assert np.max(np.abs(mm[ok] - 1000.0 * d[ok])) <= 0.5 + 1e-6          # whole millimetres
        _, _, info = got["/camera/depth/camera_info"][i]
        assert np.allclose(np.reshape(info.k, (3, 3)), frame.intrinsics.K)
        assert np.allclose(np.reshape(info.p, (3, 4)), np.hstack([frame.intrinsics.K, np.zeros((3, 1))]))
        assert info.distortion_model == "plumb_bob" and np.allclose(info.d, 0) and len(info.d) == 5
        assert (info.width, info.height) == (W, H)
        _, _, col = got["/camera/color/image_raw"][i]
        assert col.encoding == "rgb8"
        rgb = np.frombuffer(col.data.tobytes(), np.uint8).reshape(H, W, 3)
        assert np.array_equal(rgb, _imread(pedal / "frames" / f"{i:06d}" / "rgb.png")[..., ::-1])
        _, _, tf = got["/tf"][i]
        (ts,) = tf.transforms
        assert (ts.header.frame_id, ts.child_frame_id) == ("world", "camera_depth_optical_frame")
        tr, q = ts.transform.translation, ts.transform.rotation
        assert np.allclose([tr.x, tr.y, tr.z], frame.T_world_cam[:3, 3], atol=1e-12)
        assert np.allclose(_matrix_xyzw([q.x, q.y, q.z, q.w]), frame.T_world_cam[:3, :3], atol=1e-9)


def test_rosbag2_32fc1_in_mcap(holder, tmp_path):
    pytest.importorskip("rosbags", reason="rosbags is the optional 'ros' extra (pip install 'simsensors[ros]')")
    out = tmp_path / "bag32"
    res = export_rosbag2(holder, out, depth_encoding="32FC1", storage="mcap", t0=100.25)
    assert res["rgb"] is False and (out / "bag32.mcap").is_file()
    got = _read_bag(out)
    assert set(got) == {"/camera/depth/image_raw", "/camera/depth/camera_info", "/tf"}
    t, _, img = got["/camera/depth/image_raw"][0]
    assert t == 100_250_000_000 and (img.header.stamp.sec, img.header.stamp.nanosec) == (100, 250_000_000)
    assert img.encoding == "32FC1" and img.step == 4 * W
    z = np.frombuffer(img.data.tobytes(), "<f4").reshape(H, W)
    assert np.array_equal(z, ss.open_dataset(holder)[0].depth_m, equal_nan=True)       # the float depth, NaN kept


def test_rosbag2_without_rosbags_names_the_extra(holder, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(rosbag2_mod, "_rosbag2", LazyModule("simsensors_no_such_module", "nothing"))
    with pytest.raises(ExportExtraMissing, match="'ros' extra"):
        export_rosbag2(holder, tmp_path / "b")
    assert not (tmp_path / "b").exists()
    assert main(["export", str(holder), "--format", "rosbag2", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"simsensors: error: {ROS_EXTRA_MESSAGE}"]


# --------------------------------------------------------------------------- BOP


def _raycast(o3d, V, F, K, width, height):
    """z-depth (NaN: no hit) of a mesh through every pixel centre, by Open3D's ray caster (not our rasteriser)."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(V, np.float32)), o3d.core.Tensor(np.asarray(F, np.uint32)))
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)], -1)   # z = 1: t = z-depth
    rays = np.concatenate([np.zeros_like(d), d], -1).astype(np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    t[~np.isfinite(t)] = np.nan
    return t


def _iou(a, b) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


def _check_bop(o3d, src: Path, out: Path, stats: dict) -> None:
    """Every convention of the BOP export checked against the dataset's own truth."""
    ds = ss.open_dataset(src)
    sdir = out / "test" / "000000"
    cams = json.loads((sdir / "scene_camera.json").read_text())
    gts = json.loads((sdir / "scene_gt.json").read_text())
    infos = json.loads((sdir / "scene_gt_info.json").read_text())
    models_info = json.loads((out / "models" / "models_info.json").read_text())
    camera = json.loads((out / "camera.json").read_text())
    assert (camera["width"], camera["height"], camera["depth_scale"]) == (W, H, 0.2)
    recs = {r["instance_id"]: r for r in ds.models}
    assert sorted(models_info) == sorted(str(k) for k in recs)
    meshes = {}
    for oid, rec in recs.items():
        m = o3d.io.read_triangle_mesh(str(out / "models" / f"obj_{oid:06d}.ply"))
        V, F = np.asarray(m.vertices), np.asarray(m.triangles)
        V0, F0 = ds.model_mesh(oid)
        assert np.allclose(V, 1000.0 * V0, atol=1e-3) and np.array_equal(F, F0)       # millimetres, same mesh
        lo, hi = 1000.0 * np.asarray(rec["bounds_model_m"][0]), 1000.0 * np.asarray(rec["bounds_model_m"][1])
        mi = models_info[str(oid)]
        assert np.allclose([mi["min_x"], mi["min_y"], mi["min_z"]], lo, atol=1e-3)
        assert np.allclose([mi["size_x"], mi["size_y"], mi["size_z"]], hi - lo, atol=1e-3)
        assert max(hi - lo) - 1e-3 <= mi["diameter"] <= np.linalg.norm(hi - lo) + 1e-3
        meshes[oid] = (V, F)
    assert sorted(cams, key=int) == sorted(gts, key=int) == [str(i) for i in range(len(ds))]
    for i, frame in enumerate(ds):
        cam = cams[str(i)]
        K = np.reshape(cam["cam_K"], (3, 3))
        assert np.allclose(K, frame.intrinsics.K) and cam["depth_scale"] == 0.2
        T_cw = np.linalg.inv(frame.T_world_cam)
        assert np.allclose(np.reshape(cam["cam_R_w2c"], (3, 3)), T_cw[:3, :3], atol=1e-12)
        assert np.allclose(cam["cam_t_w2c"], 1000.0 * T_cw[:3, 3], atol=1e-9)
        depth_mm = _imread(sdir / "depth" / f"{i:06d}.png").astype(np.float64) * cam["depth_scale"]
        assert np.array_equal(_imread(sdir / "depth" / f"{i:06d}.png"), _imread(src / "frames" / f"{i:06d}" /
                                                                                  "depth.png"))
        for gt_id, (gt, info) in enumerate(zip(gts[str(i)], infos[str(i)])):
            oid = gt["obj_id"]
            rec = recs[oid]
            R, t = np.reshape(gt["cam_R_m2c"], (3, 3)), np.asarray(gt["cam_t_m2c"])
            # the model-to-camera pose as the dataset defines it
            T_cm = T_cw @ np.asarray(rec["T_world_model"])
            assert np.allclose(R, T_cm[:3, :3], atol=1e-12) and np.allclose(t, 1000.0 * T_cm[:3, 3], atol=1e-9)
            V, F = meshes[oid]
            z = _raycast(o3d, V @ R.T + t, F, K, W, H)            # the exported model drawn from the exported pose
            sil = np.isfinite(z)
            mask = _imread(sdir / "mask" / f"{i:06d}_{gt_id:06d}.png") > 0
            visib = _imread(sdir / "mask_visib" / f"{i:06d}_{gt_id:06d}.png") > 0
            # the visible mask is the dataset's truth instance mask of the object and all its parts
            assert np.array_equal(visib, np.isin(frame.truth.instance_id, rec["instance_ids"]))
            assert info["px_count_visib"] == int(visib.sum())
            assert not (visib & ~mask).any()
            if not sil.any() and not visib.any():
                continue
            out_of_sil = int((visib & ~sil).sum())
            if rec["approximate"]:        # a tessellated sphere: the analytic truth's rim reaches past the mesh
                assert out_of_sil <= max(2, 0.05 * visib.sum()), (oid, out_of_sil)
            else:
                assert out_of_sil == 0, (oid, out_of_sil)
            iou_sil = _iou(mask, sil)
            assert iou_sil > (0.95 if rec["approximate"] else 0.99), (oid, iou_sil)
            if info["visib_fract"] > 0.99:                # unoccluded: the amodal mask is the visible one
                iou_vis = _iou(mask, visib)
                assert iou_vis > 0.95, (oid, iou_vis)
                stats.setdefault("iou_unoccluded", []).append(iou_vis)
            stats.setdefault("iou_silhouette", []).append(iou_sil)
            both = visib & sil & (depth_mm > 0)
            if both.any():
                dz = np.abs(z[both] - depth_mm[both])
                tol = 0.5 if rec["approximate"] else 0.1 + 1e-3          # PNG steps of 0.2 mm: at most 0.1 mm
                assert dz.max() <= tol, (oid, dz.max())
                stats.setdefault("dz_max_mm", []).append(float(dz.max()))
                stats.setdefault("dz_median_mm", []).append(float(np.median(dz)))


@pytest.mark.parametrize("which", ["pedal", "board", "holder"])
def test_bop_poses_masks_depth_and_models_agree_with_the_truth(which, request, tmp_path):
    o3d = pytest.importorskip("open3d")
    src = request.getfixturevalue(which)
    out = tmp_path / "bop"
    res = export_bop(src, out)
    assert res["rgb"] == (which != "holder")
    assert (out / "test" / "000000" / "rgb").is_dir() == res["rgb"]
    stats = {}
    _check_bop(o3d, Path(src), out, stats)
    assert stats["iou_silhouette"] and stats["dz_max_mm"]
    print(f"\n{which}: IoU(mask, ray-cast silhouette) min {min(stats['iou_silhouette']):.4f}; "
          f"IoU(mask, mask_visib) of unoccluded objects min {min(stats.get('iou_unoccluded', [1.0])):.4f}; "
          f"|model depth - depth PNG| max {max(stats['dz_max_mm']):.3f} mm, "
          f"median {np.median(stats['dz_median_mm']):.3f} mm")


def test_bop_gt_info_follows_bop_toolkit(holder, tmp_path):
    export_bop(holder, tmp_path / "bop", split="train_pbr", scene_id=7)
    sdir = tmp_path / "bop" / "train_pbr" / "000007"
    info = json.loads((sdir / "scene_gt_info.json").read_text())["0"]
    gts = json.loads((sdir / "scene_gt.json").read_text())["0"]
    assert [g["obj_id"] for g in gts] == [1, 2, 3]
    holder_info = info[0]
    visib = _imread(sdir / "mask_visib" / "000000_000000.png") > 0
    ys, xs = np.nonzero(visib)
    assert holder_info["bbox_visib"] == [xs.min(), ys.min(), xs.max() - xs.min(), ys.max() - ys.min()]
    assert holder_info["visib_fract"] == pytest.approx(holder_info["px_count_visib"] / holder_info["px_count_all"])
    hidden = info[2]                                  # the wall behind the table: nothing of it is visible
    assert hidden["px_count_visib"] == 0 and hidden["bbox_obj"] == hidden["bbox_visib"] == [-1, -1, -1, -1]


# --------------------------------------------------------------------------- the rasteriser


def test_silhouette_matches_open3d_ray_casting_also_across_the_camera_plane():
    o3d = pytest.importorskip("open3d")
    K = ss.make_sensor("ideal", width=64, height=48).intrinsics
    rng = np.random.default_rng(0)
    # random triangles in front of the camera, and a large one that reaches behind it (clipped at the near plane)
    V = np.concatenate([rng.uniform([-0.5, -0.4, 0.5], [0.5, 0.4, 2.0], (60, 3)),
                        [[-3.0, -2.0, -1.0], [3.0, -2.0, -1.0], [0.0, 2.5, 3.0]]])
    F = np.concatenate([np.arange(60).reshape(20, 3), [[60, 61, 62]]])
    ref = np.isfinite(_raycast(o3d, V, F, K.K, K.width, K.height))
    for faces in (F[:20], F):
        got = _raster.silhouette(V, faces, K, K.width, K.height)
        want = np.isfinite(_raycast(o3d, V, faces, K.K, K.width, K.height))
        assert (got != want).sum() <= 2, (got != want).sum()         # ties exactly on an edge only
    assert ref.mean() > 0.5
    # a canvas three times the image with the image in its middle holds the image's silhouette there
    big = _raster.silhouette(V, F[:20], K, 3 * K.width, 3 * K.height, offset=(K.width, K.height))
    small = _raster.silhouette(V, F[:20], K, K.width, K.height)
    assert np.array_equal(big[K.height:2 * K.height, K.width:2 * K.width], small)
    assert big.sum() >= small.sum()


# --------------------------------------------------------------------------- output rule, options, command line


def test_output_must_be_new_or_empty_and_is_left_as_it_was(board, tmp_path):
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "keep.txt").write_text("mine")
    for fmt in ("bop", "tum"):
        with pytest.raises(ExportError, match="exists and is not empty"):
            export_dataset(board, fmt, taken)
    assert sorted(p.name for p in taken.iterdir()) == ["keep.txt"]
    a_file = tmp_path / "file"
    a_file.write_text("x")
    with pytest.raises(ExportError, match="is a file"):
        export_tum(board, a_file / "sub")
    empty = tmp_path / "empty"
    empty.mkdir()
    export_tum(board, empty)
    assert sorted(p.name for p in empty.iterdir()) == ["associations.txt", "depth", "depth.txt", "groundtruth.txt",
                                                      "intrinsics.json", "rgb", "rgb.txt"]   # no lock file left


def test_a_failed_export_removes_what_it_created(pedal, tmp_path, monkeypatch):
    calls = {"n": 0}
    real = tum_mod.png_bytes

    def failing(img, what):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError(28, "No space left on device")
        return real(img, what)

    monkeypatch.setattr(tum_mod, "png_bytes", failing)
    new = tmp_path / "a" / "b"
    with pytest.raises(ExportError, match="No space left"):
        export_tum(pedal, new)
    assert not (tmp_path / "a").exists()               # the directories this run made, removed again
    empty = tmp_path / "empty"
    empty.mkdir()
    calls["n"] = 0
    with pytest.raises(ExportError, match="No space left"):
        export_tum(pedal, empty)
    assert list(empty.iterdir()) == []                   # no staging folder, no lock file

    def interrupted(img, what):                          # Ctrl-C (or SIGTERM, turned into one by the CLI)
        raise KeyboardInterrupt

    monkeypatch.setattr(tum_mod, "png_bytes", interrupted)
    with pytest.raises(KeyboardInterrupt):
        export_tum(pedal, tmp_path / "c")
    assert not (tmp_path / "c").exists()


def test_bad_options_are_refused_before_anything_is_written(board, tmp_path):
    out = tmp_path / "o"
    cases = [(dict(fmt="bop", split="../x"), "split"), (dict(fmt="tum", fps=0), "fps"),
             (dict(fmt="tum", fps=float("nan")), "fps"), (dict(fmt="tum", t0=-1), "t0"),
             (dict(fmt="tum", fps=30, t0=2.0 ** 32), "t0"), (dict(fmt="tum", depth_encoding="16UC1"), "no option"),
             (dict(fmt="rosbag2", depth_encoding="mono8"), "depth_encoding"), (dict(fmt="obj"), "unknown export"),
             (dict(fmt="rosbag2", camera_frame="/cam"), "camera_frame")]
    for kw, match in cases:
        fmt = kw.pop("fmt")
        with pytest.raises(ExportError, match=match):
            export_dataset(board, fmt, out, **kw)
        assert not out.exists()
    with pytest.raises(ExportError, match="not a simsensors dataset"):
        export_dataset(tmp_path, "tum", out)


def test_command_line(board, tmp_path, capsys):
    out = tmp_path / "bop"
    assert main(["export", str(board), "--format", "bop", "--out", str(out), "--quiet"]) == 0
    assert (out / "test" / "000000" / "scene_gt.json").is_file()
    capsys.readouterr()
    assert main(["export", str(board), "--format", "tum", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists and is not empty" in err[0]
    assert main(["export", str(board), "--format", "tum", "--out", str(tmp_path / "t"), "--fps", "15"]) == 0
    assert "exported 1 frame(s) as tum" in capsys.readouterr().out
    assert _lines(tmp_path / "t" / "depth.txt")[0][0] == "0.000000"
    assert main(["export", str(board), "--format", "tum", "--out", str(tmp_path / "u"),
                 "--depth-encoding", "32FC1"]) == 2
    assert "--depth-encoding applies to --format rosbag2 only" in capsys.readouterr().err
    assert not (tmp_path / "u").exists()
