"""Smoke tests of the scripts in ``tools/``: each runs in its quick mode as a subprocess into ``tmp_path``.

They check that a tool runs, writes what it says under ``--out`` and nothing it did not create, and that its
figures are plausible (where a quick run can say so: the closed-form wood coefficients and the stored Pepper
cover reproduce the values in the code); they do not redo the calibrations. The whole file takes about 40 s
on two cores with a warm Dr.Jit kernel cache.
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

TOOLS = Path(__file__).resolve().parents[1] / "tools"


def run_tool(name, *args, cwd, timeout=240):
    """Run ``tools/<name>.py`` with ``args`` in ``cwd``; returns the completed process (stdout + stderr)."""
    return subprocess.run([sys.executable, str(TOOLS / f"{name}.py"), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def ok(p):
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return p.stdout


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_every_tool_has_a_smoke_test():
    tools = {p.stem for p in TOOLS.glob("*.py") if not p.name.startswith("_")}
    tested = {n[len("test_"):] for n in globals() if n.startswith("test_") and n[len("test_"):] in tools}
    assert tools == tested, f"tools without a smoke test: {sorted(tools - tested)}"


def test_wood_tof_delay(tmp_path):
    from simsensors.scene.study_materials import WOOD_NIR_MU_A, WOOD_NIR_MU_S_PRIME
    out = tmp_path / "wood"
    said = ok(run_tool("wood_tof_delay", "--out", out, cwd=tmp_path))
    assert "* study" in said
    res = json.loads((out / "wood_tof_delay.json").read_text())
    # the study's absorption is the one whose dipole R_d is the 0.6 albedo (study_materials.py)
    assert res["mu_a_for_albedo_per_mm"] == pytest.approx(WOOD_NIR_MU_A, rel=0.01)
    # the ToF band allows mu_s' >= 3.2 /mm (study_materials.py comment); the study's 5.5 is inside
    assert 3.0 < res["min_mu_s_prime_in_band_per_mm"] < 3.4 < WOOD_NIR_MU_S_PRIME
    st = res["study"]
    # README / subsurface.py / realsense.py: half within 0.39 mm, 90 % within 1.6 mm, 4.2 mm path, 3.1 mm far
    assert st["r50_mm"] == pytest.approx(0.39, abs=0.01) and st["r90_mm"] == pytest.approx(1.6, abs=0.05)
    assert st["mean_path_mm"] == pytest.approx(4.2, abs=0.1) and st["tof_bias_mm"] == pytest.approx(3.1, abs=0.1)
    assert st["tof_ok"] and st["albedo_ok"]
    assert len(read_csv(out / "wood_tof_delay.csv")) >= 30


def test_tools_never_overwrite_files_they_did_not_write(tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "wood_tof_delay.csv").write_text("someone else's\n")
    p = run_tool("wood_tof_delay", "--out", out, cwd=tmp_path)
    assert p.returncode != 0 and "was not written by this tool" in p.stderr
    assert (out / "wood_tof_delay.csv").read_text() == "someone else's\n"
    assert not (out / "wood_tof_delay.json").exists()
    # its own files from an earlier run it may replace
    ok(run_tool("wood_tof_delay", "--out", tmp_path / "again", cwd=tmp_path))
    ok(run_tool("wood_tof_delay", "--out", tmp_path / "again", cwd=tmp_path))
    (tmp_path / "a_file").write_text("x")
    p = run_tool("wood_tof_delay", "--out", tmp_path / "a_file", cwd=tmp_path)
    assert p.returncode != 0 and "not a directory" in p.stderr


def test_calibrate_pepper(tmp_path):
    from simsensors.sensors.structured_light import read_pepper_cover_file
    p = run_tool("calibrate_pepper", "--quick", "--install", "--out", tmp_path / "never", cwd=tmp_path)
    assert p.returncode == 2 and "--install needs a full fit" in p.stderr
    assert not (tmp_path / "never").exists()
    out = tmp_path / "pepper"
    ok(run_tool("calibrate_pepper", "--quick", "--out", out, cwd=tmp_path))
    res = json.loads((out / "calibration.json").read_text())
    assert res["mode"] == "quick" and res["distances_m"] == [1.0, 3.0]
    # the stored cover still reproduces the simulated planarity its provenance records (seed 0, same renders)
    shipped = read_pepper_cover_file()
    assert shipped is not None, "simsensors/sensors/pepper_cover.py missing: run tools/calibrate_pepper.py --install"
    recorded = shipped["provenance"]["per_distance_sim_vs_pub"]
    for d in ("1.0", "3.0"):
        sim = res["stored_per_distance"][d]["planarity_mm"][0]
        assert sim == pytest.approx(recorded[d]["planarity_mm"][0], rel=0.05), (d, sim)
        assert 20 < res["stored_per_distance"][d]["density_pct"][0] <= 25.5
    # the quick fit is a fit: a ripple within the search bounds that lowers the loss below the zero field
    fitted = read_pepper_cover_file(out / "pepper_cover.py")
    c = fitted["cover"]
    assert c == res["cover"]
    assert 0 <= c["amplitude_px"] <= 2.5 and 40 <= c["wavelength_px"] <= 320 and abs(c["prism_px"]) <= 1.5
    assert math.isfinite(res["loss"]) and res["loss"] < 1.0
    assert fitted["provenance"]["script"] == "tools/calibrate_pepper.py --install"
    # the held-out protocol by default (planarity at 1.0, 2.0, 3.0 m; 2.0 m is not rendered in quick mode),
    # the fitted numbers recorded in PROVENANCE; no fitted number constrains the prism: held at 0
    assert res["fit_on"] == fitted["provenance"]["fit_on"] == "planarity@1.0,3.0"
    assert fitted["provenance"]["fitted_numbers"] == [["pepper", "planarity_rmse_mm", 1.0, 12.422],
                                                      ["pepper", "planarity_rmse_mm", 3.0, 70.0697]]
    assert c["prism_px"] == 0.0 and fitted["provenance"]["per_distance_sim_vs_pub"]["1.0"]["fitted"] == ["planarity_mm"]
    p = run_tool("calibrate_pepper", "--quick", "--fit-on", "planarity@1.2", "--out", tmp_path / "bad", cwd=tmp_path)
    assert p.returncode == 2 and "no published value at 1.2 m" in p.stderr and not (tmp_path / "bad").exists()
    # --fit-on names the loss' terms; a true-plane term frees the prism
    out2 = tmp_path / "fit_on"
    ok(run_tool("calibrate_pepper", "--quick", "--fit-on", "planarity@1.0;true_plane@3.0", "--evals", "2",
                "--out", out2, cwd=tmp_path))
    res2 = json.loads((out2 / "calibration.json").read_text())
    assert res2["fit_on"] == "planarity@1.0;true_plane@3.0"
    assert [n[1:3] for n in res2["fitted_numbers"]] == [["planarity_rmse_mm", 1.0], ["distance_rmse_mm", 3.0]]
    # --loo: per distance, fit the others' planarity and predict the left-out one (surrogate fit by default)
    out3 = tmp_path / "loo"
    ok(run_tool("calibrate_pepper", "--quick", "--loo", "--out", out3, cwd=tmp_path))
    loo = read_csv(out3 / "loo.csv")
    assert [(float(r["left_out_m"]), r["fit_on"]) for r in loo] == [(1.0, "planarity@3.0"), (3.0, "planarity@1.0")]
    assert all(float(r["planarity_sim_mm"]) > 0 and 20 < float(r["density_sim_pct"]) <= 25.5 for r in loo)
    assert json.loads((out3 / "loo.json").read_text())["method"] == "surrogate fit"
    assert not (out3 / "pepper_cover.py").exists()


def test_d415_subpixel_rms(tmp_path):
    out = tmp_path / "spx"
    ok(run_tool("d415_subpixel_rms", "--quick", "--out", out, cwd=tmp_path))
    res = json.loads((out / "d415_subpixel_rms.json").read_text())
    s = res["mean_subpixel_rms_px"]
    assert set(s) == {"0", "0.15"}
    # a stereo subpixel RMS of the order of Intel's 0.08 px; the laser speckle adds to it
    assert all(0.02 < v < 0.5 for v in s.values()), s
    assert s["0.15"] > s["0"], s
    rows = read_csv(out / "d415_subpixel_rms.csv")
    assert len(rows) == 2 and all(float(r["valid_share"]) > 0.5 for r in rows)


def test_d415_speckle_scale(tmp_path):
    out = tmp_path / "speckle"
    ok(run_tool("d415_speckle_scale", "--quick", "--out", out, cwd=tmp_path))
    res = json.loads((out / "speckle_scale.json").read_text())
    rows = read_csv(out / "speckle_scale.csv")
    wrong = [int(r["wrong_too_close"]) for r in rows]
    assert int(rows[0]["too_close_px"]) > 1000 and wrong[0] > 0           # the near half is closer than min-Z
    assert all(a >= b for a, b in zip(wrong, wrong[1:])), wrong           # a larger window removes more
    assert all(int(r["right"]) > 0 for r in rows)
    assert res["chosen_blocks"] is not None and 1 <= res["chosen_blocks"] <= 10
    assert res["sensor_blocks"] == res["sensor_speckle_window_px"] / 81


def test_oak_sampler_noise(tmp_path):
    out = tmp_path / "oak"
    ok(run_tool("oak_sampler_noise", "--quick", "--out", out, cwd=tmp_path))
    rows = {r["sampler"]: float(r["render_noise_pct"]) for r in read_csv(out / "oak_sampler_noise.csv")}
    assert set(rows) == {"independent", "multijitter"} and all(0 < v < 50 for v in rows.values()), rows
    # the reason for the sensor's default: multi-jittered sampling leaves less noise at the same spp
    assert rows["multijitter"] < 0.8 * rows["independent"], rows
    res = json.loads((out / "oak_sampler_noise.json").read_text())
    assert 1.0 < res["imager_shot_noise_pct"] < 3.0


def test_rgb_spp_masks(tmp_path):
    out = tmp_path / "rgb"
    ok(run_tool("rgb_spp_masks", "--quick", "--out", out, cwd=tmp_path))
    rows = read_csv(out / "rgb_spp_masks.csv")
    assert rows and {int(r["spp"]) for r in rows} == {4, 8}
    assert all(0 <= float(r["mask_disagreement_pct"]) < 100 and math.isfinite(float(r["image_error_pct"]))
               for r in rows)
    # on the largest object (the board) more samples come closer to the reference
    big = max(rows, key=lambda r: int(r["ref_mask_px"]))["object"]
    err = {int(r["spp"]): float(r["image_error_pct"]) for r in rows if r["object"] == big}
    assert err[8] < err[4], err


def test_measure_error_bands(tmp_path):
    out = tmp_path / "bands"
    said = ok(run_tool("measure_error_bands", "--out", out, "--quick", cwd=tmp_path))
    assert "ideal" in said
    res = json.loads((out / "error_bands.json").read_text())
    pts = res["sensors"]["ideal"]["default"]["matte"]["0"]
    # the ideal sensor reads the truth: no bias, no spread, every region pixel valid
    assert pts[0]["z_m"] == 1.0 and pts[0]["bias_m"] == 0.0 and pts[0]["sigma_m"] == 0.0
    assert pts[0]["valid_fraction"] == 1.0
    assert len(read_csv(out / "error_bands.csv")) == 2            # matte and dark


def test_fit_oak_unit(tmp_path):
    out = tmp_path / "oak_unit"
    said = ok(run_tool("fit_oak_unit", "--quick", "--out", out, cwd=tmp_path))
    assert "fitted calib_baseline_scale" in said and "predicted 6b" in said
    res = json.loads((out / "fit_oak_unit.json").read_text())
    assert res["fitted"]["role"] == "fitted" and res["prediction_6b"]["role"] == "predicted"
    assert 0.8 < res["fitted"]["calib_baseline_scale"] < 1.2
    # the scale enters as z' = s z: the fitted unit's captures equal s x the perfect unit's depth
    assert res["fitted"]["check_capture_rel_diff_max"] < 1e-4
    rows = read_csv(out / "fit_oak_unit.csv")
    assert {r["role"] for r in rows} == {"fitted", "predicted"}
