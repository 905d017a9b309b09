"""Physics: the Mitsuba 3 backend and its integrators (the only package that imports mitsuba / drjit).

``simsensors.render.request`` is pure data; the backend imports Mitsuba only when it first renders
(:mod:`simsensors.render.variant`). Integrators are named in :mod:`simsensors.render.integrators`:
:func:`list_integrators` gives the usable ones, :func:`integrator_status` says why a declared one is not
(its module failed to import), :func:`register_integrator` / :func:`declare_integrator` add one.
"""
import collections
import contextlib
import copy
import hashlib
import json
import pickle

from ..scene import materials
from . import mitsuba_backend
from .integrators import (IntegratorUnavailableError, declare_integrator, get_integrator, integrator_status,
                          list_integrators, register_integrator)
from .request import (IMAGE_CHANNELS, TRUTH_CHANNELS, Imager, PointEmitter, ProjectorEmitter, RenderedView,
                      RenderRequest, SpotEmitter)


_MEMO = None      # (OrderedDict key -> views, max entries) while a render_memo block is active


@contextlib.contextmanager
def render_memo(max_entries: int = 4):
    """Within the block, :func:`render` answers a request identical to one of the last ``max_entries``
    (same scene content and materials, imagers, emitters, seed, variant) with a copy of that result
    instead of rendering again. Rendering is deterministic, so the result is the same bit for bit; the
    study uses it for presets that change only a sensor's processing (the D415's three presets render the
    same IR pair). Copies go out and in, so a caller that modifies the views it got cannot change the memo.
    """
    global _MEMO
    prev = _MEMO
    _MEMO = (collections.OrderedDict(), int(max_entries))
    try:
        yield
    finally:
        _MEMO = prev


def _request_key(request) -> str:
    scene = request.scene.to_dict() if hasattr(request.scene, "to_dict") else request.scene
    payload = (json.dumps(scene, sort_keys=True, default=str), sorted(materials._REGISTRY.items()),
               request.imagers, request.emitters, request.use_scene_lights, request.seed, request.variant,
               request.texture_prefilter)
    return hashlib.sha256(pickle.dumps(payload, protocol=4)).hexdigest()


def render(request):
    """Render a :class:`RenderRequest`; see :func:`simsensors.render.mitsuba_backend.render`."""
    if _MEMO is None:
        return mitsuba_backend.render(request)
    memo, size = _MEMO
    key = _request_key(request)
    if key in memo:
        memo.move_to_end(key)
        return copy.deepcopy(memo[key])
    views = mitsuba_backend.render(request)
    for v in views.values():
        getattr(v, "normals_cam")            # evaluate lazy fields before copying
    memo[key] = copy.deepcopy(views)
    while len(memo) > size:
        memo.popitem(last=False)
    return views


__all__ = ["render", "render_memo", "Imager", "RenderRequest", "RenderedView", "ProjectorEmitter", "PointEmitter",
           "SpotEmitter", "TRUTH_CHANNELS", "IMAGE_CHANNELS", "list_integrators", "integrator_status",
           "get_integrator", "register_integrator", "declare_integrator", "IntegratorUnavailableError"]
