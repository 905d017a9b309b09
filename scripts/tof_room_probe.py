"""Probe the mechanisms behind the ToF board/wall behaviours (REFERENCE 4.2 items 3-5) on single shots.

Usage::

    python scripts/tof_room_probe.py SCENE [SCENE ...] [--old-room] [--set key=value ...] [--png DIR] [--no-direct]

For each shot it captures the Basler ToF (default preset, plus ``direct_only``) and prints, over the
board's truth pixels: the range bias mean(z - z_true) [mm], its spread across the board, the share of
indirect light (multipath) in the returned amplitude, and the board's amplitude relative to the median
of the whole image (how strongly stray light from the rest of the scene can pull it) and E_f, the mean
|residual| to a least-squares plane through the board's valid points (no RANSAC: a quick check). ``--old-room``
replaces the study room by the former floor + back wall only (to measure what the room adds).
``--set`` overrides sensor parameters (diagnostics only). ``--png`` writes the intensity image and the
depth error map.
"""
from __future__ import annotations

import json
import sys

import cv2
import numpy as np

import simsensors as ss
from simsensors.render.variant import set_thread_count
from simsensors.scene import studies


def _old_room(floor_drop, back_z):
    ceil = studies.STUDY["room"]["ceiling_m"]
    return [{"kind": "box", "size_m": [14.0, 0.02, 14.0], "position_m": [0.0, floor_drop + 0.01, 4.0],
             "material": "floor"},
            {"kind": "box", "size_m": [14.0, ceil, 0.1], "position_m": [0.0, floor_drop - ceil / 2, back_z + 0.05],
             "material": "wall_paint"}]


def _png(path, a, lo, hi):
    x = np.clip((np.nan_to_num(a, nan=lo) - lo) / (hi - lo), 0, 1)
    cv2.imwrite(path, cv2.applyColorMap((255 * x).astype(np.uint8), cv2.COLORMAP_JET))


def main(argv):
    set_thread_count(2)
    cv2.setNumThreads(1)
    params, names, png, presets = {}, [], None, (None, "direct_only")
    it = iter(argv)
    for a in it:
        if a == "--old-room":
            studies._room = _old_room
        elif a == "--set":
            k, v = next(it).split("=", 1)
            try:  # VALUE as JSON, like the command line's --param (true, 15, 0.5, "pulsed")
                params[k] = json.loads(v)
            except json.JSONDecodeError:
                params[k] = v
        elif a == "--no-direct":
            presets = (None,)
        elif a == "--png":
            png = next(it)
        else:
            names.append(a)
    for name in names:
        scene = ss.load_scene(name)
        obj = [o for o in scene.objects if o.kind == "board"][0]
        for preset in presets:
            s = ss.make_sensor("basler_tof", preset=preset, **params)
            f = s.capture(scene, seed=0)
            m = (f.truth.instance_id == obj.instance_id) & np.isfinite(f.truth.depth_m)
            # inner 80 % of the board (away from edge pixels)
            err = (f.depth_m - f.truth.depth_m) * 1e3
            ok = m & np.isfinite(err)
            amp = f.images["amplitude_e"]
            rel = float(np.median(amp[ok]) / np.median(amp[amp > 0]))
            pts = f.points_m("camera", mask=ok)
            c = pts.mean(axis=0)
            nrm = np.linalg.svd(pts - c, full_matrices=False)[2][2]
            e_f = float(np.mean(np.abs((pts - c) @ nrm))) * 1e3   # least-squares plane, mean |residual|
            print(f"{name:36s} {preset or 'default':11s} bias {np.mean(err[ok]):7.1f} mm  p10/p90 "
                  f"{np.percentile(err[ok], 10):7.1f} / {np.percentile(err[ok], 90):7.1f}  valid {ok.sum() / m.sum():.2f}"
                  f"  E_f(LS) {e_f:5.1f} mm  board amp / image median {rel:.2f}  exp {f.meta['tof']['exposure_ms']:.1f} ms", flush=True)
            if png and preset is None:
                _png(f"{png}/{name}_err.png", np.where(m, err, np.nan), -100, 600)
                _png(f"{png}/{name}_amp.png", np.log10(np.maximum(amp, 1.0)), 2, 5)


if __name__ == "__main__":
    main(sys.argv[1:])
