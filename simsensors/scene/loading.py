"""Scene loading: TOML files, TOML strings, plain dicts and built-in names, with strict validation."""
from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np

from ..geometry import MAX_COORDINATE_M, camera_pose_problem, look_at
from ..resources import data_dir
from . import studies
from .errors import FieldError, SceneError, did_you_mean
from .fields import Table
from .objects import ParseContext, object_class, object_kinds
from .scene import LIGHT_FIELDS, LIGHT_KINDS, CameraPose, Light, Scene

__all__ = ["load_scene", "scene_from_toml", "scene_from_dict", "list_scenes", "scenes_dir"]


def scenes_dir() -> Path:
    """The folder of the built-in hand-written scene files (the repository's ``scenes/``, shipped inside the
    package: :func:`simsensors.resources.data_dir`)."""
    return data_dir("scenes")


def _generated() -> dict:
    """Built-in scenes generated from study definitions: name -> zero-arg callable giving a dict."""
    return studies.generated_scenes()


def list_scenes() -> list[str]:
    """Names of every built-in scene: files in ``scenes/`` (by stem) and study-generated ones."""
    names = {p.stem for p in scenes_dir().glob("*.toml")}
    names.update(_generated())
    return sorted(names)


def load_scene(path_or_name) -> Scene:
    """Load a scene from a TOML file path or a built-in name (see :func:`list_scenes`).

    Raises
    ------
    SceneError
        On any problem; the message names the file, the object and the field.
    """
    s = str(path_or_name)
    p = Path(s)
    if p.suffix == ".toml" or p.is_file():
        if p.is_dir():
            raise SceneError("is a directory, not a scene file", s)
        if not p.is_file():
            try:     # a scene file beside it whose name is close (by stem: every such name ends in .toml)
                near = sorted(q.name for q in p.parent.glob("*.toml")) if p.parent.is_dir() else []
            except OSError:
                near = []
            raise SceneError(f"file not found{did_you_mean(p.name, near, by=lambda n: Path(n).stem)}", s)
        return scene_from_toml(_read_text(p, s), source=s, base_dir=p.parent)
    gen = _generated()
    if s in gen:
        return scene_from_dict(gen[s](), source=f"builtin:{s}")
    f = scenes_dir() / f"{s}.toml"
    if f.is_file():
        return scene_from_toml(_read_text(f, str(f)), source=str(f), base_dir=f.parent)
    if p.is_dir():
        raise SceneError("is a directory, not a scene file (a .toml file) or a built-in scene name", s)
    raise SceneError(f"no such scene file or built-in scene name{did_you_mean(s, list_scenes())} "
                     f"(see `simsensors scenes`)", s)


def _read_text(p: Path, source: str) -> str:
    try:
        return p.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise SceneError(f"not a UTF-8 text file (byte 0x{e.object[e.start]:02x} at offset {e.start})",
                         source) from None
    except OSError as e:
        raise SceneError(f"cannot read file: {e.strerror}", source) from None


def scene_from_toml(text: str, source: str = "<string>", base_dir=None) -> Scene:
    """Parse a scene from TOML text (the schema of README.md, "Scene files"); ``source`` may be a str or a Path."""
    source = str(source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"invalid TOML: {e}", source) from None
    return scene_from_dict(data, source=source, base_dir=base_dir)


def scene_from_dict(data: dict, source: str = "<dict>", base_dir=None) -> Scene:
    """Build a :class:`Scene` from a plain dict in the scene-file schema; ``source`` may be a str or a Path."""
    source = str(source)
    ctx = ParseContext(source=source, base_dir=Path(base_dir) if base_dir else Path.cwd())
    top = Table(data, source, "")
    name = top.string("name", default=Path(source).stem if source.endswith(".toml") else "scene")
    camera = _camera(top.raw("camera", default=None), source)
    objects = _objects(top.raw("objects", default=[]), ctx)
    lights_raw = top.raw("lights", default=None)
    lights = (Light("constant", radiance=0.3),) if lights_raw is None else _lights(lights_raw, source)
    trajectory = _trajectory(top.raw("trajectory", default=None), source)
    meta = top.raw("meta", default={})
    if not isinstance(meta, dict):
        raise SceneError("expected a table", source, "", "meta")
    top.done()
    scene = Scene(name=name, objects=tuple(objects), camera=camera, lights=lights, trajectory=trajectory,
                  source=source, meta=meta)
    _validate_placement(scene, source)
    return scene


def _camera(raw, source) -> CameraPose:
    if raw is None:
        return CameraPose()
    t = Table(raw, source, "camera")
    cam = CameraPose(position_m=t.vector("position_m", default=(0.0, 0.0, 0.0)),
                     look_at_m=t.vector("look_at_m", default=(0.0, 0.0, 1.0)),
                     up=t.vector("up", default=(0.0, -1.0, 0.0)))
    t.done()
    try:
        cam.T_world_cam
    except ValueError as e:
        raise SceneError(str(e), source, "camera") from None
    return cam


def _objects(raw, ctx):
    if not isinstance(raw, list):
        raise SceneError("expected an array of tables [[objects]]", ctx.source, "", "objects")
    kinds = object_kinds()
    out = []
    for i, item in enumerate(raw):
        where = f"objects[{i}]"
        t = Table(item, ctx.source, where)
        kind = t.string("kind", choices=kinds)
        t.where = f"objects[{i}] (kind '{kind}')"
        cls = object_class(kind)
        t.fields = frozenset(f.name for f in dataclasses.fields(cls))
        try:
            obj = cls.from_table(t, ctx)
        except SceneError:
            raise
        except FieldError as e:
            raise SceneError(e.reason, ctx.source, t.where, e.field) from None
        except (ValueError, TypeError) as e:
            raise SceneError(str(e), ctx.source, t.where) from None
        t.done()
        out.append(obj)
    return out


def _is_default(v, d) -> bool:
    """Whether a raw TOML value equals the Light field default ``d`` (numbers only, no booleans)."""
    if isinstance(d, tuple):
        return (isinstance(v, (list, tuple)) and len(v) == len(d)
                and all(not isinstance(x, bool) and isinstance(x, (int, float)) and x == y for x, y in zip(v, d)))
    return not isinstance(v, bool) and isinstance(v, (int, float)) and v == d


def _lights(raw, source):
    if not isinstance(raw, list):
        raise SceneError("expected an array of tables [[lights]]", source, "", "lights")
    d = {k: f.default for k, f in Light.__dataclass_fields__.items()}
    readers = {
        "position_m": lambda t: t.vector("position_m", default=d["position_m"]),
        "look_at_m": lambda t: t.vector("look_at_m", default=d["look_at_m"]),
        "intensity_w_sr": lambda t: t.number("intensity_w_sr", default=d["intensity_w_sr"], nonneg=True),
        "radiance": lambda t: t.number("radiance", default=d["radiance"], nonneg=True),
        "cutoff_deg": lambda t: t.number("cutoff_deg", default=d["cutoff_deg"], lo=0.1, hi=89.9),
        "size_m": lambda t: t.number("size_m", default=d["size_m"], positive=True),
        "nir_fraction": lambda t: t.number("nir_fraction", default=d["nir_fraction"], lo=0.0, hi=1.0),
    }
    out = []
    for i, item in enumerate(raw):
        t = Table(item, source, f"lights[{i}]")
        kind = t.string("kind", choices=LIGHT_KINDS)
        t.where = f"lights[{i}] (kind '{kind}')"
        used = LIGHT_FIELDS[kind]
        kw = {name: readers[name](t) for name in used}
        for name in readers:
            if name in used or not t.has(name):
                continue
            v = t.raw(name)
            # Scene.to_dict() writes every Light field, so a field the kind does not use is let through
            # when it holds the default (round trips, dataset manifests); any other value would be ignored
            if not _is_default(v, d[name]):
                raise t.error(f"not used by a '{kind}' light, got {v!r} (a '{kind}' light takes: "
                              f"{', '.join(used)})", name)
        if "look_at_m" in used and np.allclose(kw["look_at_m"], kw["position_m"], rtol=0.0, atol=1e-12):
            raise t.error(f"the light is aimed at its own position {list(kw['position_m'])}", "look_at_m")
        t.done()
        out.append(Light(kind=kind, **kw))
    return tuple(out)


def _check_pose(T: np.ndarray, i: int, source: str, tol: float = 1e-6) -> None:
    """A camera pose must be a finite rigid transform (orthonormal rotation with det +1, last row 0 0 0 1) whose
    translation lies within the renderer's coordinate cap (:func:`~simsensors.geometry.camera_pose_problem`)."""
    why = camera_pose_problem(T, tol)
    if why:
        raise SceneError(f"pose {i}: {why}", source, "trajectory", "poses_T_world_cam")


def _trajectory(raw, source):
    if raw is None:
        return ()
    t = Table(raw, source, "trajectory")
    poses = t.raw("poses_T_world_cam", default=None)
    if poses is not None:
        try:
            arr = np.asarray(poses)
        except (ValueError, TypeError):
            raise SceneError("expected a list of 4x4 matrices", source, "trajectory", "poses_T_world_cam") from None
        if arr.ndim != 3 or arr.shape[1:] != (4, 4):
            raise SceneError(f"expected a list of 4x4 matrices, got shape {arr.shape}", source, "trajectory",
                             "poses_T_world_cam")
        if arr.dtype.kind not in "iuf":
            raise SceneError(f"expected a list of 4x4 matrices of numbers, got elements of type {arr.dtype}",
                             source, "trajectory", "poses_T_world_cam")
        arr = arr.astype(np.float64)
        for i, T in enumerate(arr):
            _check_pose(T, i, source)
        out = tuple(arr)
    else:
        t.string("kind", choices=("arc",))
        centre = np.asarray(t.vector("centre_m"))
        radius = t.number("radius_m", positive=True)
        n = t.integer("n_poses", lo=1, hi=100000)
        a0, a1 = t.number("start_deg", default=-40.0), t.number("end_deg", default=40.0)
        elev = t.number("elevation_deg", default=0.0)
        out = []
        for a in np.linspace(np.deg2rad(a0), np.deg2rad(a1), n):
            # arc over the target in the x-z plane of the world, tilted by the elevation about x
            e = np.deg2rad(elev)
            off = np.array([np.sin(a), np.sin(e) * np.cos(a), -np.cos(a) * np.cos(e)]) * radius
            try:
                out.append(look_at(centre + off, centre, up=(0.0, -1.0, 0.0)))
            except ValueError as e:
                raise SceneError(f"pose {len(out)} of the arc looks along the world's y axis, the cameras' "
                                 f"'up' ({e}): keep elevation_deg within (-90, 90)", source, "trajectory",
                                 "elevation_deg") from None
            why = camera_pose_problem(out[-1])
            if why:
                raise SceneError(f"pose {len(out) - 1} of the arc (centre_m {centre.tolist()}, radius_m {radius:g}): "
                                 f"{why}", source, "trajectory", "radius_m")
        out = tuple(out)
    t.done()
    return out


def object_containing(scene: Scene, position_m) -> tuple[int, object] | None:
    """``(index, object)`` of the first object of ``scene`` whose local bounds contain ``position_m`` (world,
    metres), or None: a camera there sees the object's inside (the scene loader refuses such a scene camera
    or trajectory pose, :meth:`Sensor.capture` such a pose)."""
    cam = np.asarray(position_m, dtype=np.float64)
    for i, o in enumerate(scene.objects):
        if _contains(o, cam):
            return i, o
    return None


def _contains(o, point) -> bool:
    """Whether ``point`` (world) lies strictly inside object ``o``'s local bounds."""
    c_local = (np.asarray(point, dtype=np.float64) - np.asarray(o.position_m)) @ o.R
    llo, lhi = o.local_bounds()
    return bool(np.all(c_local > llo) and np.all(c_local < lhi))


def _validate_placement(scene: Scene, source: str) -> None:
    """Reject objects that contain the camera or lie entirely behind it (for the scene camera and every
    trajectory pose)."""
    poses = [("camera", scene.T_world_cam)] + [(f"trajectory pose {i}", T) for i, T in enumerate(scene.trajectory)]
    for i, o in enumerate(scene.objects):
        corners = o.corners_world()
        reach = o.reach_m()
        if not reach <= MAX_COORDINATE_M:
            # each field is capped on its own (fields.MAX_LENGTH_M); a size added to a position can still pass it
            raise SceneError(f"the object reaches {reach:.6g} m from the origin on an axis, beyond the "
                             f"+-{MAX_COORDINATE_M:g} m the renderer holds (float32)", source,
                             f"objects[{i}] (kind '{o.kind}')", "position_m")
        for label, T in poses:
            cam = T[:3, 3]
            if _contains(o, cam):
                raise SceneError(f"the {label} at {cam.tolist()} is inside the object", source,
                                 f"objects[{i}] (kind '{o.kind}')", "position_m")
            z = (corners - cam) @ T[:3, 2]
            if np.all(z <= 0) and label == "camera":
                raise SceneError("object lies entirely behind the camera (z_cam <= 0)", source,
                                 f"objects[{i}] (kind '{o.kind}')", "position_m")
