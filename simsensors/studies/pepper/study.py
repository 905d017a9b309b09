"""The simulated Pepper study (Z. Bauer et al., "Refining the fusion of Pepper robot and estimated depth maps
method for improved 3D perception", IEEE Access 7, 2019, section V and tables 1-3).

``simsensors study pepper [--quick] --out DIR`` calls :func:`run_pepper_study`, which

1. finds the whiteboard scenes (``pepper_whiteboard_{1.0..3.5}m``, by the scenes' ``meta``: study
   "pepper", experiment "whiteboard", ``distance_m``) and checks that the sensors ``pepper_xtion`` and
   ``monocular`` exist; anything missing stops the run with one message naming it (exit code 2, no
   output written);
2. captures each scene with both sensors (one seed), fuses them with FusionV1 and FusionV2
   (:mod:`simsensors.fusion.fusion`), segments the board (truth instance mask of the monocular/colour
   grid by default; ``segmentation="depth"`` grows a plane region in the FusionV2 map instead) and
   measures, for Pepper, monocular, FusionV1 and FusionV2 on the 640 x 480 colour grid:

   * ``planarity_rmse_mm``: RMSE of the board points to their best plane (60000 random 3-point planes
     scored over all points, refined by least squares: :func:`simsensors.metrology.planarity_rmse`;
     the paper: RANSAC with an infinite threshold, best of 60000 planes),
   * ``distance_rmse_mm``: RMSE to the TRUE board plane (the paper: laser-measured distance),
   * ``density_pct``: valid share of the board's pixels;

3. writes ``results.csv`` (long format: method, distance_m, metric, value, unit, published, role, ...;
   ``role`` is ``fitted`` where a calibration used the published number, else ``predicted``:
   :func:`simsensors.studies.validation.role_of`, docs/validation.md), the
   figures and ``report.html`` with the simulated tables beside the published ones
   (:mod:`simsensors.studies.pepper.report`), and ``study.json`` (parameters, alignments, timings);
4. beyond the paper (skipped with ``quick``): the same fusion with the standalone ``xtion`` and the
   ``d415`` as the depth input (``inputs.csv``), and a one-at-a-time sweep of r, d and Tp showing how
   each moves planarity against distance accuracy (``sweep.csv``).

Quick mode runs three distances (1.0, 2.0, 3.5 m) and only the paper's comparison.
"""
from __future__ import annotations

import csv
import dataclasses
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...fusion import FusionV1Params, FusionV2Params, Source, fusion_v1, fusion_v2
from ...geometry import backproject
from ...metrology import fit_plane_ransac, planarity_rmse, plane_rmse_to_truth
from ...scene import list_scenes, load_scene
from ...sensors import list_sensors, make_sensor
from ..common import study_output, write_csv, write_study_marker
from ..validation import fitted_numbers, role_of
from .report import PUBLISHED, write_report

__all__ = ["PEPPER_DISTANCES_M", "QUICK_DISTANCES_M", "METHODS", "METRICS", "RESULT_COLUMNS", "SWEEP",
           "EXTRA_DEPTH_SENSORS", "PepperConfig", "Provider", "find_pepper_scenes", "missing_requirements",
           "board_target", "segment_board_depth", "measure_methods", "run_sweep", "run_pepper_study",
           "read_csv"]

PEPPER_DISTANCES_M = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5)   # Bauer et al. 2019, tables 1-3
QUICK_DISTANCES_M = (1.0, 2.0, 3.5)
METHODS = ("pepper", "monocular", "fusion_v1", "fusion_v2")
METRICS = {"planarity_rmse_mm": "mm", "distance_rmse_mm": "mm", "density_pct": "%"}
RESULT_COLUMNS = ("method", "distance_m", "metric", "value", "unit", "published", "role", "scene", "depth_sensor",
                  "mono_sensor", "segmentation", "n_points", "seed")
INPUT_COLUMNS = ("depth_sensor", "method", "distance_m", "metric", "value", "unit", "n_points", "seed")
SWEEP_COLUMNS = ("parameter", "parameter_value", "distance_m", "metric", "value", "unit", "seed")
#: Depth sensors fused with the monocular estimate beyond the paper (besides pepper_xtion).
EXTRA_DEPTH_SENSORS = ("xtion", "d415")
#: One-at-a-time sweep around the FusionV2 defaults (metres for r and d, share for Tp).
SWEEP = {"r_m": (0.015, 0.025, 0.05, 0.1, 0.2),
         "d_m": (0.002, 0.005, 0.01, 0.02, 0.05),
         "Tp": (0.5, 0.7, 0.8, 0.9, 0.95, 0.99)}
PLANARITY_TRIALS = 60000  # random planes of the planarity measure (Pepper paper section III-A)


@dataclass(frozen=True)
class PepperConfig:
    """Settings of the Pepper study.

    seed : capture and measurement seed.
    segmentation : "truth" (instance mask of the board on the colour grid) or "depth" (plane region
        around the board centre in the FusionV2 map, see :func:`segment_board_depth`).
    depth_sensor, mono_sensor : sensor names.
    distances_m : distances to run (default: all six, three with ``quick``).
    sweep, extra_inputs : run the parts beyond the paper (off with ``quick``).
    sweep_values : {parameter: values} of the sweep (default :data:`SWEEP`).
    fusion_v2, fusion_v1 : method parameters (defaults documented in :mod:`simsensors.fusion.fusion`).
    planarity_trials : random planes of the planarity RMSE.
    figures : write figures and the HTML report.
    """

    seed: int = 0
    segmentation: str = "truth"
    depth_sensor: str = "pepper_xtion"
    mono_sensor: str = "monocular"
    distances_m: tuple | None = None
    sweep: bool = True
    extra_inputs: bool = True
    sweep_values: dict | None = None
    fusion_v2: FusionV2Params = field(default_factory=FusionV2Params)
    fusion_v1: FusionV1Params = field(default_factory=FusionV1Params)
    planarity_trials: int = PLANARITY_TRIALS
    figures: bool = True

    def __post_init__(self):
        if self.segmentation not in ("truth", "depth"):
            raise ValueError(f"segmentation must be 'truth' or 'depth', got {self.segmentation!r}")
        if self.sweep_values is not None:
            unknown = sorted(set(self.sweep_values) - set(SWEEP))
            if unknown:
                raise ValueError(f"sweep_values: unknown parameter(s) {', '.join(unknown)}; valid: {', '.join(SWEEP)}")

    def to_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v
        return out


class Provider:
    """Where scenes and captures come from (the built-in registry; tests substitute their own)."""

    def scene_names(self) -> list[str]:
        return list_scenes()

    def sensor_names(self) -> list[str]:
        return list_sensors()

    def scene(self, name: str):
        return load_scene(name)

    def capture(self, sensor: str, scene, seed: int):
        return make_sensor(sensor).capture(scene, seed=seed)

    def describe(self, sensor: str) -> dict:
        """JSON-serialisable description of a sensor (name, preset, parameters) for the report."""
        try:
            return make_sensor(sensor).describe()
        except Exception as e:  # noqa: BLE001 - a description is informative only
            return {"name": sensor, "error": str(e)}


# --------------------------------------------------------------------------- discovery


_NAME_RE = re.compile(r"^pepper_whiteboard_(\d+(?:\.\d+)?)m$")


def find_pepper_scenes(names) -> dict:
    """``{distance_m: scene name}`` of the Pepper whiteboard scenes among ``names``."""
    out = {}
    for n in names:
        m = _NAME_RE.match(n)
        if m:
            out[round(float(m.group(1)), 3)] = n
    return dict(sorted(out.items()))


def missing_requirements(config: PepperConfig, provider: Provider, distances) -> list[str]:
    """What the study needs and this installation lacks (empty when it can run)."""
    missing = []
    sensors = set(provider.sensor_names())
    for s in (config.depth_sensor, config.mono_sensor):
        if s not in sensors:
            where = {"pepper_xtion": "simsensors/sensors/structured_light.py",
                     "monocular": "simsensors/sensors/monocular.py"}.get(s, "the sensor registry")
            missing.append(f"sensor {s!r} (from {where}; available: {', '.join(sorted(sensors))})")
    found = find_pepper_scenes(provider.scene_names())
    absent = [d for d in distances if round(float(d), 3) not in found]
    if absent:
        missing.append("scene(s) " + ", ".join(f"pepper_whiteboard_{d:.1f}m" for d in absent)
                       + " (from simsensors/scene/studies.py)")
    return missing


# --------------------------------------------------------------------------- geometry of the target


def board_target(scene) -> tuple[int, np.ndarray, float]:
    """``(instance_id, normal_world (3,), offset_m)`` of the whiteboard (the board object, whiteboard first)."""
    boards = [o for o in scene.objects if o.kind == "board"]
    if not boards:
        raise ValueError(f"scene {scene.name!r} has no board object")
    boards.sort(key=lambda o: 0 if "whiteboard" in str(o.material) else 1)
    b = boards[0]
    plane = b.truth["plane"]
    return int(b.instance_id), np.asarray(plane["normal"], dtype=np.float64), float(plane["offset_m"])


def _plane_in_camera(T_world_cam: np.ndarray, normal_w: np.ndarray, offset_w: float):
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    return R.T @ normal_w, float(offset_w - normal_w @ t)


def _seed_pixel(scene, mono_frame) -> tuple[int, int]:
    """Pixel of the board centre (scene meta ROI) in the monocular image, or the image centre."""
    K = mono_frame.intrinsics
    roi = (scene.meta or {}).get("roi") or {}
    c = roi.get("centre_m")
    if c is not None:
        T = mono_frame.T_world_cam
        p = T[:3, :3].T @ (np.asarray(c, float) - T[:3, 3])
        if p[2] > 0:
            u, v = K.fx * p[0] / p[2] + K.cx, K.fy * p[1] / p[2] + K.cy
            if 0 <= u < K.width and 0 <= v < K.height:
                return int(round(u)), int(round(v))
    return K.width // 2, K.height // 2


def segment_board_depth(depth_m, intrinsics, seed_uv, *, threshold_m: float = 0.012, window_px: int = 40,
                        erode_px: int = 3, rng: np.random.Generator | None = None) -> np.ndarray:
    """Depth-based board segmentation: the plane region connected to a seed pixel.

    A RANSAC plane is fitted to the valid points in a ``window_px`` square around ``seed_uv``; every
    pixel whose point lies within ``max(threshold_m, 3 robust sigmas of the window's residuals)`` of it
    is a candidate; the candidates are joined across the gaps of a sparse map by a 5 x 5 closing, and the
    connected region that contains the seed, eroded by ``erode_px`` (as a manual selection keeps off the
    outline, where a sparse or blurred map mixes board and background), is the board. Use it on a dense, smooth map (the
    study uses the FusionV2 map). A board mounted almost flush with a wall (a step under the threshold) merges with
    the wall, and a strongly rippled map breaks up: the truth mask is the study's default for that reason.

    Parameters
    ----------
    depth_m : (H, W) float, metres, NaN where invalid
    intrinsics : Intrinsics
    seed_uv : (int, int) pixel
    threshold_m : float, metres
    window_px : int
    erode_px : int
    rng : numpy.random.Generator, optional

    Returns
    -------
    (H, W) bool
    """
    import cv2  # deferred: OpenCV is heavy; only the depth segmentation needs it


    rng = np.random.default_rng(0) if rng is None else rng
    d = np.asarray(depth_m, dtype=np.float64)
    H, W = d.shape
    u0, v0 = int(seed_uv[0]), int(seed_uv[1])
    win = np.zeros((H, W), bool)
    h = max(3, int(window_px) // 2)
    win[max(0, v0 - h):v0 + h + 1, max(0, u0 - h):u0 + h + 1] = True
    pts = backproject(d, intrinsics, win)
    if pts.shape[0] < 10:
        raise ValueError("depth segmentation: too few valid points around the seed pixel")
    fit = fit_plane_ransac(pts, threshold_m / 2.0, 500, rng)
    n, off = fit.normal, fit.offset_m
    res = pts @ n - off
    thr = max(float(threshold_m), 3.0 * 1.4826 * float(np.median(np.abs(res - np.median(res)))))
    rays = np.stack(np.meshgrid((np.arange(W) - intrinsics.cx) / intrinsics.fx,
                                (np.arange(H) - intrinsics.cy) / intrinsics.fy), axis=-1)
    P = np.concatenate([rays, np.ones((H, W, 1))], axis=-1) * d[..., None]
    with np.errstate(invalid="ignore"):
        cand = np.abs(P @ n - off) <= thr
    cand = cv2.morphologyEx(cand.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    _, lab = cv2.connectedComponents(cand, connectivity=4)
    seed_label = lab[v0, u0]
    if seed_label == 0:
        near = np.argwhere(lab[max(0, v0 - h):v0 + h + 1, max(0, u0 - h):u0 + h + 1] > 0)
        if near.size == 0:
            raise ValueError("depth segmentation: the seed pixel lies in no plane region")
        vv, uu = near[0] + [max(0, v0 - h), max(0, u0 - h)]
        seed_label = lab[vv, uu]
    region = (lab == seed_label).astype(np.uint8)
    if erode_px > 0:
        k = 2 * int(erode_px) + 1
        region = cv2.erode(region, np.ones((k, k), np.uint8), borderType=cv2.BORDER_REPLICATE)
    return region.astype(bool)


# --------------------------------------------------------------------------- measures


def _metrics(points: np.ndarray, valid_share: float, plane_cam, rng, trials: int) -> dict:
    out = {"density_pct": 100.0 * valid_share, "n_points": int(points.shape[0])}
    if points.shape[0] >= 3:
        out["planarity_rmse_mm"] = 1e3 * planarity_rmse(points, trials, rng)
        out["distance_rmse_mm"] = 1e3 * plane_rmse_to_truth(points, plane_cam[0], plane_cam[1])
    else:
        out["planarity_rmse_mm"] = out["distance_rmse_mm"] = float("nan")
    return out


def measure_methods(scene, depth_frame, mono_frame, config: PepperConfig, *, mask=None, v2=None, v1=None) -> dict:
    """Fuse one capture pair and measure the four methods on the board.

    Returns
    -------
    dict with ``metrics`` ({method: {metric: value, "n_points": n}}), ``mask`` (H, W) bool, ``v1``,
    ``v2`` (FusionResult) and ``info`` (alignment, source shares, timings).
    """

    rng = np.random.default_rng([config.seed, 7])
    v2 = v2 if v2 is not None else fusion_v2(depth_frame, mono_frame, params=config.fusion_v2)
    v1 = v1 if v1 is not None else fusion_v1(depth_frame, mono_frame, params=config.fusion_v1)
    K = v2.intrinsics
    inst, n_w, off_w = board_target(scene)
    if mask is None:
        if config.segmentation == "truth":
            ti = getattr(mono_frame.truth, "instance_id", None)
            if ti is None or ti.shape != K.shape:
                ti = depth_frame.images.get("colour_instance_id") if hasattr(depth_frame, "images") else None
            if ti is None or ti.shape != K.shape:
                raise ValueError("truth segmentation needs the instance ids on the monocular grid")
            mask = np.asarray(ti) == inst
        else:
            mask = segment_board_depth(v2.depth_m, K, _seed_pixel(scene, mono_frame),
                                       rng=np.random.default_rng([config.seed, 11]))
    if not mask.any():
        raise ValueError(f"scene {scene.name!r}: the board covers no pixel of the monocular grid")
    plane = _plane_in_camera(mono_frame.T_world_cam, n_w, off_w)
    reg = v2.registered_depth_m
    mono = np.asarray(mono_frame.depth_m, dtype=np.float64)
    n_mask = float(mask.sum())
    metrics = {
        "pepper": _metrics(backproject(reg, K, mask), np.isfinite(reg[mask]).sum() / n_mask, plane, rng,
                           config.planarity_trials),
        "monocular": _metrics(backproject(mono, K, mask), (np.isfinite(mono[mask]) & (mono[mask] > 0)).sum() / n_mask,
                              plane, rng, config.planarity_trials),
        "fusion_v1": _metrics(v1.points_m(mask), v1.density(mask), plane, rng, config.planarity_trials),
        "fusion_v2": _metrics(v2.points_m(mask), v2.density(mask), plane, rng, config.planarity_trials),
    }
    info = {"alignment": v2.alignment.as_dict(), "timings_s": v2.timings_s,
            "board_pixels": int(n_mask),
            "v2_source_share_board": {s.name.lower(): v2.share(s, mask) for s in Source},
            "v1_median_ratio": v1.params.get("median_ratio")}
    return {"metrics": metrics, "mask": mask, "v1": v1, "v2": v2, "info": info, "plane": plane}


def run_sweep(pairs: dict, config: PepperConfig, sweep: dict = SWEEP, progress=None) -> list[dict]:
    """One-at-a-time sweep of FusionV2's r, d and Tp on captured pairs.

    ``pairs`` maps distance -> dict(scene, depth_frame, mono_frame, v2 (the default fusion), mask, plane).
    The alignment does not depend on r, d, Tp and is reused; Tp variations also reuse the planarity map.
    Returns sweep.csv rows (FusionV2 planarity, distance RMSE, density and monocular share on the board).
    """
    rows = []
    base = config.fusion_v2
    for d_m, pr in pairs.items():
        v2 = pr["v2"]
        for name, values in sweep.items():
            for val in values:
                if name == "Tp":
                    res = fusion_v2(pr["depth_frame"], pr["mono_frame"], params=base, alignment=v2.alignment,
                                    planarity_map=v2.planarity, Tp=float(val))
                else:
                    res = fusion_v2(pr["depth_frame"], pr["mono_frame"], params=base, alignment=v2.alignment,
                                    **{name: float(val)})
                m = _metrics(res.points_m(pr["mask"]), res.density(pr["mask"]), pr["plane"],
                             np.random.default_rng([config.seed, 7]), config.planarity_trials)
                for metric, unit in (("planarity_rmse_mm", "mm"), ("distance_rmse_mm", "mm"),
                                     ("density_pct", "%")):
                    rows.append({"parameter": name, "parameter_value": float(val), "distance_m": d_m,
                                 "metric": metric, "value": m[metric], "unit": unit, "seed": config.seed})
                rows.append({"parameter": name, "parameter_value": float(val), "distance_m": d_m,
                             "metric": "mono_share_pct", "value": 100.0 * res.share(Source.MONOCULAR, pr["mask"]),
                             "unit": "%", "seed": config.seed})
        if progress:
            progress(f"sweep at {d_m:.1f} m done")
    return rows


# --------------------------------------------------------------------------- files


def read_csv(path) -> list[dict]:
    """Rows of a study CSV with ``value``, ``distance_m``, ``published`` and ``parameter_value`` as floats."""
    out = []
    with open(path, newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            for k in ("value", "distance_m", "published", "parameter_value"):
                if k in r:
                    r[k] = float(r[k]) if r[k] not in ("", None) else None
            out.append(r)
    return out


# --------------------------------------------------------------------------- entry point


def run_pepper_study(out, quick: bool = False, *, config: PepperConfig | None = None,
                     provider: Provider | None = None, progress: bool = True) -> int:
    """Run the simulated Pepper study; write ``results.csv``, figures and ``report.html`` to ``out``.

    Parameters
    ----------
    out : path
        Output directory: new, empty or a Pepper study written by this simsensors (its ``study.json`` carries
        ``"format": "simsensors-study/pepper/1"``), whose files are rewritten; anything else raises
        :class:`~simsensors._files.OutputError` (a ValueError) with nothing written, and so does a folder
        another run is writing (its lock). ``study.json`` with the marker is written first, completed at the
        end.
    quick : bool
        Three distances, no sweep and no extra depth sensors.
    config : PepperConfig, optional
    provider : Provider, optional
        Scenes and captures (default: the built-in scenes and sensors).
    progress : bool
        Print progress lines to stderr.

    Returns
    -------
    int
        0 on success; 2 when a required sensor or scene is missing (nothing is written).
    """

    t_start = time.perf_counter()
    config = config or PepperConfig()
    if quick:
        config = dataclasses.replace(config, sweep=False, extra_inputs=False,
                                     distances_m=config.distances_m or QUICK_DISTANCES_M)
    provider = provider or Provider()
    distances = tuple(float(d) for d in (config.distances_m or PEPPER_DISTANCES_M))
    missing = missing_requirements(config, provider, distances)
    if missing:
        print("simsensors: error: the Pepper study cannot run, missing " + "; ".join(missing), file=sys.stderr)
        return 2

    def say(msg):
        if progress:
            print(f"pepper study: {msg}", file=sys.stderr, flush=True)

    out = Path(out)
    with study_output(out, "pepper"):
        return _run_pepper_study(out, quick, config, provider, distances, say, t_start)


def _run_pepper_study(out: Path, quick: bool, config: PepperConfig, provider: Provider, distances: tuple, say,
                      t_start: float) -> int:
    """:func:`run_pepper_study` in its locked output folder."""
    names = find_pepper_scenes(provider.scene_names())
    rows, per_distance, pairs = [], {}, {}
    # which published numbers the calibrations used (read once: the cover's provenance, monocular.CALIBRATION).
    # Keyed on the method, not the sensor: a study run with other sensors keeps the labels (conservative).
    fitted = fitted_numbers("pepper")
    for d in distances:
        name = names[round(d, 3)]
        scene = provider.scene(name)
        t0 = time.perf_counter()
        dframe = provider.capture(config.depth_sensor, scene, config.seed)
        mframe = provider.capture(config.mono_sensor, scene, config.seed)
        t1 = time.perf_counter()
        res = measure_methods(scene, dframe, mframe, config)
        t2 = time.perf_counter()
        for method in METHODS:
            m = res["metrics"][method]
            for metric, unit in METRICS.items():
                rows.append({"method": method, "distance_m": d, "metric": metric, "value": m[metric], "unit": unit,
                             "published": PUBLISHED[metric][method].get(d),
                             "role": role_of("pepper", method, metric, d, fitted=fitted), "scene": name,
                             "depth_sensor": config.depth_sensor, "mono_sensor": config.mono_sensor,
                             "segmentation": config.segmentation, "n_points": m["n_points"], "seed": config.seed})
        per_distance[d] = {**res["info"], "scene": name, "capture_s": t1 - t0, "fusion_and_measures_s": t2 - t1}
        pairs[d] = {"scene": scene, "depth_frame": dframe, "mono_frame": mframe, "v1": res["v1"], "v2": res["v2"],
                    "mask": res["mask"], "plane": res["plane"]}
        m2 = res["metrics"]["fusion_v2"]
        say(f"{d:.1f} m: captured in {t1 - t0:.1f} s, fused and measured in {t2 - t1:.1f} s; FusionV2 "
            f"planarity {m2['planarity_rmse_mm']:.1f} mm, distance {m2['distance_rmse_mm']:.1f} mm, "
            f"density {m2['density_pct']:.1f} %")
    write_csv(out / "results.csv", rows, RESULT_COLUMNS)

    input_rows = []
    if config.extra_inputs:
        available = set(provider.sensor_names())
        for sensor in (config.depth_sensor,) + tuple(s for s in EXTRA_DEPTH_SENSORS if s != config.depth_sensor):
            if sensor not in available:
                say(f"depth sensor {sensor!r} not available: skipped in inputs.csv")
                continue
            for d, pr in pairs.items():
                if sensor == config.depth_sensor:
                    res = measure_methods(pr["scene"], pr["depth_frame"], pr["mono_frame"], config, mask=pr["mask"],
                                          v2=pr["v2"], v1=pr["v1"])
                else:
                    f = provider.capture(sensor, pr["scene"], config.seed)
                    res = measure_methods(pr["scene"], f, pr["mono_frame"], config, mask=pr["mask"])
                for method in METHODS:
                    m = res["metrics"][method]
                    for metric, unit in METRICS.items():
                        input_rows.append({"depth_sensor": sensor, "method": "depth" if method == "pepper" else method,
                                           "distance_m": d, "metric": metric, "value": m[metric], "unit": unit,
                                           "n_points": m["n_points"], "seed": config.seed})
            say(f"fused {sensor} with the monocular estimate at {len(pairs)} distances")
        write_csv(out / "inputs.csv", input_rows, INPUT_COLUMNS)

    sweep_rows = []
    if config.sweep:
        sweep_rows = run_sweep(pairs, config, config.sweep_values or SWEEP, progress=say)
        write_csv(out / "sweep.csv", sweep_rows, SWEEP_COLUMNS)

    run_info = {"config": config.to_dict(), "quick": bool(quick), "distances_m": list(distances),
                "sensors": {s: provider.describe(s) for s in dict.fromkeys(
                    [config.depth_sensor, config.mono_sensor] + [r["depth_sensor"] for r in input_rows])},
                "per_distance": {f"{d:.1f}": v for d, v in per_distance.items()},
                "elapsed_s": time.perf_counter() - t_start, "finished": time.strftime("%Y-%m-%d %H:%M:%S")}
    if config.figures:
        write_report(out, rows=rows, input_rows=input_rows, sweep_rows=sweep_rows, pairs=pairs, run_info=run_info)
    run_info["elapsed_s"] = time.perf_counter() - t_start
    write_study_marker(out, "pepper", {"status": "finished", **run_info})
    say(f"{len(rows)} result rows in {run_info['elapsed_s']:.0f} s; wrote {out / 'results.csv'}"
        + (f" and {out / 'report.html'}" if config.figures else ""))
    return 0
