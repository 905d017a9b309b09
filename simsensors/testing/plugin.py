"""The pytest plugin of simsensors (registered as ``simsensors`` through the ``pytest11`` entry point, so it is
active wherever simsensors is installed; ``-p no:simsensors`` turns it off). docs/testing.md describes it.

Fixtures (session-scoped factories):

* ``ss_scene(spec) -> Scene``: a built-in name, a scene file path, TOML text, a dict or a Scene;
* ``ss_capture(scene, sensor, seed=0, pose=None, preset=None, **params) -> Frame``: one capture, from the
  render cache where it holds it;
* ``ss_stream(scene, sensor, frames=N, poses=None, seed=0, preset=None, **params) -> list[Frame]``: one stream
  (the device's temporal state across the frames);
* ``ss_cache``: the :class:`~simsensors.dataset.cache.FrameCache` in use, or None when it is off.

A sensor whose optional dependency is missing skips the test with the reason (the fixtures, and the marker
``@pytest.mark.ss_sensor("name", ...)``); an unknown sensor name fails.

The cache: ``--simsensors-cache DIR``, else ``$SIMSENSORS_CACHE``, else pytest's cache directory
(``.pytest_cache/d/simsensors``); ``--simsensors-no-cache`` or ``SIMSENSORS_CACHE=off`` turn it off.

Importing this module loads none of the renderer, Open3D or OpenCV (pytest imports it at every start).
"""
from __future__ import annotations

from pathlib import Path

import pytest

from ..dataset.cache import CacheError, FrameCache, default_cache_dir, env_cache_setting
from ..sensors import SensorUnavailableError
from .kit import capture, scene_from_spec, sensor_unavailable, stream

_KEY = pytest.StashKey[dict]()


def pytest_addoption(parser):
    group = parser.getgroup("simsensors", "simsensors test kit (render cache)")
    group.addoption("--simsensors-cache", metavar="DIR", default=None,
                    help="directory of the simsensors render cache (default: $SIMSENSORS_CACHE, else pytest's "
                         "cache directory .pytest_cache/d/simsensors)")
    group.addoption("--simsensors-no-cache", action="store_true", default=False,
                    help="capture every frame again, without the simsensors render cache "
                         "(also SIMSENSORS_CACHE=off)")


def pytest_configure(config):
    config.addinivalue_line("markers", "ss_sensor(*names): skip the test, with the reason, when one of these "
                                       "simsensors sensors cannot be loaded here (a missing optional dependency)")
    state = {"cache": None, "resolved": False, "why": None}
    config.stash[_KEY] = state
    opt = config.getoption("simsensors_cache", None)
    if opt and not config.getoption("simsensors_no_cache", False):
        root = Path(opt).expanduser()
        if not root.is_absolute():
            root = Path(config.invocation_params.dir) / root
        try:
            state["cache"] = FrameCache(root)
        except CacheError as e:
            raise pytest.UsageError(f"--simsensors-cache: {e}") from None
        state["resolved"], state["why"] = True, "--simsensors-cache"


def _resolve(config) -> FrameCache | None:
    state = config.stash[_KEY]
    if state["resolved"]:
        return state["cache"]
    state["resolved"] = True
    if config.getoption("simsensors_no_cache", False):
        state["why"] = "--simsensors-no-cache"
        return None
    env_dir, off = env_cache_setting()
    if off:
        state["why"] = "SIMSENSORS_CACHE=off"
        return None
    if env_dir is not None:
        root, state["why"] = env_dir, "SIMSENSORS_CACHE"
    elif getattr(config, "cache", None) is not None:
        root, state["why"] = Path(config.cache.mkdir("simsensors")), "pytest's cache directory"
    else:
        root, state["why"] = default_cache_dir(), "the user cache directory"
    try:
        state["cache"] = FrameCache(root)
    except CacheError as e:
        raise pytest.UsageError(f"simsensors render cache ({state['why']}): {e}") from None
    return state["cache"]


def pytest_runtest_setup(item):
    for mark in item.iter_markers("ss_sensor"):
        for name in mark.args:
            try:
                why, wrong = sensor_unavailable(name), None
            except ValueError as e:              # an unknown name is a typo: it fails, never skips
                why, wrong = None, str(e)
            if wrong:
                pytest.fail(f"@pytest.mark.ss_sensor: {wrong}", pytrace=False)
            if why:
                pytest.skip(why)


def _skipping(fn, *args, **kwargs):
    try:
        return fn(*args, **kwargs)
    except SensorUnavailableError as e:
        pytest.skip(str(e))


@pytest.fixture(scope="session")
def ss_cache(pytestconfig) -> FrameCache | None:
    """The render cache of this run (:class:`~simsensors.dataset.cache.FrameCache`), None when it is off."""
    return _resolve(pytestconfig)


@pytest.fixture(scope="session")
def ss_scene():
    """``ss_scene(spec) -> Scene``: a built-in scene name, a scene file path, TOML text, a dict or a Scene."""
    return scene_from_spec


@pytest.fixture(scope="session")
def ss_capture(ss_cache):
    """``ss_capture(scene, sensor, seed=0, pose=None, preset=None, **params) -> Frame``: ``scene`` as
    ``ss_scene`` takes it, ``sensor`` a name (``params`` its parameters) or a Sensor; from the render cache where
    it holds the frame. A sensor that cannot be loaded here skips the test with the reason."""

    def _capture(scene, sensor, seed: int = 0, pose=None, preset: str | None = None, **params):
        return _skipping(capture, scene, sensor, seed=seed, pose=pose, preset=preset, cache=ss_cache, **params)

    return _capture


@pytest.fixture(scope="session")
def ss_stream(ss_cache):
    """``ss_stream(scene, sensor, frames=N, poses=None, seed=0, preset=None, **params) -> list[Frame]``: one
    stream (frame ``i`` with seed ``seed + i``; ``poses`` 4 x 4 poses, trajectory indices or None for the
    scene's trajectory or its camera), from the render cache where it holds the frames."""

    def _stream(scene, sensor, frames: int | None = None, poses=None, seed: int = 0, preset: str | None = None,
                **params):
        return _skipping(stream, scene, sensor, frames=frames, poses=poses, seed=seed, preset=preset,
                         cache=ss_cache, **params)

    return _stream


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    state = config.stash.get(_KEY, None)
    cache = state and state["cache"]
    if cache is None or not any(cache.stats.values()):
        return
    s = cache.stats
    terminalreporter.write_line(
        f"simsensors render cache {cache.root} ({state['why']}): {s['hits']} hit(s), {s['misses']} miss(es), "
        f"{s['stored']} stored" + (f", {s['not_stored']} not stored" if s["not_stored"] else ""))
