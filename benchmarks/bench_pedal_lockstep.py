"""The pedal scans of one sensor's presets: each unit alone (every preset renders every frame) against the
study's group (:func:`simsensors.studies.thesis.run.run_unit_group`: captured in lockstep, each frame rendered
once for all presets), in one run on this host, with the same parts.

    .venv/bin/python benchmarks/bench_pedal_lockstep.py [--sensor d415] [--frames 20] [--threads 2]

Reported: wall and process CPU time of both ways, their ratios, the load average, and whether the parts'
rows agree (up to the last digits of Open3D's threaded ICP). Measured on a 2-core host (d415, 20 frames,
its three presets): 203.3 -> 130.4 s wall (0.64x), 334 -> 202 s CPU.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time


def _rows(d, unit):
    with open(os.path.join(d, f"{unit.key}.json"), encoding="utf-8") as f:
        return [r for r in json.load(f)["rows"] if r["metric"] != "pipeline_time"]


def _same(ra, rb) -> bool:
    if len(ra) != len(rb):
        return False
    for a, b in zip(ra, rb):
        a, b = dict(a), dict(b)
        va, vb = a.pop("value"), b.pop("value")
        if a != b:
            return False
        if va != vb and not (isinstance(va, float) and isinstance(vb, float) and abs(va - vb) <= 1e-9 * abs(va)):
            return False
    return True


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sensor", default="d415")
    ap.add_argument("--frames", type=int, default=20, help="pedal frames per scan (100 in the full study)")
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args(argv)
    from simsensors.studies.common import worker_init
    from simsensors.studies.thesis import run as S

    worker_init(a.threads)
    cfg = S.StudyConfig(pedal_frames=a.frames, figures=False)
    units = [u for u in S.plan_units([a.sensor], cfg)[0] if u.experiment == "pedal"]
    if len(units) < 2:
        raise SystemExit(f"{a.sensor!r} has {len(units)} pedal preset(s): nothing to share")
    out = {"sensor": a.sensor, "presets": [u.preset_label for u in units], "frames": a.frames,
           "load_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as d1, tempfile.TemporaryDirectory() as d2:
        t0, c0 = time.perf_counter(), time.process_time()
        for u in units:
            S.run_unit(u, cfg, d1)
        out["alone_s"], out["alone_cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
        t0, c0 = time.perf_counter(), time.process_time()
        S.run_unit_group(units, cfg, d2)
        out["lockstep_s"], out["lockstep_cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
        out["rows_agree"] = all(_same(_rows(d1, u), _rows(d2, u)) for u in units)
    out["ratio_wall"] = out["lockstep_s"] / out["alone_s"]
    out["ratio_cpu"] = out["lockstep_cpu_s"] / out["alone_cpu_s"]
    out["load_after"] = os.getloadavg()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
