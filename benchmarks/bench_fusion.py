"""FusionV2 on one 640 x 480 Pepper / monocular pair, on 2 cores (issue 8 target: at most 2 s).

    .venv/bin/python benchmarks/bench_fusion.py [--repeats 7] [--distance 2.0] [--synthetic]

The pair is captured once (outside the timing) with the ``pepper_xtion`` and ``monocular`` sensors on
``pepper_whiteboard_<distance>m``; ``--synthetic`` (or missing sensors) uses instead an ideal-sensor capture
of that scene with a synthetic ripple, a quarter-density grid and a monocular scale error (a benchmark
stand-in only). The process is pinned to 2 CPUs when it has more. Reported: median wall time and
process CPU time of ``fusion_v2`` per stage, with one and with two planarity threads, and the load
average (on a shared host wall time exceeds CPU time when other processes compete for the cores).
"""
from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "2")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import simsensors as ss  # noqa: E402
from simsensors.frame import Frame, Truth  # noqa: E402
from simsensors.fusion import PlanarityParams, fusion_v2  # noqa: E402


def pin_two_cores() -> str:
    try:
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) > 2:
            os.sched_setaffinity(0, cpus[:2])
        return f"{len(os.sched_getaffinity(0))} of {os.cpu_count()} CPUs"
    except (AttributeError, OSError):
        return f"{os.cpu_count()} CPUs (affinity not settable)"


def synthetic_pair(scene):
    """Benchmark stand-in: ideal capture + synthetic Pepper-like and monocular-like errors."""
    f = ss.make_sensor("ideal", width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5).capture(scene)
    rng = np.random.default_rng(0)
    z = f.truth.depth_m.astype(np.float64)
    u, v = np.meshgrid(np.arange(640), np.arange(480))
    dx = 0.25 * np.sin(2 * np.pi * u / 180.0) * np.cos(2 * np.pi * v / 140.0)
    dep = (z - z ** 2 * dx / (525.0 * 0.075) + rng.normal(0, 0.002, z.shape))[::2, ::2].astype(np.float32)
    K_half = ss.Intrinsics(320, 240, 262.5, 262.5, 159.75, 119.75)
    mono = (1.2 * z + rng.normal(0, 0.0005, z.shape)).astype(np.float32)
    dframe = Frame(dep, np.zeros(dep.shape, np.uint16), K_half, f.T_world_cam, Truth(z[::2, ::2].astype(np.float32)))
    mframe = Frame(mono, np.zeros(mono.shape, np.uint16), f.intrinsics, f.T_world_cam, f.truth)
    return dframe, mframe


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--distance", type=float, default=2.0)
    ap.add_argument("--synthetic", action="store_true")
    a = ap.parse_args()
    cores = pin_two_cores()
    scene = ss.load_scene(f"pepper_whiteboard_{a.distance:.1f}m")
    have = {"pepper_xtion", "monocular"} <= set(ss.list_sensors())
    t0 = time.perf_counter()
    if have and not a.synthetic:
        dframe = ss.make_sensor("pepper_xtion").capture(scene, seed=0)
        mframe = ss.make_sensor("monocular").capture(scene, seed=0)
        source = "pepper_xtion + monocular captures"
    else:
        dframe, mframe = synthetic_pair(scene)
        source = "SYNTHETIC stand-in (ideal capture + synthetic errors)"
    print(f"input: {source} of {scene.name}: depth {dframe.depth_m.shape[1]}x{dframe.depth_m.shape[0]}, "
          f"monocular {mframe.depth_m.shape[1]}x{mframe.depth_m.shape[0]} "
          f"(captured in {time.perf_counter() - t0:.1f} s)")
    print(f"cores: {cores}; load average before: {os.getloadavg()[0]:.1f}")
    fusion_v2(dframe, mframe)  # warm-up (imports, caches)
    for threads in (1, 2):
        walls, cpus, stages = [], [], []
        for _ in range(a.repeats):
            c0, w0 = time.process_time(), time.perf_counter()
            res = fusion_v2(dframe, mframe, planarity=PlanarityParams(threads=threads))
            walls.append(time.perf_counter() - w0)
            cpus.append(time.process_time() - c0)
            stages.append(res.timings_s)
        med = {k: statistics.median(s[k] for s in stages) for k in stages[0]}
        print(f"fusion_v2, planarity threads={threads}: wall median {statistics.median(walls):.3f} s "
              f"(min {min(walls):.3f}), process CPU median {statistics.median(cpus):.3f} s over {a.repeats} runs; "
              "stages (wall): " + ", ".join(f"{k} {v:.3f}" for k, v in med.items()))
    n_mono = int(np.isfinite(mframe.depth_m).sum())
    print(f"monocular points: {n_mono}; pixels taken from the monocular map: {100 * res.share(1):.1f} %; "
          f"load average after: {os.getloadavg()[0]:.1f}; target: at most 2 s")


if __name__ == "__main__":
    main()
