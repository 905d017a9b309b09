"""Sensor base class: plan a render, render, process into a Frame.

A sensor subclass defines ``name``, a parameter dataclass ``Params`` (every physical constant cited in
its field comments), ``presets`` (name -> overrides), :meth:`plan` and :meth:`process`.

Every numeric field of ``Params`` declares the values it may take where it is defined, with one of the
field helpers here (a :class:`Rule` in the field's metadata)::

    @dataclass(frozen=True)
    class MyParams:
        width: int = count(640)                     # >= 1
        baseline_m: float = positive(0.05)          # > 0
        dot_fill: float = unit_interval(0.1)        # [0, 1]
        offset_m: tuple = vector(3, (0.0, 0.0, 0.0))   # three finite numbers

The constructor refuses values that break them (:func:`rule_problems`, naming the field, the value and the
rule) before anything is rendered; what needs more than one field's rule goes in the dataclass's
``__post_init__`` or in :meth:`Sensor.check_params`.
"""
from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import io
import math
import os
import resource
import textwrap
import time
import tokenize
import typing
from typing import ClassVar

import numpy as np

from .._lazy import raw
from ..frame import Frame
from ..geometry import MAX_COORDINATE_M, camera_pose_problem, rigid_transform_problem
from ..render import render
from ..render.request import TRUTH_CHANNELS, RenderRequest
from ..scene.camera import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE_PX, image_size_problem
from ..scene.errors import did_you_mean, with_suggestions
from ..scene.loading import object_containing
from ..scene.scene import Scene
from ..scene.surfaces import surface_ids
from .error_bands import expected_error as _expected_error

__all__ = ["Sensor", "seed_sequence", "check_seed", "Rule", "RULE_KEY", "rule", "finite", "positive", "non_negative",
           "at_least", "count", "in_range", "unit_interval", "open_unit", "percent", "fov", "one_of", "vector",
           "image_side", "samples", "pixels", "iterations", "MAX_ITERATIONS", "field_rules", "rule_problems",
           "UNIT_SUFFIXES", "param_unit", "field_comments", "param_listing",
           "check_rules", "check_image_size", "MAX_PARAMETER",
           "MAX_IMAGE_SIDE_PX", "MAX_IMAGE_PIXELS", "MAX_SPP", "available_memory_bytes"]


def _prefixed(sensor: str, e: Exception) -> str:
    """``e``'s message with the ``sensor 'x':`` prefix the base checks give, once."""
    msg = str(e)
    return msg if msg.startswith(f"sensor {sensor!r}") else f"sensor {sensor!r}: {msg}"


def seed_sequence(seed: int, *keys) -> np.random.Generator:
    """Independent, reproducible generator for ``(seed, keys...)``."""
    ints = [int(seed)] + [k if isinstance(k, int) else sum(ord(c) * 131 ** i for i, c in enumerate(str(k))) % 2**32
                          for k in keys]
    return np.random.default_rng(np.random.SeedSequence(ints))


def _allows_none(Params, f) -> bool:
    """Whether the annotation of field ``f`` admits None (``X | None``, ``Optional[X]``)."""
    try:
        hint = typing.get_type_hints(Params).get(f.name, f.type)
    except Exception:  # noqa: BLE001 - an unresolvable annotation: read its text
        hint = f.type
    if isinstance(hint, str):
        return "None" in hint or "Optional" in hint
    return type(None) in typing.get_args(hint) or hint is type(None)


def _nested_dataclass(Params, f) -> type | None:
    """The dataclass a field of ``Params`` holds (``cover: CoverParams | None``), or None."""
    if dataclasses.is_dataclass(f.default):
        return type(f.default)
    try:
        hint = typing.get_type_hints(Params).get(f.name)
    except Exception:  # noqa: BLE001 - an unresolvable annotation: no nested dataclass to name
        return None
    found = [a for a in (typing.get_args(hint) or (hint,)) if isinstance(a, type) and dataclasses.is_dataclass(a)]
    return found[0] if found else None


def _hint_example(Params, f):
    """A value of the plain type a ``X | None`` field holds besides None (``int | None`` -> 0), or None."""
    try:
        hint = typing.get_type_hints(Params).get(f.name)
    except Exception:  # noqa: BLE001 - an unresolvable annotation: nothing to go by
        return None
    for a in typing.get_args(hint) or (hint,):
        if a in (bool, int, float, str):
            return a()
    return None


def _check_param_types(sensor: str, Params, params: dict) -> None:
    """Refuse a user override whose type cannot be the field's: the field's default decides (a bool field
    takes only a bool, an int field an integer, a float field a number, a str field a string, a nested settings
    dataclass a table of its fields); a field whose default is None goes by its annotation (``int | None``: an
    integer or null). Without it, ``hole_filling="false"`` was a truthy string and silently left the filter on,
    and ``cover=4`` or ``denoise_radius_px=[]`` failed only after rendering."""
    bad = []
    for f in dataclasses.fields(Params):
        if f.name not in params:
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            continue
        v = params[f.name]
        if v is None and _allows_none(Params, f):
            continue  # e.g. ``fx: float | None``: None falls back to the field of view
        d = _hint_example(Params, f) if default is None else default
        if isinstance(d, bool):
            ok = isinstance(v, (bool, np.bool_))
            want = "true or false"
        elif isinstance(d, int):
            ok = isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))
            want = "an integer"
        elif isinstance(d, float):
            ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
            want = "a number"
        elif isinstance(d, str):
            ok = isinstance(v, str)
            want = "a string"
        elif isinstance(d, tuple):
            ok = isinstance(v, (tuple, list, np.ndarray))
            want = f"a list of {len(d)}"
        elif _nested_dataclass(Params, f) is not None:
            cls = _nested_dataclass(Params, f)     # a nested settings block: a table of its fields, or null
            ok = isinstance(v, (dict, cls))
            want = f"a table of {cls.__name__} fields"
        else:
            continue  # the Params' own checks decide (tuples' contents: their Rule)
        if not ok:
            want += " or null" if _allows_none(Params, f) else ""
            like = "" if dataclasses.is_dataclass(default) else f", like the default {default!r}"
            bad.append(f"{f.name}={v!r} ({type(v).__name__}; expected {want}{like})")
    if bad:
        raise ValueError(f"sensor {sensor!r}: parameter(s) of the wrong type: {'; '.join(bad)}")


# ---------------------------------------------------------------------------------------------------
# parameter rules: each numeric field of a parameter dataclass states the values it may take where it is
# defined, in its field metadata (``width: int = count(640)``, ``gain: float = positive(16.0)``); one
# checker (:func:`rule_problems`) reads them for every sensor and for the nested dataclasses
# (:class:`~simsensors.sensors.stereo.MatcherParams`, ...), which call :func:`check_rules` themselves.

#: the key of a field's :class:`Rule` in its ``dataclasses.field`` metadata
RULE_KEY = "simsensors.rule"


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


@dataclasses.dataclass(frozen=True)
class Rule:
    """The values a numeric parameter may take.

    A number inside the interval from ``lo`` to ``hi`` (each end closed unless ``lo_open`` / ``hi_open``),
    or, with ``choices``, equal to one of them; never NaN, infinite only where ``inf_ok`` (then ``+inf``
    alone: an unlimited range). With ``size``:
    a tuple (or list, array) of that many numbers, each finite and inside the interval, and non-decreasing
    where ``ordered`` (a lower and an upper limit). ``below`` / ``at_most`` name another field of the same
    dataclass this value must stay below / not exceed (checked once every field passes its own rule, and
    only where both are set). ``what`` names the kind of quantity in the message ("a percentage"),
    ``unit`` follows the interval ("deg"). ``Rule()``: any finite number.
    """

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    what: str = ""
    unit: str = ""
    inf_ok: bool = False
    size: int | None = None
    ordered: bool = False
    below: str | None = None
    at_most: str | None = None
    choices: tuple | None = None

    def text(self) -> str:
        """The rule in words, e.g. ``must be positive``, ``must lie in (0, 1]``, ``a percentage: must lie in
        [0, 100]``, ``each must be positive`` (a tuple)."""
        lo, hi = float(self.lo), float(self.hi)
        if self.choices is not None:
            s = f"be one of {', '.join(_fmt(c) for c in self.choices)}"
        elif math.isinf(lo) and math.isinf(hi):
            s = "be finite"
        elif math.isinf(hi):
            s = ("be positive" if lo == 0 and self.lo_open else "not be negative" if lo == 0
                 else f"{'exceed' if self.lo_open else 'be at least'} {_fmt(lo)}")
        elif math.isinf(lo):
            s = f"{'be below' if self.hi_open else 'be at most'} {_fmt(hi)}"
        else:
            s = f"lie in {'(' if self.lo_open else '['}{_fmt(lo)}, {_fmt(hi)}{')' if self.hi_open else ']'}"
        if self.unit:
            s += f" {self.unit}"
        s = f"each must {s}" if self.size is not None else f"must {s}"
        return f"{self.what}: {s}" if self.what else s

    def inside(self, x: float) -> bool:
        """Whether the number ``x`` (not NaN) satisfies the interval."""
        if math.isinf(x) and not (self.inf_ok and x > 0):
            return False
        if self.choices is not None:
            return any(x == float(c) for c in self.choices)
        lo_ok = x > self.lo if self.lo_open else x >= self.lo
        hi_ok = x < self.hi if self.hi_open else x <= self.hi
        return lo_ok and hi_ok

    def problem(self, name: str, value, default=dataclasses.MISSING) -> str | None:
        """What is wrong with ``value`` for the field ``name`` (None: nothing, or not a number to judge:
        None, a bool, a string, a nested dataclass; their own checks decide)."""
        if self.size is not None:
            return self._vector_problem(name, value, default)
        if value is None or not _is_number(value):
            return None
        try:
            x = float(value)
        except OverflowError:                      # an integer beyond any float
            return f"{name} is an integer of {len(str(abs(int(value))))} digits ({self.text()})"
        if math.isnan(x):
            return f"{name} is NaN ({self.text()})"
        if math.isinf(x) and not (self.inf_ok and x > 0):
            return f"{name}={value} (must be finite)"
        return None if self.inside(x) else f"{name}={value} ({self.text()})"

    def _vector_problem(self, name, value, default) -> str | None:
        if value is None or isinstance(value, (bool, np.bool_, str)):
            return None
        like = f", like the default {default!r}" if default is not dataclasses.MISSING else ""
        if (not isinstance(value, (tuple, list, np.ndarray)) or len(value) != self.size
                or not all(_is_number(x) for x in value)):
            return f"{name}={value!r} (expected {self.size} numbers{like})"
        try:
            xs = [float(x) for x in value]
        except OverflowError:
            return f"{name} holds an integer beyond any float ({self.text()})"
        if not all(math.isfinite(x) for x in xs):
            return f"{name}={value!r} (must be finite)"
        if not all(self.inside(x) for x in xs):
            return f"{name}={value!r} ({self.text()})"
        if self.ordered and any(a > b for a, b in zip(xs, xs[1:])):
            return f"{name}={value!r} (the lower limit must not exceed the upper one)"
        return None


def rule(default=dataclasses.MISSING, r: Rule | None = None, **kw) -> dataclasses.Field:
    """A dataclass field with ``default`` and the :class:`Rule` ``r`` (or ``Rule(**kw)``) in its metadata."""
    return dataclasses.field(default=default, metadata={RULE_KEY: r if r is not None else Rule(**kw)})


def finite(default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """Any finite number (an offset, a principal point, a phase)."""
    return rule(default, **kw)


def positive(default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """> 0: lengths and scales a sensor divides by, signal levels, gains, exposure times, a light's power."""
    return rule(default, lo=0.0, lo_open=True, **kw)


def non_negative(default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """>= 0: noise levels, spreads, penalties, tolerances, sizes and counts that may be 0 (off)."""
    return rule(default, lo=0.0, **kw)


def at_least(lo, default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """>= ``lo``."""
    return rule(default, lo=float(lo), **kw)


def count(default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """>= 1: something counted that must be there (image sizes, samples, disparities, frames)."""
    return rule(default, lo=1.0, **kw)


def in_range(lo, hi, default=dataclasses.MISSING, *, lo_open: bool = False, hi_open: bool = False,
             **kw) -> dataclasses.Field:
    """Between ``lo`` and ``hi``, each end closed unless ``lo_open`` / ``hi_open``."""
    return rule(default, lo=float(lo), hi=float(hi), lo_open=lo_open, hi_open=hi_open, **kw)


def unit_interval(default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """A fraction, share or contrast: [0, 1]."""
    return in_range(0, 1, default, **kw)


def open_unit(default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """(0, 1]: a share whose zero would stop what it scales."""
    return in_range(0, 1, default, lo_open=True, **kw)


def percent(default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """A percentage: [0, 100]."""
    return in_range(0, 100, default, what="a percentage", **kw)


def fov(default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """A field of view: (0, 180) deg."""
    return in_range(0, 180, default, lo_open=True, hi_open=True, what="a field of view", unit="deg", **kw)


def one_of(choices, default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """One of a few numbers (a mode, a kernel size, a side)."""
    return rule(default, choices=tuple(choices), **kw)


def vector(size: int, default=dataclasses.MISSING, *, positive: bool = False, **kw) -> dataclasses.Field:
    """A tuple of ``size`` finite numbers (each > 0 with ``positive``; ``ordered=True``: lower, upper)."""
    if positive:
        kw.update(lo=0.0, lo_open=True)
    return rule(default, size=int(size), **kw)


#: the most samples per pixel of a rendered image: 64 times the largest default (16 spp). Monte Carlo noise falls
#: as 1 / sqrt(spp), so 1024 spp leave 1/32 of one sample's, far below every modelled sensor noise, while render
#: time grows with spp (a 640 x 480 path-traced image: 3.9 s at 128 spp on 2 cores, so about 30 s at 1024)
MAX_SPP = 1024


#: the most passes of a filter or refinement, or frames fed to a filter, a parameter may ask for: each is a pass
#: over the image (a thousand are hundreds of seconds at VGA); the filters converge within a few (librealsense's
#: spatial filter offers 1-5 iterations)
MAX_ITERATIONS = 1000


def pixels(default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """A length in pixels (a filter's radius or window, a blur's sigma, a grain size): [0,
    :data:`MAX_IMAGE_SIDE_PX`]; a filter beyond the largest image's side means nothing, and OpenCV's filters
    allocate their kernels by it (a radius of 1e16 px was killed for memory)."""
    kw.setdefault("lo", 0.0)
    return rule(default, hi=float(MAX_IMAGE_SIDE_PX), unit="px", **kw)


def iterations(default=dataclasses.MISSING, lo: int = 0, **kw) -> dataclasses.Field:
    """A number of passes (filter iterations, refinement steps, frames fed to a filter): [``lo``,
    :data:`MAX_ITERATIONS`]."""
    return in_range(lo, MAX_ITERATIONS, default, what="a number of passes", **kw)


def image_side(default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """An image width or height: [1, :data:`MAX_IMAGE_SIDE_PX`] px (the pixel count is checked by the sensor)."""
    return in_range(1, MAX_IMAGE_SIDE_PX, default, what="an image side", unit="px", **kw)


def samples(default=dataclasses.MISSING, **kw) -> dataclasses.Field:
    """Samples per pixel of a rendered image: [1, :data:`MAX_SPP`]."""
    return in_range(1, MAX_SPP, default, what="samples per pixel", **kw)


def check_image_size(what: str, width, height) -> None:
    """Raise ValueError naming ``what`` (e.g. ``"the projector pattern"``) when an image of ``width`` x ``height``
    px is too large to render or hold (:func:`~simsensors.scene.camera.image_size_problem`). For sensors whose
    planning allocates an image from several parameters: call it in :meth:`Sensor.check_params`."""
    why = image_size_problem(width, height)
    if why:
        raise ValueError(f"{what} would be {why}")


@functools.lru_cache(maxsize=None)
def field_rules(cls: type) -> tuple:
    """``((field, Rule or None), ...)`` of the dataclass ``cls``, in field order."""
    return tuple((f, f.metadata.get(RULE_KEY)) for f in dataclasses.fields(cls))


#: the largest magnitude of a numeric parameter whose rule states no upper (or lower) limit: the largest default
#: is 8e4 (electrons), so 1e9 leaves four orders of magnitude; beyond, the models' float32 arithmetic overflows
#: or OpenCV's int arguments wrap (a read noise of 1.5e204 e-, a full well of 1.8e308, a speckle window of 1e20 px)
MAX_PARAMETER = 1e9


def _magnitude_problem(name: str, value, r: Rule) -> str | None:
    """A value beyond +-:data:`MAX_PARAMETER` on a side its rule leaves open, for a value that passed its rule."""
    if r.choices is not None or r.inf_ok or isinstance(value, (bool, np.bool_, str)) or value is None:
        return None
    xs = list(value) if isinstance(value, (tuple, list, np.ndarray)) else [value]
    if not all(_is_number(x) for x in xs):
        return None
    big = any((float(x) > MAX_PARAMETER and math.isinf(float(r.hi)))
              or (float(x) < -MAX_PARAMETER and math.isinf(float(r.lo))) for x in xs)
    if big:
        return f"{name}={value!r} (must stay within +-{MAX_PARAMETER:g}, the most any parameter may be)"
    return None


def _metres_problem(name: str, value, r: Rule) -> str | None:
    """A ``*_m`` value (or vector) beyond the coordinate cap, for a value that passed its rule."""
    if not name.endswith("_m") or r.inf_ok or isinstance(value, (bool, np.bool_, str)) or value is None:
        return None
    xs = list(value) if isinstance(value, (tuple, list, np.ndarray)) else [value]
    if all(_is_number(x) for x in xs) and any(abs(float(x)) > MAX_COORDINATE_M for x in xs):
        return (f"{name}={value!r} (metres within +-{MAX_COORDINATE_M:g}, the coordinates the renderer holds in "
                f"float32)")
    return None


def rule_problems(cls: type, values: dict) -> list[str]:
    """What is wrong with ``values`` (field name -> value; names that are no field of ``cls`` or are absent
    are skipped) by the rules the fields of ``cls`` declare: one message per field that breaks its rule
    (naming the field, the value and the rule), then, if there was none, one per broken order between two
    fields (``below`` / ``at_most``). A numeric field without a declared rule is held to ``Rule()`` (a
    finite number). A length in metres (a field named ``*_m``, as in scene files) also stays within the
    renderer's coordinate cap, +-:data:`~simsensors.geometry.MAX_COORDINATE_M` (an LED offset of 1e283 m gave
    non-finite weights after rendering), unless its rule admits infinity (no limit), and no value goes beyond
    +-:data:`MAX_PARAMETER` on a side its rule leaves open. The one parameter checker of the package."""
    bad, order = [], []
    for f, r in field_rules(cls):
        if f.name not in values:
            continue
        r = r if r is not None else Rule()
        v = values[f.name]
        why = r.problem(f.name, v, f.default) or _metres_problem(f.name, v, r) or _magnitude_problem(f.name, v, r)
        if why:
            bad.append(why)
        for other, equal_ok in ((r.below, False), (r.at_most, True)):
            if other is not None:
                order.append((f.name, other, equal_ok))
    if bad:
        return bad
    for lo_n, hi_n, equal_ok in order:
        lo, hi = values.get(lo_n), values.get(hi_n)
        if lo is None or hi is None or not (_is_number(lo) and _is_number(hi)):
            continue
        if not (float(lo) <= float(hi) if equal_ok else float(lo) < float(hi)):
            bad.append(f"{lo_n}={lo} must be {'at most' if equal_ok else 'below'} {hi_n}={hi}")
    return bad


def check_rules(obj, owner: str | None = None) -> None:
    """Raise ValueError if the dataclass instance ``obj`` breaks the rules its fields declare (for a
    parameter dataclass's ``__post_init__``); the message starts with ``owner`` (default: the class name)."""
    cls = type(obj)
    bad = rule_problems(cls, {f.name: getattr(obj, f.name) for f in dataclasses.fields(cls)})
    if bad:
        raise ValueError(f"{owner or cls.__name__}: parameter value(s) out of range: {'; '.join(bad)}")


# ---------------------------------------------------------------------------------------------------
# the parameter listing (``simsensors sensors NAME``): each field's value, unit, rule and its own comment

#: unit suffixes of parameter names (docs/conventions.md, "Units"): the one place a unit is read off a name
#: (``_<a>_per_<b>``: a / b, ``pattern_px_per_deg`` -> px/deg); a field's :class:`Rule` ``unit`` wins over it
UNIT_SUFFIXES = (("_w_sr", "W/sr"), ("_mhz", "MHz"), ("_pct", "%"), ("_deg", "deg"), ("_rad", "rad"),
                 ("_mm", "mm"), ("_px", "px"), ("_ms", "ms"), ("_us", "us"), ("_ns", "ns"), ("_m", "m"),
                 ("_s", "s"), ("_e", "e-"), ("_w", "W"))


def param_unit(name: str, r: Rule | None = None) -> str:
    """The unit of the parameter ``name``: its rule's ``unit`` where it states one, else the one its name's
    suffix gives (:data:`UNIT_SUFFIXES`: ``baseline_m`` -> ``m``, ``full_well_e`` -> ``e-``,
    ``disparity_units_per_px`` -> ``1/px``), else ``""`` (dimensionless or a count)."""
    if r is not None and r.unit:
        return r.unit
    head, per, tail = name.rpartition("_per_")
    if per:
        below = param_unit("_" + tail)
        if below:
            return f"{param_unit(head) or '1'}/{below}"
    return next((unit for suffix, unit in UNIT_SUFFIXES if name.endswith(suffix)), "")


@functools.lru_cache(maxsize=None)
def field_comments(cls: type) -> dict:
    """``{field: comment}`` of the dataclass ``cls`` (and the dataclasses it derives from): the comment at the end
    of each field's line (``width: int = count(640)  # ...``) and the comment lines indented under it. The
    comment blocks above fields (sources, tried and reverted) are not descriptions and are left out; so is
    everything where the source cannot be read (a frozen installation)."""
    out: dict = {}
    for klass in reversed(cls.__mro__):            # a subclass's comment wins over its base's
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            src = textwrap.dedent("".join(inspect.getsourcelines(klass)[0]))
            body = ast.parse(src).body[0].body
            comments = {}                          # line -> (column, text, whether the line holds only it)
            for tok in tokenize.generate_tokens(io.StringIO(src).readline):
                if tok.type == tokenize.COMMENT:
                    comments[tok.start[0]] = (tok.start[1], tok.string.lstrip("#").strip(),
                                              tok.line.lstrip().startswith("#"))
        except (OSError, TypeError, SyntaxError, tokenize.TokenError, IndexError, AttributeError):
            continue
        for node in body:
            if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
                continue
            own = [ln for ln in range(node.lineno, node.end_lineno + 1) if ln in comments and not comments[ln][2]]
            if not own:
                continue
            parts = [comments[ln][1] for ln in own]
            ln = node.end_lineno + 1
            # the comment goes on in comment lines indented beyond the field (a block at the field's own
            # indentation belongs to the next field)
            while ln in comments and comments[ln][2] and comments[ln][0] > node.col_offset:
                parts.append(comments[ln][1])
                ln += 1
            out[node.target.id] = " ".join(p for p in parts if p)
    return out


def param_listing(Params: type, values: dict | None = None) -> list[dict]:
    """One dict per field of the parameter dataclass ``Params``, in field order: ``name``, ``value`` (from
    ``values``, else the field's default; None where it has none), ``unit`` (:func:`param_unit`), ``rule`` (the
    values it may take, in words: its :class:`Rule`, ``true or false``, ``a string``, ``a table of <Class>
    fields``) and ``description`` (the field's comment in the source, :func:`field_comments`; ``""`` where it has
    none). What ``simsensors sensors NAME`` prints."""
    comments = field_comments(Params)
    rows = []
    for f, r in field_rules(Params):
        if values is not None and f.name in values:
            value = values[f.name]
        elif f.default is not dataclasses.MISSING:
            value = f.default
        elif f.default_factory is not dataclasses.MISSING:
            value = f.default_factory()
        else:
            value = None
        example = f.default if f.default is not dataclasses.MISSING and f.default is not None else (
            _hint_example(Params, f) if f.default is None else value)
        nested = _nested_dataclass(Params, f)
        if r is not None:
            text = r.text()
        elif nested is not None:
            text = f"a table of {nested.__name__} fields"
        elif isinstance(example, bool):
            text = "true or false"
        elif isinstance(example, str):
            text = "a string"
        elif _is_number(example):
            text = Rule().text()
        else:
            text = ""
        if text and _allows_none(Params, f):
            text += ", or null"
        rows.append({"name": f.name, "value": value, "unit": param_unit(f.name, r), "rule": text,
                     "description": comments.get(f.name, "")})
    return rows


def _check_param_ranges(sensor: str, Params, values: dict) -> None:
    """Refuse resolved parameter values (defaults, the preset, the user's overrides) that break the rules
    the fields of ``Params`` declare (:func:`rule_problems`), before anything is rendered. A sensor's own
    ``__post_init__`` and :meth:`Sensor.check_params` check what needs more than one field's rule."""
    bad = rule_problems(Params, values)
    if bad:
        raise ValueError(f"sensor {sensor!r}: parameter value(s) out of range: {'; '.join(bad)}")


# ---------------------------------------------------------------------------------------------------
# memory: what a capture would need at its peak, against what the machine has. Each figure is a measured peak
# with headroom (Mitsuba 3.9.1, LLVM backend, 2 cores: peak resident size of one capture, less the process
# before it), so the estimate errs high: the built-in sensors at their default sizes measure 0.05-1.4 GB and are
# estimated at 1.0-3.6 GB. A capture whose estimate exceeds the memory available is refused before it renders.

#: each imager's rendered channels kept until processing (about 7 float32 truth values and an RGB image a pixel)
OUTPUT_BYTES_PER_PIXEL = 64
#: the render of the exact truth (one sample a pixel; its film, the Dr.Jit tensor, the numpy copies): measured
#: 165-170 bytes a pixel (7.9 GB at 100000 x 480 px); renders run one after another, so the largest counts
RENDER_BYTES_PER_PIXEL = 512
#: an image rendered through the Monte Carlo denoiser (its feature render and filters): measured about 930 bytes
#: a pixel at 640 x 480; the ``direct`` and ``path`` integrators hold no per-sample memory (2 and 16 spp peak
#: alike at 2560 x 1920)
DENOISE_BYTES_PER_PIXEL = 2048
#: a custom integrator (the ToF's) keeps each sample's channels until it sums them per pixel: measured about 61
#: bytes a sample for the pulsed ToF's 11 channels (1280 x 960 px at 12 and 48 spp: 2.0 and 4.5 GB); 160 here,
#: for integrators with more channels
CUSTOM_BYTES_PER_SAMPLE = 160
#: ... and about 1000 bytes a pixel besides (its reductions and filters)
CUSTOM_BYTES_PER_PIXEL = 2048
#: the sensors' processing, per rendered pixel of every imager (noise, filters, matching in numpy): measured at
#: most 350 bytes a pixel (the OAK-D-Lite, its cost volume included; the D415 186 besides its volumes, the ToF
#: 144); a sensor with larger working volumes adds them (:meth:`Sensor.processing_bytes`)
PROCESS_BYTES_PER_PIXEL = 1024
#: what the process holds besides the capture is already in use, so it is not counted; this much is kept free
#: for the scene's geometry, Dr.Jit's kernel cache and the frame being written
BASE_BYTES = 512 * 2 ** 20


def _gib(n: float) -> str:
    return f"{n / 2 ** 30:.1f} GiB" if n >= 2 ** 30 else f"{n / 2 ** 20:.0f} MiB"


def _read_int(path: str) -> int | None:
    try:
        with open(path, encoding="ascii") as f:
            text = f.read().strip()
        return None if text == "max" else int(text)
    except (OSError, ValueError):
        return None


def _proc_field(path: str, key: str) -> int | None:
    """``key: <n> kB`` of a /proc file, in bytes."""
    try:
        with open(path, encoding="ascii") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _cgroup_stat(path: str, key: str) -> int:
    try:
        with open(path, encoding="ascii") as f:
            for line in f:
                k, _, v = line.partition(" ")
                if k == key:
                    return int(v)
    except (OSError, ValueError):
        pass
    return 0


def available_memory_bytes() -> tuple[int, str] | None:
    """``(bytes, where the figure comes from)``: the memory a capture may still use, the least of the kernel's
    ``MemAvailable`` (``/proc/meminfo``; elsewhere ``SC_AVPHYS_PAGES``), the control group's limit less its use
    (less reclaimable page cache), and the address-space limit ``RLIMIT_AS`` less this process's size; None where
    none can be read."""
    found = []
    avail = _proc_field("/proc/meminfo", "MemAvailable")
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    if avail is not None:
        found.append((avail, "available memory"))
    for limit_f, usage_f, stat_f, key in (
            ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current", "/sys/fs/cgroup/memory.stat",
             "inactive_file"),
            ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes",
             "/sys/fs/cgroup/memory/memory.stat", "total_inactive_file")):
        limit, usage = _read_int(limit_f), _read_int(usage_f)
        if limit is not None and usage is not None and limit < 2 ** 60:
            found.append((max(0, limit - usage + _cgroup_stat(stat_f, key)), "the control group's memory limit"))
            break
    soft = resource.getrlimit(resource.RLIMIT_AS)[0]
    if soft != resource.RLIM_INFINITY:
        size = _proc_field("/proc/self/status", "VmSize") or 0
        found.append((max(0, soft - size), "the address-space limit (ulimit -v)"))
    return min(found) if found else None


def _pixels(imager) -> int:
    return int(imager.intrinsics.width) * int(imager.intrinsics.height)


def _draws_samples(imager) -> bool:
    """Whether the imager renders a channel beyond the exact truth (which takes one sample a pixel)."""
    return any(c not in TRUTH_CHANNELS for c in imager.channels)


def check_seed(seed, what: str = "seed") -> int:
    """``seed`` as an int, or a ValueError naming it: a whole number (an int or numpy integer, not a bool, a
    float or a string) in [0, 2**63). Every random stream of a capture is derived from it
    (:func:`seed_sequence`); a negative one is refused by numpy's seed sequences, a float was cut silently."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"{what} must be a whole number >= 0, got {seed!r} ({type(seed).__name__})")
    if not 0 <= int(seed) < 2 ** 63:
        raise ValueError(f"{what} must be a whole number >= 0 (and below 2**63), got {seed}")
    return int(seed)


class Sensor:
    """Base of all sensors; see the module docstring."""

    name: ClassVar[str] = "sensor"
    Params: ClassVar[type] = None
    presets: ClassVar[dict] = {}
    default_preset: ClassVar[str | None] = None
    # True where :meth:`process` takes ``stream=`` (a dict carrying the device's processing state, e.g. a
    # temporal filter, from one frame of a stream to the next); others ignore a stream.
    streams_state: ClassVar[bool] = False

    def __init__(self, preset: str | None = None, **params):
        if preset is None:
            preset = self.default_preset
        if preset is not None and preset not in self.presets:
            raise ValueError(f"sensor {self.name!r} has no preset {preset!r}{did_you_mean(preset, self.presets)}; "
                             f"presets: {', '.join(sorted(self.presets)) or '(none)'}")
        overrides = dict(self.presets.get(preset, {})) if preset else {}
        names = {f.name for f in dataclasses.fields(self.Params)}
        unknown = sorted(set(params) - names)
        if unknown:
            raise ValueError(f"sensor {self.name!r}: unknown parameter(s) {with_suggestions(unknown, names)}; "
                             f"valid: {', '.join(sorted(names))}")
        _check_param_types(self.name, self.Params, params)
        overrides.update(params)
        _check_param_ranges(self.name, self.Params, {**{f.name: f.default for f in dataclasses.fields(self.Params)
                                                         if f.default is not dataclasses.MISSING}, **overrides})
        self.preset = preset
        try:
            self.params = self.Params(**overrides)
        except (ValueError, TypeError) as e:
            raise ValueError(_prefixed(self.name, e)) from None
        try:
            K = self.intrinsics   # a size or focal length the imager cannot have fails here, not at capture
        except NotImplementedError:
            K = None
        except (ValueError, TypeError) as e:
            raise ValueError(f"sensor {self.name!r}: its parameters give no valid image geometry: {e}") from None
        why = None if K is None else image_size_problem(K.width, K.height)
        if why:
            raise ValueError(f"sensor {self.name!r}: its depth image would be {why}")
        try:
            self.check_params()
        except (ValueError, TypeError) as e:
            raise ValueError(_prefixed(self.name, e)) from None

    def check_params(self) -> None:
        """Checks of the resolved parameters that need more than their names (a matcher's settings, the
        render choices), run by the constructor so that nothing is rendered with parameters the processing
        would refuse later. Raise ValueError; the base has none."""

    # -- to implement --------------------------------------------------------------------------------
    def plan(self, scene, T_world_cam: np.ndarray, seed: int) -> RenderRequest:
        raise NotImplementedError

    def process(self, views: dict, scene, T_world_cam: np.ndarray, seed: int) -> Frame:
        raise NotImplementedError

    # -- public --------------------------------------------------------------------------------------
    @property
    def intrinsics(self):
        """Intrinsics of the camera the depth is measured in (the depth imager)."""
        raise NotImplementedError

    @property
    def depth_intrinsics(self):
        """Intrinsics of the depth images a capture returns (``frame.intrinsics``): :attr:`intrinsics`, unless
        the device registers its depth onto another camera (a stereo camera's ``align_to_rgb``)."""
        return self.intrinsics

    def expected_error(self, z_m: float, incidence_deg: float = 0.0, surface: str = "matte") -> dict:
        """The depth error to expect on a flat target: ``{"bias_m", "sigma_m", "valid_fraction", "source"}``,
        measured on the simulator (:mod:`simsensors.sensors.error_bands`)."""
        return _expected_error(self, z_m, incidence_deg, surface)

    def capture(self, scene, seed: int = 0, pose: np.ndarray | None = None, stream: dict | None = None) -> Frame:
        """Capture one frame of ``scene``; deterministic for (scene, sensor parameters, seed, pose, stream).

        Parameters
        ----------
        scene : Scene
        seed : int
        pose : (4, 4) float64, optional
            ``T_world_cam`` of the sensor; defaults to the scene camera.
        stream : dict, optional
            State of the device's frame-to-frame processing (e.g. the D415's temporal filter), carried
            over from the previous frame of the same stream and updated in place; None: a fresh device,
            as for a single shot. Use :meth:`capture_stream` for a sequence.
        """
        seed = check_seed(seed)
        if not isinstance(scene, Scene):
            raise TypeError(f"scene must be a Scene (e.g. ss.load_scene(name)), got {type(scene).__name__}")
        if stream is not None and not isinstance(stream, dict):
            raise TypeError(f"stream must be a dict (the device state of a stream) or None, "
                            f"got {type(stream).__name__}")
        T = self._camera_pose(scene, pose)
        t0 = time.perf_counter()
        req = self.plan(scene, T, seed)
        self.check_request(req)
        t1 = time.perf_counter()
        views = render(req)
        t2 = time.perf_counter()
        if stream is not None and self.streams_state:
            frame = self.process(views, scene, T, seed, stream=stream)
        else:
            frame = self.process(views, scene, T, seed)
        t3 = time.perf_counter()
        frame.sensor, frame.preset, frame.seed = self.name, self.preset, int(seed)
        tr = frame.truth
        if raw(tr, "surface_id") is None and raw(tr, "instance_id") is not None:
            # which surface each truth pixel shows, computed on first use (simsensors.scene.surfaces)
            K, Tc = frame.intrinsics, frame.T_world_cam
            tr.surface_id = lambda: surface_ids(scene, tr.depth_m, tr.normals_cam, tr.instance_id, K, Tc)
        frame.meta.setdefault("timings_s", {}).update(
            {"plan": t1 - t0, "render": t2 - t1, "process": t3 - t2,
             **{f"render_{k}_{n}": s for k, v in views.items() for n, s in v.timings_s.items()}})
        return frame

    def _camera_pose(self, scene, pose) -> np.ndarray:
        """``T_world_cam`` of a capture: ``pose`` or the scene camera, a rigid transform within the coordinate
        cap, not inside an object; else ValueError."""
        T = scene.T_world_cam if pose is None else np.asarray(pose, dtype=np.float64)
        why = rigid_transform_problem(T)
        if why:
            raise ValueError(f"pose (T_world_cam) is not a rigid camera pose: {why}")
        why = camera_pose_problem(T)
        if why:
            raise ValueError(f"pose (T_world_cam): {why}")
        if pose is not None:
            hit = object_containing(scene, T[:3, 3])
            if hit is not None:
                raise ValueError(f"pose (T_world_cam): the camera at {T[:3, 3].round(4).tolist()} is inside "
                                 f"object {hit[0]} (kind '{hit[1].kind}') of scene {scene.name!r}")
        return T

    # -- resources ---------------------------------------------------------------------------------
    def processing_bytes(self, request: RenderRequest) -> int:
        """Memory (bytes) the sensor's processing of ``request``'s views needs: :data:`PROCESS_BYTES_PER_PIXEL`
        a rendered pixel; a sensor with larger working volumes (the stereo cameras' cost volumes) adds them."""
        return PROCESS_BYTES_PER_PIXEL * sum(_pixels(i) for i in request.imagers)

    def memory_estimate(self, request: RenderRequest) -> dict:
        """Bytes a capture of the planned ``request`` would need at its peak, by part, and ``total``:
        ``images`` (every imager's channels, kept until processing), ``render`` (the largest single render:
        the truth, a denoised image, or a custom integrator's samples), ``patterns`` (projector bitmaps and
        their copies), ``processing`` (:meth:`processing_bytes`) and ``reserve`` (:data:`BASE_BYTES`).
        High on purpose (see the constants)."""
        images = render_peak = 0
        for im in request.imagers:
            n = _pixels(im)
            images += n * OUTPUT_BYTES_PER_PIXEL
            peak = n * RENDER_BYTES_PER_PIXEL                    # the exact truth, or a plain direct/path image
            if _draws_samples(im):
                if getattr(im, "denoise", False):
                    peak = max(peak, n * DENOISE_BYTES_PER_PIXEL)
                if im.integrator not in ("direct", "path"):
                    peak = max(peak, n * (CUSTOM_BYTES_PER_PIXEL + int(im.spp) * CUSTOM_BYTES_PER_SAMPLE))
            render_peak = max(render_peak, peak)
        pat = sum(8 * int(np.asarray(e.pattern).size) for e in request.emitters if hasattr(e, "pattern"))
        est = {"images": int(images), "render": int(render_peak), "patterns": int(pat),
               "processing": int(self.processing_bytes(request)), "reserve": BASE_BYTES}
        est["total"] = sum(est.values())
        return est

    def check_request(self, request: RenderRequest) -> dict:
        """Refuse a planned capture that is too large to render (an imager's size or samples per pixel, a
        projector pattern's size) or that would need more memory than the machine has
        (:meth:`memory_estimate` against :func:`available_memory_bytes`), with a ValueError that names the
        sensor and says how much it would need; else return the estimate. :meth:`capture` calls it between
        planning and rendering."""
        for im in request.imagers:
            why = image_size_problem(im.intrinsics.width, im.intrinsics.height)
            if why:
                raise ValueError(f"sensor {self.name!r}: its {im.name!r} image would be {why}")
            if _draws_samples(im) and int(im.spp) > MAX_SPP:
                raise ValueError(f"sensor {self.name!r}: its {im.name!r} image would take {im.spp} samples per "
                                 f"pixel, more than the {MAX_SPP} an image may take")
            K = im.intrinsics
            if _draws_samples(im) and abs(K.fx - K.fy) > 1e-6 * K.fx:
                # the renderer's perspective camera has square pixels (mitsuba_backend._sensor)
                raise ValueError(f"sensor {self.name!r}: its {im.name!r} image needs square pixels to be rendered "
                                 f"(fx == fy), got fx={K.fx:g}, fy={K.fy:g}")
        for e in request.emitters:
            if hasattr(e, "pattern"):
                h, w = np.asarray(e.pattern).shape[:2]
                why = image_size_problem(w, h)
                if why:
                    raise ValueError(f"sensor {self.name!r}: its projector pattern would be {why}")
        est = self.memory_estimate(request)
        avail = available_memory_bytes()
        if avail is not None and est["total"] > avail[0]:
            size = ", ".join(f"{im.name} {im.intrinsics.width} x {im.intrinsics.height}"
                             + (f" at {im.spp} spp" if _draws_samples(im) else "") for im in request.imagers)
            parts = ", ".join(f"{k} {_gib(v)}" for k, v in est.items() if k != "total" and v)
            raise ValueError(f"sensor {self.name!r}: a capture ({size}) would need about {_gib(est['total'])} of "
                             f"memory ({parts}; an upper estimate), but {_gib(avail[0])} is available "
                             f"({avail[1]}); lower the image size or the samples per pixel")
        return est

    def check_capture(self, scene, seed: int = 0, pose: np.ndarray | None = None) -> dict:
        """What :meth:`capture` checks before it renders (the pose, the planned images and the memory they would
        need), without rendering: raises ValueError (TypeError for a scene that is no Scene) or returns the
        memory estimate. The command line runs it before it writes anything."""
        seed = check_seed(seed)
        if not isinstance(scene, Scene):
            raise TypeError(f"scene must be a Scene (e.g. ss.load_scene(name)), got {type(scene).__name__}")
        T = self._camera_pose(scene, pose)
        return self.check_request(self.plan(scene, T, seed))

    def capture_stream(self, scene, poses, seed: int = 0):
        """Frames of one stream along ``poses`` (a generator, one frame at a time).

        Frame ``i`` is captured at ``poses[i]`` with seed ``seed + i``; the device's frame-to-frame
        processing runs across the stream as on a streaming device (one filter object fed every frame, as
        a librealsense pipeline does): the temporal filters of the stereo cameras (D415, OAK-D-Lite) blend
        each frame's disparity with the previous output wherever they differ by less than their
        ``delta``, even while the camera moves.
        Sensors without such state (``streams_state`` False) give the same frames as independent captures.
        """
        seed = check_seed(seed)
        stream = {}
        for i, T in enumerate(poses):
            try:
                why = camera_pose_problem(T)
            except (ValueError, TypeError) as e:
                why = str(e)
            if why:
                raise ValueError(f"poses[{i}] (T_world_cam) cannot be a camera pose: {why}")
            yield self.capture(scene, seed=seed + i, pose=T, stream=stream)

    def describe(self) -> dict:
        """JSON-serialisable description (name, preset, all parameters) for manifests."""
        def plain(v):
            if isinstance(v, (tuple, list)):
                return [plain(x) for x in v]
            if isinstance(v, np.ndarray):
                return v.tolist()
            if dataclasses.is_dataclass(v):
                return {k: plain(x) for k, x in dataclasses.asdict(v).items()}
            return v
        return {"name": self.name, "preset": self.preset,
                "params": {f.name: plain(getattr(self.params, f.name)) for f in dataclasses.fields(self.params)}}

    def __repr__(self):
        return f"<{type(self).__name__} {self.name!r} preset={self.preset!r}>"
