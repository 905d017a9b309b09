"""The test kit (simsensors.testing, docs/testing.md): the render cache's keys, its bit-identical round trip,
concurrent writers, info / clear and the CLI; the assertion helpers' messages; the pytest plugin's fixtures,
marker and options (pytester)."""
from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import simsensors as ss
import simsensors.dataset.cache as cache_mod
import simsensors.sensors as sensors_mod
from simsensors.cli import main as cli_main
from simsensors.dataset.cache import CacheError, FrameCache, frame_key, same_value
from simsensors.testing import assert_depth_close, assert_plane, assert_sphere, capture, stream, surface_mask

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[1]

SMALL = dict(width=64, height=48)
D415_SMALL = dict(width=160, height=120)


def _fields(frame) -> dict:
    """Every field of a frame and its truth, images one by one; meta apart."""
    out = {f.name: getattr(frame, f.name) for f in dataclasses.fields(frame) if f.name not in ("truth", "images")}
    out.update({f"truth.{f.name}": getattr(frame.truth, f.name) for f in dataclasses.fields(frame.truth)})
    out.update({f"images.{k}": v for k, v in frame.images.items()})
    return out


def _differences(a, b, ignore_timings: bool = False) -> list[str]:
    fa, fb = _fields(a), _fields(b)
    if ignore_timings:           # wall-clock timings differ between two captures; nothing else may
        fa["meta"] = {k: v for k, v in fa["meta"].items() if "timings" not in k}
        fb["meta"] = {k: v for k, v in fb["meta"].items() if "timings" not in k}
    out = [k for k in sorted(set(fa) | set(fb)) if k not in fa or k not in fb or not same_value(fa[k], fb[k])]
    if list(a.images) != list(b.images):
        out.append("images order")
    return out


@pytest.fixture(scope="module")
def scene():
    return ss.load_scene("board_demo")


# --------------------------------------------------------------------------- keys


def test_cache_keys_differ_when_any_input_differs(scene, tmp_path, monkeypatch):
    ideal = ss.make_sensor("ideal", **SMALL)
    base = frame_key(scene, ideal, 0, None)
    assert base == frame_key(ss.load_scene("board_demo"), ss.make_sensor("ideal", **SMALL), 0, None)   # equal inputs
    moved = ss.scene_from_dict({**scene.to_dict(), "objects": [
        scene.to_dict()["objects"][0], {**scene.to_dict()["objects"][1], "position_m": [0.05, 0.02, 0.6 + 1e-12]}]})
    d415 = ss.make_sensor("d415", **D415_SMALL)
    T = np.eye(4)
    T2 = T.copy()
    T2[0, 3] = 1e-9
    variants = {
        "seed": frame_key(scene, ideal, 1, None),
        "pose (the scene camera's, given)": frame_key(scene, ideal, 0, T),
        "pose moved by 1 nm": frame_key(scene, ideal, 0, T2),
        "scene (an object moved by 1e-12 m)": frame_key(moved, ideal, 0, None),
        "sensor parameter": frame_key(scene, ss.make_sensor("ideal", width=64, height=48, fov_x_deg=59.0), 0, None),
        "sensor": frame_key(scene, d415, 0, None),
        "preset": frame_key(scene, ss.make_sensor("d415", preset="high_accuracy", **D415_SMALL), 0, None),
        "stream position 0": frame_key(scene, d415, 0, None, {"position": 0, "previous": []}),
        "stream position 1": frame_key(scene, d415, 0, None, {"position": 1, "previous": [{"seed": 0, "pose": None}]}),
        "stream history": frame_key(scene, d415, 0, None, {"position": 1, "previous": [{"seed": 5, "pose": None}]}),
    }
    monkeypatch.setattr(cache_mod, "code_fingerprint", lambda: "0123456789abcdef")
    variants["code fingerprint"] = frame_key(scene, ideal, 0, None)
    monkeypatch.undo()
    monkeypatch.setattr(cache_mod, "package_version", lambda: "9.9.9")
    variants["package version"] = frame_key(scene, ideal, 0, None)
    monkeypatch.undo()
    real = cache_mod._materials(scene)
    used = sorted(real)[0]
    # a used material's appearance (or its id) differs
    monkeypatch.setattr(cache_mod, "_materials",
                        lambda sc: {**real, used: {**real[used], "material_index": real[used]["material_index"] + 1}})
    variants["material registry"] = frame_key(scene, ideal, 0, None)
    monkeypatch.undo()
    monkeypatch.setenv("SIMSENSORS_VARIANT", "scalar_rgb")
    variants["render variant"] = frame_key(scene, ideal, 0, None)
    monkeypatch.undo()
    assert frame_key(scene, ideal, 0, None) == base
    same = [k for k, v in variants.items() if v == base]
    assert not same, f"inputs that do not change the key: {same}"
    assert len(set(variants.values())) == len(variants), "two different inputs gave one key"

    # a mesh file's contents (the scene dict names only its path)
    mesh = tmp_path / "tet.obj"
    toml = f'name = "m"\n[[objects]]\nkind = "mesh"\npath = "{mesh}"\nposition_m = [0, 0, 1]\n'
    mesh.write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    k1 = frame_key(ss.scene_from_toml(toml), ideal, 0, None)
    mesh.write_text("v 0 0 0\nv 0.2 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    assert frame_key(ss.scene_from_toml(toml), ideal, 0, None) != k1


def test_cache_key_is_the_same_in_another_process(scene):
    """The canonical JSON depends on nothing of the process (hash seeds, import order)."""
    code = ("import simsensors as ss\nfrom simsensors.dataset.cache import _canonical, key_inputs\n"
            "print(_canonical(key_inputs(ss.load_scene('board_demo'), ss.make_sensor('d415', width=160, "
            "height=120), 3, None)))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT,
                       env={**os.environ, "PYTHONHASHSEED": "12345"})
    assert r.returncode == 0, r.stderr
    here = cache_mod._canonical(cache_mod.key_inputs(scene, ss.make_sensor("d415", **D415_SMALL), 3, None))
    theirs, ours = json.loads(r.stdout), json.loads(here)
    # (the code fingerprint moves when someone edits the sources between the two: compared apart)
    assert {**theirs, "code_fingerprint": None} == {**ours, "code_fingerprint": None}
    if theirs["code_fingerprint"] == ours["code_fingerprint"]:
        assert r.stdout.strip() == here


# --------------------------------------------------------------------------- round trip


def test_a_cached_frame_equals_a_fresh_capture_bit_for_bit(scene, tmp_path):
    cache = FrameCache(tmp_path / "c")
    for name, params in (("ideal", SMALL), ("d415", D415_SMALL)):
        sensor = ss.make_sensor(name, **params)
        first = cache.capture(scene, sensor, seed=7)                 # a miss: captured, stored, read back
        again = cache.capture(scene, sensor, seed=7)                 # a hit
        fresh = sensor.capture(scene, seed=7)
        assert _differences(first, again) == [], name                # meta included, exactly
        assert _differences(fresh, again, ignore_timings=True) == [], name
        assert again.truth.surface_id is not None and (name == "ideal" or again.images), name
        assert again.meta.keys() == fresh.meta.keys()
    assert cache.stats["hits"] == 2 and cache.stats["misses"] == 2 and cache.stats["stored"] == 2
    assert cache.info()["entries"] == 2


def test_a_cached_stream_equals_a_fresh_stream_and_resumes(scene, tmp_path):
    cache = FrameCache(tmp_path / "c")
    sensor = ss.make_sensor("d415", **D415_SMALL)
    state = {}
    fresh = [sensor.capture(scene, seed=4 + i, stream=state) for i in range(3)]
    first = cache.stream(scene, sensor, frames=2, seed=4)
    assert cache.stats["misses"] == 2
    longer = cache.stream(scene, sensor, frames=3, seed=4)     # frames 0, 1 cached, 2 needs their state
    assert cache.stats["misses"] == 3
    again = cache.stream(scene, sensor, frames=3, seed=4)
    assert cache.stats["misses"] == 3 and cache.info()["entries"] == 3
    for i in range(3):
        assert _differences(fresh[i], again[i], ignore_timings=True) == [], i
        assert _differences(longer[i], again[i]) == [], i
    for i in range(2):
        assert _differences(first[i], again[i]) == [], i
    assert not np.array_equal(fresh[2].depth_m, sensor.capture(scene, seed=6).depth_m, equal_nan=True), \
        "the stream's third frame should differ from a fresh device's (its temporal filter)"
    # the same stream through the kit's function (no cache) gives the same frames
    plain = stream(scene, "d415", frames=3, seed=4, **D415_SMALL)
    assert all(np.array_equal(p.depth_m, a.depth_m, equal_nan=True) for p, a in zip(plain, again))


def test_a_damaged_entry_is_captured_again(scene, tmp_path):
    cache = FrameCache(tmp_path / "c")
    sensor = ss.make_sensor("ideal", **SMALL)
    good = cache.capture(scene, sensor)
    entry = cache.entries()[0]
    f = entry / "frames" / "000000" / "depth_m.npy"
    f.write_bytes(f.read_bytes()[:-8])
    with pytest.warns(UserWarning, match="damaged"):
        back = cache.capture(scene, sensor)
    assert cache.stats["misses"] == 2 and _differences(good, back, ignore_timings=True) == []
    assert _differences(back, cache.capture(scene, sensor)) == [] and cache.stats["hits"] == 1


def _write_entry(root, frame_file, key, inputs_file, barrier, out):
    """A concurrent writer (another process): store the same frame under the same key at the same moment."""
    import pickle

    frame = pickle.loads(Path(frame_file).read_bytes())
    inputs = json.loads(Path(inputs_file).read_text())
    cache = FrameCache(root)
    barrier.wait(timeout=60)
    got = cache._put(key, frame, lambda: inputs)
    out.put((os.getpid(), float(np.nansum(got.depth_m)), cache.stats["stored"], cache.stats["not_stored"]))


def test_concurrent_writers_of_one_key_leave_one_valid_entry(scene, tmp_path):
    import pickle

    sensor = ss.make_sensor("ideal", **SMALL)
    frame = sensor.capture(scene, seed=0)
    _ = frame.truth.normals_cam, frame.truth.surface_id           # the lazy fields, computed (to pickle them)
    (tmp_path / "frame.pkl").write_bytes(pickle.dumps(frame))
    key = frame_key(scene, sensor, 0, None)
    inputs = json.loads(cache_mod._canonical(cache_mod.key_inputs(scene, sensor, 0, None)))
    (tmp_path / "inputs.json").write_text(json.dumps(inputs))
    root = tmp_path / "c"
    ctx = multiprocessing.get_context("spawn")
    barrier, out = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_write_entry, args=(str(root), str(tmp_path / "frame.pkl"), key,
                                                    str(tmp_path / "inputs.json"), barrier, out)) for _ in range(2)]
    for p in procs:
        p.start()
    results = [out.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    assert sum(r[2] for r in results) == 1, f"exactly one writer's rename wins: {results}"
    assert all(r[3] == 0 for r in results), "the loser keeps the winner's entry, it does not fail"
    cache = FrameCache(root)
    assert [e.name for e in cache.entries()] == [key]
    assert not list((root / ".tmp").iterdir()), "the loser's copy is discarded"
    assert _differences(frame, cache.capture(scene, sensor, seed=0)) == [] and cache.stats["hits"] == 1


# --------------------------------------------------------------------------- info, clear, refusals, CLI


def test_info_and_clear_remove_only_the_entries(scene, tmp_path, capsys):
    root = tmp_path / "c"
    cache = FrameCache(root)
    assert cache.info()["entries"] == 0 and not root.exists()      # nothing made before the first store
    sensor = ss.make_sensor("ideal", **SMALL)
    for seed in (0, 1):
        cache.capture(scene, sensor, seed=seed)
    i = cache.info()
    assert i["entries"] == 2 and i["bytes"] > 0
    assert (root / "CACHEDIR.TAG").read_text().startswith("Signature: 8a477f597d28d172789f06886806bc55")
    # things the cache did not write stay
    (root / "notes.txt").write_text("mine")
    (root / "ab").mkdir(exist_ok=True)
    (root / "ab" / "not-a-key").mkdir()
    assert cli_main(["cache", "info", "--dir", str(root)]) == 0
    assert "2 entries" in capsys.readouterr().out
    assert cli_main(["cache", "clear", "--dir", str(root)]) == 0
    assert "removed 2 entries" in capsys.readouterr().out
    assert cache.info()["entries"] == 0
    assert (root / "notes.txt").read_text() == "mine" and (root / "ab" / "not-a-key").is_dir()
    assert (root / "simsensors-cache.json").is_file() and (root / "CACHEDIR.TAG").is_file()
    cache.capture(scene, sensor, seed=0)                               # still a cache
    assert cache.info()["entries"] == 1


def test_a_directory_that_is_not_a_cache_is_refused_untouched(tmp_path, capsys):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "data.npy").write_bytes(b"x")
    (d / "00").mkdir()
    with pytest.raises(CacheError, match="not a simsensors cache"):
        FrameCache(d)
    for action in ("info", "clear"):
        assert cli_main(["cache", action, "--dir", str(d)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "not a simsensors render cache" in err
    assert cli_main(["cache", "clear", "--dir", str(tmp_path / "absent")]) == 2
    assert "no such directory" in capsys.readouterr().err
    assert sorted(p.name for p in d.iterdir()) == ["00", "data.npy"] and (d / "data.npy").read_bytes() == b"x"


def test_the_cli_default_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("SIMSENSORS_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_mod.default_cache_dir() == tmp_path / "xdg" / "simsensors"
    assert cli_main(["cache", "info"]) == 0
    assert "no render cache" in capsys.readouterr().out and not (tmp_path / "xdg").exists()
    monkeypatch.setenv("SIMSENSORS_CACHE", str(tmp_path / "env"))
    assert cache_mod.default_cache_dir() == tmp_path / "env"
    monkeypatch.setenv("SIMSENSORS_CACHE", "off")
    assert cli_main(["cache", "info"]) == 2
    assert "SIMSENSORS_CACHE=off" in capsys.readouterr().err


# --------------------------------------------------------------------------- assertion helpers


def test_assertion_helpers_pass_on_truth_and_say_what_is_off(scene):
    frame = capture(scene, "ideal", width=160, height=120)
    front = surface_mask(frame, "front")
    r = assert_plane(frame, front)                                       # exact: 1e-4 deg, 1 um
    assert r["angle_deg"] < 1e-4 and abs(r["offset_m"]) < 1e-6
    with pytest.raises(AssertionError) as e:
        assert_plane(frame, frame.truth.instance_id == 1)               # the side faces too
    msg = str(e.value)
    assert "normal: measured" in msg and "expected [-0.500000, 0.000000, -0.866025]" in msg
    assert "deg apart (> tolerance 0.0001 deg)" in msg and "other surfaces" in msg
    with pytest.raises(AssertionError, match="offset: .* off the expected plane"):
        assert_plane(frame, front, {"normal": [-0.5, 0.0, -0.8660254037844387], "offset_m": -0.8648},
                     normal_tol_deg=1.0)
    s = assert_sphere(frame, surface_mask(frame, "sphere"), centre_tol_m=1e-5, radius_tol_m=1e-5)
    assert s["n_points"] >= 4
    with pytest.raises(AssertionError, match=r"radius: measured 15 mm, expected 16 mm"):
        assert_sphere(frame, surface_mask(frame, "sphere"), radius_m=0.016, centre_tol_m=1e-5, radius_tol_m=1e-5)
    assert assert_depth_close(frame)["max_abs_error_m"] == 0.0
    with pytest.raises(ValueError, match="no surface with name 'fornt'"):
        surface_mask(frame, "fornt")
    plain = ss.make_sensor("ideal", width=160, height=120).capture(scene)
    with pytest.raises(ValueError, match="pass the expected values or scene="):
        assert_plane(plain, front)
    assert_plane(plain, front, scene=scene)


def test_assert_depth_close_lists_the_worst_pixels(scene):
    frame = capture(scene, "ideal", **SMALL)
    frame.depth_m[10, 20] += 0.003
    frame.depth_m[11, 21] -= 0.001
    frame.depth_m[24, 32] = np.nan                                     # on the board: a hole
    with pytest.raises(AssertionError) as e:
        assert_depth_close(frame, atol=0.0005)
    msg = str(e.value)
    assert "2 of" in msg and "largest error 3 mm" in msg
    assert msg.index("(20, 10): ") < msg.index("(21, 11): ")
    assert "valid: " in msg and "expected at least 100.00 %" in msg
    assert_depth_close(frame, atol=0.004, min_valid=0.99)


# --------------------------------------------------------------------------- the plugin


def test_importing_the_plugin_loads_no_heavy_dependency():
    code = ("import sys, simsensors.testing.plugin\n"
            "print(','.join(m for m in ['open3d', 'mitsuba', 'drjit', 'cv2', 'matplotlib', 'numba'] "
            "if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ""


_FIXTURE_TESTS = '''
import numpy as np
import pytest

TOML = """
name = "kit_plane"
[[objects]]
kind = "board"
size_m = [2.0, 1.5, 0.02]
position_m = [0.0, 0.0, 1.01]
"""


def test_scene(ss_scene):
    assert ss_scene(TOML).name == "kit_plane" and ss_scene("board_demo").name == "board_demo"
    assert ss_scene(ss_scene(TOML)).name == "kit_plane"


def test_capture(ss_capture):
    f = ss_capture(TOML, "ideal", width=32, height=24)
    assert f.depth_m.shape == (24, 32) and abs(float(np.nanmean(f.depth_m)) - 1.0) < 1e-6


def test_stream(ss_stream):
    fs = ss_stream("board_demo", "ideal", frames=2, seed=3, width=32, height=24)
    assert [f.seed for f in fs] == [3, 4]


def test_cache(ss_cache, pytestconfig):
    print("CACHE", None if ss_cache is None else ss_cache.root)
'''


def test_plugin_fixtures_and_the_cache_options(pytester, tmp_path, monkeypatch):
    monkeypatch.delenv("SIMSENSORS_CACHE", raising=False)
    pytester.makepyfile(test_kit=_FIXTURE_TESTS)
    c = tmp_path / "cache"
    r = pytester.runpytest("-s", "--simsensors-cache", str(c))
    r.assert_outcomes(passed=4)
    r.stdout.fnmatch_lines([f"*CACHE {c}", "simsensors render cache * 0 hit(s), 3 miss(es), 3 stored"])
    r = pytester.runpytest("-s", "--simsensors-cache", str(c))
    r.assert_outcomes(passed=4)
    r.stdout.fnmatch_lines(["simsensors render cache * 3 hit(s), 0 miss(es), 0 stored"])
    r = pytester.runpytest("-s", "--simsensors-no-cache")
    r.assert_outcomes(passed=4)
    r.stdout.fnmatch_lines(["*CACHE None"])
    monkeypatch.setenv("SIMSENSORS_CACHE", "off")
    r = pytester.runpytest("-s")
    r.stdout.fnmatch_lines(["*CACHE None"])
    monkeypatch.setenv("SIMSENSORS_CACHE", str(tmp_path / "env"))
    r = pytester.runpytest("-s", "-k", "capture or cache")
    r.stdout.fnmatch_lines([f"*CACHE {tmp_path / 'env'}"])
    assert FrameCache(tmp_path / "env").info()["entries"] == 1
    monkeypatch.delenv("SIMSENSORS_CACHE")
    r = pytester.runpytest("-s", "-k", "cache")                         # the default: pytest's cache directory
    r.stdout.fnmatch_lines([f"*CACHE {pytester.path / '.pytest_cache' / 'd' / 'simsensors'}"])
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "keep.txt").write_text("x")
    r = pytester.runpytest("--simsensors-cache", str(tmp_path / "mine"))
    assert r.ret == pytest.ExitCode.USAGE_ERROR
    r.stderr.fnmatch_lines(["*not a simsensors cache*refusing to use it*"])
    assert [p.name for p in (tmp_path / "mine").iterdir()] == ["keep.txt"]


def test_a_missing_sensor_skips_with_the_reason(pytester, monkeypatch):
    monkeypatch.setitem(sensors_mod._REGISTRY, "kit_broken", "no_such_module_for_the_kit:Broken")
    pytester.makepyfile(test_skip='''
import pytest


@pytest.mark.ss_sensor("kit_broken")
def test_marked():
    raise AssertionError("runs only where the sensor loads")


def test_fixture(ss_capture):
    ss_capture("board_demo", "kit_broken")


@pytest.mark.ss_sensor("kit_brokn")
def test_typo():
    pass
''')
    r = pytester.runpytest("-rs", "--simsensors-no-cache")
    r.assert_outcomes(skipped=2, errors=1)
    r.stdout.fnmatch_lines(["*SKIPPED*no_such_module_for_the_kit*", "*SKIPPED*no_such_module_for_the_kit*"])
    r.stdout.fnmatch_lines(["*unknown sensor 'kit_brokn'*did you mean*"])


def test_the_docs_worked_example_is_the_test_file_ci_runs():
    """docs/testing.md's example is tests/test_user_kit_example.py, line for line, and 20 lines or fewer."""
    doc = (ROOT / "docs" / "testing.md").read_text(encoding="utf-8")
    start = doc.index("```python\n", doc.index("## A worked example")) + len("```python\n")
    block = doc[start:doc.index("```", start)]
    example = (ROOT / "tests" / "test_user_kit_example.py").read_text(encoding="utf-8")
    assert block == example
    assert len(example.splitlines()) <= 20


def test_assert_depth_close_defaults_to_the_sensor_s_error_band(ss_capture):
    """Exact for the ideal sensor; for the D415 |bias| + 4 sigma of its band at the region's depth, and the
    message names where the tolerance came from."""
    import numpy as np
    import simsensors as ss
    from simsensors.testing import assert_depth_close
    scene = ss.load_scene("board_demo")
    ideal = ss.make_sensor("ideal", width=64, height=48).capture(scene)
    assert assert_depth_close(ideal)["tolerance"]["atol_m"] == 1e-6
    f = ss_capture(scene, "d415")                       # the full-size D415 frame, from the render cache on reruns
    board = f.surface_mask(1005, erode_px=3)            # board_demo's board front face, 1.0 m away
    res = assert_depth_close(f, region=board)
    assert 0 < res["outlier_share"] <= 0.01             # heavier tails than a Gaussian: a few beyond 4 sigma
    band = ss.make_sensor("d415").expected_error(float(np.median(f.truth.depth_m[board])))
    assert res["tolerance"]["atol_m"] == pytest.approx(abs(band["bias_m"]) + 4 * band["sigma_m"])
    assert "error band" in res["tolerance"]["from"]
    f.depth_m[board] += 0.05                            # 5 cm off: far outside the band
    with pytest.raises(AssertionError, match="error band"):
        assert_depth_close(f, region=board)


def test_a_material_the_scene_does_not_use_leaves_its_key_alone():
    """Registering a material elsewhere (a test, a user's module) changes a key only if it moves the ids of the
    materials the scene uses."""
    from simsensors.dataset.cache import frame_key
    from simsensors.scene import materials as M
    scene = ss.load_scene("board_demo")
    ideal = ss.make_sensor("ideal", width=32, height=24)
    before = frame_key(scene, ideal)
    name = "zz_kit_unused_material"                    # sorts after every built-in: no id moves
    M.register_material(dataclasses.replace(M.get_material("matte_white"), name=name))
    try:
        assert frame_key(scene, ideal) == before
    finally:
        M._REGISTRY.pop(name, None)
