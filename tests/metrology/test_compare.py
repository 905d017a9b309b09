"""Two thesis studies side by side (`simsensors compare`): which findings changed, which values moved."""
from __future__ import annotations

import csv
import json

import pytest

from simsensors.cli import main
from simsensors.studies.compare import KEY, compare_studies, write_comparison

FCOLS = ("id", "item", "claim", "criterion", "status", "evidence", "per_repeat", "repeat_seeds")


def _study(d, findings, results, roi):
    d.mkdir(parents=True)
    with open(d / "findings.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(FCOLS)
        for i, status, ev in findings:
            w.writerow([i, i[0], f"claim {i}", f"criterion {i}", status, ev, "", ""])
    cols = (*KEY, "value", "unit")
    with open(d / "results.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in results:
            w.writerow([r.get(c, "") for c in cols])
    (d / "run.json").write_text(json.dumps({"config": {"roi": roi, "quick": True, "sensor_params": {}},
                                            "sensors": ["d415"], "n_units": 2}))
    return d


def _row(metric, value, distance=500, sensor="d415", experiment="board"):
    return {"experiment": experiment, "sensor": sensor, "preset": "high_accuracy", "artefact": "board",
            "material": "wood", "distance_mm": distance, "angle_deg": 0, "metric": metric, "value": value,
            "unit": "mm"}


@pytest.fixture
def two_studies(tmp_path):
    a = _study(tmp_path / "a", [("1a", "reproduced", "E 1 mm"), ("2a", "not reproduced", "E 9 mm"),
                                ("10", "partly reproduced", "x")],
               [_row("E_f", 1.0), _row("E_f", 2.0, 1000), _row("E_d", 5.0), _row("pipeline_time", 3.0),
                _row("E_f", 4.0, 2000), _row("E_f", 6.0, 2000),  # two rows under one key: mean 5.0
                _row("E_p", 7.0, experiment="cuboid")], "truth")
    b = _study(tmp_path / "b", [("1a", "reproduced", "E 1.1 mm"), ("2a", "reproduced", "E 0.9 mm"),
                                ("10", "partly reproduced", "y")],
               [_row("E_f", 1.04), _row("E_f", 3.0, 1000), _row("E_d", 5.05), _row("pipeline_time", 30.0),
                _row("E_f", 5.0, 2000), _row("E_m", 2.0, experiment="pedal")], "segment")
    return a, b


def test_changed_findings_and_moved_values(two_studies):
    a, b = two_studies
    cmp = compare_studies(a, b)
    assert [f["id"] for f in cmp.findings] == ["1a", "2a", "10"]  # item order, not string order
    assert [(f["id"], f["status_base"], f["status_other"]) for f in cmp.changed] == [
        ("2a", "not reproduced", "reproduced")]
    assert cmp.counts("base")["not reproduced"] == 1 and cmp.counts("other")["reproduced"] == 2
    moved = {(v["experiment"], v["metric"], v["distance_mm"]): v for v in cmp.values}
    # 1.0 -> 1.04 is under the 0.1 mm floor, 5.0 -> 5.05 too; the mean of two rows (5.0) equals the other's 5.0;
    # run times are never compared
    assert set(moved) == {("board", "E_f", "1000")}
    v = moved[("board", "E_f", "1000")]
    assert v["base"] == 2.0 and v["other"] == 3.0 and v["change"] == pytest.approx(1.0)
    assert v["rel_change"] == pytest.approx(0.5) and v["score"] == pytest.approx(0.5)
    one = {(v["experiment"], v["metric"]): v for v in cmp.appeared}   # in one study only
    assert set(one) == {("cuboid", "E_p"), ("pedal", "E_m")}
    assert one[("cuboid", "E_p")]["other"] is None and one[("pedal", "E_m")]["base"] is None
    assert cmp.n_values == 6
    # a tighter tolerance lists the small moves too; a metric filter keeps only that metric
    tight = compare_studies(a, b, rel=0.001, abs_tol=0.001)
    assert ("board", "E_d", "500") in {(v["experiment"], v["metric"], v["distance_mm"]) for v in tight.values}
    assert {v["metric"] for v in compare_studies(a, b, metrics=["E_p"]).appeared} == {"E_p"}
    with pytest.raises(ValueError, match="E_F appear in neither"):   # a mistyped metric is not "no change"
        compare_studies(a, b, metrics=["E_F"])


def test_moves_are_ranked_by_size_not_by_a_zero_base(tmp_path):
    """A count moving 0 -> 1 has no relative change; it ranks by the change over max(|base|, abs) and does
    not crowd out a large move of a large value."""
    a = _study(tmp_path / "a", [], [_row("fit_failures", 0.0), _row("E_f", 100.0, 1000), _row("E_f", 10.0, 2000)],
               "truth")
    b = _study(tmp_path / "b", [], [_row("fit_failures", 1.0), _row("E_f", 300.0, 1000), _row("E_f", 11.0, 2000)],
               "truth")
    cmp = compare_studies(a, b)
    assert [(v["metric"], v["distance_mm"]) for v in cmp.values] == [
        ("fit_failures", "500"), ("E_f", "1000"), ("E_f", "2000")]
    assert [v["score"] for v in cmp.values] == pytest.approx([10.0, 2.0, 0.1])
    assert cmp.values[0]["rel_change"] is None


def test_written_report_names_both_runs(two_studies, tmp_path):
    a, b = two_studies
    out = tmp_path / "cmp"
    page = write_comparison(compare_studies(a, b), out)
    text = page.read_text()
    assert "ROI truth" in text and "ROI segment" in text  # labels from the differing ROI
    assert "E 9 mm" in text and "E 0.9 mm" in text       # both evidences
    with open(out / "comparison_findings.csv", newline="") as fh:
        rows = {r["id"]: r for r in csv.DictReader(fh)}
    assert rows["2a"]["changed"] == "True" and rows["1a"]["changed"] == "False"
    with open(out / "comparison_values.csv", newline="") as fh:
        vals = list(csv.DictReader(fh))
    assert len(vals) == 3 and [v["metric"] for v in vals][0] == "E_f"   # moved first, then one-run-only
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_cli_compare_and_its_errors(two_studies, tmp_path, capsys):
    a, b = two_studies
    out = tmp_path / "cli"
    assert main(["compare", str(a), str(b), "--out", str(out), "--labels", "masks,thesis"]) == 0
    said = capsys.readouterr().out
    assert "2a   not reproduced -> reproduced" in said and "base 1 / 1 / 1, other 2 / 1 / 0" in said
    assert "masks" in (out / "comparison.html").read_text()
    # a directory that is not a finished study: one clear line, exit 2, nothing written
    empty = tmp_path / "empty"
    empty.mkdir()
    bad_out = tmp_path / "never"
    assert main(["compare", str(a), str(empty), "--out", str(bad_out)]) == 2
    err = capsys.readouterr().err
    assert "findings.csv not found" in err and str(empty) in err
    assert not bad_out.exists()
    assert main(["compare", str(a), str(tmp_path / "nowhere"), "--out", str(bad_out)]) == 2
    assert "is not a directory" in capsys.readouterr().err
    assert main(["compare", str(a), str(b), "--out", str(bad_out), "--labels", "one"]) == 2
    assert "--labels" in capsys.readouterr().err
    assert main(["compare", str(a), str(b), "--out", str(bad_out), "--rel", "-1"]) == 2
    assert "tolerances" in capsys.readouterr().err
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("x")
    assert main(["compare", str(a), str(b), "--out", str(not_a_dir)]) == 2
    assert "not a directory" in capsys.readouterr().err
    assert not bad_out.exists()


def test_two_pepper_studies_whose_values_moved_are_compared_and_written(tmp_path):
    """Pepper studies have no experiment column: the report places moved values by table and method."""
    cols = "method,distance_m,metric,value,unit,published,scene,depth_sensor,mono_sensor,segmentation,n_points,seed"
    rows = ["pepper,1,planarity_rmse_mm,{v},mm,12.422,pepper_whiteboard_1.0m,pepper_xtion,monocular,truth,74001,0",
            "monocular,1,planarity_rmse_mm,30.9,mm,22.07,pepper_whiteboard_1.0m,pepper_xtion,monocular,truth,9,0"]
    dirs = []
    for name, v in (("a", 11.29), ("b", 12.41)):
        d = tmp_path / name
        d.mkdir()
        (d / "study.json").write_text(json.dumps({"format": "simsensors-study/pepper/1"}))
        (d / "results.csv").write_text(cols + "\n" + "\n".join(r.format(v=v) for r in rows) + "\n")
        dirs.append(d)
    cmp = compare_studies(*dirs, rel=0, abs_tol=0)
    assert cmp.kind == "pepper" and len(cmp.values) == 1 and cmp.values[0]["method"] == "pepper"
    out = write_comparison(cmp, tmp_path / "c")
    html = out.read_text()
    assert "<th>table</th><th>method</th>" in html and "<td>results</td><td>pepper</td><td>1</td>" in html
