"""The recipes of ``docs/recipes.md`` run as written, and their results hold against the truth.

The blocks marked ``<!-- run -->`` are executed in order, in one fresh module namespace, in an empty working
directory (as a reader pasting them one after the other would). The TSDF recipe's meshes are then scored
against the truth meshes of the dataset it wrote, independently of the recipe's own check. The Open3D
behaviours the recipe documents (an empty ``ScalableTSDFVolume``, the half-pixel shift of ``VoxelBlockGrid``)
are tested too, so a new Open3D that changes them fails here and the page gets updated.
"""
from __future__ import annotations

import importlib.machinery
import os
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from simsensors.dataset import open_dataset
from simsensors.geometry import backproject, transform_points
from simsensors.metrology.measures import point_to_mesh_distance

DOC = Path(__file__).resolve().parents[1] / "docs" / "recipes.md"
MARK = "<!-- run -->"

o3d = pytest.importorskip("open3d")


def runnable_blocks(text: str) -> list[tuple[int, str]]:
    """``(line of the opening fence, code)`` of every ```python block directly after a ``<!-- run -->`` line."""
    lines = text.splitlines()
    out = []
    for i, line in enumerate(lines):
        if line.strip() != MARK:
            continue
        assert i + 1 < len(lines) and lines[i + 1].strip() == "```python", \
            f"{DOC.name}:{i + 1}: {MARK} must be followed directly by a ```python fence"
        k = i + 2
        while k < len(lines) and lines[k].strip() != "```":
            k += 1
        assert k < len(lines), f"{DOC.name}:{i + 2}: unclosed ```python block"
        out.append((i + 2, "\n".join(lines[i + 2:k]) + "\n"))
    return out


def _truth_mesh(ds):
    """All truth meshes of the dataset in the world frame: (V, 3), (F, 3)."""
    vs, fs, n = [], [], 0
    for m in ds.models:
        v, f = ds.model_mesh(m["instance_id"])
        T = np.asarray(m["T_world_model"], dtype=np.float64)
        vs.append(v @ T[:3, :3].T + T[:3, 3])
        fs.append(f + n)
        n += len(v)
    return np.vstack(vs), np.vstack(fs)


@pytest.fixture(scope="module")
def recipe(tmp_path_factory):
    """The namespace after running every runnable block of docs/recipes.md."""
    blocks = runnable_blocks(DOC.read_text(encoding="utf-8"))
    assert len(blocks) >= 4, f"expected the 4 runnable blocks of the TSDF recipe, found {len(blocks)}"
    work = tmp_path_factory.mktemp("recipe")
    name = "simsensors_recipes_doc"
    mod = types.ModuleType(name)
    mod.__spec__ = importlib.machinery.ModuleSpec(name, None)
    sys.modules[name] = mod
    old = Path.cwd()
    try:
        os.chdir(work)
        for line, code in blocks:
            mod.__file__ = f"{DOC}:{line}"
            exec(compile(code, f"{DOC.name}:{line}", "exec"), mod.__dict__)
    finally:
        os.chdir(old)
        sys.modules.pop(name, None)
    ns = dict(mod.__dict__)
    ns["_work"] = work
    ns["ds"] = open_dataset(work / ns["ds"].path)     # the recipe opened it by a path relative to its directory
    return ns


def _scores(ns, vertices):
    """Accuracy (mesh vertices -> truth surface) and completeness (the truth surface the frames saw within
    DEPTH_MAX_M -> the mesh), metres."""
    ds = ns["ds"]
    tv, tf = _truth_mesh(ds)
    acc = point_to_mesh_distance(vertices, tv, tf)
    seen = []
    for f in ds:
        td = f.truth.depth_m
        # the truth points of pixels seen with depth inside the fused range (truth.depth_m is exact)
        p = backproject(np.where(td <= ns["DEPTH_MAX_M"], td, np.nan), f.intrinsics)
        seen.append(transform_points(f.T_world_cam, p))
    return acc, np.vstack(seen)


def test_the_recipe_wrote_its_dataset_and_mesh(recipe):
    work = recipe["_work"]
    assert (work / "pedal_ds" / "manifest.json").is_file()
    assert (work / "pedal_tsdf.ply").is_file()
    assert len(recipe["ds"]) == 8
    assert [m["kind"] for m in recipe["ds"].models] == ["pedal", "box", "box"]


def _completeness(mesh, seen):
    """Distance of each truth point the frames saw to the fused mesh, metres."""
    tv = np.asarray(mesh.vertices, dtype=np.float64)
    tf = np.asarray(mesh.triangles, dtype=np.int64)
    return point_to_mesh_distance(seen, tv, tf)


@pytest.mark.parametrize("which", ["mesh", "mesh_uniform"])
def test_fused_mesh_matches_the_truth_surface(recipe, which):
    """Ideal depth (exact at pixel centres) fused with exact poses: the mesh lies on the truth surface.

    Tolerances, with 4 mm voxels at 160 x 120 px (a pixel is 3.6 mm at 0.5 m): the mean vertex distance to the
    truth below 0.4 mm, a tenth of a voxel, and its 95th percentile below 1.5 mm. What remains with exact depth
    and poses is the TSDF's own error (a projective, not Euclidean, distance interpolated linearly between
    voxels, and the spurious surface a projective TSDF grows at depth edges, which the maximum shows):
    measured 0.13 mm (VoxelBlockGrid) and 0.23 mm (uniform) mean, 0.5 and 0.8 mm at the 95th percentile.
    Each convention error the recipe guards against is larger (test_conventions_table_of_the_recipe): the
    half-pixel shift about 1.1 mm, the wrong extrinsic about 100 mm. Completeness: the truth surface the
    frames saw within DEPTH_MAX_M lies near the mesh, median below 0.4 mm and 90th percentile below 1.5 mm
    (measured 0.10 / 0.36 mm and 0.07 / 0.28 mm; the image borders, seen by few frames, pull the tail)."""
    mesh = recipe[which]
    v = np.asarray(mesh.vertices, dtype=np.float64)
    assert len(v) > 10_000, f"{which}: only {len(v)} vertices"
    acc, seen = _scores(recipe, v)
    comp = _completeness(mesh, seen)
    print(f"{which}: {len(v)} vertices, accuracy mean {1e3 * acc.mean():.3f} mm, p95 "
          f"{1e3 * np.percentile(acc, 95):.3f} mm, max {1e3 * acc.max():.3f} mm; completeness over {len(seen)} "
          f"truth points: median {1e3 * np.median(comp):.3f} mm, p90 {1e3 * np.percentile(comp, 90):.3f} mm")
    assert acc.mean() < 0.4e-3
    assert np.percentile(acc, 95) < 1.5e-3
    assert np.median(comp) < 0.4e-3
    assert np.percentile(comp, 90) < 1.5e-3


def test_the_recipes_own_check_runs(recipe):
    d = recipe["d"]
    assert d.shape == (len(recipe["mesh"].vertices),) and d.mean() < 0.4e-3


def test_scalable_tsdf_volume_stays_empty_in_this_open3d():
    """What docs/recipes.md reports: the legacy ScalableTSDFVolume integrates nothing, even Open3D's textbook
    input (a plane at 1000 mm, uint16, depth_scale 1000, identity pose), while the uniform volume extracts it.
    If this fails, Open3D fixed it: update the table in docs/recipes.md."""
    W, H = 64, 48
    intr = o3d.camera.PinholeCameraIntrinsic(W, H, 50.0, 50.0, 31.5, 23.5)
    rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
        o3d.geometry.Image(np.zeros((H, W, 3), np.uint8)), o3d.geometry.Image(np.full((H, W), 1000, np.uint16)),
        depth_scale=1000.0, depth_trunc=3.0, convert_rgb_to_intensity=False)
    NoColor = o3d.pipelines.integration.TSDFVolumeColorType.NoColor
    scalable = o3d.pipelines.integration.ScalableTSDFVolume(voxel_length=0.01, sdf_trunc=0.04, color_type=NoColor)
    scalable.integrate(rgbd, intr, np.eye(4))
    uniform = o3d.pipelines.integration.UniformTSDFVolume(length=1.28, resolution=128, sdf_trunc=0.04,
                                                          color_type=NoColor, origin=[-0.64, -0.64, 0.4])
    uniform.integrate(rgbd, intr, np.eye(4))
    assert len(uniform.extract_triangle_mesh().vertices) > 1000
    assert len(scalable.extract_voxel_point_cloud().points) == 0, \
        f"ScalableTSDFVolume works in Open3D {o3d.__version__}: update docs/recipes.md"
    assert len(scalable.extract_triangle_mesh().vertices) == 0


def _fuse_vbg(ns, *, shift_px=0.5, extrinsic="inverse", depth="depth_m", depth_scale=1.0, trunc=None):
    """The recipe's VoxelBlockGrid fusion with one convention changed; the mesh vertices (V, 3)."""
    ds = ns["ds"]
    trunc = ns["TRUNC_VOXELS"] if trunc is None else trunc
    vbg = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight"), attr_dtypes=(o3d.core.float32, o3d.core.float32), attr_channels=(1, 1),
        voxel_size=ns["VOXEL_M"], block_resolution=8, block_count=20000, device=o3d.core.Device("CPU:0"))
    for i, f in enumerate(ds):
        K = f.intrinsics.K.copy()
        K[0, 2] += shift_px
        K[1, 2] += shift_px
        K = o3d.core.Tensor(K, o3d.core.float64)
        E = o3d.core.Tensor(np.linalg.inv(f.T_world_cam) if extrinsic == "inverse" else f.T_world_cam,
                            o3d.core.float64)
        if depth == "depth_m":
            d = o3d.t.geometry.Image(o3d.core.Tensor(np.nan_to_num(f.depth_m, nan=0.0)))
        else:
            d = o3d.t.io.read_image(str(ds.path / "frames" / f"{i:06d}" / "depth.png"))
        b = vbg.compute_unique_block_coordinates(d, K, E, depth_scale, ns["DEPTH_MAX_M"], trunc)
        vbg.integrate(b, d, K, E, depth_scale, ns["DEPTH_MAX_M"], trunc)
    return vbg.extract_triangle_mesh().vertex.positions.numpy().astype(np.float64)


def _fuse_uniform(ns, *, shift_px=0.0, extrinsic="inverse"):
    """The recipe's UniformTSDFVolume fusion with one convention changed; the mesh vertices (V, 3)."""
    ds, vox, trunc = ns["ds"], ns["VOXEL_M"], ns["TRUNC_VOXELS"]
    lo, length = ns["lo"], ns["length"]
    volume = o3d.pipelines.integration.UniformTSDFVolume(
        length=length, resolution=int(np.ceil(length / vox)), sdf_trunc=trunc * vox,
        color_type=o3d.pipelines.integration.TSDFVolumeColorType.NoColor, origin=lo)
    for f in ds:
        K = f.intrinsics
        depth = np.nan_to_num(f.depth_m, nan=0.0)
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.zeros(depth.shape + (3,), np.uint8)), o3d.geometry.Image(depth),
            depth_scale=1.0, depth_trunc=ns["DEPTH_MAX_M"], convert_rgb_to_intensity=False)
        intr = o3d.camera.PinholeCameraIntrinsic(K.width, K.height, K.fx, K.fy, K.cx + shift_px, K.cy + shift_px)
        volume.integrate(rgbd, intr, np.linalg.inv(f.T_world_cam) if extrinsic == "inverse" else f.T_world_cam)
    return np.asarray(volume.extract_triangle_mesh().vertices, dtype=np.float64)


# (volume, the convention changed, expected: the mean vertex distance to the truth (low, high) in mm, the error
# raised, or ("fewer vertices than", n): almost nothing extracted (an empty grid raises, counted as 0))
CONVENTIONS = [
    ("vbg", {}, (0.0, 0.4)),                                            # the recipe
    ("vbg", {"shift_px": 0.0}, (0.7, 1.5)),                             # no half-pixel shift
    ("vbg", {"extrinsic": "T_world_cam"}, (50.0, 500.0)),               # camera-to-world passed as the extrinsic
    ("vbg", {"depth": "depth.png", "depth_scale": 5000.0}, (0.0, 0.4)),  # the PNG with its scale: as the recipe
    ("vbg", {"depth_scale": 1000.0}, "Tensor has shape {0}"),           # float metres, Open3D's default scale
    ("vbg", {"depth": "depth.png", "depth_scale": 1000.0}, "No block is touched"),  # PNG, default scale
    ("vbg", {"trunc": 0.016}, ("fewer vertices than", 1000)),            # truncation in metres, not voxels
    ("uniform", {}, (0.0, 0.4)),                                        # the recipe
    ("uniform", {"shift_px": -0.5}, (0.7, 1.5)),
    ("uniform", {"shift_px": 0.5}, (0.7, 1.5)),
    ("uniform", {"extrinsic": "T_world_cam"}, (50.0, 500.0)),
]


@pytest.mark.parametrize("volume, change, expected", CONVENTIONS,
                         ids=[f"{v}-{'-'.join(f'{k}={x}' for k, x in c.items()) or 'recipe'}"
                              for v, c, _ in CONVENTIONS])
def test_conventions_table_of_the_recipe(recipe, volume, change, expected):
    """The table "The conventions, and what goes wrong without them" in docs/recipes.md: each row measured.
    If one fails, Open3D changed: update the table (and the recipe)."""
    fuse = _fuse_vbg if volume == "vbg" else _fuse_uniform
    if isinstance(expected, str):
        with pytest.raises(RuntimeError, match=expected.replace("{", r"\{").replace("}", r"\}")):
            fuse(recipe, **change)
        return
    if expected[0] == "fewer vertices than":
        try:
            n = len(fuse(recipe, **change))
        except RuntimeError as e:
            assert "Tensor has shape {0}" in str(e)
            n = 0
        print(f"{volume} {change}: {n} vertices")
        assert n < expected[1]
        return
    v = fuse(recipe, **change)
    acc, _ = _scores(recipe, v)
    print(f"{volume} {change or 'as in the recipe'}: {len(v)} vertices, mean {1e3 * acc.mean():.3f} mm "
          f"from the truth")
    lo, hi = expected
    assert lo <= 1e3 * acc.mean() <= hi
    if volume == "vbg" and change.get("depth") == "depth.png":       # "the same to 0.001 mm"
        ref = _scores(recipe, np.asarray(recipe["mesh"].vertices))[0]
        assert abs(acc.mean() - ref.mean()) < 1e-6
