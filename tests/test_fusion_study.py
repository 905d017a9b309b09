"""The Pepper study runner and its report, on TEST FIXTURE captures (see tests/test_fusion.py), plus a
slow end-to-end run of ``simsensors study pepper --quick`` on the real sensors when they are installed."""
from __future__ import annotations

import csv
import dataclasses
from html import escape as html_escape

import numpy as np
import pytest

import simsensors as ss
from simsensors.studies.pepper.report import BY_CONSTRUCTION, PUBLISHED, by_construction, pattern_checks
from simsensors.studies.pepper.study import (METHODS, METRICS, PEPPER_DISTANCES_M, Provider, PepperConfig,
                                             find_pepper_scenes, missing_requirements, read_csv, run_pepper_study,
                                             segment_board_depth)

from test_fusion import K_FIX, make_fixture_pair  # noqa: E402  (fixture builder shared with the fusion tests)


class FixtureProvider(Provider):
    """Fixture scenes at 1.0 and 2.0 m; 'fixture_pepper', 'fixture_mono' and a dense 'xtion' stand-in."""

    def __init__(self, distances=(1.0, 2.0), sensors=("fixture_pepper", "fixture_mono", "xtion")):
        self.distances = distances
        self.sensors = list(sensors)
        self.pairs = {}

    def scene_names(self):
        return [f"pepper_whiteboard_{d:.1f}m" for d in self.distances] + ["board_demo"]

    def sensor_names(self):
        return self.sensors

    def scene(self, name):
        d = float(name.split("_")[-1][:-1])
        if d not in self.pairs:
            self.pairs[d] = make_fixture_pair(d)
        return self.pairs[d]["scene"]

    def capture(self, sensor, scene, seed):
        pr = next(p for p in self.pairs.values() if p["scene"] is scene)
        if sensor == "fixture_pepper":
            return pr["depth_frame"]
        if sensor == "fixture_mono":
            return pr["mono_frame"]
        if sensor == "xtion":  # dense metric stand-in on the colour grid
            f = pr["mono_frame"]
            return dataclasses.replace(f, depth_m=pr["truth"].astype(np.float32) * 1.002, sensor="xtion")
        raise ValueError(sensor)


CFG = PepperConfig(depth_sensor="fixture_pepper", mono_sensor="fixture_mono", distances_m=(1.0, 2.0),
                  sweep_values={"r_m": (0.03,), "Tp": (0.5, 0.99)}, planarity_trials=2000)


def test_study_writes_results_report_inputs_and_sweep(tmp_path, capsys):
    out = tmp_path / "study"
    rc = run_pepper_study(out, config=CFG, provider=FixtureProvider(), progress=False)
    assert rc == 0
    with open(out / "results.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert {"method", "distance_m", "metric", "value", "unit", "role"} <= set(header)
    rows = read_csv(out / "results.csv")
    assert {r["role"] for r in rows} <= {"fitted", "predicted"}
    assert {r["method"] for r in rows} == set(METHODS)
    assert {r["metric"] for r in rows} == set(METRICS)
    assert {r["distance_m"] for r in rows} == {1.0, 2.0}
    assert len(rows) == 2 * len(METHODS) * len(METRICS)
    val = {(r["method"], r["metric"], r["distance_m"]): r["value"] for r in rows}
    for d in (1.0, 2.0):
        assert val[("fusion_v2", "density_pct", d)] > 97
        # FusionV1's by-construction statements (BY_CONSTRUCTION): it keeps pixels only where Pepper has a
        # reading, so its density is at most Pepper's, and its depth is the unscaled monocular one
        assert val[("fusion_v1", "density_pct", d)] <= val[("pepper", "density_pct", d)] + 1e-9
        assert val[("fusion_v1", "distance_rmse_mm", d)] == pytest.approx(val[("monocular", "distance_rmse_mm", d)],
                                                                          rel=0.05)
        assert val[("fusion_v2", "distance_rmse_mm", d)] < 0.1 * val[("monocular", "distance_rmse_mm", d)]
        assert val[("monocular", "density_pct", d)] == 100.0
    pub = {(r["method"], r["metric"], r["distance_m"]): r["published"] for r in rows}
    assert pub[("monocular", "distance_rmse_mm", 1.0)] == pytest.approx(430.007)
    # beyond the paper
    inputs = read_csv(out / "inputs.csv")
    assert {r["depth_sensor"] for r in inputs} == {"fixture_pepper", "xtion"}  # d415 absent: skipped
    assert {r["method"] for r in inputs} == {"depth", "monocular", "fusion_v1", "fusion_v2"}
    sweep = read_csv(out / "sweep.csv")
    assert {r["parameter"] for r in sweep} == {"r_m", "Tp"}
    share = {(r["parameter_value"], r["distance_m"]): r["value"] for r in sweep
             if r["parameter"] == "Tp" and r["metric"] == "mono_share_pct"}
    assert share[(0.5, 1.0)] >= share[(0.99, 1.0)]
    # report and figures
    html = (out / "report.html").read_text()
    for s in ("Published pattern", "FusionV2", "FusionV1", "430.0", "758.8", "sweep of", "xtion",
              "Headline: predicted numbers", "By construction (not findings)",
              *(html_escape(n) for n in BY_CONSTRUCTION)):
        assert s in html
    for f in ("metrics_vs_published.png", "maps.png", "inputs.png", "sweep.png"):
        assert (out / "figures" / f).stat().st_size > 1000
    assert (out / "study.json").is_file()


def test_study_missing_sensor_or_scene_writes_nothing(tmp_path, capsys):
    out = tmp_path / "nothing"
    rc = run_pepper_study(out, config=CFG, provider=FixtureProvider(sensors=("fixture_pepper",)), progress=False)
    assert rc == 2 and not out.exists()
    err = capsys.readouterr().err
    assert "fixture_mono" in err and "cannot run" in err
    cfg = dataclasses.replace(CFG, distances_m=(1.0, 3.5))
    assert missing_requirements(cfg, FixtureProvider(), cfg.distances_m) == [
        "scene(s) pepper_whiteboard_3.5m (from simsensors/scene/studies.py)"]
    # the real registry: the CLI path reports what is missing the same way
    real = missing_requirements(PepperConfig(), Provider(), PEPPER_DISTANCES_M)
    sensors = ss.list_sensors()
    assert any("monocular" in m for m in real) == ("monocular" not in sensors)
    with pytest.raises(ValueError, match="segmentation"):
        PepperConfig(segmentation="manual")
    with pytest.raises(ValueError, match="sweep_values"):
        PepperConfig(sweep_values={"radius": (1,)})


def test_find_scenes_and_published_pattern_holds_for_the_paper():
    assert find_pepper_scenes(["pepper_whiteboard_1.0m", "pepper_whiteboard_3.5m", "thesis_x", "board_demo"]) == {
        1.0: "pepper_whiteboard_1.0m", 3.5: "pepper_whiteboard_3.5m"}
    # Bauer et al. 2019, tables 1-3, rounded to one decimal
    assert round(PUBLISHED["planarity_rmse_mm"]["pepper"][3.5], 1) == 112.2
    assert round(PUBLISHED["distance_rmse_mm"]["fusion_v2"][2.0], 1) == 129.7
    assert PUBLISHED["density_pct"]["fusion_v1"][1.5] == pytest.approx(39.8207)
    table = {(m, metric, d): v for metric, by_m in PUBLISHED.items() for m, col in by_m.items() for d, v in col.items()}
    checks = pattern_checks(table, PEPPER_DISTANCES_M)
    assert all(c["ok"] for c in checks), [c for c in checks if not c["ok"]]
    # FusionV1's properties hold by its definition: stated (by_construction), never scored as a finding
    assert not any("FusionV1" in c["name"] for c in checks)
    stated = by_construction(table, PEPPER_DISTANCES_M)
    assert [s["name"] for s in stated] == list(BY_CONSTRUCTION) and all("1.0 m" in s["detail"] for s in stated)
    assert all(("pepper", "density_pct", 1.0) in c["uses"] for c in checks if "quarter" in c["name"])
    # a FusionV2 that kept the monocular scale error fails the distance check
    bad = dict(table)
    for d in PEPPER_DISTANCES_M:
        bad[("fusion_v2", "distance_rmse_mm", d)] = table[("monocular", "distance_rmse_mm", d)]
    assert not next(c for c in pattern_checks(bad, PEPPER_DISTANCES_M) if "distance accuracy" in c["name"])["ok"]


def test_depth_segmentation_finds_the_board():
    from simsensors.fusion import fusion_v2
    pr = make_fixture_pair(1.5, wall_gap_m=0.3)  # a board well in front of its wall
    v2 = fusion_v2(pr["depth_frame"], pr["mono_frame"])
    mask = segment_board_depth(v2.depth_m, K_FIX, (K_FIX.width // 2, K_FIX.height // 2))
    board = pr["board"]
    assert (mask & board).sum() / (mask | board).sum() > 0.9
    with pytest.raises(ValueError, match="too few"):
        segment_board_depth(np.full(board.shape, np.nan), K_FIX, (10, 10))
    # the study's depth segmentation gives the measures of the truth mask
    from simsensors.studies.pepper.study import measure_methods
    cfg = PepperConfig(planarity_trials=2000)
    truth = measure_methods(pr["scene"], pr["depth_frame"], pr["mono_frame"], cfg, v2=v2)["metrics"]
    depth = measure_methods(pr["scene"], pr["depth_frame"], pr["mono_frame"],
                            dataclasses.replace(cfg, segmentation="depth"), v2=v2)["metrics"]
    for m in ("pepper", "fusion_v2"):
        assert depth[m]["distance_rmse_mm"] == pytest.approx(truth[m]["distance_rmse_mm"], rel=0.2, abs=1.0)


@pytest.mark.slow
def test_real_quick_pepper_study(tmp_path):
    """``simsensors study pepper --quick`` end to end on the physical sensor models."""
    from simsensors.cli import main

    missing = missing_requirements(PepperConfig(), Provider(), (1.0, 2.0, 3.5))
    assert not missing, "; ".join(missing)   # the sensors and scenes ship with the package
    assert main(["study", "pepper", "--quick", "--out", str(tmp_path)]) == 0
    rows = read_csv(tmp_path / "results.csv")
    val = {(r["method"], r["metric"], r["distance_m"]): r["value"] for r in rows}
    for d in (1.0, 2.0, 3.5):
        assert val[("fusion_v2", "density_pct", d)] >= 99.0
        assert 20.0 <= val[("pepper", "density_pct", d)] <= 26.0
        # FusionV1 by construction (BY_CONSTRUCTION): Pepper's pixels at most, the monocular depth unscaled
        assert val[("fusion_v1", "density_pct", d)] <= val[("pepper", "density_pct", d)] + 1e-9
        assert val[("fusion_v1", "distance_rmse_mm", d)] == pytest.approx(val[("monocular", "distance_rmse_mm", d)],
                                                                          rel=0.1)
    assert (tmp_path / "report.html").is_file()
