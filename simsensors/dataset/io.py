"""Self-describing dataset directories.

Layout::

    DIR/manifest.json            format, package version, code fingerprint, resolved scene, sensor (name,
                                 preset, parameters), seeds, depth PNG scale, frame count
    DIR/intrinsics.json          Open3D PinholeCameraIntrinsic JSON of the depth images as written (with a
                                 device that registers depth to its colour camera: the colour camera's)
    DIR/models/obj_NNNNNN.ply    each scene object's triangle mesh as rendered (binary PLY, metres, in the
                                 object's model frame; NNNNNN = its instance id); the manifest's "models"
                                 lists them with their pose T_world_model, size, SHA-256 and the instance
                                 ids of their pixels
    DIR/models/source/           copies of the mesh files the scene and its truth refer to (a ``mesh``
                                 object's file, the pedal's reference mesh), referred to by relative path
    DIR/frames/000000/
        depth.png                uint16 depth, value * depth_scale_m = metres, 0 = invalid (TUM/BOP style)
        depth_m.npy              float32 z-depth, NaN invalid (lossless)
        provenance.png           uint8 where each depth value comes from (simsensors.frame.Provenance: 0 no
                                 depth, 1 measured, 2 hole-filled, 3 temporally held, 4 estimated)
        rgb.png                  8-bit sRGB colour on the depth image's grid, where the sensor gives colour
                                 (simsensors.colour.srgb8; the linear float image is image_rgb.npy)
        truth_depth_m.npy        float32 exact z-depth, NaN = no surface
        truth_range_m.npy        float32 exact distance along the pixel ray, NaN = no surface
        truth_normals_cam.npy    float32 (H, W, 3) exact unit normals in the camera frame
        truth_surface_id.npy     int32 which surface each pixel shows (1000 * instance id + k; the objects'
                                 truth["surfaces"] describe them)
        instance_id.png          uint16 instance mask (0 = background)
        material_id.png          uint16 material ids
        invalid_reason.png       uint16 Invalid flags
        confidence.npy           float32 (if the sensor gives one)
        image_<name>.npy         extra images (IR, RGB, amplitude, disparity ...)
        intrinsics.json          Open3D intrinsics JSON
        frame.json               pose T_world_cam, seed, depth scale, summary, and the size and sha256 of each
                                 of the frame's other files
    DIR/.simsensors.lock         the writer's lock (one run at a time); .simsensors.lock.json names the run
                                 holding it (pid, host, start time) while it writes

A dataset is self-contained: moved or copied elsewhere it opens with its full truth (the manifest refers to
its own files by relative path and SHA-256, never to the installation). A directory is a dataset only when its
``manifest.json`` is a JSON object with ``"format": "simsensors-dataset/1"``: the writer refuses any other
non-empty directory (a web app's ``manifest.json`` included) and touches nothing in it, and it writes the
manifest before anything else, so an interrupted run's directory is still recognised. Each frame is written
into a temporary directory and renamed into place, so a crash never leaves a half-written frame; a re-run
skips frames that are complete (all files present with the sizes their ``frame.json`` records) and captures
missing or damaged ones again (a damaged frame directory is kept, renamed to ``frames/.NNNNNN.damaged-K``). A
new dataset whose first frame fails or is interrupted leaves nothing behind: the run removes exactly the files
and directories it created. The reader checks every file against its recorded size and hash and raises
:class:`DatasetError` naming the dataset and the frame for anything missing, truncated or unparsable. The JSON
files are strict JSON: a non-finite number (e.g. the ideal sensor's ``max_range_m = inf``) is written as the
string ``"inf"``, ``"-inf"`` or ``"nan"``.
"""
from __future__ import annotations

import functools
import hashlib
import io
import json
import math
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._files import (OutputError, create_and_lock, interrupts_deferred, json_default, missing_dirs, read_json_object,
                      remove_empty_dirs, visible_entries)
from .._optional import cv2, trimesh
from ..colour import srgb8
from ..frame import Frame, Provenance, Truth
from ..provenance import code_fingerprint, package_version
from ..scene.camera import Intrinsics
from ..scene.loading import scene_from_dict
from ..scene.models import object_model
from ..sensors.base import check_seed

__all__ = ["DEPTH_SCALE_M", "FORMAT", "DatasetError", "write_dataset", "open_dataset", "Dataset", "write_frame",
           "missing_dirs", "trajectory_indices", "dataset_complete"]

FORMAT = "simsensors-dataset/1"
# TUM RGB-D convention: 5000 units per metre (0.2 mm steps, up to 13.1 m; the Basler ToF's 13.3 m
# maximum range just saturates). Written in the manifest and every frame.json.
DEPTH_SCALE_M = 1.0 / 5000.0


class DatasetError(ValueError):
    """A dataset directory that cannot be written or read as asked."""


def _imwrite16(path: Path, img: np.ndarray) -> None:
    if not cv2.imwrite(str(path), np.ascontiguousarray(img.astype(np.uint16))):
        raise OSError(f"could not write {path}")


def _strict(obj):
    """``obj`` with every non-finite float replaced by ``"inf"``, ``"-inf"`` or ``"nan"`` (strict JSON)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return "nan" if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    return obj


def _json_dump(obj, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(json.dumps(_strict(json.loads(json.dumps(obj, default=json_default))), indent=1,
                                  sort_keys=False, allow_nan=False), encoding="utf-8")
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def depth_to_png16(depth_m: np.ndarray, scale_m: float = DEPTH_SCALE_M) -> np.ndarray:
    """uint16 depth image: round(depth / scale), 0 where invalid or beyond the representable range."""
    d = np.asarray(depth_m, dtype=np.float64) / scale_m
    out = np.zeros(d.shape, np.uint16)
    ok = np.isfinite(d) & (d > 0) & (d < 65535.5)
    out[ok] = np.round(d[ok]).astype(np.uint16)
    return out


def _file_record(data: bytes) -> dict:
    """What ``frame.json`` records of one file: its size and SHA-256 (FIPS 180-4, :mod:`hashlib`)."""
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def _frame_tmp(frame_dir: Path) -> Path:
    """The temporary directory :func:`write_frame` writes ``frame_dir`` into."""
    return frame_dir.with_name(f".{frame_dir.name}.tmp-{os.getpid()}")


def write_frame(frame: Frame, frame_dir: Path, index: int) -> None:
    """Write one frame atomically into ``frame_dir`` (which must not exist); its ``frame.json``, written last,
    records the size and SHA-256 of every other file of the frame."""
    frame_dir = Path(frame_dir)
    tmp = _frame_tmp(frame_dir)
    if tmp.exists():                  # this process's own, from a write it gave up
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        _imwrite16(tmp / "depth.png", depth_to_png16(frame.depth_m))
        np.save(tmp / "depth_m.npy", frame.depth_m.astype(np.float32))
        np.save(tmp / "truth_depth_m.npy", frame.truth.depth_m.astype(np.float32))
        if frame.truth.range_m is not None:
            np.save(tmp / "truth_range_m.npy", np.asarray(frame.truth.range_m, np.float32))
        if frame.truth.normals_cam is not None:
            np.save(tmp / "truth_normals_cam.npy", np.asarray(frame.truth.normals_cam, np.float32))
        if frame.truth.instance_id is not None:
            _imwrite16(tmp / "instance_id.png", frame.truth.instance_id)
        if frame.truth.material_id is not None:
            _imwrite16(tmp / "material_id.png", frame.truth.material_id)
        if frame.truth.surface_id is not None:
            np.save(tmp / "truth_surface_id.npy", np.asarray(frame.truth.surface_id, np.int32))
        _imwrite16(tmp / "invalid_reason.png", frame.invalid_reason)
        if not cv2.imwrite(str(tmp / "provenance.png"), np.ascontiguousarray(frame.provenance, np.uint8)):
            raise OSError(f"could not write {frame_dir / 'provenance.png'}")
        rgb = frame.images.get("rgb")
        if rgb is not None:
            if np.shape(rgb)[:2] != frame.depth_m.shape:
                raise ValueError(f"the colour image {np.shape(rgb)} is not on the depth image's grid "
                                 f"{frame.depth_m.shape}")
            if not cv2.imwrite(str(tmp / "rgb.png"), np.ascontiguousarray(srgb8(rgb)[..., ::-1])):   # cv2: BGR
                raise OSError(f"could not write {frame_dir / 'rgb.png'}")
        if frame.confidence is not None:
            np.save(tmp / "confidence.npy", np.asarray(frame.confidence, np.float32))
        for name, img in frame.images.items():
            if img is not None:
                np.save(tmp / f"image_{name}.npy", np.asarray(img))
        _json_dump(frame.intrinsics.to_open3d_json(), tmp / "intrinsics.json")
        files = {f.name: _file_record(f.read_bytes()) for f in sorted(tmp.iterdir())}
        meta = {"index": index, "seed": frame.seed, "sensor": frame.sensor, "preset": frame.preset,
                "T_world_cam": frame.T_world_cam.tolist(), "depth_scale_m": DEPTH_SCALE_M,
                "intrinsics": frame.intrinsics.to_dict(), "summary": frame.summary(),
                "images": sorted(k for k, v in frame.images.items() if v is not None),
                "provenance_codes": {c.name.lower(): int(c) for c in Provenance},
                "rgb": ({"file": "rgb.png", "encoding": "sRGB 8-bit (IEC 61966-2-1) of the linear image "
                         "image_rgb.npy clipped to [0, 1] (simsensors.colour.srgb8)", "registered_to_depth": True}
                        if rgb is not None else None),
                "meta": _plain(frame.meta), "files": files}
        _json_dump(meta, tmp / "frame.json")
        tmp.replace(frame_dir)
    except BaseException:
        with interrupts_deferred():
            shutil.rmtree(tmp, ignore_errors=True)
        raise


def _plain(obj):
    """``obj`` as the plain, strict JSON values it is written as (see :func:`_strict`)."""
    return _strict(json.loads(json.dumps(obj, default=functools.partial(json_default, as_text=True))))


_FRAME_NAME = re.compile(r"\d{6}")


def _frames_on_disk(frames_dir: Path) -> dict:
    """{index: path} of the frame entries (``NNNNNN``) in ``frames_dir`` ({} when there is no such folder)."""
    if not frames_dir.is_dir():
        return {}
    return {int(p.name): p for p in frames_dir.iterdir() if _FRAME_NAME.fullmatch(p.name)}


def _frame_complete(d: Path) -> bool:
    """A frame directory whose ``frame.json`` parses and records every file, each present with the size it
    records (the resume's check; the reader also checks the hashes)."""
    if not d.is_dir():
        return False
    meta = read_json_object(d / "frame.json")
    files = meta.get("files") if meta else None
    if not isinstance(files, dict) or not files:
        return False
    for name, rec in files.items():
        if not isinstance(rec, dict) or not _plain_name(name):
            return False
        try:
            if (d / name).stat().st_size != rec.get("bytes"):
                return False
        except OSError:
            return False
    return True


def dataset_complete(path, frames: int) -> bool:
    """Whether ``path`` holds a dataset (format marker) whose manifest claims ``frames`` frames, each complete
    on disk (every file its ``frame.json`` lists, with the recorded size: the resume's check)."""
    path = Path(path)
    m = read_json_object(path / "manifest.json")
    if not m or m.get("format") != FORMAT or m.get("frames") != frames:
        return False
    return all(_frame_complete(path / "frames" / f"{i:06d}") for i in range(frames))


def _plain_name(name) -> bool:
    return isinstance(name, str) and bool(name) and "/" not in name and "\0" not in name and name not in (".", "..")


def _whole(v, minimum: int = 0) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) and v >= minimum


def _manifest_problem(m: dict) -> str | None:
    """What makes the manifest object ``m`` unusable (wrong types of the fields the reader and the resume use),
    or None."""
    if "frames" in m and not _whole(m["frames"]):
        return f"'frames' is {m['frames']!r}, not a whole number >= 0"
    seeds = m.get("frame_seeds", [])
    if not isinstance(seeds, list) or not all(_whole(s) for s in seeds):
        return f"'frame_seeds' is {seeds!r}, not a list of whole numbers"
    if "seed" in m and not _whole(m["seed"]):
        return f"'seed' is {m['seed']!r}, not a whole number"
    for key in ("scene", "sensor"):
        if key in m and not isinstance(m[key], dict):
            return f"'{key}' is {m[key]!r}, not an object"
    if "stream" in m and not isinstance(m["stream"], bool):
        return f"'stream' is {m['stream']!r}, not true or false"
    return None


def _not_a_dataset(out: Path, old) -> str:
    fmt = old.get("format") if isinstance(old, dict) else None
    if isinstance(fmt, str) and fmt.startswith("simsensors-dataset/"):
        return (f"{out} holds a simsensors dataset of format {fmt!r}, this simsensors writes {FORMAT!r}; nothing "
                f"was changed; choose another --out")
    what = ("its manifest.json is not a simsensors manifest" if (out / "manifest.json").exists()
            else "there is no manifest.json")
    return (f"{out} is not empty and is not a simsensors dataset ({what} with \"format\": \"{FORMAT}\"); nothing "
            f"was changed; choose a new or empty directory")


@dataclass
class _Plan:
    """What a write into a dataset directory finds there (:func:`_plan_write`)."""

    fresh: bool                       # a new dataset: no complete frame there yet
    done: list                        # per frame asked for: complete already
    damaged: list = field(default_factory=list)   # frames asked for whose directory is there but incomplete
    old_frames: int = 0
    old: dict | None = None


def _owned(out: Path) -> dict | None:
    """Look at ``out`` (reading only) and raise :class:`DatasetError` unless this run may take its lock and
    write there: ``out`` new, empty (hidden files aside) or a dataset (its manifest carries the format
    marker) whose ``frames`` is a directory. Returns that manifest, or None for a new or empty directory."""
    try:
        if not out.exists():
            return None
        if not out.is_dir():
            raise DatasetError(f"{out} exists and is not a directory; choose an empty or new directory")
        if not visible_entries(out):
            return None
        old = read_json_object(out / "manifest.json")
        if old is None or old.get("format") != FORMAT:
            raise DatasetError(_not_a_dataset(out, old))
        fdir = out / "frames"
        if fdir.exists() and not fdir.is_dir():
            raise DatasetError(f"{out} is a damaged dataset: {fdir} is not a directory; nothing was changed; move "
                               f"it away or choose another --out")
    except OSError as e:
        raise DatasetError(f"cannot read {out}: {e.strerror or e}") from None
    return old


def _plan_write(out: Path, manifest: dict, frames: int, stream: bool) -> _Plan:
    """Look at ``out`` (reading only, under its lock) and raise :class:`DatasetError` if this run may not write
    there: not :func:`_owned`, a damaged manifest, another dataset, frames of another simsensors version or
    code."""
    old = _owned(out)
    if old is None:
        return _Plan(True, [False] * frames)
    mpath = out / "manifest.json"
    try:
        on_disk = _frames_on_disk(out / "frames")
        complete = {i for i, d in on_disk.items() if _frame_complete(d)}
    except OSError as e:
        raise DatasetError(f"cannot read {out}: {e.strerror or e}") from None
    damaged = sorted(i for i in on_disk if i < frames and i not in complete)
    if not complete:
        # a manifest without one complete frame (a run that failed or was stopped before its first frame):
        # start afresh
        return _Plan(True, [False] * frames, damaged)
    problem = _manifest_problem(old)
    if problem:
        raise DatasetError(f"{mpath} is damaged: {problem}; nothing was changed; choose another --out")
    keys = ("format", "scene", "sensor", "seed", "trajectory_indices")
    differs = (any(_strict(old.get(k)) != manifest.get(k) for k in keys)
               or bool(old.get("stream", False)) != bool(stream))
    # frames of another dataset, or of another version of the code, must not mix with these
    if differs:
        raise DatasetError(f"{out} already holds a different dataset (scene/sensor/seed/stream/poses differ); "
                           f"choose another --out")
    if old.get("package_version") != manifest["package_version"]:
        raise DatasetError(f"{out} holds frames written by simsensors {old.get('package_version')}, this "
                           f"is {manifest['package_version']}: frames of two versions would mix; choose "
                           f"another --out")
    if old.get("code_fingerprint") != manifest["code_fingerprint"]:
        raise DatasetError(f"{out} holds frames written by other simsensors code (code fingerprint "
                           f"{old.get('code_fingerprint')}, this is {manifest['code_fingerprint']}): frames "
                           f"of two codes would mix; choose another --out")
    return _Plan(False, [i in complete for i in range(frames)], damaged, int(old.get("frames", 0)), old)


def trajectory_indices(n_poses: int, frames: int, stride: int | None = None, spread: bool = False) -> list[int]:
    """Which of a trajectory's ``n_poses`` poses ``frames`` frames take: the first ``frames`` (default), every
    ``stride``-th from the first (``stride``), or ``frames`` poses spread evenly from the first to the last
    (``spread``: ``round(linspace(0, n_poses - 1, frames))``, all distinct). Raises :class:`DatasetError` when
    the trajectory is too short for what is asked."""
    if stride is not None and spread:
        raise DatasetError("give a stride or spread, not both")
    if stride is not None and (isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1):
        raise DatasetError(f"stride must be a whole number >= 1, got {stride!r}")
    if spread:
        if frames > n_poses:
            raise DatasetError(f"cannot spread {frames} frames over {n_poses} trajectory poses (at most one frame "
                               f"a pose)")
        if frames == 1:
            return [0]
        return [int(i) for i in np.round(np.linspace(0, n_poses - 1, frames)).astype(int)]
    k = int(stride or 1)
    need = k * (frames - 1) + 1
    if need > n_poses:
        what = f"{frames} frames" + (f" at stride {k}" if k > 1 else "")
        raise DatasetError(f"the trajectory has {n_poses} poses, {what} need{'s' if frames == 1 else ''} {need}")
    return list(range(0, need, k))


def _mesh_ply(vertices, faces) -> bytes:
    """Binary little-endian PLY of a triangle mesh (trimesh's exporter, vertices as given: no merging)."""
    return trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=False).export(
        file_type="ply", encoding="binary")


def _models(scene) -> tuple[list, dict]:
    """The ``models`` records of the manifest and {relative path: bytes} of the files they name."""
    records, files = [], {}
    for obj in scene.objects:
        m = object_model(obj)
        data = _mesh_ply(m["vertices_m"], m["faces"])
        rel = f"models/obj_{int(obj.instance_id):06d}.ply"
        lo, hi = m["vertices_m"].min(axis=0), m["vertices_m"].max(axis=0)
        ids = sorted({int(obj.instance_id), *(int(i) for i in obj.part_ids), *np.unique(m["face_instance"]).tolist()})
        records.append({"instance_id": int(obj.instance_id), "kind": obj.kind, "file": rel, **_file_record(data),
                        "units": "m", "T_world_model": m["T_world_model"].tolist(),
                        "n_vertices": int(len(m["vertices_m"])), "n_triangles": int(len(m["faces"])),
                        "bounds_model_m": [lo.tolist(), hi.tolist()], "instance_ids": ids,
                        "approximate": bool(m["approximate"])})
        files[rel] = data
    return records, files


def _localise_files(obj, files: dict, where: str, hashes: bool = False):
    """``obj`` (the manifest's scene or truth) with every mesh file it names (a ``path`` of a mesh object, a
    ``mesh_path`` of a truth) replaced by a copy under ``models/source/`` (added to ``files``), named by
    relative path, with its SHA-256 beside it (``KEY_sha256``) when ``hashes`` (the truth; a scene keeps to
    the scene-file schema, its copy's name carries the hash)."""
    if isinstance(obj, list):
        return [_localise_files(v, files, where, hashes) for v in obj]
    if not isinstance(obj, dict):
        return obj
    out = {}
    for k, v in obj.items():
        if k in ("path", "mesh_path") and isinstance(v, str) and Path(v).is_absolute() and Path(v).is_file():
            try:
                data = Path(v).read_bytes()
            except OSError as e:
                raise DatasetError(f"cannot copy {v} into the dataset ({where}): {e.strerror or e}") from None
            digest = hashlib.sha256(data).hexdigest()
            name = Path(v).name
            stem = name.split(".")[0]
            rel = f"models/source/{stem}-{digest[:12]}{name[len(stem):]}"
            files[rel] = data
            out[k] = rel
            if hashes:
                out[f"{k}_sha256"] = digest
        else:
            out[k] = _localise_files(v, files, where, hashes)
    return out


def _write_files(out: Path, files: dict, made: list) -> None:
    """Write the dataset-level files (models) that are missing or differ; a differing one is kept aside
    (``.NAME.damaged-K``), never overwritten."""
    for rel, data in files.items():
        path = out / rel
        for d in reversed(path.relative_to(out).parents[:-1]):
            if not (out / d).is_dir():
                (out / d).mkdir()
                made.append(out / d)
        if path.is_file():
            try:
                if path.read_bytes() == data:
                    continue
            except OSError:
                pass
        if os.path.lexists(path):
            os.replace(path, _aside(path))
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        try:
            tmp.write_bytes(data)
            tmp.replace(path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        made.append(path)


def _aside(frame_dir: Path) -> Path:
    """A free name to keep a damaged frame directory under: ``frames/.NNNNNN.damaged-K``."""
    k = 1
    while True:
        p = frame_dir.with_name(f".{frame_dir.name}.damaged-{k}")
        if not os.path.lexists(p):
            return p
        k += 1


def _json_dump_new(obj, path: Path, made: list) -> None:
    """:func:`_json_dump`, adding ``path`` to ``made`` if this write created it."""
    existed = os.path.lexists(path)
    _json_dump(obj, path)
    if not existed:
        made.append(path)


def write_dataset(scene, sensor, out_dir, frames: int = 1, seed: int = 0, progress=None,
                  stream: bool = False, poses: list[int] | None = None) -> dict:
    """Capture ``frames`` frames of ``scene`` with ``sensor`` into ``out_dir``.

    Frame ``i`` uses seed ``seed + i`` and, if the scene has a trajectory, pose ``trajectory[poses[i]]``;
    ``poses`` (a list of ``frames`` trajectory indices, e.g. from :func:`trajectory_indices` with a stride or
    spread) defaults to the first ``frames`` poses. The manifest records them (``trajectory_indices``).
    With ``stream`` the frames are one stream (:meth:`~simsensors.sensors.base.Sensor.capture_stream`:
    the device's temporal filter runs from frame to frame); otherwise each frame is a fresh device.
    Re-running with the same arguments resumes: complete frames are skipped, missing or damaged ones captured
    again (in a stream the skipped ones are captured again, unwritten, to rebuild the filter state, up to the
    last missing frame, so a resumed stream equals an uninterrupted one). ``out_dir`` must be new, empty
    (hidden files aside) or a simsensors dataset (its ``manifest.json`` carries ``"format":
    "simsensors-dataset/1"``); anything else raises :class:`DatasetError` before anything is written, and so
    do a path that is a file or too long, another run writing there (the directory's lock), a damaged
    dataset (``frames`` not a directory, a manifest of the wrong shape), a different dataset, and frames
    written by another simsensors version or by other code (the manifest's ``code_fingerprint``,
    :func:`simsensors.provenance.code_fingerprint`); so does an output that cannot be written. A new dataset
    whose first frame fails (a bad pose, a render error, an interrupt) is removed again, exactly the files
    and directories this run created, so the corrected command can run into the same directory; a manifest
    without any complete frame counts as such a failed start.

    Returns
    -------
    dict with ``written`` and ``skipped`` frame counts.
    """
    out = Path(out_dir)
    if isinstance(frames, (bool, np.bool_)) or not isinstance(frames, (int, np.integer)):
        raise DatasetError(f"frames must be a whole number >= 1, got {frames!r} ({type(frames).__name__})")
    frames = int(frames)
    if frames < 1:
        raise DatasetError(f"frames must be >= 1, got {frames}")
    try:
        seed = check_seed(seed)
        check_seed(seed + frames - 1, f"seed + frames - 1 (the last frame's seed; seed {seed}, {frames} frames)")
    except ValueError as e:
        raise DatasetError(str(e)) from None
    if poses is not None:
        if not scene.trajectory:
            raise DatasetError(f"scene {scene.name!r} has no trajectory to take poses from")
        if (not isinstance(poses, (list, tuple)) or len(poses) != frames
                or not all(_whole(i) and i < len(scene.trajectory) for i in poses)):
            raise DatasetError(f"poses must be {frames} trajectory indices in [0, {len(scene.trajectory) - 1}], "
                               f"got {poses!r}")
        poses = [int(i) for i in poses]
    elif scene.trajectory:
        poses = trajectory_indices(len(scene.trajectory), frames)
    extra = {}
    try:
        # a self-contained dataset: the meshes it renders and the files its scene and truth name, as its own files
        model_records, extra = _models(scene)
        scene_dict = _localise_files(scene.to_dict(), extra, "a mesh file of the scene")
        truth = _localise_files(scene.truth, extra, "a mesh file of the truth", hashes=True)
    except OSError as e:
        raise DatasetError(f"cannot build the truth models of scene {scene.name!r}: {e.strerror or e}") from None
    depth_K = sensor.depth_intrinsics
    manifest = {"format": FORMAT, "package_version": package_version(), "code_fingerprint": code_fingerprint(),
                "scene_name": scene.name,
                "scene_source": scene.source, "scene": scene_dict, "truth": truth, "models": model_records,
                "sensor": sensor.describe(), "seed": int(seed), "frame_seeds": [int(seed) + i for i in range(frames)],
                "frames": int(frames), "stream": bool(stream), "trajectory_indices": poses,
                "depth_png_scale_m": DEPTH_SCALE_M, "depth_png_units_per_m": round(1.0 / DEPTH_SCALE_M),
                "intrinsics": depth_K.to_dict()}
    manifest = _plain(manifest)
    try:
        # the directories this run would create (out and its missing parents), deepest first; one that is a
        # file would fail the mkdir (and the clean-up after it), so it is refused before anything is written
        missing, blocker = missing_dirs(out)
    except OutputError as e:
        raise DatasetError(str(e)) from None
    if blocker is not None and blocker != out:
        raise DatasetError(f"cannot write the dataset to {out}: {blocker} is a file, not a directory")
    _owned(out)                       # a refusal of a directory that is not this run's creates nothing
    try:                            # out and the parents this run creates (deepest first), and the lock
        made_dirs, lock = create_and_lock(out, "render", f"cannot write the dataset to {out}")
    except OutputError as e:
        raise DatasetError(str(e)) from None
    made = []                   # the files and directories this run creates inside out, in order
    plan = None
    try:
        # the rest of the checks now that no other run can write here (and the first again: one may have written
        # between the first look and the lock); a refusal leaves the directory as it was
        plan = _plan_write(out, manifest, frames, stream)
        lock.remove_leftovers("frames")     # a killed writer's half-written frame, as its lock info names it
        mpath = out / "manifest.json"
        fdirs = [out / "frames" / f"{i:06d}" for i in range(frames)]
        done = plan.done
        if not plan.fresh and plan.old_frames > manifest["frames"]:
            manifest["frames"] = plan.old["frames"]
            manifest["frame_seeds"] = plan.old["frame_seeds"]
        # the manifest claims only the frames written so far (it grows frame by frame): an interrupted run or a
        # resume that failed never leaves a manifest claiming frames that do not exist
        final = dict(manifest)
        # (a run stopped between a frame's rename and the manifest's update left one more frame than it claims:
        # the complete frames on disk count too)
        claimed = max(plan.old_frames, max((i + 1 for i in range(frames) if done[i]), default=0))
        if claimed < final["frames"]:
            manifest = {**final, "frames": claimed, "frame_seeds": final["frame_seeds"][:claimed]}
        try:
            # the manifest first: from now on the directory carries the dataset's marker
            _json_dump_new(manifest, mpath, made)
            _json_dump_new(depth_K.to_open3d_json(), out / "intrinsics.json", made)
            _write_files(out, extra, made)
            if not (out / "frames").is_dir():
                (out / "frames").mkdir()
                made.append(out / "frames")
        except OSError as e:
            raise DatasetError(f"cannot write the dataset to {out}: {e.strerror or e}") from None
        written = skipped = 0
        state = {} if stream else None
        last_missing = max((i for i in range(frames) if not done[i]), default=-1)
        for i in range(frames):
            pose = scene.trajectory[poses[i]] if scene.trajectory else None
            if done[i]:
                skipped += 1
                if state is not None and sensor.streams_state and i < last_missing:
                    sensor.capture(scene, seed=int(seed) + i, pose=pose, stream=state)   # feed the filter
                if progress:
                    progress(i, frames, "skipped")
                continue
            frame = sensor.capture(scene, seed=int(seed) + i, pose=pose, stream=state)
            if frame.intrinsics.to_dict() != depth_K.to_dict():
                raise DatasetError(f"frame {i}'s depth image has intrinsics {frame.intrinsics.to_dict()}, not the "
                                   f"{depth_K.to_dict()} the sensor declares (sensor.depth_intrinsics): a bug")
            replaced = None
            try:
                if os.path.lexists(fdirs[i]):                 # damaged: kept aside, never deleted
                    replaced = _aside(fdirs[i])
                    os.replace(fdirs[i], replaced)
                lock.update(writing=[str(_frame_tmp(fdirs[i]).relative_to(out))])
                write_frame(frame, fdirs[i], i)
            except OSError as e:
                raise DatasetError(f"cannot write frame {i} to {fdirs[i]}: {e.strerror or e}") from None
            written += 1
            if i + 1 > manifest["frames"]:
                manifest = {**final, "frames": i + 1, "frame_seeds": final["frame_seeds"][:i + 1]}
                try:
                    _json_dump(manifest, mpath)
                except OSError as e:
                    raise DatasetError(f"cannot update {mpath}: {e.strerror or e}") from None
            if progress:
                info = frame.summary()
                if replaced is not None:
                    info["replaced"] = str(replaced.relative_to(out))
                progress(i, frames, info)
        return {"written": written, "skipped": skipped, "out": str(out)}
    finally:
        with interrupts_deferred():
            # a new dataset without a complete frame (its first frame failed or was interrupted): remove what
            # this run created, newest first, and nothing else
            try:
                leave_nothing = plan is None or (
                    plan.fresh and not any(_frame_complete(d) for d in _frames_on_disk(out / "frames").values()))
            except OSError:
                leave_nothing = False
            if leave_nothing:
                for p in reversed(made):
                    try:
                        p.rmdir() if p.is_dir() and not p.is_symlink() else p.unlink()
                    except OSError:
                        pass
            lock.release(remove_lock_file=leave_nothing)
            if leave_nothing:
                remove_empty_dirs(made_dirs)


@dataclass
class Dataset:
    """A dataset directory. ``len(ds)``, ``ds[i]`` and iteration give :class:`Frame` objects.

    ``len(ds)`` is the number of frames the dataset holds: those its manifest claims (a frame on disk beyond
    the claim, left by a run stopped between writing a frame and updating the manifest, counts too). Every
    ``i`` in ``range(len(ds))`` is a valid index: a frame that is missing or damaged raises
    :class:`DatasetError` naming the dataset and the frame (not IndexError, which is for indexes beyond the
    dataset), and so does iteration when it reaches one; a resume (:func:`write_dataset`) captures it again."""

    path: Path
    manifest: dict

    def frame_dirs(self) -> list[Path]:
        """The frame directories on disk, in order (a damaged dataset may lack some)."""
        return [d for _, d in sorted(self._on_disk().items()) if d.is_dir()]

    def _on_disk(self) -> dict:
        try:
            return _frames_on_disk(self.path / "frames")
        except OSError as e:
            raise DatasetError(f"dataset {self.path}: cannot list its frames ({e.strerror or e})") from None

    def __len__(self) -> int:
        return max(int(self.manifest.get("frames", 0)), max(self._on_disk(), default=-1) + 1)

    def __iter__(self):
        for i in range(len(self)):
            yield _read_frame(self.path, i)

    def __getitem__(self, i: int) -> Frame:
        """Frame ``i`` (negative: from the end, as for a list)."""
        i = int(i)
        n = len(self)
        j = i + n if i < 0 else i
        if not 0 <= j < n:
            raise IndexError(f"frame {i} not in {self.path} ({n} frames)")
        return _read_frame(self.path, j)

    @property
    def stream(self) -> bool:
        """True when the frames are one stream (datasets written before streams existed: False)."""
        return bool(self.manifest.get("stream", False))

    @property
    def scene(self):
        """The scene, rebuilt from the manifest (mesh files from the dataset's own ``models/source/``)."""
        return scene_from_dict(self.manifest["scene"], source=f"{self.path}/manifest.json", base_dir=self.path)

    @property
    def intrinsics(self) -> Intrinsics:
        """The intrinsics of the depth images (every frame's; ``intrinsics.json``)."""
        d = self.manifest.get("intrinsics")
        if isinstance(d, dict):
            return Intrinsics.from_dict(d)
        return self[0].intrinsics

    @property
    def models(self) -> list[dict]:
        """The manifest's records of the truth meshes in ``models/`` (instance id, file, pose ``T_world_model``,
        SHA-256, ...); [] for datasets written before models were."""
        m = self.manifest.get("models", [])
        return m if isinstance(m, list) else []

    def model_mesh(self, instance_id: int) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices (V, 3) metres in the model frame, faces (F, 3))`` of the object ``instance_id``, read from
        ``models/`` and checked against the SHA-256 the manifest records."""
        rec = next((r for r in self.models if isinstance(r, dict) and r.get("instance_id") == int(instance_id)),
                   None)
        if rec is None:
            raise DatasetError(f"dataset {self.path} has no model of instance {instance_id} "
                               f"(models: {[r.get('instance_id') for r in self.models if isinstance(r, dict)]})")
        f = self.path / str(rec.get("file", ""))
        try:
            data = f.read_bytes()
        except OSError as e:
            raise DatasetError(f"dataset {self.path}: model {rec.get('file')} cannot be read "
                               f"({e.strerror or e})") from None
        if hashlib.sha256(data).hexdigest() != rec.get("sha256"):
            raise DatasetError(f"dataset {self.path}: model {rec.get('file')} is damaged (its SHA-256 is not the "
                               f"one the manifest records)")
        m = trimesh.load(io.BytesIO(data), file_type="ply", process=False, force="mesh")
        return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


# the files every frame has (datasets written before frame.json recorded its files: the others where present)
_REQUIRED = ("depth_m.npy", "truth_depth_m.npy", "invalid_reason.png")


def _read_frame(root: Path, i: int) -> Frame:
    d = root / "frames" / f"{i:06d}"
    where = f"dataset {root}, frame {i}"
    if not d.is_dir():
        raise DatasetError(f"{where} is missing (no directory {d}); rerun the render to capture it again")
    try:
        meta = json.loads((d / "frame.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(f"{where}: frame.json is missing (an incomplete frame)") from None
    except (OSError, ValueError) as e:
        raise DatasetError(f"{where}: frame.json cannot be read ({type(e).__name__}: {e})") from None
    if not isinstance(meta, dict):
        raise DatasetError(f"{where}: frame.json is not a JSON object")
    files = meta.get("files")
    if files is not None and not (isinstance(files, dict) and all(_plain_name(n) for n in files)):
        raise DatasetError(f"{where}: frame.json's 'files' is damaged")
    images = meta.get("images", [])
    if not isinstance(images, list) or not all(isinstance(n, str) for n in images):
        raise DatasetError(f"{where}: frame.json's 'images' is {images!r}, not a list of names")
    data = {}
    names = list(files) if files is not None else [n for n in (*_REQUIRED, *(f"image_{n}.npy" for n in images))]
    for name in names:
        try:
            b = (d / name).read_bytes()
        except FileNotFoundError:
            raise DatasetError(f"{where}: {name} is missing") from None
        except OSError as e:
            raise DatasetError(f"{where}: {name} cannot be read ({e.strerror or e})") from None
        if files is not None:
            rec = files[name] if isinstance(files[name], dict) else {}
            if len(b) != rec.get("bytes"):
                raise DatasetError(f"{where}: {name} is damaged ({len(b)} bytes, frame.json records "
                                   f"{rec.get('bytes')})")
            if hashlib.sha256(b).hexdigest() != rec.get("sha256"):
                raise DatasetError(f"{where}: {name} is damaged (its SHA-256 is not the one frame.json records)")
        data[name] = b
    if files is not None:
        absent = [n for n in (*_REQUIRED, *(f"image_{n}.npy" for n in images)) if n not in data]
        if absent:
            raise DatasetError(f"{where}: frame.json records no {', '.join(absent)}")

    def raw(name):
        if name in data:
            return data[name]
        if files is None and (d / name).is_file():     # an optional file of a frame without a file list
            try:
                return (d / name).read_bytes()
            except OSError as e:
                raise DatasetError(f"{where}: {name} cannot be read ({e.strerror or e})") from None
        return None

    def npy(name):
        b = raw(name)
        if b is None:
            return None
        try:
            return np.load(io.BytesIO(b), allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise DatasetError(f"{where}: {name} is not a readable .npy array ({e})") from None

    def png16(name):
        b = raw(name)
        if b is None:
            return None
        img = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_UNCHANGED) if b else None
        if img is None:
            raise DatasetError(f"{where}: {name} is not a readable PNG image")
        return img

    inst, mat = png16("instance_id.png"), png16("material_id.png")
    prov = png16("provenance.png")          # None in datasets written before provenance existed
    try:
        K = Intrinsics.from_dict(meta["intrinsics"])
        truth = Truth(npy("truth_depth_m.npy"), npy("truth_range_m.npy"), npy("truth_normals_cam.npy"),
                      inst.astype(np.int32) if inst is not None else None,
                      mat.astype(np.int32) if mat is not None else None, npy("truth_surface_id.npy"))
        return Frame(npy("depth_m.npy"), png16("invalid_reason.png"), K, np.asarray(meta["T_world_cam"]), truth,
                     confidence=npy("confidence.npy"), images={n: npy(f"image_{n}.npy") for n in images},
                     sensor=meta["sensor"], preset=meta["preset"], seed=meta["seed"], meta=meta.get("meta", {}),
                     provenance=prov)
    except DatasetError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise DatasetError(f"{where}: frame.json or its arrays are damaged ({type(e).__name__}: {e})") from None


def open_dataset(path) -> Dataset:
    """Open a dataset directory written by :func:`write_dataset` / ``simsensors render``. A directory that is
    not one, or whose manifest is unreadable or of the wrong shape, raises :class:`DatasetError`."""
    p = Path(path)
    m = p / "manifest.json"
    if not m.is_file():
        raise DatasetError(f"{p} is not a simsensors dataset (no manifest.json)")
    try:
        manifest = json.loads(m.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise DatasetError(f"{m} cannot be read ({type(e).__name__}: {e}): not a readable simsensors "
                           f"dataset") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        fmt = manifest.get("format") if isinstance(manifest, dict) else type(manifest).__name__
        raise DatasetError(f"{p}: unsupported dataset format {fmt!r}")
    problem = _manifest_problem(manifest)
    if problem:
        raise DatasetError(f"{m} is damaged: {problem}")
    if not (p / "frames").is_dir():
        raise DatasetError(f"{p} has a manifest but no frames/ directory: an incomplete or damaged dataset")
    return Dataset(p, manifest)
