"""Size of the wrong-match regions of the D415 matcher against the speckle window (calibration evidence).

Captures the 500 mm / 60 deg board (its near half is closer than min-Z, so every match there is wrong),
runs the matcher without speckle removal and prints, for speckle windows of 0.5..10 block areas, how many
wrong pixels in the too-close part, wrong pixels elsewhere and right pixels survive. The speckle window
of :mod:`simsensors.sensors.realsense` (``_SPECKLE_BLOCKS``: 8 block areas for the census cost since stop 10,
5 for the SGBM cost before) is chosen from this table: the smallest window that leaves no wrong pixel in the
too-close part of the 500 mm boards at 30 and 60 deg and the 500 mm wall at 60 deg.

Usage::

    python scripts/d415_speckle_scale.py [SCENE]
"""
from __future__ import annotations

import dataclasses
import sys

import numpy as np


def main(argv):
    import cv2
    cv2.setNumThreads(1)
    from simsensors.render.variant import set_thread_count
    set_thread_count(2)
    import simsensors as ss
    from simsensors.sensors.stereo import depth_to_disparity, match, to_8bit
    name = argv[0] if argv else "thesis_board_wood_500mm_60deg"
    s = ss.make_sensor("d415")
    f = s.capture(ss.load_scene(name), seed=0)
    K = s.intrinsics
    mp = dataclasses.replace(s.matcher_params(), speckle_window_px=0)
    td = depth_to_disparity(f.truth.depth_m, K.fx, s.params.baseline_m)
    d = match(to_8bit(f.images["ir_left"], 10), to_8bit(f.images["ir_right"], 10), mp).disparity_px
    vv = np.isfinite(d)
    with np.errstate(invalid="ignore"):
        bad = vv & np.isfinite(td) & (np.abs(d - td) >= 1)
    close = np.nan_to_num(td) > mp.max_disparity
    area = mp.block_size ** 2
    print(f"block {mp.block_size}x{mp.block_size} = {area} px; max disparity {mp.max_disparity}")
    print("window_px blocks  wrong_too_close  wrong_other  right")
    for k in (0.0, 0.5, 1.0, 2.0, 3.0, 5.0, 6.0, 7.0, 8.0, 10.0):
        w = int(round(k * area))
        d16 = np.where(vv, np.round(d * 16), -16).astype(np.int16)
        if w:
            cv2.filterSpeckles(d16, -16, w, 16)
        keep = d16 >= 0
        print(f"{w:9d} {k:6.1f}  {int((keep & bad & close).sum()):15d}  {int((keep & bad & ~close).sum()):11d}  "
              f"{int((keep & vv & ~bad).sum())}")


if __name__ == "__main__":
    main(sys.argv[1:])
