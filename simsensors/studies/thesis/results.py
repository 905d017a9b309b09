"""The thesis study's results as a queryable table, the outcome of a finding, and the criteria constants and
helpers shared by the findings (:mod:`.findings`) and the decision guidance (:mod:`.guidance`)."""
from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..common import finite as _finite  # the one test for a finite number (reports use it too)
from .plan import read_results


TOF, D415, OAK = "basler_tof", "d415", "oak_d_lite"


THESIS_SENSORS = (TOF, D415, OAK)


REFERENCE_SENSOR = "ideal"


#: the configurations the thesis compared (same as ``study.QUICK_PRESETS``, plus the ToF's default)
THESIS_PRESETS = {TOF: ("default",), D415: ("high_accuracy", "high_density"), OAK: ("high_accuracy", "high_density")}


REPRODUCED = "reproduced"


PARTLY = "partly reproduced"


NOT_REPRODUCED = "not reproduced"


NOT_AVAILABLE = "not available"


METAL_SETS = ("iron", "iron_aluminium")


WOOD_SETS = ("wood",)


# Criteria: our reading of the thesis' qualitative statements. Several were changed after simulated results had
# been seen; each such change is recorded with its finding (``Finding.history``, :mod:`.findings`)
LARGE_SPACING_MM = 2.0        # a "large" sphere spacing error


FLAT_MEDIAN_MM = 0.5          # a median E_f this small: the bulk of the plane is on one depth ("completely flat")


GOOD_SPHERE_MM = 2.0          # E_r and E_s this small count as fitting "well"


NO_TREND_MM = 0.5             # a change of E over the distances below max(this, TREND_SHARE x the level) is no trend


TREND_SHARE = 0.2             # ... and a change beyond it is a trend (falls: far <= 80 % of near, as item 1b had)


MEANINGLESS_RADIUS_SHARE = 0.25  # a sphere fit off by a quarter of the radius on average says nothing


SPHERE_RADIUS_MM = 15.0       # the iron and wooden spheres (30 mm diameter, thesis section 3.2.1)


NOISY_FACTOR = 2.0            # "clearly worse" = this many times the comparison


FINE_DISTANCE_SHARE = 0.02    # |E_d| under 2 % of the distance counts as accurate (D415 datasheet claim)


PUBLISHED_TOF_OVER_MM = 700.0  # ToF overestimation at 60 deg and 3 m in the thesis


SAME_ORDER_FACTOR = 3.0       # "of the same order" = within this factor of a published value


OAK_WALL_SHARE = (0.10, 0.25)  # OAK-D-Lite wall distance error share at 2-3 m in the thesis


PUBLISHED_PEDAL_E_M_MM = 2.0  # D415 pedal E_m in the thesis


PUBLISHED_PEDAL_POINTS = 5000


PUBLISHED_PEDAL_FRAMES = 100  # the thesis' free-form scan: 100 consecutive frames (its section 4.7)


SHORT_RANGE_MM = 1000.0       # "short range" of section 5.3.1: below the distance at which the ToF starts to deviate


POCKET_DEPTH_BAND = (0.5, 1.5)  # a pocket is separated when its measured depth is within these shares of the true


DIST_METRIC = "E_d_vs_truth"  # the sensor's own distance error (see the module docstring)


class Results:
    """Query helper over result rows (dicts with the ``results.csv`` columns, numbers parsed).

    Filters are ``column=value``, ``column=(v1, v2, ...)`` or ``column=callable(value) -> bool``.
    """

    def __init__(self, rows):
        self.rows = list(rows)

    @classmethod
    def read(cls, path) -> "Results":
        return cls(read_results(path))

    def __len__(self) -> int:
        return len(self.rows)

    @staticmethod
    def _ok(v, want) -> bool:
        if callable(want):
            try:
                return bool(want(v))
            except TypeError:
                return False
        if isinstance(want, (tuple, list, set, frozenset)):
            return any(Results._ok(v, w) for w in want)
        if isinstance(want, (int, float)) and not isinstance(want, bool):
            return _finite(v) and math.isclose(float(v), float(want))
        return v == want

    _INDEXED = ("metric", "experiment", "sensor")

    def _candidates(self, filters: dict) -> list:
        """Rows that can match: narrowed by an index on a column filtered by one plain value."""
        best = None
        for col in self._INDEXED:
            want = filters.get(col)
            if want is None or callable(want) or isinstance(want, (tuple, list, set, frozenset)):
                continue
            idx = self.__dict__.setdefault("_index", {}).get(col)
            if idx is None:
                idx = {}
                for r in self.rows:
                    idx.setdefault(r.get(col), []).append(r)
                self._index[col] = idx
            cand = idx.get(want, [])
            if best is None or len(cand) < len(best):
                best = cand
        return self.rows if best is None else best

    def select(self, **filters) -> "Results":
        return Results(r for r in self._candidates(filters)
                       if all(self._ok(r.get(k), w) for k, w in filters.items()))

    def values(self, metric: str, **filters) -> np.ndarray:
        """Finite values of ``metric`` over the matching rows."""
        v = [r["value"] for r in self.select(metric=metric, **filters).rows if _finite(r["value"])]
        return np.asarray(v, dtype=np.float64)

    def mean(self, metric: str, **filters) -> float:
        v = self.values(metric, **filters)
        return float(v.mean()) if v.size else float("nan")

    def count(self, metric: str, **filters) -> int:
        return len(self.select(metric=metric, **filters).rows)

    def unique(self, column: str, **filters) -> list:
        seen = []
        for r in self.select(**filters).rows:
            v = r.get(column)
            if v not in seen:
                seen.append(v)
        try:
            return sorted(seen)
        except TypeError:
            return seen

    def configs(self, sensor: str) -> list[tuple[str, str]]:
        """``(sensor, preset)`` pairs present for a sensor."""
        return [(sensor, p) for p in self.unique("preset", sensor=sensor)]

    def sensor_configs(self, exclude_reference: bool = True, sensors=None) -> list[tuple[str, str]]:
        out = []
        for s in self.unique("sensor"):
            if exclude_reference and s == REFERENCE_SENSOR:
                continue
            if sensors is not None and s not in sensors:
                continue
            out.extend(self.configs(s))
        return out

    def by_distance(self, metric: str, **filters) -> dict[float, float]:
        """``{distance_mm: mean value}`` over the matching rows."""
        out = {}
        for d in self.unique("distance_mm", metric=metric, **filters):
            if _finite(d):
                m = self.mean(metric, distance_mm=d, **filters)
                if math.isfinite(m):
                    out[float(d)] = m
        return dict(sorted(out.items()))


def thesis_results(results) -> Results:
    """The rows of the thesis' own configurations (:data:`THESIS_PRESETS`) of each thesis sensor; other
    sensors (the ideal reference, ...) are kept. A thesis sensor without any of its thesis configurations in
    the results keeps all its rows."""
    res = results if isinstance(results, Results) else Results(results)
    keep = {}
    for s, presets in THESIS_PRESETS.items():
        have = set(res.unique("preset", sensor=s))
        if have & set(presets):
            keep[s] = set(presets)
    return Results(r for r in res.rows if r.get("sensor") not in keep or r.get("preset") in keep[r.get("sensor")])


def _on_thesis_configs(check):
    def run(res):
        return check(thesis_results(res))

    run.__name__ = getattr(check, "__name__", "check")
    run.__doc__ = getattr(check, "__doc__", None)
    return run


def label(sensor: str, preset: str) -> str:
    """Display name of a sensor configuration, e.g. ``d415 (high_accuracy)``."""
    return sensor if preset in ("", "default", None) else f"{sensor} ({preset})"


@dataclass(frozen=True)
class Outcome:
    """Result of one check: ``status`` and the evidence (text with the numbers) behind it."""

    status: str
    evidence: str
    numbers: dict
    #: False where the results cannot decide the finding as the thesis states it and the status is indicative only
    #: (8a on a pedal scan shorter than the thesis'); the headline counts leave it out
    counted: bool = True

    @classmethod
    def na(cls, why: str) -> "Outcome":
        return cls(NOT_AVAILABLE, why, {})


@dataclass(frozen=True)
class CriterionChange:
    """One earlier criterion of a finding, replaced after simulated results had been seen.

    ``changed``: when and where (date, commit); ``previous``: the earlier criterion's text; ``reason``: why, from
    the thesis' text (section); ``check``: the earlier check function, kept so that the report can give the
    status under the earlier criterion, or None where the change was in the measurement and the results no
    longer hold what the earlier criterion read; then ``recorded`` gives the status recorded at the time."""

    changed: str
    previous: str
    reason: str
    check: Callable[[Results], Outcome] | None = None
    recorded: str = ""


@dataclass(frozen=True)
class Finding:
    """One behaviour the thesis reports (its chapter 5): ``item`` (1-9, the group of
    :mod:`simsensors.studies.thesis.findings`), ``id``, the ``claim`` (paraphrased), the ``criterion`` used,
    and ``check(results) -> Outcome``; ``source``: where the thesis states it (section, figure or table; the
    thesis text used carries no page numbers), ``statement``: our paraphrase of what it states there, and
    ``history``: the earlier criteria (:class:`CriterionChange`), oldest first."""

    id: str
    item: int
    claim: str
    criterion: str
    check: Callable[[Results], Outcome]
    source: str = ""
    statement: str = ""
    history: tuple = ()


def _fmt(v, unit: str = "mm", nd: int = 2) -> str:
    if not _finite(v):
        return "n/a"
    return f"{v:.{nd}f} {unit}".strip()


def _status(n_ok: int, n_total: int) -> str:
    if n_total == 0:
        return NOT_AVAILABLE
    if n_ok == n_total:
        return REPRODUCED
    if n_ok > 0:
        return PARTLY
    return NOT_REPRODUCED


def _missing(res: Results, sensors, **filters) -> list[str]:
    return [s for s in sensors if not res.select(sensor=s, **filters).rows]


def _trend_tolerance(level: float) -> float:
    """A change over distance smaller than this is no trend (:data:`NO_TREND_MM`, :data:`TREND_SHARE`)."""
    return max(NO_TREND_MM, TREND_SHARE * abs(level))


def _trend(byd: dict) -> tuple[float, float, float]:
    """(value at the nearest distance, value at the farthest, their difference far - near)."""
    if len(byd) < 2:
        return float("nan"), float("nan"), float("nan")
    ks = sorted(byd)
    return byd[ks[0]], byd[ks[-1]], byd[ks[-1]] - byd[ks[0]]


def _pocket_dims(p: str):
    try:
        w, l = (int(x) for x in str(p).split("x"))
        return w, l
    except ValueError:
        return None


def _pocket_rows(res, sensor):
    """``{(scene, preset, seed): {metric: row}}``: one entry per shot (every repeat of a configuration is a
    shot of its own)."""
    out = {}
    for r in res.select(experiment="cuboid", sensor=sensor).rows:
        out.setdefault((r["scene"], r["preset"], r.get("seed")), {})[r["metric"]] = r
    return out


def _true_depth(r) -> float:
    m = re.search(r"true depth ([0-9.]+) mm", r.get("note", "") or "")
    return float(m.group(1)) if m else 10.0


def _resolved(shot: dict) -> bool:
    pd = shot.get("pocket_depth")
    if pd is None or not _finite(pd["value"]):
        return False
    lo, hi = POCKET_DEPTH_BAND
    return lo * _true_depth(pd) <= pd["value"] <= hi * _true_depth(pd)


def _narrow(pocket) -> bool:
    d = _pocket_dims(pocket)
    return bool(d) and min(d) <= 10


def _wide(pocket) -> bool:
    d = _pocket_dims(pocket)
    return bool(d) and min(d) >= 20


#: statuses from best to worst (the robust rule takes the worst)
STATUS_ORDER = (REPRODUCED, PARTLY, NOT_REPRODUCED)


def robust_status(statuses) -> str:
    """One finding's status over the repeats of a study (its status on each repeat alone, in any order).

    The robust rule: the worst status over the repeats, so ``reproduced`` only where it holds on every repeat,
    ``partly reproduced`` where every repeat shows at least part of it, ``not reproduced`` where any repeat
    shows none of it. Repeats on which the finding is ``not available`` do not count, but a status cannot be
    ``reproduced`` unless it was judged on every repeat (it is then at most ``partly reproduced``); ``not
    available`` on every repeat (or no statuses) stays ``not available``. One status is returned as it is."""
    st = list(statuses)
    judged = [x for x in st if x in STATUS_ORDER]
    if not judged:
        return NOT_AVAILABLE
    worst = max(judged, key=STATUS_ORDER.index)
    if worst == REPRODUCED and len(judged) < len(st):
        return PARTLY
    return worst


def repeat_summary(statuses) -> str:
    """``"reproduced 2, partly 1 of 3"``-style text of one finding's statuses over the repeats."""
    order = (REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_AVAILABLE)
    counts = [(st, sum(1 for x in statuses if x == st)) for st in order]
    return ", ".join(f"{st} {n}" for st, n in counts if n) + f" of {len(statuses)}"
