"""Thesis study runner: units run in this process or in worker processes, parts cached on disk, results merged
into ``results.csv``, ``status.csv`` and the report."""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor, as_completed
import os
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from ...metrology import roi as R
from ...render import render_memo
from ...sensors import list_sensors, make_sensor, sensor_class
from ..common import (
    atomic_write_bytes,
    atomic_write_text,
    check_study_out,
    json_default,
    restore_signals,
    signals_as_interrupt,
    study_output,
    worker_init,
    write_csv,
    write_study_marker,
)
from .measure import _PRECAPTURE_COST, _PRECAPTURED, _RUN_CONTEXT, MEASURES, _pedal_capture, _rng
from .plan import (
    RESULT_COLUMNS,
    StudyConfig,
    Unit,
    _fingerprint,
    _load_unit_scene,
    _read_part,
    _unit_config,
    plan_units,
    read_results,
)
from .report import write_report
from .roles import with_roles

# --------------------------------------------------------------------------- one unit




def _write_part(parts_dir: Path, unit: Unit, part: dict, figdata: dict) -> None:
    if figdata:
        buf = io.BytesIO()
        np.savez_compressed(buf, **figdata)
        atomic_write_bytes(parts_dir / f"{unit.key}.npz", buf.getvalue())
    atomic_write_text(parts_dir / f"{unit.key}.json", json.dumps(part, default=json_default, allow_nan=True))


def run_unit(unit: Unit, config: StudyConfig, parts_dir) -> dict:
    """Run one unit and write its part file. Never raises: failures become ``status = "error"``.

    Returns
    -------
    dict
        ``{"key", "status" ("ok" | "skipped" | "error"), "reason", "elapsed_s", "n_rows"}``.
    """
    parts_dir = Path(parts_dir)
    t0 = time.perf_counter()
    c0 = time.process_time()
    part = {"key": unit.key, "fingerprint": _fingerprint(unit, config), "experiment": unit.experiment,
            "sensor": unit.sensor, "preset": unit.preset_label, "scene": unit.scene_name, "status": "ok",
            "reason": "", "rows": [], "details": {}}
    figdata = {}
    try:
        try:
            scene = _load_unit_scene(unit)
        except Exception as e:  # noqa: BLE001
            part.update(status="skipped", reason=f"scene {unit.scene_name!r} does not load: {type(e).__name__}: {e}")
            scene = None
        sensor = None
        if scene is not None:
            try:
                sensor = make_sensor(unit.sensor, preset=unit.preset,
                                     **_sensor_kwargs(unit.sensor, config, unit.experiment))
            except Exception as e:  # noqa: BLE001
                part.update(status="skipped", reason=f"sensor {unit.sensor!r} preset {unit.preset_label!r} cannot be "
                                                     f"made: {type(e).__name__}: {e}")
        if sensor is not None:
            ucfg = _unit_config(unit, config)
            rng = _rng(unit, ucfg)
            _RUN_CONTEXT.update(parts_dir=parts_dir, config=config)
            try:
                rows, figdata, details = MEASURES[unit.experiment](unit, scene, sensor, ucfg, rng)
            finally:
                _RUN_CONTEXT.clear()
            part["rows"] = rows
            part["details"] = details
    except Exception as e:  # noqa: BLE001 - recorded, rerun on resume
        part.update(status="error", reason=f"{type(e).__name__}: {e}", traceback=traceback.format_exc(limit=8))
        part["rows"] = []
        figdata = {}
    # a pedal unit captured in lockstep (run_unit_group) spent its capture time before this call
    pre_wall, pre_cpu = _PRECAPTURE_COST.pop(unit.key, (0.0, 0.0))
    part["elapsed_s"] = time.perf_counter() - t0 + pre_wall
    part["cpu_s"] = time.process_time() - c0 + pre_cpu
    try:
        _write_part(parts_dir, unit, part, figdata)
    except (OSError, TypeError, ValueError) as e:    # TypeError / ValueError: a value JSON cannot hold (a bug)
        part.update(status="error", reason=f"could not write the part file: {type(e).__name__}: {e}")
    return {"key": unit.key, "status": part["status"], "reason": part["reason"], "elapsed_s": part["elapsed_s"],
            "n_rows": len(part["rows"])}


def _sensor_kwargs(sensor_name: str, config: StudyConfig, experiment: str | None = None) -> dict:
    """Parameters a study unit makes its sensor with: the user's overrides, plus, for a colour ROI
    (``roi`` ``"colour"``, or ``"segment"`` outside the pedal scan, which ``"segment"`` cuts by height),
    depth aligned to the colour camera with its image rendered, as the thesis captured its RGB-D cameras
    (section 4.1: depth aligned to RGB, ROI by HSV), where the sensor has a colour camera
    (``align_to_rgb``; the ideal sensor's ``rgb``). An explicit override wins."""

    kw = {}
    if config.roi == "colour" or (config.roi == "segment" and experiment != "pedal"):
        try:
            fields = getattr(sensor_class(sensor_name).Params, "__dataclass_fields__", {})
        except ValueError:  # unknown sensor: make_sensor reports it
            fields = {}
        if "align_to_rgb" in fields:
            kw["align_to_rgb"] = True
        elif "rgb" in fields:
            kw["rgb"] = True
    kw.update(config.sensor_params.get(sensor_name, {}))
    return kw


def run_unit_group(units, config: StudyConfig, parts_dir) -> list[dict]:
    """Run units of one (experiment, sensor, scene) in order, rendering each distinct request once
    (:func:`simsensors.render.render_memo`): presets that change only the processing share the render.
    Pedal units are first captured in lockstep, frame by frame (a memo of whole 100-frame trajectories
    would hold gigabytes; one frame's render is shared while it is fresh); all of the group's captured
    trajectories are then held at once (about 0.5 GB per full D415 pedal unit). The parts are the ones
    :func:`run_unit` writes alone, bit for bit (up to the last digits of Open3D's threaded ICP), their
    ``elapsed_s`` / ``cpu_s`` including the unit's share of the lockstep capture."""

    with render_memo():
        try:
            if len(units) > 1 and all(u.experiment == "pedal" for u in units):
                _precapture_pedal(units, config)
            return [run_unit(u, config, parts_dir) for u in units]
        finally:
            for u in units:
                _PRECAPTURED.pop(u.key, None)
                _PRECAPTURE_COST.pop(u.key, None)


def _precapture_pedal(units, config: StudyConfig) -> None:
    """Capture the trajectories of pedal units (same sensor, scene and poses) in lockstep into
    :data:`_PRECAPTURED`. A unit whose scene or sensor cannot be made is left to :func:`run_unit`, which
    records why; a capture that fails stores its exception, raised again when the unit runs."""

    gens = {}
    for u in units:
        try:
            scene = _load_unit_scene(u)
            sensor = make_sensor(u.sensor, preset=u.preset, **_sensor_kwargs(u.sensor, config, u.experiment))
        except Exception:  # noqa: BLE001 - run_unit records it
            continue
        ucfg = _unit_config(u, config)
        rng = _rng(u, ucfg)
        gens[u.key] = (_pedal_capture(u, scene, sensor, ucfg, rng), rng)
    while gens:
        for key in list(gens):
            gen, rng = gens[key]
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                next(gen)
            except StopIteration as stop:
                _PRECAPTURED[key] = (stop.value, rng.bit_generator.state)
                del gens[key]
            except Exception as e:  # noqa: BLE001 - raised again in run_unit, which records it
                _PRECAPTURED[key] = e
                del gens[key]
            w, c = _PRECAPTURE_COST.get(key, (0.0, 0.0))
            _PRECAPTURE_COST[key] = (w + time.perf_counter() - t0, c + time.process_time() - c0)


def _unit_groups(units) -> list[list]:
    """Units grouped by (experiment, sensor, scene), most expensive group first. Pedal units are grouped
    only with those scanning the same poses (the ablation presets' reduced pedal stays apart)."""
    groups: dict = {}
    for u in units:
        k = (u.experiment, u.sensor, u.scene_name, u.repeat)
        if u.experiment == "pedal":
            k = k + (u.reduced_pedal,)
        groups.setdefault(k, []).append(u)
    # wall shots that take a board shot's ROI mask go last, so the board parts are there to read
    return sorted(groups.values(), key=lambda g: (any(u.roi_scene is not None for u in g), -sum(u.cost for u in g)))




def _run_units(units, config, parts_dir, jobs: int, progress: bool):
    try:
        from tqdm import tqdm  # deferred: optional (the studies extra)
    except ImportError as e:
        raise ImportError(f"the study's progress bar needs tqdm ({e}); install it with: "
                          f"pip install 'simsensors[studies]'") from e

    results = []
    bar = tqdm(total=len(units), desc="thesis study", unit="unit", disable=not progress, file=sys.stderr,
               dynamic_ncols=True)
    try:
        groups = _unit_groups(units)
        if jobs <= 1 or len(groups) <= 1:
            for g in groups:
                bar.set_postfix_str(g[0].key[:60], refresh=False)
                results.extend(run_unit_group(g, config, parts_dir))
                bar.update(len(g))
            return results
        threads = max(1, (os.cpu_count() or 1) // jobs)
        saved = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
        for k in saved:
            os.environ[k] = str(threads)  # inherited by the spawned workers before they import anything
        try:
            ctx = mp.get_context("spawn")
            ex = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=worker_init,
                                     initargs=(threads, os.getpid()))
            old_signals = signals_as_interrupt()
            try:
                futs = {ex.submit(run_unit_group, g, config, str(parts_dir)): g for g in groups}
                for fut in as_completed(futs):
                    g = futs[fut]
                    try:
                        results.extend(fut.result())
                    except Exception as e:  # noqa: BLE001 - a worker died (e.g. out of memory)
                        results.extend({"key": u.key, "status": "error", "reason": f"worker failed: {e}",
                                        "elapsed_s": 0.0, "n_rows": 0} for u in g)
                    bar.set_postfix_str(g[0].key[:60], refresh=False)
                    bar.update(len(g))
            except BaseException:
                # interrupted: finished parts are on disk (written atomically); stop the workers' running units
                # instead of waiting for them (rerun to resume)
                for proc in list((getattr(ex, "_processes", None) or {}).values()):
                    proc.terminate()
                ex.shutdown(wait=False, cancel_futures=True)
                raise
            finally:
                restore_signals(old_signals)
            ex.shutdown(wait=True)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        return results
    finally:
        bar.close()


# --------------------------------------------------------------------------- entry point


def rewrite_thesis_report(out) -> int:
    """Rewrite the figures, findings and ``report.html`` of a finished study in ``out`` from its
    ``results.csv`` and ``status.csv`` with the current findings and report code, without running a unit
    (a changed criterion needs no rerun). Raises ValueError naming what is missing, and
    :class:`~simsensors._files.OutputError` (a ValueError) for a folder that is not a thesis study written by
    this simsensors (no format marker in its ``run.json``) or that another run is writing."""
    out = Path(out)
    missing = [f for f in ("results.csv", "status.csv") if not (out / f).is_file()]
    if missing:
        raise ValueError(f"{out} holds no finished study: {', '.join(missing)} missing")
    check_study_out(out, "thesis")
    with study_output(out, "thesis", start=False):
        with open(out / "status.csv", newline="") as fh:
            status = list(csv.DictReader(fh))
        run_info = json.loads((out / "run.json").read_text())
        run_status = run_info.pop("status", "finished")
        run_info.pop("format", None)
        run_info["report_rewritten"] = time.strftime("%Y-%m-%d %H:%M:%S")

        write_report(out, rows=read_results(out / "results.csv"), status=status, run_info=run_info)
        write_study_marker(out, "thesis", {"status": run_status, **run_info}, default=str)
    return 0


def run_thesis_study(out, quick: bool = False, sensors=None, jobs: int = 1, *, scenes=None,
                     config: StudyConfig | None = None, progress: bool = True) -> int:
    """Run the simulated thesis study and write ``results.csv``, figures and ``report.html`` to ``out``.

    Parameters
    ----------
    out : path
        Output directory: new, empty or a thesis study written by this simsensors (its ``run.json`` carries
        ``"format": "simsensors-study/thesis/1"``), which is resumed; anything else raises
        :class:`~simsensors._files.OutputError` (a ValueError) with nothing written, and so does a folder
        another run is writing (its lock). ``run.json`` with the marker is written first, completed at the end.
    quick : bool
        The quick study (:data:`QUICK_CONFIGS`, :data:`QUICK_PEDAL_FRAMES` frames of the pedal).
    sensors : list of str, optional
        Sensor names (default: every sensor of ``ss.list_sensors()``). Names that are not available
        are reported as skipped.
    jobs : int
        Worker processes; 0 or None: one per CPU core (``os.cpu_count()``). 1 runs in this process.
    scenes : list of str or dict, optional
        Scenes to use instead of the built-in thesis scenes (scene dicts with ``meta``; for tests and
        custom studies).
    config : StudyConfig, optional
        Full configuration (its ``quick`` is overridden by ``quick`` when ``quick`` is True).
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    int
        0 when every unit ran or was skipped with a reason, 1 when some unit failed (details in
        ``status.csv`` and the report; rerun to retry them), 2 when nothing could run.
    """

    t_start = time.perf_counter()
    config = config or StudyConfig()
    if quick and not config.quick:
        config = dataclasses.replace(config, quick=True)
    if config.roi not in R.ROI_METHODS:
        raise ValueError(f"roi must be one of {R.ROI_METHODS}, got {config.roi!r}")
    jobs = int(jobs) if jobs else 0
    jobs = jobs if jobs > 0 else (os.cpu_count() or 1)
    out = Path(out)
    with study_output(out, "thesis"):
        return _run_thesis_study(out, config, sensors, jobs, scenes, progress, t_start)


def _run_thesis_study(out: Path, config: StudyConfig, sensors, jobs: int, scenes, progress: bool,
                      t_start: float) -> int:
    """:func:`run_thesis_study` in its locked output folder."""
    parts_dir = out / "parts"
    parts_dir.mkdir(parents=True, exist_ok=True)
    # left by a worker of a run stopped while writing (no other run writes here now: the folder is locked)
    for tmp in parts_dir.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)
    sensors = list(sensors) if sensors else list_sensors()
    units, skipped, found = plan_units(sensors, config, scenes)
    todo, reused = [], 0
    for u in units:
        part = _read_part(parts_dir, u.key)
        if part and part.get("fingerprint") == _fingerprint(u, config) and part.get("status") in ("ok", "skipped"):
            reused += 1
            continue
        todo.append(u)
    todo.sort(key=lambda u: (u.roi_scene is not None, -u.cost))
    if progress:
        print(f"thesis study: {len(units)} units ({reused} already done, {len(todo)} to run) for sensors "
              f"{', '.join(sensors)}; {sum(found.values())} scenes; jobs={jobs}; out={out}", file=sys.stderr)
    ran = _run_units(todo, config, parts_dir, jobs, progress)
    # merge
    rows, status = [], []
    for u in units:
        part = _read_part(parts_dir, u.key)
        if part is None:
            st = next((r for r in ran if r["key"] == u.key), None)
            status.append({"key": u.key, "experiment": u.experiment, "sensor": u.sensor, "preset": u.preset_label,
                           "scene": u.scene_name, "status": "error",
                           "reason": (st or {}).get("reason") or "no part file", "elapsed_s": 0.0})
            continue
        status.append({"key": u.key, "experiment": u.experiment, "sensor": u.sensor, "preset": u.preset_label,
                       "scene": u.scene_name, "status": part.get("status"), "reason": part.get("reason", ""),
                       "elapsed_s": part.get("elapsed_s", 0.0), "cpu_s": part.get("cpu_s", 0.0)})
        rows.extend(part.get("rows", []))
    for s in skipped:
        status.append({"key": "", **s, "status": "skipped", "elapsed_s": 0.0})
    write_csv(out / "results.csv", with_roles(rows), RESULT_COLUMNS)
    write_csv(out / "status.csv", status, ("key", "experiment", "sensor", "preset", "scene", "status", "reason",
                                            "elapsed_s", "cpu_s"))
    elapsed = time.perf_counter() - t_start
    n_err = sum(1 for s in status if s["status"] == "error")
    run_info = {"config": config.to_dict(), "sensors": sensors, "jobs": jobs, "n_units": len(units),
                "unit_cpu_s": sum(float(s.get("cpu_s") or 0.0) for s in status),
                "n_reused": reused, "n_ran": len(todo), "n_errors": n_err, "scenes_found": found,
                "elapsed_s": elapsed, "cpu_count": os.cpu_count(), "finished": time.strftime("%Y-%m-%d %H:%M:%S")}
    if config.figures:
        write_report(out, rows=read_results(out / "results.csv"), status=status, run_info=run_info)
        run_info["elapsed_s"] = time.perf_counter() - t_start
    write_study_marker(out, "thesis", {"status": "finished", **run_info}, default=str)
    if progress:
        print(f"thesis study: {len(rows)} result rows, {n_err} failed unit(s), "
              f"{sum(1 for s in status if s['status'] == 'skipped')} skipped; "
              f"{run_info['elapsed_s']:.0f} s; wrote {out / 'results.csv'}"
              + (f" and {out / 'report.html'}" if config.figures else ""), file=sys.stderr)
    if not units:
        return 2
    return 1 if n_err else 0
