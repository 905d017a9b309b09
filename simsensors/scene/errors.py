"""Scene errors that name the file, the object and the field."""
from __future__ import annotations

__all__ = ["SceneError", "FieldError"]


class SceneError(ValueError):
    """Invalid scene description.

    The message always reads ``<source>: <where>: <what is wrong>``, e.g.
    ``scenes/x.toml: objects[2] (kind 'sphere'): field 'radius_m': expected a positive number, got -1``.
    """

    def __init__(self, message: str, source: str = "<scene>", where: str = "", field: str | None = None):
        self.source, self.where, self.field, self.reason = source, where, field, message
        parts = [source]
        if where:
            parts.append(where)
        if field:
            parts.append(f"field '{field}'")
        parts.append(message)
        super().__init__(": ".join(parts))


class FieldError(ValueError):
    """What is wrong with one field of a scene object built in Python (e.g. a mesh whose ``scale`` takes it
    beyond the coordinate cap); the scene loader turns it into a :class:`SceneError` naming the scene file, the
    object and this field. The message reads ``field '<field>': <reason>``."""

    def __init__(self, reason: str, field: str):
        self.reason, self.field = reason, field
        super().__init__(f"field '{field}': {reason}")
