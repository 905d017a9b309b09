"""Lazily computed dataclass fields, shared by :class:`simsensors.frame.Truth` and the renderer's views.

A field listed in ``_LAZY_FIELDS`` may hold a zero-argument callable instead of its value; the value is
computed on first access and kept. Pure Python, imports nothing of the package (frame and render both use it).
"""
from __future__ import annotations

_LAZY_FIELDS = frozenset({"normals_cam", "surface_id"})


def lazy_getattribute(self, name):
    """``__getattribute__`` for dataclasses whose heavy optional fields (``normals_cam``) may hold a
    zero-argument callable: it is evaluated on first access and the result kept. ``raw(obj, name)``
    reads the field without evaluating it (to hand it on lazily)."""
    v = object.__getattribute__(self, name)
    if name in _LAZY_FIELDS and callable(v):
        v = v()
        object.__setattr__(self, name, v)
    return v


def raw(obj, name):
    """A field's stored value without triggering lazy evaluation."""
    return object.__getattribute__(obj, name)
