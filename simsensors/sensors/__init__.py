"""Sensor models. Each is registered by name as ``"module:Class"``; its module is imported when the sensor is
first asked for or listed.

A registered sensor whose module fails to import is never hidden: :func:`make_sensor` and
:func:`sensor_class` raise :class:`SensorUnavailableError` chained to the import error, :func:`list_sensors`
leaves it out and :func:`sensor_status` says why.
"""
from __future__ import annotations

import importlib

from ..scene.errors import did_you_mean
from .base import Sensor

__all__ = ["list_sensors", "make_sensor", "Sensor", "register_sensor", "sensor_class", "sensor_status",
           "SensorUnavailableError"]

# name -> "module:Class"
_REGISTRY = {
    "ideal": "simsensors.sensors.ideal:IdealSensor",
    "basler_tof": "simsensors.sensors.tof:BaslerToF",
    "d415": "simsensors.sensors.realsense:D415",
    "oak_d_lite": "simsensors.sensors.oak:OakDLite",
    "xtion": "simsensors.sensors.structured_light:Xtion",
    "pepper_xtion": "simsensors.sensors.structured_light:PepperXtion",
    "monocular": "simsensors.sensors.monocular:Monocular",
}


class SensorUnavailableError(ImportError):
    """A registered sensor that cannot be loaded: its module failed to import (``__cause__`` is that error)
    or has no such :class:`Sensor` class."""


def register_sensor(name: str, target: str) -> None:
    """Register ``"module:Class"`` (a :class:`Sensor` subclass) under ``name``; the module is imported when
    the sensor is first asked for (:func:`make_sensor`) or listed (:func:`list_sensors`)."""
    mod, sep, cls = str(target).partition(":")
    if not (isinstance(name, str) and name and sep and mod and cls):
        raise ValueError(f"register_sensor needs a name and a 'module:Class' target, got {name!r}, {target!r}")
    _REGISTRY[name] = target


def _order(names) -> list[str]:
    return sorted(names, key=lambda n: (n != "ideal", n))


def _load(name: str) -> type:
    target = _REGISTRY[name]
    mod, _, cls = target.partition(":")
    try:
        module = importlib.import_module(mod)
    except Exception as e:  # noqa: BLE001 - any failure of the module (ImportError, an error it raises) is reported
        raise SensorUnavailableError(f"sensor {name!r} ({target}) is unavailable: importing {mod!r} failed with "
                                     f"{type(e).__name__}: {e}") from e
    c = getattr(module, cls, None)
    if not (isinstance(c, type) and issubclass(c, Sensor)):
        raise SensorUnavailableError(f"sensor {name!r} ({target}) is unavailable: module {mod!r} has no Sensor "
                                     f"class {cls!r}")
    return c


def sensor_status() -> dict[str, str | None]:
    """Every registered sensor (``ideal`` first, then by name) -> None where it can be made, else why not
    (the error its module raised on import), e.g. ``{"ideal": None, ..., "kinect": "sensor 'kinect'
    (mypkg.kinect:Kinect) is unavailable: importing 'mypkg.kinect' failed with ModuleNotFoundError: ..."}``."""
    status = {}
    for n in _order(_REGISTRY):
        try:
            _load(n)
            status[n] = None
        except SensorUnavailableError as e:
            status[n] = str(e)
    return status


def list_sensors() -> list[str]:
    """Names of the sensors that can be made in this installation (``ideal`` first); the ones registered but
    not loadable, and why, are in :func:`sensor_status`."""
    return [n for n, why in sensor_status().items() if why is None]


def sensor_class(name: str) -> type:
    """The :class:`Sensor` subclass registered as ``name``. Raises ValueError for a name nobody registered and
    :class:`SensorUnavailableError` (chained to the import error) for one whose module cannot be loaded."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown sensor {name!r}{did_you_mean(name, list(_REGISTRY))}; available: "
                         f"{', '.join(list_sensors())}")
    return _load(name)


def make_sensor(name: str, preset: str | None = None, **params) -> Sensor:
    """Create a sensor by name, e.g. ``make_sensor("d415", preset="high_accuracy")``.

    Unknown names or presets raise ``ValueError`` listing the valid ones; a registered sensor whose module
    fails to import raises :class:`SensorUnavailableError` with that import error as its cause."""
    return sensor_class(name)(preset=preset, **params)
