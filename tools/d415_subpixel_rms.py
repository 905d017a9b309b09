#!/usr/bin/env python
"""Subpixel RMS of the simulated D415 against Intel's figure: the calibration of the laser speckle contrast.

What it measures
----------------
Intel's depth-noise model for the D400 cameras: depth RMS = z^2 * s / (f * b), with s the "subpixel RMS".
Intel (A. Grunnet-Jepsen, librealsense issue 3904, https://github.com/IntelRealSense/librealsense/issues/3904)
puts s as low as 0.032 px for a well textured scene but advises about 0.08 px in practice, the laser
projector's speckle being one of the reasons. Intel's Depth Quality Tool measures it as the RMS of the depth
about a fitted plane over a small central ROI of a flat target, on the raw stream (no host post-processing).

This tool does the same (:func:`simsensors.metrology.measures.subpixel_rms`) on the study's board in its room
(:func:`simsensors.scene.studies.board_scene`), fronto-parallel, made of an opaque matte material
(``--material``, default ``wall_paint``: Intel's figure is for a plain flat target; the study's wood is
translucent at 850 nm, which blurs the dots and raises s, see :mod:`simsensors.render.subsurface`):
post-processing off, a central ROI of ``--roi`` of the image sides, plane fitted by least squares,
s = RMS * f b / z^2. It sweeps the speckle contrast and reports s per contrast and distance and the contrast
whose mean s meets ``--target`` (linear interpolation between the swept values).

What it backs
-------------
``D415Params.speckle_contrast = 0.15`` in ``simsensors/sensors/realsense.py`` (field comment: wall-paint
board at 1 m, 64 spp, seed 0: 0.043 / 0.081 px at contrast 0 / 0.15, 0.08 at 0.145), the module docstring's
"0.08 px ... 0.039 px without speckle", and the slow test
``tests/test_realsense.py::test_subpixel_rms_meets_intels_figure_when_converged``.

Run
---
::

    .venv/bin/python tools/d415_subpixel_rms.py --out DIR [--distances 1000] [--contrasts 0,0.1,0.15,0.2]
        [--seeds 0] [--spp 64] [--roi 0.2] [--target 0.08] [--material wall_paint] [--param key=value ...] [--png]
    .venv/bin/python tools/d415_subpixel_rms.py --out DIR --quick     # smoke run

Writes ``DIR/subpixel_rms.csv`` (one row per contrast, distance and seed) and ``DIR/subpixel_rms.json``
(mean s per contrast, the contrast meeting the target, the sensor's current contrast); ``--png`` adds the
left IR image of each shot. The defaults (1280 x 720, 64 spp, 4 contrasts, one distance and seed) take a few
minutes on two cores; every further distance or seed multiplies that. ``--quick`` renders at 320 x 180 and
4 spp, contrasts 0 and 0.15 at 1 m (about 10 s): it checks that the tool runs, not the calibration.
"""
from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _toolkit import OutDir, add_common, parse_params, set_threads  # noqa: E402

TOOL = "d415_subpixel_rms"
# Intel (librealsense issue 3904, A. Grunnet-Jepsen): "best to use about 0.08" px subpixel RMS
INTEL_SUBPIXEL_RMS_PX = 0.08
RAW = dict(spatial_filter=False, temporal_filter=False, hole_filling=False)
QUICK = dict(width=320, height=180, num_disparities=32, spp=4)


def flat_target(distance_mm: int, material: str):
    """The study board scene (fronto-parallel at ``distance_mm``) with the board made of ``material``."""
    import simsensors as ss
    from simsensors.scene.studies import board_scene
    d = copy.deepcopy(board_scene(distance_mm, 0))
    d["objects"][0]["material"] = material
    d["name"] = d["name"].replace("_wood_", f"_{material}_")
    return ss.scene_from_dict(d)


def _floats(text):
    return [float(x) for x in text.split(",") if x]


def _ints(text):
    return [int(x) for x in text.split(",") if x]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_common(ap)
    ap.add_argument("--quick", action="store_true", help="smoke run: 320 x 180, 4 spp, contrasts 0 and 0.15 at 1 m")
    ap.add_argument("--distances", type=_ints, default=None, help="mm, comma separated (1000)")
    ap.add_argument("--contrasts", type=_floats, default=None, help="speckle contrasts (0,0.1,0.15,0.2)")
    ap.add_argument("--seeds", type=_ints, default=[0], help="capture seeds (0)")
    ap.add_argument("--spp", type=int, default=None, help="samples per pixel (64: converged)")
    ap.add_argument("--roi", type=float, default=0.2, help="central ROI side, share of the image sides")
    ap.add_argument("--target", type=float, default=INTEL_SUBPIXEL_RMS_PX)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--material", default="wall_paint")
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                    help="D415 parameter override, VALUE as JSON (repeatable)")
    ap.add_argument("--png", action="store_true", help="also write the left IR image of each shot")
    a = ap.parse_args(argv)
    params = parse_params(a.param)
    base = dict(QUICK) if a.quick else {"spp": 64}
    if a.spp is not None:
        base["spp"] = a.spp
    distances = a.distances or [1000]
    contrasts = a.contrasts or ([0.0, 0.15] if a.quick else [0.0, 0.1, 0.15, 0.2])
    out = OutDir(a.out, TOOL)
    out.check(f"{TOOL}.csv", f"{TOOL}.json")
    set_threads(a.threads)

    import simsensors as ss
    from simsensors.metrology.measures import subpixel_rms

    t0 = time.time()
    scenes = {d: flat_target(d, a.material) for d in distances}
    overrides = {**base, **RAW, **params}
    print(f"Intel subpixel RMS target {a.target} px; ROI {a.roi:.0%} of the image; preset {a.preset}; "
          f"seeds {a.seeds}; board material {a.material}; overrides {overrides}")
    print("contrast  " + "  ".join(f"{d:>6d}mm" for d in distances) + "   mean s   (depth RMS mm per distance)")
    rows, means = [], []
    for c in contrasts:
        s = ss.make_sensor("d415", preset=a.preset, **{**overrides, "speckle_contrast": c})
        K = s.intrinsics
        per_d, rms_d = [], []
        for d in distances:
            vals, rmss = [], []
            for seed in a.seeds:
                f = s.capture(scenes[d], seed=seed)
                q = subpixel_rms(f.depth_m, K.fx, s.params.baseline_m, a.roi)
                vals.append(q["subpixel_rms_px"])
                rmss.append(q["depth_rms_m"])
                rows.append({"speckle_contrast": c, "distance_mm": d, "seed": seed,
                             "subpixel_rms_px": round(q["subpixel_rms_px"], 5),
                             "depth_rms_mm": round(1e3 * q["depth_rms_m"], 4),
                             "valid_share": round(q["valid_share"], 4)})
                if a.png:
                    ir = f.images["ir_left"].astype(np.float32)
                    out.write_png(f"ir_c{c:g}_{d}mm_s{seed}.png",
                                  np.clip(ir / max(float(ir.max()), 1.0) * 255, 0, 255).astype(np.uint8))
            per_d.append(float(np.mean(vals)))
            rms_d.append(1e3 * float(np.mean(rmss)))
        means.append(float(np.mean(per_d)))
        print(f"{c:8.3f}  " + "  ".join(f"{v:8.4f}" for v in per_d) + f"   {means[-1]:.4f}   ("
              + ", ".join(f"{r:.2f}" for r in rms_d) + ")", flush=True)
    m, cs = np.asarray(means), np.asarray(contrasts)
    order = np.argsort(cs)
    m, cs = m[order], cs[order]
    meeting = None
    if len(cs) > 1 and m.min() <= a.target <= m.max() and np.all(np.diff(m) > 0):
        meeting = float(np.interp(a.target, m, cs))
        print(f"contrast meeting {a.target} px: {meeting:.3f}")
    else:
        print(f"target {a.target} px is not bracketed monotonically by the swept contrasts (mean s {m.round(4)})")
    current = float(ss.make_sensor("d415").params.speckle_contrast)
    print(f"the sensor's speckle_contrast: {current}")
    out.write_csv(f"{TOOL}.csv", rows)
    p = out.write_json(f"{TOOL}.json", {
        "target_px": a.target, "quick": a.quick, "distances_mm": distances, "seeds": a.seeds, "roi": a.roi,
        "material": a.material, "preset": a.preset, "overrides": overrides,
        "mean_subpixel_rms_px": {f"{c:g}": float(v) for c, v in zip(cs, m)},
        "contrast_meeting_target": meeting, "sensor_speckle_contrast": current,
        "elapsed_s": round(time.time() - t0, 1)})
    print("wrote", p.parent)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
