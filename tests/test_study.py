"""The thesis study runner, its measures on analytic inputs, resume, parallel runs, findings and report."""
import csv
import dataclasses
import json
import math
import shutil
import sys
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest

import simsensors.sensors as sensors_pkg
from simsensors.cli import main as cli_main
from simsensors.studies.thesis import findings as FD
from simsensors.studies.thesis import (EXPERIMENTS, QUICK_CONFIGS, QUICK_PRESETS, RESULT_COLUMNS, StudyConfig,
                                       discover_experiments, read_results, run_thesis_study)
from simsensors.sensors.ideal import IdealParams, IdealSensor

SMALL = {"width": 200, "height": 150, "fov_x_deg": 60.0}
SPHERES = [((-0.10, 0.00, 0.47), 0.015), ((0.02, 0.05, 0.48), 0.015), ((0.10, -0.03, 0.46), 0.015)]


def _meta(experiment, distance_mm, angle_deg=0.0, **kw):
    m = {"study": "thesis", "experiment": experiment, "artefact": kw.pop("artefact", experiment),
         "material": kw.pop("material", "matte_white"), "distance_mm": distance_mm, "angle_deg": angle_deg,
         "pocket": None, "sphere_set": None}
    m.update(kw)
    return m


def tiny_scenes(pedal: bool = True):
    """Small scenes of every experiment (scene dicts with thesis meta), cheap to capture."""
    out = [
        {"name": "tiny_spheres",
         "objects": [{"kind": "box", "size_m": [0.6, 0.4, 0.02], "position_m": [0, 0, 0.52], "material": "matte_grey"}]
         + [{"kind": "sphere", "radius_m": r, "position_m": list(c), "material": "matte_white"} for c, r in SPHERES],
         "meta": _meta("spheres", 500, artefact="sphere_holder", material="iron", sphere_set="iron")},
        {"name": "tiny_board",
         "objects": [{"kind": "board", "size_m": [0.4, 0.3, 0.018], "position_m": [0, 0, 0.809],
                      "material": "matte_white"}],
         "meta": _meta("board", 800, material="wood",
                       roi={"centre_m": [0, 0, 0.8], "normal": [0, 0, -1], "size_m": [0.4, 0.3]})},
        {"name": "tiny_wall",
         "objects": [{"kind": "board", "size_m": [3.0, 2.0, 0.1], "position_m": [0, 0, 1.05],
                      "material": "matte_grey"}],
         "meta": _meta("wall", 1000, material="concrete",
                       roi={"centre_m": [0, 0, 1.0], "normal": [0, 0, -1], "size_m": [0.4, 0.3]})},
        {"name": "tiny_cuboid",
         "objects": [{"kind": "cutout_cuboid", "pocket_m": [0.02, 0.03], "pocket_depth_m": 0.01,
                      "position_m": [0, 0, 0.4]},
                     {"kind": "box", "size_m": [0.3, 0.3, 0.02], "position_m": [0, 0, 0.41], "material": "matte_grey"}],
         "meta": _meta("cuboid", 400, artefact="cutout_cuboid", material="pla_black", pocket="20x30")},
    ]
    if pedal:
        out.append({"name": "tiny_pedal",
                    "objects": [{"kind": "pedal", "position_m": [0, 0, 0.5]},
                                {"kind": "box", "size_m": [0.4, 0.3, 0.02], "position_m": [0, 0, 0.51],
                                 "material": "matte_grey"}],
                    "trajectory": {"kind": "arc", "centre_m": [0, 0, 0.485], "radius_m": 0.45, "n_poses": 5,
                                   "start_deg": -20, "end_deg": 20, "elevation_deg": 15},
                    "meta": _meta("pedal", 450, artefact="pedal", material="cast_metal")})
    return out


def tiny_config(**kw):
    return StudyConfig(sensor_params={"ideal": SMALL, "perturbed": SMALL}, **kw)


def values(rows, metric, **f):
    return [r["value"] for r in rows if r["metric"] == metric and all(r[k] == v for k, v in f.items())]


# --------------------------------------------------------------------------- a sensor with known errors


@dataclass(frozen=True)
class PerturbedParams(IdealParams):
    scale: float = 1.0      # depth multiplied by this (a scale error of the whole cloud about the camera)
    offset_m: float = 0.0   # then this added
    noise_m: float = 0.0    # then Gaussian noise of this sigma
    limb_deg: float = 90.0  # pixels seen at more than this incidence (true normal vs ray) ...
    limb_far_m: float = 0.0  # ... read this much farther along z (a limb ring reading the background)
    edge_far_m: float = 0.0  # pixels of an object next to a pixel of another (or none) read this much farther


class PerturbedSensor(IdealSensor):
    name = "perturbed"
    Params = PerturbedParams

    def process(self, views, scene, T_world_cam, seed):
        f = super().process(views, scene, T_world_cam, seed)
        p = self.params
        rng = np.random.default_rng(seed)
        f.depth_m = (f.depth_m * p.scale + p.offset_m
                     + p.noise_m * rng.standard_normal(f.depth_m.shape)).astype(np.float32)
        if p.limb_far_m:
            from simsensors.geometry import pixel_rays_cam
            cos_inc = np.abs(np.sum(pixel_rays_cam(f.intrinsics) * f.truth.normals_cam, axis=-1))
            limb = cos_inc < math.cos(math.radians(p.limb_deg))
            f.depth_m = np.where(limb, f.depth_m + p.limb_far_m, f.depth_m).astype(np.float32)
        if p.edge_far_m:
            inst = np.pad(f.truth.instance_id, 1, mode="edge")
            c = inst[1:-1, 1:-1]
            edge = np.zeros(c.shape, bool)
            for dv, du in ((0, 1), (2, 1), (1, 0), (1, 2)):
                edge |= inst[dv:dv + c.shape[0], du:du + c.shape[1]] != c
            f.depth_m = np.where(edge, f.depth_m + p.edge_far_m, f.depth_m).astype(np.float32)
        return f


@pytest.fixture
def perturbed(monkeypatch):
    monkeypatch.setitem(sensors_pkg._REGISTRY, "perturbed", "test_study:PerturbedSensor")
    return "perturbed"


# --------------------------------------------------------------------------- end to end


_TINY = {}


def tiny_study_dir(tmp_path_factory):
    """The tiny study of every experiment with the ideal sensor, run once per test session."""
    if "out" not in _TINY:
        out = tmp_path_factory.mktemp("study")
        _TINY["rc"] = run_thesis_study(out, sensors=["ideal", "nosuch"], scenes=tiny_scenes(), config=tiny_config(),
                                       progress=False)
        _TINY["out"] = out
    return _TINY["out"], _TINY["rc"]


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    return tiny_study_dir(tmp_path_factory)


def test_tiny_study_writes_results_report_and_status(tiny_study):
    out, rc = tiny_study
    assert rc == 0
    for f in ("results.csv", "status.csv", "report.html", "findings.csv", "guidance.json", "run.json"):
        assert (out / f).is_file(), f
    with open(out / "results.csv", newline="") as fh:
        reader = csv.reader(fh)
        assert tuple(next(reader)) == RESULT_COLUMNS
    rows = read_results(out / "results.csv")
    assert {r["experiment"] for r in rows} == set(EXPERIMENTS)
    assert {"E_r", "E_s", "E_d", "E_f", "E_p", "E_m", "PF", "PS", "SD", "F"} <= {r["metric"] for r in rows}
    assert {r["sensor"] for r in rows} == {"ideal"}
    assert all(r["unit"] in ("mm", "1", "count", "s") for r in rows)
    status = list(csv.DictReader(open(out / "status.csv")))
    skipped = [s for s in status if s["sensor"] == "nosuch"]
    assert skipped and skipped[0]["status"] == "skipped" and "not available" in skipped[0]["reason"]
    assert not [s for s in status if s["status"] == "error"]
    html = (out / "report.html").read_text()
    for f in FD.FINDINGS:
        assert f">{f.id}<" in html
    assert "not available" in html and "Decision guidance" in html
    assert "ideal.width=200" in html                                # the study's parameter overrides
    assert len(list(csv.DictReader(open(out / "findings.csv")))) == len(FD.FINDINGS)
    figs = {p.name for p in (out / "figures").glob("*.png")}
    assert {"spheres_errors.png", "spheres_iso.png", "board_flatness_box.png", "board_Ed.png", "board_side_view.png",
            "wall_Ef.png", "board_Ef_z.png", "cuboid_Ep.png", "cuboid_profiles.png", "pedal_scan.png"} <= figs
    assert "E_f_z (mm, thesis eq. 3.5, along z)" in html
    assert not list(out.rglob("*.tmp*"))


def test_report_only_rewrites_the_report_without_running(tiny_study, tmp_path):
    out, _ = tiny_study
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "report.html").unlink()
    (copy / "findings.csv").unlink()
    parts_before = sorted(p.stat().st_mtime for p in (copy / "parts").iterdir())
    assert cli_main(["study", "thesis", "--report-only", "--out", str(copy)]) == 0
    assert (copy / "report.html").is_file() and (copy / "findings.csv").is_file()
    assert sorted(p.stat().st_mtime for p in (copy / "parts").iterdir()) == parts_before
    assert "report_rewritten" in json.loads((copy / "run.json").read_text())
    # a folder without a finished study is a clear error, and nothing is written there
    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli_main(["study", "thesis", "--report-only", "--out", str(empty)]) == 2
    assert not any(empty.iterdir())


def test_ideal_sensor_gives_zero_errors(tiny_study):
    rows = read_results(tiny_study[0] / "results.csv")
    for m in ("E_r", "E_s", "PF"):
        assert abs(values(rows, m)[0]) < 0.05, m
    assert abs(values(rows, "PS")[0]) < 0.05 and abs(values(rows, "SD")[0]) < 0.05
    assert values(rows, "fit_failures")[0] == 0
    for exp in ("board", "wall"):
        assert abs(values(rows, "E_d", experiment=exp)[0]) < 0.01
        assert abs(values(rows, "E_d_vs_truth", experiment=exp)[0]) < 0.01
        assert values(rows, "E_f", experiment=exp)[0] < 0.01
        assert values(rows, "F", experiment=exp)[0] < 0.05
        assert values(rows, "valid_share", experiment=exp)[0] == 1.0
    # wall ROI is the board-sized rectangle, not the whole wall: 0.4 x 0.3 m at 1 m with fx = 173.2
    n_wall = [r["n_points"] for r in rows if r["experiment"] == "wall" and r["metric"] == "E_f"][0]
    assert n_wall == pytest.approx(0.4 * 173.2 * 0.3 * 173.2, rel=0.05)
    assert values(rows, "E_p")[0] < 0.6
    assert values(rows, "pocket_depth")[0] == pytest.approx(10.0, abs=0.3)
    em = {r["pipeline"]: r["value"] for r in rows if r["metric"] == "E_m"}
    assert set(em) == {"thesis", "open3d", "true_poses"}
    assert all(v < 1.0 for v in em.values()), em


def test_resume_reuses_parts_and_reruns_only_missing(tiny_study, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(tiny_study[0], out)
    scenes = tiny_scenes()
    assert run_thesis_study(out, sensors=["ideal"], scenes=scenes, config=tiny_config(figures=False),
                            progress=False) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["n_ran"] == 0 and info["n_reused"] == info["n_units"] == 5
    (out / "parts" / "board__ideal__default__tiny_board.json").unlink()
    run_thesis_study(out, sensors=["ideal"], scenes=scenes, config=tiny_config(figures=False), progress=False)
    assert json.loads((out / "run.json").read_text())["n_ran"] == 1
    # a changed configuration is not mistaken for a finished one
    run_thesis_study(out, sensors=["ideal"], scenes=scenes[:2], config=tiny_config(seed=3, figures=False),
                     progress=False)
    assert json.loads((out / "run.json").read_text())["n_ran"] == 2


def test_known_perturbations_give_expected_values(perturbed, tmp_path):
    scenes = tiny_scenes(pedal=False)[:2]
    cfg = StudyConfig(sensor_params={"perturbed": {**SMALL, "scale": 1.01}}, figures=False)
    assert run_thesis_study(tmp_path / "scale", sensors=[perturbed], scenes=scenes, config=cfg, progress=False) == 0
    rows = read_results(tmp_path / "scale" / "results.csv")
    # a 1 % scale about the camera scales every length by 1 %
    true_pairs = [np.linalg.norm(np.subtract(a[0], b[0])) for a, b in combinations(SPHERES, 2)]
    assert values(rows, "E_r")[0] == pytest.approx(0.01 * 15.0, abs=0.01)
    assert values(rows, "E_s")[0] == pytest.approx(0.01 * 1000 * np.mean(true_pairs), abs=0.02)
    assert values(rows, "PS")[0] == pytest.approx(0.01 * 30.0, abs=0.02)
    assert values(rows, "SD")[0] == pytest.approx(0.01 * 1000 * max(true_pairs), abs=0.03)
    assert values(rows, "E_d")[0] == pytest.approx(-0.01 * 800.0, abs=0.05)   # reads 1 % too far
    assert values(rows, "E_f")[0] < 0.01
    cfg = StudyConfig(sensor_params={"perturbed": {**SMALL, "offset_m": 0.005, "noise_m": 0.001}}, figures=False)
    run_thesis_study(tmp_path / "noise", sensors=[perturbed], scenes=scenes[1:], config=cfg, progress=False)
    rows = read_results(tmp_path / "noise" / "results.csv")
    assert values(rows, "E_d")[0] == pytest.approx(-5.0, abs=0.05)
    assert values(rows, "E_d_vs_truth")[0] == pytest.approx(-5.0, abs=0.05)
    # Gaussian noise of sigma along the normal: mean |residual| = sigma * sqrt(2 / pi)
    assert values(rows, "E_f")[0] == pytest.approx(math.sqrt(2 / math.pi), rel=0.05)
    q1, med, q3 = (values(rows, m)[0] for m in ("E_f_q1", "E_f_median", "E_f_q3"))
    assert (q1 == pytest.approx(0.319, rel=0.08) and med == pytest.approx(0.674, rel=0.06)
            and q3 == pytest.approx(1.150, rel=0.06))
    assert values(rows, "F")[0] > 5.0     # range of ~19000 normal residuals (minus 0.3 %) is > 5 sigma
    # the thesis' distance along z equals the perpendicular one on this fronto-parallel board
    assert values(rows, "E_f_z")[0] == pytest.approx(values(rows, "E_f")[0], rel=1e-3)


def test_probing_leaves_out_a_limb_ring_that_reads_the_background(perturbed, tmp_path):
    """Pixels of the sphere seen beyond 60 deg incidence read 60 mm far: RANSAC ignores them, the ISO fit
    would be dragged to a sphere of several times the diameter; the probing crop leaves them out."""
    scenes = tiny_scenes(pedal=False)[:1]
    cfg = StudyConfig(sensor_params={"perturbed": {**SMALL, "width": 400, "height": 300, "limb_deg": 60.0,
                                                   "limb_far_m": 0.06}}, figures=False)
    assert run_thesis_study(tmp_path / "limb", sensors=[perturbed], scenes=scenes, config=cfg, progress=False) == 0
    rows = read_results(tmp_path / "limb" / "results.csv")
    assert abs(values(rows, "E_r")[0]) < 0.3
    # the ring r / R > sin 60 deg holds 1 - sin^2 60 = cos^2 60 = 25 % of a sphere's projected disc (perspective aside)
    assert values(rows, "probing_cropped")[0] == pytest.approx(0.25, abs=0.04)
    # what is left is the exact cap up to 60 deg: LSQ size and form near zero, spacing exact
    assert abs(values(rows, "PS")[0]) < 0.3
    assert values(rows, "PF")[0] < 0.5
    assert abs(values(rows, "SD")[0]) < 0.3
    # without the crop the same points give a fit that is nowhere near the sphere
    from simsensors.metrology.iso import sphere_probing
    from simsensors.sensors import make_sensor
    from simsensors.studies.thesis.measure import _sphere_truths
    from simsensors.studies.thesis.plan import _load_unit_scene, plan_units
    units, _, _ = plan_units([perturbed], cfg, scenes=scenes)
    scene = _load_unit_scene(units[0])
    fr = make_sensor(perturbed, **cfg.sensor_params["perturbed"]).capture(scene, seed=0)
    centre, radius, *_ = _sphere_truths(scene)[0]
    iid = _sphere_truths(scene)[0][3]
    pts = fr.points_m("camera", mask=fr.truth.instance_id == iid)
    assert abs(sphere_probing(pts, 2 * radius).size_m) > 0.005


def test_parallel_run_matches_serial(tmp_path):
    scenes = tiny_scenes(pedal=False)[:2]
    cfg = tiny_config(figures=False)
    run_thesis_study(tmp_path / "serial", sensors=["ideal"], scenes=scenes, config=cfg, progress=False, jobs=1)
    rc = run_thesis_study(tmp_path / "parallel", sensors=["ideal"], scenes=scenes, config=cfg, progress=False, jobs=2)
    assert rc == 0
    a = read_results(tmp_path / "serial" / "results.csv")
    b = read_results(tmp_path / "parallel" / "results.csv")
    key = lambda r: (r["scene"], r["metric"])  # noqa: E731
    assert [key(r) for r in sorted(a, key=key)] == [key(r) for r in sorted(b, key=key)]
    for ra, rb in zip(sorted(a, key=key), sorted(b, key=key)):
        assert (ra["value"] == rb["value"]) or (math.isnan(ra["value"]) and math.isnan(rb["value"]))


def test_unloadable_scenes_and_missing_experiments_are_reported(tmp_path):
    bad = {"name": "bad_board", "objects": [{"kind": "nope"}], "meta": _meta("board", 800)}
    rc = run_thesis_study(tmp_path, sensors=["ideal"], scenes=[bad], config=tiny_config(figures=False), progress=False)
    assert rc == 0
    status = list(csv.DictReader(open(tmp_path / "status.csv")))
    unit = [s for s in status if s["scene"] == "bad_board"][0]
    assert unit["status"] == "skipped" and "does not load" in unit["reason"]
    missing = {s["experiment"] for s in status if s["sensor"] == "*"}
    assert missing == {"spheres", "wall", "cuboid", "pedal"}


def test_quick_selection_of_the_built_in_scenes():
    found = discover_experiments(quick=True)
    assert all(found.values()), f"built-in thesis scenes missing for: {[e for e, v in found.items() if not v]}"
    for exp, lst in found.items():
        for name, _, meta in lst:
            assert any(all(str(meta.get(k)) == str(v) or (isinstance(v, (int, float)) and float(meta.get(k)) == v)
                           for k, v in sel.items()) for sel in QUICK_CONFIGS[exp]), name
    full = discover_experiments(quick=False)
    assert sum(map(len, full.values())) > sum(map(len, found.values()))


# --------------------------------------------------------------------------- findings on synthetic results


def _rows(spec):
    out = []
    for sensor, preset, exp, metric, value, extra in spec:
        r = {"experiment": exp, "sensor": sensor, "preset": preset, "scene": f"{exp}_{extra.get('distance_mm')}",
             "artefact": "", "material": extra.get("sphere_set", ""), "distance_mm": None, "angle_deg": 0.0,
             "pocket": "", "sphere_set": "", "pipeline": "", "roi": "truth", "metric": metric, "value": value,
             "unit": "mm", "n_points": 100, "seed": 0, "note": ""}
        r.update(extra)
        out.append(r)
    return out


def test_findings_checks_report_each_status_honestly():
    def spheres(tof_es, d415_es):
        return FD.Results(_rows([
            ("basler_tof", "default", "spheres", "E_s", tof_es, {"sphere_set": "iron", "distance_mm": 500.0}),
            ("d415", "high_accuracy", "spheres", "E_s", d415_es, {"sphere_set": "iron", "distance_mm": 500.0})]))

    check = next(f for f in FD.FINDINGS if f.id == "1a").check
    assert check(spheres(6.0, 0.5)).status == FD.REPRODUCED
    assert check(spheres(0.4, 0.5)).status == FD.NOT_REPRODUCED
    assert check(spheres(2.5, 2.0)).status == FD.PARTLY
    assert check(FD.Results([])).status == FD.NOT_AVAILABLE
    assert "6.00 mm" in check(spheres(6.0, 0.5)).evidence
    evaluated = FD.evaluate_findings([])
    assert len(evaluated) == len(FD.FINDINGS) and all(o.status == FD.NOT_AVAILABLE for _, o in evaluated)
    assert {f.item for f in FD.FINDINGS} == set(range(1, 10))


def test_pedal_and_distance_checks_use_the_published_numbers():
    def pedal(n_points, e_m=2.3):
        return _rows([("d415", p, "pedal", m, v, {"pipeline": "thesis", "distance_mm": 500.0, "n_points": n_points})
                      for p in ("high_accuracy", "high_density")
                      for m, v in (("E_m", e_m), ("registration_fitness", 0.9))])

    check8a = next(f for f in FD.FINDINGS if f.id == "8a").check
    o = check8a(FD.Results(pedal(4800)))
    assert o.status == FD.REPRODUCED and "2.30 mm" in o.evidence and "4800 points" in o.evidence
    # the thesis' "about 5000 points" is part of the claim: 20000 points is not of that order
    assert check8a(FD.Results(pedal(20000))).status == FD.NOT_REPRODUCED
    # an ablation configuration (the 5-frame default scan) neither makes nor breaks the finding
    extra = _rows([("d415", "default", "pedal", m, v, {"pipeline": "thesis", "distance_mm": 500.0, "n_points": 3900})
                   for m, v in (("E_m", 1.1), ("registration_fitness", 0.92))])
    o = check8a(FD.Results(pedal(20000) + extra))
    assert o.status == FD.NOT_REPRODUCED and "d415:" not in o.evidence
    far = _rows([("basler_tof", "default", "board", FD.DIST_METRIC, v, {"distance_mm": d, "angle_deg": a})
                 for d, a, v in ((3000.0, 0.0, -60.0), (3000.0, 60.0, -650.0))])
    o = next(f for f in FD.FINDINGS if f.id == "5c").check(FD.Results(far))
    assert o.status == FD.REPRODUCED and "650.00 mm" in o.evidence


def test_findings_judge_the_thesis_configurations():
    """ToF ablations (here "raw") do not enter the ToF's mean; a sensor without its thesis presets is judged
    on what it has."""
    def wide(tof_default, tof_raw, d415):
        spec = [("basler_tof", "default", tof_default), ("basler_tof", "raw", tof_raw), ("d415", "high_accuracy", d415)]
        return FD.Results(_rows([(s, p, "cuboid", "E_p", v, {"pocket": "20x20", "distance_mm": 500.0})
                                 for s, p, v in spec]))

    check = next(f for f in FD.FINDINGS if f.id == "7d").check
    o = check(wide(3.0, 9.0, 2.0))
    assert o.status == FD.REPRODUCED and "ToF 3.00 mm" in o.evidence
    assert check(wide(5.0, 1.0, 2.0)).status == FD.NOT_REPRODUCED
    assert FD.THESIS_PRESETS["d415"] == tuple(QUICK_PRESETS["d415"])
    only_default = FD.Results(_rows([("d415", "default", "cuboid", "E_p", 2.0,
                                      {"pocket": "20x20", "distance_mm": 500.0}),
                                     ("basler_tof", "default", "cuboid", "E_p", 2.2, {"pocket": "20x20",
                                                                                       "distance_mm": 500.0})]))
    assert check(only_default).status == FD.REPRODUCED


def test_oak_flat_far_is_judged_on_the_box_plots_bulk():
    """2c: the far board is "completely flat" when the bulk (median E_f) lies on one depth, even when a few
    outliers keep the mean E_f up (thesis 5.2.1); a far board whose bulk is spread is not flat."""
    def board(oak_mean_far, oak_median_far):
        spec = [("oak_d_lite", "E_f", 500.0, 40.0), ("oak_d_lite", "E_f_median", 500.0, 20.0),
                ("oak_d_lite", "E_f", 3000.0, oak_mean_far), ("oak_d_lite", "E_f_median", 3000.0, oak_median_far),
                ("basler_tof", "E_f", 500.0, 3.0), ("d415", "E_f", 500.0, 1.0)]
        return FD.Results(_rows([(s, "high_accuracy" if s != "basler_tof" else "default", "board", m, v,
                                  {"distance_mm": d, "angle_deg": 0.0}) for s, m, d, v in spec]))

    check = next(f for f in FD.FINDINGS if f.id == "2c").check
    assert check(board(45.0, 0.0)).status == FD.REPRODUCED        # mean above the near one, bulk flat
    assert check(board(45.0, 30.0)).status == FD.PARTLY           # noisy near only
    assert "median E_f 20.00 mm near, 0.00 mm far" in check(board(45.0, 0.0)).evidence


def test_flatness_findings_state_what_the_roi_alone_adds():
    """Under a segmentation ROI the ideal sensor's E_f is not 0 (mixed colour pixels along the board's outline
    carry background depth); 2a and 4a give that share beside the cameras' figures, over the same shots."""
    spec = []
    for s, p, vals in (("basler_tof", "default", (3.0, 9.0)), ("d415", "high_accuracy", (1.0, 7.0)),
                       ("ideal", "default", (0.5, 25.5))):
        for d, v in zip((500.0, 3000.0), vals):
            spec.append((s, p, "board", "E_f", v, {"distance_mm": d, "angle_deg": 0.0}))
            spec.append((s, p, "wall", "E_f", v / 3.0 if s != "ideal" else 0.0, {"distance_mm": d, "angle_deg": 0.0}))
    res = FD.Results(_rows(spec))
    o2a = next(f for f in FD.FINDINGS if f.id == "2a").check(res)
    assert "ideal sensor, same shots and ROI: 13.00 mm" in o2a.evidence
    o4a = next(f for f in FD.FINDINGS if f.id == "4a").check(res)
    assert o4a.status == FD.REPRODUCED and "mean E_f wall 0.00 mm, board 13.00 mm" in o4a.evidence
    # without the ideal sensor's rows nothing is claimed
    no_ideal = FD.Results([r for r in res.rows if r["sensor"] != "ideal"])
    assert "ideal sensor" not in next(f for f in FD.FINDINGS if f.id == "2a").check(no_ideal).evidence


def test_incidence_on_wood_is_judged_on_the_thesis_distance_along_z():
    """3a compares E_f at 60 deg with 0 deg by the thesis' own formula (eq. 3.5, along z): the same
    perpendicular scatter reads 2x along z at 60 deg. Results without E_f_z are judged on E_f."""
    def board(with_z):
        spec = []
        for s, p in (("basler_tof", "default"), ("d415", "high_accuracy")):
            for a, ef in ((0.0, 3.0), (60.0, 4.5)):
                spec.append((s, p, "board", "E_f", ef, {"distance_mm": 1000.0, "angle_deg": a}))
                if with_z:
                    spec.append((s, p, "board", "E_f_z", ef / math.cos(math.radians(a)),
                                 {"distance_mm": 1000.0, "angle_deg": a}))
        return FD.Results(_rows(spec))

    check = next(f for f in FD.FINDINGS if f.id == "3a").check
    assert (check(board(True)).status == FD.REPRODUCED
            and "E_f_z(60 deg) / E_f_z(0 deg) = 3.0" in check(board(True)).evidence)
    assert "(perpendicular E_f: 1.5)" in check(board(True)).evidence
    assert (check(board(False)).status == FD.NOT_REPRODUCED
            and "E_f(60 deg) / E_f(0 deg) = 1.5" in check(board(False)).evidence)


def test_trend_criteria_share_one_tolerance():
    """1b (E_r falls with distance) and 1d (no trend) use the same tolerance: max(0.5 mm, 20 % of the level)."""
    def tof(er_near, er_far):
        return FD.Results(_rows([("basler_tof", "default", "spheres", "E_r", v,
                                  {"sphere_set": "iron", "distance_mm": d})
                                 for d, v in ((500.0, er_near), (800.0, er_far))]))

    check = next(f for f in FD.FINDINGS if f.id == "1b").check
    assert check(tof(4.0, 3.0)).status == FD.REPRODUCED          # fall 1.0 mm >= 0.8 mm
    assert check(tof(4.0, 3.6)).status == FD.PARTLY              # falls, but within the no-trend band
    assert check(tof(4.0, 4.2)).status == FD.NOT_REPRODUCED
    assert "-1.00 mm" in check(tof(4.0, 3.0)).evidence


def test_decision_guidance_ranks_by_the_results():
    rows = _rows([(s, "default", "board", FD.DIST_METRIC, v, {"distance_mm": 1000.0, "angle_deg": 0.0})
                  for s, v in (("d415", 3.0), ("basler_tof", 30.0), ("oak_d_lite", 8.0), ("ideal", 0.0))])
    rows += _rows([(s, "default", "board", "valid_share", 0.9, {"distance_mm": 1000.0, "angle_deg": 0.0})
                   for s in ("d415", "basler_tof", "oak_d_lite")])
    g = FD.decision_guidance(rows)
    assert g["distance"][0]["best"] == "d415"                       # the ideal reference is left out
    assert [r[0] for r in g["distance"][0]["ranking"]] == ["d415", "oak_d_lite", "basler_tof"]
    assert g["summary"]["distance"] == "d415" and g["shape"] == []


def test_segmentation_rois_as_the_thesis_did(tmp_path):
    """ROI by depth thresholding (no colour image) and by colour (an RGB image on the depth grid)."""
    scenes = tiny_scenes(pedal=False)
    cfg = StudyConfig(sensor_params={"ideal": SMALL}, roi="depth", figures=False)
    assert run_thesis_study(tmp_path / "depth", sensors=["ideal"], scenes=scenes, config=cfg, progress=False) == 0
    rows = read_results(tmp_path / "depth" / "results.csv")
    assert {r["roi"] for r in rows} == {"depth"}
    assert values(rows, "E_f", experiment="board")[0] < 0.01
    assert values(rows, "E_r")[0] < 0.1 and values(rows, "fit_failures")[0] == 0
    assert values(rows, "pocket_depth")[0] == pytest.approx(10.0, abs=0.5)
    # "segment" (and "colour") give a sensor with a colour camera its colour image (the ideal's rgb; a
    # stereo camera's align_to_rgb), as the thesis segmented its RGB-D cameras
    cfg = StudyConfig(sensor_params={"ideal": {**SMALL, "rgb_spp": 4}}, roi="segment", figures=False)
    assert run_thesis_study(tmp_path / "colour", sensors=["ideal"], scenes=scenes[:2], config=cfg,
                            progress=False) == 0
    rows = read_results(tmp_path / "colour" / "results.csv")
    assert {r["roi"] for r in rows} == {"colour"}
    assert values(rows, "E_f")[0] < 0.01 and values(rows, "E_r")[0] < 0.3
    # the pedal's scan under "segment" is cut from its background by height above the test bed
    pedal = [s for s in tiny_scenes() if s["name"] == "tiny_pedal"]
    assert run_thesis_study(tmp_path / "pedal", sensors=["ideal"], scenes=pedal, config=cfg, progress=False) == 0
    rows = read_results(tmp_path / "pedal" / "results.csv")
    assert {r["roi"] for r in rows} == {"depth"} and values(rows, "E_m", pipeline="true_poses")[0] < 0.5
    # an explicit colour ROI on the pedal is followed by the cut above the test bed, as the truth ROI is
    ccfg = StudyConfig(sensor_params={"ideal": {**SMALL, "rgb_spp": 4}}, roi="colour", figures=False)
    assert run_thesis_study(tmp_path / "pedal_colour", sensors=["ideal"], scenes=pedal, config=ccfg,
                            progress=False) == 0
    rows = read_results(tmp_path / "pedal_colour" / "results.csv")
    assert {r["roi"] for r in rows} == {"colour"} and values(rows, "E_m", pipeline="true_poses")[0] < 0.5
    from simsensors.studies.thesis.run import _sensor_kwargs
    assert _sensor_kwargs("d415", cfg, "board") == {"align_to_rgb": True}
    assert _sensor_kwargs("d415", cfg, "pedal") == {}                     # "segment" cuts the pedal by height
    assert _sensor_kwargs("oak_d_lite", StudyConfig(roi="colour")) == {"align_to_rgb": True}
    assert _sensor_kwargs("basler_tof", cfg) == {}                        # no colour camera: depth
    assert _sensor_kwargs("d415", StudyConfig(roi="segment", sensor_params={"d415": {"align_to_rgb": False}})) == \
        {"align_to_rgb": False}                                          # an explicit override wins
    assert _sensor_kwargs("d415", StudyConfig()) == {}                    # truth ROI: the device default
    with pytest.raises(ValueError, match="roi must be one of"):
        run_thesis_study(tmp_path / "bad", sensors=["ideal"], scenes=scenes[:1], config=StudyConfig(roi="magic"))


def test_wall_takes_the_board_shots_mask_under_segmentation(tmp_path):
    from simsensors.studies.thesis.plan import plan_units
    """The thesis segmented each wall shot with the mask of the board shot at the same distance and angle
    (its section 4.5): a wall is uniform, so segmenting it alone takes whatever the search window holds."""
    scenes = tiny_scenes(pedal=False)
    wall = next(s for s in scenes if s["name"] == "tiny_wall")
    board = next(s for s in scenes if s["name"] == "tiny_board")
    board_1m = {**board, "name": "tiny_board_1m",
                "objects": [{**board["objects"][0], "position_m": [0, 0, 1.009]}],
                "meta": _meta("board", 1000, material="wood",
                              roi={"centre_m": [0, 0, 1.0], "normal": [0, 0, -1], "size_m": [0.4, 0.3]})}
    cfg = StudyConfig(sensor_params={"ideal": SMALL}, roi="depth", figures=False)
    units, _, _ = plan_units(["ideal"], cfg, scenes=[wall, board, board_1m])
    by = {u.scene_name: u for u in units}
    assert by["tiny_wall"].roi_scene[0] == "tiny_board_1m" and by["tiny_board"].roi_scene is None
    assert plan_units(["ideal"], StudyConfig(sensor_params={"ideal": SMALL}), scenes=[wall, board_1m])[0][0].roi_scene \
        is None                                                  # the truth ROI needs no board
    assert run_thesis_study(tmp_path / "with", sensors=["ideal"], scenes=[wall, board_1m], config=cfg,
                            progress=False) == 0
    rows = read_results(tmp_path / "with" / "results.csv")
    n_board = [r["n_points"] for r in rows if r["metric"] == "E_f" and r["experiment"] == "board"][0]
    wrow = [r for r in rows if r["metric"] == "E_f" and r["experiment"] == "wall"][0]
    assert wrow["roi"] == "depth (board mask)" and wrow["n_points"] == n_board
    assert values(rows, "E_d_vs_truth", experiment="wall")[0] == pytest.approx(0.0, abs=0.01)
    # the wall read the mask its board unit saved; without that file it captures the board shot again and
    # gets the same mask
    parts = tmp_path / "with" / "parts"
    board_npz = next(parts.glob("board__*.npz"))
    assert np.load(board_npz)["roi_mask"].sum() == n_board
    board_npz.unlink()
    next(parts.glob("wall__*.json")).unlink()
    assert run_thesis_study(tmp_path / "with", sensors=["ideal"], scenes=[wall, board_1m], config=cfg,
                            progress=False) == 0
    again = [r for r in read_results(tmp_path / "with" / "results.csv") if r["experiment"] == "wall"]
    assert [(r["metric"], r["value"], r["n_points"]) for r in again] == \
        [(r["metric"], r["value"], r["n_points"]) for r in rows if r["experiment"] == "wall"]
    # a study of the walls alone (--experiments wall) captures the board shot for its mask: the same rows,
    # and no board unit in its parts or results
    only = dataclasses.replace(cfg, experiments=("wall",))
    assert run_thesis_study(tmp_path / "only", sensors=["ideal"], scenes=[wall, board_1m], config=only,
                            progress=False) == 0
    only_rows = read_results(tmp_path / "only" / "results.csv")
    assert {r["experiment"] for r in only_rows} == {"wall"}
    assert not list((tmp_path / "only" / "parts").glob("board__*"))
    assert [(r["metric"], r["value"], r["n_points"]) for r in only_rows] == \
        [(r["metric"], r["value"], r["n_points"]) for r in rows if r["experiment"] == "wall"]
    # without a board at that distance the wall is segmented alone, and its window holds more than the board
    assert run_thesis_study(tmp_path / "alone", sensors=["ideal"], scenes=[wall], config=cfg, progress=False) == 0
    alone = [r for r in read_results(tmp_path / "alone" / "results.csv")
             if r["metric"] == "E_d" and r["experiment"] == "wall"][0]
    assert alone["roi"] == "depth" and "segmented alone" in alone["note"]
    assert alone["n_points"] > 1.2 * n_board


def test_plane_depth_roi_follows_the_measured_depth(perturbed, tmp_path, monkeypatch):
    """Depth segmentation of a board takes its band from the MEASURED depth: a board read 0.25 m too far
    (as the ToF reads a far board through room multipath) keeps all of its points and its bias, instead
    of falling outside a band around the true depth."""
    scenes = [s for s in tiny_scenes(pedal=False) if s["name"] == "tiny_board"]
    cfg = StudyConfig(sensor_params={"perturbed": {**SMALL, "offset_m": 0.25}}, roi="depth", figures=False)
    assert run_thesis_study(tmp_path, sensors=[perturbed], scenes=scenes, config=cfg, progress=False) == 0
    rows = read_results(tmp_path / "results.csv")
    assert {r["roi"] for r in rows} == {"depth"}
    assert values(rows, "valid_share")[0] == pytest.approx(1.0, abs=0.02)
    assert values(rows, "E_d_vs_truth")[0] == pytest.approx(-250.0, abs=0.5)
    assert values(rows, "E_f")[0] < 0.01
    # flying pixels on the outline (0.3 m behind) are neither in the depth band, which is read off the board's
    # interior, nor in the truth ROI, which leaves the one-pixel outline out (PLANE_TRUTH_OUTLINE_PX); with
    # the outline kept they pull the fit
    import simsensors.studies.thesis.measure as S
    cfg = StudyConfig(sensor_params={"perturbed": {**SMALL, "edge_far_m": 0.3}}, figures=False)
    for roi in ("truth", "depth"):
        assert run_thesis_study(tmp_path / roi, sensors=[perturbed], scenes=scenes,
                                config=dataclasses.replace(cfg, roi=roi), progress=False) == 0
    monkeypatch.setattr(S, "PLANE_TRUTH_OUTLINE_PX", 0)          # jobs=1: in this process, so the patch holds
    assert run_thesis_study(tmp_path / "outline", sensors=[perturbed], scenes=scenes, config=cfg, jobs=1,
                            progress=False) == 0
    truth, depth, outline = (read_results(tmp_path / r / "results.csv") for r in ("truth", "depth", "outline"))
    assert values(outline, "E_f")[0] > 5.0                                # mm: the outline ring pulls the fit
    assert values(truth, "E_f")[0] < 0.01
    assert values(truth, "valid_share")[0] == pytest.approx(1.0, abs=1e-9)
    assert values(depth, "E_f")[0] < 0.01
    assert 0.85 < values(depth, "valid_share")[0] < 0.99                 # the ring is gone, the rest kept


def test_sphere_depth_roi_keeps_a_distorted_rim(perturbed, tmp_path):
    """Depth segmentation of the spheres cuts them from the holder plate around them, not one radius
    below the cap: a rim that reads 15 mm too far (the ToF's cone on metal) stays in the ROI."""
    scenes = [s for s in tiny_scenes(pedal=False) if s["name"] == "tiny_spheres"]
    n = {}
    for roi in ("truth", "depth"):
        cfg = StudyConfig(sensor_params={"perturbed": {**SMALL, "limb_deg": 60.0, "limb_far_m": 0.015}},
                          roi=roi, figures=False)
        assert run_thesis_study(tmp_path / roi, sensors=[perturbed], scenes=scenes, config=cfg, progress=False) == 0
        rows = read_results(tmp_path / roi / "results.csv")
        assert {r["roi"] for r in rows} == {roi}
        n[roi] = [r["n_points"] for r in rows if r["metric"] == "E_r"][0]
    assert n["depth"] >= 0.97 * n["truth"]


def test_cli_roi_option_reaches_the_study(monkeypatch, tmp_path):
    """``--roi`` picks the ROI method of the thesis study; an unknown method is refused by the parser."""
    import simsensors.studies.thesis as S
    seen = {}

    def fake_run(out, quick=False, sensors=None, jobs=1, config=None, **kw):
        seen.update(out=out, quick=quick, config=config)
        return 0

    monkeypatch.setattr(S, "run_thesis_study", fake_run)
    assert cli_main(["study", "thesis", "--quick", "--roi", "segment", "--out", str(tmp_path)]) == 0
    assert seen["config"].roi == "segment" and seen["config"].quick and seen["quick"]
    assert cli_main(["study", "thesis", "--out", str(tmp_path)]) == 0
    assert seen["config"] is None                                  # default: the runner's own (truth ROI)
    with pytest.raises(SystemExit) as e:
        cli_main(["study", "thesis", "--roi", "bogus", "--out", str(tmp_path)])
    assert e.value.code == 2


def test_cli_experiments_option_reaches_the_study(monkeypatch, tmp_path, capsys):
    """``--experiments`` limits the thesis study to those experiments (in the study's order); an empty list,
    an unknown name, or the option on a mode that runs nothing is refused with exit code 2 before anything
    runs."""
    import simsensors.studies.thesis as S
    seen = {}

    def fake_run(out, quick=False, sensors=None, jobs=1, config=None, **kw):
        seen.update(config=config)
        return 0

    monkeypatch.setattr(S, "run_thesis_study", fake_run)
    assert cli_main(["study", "thesis", "--experiments", "wall", "board", "--out", str(tmp_path)]) == 0
    assert seen["config"].experiments == ("board", "wall") and seen["config"].roi == "truth"
    for argv, msg in ((["--experiments", "walls"], "unknown experiment(s) 'walls'"),
                      (["--experiments"], "at least one name"),
                      (["--report-only", "--experiments", "wall"], "--experiments has no effect")):
        seen.clear()
        assert cli_main(["study", "thesis", *argv, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert msg in err and not seen, (argv, err)
    assert cli_main(["study", "pepper", "--experiments", "wall", "--out", str(tmp_path / "x")]) == 2
    assert "--experiments has no effect" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    for bad in (("board", "cuboids"), (), None, 3):
        with pytest.raises(ValueError, match="non-empty subset"):
            StudyConfig(experiments=bad)


def test_cli_param_overrides_reach_the_study_and_the_report(monkeypatch, tmp_path, capsys):
    """``--param SENSOR.KEY=VALUE`` sets a sensor parameter for the whole study; bad items are refused with
    exit code 2 before anything runs; the report states the overrides."""
    import simsensors.studies.thesis as S
    seen = {}

    def fake_run(out, quick=False, sensors=None, jobs=1, config=None, **kw):
        seen.update(config=config)
        return 0

    monkeypatch.setattr(S, "run_thesis_study", fake_run)
    assert cli_main(["study", "thesis", "--quick", "--param", "basler_tof.read_noise_e=15",
                     "--param", "d415.dot_pitch_deg=0.4", "--out", str(tmp_path)]) == 0
    cfg = seen["config"]
    assert cfg.sensor_params == {"basler_tof": {"read_noise_e": 15}, "d415": {"dot_pitch_deg": 0.4}}
    assert cfg.quick and cfg.roi == "truth"
    seen.clear()
    for bad, why in (("d415.no_such_knob=1", "no_such_knob"), ("nosuch.width=3", "unknown sensor"),
                     ("d415=1", "SENSOR.KEY=VALUE"), ("basler_tof.spp=0", "spp")):
        assert cli_main(["study", "thesis", "--param", bad, "--out", str(tmp_path / "x")]) == 2
        assert why in capsys.readouterr().err
        assert not seen and not (tmp_path / "x").exists()
    assert cli_main(["study", "pepper", "--param", "d415.spp=4", "--out", str(tmp_path / "p")]) == 2
    assert cli_main(["study", "thesis", "--report-only", "--param", "d415.spp=4", "--out", str(tmp_path / "p")]) == 2
    assert "report-only" in capsys.readouterr().err
    # the report of a study run with overrides says so
    from simsensors.studies.thesis.report import _overrides_text
    assert _overrides_text({"d415": {"dot_pitch_deg": 0.4}}) == "overrides: d415.dot_pitch_deg=0.4"
    assert "no overrides" in _overrides_text({})


def _children(pid):
    """Live (not zombie) child processes of ``pid`` (Linux /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(d.name))
    return out


def _alive(pid):
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc and PR_SET_PDEATHSIG")
def test_killing_a_parallel_study_stops_its_workers(tmp_path):
    """SIGTERM to the study's process stops the units its workers are running (they would otherwise go on
    rendering a long pedal scan for nobody), and a rerun resumes."""
    import subprocess
    import time
    script = f"""
import sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_study import tiny_scenes, tiny_config
from simsensors.studies.thesis import run_thesis_study
scenes = tiny_scenes()
pedal = [s for s in scenes if s["name"] == "tiny_pedal"][0]
pedal["trajectory"]["n_poses"] = 400          # minutes of work for one worker
run_thesis_study({str(tmp_path / 'out')!r}, sensors=["ideal"], scenes=[pedal, scenes[1]], jobs=2,
                 config=tiny_config(figures=False), progress=False)
"""
    p = subprocess.Popen([sys.executable, "-c", script])
    try:
        t0 = time.monotonic()
        while len(_children(p.pid)) < 2 and time.monotonic() - t0 < 60:
            time.sleep(0.2)
        kids = _children(p.pid)
        assert kids, "the study started no workers"
        # the board unit finishes; the pedal unit is still running when the study is killed
        part = tmp_path / "out" / "parts"
        while not list(part.glob("board__*.json")) and time.monotonic() - t0 < 90:
            time.sleep(0.2)
        time.sleep(1.0)
        p.send_signal(15)
        p.wait(timeout=30)
        t1 = time.monotonic()
        while any(_alive(k) for k in kids) and time.monotonic() - t1 < 10:
            time.sleep(0.2)
        assert not any(_alive(k) for k in kids), "workers still running after the study was killed"
        assert p.returncode != 0
        assert not list(part.glob("pedal__*.json")) and not list(part.glob(".*.tmp"))
    finally:
        if p.poll() is None:
            p.kill()


def test_repeats_capture_every_configuration_with_its_own_seed(perturbed, tmp_path):
    """``repeats=2``: every unit runs twice, with the seeds 0 and REPEAT_SEED_STEP (the pedal's frame seeds
    included); repeat 0 is the single-repeat study bit for bit (same parts, reused on resume); the tables and
    findings use the mean; findings.csv and the report give the status on each repeat alone."""
    from simsensors.studies.thesis.plan import REPEAT_SEED_STEP, _fingerprint, plan_units
    scenes = [tiny_scenes()[1], tiny_scenes()[4]]                 # board and pedal
    params = {"perturbed": {**SMALL, "noise_m": 0.002}}
    one = tmp_path / "one"
    assert run_thesis_study(one, sensors=[perturbed], scenes=scenes, progress=False,
                            config=StudyConfig(sensor_params=params, figures=False)) == 0
    two = tmp_path / "two"
    cfg2 = StudyConfig(sensor_params=params, repeats=2)
    assert run_thesis_study(two, sensors=[perturbed], scenes=scenes, config=cfg2, progress=False) == 0
    units, _, _ = plan_units([perturbed], cfg2, scenes=scenes)
    assert sorted(u.repeat for u in units) == [0, 0, 1, 1]
    assert len({u.key for u in units}) == 4 and all(u.key.endswith("__r1") for u in units if u.repeat)
    assert len({_fingerprint(u, cfg2) for u in units}) == 4
    r1, r2 = read_results(one / "results.csv"), read_results(two / "results.csv")
    assert {r["seed"] for r in r2} == {0, REPEAT_SEED_STEP}
    # repeat 0 is the single-repeat study, row for row (run times aside)
    key = lambda r: (r["experiment"], r["metric"], r["pipeline"], r["scene"])   # noqa: E731
    first = {key(r): r["value"] for r in r2 if r["seed"] == 0 and not r["metric"].endswith("_time")}
    assert first == pytest.approx({key(r): r["value"] for r in r1 if not r["metric"].endswith("_time")}, rel=1e-9)
    # the second repeat saw other noise: the board's flatness differs, both near sigma sqrt(2 / pi)
    ef = {r["seed"]: r["value"] for r in r2 if r["metric"] == "E_f"}
    assert ef[0] != ef[REPEAT_SEED_STEP]
    assert all(v == pytest.approx(2.0 * math.sqrt(2 / math.pi), rel=0.05) for v in ef.values())
    # the pedal's frames of repeat 1 used their own seeds: its scan differs from repeat 0's
    em = [r["value"] for r in r2 if r["metric"] == "E_m" and r["pipeline"] == "thesis"]
    assert len(em) == 2 and em[0] != em[1]
    # findings: mean over the repeats, and the status of each repeat alone
    per = FD.evaluate_findings_per_repeat(FD.Results(r2))
    assert per["seeds"] == [0, REPEAT_SEED_STEP] and all(len(v) == 2 for v in per["status"].values())
    assert FD.evaluate_findings_per_repeat(FD.Results(r1)) is None
    fcsv = list(csv.DictReader(open(two / "findings.csv")))
    assert all(len(r["per_repeat"].split(";")) == 2 for r in fcsv)
    assert fcsv[0]["repeat_seeds"] == f"0;{REPEAT_SEED_STEP}"
    html_text = (two / "report.html").read_text()
    assert "on each repeat alone" in html_text and "2 capture(s) per configuration" in html_text
    # figures that draw a unit's own point data use the first capture of each configuration
    from simsensors.studies.thesis import report as RP
    assert RP._FIRST_SEED["seed"] == 0
    pedal_rows = [r for r in r2 if r["metric"] == "E_m" and r["pipeline"] == "thesis"]
    got = {r["seed"]: RP._npz(two / "parts", r) for r in pedal_rows}
    assert got[0] is not None and got[REPEAT_SEED_STEP] is None
    # --report-only rewrites a repeated study's report with the repeat columns
    (two / "findings.csv").unlink()
    assert cli_main(["study", "thesis", "--report-only", "--out", str(two)]) == 0
    assert all(len(r["per_repeat"].split(";")) == 2 for r in csv.DictReader(open(two / "findings.csv")))
    # resume: nothing to run again
    assert run_thesis_study(two, sensors=[perturbed], scenes=scenes, config=cfg2, progress=False) == 0
    info = json.loads((two / "run.json").read_text())
    assert info["n_ran"] == 0 and info["n_reused"] == 4
    # the single-repeat study's parts are repeat 0's: a later run with repeats=2 reuses them
    assert run_thesis_study(one, sensors=[perturbed], scenes=scenes, progress=False,
                            config=StudyConfig(sensor_params=params, repeats=2, figures=False)) == 0
    info = json.loads((one / "run.json").read_text())
    assert info["n_reused"] == 2 and info["n_ran"] == 2


def test_repeats_must_be_a_positive_integer(tmp_path, capsys):
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="repeats"):
            StudyConfig(repeats=bad)
    assert cli_main(["study", "thesis", "--repeats", "0", "--out", str(tmp_path / "x")]) != 0
    assert "--repeats" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_findings_count_every_repeat_and_average_the_pedal():
    """With two repeats of one configuration, the pocket checks see two shots and the pedal finding reads
    the mean E_m and point count (not the first repeat's)."""
    base = {"experiment": "cuboid", "sensor": "d415", "preset": "high_accuracy", "scene": "thesis_cuboid_10x10_500mm",
            "pocket": "10x10", "distance_mm": 500.0, "angle_deg": 0.0, "unit": "mm", "note": "true depth 10.0 mm",
            "pipeline": "", "roi": "truth", "n_points": 100}
    rows = []
    for sd, ep in ((0, 1.0), (1000, 3.0)):
        rows += [dict(base, metric="E_p", value=ep, seed=sd), dict(base, metric="pocket_depth", value=9.5, seed=sd)]
    res = FD.Results(rows)
    assert len(FD._pocket_rows(res, "d415")) == 2
    ped = {"experiment": "pedal", "sensor": "d415", "preset": "high_accuracy", "scene": "thesis_pedal_multiview",
           "pipeline": "thesis", "unit": "mm", "note": "", "roi": "truth", "distance_mm": 500.0, "angle_deg": 0.0,
           "pocket": "", "sphere_set": ""}
    rows = []
    for sd, em, n in ((0, 1.5, 4000), (1000, 2.5, 6000)):
        rows += [dict(ped, metric="E_m", value=em, n_points=n, seed=sd),
                 dict(ped, metric="registration_fitness", value=0.8, n_points=n, seed=sd)]
    o = FD._check_d415_pedal(FD.Results(rows))
    assert "E_m 2.00 mm with 5000 points" in o.evidence and o.status == FD.REPRODUCED


def test_every_shot_captures_with_its_own_seed(perturbed, tmp_path, monkeypatch):
    """The shots of a study draw independent noise: each captures with capture_seed(study seed, scene name);
    presets share it, repeats change it, the pedal's frames count up from it."""
    from simsensors.studies.thesis.plan import REPEAT_SEED_STEP, capture_seed
    names = ["tiny_board", "tiny_wall", "tiny_pedal", "thesis_board_wood_500mm_0deg"]
    seeds = [capture_seed(0, n) for n in names]
    assert len(set(seeds)) == len(names) and seeds == [capture_seed(0, n) for n in names]
    assert capture_seed(REPEAT_SEED_STEP, "tiny_board") != seeds[0]
    assert all(0 <= s < 2 ** 31 - 2 ** 16 for s in seeds)
    seen = []
    orig = PerturbedSensor.capture

    def spy(self, scene, seed=0, pose=None, stream=None):
        seen.append((scene.name, seed))
        return orig(self, scene, seed=seed, pose=pose, stream=stream)

    monkeypatch.setattr(PerturbedSensor, "capture", spy)
    scenes = [tiny_scenes()[i] for i in (1, 2, 4)]                  # board, wall, pedal (5 frames)
    assert run_thesis_study(tmp_path / "s", sensors=[perturbed], scenes=scenes, progress=False,
                            config=StudyConfig(sensor_params={"perturbed": SMALL}, figures=False)) == 0
    got = {}
    for name, sd in seen:
        got.setdefault(name, []).append(sd)
    assert got["tiny_board"] == [capture_seed(0, "tiny_board")]
    assert got["tiny_wall"] == [capture_seed(0, "tiny_wall")]
    assert got["tiny_pedal"] == [capture_seed(0, "tiny_pedal") + k for k in range(5)]
    rows = read_results(tmp_path / "s" / "results.csv")
    assert {r["seed"] for r in rows} == {0}                        # the rows keep the study seed
