"""Compare two thesis-study outputs: kept for old notes; the command is now ``simsensors compare``.

Usage::

    python scripts/compare_studies.py BASE_DIR OTHER_DIR [--out DIR] [--metrics E_f,E_d_vs_truth] [--rel 0.05]
        [--abs 0.1] [--most 40]

Prints the findings that changed status and the values that moved most (the rule is
:func:`simsensors.metrology.compare.compare_studies`); with ``--out`` it also writes ``comparison.html`` and
the CSVs there (:func:`simsensors.metrology.compare.write_comparison`).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from simsensors.metrology.compare import KEY, compare_studies, write_comparison


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", type=Path)
    ap.add_argument("other", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--metrics", default="", help="comma-separated metrics to compare (default: all)")
    ap.add_argument("--rel", type=float, default=0.05)
    ap.add_argument("--abs", dest="abs_tol", type=float, default=0.1)
    ap.add_argument("--most", type=int, default=40, help="value changes to print at most")
    a = ap.parse_args(argv)
    metrics = {m for m in a.metrics.split(",") if m} or None
    try:
        cmp = compare_studies(a.base, a.other, metrics, a.rel, a.abs_tol)
        page = write_comparison(cmp, a.out, most=max(a.most, 200)) if a.out is not None else None
    except (ValueError, OSError) as e:
        raise SystemExit(f"compare_studies: {e}")
    print(f"findings that changed status ({len(cmp.changed)}):")
    for f in cmp.changed:
        print(f"  {f['id']:4s} {f['status_base'] or '-'} -> {f['status_other'] or '-'}")
    print(f"values that moved (|change| > {a.abs_tol:g} and > {100 * a.rel:g} %): {len(cmp.values)}, largest first; "
          f"{len(cmp.appeared)} in one run only (listed after them)")

    def fmt(v):
        return "missing" if v is None else f"{v:.4g}"

    for v in (cmp.values + cmp.appeared)[: a.most]:
        cfg = ", ".join(f"{n}={v[n]}" for n in KEY[3:-1] if v[n] not in ("", None))
        print(f"  {v['experiment']:7s} {v['sensor']}/{v['preset'] or '-'} {v['metric']:16s} {fmt(v['base'])} -> "
              f"{fmt(v['other'])}  ({cfg})")
    if page is not None:
        print("wrote", page)
    return 0


if __name__ == "__main__":
    sys.exit(main())
