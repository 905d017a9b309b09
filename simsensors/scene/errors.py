"""Scene errors that name the file, the object and the field."""
from __future__ import annotations

import difflib

__all__ = ["SceneError", "FieldError", "close_match", "did_you_mean", "with_suggestions"]


def close_match(word, choices, cutoff: float = 0.6, by=str) -> str | None:
    """The one of ``choices`` closest to ``word`` (:func:`difflib.get_close_matches` on ``by`` of each, e.g. a
    file's stem), or None: what a typo probably meant. The one place the package guesses a mistyped name
    (sensors, presets, parameters, scenes, scene keys and values)."""
    choices = list(choices)
    keys = [by(c) for c in choices]
    close = difflib.get_close_matches(by(word), keys, n=1, cutoff=cutoff)
    return choices[keys.index(close[0])] if close else None


def did_you_mean(word, choices, by=str) -> str:
    """``" (did you mean 'x'?)"`` for the choice closest to ``word`` (:func:`close_match`), or ``""`` when none
    is close."""
    close = close_match(word, choices, by=by)
    return f" (did you mean {close!r}?)" if close is not None else ""


def with_suggestions(words, choices) -> str:
    """``words`` joined by commas, each followed by its :func:`did_you_mean` hint: ``"nosie (did you mean
    'noise'?), foo"``."""
    return ", ".join(f"{w}{did_you_mean(w, choices)}" for w in words)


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
