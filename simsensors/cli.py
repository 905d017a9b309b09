"""The ``simsensors`` command.

Exit codes: 0 success, 2 bad input (scene file, sensor name, preset, parameter, output directory, an output
directory another run is writing), 1 an unexpected failure, 128 + the signal's number when SIGINT, SIGTERM or
SIGHUP stopped it (130, 143, 129; the clean-up ran, as for Ctrl-C). Errors print one line, without a traceback
(``--debug`` shows it).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ._files import (OutputError, atomic_write_text, create_and_lock, interrupts_deferred, missing_dirs,
                     read_json_object, remove_empty_dirs, restore_signals, signals_as_interrupt, visible_entries)
from .calibration import CalibrationError, fit_sensor, read_captures, write_result
from .dataset import DatasetError, trajectory_indices, write_dataset
from .dataset.io import DEPTH_SCALE_M, _imwrite16, depth_to_png16
from .dataset.cache import MARKER as CACHE_MARKER, FrameCache, default_cache_dir, env_cache_setting, is_cache_dir
from .export import DEPTH_ENCODINGS, FORMATS as EXPORT_FORMATS, ExportError, export_dataset
from .generate import EXECUTORS, ExecutorError, GenerateError, JobError, generate as run_generate_job
from .metrology.fits import fit_plane_lsq, fit_sphere_lsq
from .provenance import code_fingerprint, package_version
from .scene import SceneError, list_scenes, load_scene
from .sensors import list_sensors, make_sensor, sensor_class, sensor_status
from .sensors.base import param_listing
from .studies.common import check_study_out
from .viewer import MAX_POINTS, ViewError, ViewExtraMissing, view_dataset

__all__ = ["main"]


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


def _parse_params(items: list[str]) -> dict:
    out = {}
    for it in items or []:
        if "=" not in it:
            raise UsageError(f"--param expects KEY=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        if not k.strip():
            raise UsageError(f"--param expects KEY=VALUE with a parameter name before '=', got {it!r}")
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def _study_params(items: list[str]) -> dict:
    """``SENSOR.KEY=VALUE`` items -> {sensor: {key: value}}, each sensor's overrides checked by building it."""
    out: dict = {}
    for it in items or []:
        key, sep, value = it.partition("=")
        sensor, dot, name = key.partition(".")
        if not sep or not dot or not sensor or not name:
            raise UsageError(f"--param expects SENSOR.KEY=VALUE (e.g. d415.dot_pitch_deg=0.4), got {it!r}")
        if sensor not in list_sensors():
            raise UsageError(f"--param {it!r}: unknown sensor {sensor!r} (sensors: {', '.join(list_sensors())})")
        out.setdefault(sensor, {}).update(_parse_params([f"{name}={value}"]))
    for sensor, params in out.items():
        # every preset the study runs: an override may clash with what one preset sets
        for preset in [None, *sorted(make_sensor(sensor).presets)]:
            _make_sensor(sensor, preset, params)
    return out


def _make_sensor(name, preset, params):
    try:
        return make_sensor(name, preset=preset, **params)
    except (ValueError, TypeError) as e:
        raise UsageError(str(e)) from None


def _load_scene(name):
    try:
        return load_scene(name)
    except SceneError as e:
        raise UsageError(str(e)) from None


def _duration(seconds: float) -> str:
    """``6.1 s``, ``2 min 05 s``, ``1 h 02 min``: for progress lines."""
    s = max(0.0, float(seconds))
    if s < 60:
        return f"{s:.1f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"


def _no_trajectory(scene, a):
    """None (every frame from the scene's camera); a stride or spread asked of a scene without a trajectory is
    an error."""
    if a.stride is not None or a.spread:
        raise UsageError(f"scene {scene.name!r} has no trajectory: --stride and --spread choose trajectory poses")
    return None


def cmd_render(a) -> int:
    scene = _load_scene(a.scene)
    sensor = _make_sensor(a.sensor, a.preset, _parse_params(a.param))
    try:   # image sizes, samples and the memory the capture needs, before anything is written
        sensor.check_capture(scene, seed=a.seed, pose=scene.trajectory[0] if scene.trajectory else None)
    except ValueError as e:
        raise UsageError(str(e)) from None
    t0 = time.perf_counter()
    # the ETA goes by the frames captured since the last skipped one, after the first of them where there are
    # more (the first also pays for loading the renderer and compiling its kernels)
    pace = {"since": t0, "captured": 0, "first": None}

    def progress(i, n, info):
        now = time.perf_counter()
        if info == "skipped":
            pace.update(since=now, captured=0, first=None)
        else:
            pace["captured"] += 1
            if pace["first"] is None:
                pace["first"] = now
        if not a.quiet:
            msg = "skipped (already complete)" if info == "skipped" else (
                f"valid {info['valid_pct']:.1f} %"
                + (f", rmse {info['rmse_mm']:.2f} mm" if info.get("rmse_mm") is not None else "")
                + (f" (captured again: the damaged frame is kept as {info['replaced']})" if info.get("replaced")
                   else ""))
            eta = ""
            if i + 1 < n and pace["captured"]:
                per_frame = ((now - pace["first"]) / (pace["captured"] - 1) if pace["captured"] > 1
                             else now - pace["since"])
                eta = f", ETA {_duration(per_frame * (n - i - 1))}"
            print(f"frame {i + 1}/{n}: {msg}; elapsed {_duration(now - t0)}{eta}", flush=True)
    try:
        poses = (trajectory_indices(len(scene.trajectory), a.frames, a.stride, a.spread) if scene.trajectory
                 else _no_trajectory(scene, a))
        res = write_dataset(scene, sensor, a.out, frames=a.frames, seed=a.seed, progress=progress, stream=a.stream,
                            poses=poses)
    except DatasetError as e:
        raise UsageError(str(e)) from None
    if not a.quiet:
        print(f"wrote {res['written']} frame(s), skipped {res['skipped']}, to {res['out']} "
              f"in {time.perf_counter() - t0:.1f} s")
    return 0


def _param_text(v) -> str:
    """A parameter value as ``--param`` takes it (JSON; a string bare, a settings block as a table)."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        v = dataclasses.asdict(v)
    if isinstance(v, str):
        return v
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return json.dumps(v, default=lambda x: x.tolist() if hasattr(x, "tolist") else str(x))


def _sensor_sentence(n: str) -> str:
    """The first sentence of sensor ``n``'s module docstring, or of its class's where the module holds several
    sensors (xtion, pepper_xtion)."""
    cls = sensor_class(n)
    mod = (cls.__module__ and sys.modules[cls.__module__].__doc__ or "").strip()
    shared = sum(sensor_class(m).__module__ == cls.__module__ for m in list_sensors()) > 1
    text = (cls.__doc__ or "").strip() if shared and cls.__doc__ else mod
    first = " ".join(text.split("\n\n")[0].split())
    return re.split(r"[.]\s+(?=[A-Z])", first)[0].rstrip(".")


def _print_sensor_params(name: str) -> None:
    """One sensor's parameters (value without --param and --preset, unit, rule, the field's comment in the
    source) and what each preset sets."""
    try:
        sensor = make_sensor(name)
    except (ValueError, ImportError) as e:     # unknown (with a suggestion) or unavailable (with the import error)
        raise UsageError(str(e)) from None
    values = {f.name: getattr(sensor.params, f.name) for f in dataclasses.fields(sensor.params)}
    rows = param_listing(type(sensor.params), values)
    print(f"{name}: {_sensor_sentence(name)}")
    print(f"  {len(rows)} parameters, set with --param NAME=VALUE (VALUE as JSON); value: the one used without "
          f"--param" + (f" (and without --preset: the {sensor.preset!r} preset)" if sensor.preset else ""))
    short = [t if len(t) <= 40 else t[:37] + "..." for t in (_param_text(r["value"]) for r in rows)]
    cells = [(r["name"], v, r["unit"] or "-", r["rule"] or "-", r["description"]) for r, v in zip(rows, short)]
    head = ("name", "value", "unit", "rule", "description")
    widths = [min(max(len(c[k]) for c in [head, *cells]), cap) for k, cap in enumerate((40, 24, 8, 48))]
    for c in [head, *cells]:
        print(("  " + "  ".join(f"{c[k]:{widths[k]}s}" for k in range(4)) + "  " + c[4]).rstrip())
    for p in sorted(sensor.presets):
        sets = ", ".join(f"{k}={_param_text(v)}" for k, v in sensor.presets[p].items()) or "(nothing)"
        print(f"  preset {p}{' (used without --preset)' if p == sensor.preset else ''}: {sets}")


def cmd_sensors(a) -> int:
    if a.name is not None or a.params:
        names = [a.name] if a.name is not None else list_sensors()
        for k, n in enumerate(names):
            if k:
                print()
            _print_sensor_params(n)
        return 0
    for n in list_sensors():
        presets = ", ".join(sorted(sensor_class(n).presets)) or "-"
        print(f"{n:14s} presets: {presets:40s} {_sensor_sentence(n)}")
    for n, why in sensor_status().items():    # registered but not loadable: say so, with the import error
        if why is not None:
            print(f"{n:14s} unavailable: {why}")
    return 0


def cmd_scenes(a) -> int:
    names = [n for n in list_scenes() if not a.filter or a.filter in n]
    for n in names:
        print(n)
    if not a.quiet:
        print(f"({len(names)} scenes)", file=sys.stderr)
    return 0


def depth_colormap_png(depth_m, path) -> None:
    """Write a colour-mapped 8-bit PNG of a depth image (invalid pixels black)."""
    import cv2  # deferred: OpenCV is heavy and only the demo's colour map needs it
    d = np.asarray(depth_m, dtype=np.float64)
    ok = np.isfinite(d)
    img = np.zeros(d.shape + (3,), np.uint8)
    if ok.any():
        lo, hi = np.percentile(d[ok], [1, 99])
        norm = np.nan_to_num(np.clip((d - lo) / max(hi - lo, 1e-9), 0, 1))
        img = cv2.applyColorMap((255 * (1 - norm)).astype(np.uint8), cv2.COLORMAP_TURBO)
        img[~ok] = 0
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")


def demo_checks(scene, frame) -> list[str]:
    """One line per sphere / board of the scene: least-squares fits of the frame's points against the truth."""
    lines = []
    inst = frame.truth.instance_id
    for o in scene.objects:
        m = inst == o.instance_id
        if m.sum() < 10:
            continue
        p = frame.points_m("world", mask=m)
        if len(p) < 10:
            continue
        if o.kind == "sphere":
            fit = fit_sphere_lsq(p)
            dc = np.linalg.norm(fit.centre_m - np.asarray(o.truth["centre_m"]))
            lines.append(f"sphere #{o.instance_id}: radius {1e3 * fit.radius_m:.4f} mm (true {1e3 * o.radius_m:.4f}), "
                         f"centre off by {1e3 * dc:.4f} mm over {len(p)} points")
        elif o.kind == "board":
            nt = np.asarray(o.truth["plane"]["normal"])
            if frame.truth.normals_cam is not None:  # front face only (the side faces share the id)
                n_cam = frame.T_world_cam[:3, :3].T @ nt
                m = m & (np.nan_to_num(frame.truth.normals_cam) @ n_cam > 0.999)
                p = frame.points_m("world", mask=m)
            fit = fit_plane_lsq(p)
            n, d = fit.normal, fit.offset_m
            ang = np.degrees(np.arccos(min(1.0, abs(n @ nt))))
            doff = abs(d * np.sign(n @ nt) - o.truth["plane"]["offset_m"])
            lines.append(f"board #{o.instance_id}: front-face plane normal off by {ang:.5f} deg, offset by "
                         f"{1e3 * doff:.4f} mm, flatness rms {1e3 * fit.residuals_m.std():.4f} mm over {len(p)} points")
    return lines


#: the demo's files, and its format marker: ``demo.json`` is a JSON object with ``"format": DEMO_FORMAT``
DEMO_FILES = ("depth.png", "depth_vis.png", "points.ply")
DEMO_FORMAT = "simsensors-demo/1"


def _check_demo_out(out: Path) -> None:
    """``--out`` of the demo: new, empty (hidden files aside) or an earlier demo's output (its ``demo.json``
    carries the marker), whose files the demo replaces; anything else is refused untouched."""
    try:
        if not out.is_dir() or not visible_entries(out):
            return
        marker = read_json_object(out / "demo.json")
    except OSError as e:
        raise UsageError(f"--out {out} cannot be read: {e.strerror or e}") from None
    if marker is not None and marker.get("format") == DEMO_FORMAT:
        return
    older = " (a demo written before simsensors 0.3.0 has none)" if all((out / n).is_file() for n in DEMO_FILES) else ""
    raise UsageError(f"--out {out} exists, is not empty and holds no simsensors demo (no demo.json with \"format\": "
                     f"\"{DEMO_FORMAT}\"{older}); nothing was changed; choose a new or empty directory")


def cmd_demo(a) -> int:
    """Render the demo scene with the ideal sensor; write depth PNGs and a PLY; print a summary."""
    scene = _load_scene(a.scene)
    sensor = _make_sensor(a.sensor, None, {})
    out = Path(a.out)
    blocker = missing_dirs(out)[1]
    if blocker == out:
        raise UsageError(f"--out {out} exists and is not a directory")
    if blocker is not None:
        raise UsageError(f"--out {out}: {blocker} is a file, not a directory")
    names = DEMO_FILES
    taken = [n for n in (*names, "demo.json") if (out / n).is_dir()]
    if taken:
        raise UsageError(f"cannot write the demo's files to {out}: {', '.join(taken)} there is a directory")
    _check_demo_out(out)
    try:
        made_dirs, lock = create_and_lock(out, "demo", f"cannot write the demo's files to {out}")
    except OutputError as e:
        raise UsageError(str(e)) from None
    made, tmp, kept = [], None, False        # made: the files this run created in out
    try:
        _check_demo_out(out)                 # again, now that no other run writes here
        lock.remove_leftovers()              # a killed demo's temporary directory, as its lock info names it
        t0 = time.perf_counter()
        try:
            frame = sensor.capture(scene, seed=a.seed)
        except ValueError as e:
            raise UsageError(str(e)) from None
        t1 = time.perf_counter()
        # all files into a temporary directory first, then moved into place, the marker first: a failure leaves
        # none of them
        try:
            tmp = Path(tempfile.mkdtemp(prefix=".demo-tmp-", dir=out))
            lock.update(writing=[tmp.name])
            atomic_write_text(tmp / "demo.json", json.dumps({"format": DEMO_FORMAT, "scene": scene.name,
                                                             "sensor": sensor.name, "seed": a.seed,
                                                             "files": list(names)}, indent=1))
            _imwrite16(tmp / "depth.png", depth_to_png16(frame.depth_m))
            depth_colormap_png(frame.depth_m, tmp / "depth_vis.png")
            frame.save_points(tmp / "points.ply")
            for n in ("demo.json", *names):
                existed = os.path.lexists(out / n)
                (tmp / n).replace(out / n)
                if not existed:
                    made.append(out / n)
        except (OSError, ValueError) as e:
            raise UsageError(f"cannot write the demo's files to {out}: {getattr(e, 'strerror', None) or e}") from None
        kept = True
    finally:
        with interrupts_deferred():
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)
            if not kept:
                for p in reversed(made):
                    try:
                        p.unlink()
                    except OSError:
                        pass
            lock.release(remove_lock_file=not kept)
            if not kept:
                remove_empty_dirs(made_dirs)   # deepest first: only directories this run created, if empty
    s = frame.summary()
    rng = (f"depth {s['depth_min_m']:.3f}-{s['depth_max_m']:.3f} m" if s["depth_min_m"] is not None
           else "no valid depth (nothing in view?)")
    print(f"scene {scene.name} ({len(scene.objects)} objects) with sensor {sensor.name}: "
          f"{s['size'][0]}x{s['size'][1]}, {s['valid_pct']:.1f} % valid, {rng}, captured in {t1 - t0:.2f} s")
    for line in demo_checks(scene, frame):
        print("  " + line)
    print(f"wrote {out / 'depth.png'} (uint16, {round(1 / DEPTH_SCALE_M)} units per metre), "
          f"{out / 'depth_vis.png'}, {out / 'points.ply'} ({len(frame.points_m())} points)")
    return 0


def _check_study_sensors(names) -> None:
    """``--sensors``: refuse an empty list or a name that is no sensor, before anything runs (the runner would
    record the typo as a skipped sensor only after the others have run)."""
    if names is None:
        return
    if not names:
        raise UsageError(f"--sensors needs at least one name (sensors: {', '.join(list_sensors())}); leave it out "
                         f"for all of them")
    bad = [n for n in names if n not in list_sensors()]
    if bad:
        raise UsageError(f"--sensors: unknown sensor(s) {', '.join(map(repr, bad))} "
                         f"(sensors: {', '.join(list_sensors())})")


def _check_study_experiments(names):
    """``--experiments``: refuse an empty list or an unknown name before anything runs; None when not given."""
    if names is None:
        return None
    from .studies.thesis import EXPERIMENTS  # deferred: loads for study commands only
    if not names:
        raise UsageError(f"--experiments needs at least one name ({', '.join(EXPERIMENTS)}); leave it out for all "
                         f"of them")
    bad = [n for n in names if n not in EXPERIMENTS]
    if bad:
        raise UsageError(f"--experiments: unknown experiment(s) {', '.join(map(repr, bad))} "
                         f"(experiments: {', '.join(EXPERIMENTS)})")
    return tuple(names)


def _refuse_unused(a, flags: dict, why: str) -> None:
    """Refuse options the chosen study or mode does not use (silently ignoring them misleads)."""
    used = [name for name, given in flags.items() if given]
    if used:
        raise UsageError(f"{', '.join(used)} {'has' if len(used) == 1 else 'have'} no effect {why}")


def _check_study_out(out, study: str) -> None:
    """``--out`` of a study: a new directory, an empty one (hidden files such as ``.DS_Store`` aside) or an
    earlier output of the same study, recognised by the format marker in its run file
    (``simsensors.studies.common.STUDY_MARKERS``, where a new study adds its own); not a file, not below a
    file, not a non-empty directory of something else (the study writes parts/, figures/, results.csv and its
    report into it). The runners check again, under the folder's lock."""
    try:
        check_study_out(out, study)
    except OutputError as e:
        raise UsageError(str(e)) from None


def cmd_study(a) -> int:
    if a.jobs < 0:
        raise UsageError(f"--jobs must be >= 0 (0: one worker per CPU core), got {a.jobs}")
    _check_study_out(a.out, a.study)
    if a.study == "thesis":
        from .studies.thesis import run_thesis_study  # deferred: loads for study commands only
        if a.report_only:
            if a.repeats != 1:
                raise UsageError("--report-only rewrites a finished study's report; --repeats has nothing to change "
                                 "there (rerun the study with it instead)")
            if a.param:
                raise UsageError("--report-only rewrites a finished study's report; --param has nothing to change "
                                 "there (rerun the study with it instead)")
            _refuse_unused(a, {"--roi": a.roi is not None, "--quick": a.quick, "--sensors": a.sensors is not None,
                               "--experiments": a.experiments is not None, "--jobs": a.jobs != 1},
                           "with --report-only, which rewrites a finished study's report from its results.csv "
                           "(rerun the study with them instead)")
            from .studies.thesis import rewrite_thesis_report  # deferred: loads for study commands only
            try:
                return rewrite_thesis_report(a.out)
            except ValueError as e:
                raise UsageError(str(e)) from None
        _check_study_sensors(a.sensors)
        experiments = _check_study_experiments(a.experiments)
        config = None
        params = _study_params(a.param)
        if a.repeats < 1:
            raise UsageError(f"--repeats must be at least 1, got {a.repeats}")
        if a.roi is not None or params or a.repeats != 1 or experiments is not None:
            from .studies.thesis import EXPERIMENTS, StudyConfig  # deferred: loads for study commands only
            config = StudyConfig(quick=a.quick, roi=a.roi or "truth", sensor_params=params, repeats=a.repeats,
                                 experiments=experiments or EXPERIMENTS)
        try:
            return run_thesis_study(out=a.out, quick=a.quick, sensors=a.sensors, jobs=a.jobs, config=config) or 0
        except OutputError as e:
            raise UsageError(str(e)) from None
    if a.study == "pepper":
        if a.param or a.repeats != 1:
            raise UsageError("--param and --repeats apply to the thesis study only")
        _refuse_unused(a, {"--report-only": a.report_only, "--roi": a.roi is not None,
                           "--sensors": a.sensors is not None, "--experiments": a.experiments is not None,
                           "--jobs": a.jobs != 1},
                       "on the Pepper study (they apply to the thesis study only)")
        from .studies.pepper.study import run_pepper_study  # deferred: loads for study commands only
        try:
            return run_pepper_study(out=a.out, quick=a.quick) or 0
        except OutputError as e:
            raise UsageError(str(e)) from None
    raise UsageError(f"unknown study {a.study!r}")


def cmd_compare(a) -> int:
    from .studies.compare import STATUS_ORDER, compare_studies, write_comparison  # deferred: study commands only
    metrics = [m for m in (a.metrics or "").split(",") if m] or None
    labels = None
    if a.labels:
        labels = [x.strip() for x in a.labels.split(",")]
        if len(labels) != 2 or not all(labels):
            raise UsageError(f"--labels takes two names separated by a comma, got {a.labels!r}")
    if a.most < 0:
        raise UsageError(f"--most must be >= 0, got {a.most}")
    try:
        cmp = compare_studies(a.base, a.other, metrics=metrics, rel=a.rel, abs_tol=a.abs_tol)
        path = write_comparison(cmp, a.out, labels=labels, most=a.most)
    except (ValueError, OSError) as e:
        raise UsageError(str(e)) from None
    ca, cb = cmp.counts("base"), cmp.counts("other")
    fmt = lambda c: " / ".join(str(c.get(s, 0)) for s in STATUS_ORDER[:3])  # noqa: E731
    print(f"findings reproduced / partly / not: base {fmt(ca)}, other {fmt(cb)}")
    print(f"findings that changed status ({len(cmp.changed)}):")
    for f in cmp.changed:
        print(f"  {f['id']:4s} {f['status_base'] or '-'} -> {f['status_other'] or '-'}")
    print(f"values that moved: {len(cmp.values)} of {cmp.n_values}; in one run only: {len(cmp.appeared)}")
    print(f"wrote {path}")
    return 0


def cmd_view(a) -> int:
    """``simsensors view DIR [--save FILE.rrd] [--frames N]``: the dataset in Rerun (the optional 'view' extra)."""
    if a.frames is not None and a.frames < 1:
        raise UsageError(f"--frames must be >= 1, got {a.frames}")
    if a.max_points < 1:
        raise UsageError(f"--max-points must be >= 1, got {a.max_points}")
    try:
        out = view_dataset(a.dir, save=a.save, spawn=a.save is None, frames=a.frames, max_points=a.max_points)
    except (ViewExtraMissing, ViewError, DatasetError) as e:   # no Rerun, an existing --save file, a bad dataset
        raise UsageError(str(e)) from None
    if out is not None:
        print(f"wrote {out}")
    return 0


def cmd_export(a) -> int:
    """``simsensors export DIR --format bop|tum|rosbag2 --out OUT [--fps F] [--depth-encoding E]``: a dataset in
    another ecosystem's format (simsensors.export; docs/formats.md)."""
    options = {}
    if a.fps is not None:
        if a.format == "bop":
            raise UsageError("--fps has no effect with --format bop (BOP images carry no time stamps)")
        options["fps"] = a.fps
    if a.depth_encoding is not None:
        if a.format != "rosbag2":
            raise UsageError(f"--depth-encoding applies to --format rosbag2 only (the {a.format} export writes "
                             f"16-bit PNG depth)")
        options["depth_encoding"] = a.depth_encoding
    t0 = time.perf_counter()
    if not a.quiet:
        options["progress"] = lambda i, n: print(f"frame {i + 1}/{n} exported; elapsed "
                                                 f"{_duration(time.perf_counter() - t0)}", flush=True)
    try:
        res = export_dataset(a.dir, a.format, a.out, **options)
    except ExportError as e:       # a bad option, an output that is not new or empty, a bad dataset, no rosbags
        raise UsageError(str(e)) from None
    if not a.quiet:
        note = "" if res.get("rgb") else " (the dataset has no colour images: depth only)"
        print(f"exported {res['frames']} frame(s) as {a.format} to {res['out']} in "
              f"{_duration(time.perf_counter() - t0)}{note}")
    return 0


def cmd_calibrate(a) -> int:
    """``simsensors calibrate DIR --sensor NAME --out FIT.json``: fit the sensor model's free noise parameter and
    unit-calibration scale to the user's captures of a flat target (simsensors.calibration; docs/calibration.md)."""
    out = Path(a.out)
    if out.exists():
        raise UsageError(f"{out} exists; choose a new output file (a result is never written over a file)")
    if not out.parent.is_dir():
        raise UsageError(f"{out.parent}: no such directory for --out")
    if a.sensor not in list_sensors():
        raise UsageError(f"unknown sensor {a.sensor!r} (sensors: {', '.join(list_sensors())})")
    fixed = _parse_params(a.param or [])
    crop = None
    if a.crop is not None:
        try:
            crop = tuple(int(v) for v in a.crop.lower().split("x"))
        except ValueError:
            crop = ()
        if len(crop) != 2 or min(crop) < 16:
            raise UsageError(f"--crop expects WxH (each at least 16 px), got {a.crop!r}")
    t0 = time.perf_counter()
    progress = None if a.quiet else (lambda msg: print(f"{msg}; elapsed {_duration(time.perf_counter() - t0)}",
                                                       flush=True))
    try:
        caps = read_captures(a.dir, units_per_m=a.depth_units_per_m, nominal=not a.no_nominal)
        make_sensor(a.sensor, **fixed)              # a bad --param is refused before any render
        res = fit_sensor(caps, a.sensor, fixed=fixed, noise_param=a.noise_param, fit_scale=not a.no_scale,
                         sim_frames=a.sim_frames, grid=a.grid, refine_iters=a.refine, crop=crop, seed=a.seed,
                         units_per_m=a.depth_units_per_m, progress=progress)
        res["captures"] = {"dir": str(a.dir), "depth_units_per_m": a.depth_units_per_m}
        write_result(res, out)
    except (CalibrationError, ValueError, TypeError) as e:   # bad captures, parameters or output
        raise UsageError(str(e).splitlines()[0]) from None
    print(f"fitted (not predicted) for {a.sensor}: " + ", ".join(f"{k} = {v}" for k, v in res["fitted"].items())
          + f"; noise residual {100 * res['rms_noise_residual_rel']:.1f} % rms, distance residual "
          f"{1000 * res['rms_distance_residual_m']:.1f} mm rms; wrote {out}")
    print(f"use: {res['command']}")
    return 0


def _size_text(n: int) -> str:
    """``512 B``, ``3.4 KiB``, ``5.3 MiB``, ``1.2 GiB``."""
    for unit, k in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= k:
            return f"{n / k:.1f} {unit}"
    return f"{n} B"


def cmd_cache(a) -> int:
    """``simsensors cache info|clear [--dir DIR]``: the test kit's render cache (simsensors.dataset.cache).
    DIR defaults to $SIMSENSORS_CACHE, else $XDG_CACHE_HOME/simsensors, else ~/.cache/simsensors (the pytest
    plugin's own default is .pytest_cache/d/simsensors: name it with --dir). A directory without the cache's
    marker is refused untouched; ``clear`` removes the entries only (the marker and anything else stay)."""
    if a.dir is None:
        if env_cache_setting()[1]:
            raise UsageError("the render cache is off (SIMSENSORS_CACHE=off): name a cache directory with --dir DIR")
        root = default_cache_dir()
        if not root.exists():
            print(f"no render cache at {root} yet (0 entries)" if a.action == "info" else
                  f"no render cache at {root}: nothing to clear")
            return 0
    else:
        root = Path(a.dir).expanduser()
        if not root.exists():
            raise UsageError(f"--dir {root}: no such directory")
    if not root.is_dir() or not is_cache_dir(root):
        raise UsageError(f"{root} is not a simsensors render cache (no {CACHE_MARKER} marker): refusing to touch it")
    cache = FrameCache(root)
    if a.action == "info":
        i = cache.info()
        tmp = f"; {_size_text(i['temporary_bytes'])} of unfinished writes" if i["temporary_bytes"] else ""
        print(f"render cache {root}: {i['entries']} entr{'y' if i['entries'] == 1 else 'ies'}, "
              f"{_size_text(i['bytes'])}{tmp}")
    else:
        r = cache.clear()
        print(f"removed {r['removed']} entr{'y' if r['removed'] == 1 else 'ies'} ({_size_text(r['bytes'])}) "
              f"from {root}")
    return 0


# --------------------------------------------------------------------------- generate (docs/generate.md)


def cmd_generate(a) -> int:
    """Run a generation job; the exit code is the number of failed units (at most 100), 0 when none failed."""
    if a.workers is not None and a.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {a.workers}")
    try:
        res = run_generate_job(a.job, a.out, executor=a.executor, workers=a.workers, address=a.address,
                               progress=not a.quiet)
    except (JobError, GenerateError, ExecutorError) as e:
        raise UsageError(str(e)) from None
    if not a.quiet:
        print(f"generated {res['done']}/{res['units']} unit(s) ({res['skipped']} already complete), "
              f"{res['failed']} failed, into {a.out} in {res['elapsed_s']:.1f} s; index: {res['index']}")
    return min(int(res["failed"]), 100)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="simsensors", description="Physically rendered depth-camera simulator")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.add_argument("--version", action="version",
                   version=f"simsensors {package_version()} (code fingerprint {code_fingerprint()})")
    sub = p.add_subparsers(dest="cmd", required=True)
    # ``--debug`` also after the sub-command (where the error message's hint puts it)
    dbg = argparse.ArgumentParser(add_help=False)
    dbg.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks")

    def _sub(name, **kw):
        return sub.add_parser(name, parents=[dbg], **kw)

    r = _sub("render", help="capture frames of a scene into a dataset directory")
    r.add_argument("scene", help="scene file path or built-in scene name (see `simsensors scenes`)")
    r.add_argument("--sensor", required=True, help="sensor name (see `simsensors sensors`)")
    r.add_argument("--preset", default=None, help="sensor preset (see `simsensors sensors`)")
    r.add_argument("--seed", type=int, default=0, help="seed of frame 0; frame i gets seed + i (default 0)")
    r.add_argument("--frames", type=int, default=1,
                   help="frames to capture (default 1; at most the scene's trajectory poses)")
    r.add_argument("--stream", action="store_true",
                   help="capture the frames as one stream (the device's temporal filter runs across them)")
    pick = r.add_mutually_exclusive_group()
    pick.add_argument("--stride", type=int, default=None, metavar="K",
                      help="take every K-th trajectory pose (poses 0, K, 2K, ...; default: the first N poses)")
    pick.add_argument("--spread", action="store_true",
                      help="spread the N frames evenly over the whole trajectory (first to last pose)")
    r.add_argument("--param", action="append", metavar="KEY=VALUE",
                   help="sensor parameter override (repeatable; VALUE as JSON, e.g. width=1280)")
    r.add_argument("--out", required=True, help="dataset directory (new, empty, or the same dataset to resume)")
    r.add_argument("--quiet", action="store_true", help="no per-frame progress")
    r.set_defaults(fn=cmd_render)

    s = _sub("sensors", help="list sensors and presets; with a NAME or --params: each parameter's value, unit, "
                              "rule and description")
    s.add_argument("name", nargs="?", default=None, help="one sensor: list its parameters and presets")
    s.add_argument("--params", "-v", action="store_true",
                   help="list every sensor's parameters (value, unit, allowed values, description) and presets")
    s.set_defaults(fn=cmd_sensors)

    c = _sub("scenes", help="list built-in scenes")
    c.add_argument("--filter", default=None, help="only names containing this text")
    c.add_argument("--quiet", action="store_true", help="no count on stderr")
    c.set_defaults(fn=cmd_scenes)

    d = _sub("demo", help="render a built-in scene with the ideal sensor and write PNG + PLY")
    d.add_argument("--scene", default="board_demo", help="scene file or built-in name (default board_demo)")
    d.add_argument("--sensor", default="ideal", help="sensor name (default ideal)")
    d.add_argument("--seed", type=int, default=0, help="capture seed (default 0)")
    d.add_argument("--out", default="demo_out", help="output directory (default demo_out)")
    d.set_defaults(fn=cmd_demo)

    st = _sub("study", help="run a study (thesis | pepper) and write results.csv + report.html")
    st.add_argument("study", choices=["thesis", "pepper"])
    st.add_argument("--quick", action="store_true",
                    help="fewer configurations per experiment (thesis: about 3-6 min on 2 cores)")
    st.add_argument("--sensors", nargs="*", default=None, metavar="NAME",
                    help="thesis: only these sensors (default: all of `simsensors sensors`)")
    st.add_argument("--experiments", nargs="*", default=None, metavar="NAME",
                    help="thesis: only these experiments (spheres, board, wall, cuboid, pedal; default: all); "
                         "findings that need the others read 'not available'")
    st.add_argument("--jobs", type=int, default=1, help="thesis: worker processes (default 1; 0: one per CPU core)")
    st.add_argument("--out", required=True, help="output directory (an unfinished thesis study there is resumed)")
    st.add_argument("--roi", choices=["truth", "segment", "colour", "depth"], default=None,
                    help="thesis: how each artefact's ROI is taken: from the truth instance masks (default) or "
                         "by colour/depth segmentation as the thesis did (segment: colour where the sensor "
                         "has a registered colour image, else depth)")
    st.add_argument("--param", action="append", metavar="SENSOR.KEY=VALUE",
                    help="thesis: a sensor parameter override for every preset of that sensor (repeatable; VALUE "
                         "as JSON, e.g. basler_tof.read_noise_e=15); the report lists the overrides")
    st.add_argument("--repeats", type=int, default=1, metavar="N",
                    help="thesis: capture every configuration N times (study seeds 0, 1000, 2000, ...); "
                         "tables and findings use the mean, and the report gives each finding's status on every "
                         "repeat alone")
    st.add_argument("--report-only", action="store_true",
                    help="thesis: rewrite figures, findings and report.html of a finished study in --out from its "
                         "results.csv, without running units")
    st.set_defaults(fn=cmd_study)

    cp = _sub("compare", help="two finished thesis studies side by side (findings with evidence, moved "
                                        "values): comparison.html + CSVs")
    cp.add_argument("base", help="a finished study's --out directory (the reference)")
    cp.add_argument("other", help="the study to compare with it (e.g. run with --roi segment or --param)")
    cp.add_argument("--out", required=True, help="directory for comparison.html and the CSVs")
    cp.add_argument("--labels", default=None, metavar="BASE,OTHER",
                    help="names of the two runs in the report (default: their ROI where it differs, else the "
                         "directory names)")
    cp.add_argument("--metrics", default="", help="comma-separated metrics to compare (default: all but run times)")
    cp.add_argument("--rel", type=float, default=0.05, help="relative change a value must exceed (default 0.05)")
    cp.add_argument("--abs", dest="abs_tol", type=float, default=0.1,
                    help="absolute change a value must exceed, in its unit (default 0.1)")
    cp.add_argument("--most", type=int, default=200, help="moved values listed in the HTML (default 200)")
    cp.set_defaults(fn=cmd_compare)

    vw = _sub("view", help="show a dataset in Rerun, or save it as a .rrd recording (needs the 'view' extra)")
    vw.add_argument("dir", help="dataset directory (`simsensors render --out DIR`)")
    vw.add_argument("--save", default=None, metavar="FILE.rrd",
                    help="write the recording to this new .rrd file instead of starting the viewer (an existing "
                         "file is refused)")
    vw.add_argument("--frames", type=int, default=None, metavar="N", help="only the first N frames (default all)")
    vw.add_argument("--max-points", type=int, default=MAX_POINTS, metavar="N",
                    help=f"at most N world points per frame, an even subsample (default {MAX_POINTS})")
    vw.set_defaults(fn=cmd_view)

    ex = _sub("export", help="write a dataset as a BOP dataset, a TUM RGB-D sequence or a ROS 2 bag "
                             "(docs/formats.md)")
    ex.add_argument("dir", help="dataset directory (`simsensors render --out DIR`)")
    ex.add_argument("--format", required=True, choices=list(EXPORT_FORMATS), help="the output format")
    ex.add_argument("--out", required=True, help="output directory (new or empty)")
    ex.add_argument("--fps", type=float, default=None, metavar="F",
                    help="tum, rosbag2: frame rate of the time stamps, frame i at i / F seconds (default 30)")
    ex.add_argument("--depth-encoding", choices=list(DEPTH_ENCODINGS), default=None,
                    help="rosbag2: depth images as 16UC1 millimetres (default) or 32FC1 metres")
    ex.add_argument("--quiet", action="store_true", help="no per-frame progress")
    ex.set_defaults(fn=cmd_export)

    ca = _sub("cache", help="the test kit's render cache: how many frames it holds (info) or empty it (clear); "
                            "docs/testing.md")
    ca.add_argument("action", choices=["info", "clear"])
    ca.add_argument("--dir", default=None, metavar="DIR",
                    help="the cache directory (default: $SIMSENSORS_CACHE, else $XDG_CACHE_HOME/simsensors or "
                         "~/.cache/simsensors; the pytest plugin's default is .pytest_cache/d/simsensors)")
    ca.set_defaults(fn=cmd_cache)

    cb = _sub("calibrate", help="fit a sensor model's noise and unit calibration to your captures of a flat target "
                                "(docs/calibration.md)")
    cb.add_argument("dir", help="captures: DIR/intrinsics.json and DIR/<distance_mm>/*.png (uint16 depth)")
    cb.add_argument("--sensor", required=True, help="the sensor model to fit (d415, oak_d_lite, basler_tof, xtion)")
    cb.add_argument("--out", required=True, help="the fit's JSON file (new; never written over)")
    cb.add_argument("--depth-units-per-m", type=float, default=5000.0, metavar="U",
                    help="PNG units per metre (default 5000 as simsensors and TUM; 1000 for RealSense / ROS mm)")
    cb.add_argument("--no-nominal", action="store_true",
                    help="ignore the distances in the folder names: fit the noise only")
    cb.add_argument("--no-scale", action="store_true", help="do not fit calib_baseline_scale")
    cb.add_argument("--noise-param", default=None, help="the noise parameter to fit (default: the sensor's, "
                                                        "simsensors.calibration.FIT_SPECS)")
    cb.add_argument("--param", action="append", metavar="KEY=VALUE", help="a fixed sensor parameter (repeatable)")
    cb.add_argument("--crop", default=None, metavar="WxH",
                    help="simulate only the central WxH of the captures' grid at their focal length (faster)")
    cb.add_argument("--sim-frames", type=int, default=None, metavar="N",
                    help="simulated frames per distance (default: as many as the captures, at most 8)")
    cb.add_argument("--grid", type=int, default=5, help="coarse grid points of the noise parameter (default 5)")
    cb.add_argument("--refine", type=int, default=8, help="refinement evaluations (default 8)")
    cb.add_argument("--seed", type=int, default=0, help="seed of the simulated frames (default 0)")
    cb.add_argument("--quiet", action="store_true", help="no progress lines")
    cb.set_defaults(fn=cmd_calibrate)

    gn = _sub("generate", help="run a generation job (randomised scenes x sensors) into DIR (docs/generate.md)")
    gn.add_argument("job", help="job file (TOML) or a shipped job's name (smoke, randomised_demo)")
    gn.add_argument("--out", required=True, help="output directory (new, empty, or this job's earlier output to "
                                                 "resume)")
    gn.add_argument("--executor", choices=list(EXECUTORS), default="local",
                    help="local process pool (default) or Ray tasks (needs the 'ray' extra)")
    gn.add_argument("--workers", type=int, default=None, metavar="N",
                    help="worker processes (local; default: one per CPU core) or Ray CPUs / units in flight")
    gn.add_argument("--address", default=None, metavar="auto|HOST:PORT",
                    help="ray: join this running cluster (default: start Ray on this machine, 127.0.0.1)")
    gn.add_argument("--quiet", action="store_true", help="no per-unit progress lines")
    gn.set_defaults(fn=cmd_generate)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    a = parser.parse_args(argv)
    # SIGTERM (kill, a batch system) and SIGHUP (the terminal closed) stop a run as Ctrl-C does: complete frames
    # and study parts are kept, a partial frame and a new dataset without a frame are removed
    previous = signals_as_interrupt()
    try:
        return int(a.fn(a) or 0)
    except (UsageError, OutputError) as e:
        print(f"simsensors: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader went away (`simsensors scenes | head`): stop quietly, as a pipe-closed Unix tool does
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())        # so the interpreter's final flush does not raise again
        return 128 + signal.SIGPIPE
    except KeyboardInterrupt as e:
        signum = int(getattr(e, "signum", signal.SIGINT))
        print(f"simsensors: interrupted ({signal.Signals(signum).name})", file=sys.stderr)
        return 128 + signum
    except Exception as e:  # noqa: BLE001
        if a.debug:
            raise
        print(f"simsensors: failed: {type(e).__name__}: {e} (rerun with --debug for the traceback)",
              file=sys.stderr)
        return 1
    finally:
        restore_signals(previous)


if __name__ == "__main__":
    sys.exit(main())
