"""The study's artefacts as scene-object kinds, with exact machine-readable truth.

Kinds registered here, the artefacts of the thesis (F. Čacký, "Creation of 3D model using common depth
sensors and its limitations", bachelor's thesis, Czech Technical University in Prague, 2022, section 3.2):

* ``sphere_holder`` - five spheres on seats whose planar layout is solved by least squares from the
  thesis' centre-to-centre distances (:func:`solve_holder_layout`), on posts standing on a base plate.
* ``cutout_cuboid`` - a 60 x 60 x 30 mm block with a rectangular pocket in the middle of its top face.
* ``pedal`` - a parametric stomp-box (enclosure with rounded edges, foot switch, three knobs, jacks) built
  with CSG (manifold3d); its watertight reference mesh ships as ``artefacts/pedal_reference.ply``.
* ``board_support`` - the frame a board hangs from (uprights, crossbar, straps, feet).

Frames
------
Table-top artefacts (holder, cuboid, pedal) are modelled in a *model frame* with z up, origin at the centre
of their footprint on the test-bed plane, in metres. In the scene their ``position_m`` is that footprint
centre and, unrotated, they rise along world -z (towards a default camera at the origin); the model frame
maps to the object frame by ``FLIP`` (a 180 degree turn about x), so the model's +x is image right and +y
image up for the default camera. Every truth dict gives ``T_world_obj``: the 4 x 4 map from model-frame
coordinates (and the reference mesh file) to the world.

Instance ids: the object's own id labels the body (holder posts and plate, cuboid body, the whole pedal);
composite parts (each holder sphere, the cuboid pocket) get ``part_ids`` and are listed in the truth.
"""
from __future__ import annotations

import functools
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .._optional import manifold3d as mf, scipy_optimize
from ..resources import data_dir
from .materials import get_material, list_materials
from .objects import Primitive, SceneObject, _box_primitive, register_kind
from .surfaces import SURFACE_STRIDE, box_surfaces, plane_surface

__all__ = ["FLIP", "HOLDER_HEIGHTS_MM", "HOLDER_DISTANCES_MM", "SPHERE_SETS", "solve_holder_layout",
           "holder_layout", "SphereHolder", "CutoutCuboid", "PedalParams", "PedalModel", "build_pedal",
           "Pedal", "BoardSupport", "artefacts_dir", "PEDAL_MESH_FILE", "HOLDER_LAYOUT_FILE",
           "sample_cuboid_top"]

#: model frame (z up) -> object frame (up = -z): rotation by 180 degrees about x
FLIP = np.diag([1.0, -1.0, -1.0, 1.0])

HOLDER_LAYOUT_FILE = "sphere_holder_layout.json"
PEDAL_MESH_FILE = "pedal_reference.ply"


def artefacts_dir() -> Path:
    """The folder of the artefacts' data files (reference meshes, solved layouts): the repository's
    ``artefacts/``, shipped inside the package (:func:`simsensors.resources.data_dir`)."""
    return data_dir("artefacts")


def _plane(normal, point) -> dict:
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    return {"normal": n.tolist(), "offset_m": float(n @ np.asarray(point, float))}


def _xform(T, pts) -> np.ndarray:
    p = np.asarray(pts, float)
    return p @ T[:3, :3].T + T[:3, 3]


def _check_material(name: str, field: str) -> None:
    try:
        get_material(name)
    except KeyError:
        raise ValueError(f"{field}: unknown material {name!r}; known: {', '.join(list_materials())}") from None


# ===================================================================================================
# Sphere holder
#: sphere centre heights above the holder's base (its bottom face, on the test bed), seats S1..S5
#: (thesis section 3.2.1)
HOLDER_HEIGHTS_MM = (80.0, 60.0, 100.0, 90.0, 70.0)
#: 3-D centre-to-centre distances when the spheres sit on the holder (thesis table 3.1)
HOLDER_DISTANCES_MM = np.array([[0, 127, 176, 255, 350],
                                [127, 0, 107, 200, 255],
                                [176, 107, 0, 100, 178],
                                [255, 200, 100, 0, 127],
                                [350, 255, 178, 127, 0]], dtype=float)
_PAIRS = tuple((i, j) for i in range(5) for j in range(i + 1, 5))

#: sphere materials per set, seats S1..S5; "iron_aluminium" puts the aluminium sphere on ``aluminium_seat``
SPHERE_SETS = ("iron", "iron_aluminium", "wood")


def solve_holder_layout(heights_mm=HOLDER_HEIGHTS_MM, distances_mm=HOLDER_DISTANCES_MM, n_starts: int = 16) -> dict:
    """Planar seat layout reproducing the 3-D centre distances, by least squares over the ten pairs.

    Unknowns: the (x, y) of the five seats (heights are given). The gauge (translation, rotation,
    mirror) is fixed afterwards: S1 -> S5 along +x, S2 on the +y side, origin at the centre of the seats'
    bounding box. Several deterministic starts guard against local minima.

    Returns a JSON-serialisable dict with ``seats`` (x_mm, y_mm, z_mm per seat), ``pairs`` (table,
    layout and residual distance per pair), ``max_abs_residual_mm`` and ``rms_residual_mm``.
    """

    h = np.asarray(heights_mm, float)
    D = np.asarray(distances_mm, float)

    def unpack(x):
        P = np.zeros((5, 2))
        P[1, 0] = x[0]
        P[2:] = x[1:].reshape(3, 2)
        return P

    def residuals(x):
        P = unpack(x)
        return np.array([np.sqrt(np.sum((P[i] - P[j]) ** 2) + (h[i] - h[j]) ** 2) - D[i, j] for i, j in _PAIRS])

    rng = np.random.default_rng(20240611)
    best = None
    for _ in range(n_starts):
        x0 = rng.uniform(-300.0, 300.0, 7)
        x0[0] = abs(x0[0]) + 50.0
        r = scipy_optimize.least_squares(residuals, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15, method="lm")
        if best is None or r.cost < best.cost - 1e-12:
            best = r
    P = unpack(best.x)
    # gauge: S1 -> S5 along +x, S2 on +y, centred on the bounding box of the seats
    d = P[4] - P[0]
    a = -np.arctan2(d[1], d[0])
    Rz = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    P = (P - P[0]) @ Rz.T
    if P[1, 1] < 0:
        P[:, 1] *= -1.0
    P -= (P.min(axis=0) + P.max(axis=0)) / 2.0
    pairs = []
    for i, j in _PAIRS:
        dl = float(np.sqrt(np.sum((P[i] - P[j]) ** 2) + (h[i] - h[j]) ** 2))
        pairs.append({"pair": f"S{i + 1}-S{j + 1}", "table_mm": float(D[i, j]), "layout_mm": round(dl, 6),
                      "residual_mm": round(dl - float(D[i, j]), 6)})
    r = np.array([p["residual_mm"] for p in pairs])
    return {
        "description": "Sphere holder seat layout solved by least squares over the 10 centre distances "
                       "(simsensors.scene.artefacts.solve_holder_layout; regenerate with artefacts/make_artefacts.py)",
        "source": "thesis table 3.1 and section 3.2.1 (F. Čacký, Creation of 3D model using common depth sensors "
                  "and its limitations, bachelor's thesis, Czech Technical University in Prague, 2022)",
        "frame": "model frame of the holder: z up from the holder's bottom face (the test-bed plane), "
                 "S1 -> S5 along +x, origin at the centre of the seats' bounding box; millimetres",
        "seats": [{"seat": f"S{k + 1}", "x_mm": round(float(P[k, 0]), 6), "y_mm": round(float(P[k, 1]), 6),
                   "z_mm": float(h[k])} for k in range(5)],
        "pairs": pairs,
        "max_abs_residual_mm": round(float(np.abs(r).max()), 6),
        "rms_residual_mm": round(float(np.sqrt(np.mean(r ** 2))), 6),
    }


@functools.lru_cache(maxsize=1)
def holder_layout() -> dict:
    """The solved layout: ``artefacts/sphere_holder_layout.json`` if present, else solved now."""
    p = artefacts_dir() / HOLDER_LAYOUT_FILE
    if p.is_file():
        return json.loads(p.read_text(encoding="utf-8"))
    return solve_holder_layout()


def _cylinder_mesh(radius, z0, z1, x=0.0, y=0.0, sections=48):
    """Closed cylinder (model frame, z up) as (vertices, faces)."""
    ang = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    ring = np.stack([x + radius * np.cos(ang), y + radius * np.sin(ang)], axis=1)
    v = np.vstack([np.c_[ring, np.full(sections, z0)], np.c_[ring, np.full(sections, z1)],
                   [[x, y, z0], [x, y, z1]]])
    i = np.arange(sections)
    j = (i + 1) % sections
    b, t = 2 * sections, 2 * sections + 1
    side = np.vstack([np.c_[i, j, sections + j], np.c_[i, sections + j, sections + i]])
    bottom = np.c_[np.full(sections, b), j, i]
    top = np.c_[np.full(sections, t), sections + i, sections + j]
    return v, np.vstack([side, bottom, top]).astype(np.int64)


@register_kind("sphere_holder")
@dataclass(frozen=True)
class SphereHolder(SceneObject):
    """Five spheres on the holder of the thesis (section 3.2.1, table 3.1).

    Each sphere rests on the rim of a post of radius ``post_radius_m``. The rims are at the heights that put
    spheres of the set's nominal diameter (``sphere_diameter_m``) at the centre heights of the table; a
    larger sphere (the aluminium one) sits higher on its rim by ``sqrt(r^2 - rp^2) - sqrt(r0^2 - rp^2)``.
    ``material`` is the holder body's (posts, base plate).
    """

    n_parts = 5

    material: str = "pla_grey"
    sphere_set: str = "iron"
    # thesis section 3.2.1 gives diameters (its fig. 3.2 and section 4.4 say radius): 30 mm iron and wood
    # spheres, a 40 mm aluminium sphere
    sphere_diameter_m: float = 0.030
    aluminium_diameter_m: float = 0.040
    aluminium_seat: int = 3                   # which seat the aluminium sphere takes (not stated; estimate)
    post_radius_m: float = 0.006              # estimate
    base_thickness_m: float = 0.012           # estimate
    plate_margin_m: float = 0.035             # plate edge beyond the outermost seat centres (estimate)

    def __post_init__(self):
        super().__post_init__()
        if self.sphere_set not in SPHERE_SETS:
            raise ValueError(f"sphere_set must be one of {SPHERE_SETS}, got {self.sphere_set!r}")
        if not 1 <= int(self.aluminium_seat) <= 5:
            raise ValueError(f"aluminium_seat must be 1..5, got {self.aluminium_seat!r}")
        for f in ("sphere_diameter_m", "aluminium_diameter_m", "post_radius_m", "base_thickness_m",
                  "plate_margin_m"):
            if not getattr(self, f) > 0:
                raise ValueError(f"{f} must be positive, got {getattr(self, f)!r}")
        if self.post_radius_m >= min(self.sphere_diameter_m, self.aluminium_diameter_m) / 2:
            raise ValueError("post_radius_m must be smaller than every sphere radius")
        tops = self._rim_heights_m()
        if np.any(tops <= self.base_thickness_m):
            raise ValueError("the spheres are too large for the seat heights: a post would have no length")
        c = self._sphere_centres_model()
        r = self._radii()
        for i, j in _PAIRS:
            if np.linalg.norm(c[i] - c[j]) <= r[i] + r[j]:
                raise ValueError(f"spheres S{i + 1} and S{j + 1} would overlap")

    # -- geometry in the model frame (z up, metres) ------------------------------------------------
    def sphere_materials(self) -> tuple:
        if self.sphere_set == "wood":
            return ("wood_turned",) * 5
        mats = ["iron"] * 5
        if self.sphere_set == "iron_aluminium":
            mats[int(self.aluminium_seat) - 1] = "aluminium"
        return tuple(mats)

    def _radii(self) -> np.ndarray:
        return np.array([(self.aluminium_diameter_m if m == "aluminium" else self.sphere_diameter_m) / 2.0
                         for m in self.sphere_materials()])

    def _seats_xy_m(self) -> np.ndarray:
        return np.array([[s["x_mm"], s["y_mm"]] for s in holder_layout()["seats"]]) * 1e-3

    def _rim_heights_m(self) -> np.ndarray:
        h = np.asarray(HOLDER_HEIGHTS_MM) * 1e-3
        r0, rp = self.sphere_diameter_m / 2.0, self.post_radius_m
        return h - np.sqrt(r0 ** 2 - rp ** 2)

    def _sphere_centres_model(self) -> np.ndarray:
        z = self._rim_heights_m() + np.sqrt(self._radii() ** 2 - self.post_radius_m ** 2)
        return np.c_[self._seats_xy_m(), z]

    def _plate_size_m(self) -> tuple:
        xy = self._seats_xy_m()
        ext = xy.max(axis=0) - xy.min(axis=0) + 2 * self.plate_margin_m
        return float(ext[0]), float(ext[1]), float(self.base_thickness_m)

    @property
    def T_model(self) -> np.ndarray:
        """Model frame (z up) -> world."""
        return self.T_world_obj @ FLIP

    # -- SceneObject ---------------------------------------------------------------------------------
    def primitives(self):
        T = self.T_model
        out = []
        Lx, Ly, t = self._plate_size_m()
        out.append(_box_primitive(self.T_world_obj, (0.0, 0.0, -t / 2), (Lx, Ly, t), self.material,
                                  self.instance_id, label="holder_plate"))
        xy = self._seats_xy_m()
        for k, top in enumerate(self._rim_heights_m()):
            v, f = _cylinder_mesh(self.post_radius_m, t - 1e-4, top, xy[k, 0], xy[k, 1])
            out.append(Primitive("mesh", self.material, self.instance_id, to_world=T, vertices_m=v, faces=f,
                                 uv_size_m=(2 * np.pi * self.post_radius_m, top - t), label=f"holder_post_S{k + 1}"))
        ids = self._sphere_ids()
        for k, (c, r, m) in enumerate(zip(_xform(T, self._sphere_centres_model()), self._radii(),
                                          self.sphere_materials())):
            out.append(Primitive("sphere", m, ids[k], centre_m=tuple(c), radius_m=float(r),
                                 uv_size_m=(2 * np.pi * r, np.pi * r), label=f"sphere_S{k + 1}"))
        return out

    def _sphere_ids(self) -> tuple:
        return tuple(self.part_ids) if len(self.part_ids) == 5 else (0,) * 5

    @property
    def truth(self) -> dict:
        T = self.T_model
        c = _xform(T, self._sphere_centres_model())
        r = self._radii()
        ids = self._sphere_ids()
        mats = self.sphere_materials()
        spheres = [{"seat": f"S{k + 1}", "centre_m": c[k].tolist(), "radius_m": float(r[k]), "material": mats[k],
                    "instance_id": int(ids[k])} for k in range(5)]
        dist = {f"S{i + 1}-S{j + 1}": float(np.linalg.norm(c[i] - c[j])) for i, j in _PAIRS}
        lay = holder_layout()
        return {"spheres": spheres, "sphere_set": self.sphere_set, "centre_distances_m": dist,
                "table_distances_mm": {p["pair"]: p["table_mm"] for p in lay["pairs"]},
                "layout_max_abs_residual_mm": lay["max_abs_residual_mm"],
                "base_plane": _plane(T[:3, :3] @ np.array([0.0, 0.0, 1.0]), T[:3, 3]),
                "plate_size_m": list(self._plate_size_m()),
                "T_world_obj": T.tolist(), "body_instance_id": self.instance_id,
                "part_ids": [int(i) for i in ids], "instance_id": self.instance_id, "surfaces": self.surfaces()}

    def surfaces(self):
        """The base plate's faces (its top is the base plane), each post's side and top, each sphere."""
        T = self.T_model
        Lx, Ly, t = self._plate_size_m()
        # the plate in the object frame (up = -z): its top face is the -z face
        out = box_surfaces(self.T_world_obj, (0.0, 0.0, -t / 2), (Lx, Ly, t), self.instance_id,
                           names={"-z": "plate top", "+z": "plate bottom", "-x": "plate side -x",
                                  "+x": "plate side +x", "-y": "plate side -y", "+y": "plate side +y"})
        up = T[:3, :3] @ np.array([0.0, 0.0, 1.0])
        xy = self._seats_xy_m()
        k = len(out) + 1
        for j, top in enumerate(self._rim_heights_m()):
            mid = _xform(T, [[xy[j, 0], xy[j, 1], (t + top) / 2]])[0]
            out.append({"surface_id": SURFACE_STRIDE * int(self.instance_id) + k, "name": f"post S{j + 1} side",
                        "kind": "cylinder", "point_m": mid.tolist(), "axis": up.tolist(),
                        "radius_m": float(self.post_radius_m), "half_length_m": float((top - t) / 2),
                        "instance_id": int(self.instance_id)})
            cap = _xform(T, [[xy[j, 0], xy[j, 1], top]])[0]
            out.append(plane_surface(k + 1, self.instance_id, f"post S{j + 1} top", up, cap,
                                     (T[:3, 0], T[:3, 1]), (self.post_radius_m, self.post_radius_m)))
            k += 2
        c = _xform(T, self._sphere_centres_model())
        for j, (iid, r) in enumerate(zip(self._sphere_ids(), self._radii())):
            out.append({"surface_id": SURFACE_STRIDE * int(iid) + 1, "name": f"sphere S{j + 1}", "kind": "sphere",
                        "centre_m": c[j].tolist(), "radius_m": float(r), "instance_id": int(iid)})
        return out

    @property
    def top_height_m(self) -> float:
        """Height of the holder's highest point (the top of the highest sphere) above its base."""
        return float(np.max(self._sphere_centres_model()[:, 2] + self._radii()))

    def local_bounds(self):
        Lx, Ly, _ = self._plate_size_m()
        return np.array([[-Lx / 2, -Ly / 2, -self.top_height_m], [Lx / 2, Ly / 2, 0.0]])

    @classmethod
    def from_table(cls, t, ctx):
        kw = cls.common_fields(t)
        d = cls.__dataclass_fields__
        return cls(sphere_set=t.string("sphere_set", default=d["sphere_set"].default, choices=SPHERE_SETS),
                   sphere_diameter_m=t.number("sphere_diameter_m", default=d["sphere_diameter_m"].default,
                                              positive=True),
                   aluminium_diameter_m=t.number("aluminium_diameter_m",
                                                 default=d["aluminium_diameter_m"].default, positive=True),
                   aluminium_seat=t.integer("aluminium_seat", default=d["aluminium_seat"].default, lo=1, hi=5),
                   post_radius_m=t.number("post_radius_m", default=d["post_radius_m"].default, positive=True),
                   base_thickness_m=t.number("base_thickness_m", default=d["base_thickness_m"].default,
                                             positive=True),
                   plate_margin_m=t.number("plate_margin_m", default=d["plate_margin_m"].default, positive=True),
                   **kw)


# ===================================================================================================
# Cut-out cuboid
@functools.lru_cache(maxsize=64)
def _cuboid_mesh(size, pocket, depth):
    """Cuboid with a centred pocket in its top face (model frame, z up, bottom at z = 0).

    Returns ``(vertices (V, 3), faces (F, 3), in_pocket (F,) bool)`` - faces of the pocket floor and walls."""
    sx, sy, sz = size
    w, l = pocket
    body = mf.Manifold.cube([sx, sy, sz], center=True).translate([0.0, 0.0, sz / 2])
    cut = mf.Manifold.cube([w, l, depth + 0.01], center=True).translate([0.0, 0.0, sz - depth + (depth + 0.01) / 2])
    m = (body - cut).to_mesh64()
    v = np.asarray(m.vert_properties, dtype=np.float64)[:, :3]
    f = np.asarray(m.tri_verts, dtype=np.int64)
    c = v[f].mean(axis=1)
    eps = 1e-9
    inp = ((np.abs(c[:, 0]) <= w / 2 + eps) & (np.abs(c[:, 1]) <= l / 2 + eps)
           & (c[:, 2] > sz - depth - eps) & (c[:, 2] < sz - eps))
    v.flags.writeable = False
    f.flags.writeable = False
    inp.flags.writeable = False
    return v, f, inp


def _rect(cx, cy, hx, hy, z) -> np.ndarray:
    return np.array([[cx - hx, cy - hy, z], [cx + hx, cy - hy, z], [cx + hx, cy + hy, z], [cx - hx, cy + hy, z]])


@register_kind("cutout_cuboid")
@dataclass(frozen=True)
class CutoutCuboid(SceneObject):
    """Block ``size_m`` (x, y, height) with a ``pocket_m`` (width along x, length along y) cut of
    ``pocket_depth_m`` in the middle of its top face (thesis section 3.2.3; depth not stated: default 10 mm)."""

    n_parts = 1

    material: str = "pla_black"
    size_m: tuple = (0.06, 0.06, 0.03)
    pocket_m: tuple = (0.01, 0.02)
    pocket_depth_m: float = 0.010

    def __post_init__(self):
        super().__post_init__()
        if len(self.size_m) != 3 or min(self.size_m) <= 0:
            raise ValueError(f"size_m must be 3 positive numbers, got {self.size_m!r}")
        if len(self.pocket_m) != 2 or min(self.pocket_m) <= 0:
            raise ValueError(f"pocket_m must be 2 positive numbers, got {self.pocket_m!r}")
        if self.pocket_m[0] >= self.size_m[0] - 0.002 or self.pocket_m[1] >= self.size_m[1] - 0.002:
            raise ValueError(f"pocket_m {self.pocket_m!r} leaves no wall (need 1 mm each side of size_m)")
        if not 0 < self.pocket_depth_m < self.size_m[2]:
            raise ValueError(f"pocket_depth_m must be in (0, {self.size_m[2]}), got {self.pocket_depth_m!r}")

    @property
    def T_model(self) -> np.ndarray:
        return self.T_world_obj @ FLIP

    def mesh(self):
        """``(vertices_m, faces, in_pocket)`` of the model (model frame, z up)."""
        return _cuboid_mesh(tuple(map(float, self.size_m)), tuple(map(float, self.pocket_m)),
                            float(self.pocket_depth_m))

    def primitives(self):
        v, f, inp = self.mesh()
        pid = self.part_ids[0] if self.part_ids else 0
        ext = (self.size_m[0], self.size_m[1])
        return [Primitive("mesh", self.material, self.instance_id, to_world=self.T_model, vertices_m=v,
                          faces=f[~inp], uv_size_m=ext, label="cuboid_body"),
                Primitive("mesh", self.material, pid, to_world=self.T_model, vertices_m=v, faces=f[inp],
                          uv_size_m=ext, label="cuboid_pocket")]

    @property
    def truth(self) -> dict:
        T = self.T_model
        sx, sy, sz = self.size_m
        w, l = self.pocket_m
        d = self.pocket_depth_m
        up = T[:3, :3] @ np.array([0.0, 0.0, 1.0])
        top_c = _xform(T, [[0.0, 0.0, sz]])[0]
        floor_c = _xform(T, [[0.0, 0.0, sz - d]])[0]
        pid = int(self.part_ids[0]) if self.part_ids else 0
        return {"size_m": list(self.size_m),
                "top_face": {"plane": _plane(up, top_c), "centre_m": top_c.tolist(),
                             "corners_m": _xform(T, _rect(0, 0, sx / 2, sy / 2, sz)).tolist(),
                             "height_m": float(sz)},
                "pocket": {"width_m": float(w), "length_m": float(l), "depth_m": float(d),
                           "corners_m": _xform(T, _rect(0, 0, w / 2, l / 2, sz)).tolist(),
                           "floor_plane": _plane(up, floor_c), "floor_centre_m": floor_c.tolist(),
                           "floor_corners_m": _xform(T, _rect(0, 0, w / 2, l / 2, sz - d)).tolist(),
                           "instance_id": pid},
                "base_plane": _plane(up, T[:3, 3]),
                "T_world_obj": T.tolist(), "body_instance_id": self.instance_id, "part_ids": [pid],
                "instance_id": self.instance_id, "surfaces": self.surfaces()}

    def surfaces(self):
        """The block's six outer faces (the top one with the pocket's opening) and the pocket's floor and four
        walls (their normals point into the pocket)."""
        T = self.T_model
        sx, sy, sz = self.size_m
        w, l = self.pocket_m
        d = self.pocket_depth_m
        pid = int(self.part_ids[0]) if self.part_ids else 0
        out = box_surfaces(T, (0.0, 0.0, sz / 2), (sx, sy, sz), self.instance_id,
                           names={"+z": "top", "-z": "bottom", "-x": "side -x", "+x": "side +x", "-y": "side -y",
                                  "+y": "side +y"})
        R = T[:3, :3]
        ex, ey, ez = R[:, 0], R[:, 1], R[:, 2]
        pocket = [plane_surface(1, pid, "pocket floor", ez, _xform(T, [[0.0, 0.0, sz - d]])[0], (ex, ey),
                                (w / 2, l / 2))]
        zc = sz - d / 2
        for k, (name, n, c, ax, h) in enumerate((
                ("pocket wall -x", ex, (-w / 2, 0.0), ey, l / 2), ("pocket wall +x", -ex, (w / 2, 0.0), ey, l / 2),
                ("pocket wall -y", ey, (0.0, -l / 2), ex, w / 2), ("pocket wall +y", -ey, (0.0, l / 2), ex, w / 2)),
                start=2):
            pocket.append(plane_surface(k, pid, name, n, _xform(T, [[c[0], c[1], zc]])[0], (ax, ez), (h, d / 2)))
        return out + pocket

    def local_bounds(self):
        sx, sy, sz = self.size_m
        return np.array([[-sx / 2, -sy / 2, -sz], [sx / 2, sy / 2, 0.0]])

    @classmethod
    def from_table(cls, t, ctx):
        kw = cls.common_fields(t)
        d = cls.__dataclass_fields__
        return cls(size_m=t.vector("size_m", default=d["size_m"].default, positive=True),
                   pocket_m=t.vector("pocket_m", 2, default=d["pocket_m"].default, positive=True),
                   pocket_depth_m=t.number("pocket_depth_m", default=d["pocket_depth_m"].default, positive=True),
                   **kw)


def sample_cuboid_top(truth: dict, spacing_m: float = 0.0005):
    """Dense samples of a cut-out cuboid's top profile (world frame): the top face outside the pocket and
    the pocket floor, as a height field over the top face (what the concave-profile measure compares to).

    Returns ``(points_m (N, 3), in_pocket (N,) bool)``.
    """
    T = np.asarray(truth["T_world_obj"], float)
    sx, sy, sz = truth["size_m"]
    p = truth["pocket"]
    w, l, d = p["width_m"], p["length_m"], p["depth_m"]
    xs = np.arange(-sx / 2 + spacing_m / 2, sx / 2, spacing_m)
    ys = np.arange(-sy / 2 + spacing_m / 2, sy / 2, spacing_m)
    X, Y = np.meshgrid(xs, ys)
    inp = (np.abs(X) < w / 2) & (np.abs(Y) < l / 2)
    Z = np.where(inp, sz - d, sz)
    pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    return _xform(T, pts), inp.ravel()


# ===================================================================================================
# Pedal
@dataclass(frozen=True)
class PedalParams:
    """Parametric stomp-box, millimetres (model frame: z up, x along the length, origin at the centre of
    the footprint). Defaults: a Hammond 1590B-size die-cast box (112 x 60 x 31 mm; the thesis, section 3.2.4,
    gives no size) with three knobs near one end, a 3PDT foot switch near the other, an LED between, in/out
    jacks on the long sides and a DC jack on the knob-end wall (typical layout; estimate)."""

    length: float = 112.0
    width: float = 60.0
    height: float = 31.0
    corner_radius: float = 6.0       # vertical edges
    top_edge_radius: float = 3.0     # edges of the top face
    knob_x: float = 24.0
    knob_pitch: float = 19.0
    knob_radius: float = 7.5
    knob_height: float = 14.0
    knob_skirt_radius: float = 9.0
    knob_pointer_deg: tuple = (-60.0, 0.0, 45.0)
    switch_x: float = -30.0
    switch_nut_radius: float = 8.1   # 14 mm across flats
    switch_bushing_radius: float = 6.0
    switch_cap_radius: float = 5.5
    switch_height: float = 17.5      # top of the plunger above the enclosure top
    led_x: float = -5.0
    jack_x: float = 15.0
    jack_z: float = 16.0
    jack_nut_radius: float = 7.3     # 1/2-inch across flats
    jack_bore_radius: float = 3.2    # 1/4-inch plug
    dc_radius: float = 5.5
    segments: int = 48


@dataclass(frozen=True, eq=False)
class PedalModel:
    """``vertices_m (V, 3)``, ``faces (F, 3)`` of the watertight union, ``part (F,)`` the part index of
    each face into ``part_names``."""

    vertices_m: np.ndarray
    faces: np.ndarray
    part: np.ndarray
    part_names: tuple


_PEDAL_PARTS = ("enclosure", "knob", "hardware", "bore")


@functools.lru_cache(maxsize=4)
def build_pedal(params: PedalParams = PedalParams()) -> PedalModel:
    """Build the pedal with CSG (manifold3d): hull-rounded enclosure, knobs with pointer grooves, foot
    switch (hex nut, bushing, plunger), LED bezel, jack nuts with bores. Deterministic."""
    P = params
    seg = int(P.segments)
    M = mf.Manifold
    ids = {}

    def tag(m, part):
        m = m.as_original()
        ids[m.original_id()] = part
        return m

    def cyl(r, h, z0=0.0, x=0.0, y=0.0, segments=seg, r_top=None):
        return M.cylinder(h, r, r if r_top is None else r_top, segments).translate([x, y, z0])

    # enclosure: convex hull of rounded-corner rings (vertical radius rc, top edges rounded with rt)
    L, W, H, rc, rt = P.length, P.width, P.height, P.corner_radius, P.top_edge_radius
    pts = []
    ang = np.linspace(0, 2 * np.pi, seg, endpoint=False)
    for cx in (-L / 2 + rc, L / 2 - rc):
        for cy in (-W / 2 + rc, W / 2 - rc):
            rings = [(rc, 0.0)] + [(rc - rt + rt * np.cos(t), H - rt + rt * np.sin(t))
                                   for t in np.linspace(0.0, np.pi / 2, 7)]
            for r, z in rings:
                pts.append(np.c_[cx + r * np.cos(ang), cy + r * np.sin(ang), np.full(seg, z)])
    enclosure = tag(M.hull_points(np.vstack(pts)), "enclosure")

    parts = [enclosure]
    top = H - 0.5  # parts start half a millimetre inside the lid
    # knobs: skirt, slightly tapered body, chamfered top, pointer groove
    for k, y in enumerate((-P.knob_pitch, 0.0, P.knob_pitch)):
        x = P.knob_x
        skirt = cyl(P.knob_skirt_radius, 2.5, top, x, y)
        body = cyl(P.knob_radius, P.knob_height - 1.0, top + 2.0, x, y, r_top=P.knob_radius - 0.4)
        cham = cyl(P.knob_radius - 0.4, 1.0, top + 1.0 + P.knob_height, x, y, r_top=P.knob_radius - 1.4)
        knob = tag(skirt + body + cham, "knob")
        a = np.deg2rad(P.knob_pointer_deg[k % len(P.knob_pointer_deg)])
        groove = M.cube([P.knob_radius - 1.5, 1.0, 2.0], center=False).translate([0.0, -0.5, -1.0]) \
            .rotate([0.0, 0.0, float(np.rad2deg(a))]) \
            .translate([x, y, top + 2.0 + P.knob_height])
        parts.append(knob - tag(groove, "knob"))
    # foot switch: hex nut, threaded bushing, plunger with chamfer
    sx = P.switch_x
    nut = cyl(P.switch_nut_radius, 3.5, top, sx, 0.0, segments=6)
    bush = cyl(P.switch_bushing_radius, 7.0, top + 3.0, sx, 0.0)
    cap_h = P.switch_height + 0.5 - 10.0 - 1.5   # plunger top at height + switch_height
    cap = cyl(P.switch_cap_radius, cap_h, top + 10.0, sx, 0.0)
    capc = cyl(P.switch_cap_radius, 1.5, top + 10.0 + cap_h, sx, 0.0, r_top=P.switch_cap_radius - 1.2)
    parts.append(tag(nut + bush + cap + capc, "hardware"))
    # LED: bezel (hardware) with a lens (plastic)
    parts.append(tag(cyl(4.0, 2.5, top, P.led_x, 0.0), "hardware"))
    parts.append(tag(cyl(2.5, 1.5, top + 2.0, P.led_x, 0.0, r_top=2.0), "knob"))
    # jacks on the long sides (axis along y) and DC jack on the +x end wall (axis along x)
    bores = []
    for s in (-1.0, 1.0):
        n = cyl(P.jack_nut_radius, 3.5, 0.0, segments=6).rotate([-90.0 * s, 0.0, 0.0]) \
            .translate([P.jack_x, s * (W / 2 - 0.5), P.jack_z])
        parts.append(tag(n, "hardware"))
        bores.append(cyl(P.jack_bore_radius, 12.0, 0.0).rotate([-90.0 * s, 0.0, 0.0])
                     .translate([P.jack_x, s * (W / 2 + 3.5 - 10.0), P.jack_z]))
    dc = cyl(P.dc_radius, 3.0, 0.0).rotate([0.0, 90.0, 0.0]).translate([L / 2 - 0.5, 0.0, P.jack_z])
    parts.append(tag(dc, "hardware"))
    bores.append(cyl(2.0, 10.0, 0.0).rotate([0.0, 90.0, 0.0]).translate([L / 2 + 3.0 - 10.0, 0.0, P.jack_z]))

    solid = M.batch_boolean(parts, mf.OpType.Add)
    solid = solid - tag(M.batch_boolean(bores, mf.OpType.Add), "bore")
    mesh = solid.to_mesh64()
    v = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3] * 1e-3
    f = np.asarray(mesh.tri_verts, dtype=np.int64)
    part = np.zeros(len(f), dtype=np.int64)
    run_idx = np.asarray(mesh.run_index, dtype=np.int64) // 3
    run_id = np.asarray(mesh.run_original_id, dtype=np.int64)
    for k, oid in enumerate(run_id):
        part[run_idx[k]:run_idx[k + 1]] = _PEDAL_PARTS.index(ids.get(int(oid), "enclosure"))
    for a in (v, f, part):
        a.flags.writeable = False
    return PedalModel(v, f, part, _PEDAL_PARTS)


@register_kind("pedal")
@dataclass(frozen=True)
class Pedal(SceneObject):
    """The free-form artefact: the default :class:`PedalParams` stomp-box lying on its bottom face.

    ``material`` is the enclosure's; ``hardware_material`` (switch, nuts, LED bezel) and ``knob_material``
    (knobs, LED lens, jack bores) the others. The whole pedal carries one instance id. Truth points at the
    shipped reference mesh (the same triangles as rendered)."""

    material: str = "cast_metal"
    hardware_material: str = "nickel"
    knob_material: str = "knob_plastic"

    def __post_init__(self):
        super().__post_init__()
        _check_material(self.hardware_material, "hardware_material")
        _check_material(self.knob_material, "knob_material")

    @property
    def T_model(self) -> np.ndarray:
        return self.T_world_obj @ FLIP

    def model(self) -> PedalModel:
        return build_pedal()

    def primitives(self):
        m = self.model()
        mats = {"enclosure": self.material, "knob": self.knob_material, "hardware": self.hardware_material,
                "bore": self.knob_material}
        out = []
        for k, name in enumerate(m.part_names):
            sel = m.part == k
            if not np.any(sel):
                continue
            out.append(Primitive("mesh", mats[name], self.instance_id, to_world=self.T_model,
                                 vertices_m=m.vertices_m, faces=m.faces[sel], uv_size_m=(0.112, 0.06),
                                 label=f"pedal_{name}"))
        return out

    @property
    def truth(self) -> dict:
        m = self.model()
        lo, hi = m.vertices_m.min(axis=0), m.vertices_m.max(axis=0)
        return {"mesh_path": str(artefacts_dir() / PEDAL_MESH_FILE), "mesh_units": "m",
                "T_world_obj": self.T_model.tolist(), "size_m": (hi - lo).tolist(),
                "bounds_model_m": [lo.tolist(), hi.tolist()], "n_triangles": int(len(m.faces)),
                "base_plane": _plane(self.T_model[:3, :3] @ np.array([0.0, 0.0, 1.0]), self.T_model[:3, 3]),
                "params_mm": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(PedalParams()).items()},
                "instance_id": self.instance_id, "surfaces": self.surfaces()}

    def local_bounds(self):
        m = self.model()
        c = m.vertices_m @ FLIP[:3, :3].T
        return np.stack([c.min(axis=0), c.max(axis=0)])

    @classmethod
    def from_table(cls, t, ctx):
        kw = cls.common_fields(t)
        d = cls.__dataclass_fields__
        mats = set(list_materials())
        return cls(hardware_material=t.string("hardware_material", default=d["hardware_material"].default,
                                              choices=mats),
                   knob_material=t.string("knob_material", default=d["knob_material"].default, choices=mats),
                   **kw)


# ===================================================================================================
# Support structure for hung boards
@register_kind("board_support")
@dataclass(frozen=True)
class BoardSupport(SceneObject):
    """Frame a board hangs from: two uprights beside the board, a crossbar above it, two straps down to
    the board's top edge and two feet on the floor. Same ``position_m`` / ``rotation_deg`` as the board
    (its centre); object frame as the board's (x along the width, y down, z away from the camera);
    ``floor_drop_m`` is the distance from the board centre down to the floor. Dimensions estimate."""

    material: str = "support"
    board_size_m: tuple = (0.8, 0.6, 0.018)
    floor_drop_m: float = 1.0
    profile_m: float = 0.03        # square profile of uprights and crossbar
    clearance_m: float = 0.06      # gap between the board edge and an upright
    top_gap_m: float = 0.15        # gap between the board's top edge and the crossbar
    foot_length_m: float = 0.40

    def __post_init__(self):
        super().__post_init__()
        if len(self.board_size_m) != 3 or min(self.board_size_m) <= 0:
            raise ValueError(f"board_size_m must be 3 positive numbers, got {self.board_size_m!r}")
        if not self.floor_drop_m > self.board_size_m[1] / 2:
            raise ValueError("floor_drop_m must exceed half the board height (the board hangs above the floor)")

    def _boxes(self):
        w, h, _ = self.board_size_m
        p, g = self.profile_m, self.clearance_m
        xu = w / 2 + g + p / 2
        y_top = -(h / 2 + self.top_gap_m + p)
        yb = self.floor_drop_m
        out = []
        for s in (-1, 1):
            out.append(((s * xu, (y_top + yb) / 2, 0.0), (p, yb - y_top, p)))                        # upright
            out.append(((s * xu, yb - 0.015, 0.0), (0.04, 0.03, self.foot_length_m)))                  # foot
            out.append(((s * w / 4, -(h / 2 + self.top_gap_m / 2), 0.0), (0.012, self.top_gap_m + 0.002, 0.003)))
        out.append(((0.0, y_top + p / 2, 0.0), (2 * xu + p, p, p)))                                  # crossbar
        return out

    def primitives(self):
        return [_box_primitive(self.T_world_obj, c, s, self.material, self.instance_id, label="support")
                for c, s in self._boxes()]

    @property
    def truth(self) -> dict:
        return {"boxes_obj_m": [{"centre_m": list(c), "size_m": list(s)} for c, s in self._boxes()],
                "R_world_obj": self.R.tolist(), "instance_id": self.instance_id, "surfaces": self.surfaces()}

    def surfaces(self):
        out = []
        for j, (c, s) in enumerate(self._boxes()):
            out += box_surfaces(self.T_world_obj, c, s, self.instance_id, first_k=1 + 6 * j, prefix=f"box {j + 1} ")
        return out

    def local_bounds(self):
        c = np.array([b[0] for b in self._boxes()])
        s = np.array([b[1] for b in self._boxes()])
        return np.stack([(c - s / 2).min(axis=0), (c + s / 2).max(axis=0)])

    @classmethod
    def from_table(cls, t, ctx):
        kw = cls.common_fields(t)
        d = cls.__dataclass_fields__
        return cls(board_size_m=t.vector("board_size_m", default=d["board_size_m"].default, positive=True),
                   floor_drop_m=t.number("floor_drop_m", default=d["floor_drop_m"].default, positive=True),
                   profile_m=t.number("profile_m", default=d["profile_m"].default, positive=True),
                   clearance_m=t.number("clearance_m", default=d["clearance_m"].default, positive=True),
                   top_gap_m=t.number("top_gap_m", default=d["top_gap_m"].default, positive=True),
                   foot_length_m=t.number("foot_length_m", default=d["foot_length_m"].default, positive=True),
                   **kw)
