"""Benchmark: the numpy oracles (tests/oracles) against the compiled kernels of the census / SGM matcher
(:mod:`simsensors.sensors.sgm_kernels`) and of the passive-image denoiser (:mod:`simsensors.render.denoise`),
stage by stage in one process at the OAK-D-Lite size (640 x 480, 96 disparities), with an equality check of
each. The oracles work on plane-major ``(D, H, W)`` volumes, the kernels on pixel-major ``(H, W, D)`` ones; a
kernel's output is compared after transposing it back.

Usage::

    python benchmarks/bench_sgm_kernels.py [--width 640 --height 480 --disp 96 --repeat 3]

Prints JSON: per stage the median process CPU time (and wall time) of the oracle and of the kernel, their
ratio, whether the outputs are identical, the first-call time of the kernels in this process (compile, or
load from the on-disk cache) and the host load average. The kernels run on one thread (``cv2.setNumThreads(1)``).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))   # the numpy oracles: tests/oracles


def _time(f, repeat):
    """Median process CPU time (robust to other processes on a shared host; the kernels run on one thread)
    and median wall time."""
    ts, ws = [], []
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        out = f()
        ts.append(time.process_time() - c0)
        ws.append(time.perf_counter() - t0)
    return statistics.median(ts), statistics.median(ws), out


def _same(a, b):
    if isinstance(a, tuple):
        return all(_same(x, y) for x, y in zip(a, b))
    return bool(np.array_equal(a, b, equal_nan=np.issubdtype(np.asarray(a).dtype, np.floating)))


def _dhw(V):
    """A pixel-major (H, W, D) volume as the oracles' (D, H, W)."""
    return np.ascontiguousarray(V.transpose(2, 0, 1))


def _hwd(V):
    return np.ascontiguousarray(V.transpose(1, 2, 0))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--disp", type=int, default=96)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    import cv2
    cv2.setNumThreads(1)
    from oracles import denoise_numpy, stereo_numpy as ref

    from simsensors.render import denoise
    from simsensors.sensors import oak, sgm_kernels as K
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    c0 = np.zeros((3, 4), np.uint64)
    K.sgm_aggregate_hwd(np.zeros((3, 4, 2), np.int16), 1, 2)
    K.wta_hwd(np.zeros((3, 4, 2), np.int16))
    K.census_bits(c0.astype(np.uint8))
    K.census_bits(c0.astype(np.float32), (3, 3), ref=c0.astype(np.float32))
    K.census_cost_volume_hwd(c0, c0, 2, 0, 63, depthai=True)
    K.census_cost_volume_hwd(c0, c0, 2, 0, 62)
    first_call = time.perf_counter() - t0

    H, W, D = a.height, a.width, a.disp
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur((rng.random((H, W + 32)) * 255).astype(np.uint8), (0, 0), 1.2)
    left = np.ascontiguousarray(base[:, 20:20 + W])
    right = np.ascontiguousarray(base[:, 8:8 + W])                  # 12 px disparity
    right = np.clip(right.astype(int) + rng.integers(-4, 5, size=right.shape), 0, 255).astype(np.uint8)
    r = a.repeat
    rows = {}

    def stage(name, slow, fast, as_ref=lambda o: o):
        t_ref, w_ref, o_ref = _time(slow, r)
        t_fast, w_fast, o_fast = _time(fast, r)
        rows[name] = {"numpy_s": round(t_ref, 4), "kernel_s": round(t_fast, 4),
                      "speedup": round(t_ref / max(t_fast, 1e-9), 1), "identical": _same(o_ref, as_ref(o_fast)),
                      "wall_numpy_s": round(w_ref, 4), "wall_kernel_s": round(w_fast, 4)}
        return o_ref, o_fast

    cl, _ = stage("census_transform", lambda: ref.census_transform(left), lambda: K.census_bits(left))
    cr = ref.census_transform(right)
    stage("census_mean", lambda: ref.census_mean(left), lambda: oak.census_mean(left))
    C, Chwd = stage("cost_volume_shared", lambda: ref.cost_volume(cl, cr, D, 0, 62),
                    lambda: K.census_cost_volume_hwd(cl, cr, D, 0, 62), _dhw)
    Cd, Cdhwd = stage("cost_volume_depthai", lambda: ref.cost_volume_depthai(cl, cr, D),
                      lambda: K.census_cost_volume_hwd(cl, cr, D, 0, 63, depthai=True), _dhw)
    S, _ = stage("sgm_constant", lambda: ref.sgm_aggregate(C, 125, 250), lambda: K.sgm_aggregate_hwd(Chwd, 125, 250),
                 _dhw)
    P1t, P2t = oak.penalty_tables(250, 500)
    stage("sgm_adaptive", lambda: ref.sgm_aggregate(Cd, P1t, P2t, guide8=left),
          lambda: K.sgm_aggregate_hwd(Cdhwd, *K.adaptive_penalties(left, P1t, P2t)), _dhw)
    Shwd = _hwd(S)
    ref.invalidate_outside(S, 0)
    stage("wta_left_uniqueness10", lambda: ref.wta(S, 10.0, 0), lambda: K.wta_hwd(Shwd, 10.0, 0, right=False)[0])
    stage("wta_pair", lambda: ref.wta_pair(S), lambda: K.wta_hwd(Shwd, 0.0, 0))
    # passive-image denoiser (render/denoise.py), one image of the same size
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    z = (1.0 + 0.001 * u + 0.0005 * v).astype(np.float32)
    z[H // 4:H // 2, W // 3:W // 2] += 0.01
    P = np.dstack([(u - W / 2) / 500 * z, (v - H / 2) / 500 * z, z]).astype(np.float32)
    N = np.broadcast_to(np.array([0.0, 0.0, -1.0], np.float32), (H, W, 3)).copy()
    N[:, W // 2:] = np.array([0.0, 0.6, -0.8], np.float32)
    sid = np.zeros((H, W), int)
    sid[:, 3 * W // 4:] = 1
    shade = (1.0 + 0.3 * rng.standard_normal((H, W))).astype(np.float32)
    shade[:5, :5] = np.nan
    stage("denoise_atrous", lambda: denoise_numpy.atrous_shading_filter(shade, P, N, sid),
          lambda: denoise.atrous_shading_filter(shade, P, N, sid))
    skip = ("wta_left_uniqueness10", "denoise_atrous")
    tot_ref = sum(v["numpy_s"] for k, v in rows.items() if k not in skip)
    tot_fast = sum(v["kernel_s"] for k, v in rows.items() if k not in skip)
    print(json.dumps({"size": [W, H, D], "repeat": r, "first_call_s": round(first_call, 2),
                      "host_load_1min": [round(load0, 2), round(os.getloadavg()[0], 2)], "cpu_count": os.cpu_count(),
                      "stages": rows, "sums_exclude": list(skip), "sum_numpy_s": round(tot_ref, 3),
                      "sum_kernel_s": round(tot_fast, 3)}, indent=1))


if __name__ == "__main__":
    main()
