"""Probe the concave-profile measure E_p on one cut-out cuboid shot.

Usage::

    python scripts/metrology_cuboid_probe.py SENSOR PRESET SCENE [--out /tmp/metrology] [--param key=value ...]

Captures the shot, runs :func:`simsensors.metrology.study.measure_cuboid`, and splits the points counted
as "inside the cut-out" by what the pixel's TRUE surface is (pocket floor, pocket wall, top face) using
the truth depth of the same pixel, so mixed pixels / flying pixels can be told from floor noise. Writes
the depth error image of the cuboid to PNG.
"""
from __future__ import annotations

import json
import sys

import numpy as np


def main(argv):
    import cv2
    cv2.setNumThreads(1)
    from simsensors.render.variant import set_thread_count
    set_thread_count(2)
    from simsensors.geometry import backproject, invert_transform, transform_points
    from simsensors.metrology import roi as R
    from simsensors.metrology import study as S
    from simsensors.sensors import make_sensor

    out = argv[argv.index("--out") + 1] if "--out" in argv else "/tmp/metrology"
    sensor_name, preset, scene_name = argv[:3]
    preset = None if preset == "default" else preset
    config = S.StudyConfig(presets={sensor_name: [preset]}, experiments=("cuboid",))
    units, _, _ = S.plan_units([sensor_name], config)
    unit = [u for u in units if u.scene_name == scene_name][0]
    scene = S._load_unit_scene(unit)
    params = {}
    for i, x in enumerate(argv):
        if x == "--param":
            k, v = argv[i + 1].split("=", 1)
            try:  # VALUE as JSON, like the command line's --param (true/false, 9, 0.57, "census")
                params[k] = json.loads(v)
            except json.JSONDecodeError:
                params[k] = v
    sensor = make_sensor(sensor_name, preset=preset, **params)
    rows, fig, _ = S.measure_cuboid(unit, scene, sensor, config, S._rng(unit, config))
    for r in rows:
        print(f"  {r['metric']:14s} {r['value']}  n={r['n_points']}  {r['note']}")
    # per-pixel split (same capture: seed fixed)
    frame = sensor.capture(scene, seed=config.seed)
    obj, truth = S._cuboid_target(scene)
    Tmw = invert_transform(np.asarray(truth["T_world_obj"], float))
    sx, sy, sz = truth["size_m"]
    pk = truth["pocket"]
    w, l, d = pk["width_m"], pk["length_m"], pk["depth_m"]
    mask = R.instance_mask(frame, [obj.instance_id, *obj.part_ids]) & frame.valid
    Tc = frame.T_world_cam
    meas = transform_points(Tmw, transform_points(Tc, backproject(frame.depth_m, frame.intrinsics, mask)))
    tru = transform_points(Tmw, transform_points(Tc, backproject(frame.truth.depth_m, frame.intrinsics, mask)))
    inside = (np.abs(meas[:, 0]) < w / 2) & (np.abs(meas[:, 1]) < l / 2)
    t_in = (np.abs(tru[:, 0]) < w / 2 - 1e-4) & (np.abs(tru[:, 1]) < l / 2 - 1e-4)
    floor = t_in & (np.abs(tru[:, 2] - (sz - d)) < 2e-4)
    top = np.abs(tru[:, 2] - sz) < 2e-4
    wall = ~floor & ~top
    dz = meas[:, 2] - tru[:, 2]
    print(f"points in the outline by measured xy: {inside.sum()}; true floor {np.sum(inside & floor)}, "
          f"true wall {np.sum(inside & wall)}, true top {np.sum(inside & top)}")
    for name, m in (("floor", inside & floor), ("wall", inside & wall), ("top", inside & top),
                    ("top face outside", ~inside & top)):
        if m.any():
            e = meas[m, 2] - (sz - d)
            print(f"  {name:16s} n={m.sum():5d}  z - floor: mean {1e3 * e.mean():6.2f} mm  median "
                  f"{1e3 * np.median(e):6.2f}  |dz vs truth| mean {1e3 * np.abs(dz[m]).mean():5.2f} mm  "
                  f"median {1e3 * np.median(np.abs(dz[m])):5.2f}")
    # image of the depth error on the cuboid
    err = np.full(frame.depth_m.shape, np.nan)
    err[mask] = (frame.depth_m - frame.truth.depth_m)[mask]
    vv, uu = np.nonzero(mask)
    crop = err[vv.min():vv.max() + 1, uu.min():uu.max() + 1]
    img = np.clip((crop * 1e3 + 10) / 20 * 255, 0, 255)
    img = np.where(np.isfinite(crop), img, 0).astype(np.uint8)
    img = cv2.resize(cv2.applyColorMap(img, cv2.COLORMAP_JET), None, fx=6, fy=6, interpolation=cv2.INTER_NEAREST)
    import os
    os.makedirs(out, exist_ok=True)
    tag = "".join(f"_{k}{v}" for k, v in params.items())
    p = f"{out}/cuboid_{sensor_name}_{preset}_{scene_name}{tag}_err.png"
    cv2.imwrite(p, img)
    print("depth error image (-10..+10 mm, jet):", p)


if __name__ == "__main__":
    main(sys.argv[1:])
