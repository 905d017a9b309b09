"""Scene objects (pure data) and the render primitives they expand to.

Every object kind is a frozen dataclass registered under the ``kind`` name used in scene files. An
object knows three things:

* ``primitives()`` - the analytic or triangle shapes (world frame) the renderer draws, each tagged with
  an instance id and a material name;
* ``truth`` - its exact geometry as a JSON-serialisable dict in the world frame;
* ``corners_world()`` - a bounding box used to validate placement against the camera.

Composite artefacts (``sphere_holder``, ``cutout_cuboid``, ``pedal``; see :mod:`simsensors.scene.artefacts`)
declare ``n_parts``; the :class:`~simsensors.scene.scene.Scene` gives each part its own instance id.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..geometry import rotation_xyz_deg
from ..resources import data_dir
from .errors import FieldError
from .fields import Table
from .materials import get_material, list_materials
from .mesh_files import check_mesh, read_mesh_file
from .surfaces import SURFACE_STRIDE, box_surfaces

__all__ = ["Primitive", "SceneObject", "Board", "Box", "Sphere", "Mesh", "register_kind",
           "object_kinds", "object_class", "ParseContext"]


@dataclass(frozen=True, eq=False)
class Primitive:
    """One drawable shape in the world frame.

    shape : ``"sphere"`` (uses ``centre_m`` / ``radius_m``), ``"box"`` (``to_world`` maps the cube
        [-1, 1]^3), or ``"mesh"`` (``vertices_m`` (V, 3) and ``faces`` (F, 3) in the frame that
        ``to_world`` maps to the world).
    uv_size_m : physical size (u, v) covered by texture coordinates [0, 1] on the primitive.
    """

    shape: str
    material: str
    instance_id: int
    to_world: np.ndarray = field(default_factory=lambda: np.eye(4))
    centre_m: tuple = (0.0, 0.0, 0.0)
    radius_m: float = 0.0
    vertices_m: np.ndarray | None = None
    faces: np.ndarray | None = None
    uv_size_m: tuple = (1.0, 1.0)
    label: str = ""


@dataclass(frozen=True)
class ParseContext:
    """Where a scene file came from (for relative paths and error messages)."""

    source: str = "<string>"
    base_dir: Path = field(default_factory=Path.cwd)


_KINDS: dict[str, type] = {}


def register_kind(kind: str):
    """Class decorator that registers an object kind for scene files."""
    def deco(cls):
        cls.kind = kind
        _KINDS[kind] = cls
        return cls
    return deco


def object_kinds() -> list[str]:
    return sorted(_KINDS)


def object_class(kind: str) -> type:
    return _KINDS[kind]


def _pose(position_m, rotation_deg) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_xyz_deg(rotation_deg)
    T[:3, 3] = position_m
    return T


@dataclass(frozen=True)
class SceneObject:
    """Base of every object kind: a pose, a material and the ids the scene assigns."""

    kind: ClassVar[str] = "object"
    n_parts: ClassVar[int] = 0

    position_m: tuple = (0.0, 0.0, 1.0)
    rotation_deg: tuple = (0.0, 0.0, 0.0)
    material: str = "matte_white"
    instance_id: int = 0
    part_ids: tuple = ()

    def __post_init__(self):
        try:
            get_material(self.material)
        except KeyError as e:
            raise ValueError(str(e).strip('"')) from None

    # -- pose ---------------------------------------------------------------------------------
    @property
    def T_world_obj(self) -> np.ndarray:
        """``(4, 4)`` object-to-world transform (rotation about the object centre, x then y then z)."""
        return _pose(self.position_m, self.rotation_deg)

    @property
    def R(self) -> np.ndarray:
        return self.T_world_obj[:3, :3]

    def with_ids(self, instance_id: int, part_ids: tuple) -> "SceneObject":
        return dataclasses.replace(self, instance_id=instance_id, part_ids=tuple(part_ids))

    # -- to implement ---------------------------------------------------------------------------
    def primitives(self) -> list[Primitive]:
        raise NotImplementedError

    @property
    def truth(self) -> dict:
        raise NotImplementedError

    def local_bounds(self) -> np.ndarray:
        """``(2, 3)`` min/max corners in the object frame."""
        raise NotImplementedError

    def surfaces(self) -> list[dict]:
        """The object's surfaces in world coordinates (:mod:`simsensors.scene.surfaces`; also
        ``truth["surfaces"]``). The base: one free-form surface (kind ``mesh``) of the whole object."""
        return [{"surface_id": SURFACE_STRIDE * int(self.instance_id) + 1, "name": "surface", "kind": "mesh",
                 "instance_id": int(self.instance_id)}]

    def corners_world(self) -> np.ndarray:
        lo, hi = self.local_bounds()
        c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        return c @ self.R.T + np.asarray(self.position_m)

    def reach_m(self) -> float:
        """The largest absolute world coordinate (metres) of the object, from its bounding box (the scene loader
        holds it within :data:`~simsensors.geometry.MAX_COORDINATE_M`)."""
        return float(np.max(np.abs(self.corners_world())))

    # -- parsing --------------------------------------------------------------------------------
    @classmethod
    def common_fields(cls, t: Table) -> dict:
        mats = set(list_materials())
        return dict(
            position_m=t.vector("position_m"),
            rotation_deg=t.vector("rotation_deg", default=(0.0, 0.0, 0.0)),
            material=t.string("material", default=cls.__dataclass_fields__["material"].default,
                              choices=mats),
        )

    @classmethod
    def from_table(cls, t: Table, ctx: ParseContext) -> "SceneObject":
        raise NotImplementedError

    def to_table(self) -> dict:
        """Plain dict that :meth:`from_table` reads back (for manifests and round trips)."""
        d = {"kind": self.kind}
        for f in dataclasses.fields(self):
            if f.name in ("instance_id", "part_ids"):
                continue
            v = getattr(self, f.name)
            d[f.name] = list(v) if isinstance(v, tuple) else (str(v) if isinstance(v, Path) else v)
        return d


def _box_primitive(T_world_obj, centre_local, size, material, instance_id, label="") -> Primitive:
    """Box of full ``size`` (x, y, z) centred at ``centre_local`` in the object frame."""
    S = np.diag([size[0] / 2.0, size[1] / 2.0, size[2] / 2.0, 1.0])
    Tl = np.eye(4)
    Tl[:3, 3] = centre_local
    # Mitsuba's cube runs u along local y and v along local x on its +-z faces (the faces a board shows),
    # so the texture scale is (size_y, size_x); on the side faces it is approximate.
    uv = (size[1], size[0])
    return Primitive("box", material, instance_id, to_world=T_world_obj @ Tl @ S, uv_size_m=uv, label=label)


@register_kind("box")
@dataclass(frozen=True)
class Box(SceneObject):
    """Axis-aligned (before rotation) box; ``size_m`` = full extents (x, y, z)."""

    size_m: tuple = (0.1, 0.1, 0.1)

    def __post_init__(self):
        super().__post_init__()
        if len(self.size_m) != 3 or min(self.size_m) <= 0:
            raise ValueError(f"size_m must be 3 positive numbers, got {self.size_m!r}")

    def primitives(self):
        return [_box_primitive(self.T_world_obj, (0, 0, 0), self.size_m, self.material, self.instance_id)]

    @property
    def truth(self) -> dict:
        return {"centre_m": list(self.position_m), "size_m": list(self.size_m),
                "R_world_obj": self.R.tolist(), "instance_id": self.instance_id, "surfaces": self.surfaces()}

    #: names of the faces (object-frame outward normal -> name)
    FACE_NAMES: ClassVar[dict] = {}

    def surfaces(self):
        return box_surfaces(self.T_world_obj, (0.0, 0.0, 0.0), self.size_m, self.instance_id,
                            names=self.FACE_NAMES)

    def local_bounds(self):
        h = np.asarray(self.size_m) / 2
        return np.stack([-h, h])

    @classmethod
    def from_table(cls, t, ctx):
        kw = cls.common_fields(t)
        return cls(size_m=t.vector("size_m", positive=True), **kw)


@register_kind("board")
@dataclass(frozen=True)
class Board(Box):
    """Flat board: ``size_m`` = width (x), height (y), thickness (z); unrotated its front face looks
    towards -z (a camera at the origin). Truth gives the plane of that front face."""

    size_m: tuple = (0.8, 0.6, 0.018)
    FACE_NAMES: ClassVar[dict] = {"-z": "front", "+z": "back", "-x": "side -x", "+x": "side +x",
                                  "-y": "side -y", "+y": "side +y"}

    @property
    def front_normal(self) -> np.ndarray:
        return self.R @ np.array([0.0, 0.0, -1.0])

    @property
    def front_centre_m(self) -> np.ndarray:
        return np.asarray(self.position_m) + self.R @ np.array([0.0, 0.0, -self.size_m[2] / 2.0])

    @property
    def truth(self) -> dict:
        n = self.front_normal
        c = self.front_centre_m
        return {"plane": {"normal": n.tolist(), "offset_m": float(n @ c)},
                "front_centre_m": c.tolist(), "size_m": list(self.size_m),
                "R_world_obj": self.R.tolist(), "instance_id": self.instance_id, "surfaces": self.surfaces()}


@register_kind("sphere")
@dataclass(frozen=True)
class Sphere(SceneObject):
    """Analytic sphere centred at ``position_m``. It has no orientation: the renderer draws it from centre and
    radius only and its truth is centre and radius, so ``rotation_deg`` must be zero (a rotation would be
    dropped, not applied)."""

    radius_m: float = 0.015

    def __post_init__(self):
        super().__post_init__()
        if not self.radius_m > 0:
            raise ValueError(f"radius_m must be positive, got {self.radius_m!r}")
        if any(float(a) != 0.0 for a in self.rotation_deg):
            raise ValueError(f"rotation_deg must be [0, 0, 0] for a sphere (rotation-invariant, rendered and "
                             f"measured from centre and radius only), got {list(self.rotation_deg)!r}")

    def primitives(self):
        r = self.radius_m
        return [Primitive("sphere", self.material, self.instance_id, centre_m=tuple(self.position_m),
                          radius_m=r, uv_size_m=(2 * np.pi * r, np.pi * r))]

    @property
    def truth(self) -> dict:
        return {"centre_m": list(self.position_m), "radius_m": self.radius_m,
                "instance_id": self.instance_id, "surfaces": self.surfaces()}

    def surfaces(self):
        return [{"surface_id": SURFACE_STRIDE * int(self.instance_id) + 1, "name": "sphere", "kind": "sphere",
                 "centre_m": [float(x) for x in self.position_m], "radius_m": float(self.radius_m),
                 "instance_id": int(self.instance_id)}]

    def local_bounds(self):
        r = self.radius_m
        return np.array([[-r, -r, -r], [r, r, r]])

    @classmethod
    def from_table(cls, t, ctx):
        kw = cls.common_fields(t)
        rot = kw["rotation_deg"]
        if any(a != 0.0 for a in rot):
            raise t.error(f"a sphere is rotation-invariant (rendered and measured from centre and radius only); "
                          f"expected [0, 0, 0] or no rotation_deg, got {list(rot)!r}", "rotation_deg")
        return cls(radius_m=t.number("radius_m", positive=True), **kw)


@register_kind("mesh")
@dataclass(frozen=True)
class Mesh(SceneObject):
    """Triangle mesh loaded from a file (PLY/OBJ/STL via trimesh, plain or compressed), scaled then posed.

    ``path`` is resolved relative to the scene file, then to the repository's ``artefacts/`` folder. The file is
    read and checked when the object is made (:mod:`simsensors.scene.mesh_files`: its size or expanded size,
    finite vertices, face indices in range, a triangle of non-zero area, and the scaled, posed vertices within
    the renderer's coordinate cap); a problem is a :class:`~simsensors.scene.errors.FieldError` naming the file
    and the field.
    """

    path: str = ""
    scale: float = 1.0

    def __post_init__(self):
        super().__post_init__()
        if isinstance(self.scale, bool) or not isinstance(self.scale, (int, float, np.integer, np.floating)) \
                or not self.scale > 0:
            raise FieldError(f"expected a positive number, got {self.scale!r}", "scale")
        object.__setattr__(self, "_cache", {})
        self._load()  # fail early on a broken mesh

    def _load(self):
        cache = self.__dict__["_cache"]
        if "mesh" not in cache:
            v, f = read_mesh_file(self.path)
            check_mesh(self.path, v, f, self.scale, self.T_world_obj)
            cache["mesh"] = (v * self.scale, f)
        return cache["mesh"]

    def primitives(self):
        v, f = self._load()
        ext = np.ptp(v, axis=0)
        return [Primitive("mesh", self.material, self.instance_id, to_world=self.T_world_obj,
                          vertices_m=v, faces=f, uv_size_m=tuple(sorted(ext, reverse=True)[:2]))]

    @property
    def truth(self) -> dict:
        lo, hi = self.local_bounds()
        return {"mesh_path": str(self.path), "scale": self.scale, "T_world_obj": self.T_world_obj.tolist(),
                "bounds_obj_m": [lo.tolist(), hi.tolist()], "instance_id": self.instance_id,
                "surfaces": self.surfaces()}

    def local_bounds(self):
        v, _ = self._load()
        return np.stack([v.min(axis=0), v.max(axis=0)])

    def reach_m(self) -> float:
        """From the posed vertices themselves (the rotated bounding box can reach further)."""
        v, _ = self._load()
        return float(np.max(np.abs(v @ self.R.T + np.asarray(self.position_m))))

    @classmethod
    def from_table(cls, t, ctx):
        kw = cls.common_fields(t)
        rel = t.string("path")
        p = Path(rel)
        if not p.is_absolute():
            cand = [ctx.base_dir / p, data_dir("artefacts") / p]
            p = next((c for c in cand if c.is_file()), cand[0])
        return cls(path=str(p), scale=t.number("scale", default=1.0, positive=True), **kw)

