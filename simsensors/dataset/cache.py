"""A content-addressed cache of captured frames on disk, so a capture that was made once is read back, not
rendered again (the test kit's fixtures use it; ``FrameCache`` works outside pytest too).

Layout::

    CACHE/simsensors-cache.json      the marker: {"format": "simsensors-cache/1", ...}, written first
    CACHE/CACHEDIR.TAG               a cache directory tag (https://bford.info/cachedir/): backup tools skip it
    CACHE/ab/<key>/entry.json        one frame: key, what made it (the key's inputs), its exact meta, the
                                     SHA-256 of every file of the entry
    CACHE/ab/<key>/frames/000000/    the frame as a dataset writes it (:func:`simsensors.dataset.io.write_frame`)
    CACHE/ab/<key>/exact/*.npy       the arrays the dataset files do not give back bit for bit (none today:
                                     a safety net for fields the frame format does not know yet)
    CACHE/.tmp/                      entries being written (renamed into place when complete)

The key is the SHA-256 of a canonical JSON (sorted keys, exact float reprs) of everything that determines a
frame (:func:`key_inputs`): the package version and code fingerprint (:mod:`simsensors.provenance`), the shipped
artefact data, the versions of the libraries that render and process, the resolved scene (``Scene.to_dict()``)
with the SHA-256 of every mesh file it names, the materials its primitives use (their appearance and ids), the
sensor's ``describe()`` (name, preset, every parameter) and the source of a sensor class from outside the
package, the seed, the pose (the 4 x 4 as floats, or None for the scene camera) and, for a frame of a stream
whose device keeps state, its position and the seeds and poses of the frames before it.

An entry is written into a temporary directory inside the cache and renamed into place, so a reader never sees
half an entry; of concurrent writers of one key (pytest-xdist workers) the first rename wins and the others
discard their copies. A cached frame equals the capture it was stored from bit for bit: arrays (depth, reasons,
provenance, confidence, images, every truth field), pose, intrinsics, sensor, preset, seed and meta (kept
exactly, tuples and non-finite floats included); the store checks that by reading the entry back before it
renames it. A damaged entry (a file whose size or hash differs) is removed and captured again. Only entries
the cache recognises are ever removed (:meth:`FrameCache.clear`); a directory that is neither empty nor a cache
is refused untouched.
"""
from __future__ import annotations

import base64
import dataclasses
import functools
import hashlib
import io
import json
import math
import os
import platform
import re
import secrets
import shutil
import sys
import time
import warnings
from importlib import metadata
from pathlib import Path

import numpy as np

from .._files import atomic_write_text, json_default, read_json_object, visible_entries
from ..frame import Frame
from ..provenance import code_fingerprint, package_version
from ..resources import data_dir
from ..scene.materials import get_material, material_index
from ..sensors.base import check_seed
from .io import DatasetError, _read_frame, write_frame

__all__ = ["FORMAT", "MARKER", "CACHEDIR_TAG", "ENV", "CacheError", "FrameCache", "default_cache_dir",
           "env_cache_setting", "frame_key", "key_inputs", "is_cache_dir"]

FORMAT = "simsensors-cache/1"
ENTRY_FORMAT = "simsensors-cache-entry/1"
MARKER = "simsensors-cache.json"
CACHEDIR_TAG = "CACHEDIR.TAG"
#: the environment variable naming the cache directory (``off``, ``0``, ``no``, ``false`` or ``none``: no cache)
ENV = "SIMSENSORS_CACHE"
_OFF = {"off", "0", "no", "false", "none", "disable", "disabled"}
_TAG_TEXT = ("Signature: 8a477f597d28d172789f06886806bc55\n"
             "# This file is a cache directory tag created by simsensors (its render cache).\n"
             "# For information about cache directory tags, see:\n"
             "#\thttps://bford.info/cachedir/\n")
_TMP = ".tmp"
_SHARD = re.compile(r"[0-9a-f]{2}")
_KEY = re.compile(r"[0-9a-f]{64}")
#: the distributions whose versions enter the key (another release may change the last bits of a frame)
_DEPENDENCIES = ("mitsuba", "drjit", "numpy", "scipy", "numba", "opencv-python-headless", "opencv-python",
                 "opencv-contrib-python", "opencv-contrib-python-headless", "open3d", "trimesh", "manifold3d")


class CacheError(ValueError):
    """A cache directory that cannot be used as asked (not a simsensors cache, not writable, ...)."""


# --------------------------------------------------------------------------- where the cache lies


def env_cache_setting() -> tuple[Path | None, bool]:
    """``(directory, disabled)`` from ``SIMSENSORS_CACHE``: ``(None, False)`` when it is unset or empty,
    ``(None, True)`` when it says ``off`` (or 0, no, false, none), else ``(Path(value), False)``."""
    v = os.environ.get(ENV, "").strip()
    if not v:
        return None, False
    if v.lower() in _OFF:
        return None, True
    return Path(v).expanduser(), False


def default_cache_dir() -> Path:
    """The cache directory outside pytest: ``$SIMSENSORS_CACHE`` if set (and not ``off``), else
    ``$XDG_CACHE_HOME/simsensors``, else ``~/.cache/simsensors`` (the pytest plugin's own default is pytest's
    cache directory, ``.pytest_cache/d/simsensors``)."""
    d, _ = env_cache_setting()
    if d is not None:
        return d
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    base = Path(xdg).expanduser() if xdg and Path(xdg).expanduser().is_absolute() else Path.home() / ".cache"
    return base / "simsensors"


def is_cache_dir(path) -> bool:
    """True when ``path`` holds the simsensors cache marker (``simsensors-cache.json`` of format
    ``simsensors-cache/1``)."""
    m = read_json_object(Path(path) / MARKER)
    return m is not None and m.get("format") == FORMAT


# --------------------------------------------------------------------------- keys


def _canonical(obj) -> str:
    """Canonical JSON: sorted keys, no spaces, exact float reprs, non-finite floats as strings."""
    def strict(o):
        if isinstance(o, float) and not math.isfinite(o):
            return "nan" if math.isnan(o) else ("inf" if o > 0 else "-inf")
        if isinstance(o, dict):
            return {str(k): strict(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [strict(v) for v in o]
        return o
    plain = json.loads(json.dumps(obj, default=functools.partial(json_default, as_text=True)))
    return json.dumps(strict(plain), sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def _data_fingerprint() -> str:
    """16 hex digits of SHA-256 over the shipped artefact data (meshes, layouts) the artefacts are built from."""
    h = hashlib.sha256()
    try:
        root = data_dir("artefacts")
    except FileNotFoundError:
        return "missing"
    for f in sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        h.update(f.relative_to(root).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def _environment() -> dict:
    versions = {}
    for d in _DEPENDENCIES:
        try:
            versions[d] = metadata.version(d)
        except metadata.PackageNotFoundError:
            pass
    return {"python": platform.python_version(), "platform": f"{sys.platform}-{platform.machine()}",
            "libraries": versions}


def _files_named(obj, out: dict) -> None:
    """{path: sha256} of every existing file a scene dict or truth names under ``path`` / ``mesh_path``."""
    if isinstance(obj, list):
        for v in obj:
            _files_named(v, out)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            if k in ("path", "mesh_path") and isinstance(v, str) and v not in out:
                p = Path(v)
                try:
                    if p.is_file():
                        out[v] = _sha256_file(p)
                except OSError:
                    out[v] = "unreadable"
            else:
                _files_named(v, out)


@functools.lru_cache(maxsize=64)
def _file_digest(path: str, mtime_ns: int, size: int) -> str:
    return _sha256_file(Path(path))


def _class_sources(sensor) -> dict:
    """SHA-256 of the source files of the sensor's classes from outside simsensors (a user's own sensor)."""
    out = {}
    for cls in type(sensor).__mro__:
        mod = sys.modules.get(cls.__module__)
        if cls is object or cls.__module__ == "simsensors" or cls.__module__.startswith("simsensors."):
            continue
        f = getattr(mod, "__file__", None)
        name = f"{cls.__module__}:{cls.__qualname__}"
        try:
            st = os.stat(f) if f else None
            out[name] = _file_digest(f, st.st_mtime_ns, st.st_size) if st else "no source file"
        except OSError:
            out[name] = "unreadable"
    return out


def _materials(scene) -> dict:
    """The appearance and the id (``truth.material_id``, the name's place in the registry) of every material
    the scene's render primitives use: a material registered elsewhere that the scene does not use changes
    the key only if it moves these ids."""
    used = sorted({p.material for o in scene.objects for p in o.primitives()})
    return {name: {**dataclasses.asdict(get_material(name)), "material_index": material_index(name)}
            for name in used}


def _pose(pose):
    if pose is None:
        return None
    return np.asarray(pose, dtype=np.float64).tolist()


def key_inputs(scene, sensor, seed: int = 0, pose=None, stream=None) -> dict:
    """Everything that determines a frame, as a plain dict (:func:`frame_key` hashes it).

    ``stream``: None for a single capture, else ``{"position": i, "previous": [{"seed": s, "pose": T}, ...]}``
    for frame ``i`` of a stream (only for sensors whose device keeps state across a stream:
    ``sensor.streams_state``; other sensors' stream frames equal single captures and share their keys)."""
    scene_dict = scene.to_dict()
    files = {}
    _files_named(scene_dict, files)
    _files_named(scene.truth, files)
    return {"cache_format": FORMAT, "package_version": package_version(), "code_fingerprint": code_fingerprint(),
            "data_fingerprint": _data_fingerprint(), "environment": _environment(),
            "render_variant": os.environ.get("SIMSENSORS_VARIANT"),
            "scene": scene_dict, "scene_files": files, "materials": _materials(scene),
            "sensor": sensor.describe(), "sensor_class": f"{type(sensor).__module__}:{type(sensor).__qualname__}",
            "sensor_sources": _class_sources(sensor), "seed": int(check_seed(seed)), "pose": _pose(pose),
            "stream": stream}


def frame_key(scene, sensor, seed: int = 0, pose=None, stream=None) -> str:
    """64 hex digits: SHA-256 of the canonical JSON of :func:`key_inputs`."""
    return hashlib.sha256(_canonical(key_inputs(scene, sensor, seed, pose, stream)).encode()).hexdigest()


# --------------------------------------------------------------------------- exact values (meta)


def _encode(v):
    """``v`` as JSON that :func:`_decode` turns back into an equal value of the same types (tuples, non-finite
    floats, NumPy scalars and arrays, dicts with any keys); anything else as its text (``lossy``)."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, int):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else {"__float__": repr(v)}
    if isinstance(v, np.generic):
        return {"__npscalar__": np.dtype(type(v)).str, "b64": base64.b64encode(np.asarray(v).tobytes()).decode()}
    if isinstance(v, np.ndarray) and v.dtype != object:
        return {"__ndarray__": v.dtype.str, "shape": list(v.shape),
                "b64": base64.b64encode(np.ascontiguousarray(v).tobytes()).decode()}
    if isinstance(v, tuple):
        return {"__tuple__": [_encode(x) for x in v]}
    if isinstance(v, list):
        return [_encode(x) for x in v]
    if isinstance(v, dict):
        return {"__dict__": [[_encode(k), _encode(x)] for k, x in v.items()]}
    return {"__text__": str(v), "type": type(v).__name__}


def _decode(v):
    if isinstance(v, list):
        return [_decode(x) for x in v]
    if not isinstance(v, dict):
        return v
    if "__float__" in v:
        return float(v["__float__"])
    if "__npscalar__" in v:
        return np.frombuffer(base64.b64decode(v["b64"]), dtype=np.dtype(v["__npscalar__"]))[0]
    if "__ndarray__" in v:
        a = np.frombuffer(base64.b64decode(v["b64"]), dtype=np.dtype(v["__ndarray__"]))
        return a.reshape(v["shape"]).copy()
    if "__tuple__" in v:
        return tuple(_decode(x) for x in v["__tuple__"])
    if "__dict__" in v:
        return {_decode_key(k): _decode(x) for k, x in v["__dict__"]}
    if "__text__" in v:
        return v["__text__"]
    return v


def _decode_key(k):
    k = _decode(k)
    return tuple(k) if isinstance(k, list) else k


def same_value(a, b) -> bool:
    """Equal values of equal types, arrays bit for bit (NaN equal to the same NaN), floats by their bits."""
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, np.generic):
        return a.dtype == b.dtype and a.tobytes() == b.tobytes()
    if isinstance(a, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return list(a) == list(b) and all(same_value(a[k], b[k]) for k in a)
    return a == b


# --------------------------------------------------------------------------- the cache


def _frame_fields(frame) -> dict:
    """{name: value} of every field of the frame and its truth (truth fields as ``truth.NAME``, images as
    ``images.NAME``), the meta left out (kept exactly in entry.json)."""
    out = {}
    for f in dataclasses.fields(frame):
        if f.name in ("truth", "meta", "images"):
            continue
        out[f.name] = getattr(frame, f.name)
    for f in dataclasses.fields(frame.truth):
        out[f"truth.{f.name}"] = getattr(frame.truth, f.name)
    for name, img in frame.images.items():
        out[f"images.{name}"] = img
    return out


def _write_exact(folder: Path, stem: str, name: str, value) -> dict:
    """Keep one field's exact value in ``folder`` (an .npy array, else exact JSON); its record."""
    folder.mkdir(exist_ok=True)
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            raise ValueError(f"{name} is an array of Python objects: it cannot be cached")
        path = folder / f"{stem}.npy"
        np.save(path, value, allow_pickle=False)
        rec = {"file": f"exact/{path.name}"}
    else:
        enc = _encode(value)
        if not same_value(_decode(enc), value):
            raise ValueError(f"{name} ({type(value).__name__}) cannot be stored exactly: it cannot be cached")
        path = folder / f"{stem}.json"
        path.write_text(json.dumps(enc, allow_nan=False), encoding="utf-8")
        rec = {"file": f"exact/{path.name}", "json": True}
    rec["sha256"] = _sha256_file(path)
    return rec


def _apply_exact(frame, name: str, rec: dict, entry: Path) -> None:
    """Set one field of ``frame`` from its record in entry.json (see :func:`_write_exact`)."""
    if rec.get("absent"):
        if name.startswith("images."):
            frame.images.pop(name[7:], None)
        else:
            _set_field(frame, name, None)
        return
    if rec.get("none"):
        _set_field(frame, name, None)
        return
    data = (entry / rec["file"]).read_bytes()
    if hashlib.sha256(data).hexdigest() != rec["sha256"]:
        raise DatasetError(f"{rec['file']} is damaged (its SHA-256 is not the one entry.json records)")
    _set_field(frame, name, _decode(json.loads(data.decode("utf-8"))) if rec.get("json") else _npy(data))


def _set_field(frame, name: str, value) -> None:
    if name.startswith("truth."):
        setattr(frame.truth, name[6:], value)
    elif name.startswith("images."):
        frame.images[name[7:]] = value
    else:
        setattr(frame, name, value)


class FrameCache:
    """Frames on disk by the key of what made them (module docstring). ``FrameCache(root)`` touches nothing
    until it stores its first frame; a ``root`` that exists, is not empty and is not a simsensors cache raises
    :class:`CacheError` (nothing there is ever written or removed).

    ``capture(scene, sensor, seed, pose)`` and ``stream(scene, sensor, poses, frames, seed)`` give the frames
    ``sensor.capture`` would (a stream as ``write_dataset(..., stream=True)`` captures it: one state dict
    across the frames), from the cache where it has them; ``info()`` and ``clear()`` manage it. ``stats``
    counts hits, misses and stored entries of this object."""

    def __init__(self, root):
        self.root = Path(root).expanduser()
        self.stats = {"hits": 0, "misses": 0, "stored": 0, "not_stored": 0}
        self._warned = False
        if self.root.exists():
            if not self.root.is_dir():
                raise CacheError(f"{self.root} is not a directory: it cannot be a simsensors cache")
            if not is_cache_dir(self.root) and visible_entries(self.root):
                raise CacheError(f"{self.root} is not a simsensors cache (no {MARKER} marker) and is not empty: "
                                 f"refusing to use it")

    def __repr__(self):
        return f"FrameCache({str(self.root)!r})"

    # -- layout ------------------------------------------------------------------------------------
    def entry_dir(self, key: str) -> Path:
        return self.root / key[:2] / key

    def _ensure(self) -> None:
        """Create the cache (its marker first, then the tag) where it does not exist yet."""
        if is_cache_dir(self.root):
            return
        self.root.mkdir(parents=True, exist_ok=True)
        if visible_entries(self.root) and not is_cache_dir(self.root):
            raise CacheError(f"{self.root} is not a simsensors cache (no {MARKER} marker) and is not empty: "
                             f"refusing to use it")
        atomic_write_text(self.root / MARKER, json.dumps(
            {"format": FORMAT, "what": "simsensors render cache: frames by the SHA-256 of what made them; "
             "`simsensors cache clear --dir DIR` empties it", "created_by": package_version()}, indent=1))
        if not (self.root / CACHEDIR_TAG).exists():
            atomic_write_text(self.root / CACHEDIR_TAG, _TAG_TEXT)

    # -- keys --------------------------------------------------------------------------------------
    @staticmethod
    def key(scene, sensor, seed: int = 0, pose=None, stream=None) -> str:
        """:func:`frame_key`."""
        return frame_key(scene, sensor, seed, pose, stream)

    # -- reading and writing -------------------------------------------------------------------------
    def _load(self, entry: Path) -> Frame | None:
        """The frame of a complete entry, None where there is none; a damaged entry is removed (None)."""
        meta = read_json_object(entry / "entry.json")
        if meta is None:
            if entry.exists():
                self._discard(entry)
            return None
        try:
            if meta.get("format") != ENTRY_FORMAT:
                raise DatasetError(f"entry format {meta.get('format')!r}")
            frame = _read_frame(entry, 0)
            for name, rec in meta.get("exact", {}).items():
                _apply_exact(frame, name, rec, entry)
            order = meta.get("images_order")
            if isinstance(order, list) and set(order) == set(frame.images):
                frame.images = {k: frame.images[k] for k in order}
            frame.meta = _decode(meta["meta"])
            return frame
        except (DatasetError, OSError, ValueError, KeyError, TypeError) as e:
            warnings.warn(f"simsensors cache: entry {entry} is damaged ({e}); capturing it again", stacklevel=3)
            self._discard(entry)
            return None

    def _discard(self, entry: Path) -> None:
        """Remove one entry: renamed into the temporary folder first (atomic), then deleted."""
        tmp = self.root / _TMP
        try:
            tmp.mkdir(exist_ok=True)
            dead = tmp / f"removed-{entry.name[:16]}-{os.getpid()}-{secrets.token_hex(4)}"
            os.rename(entry, dead)
        except OSError:
            return          # another process removed it first
        shutil.rmtree(dead, ignore_errors=True)

    def _store(self, key: str, frame: Frame, inputs: dict) -> Frame | None:
        """Write ``frame`` as the entry ``key``; the entry's frame (equal to ``frame``), or None where it could
        not be stored."""
        self._ensure()
        tmp_root = self.root / _TMP
        tmp_root.mkdir(exist_ok=True)
        tmp = tmp_root / f"{key[:16]}-{os.getpid()}-{secrets.token_hex(4)}"
        tmp.mkdir()
        try:
            (tmp / "frames").mkdir()
            write_frame(frame, tmp / "frames" / "000000", 0)
            back = _read_frame(tmp, 0)
            # what the dataset files do not give back bit for bit is kept exactly beside them
            exact = {}
            want, got = _frame_fields(frame), _frame_fields(back)
            for n, name in enumerate(sorted(set(want) | set(got))):
                if name not in want:                      # the reader made something the frame lacks
                    exact[name] = {"absent": True}
                elif name not in got and want[name] is None:
                    exact[name] = {"none": True}
                elif name in got and same_value(want[name], got[name]):
                    continue
                else:
                    exact[name] = _write_exact(tmp / "exact", f"{n:03d}", name, want[name])
                _apply_exact(back, name, exact[name], tmp)
            if list(back.images) != list(frame.images) and set(back.images) == set(frame.images):
                back.images = {k: back.images[k] for k in frame.images}
            enc_meta = _encode(frame.meta)
            back.meta = _decode(enc_meta)
            if not same_value(back.meta, frame.meta):
                warnings.warn(f"simsensors cache: the meta of a {frame.sensor} frame holds values that cannot be "
                              f"stored exactly (kept as text)", stacklevel=3)
            record = {"format": ENTRY_FORMAT, "key": key, "created_unix_s": time.time(),
                      "summary": {"scene": inputs["scene"].get("name"), "sensor": frame.sensor,
                                  "preset": frame.preset, "seed": frame.seed,
                                  "stream_position": (inputs["stream"] or {}).get("position")},
                      "inputs": json.loads(_canonical(inputs)), "meta": enc_meta, "exact": exact,
                      "images_order": list(frame.images)}
            (tmp / "entry.json").write_text(json.dumps(record, indent=1, allow_nan=False), encoding="utf-8")
            final = self.entry_dir(key)
            final.parent.mkdir(exist_ok=True)
            try:
                os.rename(tmp, final)
            except OSError:
                if not final.is_dir():
                    raise
                # another writer stored this key first: keep theirs (the same frame), discard this copy
                shutil.rmtree(tmp, ignore_errors=True)
                theirs = self._load(final)
                return theirs if theirs is not None else back
            self.stats["stored"] += 1
            return back
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def _get(self, key: str, make, inputs_of) -> Frame:
        frame = self._load(self.entry_dir(key)) if self.entry_dir(key).is_dir() else None
        if frame is not None:
            self.stats["hits"] += 1
            return frame
        self.stats["misses"] += 1
        fresh = make()
        return self._put(key, fresh, inputs_of)

    def _put(self, key: str, fresh: Frame, inputs_of) -> Frame:
        try:
            stored = self._store(key, fresh, inputs_of())
        except (OSError, ValueError) as e:
            self.stats["not_stored"] += 1
            if not self._warned:
                warnings.warn(f"simsensors cache {self.root}: a frame could not be stored ({type(e).__name__}: "
                              f"{e}); frames are captured without the cache", stacklevel=4)
                self._warned = True
            return fresh
        return stored if stored is not None else fresh

    # -- public --------------------------------------------------------------------------------------
    def capture(self, scene, sensor, seed: int = 0, pose=None) -> Frame:
        """``sensor.capture(scene, seed=seed, pose=pose)``, from the cache where it holds that frame."""
        seed = check_seed(seed)
        key = frame_key(scene, sensor, seed, pose)
        return self._get(key, lambda: sensor.capture(scene, seed=seed, pose=pose),
                         lambda: key_inputs(scene, sensor, seed, pose))

    def stream(self, scene, sensor, poses=None, frames: int | None = None, seed: int = 0) -> list[Frame]:
        """The frames of one stream, as ``sensor.capture(scene, seed=seed + i, pose=poses[i], stream=state)``
        with one ``state`` dict (what ``write_dataset(..., stream=True)`` captures).

        ``poses``: 4 x 4 poses, trajectory indices of the scene, or None: the scene's first ``frames``
        trajectory poses, or ``frames`` frames from the scene camera where it has no trajectory. Where some
        frames are missing from the cache, the stream is captured again from its first frame up to the last
        missing one (the device's state needs every frame before it)."""
        seed = check_seed(seed)
        pose_list = stream_poses(scene, poses, frames)
        check_seed(seed + max(len(pose_list) - 1, 0), "seed + frames - 1 (the last frame's seed)")
        stateful = bool(getattr(sensor, "streams_state", False))
        keys, streams = [], []
        for i, T in enumerate(pose_list):
            st = ({"position": i, "previous": [{"seed": seed + j, "pose": _pose(pose_list[j])} for j in range(i)]}
                  if stateful else None)
            streams.append(st)
            keys.append(frame_key(scene, sensor, seed + i, T, st))
        got = [self._load(self.entry_dir(k)) if self.entry_dir(k).is_dir() else None for k in keys]
        last_missing = max((i for i, f in enumerate(got) if f is None), default=-1)
        if last_missing < 0:
            self.stats["hits"] += len(got)
            return got
        state = {}
        out = []
        for i, T in enumerate(pose_list):
            if i > last_missing or (got[i] is not None and not stateful):
                self.stats["hits"] += 1
                out.append(got[i])
                continue
            fresh = sensor.capture(scene, seed=seed + i, pose=T, stream=state)
            if got[i] is not None:                     # captured again only to carry the device's state on
                self.stats["hits"] += 1
                out.append(got[i])
                continue
            self.stats["misses"] += 1
            out.append(self._put(keys[i], fresh, lambda i=i, T=T: key_inputs(scene, sensor, seed + i, T,
                                                                                streams[i])))
        return out

    def entries(self) -> list[Path]:
        """The entry directories the cache holds (recognised by their names and their ``entry.json``)."""
        if not self.root.is_dir():
            return []
        out = []
        for shard in sorted(self.root.iterdir()):
            if not (shard.is_dir() and not shard.is_symlink() and _SHARD.fullmatch(shard.name)):
                continue
            for e in sorted(shard.iterdir()):
                if (e.is_dir() and not e.is_symlink() and _KEY.fullmatch(e.name) and e.name[:2] == shard.name
                        and (read_json_object(e / "entry.json") or {}).get("format") == ENTRY_FORMAT):
                    out.append(e)
        return out

    def info(self) -> dict:
        """``{"root", "exists", "entries", "bytes", "temporary_bytes"}``: the entries and their size on disk."""
        entries = self.entries()
        tmp = self.root / _TMP
        return {"root": str(self.root), "exists": self.root.is_dir(), "entries": len(entries),
                "bytes": sum(_tree_bytes(e) for e in entries),
                "temporary_bytes": _tree_bytes(tmp) if tmp.is_dir() else 0}

    def clear(self) -> dict:
        """Remove every entry (and leftovers of interrupted writes); the marker, the tag and anything the cache
        does not recognise stay. Returns ``{"removed", "bytes"}``. Do not run it while captures write here."""
        removed = size = 0
        for e in self.entries():
            b = _tree_bytes(e)
            self._discard(e)
            if not e.exists():
                removed += 1
                size += b
            try:
                e.parent.rmdir()            # the shard folder, once empty
            except OSError:
                pass
        tmp = self.root / _TMP
        if tmp.is_dir() and not tmp.is_symlink():
            size += _tree_bytes(tmp)
            shutil.rmtree(tmp, ignore_errors=True)
        return {"removed": removed, "bytes": size}


def _npy(data: bytes) -> np.ndarray:
    return np.load(io.BytesIO(data), allow_pickle=False)


def _tree_bytes(d: Path) -> int:
    total = 0
    for dirpath, _, files in os.walk(d):
        for f in files:
            try:
                total += os.lstat(os.path.join(dirpath, f)).st_size
            except OSError:
                pass
    return total


def stream_poses(scene, poses, frames) -> list:
    """The poses of a stream's frames (4 x 4 arrays, None for the scene camera) from ``poses`` (4 x 4 poses,
    trajectory indices or None: the scene's first ``frames`` trajectory poses, else ``frames`` times the scene
    camera); ValueError for a count or an index that does not fit."""
    if frames is not None and (isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1):
        raise ValueError(f"frames must be a whole number >= 1, got {frames!r}")
    if poses is None:
        if frames is None:
            raise ValueError("a stream needs frames=N or poses=[...]")
        if scene.trajectory:
            if frames > len(scene.trajectory):
                raise ValueError(f"scene {scene.name!r} has {len(scene.trajectory)} trajectory poses, not {frames}")
            return [np.asarray(T, np.float64) for T in scene.trajectory[:frames]]
        return [None] * int(frames)
    poses = list(poses)
    if frames is not None and len(poses) != frames:
        raise ValueError(f"frames={frames} but {len(poses)} poses given")
    if not poses:
        raise ValueError("a stream needs at least one pose")
    out = []
    for p in poses:
        if isinstance(p, (int, np.integer)) and not isinstance(p, bool):
            if not scene.trajectory or not 0 <= int(p) < len(scene.trajectory):
                raise ValueError(f"trajectory index {p} is not one of scene {scene.name!r}'s "
                                 f"{len(scene.trajectory)} poses")
            out.append(np.asarray(scene.trajectory[int(p)], np.float64))
        else:
            out.append(None if p is None else np.asarray(p, np.float64))
    return out
