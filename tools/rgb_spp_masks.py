"""How many samples the stereo cameras' colour image needs for the thesis ROI (``--roi segment``).

For study scenes, renders the colour image that ``align_to_rgb`` registers the depth to at several
``rgb_spp`` (denoised, as the cameras do) and compares each with a high-sample reference of the same scene
and pose:
- the image: relative RMS difference to the reference over the pixels the reference lights;
- the HSV masks (:func:`simsensors.metrology.roi.segment_colour`) of every object that covers at least
  ``--min-px`` pixels, calibrated on its truth pixels as :func:`~simsensors.metrology.roi.select_roi` does:
  pixels that differ from the reference's mask, as a share of the reference mask.

Usage::

    python scripts/rgb_spp_masks.py [--sensor d415] [--spp 4,8] [--ref-spp 64] [--scenes NAME,...]

Prints one row per scene, object and spp. The depth part of each capture is the same at every spp (same seed),
so only the colour image differs.
"""
from __future__ import annotations

import argparse

import numpy as np

DEFAULT_SCENES = ("thesis_board_wood_1000mm_0deg", "thesis_board_wood_3000mm_60deg",
                  "thesis_wall_concrete_2000mm_30deg", "thesis_spheres_wood_500mm",
                  "thesis_cuboid_10x10_800mm")


def main():
    import simsensors as ss
    from simsensors.metrology.roi import grow_mask, segment_colour

    ap = argparse.ArgumentParser()
    ap.add_argument("--sensor", default="d415")
    ap.add_argument("--spp", default="4,8")
    ap.add_argument("--ref-spp", type=int, default=64)
    ap.add_argument("--scenes", default=",".join(DEFAULT_SCENES))
    ap.add_argument("--min-px", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    spps = [int(x) for x in a.spp.split(",") if x]
    names = [n for n in a.scenes.split(",") if n]
    known = set(ss.list_scenes())
    print(f"{'scene':36s} {'object':>6s} {'ref px':>7s}" + "".join(f" {'img@' + str(s):>8s} {'mask@' + str(s):>8s}"
                                                                  for s in spps))
    for name in names:
        if name not in known:
            cands = sorted(k for k in known if k.startswith(name))
            if not cands:
                raise SystemExit(f"unknown scene {name!r}")
            name = cands[0]
        sc = ss.load_scene(name)
        frames = {}
        for spp in spps + [a.ref_spp]:
            frames[spp] = ss.make_sensor(a.sensor, align_to_rgb=True, rgb_spp=spp).capture(sc, seed=a.seed)
        ref = frames[a.ref_spp]
        rgb_ref = np.asarray(ref.images["rgb"], dtype=np.float64)
        lit = rgb_ref.mean(axis=-1) > 1e-3 * rgb_ref.mean()
        inst = ref.truth.instance_id
        ids, counts = np.unique(inst[inst > 0], return_counts=True)
        for oid, cnt in zip(ids, counts):
            if cnt < a.min_px:
                continue
            tm = inst == oid
            win = grow_mask(tm, max(3, int(round(0.1 * max(np.ptp(np.nonzero(tm)[0]), np.ptp(np.nonzero(tm)[1]))))))
            m_ref = segment_colour(rgb_ref, tm, win)
            row = f"{name:36s} {int(oid):6d} {int(m_ref.sum()):7d}"
            for spp in spps:
                rgb = np.asarray(frames[spp].images["rgb"], dtype=np.float64)
                img_err = np.sqrt(np.mean((rgb[lit & tm] - rgb_ref[lit & tm]) ** 2)) / np.sqrt(np.mean(rgb_ref[lit & tm] ** 2))
                m = segment_colour(rgb, tm, win)
                row += f" {100 * img_err:7.2f}% {100 * np.count_nonzero(m != m_ref) / max(1, m_ref.sum()):7.2f}%"
            print(row, flush=True)


if __name__ == "__main__":
    main()
