"""Self-describing dataset directories.

Layout::

    DIR/manifest.json            format, package version, code fingerprint, resolved scene, sensor (name,
                                 preset, parameters), seeds, depth PNG scale, frame count
    DIR/intrinsics.json          Open3D PinholeCameraIntrinsic JSON of the depth images
    DIR/frames/000000/
        depth.png                uint16 depth, value * depth_scale_m = metres, 0 = invalid (TUM/BOP style)
        depth_m.npy              float32 z-depth, NaN invalid (lossless)
        truth_depth_m.npy        float32 exact z-depth, NaN = no surface
        truth_range_m.npy        float32 exact distance along the pixel ray, NaN = no surface
        truth_normals_cam.npy    float32 (H, W, 3) exact unit normals in the camera frame
        instance_id.png          uint16 instance mask (0 = background)
        material_id.png          uint16 material ids
        invalid_reason.png       uint16 Invalid flags
        confidence.npy           float32 (if the sensor gives one)
        image_<name>.npy         extra images (IR, RGB, amplitude, disparity ...)
        intrinsics.json          Open3D intrinsics JSON
        frame.json               pose T_world_cam, seed, depth scale, summary

Each frame is written into a temporary directory and renamed into place, so a crash never leaves a
half-written frame; a re-run skips frames that are complete. A new dataset whose first frame fails leaves
nothing behind. The JSON files are strict JSON: a non-finite number (e.g. the ideal sensor's
``max_range_m = inf``) is written as the string ``"inf"``, ``"-inf"`` or ``"nan"``.
"""
from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._optional import cv2
from ..frame import Frame, Truth
from ..provenance import code_fingerprint, package_version
from ..scene.camera import Intrinsics
from ..scene.loading import scene_from_dict
from ..sensors.base import check_seed

__all__ = ["DEPTH_SCALE_M", "DatasetError", "write_dataset", "open_dataset", "Dataset", "write_frame"]

FORMAT = "simsensors-dataset/1"
# TUM RGB-D convention: 5000 units per metre (0.2 mm steps, up to 13.1 m; the Basler ToF's 13.3 m
# maximum range just saturates). Written in the manifest and every frame.json.
DEPTH_SCALE_M = 1.0 / 5000.0


class DatasetError(ValueError):
    """A dataset directory that cannot be written or read as asked."""


def _imwrite16(path: Path, img: np.ndarray) -> None:
    if not cv2.imwrite(str(path), np.ascontiguousarray(img.astype(np.uint16))):
        raise OSError(f"could not write {path}")


def _imread16(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"cannot read {path}")
    return img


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
        tmp.write_text(json.dumps(_strict(json.loads(json.dumps(obj, default=_json_default))), indent=1,
                                  sort_keys=False, allow_nan=False), encoding="utf-8")
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def depth_to_png16(depth_m: np.ndarray, scale_m: float = DEPTH_SCALE_M) -> np.ndarray:
    """uint16 depth image: round(depth / scale), 0 where invalid or beyond the representable range."""
    d = np.asarray(depth_m, dtype=np.float64) / scale_m
    out = np.zeros(d.shape, np.uint16)
    ok = np.isfinite(d) & (d > 0) & (d < 65535.5)
    out[ok] = np.round(d[ok]).astype(np.uint16)
    return out


def write_frame(frame: Frame, frame_dir: Path, index: int) -> None:
    """Write one frame atomically into ``frame_dir`` (which must not exist)."""
    frame_dir = Path(frame_dir)
    tmp = frame_dir.with_name(f".{frame_dir.name}.tmp-{os.getpid()}")
    if tmp.exists():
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
        _imwrite16(tmp / "invalid_reason.png", frame.invalid_reason)
        if frame.confidence is not None:
            np.save(tmp / "confidence.npy", np.asarray(frame.confidence, np.float32))
        for name, img in frame.images.items():
            if img is not None:
                np.save(tmp / f"image_{name}.npy", np.asarray(img))
        _json_dump(frame.intrinsics.to_open3d_json(), tmp / "intrinsics.json")
        meta = {"index": index, "seed": frame.seed, "sensor": frame.sensor, "preset": frame.preset,
                "T_world_cam": frame.T_world_cam.tolist(), "depth_scale_m": DEPTH_SCALE_M,
                "intrinsics": frame.intrinsics.to_dict(), "summary": frame.summary(),
                "images": sorted(k for k, v in frame.images.items() if v is not None),
                "meta": _plain(frame.meta)}
        _json_dump(meta, tmp / "frame.json")
        tmp.replace(frame_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _plain(obj):
    """``obj`` as the plain, strict JSON values it is written as (see :func:`_strict`)."""
    return _strict(json.loads(json.dumps(obj, default=lambda o: _json_default(o) if isinstance(
        o, (np.ndarray, np.floating, np.integer)) else str(o))))


def missing_dirs(out) -> tuple[list, Path | None]:
    """The directories a write into ``out`` would create (``out`` and its missing parents, deepest first), and
    the first existing ancestor (or ``out`` itself) that is a file, which would make that fail (None if none).
    One place for the output-path check of datasets, studies and the demo."""
    out = Path(out)
    missing = []
    for d in (out, *out.parents):
        if d.exists():
            return missing, (None if d.is_dir() else d)
        missing.append(d)
    return missing, None


def write_dataset(scene, sensor, out_dir, frames: int = 1, seed: int = 0, progress=None,
                  stream: bool = False) -> dict:
    """Capture ``frames`` frames of ``scene`` with ``sensor`` into ``out_dir``.

    Frame ``i`` uses seed ``seed + i`` and, if the scene has a trajectory, pose ``trajectory[i]``.
    With ``stream`` the frames are one stream (:meth:`~simsensors.sensors.base.Sensor.capture_stream`:
    the device's temporal filter runs from frame to frame); otherwise each frame is a fresh device.
    Re-running with the same arguments resumes: complete frames are skipped (in a stream they are
    captured again, unwritten, to rebuild the filter state, up to the last missing frame, so a resumed
    stream equals an uninterrupted one). Running into a directory that holds a different dataset, or frames
    written by another simsensors version or by other code (the manifest's ``code_fingerprint``,
    :func:`simsensors.provenance.code_fingerprint`), or into a path that is a file, raises :class:`DatasetError`
    before anything is written; so does an output that cannot be written. A new dataset whose first frame
    fails (a bad pose, a render error, an interrupt) is removed again, so the corrected command can run into
    the same directory; a manifest without any complete frame counts as such a failed start.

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
    if scene.trajectory and frames > len(scene.trajectory):
        raise DatasetError(f"scene {scene.name!r} has {len(scene.trajectory)} trajectory poses, "
                           f"asked for {frames} frames")
    manifest = {"format": FORMAT, "package_version": package_version(), "code_fingerprint": code_fingerprint(),
                "scene_name": scene.name,
                "scene_source": scene.source, "scene": scene.to_dict(), "truth": scene.truth,
                "sensor": sensor.describe(), "seed": int(seed), "frame_seeds": [int(seed) + i for i in range(frames)],
                "frames": int(frames), "stream": bool(stream), "depth_png_scale_m": DEPTH_SCALE_M,
                "depth_png_units_per_m": round(1.0 / DEPTH_SCALE_M)}
    manifest = _plain(manifest)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out} exists and is not a directory; choose an empty or new directory")
    # the directories this run would create (out and its missing parents), deepest first; one that is a file
    # would fail the mkdir (and did, inside the clean-up, until stop 17)
    missing, blocker = missing_dirs(out)
    if blocker is not None:
        raise DatasetError(f"cannot write the dataset to {out}: {blocker} is a file, not a directory")
    mpath = out / "manifest.json"
    fdirs = [out / "frames" / f"{i:06d}" for i in range(frames)]
    done = [(d / "frame.json").is_file() for d in fdirs]
    any_complete = out.is_dir() and (out / "frames").is_dir() and any(
        (d / "frame.json").is_file() for d in (out / "frames").iterdir() if d.is_dir())
    fresh = True
    if mpath.exists():
        # a manifest without one complete frame (a run that failed before its first frame, or was killed
        # while writing the manifest): start afresh whatever it holds
        if any_complete:
            try:
                old = _strict(json.loads(mpath.read_text(encoding="utf-8")))
            except (OSError, ValueError) as e:
                raise DatasetError(f"{mpath} cannot be read ({type(e).__name__}: {e}); choose another "
                                   f"--out") from None
            keys = ("format", "scene", "sensor", "seed")
            differs = (any(old.get(k) != manifest.get(k) for k in keys)
                       or bool(old.get("stream", False)) != bool(stream))
            # frames of another dataset, or of another version of the code, must not mix with these
            if differs:
                raise DatasetError(f"{out} already holds a different dataset (scene/sensor/seed/stream differ); "
                                   f"choose another --out")
            if old.get("package_version") != manifest["package_version"]:
                raise DatasetError(f"{out} holds frames written by simsensors {old.get('package_version')}, this "
                                   f"is {manifest['package_version']}: frames of two versions would mix; choose "
                                   f"another --out")
            if old.get("code_fingerprint") != manifest["code_fingerprint"]:
                raise DatasetError(f"{out} holds frames written by other simsensors code (code fingerprint "
                                   f"{old.get('code_fingerprint')}, this is {manifest['code_fingerprint']}): frames "
                                   f"of two codes would mix; choose another --out")
            fresh = False
            if old.get("frames", 0) > manifest["frames"]:
                manifest["frames"] = old["frames"]
                manifest["frame_seeds"] = old["frame_seeds"]
            old_frames = int(old.get("frames", 0))
    elif out.exists() and any(out.iterdir()):
        raise DatasetError(f"{out} exists and is not a simsensors dataset; choose an empty or new directory")
    created = missing
    # the manifest claims only the frames written so far (it grows frame by frame): an interrupted run or a
    # resume that failed never leaves a manifest claiming frames that do not exist
    final = dict(manifest)
    # (a run stopped between a frame's rename and the manifest's update left one more frame than it claims:
    # the complete frames on disk count too)
    claimed = max(0 if fresh else old_frames, max((i + 1 for i in range(frames) if done[i]), default=0))
    if claimed < final["frames"]:
        manifest = {**final, "frames": claimed, "frame_seeds": final["frame_seeds"][:claimed]}
    try:
        (out / "frames").mkdir(parents=True, exist_ok=True)
        for stale in (out / "frames").glob(".*.tmp-*"):
            shutil.rmtree(stale, ignore_errors=True)
        _json_dump(manifest, mpath)
        _json_dump(sensor.intrinsics.to_open3d_json(), out / "intrinsics.json")
    except OSError as e:
        _remove_new_dataset(out, created, fresh)
        raise DatasetError(f"cannot write the dataset to {out}: {e.strerror or e}") from None
    written = skipped = 0
    state = {} if stream else None
    last_missing = max((i for i in range(frames) if not done[i]), default=-1)
    try:
        for i in range(frames):
            pose = scene.trajectory[i] if scene.trajectory else None
            if done[i]:
                skipped += 1
                if state is not None and sensor.streams_state and i < last_missing:
                    sensor.capture(scene, seed=int(seed) + i, pose=pose, stream=state)   # feed the filter
                if progress:
                    progress(i, frames, "skipped")
                continue
            frame = sensor.capture(scene, seed=int(seed) + i, pose=pose, stream=state)
            try:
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
                progress(i, frames, frame.summary())
    except BaseException:
        if fresh and written == 0:
            _remove_new_dataset(out, created, fresh)
        raise
    return {"written": written, "skipped": skipped, "out": str(out)}


def _remove_new_dataset(out: Path, created: list, fresh: bool) -> None:
    """Undo a new dataset that has no complete frame: its manifest, intrinsics and frames folder, and
    ``out`` itself if this run created it."""
    if not fresh:
        return
    for name in ("manifest.json", "intrinsics.json"):
        try:
            (out / name).unlink(missing_ok=True)
        except OSError:
            pass
    frames_dir = out / "frames"
    try:
        if frames_dir.is_dir() and not any((d / "frame.json").is_file() for d in frames_dir.iterdir()
                                           if d.is_dir()):
            shutil.rmtree(frames_dir, ignore_errors=True)
    except OSError:
        pass
    for d in created:                          # deepest first: out, then the parents this run made
        try:
            d.rmdir()
        except OSError:
            pass


@dataclass
class Dataset:
    """A dataset directory. ``len(ds)``, ``ds[i]`` and iteration give :class:`Frame` objects."""

    path: Path
    manifest: dict

    def frame_dirs(self) -> list[Path]:
        return sorted(p for p in (self.path / "frames").iterdir() if p.is_dir() and not p.name.startswith("."))

    def __len__(self) -> int:
        return len(self.frame_dirs())

    def __iter__(self):
        for d in self.frame_dirs():
            yield _read_frame(d)

    def __getitem__(self, i: int) -> Frame:
        """Frame ``i`` (negative: from the end, as for a list)."""
        i = int(i)
        if i < 0:
            dirs = self.frame_dirs()
            if -i > len(dirs):
                raise IndexError(f"frame {i} not in {self.path} ({len(dirs)} frames)")
            return _read_frame(dirs[i])
        d = self.path / "frames" / f"{i:06d}"
        if not d.is_dir():
            raise IndexError(f"frame {i} not in {self.path}")
        return _read_frame(d)

    @property
    def stream(self) -> bool:
        """True when the frames are one stream (datasets written before streams existed: False)."""
        return bool(self.manifest.get("stream", False))

    @property
    def scene(self):
        return scene_from_dict(self.manifest["scene"], source=f"{self.path}/manifest.json")


def _read_frame(d: Path) -> Frame:
    meta = json.loads((d / "frame.json").read_text(encoding="utf-8"))
    K = Intrinsics.from_dict(meta["intrinsics"])
    load = lambda n: np.load(d / n) if (d / n).is_file() else None  # noqa: E731
    inst = _imread16(d / "instance_id.png").astype(np.int32) if (d / "instance_id.png").is_file() else None
    mat = _imread16(d / "material_id.png").astype(np.int32) if (d / "material_id.png").is_file() else None
    truth = Truth(load("truth_depth_m.npy"), load("truth_range_m.npy"), load("truth_normals_cam.npy"), inst, mat)
    images = {n: np.load(d / f"image_{n}.npy") for n in meta.get("images", [])}
    return Frame(load("depth_m.npy"), _imread16(d / "invalid_reason.png"), K, np.asarray(meta["T_world_cam"]),
                 truth, confidence=load("confidence.npy"), images=images, sensor=meta["sensor"],
                 preset=meta["preset"], seed=meta["seed"], meta=meta.get("meta", {}))


def open_dataset(path) -> Dataset:
    """Open a dataset directory written by :func:`write_dataset` / ``simsensors render``."""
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
    if not (p / "frames").is_dir():
        raise DatasetError(f"{p} has a manifest but no frames/ directory: an incomplete or damaged dataset")
    return Dataset(p, manifest)
