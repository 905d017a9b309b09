"""Subpixel RMS of the simulated D415 against Intel's figure (calibration of the laser speckle contrast).

Intel's depth-noise model for the D400 cameras: depth RMS = z^2 * s / (f * b), with s the "subpixel RMS".
Intel's CTO (librealsense issue 3904) puts s as low as 0.032 px for a well textured scene but advises
about 0.08 px in practice, the laser projector's speckle being one of the reasons. Intel's Depth Quality
Tool measures it as the RMS of the depth about a fitted plane over a small central ROI of a flat target,
on the raw stream (no host post-processing).

This script does the same (:func:`simsensors.metrology.measures.subpixel_rms`) on the study's board in its room,
fronto-parallel at several distances, with the board made of an opaque matte material (``--material``, default
``wall_paint``: Intel's figure is for a plain flat target; the study's wood is translucent at 850 nm since stop
5, which blurs the dots and raises s, see :mod:`simsensors.render.subsurface`): post-processing off, a central ROI of ``--roi`` of the image width and height (on the board), plane fitted by least
squares, s = RMS * f b / z^2. It sweeps the speckle contrast (``--contrasts``) and prints s per distance and
the contrast whose mean s meets ``--target`` (linear interpolation between the swept values).

Usage::

    python scripts/d415_subpixel_rms.py [--distances 1000,1500,2000] [--contrasts 0,0.5,1]
        [--seeds 0,1] [--roi 0.2] [--target 0.08] [--material wall_paint] [--param key=value ...] [--png DIR]
"""
from __future__ import annotations

import json
import sys

import numpy as np

# Intel (librealsense issue 3904, A. Grunnet-Jepsen): "best to use about 0.08" px subpixel RMS
INTEL_SUBPIXEL_RMS_PX = 0.08


def flat_target(scene_dict: dict, material: str):
    """The study board scene with the board (its first object) made of ``material``."""
    import copy

    import simsensors as ss
    d = copy.deepcopy(scene_dict)
    d["objects"][0]["material"] = material
    d["name"] = d["name"].replace("_wood_", f"_{material}_")
    return ss.scene_from_dict(d)


def main(argv):
    import cv2
    cv2.setNumThreads(1)
    from simsensors.render.variant import set_thread_count
    set_thread_count(2)
    import simsensors as ss
    from simsensors.metrology.measures import subpixel_rms
    from simsensors.scene.studies import board_scene

    distances, contrasts, seeds, roi, target = [1000, 1500, 2000], [0.0, 0.5, 1.0], [0, 1], 0.2, INTEL_SUBPIXEL_RMS_PX
    params, png, preset, material = {}, None, "default", "wall_paint"
    it = iter(argv)
    for a in it:
        if a == "--distances":
            distances = [int(x) for x in next(it).split(",")]
        elif a == "--contrasts":
            contrasts = [float(x) for x in next(it).split(",")]
        elif a == "--seeds":
            seeds = [int(x) for x in next(it).split(",")]
        elif a == "--roi":
            roi = float(next(it))
        elif a == "--target":
            target = float(next(it))
        elif a == "--preset":
            preset = next(it)
        elif a == "--param":
            k, v = next(it).split("=", 1)
            params[k] = json.loads(v)
        elif a == "--png":
            png = next(it)
        elif a == "--material":
            material = next(it)
        else:
            raise SystemExit(f"unknown argument {a!r}")
    off = dict(spatial_filter=False, temporal_filter=False, hole_filling=False)
    scenes = {d: flat_target(board_scene(d, 0), material) for d in distances}
    print(f"Intel subpixel RMS target {target} px; ROI {roi:.0%} of the image; preset {preset}; seeds {seeds}; "
          f"board material {material}; params {params}")
    print("contrast  " + "  ".join(f"{d:>6d}mm" for d in distances) + "   mean s   (depth RMS mm per distance)")
    means = []
    for c in contrasts:
        s = ss.make_sensor("d415", preset=preset, **{**off, **params, "speckle_contrast": c})
        K = s.intrinsics
        per_d, rms_d = [], []
        for d in distances:
            vals, rmss = [], []
            for seed in seeds:
                f = s.capture(scenes[d], seed=seed)
                q = subpixel_rms(f.depth_m, K.fx, s.params.baseline_m, roi)
                sp, rms = q["subpixel_rms_px"], q["depth_rms_m"]
                vals.append(sp)
                rmss.append(rms)
                if png and seed == seeds[0]:
                    from pathlib import Path
                    Path(png).mkdir(parents=True, exist_ok=True)
                    ir = f.images["ir_left"].astype(np.float32)
                    cv2.imwrite(f"{png}/ir_c{c:g}_{d}mm.png", np.clip(ir / max(ir.max(), 1) * 255, 0, 255).astype(np.uint8))
            per_d.append(float(np.mean(vals)))
            rms_d.append(float(np.mean(rmss)) * 1000)
        means.append(float(np.mean(per_d)))
        print(f"{c:8.2f}  " + "  ".join(f"{v:8.4f}" for v in per_d) + f"   {means[-1]:.4f}   ("
              + ", ".join(f"{r:.2f}" for r in rms_d) + ")", flush=True)
    m = np.asarray(means)
    cs = np.asarray(contrasts)
    order = np.argsort(cs)
    m, cs = m[order], cs[order]
    if len(cs) > 1 and m.min() <= target <= m.max() and np.all(np.diff(m) > 0):
        print(f"contrast meeting {target} px: {float(np.interp(target, m, cs)):.3f}")
    else:
        print(f"target {target} px is not bracketed monotonically by the swept contrasts (mean s {m.round(4)})")


if __name__ == "__main__":
    main(sys.argv[1:])
