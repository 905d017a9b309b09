"""The thesis study's findings protocol (issue 32): sources and frozen criteria with their history, the robust
rule over repeats, indicative quick statuses, 1d's per-set trend, 5a's short range, 8a on the full scan, and
the fitted / predicted role of each result row."""
from __future__ import annotations

import csv
import re

import pytest

from simsensors.studies.thesis import RESULT_COLUMNS
from simsensors.studies.thesis import findings as FD
from simsensors.studies import validation as V
from simsensors.studies.thesis import roles as RL
from simsensors.studies.thesis.report import write_report

R, P, N, NA = FD.REPRODUCED, FD.PARTLY, FD.NOT_REPRODUCED, FD.NOT_AVAILABLE


def _rows(spec, seed=0):
    out = []
    for sensor, preset, exp, metric, value, extra in spec:
        r = {"experiment": exp, "sensor": sensor, "preset": preset, "scene": f"{exp}_{extra.get('distance_mm')}",
             "artefact": "", "material": "", "distance_mm": None, "angle_deg": 0.0, "pocket": "", "sphere_set": "",
             "pipeline": "", "roi": "truth", "metric": metric, "value": value, "unit": "mm", "n_points": 100,
             "seed": seed, "note": ""}
        r.update(extra)
        out.append(r)
    return out


def _finding(fid):
    return next(f for f in FD.FINDINGS if f.id == fid)


def _judged(judgements, fid):
    return next(j for j in judgements if j.finding.id == fid)


def _spheres_1a(tof_es, seed=0):
    return _rows([("basler_tof", "default", "spheres", "E_s", tof_es, {"sphere_set": "iron", "distance_mm": 500.0}),
                  ("d415", "high_accuracy", "spheres", "E_s", 0.5, {"sphere_set": "iron", "distance_mm": 500.0})],
                 seed)


def _board_2c(oak_mean_far, oak_median_far):
    spec = [("oak_d_lite", "E_f", 500.0, 40.0), ("oak_d_lite", "E_f_median", 500.0, 20.0),
            ("oak_d_lite", "E_f", 3000.0, oak_mean_far), ("oak_d_lite", "E_f_median", 3000.0, oak_median_far),
            ("basler_tof", "E_f", 500.0, 3.0), ("d415", "E_f", 500.0, 1.0)]
    return _rows([(s, "high_accuracy" if s != "basler_tof" else "default", "board", m, v,
                   {"distance_mm": d, "angle_deg": 0.0}) for s, m, d, v in spec])


# --------------------------------------------------------------------------- the robust rule


@pytest.mark.parametrize("statuses, robust", [
    ([R, R, R], R),
    ([R, R, P], P),
    ([R, P, N], N),          # one repeat without the behaviour: not reproduced
    ([P, P, P], P),
    ([N, N, N], N),
    ([R, R, NA], P),         # not judged on every repeat: at most partly
    ([N, NA, NA], N),
    ([NA, NA, NA], NA),
    ([], NA),
    ([R], R),                # one status: as it is
    ([P], P),
])
def test_robust_status_is_the_worst_status_over_the_repeats(statuses, robust):
    assert FD.robust_status(statuses) == robust


def test_a_finding_counts_as_reproduced_only_when_every_repeat_reproduces_it():
    """Three repeats (seeds 0, 1000, 2000): 1a holds on two and not on the third. The mean over the repeats
    passes, the robust status does not, and the headline counts the robust status."""
    rows = _spheres_1a(6.0, 0) + _spheres_1a(6.0, 1000) + _spheres_1a(0.3, 2000)
    js = FD.judge_findings(rows)
    j = _judged(js, "1a")
    assert j.outcome.status == R                       # mean E_s 4.1 mm: passes on the mean
    assert j.per_repeat == [R, R, N] and j.status == N and j.label == FD.ROBUST and j.counted
    head = FD.headline(js)
    assert head["label"] == FD.ROBUST and head["counts"][N] >= 1 and head["counts"][R] == 0
    # every repeat reproducing it: reproduced
    rows = _spheres_1a(6.0, 0) + _spheres_1a(5.0, 1000) + _spheres_1a(7.0, 2000)
    assert _judged(FD.judge_findings(rows), "1a").status == R


def test_one_repeat_is_single_seed_and_a_quick_study_is_indicative():
    rows = _spheres_1a(6.0)
    j = _judged(FD.judge_findings(rows), "1a")
    assert (j.status, j.label, j.per_repeat) == (R, FD.SINGLE_SEED, None)
    jq = FD.judge_findings(rows, quick=True)
    assert {x.label for x in jq} == {FD.INDICATIVE} and FD.headline(jq)["label"] == FD.INDICATIVE
    # a quick study with repeats is still indicative
    rows3 = _spheres_1a(6.0, 0) + _spheres_1a(6.0, 1000)
    assert _judged(FD.judge_findings(rows3, quick=True), "1a").label == FD.INDICATIVE


def test_report_headline_uses_the_robust_rule_and_labels_quick_statuses(tmp_path):
    rows = _spheres_1a(6.0, 0) + _spheres_1a(6.0, 1000) + _spheres_1a(0.3, 2000)
    full = tmp_path / "full"
    write_report(full, rows, run_info={"config": {"quick": False, "repeats": 3}})
    html = (full / "report.html").read_text()
    assert "robust rule: the worst status over the 3 repeats" in html
    assert "<td>0 reproduced, 0 partly, " in html          # 1a: reproduced on the mean, not on seed 2000
    fc = {r["id"]: r for r in csv.DictReader(open(full / "findings.csv"))}
    assert fc["1a"]["status"] == N and fc["1a"]["status_mean"] == R and fc["1a"]["label"] == FD.ROBUST
    assert fc["1a"]["per_repeat"] == ";".join([R, R, N]) and fc["1a"]["repeat_seeds"] == "0;1000;2000"
    quick = tmp_path / "quick"
    write_report(quick, _spheres_1a(6.0), run_info={"config": {"quick": True}})
    html = (quick / "report.html").read_text()
    assert "indicative: a quick study" in html
    assert {r["label"] for r in csv.DictReader(open(quick / "findings.csv"))} == {FD.INDICATIVE}
    single = tmp_path / "single"
    write_report(single, _spheres_1a(6.0), run_info={"config": {"quick": False}})
    assert "single-seed: one capture per configuration" in (single / "report.html").read_text()


# --------------------------------------------------------------------------- sources and history


def test_every_finding_cites_the_thesis_and_paraphrases_it():
    assert set(FD.SOURCES) == {f.id for f in FD.FINDINGS}
    for f in FD.FINDINGS:
        assert re.search(r"(section|chapter) \d", f.source), f.id
        assert len(f.statement) > 20 and f.statement != f.claim, f.id
    assert "figure 5.2" in _finding("2c").source and "5.3.1" in _finding("5a").source


def test_the_criteria_changed_after_results_are_recorded_with_their_reason():
    changed = {f.id for f in FD.FINDINGS if f.history}
    assert {"1d", "2a", "2c", "3a", "4a", "5a", "8a"} <= changed
    for f in FD.FINDINGS:
        for h in f.history:
            assert h.previous and h.reason and h.changed
            assert h.check is not None or h.recorded, f.id
    assert "section 5.2.1" in _finding("2c").history[0].reason
    assert "1 / cos 60" in _finding("3a").history[0].reason     # the threshold equals the geometric factor
    assert "fixed before looking at results" not in (FD.__doc__ or "")


def test_the_previous_check_is_evaluated_and_shown_in_the_report(tmp_path):
    """2c: a far board whose bulk is flat while a few outliers keep the mean up. The median rule reproduces
    it; the criterion before it (mean E_f lower far than near) gives partly, and the report says so."""
    rows = _board_2c(45.0, 0.0)
    j = _judged(FD.judge_findings(rows), "2c")
    assert j.status == R
    (h, st, computed), = j.previous
    assert (st, computed) == (P, True) and "mean E_f" in h.previous
    write_report(tmp_path, rows, run_info={"config": {}})
    html = (tmp_path / "report.html").read_text()
    assert "under the previous criterion: partly reproduced" in html
    hist = {r["id"]: r["history"] for r in csv.DictReader(open(tmp_path / "findings.csv"))}
    assert "under the previous criterion: partly reproduced" in hist["2c"]
    # a change in the measurement cannot be recomputed: the status recorded then is shown as such
    assert "(as recorded then)" in hist["2a"] and "not reproduced" in hist["2a"]


def test_previous_criteria_follow_the_robust_rule_over_repeats():
    rows = _board_2c(45.0, 0.0) + [dict(r, seed=1000) for r in _board_2c(35.0, 0.0)]
    j = _judged(FD.judge_findings(rows), "2c")
    assert j.per_repeat == [R, R]
    assert j.previous[0][1] == P           # the mean rule: partly on seed 0 (45 > 40), reproduced on 1000


# --------------------------------------------------------------------------- the fixes of 1d, 5a, 8a


def _d415_spheres():
    """Iron at 500 and 800 mm without a trend; wood (larger E_r, still good) at 500 mm only: pooled over the
    sets, 500 mm holds the mean of iron and wood and 800 mm iron alone, a false fall of 0.55 mm."""
    spec = []
    for sset, d, er in (("iron", 500.0, 0.5), ("iron", 800.0, 0.6), ("wood", 500.0, 1.8)):
        for m, v in (("E_r", er), ("E_s", 0.3)):
            spec.append(("d415", "high_accuracy", "spheres", m, v, {"sphere_set": sset, "distance_mm": d}))
    return _rows(spec)


def test_1d_judges_the_distance_trend_per_sphere_set():
    rows = _d415_spheres()
    o = _finding("1d").check(FD.Results(rows))
    assert o.status == R, o.evidence
    assert "wood: E_r 1.80 mm, E_s 0.30 mm (one distance: no trend to judge)" in o.evidence
    assert "E_r change 500->800 mm +0.10 mm" in o.evidence
    # the pooled criterion it replaced sees a trend that no sphere set has
    j = _judged(FD.judge_findings(rows), "1d")
    assert j.previous[0][1] == P
    # a real trend inside one set still fails the trend part
    trend = [dict(r, value=2.0) if (r["sphere_set"], r["distance_mm"], r["metric"]) == ("iron", 800.0, "E_r")
             else r for r in rows]
    assert _finding("1d").check(FD.Results(trend)).status == P


def _board_ed(shots):
    return _rows([(s, p, "board", FD.DIST_METRIC, v, {"distance_mm": d, "angle_deg": 0.0})
                  for s, p in (("basler_tof", "default"), ("d415", "high_accuracy"), ("oak_d_lite", "high_accuracy"))
                  for d, v in shots.get(s, shots["all"]).items()])


def test_5a_is_judged_at_the_short_range_only():
    """Short range: below 1000 mm, where section 5.3.1 has the ToF start to deviate. The ToF 3 % off at 1 m
    does not break 5a; a shot at 800 mm off by 3 % does; without a shot below 1 m 5a is not available."""
    assert FD.SHORT_RANGE_MM == 1000.0
    check = _finding("5a").check
    ok = _board_ed({"all": {500.0: 2.0, 1000.0: 5.0}, "basler_tof": {500.0: -4.0, 1000.0: -30.0}})
    assert check(FD.Results(ok)).status == R
    assert "1000 mm" not in check(FD.Results(ok)).evidence
    off = _board_ed({"all": {500.0: 2.0, 800.0: 3.0}, "basler_tof": {500.0: -4.0, 800.0: -24.0}})
    assert check(FD.Results(off)).status == P
    quick = _board_ed({"all": {1000.0: 5.0, 3000.0: 10.0}, "basler_tof": {1000.0: -30.0, 3000.0: -200.0}})
    o = check(FD.Results(quick))
    assert o.status == NA and "below 1000 mm" in o.evidence
    # the criterion it replaced judged the nearest shot, 1 m in the quick study
    assert _judged(FD.judge_findings(quick), "5a").previous[0][1] == P


def _pedal(n_frames, e_m=2.3, n_points=4800):
    spec = [("d415", p, "pedal", m, v, {"pipeline": "thesis", "distance_mm": 500.0, "n_points": n_points})
            for p in ("high_accuracy", "high_density")
            for m, v in (("E_m", e_m), ("registration_fitness", 0.9), ("n_frames", n_frames))]
    return _rows(spec)


def test_8a_counts_on_the_full_scan_only():
    short = FD.judge_findings(_pedal(5, e_m=0.7))
    j = _judged(short, "8a")
    assert j.outcome.status == R and not j.counted and j.label == FD.INDICATIVE
    assert "scan of 5 frames, shorter than the thesis' 100" in j.outcome.evidence
    assert FD.headline(short)["not_counted"] == ["8a"] and FD.headline(short)["counts"][R] == 0
    assert j.previous[0][1] == R                      # counted before the change
    full = _judged(FD.judge_findings(_pedal(100)), "8a")
    assert full.counted and full.status == R and full.label == FD.SINGLE_SEED


# --------------------------------------------------------------------------- fitted or predicted


def test_every_thesis_row_is_predicted_and_a_declared_fit_marks_its_own_rows(monkeypatch):
    """No constant is fitted to a thesis number: the thesis' configurations are predicted. A fit declared in
    simsensors.studies.validation marks exactly the rows whose number it used: the OAK-D-Lite unit preset
    fitted on the board distances leaves the wall (held out) and the other presets predicted."""
    rows = _spheres_1a(6.0) + _pedal(100)
    assert {r["role"] for r in RL.with_roles(rows)} == {"predicted"}
    assert "role" not in rows[0]                      # the inputs are left alone
    assert all(f.name == "oak_thesis_unit" for f in V.fits_of("thesis"))
    oak = _rows([("oak_d_lite", p, exp, FD.DIST_METRIC, 40.0, {"distance_mm": 2000.0, "angle_deg": 30.0})
                 for p in ("high_accuracy", "thesis_unit") for exp in ("board", "wall")])
    got = {(r["preset"], r["experiment"]): r["role"] for r in RL.with_roles(oak)}
    assert got == {("high_accuracy", "board"): "predicted", ("high_accuracy", "wall"): "predicted",
                   ("thesis_unit", "board"): "fitted", ("thesis_unit", "wall"): "predicted"}
    extra = V.Fit("test_fit", "thesis", ("x",), ("d415:high_accuracy",),
                  (("d415:high_accuracy", "pedal:E_m", 0.5),), "test")
    monkeypatch.setattr(V, "FITS", [*V.FITS, extra])
    tagged = {(r["preset"], r["metric"]): r["role"] for r in RL.with_roles(_pedal(100))}
    assert tagged[("high_accuracy", "E_m")] == "fitted" and tagged[("high_density", "E_m")] == "predicted"
    assert tagged[("high_accuracy", "n_frames")] == "predicted"
    assert RESULT_COLUMNS[-1] == "role"
