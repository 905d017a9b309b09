"""Row bands in threads for the compiled kernels (sensors/sgm_kernels.py, render/denoise.py).

The numba kernels are serial and release the GIL (``nogil=True``); a caller splits an image into contiguous
bands of rows (or columns) whose results do not depend on each other and runs one band per thread. The
thread count follows OpenCV's setting (``cv2.setNumThreads``), which study workers set to 1, so a worker
process uses one core for OpenCV and the kernels alike. Imports numpy and the standard library only (OpenCV
when the budget is asked for).
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

__all__ = ["thread_budget", "split", "row_bands", "run_parallel", "run_indexed"]


def thread_budget() -> int:
    """Threads the kernels may use: OpenCV's thread setting, at most the CPU count."""
    import cv2                                   # deferred: OpenCV is heavy (0.15 s) and only read here
    return max(1, min(int(cv2.getNumThreads()), os.cpu_count() or 1))


def split(n: int, parts: int) -> list:
    """``parts`` contiguous (start, stop) ranges covering ``range(n)`` (empty ranges left out)."""
    b = np.linspace(0, n, parts + 1).round().astype(int)
    return [(int(b[i]), int(b[i + 1])) for i in range(parts) if b[i + 1] > b[i]]


def row_bands(n: int, min_rows: int = 32) -> list:
    """Bands of ``range(n)``: one per thread of :func:`thread_budget`, each at least ``min_rows`` long (so a
    small image stays one band)."""
    return split(n, max(1, min(thread_budget(), n // min_rows)))


def run_indexed(fn, ranges) -> None:
    """``fn(k, start, stop)`` for the ``k``-th range, in threads; serial for one range, nothing for none."""
    if not ranges:
        return
    if len(ranges) == 1:
        fn(0, *ranges[0])
        return
    with ThreadPoolExecutor(len(ranges)) as ex:
        for f in [ex.submit(fn, k, a, b) for k, (a, b) in enumerate(ranges)]:
            f.result()


def run_parallel(fn, ranges) -> None:
    """``fn(start, stop)`` for every range, in threads; serial for one range, nothing for none."""
    run_indexed(lambda k, a, b: fn(a, b), ranges)
