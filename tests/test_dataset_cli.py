import json
import subprocess
import sys

import numpy as np
import pytest

import simsensors as ss
from simsensors.cli import main
from simsensors.dataset import DatasetError, write_dataset


def test_dataset_round_trip_bit_identical(demo_scene, tmp_path):
    s = ss.make_sensor("ideal", width=160, height=120)
    out = tmp_path / "ds"
    res = write_dataset(demo_scene, s, out, frames=2, seed=5)
    assert res == {"written": 2, "skipped": 0, "out": str(out)}
    ds = ss.open_dataset(out)
    assert len(ds) == 2
    m = ds.manifest
    assert m["sensor"]["name"] == "ideal" and m["seed"] == 5 and m["frame_seeds"] == [5, 6]
    assert m["depth_png_units_per_m"] == 5000 and m["package_version"] == ss.__version__
    assert ds.scene.truth == demo_scene.truth
    ref = s.capture(demo_scene, seed=5)
    f0 = ds[0]
    np.testing.assert_array_equal(f0.depth_m, ref.depth_m)
    np.testing.assert_array_equal(f0.truth.depth_m, ref.truth.depth_m)
    np.testing.assert_array_equal(f0.truth.instance_id, ref.truth.instance_id)
    np.testing.assert_array_equal(f0.invalid_reason, ref.invalid_reason)
    assert f0.intrinsics == ref.intrinsics
    # the 16-bit PNG holds depth to within half a unit
    import cv2
    png = cv2.imread(str(out / "frames/000000/depth.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16
    ok = np.isfinite(ref.depth_m)
    assert np.max(np.abs(png[ok] / 5000.0 - ref.depth_m[ok])) <= 0.5 / 5000 + 1e-7
    assert (png[~ok] == 0).all()
    # Open3D reads the intrinsics JSON
    import open3d as o3d
    K = o3d.io.read_pinhole_camera_intrinsic(str(out / "frames/000000/intrinsics.json"))
    np.testing.assert_allclose(K.intrinsic_matrix, ref.intrinsics.K)


def test_rerun_skips_complete_frames_and_cleans_partial(demo_scene, tmp_path):
    s = ss.make_sensor("ideal", width=64, height=48)
    out = tmp_path / "ds"
    write_dataset(demo_scene, s, out, frames=1)
    # debris of a crashed run, which its lock info file (left behind by the killed process) names
    (out / "frames" / ".000001.tmp-999").mkdir()
    (out / ".simsensors.lock.json").write_text(json.dumps({"pid": 999, "writing": ["frames/.000001.tmp-999"]}))
    (out / "frames" / ".keep").mkdir()            # hidden, named by no run: not simsensors' to remove
    res = write_dataset(demo_scene, s, out, frames=3)
    assert (res["written"], res["skipped"]) == (2, 1)
    assert [p.name for p in (out / "frames").glob(".*")] == [".keep"]
    assert not (out / ".simsensors.lock.json").exists()
    with pytest.raises(DatasetError, match="different dataset"):
        write_dataset(demo_scene, ss.make_sensor("ideal", width=32, height=24), out, frames=1)


def test_crash_leaves_no_half_written_frame(demo_scene, tmp_path, monkeypatch):
    from simsensors.dataset import io
    s = ss.make_sensor("ideal", width=64, height=48)
    calls = {"n": 0}
    real = io.np.save

    def flaky(path, arr):
        calls["n"] += 1
        if calls["n"] == 6:             # the second frame's second array (each frame saves 4 here)
            raise OSError(28, "No space left on device")
        real(path, arr)
    monkeypatch.setattr(io.np, "save", flaky)
    with pytest.raises(DatasetError, match="cannot write frame 1 .*No space left"):
        write_dataset(demo_scene, s, tmp_path / "ds", frames=2)
    frames = list((tmp_path / "ds" / "frames").iterdir())
    assert [p.name for p in frames] == ["000000"]
    assert all((p / "frame.json").is_file() for p in frames)
    # the rerun completes the dataset
    monkeypatch.setattr(io.np, "save", real)
    assert write_dataset(demo_scene, s, tmp_path / "ds", frames=2)["written"] == 1


def test_failed_first_frame_leaves_nothing_and_the_fixed_command_runs(demo_scene, tmp_path, monkeypatch):
    """A new dataset whose first capture fails is removed again (it used to keep a manifest, and the corrected
    command was then refused as 'a different dataset')."""
    out = tmp_path / "new" / "ds"
    s = ss.make_sensor("ideal", width=64, height=48)
    monkeypatch.setattr(type(s), "capture", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("render failed")))
    with pytest.raises(RuntimeError, match="render failed"):
        write_dataset(demo_scene, s, out, frames=2)
    assert not out.exists() and not out.parent.exists()          # nor the parent it created
    existing = tmp_path / "empty"
    existing.mkdir()
    with pytest.raises(RuntimeError):
        write_dataset(demo_scene, s, existing, frames=1)
    assert existing.is_dir() and not any(existing.iterdir())      # the user's own directory stays
    monkeypatch.undo()
    # a manifest without any complete frame (a run killed before its first frame) is a failed start, not a dataset
    (existing / "manifest.json").write_text(json.dumps({"format": "simsensors-dataset/1", "seed": 99}))
    s2 = ss.make_sensor("ideal", width=32, height=24)
    assert write_dataset(demo_scene, s2, existing, frames=1)["written"] == 1
    assert ss.open_dataset(existing).manifest["sensor"]["params"]["width"] == 32
    # a manifest that is not JSON carries no marker: not simsensors' (it writes manifests atomically), refused
    torn = tmp_path / "torn"
    torn.mkdir()
    (torn / "manifest.json").write_text('{"format": "simsensors-da')
    with pytest.raises(DatasetError, match="not a simsensors dataset"):
        write_dataset(demo_scene, s2, torn, frames=1)
    assert [p.name for p in torn.iterdir()] == ["manifest.json"]


def test_dataset_files_are_strict_json_and_keep_every_truth_channel(demo_scene, tmp_path):
    s = ss.make_sensor("ideal", width=64, height=48)           # max_range_m = inf by default
    out = tmp_path / "ds"
    write_dataset(demo_scene, s, out, frames=2)

    def strict(text):
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    m = strict((out / "manifest.json").read_text())
    assert m["sensor"]["params"]["max_range_m"] == "inf"
    for f in (out / "frames").iterdir():
        strict((f / "frame.json").read_text())
    assert write_dataset(demo_scene, s, out, frames=2)["skipped"] == 2     # resumes: the manifest still matches
    ref = s.capture(demo_scene, seed=1)
    f1 = ss.open_dataset(out)[-1]
    assert f1.seed == 1
    for name in ("depth_m", "range_m", "normals_cam", "instance_id", "material_id"):
        np.testing.assert_array_equal(getattr(f1.truth, name), getattr(ref.truth, name), err_msg=name)
    with pytest.raises(IndexError):
        ss.open_dataset(out)[-3]


def test_resume_refuses_frames_of_another_version(demo_scene, tmp_path):
    s = ss.make_sensor("ideal", width=32, height=24)
    out = tmp_path / "ds"
    write_dataset(demo_scene, s, out, frames=1)
    m = json.loads((out / "manifest.json").read_text())
    m["package_version"] = "0.0.1"
    (out / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match="written by simsensors 0.0.1"):
        write_dataset(demo_scene, s, out, frames=2)
    assert len(ss.open_dataset(out)) == 1


def test_resume_refuses_frames_of_other_code(demo_scene, tmp_path):
    """Same version, other code (an edited sensor default, a fixed matcher): the code fingerprint differs."""
    from simsensors.provenance import code_fingerprint
    s = ss.make_sensor("ideal", width=32, height=24)
    out = tmp_path / "ds"
    write_dataset(demo_scene, s, out, frames=1)
    m = json.loads((out / "manifest.json").read_text())
    assert m["code_fingerprint"] == code_fingerprint()
    m["code_fingerprint"] = "0123456789abcdef"
    (out / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match="other simsensors code .*0123456789abcdef"):
        write_dataset(demo_scene, s, out, frames=2)
    assert len(ss.open_dataset(out)) == 1


def test_cli_render_bad_scene_exit_2_nothing_written(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name="x"\n[[objects]]\nkind="sphere"\nradius_m=-1\nposition_m=[0,0,1]\n')
    out = tmp_path / "out"
    rc = main(["render", str(bad), "--sensor", "ideal", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "bad.toml: objects[0] (kind 'sphere'): field 'radius_m'" in err[0]
    assert not out.exists()


def test_cli_unknown_sensor_and_preset(tmp_path, capsys):
    assert main(["render", "board_demo", "--sensor", "kinect9", "--out", str(tmp_path / "o")]) == 2
    assert "unknown sensor 'kinect9'" in capsys.readouterr().err
    assert main(["render", "board_demo", "--sensor", "ideal", "--preset", "x", "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()


def test_cli_render_sensors_scenes(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["render", "board_demo", "--sensor", "ideal", "--param", "width=80", "--param", "height=60",
                 "--frames", "2", "--out", str(out), "--quiet"]) == 0
    assert len(ss.open_dataset(out)) == 2
    assert json.loads((out / "manifest.json").read_text())["sensor"]["params"]["width"] == 80
    assert json.loads((out / "manifest.json").read_text())["stream"] is False
    assert main(["render", "board_demo", "--sensor", "ideal", "--param", "width=80", "--param", "height=60",
                 "--frames", "2", "--stream", "--out", str(tmp_path / "st"), "--quiet"]) == 0
    assert json.loads((tmp_path / "st" / "manifest.json").read_text())["stream"] is True
    assert main(["sensors"]) == 0
    assert "ideal" in capsys.readouterr().out
    assert main(["scenes", "--quiet"]) == 0
    assert "board_demo" in capsys.readouterr().out.split()


def test_console_script_demo(tmp_path):
    r = subprocess.run([sys.executable, "-m", "simsensors.cli", "demo", "--out", str(tmp_path / "d")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "sphere #2: radius 15.0000 mm" in r.stdout
    for n in ("depth.png", "depth_vis.png", "points.ply"):
        assert (tmp_path / "d" / n).stat().st_size > 0


def test_stream_dataset_resumes_to_the_uninterrupted_stream(tmp_path):
    """A stream dataset (the D415's temporal filter across frames) written in two runs equals the stream
    captured in one go; a directory holding the non-stream version of the dataset is refused."""
    from conftest import flat_board
    scene = flat_board(0.6, "matte_white")
    s = ss.make_sensor("d415", width=320, height=180, num_disparities=32)
    ref = list(s.capture_stream(scene, [scene.T_world_cam] * 3, seed=2))
    out = tmp_path / "ds"
    write_dataset(scene, s, out, frames=1, seed=2, stream=True)
    res = write_dataset(scene, s, out, frames=3, seed=2, stream=True)
    assert (res["written"], res["skipped"]) == (2, 1)
    ds = ss.open_dataset(out)
    assert ds.manifest["stream"] is True and ds.stream
    for i in range(3):
        np.testing.assert_array_equal(ds[i].depth_m, ref[i].depth_m)
    assert not np.array_equal(ref[2].depth_m, s.capture(scene, seed=4).depth_m)   # the filter did something
    with pytest.raises(DatasetError, match="different dataset"):
        write_dataset(scene, s, out, frames=3, seed=2, stream=False)


def test_cli_bad_output_paths_and_options_exit_2_with_nothing_written(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    small = ["--param", "width=32", "--param", "height=24"]
    cases = [
        (["render", "board_demo", "--sensor", "ideal", *small, "--out", str(afile)], "not a directory"),
        (["render", "board_demo", "--sensor", "ideal", "--param", "width=0", "--out", str(tmp_path / "w0")],
         "width=0"),
        (["demo", "--out", str(afile)], "not a directory"),
        (["study", "thesis", "--sensors", "d415", "oakdlite", "--out", str(tmp_path / "st")], "'oakdlite'"),
        (["study", "thesis", "--sensors", "--out", str(tmp_path / "st")], "at least one name"),
        (["study", "pepper", "--report-only", "--out", str(tmp_path / "st")], "--report-only has no effect"),
        (["study", "thesis", "--report-only", "--quick", "--out", str(tmp_path / "st")], "--quick has no effect"),
    ]
    for argv, msg in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1, (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]
    # the corrected render runs into the directory the failed one named
    assert main(["render", "board_demo", "--sensor", "ideal", *small, "--out", str(tmp_path / "w0"), "--quiet"]) == 0


def test_bad_paths_seeds_and_frame_counts_are_refused_before_anything_is_written(demo_scene, tmp_path):
    s = ss.make_sensor("ideal", width=32, height=24)
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(DatasetError, match="afile is a file"):
        write_dataset(demo_scene, s, afile / "sub" / "ds")
    for bad in (-1, 1.5, "3"):
        with pytest.raises(DatasetError, match="seed must be a whole number"):
            write_dataset(demo_scene, s, tmp_path / "ds", seed=bad)
    for bad in (1.5, "2", True):
        with pytest.raises(DatasetError, match="frames must be a whole number"):
            write_dataset(demo_scene, s, tmp_path / "ds", frames=bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"] and afile.read_text() == "x"


def test_manifest_claims_only_the_frames_written(demo_scene, tmp_path, monkeypatch):
    """A resume that fails on its second new frame leaves a manifest that counts the frames on disk (it used to
    claim all the frames asked for)."""
    s = ss.make_sensor("ideal", width=32, height=24)
    out = tmp_path / "ds"
    write_dataset(demo_scene, s, out, frames=1)
    real = type(s).capture

    def fail_on_seed_2(self, scene, seed=0, **k):
        if seed == 2:
            raise RuntimeError("render failed")
        return real(self, scene, seed=seed, **k)
    monkeypatch.setattr(type(s), "capture", fail_on_seed_2)
    with pytest.raises(RuntimeError, match="render failed"):
        write_dataset(demo_scene, s, out, frames=4)
    ds = ss.open_dataset(out)
    assert len(ds) == 2 and ds.manifest["frames"] == 2 and ds.manifest["frame_seeds"] == [0, 1]
    monkeypatch.undo()
    assert write_dataset(demo_scene, s, out, frames=4) == {"written": 2, "skipped": 2, "out": str(out)}
    ds = ss.open_dataset(out)
    assert len(ds) == 4 and ds.manifest["frames"] == 4 and ds.manifest["frame_seeds"] == [0, 1, 2, 3]


def test_a_frame_the_manifest_missed_is_counted_on_resume(demo_scene, tmp_path):
    """A run stopped between a frame's rename and the manifest's update leaves one frame more than the
    manifest claims; the resume, which skips that frame, counts it."""
    s = ss.make_sensor("ideal", width=32, height=24)
    out = tmp_path / "ds"
    write_dataset(demo_scene, s, out, frames=2)
    m = json.loads((out / "manifest.json").read_text())
    m["frames"], m["frame_seeds"] = 1, [0]
    (out / "manifest.json").write_text(json.dumps(m))
    assert write_dataset(demo_scene, s, out, frames=2)["written"] == 0
    assert ss.open_dataset(out).manifest["frames"] == 2 == len(ss.open_dataset(out))
    with pytest.raises(DatasetError, match="last frame's seed"):
        write_dataset(demo_scene, s, tmp_path / "big", frames=3, seed=2 ** 63 - 2)
    assert not (tmp_path / "big").exists()


def test_open_dataset_names_a_damaged_dataset(tmp_path):
    d = tmp_path / "bad"
    d.mkdir()
    (d / "manifest.json").write_text('{"format": "simsensors-da')
    with pytest.raises(DatasetError, match="cannot be read"):
        ss.open_dataset(d)
    (d / "manifest.json").write_text(json.dumps({"format": "simsensors-dataset/1"}))
    with pytest.raises(DatasetError, match="no frames/ directory"):
        ss.open_dataset(d)


def test_cli_study_and_demo_output_paths(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    thesis_out, pepper_out = tmp_path / "th", tmp_path / "pe"
    for d, marker, fmt in ((thesis_out, "run.json", "thesis"), (pepper_out, "study.json", "pepper")):
        d.mkdir()                                      # a study is recognised by the format marker in its run file
        (d / marker).write_text(json.dumps({"format": f"simsensors-study/{fmt}/1", "status": "running"}))
    hidden = tmp_path / "hidden"                       # only a hidden file: counts as empty
    hidden.mkdir()
    (hidden / ".DS_Store").write_text("")
    from simsensors.cli import _check_study_out
    _check_study_out(hidden, "thesis")
    _check_study_out(thesis_out, "thesis")
    _check_study_out(pepper_out, "pepper")
    cases = [
        (["study", "thesis", "--quick", "--out", str(afile)], "is a file"),
        (["study", "thesis", "--quick", "--out", str(afile / "sub")], "is a file"),
        (["study", "thesis", "--quick", "--out", str(mine)], "holds no thesis study"),
        (["study", "pepper", "--quick", "--out", str(mine)], "holds no pepper study"),
        (["study", "pepper", "--quick", "--out", str(thesis_out)], "holds the thesis study's output"),
        (["study", "thesis", "--quick", "--out", str(pepper_out)], "holds the pepper study's output"),
        (["study", "thesis", "--quick", "--jobs", "-3", "--out", str(tmp_path / "st")], "--jobs must be >= 0"),
        (["render", "board_demo", "--sensor", "ideal", "--out", str(afile / "sub")], "is a file"),
        (["render", "board_demo", "--sensor", "ideal", "--seed", "-1", "--out", str(tmp_path / "neg")], "seed"),
        (["demo", "--out", str(afile / "sub")], "is a file"),
    ]
    for argv, msg in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1, (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "hidden", "mine", "pe", "th"]
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
    # a demo whose last file cannot be written leaves none of them
    half = tmp_path / "half"
    (half / "points.ply").mkdir(parents=True)
    assert main(["demo", "--out", str(half)]) == 2
    assert "points.ply there is a directory" in capsys.readouterr().err
    assert sorted(p.name for p in half.iterdir()) == ["points.ply"]


def test_cli_debug_flag_after_the_sub_command():
    """The error hint says 'rerun with --debug'; it used to be refused after the sub-command."""
    from simsensors.cli import build_parser
    a = build_parser().parse_args(["render", "board_demo", "--sensor", "ideal", "--out", "x", "--debug"])
    assert a.debug is True
    assert build_parser().parse_args(["--debug", "scenes"]).debug is True
    assert build_parser().parse_args(["scenes"]).debug is False
