"""Truth per surface: the faces of boards and boxes, each sphere, each pocket's floor and walls.

Every object lists its surfaces (:meth:`~simsensors.scene.objects.SceneObject.surfaces`, also in its truth as
``truth["surfaces"]``), each a dict in world coordinates:

* ``{"surface_id", "name", "kind": "plane", "normal", "point_m", "instance_id"}``: a planar face, ``normal``
  the unit outward normal, ``point_m`` a point of the face (its centre), with ``offset_m = normal . point_m``;
  ``half_size_m`` and ``axes`` bound it (the face is ``point_m + a u + b v`` for ``|a| <= half_size_m[0]``,
  ``|b| <= half_size_m[1]``, ``u, v = axes``);
* ``{"kind": "sphere", "centre_m", "radius_m", ...}``;
* ``{"kind": "cylinder", "point_m", "axis", "radius_m", "half_length_m", ...}`` (the holder's posts: their
  mesh is a 48-sided prism, within 0.2 % of the radius of this cylinder);
* ``{"kind": "mesh", ...}``: a free-form surface without an analytic description (the pedal, a mesh file).

``instance_id`` is the instance id of the pixels that show the surface (a part's own id for parts of composite
artefacts). Surface ids are ``1000 * instance_id + k`` (k = 1, 2, ... within the object), so ``surface_id //
1000`` is the pixel's instance id and an id reads at a glance; 0 is the background.

:func:`surface_ids` labels each pixel of a truth image: among the surfaces of the pixel's instance, the one
the pixel's truth point lies on (within :data:`ON_SURFACE_M` plus 1e-5 of its depth) with its truth normal
within 25 degrees of the surface's; a pixel on no analytic surface of its instance takes the instance's
``mesh`` surface if it has one, else 0.
"""
from __future__ import annotations

import numpy as np

from ..geometry import backproject

__all__ = ["SURFACE_STRIDE", "ON_SURFACE_M", "plane_surface", "box_surfaces", "surface_ids", "surface_table"]

#: surface_id = SURFACE_STRIDE * instance_id + k
SURFACE_STRIDE = 1000
#: how far from a surface a truth point may lie and still be on it: the prism error of a holder post
#: (r (1 - cos(pi / 48)) = 13 um for r = 6 mm) and float32 depth, with margin
ON_SURFACE_M = 5e-5
#: cos of the largest angle between a pixel's truth normal and the surface's normal (25 degrees: the normals of
#: a post's prism facets deviate 3.75 degrees from the cylinder's)
_MIN_COS = float(np.cos(np.radians(25.0)))


def plane_surface(k: int, instance_id: int, name: str, normal, point, axes=None, half_size=None) -> dict:
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    d = {"surface_id": SURFACE_STRIDE * int(instance_id) + int(k), "name": name, "kind": "plane",
         "normal": n.tolist(), "point_m": np.asarray(point, float).tolist(), "offset_m": float(n @ point),
         "instance_id": int(instance_id)}
    if axes is not None:
        d["axes"] = [np.asarray(a, float).tolist() for a in axes]
        d["half_size_m"] = [float(h) for h in half_size]
    return d


_BOX_FACES = (("-x", 0, -1), ("+x", 0, 1), ("-y", 1, -1), ("+y", 1, 1), ("-z", 2, -1), ("+z", 2, 1))


def box_surfaces(T_world_obj, centre_local, size, instance_id: int, first_k: int = 1, names: dict | None = None,
                 prefix: str = "") -> list[dict]:
    """The six faces of a box of full ``size`` centred at ``centre_local`` in the frame ``T_world_obj`` maps to
    the world; ``names`` renames faces (keys ``"-x"`` ... ``"+z"``)."""
    T = np.asarray(T_world_obj, float)
    R = T[:3, :3]
    c = np.asarray(centre_local, float)
    h = np.asarray(size, float) / 2.0
    out = []
    for j, (key, ax, sign) in enumerate(_BOX_FACES):
        nl = np.zeros(3)
        nl[ax] = sign
        pl = c + nl * h[ax]
        others = [a for a in range(3) if a != ax]
        axes = [R[:, a] for a in others]
        name = prefix + (names or {}).get(key, key)
        out.append(plane_surface(first_k + j, instance_id, name, R @ nl, R @ pl + T[:3, 3], axes,
                                 [h[a] for a in others]))
    return out


def _residual(s: dict, p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Distance of points ``p`` (N, 3) from surface ``s`` where their normals ``n`` agree with it, else inf."""
    kind = s["kind"]
    if kind == "plane":
        sn = np.asarray(s["normal"])
        r = np.abs(p @ sn - s["offset_m"])
        ok = n @ sn > _MIN_COS
        if "axes" in s:
            q = p - np.asarray(s["point_m"])
            for a, h in zip(s["axes"], s["half_size_m"]):
                ok &= np.abs(q @ np.asarray(a)) <= h + ON_SURFACE_M
    elif kind == "sphere":
        q = p - np.asarray(s["centre_m"])
        dist = np.linalg.norm(q, axis=1)
        r = np.abs(dist - s["radius_m"])
        ok = np.einsum("ij,ij->i", q, n) > _MIN_COS * np.maximum(dist, 1e-12)
    elif kind == "cylinder":
        a = np.asarray(s["axis"])
        q = p - np.asarray(s["point_m"])
        t = q @ a
        radial = q - t[:, None] * a
        dist = np.linalg.norm(radial, axis=1)
        r = np.abs(dist - s["radius_m"])
        ok = (np.abs(t) <= s["half_length_m"] + ON_SURFACE_M) & (
            np.einsum("ij,ij->i", radial, n) > _MIN_COS * np.maximum(dist, 1e-12))
    else:
        return np.full(len(p), np.inf)
    return np.where(ok, r, np.inf)


def surface_table(scene) -> dict:
    """{instance id of the pixels: [surfaces shown by them]} over the scene's objects."""
    table: dict = {}
    for o in scene.objects:
        for s in o.surfaces():
            table.setdefault(int(s["instance_id"]), []).append(s)
    return table


def surface_ids(scene, depth_m, normals_cam, instance_id, intrinsics, T_world_cam) -> np.ndarray:
    """(H, W) int32 surface ids of a truth image (see the module docstring): ``depth_m`` truth z-depth,
    ``normals_cam`` (H, W, 3) truth normals in the camera frame, ``instance_id`` (H, W)."""
    inst = np.asarray(instance_id)
    out = np.zeros(inst.shape, np.int32)
    if normals_cam is None:
        return out
    T = np.asarray(T_world_cam, float)
    table = surface_table(scene)
    for iid in np.unique(inst):
        iid = int(iid)
        surfs = table.get(iid, [])
        if iid == 0 or not surfs:
            continue
        sel = (inst == iid) & np.isfinite(depth_m)
        if not sel.any():
            continue
        p = backproject(np.where(sel, depth_m, np.nan), intrinsics, sel) @ T[:3, :3].T + T[:3, 3]
        n = np.asarray(normals_cam, float)[sel] @ T[:3, :3].T
        analytic = [s for s in surfs if s["kind"] != "mesh"]
        label = np.zeros(len(p), np.int32)
        if analytic:
            res = np.stack([_residual(s, p, n) for s in analytic])
            best = np.argmin(res, axis=0)
            tol = ON_SURFACE_M + 1e-5 * np.asarray(depth_m)[sel]
            hit = res[best, np.arange(len(p))] <= tol
            ids = np.array([s["surface_id"] for s in analytic], np.int32)
            label[hit] = ids[best[hit]]
        rest = [s for s in surfs if s["kind"] == "mesh"]
        if rest:
            label[label == 0] = rest[0]["surface_id"]
        out[sel] = label
    return out
