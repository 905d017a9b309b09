"""Frames per second of one generation job with local x1, local x2 and Ray x2 on this machine (issue 30).

    .venv/bin/python benchmarks/bench_generate.py [--scenes 8] [--width 160] [--height 120] [--frames 2]

The job is the shipped smoke job (randomised scenes, ideal sensor, sampled poses) with ``--scenes`` scenes at
``--width`` x ``--height``. Each executor runs it into a new folder, timed end to end (workers' start, the
renderer's first load, every unit, index.json), in one process one after the other; the figures are ratios
against local x1 measured in the same run: scaling efficiency = (frames/s at x2 / frames/s at x1) / 2, Ray's
per-unit overhead = (wall Ray x2 - wall local x2) / units, and Ray's frames/s relative to local x2 (target:
within 10 %). The three outputs are checked bit-identical. Needs the ``ray`` extra for the Ray row (skipped
without it).
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
import tomllib
from pathlib import Path

import simsensors as ss
from simsensors.generate import job_from_dict
from simsensors.resources import data_dir


def _bits(out: Path) -> dict:
    got = {}
    for fj in sorted(out.glob("datasets/*/*/frames/*/frame.json")):
        for name, rec in json.loads(fj.read_text())["files"].items():
            got[f"{fj.parent.relative_to(out)}/{name}"] = rec["sha256"]
    return got


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("--frames", type=int, default=2)
    a = ap.parse_args()
    raw = tomllib.loads((data_dir("scenes") / "jobs" / "smoke.toml").read_text())
    raw["scenes"][0]["random"]["count"] = a.scenes
    raw["job"]["frames"] = a.frames
    raw["sensors"][0]["params"].update(width=a.width, height=a.height)
    job = job_from_dict(raw, source="bench_generate")
    units = job.n_scenes * len(job.sensors)
    frames = units * job.frames
    runs = [("local", 1), ("local", 2), ("ray", 2)]
    try:
        import ray  # noqa: F401 - only to know whether the Ray row can run
    except ImportError:
        runs = runs[:2]
        print("ray not installed: the Ray row is skipped (pip install 'simsensors[ray]')")
    print(f"job: {job.n_scenes} scenes x {len(job.sensors)} sensor, {job.frames} frames each = {frames} frames of "
          f"{a.width} x {a.height}; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    walls, outs = {}, {}
    with tempfile.TemporaryDirectory(prefix="bench_generate_") as tmp:
        for name, workers in runs:
            out = Path(tmp) / f"{name}_x{workers}"
            t0 = time.perf_counter()
            res = ss.generate(job, out, executor=name, workers=workers, progress=False)
            walls[(name, workers)] = time.perf_counter() - t0
            assert res["failed"] == 0, res
            outs[(name, workers)] = _bits(out)
        same = all(b == outs[("local", 1)] for b in outs.values())
    base = frames / walls[("local", 1)]
    print(f"{'executor':<12}{'wall s':>9}{'frames/s':>10}{'x local1':>10}")
    for (name, workers), w in walls.items():
        print(f"{name + ' x' + str(workers):<12}{w:>9.2f}{frames / w:>10.2f}{frames / w / base:>10.2f}")
    eff = (frames / walls[("local", 2)]) / base / 2
    print(f"scaling efficiency local x2: {eff:.2f}")
    if ("ray", 2) in walls:
        over = (walls[("ray", 2)] - walls[("local", 2)]) / units
        print(f"ray x2 / local x2 frames/s: {walls[('local', 2)] / walls[('ray', 2)]:.2f}; per-unit overhead "
              f"{over:+.2f} s ({over / (walls[('local', 1)] / units):+.2f} of a local x1 unit)")
    print(f"outputs bit-identical: {same}")


if __name__ == "__main__":
    main()
