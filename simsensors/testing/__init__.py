"""The test kit for users of simsensors: a pytest plugin, a render cache and assertion helpers.

* the pytest plugin (``simsensors.testing.plugin``, active wherever simsensors is installed): the fixtures
  ``ss_scene``, ``ss_capture``, ``ss_stream``, ``ss_cache`` and the marker ``ss_sensor``;
* assertions with readable failure messages: :func:`assert_plane`, :func:`assert_sphere`,
  :func:`assert_depth_close`; masks by surface name: :func:`surface_mask`, :func:`find_surface`;
* the render cache: :class:`FrameCache` (``simsensors.dataset.cache``), also outside pytest;
* the fixtures as functions: :func:`capture`, :func:`stream`, :func:`scene_from_spec`.

docs/testing.md describes them with a worked example. The assertions (and the metrology library under them,
about half a second to import) load on first use: pytest imports this package at every start, through the
plugin, wherever simsensors is installed.
"""
from .._optional import LazyModule
from ..dataset.cache import CacheError, FrameCache, default_cache_dir, frame_key
from .kit import capture, remember_scene, scene_from_spec, scene_of, sensor_from_spec, sensor_unavailable, stream

#: simsensors.testing.assertions, imported when one of its names is first used
_assertions = LazyModule("simsensors.testing.assertions", "pip install simsensors")
_LAZY = ("assert_plane", "assert_sphere", "assert_depth_close", "surface_mask", "find_surface")

__all__ = ["assert_plane", "assert_sphere", "assert_depth_close", "surface_mask", "find_surface", "remember_scene",
           "scene_of", "FrameCache", "CacheError", "default_cache_dir", "frame_key", "capture", "stream",
           "scene_from_spec", "sensor_from_spec", "sensor_unavailable"]


def __getattr__(name):
    if name in _LAZY:
        return getattr(_assertions, name)
    raise AttributeError(f"module 'simsensors.testing' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
