"""Benchmark: one D415 frame (1280 x 720) and one OAK-D-Lite frame (640 x 480), warm, with a breakdown.

Usage::

    python benchmarks/bench_stereo.py [--repeat 3] [--threads 2] [--scene NAME] [--sensors d415,oak_d_lite]
        [--subsurface] [--filters] [--projector] [--denoise] [--align]

Targets (issue 6): D415 <= 2 s warm, OAK-D-Lite <= 1 s warm, on 2 cores. The breakdown is taken from the
renderer's per-imager timings and the sensor's processing timings: render left (truth + image), render
right, match (cost/aggregation, checks, sub-pixel refinement), filters (matcher speckle/median +
post-processing), other (exposure/noise, flags, scene conversion). Median over the repeats after one warm-up
capture. Also reports the process CPU time (``cpu_s``, all threads) and the host load average, since wall
times on a shared host grow with other processes' load. The baselines of ``--denoise`` and ``--filters`` are
the numpy oracles of ``tests/oracles`` (this script puts ``tests/`` on ``sys.path``).
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))   # the numpy oracles: tests/oracles


def _scene(name):
    import simsensors as ss
    if name:
        return ss.load_scene(name)
    return ss.load_scene("board_demo")


def bench(sensor_name, scene, repeat, **params):
    import simsensors as ss
    s = ss.make_sensor(sensor_name, **params)
    s.capture(scene, seed=0)                                     # warm-up (JIT kernels, caches)
    rows = []
    for k in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        f = s.capture(scene, seed=k + 1)
        total = time.perf_counter() - t0
        cpu = time.process_time() - c0
        t = f.meta["timings_s"]
        row = {"total": total,
               "render_left": t.get("render_left_truth", 0.0) + t.get("render_left_images", 0.0),
               "render_right": t.get("render_right_images", 0.0),
               "match": t["process_match"] - sum(v for k2, v in f.meta["match_timings_s"].items()
                                                 if k2 == "filters"),
               "filters": t["process_filters"] + f.meta["match_timings_s"].get("filters", 0.0),
               "expose_noise": t["process_expose"]}
        row["other"] = total - sum(row[k2] for k2 in ("render_left", "render_right", "match", "filters",
                                                       "expose_noise"))
        row["cpu_s"] = cpu          # process CPU time (all threads): robust to other load on the host
        rows.append(row)
    med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
    return {"sensor": sensor_name, "size": [s.intrinsics.width, s.intrinsics.height], "repeat": repeat,
            "median_s": {k: round(v, 3) for k, v in med.items()}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2, help="Dr.Jit and OpenCV thread count")
    ap.add_argument("--scene", default="", help="built-in scene name (default board_demo)")
    ap.add_argument("--sensors", default="d415,oak_d_lite", help="comma-separated sensors to time")
    ap.add_argument("--subsurface", action="store_true",
                    help="also time the D415 on the study's wooden board at 1 m with subsurface transport on "
                         "against off (baseline: the same capture with the wood's coefficients ignored)")
    ap.add_argument("--filters", action="store_true",
                    help="also time the D415's spatial filter on one frame's disparity (1/32 px): the compiled "
                         "recursive passes against the numpy recursion they replaced (the oracle), in this run")
    ap.add_argument("--projector", action="store_true",
                    help="also time the D415 frame with an RGB projector texture built on every capture (the "
                         "baseline) against the current one (one channel, built once per pattern), in this run")
    ap.add_argument("--denoise", action="store_true",
                    help="also time the OAK-D-Lite frame with the denoiser's numpy input preparation and "
                         "remodulation (the oracle: the baseline) against the compiled ones, in this run")
    ap.add_argument("--align", action="store_true",
                    help="also time both sensors on the study's wooden board at 1 m with align_to_rgb=True (the "
                         "thesis' capture mode under --roi segment: colour render + depth registration) against "
                         "the plain frame (baseline), in this run")
    a = ap.parse_args()
    import cv2
    cv2.setNumThreads(a.threads)
    from simsensors.render import variant
    variant.activate()
    import drjit as dr
    dr.set_thread_count(a.threads)
    scene = _scene(a.scene)
    import os
    load0 = os.getloadavg()[0]
    out = [bench(name, scene, a.repeat) for name in a.sensors.split(",") if name]
    targets = {"d415": 2.0, "oak_d_lite": 1.0}
    for r in out:
        r["target_s"] = targets[r["sensor"]]
        r["meets_target"] = r["median_s"]["total"] <= r["target_s"]
    extra = {}
    if a.subsurface:
        extra["subsurface"] = bench_subsurface(a.repeat)
    if a.projector:
        extra["d415_projector_texture"] = bench_projector_texture(scene, a.repeat)
    if a.denoise:
        extra["oak_denoise"] = bench_oak_denoise(scene, a.repeat)
    if a.filters:
        extra["d415_spatial_filter"] = bench_spatial_filter(scene, a.repeat)
    if a.align:
        extra["align_to_rgb"] = bench_align(a.repeat)
    print(json.dumps({"host_load_1min": [round(load0, 2), round(os.getloadavg()[0], 2)],
                      "cpu_count": os.cpu_count(), "results": out, **extra}, indent=1))


def bench_align(repeat):
    """Each stereo camera on the wooden board at 1 m: the frame with depth registered to its colour camera
    (``align_to_rgb=True``: the colour image rendered and denoised, the footprint registration) against the
    plain frame, alternating in one run; with the colour render's own time from the renderer's timings."""
    import simsensors as ss
    scene = ss.load_scene("thesis_board_wood_1000mm_0deg")
    out = {}
    for name in ("d415", "oak_d_lite"):
        res = {}
        for label, al in (("plain", False), ("aligned", True), ("plain_again", False)):
            res[label] = bench(name, scene, repeat, align_to_rgb=al)["median_s"]["total"]
        s = ss.make_sensor(name, align_to_rgb=True)
        s.capture(scene, seed=0)
        t = s.capture(scene, seed=1).meta["timings_s"]
        base = (res["plain"] + res["plain_again"]) / 2
        out[name] = {"plain_s": round(base, 3), "aligned_s": res["aligned"],
                     "ratio_aligned_plain": round(res["aligned"] / base, 3),
                     "rgb_render_s": round(t.get("render_rgb_truth", 0.0) + t.get("render_rgb_images", 0.0), 3)}
    return {"scene": "thesis_board_wood_1000mm_0deg", **out}


def bench_subsurface(repeat):
    """D415 on the wooden board at 1 m: subsurface transport on, against the same capture with it off."""
    import simsensors as ss
    import simsensors.render.mitsuba_backend as mb
    scene = ss.load_scene("thesis_board_wood_1000mm_0deg")
    orig = mb._subsurface_coeffs
    res = {}
    try:
        for label, fn in (("off", lambda scene, band: {}), ("on", orig)):
            mb._subsurface_coeffs = fn
            res[label] = bench("d415", scene, repeat)["median_s"]["total"]
    finally:
        mb._subsurface_coeffs = orig
    return {"scene": "thesis_board_wood_1000mm_0deg", "off_s": res["off"], "on_s": res["on"],
            "ratio_on_off": round(res["on"] / res["off"], 3)}


def _baseline_vs_current(sensor_name, scene, repeat, module, attr, baseline_fn):
    """``sensor_name``'s frame with ``module.attr`` replaced by ``baseline_fn`` (baseline, timed before and after)
    against the current ``module.attr``, alternating in one run; the depth of one capture of each is
    compared. Returns the ratio of the current total to the faster baseline run, with every breakdown."""
    import numpy as np
    import simsensors as ss
    orig = getattr(module, attr)
    res, depth = {}, {}
    try:
        for label, fn in (("baseline", baseline_fn), ("current", orig), ("baseline_again", baseline_fn)):
            setattr(module, attr, fn)
            res[label] = bench(sensor_name, scene, repeat)["median_s"]
            depth[label] = ss.make_sensor(sensor_name).capture(scene, seed=repeat).depth_m
    finally:
        setattr(module, attr, orig)
    base = min(res["baseline"]["total"], res["baseline_again"]["total"])
    return {"baseline_s": base, "current_s": res["current"]["total"],
            "ratio_current_baseline": round(res["current"]["total"] / base, 3),
            "depth_equal": bool(np.array_equal(depth["baseline"], depth["current"], equal_nan=True)),
            "breakdowns": res}


def bench_projector_texture(scene, repeat):
    """D415 frame with the projector's texture as an RGB bitmap of the 2680 x 1560 pattern, built on every
    capture (the baseline), against the cached one-channel texture, alternating in one run;
    the depth of one capture of each is compared (the textures evaluate to the same values)."""
    import numpy as np
    import simsensors.render.mitsuba_backend as mb

    def rgb_per_capture(mi, pattern):
        pat = np.asarray(pattern, dtype=np.float32)
        return mi.load_dict({"type": "bitmap", "bitmap": mi.Bitmap(np.repeat(pat[..., None], 3, axis=2)),
                             "raw": True, "filter_type": "nearest"})
    return _baseline_vs_current("d415", scene, repeat, mb, "_projector_texture", rgb_per_capture)


def bench_oak_denoise(scene, repeat):
    """OAK-D-Lite frame with the renderer's denoiser glue in numpy (the oracle
    ``tests/oracles/denoise_numpy.denoise_aov_image``: the baseline) against the compiled preparation and
    remodulation (``denoise.denoise_aov_image``), alternating in one run; the depth of one capture of each is
    compared."""
    from oracles import denoise_numpy

    import simsensors.render.denoise as dn
    return _baseline_vs_current("oak_d_lite", scene, repeat, dn, "denoise_aov_image", denoise_numpy.denoise_aov_image)


def bench_spatial_filter(scene, repeat):
    """The D415's default spatial filter (2 iterations, 4 directional passes each) on the disparity of one
    1280 x 720 frame: compiled passes (``postprocess._recursive_pass``) against the numpy recursion they
    replaced (the oracle ``tests/oracles/postprocess_numpy.recursive_pass``), same input, outputs compared."""
    import numpy as np
    from oracles import postprocess_numpy

    import simsensors as ss
    from simsensors.sensors import postprocess as pp
    s = ss.make_sensor("d415")
    f = s.capture(scene, seed=0)
    img0 = (np.asarray(f.images["disparity_px"], np.float32) * s.params.disparity_units_per_px).astype(np.float32)
    p = s.params

    def run(pass_fn):
        return pp._spatial_recursive(img0.copy(), p.spatial_alpha, p.spatial_delta, p.spatial_iterations, 0, pass_fn)

    out = {}
    for name, fn in (("numpy", postprocess_numpy.recursive_pass), ("compiled", pp._recursive_pass)):
        run(fn)                                                   # warm-up (JIT cache load)
        ts = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            res = run(fn)
            ts.append(time.perf_counter() - t0)
        out[name] = (statistics.median(ts), res)
    same = bool(np.array_equal(out["numpy"][1], out["compiled"][1], equal_nan=True))
    return {"size": list(img0.shape[::-1]), "numpy_s": round(out["numpy"][0], 4),
            "compiled_s": round(out["compiled"][0], 4),
            "ratio_compiled_numpy": round(out["compiled"][0] / out["numpy"][0], 3), "outputs_equal": same}


if __name__ == "__main__":
    main()
