"""What the exporters share: their errors, the one output rule (a new or empty directory, written through a
hidden staging folder and moved into place, nothing left behind on failure), the frame clock, quaternions and
the image encodings of a frame's depth and colour."""
from __future__ import annotations

import math
import os
import shutil
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .._files import (OutputError, create_and_lock, interrupts_deferred, missing_dirs, remove_empty_dirs,
                      visible_entries)
from .._optional import cv2
from ..colour import srgb8
from ..dataset import DatasetError, open_dataset
from ..dataset.io import DEPTH_SCALE_M, depth_to_png16

__all__ = ["ExportError", "ExportExtraMissing", "ROS_EXTRA_MESSAGE", "open_source", "export_output", "frame_times",
           "quaternion_xyzw", "depth_png16", "rgb_png8", "has_colour", "iter_frames", "png_bytes", "MAX_FPS",
           "MAX_TIME_S"]

#: what a missing ``rosbags`` raises
ROS_EXTRA_MESSAGE = "the rosbag2 export needs the 'ros' extra: pip install 'simsensors[ros]'"

#: the highest frame rate the exporters take (TUM names files by timestamps with microsecond digits)
MAX_FPS = 10000.0
#: the latest time a frame may have: ROS 2's ``builtin_interfaces/Time.sec`` is a signed 32-bit number
MAX_TIME_S = float(2 ** 31 - 1)


class ExportError(ValueError):
    """An export refused before anything is written (a bad option, an output directory that is not new or empty,
    a dataset the format cannot hold), or one that failed and removed what it had created. The message says
    why in one line."""


class ExportExtraMissing(ExportError, ImportError):
    """An optional dependency of one export format is not installed (``rosbags``: the ``ros`` extra)."""


def open_source(path):
    """The dataset at ``path`` (:func:`simsensors.open_dataset`), with its frame count checked."""
    try:
        ds = open_dataset(path)
        n = len(ds)
    except DatasetError as e:
        raise ExportError(str(e)) from None
    if n < 1:
        raise ExportError(f"dataset {path} holds no frame to export")
    return ds


def frame_times(n: int, fps, t0) -> list[int]:
    """The time stamps of ``n`` frames in nanoseconds: frame ``i`` at ``t0 + i / fps`` seconds (``t0``: the
    first frame's time, seconds since the Unix epoch; 0 by default, a clock that starts with the dataset)."""
    for name, v in (("fps", fps), ("t0", t0)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
            raise ExportError(f"{name} must be a finite number, got {v!r}")
    fps, t0 = float(fps), float(t0)
    if not 0 < fps <= MAX_FPS:
        raise ExportError(f"fps must be in (0, {MAX_FPS:g}] frames per second, got {fps:g}")
    last = t0 + (n - 1) / fps
    if t0 < 0 or last > MAX_TIME_S:
        raise ExportError(f"t0 must be >= 0 s and the last frame's time ({last:.6f} s) at most {MAX_TIME_S:.0f} s "
                          f"(ROS 2 time stamps are 32-bit seconds), got t0 = {t0:g}")
    t0_ns = round(t0 * 1e9)
    return [t0_ns + round(i * 1e9 / fps) for i in range(n)]


def quaternion_xyzw(R) -> np.ndarray:
    """The unit quaternion ``(qx, qy, qz, qw)`` of a rotation matrix (Shepperd's method; ``qw >= 0``)."""
    R = np.asarray(R, dtype=np.float64)[:3, :3]
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def png_bytes(img: np.ndarray, what: str) -> bytes:
    """A PNG file of ``img`` (uint8 or uint16; (H, W) or (H, W, 3) in OpenCV's BGR order)."""
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img))
    if not ok:
        raise ExportError(f"cannot encode {what} as PNG")
    return buf.tobytes()


def depth_png16(frame) -> np.ndarray:
    """The frame's depth as the dataset's ``depth.png`` holds it: uint16, ``value * 0.0002`` = metres (5000 per
    metre, the TUM RGB-D convention), 0 where invalid (:func:`simsensors.dataset.io.depth_to_png16`)."""
    return depth_to_png16(frame.depth_m, DEPTH_SCALE_M)


def has_colour(frame) -> bool:
    """Whether the frame carries a colour image (``images["rgb"]``, linear float on the depth image's grid)."""
    return frame.images.get("rgb") is not None


def iter_frames(ds, path, n: int):
    """``(i, frame, colour)`` for the first ``n`` frames of dataset ``ds`` (at ``path``): ``colour`` is whether
    the dataset's frames carry colour, decided by frame 0; a frame that differs from frame 0, or one missing or
    damaged, raises :class:`ExportError` naming it."""
    colour = None
    for i in range(n):
        try:
            frame = ds[i]
        except DatasetError as e:            # a missing or damaged frame
            raise ExportError(str(e)) from None
        c = has_colour(frame)
        if colour is None:
            colour = c
        elif c != colour:
            raise ExportError(f"dataset {path}: frame {i} {'has' if c else 'lacks'} a colour image, frame 0 "
                              f"{'lacks' if c else 'has'} one")
        yield i, frame, colour


def rgb_png8(frame) -> np.ndarray:
    """(H, W, 3) uint8 sRGB of the frame's colour image, the same bytes as the dataset's ``rgb.png``
    (:func:`simsensors.colour.srgb8`), in RGB order."""
    rgb = frame.images["rgb"]
    if np.shape(rgb)[:2] != frame.depth_m.shape:
        raise ExportError(f"the colour image {np.shape(rgb)} is not on the depth image's grid {frame.depth_m.shape}")
    return srgb8(rgb)


def _check_out(out: Path, what: str) -> None:
    try:
        _, blocker = missing_dirs(out)
    except OutputError as e:
        raise ExportError(str(e)) from None
    if blocker is not None:
        raise ExportError(f"cannot export {what} to {out}: {blocker} is a file, not a directory")
    if out.is_dir():
        try:
            entries = visible_entries(out)
        except OSError as e:
            raise ExportError(f"cannot export {what} to {out}: it cannot be read ({e.strerror or e})") from None
        if entries:
            raise ExportError(f"cannot export {what} to {out}: it exists and is not empty (holds "
                              f"{', '.join(sorted(p.name for p in entries)[:3])}"
                              f"{', ...' if len(entries) > 3 else ''}); choose a new or empty directory")


@contextmanager
def export_output(out, what: str):
    """``with export_output(OUT, "the BOP export") as stage:`` write the export into ``stage`` (a path that does
    not exist yet, whose parent does: create it, or let a writer create it), and on success its entries are
    moved into ``OUT``.

    ``OUT`` must be new or empty (hidden files aside), otherwise :class:`ExportError` is raised and nothing is
    created or changed. ``OUT`` is locked for the run (``OUT/.simsensors.lock``, as datasets are: a second run
    is refused at once). On any failure or interrupt the staging folder, whatever was already moved into
    ``OUT``, the lock file and the directories this run created are removed again, and nothing else."""
    out = Path(out)
    _check_out(out, what)
    try:
        made_dirs, lock = create_and_lock(out, "export", f"cannot export {what} to {out}")
    except OutputError as e:
        raise ExportError(str(e)) from None
    staging = out / f".simsensors-export-{os.getpid()}"
    moved: list[Path] = []
    ok = False
    try:
        _check_out(out, what)                 # again, now that no other simsensors run can write here
        lock.remove_leftovers(".")            # a killed export's staging folder, as its lock info names it
        lock.update(writing=[staging.name])
        staging.mkdir()
        # the final entries' names come from the stage; a bag's database is named after its directory
        stage = staging / (Path(os.path.abspath(out)).name or "export")
        yield stage
        if not stage.is_dir():
            raise ExportError(f"the export wrote nothing to {out} (a bug)")
        for entry in sorted(stage.iterdir()):
            dst = out / entry.name
            if os.path.lexists(dst):
                raise ExportError(f"cannot export {what} to {out}: {dst.name} appeared there meanwhile")
            os.replace(entry, dst)
            moved.append(dst)
        ok = True
    except OSError as e:
        raise ExportError(f"cannot export {what} to {out}: {e.strerror or e}"
                          f"{f' ({e.filename})' if getattr(e, 'filename', None) else ''}") from None
    finally:
        with interrupts_deferred():
            shutil.rmtree(staging, ignore_errors=True)
            if not ok:
                for p in reversed(moved):
                    if p.is_dir() and not p.is_symlink():
                        shutil.rmtree(p, ignore_errors=True)
                    else:
                        try:
                            p.unlink()
                        except OSError:
                            pass
            lock.release(remove_lock_file=True)
            if not ok:
                remove_empty_dirs(made_dirs)
