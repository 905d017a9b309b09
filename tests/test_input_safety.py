"""Oversized and broken input is refused before anything renders or is written (issue 28, input side).

Each case: the Python API raises the error naming the problem, and ``simsensors render`` exits 2 with one line
on stderr and writes nothing. The limits: image sides and pixels (``scene.camera.MAX_IMAGE_SIDE_PX``,
``MAX_IMAGE_PIXELS``), samples per pixel (``sensors.base.MAX_SPP``), the memory a capture would need
(``Sensor.memory_estimate`` against ``available_memory_bytes``), mesh files (``scene.mesh_files``: size,
expanded size, finite vertices, face indices, non-degenerate triangles) and the coordinate cap on scaled, posed
meshes, objects and camera poses (``geometry.MAX_COORDINATE_M``).
"""
from __future__ import annotations

import bz2
import gzip
import lzma
import resource
import zipfile
from pathlib import Path

import numpy as np
import pytest

import simsensors as ss
import simsensors.sensors.base as base
from simsensors.cli import main
from simsensors.geometry import MAX_COORDINATE_M
from simsensors.scene import SceneError
from simsensors.scene import mesh_files
from simsensors.scene.camera import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE_PX
from simsensors.scene.errors import FieldError
from simsensors.scene.objects import Mesh
from simsensors.sensors import sensor_class

PEDAL = Path(__file__).resolve().parents[1] / "artefacts" / "pedal_reference.ply"
TINY = ["--param", "width=16", "--param", "height=12"]


def render_cli(capsys, scene, out, *args, sensor="ideal"):
    """``simsensors render`` in this process: (exit code, stderr lines)."""
    capsys.readouterr()
    rc = main(["render", str(scene), "--sensor", sensor, "--out", str(out), "--quiet", *args])
    err = capsys.readouterr().err
    return rc, err.strip().splitlines()


def assert_refused(capsys, scene, tmp_path, *args, words, sensor="ideal"):
    """Exit 2, one line naming the problem, nothing written (the output directory never made, and an existing
    empty one left empty)."""
    out = tmp_path / "out"
    rc, lines = render_cli(capsys, scene, out, *args, sensor=sensor)
    assert rc == 2 and len(lines) == 1, (rc, lines)
    assert lines[0].startswith("simsensors: error: ") and words in lines[0], lines
    assert not out.exists()
    empty = tmp_path / "empty"
    empty.mkdir(exist_ok=True)
    rc, lines = render_cli(capsys, scene, empty, *args, sensor=sensor)
    assert rc == 2 and len(lines) == 1 and words in lines[0], (rc, lines)
    assert list(empty.iterdir()) == []
    return lines[0]


def ply(verts, faces) -> str:
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(verts)}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    return (head + "".join(" ".join(str(c) for c in v) + "\n" for v in verts)
            + "".join(f"3 {a} {b} {c}\n" for a, b, c in faces))


TET = [(0, 0, 0), (0.1, 0, 0), (0, 0.1, 0), (0, 0, 0.1)]
TET_FACES = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]


def mesh_scene(d: Path, mesh_name: str, extra: str = "position_m = [0, 0, 1]", name="m") -> Path:
    p = d / f"{name}.toml"
    p.write_text(f'name = "{name}"\n[[objects]]\nkind = "mesh"\npath = "{mesh_name}"\n{extra}\n')
    return p


# ---------------------------------------------------------------------------------------------------
# image size and samples


@pytest.mark.parametrize("params, words", [
    ({"width": 20000, "height": 20000}, "width=20000 (an image side: must lie in [1, 16384] px)"),
    ({"width": 100000}, "width=100000"),
    ({"width": 10000000, "height": 1}, "width=10000000"),
    ({"width": 16384, "height": 8192}, "more than the 64 MP an image may have"),
    ({"rgb": True, "rgb_spp": 5000}, "rgb_spp=5000 (samples per pixel: must lie in [1, 1024])"),
])
def test_oversized_images_and_sample_counts_are_refused_when_the_sensor_is_made(params, words, capsys, tmp_path):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
                       .replace("]", r"\]")):
        ss.make_sensor("ideal", **params)
    args = [a for k, v in params.items() for a in ("--param", f"{k}={str(v).lower()}")]
    assert_refused(capsys, "board_demo", tmp_path, *args, words=words)


def test_every_sensor_refuses_an_oversized_image():
    """The per-field rule (width, height, the colour grids, every samples-per-pixel field) or, for what comes
    from several fields (the projector patterns), the sensor's own check."""
    cases = {"ideal": ["width", "height"], "basler_tof": ["width", "height"], "monocular": ["width", "height"],
             "d415": ["width", "height", "rgb_width", "rgb_height"], "xtion": ["width", "height"],
             "oak_d_lite": ["width", "height", "rgb_width", "rgb_height"], "pepper_xtion": ["width", "height"]}
    for name, fields in cases.items():
        for f in fields:
            with pytest.raises(ValueError, match=rf"sensor '{name}'.*{f}={MAX_IMAGE_SIDE_PX + 1} \(an image side"):
                ss.make_sensor(name, **{f: MAX_IMAGE_SIDE_PX + 1})
        for f in [f for f in ("spp", "rgb_spp", "ambient_spp") if f in ss.make_sensor(name).describe()["params"]]:
            with pytest.raises(ValueError, match=rf"{f}=1025 \(samples per pixel"):
                ss.make_sensor(name, **{f: 1025})
    with pytest.raises(ValueError, match="projector pattern .* would be 67000 x 37847 px, a side above"):
        ss.make_sensor("d415", pattern_px_per_deg=1000.0)
    for name in ("xtion", "pepper_xtion"):
        with pytest.raises(ValueError, match="projector pattern .*render_near_m.* a side above the 16384 px"):
            ss.make_sensor(name, render_near_m=0.001)
        with pytest.raises(ValueError, match="projector pattern"):
            ss.make_sensor(name, pattern_oversample=40)


def test_the_planned_images_are_checked_before_rendering(demo_scene):
    """A grid a sensor derives from its output (the Pepper's colour grid is twice the depth grid) is checked after
    planning, before anything renders."""
    s = ss.make_sensor("pepper_xtion", width=8200, height=10, fx=8000.0, fy=8000.0, cx=4099.5, cy=4.5,
                       output_step=1, pattern_oversample=1, render_near_m=3.0)
    with pytest.raises(ValueError, match="'colour_truth' image would be 16400 x 20 px, a side above"):
        s.check_capture(demo_scene)
    with pytest.raises(ValueError, match="'colour_truth' image would be"):
        s.capture(demo_scene)


def test_a_capture_needing_more_memory_than_there_is_is_refused_before_rendering(capsys, tmp_path, demo_scene):
    s = ss.make_sensor("ideal", width=8192, height=8192, rgb=True, rgb_spp=1024, rgb_denoise=True)
    with pytest.raises(ValueError, match=r"sensor 'ideal': a capture \(depth 8192 x 8192, rgb 8192 x 8192 at 1024 "
                                         r"spp\) would need about [\d.]+ GiB of memory .*but [\d.]+ [GM]iB is "
                                         r"available"):
        s.capture(demo_scene)
    line = assert_refused(capsys, "board_demo", tmp_path, "--param", "width=8192", "--param", "height=8192",
                          "--param", "rgb=true", "--param", "rgb_spp=1024", words="would need about")
    assert "is available" in line


def test_the_memory_check_uses_what_is_available(monkeypatch, capsys, tmp_path, demo_scene):
    monkeypatch.setattr(base, "available_memory_bytes", lambda: (300 * 2 ** 20, "test limit"))
    s = ss.make_sensor("ideal", width=64, height=48)
    with pytest.raises(ValueError, match=r"would need about \d+ MiB of memory .* but 300 MiB is available \(test "
                                         r"limit\)"):
        s.check_capture(demo_scene)
    assert_refused(capsys, "board_demo", tmp_path, *TINY, words="but 300 MiB is available (test limit)")
    monkeypatch.setattr(base, "available_memory_bytes", lambda: None)     # unknown: no refusal
    assert s.check_capture(demo_scene)["total"] > 0


def test_available_memory_reads_the_kernel_and_the_address_space_limit():
    avail, where = base.available_memory_bytes()
    assert 0 < avail < 2 ** 50 and where
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    limit = 64 * 2 ** 30
    if hard != resource.RLIM_INFINITY and hard < limit:
        pytest.skip("the hard address-space limit is below the test's")
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    try:
        got, where = base.available_memory_bytes()
        assert got <= avail and got <= limit
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


STUDY_SCENES = ["board_demo", "thesis_board_wood_3000mm_60deg", "thesis_spheres_iron_aluminium_500mm",
                "thesis_cuboid_20x30_800mm", "thesis_pedal_multiview", "pepper_whiteboard_1.0m"]


def test_defaults_and_study_configurations_are_not_refused_on_a_24_gib_machine(monkeypatch):
    """Every sensor and preset at its default size, with the colour image the study's colour ROI adds, on the
    study scenes: the estimate stays far below what a 2-core 24 GiB machine has free (20 GiB assumed)."""
    monkeypatch.setattr(base, "available_memory_bytes", lambda: (20 * 2 ** 30, "a 24 GiB machine"))
    scenes = {n: ss.load_scene(n) for n in STUDY_SCENES}
    worst = 0
    for name in ss.list_sensors():
        cls = sensor_class(name)
        fields = cls.Params.__dataclass_fields__
        colour = {"align_to_rgb": True} if "align_to_rgb" in fields else {"rgb": True} if "rgb" in fields else {}
        for preset in [None, *sorted(cls.presets)]:
            for kw in ({}, colour):
                s = ss.make_sensor(name, preset=preset, **kw)
                for sc in scenes.values():
                    pose = sc.trajectory[0] if sc.trajectory else None
                    worst = max(worst, s.check_capture(sc, pose=pose)["total"])
    assert worst < 8 * 2 ** 30, worst / 2 ** 30


# ---------------------------------------------------------------------------------------------------
# mesh files


@pytest.mark.parametrize("verts, faces, field, words", [
    ([TET[0], ("nan", 0, 0)] + TET[2:], TET_FACES, "path", "vertex 1 is [nan, 0.0, 0.0] (not finite"),
    ([TET[0], TET[1], (0, "inf", 0), TET[3]], TET_FACES, "path", "vertex 2 is [0.0, inf, 0.0] (not finite"),
    ([TET[0], (1e30, 0, 0)] + TET[2:], TET_FACES, "path", "its vertices reach 1e+30 m, beyond the +-100000 m"),
    (TET, TET_FACES[:3] + [(1, 2, 7)], "path", "face 3 refers to vertices [1, 2, 7], but the file has 4 vertices"),
    (TET, TET_FACES[:3] + [(1, -1, 3)], "path", "face 3 refers to vertices [1, -1, 3]"),
    ([(0, 0, 0), (0.1, 0, 0), (0.2, 0, 0), (0.3, 0, 0)], TET_FACES, "path", "all of its 4 triangles are degenerate"),
    (TET, [], "path", "has no triangles"),
], ids=["nan", "inf", "1e30", "face-past-end", "face-negative", "degenerate", "no-faces"])
def test_broken_mesh_content_is_refused_naming_file_object_and_field(verts, faces, field, words, tmp_path, capsys):
    (tmp_path / "bad.ply").write_text(ply(verts, faces))
    scene = mesh_scene(tmp_path, "bad.ply")
    with pytest.raises(SceneError) as ei:
        ss.load_scene(scene)
    msg = str(ei.value)
    assert msg.startswith(f"{scene}: objects[0] (kind 'mesh'): field '{field}': "), msg
    assert "bad.ply" in msg and words in msg, msg
    assert_refused(capsys, scene, tmp_path, *TINY, words=words)
    with pytest.raises(FieldError, match=f"field '{field}'"):      # the Python API: a ValueError naming the field
        Mesh(path=str(tmp_path / "bad.ply"), position_m=(0, 0, 1))


def test_a_mesh_scale_or_position_cannot_get_round_the_coordinate_cap(tmp_path, capsys):
    (tmp_path / "tet.ply").write_text(ply(TET, TET_FACES))
    cases = [("scale = 1e7\nposition_m = [0, 0, 1]", "scale", "scale 1e+07 takes the vertices of mesh file"),
             ("scale = 1e300\nposition_m = [0, 0, 1]", "scale", "to 1e+299 m"),
             ("scale = 1e-9\nposition_m = [0, 0, 1]", "scale", "leaves no triangle"),
             ("scale = 100\nposition_m = [0, 0, 99995]", "position_m", "reaches 100005 m, beyond the +-100000 m")]
    for i, (extra, field, words) in enumerate(cases):
        scene = mesh_scene(tmp_path, "tet.ply", extra, name=f"s{i}")
        with pytest.raises(SceneError, match=f"field '{field}': .*{words}".replace("+", r"\+").replace("(", r"\(")):
            ss.load_scene(scene)
        assert_refused(capsys, scene, tmp_path, *TINY, words=words)
    with pytest.raises(FieldError, match="field 'scale'"):
        Mesh(path=str(tmp_path / "tet.ply"), scale=1e7)
    ok = ss.load_scene(mesh_scene(tmp_path, "tet.ply", "scale = 10\nposition_m = [0, 0, 2]", name="ok"))
    assert ok.objects[0].reach_m() == pytest.approx(3.0)


def test_an_object_whose_extent_passes_the_cap_is_refused(tmp_path, capsys):
    p = tmp_path / "box.toml"
    p.write_text('name = "b"\n[[objects]]\nkind = "box"\nsize_m = [10, 10, 10]\nposition_m = [0, 0, 99999]\n')
    with pytest.raises(SceneError, match=r"objects\[0\] \(kind 'box'\): field 'position_m': the object reaches "
                                         r"100004 m"):
        ss.load_scene(p)
    assert_refused(capsys, p, tmp_path, *TINY, words="reaches 100004 m from the origin")


def bz2_bomb(path: Path, expanded: int) -> None:
    """A .bz2 of a few kB expanding to ``expanded`` bytes (concatenated streams of zeros after a PLY header)."""
    one = bz2.compress(bytes(32 * 2 ** 20))
    path.write_bytes(bz2.compress(b"ply\nformat ascii 1.0\n") + one * (expanded // (32 * 2 ** 20) + 1))


def test_a_small_compressed_mesh_expanding_past_the_limit_is_refused_by_streaming(tmp_path, capsys):
    """A 2 kB .ply.bz2 expanding to about 290 MB: refused after reading the 256 MiB budget, never unpacked whole
    (the process grows by about the budget, not by the expanded size)."""
    bomb = tmp_path / "bomb.ply.bz2"
    bz2_bomb(bomb, mesh_files.MAX_MESH_FILE_BYTES + 2 ** 25)
    assert bomb.stat().st_size < 4096
    scene = mesh_scene(tmp_path, "bomb.ply.bz2")
    with pytest.raises(SceneError, match=r"field 'path': mesh file .*bomb.ply.bz2 expands to more than 256.0 MiB"):
        ss.load_scene(scene)
    assert_refused(capsys, scene, tmp_path, *TINY, words="expands to more than 256.0 MiB")


@pytest.mark.parametrize("suffix", [".ply.bz2", ".ply.gz", ".ply.xz", ".zip", ".tar.gz"])
def test_every_compression_is_read_within_the_budget(suffix, tmp_path, monkeypatch, capsys):
    """Each compressed form: the pedal's mesh loads exactly as the plain file does; past the budget (made small
    here) it is refused naming the file."""
    import tarfile
    data = PEDAL.read_bytes()
    p = tmp_path / f"pedal{suffix}"
    if suffix == ".zip":
        with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("pedal.ply", data)
    elif suffix.startswith(".tar"):
        (tmp_path / "pedal.ply").write_bytes(data)
        with tarfile.open(p, "w:" + suffix.split(".")[-1]) as t:
            t.add(tmp_path / "pedal.ply", arcname="pedal.ply")
    else:
        p.write_bytes({".bz2": bz2.compress, ".gz": gzip.compress, ".xz": lzma.compress}[suffix[4:]](data))
    plain = Mesh(path=str(PEDAL), position_m=(0, 0, 1))._load()
    packed = Mesh(path=str(p), position_m=(0, 0, 1))._load()
    assert np.array_equal(plain[0], packed[0]) and np.array_equal(plain[1], packed[1])
    monkeypatch.setattr(mesh_files, "MAX_MESH_FILE_BYTES", len(data) // 2)
    scene = mesh_scene(tmp_path, p.name)
    with pytest.raises(SceneError, match=rf"field 'path': mesh file .*pedal{suffix} expands to more than"):
        ss.load_scene(scene)
    assert_refused(capsys, scene, tmp_path, *TINY, words="expands to more than")


def test_a_zip_declaring_more_than_the_budget_is_refused_before_reading(tmp_path, monkeypatch):
    p = tmp_path / "big.zip"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("a.ply", bytes(2 ** 20))
    monkeypatch.setattr(mesh_files, "MAX_MESH_FILE_BYTES", 2 ** 19)
    calls = []
    real = mesh_files._Budget.drain
    monkeypatch.setattr(mesh_files._Budget, "drain", lambda self, *a, **k: calls.append(1) or real(self, *a, **k))
    with pytest.raises(FieldError, match="expands to more than 512.0 KiB"):
        Mesh(path=str(p))
    assert not calls


def test_a_plain_mesh_file_above_the_limit_and_broken_compressed_files_are_refused(tmp_path, monkeypatch, capsys):
    big = tmp_path / "big.ply"
    big.write_text(ply(TET, TET_FACES) + "\n" * 4096)
    monkeypatch.setattr(mesh_files, "MAX_MESH_FILE_BYTES", 4096)
    scene = mesh_scene(tmp_path, "big.ply")
    with pytest.raises(SceneError, match=r"field 'path': mesh file .*big.ply is 4.2 KiB, more than the 4.0 KiB"):
        ss.load_scene(scene)
    assert_refused(capsys, scene, tmp_path, *TINY, words="more than the 4.0 KiB a mesh file may hold")
    monkeypatch.undo()
    (tmp_path / "junk.ply.gz").write_bytes(b"\x1f\x8b this is no gzip stream")
    (tmp_path / "junk.zip").write_bytes(b"PK not a zip")
    (tmp_path / "noname.bz2").write_bytes(bz2.compress(ply(TET, TET_FACES).encode()))
    for name, words in (("junk.ply.gz", "does not decompress"), ("junk.zip", "does not decompress"),
                        ("noname.bz2", "no mesh format named inside")):
        scene = mesh_scene(tmp_path, name, name=name.replace(".", "_"))
        with pytest.raises(SceneError, match=f"field 'path': mesh file .*{words}"):
            ss.load_scene(scene)
        assert_refused(capsys, scene, tmp_path, *TINY, words=words)


def test_valid_meshes_load_as_before(tmp_path):
    """The checks change nothing for a valid mesh: the arrays are trimesh's, scaled."""
    import trimesh
    m = trimesh.load(PEDAL, force="mesh", process=False)
    v, f = Mesh(path=str(PEDAL), scale=0.5, position_m=(0, 0, 1))._load()
    assert np.array_equal(v, np.asarray(m.vertices, dtype=np.float64) * 0.5)
    assert np.array_equal(f, np.asarray(m.faces, dtype=np.int64))


# ---------------------------------------------------------------------------------------------------
# poses


def test_trajectory_poses_beyond_the_cap_are_refused(tmp_path, capsys):
    p = tmp_path / "traj.toml"
    p.write_text('name = "t"\n[[objects]]\nkind = "box"\nsize_m = [1, 1, 1]\nposition_m = [0, 0, 3]\n'
                 '[trajectory]\nposes_T_world_cam = [[[1, 0, 0, 1e30], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]]\n')
    with pytest.raises(SceneError, match=r"trajectory: field 'poses_T_world_cam': pose 0: translation \[1e\+30, 0.0, "
                                         r"0.0\] m lies beyond \+-100000 m"):
        ss.load_scene(p)
    assert_refused(capsys, p, tmp_path, *TINY, words="lies beyond +-100000 m")
    a = tmp_path / "arc.toml"
    a.write_text('name = "a"\n[[objects]]\nkind = "box"\nsize_m = [1, 1, 1]\nposition_m = [99990, 0, 3]\n'
                 '[trajectory]\nkind = "arc"\ncentre_m = [99990, 0, 3]\nradius_m = 99999\nn_poses = 3\n')
    with pytest.raises(SceneError, match=r"trajectory: field 'radius_m': pose \d of the arc .* lies beyond"):
        ss.load_scene(a)
    assert_refused(capsys, a, tmp_path, *TINY, words="of the arc")


def test_capture_poses_beyond_the_cap_are_refused_before_rendering(demo_scene):
    s = ss.make_sensor("ideal", width=16, height=12)
    T = np.eye(4)
    T[0, 3] = 1e30
    with pytest.raises(ValueError, match=r"pose \(T_world_cam\): translation \[1e\+30, 0.0, 0.0\] m lies beyond"):
        s.capture(demo_scene, pose=T)
    with pytest.raises(ValueError, match="lies beyond"):
        s.check_capture(demo_scene, pose=T)
    T[0, 3] = MAX_COORDINATE_M * 1.0001
    with pytest.raises(ValueError, match="lies beyond"):
        s.capture(demo_scene, pose=T)
    frames = s.capture_stream(demo_scene, [np.eye(4), T], seed=0)
    assert next(frames).depth_m.shape == (12, 16)
    with pytest.raises(ValueError, match=r"poses\[1\] \(T_world_cam\) cannot be a camera pose: translation"):
        next(frames)
    T[0, 3] = MAX_COORDINATE_M - 1.0                  # at the cap, far from everything: a valid empty frame
    assert not np.isfinite(s.capture(demo_scene, pose=T).depth_m).any()


def test_the_limits_are_what_the_readme_states():
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    assert (MAX_IMAGE_SIDE_PX, MAX_IMAGE_PIXELS, base.MAX_SPP) == (16384, 2 ** 26, 1024)
    assert mesh_files.MAX_MESH_FILE_BYTES == 256 * 2 ** 20 and MAX_COORDINATE_M == 1e5
    for words in ("16384 px", "64 MP", "1024 samples per pixel", "256 MiB", "1e5 m"):
        assert words in text, words


# ---------------------------------------------------------------------------------------------------
# what the fuzz sweep (tests/test_fuzz_inputs.py) found: each failed after rendering (exit 1, a crash or a kill for
# memory) and is now refused when the sensor is made or before it renders


@pytest.mark.parametrize("sensor, params, words", [
    ("pepper_xtion", {"cover": "4"}, "cover=4 (int; expected a table of CoverParams fields or null)"),
    ("basler_tof", {"denoise_radius_px": "[]"}, "denoise_radius_px=[] (list; expected an integer or null"),
    ("basler_tof", {"denoise_radius_px": "3.4e16"}, "denoise_radius_px"),
    ("basler_tof", {"indirect_fraction": "0.0"}, "indirect_fraction=0.0 (must lie in (0, 1])"),
    ("basler_tof", {"led_offset_x_m": "-4e283"}, "metres within +-100000"),
    ("basler_tof", {"spatial_sigma_k": "1e300"}, "spatial_sigma_k"),
    ("d415", {"speckle_grain_px": "0.0"}, "speckle_grain_px=0.0"),
    ("d415", {"dot_fwhm_deg": "2953"}, "dot_fwhm_deg=2953 (must lie in (0, 1] deg)"),
    ("d415", {"dot_pitch_deg": "1e-6"}, "the dot pitch must span at least one bitmap texel"),
    ("d415", {"dot_pitch_deg": "100"}, "the dot pitch must span at least one bitmap texel and at most the pattern"),
    ("d415", {"dot_pitch_deg": "2.6e277"}, "dot_pitch_deg=2.6e+277 (must stay within +-1e+09"),
    ("pepper_xtion", {"read_noise_e": "1.5e204"}, "read_noise_e=1.5e+204 (must stay within +-1e+09"),
    ("oak_d_lite", {"speckle_window_px": "99999999999999999999"}, "speckle_window_px=99999999999999999999"),
    ("basler_tof", {"led_half_power_deg": "1e-308"}, "led_half_power_deg=1e-308"),
    ("pepper_xtion", {"ref_distance_m": "2.47e-306"}, "the disparity search (search_min_m, search_max_m against "
                                                      "ref_distance_m) spans"),
    ("d415", {"projector_fov_y_deg": "1e-228"}, "its projector pattern (projector_fov_x_deg x pattern_px_per_deg "
                                                "texels wide) would be 2680 x 0 px, with no pixel"),
    ("d415", {"temporal_frames": "1000000"}, "temporal_frames=1000000 (a number of passes: must lie in [1, 1000])"),
    ("oak_d_lite", {"p1": "125000000.0"}, "does not fit the int16 path costs"),
    ("monocular", {"log_scale_mean": "706028621"}, "log_scale_mean=706028621"),
    ("monocular", {"lowfreq_corr_px": "0.0"}, "lowfreq_corr_px=0.0"),
    ("monocular", {"output_size": "[16000, 12000]"}, "its network output grid (output_size) would be 16000 x 12000 px"),
    ("xtion", {"fx": "52.5", "fy": "525000000.0", "cx": "31.5", "cy": "23.5"}, "needs square pixels"),
    ("xtion", {"window_px": "900001"}, "window_px=900001"),
    ("ideal", {"width": "1" + "0" * 400}, "width is an integer of 401 digits"),
])
def test_what_the_fuzz_found_is_refused_before_rendering(sensor, params, words, capsys, tmp_path):
    args = [a for k, v in params.items() for a in ("--param", f"{k}={v}")]
    assert_refused(capsys, "board_demo", tmp_path, *args, words=words, sensor=sensor)


def test_a_toml_integer_beyond_any_float_is_refused(tmp_path, capsys):
    p = tmp_path / "big.toml"
    p.write_text('name = "b"\n[[objects]]\nkind = "sphere"\nradius_m = 0.1\nposition_m = [0, 0, 1' + "0" * 400 + "]\n")
    with pytest.raises(SceneError, match=r"field 'position_m': expected a list of 3 numbers, got \[0, 0, 1000"):
        ss.load_scene(p)
    assert_refused(capsys, p, tmp_path, *TINY, words="expected a list of 3 numbers")
