"""``simsensors calibrate`` and simsensors.calibration (issue 32, item 6): synthetic captures made by simsensors
with known parameters, written as a capture folder, and the fit recovers them. Tolerances (docs/calibration.md):
the scale within 0.005, the noise parameter within 20 %. About 50 s on two cores."""
from __future__ import annotations

import json

import numpy as np
import pytest

import simsensors as ss
from simsensors.calibration import (CalibrationError, board_scene, fit_sensor, plane_measures, read_captures,
                                    write_captures, write_result)
from simsensors.cli import main


def _synthetic(tmp_path, sensor, true, distances_mm=(1000, 2000), frames=4, **size):
    """Captures of the calibration target by a simsensors unit with known parameters (seeds 100 + k: not the
    fit's own seeds), as a capture folder."""
    s = ss.make_sensor(sensor, **size, **true)
    fr = {d: [s.capture(board_scene(d / 1000), seed=100 + k).depth_m for k in range(frames)] for d in distances_mm}
    return write_captures(tmp_path / f"{sensor}_caps", fr, s.depth_intrinsics)


def test_capture_folder_round_trip_and_plane_measures(tmp_path):
    K = ss.make_sensor("ideal", width=64, height=48).intrinsics
    z = np.full((48, 64), 1.25, np.float32)
    z[0, 0] = np.nan
    rng = np.random.default_rng(0)
    frames = [z + rng.normal(0, 0.002, z.shape).astype(np.float32) for _ in range(6)]
    root = write_captures(tmp_path / "c", {1250: frames, 900: frames[:2]}, K)
    with pytest.raises(CalibrationError, match="exists"):
        write_captures(root, {1250: frames}, K)
    caps = read_captures(root)
    assert caps.intrinsics == K and caps.nominal_m == {"1250": 1.25, "900": 0.9}
    assert len(caps.frames["1250"]) == 6 and np.isnan(caps.frames["1250"][0][0, 0])
    m = plane_measures(caps.frames["1250"], K, "1250", 1.25)
    assert m.distance_m == pytest.approx(1.25, abs=2e-4) and m.noise_m == pytest.approx(0.002, rel=0.1)
    assert read_captures(root, nominal=False).nominal_m["1250"] is None
    with pytest.raises(CalibrationError, match="at least 2"):
        plane_measures(caps.frames["900"][:1], K)
    with pytest.raises(CalibrationError, match="intrinsics"):
        read_captures(tmp_path)


def test_tof_read_noise_is_recovered(tmp_path):
    caps = read_captures(_synthetic(tmp_path, "basler_tof", {"read_noise_e": 120.0}, width=160, height=120))
    res = fit_sensor(caps, "basler_tof")
    assert res["fitted"]["read_noise_e"] == pytest.approx(120.0, rel=0.2)
    assert res["rms_noise_residual_rel"] < 0.05 and not res["scale_fitted"]
    assert res["command"].endswith(f"--param read_noise_e={res['fitted']['read_noise_e']}")


def test_d415_baseline_scale_and_speckle_are_recovered(tmp_path):
    true = {"calib_baseline_scale": 1.03, "speckle_contrast": 0.30}
    fixed = {"num_disparities": 64}
    caps = read_captures(_synthetic(tmp_path, "d415", {**true, **fixed}, width=320, height=180))
    res = fit_sensor(caps, "d415", fixed=fixed)
    assert res["fitted"]["calib_baseline_scale"] == pytest.approx(1.03, abs=0.005)
    assert res["fitted"]["speckle_contrast"] == pytest.approx(0.30, rel=0.2)
    assert res["rms_distance_residual_m"] < 0.003
    # the perfect unit's bias is the simulation's own: the measured bias of the captures is the scale's
    for row in res["distances"]:
        assert row["measured_distance_m"] / row["nominal_m"] == pytest.approx(1.03, abs=0.015)
    out = write_result(res, tmp_path / "fit.json")
    assert json.loads(out.read_text())["fitted"] == res["fitted"]
    with pytest.raises(CalibrationError, match="exists"):
        write_result(res, out)


def test_cli_calibrate_writes_a_new_json_and_refuses_bad_input(tmp_path, capsys):
    caps = _synthetic(tmp_path, "basler_tof", {"read_noise_e": 60.0}, distances_mm=(1000,), frames=3,
                      width=96, height=72)
    out = tmp_path / "fit.json"
    assert main(["calibrate", str(caps), "--sensor", "basler_tof", "--out", str(out), "--grid", "3",
                 "--refine", "3", "--quiet"]) == 0
    said = capsys.readouterr().out
    assert "fitted (not predicted)" in said and "--param read_noise_e=" in said
    res = json.loads(out.read_text())
    assert res["format"] == "simsensors-calibration/1" and res["role"] == "fitted"
    before = out.read_bytes()
    for argv, msg in [(["--sensor", "basler_tof", "--out", str(out)], "exists"),
                      (["--sensor", "nosuch", "--out", str(tmp_path / "b.json")], "unknown sensor"),
                      (["--sensor", "basler_tof", "--out", str(tmp_path / "c.json"), "--param", "read_nois=3"],
                       "read_nois"),
                      (["--sensor", "basler_tof", "--out", str(tmp_path / "d.json"), "--crop", "10"], "--crop")]:
        assert main(["calibrate", str(caps), *argv]) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1, err
    assert main(["calibrate", str(tmp_path / "none"), "--sensor", "d415", "--out", str(tmp_path / "e.json")]) == 2
    assert "not a directory" in capsys.readouterr().err
    assert out.read_bytes() == before and not (tmp_path / "b.json").exists()
