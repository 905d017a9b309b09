#!/usr/bin/env python
"""How many samples the stereo cameras' colour image needs for the thesis ROI (``--roi segment``).

What it measures
----------------
For study scenes, the tool renders the colour image that ``align_to_rgb`` registers the depth to at several
``rgb_spp`` (denoised, as the cameras do) and compares each with a high-sample reference of the same scene
and pose:

- the image: relative RMS difference to the reference over the object's pixels that the reference lights;
- the HSV masks (:func:`simsensors.metrology.roi.segment_colour`) of every object that covers at least
  ``--min-px`` pixels, calibrated on its truth pixels in a window grown around them
  (:func:`simsensors.metrology.roi.grow_mask`) as the study's ``--roi segment`` does: pixels that differ
  from the reference's mask, as a share of the reference mask.

The depth part of each capture is the same at every spp (same seed), so only the colour image differs.

What it backs
-------------
``rgb_spp: int = 8`` of the D415 (``simsensors/sensors/realsense.py``) and the OAK-D-Lite, and the README
sentence (study timings) that 4 spp would double the HSV masks' disagreement with a 64-spp reference, so it
stays at 8. Measured (D415, against 64 spp): board at 1 m, object 7, masks differ by 9.9 / 5.1 / 2.9 % at
2 / 4 / 8 spp; board at 3 m / 60 deg, object 2, by 17.0 / 11.1 / 5.5 %.

Run
---
::

    .venv/bin/python tools/rgb_spp_masks.py --out DIR [--sensor d415] [--spp 4,8] [--ref-spp 64]
        [--scenes NAME,...] [--min-px 400]
    .venv/bin/python tools/rgb_spp_masks.py --out DIR --quick     # smoke run

Writes ``DIR/rgb_spp_masks.csv`` (scene, object, spp, image error, mask disagreement) and
``DIR/rgb_spp_masks.json``. The default run (five scenes, three captures each at 1280 x 720 with a 64-spp
colour reference) takes several minutes on two cores; ``--quick`` renders the 1 m board at 320 x 180 with
4 and 8 spp against 32 spp (about 10 s). A scene name may be a prefix of a built-in scene.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _toolkit import OutDir, add_common, set_threads  # noqa: E402

TOOL = "rgb_spp_masks"
SCENES = ("thesis_board_wood_1000mm_0deg", "thesis_board_wood_3000mm_60deg", "thesis_wall_concrete_2000mm_30deg",
          "thesis_spheres_wood_500mm", "thesis_cuboid_10x10_800mm")
QUICK = dict(width=320, height=180, num_disparities=32, rgb_width=320, rgb_height=180)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_common(ap)
    ap.add_argument("--quick", action="store_true", help="smoke run: the 1 m board at 320 x 180, 4 / 8 spp against 32")
    ap.add_argument("--sensor", default="d415")
    ap.add_argument("--spp", default="4,8")
    ap.add_argument("--ref-spp", type=int, default=None, help="reference samples per pixel (64; quick 32)")
    ap.add_argument("--scenes", default=None, help=f"comma separated (default {','.join(SCENES)})")
    ap.add_argument("--min-px", type=int, default=None, help="smallest object (truth pixels) compared (400; quick 50)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    spps = [int(x) for x in a.spp.split(",") if x]
    names = [n for n in a.scenes.split(",") if n] if a.scenes else list(SCENES[:1] if a.quick else SCENES)
    ref_spp = a.ref_spp or (32 if a.quick else 64)
    min_px = a.min_px if a.min_px is not None else (50 if a.quick else 400)
    size = QUICK if a.quick else {}
    out = OutDir(a.out, TOOL)
    out.check(f"{TOOL}.csv", f"{TOOL}.json")
    set_threads(a.threads)

    import simsensors as ss
    from simsensors.metrology.roi import grow_mask, segment_colour
    t0 = time.time()
    known = set(ss.list_scenes())
    rows = []
    print(f"{'scene':36s} {'object':>6s} {'ref px':>7s}" + "".join(f" {'img@' + str(s):>8s} {'mask@' + str(s):>8s}"
                                                                  for s in spps))
    for name in names:
        if name not in known:
            cands = sorted(k for k in known if k.startswith(name))
            if not cands:
                raise SystemExit(f"{TOOL}: unknown scene {name!r}")
            name = cands[0]
        sc = ss.load_scene(name)
        frames = {spp: ss.make_sensor(a.sensor, align_to_rgb=True, rgb_spp=spp, **size).capture(sc, seed=a.seed)
                  for spp in spps + [ref_spp]}
        ref = frames[ref_spp]
        rgb_ref = np.asarray(ref.images["rgb"], dtype=np.float64)
        lit = rgb_ref.mean(axis=-1) > 1e-3 * rgb_ref.mean()
        inst = ref.truth.instance_id
        ids, counts = np.unique(inst[inst > 0], return_counts=True)
        for oid, cnt in zip(ids, counts):
            if cnt < min_px:
                continue
            tm = inst == oid
            vv, uu = np.nonzero(tm)
            win = grow_mask(tm, max(3, int(round(0.1 * max(np.ptp(vv), np.ptp(uu))))))
            m_ref = segment_colour(rgb_ref, tm, win)
            line = f"{name:36s} {int(oid):6d} {int(m_ref.sum()):7d}"
            for spp in spps:
                rgb = np.asarray(frames[spp].images["rgb"], dtype=np.float64)
                sel = lit & tm
                img_err = float(np.sqrt(np.mean((rgb[sel] - rgb_ref[sel]) ** 2)) / np.sqrt(np.mean(rgb_ref[sel] ** 2)))
                m = segment_colour(rgb, tm, win)
                mask_err = float(np.count_nonzero(m != m_ref) / max(1, m_ref.sum()))
                rows.append({"scene": name, "object": int(oid), "spp": spp, "ref_spp": ref_spp,
                             "ref_mask_px": int(m_ref.sum()), "image_error_pct": round(100 * img_err, 3),
                             "mask_disagreement_pct": round(100 * mask_err, 3)})
                line += f" {100 * img_err:7.2f}% {100 * mask_err:7.2f}%"
            print(line, flush=True)
    cur = ss.make_sensor(a.sensor).params.rgb_spp
    print(f"the sensor's rgb_spp: {cur}")
    out.write_csv(f"{TOOL}.csv", rows, ["scene", "object", "spp", "ref_spp", "ref_mask_px", "image_error_pct",
                                        "mask_disagreement_pct"])
    p = out.write_json(f"{TOOL}.json", {
        "sensor": a.sensor, "scenes": names, "spp": spps, "ref_spp": ref_spp, "min_px": min_px, "quick": a.quick,
        "overrides": size, "rows": rows, "sensor_rgb_spp": cur, "elapsed_s": round(time.time() - t0, 1)})
    print("wrote", p.parent)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
