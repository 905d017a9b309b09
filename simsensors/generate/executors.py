"""Executors of a generation job's units: the interface, ``local`` (a process pool) and ``ray`` (Ray tasks).

An executor runs ``fn(item)`` for every item of a list and yields ``(index, result)`` as each finishes, in any
order; the result of a unit is whatever ``fn`` returned (a dict with ``status``), or a ``failed`` record when
the executor lost it (a worker process that died more often than the retries allow). What a unit writes
depends only on its item, so the job's output is the same whatever the executor, the worker count or the
order of completion.

- ``local``: :class:`concurrent.futures.ProcessPoolExecutor` with ``workers`` spawned processes (default
  ``os.cpu_count()``), each capping its Dr.Jit, OpenCV and OpenMP pools at ``cpu_count // workers`` threads
  so workers x threads = cores; a worker dies with the driver (Linux ``PR_SET_PDEATHSIG``). A pool broken by
  a dying worker is started again for the units not finished (``retries`` times at most per unit).
- ``ray``: one Ray task per unit declaring ``num_cpus = cpus_per_unit`` (its Dr.Jit threads), retried by Ray
  (``max_retries``) when its worker process dies. The task writes its dataset itself: the nodes must share
  the output folder's file system (a shared-nothing mode returning frames through the object store is not
  built). Ray is an optional extra (``pip install 'simsensors[ray]'``), imported only here, on first use.
"""
from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

from .._optional import LazyModule
from ..render.variant import set_thread_count

__all__ = ["ExecutorError", "Executor", "LocalExecutor", "RayExecutor", "make_executor", "EXECUTORS",
           "worker_init"]

EXECUTORS = ("local", "ray")


class ExecutorError(RuntimeError):
    """An executor that cannot start (Ray not installed, no cluster at the address); one line."""


def _failed(error: str) -> dict:
    return {"status": "failed", "error": error}


_threads_set = None


def worker_init(threads: int, parent_pid: int | None = None) -> None:
    """Set up a worker process once: die with the driver (Linux), cap Dr.Jit's, OpenCV's and OpenMP's thread
    pools at ``threads``."""
    global _threads_set
    if parent_pid is not None and sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))    # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
        if os.getppid() != parent_pid:
            os._exit(1)
    if _threads_set == threads:
        return
    os.environ["OMP_NUM_THREADS"] = str(threads)
    import cv2  # deferred: OpenCV is heavy and only workers cap its pool

    cv2.setNumThreads(threads)
    set_thread_count(threads)
    _threads_set = threads


class Executor:
    """Runs units: :meth:`run` yields ``(index, result)`` as they finish."""

    name = "base"

    def __init__(self, workers: int | None = None):
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise ExecutorError(f"workers must be a whole number >= 1, got {workers!r}")
        self.workers = workers

    def describe(self) -> dict:
        return {"executor": self.name, "workers": self.workers}

    def start(self) -> None:
        """Get ready (import, connect) before the job writes anything; raises :class:`ExecutorError`."""

    def close(self) -> None:
        """Release what :meth:`start` took."""

    def run(self, fn, items: list):
        raise NotImplementedError


class LocalExecutor(Executor):
    name = "local"

    def __init__(self, workers: int | None = None, retries: int = 2):
        super().__init__(workers)
        self.workers = workers or (os.cpu_count() or 1)
        self.retries = retries

    def run(self, fn, items):
        cores = os.cpu_count() or 1
        threads = max(1, cores // self.workers)
        attempts = {i: 0 for i in range(len(items))}
        saved = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
        for k in saved:
            os.environ[k] = str(threads)      # inherited by the spawned workers before they import anything
        try:
            while attempts:
                ex = ProcessPoolExecutor(max_workers=min(self.workers, len(attempts)),
                                         mp_context=mp.get_context("spawn"), initializer=worker_init,
                                         initargs=(threads, os.getpid()))
                try:
                    futs = {ex.submit(fn, items[i]): i for i in sorted(attempts)}
                    for fut in as_completed(futs):
                        i = futs[fut]
                        try:
                            res = fut.result()
                        except BrokenProcessPool:
                            attempts[i] += 1        # a worker died: every unit not finished is run again
                            if attempts[i] > self.retries:
                                del attempts[i]
                                yield i, _failed(f"its worker process died {self.retries + 1} times")
                            continue
                        except Exception as e:  # noqa: BLE001 - the unit's function raised past its own handler
                            del attempts[i]
                            yield i, _failed(f"{type(e).__name__}: {e}")
                            continue
                        del attempts[i]
                        yield i, res
                except BaseException:
                    # interrupted (or the consumer stopped): stop the running units instead of waiting for them;
                    # what they finished is on disk, a rerun resumes
                    for proc in list((getattr(ex, "_processes", None) or {}).values()):
                        proc.terminate()
                    ex.shutdown(wait=False, cancel_futures=True)
                    raise
                ex.shutdown(wait=True)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


#: Ray, imported when the ray executor first runs (the optional ``ray`` extra; the project's pattern for optional
#: dependencies, :class:`simsensors._optional.LazyModule`)
_ray_module = LazyModule("ray", "pip install 'simsensors[ray]'")


def _ray():
    # read when Ray is first imported: Ray then takes the loopback address as this node's (127.0.0.1), never
    # another interface, unless the user's environment says otherwise
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    try:
        _ray_module.is_initialized           # the import, on first use
    except ImportError as e:
        raise ExecutorError(f"the ray executor needs Ray, an optional extra: pip install 'simsensors[ray]' "
                            f"({' '.join(str(e.__cause__ or e).split())})") from None
    return _ray_module


def _ray_task(fn, item, threads):
    worker_init(threads)
    return fn(item)


class RayExecutor(Executor):
    """Ray tasks. ``address``: ``None`` starts a one-machine Ray on 127.0.0.1 with ``workers`` CPUs (default
    ``os.cpu_count()``); ``"auto"`` or ``HOST:PORT`` joins a running cluster, where ``workers`` (if given)
    caps the units in flight. When Ray is already initialised in this process (a test's cluster), that
    connection is used and left open."""

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None, cpus_per_unit: int = 1,
                 max_retries: int = 3):
        super().__init__(workers)
        self.address = address
        self.cpus_per_unit = int(cpus_per_unit)
        self.max_retries = int(max_retries)
        self._ray = None
        self._started = False

    def describe(self) -> dict:
        return {**super().describe(), "address": self.address, "cpus_per_unit": self.cpus_per_unit,
                "max_retries": self.max_retries}

    def _connect(self, ray) -> bool:
        if ray.is_initialized():
            return False
        try:
            if self.address:
                ray.init(address=self.address, include_dashboard=False, log_to_driver=False,
                         configure_logging=False)
            else:
                ray.init(num_cpus=self.workers or os.cpu_count() or 1, include_dashboard=False,
                         log_to_driver=False, configure_logging=False, _node_ip_address="127.0.0.1")
        except Exception as e:  # noqa: BLE001 - Ray's start-up errors are of many types
            where = f"at {self.address}" if self.address else "on this machine"
            raise ExecutorError(f"cannot start or reach Ray {where}: {str(e).splitlines()[0] if str(e) else e}") \
                from None
        return True

    def start(self) -> None:
        if self._ray is None:
            ray = _ray()
            self._started = self._connect(ray)
            self._ray = ray

    def close(self) -> None:
        if self._ray is not None and self._started:
            self._ray.shutdown()
        self._ray, self._started = None, False

    def run(self, fn, items):
        self.start()
        ray = self._ray
        remote = ray.remote(num_cpus=self.cpus_per_unit, max_retries=self.max_retries)(_ray_task)
        limit = self.workers if (self.workers and self.address) else len(items)
        refs = {}
        queue = list(range(len(items)))
        try:
            while queue or refs:
                while queue and len(refs) < max(1, limit):
                    i = queue.pop(0)
                    refs[remote.remote(fn, items[i], self.cpus_per_unit)] = i
                done, _ = ray.wait(list(refs), num_returns=1)
                for r in done:
                    i = refs.pop(r)
                    try:
                        res = ray.get(r)
                    except Exception as e:  # noqa: BLE001 - a task lost after its retries, or an error in it
                        msg = str(e).strip().splitlines()
                        res = _failed(f"{type(e).__name__}: {msg[-1] if msg else ''}")
                    yield i, res
        except BaseException:
            for r in refs:
                ray.cancel(r, force=True)
            raise


def make_executor(name: str, workers: int | None = None, address: str | None = None) -> Executor:
    if name == "local":
        if address:
            raise ExecutorError("--address is for the ray executor")
        return LocalExecutor(workers)
    if name == "ray":
        return RayExecutor(workers, address=address)
    raise ExecutorError(f"unknown executor {name!r}; one of: {', '.join(EXECUTORS)}")
