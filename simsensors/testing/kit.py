"""What the pytest fixtures do, as plain functions (usable outside pytest): scenes from a name, a file or TOML
text, sensors by name, and captures and streams through an optional :class:`~simsensors.dataset.cache.FrameCache`.
"""
from __future__ import annotations

import os
import weakref
from pathlib import Path

from ..dataset.cache import FrameCache, stream_poses
from ..frame import Frame
from ..scene import Scene, load_scene, scene_from_dict, scene_from_toml
from ..sensors import SensorUnavailableError, make_sensor, sensor_class
from ..sensors.base import Sensor, check_seed

__all__ = ["scene_from_spec", "sensor_from_spec", "sensor_unavailable", "capture", "stream", "remember_scene",
           "scene_of"]

#: the scene of each frame the fixtures made (frames are not hashable by value: by identity, weakly)
_SCENES: "weakref.WeakKeyDictionary[Frame, object]" = weakref.WeakKeyDictionary()


def remember_scene(frame: Frame, scene) -> Frame:
    """Record ``scene`` as the scene of ``frame`` (for the helpers' defaults); returns ``frame``."""
    _SCENES[frame] = scene
    return frame


def scene_of(frame: Frame, scene=None):
    """``scene`` if given, else the scene recorded for ``frame`` (:func:`remember_scene`), else None."""
    return scene if scene is not None else _SCENES.get(frame)


def scene_from_spec(spec) -> Scene:
    """A :class:`Scene` from a Scene (returned as it is), a dict in the scene-file schema, a path of a scene
    file, TOML text (anything with a newline or ``=``) or a built-in scene name (``simsensors scenes``)."""
    if isinstance(spec, Scene):
        return spec
    if isinstance(spec, dict):
        return scene_from_dict(spec)
    if isinstance(spec, os.PathLike):
        return load_scene(Path(spec))
    if not isinstance(spec, str):
        raise TypeError(f"a scene is a Scene, a built-in name, a file path or TOML text, got {type(spec).__name__}")
    if "\n" not in spec and Path(spec).is_file():
        return load_scene(spec)
    if "\n" in spec or "=" in spec:
        return scene_from_toml(spec, source="<ss_scene TOML>")
    return load_scene(spec)


def sensor_unavailable(name: str) -> str | None:
    """Why the registered sensor ``name`` cannot be loaded in this installation (its module's import error, as
    ``simsensors.sensors.sensor_status`` gives it), or None when it can. An unknown name raises ValueError
    (a typo should fail, not skip)."""
    try:
        sensor_class(name)
    except SensorUnavailableError as e:
        return str(e)
    return None


def sensor_from_spec(sensor, preset: str | None = None, **params) -> Sensor:
    """A sensor by name (``make_sensor(name, preset, **params)``) or a :class:`Sensor` as it is (then without
    ``preset`` or ``params``). A sensor whose module cannot load raises
    :class:`~simsensors.sensors.SensorUnavailableError` (the fixtures skip the test with its message)."""
    if isinstance(sensor, Sensor):
        if preset is not None or params:
            raise ValueError("preset and parameters go with a sensor name, not with a sensor object")
        return sensor
    if not isinstance(sensor, str):
        raise TypeError(f"a sensor is a name (see `simsensors sensors`) or a Sensor, got {type(sensor).__name__}")
    return make_sensor(sensor, preset=preset, **params)


def capture(scene, sensor, seed: int = 0, pose=None, preset: str | None = None, cache: FrameCache | None = None,
            **params) -> Frame:
    """One frame, ``sensor.capture(scene, seed=seed, pose=pose)``, through ``cache`` where given; ``scene``
    and ``sensor`` as :func:`scene_from_spec` and :func:`sensor_from_spec` take them. The frame remembers its
    scene for the assertion helpers' defaults."""
    sc = scene_from_spec(scene)
    s = sensor_from_spec(sensor, preset, **params)
    frame = cache.capture(sc, s, seed=seed, pose=pose) if cache is not None else s.capture(sc, seed=seed, pose=pose)
    return remember_scene(frame, sc)


def stream(scene, sensor, frames: int | None = None, poses=None, seed: int = 0, preset: str | None = None,
           cache: FrameCache | None = None, **params) -> list[Frame]:
    """The frames of one stream (one device state across them, as ``write_dataset(..., stream=True)``);
    ``poses``: 4 x 4 poses, trajectory indices or None (the scene's first ``frames`` trajectory poses, or the
    scene camera). See :meth:`FrameCache.stream`."""
    sc = scene_from_spec(scene)
    s = sensor_from_spec(sensor, preset, **params)
    if cache is not None:
        frames_out = cache.stream(sc, s, poses=poses, frames=frames, seed=seed)
    else:
        seed = check_seed(seed)
        state = {}
        frames_out = [s.capture(sc, seed=seed + i, pose=T, stream=state)
                      for i, T in enumerate(stream_poses(sc, poses, frames))]
    return [remember_scene(f, sc) for f in frames_out]
