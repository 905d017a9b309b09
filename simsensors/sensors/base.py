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

import dataclasses
import functools
import math
import time
import typing
from typing import ClassVar

import numpy as np

from ..frame import Frame
from ..geometry import rigid_transform_problem
from ..render import render
from ..render.request import RenderRequest
from ..scene.loading import object_containing
from ..scene.scene import Scene

__all__ = ["Sensor", "seed_sequence", "check_seed", "Rule", "RULE_KEY", "rule", "finite", "positive", "non_negative",
           "at_least", "count", "in_range", "unit_interval", "open_unit", "percent", "fov", "one_of", "vector",
           "field_rules", "rule_problems", "check_rules"]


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


def _check_param_types(sensor: str, Params, params: dict) -> None:
    """Refuse a user override whose type cannot be the field's: the field's default decides (a bool field
    takes only a bool, an int field an integer, a float field a number, a str field a string). Without it,
    ``hole_filling="false"`` was a truthy string and silently left the filter on."""
    bad = []
    for f in dataclasses.fields(Params):
        if f.name not in params or f.default is dataclasses.MISSING:
            continue
        v, d = params[f.name], f.default
        if v is None and _allows_none(Params, f):
            continue  # e.g. ``fx: float | None``: None falls back to the field of view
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
        else:
            continue  # None, dataclasses: the Params' own checks decide (tuples' contents: their Rule)
        if not ok:
            bad.append(f"{f.name}={v!r} ({type(v).__name__}; expected {want}, like the default {d!r})")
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
        x = float(value)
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
        xs = [float(x) for x in value]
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


@functools.lru_cache(maxsize=None)
def field_rules(cls: type) -> tuple:
    """``((field, Rule or None), ...)`` of the dataclass ``cls``, in field order."""
    return tuple((f, f.metadata.get(RULE_KEY)) for f in dataclasses.fields(cls))


def rule_problems(cls: type, values: dict) -> list[str]:
    """What is wrong with ``values`` (field name -> value; names that are no field of ``cls`` or are absent
    are skipped) by the rules the fields of ``cls`` declare: one message per field that breaks its rule
    (naming the field, the value and the rule), then, if there was none, one per broken order between two
    fields (``below`` / ``at_most``). A numeric field without a declared rule is held to ``Rule()`` (a
    finite number). The one parameter checker of the package."""
    bad, order = [], []
    for f, r in field_rules(cls):
        if f.name not in values:
            continue
        r = r if r is not None else Rule()
        why = r.problem(f.name, values[f.name], f.default)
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


def _check_param_ranges(sensor: str, Params, values: dict) -> None:
    """Refuse resolved parameter values (defaults, the preset, the user's overrides) that break the rules
    the fields of ``Params`` declare (:func:`rule_problems`), before anything is rendered. A sensor's own
    ``__post_init__`` and :meth:`Sensor.check_params` check what needs more than one field's rule."""
    bad = rule_problems(Params, values)
    if bad:
        raise ValueError(f"sensor {sensor!r}: parameter value(s) out of range: {'; '.join(bad)}")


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
            raise ValueError(f"sensor {self.name!r} has no preset {preset!r}; presets: "
                             f"{', '.join(sorted(self.presets)) or '(none)'}")
        overrides = dict(self.presets.get(preset, {})) if preset else {}
        names = {f.name for f in dataclasses.fields(self.Params)}
        unknown = sorted(set(params) - names)
        if unknown:
            raise ValueError(f"sensor {self.name!r}: unknown parameter(s) {', '.join(unknown)}; "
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
            self.intrinsics  # noqa: B018 - a size or focal length the imager cannot have fails here, not at capture
        except NotImplementedError:
            pass
        except (ValueError, TypeError) as e:
            raise ValueError(f"sensor {self.name!r}: its parameters give no valid image geometry: {e}") from None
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
        """Intrinsics of the depth output."""
        raise NotImplementedError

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
        T = scene.T_world_cam if pose is None else np.asarray(pose, dtype=np.float64)
        why = rigid_transform_problem(T)
        if why:
            raise ValueError(f"pose (T_world_cam) is not a rigid camera pose: {why}")
        if pose is not None:
            hit = object_containing(scene, T[:3, 3])
            if hit is not None:
                raise ValueError(f"pose (T_world_cam): the camera at {T[:3, 3].round(4).tolist()} is inside "
                                 f"object {hit[0]} (kind '{hit[1].kind}') of scene {scene.name!r}")
        t0 = time.perf_counter()
        req = self.plan(scene, T, seed)
        t1 = time.perf_counter()
        views = render(req)
        t2 = time.perf_counter()
        if stream is not None and self.streams_state:
            frame = self.process(views, scene, T, seed, stream=stream)
        else:
            frame = self.process(views, scene, T, seed)
        t3 = time.perf_counter()
        frame.sensor, frame.preset, frame.seed = self.name, self.preset, int(seed)
        frame.meta.setdefault("timings_s", {}).update(
            {"plan": t1 - t0, "render": t2 - t1, "process": t3 - t2,
             **{f"render_{k}_{n}": s for k, v in views.items() for n, s in v.timings_s.items()}})
        return frame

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
