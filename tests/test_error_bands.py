"""Expected error bands (sensor.expected_error), measured on the simulator by tools/measure_error_bands.py."""
import numpy as np
import pytest

import simsensors as ss
from simsensors.sensors import sensor_class
from simsensors.sensors.error_bands import error_table, expected_error


def test_the_table_covers_every_sensor_and_states_where_it_comes_from():
    t = error_table()
    assert t["seeds"] and t["version"] and "measure_error_bands" in expected_error("ideal", 1.0)["source"]
    for name in ss.list_sensors():
        bands = t["sensors"][name][sensor_class(name).default_preset or "default"]
        assert set(bands) == {"matte", "dark"}
        for surface in bands.values():
            assert set(surface) == {"0", "45"}
            assert [p["z_m"] for p in surface["0"]] == [0.5, 1.0, 2.0, 3.0]


def test_every_preset_of_every_sensor_has_its_bands():
    t = error_table()["sensors"]
    for name in ss.list_sensors():
        cls = sensor_class(name)
        want = {cls.default_preset or "default", *cls.presets}
        assert want <= set(t[name]), f"{name}: no bands for {sorted(want - set(t[name]))}: run " \
                                     f"tools/measure_error_bands.py --sensors {name} --presets --install"


def test_the_ideal_sensor_is_exact_and_interpolation_is_linear():
    assert expected_error("ideal", 2.5, 30.0, "dark")["sigma_m"] == 0.0
    pts = error_table()["sensors"]["d415"]["default"]["matte"]["0"]
    s = ss.make_sensor("d415")
    at1 = s.expected_error(1.0)
    assert at1["sigma_m"] == pts[1]["sigma_m"] and at1["bias_m"] == pts[1]["bias_m"]
    mid = s.expected_error(1.5)
    assert mid["sigma_m"] == pytest.approx((pts[1]["sigma_m"] + pts[2]["sigma_m"]) / 2, rel=1e-12)
    a0, a45 = s.expected_error(2.0, 0.0), s.expected_error(2.0, 45.0)
    assert s.expected_error(2.0, 22.5)["sigma_m"] == pytest.approx((a0["sigma_m"] + a45["sigma_m"]) / 2, rel=1e-12)


def test_refusals():
    s = ss.make_sensor("d415")
    with pytest.raises(ValueError, match="covers 0.5 to 3 m"):
        s.expected_error(5.0)
    with pytest.raises(ValueError, match="incidence"):
        s.expected_error(1.0, 60.0)
    with pytest.raises(ValueError, match="surface must be"):
        s.expected_error(1.0, surface="shiny")
    with pytest.raises(ValueError, match="parameters other than"):
        ss.make_sensor("d415", projector_power_w=0.2).expected_error(1.0)
    ss.make_sensor("d415", width=320, height=180).expected_error(1.0)      # the image size aside


def test_stereo_spread_grows_with_distance():
    """Triangulation: depth noise grows about as z^2 (Intel's RMS = z^2 s / (f b)); the table shows it for the
    active stereo camera and the structured-light one (the OAK-D-Lite's default preset outputs whole disparity
    levels: on a fronto-parallel plane its spread is 0, its error a quantisation bias)."""
    for name in ("d415", "xtion"):
        sig = [expected_error(name, z)["sigma_m"] for z in (1.0, 3.0)]
        assert sig[1] > 3 * sig[0], (name, sig)


@pytest.mark.slow
def test_a_fresh_measurement_agrees_with_the_table():
    """The table was measured by the same code: one point measured again lands on it (the code may have moved
    since, within the run-to-run spread of the statistic)."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tools.measure_error_bands import measure, target_scene
    s = ss.make_sensor("d415")
    m = measure(s.capture(target_scene(1.0, 0.0, "concrete"), seed=error_table()["seeds"][0]), 0.2)
    ref = s.expected_error(1.0)
    assert m["sigma_m"] == pytest.approx(ref["sigma_m"], rel=0.2)
    assert abs(m["bias_m"] - ref["bias_m"]) < 0.5 * ref["sigma_m"] + 1e-4
    assert np.isfinite(m["valid_fraction"])
