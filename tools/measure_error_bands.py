#!/usr/bin/env python
"""Expected depth error bands of every sensor, measured on the simulator: bias and spread against distance and
incidence angle on a matte and a dark flat target.

What it measures
----------------
A flat board much larger than the field of view (so the region never sees an edge), at z = ``--distances``
(metres, board centre on the optical axis) and turned by ``--angles`` (degrees, about the vertical axis),
made of ``concrete`` ("matte": the thesis wall's material, a textured diffuse surface) or ``pla_black``
("dark": the thesis cuboids' black PLA), lit by the thesis room's lights. Each sensor captures it at its
default resolution with seed ``--seeds``; the region is the central ``--roi`` share of each image side, on the
board's front face (``frame.truth.surface_id``) eroded by 2 px. Over the region's pixels with valid depth:
``bias_m`` = mean(depth - truth z-depth), ``sigma_m`` = their standard deviation (spatial, within one frame:
speckle, matching noise, multipath ripple; not the temporal noise of one pixel), ``valid_fraction`` = the share
of region pixels with depth. Fewer than 5 % valid pixels: bias and sigma are null (the sensor gives no depth
there, e.g. passive stereo on an untextured black board).

What it backs
-------------
``Sensor.expected_error(z_m, incidence_deg, surface)`` (``simsensors/sensors/error_bands.py``), which reads the
table this tool installs with ``--install`` as ``simsensors/sensors/error_bands_table.py``, stating the scene,
seeds and simsensors version that produced it; the test kit's assertion helpers use it for their default
tolerances. The numbers are the simulator's, not the devices' datasheets.

Run
---
::

    .venv/bin/python tools/measure_error_bands.py --out DIR [--sensors ideal,d415,...] [--presets]
        [--distances 0.5,1,2,3] [--angles 0,45] [--seeds 0] [--roi 0.2] [--install]
    .venv/bin/python tools/measure_error_bands.py --out DIR --quick      # smoke run (ideal, 64 x 48)

Writes ``DIR/error_bands.csv`` (one row per sensor, preset, surface, distance, angle, seed) and
``DIR/error_bands.json`` (the table); ``--presets`` measures every preset of each sensor too (default: the
sensor's default preset only). The defaults take about 5-10 minutes on two cores.
"""
from __future__ import annotations

import argparse
import math
import pprint
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import simsensors as ss  # noqa: E402
from simsensors.scene import scene_from_dict  # noqa: E402
from simsensors.scene.studies import STUDY, room_lights  # noqa: E402
from simsensors.sensors import sensor_class  # noqa: E402
from tools._toolkit import OutDir, add_common, set_threads  # noqa: E402

SURFACES = {"matte": "concrete", "dark": "pla_black"}
MIN_VALID = 0.05


def target_scene(z_m: float, angle_deg: float, material: str):
    """A board 4 z wide and high (filling any of the sensors' fields of view), centre at (0, 0, z), turned by
    ``angle_deg`` about the vertical (y) axis, in the thesis room's light."""
    side = max(2.0, 4.0 * z_m)
    return scene_from_dict({
        "name": f"error_band_{material}_{z_m:g}m_{angle_deg:g}deg",
        "camera": {"position_m": [0, 0, 0], "look_at_m": [0, 0, 1], "up": [0, -1, 0]},
        "objects": [{"kind": "board", "size_m": [side, side, 0.02], "material": material,
                     "position_m": [0.0, 0.0, z_m + 0.01 / math.cos(math.radians(angle_deg))],
                     "rotation_deg": [0.0, float(angle_deg), 0.0]}],
        "lights": room_lights(STUDY["room"]["floor_drop_m"])}, source="tools/measure_error_bands.py")


def measure(frame, roi: float) -> dict:
    H, W = frame.depth_m.shape
    box = np.zeros((H, W), bool)
    h, w = max(1, int(round(H * roi / 2))), max(1, int(round(W * roi / 2)))
    box[H // 2 - h:H // 2 + h, W // 2 - w:W // 2 + w] = True
    front = 1000 * 1 + 5                      # the board (instance 1)'s front face (simsensors.scene.surfaces)
    region = box & frame.surface_mask(front, erode_px=2)
    n = int(region.sum())
    valid = region & frame.valid
    err = (frame.depth_m.astype(np.float64) - frame.truth.depth_m)[valid]
    share = float(valid.sum() / n) if n else 0.0
    ok = share >= MIN_VALID and err.size >= 10
    return {"n_region_px": n, "valid_fraction": share,
            "bias_m": float(err.mean()) if ok else None, "sigma_m": float(err.std()) if ok else None}


def install(result: dict) -> Path:
    """Write ``result`` into ``simsensors/sensors/error_bands_table.py`` (the table the package reads): the
    sensors and presets measured replace theirs, the others stay; ``measured_with`` records, per sensor and
    preset, the simsensors version and seeds of its bands."""
    dst = Path(__file__).resolve().parents[1] / "simsensors" / "sensors" / "error_bands_table.py"
    from simsensors.sensors.error_bands import error_table
    old = error_table()
    merged = {**old, **{k: v for k, v in result.items() if k != "sensors"}}
    merged["sensors"] = {n: dict(p) for n, p in old.get("sensors", {}).items()}
    merged["measured_with"] = {n: dict(p) for n, p in old.get("measured_with", {}).items()}
    for name, presets in result["sensors"].items():
        for preset, bands in presets.items():
            merged["sensors"].setdefault(name, {})[preset] = bands
            merged["measured_with"].setdefault(name, {})[preset] = {"version": result["version"],
                                                                    "seeds": result["seeds"]}
    result = merged
    dst.write_text('"""Expected depth error bands measured on the simulator by tools/measure_error_bands.py '
                   '--install.\n\nDo not edit: run the tool again. Its docstring describes the scene, region and '
                   'statistics."""\n\n'
                   f"TABLE = {pprint.pformat(result, width=110, sort_dicts=False)}\n", encoding="utf-8")
    return dst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_common(ap)
    ap.add_argument("--sensors", default=",".join(ss.list_sensors()))
    ap.add_argument("--presets", action="store_true", help="every preset of each sensor too")
    ap.add_argument("--distances", default="0.5,1,2,3")
    ap.add_argument("--angles", default="0,45")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--roi", type=float, default=0.2)
    ap.add_argument("--quick", action="store_true", help="smoke run: ideal sensor at 64 x 48, 1 m, 0 deg")
    ap.add_argument("--install", action="store_true",
                    help="write the table into simsensors/sensors/error_bands_table.py")
    a = ap.parse_args(argv)
    set_threads(a.threads)
    out = OutDir(a.out, "measure_error_bands")
    out.check("error_bands.csv", "error_bands.json")
    names = ["ideal"] if a.quick else [n for n in a.sensors.split(",") if n]
    distances = [1.0] if a.quick else [float(x) for x in a.distances.split(",")]
    angles = [0.0] if a.quick else [float(x) for x in a.angles.split(",")]
    seeds = [int(x) for x in a.seeds.split(",")]
    rows, table = [], {}
    t0 = time.perf_counter()
    for name in names:
        cls = sensor_class(name)
        presets = [cls.default_preset]
        if a.presets:
            presets += [p for p in sorted(cls.presets) if p != cls.default_preset]
        for preset in presets:
            kw = {"width": 64, "height": 48} if a.quick else {}
            sensor = ss.make_sensor(name, preset=preset, **kw)
            key = preset or "default"
            entry = table.setdefault(name, {}).setdefault(key, {})
            for surface, material in SURFACES.items():
                for ang in angles:
                    for z in distances:
                        scene = target_scene(z, ang, material)
                        ms = [measure(sensor.capture(scene, seed=s), a.roi) for s in seeds]
                        for s, m in zip(seeds, ms):
                            rows.append({"sensor": name, "preset": key, "surface": surface, "material": material,
                                         "z_m": z, "incidence_deg": ang, "seed": s, **m})
                        good = [m for m in ms if m["bias_m"] is not None]
                        entry.setdefault(surface, {}).setdefault(f"{ang:g}", []).append({
                            "z_m": z, "bias_m": float(np.mean([m["bias_m"] for m in good])) if good else None,
                            "sigma_m": float(np.mean([m["sigma_m"] for m in good])) if good else None,
                            "valid_fraction": float(np.mean([m["valid_fraction"] for m in ms]))})
                        r = entry[surface][f"{ang:g}"][-1]
                        print(f"{name:13s} {key:14s} {surface:5s} {ang:4.0f} deg {z:4.1f} m: "
                              + (f"bias {1e3 * r['bias_m']:+8.2f} mm, sigma {1e3 * r['sigma_m']:7.2f} mm"
                                 if r["bias_m"] is not None else "no depth".ljust(40))
                              + f", valid {100 * r['valid_fraction']:5.1f} %  ({time.perf_counter() - t0:.0f} s)",
                              flush=True)
    result = {"version": ss.__version__, "seeds": seeds, "roi": a.roi, "surfaces": SURFACES,
              "scene": "tools/measure_error_bands.py target_scene: a 4 z board, centre on the axis, turned about y, "
                       "thesis room lights; region: central roi of each side on the eroded front face",
              "statistic": "bias = mean(depth - truth z), sigma = spatial std over the region, one frame per seed",
              "sensors": table}
    out.write_csv("error_bands.csv", rows)
    out.write_json("error_bands.json", result)
    if a.install:
        print(f"installed {install(result)}")
    print(f"wrote {out.path / 'error_bands.json'} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
