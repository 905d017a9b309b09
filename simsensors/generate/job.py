"""Generation jobs: the TOML schema (docs/generate.md) and its validation.

A job file is read strictly: an unknown key, a value of the wrong type or out of range, a missing required key
raises :class:`JobError` with one line naming the file and the key (``smoke.toml: [[scenes]] 2 [scenes.random]
objects 1 key 'cont': unknown key (did you mean 'count'?)``). The parsed :class:`Job` is plain data; the random
draws are in :mod:`simsensors.generate.randomise`.
"""
from __future__ import annotations

import difflib
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..resources import data_dir
from ..scene import list_materials, list_scenes
from ..scene.objects import object_class, object_kinds
from ..scene.scene import LIGHT_FIELDS
from ..sensors import list_sensors, make_sensor

__all__ = ["JobError", "Job", "SceneEntry", "SensorEntry", "CameraSpec", "load_job", "job_from_dict",
           "resolve_job_path", "MAX_SCENES", "MAX_FRAMES"]

MAX_SCENES = 100_000
MAX_FRAMES = 100_000
#: object fields a template sets itself (position from the region, rotation from its range, the material list)
_PLACED = ("position_m", "rotation_deg", "material", "instance_id", "part_ids")


class JobError(ValueError):
    """A generation job that cannot run; the message is one line naming the file and the key."""


def _near(word, choices) -> str:
    m = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1)
    return f" (did you mean {m[0]!r}?)" if m else ""


class _T:
    """A table of the job file being read: typed getters that name the key in their errors, and ``done`` refusing
    keys nobody read."""

    def __init__(self, raw, where: str, source: str):
        self.where, self.source = where, source
        if not isinstance(raw, dict):
            raise self.error(f"expected a table, got {type(raw).__name__}")
        self.raw, self.seen = raw, set()

    def error(self, msg: str, key: str | None = None) -> JobError:
        at = f"{self.where} key {key!r}" if key else self.where
        return JobError(f"{self.source}: {at.strip()}: {msg}")

    def has(self, key) -> bool:
        return key in self.raw

    def get(self, key, default=...):
        self.seen.add(key)
        if key not in self.raw:
            if default is ...:
                typo = [k for k in self.raw if k not in self.seen and difflib.get_close_matches(key, [k], n=1)]
                hint = f" (found {typo[0]!r}: a typo?)" if typo else ""
                raise self.error(f"missing required key{hint}", key)
            return default
        return self.raw[key]

    def string(self, key, default=..., choices=None) -> str:
        v = self.get(key, default)
        if v is None and default is None:
            return None
        if not isinstance(v, str) or not v:
            raise self.error(f"expected a non-empty string, got {v!r}", key)
        if choices is not None and v not in choices:
            raise self.error(f"unknown value {v!r}{_near(v, choices)}; one of: {', '.join(map(str, choices))}",
                             key)
        return v

    def boolean(self, key, default=...) -> bool:
        v = self.get(key, default)
        if not isinstance(v, bool):
            raise self.error(f"expected true or false, got {v!r}", key)
        return v

    def integer(self, key, default=..., lo=None, hi=None) -> int:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(f"expected a whole number, got {v!r}", key)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.error(f"expected a whole number in [{lo}, {hi}], got {v}", key)
        return v

    def number(self, key, default=..., lo=None, hi=None) -> float:
        v = self.get(key, default)
        if not _is_num(v):
            raise self.error(f"expected a number, got {v!r}", key)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.error(f"expected a number in [{lo}, {hi}], got {v}", key)
        return float(v)

    def vector(self, key, default=..., n=3) -> tuple:
        v = self.get(key, default)
        if not (isinstance(v, list) and len(v) == n and all(_is_num(x) for x in v)):
            raise self.error(f"expected a list of {n} numbers, got {v!r}", key)
        return tuple(float(x) for x in v)

    def interval(self, key, default=..., lo=None, hi=None, whole=False) -> tuple:
        """A range ``[min, max]`` (or one number: a fixed value) of numbers."""
        v = self.get(key, default)
        vals = v if isinstance(v, list) else [v, v]
        ok = (len(vals) == 2 and all(_is_num(x) and (not whole or isinstance(x, int)) for x in vals)
              and vals[0] <= vals[1])
        if ok and lo is not None:
            ok = vals[0] >= lo
        if ok and hi is not None:
            ok = vals[1] <= hi
        if not ok:
            kind = "whole numbers" if whole else "numbers"
            bounds = f" within [{lo}, {hi}]" if lo is not None or hi is not None else ""
            raise self.error(f"expected a number or a range [min, max] of {kind}{bounds} with min <= max, "
                             f"got {v!r}", key)
        return (int(vals[0]), int(vals[1])) if whole else (float(vals[0]), float(vals[1]))

    def table_list(self, key, default=...) -> list:
        v = self.get(key, default)
        if isinstance(v, dict):
            v = [v]
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self.error(f"expected a list of tables ([[...]]), got {v!r}", key)
        return v

    def done(self) -> None:
        extra = [k for k in self.raw if k not in self.seen]
        if extra:
            k = extra[0]
            raise self.error(f"unknown key{_near(k, sorted(self.seen))}", k)


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _value_spec(t: _T, key: str):
    """A template field: a fixed value, ``{min = A, max = B}`` (numbers or lists of numbers, uniform per
    component) or ``{choices = [...]}`` (one drawn)."""
    v = t.get(key)
    if isinstance(v, dict):
        if set(v) == {"choices"}:
            if not isinstance(v["choices"], list) or not v["choices"]:
                raise t.error("expected {choices = [a non-empty list]}", key)
            return {"choices": list(v["choices"])}
        if set(v) != {"min", "max"}:
            raise t.error(f"expected a value, {{min = ..., max = ...}} or {{choices = [...]}}, got keys "
                          f"{sorted(v)}", key)
        lo, hi = v["min"], v["max"]
        scalar = _is_num(lo) and _is_num(hi)
        vec = (isinstance(lo, list) and isinstance(hi, list) and len(lo) == len(hi) and lo
               and all(_is_num(x) for x in lo + hi))
        if not (scalar or vec):
            raise t.error(f"min and max must be two numbers or two lists of numbers of one length, got {v!r}", key)
        if any(a > b for a, b in (zip(lo, hi) if vec else [(lo, hi)])):
            raise t.error(f"min must not exceed max, got {v!r}", key)
        return {"min": lo, "max": hi}
    return {"value": v}


# --------------------------------------------------------------------------- the job's parts


@dataclass(frozen=True)
class SensorEntry:
    sensor: str               # the registered sensor name
    label: str                # the dataset folder name: DIR/datasets/scene_NNNN/<label>/
    preset: str | None
    params: dict


@dataclass(frozen=True)
class CameraSpec:
    mode: str                                  # "scene" | "sampled"
    stride: int = 1                            # mode scene, on a trajectory
    spread: bool = False                       # mode scene: poses spread over the whole trajectory
    target_m: tuple = (0.0, 0.0, 1.0)          # mode sampled
    distance_m: tuple = (1.0, 1.0)
    azimuth_deg: tuple = (0.0, 0.0)
    elevation_deg: tuple = (0.0, 0.0)
    look_at_jitter_m: float = 0.0
    up: tuple = (0.0, -1.0, 0.0)


@dataclass(frozen=True)
class SceneEntry:
    kind: str                 # "builtin" | "file" | "random"
    ref: str = ""             # builtin name or the file's absolute path
    template: dict = field(default_factory=dict)    # random: the validated template
    count: int = 1


@dataclass(frozen=True)
class Job:
    name: str
    seed: int
    frames: int
    stream: bool
    camera: CameraSpec
    scenes: tuple             # SceneEntry
    sensors: tuple            # SensorEntry
    source: str               # the job file (or "<dict>")
    base_dir: str
    raw: dict                 # the parsed TOML

    @property
    def n_scenes(self) -> int:
        return sum(e.count for e in self.scenes)

    def fingerprint(self) -> str:
        """What identifies the job's output: a rerun into the same folder must have the same."""
        text = json.dumps(self.raw, sort_keys=True, separators=(",", ":"), default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- parsing


def _camera(raw, where, source) -> CameraSpec:
    t = _T(raw, where, source)
    mode = t.string("mode", default="scene", choices=("scene", "sampled"))
    if mode == "scene":
        spec = CameraSpec("scene", stride=t.integer("stride", default=1, lo=1, hi=MAX_FRAMES),
                          spread=t.boolean("spread", default=False))
        if spec.spread and t.has("stride") and spec.stride != 1:
            raise t.error("takes either stride or spread = true, not both", "spread")
    else:
        spec = CameraSpec("sampled", target_m=t.vector("target_m"),
                          distance_m=t.interval("distance_m", lo=1e-3, hi=1e4),
                          azimuth_deg=t.interval("azimuth_deg", default=0.0, lo=-360.0, hi=360.0),
                          elevation_deg=t.interval("elevation_deg", default=0.0, lo=-89.0, hi=89.0),
                          look_at_jitter_m=t.number("look_at_jitter_m", default=0.0, lo=0.0, hi=100.0),
                          up=t.vector("up", default=[0.0, -1.0, 0.0]))
    t.done()
    return spec


def _fields_of(kind) -> list:
    return [f for f in object_class(kind).__dataclass_fields__ if f not in _PLACED]


def _object_template(raw, where, source) -> dict:
    t = _T(raw, where, source)
    kind = t.string("kind", choices=[k for k in object_kinds() if k != "mesh"])
    out = {"kind": kind, "where": where, "count": t.interval("count", default=1, lo=0, hi=1000, whole=True),
           "region_min_m": t.vector("region_min_m"), "region_max_m": t.vector("region_max_m")}
    if any(a > b for a, b in zip(out["region_min_m"], out["region_max_m"])):
        raise t.error(f"region_min_m {list(out['region_min_m'])} exceeds region_max_m "
                      f"{list(out['region_max_m'])} on an axis", "region_max_m")
    rot = t.get("rotation_deg", default=[0.0, 0.0, 0.0])
    if isinstance(rot, dict):
        out["rotation_deg"] = _value_spec(t, "rotation_deg")
        if not (isinstance(out["rotation_deg"].get("min"), list) and len(out["rotation_deg"]["min"]) == 3):
            raise t.error("expected {min = [rx, ry, rz], max = [rx, ry, rz]} in degrees", "rotation_deg")
    else:
        out["rotation_deg"] = {"value": list(t.vector("rotation_deg", default=[0.0, 0.0, 0.0]))}
    mats = t.get("materials", default=None)
    if mats is not None:
        if not isinstance(mats, list) or not mats or not all(isinstance(m, str) for m in mats):
            raise t.error(f"expected a non-empty list of material names, got {mats!r}", "materials")
        known = list_materials()
        for m in mats:
            if m not in known:
                raise t.error(f"unknown material {m!r}{_near(m, known)}", "materials")
    out["materials"] = mats
    params = {}
    allowed = _fields_of(kind)
    for key in list(t.raw):
        if key in t.seen:
            continue
        if key not in allowed:
            own = ["count", "region_min_m", "region_max_m", "rotation_deg", "materials"]
            raise t.error(f"unknown key{_near(key, allowed + own)} (a '{kind}' takes: {', '.join(allowed)}, and "
                          f"{', '.join(own)})", key)
        params[key] = _value_spec(t, key)
    out["params"] = params
    t.done()
    return out


def _light_template(raw, where, source) -> dict:
    t = _T(raw, where, source)
    kind = t.string("kind", choices=sorted(LIGHT_FIELDS))
    out = {"kind": kind, "count": t.interval("count", default=1, lo=0, hi=100, whole=True), "params": {}}
    used = LIGHT_FIELDS[kind]
    for key in list(t.raw):
        if key in t.seen:
            continue
        if key not in used:
            raise t.error(f"unknown key{_near(key, used)} (a '{kind}' light takes: {', '.join(used)})", key)
        out["params"][key] = _value_spec(t, key)
    t.done()
    return out


def _background(raw, where, source) -> dict:
    t = _T(raw, where, source)
    out = {"position_m": t.vector("position_m"), "size_m": t.vector("size_m", default=[3.0, 2.0, 0.02]),
           "rotation_deg": list(t.vector("rotation_deg", default=[0.0, 0.0, 0.0]))}
    mats = t.get("materials", default=["wall_paint"])
    known = list_materials()
    if not isinstance(mats, list) or not mats or not all(isinstance(m, str) and m in known for m in mats):
        bad = next((m for m in (mats if isinstance(mats, list) else [mats]) if m not in known), mats)
        raise t.error(f"expected a non-empty list of material names, got {bad!r}{_near(bad, known)}", "materials")
    out["materials"] = mats
    t.done()
    return out


def _random_template(raw, where, source) -> tuple[dict, int]:
    t = _T(raw, where, source)
    count = t.integer("count", lo=1, hi=MAX_SCENES)
    tpl = {"name": t.string("name", default="random"),
           "max_tries": t.integer("max_tries", default=200, lo=1, hi=100_000),
           "objects": [_object_template(o, f"{where} objects {i + 1}", source)
                       for i, o in enumerate(t.table_list("objects"))],
           "lights": [_light_template(o, f"{where} lights {i + 1}", source)
                      for i, o in enumerate(t.table_list("lights", default=[]))],
           "background": (_background(t.get("background"), f"{where} background", source)
                          if t.has("background") else None)}
    t.get("background", default=None)
    t.done()
    return tpl, count


def _sensor(raw, where, source) -> SensorEntry:
    t = _T(raw, where, source)
    name = t.string("name", choices=list_sensors())
    preset = t.string("preset", default=None)
    params = t.get("params", default={})
    if not isinstance(params, dict):
        raise t.error(f"expected a table of parameters, got {params!r}", "params")
    label = t.string("label", default=name if preset is None else f"{name}_{preset}")
    if not all(c.isalnum() or c in "_-." for c in label) or label.startswith("."):
        raise t.error(f"a folder name of letters, digits, '_', '-' and '.' (not starting with '.'), got {label!r}",
                      "label")
    t.done()
    try:
        make_sensor(name, preset=preset, **params)
    except (ValueError, TypeError) as e:
        raise t.error(str(e).splitlines()[0] if str(e) else type(e).__name__,
                      "preset" if preset and "preset" in str(e) else "params") from None
    return SensorEntry(name, label, preset, dict(params))


def job_from_dict(data: dict, source: str = "<dict>", base_dir=None) -> Job:
    """Validate a job given as the dict its TOML file parses to; ``base_dir`` resolves relative scene files."""
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    top = _T(data, "", source)
    job = _T(top.get("job"), "[job]", source)
    name = job.string("name")
    seed = job.integer("seed", lo=0, hi=2**31 - 1)
    frames = job.integer("frames", default=1, lo=1, hi=MAX_FRAMES)
    stream = job.boolean("stream", default=False)
    job.done()
    camera = _camera(top.get("camera", default={}), "[camera]", source)
    sensors = tuple(_sensor(s, f"[[sensors]] {i + 1}", source) for i, s in enumerate(top.table_list("sensors")))
    if not sensors:
        raise top.error("needs at least one [[sensors]] entry", "sensors")
    labels = [s.label for s in sensors]
    dup = next((x for x in labels if labels.count(x) > 1), None)
    if dup:
        raise top.error(f"two entries write the folder {dup!r}: give one a different 'label'", "sensors")
    scenes = []
    names = None
    for i, raw in enumerate(top.table_list("scenes")):
        where = f"[[scenes]] {i + 1}"
        t = _T(raw, where, source)
        given = [k for k in ("builtin", "file", "random") if t.has(k)]
        if len(given) != 1:
            raise t.error("takes exactly one of builtin = NAME, file = PATH or a [scenes.random] table, got "
                          f"{given or 'none'}", given[1] if len(given) > 1 else None)
        if given == ["builtin"]:
            names = names if names is not None else list_scenes()
            scenes.append(SceneEntry("builtin", t.string("builtin", choices=names)))
        elif given == ["file"]:
            p = Path(t.string("file"))
            p = p if p.is_absolute() else base / p
            if not p.is_file():
                raise t.error(f"no such scene file {str(p)!r}", "file")
            scenes.append(SceneEntry("file", str(p.resolve())))
        else:
            tpl, count = _random_template(t.get("random"), f"{where} [scenes.random]", source)
            scenes.append(SceneEntry("random", template=tpl, count=count))
        t.done()
    if not scenes:
        raise top.error("needs at least one [[scenes]] entry", "scenes")
    top.done()
    n = sum(e.count for e in scenes)
    if n > MAX_SCENES:
        raise top.error(f"{n} scenes, at most {MAX_SCENES}", "scenes")
    return Job(name=name, seed=seed, frames=frames, stream=stream, camera=camera, scenes=tuple(scenes),
               sensors=sensors, source=source, base_dir=str(base), raw=data)


def resolve_job_path(job) -> Path:
    """A job file path, or the name of a shipped job (``smoke`` -> ``scenes/jobs/smoke.toml`` of the package)."""
    p = Path(job)
    if p.is_file() or p.suffix == ".toml" or len(p.parts) > 1:
        return p
    shipped = data_dir("scenes") / "jobs" / f"{p.name}.toml"
    if shipped.is_file():
        return shipped
    names = sorted(q.stem for q in (data_dir("scenes") / "jobs").glob("*.toml"))
    raise JobError(f"{job}: no such job file or shipped job{_near(job, names)} (shipped: {', '.join(names)})")


def load_job(job) -> Job:
    """Read and validate a job file (a path or a shipped job's name); raises :class:`JobError`."""
    p = resolve_job_path(job)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise JobError(f"{p}: cannot read the job file: {e.strerror or e}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise JobError(f"{p}: not valid TOML: {e}") from None
    return job_from_dict(data, source=p.name, base_dir=p.resolve().parent)
