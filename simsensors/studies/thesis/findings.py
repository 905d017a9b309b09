"""The thesis' findings as checks over the study's results, and decision guidance.

The thesis: F. Čacký, "Creation of 3D model using common depth sensors and its limitations", bachelor's
thesis, Czech Technical University in Prague, 2022. A finding's ``item`` groups the findings by the part of
its chapter 5 they restate: 1 spheres (section 5.1), 2-3 board flat-form distortion at 0 deg and at
incidence (5.2.1), 4 concrete wall (5.2.2), 5 board distance (5.3.1), 6 wall distance (5.3.2), 7 cut-outs
(5.4, 5.4.1), 8 free-form pedal (5.5, with section 4.7), 9 decision diagrams (5.6, figures 5.11 and 5.12).

Each :class:`Finding` restates one qualitative behaviour the thesis observed, names the criterion we
use to decide whether the simulation shows it, and carries a check function over the results table
(:class:`Results`, rows of ``results.csv``). A check returns an :class:`Outcome`: ``reproduced``,
``partly reproduced``, ``not reproduced`` or ``not available`` (the sensor or the experiment did not
run), with the numbers it decided on. The criteria are our reading of qualitative statements; their
thresholds are the constants of :mod:`.results`. Each finding names where the thesis states it (``source``:
section, figure or table) and paraphrases that statement (``statement``); the report prints both beside the
criterion.

The criteria were not all fixed before simulated results were seen: the thresholds were set with the first
study (December 2026) and several criteria were changed afterwards, some after a run had shown a status. Every
such change is recorded with its finding (``history``: :class:`~.results.CriterionChange`, the earlier
criterion, the reason from the thesis' text and the earlier check function), and the report gives the status
under the earlier criterion beside the current one, so that a change that turned a status can be seen and
judged. The changes named by issue 32 (2c's median rule, 3a on E_f_z, the truth ROI's outline ring behind 2a
and 4a) and the fixes of 1d, 5a and 8a made for it are recorded this way.

A finding is counted by the robust rule (:func:`robust_status`): in a study with repeats (``--repeats N``) its
status is the worst of its statuses on the repeats alone, so it counts as reproduced only where it holds on
every repeat; a study with one capture per configuration gives each status as it is, labelled single-seed, and
a quick study's statuses are labelled indicative (:func:`judge_findings`, :func:`headline`).

Every check compares the configurations the thesis itself used (:data:`THESIS_PRESETS`: the ToF in its
default configuration, the D415 and the OAK-D-Lite in their High Accuracy and High Density presets). The
study also runs ablation configurations (the ToF without multipath, without filters, the D415 default with a
reduced pedal scan, ...); they explain effects but are not the thesis' cameras, so they neither make nor break
a finding. A sensor none of whose thesis configurations is in the results is judged on what is there (e.g. a
run restricted to one preset), and the evidence names the configurations used.

Sign convention of the distance error (thesis): ``E_d = d - z`` averaged over the ROI, so a sensor that
reads the target too far away (overestimates the distance) has a negative E_d. The distance checks
use ``E_d_vs_truth`` (same sign, true minus measured z over the same points): the thesis' E_d of a
tilted target also contains a perspective term (near parts of the plane cover more pixels) that an
exact sensor shows as well; the evidence quotes both.

:func:`decision_guidance` derives, from the same results, which sensor to use for distance and for
shape measurement per situation (surface, range, incidence, shape class): the rankings behind the
thesis' decision diagrams, computed rather than copied.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .guidance import decision_guidance
from .sources import SOURCES
from .results import (D415, DIST_METRIC, PUBLISHED_PEDAL_FRAMES, SHORT_RANGE_MM, CriterionChange,
                      FINE_DISTANCE_SHARE, FLAT_MEDIAN_MM, GOOD_SPHERE_MM, LARGE_SPACING_MM,
                      MEANINGLESS_RADIUS_SHARE, METAL_SETS, NO_TREND_MM, NOISY_FACTOR, NOT_AVAILABLE, NOT_REPRODUCED,
                      OAK, OAK_WALL_SHARE, PARTLY, POCKET_DEPTH_BAND, PUBLISHED_PEDAL_E_M_MM, PUBLISHED_PEDAL_POINTS,
                      PUBLISHED_TOF_OVER_MM, REFERENCE_SENSOR, REPRODUCED, SAME_ORDER_FACTOR, SPHERE_RADIUS_MM,
                      THESIS_SENSORS, TOF, TREND_SHARE, WOOD_SETS, Finding, Outcome, Results, _finite,
                      _fmt, _missing, _narrow, _on_thesis_configs, _pocket_rows, _resolved, _status, _trend,
                      _trend_tolerance, _true_depth, _wide, label, THESIS_PRESETS, thesis_results, STATUS_ORDER,
                      repeat_summary, robust_status)

__all__ = [
    "TOF",
    "D415",
    "OAK",
    "THESIS_SENSORS",
    "REPRODUCED",
    "PARTLY",
    "NOT_REPRODUCED",
    "NOT_AVAILABLE",
    "Results",
    "Outcome",
    "Finding",
    "FINDINGS",
    "evaluate_findings",
    "decision_guidance",
    "THESIS_PRESETS",
    "REFERENCE_SENSOR",
    "DIST_METRIC",
    "label",
    "thesis_results",
    "evaluate_findings_per_repeat",
    "repeat_summary",
    "robust_status",
    "judge_findings",
    "headline",
    "Judgement",
    "CriterionChange",
    "SOURCES",
    "HISTORY",
    "STATUS_ORDER",
    "ROBUST",
    "SINGLE_SEED",
    "INDICATIVE",
]


def _check_tof_metal_spacing(res: Results) -> Outcome:
    miss = _missing(res, [TOF], experiment="spheres")
    if miss:
        return Outcome.na("no Basler ToF sphere results")
    tof = res.mean("E_s", experiment="spheres", sensor=TOF, sphere_set=METAL_SETS)
    d415 = res.mean("E_s", experiment="spheres", sensor=D415, sphere_set=METAL_SETS)
    ok_abs = _finite(tof) and tof >= LARGE_SPACING_MM
    ok_rel = (not _finite(d415)) or (_finite(tof) and tof >= NOISY_FACTOR * d415)
    ev = f"ToF E_s on metal spheres {_fmt(tof)}; D415 {_fmt(d415)}"
    return Outcome(_status(int(ok_abs) + int(ok_rel), 2), ev, {"tof_E_s_metal_mm": tof, "d415_E_s_metal_mm": d415})


def _check_tof_radius_distance(res: Results) -> Outcome:
    byd = res.by_distance("E_r", experiment="spheres", sensor=TOF, sphere_set=METAL_SETS)
    if len(byd) < 2:
        return Outcome.na("needs ToF metal-sphere E_r at two or more distances")
    near, far, diff = _trend(byd)
    tol = _trend_tolerance(near)
    st = REPRODUCED if -diff >= tol else (PARTLY if far < near else NOT_REPRODUCED)
    ev = ("ToF E_r on metal vs distance: " + ", ".join(f"{int(d)} mm: {_fmt(v)}" for d, v in byd.items())
          + f"; change far - near {diff:+.2f} mm (a fall needs <= -{tol:.2f} mm)")
    return Outcome(st, ev, {"E_r_by_distance_mm": byd, "change_mm": diff, "tolerance_mm": tol})


def _check_tof_wood_fair(res: Results) -> Outcome:
    es_w = res.mean("E_s", experiment="spheres", sensor=TOF, sphere_set=WOOD_SETS)
    es_m = res.mean("E_s", experiment="spheres", sensor=TOF, sphere_set=METAL_SETS)
    er_w = res.mean("E_r", experiment="spheres", sensor=TOF, sphere_set=WOOD_SETS)
    er_m = res.mean("E_r", experiment="spheres", sensor=TOF, sphere_set=METAL_SETS)
    if not (_finite(es_w) and _finite(es_m)):
        return Outcome.na("needs ToF E_s on both wooden and metal spheres")
    ok1 = es_w <= 0.5 * es_m
    ok2 = _finite(er_w) and _finite(er_m) and er_w <= er_m
    ev = f"ToF E_s wood {_fmt(es_w)} vs metal {_fmt(es_m)}; E_r wood {_fmt(er_w)} vs metal {_fmt(er_m)}"
    return Outcome(_status(int(ok1) + int(ok2), 2), ev, {"E_s_wood": es_w, "E_s_metal": es_m, "E_r_wood": er_w,
                                                           "E_r_metal": er_m})


def _check_d415_spheres(res: Results) -> Outcome:
    """Radius and spacing good per preset and sphere set, and no distance trend within any sphere set over the
    distances that set was shot at (thesis section 5.1 states both per dataset; a set shot at one distance has
    no trend to judge)."""
    cfgs = [c for c in res.configs(D415) if res.select(experiment="spheres", sensor=D415, preset=c[1]).rows]
    if not cfgs:
        return Outcome.na("no D415 sphere results")
    n_ok, n_tot, parts, nums = 0, 0, [], {}
    for _, p in cfgs:
        good, trend_ok, judged, txt = True, True, False, []
        for sset in res.unique("sphere_set", experiment="spheres", sensor=D415, preset=p):
            er = res.mean("E_r", experiment="spheres", sensor=D415, preset=p, sphere_set=sset)
            es = res.mean("E_s", experiment="spheres", sensor=D415, preset=p, sphere_set=sset)
            good &= _finite(er) and _finite(es) and er <= GOOD_SPHERE_MM and es <= GOOD_SPHERE_MM
            t = f"{sset}: E_r {_fmt(er)}, E_s {_fmt(es)}"
            nums[f"{p}/{sset}"] = {"E_r": er, "E_s": es}
            for m in ("E_r", "E_s"):
                byd = res.by_distance(m, experiment="spheres", sensor=D415, preset=p, sphere_set=sset)
                near, far, diff = _trend(byd)
                if _finite(diff):
                    judged = True
                    tol = _trend_tolerance(np.mean(list(byd.values())))
                    trend_ok &= abs(diff) <= tol
                    t += (f", {m} change {int(min(byd))}->{int(max(byd))} mm {diff:+.2f} mm (no trend within "
                          f"+-{tol:.2f})")
            if len(res.unique("distance_mm", experiment="spheres", sensor=D415, preset=p, sphere_set=sset)) < 2:
                t += " (one distance: no trend to judge)"
            txt.append(t)
        n_ok += int(good) + int(judged and trend_ok)
        n_tot += 1 + int(judged)
        parts.append(f"{label(D415, p)}: " + "; ".join(txt))
    return Outcome(_status(n_ok, n_tot), " | ".join(parts), nums)


def _check_d415_spheres_pooled(res: Results) -> Outcome:
    """1d's criterion until issue 32: the distance trend pooled over the sphere sets of a preset."""
    cfgs = [c for c in res.configs(D415) if res.select(experiment="spheres", sensor=D415, preset=c[1]).rows]
    if not cfgs:
        return Outcome.na("no D415 sphere results")
    n_ok, parts, nums = 0, [], {}
    for _, p in cfgs:
        good = True
        txt = []
        for sset in res.unique("sphere_set", experiment="spheres", sensor=D415, preset=p):
            er = res.mean("E_r", experiment="spheres", sensor=D415, preset=p, sphere_set=sset)
            es = res.mean("E_s", experiment="spheres", sensor=D415, preset=p, sphere_set=sset)
            good &= _finite(er) and _finite(es) and er <= GOOD_SPHERE_MM and es <= GOOD_SPHERE_MM
            txt.append(f"{sset}: E_r {_fmt(er)}, E_s {_fmt(es)}")
            nums[f"{p}/{sset}"] = {"E_r": er, "E_s": es}
        trend_ok = True
        for m in ("E_r", "E_s"):
            byd = res.by_distance(m, experiment="spheres", sensor=D415, preset=p)
            near, far, diff = _trend(byd)
            if _finite(diff):
                tol = _trend_tolerance(np.mean(list(byd.values())))
                trend_ok &= abs(diff) <= tol
                txt.append(f"{m} change over distance {diff:+.2f} mm (no trend within +-{tol:.2f} mm)")
        n_ok += int(good) + int(trend_ok)
        parts.append(f"{label(D415, p)}: " + "; ".join(txt))
    return Outcome(_status(n_ok, 2 * len(cfgs)), " | ".join(parts), nums)


def _check_oak_spheres(res: Results) -> Outcome:
    rows = res.select(experiment="spheres", sensor=OAK, metric="fit_failures").rows
    if not rows:
        return Outcome.na("no OAK-D-Lite sphere results")
    fails = sum(r["value"] for r in rows if _finite(r["value"]))
    total = 5 * len(rows)
    share = fails / total if total else float("nan")
    er = res.mean("E_r", experiment="spheres", sensor=OAK)
    meaningless = _finite(er) and er >= MEANINGLESS_RADIUS_SHARE * SPHERE_RADIUS_MM
    ok = share >= 0.5 or meaningless
    partly = share >= 0.25 or (_finite(er) and er >= 0.5 * MEANINGLESS_RADIUS_SHARE * SPHERE_RADIUS_MM)
    st = REPRODUCED if ok else (PARTLY if partly else NOT_REPRODUCED)
    ev = (f"OAK-D-Lite: {fails:.0f} of {total} sphere fits failed ({100 * share:.0f} %); mean E_r of the others "
          f"{_fmt(er)} ({100 * er / SPHERE_RADIUS_MM:.0f} % of the 15 mm radius)" if _finite(er) else
          f"OAK-D-Lite: {fails:.0f} of {total} sphere fits failed ({100 * share:.0f} %)")
    return Outcome(st, ev, {"failure_share": share, "oak_E_r": er})


def _ef_by_config(res: Results, exp: str, angle: float, sensors=THESIS_SENSORS, distances=None):
    """{(sensor, preset): mean E_f} at an angle over the distances every config has."""
    cfgs = [c for s in sensors for c in res.configs(s) if res.select(experiment=exp, sensor=s, preset=c[1]).rows]
    if not cfgs:
        return {}, []
    common = None
    for s, p in cfgs:
        ds = set(res.by_distance("E_f", experiment=exp, sensor=s, preset=p, angle_deg=angle))
        common = ds if common is None else common & ds
    common = sorted(common or [])
    if distances is not None:
        common = [d for d in common if distances(d)]
    out = {}
    for s, p in cfgs:
        v = [res.mean("E_f", experiment=exp, sensor=s, preset=p, angle_deg=angle, distance_mm=d) for d in common]
        v = [x for x in v if _finite(x)]
        if v:
            out[(s, p)] = float(np.mean(v))
    return out, common


def _roi_floor(res: Results, exp: str, angle: float, distances) -> str:
    """Evidence note: the ideal sensor's mean E_f over the same shots, i.e. what the ROI procedure alone puts
    into E_f (0 under the truth ROI; under a colour ROI the mixed pixels along the artefact's outline bring in
    background depth: about 25 mm on the ideal's board at 3 m / 0 deg in the full study)."""
    v = [res.mean("E_f", experiment=exp, sensor=REFERENCE_SENSOR, angle_deg=angle, distance_mm=d) for d in distances]
    v = [x for x in v if _finite(x)]
    return f"; ideal sensor, same shots and ROI: {_fmt(float(np.mean(v)))} (the ROI procedure's own share)" if v else ""


def _check_tof_flattest(res: Results) -> Outcome:
    ef, common = _ef_by_config(res, "board", 0.0)
    if not any(s == TOF for s, _ in ef) or len({s for s, _ in ef}) < 2:
        return Outcome.na("needs board E_f at 0 deg for the ToF and another thesis sensor")
    ranked = sorted(ef.items(), key=lambda kv: kv[1])
    best = ranked[0][1]
    tof = min(v for (s, _), v in ef.items() if s == TOF)
    others = [v for (s, _), v in ef.items() if s != TOF]
    st = REPRODUCED if tof <= 1.1 * best else (PARTLY if tof <= np.median(others) else NOT_REPRODUCED)
    ev = (f"mean E_f at 0 deg over {', '.join(str(int(d)) for d in common)} mm: "
          + ", ".join(f"{label(s, p)} {_fmt(v)}" for (s, p), v in ranked) + _roi_floor(res, "board", 0.0, common))
    return Outcome(st, ev, {label(s, p): v for (s, p), v in ef.items()})


def _check_d415_flat_distance(res: Results) -> Outcome:
    cfgs = [c for c in res.configs(D415)
            if res.select(experiment="board", sensor=D415, preset=c[1], angle_deg=0.0).rows]
    if not cfgs:
        return Outcome.na("no D415 board results at 0 deg")
    tof = res.by_distance("E_f", experiment="board", sensor=TOF, angle_deg=0.0)
    n_ok, n_tot, parts = 0, 0, []
    for _, p in cfgs:
        byd = res.by_distance("E_f", experiment="board", sensor=D415, preset=p, angle_deg=0.0)
        near, far, _ = _trend(byd)
        if _finite(near):
            n_tot += 1
            ok = far >= 1.5 * near
            n_ok += int(ok)
            parts.append(f"{label(D415, p)} E_f {_fmt(near)} near -> {_fmt(far)} far")
        if tof:
            d0 = min(byd)
            if d0 in tof:
                n_tot += 1
                similar = byd[d0] <= NOISY_FACTOR * tof[d0]
                n_ok += int(similar)
                parts.append(f"at {int(d0)} mm vs ToF {_fmt(tof[d0])}")
    return Outcome(_status(n_ok, n_tot), "; ".join(parts), {})


def _check_oak_flat(res: Results) -> Outcome:
    # "noisy near" on the mean E_f; "flat far" on the median: the thesis reads the far board as uniformly
    # estimated from its box plot, whose mean stays above zero only through a few outliers (section 5.2.1)
    byd = res.by_distance("E_f", experiment="board", sensor=OAK, angle_deg=0.0)
    if len(byd) < 2:
        return Outcome.na("needs OAK-D-Lite board E_f at 0 deg at two or more distances")
    near, far, _ = _trend(byd)
    med = res.by_distance("E_f_median", experiment="board", sensor=OAK, angle_deg=0.0)
    med_near, med_far = (med.get(min(byd)), med.get(max(byd))) if len(med) >= 2 else (near, far)
    d0 = min(byd)
    others = [res.mean("E_f", experiment="board", sensor=s, angle_deg=0.0, distance_mm=d0) for s in (TOF, D415)]
    others = [o for o in others if _finite(o)]
    noisy_near = bool(others) and near > max(others)
    flat_far = _finite(med_far) and ((_finite(med_near) and med_far < med_near) or med_far <= FLAT_MEDIAN_MM)
    ev = (f"OAK-D-Lite E_f at 0 deg: {_fmt(near)} at {int(d0)} mm (ToF/D415 there: "
          f"{', '.join(_fmt(o) for o in others) or 'n/a'}), {_fmt(far)} at {int(max(byd))} mm; median E_f "
          f"{_fmt(med_near)} near, {_fmt(med_far)} far")
    return Outcome(_status(int(noisy_near) + int(flat_far), 2), ev,
                   {"near": near, "far": far, "median_near": med_near, "median_far": med_far})


def _check_oak_flat_mean(res: Results) -> Outcome:
    """2c's criterion until 2026-12-14 (6b7032a): "flat far" on the mean E_f (lower at the farthest distance than
    at the nearest)."""
    byd = res.by_distance("E_f", experiment="board", sensor=OAK, angle_deg=0.0)
    if len(byd) < 2:
        return Outcome.na("needs OAK-D-Lite board E_f at 0 deg at two or more distances")
    near, far, _ = _trend(byd)
    d0 = min(byd)
    others = [res.mean("E_f", experiment="board", sensor=s, angle_deg=0.0, distance_mm=d0) for s in (TOF, D415)]
    others = [o for o in others if _finite(o)]
    noisy_near = bool(others) and near > max(others)
    ev = (f"OAK-D-Lite mean E_f at 0 deg: {_fmt(near)} at {int(d0)} mm (ToF/D415 there: "
          f"{', '.join(_fmt(o) for o in others) or 'n/a'}), {_fmt(far)} at {int(max(byd))} mm")
    return Outcome(_status(int(noisy_near) + int(far < near), 2), ev, {"near": near, "far": far})


def _check_incidence_wood_perpendicular(res: Results) -> Outcome:
    """3a's criterion until 2026-12-17 (c69e446): the ratio of the perpendicular E_f."""
    return _check_incidence_wood(res, metric="E_f")


def _check_incidence_wood(res: Results, metric: str | None = None) -> Outcome:
    # across angles the thesis' own formula counts (its eq. 3.5, distance along z: E_f_z = E_f / |n_z|, 2x at
    # 60 deg for the same perpendicular scatter); results without it fall back to E_f
    m = metric or ("E_f_z" if res.select(metric="E_f_z", experiment="board").rows else "E_f")
    n_ok, n_tot, parts = 0, 0, []
    for s in (D415, TOF):
        r0 = res.by_distance(m, experiment="board", sensor=s, angle_deg=0.0)
        r60 = res.by_distance(m, experiment="board", sensor=s, angle_deg=60.0)
        common = sorted(set(r0) & set(r60))
        if not common:
            continue
        ratio = float(np.mean([r60[d] / r0[d] for d in common if r0[d] > 0]))
        n_tot += 1
        n_ok += int(ratio >= 2.0)
        txt = f"{s}: {m}(60 deg) / {m}(0 deg) = {ratio:.1f} over {', '.join(str(int(d)) for d in common)} mm"
        if m == "E_f_z":
            # along z an unchanged perpendicular scatter already reads 1 / cos 60 = 2x: show the perpendicular
            # ratio too, so that a pass by geometry alone can be told from a sensor that distorts more
            p0 = res.by_distance("E_f", experiment="board", sensor=s, angle_deg=0.0)
            p60 = res.by_distance("E_f", experiment="board", sensor=s, angle_deg=60.0)
            pr = [p60[d] / p0[d] for d in common if d in p0 and d in p60 and p0[d] > 0]
            if pr:
                txt += f" (perpendicular E_f: {float(np.mean(pr)):.1f})"
        parts.append(txt)
    if not n_tot:
        return Outcome.na("needs D415 or ToF board E_f at 0 and 60 deg")
    return Outcome(_status(n_ok, n_tot), "; ".join(parts), {})


def _check_oak_worst_angle(res: Results) -> Outcome:
    ef, common = _ef_by_config(res, "board", 60.0)
    if not any(s == OAK for s, _ in ef) or len({s for s, _ in ef}) < 2:
        return Outcome.na("needs board E_f at 60 deg for OAK-D-Lite and another thesis sensor")
    ranked = sorted(ef.items(), key=lambda kv: -kv[1])
    oak_best = min(v for (s, _), v in ef.items() if s == OAK)
    others = max(v for (s, _), v in ef.items() if s != OAK)
    st = REPRODUCED if oak_best >= others else (PARTLY if ranked[0][0][0] == OAK else NOT_REPRODUCED)
    ev = ("mean E_f at 60 deg: " + ", ".join(f"{label(s, p)} {_fmt(v)}" for (s, p), v in ranked)
          + _roi_floor(res, "board", 60.0, common))
    return Outcome(st, ev, {label(s, p): v for (s, p), v in ef.items()})


def _check_wall_better(res: Results) -> Outcome:
    n_ok, n_tot, parts = 0, 0, []
    for s in (TOF, D415):
        ratios = []
        for a in res.unique("angle_deg", experiment="wall", sensor=s):
            rb = res.by_distance("E_f", experiment="board", sensor=s, angle_deg=a)
            rw = res.by_distance("E_f", experiment="wall", sensor=s, angle_deg=a)
            ratios += [rw[d] / rb[d] for d in set(rb) & set(rw) if rb[d] > 0]
        if not ratios:
            continue
        r = float(np.mean(ratios))
        n_tot += 1
        n_ok += int(r <= 1.0 / 1.5)
        parts.append(f"{s}: E_f(wall) / E_f(board) = {r:.2f} over {len(ratios)} matched shots")
    if not n_tot:
        return Outcome.na("needs ToF or D415 E_f on both board and wall at matching configurations")
    iw = res.by_distance("E_f", experiment="wall", sensor=REFERENCE_SENSOR)
    ib = res.by_distance("E_f", experiment="board", sensor=REFERENCE_SENSOR)
    if iw and ib:
        parts.append(f"ideal sensor, same ROI: mean E_f wall {_fmt(float(np.mean(list(iw.values()))))}, board "
                     f"{_fmt(float(np.mean(list(ib.values()))))} (the ROI procedure's own share)")
    return Outcome(_status(n_ok, n_tot), "; ".join(parts), {})


def _check_oak_wall_near(res: Results) -> Outcome:
    ef, common = _ef_by_config(res, "wall", 0.0, distances=lambda d: d <= 1000)
    if not any(s == OAK for s, _ in ef):
        return Outcome.na("needs OAK-D-Lite wall E_f at 0 deg within 1 m")
    oak = min(v for (s, _), v in ef.items() if s == OAK)
    others = [v for (s, _), v in ef.items() if s != OAK]
    if not others:
        return Outcome.na("needs ToF or D415 wall E_f at 0 deg within 1 m for comparison")
    ok = oak <= NOISY_FACTOR * min(others)
    ev = (f"wall E_f at 0 deg within 1 m ({', '.join(str(int(d)) for d in common)} mm): "
          + ", ".join(f"{label(s, p)} {_fmt(v)}" for (s, p), v in sorted(ef.items(), key=lambda kv: kv[1])))
    return Outcome(REPRODUCED if ok else NOT_REPRODUCED, ev, {})


def _ed(res, exp, sensor, **f) -> dict:
    return res.by_distance(DIST_METRIC, experiment=exp, sensor=sensor, **f)


def _ed_thesis(res, exp, sensor, **f) -> dict:
    return res.by_distance("E_d", experiment=exp, sensor=sensor, **f)


def _check_all_fine_near(res: Results) -> Outcome:
    """Every thesis sensor's board distance within :data:`FINE_DISTANCE_SHARE` at 0 deg in every shot of the
    short range: below :data:`SHORT_RANGE_MM`, where section 5.3.1 has the ToF start to deviate."""
    n_ok, n_tot, parts = 0, 0, []
    for s in THESIS_SENSORS:
        byd = {d: v for d, v in _ed(res, "board", s, angle_deg=0.0).items() if d < SHORT_RANGE_MM}
        if not byd:
            continue
        n_tot += 1
        ok = all(abs(v) <= FINE_DISTANCE_SHARE * d for d, v in byd.items())
        n_ok += int(ok)
        th = _ed_thesis(res, "board", s, angle_deg=0.0)
        parts.append(f"{s}: E_d_vs_truth " + ", ".join(f"{_fmt(v)} (E_d {_fmt(th.get(d))}) at {int(d)} mm"
                                                       for d, v in byd.items()))
    if not n_tot:
        return Outcome.na(f"needs board distance results at 0 deg below {SHORT_RANGE_MM:.0f} mm (the short range "
                          "of thesis section 5.3.1; the quick study shoots the board at 1 and 3 m only)")
    return Outcome(_status(n_ok, n_tot), "; ".join(parts), {})


def _check_all_fine_nearest(res: Results) -> Outcome:
    """5a's criterion until issue 32: the nearest distance shot at 0 deg, whatever it is (1 m in the quick
    study, where section 5.3.1 has the ToF deviate already)."""
    n_ok, n_tot, parts = 0, 0, []
    for s in THESIS_SENSORS:
        byd = _ed(res, "board", s, angle_deg=0.0)
        if not byd:
            continue
        d0 = min(byd)
        n_tot += 1
        ok = abs(byd[d0]) <= FINE_DISTANCE_SHARE * d0
        n_ok += int(ok)
        parts.append(f"{s}: E_d_vs_truth {_fmt(byd[d0])} "
                     f"(E_d {_fmt(_ed_thesis(res, 'board', s, angle_deg=0.0).get(d0))}) at {int(d0)} mm")
    if not n_tot:
        return Outcome.na("no board distance results at 0 deg for the thesis sensors")
    return Outcome(_status(n_ok, n_tot), "; ".join(parts), {})


def _check_tof_over_distance(res: Results) -> Outcome:
    byd = _ed(res, "board", TOF, angle_deg=0.0)
    over = {d: -v for d, v in byd.items()}
    far = {d: v for d, v in over.items() if d >= 1000}
    if not far or len(over) < 2:
        return Outcome.na("needs ToF board E_d at 0 deg at two distances, one of them from 1 m on")
    over_all = all(v > 0.01 * d for d, v in far.items())
    ks = sorted(over)
    growing = over[ks[-1]] > over[ks[0]]
    ev = "ToF overestimation (-E_d_vs_truth) at 0 deg: " + ", ".join(f"{int(d)} mm: {_fmt(v)}" for d, v in over.items())
    return Outcome(_status(int(over_all) + int(growing), 2), ev, {"overestimate_mm": over})


def _check_tof_over_angle(res: Results) -> Outcome:
    e60 = _ed(res, "board", TOF, angle_deg=60.0)
    e0 = _ed(res, "board", TOF, angle_deg=0.0)
    if not e60:
        return Outcome.na("needs ToF board E_d at 60 deg")
    dmax = max(e60)
    over60 = -e60[dmax]
    over0 = -e0[dmax] if dmax in e0 else float("nan")
    ideal = res.mean("E_d", experiment="board", sensor=REFERENCE_SENSOR, angle_deg=60.0, distance_mm=dmax)
    thesis_e = _ed_thesis(res, "board", TOF, angle_deg=60.0).get(dmax)
    big = over60 >= PUBLISHED_TOF_OVER_MM / SAME_ORDER_FACTOR
    more = _finite(over0) and over60 > max(2.0 * over0, over0 + 20.0)
    st = REPRODUCED if (big and more) else (PARTLY if (more or big) else NOT_REPRODUCED)
    ev = (f"ToF overestimation (-E_d_vs_truth) at {int(dmax)} mm: {_fmt(over60)} at 60 deg vs {_fmt(over0)} at 0 deg; "
          f"thesis-definition E_d at 60 deg {_fmt(thesis_e)} "
          f"(published about +{PUBLISHED_TOF_OVER_MM:.0f} mm overestimation at 60 deg, 3 m"
          + (f"; the ideal sensor's E_d there is {_fmt(ideal)}, the perspective weighting of a tilted plane"
             if _finite(ideal) else "")
          + ")")
    return Outcome(st, ev, {"over60_mm": over60, "over0_mm": over0})


def _check_d415_accurate(res: Results) -> Outcome:
    rows = [r for r in res.select(experiment="board", sensor=D415, metric=DIST_METRIC).rows if _finite(r["value"])]
    if not rows:
        return Outcome.na("no D415 board distance results")
    ok = [abs(r["value"]) <= FINE_DISTANCE_SHARE * r["distance_mm"] for r in rows]
    worst = max(rows, key=lambda r: abs(r["value"]) / r["distance_mm"])
    share = sum(ok) / len(ok)
    st = REPRODUCED if share == 1.0 else (PARTLY if share >= 0.8 else NOT_REPRODUCED)
    ev = (f"{sum(ok)} of {len(ok)} D415 board shots within {100 * FINE_DISTANCE_SHARE:.0f} % of the distance; worst "
          f"E_d_vs_truth {_fmt(worst['value'])} at {int(worst['distance_mm'])} mm, {worst['angle_deg']:.0f} deg "
          f"({worst['preset']})")
    return Outcome(st, ev, {"share_ok": share})


def _check_oak_under(res: Results) -> Outcome:
    rows = [r for r in res.select(experiment="board", sensor=OAK, metric=DIST_METRIC).rows
            if _finite(r["value"]) and (r["angle_deg"] or 0) >= 30 and (r["distance_mm"] or 0) >= 1500]
    if not rows:
        return Outcome.na("needs OAK-D-Lite board E_d at >= 30 deg and >= 1.5 m")
    under = [r["value"] > 0 for r in rows]
    slight = [abs(r["value"]) <= 0.10 * r["distance_mm"] for r in rows]
    mean_share = float(np.mean([r["value"] / r["distance_mm"] for r in rows]))
    st = REPRODUCED if all(under) and all(slight) else (PARTLY if sum(under) > len(under) / 2 else NOT_REPRODUCED)
    ev = (f"OAK-D-Lite E_d_vs_truth > 0 (reads short) in {sum(under)} of {len(rows)} shots at angle and distance, "
          f"|E_d_vs_truth| <= 10 % of d in {sum(slight)}; mean E_d_vs_truth / d = {100 * mean_share:+.1f} %")
    return Outcome(st, ev, {"mean_share": mean_share})


def _check_wall_distance(res: Results) -> Outcome:
    n_ok, n_tot, parts = 0, 0, []
    for s in (TOF, D415):
        low = [r for r in res.select(experiment="wall", sensor=s, metric=DIST_METRIC, angle_deg=(0.0, 30.0)).rows
               if _finite(r["value"])]
        high = [r for r in res.select(experiment="wall", sensor=s, metric=DIST_METRIC, angle_deg=60.0).rows
                if _finite(r["value"])]
        if not low or not high:
            continue
        good = all(abs(r["value"]) <= FINE_DISTANCE_SHARE * r["distance_mm"] for r in low)
        e_low = float(np.mean([abs(r["value"]) / r["distance_mm"] for r in low]))
        e_high = float(np.mean([abs(r["value"]) / r["distance_mm"] for r in high]))
        n_tot += 2
        n_ok += int(good) + int(e_high > e_low)
        th = [abs(r["value"]) / r["distance_mm"] for r in res.select(experiment="wall", sensor=s, metric="E_d",
                                                                     angle_deg=60.0).rows if _finite(r["value"])]
        n_good = sum(abs(r["value"]) <= FINE_DISTANCE_SHARE * r["distance_mm"] for r in low)
        worst = max(abs(r["value"]) / r["distance_mm"] for r in low)
        parts.append(f"{s}: {n_good} of {len(low)} shots at 0/30 deg within {100 * FINE_DISTANCE_SHARE:.0f} % of d "
                     f"(worst {100 * worst:.2f} %); mean |E_d_vs_truth|/d {100 * e_low:.2f} % at 0/30 deg, "
                     f"{100 * e_high:.2f} % at 60 deg"
                     + (f" (thesis-definition |E_d|/d at 60 deg {100 * np.mean(th):.2f} %)" if th else ""))
    if not n_tot:
        return Outcome.na("needs ToF or D415 wall E_d at 0/30 and at 60 deg")
    ideal = res.select(experiment="wall", sensor=REFERENCE_SENSOR, metric="E_d", angle_deg=60.0)
    iv = [abs(r["value"]) / r["distance_mm"] for r in ideal.rows if _finite(r["value"])]
    note = (f"; ideal sensor's thesis-definition |E_d|/d at 60 deg: {100 * np.mean(iv):.2f} %, the perspective part"
            if iv else "")
    return Outcome(_status(n_ok, n_tot), "; ".join(parts) + note, {})


def _check_oak_wall_distance(res: Results) -> Outcome:
    rows = [r for r in res.select(experiment="wall", sensor=OAK, metric=DIST_METRIC).rows
            if _finite(r["value"]) and 2000 <= (r["distance_mm"] or 0) <= 3000]
    if not rows:
        return Outcome.na("needs OAK-D-Lite wall E_d at 2-3 m")
    share = float(np.mean([abs(r["value"]) / r["distance_mm"] for r in rows]))
    lo, hi = OAK_WALL_SHARE
    st = REPRODUCED if lo <= share <= hi else (PARTLY if share >= lo / 2 else NOT_REPRODUCED)
    ev = (f"OAK-D-Lite mean |E_d_vs_truth| / d at 2-3 m on the wall: {100 * share:.1f} % (published 10-25 %) "
          f"over {len(rows)} shots")
    return Outcome(st, ev, {"share": share})


def _check_oak_pocket(res: Results) -> Outcome:
    shots = _pocket_rows(res, OAK)
    if not shots:
        return Outcome.na("no OAK-D-Lite cuboid results")
    unresolved = sum(not _resolved(s) for s in shots.values())
    share = unresolved / len(shots)
    st = REPRODUCED if share >= 0.75 else (PARTLY if share >= 0.25 else NOT_REPRODUCED)
    depths = [s["pocket_depth"]["value"] for s in shots.values()
              if "pocket_depth" in s and _finite(s["pocket_depth"]["value"])]
    ev = (f"pocket not separated (measured depth outside "
          f"{100 * POCKET_DEPTH_BAND[0]:.0f}-{100 * POCKET_DEPTH_BAND[1]:.0f} % "
          f"of true, or no pocket points) in "
          f"{unresolved} of {len(shots)} OAK-D-Lite shots; "
          + (f"measured depths {', '.join(f'{d:.1f}' for d in depths)} mm" if depths
             else "no shot gave a pocket depth"))
    return Outcome(st, ev, {"unresolved_share": share})


def _check_tof_narrow(res: Results) -> Outcome:
    shots = {k: v for k, v in _pocket_rows(res, TOF).items()
             if "E_p" in v and _narrow(v["E_p"]["pocket"])}
    if not shots:
        return Outcome.na("no ToF results on narrow (10 mm) pockets")
    ok = sum(_resolved(s) for s in shots.values())
    depths = [s["pocket_depth"]["value"] if "pocket_depth" in s else float("nan") for s in shots.values()]
    ep = [s["E_p"]["value"] for s in shots.values() if _finite(s["E_p"]["value"])]
    true = sorted({_true_depth(s["pocket_depth"]) for s in shots.values() if "pocket_depth" in s})
    st = REPRODUCED if ok == len(shots) else (PARTLY if ok else NOT_REPRODUCED)
    ev = (f"ToF resolved {ok} of {len(shots)} narrow-pocket shots (true depth "
          f"{', '.join(f'{t:.1f}' for t in true) or 'n/a'} mm); measured depths "
          f"{', '.join(_fmt(v, '', 1) for v in depths)} mm; mean E_p {_fmt(float(np.mean(ep)) if ep else None)}")
    return Outcome(st, ev, {})


def _check_d415_narrow(res: Results) -> Outcome:
    d = {k: v for k, v in _pocket_rows(res, D415).items() if "E_p" in v and _narrow(v["E_p"]["pocket"])}
    if not d:
        return Outcome.na("no D415 results on narrow (10 mm) pockets")
    tof = res.mean("E_p", experiment="cuboid", sensor=TOF, pocket=_narrow)
    fails = 0
    for s in d.values():
        e = s["E_p"]["value"]
        if not _resolved(s) or (_finite(tof) and _finite(e) and e >= 1.5 * tof):
            fails += 1
    d_ep = res.mean("E_p", experiment="cuboid", sensor=D415, pocket=_narrow)
    st = REPRODUCED if fails == len(d) else (PARTLY if fails else NOT_REPRODUCED)
    ev = (f"D415 failed (unresolved or E_p >= 1.5 x ToF) on {fails} of {len(d)} narrow-pocket shots; mean E_p "
          f"D415 {_fmt(d_ep)}, ToF {_fmt(tof)}")
    return Outcome(st, ev, {})


def _check_wide_similar(res: Results) -> Outcome:
    tof = res.mean("E_p", experiment="cuboid", sensor=TOF, pocket=_wide)
    d415 = res.mean("E_p", experiment="cuboid", sensor=D415, pocket=_wide)
    if not (_finite(tof) and _finite(d415)):
        return Outcome.na("needs ToF and D415 E_p on wide (>= 20 mm) pockets")
    ok = abs(tof - d415) <= max(0.5, 0.5 * max(tof, d415))
    return Outcome(REPRODUCED if ok else NOT_REPRODUCED,
                   f"wide pockets: mean E_p ToF {_fmt(tof)}, D415 {_fmt(d415)}; difference {_fmt(abs(tof - d415))} "
                   f"(similar up to {_fmt(max(0.5, 0.5 * max(tof, d415)))})",
                   {"tof": tof, "d415": d415})


def _check_distance_10x10(res: Results) -> Outcome:
    n_ok, n_tot, parts = 0, 0, []
    for s in (TOF, D415):
        spreads = {}
        for p in res.unique("pocket", experiment="cuboid", sensor=s):
            byd = res.by_distance("E_p", experiment="cuboid", sensor=s, pocket=p)
            if len(byd) >= 2:
                spreads[p] = max(byd.values()) - min(byd.values())
        if "10x10" not in spreads or len(spreads) < 2:
            continue
        other = max(v for p, v in spreads.items() if p != "10x10")
        n_tot += 1
        n_ok += int(spreads["10x10"] > NOISY_FACTOR * other)
        parts.append(f"{s}: E_p range over distance 10x10 {spreads['10x10']:.2f} mm, largest other {other:.2f} mm")
    if not n_tot:
        return Outcome.na("needs ToF or D415 E_p of the 10x10 and another pocket at two or more distances")
    return Outcome(_status(n_ok, n_tot), "; ".join(parts), {})


def _pedal(res, sensor, preset=None, pipeline="thesis"):
    f = dict(experiment="pedal", sensor=sensor, pipeline=pipeline)
    if preset is not None:
        f["preset"] = preset
    return res.select(**f)


def _check_d415_pedal_any_scan(res: Results) -> Outcome:
    """8a's criterion until issue 32: counted on a scan of any length."""
    return _check_d415_pedal(res, full_scan_only=False)


def _check_d415_pedal(res: Results, full_scan_only: bool = True) -> Outcome:
    """E_m, point count and registration of the D415's thesis-pipeline scans. The thesis fused 100 frames
    (section 4.7); a shorter scan (the quick study's) accumulates less drift and fewer points, so there the
    status is indicative only and not counted (``Outcome.counted``)."""
    cfgs = [c for c in res.configs(D415) if _pedal(res, D415, c[1]).rows]
    if not cfgs:
        return Outcome.na("no D415 pedal scan")
    frames = [_pedal(res, D415, p).mean("n_frames") for _, p in cfgs]
    short = [int(n) for n in frames if _finite(n) and n < PUBLISHED_PEDAL_FRAMES]
    o = _check_d415_pedal_scans(res, cfgs)
    if short and full_scan_only:
        return Outcome(o.status, f"scan of {min(short)} frames, shorter than the thesis' {PUBLISHED_PEDAL_FRAMES} "
                       "(section 4.7): indicative, not counted; " + o.evidence, o.numbers, counted=False)
    return o


def _check_d415_pedal_scans(res: Results, cfgs) -> Outcome:
    lo, hi = PUBLISHED_PEDAL_E_M_MM / SAME_ORDER_FACTOR, PUBLISHED_PEDAL_E_M_MM * SAME_ORDER_FACTOR
    n_ok, parts = 0, []
    for _, p in cfgs:
        sel = _pedal(res, D415, p)
        e = sel.mean("E_m")                          # the mean over the study's repeats (one row without)
        fit = sel.mean("registration_fitness")
        if not _finite(e):
            parts.append(f"{label(D415, p)}: no E_m")
            continue
        npts = [r["n_points"] for r in sel.select(metric="E_m").rows
                if _finite(r["value"]) and _finite(r["n_points"])]
        n = int(round(float(np.mean(npts)))) if npts else None
        n_ok_pts = (_finite(n)
                    and PUBLISHED_PEDAL_POINTS / SAME_ORDER_FACTOR <= n <= PUBLISHED_PEDAL_POINTS * SAME_ORDER_FACTOR)
        ok = lo <= e <= hi and (not _finite(fit) or fit >= 0.5) and n_ok_pts
        n_ok += int(ok)
        parts.append(f"{label(D415, p)}: E_m {_fmt(e)} with {n} points (fitness "
                     f"{_fmt(fit, '', 2)})")
    ev = "; ".join(parts) + (f" - published {PUBLISHED_PEDAL_E_M_MM} mm with about {PUBLISHED_PEDAL_POINTS} points; "
                             f"needs E_m in {lo:.2f}-{hi:.2f} mm, {PUBLISHED_PEDAL_POINTS / SAME_ORDER_FACTOR:.0f}-"
                             f"{PUBLISHED_PEDAL_POINTS * SAME_ORDER_FACTOR:.0f} points, fitness >= 0.5")
    return Outcome(_status(n_ok, len(cfgs)), ev, {})


def _check_pedal_fails(sensor: str, what: str):
    def check(res: Results) -> Outcome:
        cfgs = [c for c in res.configs(sensor) if _pedal(res, sensor, c[1]).rows]
        if not cfgs:
            return Outcome.na(f"no {sensor} pedal scan")
        d415 = _pedal(res, D415).mean("E_m")
        n_ok, parts = 0, []
        for _, p in cfgs:
            sel = _pedal(res, sensor, p)
            e = sel.mean("E_m")
            fit = sel.mean("registration_fitness")
            failed = (not _finite(e)) or (_finite(fit) and fit < 0.5) or (_finite(d415) and e >= NOISY_FACTOR * d415)
            n_ok += int(failed)
            parts.append(f"{label(sensor, p)}: E_m {_fmt(e)}, fitness {fit:.2f}" if _finite(fit) else
                         f"{label(sensor, p)}: E_m {_fmt(e)}")
        return Outcome(_status(n_ok, len(cfgs)), "; ".join(parts) + f" (D415 {_fmt(d415)})", {})

    check.__name__ = f"_check_pedal_fails_{sensor}"
    return check


def _check_decisions(res: Results) -> Outcome:
    g = decision_guidance(res, sensors=THESIS_SENSORS)
    dist_best = g["summary"].get("distance")
    shape_best = g["summary"].get("shape")
    if not dist_best and not shape_best:
        return Outcome.na("no thesis-sensor results to derive the decision guidance from")
    ok = (int(dist_best is not None and dist_best.startswith(D415))
          + int(shape_best is not None and shape_best.startswith(D415)))
    ev = (f"derived overall choice among the thesis' cameras for distance measurement: {dist_best or 'n/a'}; for shape "
          f"measurement: {shape_best or 'n/a'} (the thesis recommends the active stereo D415 for both, the ToF for "
          f"structural detail on matte parts, the passive OAK-D-Lite only for rough depth of textured scenes)")
    return Outcome(_status(ok, 2), ev, {"distance": dist_best, "shape": shape_best})


FINDINGS: tuple = (
    Finding("1a", 1, "ToF on shiny metal spheres: strong conical distortion, large sphere spacing error",
            f"ToF E_s on iron/aluminium sets >= {LARGE_SPACING_MM} mm and >= {NOISY_FACTOR} x D415's",
            _check_tof_metal_spacing),
    Finding("1b", 1, "ToF sphere radius error falls with distance (metal spheres)",
            f"ToF E_r falls from the nearest to the farthest distance by >= max({NO_TREND_MM} mm, "
            f"{100 * TREND_SHARE:.0f} % of the nearest value) (partly: any fall)", _check_tof_radius_distance),
    Finding("1c", 1, "ToF on matte wooden spheres is fair",
            "ToF E_s on wood <= half of E_s on metal, and E_r on wood <= E_r on metal", _check_tof_wood_fair),
    Finding("1d", 1, "D415 fits radius and spacing well on every material, without a distance trend",
            f"per preset and sphere set E_r, E_s <= {GOOD_SPHERE_MM} mm; within each sphere set, over the distances "
            f"that set was shot at, change over distance <= max({NO_TREND_MM} mm, {100 * TREND_SHARE:.0f} % of the "
            "set's mean)", _check_d415_spheres),
    Finding("1e", 1, "OAK-D-Lite sphere clouds are too noisy to fit spheres",
            f"half the sphere fits fail, or the mean E_r of the others is >= {100 * MEANINGLESS_RADIUS_SHARE:.0f} % "
            "of the radius", _check_oak_spheres),
    Finding("2a", 2, "Board at 0 deg: the ToF shows the least flat-form distortion",
            "ToF's mean E_f at 0 deg within 10 % of the best thesis sensor configuration", _check_tof_flattest),
    Finding("2b", 2, "Board at 0 deg: D415 similar to the ToF at short range, worse with distance",
            f"D415 E_f at the farthest distance >= 1.5 x at the nearest; at the nearest <= {NOISY_FACTOR} x ToF's",
            _check_d415_flat_distance),
    Finding("2c", 2, "Board at 0 deg: OAK-D-Lite noisy near, (too) flat far away",
            "OAK mean E_f at the nearest distance above ToF's and D415's, and its median E_f (the box plot's bulk) "
            "lower at the farthest than at the nearest or at most "
            f"{FLAT_MEDIAN_MM} mm (completely flat bulk)",
            _check_oak_flat),
    Finding("3a", 3, "Board at higher incidence: D415 and ToF distort strongly on wood",
            "E_f_z(60 deg) / E_f_z(0 deg) >= 2 at matching distances (E_f_z: the thesis' distance along z, "
            "which alone doubles an unchanged perpendicular scatter at 60 deg; the evidence gives both ratios)",
            _check_incidence_wood),
    Finding("3b", 3, "Board at higher incidence: OAK-D-Lite distorts most",
            "OAK's mean E_f at 60 deg is the largest of the thesis sensors", _check_oak_worst_angle),
    Finding("4a", 4, "Concrete wall: ToF and D415 far flatter than on the wooden board",
            "E_f(wall) / E_f(board) <= 1/1.5 at matching distance and angle", _check_wall_better),
    Finding("4b", 4, "Concrete wall: OAK-D-Lite comparable to the others at low range",
            f"OAK's wall E_f at 0 deg within 1 m <= {NOISY_FACTOR} x the best of ToF and D415", _check_oak_wall_near),
    Finding("5a", 5, "Board distance: every sensor fine at 0 deg and short range",
            f"|E_d_vs_truth| <= {100 * FINE_DISTANCE_SHARE:.0f} % of the distance at 0 deg in every shot below "
            f"{SHORT_RANGE_MM:.0f} mm (the short range: the ToF deviates from about 1 m on)",
            _check_all_fine_near),
    Finding("5b", 5, "Board distance: ToF overestimates from about 1 m on, growing with distance",
            "-E_d_vs_truth > 1 % of d at every distance >= 1 m (0 deg), and larger at the farthest distance than "
            "at the nearest",
            _check_tof_over_distance),
    Finding("5c", 5, "Board distance: ToF overestimates far more at high incidence (about +700 mm at 60 deg, 3 m)",
            f"-E_d_vs_truth at 60 deg >= {PUBLISHED_TOF_OVER_MM / SAME_ORDER_FACTOR:.0f} mm (same order as 700 mm) and "
            "> 2 x the 0 deg value at the same distance", _check_tof_over_angle),
    Finding("5d", 5, "Board distance: D415 accurate",
            f"|E_d_vs_truth| <= {100 * FINE_DISTANCE_SHARE:.0f} % of the distance in every D415 board shot",
            _check_d415_accurate),
    Finding("5e", 5, "Board distance: OAK-D-Lite slightly underestimates at angle and distance",
            "E_d_vs_truth > 0 and <= 10 % of d at >= 30 deg and >= 1.5 m", _check_oak_under),
    Finding("6a", 6, "Wall distance: ToF and D415 good at 0 and 30 deg, worse at 60 deg",
            f"|E_d_vs_truth| <= {100 * FINE_DISTANCE_SHARE:.0f} % of d at 0/30 deg; "
            "mean |E_d_vs_truth|/d larger at 60 deg",
            _check_wall_distance),
    Finding("6b", 6, "Wall distance: OAK-D-Lite systematic error of 10-25 % of the distance at 2-3 m",
            "mean |E_d_vs_truth| / d at 2-3 m within 10-25 % (partly: >= 5 %)", _check_oak_wall_distance),
    Finding("7a", 7, "Cut-outs: OAK-D-Lite cannot separate the pocket from the top face (uniform black PLA)",
            f"measured pocket depth outside {100 * POCKET_DEPTH_BAND[0]:.0f}-{100 * POCKET_DEPTH_BAND[1]:.0f} % "
            "of the true "
            "depth (or no pocket points) in >= 75 % of the shots (partly: >= 25 %)",
            _check_oak_pocket),
    Finding("7b", 7, "Cut-outs: ToF resolves narrow pockets",
            f"ToF's measured depth within {100 * POCKET_DEPTH_BAND[0]:.0f}-{100 * POCKET_DEPTH_BAND[1]:.0f} % "
            "of the true "
            "depth on every 10 mm wide pocket (partly: on some)",
            _check_tof_narrow),
    Finding("7c", 7, "Cut-outs: D415 cannot scan very narrow cuts (pattern density)",
            "on 10 mm wide pockets the D415 leaves the pocket unresolved or has E_p >= 1.5 x ToF's",
            _check_d415_narrow),
    Finding("7d", 7, "Cut-outs: on wider pockets ToF and D415 are similar",
            "mean E_p on pockets >= 20 mm wide differ by <= max(0.5 mm, 50 % of the larger), i.e. neither is clearly "
            f"worse ({NOISY_FACTOR} x the other)", _check_wide_similar),
    Finding("7e", 7, "Cut-outs: distance matters only for the 10 x 10 pocket",
            f"range of E_p over the distances for 10x10 > {NOISY_FACTOR} x that of any other pocket",
            _check_distance_10x10),
    Finding("8a", 8, "Pedal: D415 completes the multi-view scan, E_m about 2.0 mm with about 5000 points, both presets",
            f"thesis pipeline E_m and the scan's point count within a factor {SAME_ORDER_FACTOR:.0f} of 2.0 mm and "
            f"{PUBLISHED_PEDAL_POINTS} points, and registered (fitness >= 0.5), for both D415 presets; judged on "
            f"a scan of the thesis' {PUBLISHED_PEDAL_FRAMES} frames (a shorter scan: indicative, not counted)",
            _check_d415_pedal),
    Finding("8b", 8, "Pedal: the ToF distorts on glossy surfaces at high incidence, so rigid ICP fails",
            f"thesis pipeline: registration fails (fitness < 0.5), or E_m >= {NOISY_FACTOR} x D415's",
            _check_pedal_fails(TOF, "ToF")),
    Finding("8c", 8, "Pedal: OAK-D-Lite too noisy for the scan",
            f"thesis pipeline: registration fails (fitness < 0.5), or E_m >= {NOISY_FACTOR} x D415's",
            _check_pedal_fails(OAK, "OAK-D-Lite")),
    Finding("9", 9, "Decision diagrams for choosing a sensor for distance and for shape measurement",
            "the guidance derived from these results picks the D415 overall for distance and for shape",
            _check_decisions),
)


#: criteria changed after simulated results had been seen, oldest first (the module docstring)
HISTORY = {
    "1d": (CriterionChange(
        "issue 32",
        f"per preset and sphere set E_r, E_s <= {GOOD_SPHERE_MM} mm; change over distance of the preset's sphere "
        f"rows pooled over the sets <= max({NO_TREND_MM} mm, {100 * TREND_SHARE:.0f} % of the mean)",
        "section 5.1 states the absence of a distance trend per dataset, and section 4.4 shot every set at every "
        "distance; the study shoots some sets at fewer distances (the quick study: wood at 500 mm only), so the "
        "pooled trend compared wood at 500 mm with iron alone at 800 mm",
        _check_d415_spheres_pooled),),
    "2a": (CriterionChange(
        "2026-12-21 (a33e36a, STUDY_VERSION 5)",
        "the same criterion on a truth ROI that kept the board face's one-pixel outline ring",
        "section 4.5 segments the board by colour (the RGB-D cameras) or by depth and intensity (the ToF), which "
        "leaves out the edge pixels whose footprint reaches the room behind; the ring (3 % of the board at 3 m) "
        "held half of the ToF's and the D415's E_f there",
        None, "not reproduced (full and quick truth-ROI studies before the change, which were also run before the "
              "ToF's edge-aware denoiser of the same days; the results no longer hold the ring, so it cannot be "
              "recomputed)"),),
    "2c": (CriterionChange(
        "2026-12-14 (6b7032a)",
        "OAK E_f at the nearest distance above ToF's and D415's, and its mean E_f lower at the farthest than at "
        "the nearest",
        "section 5.2.1 reads the far board as estimated at one depth and puts the box plot's non-zero mean down "
        "to a few outliers, so the bulk (median) is what it calls flat",
        _check_oak_flat_mean),),
    "3a": (CriterionChange(
        "2026-12-17 (c69e446)",
        "E_f(60 deg) / E_f(0 deg) >= 2 at matching distances, E_f perpendicular to the fitted plane",
        "the thesis' flatness error (section 3.5.2, eq. 3.5) is the distance along z to the fitted plane, not the "
        "perpendicular one. Note: along z an unchanged perpendicular scatter reads 1 / cos 60 deg = 2 x at "
        "60 deg, the threshold itself, so the current criterion can pass on geometry alone",
        _check_incidence_wood_perpendicular),),
    "4a": (CriterionChange(
        "2026-12-21 (a33e36a, STUDY_VERSION 5)",
        "the same criterion on a truth ROI that kept the board face's one-pixel outline ring",
        "as for 2a (section 4.5's segmentation leaves out the outline); the ring had inflated the board's E_f "
        "and with it the wall / board contrast",
        None, "partly reproduced (full and quick truth-ROI studies before the change and before the ToF's "
              "edge-aware denoiser); not recomputable from the results"),),
    "5a": (CriterionChange(
        "issue 32",
        f"|E_d_vs_truth| <= {100 * FINE_DISTANCE_SHARE:.0f} % of the distance at the nearest distance shot, 0 deg",
        "section 5.3.1 makes the statement for the short range and has the ToF deviate from about 1000 mm on; "
        "the nearest shot of the quick study is that 1000 mm",
        _check_all_fine_nearest),),
    "8a": (CriterionChange(
        "issue 32",
        "the same criterion, counted on a scan of any length",
        "section 4.7 fused 100 consecutive frames; the quick study's 5-frame scan drifts less and holds fewer "
        "points, so its E_m says little about the thesis' 2.0 mm",
        _check_d415_pedal_any_scan),),
}


def _as_judged(f: Finding) -> Finding:
    """``f`` judged on the thesis' configurations (module docstring), with its source, statement and history."""
    src, stmt = SOURCES[f.id]
    hist = tuple(dataclasses.replace(h, check=_on_thesis_configs(h.check)) if h.check else h
                 for h in HISTORY.get(f.id, ()))
    return dataclasses.replace(f, check=_on_thesis_configs(f.check), source=src, statement=stmt, history=hist)


FINDINGS = tuple(_as_judged(f) for f in FINDINGS)


def evaluate_findings(results) -> list[tuple[Finding, Outcome]]:
    """Run every check of :data:`FINDINGS` over ``results`` (a :class:`Results` or rows)."""
    res = results if isinstance(results, Results) else Results(results)
    return [(f, _run_check(f.check, res)) for f in FINDINGS]


def _run_check(check, res: Results) -> Outcome:
    try:
        return check(res)
    except Exception as e:  # noqa: BLE001 - a broken check is reported, not hidden
        return Outcome(NOT_AVAILABLE, f"check failed: {type(e).__name__}: {e}", {})


def evaluate_findings_per_repeat(results) -> dict | None:
    """Each finding's status on every repeat of a study alone (:attr:`StudyConfig.repeats`), or None when
    the results hold one capture per configuration.

    The repeats are told apart by the rows' ``seed`` (repeat ``r`` captured with ``seed + REPEAT_SEED_STEP r``;
    rows without a seed count with every repeat). Returns ``{"seeds": [seed, ...], "status": {finding id:
    [status per seed]}}``: how often a behaviour shows when each configuration is captured once, as the
    thesis did."""
    res = results if isinstance(results, Results) else Results(results)
    subsets = _repeat_subsets(res)
    if subsets is None:
        return None
    out = {f.id: [] for f in FINDINGS}
    for _, sub in subsets:
        for f, o in evaluate_findings(sub):
            out[f.id].append(o.status)
    return {"seeds": [sd for sd, _ in subsets], "status": out}


def _repeat_subsets(res: Results):
    """``[(seed, Results of that repeat alone)]``, or None with fewer than two repeats (rows without a seed
    count with every repeat)."""
    seeds = sorted({int(r["seed"]) for r in res.rows if _finite(r.get("seed"))})
    if len(seeds) < 2:
        return None
    unseeded = [r for r in res.rows if not _finite(r.get("seed"))]
    return [(sd, Results([r for r in res.rows if _finite(r.get("seed")) and int(r["seed"]) == sd] + unseeded))
            for sd in seeds]


#: how far a status can be trusted: every repeat of a full study / one capture per configuration / a quick study
ROBUST, SINGLE_SEED, INDICATIVE = "robust", "single-seed", "indicative"


@dataclasses.dataclass(frozen=True)
class Judgement:
    """A finding as the report counts it. ``outcome``: the check on the results (the mean over the repeats);
    ``per_repeat``: the status on each repeat alone (None with one repeat); ``status``: the counted status
    (:func:`robust_status` of ``per_repeat``, else the outcome's); ``label``: :data:`ROBUST` (every repeat of a
    full study), :data:`SINGLE_SEED` or :data:`INDICATIVE` (a quick study); ``counted``: False where the
    status is indicative whatever the study (``Outcome.counted``: 8a on a short scan); ``previous``: per entry of
    the finding's history, the status under that earlier criterion by the same rule (the recorded status where
    the earlier check cannot run on these results)."""

    finding: Finding
    outcome: Outcome
    per_repeat: list | None
    status: str
    label: str
    counted: bool
    previous: tuple


def _judge_check(check, res: Results, subsets) -> tuple[Outcome, list | None, str]:
    o = _run_check(check, res)
    if subsets is None:
        return o, None, o.status
    per = [_run_check(check, sub).status for _, sub in subsets]
    return o, per, robust_status(per)


def judge_findings(results, quick: bool = False) -> list[Judgement]:
    """Every finding of :data:`FINDINGS` judged by the robust rule (module docstring), with the statuses under
    its earlier criteria. ``quick``: the results are a quick study's (every status :data:`INDICATIVE`)."""
    res = results if isinstance(results, Results) else Results(results)
    subsets = _repeat_subsets(res)
    label_ = INDICATIVE if quick else (ROBUST if subsets else SINGLE_SEED)
    out = []
    for f in FINDINGS:
        o, per, st = _judge_check(f.check, res, subsets)
        prev = []
        for h in f.history:
            if h.check is None:
                prev.append((h, h.recorded or NOT_AVAILABLE, False))
            else:
                prev.append((h, _judge_check(h.check, res, subsets)[2], True))
        out.append(Judgement(f, o, per, st, label_ if o.counted else INDICATIVE, o.counted, tuple(prev)))
    return out


def headline(judgements) -> dict:
    """The report's headline: ``{"label": ..., "counts": {status: n}, "not_counted": [finding id, ...]}`` over
    the counted findings (:func:`judge_findings`)."""
    js = list(judgements)
    counts = {st: 0 for st in (*STATUS_ORDER, NOT_AVAILABLE)}
    for j in js:
        if j.counted:
            counts[j.status] += 1
    labels = {j.label for j in js if j.counted}
    return {"label": labels.pop() if len(labels) == 1 else (INDICATIVE if INDICATIVE in labels else SINGLE_SEED),
            "counts": counts, "not_counted": [j.finding.id for j in js if not j.counted]}
