#!/usr/bin/env python
"""OAK-D-Lite render noise per Mitsuba sampler and sample count, against a converged render.

What it measures
----------------
For each scene the tool renders the OAK-D-Lite's left image as the sensor plans it (denoised direct light,
:meth:`simsensors.sensors.base.Sensor.plan` and :func:`simsensors.render.render`) with each sampler at each
spp, and a converged reference (multi-jittered, ``--ref-spp`` 128, another seed); it prints the relative RMS
difference to the reference over the central half of the artefact (truth instance 1) and the render time of
the pair (after a warm-up render that compiles the kernels). Last it prints the imager's own shot noise at
the auto-exposure set point, ``1 / sqrt(set point * full well)``: render noise is not device noise, so it
should stay below it.

What it backs
-------------
``OakDLiteParams.sampler = "multijitter"`` and ``spp = 4`` in ``simsensors/sensors/oak.py`` (field comment
and the table of the module docstring, "Render noise": 1.36 / 3.75 / 2.07 % at 4 spp multi-jittered against
2.03 / 5.95 / 3.83 % at 8 spp independent on the board at 1 / 3 m and the wall at 1 m, in about half the
render time), and the README sentence "a multi-jittered sampler at 4 spp ... less noise than the independent
sampler at 8 spp in about half the time".

Run
---
::

    .venv/bin/python tools/oak_sampler_noise.py --out DIR [--samplers independent,multijitter] [--spp 4,8]
        [--scenes thesis_board_wood_1000mm_0deg,...] [--ref-spp 128]
    .venv/bin/python tools/oak_sampler_noise.py --out DIR --quick     # smoke run

Writes ``DIR/oak_sampler_noise.csv`` (scene, sampler, spp, noise, time) and ``DIR/oak_sampler_noise.json``.
The default run (three scenes at 640 x 480, a 128-spp reference and 2 x 2 combinations each) takes a few
minutes on two cores; ``--quick`` renders the 1 m board at 160 x 120 with a 36-spp reference and 4 spp (about
10 s). Times depend on the machine: compare them only within one run.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _toolkit import OutDir, add_common, set_threads  # noqa: E402

TOOL = "oak_sampler_noise"
SCENES = ("thesis_board_wood_1000mm_0deg", "thesis_board_wood_3000mm_0deg", "thesis_wall_concrete_1000mm_0deg")
QUICK = dict(width=160, height=120)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_common(ap)
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: the 1 m board at 160 x 120, 4 spp, 36-spp reference")
    ap.add_argument("--samplers", default="independent,multijitter")
    ap.add_argument("--spp", default=None, help="comma separated (4,8; quick 4)")
    ap.add_argument("--scenes", default=None, help=f"comma separated (default {','.join(SCENES)})")
    ap.add_argument("--ref-spp", type=int, default=None, help="reference samples per pixel (128; quick 36)")
    a = ap.parse_args(argv)
    samplers = [x for x in a.samplers.split(",") if x]
    spps = [int(x) for x in (a.spp or ("4" if a.quick else "4,8")).split(",") if x]
    scenes = [x for x in a.scenes.split(",") if x] if a.scenes else list(SCENES[:1] if a.quick else SCENES)
    ref_spp = a.ref_spp or (36 if a.quick else 128)
    size = QUICK if a.quick else {}
    out = OutDir(a.out, TOOL)
    out.check(f"{TOOL}.csv", f"{TOOL}.json")
    set_threads(a.threads)

    import simsensors as ss
    from simsensors.render import render
    t0 = time.time()
    rows = []
    for name in scenes:
        sc = ss.load_scene(name)

        def left(spp, seed, sampler):
            s = ss.make_sensor("oak_d_lite", spp=spp, sampler=sampler, **size)
            req = s.plan(sc, sc.T_world_cam, seed)
            t = time.perf_counter()
            v = render(req)["left"]
            dt = time.perf_counter() - t
            r = np.asarray(v.radiance, np.float64)
            return (r.mean(-1) if r.ndim == 3 else r), v, dt

        ref, v, _ = left(ref_spp, 7, "multijitter")
        m = np.asarray(v.instance_id) == 1
        H, W = m.shape
        c = np.zeros_like(m)
        c[H // 4:3 * H // 4, W // 4:3 * W // 4] = True
        m &= c
        for samp in samplers:
            for spp in spps:
                left(spp, 1, samp)                      # warm-up (kernel compile)
                img, _, dt = left(spp, 0, samp)
                rel = float(np.sqrt(np.mean((img - ref)[m] ** 2)) / np.mean(ref[m]))
                rows.append({"scene": name, "sampler": samp, "spp": spp, "render_noise_pct": round(100 * rel, 3),
                             "pair_render_s": round(dt, 3), "pixels": int(m.sum())})
                print(f"{name:36s} {samp:12s} {spp:3d} spp  render noise {100 * rel:5.2f} % of the mean  "
                      f"pair render {dt:.2f} s", flush=True)
    p = ss.make_sensor("oak_d_lite").params
    shot = 100 / np.sqrt(p.ae_setpoint * p.full_well_e)
    print(f"imager shot noise at the AE set point: {shot:.2f} % "
          f"(set point {p.ae_setpoint}, full well {p.full_well_e} e-)")
    print(f"the sensor's default: sampler {p.sampler}, {p.spp} spp")
    out.write_csv(f"{TOOL}.csv", rows)
    path = out.write_json(f"{TOOL}.json", {
        "scenes": scenes, "samplers": samplers, "spp": spps, "ref_spp": ref_spp, "quick": a.quick,
        "size": size or {"width": p.width, "height": p.height}, "rows": rows, "imager_shot_noise_pct": float(shot),
        "sensor_sampler": p.sampler, "sensor_spp": p.spp, "elapsed_s": round(time.time() - t0, 1)})
    print("wrote", path.parent)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
