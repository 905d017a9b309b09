"""Randomised generation jobs: ``simsensors generate JOB.toml --out DIR`` and ``simsensors.generate(job, out)``.

A job (docs/generate.md) lists scenes (built-in, files, randomised templates), camera poses and sensors; each
(scene, sensor) pair is one unit, a dataset written by :func:`simsensors.dataset.write_dataset`, run on a
local process pool or on Ray (:mod:`simsensors.generate.executors`) with the same bits either way.
``simsensors.generate`` is this package and, called, :func:`simsensors.generate.run.generate`.
"""
from __future__ import annotations

import sys
import types

from .executors import EXECUTORS, Executor, ExecutorError, LocalExecutor, RayExecutor, make_executor
from .job import Job, JobError, job_from_dict, load_job, resolve_job_path
from .randomise import capture_seed, resolve_scene
from .run import FORMAT, GenerateError, generate, run_unit

__all__ = ["generate", "load_job", "job_from_dict", "resolve_job_path", "resolve_scene", "capture_seed", "Job",
           "JobError", "GenerateError", "ExecutorError", "Executor", "LocalExecutor", "RayExecutor",
           "make_executor", "EXECUTORS", "FORMAT", "run_unit"]


class _CallableModule(types.ModuleType):
    """``simsensors.generate(job, out, ...)`` calls :func:`generate`; attribute access is the package's."""

    def __call__(self, *args, **kwargs):
        return generate(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
