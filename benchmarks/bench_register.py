"""Benchmark: depth-to-colour alignment (:func:`simsensors.geometry.register_depth`) on the stereo cameras'
grids, warm, in one run: the footprint (librealsense ``align``) registration the stereo cameras use with
``align_to_rgb`` against the nearest-pixel registration (the named baseline), and the share of the colour
grid each fills; and the compiled footprint registration against the vectorised numpy version it replaced
(the oracle ``tests/oracles/geometry_numpy.register_depth``, ``np.minimum.at`` scatter), with a check that both
give the same map.

Usage::

    python benchmarks/bench_register.py [--repeat 5]

The depth map is a tilted plane with an occluding block and 5 % invalid pixels on the D415 grid (1280 x 720,
65 deg, colour camera 69.4 deg, 15 mm aside) and on the OAK-D-Lite grid (640 x 480, 73 deg, colour 69 deg,
37.5 mm aside). Prints JSON: median seconds per call, the ratios footprint / nearest and compiled / numpy.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))   # the numpy oracles: tests/oracles


def _depth(K, rng):
    u, _ = np.meshgrid(np.arange(K.width, dtype=float), np.arange(K.height, dtype=float))
    z = 1.0 / (1.0 - 0.3 * (u - K.cx) / K.fx)
    z[K.height // 3: K.height // 2, K.width // 3: K.width // 2] = 0.5
    z[rng.random(z.shape) < 0.05] = np.nan
    return z


def _median_time(fn, repeat):
    from bench_ideal import timeit  # the benchmarks' shared median timer (benchmarks/ is on sys.path)

    fn()  # warm
    return timeit(fn, repeat)


def main(argv=None):
    from oracles.geometry_numpy import register_depth as register_depth_numpy

    from simsensors.geometry import register_depth
    from simsensors.scene.camera import Intrinsics

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    out = {}
    for name, (Kd, Kc, dx) in {
        "d415": (Intrinsics.from_fov(1280, 720, 65.0), Intrinsics.from_fov(1280, 720, 69.4), -0.015),
        "oak_d_lite": (Intrinsics.from_fov(640, 480, 73.0), Intrinsics.from_fov(640, 480, 69.0), 0.0375),
    }.items():
        d = _depth(Kd, rng)
        T = np.eye(4)
        T[0, 3] = -dx
        t_f = _median_time(lambda: register_depth(d, Kd, Kc, T, footprint=True), a.repeat)
        t_n = _median_time(lambda: register_depth(d, Kd, Kc, T), a.repeat)
        t_np = _median_time(lambda: register_depth_numpy(d, Kd, Kc, T, True), a.repeat)
        same = bool(np.array_equal(register_depth(d, Kd, Kc, T, footprint=True),
                                   register_depth_numpy(d, Kd, Kc, T, True), equal_nan=True))
        out[name] = {"nearest_s": round(t_n, 4), "footprint_s": round(t_f, 4),
                     "ratio_footprint_vs_nearest": round(t_f / t_n, 2),
                     "numpy_footprint_s": round(t_np, 4),
                     "ratio_compiled_vs_numpy_footprint": round(t_f / t_np, 3), "compiled_equals_numpy": same,
                     "fill_nearest": round(float(np.isfinite(register_depth(d, Kd, Kc, T)).mean()), 4),
                     "fill_footprint": round(float(np.isfinite(register_depth(d, Kd, Kc, T,
                                                                              footprint=True)).mean()), 4)}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
