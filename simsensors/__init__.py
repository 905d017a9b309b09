"""simsensors: physically rendered depth-camera simulation with exact ground truth.

Public API (README.md, "Using it")::

    import simsensors as ss
    scene = ss.load_scene("board_demo")
    frame = ss.make_sensor("ideal").capture(scene, seed=0)

Importing this package is light: Mitsuba, Open3D and OpenCV load only when used.
"""
from __future__ import annotations

from .dataset import open_dataset
from .frame import Frame, Invalid, Provenance, Truth
from .scene import (CameraPose, Intrinsics, Scene, SceneError, list_materials, list_scenes, load_scene,
                    scene_from_dict, scene_from_toml)
from .provenance import package_version
from .sensors import list_sensors, make_sensor
from . import generate   # the package, and called: generate(job, out, executor=..., workers=...) (docs/generate.md)

__version__ = package_version()   # one source: the package metadata (pyproject.toml)


__all__ = ["__version__", "Frame", "Invalid", "Provenance", "Truth", "CameraPose", "Intrinsics", "Scene", "SceneError",
           "list_materials", "list_scenes", "load_scene", "scene_from_dict", "scene_from_toml", "list_sensors",
           "make_sensor", "open_dataset", "generate"]
