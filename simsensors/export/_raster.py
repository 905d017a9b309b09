"""The silhouette of a triangle mesh through a pinhole camera, for the exporters (NumPy only): which pixel centres
the projected mesh covers.

A pixel is covered when its centre (integer image coordinates ``(u, v)``, OpenCV's convention,
docs/conventions.md) lies inside or on the edge of a projected triangle, the rule the renderer's truth follows
(one sample exactly at each pixel centre). Each triangle is cut into one span of pixel centres per image row
it crosses, and the spans are summed into the image through a running sum along each row, so the cost grows
with the triangles' heights in rows, not their areas (a wall seen whole costs a few thousand spans). Triangles
are clipped at ``z = NEAR_M`` in front of the camera, so a mesh around or behind the camera is drawn correctly."""
from __future__ import annotations

import numpy as np

__all__ = ["silhouette", "NEAR_M"]

#: the near clipping plane (metres in front of the optical centre)
NEAR_M = 1e-4
_EPS = 1e-9               # pixel centres this close to an edge count as on it (inside)


def _clip_near(tri: np.ndarray, near: float) -> list[np.ndarray]:
    """The part of one camera-frame triangle (3, 3) with ``z >= near``, as 0, 1 or 2 triangles."""
    poly = []
    for k in range(3):
        a, b = tri[k], tri[(k + 1) % 3]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            poly.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            poly.append(a + t * (b - a))
    return [np.array([poly[0], poly[i], poly[i + 1]]) for i in range(1, len(poly) - 1)]


def silhouette(vertices_cam: np.ndarray, faces: np.ndarray, K, width: int, height: int, *,
               offset=(0, 0)) -> np.ndarray:
    """``(height, width)`` bool: the pixels whose centres the mesh ``(vertices_cam (V, 3) metres in the camera
    frame, faces (F, 3))`` covers, where pixel ``(u, v)`` sees image point ``(u - offset[0], v - offset[1])`` of
    the pinhole ``K`` (fx, fy, cx, cy: an :class:`~simsensors.scene.camera.Intrinsics`); ``offset`` lets the
    canvas extend beyond the image (BOP's silhouettes of truncated objects)."""
    V = np.asarray(vertices_cam, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    tri = V[F] if len(F) else np.zeros((0, 3, 3))
    z = tri[:, :, 2]
    keep = z.min(axis=1) >= NEAR_M
    partial = ~keep & (z.max(axis=1) >= NEAR_M)
    extra = [t for i in np.flatnonzero(partial) for t in _clip_near(tri[i], NEAR_M)]
    tri = np.concatenate([tri[keep], np.asarray(extra).reshape(-1, 3, 3)], axis=0)
    iz = 1.0 / tri[:, :, 2]
    u = float(K.fx) * tri[:, :, 0] * iz + float(K.cx) + offset[0]
    v = float(K.fy) * tri[:, :, 1] * iz + float(K.cy) + offset[1]
    area = (u[:, 1] - u[:, 0]) * (v[:, 2] - v[:, 0]) - (u[:, 2] - u[:, 0]) * (v[:, 1] - v[:, 0])
    r0 = np.maximum(np.ceil(v.min(axis=1) - _EPS), 0)
    r1 = np.minimum(np.floor(v.max(axis=1) + _EPS), height - 1)
    ok = (np.abs(area) > 1e-12) & (r0 <= r1) & (u.max(axis=1) >= -_EPS) & (u.min(axis=1) <= width - 1 + _EPS)
    idx = np.flatnonzero(ok)
    r0, r1 = r0[idx].astype(np.int64), r1[idx].astype(np.int64)
    rows = r1 - r0 + 1
    t = np.repeat(idx, rows)                                     # one (triangle, row) pair per row crossed
    row = np.repeat(r0, rows) + (np.arange(int(rows.sum())) - np.repeat(np.cumsum(rows) - rows, rows))
    y = row.astype(np.float64)
    lo = np.full(len(t), np.inf)
    hi = np.full(len(t), -np.inf)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        ua, ub, va, vb = u[t, a], u[t, b], v[t, a], v[t, b]
        dv = vb - va
        flat = np.abs(dv) < 1e-12
        on = (y >= np.minimum(va, vb) - _EPS) & (y <= np.maximum(va, vb) + _EPS)
        s = np.clip(np.where(flat, 0.0, (y - va) / np.where(flat, 1.0, dv)), 0.0, 1.0)
        x = ua + s * (ub - ua)
        lo = np.where(on, np.minimum(lo, np.where(flat, np.minimum(ua, ub), x)), lo)
        hi = np.where(on, np.maximum(hi, np.where(flat, np.maximum(ua, ub), x)), hi)
    found = np.isfinite(lo) & np.isfinite(hi)
    c0 = np.ceil(np.clip(np.where(found, lo, 1.0), -1.0, width) - _EPS).astype(np.int64)
    c1 = np.floor(np.clip(np.where(found, hi, 0.0), -1.0, width) + _EPS).astype(np.int64)
    c0, c1 = np.maximum(c0, 0), np.minimum(c1, width - 1)
    span = found & (c0 <= c1)
    diff = np.zeros((height, width + 1), np.int32)
    np.add.at(diff, (row[span], c0[span]), 1)
    np.add.at(diff, (row[span], c1[span] + 1), -1)
    return np.cumsum(diff[:, :width], axis=1) > 0
