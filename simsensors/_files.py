"""File helpers shared by the dataset writer, the demo and the study applications: atomic writes, the one JSON
encoder hook for NumPy values, and what keeps a run from losing anybody's files: output paths checked before
anything is created (:func:`missing_dirs`), format markers (:func:`read_json_object`), the one-writer lock of an
output directory (:func:`output_lock`) and signals turned into interrupts whose clean-up runs whole
(:func:`signals_as_interrupt`, :func:`interrupts_deferred`). Standard library, NumPy and filelock only (every
layer may use it)."""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from filelock import FileLock, Timeout

__all__ = ["atomic_write_bytes", "atomic_write_text", "json_default", "OutputError", "OutputInUseError",
           "missing_dirs", "visible_entries", "read_json_object", "LOCK_FILE", "LOCK_INFO_FILE", "OutputLock",
           "output_lock", "Interrupted", "INTERRUPT_SIGNALS", "signals_as_interrupt", "restore_signals",
           "interrupts_deferred"]


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename, so a reader never
    sees half a file; a failed write leaves no temporary file behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path: Path, text: str) -> None:
    """:func:`atomic_write_bytes` of UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))


def json_default(o, *, as_text: bool = False):
    """The one ``json.dumps(..., default=...)`` hook of the package: NumPy arrays as lists, NumPy scalars as
    Python numbers, paths as strings. Anything else is a ``TypeError`` (a value nobody meant to write is a bug,
    not a string), unless ``as_text``: then its ``str()`` (for descriptive records such as a resolved scene,
    ``functools.partial(json_default, as_text=True)``)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    if as_text:
        return str(o)
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


# --------------------------------------------------------------------------- output directories


class OutputError(ValueError):
    """An output path that cannot be one, or an output directory this run may not write (it holds something
    else, or another run writes there). The message says why; nothing was created or changed."""


class OutputInUseError(OutputError):
    """Another simsensors run holds the output directory's lock (:class:`OutputLock`)."""


# Linux's limits (<linux/limits.h>: NAME_MAX 255 bytes per name, PATH_MAX 4096 bytes with the final NUL), used
# where os.pathconf cannot tell
_NAME_MAX, _PATH_MAX = 255, 4096


def _pathconf(path: Path, name: str, default: int) -> int:
    try:
        value = os.pathconf(path, name)
    except (OSError, ValueError, AttributeError):
        return default
    return value if value and value > 0 else default


def missing_dirs(out) -> tuple[list, Path | None]:
    """The directories a write into ``out`` would create (``out`` and its missing parents, deepest first), and
    the first existing ancestor (or ``out`` itself) that is a file, which would make that fail (None if none).
    One place for the output-path check of datasets, studies and the demo. A path the file system cannot hold
    (a name longer than its ``NAME_MAX``, the whole longer than ``PATH_MAX``, a NUL byte) raises
    :class:`OutputError` naming the limit."""
    text = os.fspath(out)
    if "\0" in text:
        raise OutputError(f"--out {text!r} contains a NUL byte, which no file name can hold")
    out = Path(out)
    absolute = Path(os.path.abspath(out))
    existing = next((d for d in (absolute, *absolute.parents) if _exists(d)), Path(absolute.anchor or "/"))
    name_max = _pathconf(existing, "PC_NAME_MAX", _NAME_MAX)
    path_max = _pathconf(existing, "PC_PATH_MAX", _PATH_MAX)
    for part in absolute.parts[1:]:
        n = len(os.fsencode(part))
        if n > name_max:
            short = part if len(part) <= 40 else f"{part[:20]}...{part[-12:]}"
            raise OutputError(f"--out {short!r}: a name of {n} bytes, the file system allows {name_max} "
                              f"(NAME_MAX); choose a shorter name")
    n = len(os.fsencode(str(absolute)))
    if n >= path_max:
        raise OutputError(f"--out is a path of {n} bytes, the file system allows {path_max - 1} (PATH_MAX); "
                          f"choose a shorter path")
    missing = []
    for d in (out, *out.parents):
        if _exists(d):
            return missing, (None if d.is_dir() else d)
        missing.append(d)
    return missing, None


def remove_empty_dirs(dirs) -> None:
    """Remove ``dirs`` (deepest first), each only if it is still empty: directories this run created."""
    for d in dirs:
        try:
            d.rmdir()
        except OSError:
            pass


def create_and_lock(out, purpose: str, what: str) -> tuple[list, "OutputLock"]:
    """Create ``out`` and its missing parents and take its :class:`OutputLock`: returns (the directories this run
    created, deepest first; the held lock). On a failure it removes what it created and raises
    :class:`OutputError` (``what``: how the message starts, e.g. ``"cannot write the dataset to DIR"``). The one
    place where datasets, studies and the demo make their output directory."""
    made = []
    try:
        for d in reversed(missing_dirs(out)[0]):
            try:
                d.mkdir()
            except FileExistsError:          # made meanwhile by someone else: not this run's
                continue
            made.insert(0, d)
    except OSError as e:
        remove_empty_dirs(made)
        raise OutputError(f"{what}: {e.strerror or e}") from None
    lock = OutputLock(out, purpose)
    try:
        lock.acquire()
    except OutputError:
        remove_empty_dirs(made)
        raise
    return made, lock


def _exists(p: Path) -> bool:
    try:
        return p.exists()
    except OSError:          # e.g. ENAMETOOLONG, EACCES on a parent: treated as absent, the write then says why
        return False


def visible_entries(directory) -> list[Path]:
    """The entries of ``directory`` whose names do not start with a dot. A directory without any counts as
    empty for an output (``.DS_Store``, an editor's or simsensors' own hidden files aside)."""
    return [p for p in Path(directory).iterdir() if not p.name.startswith(".")]


def read_json_object(path) -> dict | None:
    """The JSON object in ``path``, or None when there is no such file or it is unreadable, not JSON, or JSON
    of another shape (a list, a number). How simsensors reads a format marker: a directory is its output only
    where this gives a dict whose ``"format"`` it wrote."""
    try:
        obj = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return obj if isinstance(obj, dict) else None


LOCK_FILE = ".simsensors.lock"
LOCK_INFO_FILE = ".simsensors.lock.json"


class OutputLock:
    """The exclusive lock of one output directory, so one simsensors run writes there at a time.

    ``DIR/.simsensors.lock`` is locked with ``flock`` (:class:`filelock.FileLock`, timeout 0: a second run
    fails at once with :class:`OutputInUseError` naming the holder); ``DIR/.simsensors.lock.json``, written
    while the lock is held, says who holds it (pid, host, start time, purpose) and is removed on release. The
    kernel releases an ``flock`` when its process dies, so a lock left by a killed run is no obstacle: the next
    run acquires it and finds the dead run's info file as :attr:`previous` (with what it was writing when it
    died, :meth:`update` ``writing=``), then overwrites it. ``directory`` must exist: take the lock only in a
    directory this run may write (new, empty or carrying the run's format marker), so a refused run creates
    nothing."""

    def __init__(self, directory, purpose: str):
        self.directory = Path(directory)
        self.purpose = str(purpose)
        self.path = self.directory / LOCK_FILE
        self.info_path = self.directory / LOCK_INFO_FILE
        self.created_lock_file = False
        self.previous: dict | None = None
        self.info: dict = {}
        self._lock = None

    def holder(self) -> str:
        """The holder as its info file describes it (pid, host, start time)."""
        info = read_json_object(self.info_path)
        if not info:
            return "a run whose pid is not recorded yet"
        return (f"{info.get('purpose', 'a run')}, pid {info.get('pid', '?')} on {info.get('host', '?')}, "
                f"started {info.get('started', '?')}")

    def acquire(self) -> OutputLock:
        existed = self.path.exists()
        lock = FileLock(str(self.path), timeout=0)       # timeout 0: one try, no waiting
        try:
            lock.acquire()
        except Timeout:
            raise OutputInUseError(f"{self.directory} is in use by another simsensors run ({self.holder()}); "
                                   f"wait for it to end or choose another --out") from None
        except OSError as e:
            raise OutputError(f"cannot lock {self.directory}: {e.strerror or e}") from None
        self._lock = lock
        self.created_lock_file = not existed
        try:
            # an info file while the lock was free is what a killed holder left behind
            self.previous = read_json_object(self.info_path)
            self.info = {"pid": os.getpid(), "host": socket.gethostname(), "purpose": self.purpose,
                         "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
            self._write_info()
        except BaseException as e:
            self.release(remove_lock_file=True)
            if isinstance(e, OSError):
                raise OutputError(f"cannot write to {self.directory}: {e.strerror or e}") from None
            raise
        return self

    def remove_leftovers(self, within=".") -> None:
        """Remove what a killed holder was writing when it died, as its info file (:attr:`previous`) records
        it (``writing``, paths relative to the directory): hidden temporary directories directly inside
        ``within`` (relative to the directory), and nothing else."""
        writing = (self.previous or {}).get("writing")
        if not isinstance(writing, list):
            return
        parent = Path(os.path.normpath(self.directory / within))
        for rel in writing:
            if not isinstance(rel, str) or not rel or "\0" in rel:
                continue
            p = Path(os.path.normpath(self.directory / rel))
            if p.parent != parent or not p.name.startswith(".") or p.name in (".", ".."):
                continue
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)

    def update(self, **fields) -> None:
        """Add ``fields`` to the info file (e.g. ``writing=[paths]``: what a killed run leaves half-written)."""
        self.info.update(fields)
        self._write_info()

    def _write_info(self) -> None:
        tmp = self.info_path.with_name(f"{LOCK_INFO_FILE}.tmp")      # only the lock's holder writes it
        try:
            tmp.write_text(json.dumps(self.info, default=json_default), encoding="utf-8")
            os.replace(tmp, self.info_path)
        except BaseException:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass
            raise

    def release(self, *, remove_lock_file: bool = False) -> None:
        """Remove the info file and release the lock; with ``remove_lock_file`` also remove the lock file if
        this run created it (a run that leaves nothing behind), before the lock is released."""
        if self._lock is None:
            return
        try:
            for p in (self.info_path, self.path if remove_lock_file and self.created_lock_file else None):
                if p is not None:
                    try:
                        p.unlink(missing_ok=True)
                    except OSError:
                        pass
        finally:
            lock, self._lock = self._lock, None
            lock.release()

    @property
    def held(self) -> bool:
        return self._lock is not None

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def output_lock(directory, purpose: str) -> OutputLock:
    """``with output_lock(DIR, "render") as lock:`` holds :class:`OutputLock` of ``DIR`` for the block."""
    return OutputLock(directory, purpose)


# --------------------------------------------------------------------------- signals


class Interrupted(KeyboardInterrupt):
    """The KeyboardInterrupt a signal turned into an interrupt raises (:func:`signals_as_interrupt`);
    ``signum`` is the signal."""

    def __init__(self, signum: int):
        super().__init__(f"signal {signal.Signals(signum).name}")
        self.signum = int(signum)


#: the signals that stop a run as Ctrl-C does: SIGINT, SIGTERM (``kill``, a batch system's stop), SIGHUP (the
#: terminal closed)
INTERRUPT_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))

_DEFERRED = {"depth": 0, "pending": None}


def _interrupt(signum, frame):
    if _DEFERRED["depth"]:
        _DEFERRED["pending"] = _DEFERRED["pending"] or signum
        return
    raise Interrupted(signum)


def signals_as_interrupt(signals=INTERRUPT_SIGNALS) -> dict | None:
    """In the main thread: have each of ``signals`` raise :class:`Interrupted` (a KeyboardInterrupt), so that
    ``kill`` or a closed terminal stops a run as Ctrl-C does and its clean-up runs. A signal that is ignored
    (``nohup`` ignores SIGHUP, a shell's background job SIGINT) or has a handler of someone else's stays as it
    is. Returns the previous handlers for :func:`restore_signals`, or None where handlers cannot be set."""
    if threading.current_thread() is not threading.main_thread():
        return None
    previous = {}
    for s in signals:
        current = signal.getsignal(s)
        if current in (signal.SIG_DFL, signal.default_int_handler, _interrupt):
            previous[s] = signal.signal(s, _interrupt)
    return previous


def restore_signals(previous) -> None:
    """Undo :func:`signals_as_interrupt`."""
    for s, handler in (previous or {}).items():
        signal.signal(s, signal.SIG_DFL if handler is None else handler)


@contextmanager
def interrupts_deferred():
    """Within the block, a signal turned into an interrupt (:func:`signals_as_interrupt`) waits until the block
    ends, so a clean-up or a lock release runs whole; it is raised then, unless the block itself fails (the run
    is stopping anyway)."""
    _DEFERRED["depth"] += 1
    try:
        yield
    except BaseException:
        _DEFERRED["depth"] -= 1
        if not _DEFERRED["depth"]:
            _DEFERRED["pending"] = None
        raise
    _DEFERRED["depth"] -= 1
    if not _DEFERRED["depth"] and _DEFERRED["pending"] is not None:
        signum, _DEFERRED["pending"] = _DEFERRED["pending"], None
        raise Interrupted(signum)
