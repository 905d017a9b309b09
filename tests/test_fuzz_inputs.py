"""Property-based sweep of scene files and sensor parameters through ``simsensors render`` (issue 28).

The rule for every input: ``render`` either exits 0 with a dataset that opens and holds the frames asked for,
or exits 2 with exactly one line on stderr (``simsensors: error: ...``) and nothing written (the output
directory never made); never an exception, never exit 1. Hypothesis draws the inputs with fixed settings
(``derandomize=True``: the same inputs on every run), the command runs in this process at tiny image sizes.

Scenes: random object kinds (and unknown ones), sizes (0, negative, NaN, infinite, huge), positions, rotations,
materials, lights, cameras, trajectories (matrices and arcs) and mesh files with bad content (NaN, infinite and
1e30 vertices, faces past the end, degenerate triangles, a compressed file expanding past the budget, a file that
is not a mesh, a directory, a missing file). Sensor parameters: every sensor, its numeric, boolean and string
fields and unknown names, with values of the wrong type, out of range and huge, as ``--param KEY=VALUE``.

Each test prints what it tried (``pytest -s`` shows it): inputs, how many kept the rule, exits 0 and 2.
"""
from __future__ import annotations

import bz2
import contextlib
import dataclasses
import io
import json
import math
import signal
import tempfile
import warnings
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import simsensors as ss
from simsensors.cli import main
from simsensors.scene import mesh_files
from simsensors.scene.objects import object_class, object_kinds
from simsensors.scene.scene import LIGHT_KINDS
from simsensors.sensors import sensor_class

#: the default run: about 40 s on 2 cores for both sweeps; the slow run takes ten times as many
N_SCENES, N_PARAMS = 300, 500
SLOW_FACTOR = 10
#: one input may take this long (tiny images render in well under a second); longer counts as broken
PER_INPUT_S = 60

SETTINGS = dict(derandomize=True, deadline=None, database=None, print_blob=False,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])

NAN, INF = float("nan"), float("inf")
SPECIAL = [0, 0.0, -1, -0.5, 1e-7, 1e-6, 0.001, 0.5, 1, 2.5, 90, 1e5, 1e5 + 1, 1e9, 1e30, -1e30, 1e300, NAN, INF,
           -INF, 2 ** 63, -2 ** 63, 10 ** 400, True, "1", "x", None]

# --------------------------------------------------------------------------------------------------------
# TOML text of a plain value (inline tables and arrays, every key quoted)


def toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml(x)}" for k, x in v.items()) + "}"
    return json.dumps(str(v))          # None and anything else: a string (TOML has no null)


def toml_document(d: dict) -> str:
    return "".join(f"{json.dumps(str(k))} = {toml(v)}\n" for k, v in d.items())


# --------------------------------------------------------------------------------------------------------
# strategies

texts = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=4)
numbers = st.one_of(st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True),
                    st.integers(-10 ** 6, 10 ** 6), st.floats(-5.0, 5.0))
#: a value for any field: numbers (0, negative, NaN, infinite, huge), vectors of them, strings, tables
anything = st.one_of(numbers, numbers, st.lists(numbers, max_size=5), st.lists(numbers, min_size=3, max_size=3),
                     texts, st.booleans(), st.dictionaries(texts, numbers, max_size=2),
                     st.lists(st.lists(numbers, min_size=4, max_size=4), min_size=1, max_size=2))
unit = st.floats(-0.5, 0.5)
front = st.tuples(unit, unit, st.floats(0.5, 3.5)).map(list)          # in front of the camera at the origin
size = st.lists(st.floats(0.005, 1.0), min_size=3, max_size=3)

MESHES = ["tet.ply", "pedal_reference.ply", "nan.ply", "inf.ply", "huge.ply", "pastend.ply", "negative.ply",
          "flat.ply", "nofaces.ply", "bomb.ply.bz2", "junk.ply", "junk.ply.gz", "missing.ply", "adir.ply",
          "tet.ply.gz", "tet.zip", "noformat.bz2"]


def object_fields(kind) -> list[str]:
    try:
        cls = object_class(kind)
    except (KeyError, TypeError):
        return []
    return [f.name for f in dataclasses.fields(cls) if f.name not in ("instance_id", "part_ids")]


@st.composite
def good_object(draw):
    """A valid object of any kind in front of the camera (a mesh may name a broken file)."""
    kind = draw(st.sampled_from(object_kinds()))
    obj = {"kind": kind, "position_m": draw(front),
           "material": draw(st.sampled_from(ss.scene.list_materials()))}
    if kind in ("box", "board"):
        obj["size_m"] = draw(size)
        obj["rotation_deg"] = draw(st.lists(st.floats(-60, 60), min_size=3, max_size=3))
    elif kind == "sphere":
        obj["radius_m"] = draw(st.floats(0.005, 0.3))
    elif kind == "mesh":
        obj["path"] = draw(st.sampled_from(MESHES))
        obj["scale"] = draw(st.sampled_from([1.0, 1.0, 0.5, 3.0]))
    else:
        obj.pop("material")                       # the artefacts take their own materials
    return obj


@st.composite
def good_light(draw):
    kind = draw(st.sampled_from(LIGHT_KINDS))
    d = {"kind": kind}
    if kind == "constant":
        d["radiance"] = draw(st.floats(0.0, 1.0))
    else:
        d["position_m"] = [draw(unit), -1.0, 0.0]
        if kind == "spot" or kind == "area":
            d["look_at_m"] = [0.0, 0.0, 1.5]
        if kind != "area":
            d["intensity_w_sr"] = draw(st.floats(0.0, 2.0))
    return d


@st.composite
def good_trajectory(draw):
    if draw(st.booleans()):
        t = draw(st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3))
        T = [[1.0, 0.0, 0.0, t[0]], [0.0, 1.0, 0.0, t[1]], [0.0, 0.0, 1.0, t[2]], [0.0, 0.0, 0.0, 1.0]]
        return {"poses_T_world_cam": [T] * draw(st.integers(1, 3))}
    return {"kind": "arc", "centre_m": [0.0, 0.0, 2.0], "radius_m": draw(st.floats(0.5, 1.5)),
            "n_poses": draw(st.integers(1, 3))}


@st.composite
def scene_document(draw):
    """A valid scene, then up to three of its fields (or new ones) replaced by anything."""
    d = {"name": "fuzz", "objects": draw(st.lists(good_object(), max_size=3))}
    if draw(st.booleans()):
        d["camera"] = {"position_m": [0.0, 0.0, 0.0], "look_at_m": [0.0, 0.0, 1.0], "up": [0.0, -1.0, 0.0]}
    if draw(st.booleans()):
        d["lights"] = draw(st.lists(good_light(), max_size=2))
    if draw(st.integers(0, 3)) == 0:
        d["trajectory"] = draw(good_trajectory())
    for _ in range(draw(st.sampled_from([0, 1, 1, 1, 2, 3]))):
        where = draw(st.sampled_from(["top", "object", "object", "object", "camera", "light", "trajectory"]))
        value = draw(anything)
        if where == "top":
            d[draw(st.sampled_from(["name", "objects", "lights", "camera", "trajectory", "meta", "bogus"]))] = value
        elif where == "object" and isinstance(d.get("objects"), list) and d["objects"]:
            o = d["objects"][draw(st.integers(0, len(d["objects"]) - 1))]
            if not isinstance(o, dict):
                continue
            names = object_fields(o.get("kind")) + ["kind", "position_m", "rotation_deg", "bogus"]
            field = draw(st.sampled_from(names))
            o[field] = (draw(st.one_of(st.sampled_from(MESHES + ["cone", ""]), anything))
                        if field in ("path", "kind") else value)
        elif where == "camera" and isinstance(d.get("camera"), dict):
            d["camera"][draw(st.sampled_from(["position_m", "look_at_m", "up", "fov"]))] = value
        elif where == "light" and isinstance(d.get("lights"), list) and d["lights"]:
            li = d["lights"][draw(st.integers(0, len(d["lights"]) - 1))]
            if not isinstance(li, dict):
                continue
            li[draw(st.sampled_from(["kind", "position_m", "look_at_m", "intensity_w_sr", "radiance",
                                     "cutoff_deg", "size_m", "nir_fraction", "colour"]))] = value
        elif where == "trajectory" and isinstance(d.get("trajectory"), dict):
            tr = d["trajectory"]
            poses = tr.get("poses_T_world_cam")
            if isinstance(poses, list) and poses and isinstance(poses[0], list) and len(poses[0]) == 4 \
                    and all(isinstance(r, list) and len(r) == 4 for r in poses[0]) and draw(st.booleans()):
                T = [list(r) for r in tr["poses_T_world_cam"][0]]
                T[draw(st.integers(0, 3))][draw(st.integers(0, 3))] = draw(numbers)
                tr["poses_T_world_cam"] = [T] + tr["poses_T_world_cam"][1:]
            else:
                tr[draw(st.sampled_from(["kind", "centre_m", "radius_m", "n_poses", "start_deg", "end_deg",
                                         "elevation_deg", "poses_T_world_cam"]))] = value
    return d


# --------------------------------------------------------------------------------------------------------
# files the scenes refer to


def _ply(verts, faces) -> str:
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(verts)}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    return (head + "".join(" ".join(str(c) for c in v) + "\n" for v in verts)
            + "".join(f"3 {a} {b} {c}\n" for a, b, c in faces))


@pytest.fixture(scope="module")
def mesh_dir(tmp_path_factory):
    return make_mesh_files(tmp_path_factory.mktemp("fuzz_meshes"))


def make_mesh_files(d: Path) -> Path:
    """The mesh files the scenes may name, good and bad, in ``d``."""
    import zipfile
    tet = [(0, 0, 0), (0.1, 0, 0), (0, 0.1, 0), (0, 0, 0.1)]
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    (d / "tet.ply").write_text(_ply(tet, faces))
    (d / "nan.ply").write_text(_ply([tet[0], ("nan", 0, 0)] + tet[2:], faces))
    (d / "inf.ply").write_text(_ply([tet[0], tet[1], (0, "-inf", 0), tet[3]], faces))
    (d / "huge.ply").write_text(_ply([tet[0], (1e30, 0, 0)] + tet[2:], faces))
    (d / "pastend.ply").write_text(_ply(tet, faces[:3] + [(1, 2, 4)]))
    (d / "negative.ply").write_text(_ply(tet, faces[:3] + [(1, -2, 3)]))
    (d / "flat.ply").write_text(_ply([(0, 0, 0), (0.1, 0, 0), (0.2, 0, 0), (0.3, 0, 0)], faces))
    (d / "nofaces.ply").write_text(_ply(tet, []))
    (d / "junk.ply").write_bytes(b"\x00\x01 not a mesh")
    (d / "junk.ply.gz").write_bytes(b"\x1f\x8b not gzip")
    (d / "adir.ply").mkdir()
    (d / "tet.ply.gz").write_bytes(__import__("gzip").compress((d / "tet.ply").read_bytes()))
    with zipfile.ZipFile(d / "tet.zip", "w") as z:
        z.writestr("tet.ply", (d / "tet.ply").read_bytes())
    (d / "noformat.bz2").write_bytes(bz2.compress((d / "tet.ply").read_bytes()))
    # a kB-sized file expanding past the budget (made 4 MiB for the sweep; the real 256 MiB one is in
    # tests/test_input_safety.py)
    (d / "bomb.ply.bz2").write_bytes(bz2.compress(b"ply\n") + bz2.compress(bytes(2 ** 21)) * 3)
    return d


# --------------------------------------------------------------------------------------------------------
# the rule


class _Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise _Timeout(f"an input took more than {PER_INPUT_S} s")


def run_render(args: list[str], out: Path) -> tuple[int, list[str], str]:
    """``simsensors render ARGS --out OUT --quiet`` in this process: (exit code, stderr lines, stdout). Python
    warnings count as the stderr lines they would print outside pytest."""
    err, std = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(PER_INPUT_S)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std), \
                warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            rc = main(["render", *args, "--out", str(out), "--quiet"])
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    lines = [f"warning: {w.category.__name__}: {w.message}" for w in caught]
    return rc, lines + err.getvalue().strip().splitlines(), std.getvalue()


def check_rule(args: list[str], out: Path, frames: int, shape: tuple | None, counts: Counter, what: str) -> None:
    counts["inputs"] += 1
    rc, lines, _ = run_render(args, out)
    counts[f"exit {rc}"] += 1
    if rc == 0:
        counts["warned"] += any(x.startswith("warning: ") for x in lines)
        ds = ss.open_dataset(out)
        assert len(ds) == frames, (what, len(ds), frames)
        f = ds[0]
        if shape is not None:
            assert f.depth_m.shape == shape, (what, f.depth_m.shape)
    else:
        assert rc == 2, (what, rc, lines)
        assert len(lines) == 1 and lines[0].startswith("simsensors: error: ") and len(lines[0]) > 20, (what, lines)
        assert not out.exists(), (what, sorted(p.name for p in out.iterdir()))
    counts["kept the rule"] += 1


def _report(name: str, counts: Counter) -> None:
    print(f"\nfuzz {name}: {counts['inputs']} inputs tried, {counts['kept the rule']} kept the rule "
          f"(exit 0: {counts['exit 0']}, exit 2: {counts['exit 2']}, other: "
          f"{counts['inputs'] - counts['exit 0'] - counts['exit 2']}; exits 0 that printed a Python warning: "
          f"{counts['warned']})")


# --------------------------------------------------------------------------------------------------------
# scenes


def _scene_sweep(mesh_dir, monkeypatch, n: int) -> Counter:
    monkeypatch.setattr(mesh_files, "MAX_MESH_FILE_BYTES", 2 ** 22)     # the bomb expands to 6 MiB
    counts = Counter()

    @settings(max_examples=n, **SETTINGS)
    @given(doc=scene_document(), frames=st.sampled_from([1, 1, 1, 2]))
    def prop(doc, frames):
        text = toml_document(doc)
        with tempfile.TemporaryDirectory(dir=mesh_dir) as tmp:
            scene = Path(tmp) / "scene.toml"
            scene.write_text(text, encoding="utf-8")
            for m in MESHES:                      # the scene's mesh paths are relative to its own folder
                src = mesh_dir / m
                if src.exists():
                    (Path(tmp) / m).symlink_to(src)
            (Path(tmp) / "pedal_reference.ply").unlink(missing_ok=True)   # found in artefacts/ instead
            check_rule([str(scene), "--sensor", "ideal", "--param", "width=16", "--param", "height=12",
                        "--frames", str(frames)], Path(tmp) / "out", frames, (12, 16), counts, text)

    prop()
    return counts


def test_fuzz_scene_files_keep_the_rule(mesh_dir, monkeypatch):
    counts = _scene_sweep(mesh_dir, monkeypatch, N_SCENES)
    _report("scene files", counts)
    assert counts["inputs"] == counts["kept the rule"] > 0
    assert counts["exit 0"] > 0 and counts["exit 2"] > 0


@pytest.mark.slow
def test_fuzz_scene_files_keep_the_rule_large(mesh_dir, monkeypatch):
    counts = _scene_sweep(mesh_dir, monkeypatch, N_SCENES * SLOW_FACTOR)
    _report("scene files (large)", counts)
    assert counts["inputs"] == counts["kept the rule"] > 0


# --------------------------------------------------------------------------------------------------------
# sensor parameters

#: a small, valid configuration of each sensor: what the fuzzed parameters are laid over
TINY = {"ideal": dict(width=16, height=12), "basler_tof": dict(width=16, height=12),
        "d415": dict(width=64, height=36, num_disparities=16, rgb_width=64, rgb_height=36),
        "oak_d_lite": dict(width=64, height=48, num_disparities=16, rgb_width=64, rgb_height=48),
        "xtion": dict(width=64, height=48),
        "pepper_xtion": dict(width=64, height=48, fx=52.5, fy=52.5, cx=31.5, cy=23.5),
        "monocular": dict(width=16, height=12)}

VALUE_TEXTS = ["NaN", "Infinity", "-Infinity", "1e400", "-1e400", "0", "-1", "-0.5", "0.5", "1", "2", "3", "7",
               "100", "1e9", "1e30", "-1e30", "99999999999999999999", "2.5", "true", "false", "null", '"abc"', "abc",
               "", "[]", "[1, 2, 3]", "[0.1, 0.2]", '{"a": 1}', "16385", "1025", "100000", "1" + "0" * 400]


def param_fields(name: str) -> list:
    return list(dataclasses.fields(sensor_class(name).Params))


def _scaled(default, k):
    """``default`` scaled by ``k``, of the default's type (JSON text), or None where that means nothing."""
    if isinstance(default, bool) or not isinstance(default, (int, float)):
        return None
    v = default * k
    if isinstance(default, int):
        return str(int(v)) if math.isfinite(v) and abs(v) < 1e18 else None
    return json.dumps(float(v))


@st.composite
def param_value(draw, f):
    """Text for ``--param NAME=TEXT``: the default scaled (0, 1/2, 2, 10, 1000, a million times: in range or
    out of it, small or huge), the other truth value, another string, or anything at all."""
    d = f.default
    if draw(st.integers(0, 4)) < 2:
        if isinstance(d, bool):
            return "false" if d else "true"
        if isinstance(d, str):
            return json.dumps(draw(st.sampled_from([d, "bogus", d.upper()])))
        text = _scaled(d, draw(st.sampled_from([0, 0.5, 2, 10, 1000, 1e6, -1])))
        if text is not None:
            return text
        if isinstance(d, tuple):
            return json.dumps([x * draw(st.sampled_from([0, 0.5, 2, 1e6, -1])) for x in d])
    return draw(st.one_of(st.sampled_from(VALUE_TEXTS), st.integers(-10 ** 12, 10 ** 12).map(str),
                          st.floats(allow_nan=False, allow_infinity=False).map(repr)))


@st.composite
def sensor_params(draw):
    name = draw(st.sampled_from(sorted(TINY)))
    fields = param_fields(name)
    items = {k: json.dumps(v) for k, v in TINY[name].items()}
    for f in draw(st.lists(st.sampled_from(fields), min_size=1, max_size=3, unique_by=lambda f: f.name)):
        items[f.name] = draw(param_value(f))
    if draw(st.integers(0, 9)) == 0:
        items["bogus_param"] = "1"
    preset = draw(st.one_of(st.none(), st.none(), st.sampled_from(sorted(sensor_class(name).presets) + ["nope"])))
    return name, preset, items


def _param_sweep(n: int) -> Counter:
    counts = Counter()

    @settings(max_examples=n, **SETTINGS)
    @given(choice=sensor_params())
    def prop(choice):
        name, preset, items = choice
        args = ["board_demo", "--sensor", name] + (["--preset", preset] if preset else [])
        for k, v in items.items():
            args += ["--param", f"{k}={v}"]
        with tempfile.TemporaryDirectory() as tmp:
            check_rule(args, Path(tmp) / "out", 1, None, counts, " ".join(args))

    prop()
    return counts


def test_fuzz_sensor_parameters_keep_the_rule():
    counts = _param_sweep(N_PARAMS)
    _report("sensor parameters", counts)
    assert counts["inputs"] == counts["kept the rule"] > 0
    assert counts["exit 0"] > 0 and counts["exit 2"] > 0


@pytest.mark.slow
def test_fuzz_sensor_parameters_keep_the_rule_large():
    counts = _param_sweep(N_PARAMS * SLOW_FACTOR)
    _report("sensor parameters (large)", counts)
    assert counts["inputs"] == counts["kept the rule"] > 0
