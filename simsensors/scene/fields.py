"""Typed, strict readers for TOML tables: every error names the source, the object and the field,
and unknown keys are rejected (a mistyped key never silently falls back to a default)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..geometry import MAX_COORDINATE_M
from .errors import SceneError, close_match, did_you_mean, with_suggestions

__all__ = ["Table", "REQUIRED"]

#: the largest coordinate or length (metres) a scene may hold: the renderer computes in float32, whose
#: spacing at 1e5 m is about 8 mm, and a value of 1e30 renders nothing without a word
MAX_LENGTH_M = MAX_COORDINATE_M   # 1e5 m: the one cap (simsensors.geometry)
#: the smallest positive length (metres) of an object: below a micrometre it is a typo (float32 spacing near
#: 1 m is 6e-8 m, so such an object cannot be told from its neighbourhood)
MIN_LENGTH_M = 1e-6

REQUIRED = object()


def _finite_number(x) -> bool:
    """A finite int or float (not a bool); an integer beyond any float (TOML allows 10**400) is not one."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


def _short(v) -> str:
    """``repr(v)``, at most 200 characters (a 400-digit integer, a long list)."""
    r = repr(v)
    return r if len(r) <= 200 else r[:197] + "..."


class Table:
    """Wraps one TOML table; call the typed getters, then :meth:`done` to reject unknown keys."""

    def __init__(self, data: Any, source: str, where: str):
        if not isinstance(data, dict):
            raise SceneError(f"expected a table, got {type(data).__name__}", source, where)
        self.data, self.source, self.where = data, source, where
        self._seen: set[str] = set()
        #: the keys this table's kind takes (an object kind's fields), where the reader knows them: a missing
        #: required key's message names a present key close to it as a typo only if it is none of these
        self.fields: frozenset[str] = frozenset()

    def error(self, message: str, field: str | None = None) -> SceneError:
        return SceneError(message, self.source, self.where, field)

    def has(self, name: str) -> bool:
        return name in self.data

    def _get(self, name: str, default):
        self._seen.add(name)
        if name not in self.data:
            if default is REQUIRED:
                # a key not read yet and no field of the kind, close to the missing one: name it as the typo
                typo = close_match(name, [k for k in self.data
                                          if isinstance(k, str) and k not in self._seen and k not in self.fields])
                raise self.error("missing required field" + (f" (found {typo!r}: a typo?)" if typo else ""), name)
            return default, False
        return self.data[name], True

    def raw(self, name: str, default=REQUIRED):
        return self._get(name, default)[0]

    def number(self, name: str, default=REQUIRED, *, positive=False, nonneg=False,
               lo: float | None = None, hi: float | None = None) -> float:
        v, present = self._get(name, default)
        if not present:
            return v
        if not _finite_number(v):
            raise self.error(f"expected a number, got {_short(v)}", name)
        v = float(v)
        if positive and v <= 0:
            raise self.error(f"expected a positive number, got {v!r}", name)
        self._check_length(name, [v], positive)
        if nonneg and v < 0:
            raise self.error(f"expected a non-negative number, got {v!r}", name)
        if lo is not None and v < lo or hi is not None and v > hi:
            raise self.error(f"expected a value in [{lo}, {hi}], got {v!r}", name)
        return v

    def integer(self, name: str, default=REQUIRED, *, lo: int | None = None, hi: int | None = None) -> int:
        v, present = self._get(name, default)
        if not present:
            return v
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise self.error(f"expected an integer, got {_short(v)}", name)
        v = int(v)
        if lo is not None and v < lo or hi is not None and v > hi:
            raise self.error(f"expected an integer in [{lo}, {hi}], got {_short(v)}", name)
        return v

    def vector(self, name: str, n: int = 3, default=REQUIRED, *, positive=False) -> tuple:
        v, present = self._get(name, default)
        if not present:
            return v
        if isinstance(v, np.ndarray) and v.ndim == 1:
            v = v.tolist()                      # a numpy vector is a list of numbers to a user
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise self.error(f"expected a list of {n} numbers, got {v!r}", name)
        out = []
        for x in v:
            if not _finite_number(x):
                raise self.error(f"expected a list of {n} numbers, got {_short(v)}", name)
            if positive and x <= 0:
                raise self.error(f"expected {n} positive numbers, got {v!r}", name)
            out.append(float(x))
        self._check_length(name, out, positive)
        return tuple(out)

    def _check_length(self, name: str, values, positive: bool) -> None:
        """Metre-valued fields (``*_m``): within +-:data:`MAX_LENGTH_M`, and a positive length at least
        :data:`MIN_LENGTH_M`."""
        if not name.endswith("_m"):
            return
        if any(abs(x) > MAX_LENGTH_M for x in values):
            raise self.error(f"expected metres within +-{MAX_LENGTH_M:g} (the renderer computes in float32), got "
                             f"{values if len(values) > 1 else values[0]!r}", name)
        if positive and any(x < MIN_LENGTH_M for x in values):
            raise self.error(f"expected a length of at least {MIN_LENGTH_M:g} m, got "
                             f"{values if len(values) > 1 else values[0]!r}", name)

    def string(self, name: str, default=REQUIRED, *, choices=None) -> str:
        v, present = self._get(name, default)
        if not present:
            return v
        if not isinstance(v, str):
            raise self.error(f"expected a string, got {v!r}", name)
        if choices is not None and v not in choices:
            raise self.error(f"unknown value {v!r}{did_you_mean(v, choices)}; expected one of: "
                             f"{', '.join(sorted(choices))}", name)
        return v

    def boolean(self, name: str, default=REQUIRED) -> bool:
        v, present = self._get(name, default)
        if present and not isinstance(v, bool):
            raise self.error(f"expected true or false, got {v!r}", name)
        return v

    def done(self) -> None:
        unknown = sorted(set(self.data) - self._seen)
        if unknown:
            # every key the readers asked for is in _seen: the keys this table takes
            raise self.error(f"unknown field(s): {with_suggestions(unknown, sorted(self._seen))}", unknown[0])
