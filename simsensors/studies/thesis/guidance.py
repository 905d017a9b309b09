"""Decision guidance from the thesis study's results: which sensor to use for distance and for shape
measurement per situation (surface, range, incidence, shape class), the rankings behind the thesis' decision
diagrams, computed rather than copied."""
from __future__ import annotations


import numpy as np

from .results import (DIST_METRIC, METAL_SETS, WOOD_SETS, Results, _finite, _narrow, _pocket_rows, _resolved,
                      _true_depth, _wide, label)

def _rank(res: Results, metric: str, absolute: bool = False, min_valid: float = 0.0, sensors=None, **filters):
    """[(label, mean value, n)] of the non-reference sensor configurations, best first."""
    out = []
    for s, p in res.sensor_configs(sensors=sensors):
        sel = res.select(sensor=s, preset=p, **filters)
        v = sel.values(metric)
        if not v.size:
            continue
        if min_valid > 0:
            vs = sel.values("valid_share")
            if vs.size and float(vs.mean()) < min_valid:
                continue
        m = float(np.mean(np.abs(v))) if absolute else float(np.mean(v))
        out.append((label(s, p), m, int(v.size)))
    return sorted(out, key=lambda t: t[1])


def _band(d: float) -> str:
    if d <= 1000:
        return "up to 1 m"
    if d <= 2000:
        return "1-2 m"
    return "2-3 m"


def decision_guidance(results, sensors=None) -> dict:
    """Which sensor to use, derived from the results.

    Parameters
    ----------
    results : Results or rows
    sensors : collection of str, optional
        Rank only these sensors (e.g. :data:`THESIS_SENSORS`); default every non-reference sensor.

    Returns
    -------
    dict
        ``{"distance": [...], "shape": [...], "summary": {"distance": camera, "shape": camera}}`` where each
        list item is ``{"question", "situation", "metric", "ranking": [(label, mean, n), ...], "best",
        "acceptable": [labels within 1.5 x the best]}``. Reference (ideal) sensors are left out; a
        configuration needs a valid share of at least 50 % of its ROI to be ranked for distance.
    """
    res = results if isinstance(results, Results) else Results(results)
    dist, shape = [], []

    def add(lst, question, situation, metric, ranking):
        if not ranking:
            return
        best = ranking[0]
        acc = [r[0] for r in ranking if r[1] <= 1.5 * best[1] + 1e-9]
        lst.append({"question": question, "situation": situation, "metric": metric, "ranking": ranking,
                    "best": best[0], "acceptable": acc})

    for exp, surface in (("board", "low-texture matte surface (wooden board)"),
                         ("wall", "textured surface (concrete wall)")):
        ds = [d for d in res.unique("distance_mm", experiment=exp) if _finite(d)]
        for band in ("up to 1 m", "1-2 m", "2-3 m"):
            dd = tuple(d for d in ds if _band(d) == band)
            if not dd:
                continue
            for ang, angs in (("facing (0-30 deg)", (0.0, 30.0)), ("oblique (60 deg)", (60.0,))):
                rk = _rank(res, DIST_METRIC, absolute=True, min_valid=0.5, sensors=sensors, experiment=exp,
                           distance_mm=dd, angle_deg=angs)
                add(dist, "distance", f"{surface}, {band}, {ang}", "|E_d_vs_truth| (mm)", rk)
    add(shape, "shape", "shiny metal spheres", "E_r + E_s (mm)",
        _combine(res, ("E_r", "E_s"), sensors, experiment="spheres", sphere_set=METAL_SETS))
    add(shape, "shape", "matte wooden spheres", "E_r + E_s (mm)",
        _combine(res, ("E_r", "E_s"), sensors, experiment="spheres", sphere_set=WOOD_SETS))
    add(shape, "shape", "flat surfaces up to 1.5 m", "E_f (mm)",
        _rank(res, "E_f", sensors=sensors, experiment=("board", "wall"),
              distance_mm=lambda d: _finite(d) and d <= 1500))
    add(shape, "shape", "flat surfaces beyond 1.5 m", "E_f (mm)",
        _rank(res, "E_f", sensors=sensors, experiment=("board", "wall"), distance_mm=lambda d: _finite(d) and d > 1500))
    add(shape, "shape", "narrow concave details (10 mm)", "E_p (mm)", _rank_pocket(res, _narrow, sensors))
    add(shape, "shape", "wider concave details (>= 20 mm)", "E_p (mm)", _rank_pocket(res, _wide, sensors))
    add(shape, "shape", "free-form part, multi-view scan (thesis pipeline)", "E_m (mm)",
        _rank(res, "E_m", sensors=sensors, experiment="pedal", pipeline="thesis"))
    summary = {"distance": _overall(dist), "shape": _overall(shape)}
    return {"distance": dist, "shape": shape, "summary": summary}


def _combine(res: Results, metrics, sensors=None, **filters):
    out = []
    for s, p in res.sensor_configs(sensors=sensors):
        vals = [res.mean(m, sensor=s, preset=p, **filters) for m in metrics]
        if all(_finite(v) for v in vals):
            out.append((label(s, p), float(sum(vals)), res.count(metrics[0], sensor=s, preset=p, **filters)))
    return sorted(out, key=lambda t: t[1])


def _rank_pocket(res: Results, which, sensors=None):
    """E_p ranking; a shot whose pocket is not resolved counts with the pocket depth as its error."""
    out = []
    for s, p in res.sensor_configs(sensors=sensors):
        shots = [v for (scene, pr, _), v in _pocket_rows(res, s).items()
                 if pr == p and "E_p" in v and which(v["E_p"]["pocket"])]
        if not shots:
            continue
        errs = []
        for sh in shots:
            e = sh["E_p"]["value"]
            if not _resolved(sh) or not _finite(e):
                e = max(e if _finite(e) else 0.0, _true_depth(sh.get("pocket_depth", sh["E_p"])))
            errs.append(e)
        out.append((label(s, p), float(np.mean(errs)), len(errs)))
    return sorted(out, key=lambda t: t[1])


def _overall(items) -> str | None:
    """The camera (sensor name; its presets are settings of one camera) that is best, or acceptable, in the
    most situations: 2 points where one of its configurations is the best, 1 where one is acceptable."""
    if not items:
        return None
    score = {}
    for it in items:
        best = it["best"].split(" (")[0]
        acceptable = {lab.split(" (")[0] for lab in it["acceptable"]} - {best}
        score[best] = score.get(best, 0) + 2
        for cam in acceptable:
            score[cam] = score.get(cam, 0) + 1
    return max(sorted(score), key=lambda k: score[k])
