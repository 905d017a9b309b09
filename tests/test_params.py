"""Every numeric parameter of every sensor states the values it may take where it is defined (a Rule in the
field's metadata, simsensors.sensors.base), and one checker refuses values outside it, naming the field."""
from __future__ import annotations

import dataclasses
import importlib
import math
import pkgutil
import typing

import numpy as np
import pytest

import simsensors as ss
import simsensors.sensors as S
from simsensors.sensors.base import (RULE_KEY, Rule, check_rules, count, field_rules, finite, fov, in_range,
                                     non_negative, one_of, percent, positive, rule_problems, unit_interval, vector)

#: dataclasses of simsensors.sensors that hold no parameters: results and a filter's state across frames
NOT_PARAMETERS = {"SpeckleMatch", "MatchResult", "TemporalFilter", "Rule"}


def _resolved(cls) -> dict:
    return typing.get_type_hints(cls)


def _parts(t) -> list:
    return [a for a in (typing.get_args(t) or (t,)) if a is not type(None)]


def numeric_fields(cls) -> list:
    """Fields of ``cls`` that hold a number or a tuple of numbers (``X | None`` included)."""
    hints, out = _resolved(cls), []
    for f in dataclasses.fields(cls):
        parts = _parts(hints[f.name])
        if not parts or any(p in (bool, str) or dataclasses.is_dataclass(p) for p in parts):
            continue
        if all(p in (int, float) for p in parts):
            out.append(f)
        elif parts == [tuple] and (f.default is dataclasses.MISSING or all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in f.default)):
            out.append(f)
    return out


def _is_int(cls, f) -> bool:
    return _parts(_resolved(cls)[f.name]) == [int]


def _instances() -> dict:
    """A valid instance of every parameter dataclass reachable from the registered sensors (their Params,
    the matcher and imager settings the stereo cameras build, nested dataclass fields such as the Pepper
    cover) -> (instance, the sensor whose ``Params`` it is, or None)."""
    out = {}
    for name in ss.list_sensors():
        s = ss.make_sensor(name)
        out.setdefault(type(s.params), (s.params, name))
        for m in ("matcher_params", "imager_model"):
            if hasattr(s, m):
                v = getattr(s, m)()
                out.setdefault(type(v), (v, None))
    stack = [inst for inst, _ in out.values()]
    while stack:
        inst = stack.pop()
        for f in dataclasses.fields(inst):
            v = getattr(inst, f.name)
            if dataclasses.is_dataclass(v) and type(v) not in out:
                out[type(v)] = (v, None)
                stack.append(v)
    return out


INSTANCES = _instances()
CASES = [(cls, f) for cls in INSTANCES for f in numeric_fields(cls)]


def test_the_walk_reaches_every_parameter_dataclass_of_the_sensors_package():
    """A new dataclass in simsensors.sensors is either reached from a sensor (and checked below) or named
    here as holding no parameters."""
    found = set()
    for m in pkgutil.iter_modules(S.__path__):
        mod = importlib.import_module(f"simsensors.sensors.{m.name}")
        found |= {v for v in vars(mod).values()
                  if isinstance(v, type) and dataclasses.is_dataclass(v) and v.__module__ == mod.__name__}
    missing = sorted(c.__qualname__ for c in found if c not in INSTANCES and c.__name__ not in NOT_PARAMETERS)
    assert not missing, f"parameter dataclasses no sensor reaches (or add them to NOT_PARAMETERS): {missing}"
    names = {c.__name__ for c in INSTANCES}
    assert {"IdealParams", "BaslerToFParams", "D415Params", "OakDLiteParams", "XtionParams", "PepperXtionParams",
            "CoverParams", "MonocularParams", "MatcherParams", "ImagerModel"} <= names
    assert len(CASES) > 250


def test_every_numeric_field_declares_its_rule():
    missing = [f"{cls.__name__}.{f.name}" for cls, f in CASES if not isinstance(f.metadata.get(RULE_KEY), Rule)]
    assert not missing, f"numeric fields without a declared rule: {missing}"


def _outside(r: Rule, default) -> list:
    """Values just outside rule ``r`` (and far outside)."""
    vals = [math.nan, -math.inf] + ([] if r.inf_ok else [math.inf])
    if r.choices is not None:
        cs = sorted(float(c) for c in r.choices)
        vals += [cs[0] - 1, cs[-1] + 1] + [c + 0.5 for c in cs[:1]]
        vals += [x for x in range(int(cs[0]), int(cs[-1]) + 1) if float(x) not in cs]
    else:
        if math.isfinite(r.lo):
            vals += ([r.lo] if r.lo_open else []) + [r.lo - 1, r.lo - 0.5, r.lo - 1e6]
        if math.isfinite(r.hi):
            vals += ([r.hi] if r.hi_open else []) + [r.hi + 1, r.hi + 0.5, r.hi + 1e6]
    if r.size is None:
        return vals
    base = list(default) if isinstance(default, tuple) else [r.lo + 1 if math.isfinite(r.lo) else 1.0] * r.size
    out = [tuple(base[:i] + [v] + base[i + 1:]) for v in vals for i in range(r.size)]
    out += [tuple(base[:-1]), tuple(base) + (base[-1],), ("a",) * r.size]
    if r.ordered and base[0] != base[-1]:
        out.append(tuple(reversed(base)))
    return out


@pytest.mark.parametrize("cls, f", CASES, ids=[f"{c.__name__}.{f.name}" for c, f in CASES])
def test_each_rule_refuses_values_outside_it_naming_the_field(cls, f):
    """e.g. a ``positive`` field refuses 0, -1 and NaN: in the checker, when the sensor is made (the user's
    path) and when the dataclass itself is built; the error names the field."""
    r = f.metadata[RULE_KEY]
    inst, sensor = INSTANCES[cls]
    default = getattr(inst, f.name)
    assert not rule_problems(cls, {f.name: default}), "the default must satisfy its own rule"
    bad_values = _outside(r, default)
    assert bad_values
    for bad in bad_values:
        why = rule_problems(cls, {f.name: bad})
        assert why and why[0].startswith(f.name), (bad, why)
        with pytest.raises(ValueError, match=rf"\b{f.name}\b"):
            dataclasses.replace(inst, **{f.name: bad})
        if sensor is not None:
            # the user's path (an integer-valued float for an int field as an int: a float is refused there
            # by the type check, tests/test_ideal.py)
            if _is_int(cls, f) and isinstance(bad, float) and math.isfinite(bad) and bad.is_integer():
                bad = int(bad)
            with pytest.raises(ValueError, match=rf"sensor '{sensor}'.*\b{f.name}\b"):
                ss.make_sensor(sensor, **{f.name: bad})


ORDERED = [(cls, f, r) for cls in INSTANCES for f, r in field_rules(cls) if r is not None and (r.below or r.at_most)]


@pytest.mark.parametrize("cls, f, r", ORDERED, ids=[f"{c.__name__}.{f.name}" for c, f, _ in ORDERED])
def test_orders_between_two_fields(cls, f, r):
    """``below`` / ``at_most``: the lower field may not reach / pass the upper one."""
    inst, sensor = INSTANCES[cls]
    other = r.below or r.at_most
    hi = getattr(inst, other)
    if not math.isfinite(hi):
        hi = type(hi)(5)
    kind = type(getattr(inst, f.name))
    for lo, ok in ((kind(hi), r.at_most is not None), (kind(hi * 2 + 1), False)):
        why = rule_problems(cls, {f.name: lo, other: hi})
        assert (not why) == ok, (lo, hi, why)
        if ok:
            continue
        assert f"{f.name}={lo}" in why[0] and f"{other}={hi}" in why[0], why
        with pytest.raises(ValueError, match=rf"\b{f.name}\b.*\b{other}\b"):
            dataclasses.replace(inst, **{f.name: lo, other: hi})
        if sensor is not None:
            with pytest.raises(ValueError, match=rf"sensor '{sensor}'.*{f.name}.*{other}"):
                ss.make_sensor(sensor, **{f.name: lo, other: hi})


def test_messages_name_the_field_the_value_and_the_rule():
    with pytest.raises(ValueError, match=r"sensor 'd415': parameter value\(s\) out of range: read_noise_e=-1 \(must "
                                         r"not be negative\); gain=0.0 \(must be positive\)"):
        ss.make_sensor("d415", gain=0.0, read_noise_e=-1)
    with pytest.raises(ValueError, match=r"max_range_m is NaN \(must be positive\)"):
        ss.make_sensor("basler_tof", max_range_m=float("nan"))
    with pytest.raises(ValueError, match=r"uniqueness_ratio=150.0 \(a percentage: must lie in \[0, 100\]\)"):
        ss.make_sensor("d415", uniqueness_ratio=150.0)
    with pytest.raises(ValueError, match=r"exposure_limits_us=\(33000.0, 20.0\) \(the lower limit must not exceed"):
        ss.make_sensor("d415", exposure_limits_us=(33000.0, 20.0))
    with pytest.raises(ValueError, match=r"hole_filling_mode=3 \(a librealsense hole-filling mode .*must be one of "
                                         r"0, 1, 2\)"):
        ss.make_sensor("d415", hole_filling_mode=3)
    with pytest.raises(ValueError, match=r"CoverParams: parameter value\(s\) out of range: wavelength_px=0.0"):
        ss.make_sensor("pepper_xtion", cover={"wavelength_px": 0.0})
    # an unlimited range where the rule allows it: +inf only
    assert ss.make_sensor("ideal", max_range_m=float("inf")).params.max_range_m == float("inf")
    with pytest.raises(ValueError, match=r"max_range_m=-inf \(must be finite\)"):
        ss.make_sensor("ideal", max_range_m=float("-inf"))


def test_rule_texts():
    texts = {
        "must be positive": Rule(lo=0.0, lo_open=True), "must not be negative": Rule(lo=0.0),
        "must be at least 1": Rule(lo=1.0), "must lie in (0, 1]": Rule(lo=0.0, hi=1.0, lo_open=True),
        "a field of view: must lie in (0, 180) deg": Rule(lo=0, hi=180, lo_open=True, hi_open=True,
                                                          what="a field of view", unit="deg"),
        "must be one of 1, 2": Rule(choices=(1, 2)), "must be finite": Rule(), "must be at most 2.5": Rule(hi=2.5),
        "each must be positive": Rule(size=2, lo=0.0, lo_open=True),
    }
    for text, r in texts.items():
        assert r.text() == text


def test_a_rule_comes_from_the_declaration_not_the_name():
    """The old checker gave ``*_px`` fields, ``*threshold*`` fields and dozens of listed names their rule by
    name; a new field now has exactly the rule it declares (and, declaring none, only finiteness)."""
    @dataclasses.dataclass(frozen=True)
    class P:
        blur_px: float = -1.0                   # no rule declared: any finite number
        width: int = 0
        threshold: float = unit_interval(0.5)
        gain: float = positive(1.0)
        spp: int = count(4)
        fov_x_deg: float = fov(60.0)
        offset: tuple = vector(2, (0.0, 0.0))
        mode: int = one_of((0, 2), 0)
        pct: float = percent(50.0)
        x: float = finite(0.0)
        lo: float = non_negative(0.0, below="hi")
        hi: float = in_range(0, 10, 5.0, hi_open=True)

        def __post_init__(self):
            check_rules(self)

    P()
    assert rule_problems(P, {"blur_px": -1.0, "width": 0}) == []
    assert rule_problems(P, {"blur_px": float("nan")}) == ["blur_px is NaN (must be finite)"]
    with pytest.raises(ValueError, match=r"^P: parameter value\(s\) out of range: threshold=2 \(must lie in "
                                         r"\[0, 1\]\)"):
        P(threshold=2)
    assert [f.name for f, r in field_rules(P) if r is None] == ["blur_px", "width"]
    for kw in ({"gain": 0.0}, {"spp": 0}, {"fov_x_deg": 180.0}, {"offset": (0.0,)}, {"mode": 1}, {"pct": -1.0},
               {"lo": 5.0}, {"hi": 10.0}, {"x": np.inf}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            P(**kw)
    assert P(offset=np.array([1.0, 2.0]), lo=1.0, hi=9.999, mode=2).mode == 2
