"""The validation protocol (docs/validation.md): every compared number of the Pepper study is fitted or
predicted, from the fits declared in simsensors.studies.validation; the headline counts predicted numbers only."""
from __future__ import annotations

import pytest

from simsensors.sensors import monocular
from simsensors.sensors.structured_light import read_pepper_cover_file
from simsensors.studies import validation
from simsensors.studies.pepper.report import PUBLISHED, headline_agreement
from simsensors.studies.pepper.study import read_csv, run_pepper_study
from simsensors.studies.validation import FITS, INHERITS, fitted_numbers, pepper_cover_numbers, role_of

from test_fusion_study import CFG, FixtureProvider  # noqa: E402  (fixture study shared with the study tests)


def _cover_fitted() -> set:
    """(method, metric, distance) of the installed cover fit, read straight from its PROVENANCE."""
    prov = read_pepper_cover_file()["provenance"]
    return {(m, k, round(float(d), 3)) for m, k, d, _ in prov["fitted_numbers"]}


def test_installed_cover_provenance_lists_exactly_the_fitted_numbers():
    prov = read_pepper_cover_file()["provenance"]
    nums = prov["fitted_numbers"]
    assert nums, "pepper_cover.py has no fitted_numbers: run tools/calibrate_pepper.py --out DIR --install"
    for m, metric, d, pub in nums:      # each is a published number of tables 1-3 (or section III.A)
        if metric in PUBLISHED:
            assert PUBLISHED[metric][m][d] == pytest.approx(pub)
    # the held-out protocol: the cover fit used no true-plane RMSE and no density
    assert {k for _, k, _, _ in nums} == {"planarity_rmse_mm"}, prov["fit_on"]
    assert set(pepper_cover_numbers()) == {(m, k, float(d)) for m, k, d, _ in nums}


def test_every_declared_fit_names_real_published_numbers_and_documented_constants():
    for f in FITS:
        assert f.study and f.constants and f.produces and f.source
        for method, metric, d in f.numbers():
            if f.study == "pepper" and metric in PUBLISHED:
                assert d in PUBLISHED[metric][method], (f.name, method, metric, d)
    # the monocular fits are those monocular.CALIBRATION documents
    mono = [f for f in FITS if f.produces == ("monocular",)]
    params = {c for f in mono for c in f.constants}
    assert params == {"scale_compression", "scale_prior_depth_m", "lowfreq_sigma", "log_scale_sigma"}
    assert params <= set(monocular.CALIBRATION)


def test_role_of_fitted_predicted_and_inherited():
    fitted = fitted_numbers("pepper")
    cover = _cover_fitted()
    for metric in PUBLISHED:
        for d in PUBLISHED[metric]["pepper"]:
            want = "fitted" if ("pepper", metric, d) in cover else "predicted"
            assert role_of("pepper", "pepper", metric, d, fitted=fitted) == want, (metric, d)
    # gamma / D_prior used the distance RMSE at 1.0 and 3.5 m only; the other four are predicted
    assert [role_of("pepper", "monocular", "distance_rmse_mm", d) for d in (1.0, 1.5, 2.0, 2.5, 3.0, 3.5)] == [
        "fitted", "predicted", "predicted", "predicted", "predicted", "fitted"]
    assert role_of("pepper", "monocular", "planarity_rmse_mm", 2.0) == "fitted"     # lowfreq_sigma: table 1
    assert role_of("pepper", "monocular", "density_pct", 2.0) == "predicted"
    # FusionV1 is monocular depth on Pepper's pixels: it inherits the monocular / Pepper roles
    assert INHERITS[("pepper", "fusion_v1", "distance_rmse_mm")] == ("monocular", "distance_rmse_mm")
    assert role_of("pepper", "fusion_v1", "distance_rmse_mm", 1.0) == "fitted"
    assert role_of("pepper", "fusion_v1", "distance_rmse_mm", 2.0) == "predicted"
    # FusionV2: predicted unless its own number was fitted (none is)
    assert all(role_of("pepper", "fusion_v2", m, d) == "predicted" for m in PUBLISHED for d in PUBLISHED[m]["pepper"])


def test_old_provenance_without_fitted_numbers_means_all_tables(tmp_path):
    p = tmp_path / "pepper_cover.py"
    p.write_text("COVER = {'amplitude_px': 1.0, 'wavelength_px': 100.0, 'phase_rad': 0.0}\n"
                 "PROVENANCE = {'per_distance_sim_vs_pub': {'1.0': {}, '3.5': {}}}\n", encoding="utf-8")
    nums = set(pepper_cover_numbers(p))
    assert ("pepper", "density_pct", 3.5) in nums and ("pepper", "distance_rmse_mm", 1.0) in nums and len(nums) == 6
    assert pepper_cover_numbers(tmp_path / "absent.py") == ()


def test_every_results_row_has_its_role(tmp_path):
    out = tmp_path / "study"
    assert run_pepper_study(out, config=CFG, provider=FixtureProvider(), progress=False) == 0
    rows = read_csv(out / "results.csv")
    cover = _cover_fitted()
    fitted = fitted_numbers("pepper")
    for r in rows:
        assert r["role"] in validation.ROLES
        key = (r["method"], r["metric"], r["distance_m"])
        assert r["role"] == role_of("pepper", *key, fitted=fitted)
        if r["method"] == "pepper":
            assert (r["role"] == "fitted") == (key in cover), key
    roles = {(r["method"], r["metric"], r["distance_m"]): r["role"] for r in rows}
    assert roles[("pepper", "planarity_rmse_mm", 1.0)] == "fitted"        # held-out protocol: 1.0, 2.0, 3.0 m
    assert roles[("pepper", "distance_rmse_mm", 1.0)] == "predicted"
    assert roles[("pepper", "density_pct", 2.0)] == "predicted"
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "Headline: predicted numbers" in html and "<i>fitted</i>" in html


def _row(method, metric, d, value, published, role):
    return {"method": method, "metric": metric, "distance_m": d, "value": value, "published": published,
            "role": role}


def test_headline_counts_predicted_numbers_only():
    rows = [_row("pepper", "planarity_rmse_mm", 1.0, 12.0, 12.4, "fitted"),          # agrees, fitted
            _row("pepper", "planarity_rmse_mm", 1.5, 24.0, 23.2, "predicted"),       # agrees
            _row("pepper", "distance_rmse_mm", 1.0, 24.0, 93.8, "predicted"),        # x0.26: does not
            _row("fusion_v2", "density_pct", 1.0, 99.0, 100.0, "predicted"),         # agrees
            _row("fusion_v1", "density_pct", 1.0, 24.0, 24.0, "predicted"),          # by construction
            _row("monocular", "density_pct", 1.0, 100.0, 100.0, "predicted"),        # by construction
            _row("pepper", "planarity_rmse_mm", 2.0, 50.0, None, "predicted")]       # nothing published
    h = headline_agreement(rows)
    assert (h["predicted"]["agree"], h["predicted"]["n"]) == (2, 3)
    assert (h["fitted"]["agree"], h["fitted"]["n"]) == (1, 1)
    assert (h["by_construction"]["agree"], h["by_construction"]["n"]) == (2, 2)
    assert h["predicted"]["by_method"] == {"pepper": [1, 2], "fusion_v2": [1, 1]}
    # a fitted number that agrees never raises the headline; relabelling it predicted does
    rows[0]["role"] = "predicted"
    assert headline_agreement(rows)["predicted"]["agree"] == 3
    # rows of an older results.csv (no role) get theirs from role_of
    old = [{k: v for k, v in r.items() if k != "role"} for r in rows[:3]]
    h = headline_agreement(old)
    assert h["fitted"]["n"] == 1 and h["predicted"]["n"] == 2
    assert headline_agreement(rows, factor=5.0)["predicted"]["agree"] == 4
