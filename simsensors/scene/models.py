"""Triangle meshes of scene objects: the geometry the renderer draws, as files other tools can read.

:func:`primitives_mesh` turns render primitives into triangles in the world frame (boxes as their 12
triangles, meshes as they are, analytic spheres tessellated); :func:`object_model` gives one object's mesh in
its own model frame (``T_world_model`` maps it to the world), which is what a dataset's ``models/`` folder
holds and what BOP-style model-to-camera poses refer to. Only a sphere's mesh is an approximation of what is
rendered (the renderer intersects the exact sphere; its truth is ``centre_m`` and ``radius_m``).
"""
from __future__ import annotations

import numpy as np

from .._optional import open3d as o3d

__all__ = ["primitives_mesh", "object_model", "SPHERE_RESOLUTION"]

#: tessellation of analytic spheres (Open3D ``create_sphere`` resolution): 40 gives 3 120 triangles, a chord
#: error of r (1 - cos(pi / 40)) = 0.3 % of the radius
SPHERE_RESOLUTION = 40


def _unit_box():
    v = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)])
    # outward-wound triangles of the cube [-1, 1]^3 (vertex index = 4 x + 2 y + z over {0, 1})
    f = np.array([
        [0, 1, 3], [0, 3, 2],  # x = -1
        [4, 6, 7], [4, 7, 5],  # x = +1
        [0, 4, 5], [0, 5, 1],  # y = -1
        [2, 3, 7], [2, 7, 6],  # y = +1
        [0, 2, 6], [0, 6, 4],  # z = -1
        [1, 5, 7], [1, 7, 3],  # z = +1
    ])
    return v, f


def primitives_mesh(primitives, sphere_resolution: int = SPHERE_RESOLUTION):
    """Triangles of render primitives, world frame.

    Parameters
    ----------
    primitives : iterable of :class:`~simsensors.scene.objects.Primitive`
    sphere_resolution : int
        Tessellation of analytic spheres (Open3D ``create_sphere`` resolution).

    Returns
    -------
    vertices : (V, 3) float64, metres
    faces : (F, 3) int64
    face_instance : (F,) int64
        Instance id of the primitive each triangle comes from.
    """
    vs, fs, ids = [], [], []
    n = 0
    for p in primitives:
        if p.shape == "box":
            v, f = _unit_box()
            v = v @ p.to_world[:3, :3].T + p.to_world[:3, 3]
        elif p.shape == "mesh":
            v = np.asarray(p.vertices_m, dtype=np.float64) @ p.to_world[:3, :3].T + p.to_world[:3, 3]
            f = np.asarray(p.faces, dtype=np.int64)
        elif p.shape == "sphere":
            s = o3d.geometry.TriangleMesh.create_sphere(radius=float(p.radius_m), resolution=sphere_resolution)
            v = np.asarray(s.vertices) + np.asarray(p.centre_m, dtype=np.float64)
            f = np.asarray(s.triangles, dtype=np.int64)
        else:
            raise ValueError(f"unknown primitive shape {p.shape!r}")
        vs.append(v)
        fs.append(f + n)
        ids.append(np.full(f.shape[0], int(p.instance_id), dtype=np.int64))
        n += v.shape[0]
    if not vs:
        raise ValueError("no primitives given")
    return np.concatenate(vs), np.concatenate(fs), np.concatenate(ids)


def object_model(obj) -> dict:
    """One scene object's mesh in its model frame.

    Returns a dict with ``vertices_m`` (V, 3) float64 in the model frame, ``faces`` (F, 3) int64,
    ``face_instance`` (F,) (the instance id of each triangle's part), ``T_world_model`` (4, 4) (the object's
    pose, :attr:`~simsensors.scene.objects.SceneObject.T_world_obj`) and ``approximate`` (True when an
    analytic sphere was tessellated).
    """
    prims = obj.primitives()
    V, F, ids = primitives_mesh(prims)
    T = np.asarray(obj.T_world_obj, dtype=np.float64)
    Rinv = T[:3, :3].T
    return {"vertices_m": (V - T[:3, 3]) @ Rinv.T, "faces": F, "face_instance": ids, "T_world_model": T,
            "approximate": any(p.shape == "sphere" for p in prims)}
