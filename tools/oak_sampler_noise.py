"""OAK-D-Lite render noise per Mitsuba sampler and spp: relative RMS of the left image against a converged
render (multi-jittered, 128 spp), in the central half of the artefact, with the render time of the pair.

Usage::

    python scripts/oak_sampler_noise.py [--samplers independent,multijitter] [--spp 4,8]
        [--scenes thesis_board_wood_1000mm_0deg,...]

Compare the figures with the imager's own shot noise at the auto-exposure set point (printed last): render
noise is not device noise, so it should stay below it.
"""
from __future__ import annotations

import sys
import time

import numpy as np


def main(argv):
    import simsensors as ss
    from simsensors.render import render
    from simsensors.render.variant import set_thread_count
    set_thread_count(2)
    samplers, spps = ["independent", "multijitter"], [4, 8]
    scenes = ["thesis_board_wood_1000mm_0deg", "thesis_board_wood_3000mm_0deg", "thesis_wall_concrete_1000mm_0deg"]
    it = iter(argv)
    for a in it:
        if a == "--samplers":
            samplers = next(it).split(",")
        elif a == "--spp":
            spps = [int(s) for s in next(it).split(",")]
        elif a == "--scenes":
            scenes = next(it).split(",")
        else:
            raise SystemExit(f"unknown argument {a!r}")
    for name in scenes:
        sc = ss.load_scene(name)

        def left(spp, seed, sampler):
            s = ss.make_sensor("oak_d_lite", spp=spp, sampler=sampler)
            req = s.plan(sc, sc.T_world_cam, seed)
            t0 = time.perf_counter()
            v = render(req)["left"]
            dt = time.perf_counter() - t0
            r = np.asarray(v.radiance, np.float64)
            return (r.mean(-1) if r.ndim == 3 else r), v, dt

        ref, v, _ = left(128, 7, "multijitter")
        inst = np.asarray(v.instance_id)
        m = inst == 1
        H, W = m.shape
        c = np.zeros_like(m)
        c[H // 4:3 * H // 4, W // 4:3 * W // 4] = True
        m &= c
        for samp in samplers:
            for spp in spps:
                left(spp, 1, samp)                      # warm-up (kernel compile)
                a, _, dt = left(spp, 0, samp)
                rel = np.sqrt(np.mean((a - ref)[m] ** 2)) / np.mean(ref[m])
                print(f"{name:36s} {samp:12s} {spp:3d} spp  render noise {100 * rel:5.2f} % of the mean  "
                      f"pair render {dt:.2f} s", flush=True)
    p = ss.make_sensor("oak_d_lite").params
    print(f"imager shot noise at the AE set point: {100 / np.sqrt(p.ae_setpoint * p.full_well_e):.2f} % "
          f"(set point {p.ae_setpoint}, full well {p.full_well_e} e-)")


if __name__ == "__main__":
    main(sys.argv[1:])
