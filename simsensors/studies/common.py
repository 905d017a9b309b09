"""What both study applications share: result CSVs, their output folder (format marker, lock), worker processes,
signals and the report helpers.

Written once here; the thesis study (:mod:`simsensors.studies.thesis`) and the Pepper study
(:mod:`simsensors.studies.pepper`) use them.
"""
from __future__ import annotations

import csv
import ctypes
import io
import json
import math
import os
import signal
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .._files import (OutputError, atomic_write_bytes, atomic_write_text, create_and_lock, interrupts_deferred,
                      json_default, missing_dirs, read_json_object, remove_empty_dirs, restore_signals,
                      signals_as_interrupt, visible_entries)
from ..render.variant import set_thread_count

__all__ = ["atomic_write_bytes", "atomic_write_text", "json_default", "format_csv_value", "write_csv",
           "STUDY_MARKERS", "check_study_out", "study_output", "write_study_marker",
           "signals_as_interrupt", "restore_signals", "die_with_parent", "worker_init", "pyplot", "finite",
           "format_number", "save_figure"]


# --------------------------------------------------------------------------- result files


def format_csv_value(v) -> str:
    """One CSV cell: empty for None, ``nan`` for NaN, floats with 6 significant digits."""
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        return "nan" if math.isnan(v) else f"{float(v):.6g}"
    return str(v)


def write_csv(path: Path, rows, columns) -> None:
    """Write ``rows`` (dicts) with ``columns`` atomically (:func:`format_csv_value` per cell)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([format_csv_value(r.get(c)) for c in columns])
    atomic_write_text(path, buf.getvalue())


# --------------------------------------------------------------------------- the output folder

#: study -> (its run file, the format marker in it). A folder is a study's output only when its run file is a JSON
#: object with that ``"format"``: a rerun resumes (thesis) or rewrites (Pepper) only such a folder, and any other
#: non-empty folder (someone's own ``run.json``, the other study's output, a study of an older simsensors, which
#: wrote no marker) is refused untouched. The runners write the marker before any other output, so an
#: interrupted study is still recognised.
STUDY_MARKERS = {"thesis": ("run.json", "simsensors-study/thesis/1"),
                 "pepper": ("study.json", "simsensors-study/pepper/1")}


def _old_study(info) -> bool:
    """A run file as simsensors wrote it before the format marker (0.2.0 and earlier: config and finish time)."""
    return isinstance(info, dict) and "format" not in info and "config" in info and "finished" in info


def check_study_out(out, study: str) -> None:
    """Raise :class:`~simsensors._files.OutputError` unless ``out`` may take ``study``'s output: a new
    directory, an empty one (hidden files such as ``.DS_Store`` aside) or an earlier output of the same study
    (:data:`STUDY_MARKERS`); not a file, not below a file, not a path too long, not a non-empty directory of
    anything else. Reads only."""
    out = Path(out)
    blocker = missing_dirs(out)[1]
    if blocker is not None:
        raise OutputError(f"--out {out}: {blocker} is a file, not a directory")
    run_file, fmt = STUDY_MARKERS[study]
    try:
        if not out.is_dir() or not visible_entries(out):
            return
        info = read_json_object(out / run_file)
        if info is not None and info.get("format") == fmt:
            return
        for other, (other_file, other_fmt) in STUDY_MARKERS.items():
            if other == study:
                continue
            other_info = read_json_object(out / other_file)
            if other_info is not None and (other_info.get("format") == other_fmt or _old_study(other_info)):
                raise OutputError(f"--out {out} exists, is not empty and holds the {other} study's output; "
                                  f"choose a new or empty directory")
        manifest = read_json_object(out / "manifest.json")
    except OSError as e:
        raise OutputError(f"--out {out} cannot be read: {e.strerror or e}") from None
    found = info.get("format") if info is not None else None
    if isinstance(found, str) and found.startswith(f"simsensors-study/{study}/"):
        raise OutputError(f"--out {out} holds a {study} study of format {found!r}, this simsensors writes {fmt!r}; "
                          f"nothing was changed; choose a new --out")
    if _old_study(info):
        raise OutputError(f"--out {out} holds a {study} study written by an older simsensors (its {run_file} has no "
                          f"\"format\" marker), which is neither resumed nor changed; choose a new --out")
    if manifest is not None and str(manifest.get("format", "")).startswith("simsensors-dataset/"):
        raise OutputError(f"--out {out} holds a simsensors dataset, not a {study} study; choose a new or empty "
                          f"directory")
    raise OutputError(f"--out {out} exists, is not empty and holds no {study} study (no {run_file} with "
                      f"\"format\": \"{fmt}\"); nothing was changed; choose a new or empty directory")


def write_study_marker(out, study: str, info: dict | None = None, default=json_default) -> None:
    """Write ``study``'s run file in ``out`` atomically: its format marker, then ``info`` (``default``: the JSON
    encoder hook for values JSON has no type for)."""
    run_file, fmt = STUDY_MARKERS[study]
    atomic_write_text(Path(out) / run_file, json.dumps({"format": fmt, **(info or {})}, indent=2, default=default))


@contextmanager
def study_output(out, study: str, *, start: bool = True):
    """Check ``out`` (:func:`check_study_out`), create it and hold its lock
    (:class:`~simsensors._files.OutputLock`: a second run into it fails at once, naming this one) for the block;
    with ``start``, first write the run file with the marker and ``"status": "running"``, which the study
    completes at its end. A refusal creates nothing; a directory this run created stays (with its marker)
    once the block has started."""
    out = Path(out)
    check_study_out(out, study)
    made, lock = create_and_lock(out, f"{study} study", f"cannot create --out {out}")
    try:
        check_study_out(out, study)             # again, now that no other run writes here
        if start:
            write_study_marker(out, study, {"status": "running", "started": time.strftime("%Y-%m-%d %H:%M:%S")})
    except BaseException:
        with interrupts_deferred():
            lock.release(remove_lock_file=True)
            remove_empty_dirs(made)
        raise
    try:
        yield lock
    finally:
        with interrupts_deferred():
            lock.release()


# --------------------------------------------------------------------------- workers and signals


def die_with_parent(parent_pid: int) -> None:
    """Linux: have the kernel send this worker SIGTERM when the study's main process dies (killed, not only
    interrupted), so no worker goes on rendering a unit nobody waits for; exit now if it is already gone."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))    # 1 = PR_SET_PDEATHSIG, prctl(2)
    except (OSError, AttributeError):  # best effort: without it an orphan finishes its unit and exits
        return
    if os.getppid() != parent_pid:
        os._exit(1)


def worker_init(threads: int, parent_pid: int | None = None) -> None:
    """Initialise a worker process: die with the parent, and cap the inner thread pools (Dr.Jit, OpenCV and
    OpenMP each start one per core; several workers would oversubscribe the CPU)."""
    if parent_pid is not None:
        die_with_parent(parent_pid)
    os.environ["OMP_NUM_THREADS"] = str(threads)
    import cv2  # deferred: OpenCV is heavy and only workers need its pool capped

    cv2.setNumThreads(threads)
    set_thread_count(threads)


# --------------------------------------------------------------------------- report helpers


def pyplot():
    """matplotlib's pyplot on the non-interactive Agg backend."""
    try:
        import matplotlib  # deferred: matplotlib is heavy, optional (the studies extra) and only reports draw
    except ImportError as e:
        raise ImportError(f"the study reports need matplotlib ({e}); install it with: "
                          f"pip install 'simsensors[studies]'") from e
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt  # deferred: as above

    return plt


def finite(v) -> bool:
    """True for a finite Python or NumPy number (None, strings and NaN are not)."""
    return v is not None and isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(float(v))


def format_number(v, nd: int = 1) -> str:
    """``v`` with ``nd`` decimals, or ``-`` when it is not a finite number."""
    return f"{float(v):.{nd}f}" if finite(v) else "-"


def save_figure(fig, fig_dir: Path, name: str, *, dpi: int, pad_inches: float | None = None) -> Path:
    """Save ``fig`` as ``fig_dir/name`` atomically (temporary file, rename), close it, return the path."""
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    tmp = fig_dir / f".{name}.tmp.png"
    kw = {} if pad_inches is None else {"pad_inches": pad_inches}
    fig.savefig(tmp, dpi=dpi, bbox_inches="tight", **kw)
    tmp.replace(fig_dir / name)
    pyplot().close(fig)
    return fig_dir / name
