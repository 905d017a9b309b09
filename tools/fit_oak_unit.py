#!/usr/bin/env python
"""Fit the thesis' OAK-D-Lite unit calibration on the board distance experiment (5) and predict the wall (6b).

What it fits
------------
The simulated OAK-D-Lite is a perfect unit; the thesis' unit "slightly underestimates" the board's distance at
angle and distance (finding 5e: board shots at >= 30 deg and >= 1.5 m) and reads the concrete wall 10-25 %
off at 2-3 m (6b). This tool fits ONE unit-calibration parameter, ``calib_baseline_scale`` (the baseline the
unit's calibration assumes over the true one; ``simsensors/sensors/stereo.py``, module docstring link 5), on
experiment 5 only, then captures the held-out wall shots of experiment 6 with the fitted unit and reports
what it predicts for 6b, whatever that is.

* The thesis gives no number for 5e. The target is a reading of its sentence: E_d_vs_truth / d =
  ``--target-share`` (default +0.02: reads 2 % short, the study's accuracy threshold ``FINE_DISTANCE_SHARE``,
  i.e. the smallest error it would not call accurate: "slightly" is read as that, an assumption stated here).
* E_d_vs_truth is the study's own measure (mean of truth z minus measured z over the truth ROI,
  ``simsensors/studies/thesis/measure.py`` ``measure_plane``), seed ``capture_seed(0, scene)`` as the study.
* The scale enters after matching as ``z' = s z`` (the same disparities, converted with ``s b``), so one
  capture per shot at ``s = 1`` gives E_d(s) = mean(t) - s mean(m) exactly and the least-squares fit over the
  shots is closed-form; the fitted unit is then captured on two board shots to check that (to 1e-4).
* ``calib_focal_scale`` cannot be told apart from the baseline scale on these measures (both give ``z' = s z``,
  E_d reads only z), so it is not fitted.

Run
---
::

    .venv/bin/python tools/fit_oak_unit.py --out DIR [--target-share 0.02] [--preset high_density]
    .venv/bin/python tools/fit_oak_unit.py --out DIR --quick      # smoke run: 160 x 120, 2 board + 1 wall shot

Writes ``DIR/fit_oak_unit.json`` (the fitted value, labelled fitted, the per-shot rows, the wall prediction
labelled predicted) and ``DIR/fit_oak_unit.csv``. The full run (8 board shots, 9 wall shots at 640 x 480)
takes a few minutes on two cores. Its result is the ``thesis_unit`` preset in ``simsensors/sensors/oak.py``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _toolkit import OutDir, add_common, set_threads  # noqa: E402

TOOL = "fit_oak_unit"
DISTANCES_MM = (500, 1000, 1500, 2000, 2500, 3000)
ANGLES = (0, 30, 60)
QUICK = dict(width=160, height=120)


def _shots(kind, quick):
    if kind == "board":      # 5e: at >= 30 deg and >= 1.5 m (the fitted shots)
        shots = [(d, a) for d in DISTANCES_MM for a in ANGLES if d >= 1500 and a >= 30]
        return shots[:2] if quick else shots
    shots = [(d, a) for d in DISTANCES_MM for a in ANGLES if 2000 <= d <= 3000]     # 6b: 2-3 m, every angle
    return shots[-1:] if quick else shots


def _scene_name(kind, d, a):
    return f"thesis_board_wood_{d}mm_{a}deg" if kind == "board" else f"thesis_wall_concrete_{d}mm_{a}deg"


def measure(sensor, name):
    """(mean truth z, mean measured z, n) over the study's truth ROI of one shot (m), the study's seed."""
    import simsensors as ss
    from simsensors.studies.thesis.measure import _plane_roi
    from simsensors.studies.thesis.plan import _scene_meta_and_name, capture_seed
    scene = ss.load_scene(name)
    meta = _scene_meta_and_name(name)[1]
    frame = sensor.capture(scene, seed=capture_seed(0, name))
    _, roi = _plane_roi(scene, meta, frame, "truth")
    sel = roi.mask & np.isfinite(frame.depth_m) & np.isfinite(frame.truth.depth_m)
    tz = frame.truth.depth_m[sel].astype(np.float64)
    mz = frame.depth_m[sel].astype(np.float64)
    return float(tz.mean()) if tz.size else float("nan"), float(mz.mean()) if mz.size else float("nan"), int(sel.sum())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_common(ap)
    ap.add_argument("--quick", action="store_true", help="smoke run: 160 x 120, two board shots, one wall shot")
    ap.add_argument("--target-share", type=float, default=0.02,
                    help="E_d_vs_truth / d the fit aims at on the 5e shots (default 0.02: 2 %% short; a reading "
                         "of the thesis' 'slightly underestimates', not a published number)")
    ap.add_argument("--preset", default="high_density", help="the OAK-D-Lite preset the unit runs (high_density)")
    a = ap.parse_args(argv)
    out = OutDir(a.out, TOOL)
    out.check(f"{TOOL}.json", f"{TOOL}.csv")
    set_threads(a.threads)

    import simsensors as ss
    size = QUICK if a.quick else {}
    t0 = time.time()
    perfect = ss.make_sensor("oak_d_lite", preset=a.preset, **size)
    rows = []
    for kind in ("board", "wall"):
        for d, ang in _shots(kind, a.quick):
            name = _scene_name(kind, d, ang)
            t, m, n = measure(perfect, name)
            rows.append({"experiment": kind, "scene": name, "distance_mm": d, "angle_deg": ang, "truth_mean_m": t,
                         "measured_mean_m_perfect": m, "n": n})
            print(f"{name}: perfect unit E_d_vs_truth {1000 * (t - m):+.1f} mm ({100 * (t - m) / (d / 1000):+.2f} %"
                  f" of d), {n} px", flush=True)
    board = [r for r in rows if r["experiment"] == "board" and np.isfinite(r["measured_mean_m_perfect"])]
    if not board:
        raise SystemExit(f"{TOOL}: no valid board shot to fit on")
    # least squares of e_i(s) = (T_i - s M_i) / d_i against the target share: closed form in s
    Md = np.array([r["measured_mean_m_perfect"] / (r["distance_mm"] / 1000) for r in board])
    Td = np.array([r["truth_mean_m"] / (r["distance_mm"] / 1000) for r in board])
    s_fit = float(np.sum(Md * (Td - a.target_share)) / np.sum(Md * Md))
    s_fit = round(s_fit, 4)
    fitted = ss.make_sensor("oak_d_lite", preset=a.preset, calib_baseline_scale=s_fit, **size)
    check = []
    for r in board[:2]:            # the fitted unit captured: z' = s z on the same disparities
        t, m, _ = measure(fitted, r["scene"])
        check.append(abs(m - s_fit * r["measured_mean_m_perfect"]) / m)
    for r in rows:
        dm = r["distance_mm"] / 1000
        r["role"] = "fitted" if r["experiment"] == "board" else "predicted"
        r["e_d_share_perfect"] = (r["truth_mean_m"] - r["measured_mean_m_perfect"]) / dm
        if r["experiment"] == "board":
            r["e_d_share_unit"] = (r["truth_mean_m"] - s_fit * r["measured_mean_m_perfect"]) / dm
        else:
            # held out: the wall shot captured again with the fitted unit (a capture, not the closed form)
            t, m, n = measure(fitted, r["scene"])
            r["e_d_share_unit"] = (t - m) / dm
            r["measured_mean_m_unit"] = m
    walls = [r for r in rows if r["experiment"] == "wall" and np.isfinite(r["e_d_share_unit"])]
    share = float(np.mean([abs(r["e_d_share_unit"]) for r in walls])) if walls else float("nan")
    share_perfect = float(np.mean([abs(r["e_d_share_perfect"]) for r in walls])) if walls else float("nan")
    board_unit = float(np.mean([r["e_d_share_unit"] for r in board]))
    res = {"tool": TOOL, "quick": bool(a.quick), "preset": a.preset, "size": size or "640 x 480",
           "fitted": {"calib_baseline_scale": s_fit, "role": "fitted",
                      "fitted_on": "thesis experiment 5, finding 5e: OAK-D-Lite board E_d_vs_truth at >= 30 deg "
                                   "and >= 1.5 m",
                      "target_share": a.target_share,
                      "target_note": "the thesis gives no number: 'slightly underestimates' read as this share",
                      "board_mean_share_after_fit": board_unit,
                      "check_capture_rel_diff_max": float(max(check))},
           "prediction_6b": {"role": "predicted", "mean_abs_share_2_3m_unit": share,
                             "mean_abs_share_2_3m_perfect": share_perfect, "published": [0.10, 0.25],
                             "shots": len(walls)},
           "rows": rows, "seconds": time.time() - t0}
    out.write_json(f"{TOOL}.json", res)
    out.write_csv(f"{TOOL}.csv", rows, fields=["experiment", "role", "scene", "distance_mm", "angle_deg", "n",
                                               "truth_mean_m", "measured_mean_m_perfect", "e_d_share_perfect",
                                               "e_d_share_unit", "measured_mean_m_unit"])
    print(f"fitted calib_baseline_scale = {s_fit} (fitted on 5e, target E_d/d {a.target_share:+.3f}; "
          f"board mean E_d/d after the fit {100 * board_unit:+.2f} %)")
    print(f"predicted 6b: OAK wall mean |E_d|/d at 2-3 m {100 * share:.1f} % with the unit "
          f"({100 * share_perfect:.1f} % perfect unit; published 10-25 %)")
    print(f"check: the fitted unit's captures match s x the perfect unit's depth within {max(check):.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
