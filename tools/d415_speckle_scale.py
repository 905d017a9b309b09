#!/usr/bin/env python
"""Size of the D415 matcher's wrong-match regions against the speckle window: the calibration of its size.

What it measures
----------------
Closer than min-Z the true match lies beyond the disparity search, so every winner there is a wrong minimum;
the survivors of the uniqueness and left-right tests are small coherent regions that a speckle filter sized in
block areas removes. For each scene (default: the wood board at 500 mm, 60 and 30 deg, and the concrete wall
at 500 mm, 60 deg, whose near parts are closer than min-Z) the tool captures the D415 once, reruns its matcher
(:func:`simsensors.sensors.stereo.match`) without speckle removal, applies OpenCV's speckle filter (the
matcher's own removal, ``cv2.filterSpeckles`` on 1/16 px disparities) for windows of 0 ... 10 block areas, and
counts the wrong pixels (|d - d_true| >= 1 px) in the too-close part, the wrong pixels elsewhere and the right
pixels that survive. The rule: the smallest window that leaves no wrong too-close pixel in any scene.

What it backs
-------------
``_SPECKLE_BLOCKS = 8.0`` in ``simsensors/sensors/realsense.py`` (with its comment: after 5 / 6 / 7 / 8 block
areas 2007 / 610 / 610 / 0 wrong too-close pixels on the 60 deg board, the right pixels 389820 -> 388857 at
60 deg) and ``D415Params.speckle_window_px = 648`` (8 block areas of 9 x 9).

Run
---
::

    .venv/bin/python tools/d415_speckle_scale.py --out DIR [SCENE ...] [--preset default] [--param key=value ...]
    .venv/bin/python tools/d415_speckle_scale.py --out DIR --quick     # smoke run

Writes ``DIR/speckle_scale.csv`` (one row per scene and window) and ``DIR/speckle_scale.json`` (the smallest
window meeting the rule, against the sensor's ``speckle_window_px``). The full run (three 1280 x 720 captures
at 4 spp and three matcher runs) takes one to two minutes on two cores; ``--quick`` takes the 60 deg board at
320 x 180 with a 32-level search (min-Z about 0.43 m, as at full size) in about 5 s.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _toolkit import OutDir, add_common, parse_params, set_threads  # noqa: E402

TOOL = "speckle_scale"
SCENES = ("thesis_board_wood_500mm_60deg", "thesis_board_wood_500mm_30deg", "thesis_wall_concrete_500mm_60deg")
BLOCKS = (0.0, 0.5, 1.0, 2.0, 3.0, 5.0, 6.0, 7.0, 8.0, 10.0)
QUICK = dict(width=320, height=180, num_disparities=32)


def speckle_table(scene_name: str, sensor) -> list[dict]:
    """Wrong / right pixels left after the speckle filter, per window (block areas) on one capture."""
    import cv2

    import simsensors as ss
    from simsensors.sensors.stereo import depth_to_disparity, match, to_8bit
    f = sensor.capture(ss.load_scene(scene_name), seed=0)
    K, bits = sensor.intrinsics, sensor.params.adc_bits
    mp = dataclasses.replace(sensor.matcher_params(), speckle_window_px=0)
    td = depth_to_disparity(f.truth.depth_m, K.fx, sensor.params.baseline_m)
    d = match(to_8bit(f.images["ir_left"], bits), to_8bit(f.images["ir_right"], bits), mp).disparity_px
    vv = np.isfinite(d)
    with np.errstate(invalid="ignore"):
        bad = vv & np.isfinite(td) & (np.abs(d - td) >= 1)
    close = np.nan_to_num(td) > mp.max_disparity
    area = mp.block_size ** 2
    rows = []
    for k in BLOCKS:
        w = int(round(k * area))
        d16 = np.where(vv, np.round(d * 16), -16).astype(np.int16)
        if w:
            cv2.filterSpeckles(d16, -16, w, 16)
        keep = d16 >= 0
        rows.append({"scene": scene_name, "blocks": k, "window_px": w,
                     "wrong_too_close": int((keep & bad & close).sum()),
                     "wrong_other": int((keep & bad & ~close).sum()),
                     "right": int((keep & vv & ~bad).sum()), "too_close_px": int(close.sum())})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_common(ap)
    ap.add_argument("scenes", nargs="*", help=f"scenes (default: {', '.join(SCENES)})")
    ap.add_argument("--quick", action="store_true", help="smoke run: the 60 deg board at 320 x 180")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                    help="D415 parameter override, VALUE as JSON (repeatable)")
    a = ap.parse_args(argv)
    params = {**(dict(QUICK) if a.quick else {}), **parse_params(a.param)}
    scenes = a.scenes or (SCENES[:1] if a.quick else SCENES)
    out = OutDir(a.out, TOOL)
    out.check(f"{TOOL}.csv", f"{TOOL}.json")
    set_threads(a.threads)

    import simsensors as ss
    t0 = time.time()
    s = ss.make_sensor("d415", preset=a.preset, **params)
    mp = s.matcher_params()
    print(f"block {mp.block_size}x{mp.block_size} = {mp.block_size ** 2} px; max disparity {mp.max_disparity}; "
          f"overrides {params}")
    rows = []
    for name in scenes:
        t = speckle_table(name, s)
        rows += t
        print(f"\n{name} (too close: {t[0]['too_close_px']} px)")
        print("window_px blocks  wrong_too_close  wrong_other  right")
        for r in t:
            print(f"{r['window_px']:9d} {r['blocks']:6.1f}  {r['wrong_too_close']:15d}  {r['wrong_other']:11d}  "
                  f"{r['right']}", flush=True)
    clean = [k for k in BLOCKS if all(r["wrong_too_close"] == 0 for r in rows if r["blocks"] == k)]
    chosen = min(clean) if clean else None
    current = s.params.speckle_window_px / mp.block_size ** 2
    print(f"\nsmallest window leaving no wrong too-close pixel in {len(scenes)} scene(s): "
          + (f"{chosen:g} block areas ({int(round(chosen * mp.block_size ** 2))} px)" if chosen is not None
             else f"none up to {BLOCKS[-1]:g} block areas")
          + f"; the sensor's speckle_window_px: {s.params.speckle_window_px} ({current:g} block areas)")
    out.write_csv(f"{TOOL}.csv", rows)
    p = out.write_json(f"{TOOL}.json", {
        "scenes": list(scenes), "preset": a.preset, "overrides": params, "quick": a.quick,
        "block_size": mp.block_size, "max_disparity": mp.max_disparity,
        "chosen_blocks": chosen, "sensor_speckle_window_px": s.params.speckle_window_px,
        "sensor_blocks": current, "elapsed_s": round(time.time() - t0, 1)})
    print("wrote", p.parent)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
