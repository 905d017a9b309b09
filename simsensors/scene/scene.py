"""The Scene: camera pose, objects, lights and an optional trajectory (pure data)."""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

import numpy as np

from ..geometry import look_at
from .objects import SceneObject

__all__ = ["CameraPose", "Light", "Scene"]


@dataclass(frozen=True)
class CameraPose:
    """Where the sensor stands. Default: at the origin looking along +z (OpenCV axes, y down)."""

    position_m: tuple = (0.0, 0.0, 0.0)
    look_at_m: tuple = (0.0, 0.0, 1.0)
    up: tuple = (0.0, -1.0, 0.0)

    @property
    def T_world_cam(self) -> np.ndarray:
        return look_at(self.position_m, self.look_at_m, self.up)


LIGHT_KINDS = ("constant", "point", "spot", "area")
#: the Light fields each kind uses (see ``_light_dicts`` in simsensors/render/mitsuba_backend.py)
LIGHT_FIELDS = {
    "constant": ("radiance", "nir_fraction"),
    "point": ("position_m", "intensity_w_sr", "nir_fraction"),
    "spot": ("position_m", "look_at_m", "intensity_w_sr", "cutoff_deg", "nir_fraction"),
    "area": ("position_m", "look_at_m", "size_m", "radiance", "nir_fraction"),
}


@dataclass(frozen=True)
class Light:
    """A scene light (room lighting; sensors add their own emitters).

    kind : ``constant`` (uniform environment, ``radiance`` W/(m^2 sr)), ``point`` (``intensity_w_sr``),
        ``spot`` (``intensity_w_sr``, ``cutoff_deg``, aimed at ``look_at_m``), or ``area`` (square panel of
        side ``size_m`` at ``position_m`` facing ``look_at_m``, ``radiance``).
    nir_fraction : share of the light's power that falls in the 850 nm band of the IR imagers (LED room
        lights emit almost none, ~0.02 estimate; incandescent/sunlight much more).
    """

    kind: str = "constant"
    position_m: tuple = (0.0, -1.0, 0.0)
    look_at_m: tuple = (0.0, 0.0, 1.0)
    intensity_w_sr: float = 1.0
    radiance: float = 0.3
    cutoff_deg: float = 30.0
    size_m: float = 0.5
    nir_fraction: float = 0.02

    def __post_init__(self):
        if self.kind not in LIGHT_KINDS:
            raise ValueError(f"light kind must be one of {LIGHT_KINDS}, got {self.kind!r}")


@dataclass(frozen=True)
class Scene:
    """A complete scene. Objects get instance ids 1..N in order; parts of composite objects get the
    ids after that, in order (listed in each object's ``truth``).

    Attributes
    ----------
    name : str
    objects : tuple[SceneObject, ...]
    camera : CameraPose
    lights : tuple[Light, ...]
    trajectory : tuple of (4, 4) arrays, optional camera poses ``T_world_cam`` for multi-view captures.
    source : str
        Where the scene came from (file path, built-in name, or ``<string>``).
    meta : dict
        Free-form experiment description (study, distance_mm, angle_deg, ...), JSON-serialisable.
    """

    name: str
    objects: tuple = ()
    camera: CameraPose = field(default_factory=CameraPose)
    lights: tuple = (Light("constant", radiance=0.3),)
    trajectory: tuple = ()
    source: str = "<scene>"
    meta: dict = field(default_factory=dict, hash=False, compare=False)

    def __post_init__(self):
        objs = tuple(self.objects)
        for o in objs:
            if not isinstance(o, SceneObject):
                raise TypeError(f"Scene.objects must hold SceneObject instances, got {type(o).__name__}")
        next_id = len(objs) + 1
        assigned = []
        for k, o in enumerate(objs, start=1):
            parts = tuple(range(next_id, next_id + o.n_parts))
            next_id += o.n_parts
            assigned.append(o.with_ids(k, parts))
        object.__setattr__(self, "objects", tuple(assigned))
        object.__setattr__(self, "lights", tuple(self.lights))
        object.__setattr__(self, "trajectory", tuple(np.asarray(T, dtype=np.float64) for T in self.trajectory))

    @property
    def T_world_cam(self) -> np.ndarray:
        return self.camera.T_world_cam

    @property
    def n_instances(self) -> int:
        return len(self.objects) + sum(o.n_parts for o in self.objects)

    def primitives(self) -> list:
        out = []
        for o in self.objects:
            out.extend(o.primitives())
        return out

    def with_camera(self, camera: CameraPose) -> "Scene":
        return dataclasses.replace(self, camera=camera)

    @property
    def truth(self) -> dict:
        """All objects' truth, JSON-serialisable."""
        return {"objects": [{"kind": o.kind, "instance_id": o.instance_id, **o.truth} for o in self.objects],
                "trajectory_T_world_cam": [T.tolist() for T in self.trajectory]}

    def to_dict(self) -> dict:
        """A plain dict in the scene-file schema (``scene_from_dict`` reads it back)."""
        d = {"name": self.name,
             "camera": {"position_m": list(self.camera.position_m), "look_at_m": list(self.camera.look_at_m),
                        "up": list(self.camera.up)},
             "objects": [o.to_table() for o in self.objects],
             "lights": [_light_dict(l) for l in self.lights]}
        if self.trajectory:
            d["trajectory"] = {"poses_T_world_cam": [T.tolist() for T in self.trajectory]}
        if self.meta:
            d["meta"] = json.loads(json.dumps(self.meta))
        return d


def _light_dict(light) -> dict:
    """A light as its scene-file table: the kind and the fields that kind uses (the loader refuses others)."""
    d = dataclasses.asdict(light)
    return {"kind": d["kind"],
            **{k: (list(d[k]) if isinstance(d[k], tuple) else d[k]) for k in LIGHT_FIELDS[d["kind"]]}}
