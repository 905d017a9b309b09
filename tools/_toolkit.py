"""Plumbing shared by the scripts in ``tools/``: the output directory, threads, tables.

Every tool writes only under the ``--out`` directory the user names. The directory may be new or already
hold files of an earlier run of the same tool; a tool never overwrites a file it did not create: it records
what it wrote in ``.tools_manifest.json`` there and refuses (before any work) when a file it would write
exists and is not recorded as its own.
"""
from __future__ import annotations

import csv
import functools
import io
import json
import os
from pathlib import Path

from simsensors._files import json_default

MANIFEST = ".tools_manifest.json"


class OutDir:
    """The ``--out`` directory of one tool run."""

    def __init__(self, path, tool: str):
        self.path, self.tool = Path(path), tool
        if self.path.exists() and not self.path.is_dir():
            raise SystemExit(f"{tool}: --out {self.path} exists and is not a directory")
        self._own = self._read_manifest()

    def _read_manifest(self) -> dict:
        m = self.path / MANIFEST
        if not m.is_file():
            return {}
        try:
            data = json.loads(m.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise SystemExit(f"{self.tool}: {m} is not a manifest this tool can read; choose a fresh --out") from None
        return data if isinstance(data, dict) else {}

    def check(self, *names: str) -> None:
        """Refuse now if any of ``names`` exists under the directory and was not written by this tool."""
        for n in names:
            f = self.path / n
            if f.exists() and self._own.get(n) != self.tool:
                raise SystemExit(f"{self.tool}: {f} exists and was not written by this tool; "
                                 f"choose a fresh --out directory")

    def _commit(self, name: str, data: bytes) -> Path:
        self.check(name)
        self.path.mkdir(parents=True, exist_ok=True)
        f = self.path / name
        tmp = f.with_name(f.name + ".tmp")
        tmp.write_bytes(data)
        os.replace(tmp, f)
        self._own[name] = self.tool
        m = self.path / MANIFEST
        mt = m.with_name(m.name + ".tmp")
        mt.write_text(json.dumps(self._own, indent=1, sort_keys=True), encoding="utf-8")
        os.replace(mt, m)
        return f

    def write_text(self, name: str, text: str) -> Path:
        return self._commit(name, text.encode("utf-8"))

    def write_json(self, name: str, obj) -> Path:
        text = json.dumps(obj, indent=1, default=functools.partial(json_default, as_text=True))
        return self.write_text(name, text + "\n")

    def write_csv(self, name: str, rows: list[dict], fields: list[str] | None = None) -> Path:
        fields = fields or (list(rows[0]) if rows else [])
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
        return self.write_text(name, buf.getvalue())

    def write_png(self, name: str, image) -> Path:
        import cv2
        ok, buf = cv2.imencode(".png", image)
        if not ok:
            raise RuntimeError(f"could not encode {name}")
        return self._commit(name, buf.tobytes())


def parse_params(items) -> dict:
    """``KEY=VALUE`` strings (VALUE as JSON, else the text) -> ``{KEY: value}``, as ``simsensors --param``; a
    string without ``=`` or without a key is a SystemExit naming it."""
    out = {}
    for kv in items:
        k, eq, v = kv.partition("=")
        if not eq or not k.strip():
            raise SystemExit(f"--param expects KEY=VALUE, got {kv!r}")
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def set_threads(n: int) -> None:
    """``n`` renderer threads and one OpenCV thread (the tools' matching is single-threaded like the study's)."""
    import cv2

    from simsensors.render.variant import set_thread_count
    cv2.setNumThreads(1)
    set_thread_count(int(n))


def add_common(ap, out_required: bool = True) -> None:
    """``--out`` and ``--threads``; ``--quick`` is each tool's own (its meaning is the tool's)."""
    ap.add_argument("--out", type=Path, required=out_required, default=None,
                    help="directory for the results (new, or one this tool wrote before); "
                         "files of anything else there are never overwritten")
    ap.add_argument("--threads", type=int, default=2, help="renderer threads (default 2)")
