"""Mesh files of the ``mesh`` object kind: read with bounded memory, then checked before anything renders.

trimesh reads the file (PLY, OBJ, STL, OFF, GLB/GLTF), plain or compressed: ``.bz2``, ``.gz`` or ``.xz`` around
one mesh file (``pedal.ply.bz2``), or a ``.zip`` or ``.tar.gz`` archive (trimesh's archive loaders; its
``.tar.bz2`` loader finds no mesh). Before trimesh sees it, a plain file's size, or a compressed file's expanded
size, must stay within :data:`MAX_MESH_FILE_BYTES`; the expanded size is measured by streaming decompression that
stops at that budget, so a small file that expands to gigabytes is refused after reading the budget, never
unpacked whole.
The mesh it holds must have finite vertices, faces that index them and at least one triangle of non-zero area;
scaled and posed, every vertex must lie within the renderer's coordinate cap (checked by
:class:`~simsensors.scene.objects.Mesh`). Each problem is a :class:`~simsensors.scene.errors.FieldError`
naming the mesh file and the field (the scene loader adds the scene file and the object).
"""
from __future__ import annotations

import bz2
import gzip
import io
import lzma
import tarfile
import zipfile
import zlib
from pathlib import Path

import numpy as np

from .._optional import trimesh
from ..geometry import MAX_COORDINATE_M
from .errors import FieldError
from .fields import MIN_LENGTH_M

__all__ = ["MAX_MESH_FILE_BYTES", "MIN_TRIANGLE_AREA_M2", "read_mesh_file", "check_mesh"]

#: the largest mesh file, in bytes (a compressed file: its expanded size): 256 MiB is about 10 million triangles
#: of binary PLY (12 bytes a vertex, 13 a face; the pedal's reference mesh is 77 kB), whose float64 / int64 copies
#: in trimesh and float32 copies and BVH in Mitsuba stay within a few GB; a 2 kB ``.ply.bz2`` that expanded to
#: 3 GB ran until the machine's memory limit
MAX_MESH_FILE_BYTES = 256 * 2 ** 20
#: the smallest triangle area (m^2) that counts as a surface: a square of :data:`MIN_LENGTH_M` (1 um) a side, the
#: smallest length a scene may hold
MIN_TRIANGLE_AREA_M2 = MIN_LENGTH_M ** 2

_CHUNK = 2 ** 20                                   # bytes per streaming read
_STREAMS = {".bz2": bz2.open, ".gz": gzip.open, ".xz": lzma.open}   # one compressed mesh file
_ARCHIVES = (".zip", ".tar.gz")                   # archives, read by trimesh's own loaders
_DECOMPRESS_ERRORS = (OSError, EOFError, lzma.LZMAError, zlib.error, zipfile.BadZipFile, tarfile.TarError,
                      NotImplementedError, RuntimeError, ValueError)


def _mib(n: float) -> str:
    return f"{n / 2 ** 20:.1f} MiB" if n >= 2 ** 20 else f"{n / 2 ** 10:.1f} KiB"


class _Budget:
    """Counts decompressed bytes; refuses past :data:`MAX_MESH_FILE_BYTES` naming the file."""

    def __init__(self, path):
        self.path, self.n = path, 0

    def add(self, k: int) -> None:
        self.n += k
        if self.n > MAX_MESH_FILE_BYTES:
            raise FieldError(f"mesh file {self.path} expands to more than {_mib(MAX_MESH_FILE_BYTES)} (the most a "
                             f"mesh file may hold; read as a stream and stopped there)", "path")

    def drain(self, f, keep: io.BytesIO | None = None) -> None:
        """Read ``f`` to its end in chunks, counting (and keeping, into ``keep``) what it gives."""
        while True:
            chunk = f.read(_CHUNK)
            if not chunk:
                return
            self.add(len(chunk))
            if keep is not None:
                keep.write(chunk)


def _kind(name: str) -> tuple[str, str]:
    """``("archive" | "stream" | "plain", suffix)`` of a lower-case file name."""
    for s in _ARCHIVES:
        if name.endswith(s):
            return "archive", s
    for s in _STREAMS:
        if name.endswith(s):
            return "stream", s
    return "plain", ""


def read_mesh_file(path) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (V, 3) float64, faces (F, 3) int64)`` of the mesh file ``path`` as stored (unscaled).

    Raises :class:`FieldError` (field ``path``) for a missing, oversized, undecompressable or unreadable file and
    for contents :func:`mesh_content_problem` refuses.
    """
    p = Path(path)
    if not p.is_file():
        raise FieldError(f"mesh file not found: {path}", "path")
    kind, suffix = _kind(p.name.lower())
    size = p.stat().st_size
    if size > MAX_MESH_FILE_BYTES:
        raise FieldError(f"mesh file {path} is {_mib(size)}, more than the {_mib(MAX_MESH_FILE_BYTES)} a mesh file "
                         f"may hold", "path")
    budget = _Budget(path)
    source, file_type = p, None
    try:
        if kind == "stream":
            inner = Path(p.name[:-len(suffix)]).suffix.lstrip(".").lower()
            if not inner:
                raise FieldError(f"mesh file {path}: no mesh format named inside the {suffix} file (name it like "
                                 f"'part.ply{suffix}')", "path")
            buf = io.BytesIO()
            with _STREAMS[suffix](p, "rb") as f:
                budget.drain(f, buf)
            buf.seek(0)
            source, file_type = buf, inner
        elif kind == "archive" and suffix == ".zip":
            with zipfile.ZipFile(p) as z:
                infos = [i for i in z.infolist() if not i.is_dir()]
                budget.add(0 if sum(i.file_size for i in infos) <= MAX_MESH_FILE_BYTES
                           else MAX_MESH_FILE_BYTES + 1)            # the sizes the archive declares, first
                for info in infos:
                    with z.open(info) as f:
                        budget.drain(f)
        elif kind == "archive":
            with _STREAMS[suffix[len(".tar"):]](p, "rb") as f:      # the whole tar stream, headers included
                budget.drain(f)
    except FieldError:
        raise
    except _DECOMPRESS_ERRORS as e:
        raise FieldError(f"mesh file {path} does not decompress: {e}", "path") from None
    try:
        m = trimesh.load(source, file_type=file_type, force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds
        raise FieldError(f"mesh file {path} does not load: {e}", "path") from None
    if not hasattr(m, "faces") or len(m.faces) == 0:
        raise FieldError(f"mesh file {path} has no triangles", "path")
    try:
        v = np.asarray(m.vertices, dtype=np.float64)
        f = np.asarray(m.faces)
    except (ValueError, TypeError) as e:
        raise FieldError(f"mesh file {path} does not load: {e}", "path") from None
    why = mesh_content_problem(v, f)
    if why:
        raise FieldError(f"mesh file {path}: {why}", "path")
    return v, f.astype(np.int64, copy=False)


def _first(mask: np.ndarray) -> tuple[int, int]:
    """(first index where ``mask`` holds, how many do)."""
    idx = np.flatnonzero(mask)
    return int(idx[0]), int(idx.size)


def mesh_content_problem(v: np.ndarray, f: np.ndarray) -> str | None:
    """What is wrong with vertices ``v`` and faces ``f`` as stored, or None: shapes, finite vertices, integer
    face indices in range (a NaN vertex or an index past the end rendered an empty frame without a word)."""
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        return f"expected vertices of 3 coordinates, got an array of shape {v.shape}"
    if f.ndim != 2 or f.shape[1] != 3 or f.dtype.kind not in "iu":
        return f"expected triangles of 3 integer vertex indices, got an array of shape {f.shape} ({f.dtype})"
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        i, k = _first(bad)
        return (f"vertex {i} is {v[i].tolist()} (not finite; {k} of the {len(v)} vertices are NaN or "
                f"infinite)")
    out = ((f < 0) | (f >= len(v))).any(axis=1)
    if out.any():
        j, k = _first(out)
        return (f"face {j} refers to vertices {f[j].tolist()}, but the file has {len(v)} vertices (indices 0 to "
                f"{len(v) - 1}; {k} of the {len(f)} faces are out of range)")
    return None


def _max_triangle_area(v: np.ndarray, f: np.ndarray) -> float:
    best = 0.0
    for s in range(0, len(f), 2 ** 20):                     # in blocks: a few hundred MB at most
        t = v[f[s:s + 2 ** 20]]
        with np.errstate(over="ignore", invalid="ignore"):
            a = np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
        a = a[np.isfinite(a)]
        if a.size:
            best = max(best, 0.5 * float(a.max()))
    return best


def check_mesh(path, v: np.ndarray, f: np.ndarray, scale: float, T_world_obj: np.ndarray) -> None:
    """Refuse a mesh whose vertices ``v`` (as stored) scaled by ``scale`` and posed by ``T_world_obj`` leave the
    renderer's coordinate cap (+-:data:`~simsensors.geometry.MAX_COORDINATE_M` m on every axis; a ``scale``
    got round the cap on the scene's lengths), or whose triangles all have (nearly) zero area. A
    :class:`FieldError` names ``scale``, ``position_m`` or ``path`` (the file's own content)."""
    cap = MAX_COORDINATE_M
    raw_reach = float(np.max(np.abs(v)))
    with np.errstate(over="ignore", invalid="ignore"):
        vs = v * scale
        reach = float(np.max(np.abs(vs)))
    if not np.isfinite(reach) or reach > cap:
        if raw_reach > cap and scale >= 1:
            raise FieldError(f"mesh file {path}: its vertices reach {raw_reach:.6g} m, beyond the +-{cap:g} m the "
                             f"renderer holds (float32)", "path")
        raise FieldError(f"scale {scale:g} takes the vertices of mesh file {path} (reaching {raw_reach:.4g} as "
                         f"stored) to {reach:.6g} m, beyond the +-{cap:g} m the renderer holds (float32)", "scale")
    posed = vs @ np.asarray(T_world_obj)[:3, :3].T + np.asarray(T_world_obj)[:3, 3]
    world = float(np.max(np.abs(posed)))
    if world > cap:
        raise FieldError(f"posed there, mesh file {path} (scale {scale:g}) reaches {world:.6g} m, beyond the "
                         f"+-{cap:g} m the renderer holds (float32)", "position_m")
    if _max_triangle_area(vs, f) < MIN_TRIANGLE_AREA_M2:
        if _max_triangle_area(v, f) == 0.0:
            raise FieldError(f"mesh file {path}: all of its {len(f)} triangles are degenerate (zero area: "
                             f"collinear or repeated vertices)", "path")
        raise FieldError(f"scale {scale:g} leaves no triangle of mesh file {path} with an area of at least "
                         f"{MIN_TRIANGLE_AREA_M2:g} m^2", "scale")
