"""Log a simsensors dataset to Rerun (https://rerun.io), the optional ``view`` extra.

:func:`view_dataset` reads a dataset (:func:`simsensors.open_dataset`) and logs, per frame on the sequence
timeline ``frame`` (the frame index):

``world/camera``                  ``Transform3D``, camera to world (``frame.T_world_cam``)
``world/camera/image``            ``Pinhole`` of the frame's intrinsics, OpenCV axes (x right, y down, z forward)
``world/camera/image/depth``      ``DepthImage`` in metres (``meter=1``); invalid pixels (NaN) are 0, Rerun's
                                  "no depth"
``world/camera/image/rgb``        ``Image``, 8-bit sRGB of ``images["rgb"]`` (linear RGB; ``simsensors.colour.srgb8``)
``world/camera/image/instance``   ``SegmentationImage`` of ``truth.instance_id``, labelled with the objects' kinds
``world/camera/image/error_m``    ``Image`` (float32, one channel): ``depth_m - truth.depth_m`` in metres, NaN
                                  where either is missing
``world/camera/image/invalid_reason``  ``SegmentationImage`` of the ``Invalid`` flags, labelled with their names
``world/camera/image/provenance`` ``SegmentationImage`` of ``frame.provenance`` (where frames have one)
``world/points``                  ``Points3D``: the valid points in the world frame (at most ``max_points``,
                                  an even subsample; coloured by the RGB image where there is one)

and once (static) the truth meshes of ``ds.models`` (where the dataset lists them) as ``Mesh3D`` under
``world/truth/instance_<id>``, posed by a ``Transform3D`` of their ``T_world_model``.

Rerun is imported on first use (:class:`simsensors._optional.LazyModule`); without it :func:`view_dataset`
raises ``ImportError`` with :data:`VIEW_EXTRA_MESSAGE`.
"""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import numpy as np

from .._optional import LazyModule, trimesh
from ..colour import srgb8
from ..dataset import open_dataset
from ..frame import Invalid, Provenance

__all__ = ["view_dataset", "log_dataset", "log_frame", "log_models", "check_save_path", "ViewError",
           "ViewExtraMissing", "VIEW_EXTRA_MESSAGE", "PROVENANCE_LABELS", "MAX_POINTS"]


class ViewError(ValueError):
    """A request the viewer refuses before it writes anything (an existing ``--save`` file, a bad frame
    selection); the message says why."""


class ViewExtraMissing(ImportError):
    """Rerun is not installed (the ``view`` extra); the message says what to install."""


#: what a missing Rerun raises
VIEW_EXTRA_MESSAGE = "the viewer needs the 'view' extra: pip install 'simsensors[view]'"

#: Rerun, loaded when first used (the optional ``view`` extra)
rr = LazyModule("rerun", "pip install 'simsensors[view]'")

#: the labels of ``frame.provenance``'s codes (``simsensors.frame.Provenance``: "none", "measured", ...)
PROVENANCE_LABELS = {int(p): p.name.lower().replace("_", " ") for p in Provenance}

#: the default cap on the points logged per frame
MAX_POINTS = 200_000


def _rerun():
    """The ``rerun`` module, or :class:`ViewExtraMissing` (an ``ImportError``) with :data:`VIEW_EXTRA_MESSAGE`."""
    try:
        rr._load()
    except ImportError as e:
        raise ViewExtraMissing(VIEW_EXTRA_MESSAGE) from e
    return rr


def _annotation(labels: dict):
    return rr.AnnotationContext([(int(k), str(v)) for k, v in sorted(labels.items())])


def _instance_labels(manifest: dict) -> dict:
    """instance id -> "kind" (with the object's name where it has one) from the dataset's resolved truth."""
    out = {0: "background"}
    objects = (manifest.get("truth") or {}).get("objects") or []
    for o in objects:
        if isinstance(o, dict) and isinstance(o.get("instance_id"), int):
            out[o["instance_id"]] = str(o.get("name") or o.get("kind") or f"instance {o['instance_id']}")
    return out


def _subsample(n: int, max_points: int) -> np.ndarray | slice:
    """Indices of an even subsample of ``n`` items, at most ``max_points`` (all when there are fewer)."""
    if max_points is None or n <= max_points:
        return slice(None)
    return np.linspace(0, n - 1, max_points).round().astype(np.int64)


def log_frame(rec, frame, index: int, *, max_points: int = MAX_POINTS, instance_labels: dict | None = None) -> None:
    """Log one :class:`~simsensors.frame.Frame` at ``frame = index`` on the timeline ``frame`` of ``rec``."""
    _rerun()
    rec.set_time("frame", sequence=int(index))
    K, T = frame.intrinsics, frame.T_world_cam
    rec.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
    rec.log("world/camera/image", rr.Pinhole(image_from_camera=K.K, resolution=[K.width, K.height],
                                             camera_xyz=rr.ViewCoordinates.RDF))
    base = "world/camera/image"
    depth = np.where(frame.valid, frame.depth_m, np.float32(0.0)).astype(np.float32)
    rec.log(f"{base}/depth", rr.DepthImage(depth, meter=1.0))
    rgb = frame.images.get("rgb")
    if rgb is not None:
        rec.log(f"{base}/rgb", rr.Image(srgb8(rgb), color_model="RGB"))
    truth = frame.truth
    if truth.instance_id is not None:
        if instance_labels:
            rec.log(f"{base}/instance", _annotation(instance_labels))
        rec.log(f"{base}/instance", rr.SegmentationImage(np.asarray(truth.instance_id).astype(np.uint16)))
    if truth.depth_m is not None:
        err = (frame.depth_m.astype(np.float32) - np.asarray(truth.depth_m, dtype=np.float32))
        rec.log(f"{base}/error_m", rr.Image(err, color_model="L"))
    reason = np.asarray(frame.invalid_reason, dtype=np.uint16)
    rec.log(f"{base}/invalid_reason",
            _annotation({int(v): "valid" if v == 0 else "|".join(Invalid.describe(int(v)))
                         for v in np.unique(reason)}))
    rec.log(f"{base}/invalid_reason", rr.SegmentationImage(reason))
    prov = getattr(frame, "provenance", None)
    if prov is not None:
        rec.log(f"{base}/provenance", _annotation(PROVENANCE_LABELS))
        rec.log(f"{base}/provenance", rr.SegmentationImage(np.asarray(prov, dtype=np.uint8)))
    pts = getattr(frame, "points_world", None)
    pts = pts() if callable(pts) else pts
    if pts is None:
        pts = frame.points_m("world")
    pts = np.asarray(pts, dtype=np.float64)
    keep = _subsample(len(pts), max_points)
    colours = srgb8(rgb)[frame.valid][keep] if rgb is not None and len(pts) == int(frame.valid.sum()) else None
    rec.log("world/points", rr.Points3D(pts[keep].astype(np.float32), colors=colours))


def log_models(rec, root, models, mesh=None) -> int:
    """Log the truth meshes ``models`` (dicts with ``instance_id``, ``file`` relative to ``root``, a PLY in
    metres in the model frame, and ``T_world_model``) as static ``Mesh3D`` posed in the world by a static
    ``Transform3D``. ``mesh(instance_id) -> (vertices, faces)`` reads one (``Dataset.model_mesh``, which checks
    the file's SHA-256); without it the files are read with trimesh. Returns how many were logged."""
    _rerun()
    n = 0
    for m in models or []:
        iid = int(m["instance_id"])
        T = np.asarray(m.get("T_world_model", np.eye(4)), dtype=np.float64)
        if mesh is not None:
            v, f = mesh(iid)
        else:
            tm = trimesh.load(str(Path(root) / m["file"]), force="mesh", process=False)
            v, f = tm.vertices, tm.faces
        v, f = np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)
        normals = trimesh.Trimesh(v, f, process=False).vertex_normals
        path = f"world/truth/instance_{iid}"
        rec.log(path, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=True)
        rec.log(path, rr.Mesh3D(vertex_positions=v.astype(np.float32), triangle_indices=f.astype(np.uint32),
                                vertex_normals=np.asarray(normals, dtype=np.float32),
                                class_ids=np.full(len(v), iid, dtype=np.uint16)), static=True)
        n += 1
    return n


def _frame_indices(n: int, frames) -> list[int]:
    if frames is None:
        return list(range(n))
    if isinstance(frames, (int, np.integer)) and not isinstance(frames, bool):
        if frames < 1:
            raise ViewError(f"frames must be >= 1, got {frames}")
        return list(range(min(int(frames), n)))
    idx = [int(i) for i in frames]
    bad = [i for i in idx if not -n <= i < n]
    if bad:
        raise ViewError(f"frame(s) {bad} not in the dataset ({n} frames)")
    return [i % n for i in idx]


def log_dataset(rec, ds, *, frames=None, max_points: int = MAX_POINTS) -> int:
    """Log the frames of the :class:`~simsensors.dataset.Dataset` ``ds`` (all, the first ``frames`` when an
    int, or those indices) and its truth meshes to ``rec``. Returns the number of frames logged."""
    _rerun()
    labels = _instance_labels(ds.manifest)
    rec.log("world/truth", _annotation(labels), static=True)
    log_models(rec, ds.path, getattr(ds, "models", None), getattr(ds, "model_mesh", None))
    idx = _frame_indices(len(ds), frames)
    for i in idx:
        log_frame(rec, ds[i], i, max_points=max_points, instance_labels=labels)
    return len(idx)


def check_save_path(save) -> Path:
    """The ``.rrd`` path ``save`` if it can be written without touching anything: a new file in an existing
    directory; else :class:`ViewError` saying why (an existing file is never overwritten)."""
    p = Path(save)
    if p.suffix.lower() != ".rrd":
        raise ViewError(f"--save must name a .rrd file, got {str(save)!r}")
    if os.path.lexists(p):
        raise ViewError(f"{p} exists; refusing to overwrite it (choose a new file name)")
    if not p.parent.is_dir():
        raise ViewError(f"the directory of {p} does not exist")
    return p


def _publish(tmp: Path, dest: Path) -> None:
    """Give the finished ``tmp`` its name ``dest`` without ever replacing a file that appeared there meanwhile:
    a hard link (fails if ``dest`` exists), else a rename after a last check."""
    try:
        os.link(tmp, dest)
    except FileExistsError:
        raise ViewError(f"{dest} appeared while the recording was written; refusing to overwrite it") from None
    except OSError:        # a file system without hard links
        if os.path.lexists(dest):
            raise ViewError(f"{dest} appeared while the recording was written; refusing to overwrite it") from None
        os.replace(tmp, dest)
        return
    tmp.unlink()


def _spawn_viewer(rec) -> None:
    """``rec.spawn()``, finding the viewer executable that ``pip install rerun-sdk`` put beside this Python even
    when that directory is not on PATH (``.venv/bin/simsensors view`` without an activated environment). No
    display (Linux without ``DISPLAY`` or ``WAYLAND_DISPLAY``), or a viewer that cannot start, is a
    :class:`ViewError` of one line, raised before anything is logged."""
    if sys.platform.startswith("linux") and not any(os.environ.get(v) for v in
                                                    ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")):
        raise ViewError("no display to show the Rerun viewer on (DISPLAY and WAYLAND_DISPLAY are unset); write a "
                        "recording with --save FILE.rrd and open it where there is one (`rerun FILE.rrd`)")
    here = os.path.dirname(sys.executable)
    old = os.environ.get("PATH")
    add = shutil.which("rerun") is None and shutil.which("rerun", path=here) is not None
    try:
        if add:
            os.environ["PATH"] = here + (os.pathsep + old if old else "")
        rec.spawn()
    except RuntimeError as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ViewError(f"cannot start the Rerun viewer ({first}); write a recording with --save FILE.rrd "
                        f"(view_dataset(..., save=...)) and open it with `rerun FILE.rrd`") from None
    finally:
        if add:
            if old is None:
                os.environ.pop("PATH", None)
            else:
                os.environ["PATH"] = old


def view_dataset(path, save=None, spawn: bool = True, max_points: int = MAX_POINTS, frames=None):
    """Show the dataset at ``path`` in Rerun.

    Parameters
    ----------
    path : dataset directory (``simsensors render``, :func:`simsensors.dataset.write_dataset`)
    save : a new ``.rrd`` file to write the recording to instead of showing it (no viewer is started); an
        existing file is refused (:class:`ViewError`), and the file appears complete or not at all (written under
        a temporary name in the same directory, then linked to its name, which fails rather than replace a
        file that appeared meanwhile)
    spawn : without ``save``, start a Rerun viewer and stream the recording to it; False: return the
        ``rerun.RecordingStream`` with the data buffered in memory (for ``rec.notebook_show()`` or a sink of
        your own)
    max_points : cap on the world points logged per frame (an even subsample)
    frames : None (all), an int (the first N) or a list of frame indices

    Returns
    -------
    The path written (``save``), None (``spawn``) or the recording (neither).
    """
    _rerun()
    dest = check_save_path(save) if save is not None else None
    ds = open_dataset(path)
    _frame_indices(len(ds), frames)           # bad frame selections before any file is created
    rec = rr.RecordingStream("simsensors", recording_id=f"simsensors:{Path(path).resolve()}")
    if dest is None:
        if spawn:
            _spawn_viewer(rec)
        log_dataset(rec, ds, frames=frames, max_points=max_points)
        if not spawn:
            return rec
        rec.flush()
        return None
    tmp = dest.with_name(f".{dest.stem}.{os.getpid()}.tmp.rrd")
    try:
        rec.save(str(tmp))
        log_dataset(rec, ds, frames=frames, max_points=max_points)
        rec.flush()
        rec.disconnect()
        _publish(tmp, dest)
    finally:
        try:
            rec.disconnect()
        finally:
            if tmp.exists():
                tmp.unlink()
    return dest
