"""The job runner: resolve every scene, write ``DIR/index.json`` and the scene files, run the units on an
executor, record each unit's outcome, resume a folder an earlier run of the same job left.

``DIR`` is new, empty (hidden files aside) or an earlier run's output of the same job (its ``index.json``
carries ``"format": "simsensors-generate/1"`` and the job's fingerprint); anything else is refused before
anything is written. A unit is one (scene, sensor) dataset, ``DIR/datasets/scene_NNNN/<label>/``, written by
:func:`simsensors.dataset.write_dataset`; a rerun skips complete units and lets ``write_dataset`` resume the
others frame by frame. A failed unit is recorded with its error and the others go on.
"""
from __future__ import annotations

import json
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from .._files import (OutputError, atomic_write_text, create_and_lock, interrupts_deferred, missing_dirs,
                      read_json_object, restore_signals, signals_as_interrupt, visible_entries)
from ..dataset import dataset_complete, write_dataset
from ..provenance import package_version
from ..scene import scene_from_dict
from ..sensors import make_sensor
from .executors import Executor, make_executor
from .job import Job, load_job
from .randomise import capture_seed, resolve_scene, scene_entry

__all__ = ["FORMAT", "GenerateError", "generate", "run_unit", "unit_key", "CRASH_ONCE_ENV"]

FORMAT = "simsensors-generate/1"
#: test hook: ``KEY:MARKER`` makes unit KEY's worker process exit abruptly once (while MARKER does not exist)
CRASH_ONCE_ENV = "SIMSENSORS_GENERATE_CRASH_ONCE"


class GenerateError(ValueError):
    """An output folder a job may not write; one line, nothing written."""


def unit_key(k: int, label: str) -> str:
    return f"scene_{k:04d}/{label}"


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


#: the scenes this worker process has built, by scene file and content: the units of one scene (one per sensor)
#: that land in the same worker share the Scene object, and with it the renderer's per-scene caches (its truth
#: geometry); scenes are immutable
_WARM_SCENES: dict = {}
_WARM_MAX = 4


def _warm_scene(item: dict):
    text = Path(item["scene_file"]).read_text(encoding="utf-8")
    key = (item["scene_file"], text)
    scene = _WARM_SCENES.get(key)
    if scene is None:
        scene = scene_from_dict(json.loads(text), source=item.get("scene_source") or item["scene_file"])
        if len(_WARM_SCENES) >= _WARM_MAX:
            _WARM_SCENES.pop(next(iter(_WARM_SCENES)))
        _WARM_SCENES[key] = scene
    return scene


def run_unit(item: dict) -> dict:
    """Write one unit's dataset (in whichever process the executor runs it); returns its outcome."""
    t0 = time.perf_counter()
    marker = item.get("crash_once")
    if marker and not os.path.exists(marker):
        Path(marker).write_text(str(os.getpid()))
        os._exit(3)                   # the test hook: a worker dying mid-job
    try:
        scene = _warm_scene(item)
        sensor = make_sensor(item["sensor"], preset=item["preset"], **item["params"])
        write_dataset(scene, sensor, item["out"], frames=item["frames"], seed=item["seed"], stream=item["stream"],
                      poses=item["poses"])
    except Exception as e:  # noqa: BLE001 - any failure of a unit is recorded; the job goes on
        return {"status": "failed", "error": _one_line(e), "elapsed_s": time.perf_counter() - t0}
    return {"status": "done", "error": None, "elapsed_s": time.perf_counter() - t0}


def _check_out(out: Path, job: Job) -> dict | None:
    """The earlier index of ``out`` (None for a new or empty folder), or :class:`GenerateError`."""
    try:
        _, blocker = missing_dirs(out)
    except OutputError as e:
        raise GenerateError(str(e)) from None
    if blocker is not None:
        raise GenerateError(f"cannot write the job's output to {out}: {blocker} is a file, not a directory")
    if not out.is_dir() or not visible_entries(out):
        return None
    old = read_json_object(out / "index.json")
    if not old or old.get("format") != FORMAT:
        raise GenerateError(f"{out} is not empty and holds no simsensors generate output (an index.json with "
                            f"\"format\": \"{FORMAT}\"): choose a new or empty folder")
    oj = old.get("job") if isinstance(old.get("job"), dict) else {}
    if oj.get("fingerprint") != job.fingerprint():
        raise GenerateError(f"{out} holds the output of another job ({oj.get('name')!r}, fingerprint "
                            f"{oj.get('fingerprint')}; this job {job.name!r}, {job.fingerprint()}): choose "
                            f"another folder")
    return old


def _write_json(path: Path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, default=str) + "\n")


class _Progress:
    def __init__(self, enabled: bool, total_units: int, total_frames: int, done_frames: int):
        self.enabled, self.total_units, self.total_frames = enabled, total_units, total_frames
        self.done_frames, self.t0, self.run_frames, self.finished = done_frames, time.perf_counter(), 0, 0

    def unit(self, key: str, res: dict, frames: int, skipped: bool = False) -> None:
        self.finished += 1
        if res["status"] == "done":
            self.done_frames += frames
            if not skipped:
                self.run_frames += frames
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        rate = self.run_frames / el if el > 0 and self.run_frames else 0.0
        left = self.total_frames - self.done_frames
        eta = f", ETA {left / rate:.1f} s" if rate > 0 and left > 0 else ""
        what = ("skipped (complete)" if skipped else
                f"done in {res.get('elapsed_s', 0.0):.1f} s" if res["status"] == "done" else
                f"FAILED: {res.get('error')}")
        print(f"generate: [{self.finished}/{self.total_units}] {key} {what}; frames {self.done_frames}/"
              f"{self.total_frames}, {rate:.2f} frames/s{eta}", file=sys.stderr, flush=True)


def generate(job, out, executor="local", workers: int | None = None, address: str | None = None,
             progress: bool = True) -> dict:
    """Run a generation job (a :class:`~simsensors.generate.job.Job`, a job file or a shipped job's name) into
    ``out``. ``executor``: ``"local"``, ``"ray"`` or an :class:`~simsensors.generate.executors.Executor`.

    Returns a summary: ``units``, ``done``, ``failed``, ``skipped`` counts and ``index`` (the path). Raises
    :class:`~simsensors.generate.job.JobError` for a bad job, :class:`GenerateError` for an output folder it
    may not write, :class:`~simsensors.generate.executors.ExecutorError` for an executor that cannot start;
    each before anything is written."""
    job = job if isinstance(job, Job) else load_job(job)
    ex = executor if isinstance(executor, Executor) else make_executor(executor, workers, address)
    out = Path(out)
    resolved = [resolve_scene(job, k) for k in range(job.n_scenes)]     # every scene checked before any write
    _check_out(out, job)
    ex.start()                            # Ray imported and connected before anything is written
    try:
        _, lock = create_and_lock(out, "generate", f"cannot write the job's output to {out}")
    except OutputError as e:
        ex.close()
        raise GenerateError(str(e)) from None
    old_signals = signals_as_interrupt()
    try:
        old = _check_out(out, job)           # again under the lock
        scenes, units, items = [], [], []
        for k, (data, poses) in enumerate(resolved):
            entry = scene_entry(job, k)
            seed = capture_seed(job.seed, k)
            rel = f"scenes/scene_{k:04d}.json"
            scenes.append({"index": k, "name": data.get("name"), "file": rel, "source": entry.kind,
                           "ref": entry.ref or None, "seed_sequence": [job.seed, k], "capture_seed": seed,
                           "trajectory_indices": poses})
            for s in job.sensors:
                key = unit_key(k, s.label)
                ds = f"datasets/{key}"
                units.append({"key": key, "scene": k, "sensor": s.label, "sensor_name": s.sensor,
                              "preset": s.preset, "params": s.params, "dataset": ds, "scene_file": rel,
                              "seed": seed, "frames": job.frames, "stream": job.stream, "status": "pending",
                              "error": None, "elapsed_s": None})
                items.append({"key": key, "scene_file": str((out / rel).resolve()), "scene_source": rel,
                              "out": str((out / ds).resolve()),
                              "sensor": s.sensor, "preset": s.preset, "params": s.params, "frames": job.frames,
                              "seed": seed, "stream": job.stream, "poses": poses})
        if old and isinstance(old.get("units"), list):
            prev = {u.get("key"): u for u in old["units"] if isinstance(u, dict)}
            for u in units:
                p = prev.get(u["key"], {})
                u.update({k: p.get(k) for k in ("status", "error", "elapsed_s") if k in p})
        runs = list(old.get("runs", [])) if old else []
        run = {**ex.describe(), "started": datetime.now(timezone.utc).isoformat(timespec="seconds"),
               "elapsed_s": None, "done": 0, "failed": 0, "skipped": 0}
        runs.append(run)
        index = {"format": FORMAT, "package_version": package_version(),
                 "job": {"name": job.name, "seed": job.seed, "fingerprint": job.fingerprint(), "source": job.source,
                         "frames": job.frames, "stream": job.stream, "scenes": job.n_scenes,
                         "sensors": [s.label for s in job.sensors], "spec": job.raw},
                 "scenes": scenes, "units": units, "runs": runs}
        ipath = out / "index.json"
        _write_json(ipath, index)            # the marker first
        for k, (data, _) in enumerate(resolved):
            p = out / scenes[k]["file"]
            text = json.dumps(data, indent=1) + "\n"
            try:
                same = p.read_text(encoding="utf-8") == text
            except OSError:
                same = False
            if not same:
                if p.exists():
                    raise GenerateError(f"{p} differs from scene {k} as this job resolves it now (another "
                                        f"simsensors version?): generate into a new folder")
                atomic_write_text(p, text)
        t0 = time.perf_counter()
        pending = []
        prog = _Progress(progress, len(units), len(units) * job.frames, 0)
        for i, u in enumerate(units):
            if dataset_complete(out / u["dataset"], job.frames):
                if u["status"] != "done":
                    u.update(status="done", error=None)
                run["skipped"] += 1
                prog.unit(u["key"], u, job.frames, skipped=True)
            else:
                pending.append(i)
        crash = os.environ.get(CRASH_ONCE_ENV, "")
        if ":" in crash:
            key, marker = crash.split(":", 1)
            for i in pending:
                if units[i]["key"] == key:
                    items[i]["crash_once"] = marker
        _write_json(ipath, index)
        for j, res in ex.run(run_unit, [items[i] for i in pending]):
            u = units[pending[j]]
            u.update(status=res.get("status", "failed"), error=res.get("error"), elapsed_s=res.get("elapsed_s"))
            run["done" if u["status"] == "done" else "failed"] += 1
            run["elapsed_s"] = time.perf_counter() - t0
            with interrupts_deferred():
                _write_json(ipath, index)
            prog.unit(u["key"], u, job.frames)
        run["elapsed_s"] = time.perf_counter() - t0
        _write_json(ipath, index)
        failed = sum(u["status"] == "failed" for u in units)
        return {"units": len(units), "done": sum(u["status"] == "done" for u in units), "failed": failed,
                "skipped": run["skipped"], "frames": len(units) * job.frames, "elapsed_s": run["elapsed_s"],
                "index": str(ipath)}
    finally:
        restore_signals(old_signals)
        with interrupts_deferred():
            lock.release()
            ex.close()
