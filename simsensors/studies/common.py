"""What both study applications share: result CSVs, worker processes, signals and the report helpers.

Written once here; the thesis study (:mod:`simsensors.studies.thesis`) and the Pepper study
(:mod:`simsensors.studies.pepper`) use them.
"""
from __future__ import annotations

import csv
import ctypes
import io
import math
import os
import signal
import sys
import threading
from pathlib import Path

import numpy as np

from .._files import atomic_write_bytes, atomic_write_text, json_default
from ..render.variant import set_thread_count

__all__ = ["atomic_write_bytes", "atomic_write_text", "json_default", "format_csv_value", "write_csv",
           "sigterm_as_interrupt", "restore_sigterm", "die_with_parent", "worker_init", "pyplot", "finite",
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


# --------------------------------------------------------------------------- workers and signals


def sigterm_as_interrupt():
    """In the main thread: turn SIGTERM into KeyboardInterrupt (so ``kill`` stops the workers as Ctrl-C does);
    returns the previous handler for :func:`restore_sigterm`, or None where handlers cannot be set."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    return signal.signal(signal.SIGTERM, handler)


def restore_sigterm(previous) -> None:
    """Undo :func:`sigterm_as_interrupt`."""
    if previous is not None:
        signal.signal(signal.SIGTERM, previous)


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
