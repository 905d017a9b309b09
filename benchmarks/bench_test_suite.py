"""Wall time of the fast default test set (``pytest -q``, the ``not slow`` set) of a checkout, against a baseline.

The target (issue 31, point 5) is the fast set in at most half the baseline's wall time on the project's 2-core
machine. Each checkout's suite runs in a fresh process with that checkout first on ``PYTHONPATH`` and a fresh,
empty render cache (``SIMSENSORS_CACHE`` set to a new temporary folder, as on CI's first run: no frame stored by
an earlier run counts), without pytest's cache provider and with a fixed test order (``-p no:randomly``). With
``--repeat N`` the runs alternate (baseline, checkout, baseline, ...) so that other load on the machine falls on
both alike; the load average is printed before and after each run. The ratio is the median of the checkout's
wall times over the median of the baseline's.

    .venv/bin/python benchmarks/bench_test_suite.py CHECKOUT [--baseline BASELINE] [--repeat 2] [-- PYTEST_ARGS]

e.g. a worktree of the commit to compare against:
    git worktree add ../wt_base HEAD
    .venv/bin/python benchmarks/bench_test_suite.py . --baseline ../wt_base --repeat 2
"""
from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def run_suite(checkout: Path, pytest_args: list[str]) -> dict:
    """One run of the fast set in ``checkout``: wall time, pytest's summary line and its counts."""
    with tempfile.TemporaryDirectory(prefix="bench_suite_cache_") as cache:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(checkout), os.environ.get("PYTHONPATH", "")]).rstrip(
            os.pathsep), SIMSENSORS_CACHE=cache)
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly", *pytest_args]
        before = load()
        t = time.perf_counter()
        p = subprocess.run(cmd, cwd=checkout, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t
    lines = [ln for ln in p.stdout.splitlines() if re.search(r"\d+ (passed|failed)", ln)]
    summary = lines[-1].strip("= ") if lines else p.stdout[-300:]
    counts = {k: int(n) for n, k in re.findall(r"(\d+) (passed|failed|skipped|deselected|errors?)", summary)}
    failed = [ln.split()[1] for ln in p.stdout.splitlines() if ln.startswith(("FAILED ", "ERROR "))]
    return {"checkout": str(checkout), "wall_s": round(wall, 1), "exit": p.returncode, "summary": summary,
            "counts": counts, "failed": failed, "load_before": before, "load_after": load()}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkout", type=Path, help="the checkout whose fast set is timed")
    ap.add_argument("--baseline", type=Path, help="the checkout to compare against (e.g. a worktree of HEAD)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each checkout, alternating (default 1)")
    ap.add_argument("--json", action="store_true", help="print the runs as JSON too")
    a = ap.parse_args(argv)
    order = [(a.baseline.resolve(), "baseline")] if a.baseline else []
    order.append((a.checkout.resolve(), "checkout"))
    runs = {"baseline": [], "checkout": []}
    print(f"{os.cpu_count()} CPU(s); fast set: pytest -q -p no:cacheprovider -p no:randomly {' '.join(extra)}")
    for i in range(a.repeat):
        for path, role in order:
            r = run_suite(path, extra)
            runs[role].append(r)
            print(f"  {role:8s} run {i + 1}: {r['wall_s']:7.1f} s  (exit {r['exit']}; {r['summary']}; "
                  f"load {r['load_before']} -> {r['load_after']})", flush=True)
            for t in r["failed"]:
                print(f"      failed: {t}")
    med = {k: statistics.median(x["wall_s"] for x in v) for k, v in runs.items() if v}
    print(f"checkout {a.checkout}: median {med['checkout']:.1f} s over {a.repeat} run(s)")
    if "baseline" in med:
        print(f"baseline {a.baseline}: median {med['baseline']:.1f} s; ratio checkout / baseline "
              f"{med['checkout'] / med['baseline']:.2f} (target <= 0.50)")
    if a.json:
        print(json.dumps(runs, indent=1))
    return 0 if all(r["exit"] == 0 for v in runs.values() for r in v) else 1


if __name__ == "__main__":
    sys.exit(main())
