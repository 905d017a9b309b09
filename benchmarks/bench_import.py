"""Import time of the package and its libraries, against the import of numpy alone, in fresh processes.

The target (issue: deferred heavy imports) is that ``import simsensors`` stays well under 2 s and loads neither
Open3D nor Mitsuba. Each import runs ``--repeat`` times in a new interpreter; the median wall time is reported
with its ratio to the median of ``import numpy`` measured in the same run, and the heavy modules each import
left loaded.

    .venv/bin/python benchmarks/bench_import.py [--repeat 5]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

TARGETS = ("numpy", "simsensors", "simsensors.metrology", "simsensors.fusion", "simsensors.studies.thesis",
           "simsensors.cli")
HEAVY = ("open3d", "mitsuba", "drjit", "cv2", "matplotlib", "numba", "trimesh", "scipy")
PROBE = ("import sys, time; t = time.perf_counter(); import {m}; dt = time.perf_counter() - t; "
         "print(dt, ','.join(h for h in {heavy!r} if h in sys.modules))")


def measure(module: str, repeat: int) -> tuple[float, str]:
    times, loaded = [], ""
    for _ in range(repeat):
        r = subprocess.run([sys.executable, "-c", PROBE.format(m=module, heavy=HEAVY)], capture_output=True,
                           text=True, check=True)
        dt, loaded = r.stdout.split(" ", 1) if " " in r.stdout.strip() else (r.stdout, "")
        times.append(float(dt))
    return statistics.median(times), loaded.strip()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    base, _ = measure("numpy", a.repeat)
    rows = []
    for m in TARGETS:
        t, loaded = measure(m, a.repeat)
        rows.append({"module": m, "median_s": round(t, 3), "ratio_to_numpy": round(t / base, 2),
                     "heavy_loaded": loaded})
        print(f"import {m:28s} {t:6.3f} s  {t / base:5.1f} x numpy   heavy loaded: {loaded or '-'}")
    print(json.dumps({"baseline": "import numpy", "baseline_s": round(base, 3), "rows": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
