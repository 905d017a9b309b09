"""The integrator registry: a name -> a builder ``(mi, imager, request) -> (integrator, postprocess)``, where
``postprocess(tensor)`` turns the rendered ``(H, W, C)`` array into a dict of named channels.

Each name is declared with the module that defines it (:data:`_MODULES`, :func:`declare_integrator`): the
built-in ``direct`` and ``path`` in :mod:`simsensors.render.mitsuba_backend`, the ToF phasor integrator
``tof`` in :mod:`simsensors.render.tof`. That module registers its builder with :func:`register_integrator`
when it is imported, which happens the first time the integrator is asked for (:func:`get_integrator`) or
listed. A declared integrator whose module fails to import is never skipped: :func:`get_integrator` raises
:class:`IntegratorUnavailableError` chained to the import error, :func:`list_integrators` leaves it out and
:func:`integrator_status` says why. Importing this module loads neither Mitsuba nor the backend.
"""
from __future__ import annotations

import importlib
from typing import Callable

__all__ = ["register_integrator", "declare_integrator", "get_integrator", "list_integrators", "integrator_status",
           "IntegratorUnavailableError"]

#: name -> builder, filled by :func:`register_integrator` as the defining modules are imported
_BUILDERS: dict[str, Callable] = {}
#: name -> the module that registers it
_MODULES: dict[str, str] = {
    "direct": "simsensors.render.mitsuba_backend",
    "path": "simsensors.render.mitsuba_backend",
    "tof": "simsensors.render.tof",
}


class IntegratorUnavailableError(ImportError):
    """A declared integrator that cannot be loaded: its module failed to import (``__cause__`` is that
    error) or did not register it."""


def register_integrator(name: str):
    """Decorator registering ``builder(mi, imager, request) -> (integrator, postprocess)`` under ``name``
    (declared with the builder's own module if it was not declared before)."""
    def deco(fn):
        _BUILDERS[name] = fn
        _MODULES.setdefault(name, fn.__module__)
        return fn
    return deco


def declare_integrator(name: str, module: str) -> None:
    """Declare that importing ``module`` registers the integrator ``name`` (a plugin outside this package);
    it is imported when the integrator is first asked for or listed."""
    if not (isinstance(name, str) and name and isinstance(module, str) and module):
        raise ValueError(f"declare_integrator needs a name and a module, got {name!r}, {module!r}")
    _MODULES[name] = module


def _load(name: str) -> Callable:
    if name in _BUILDERS:
        return _BUILDERS[name]
    mod = _MODULES[name]
    try:
        importlib.import_module(mod)
    except Exception as e:  # noqa: BLE001 - any failure of the module (ImportError, an error it raises) is reported
        raise IntegratorUnavailableError(f"integrator {name!r} is unavailable: importing {mod!r} failed with "
                                         f"{type(e).__name__}: {e}") from e
    if name not in _BUILDERS:
        raise IntegratorUnavailableError(f"integrator {name!r} is unavailable: module {mod!r} imported but did not "
                                         f"register it (@register_integrator({name!r}))")
    return _BUILDERS[name]


def get_integrator(name: str) -> Callable:
    """The builder of integrator ``name``, importing its module on first use. Raises ValueError for a name
    nobody declared and :class:`IntegratorUnavailableError` (chained to the import error) for one whose
    module cannot be loaded."""
    if name not in _MODULES and name not in _BUILDERS:
        raise ValueError(f"unknown integrator {name!r}; known: {list_integrators()}")
    return _load(name)


def integrator_status() -> dict[str, str | None]:
    """Every declared integrator (by name) -> None where it can be used, else why not (the import error)."""
    status = {}
    for n in sorted(set(_MODULES) | set(_BUILDERS)):
        try:
            _load(n)
            status[n] = None
        except IntegratorUnavailableError as e:
            status[n] = str(e)
    return status


def list_integrators() -> list[str]:
    """Names of the integrators usable in this installation (sorted); the ones declared but not loadable, and
    why, are in :func:`integrator_status`."""
    return [n for n, why in integrator_status().items() if why is None]
