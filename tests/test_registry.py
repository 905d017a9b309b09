"""Loud failures: a registered sensor or integrator whose module fails to import raises with that import error
when asked for, is left out of the lists of usable ones, and its status says why."""
from __future__ import annotations

import numpy as np
import pytest

import simsensors as ss
import simsensors.render as R
import simsensors.sensors as S
from simsensors.render import integrators as I
from simsensors.scene.camera import Intrinsics

BOGUS = "simsensors_no_such_module_for_tests"


@pytest.fixture(autouse=True)
def registries(monkeypatch):
    """Each test registers into copies of the registries, dropped afterwards."""
    monkeypatch.setattr(S, "_REGISTRY", dict(S._REGISTRY))
    monkeypatch.setattr(I, "_MODULES", dict(I._MODULES))
    monkeypatch.setattr(I, "_BUILDERS", dict(I._BUILDERS))


@pytest.fixture
def plugin_dir(tmp_path, monkeypatch):
    """A folder on sys.path for throwaway plugin modules."""
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_list_sensors_gives_the_usable_sensors_as_strings():
    names = ss.list_sensors()
    assert isinstance(names, list) and all(isinstance(n, str) for n in names)
    assert names[0] == "ideal" and names[1:] == sorted(names[1:])
    assert {"ideal", "basler_tof", "d415", "oak_d_lite", "xtion", "pepper_xtion", "monocular"} <= set(names)
    status = S.sensor_status()
    assert list(status) == names and all(why is None for why in status.values())


def test_a_sensor_whose_module_is_missing_raises_with_the_import_error(monkeypatch):
    monkeypatch.setitem(S._REGISTRY, "bogus", f"{BOGUS}:Bogus")
    assert "bogus" not in ss.list_sensors()
    why = S.sensor_status()["bogus"]
    assert BOGUS in why and "ModuleNotFoundError" in why
    with pytest.raises(S.SensorUnavailableError, match=f"sensor 'bogus'.*{BOGUS}") as info:
        ss.make_sensor("bogus")
    assert isinstance(info.value, ImportError)
    assert isinstance(info.value.__cause__, ModuleNotFoundError) and info.value.__cause__.name == BOGUS
    with pytest.raises(S.SensorUnavailableError, match=BOGUS):
        S.sensor_class("bogus")
    # a name nobody registered stays a ValueError listing the usable ones
    with pytest.raises(ValueError, match="unknown sensor 'nope'; available: ideal"):
        ss.make_sensor("nope")


def test_a_sensor_module_that_fails_while_importing_or_lacks_the_class(plugin_dir, monkeypatch):
    (plugin_dir / "ss_broken_sensor.py").write_text("import math\nraise RuntimeError('calibration file missing')\n")
    (plugin_dir / "ss_empty_sensor.py").write_text("X = 1\n")
    (plugin_dir / "ss_good_sensor.py").write_text(
        "from simsensors.sensors.ideal import IdealSensor\n\nclass Good(IdealSensor):\n    name = 'good'\n")
    monkeypatch.setitem(S._REGISTRY, "broken", "ss_broken_sensor:Broken")
    monkeypatch.setitem(S._REGISTRY, "empty", "ss_empty_sensor:Empty")
    S.register_sensor("good", "ss_good_sensor:Good")
    status = S.sensor_status()
    assert "RuntimeError: calibration file missing" in status["broken"]
    assert "has no Sensor class 'Empty'" in status["empty"]
    assert status["good"] is None and "good" in ss.list_sensors()
    assert {"broken", "empty"}.isdisjoint(ss.list_sensors())
    with pytest.raises(S.SensorUnavailableError, match="ss_broken_sensor.*calibration file missing") as info:
        ss.make_sensor("broken")
    assert isinstance(info.value.__cause__, RuntimeError)
    with pytest.raises(S.SensorUnavailableError, match="Empty"):
        ss.make_sensor("empty")
    assert ss.make_sensor("good", width=8, height=6).name == "good"
    with pytest.raises(ValueError, match="module:Class"):
        S.register_sensor("x", "no_colon")


def test_list_integrators_and_their_status():
    names = R.list_integrators()
    assert isinstance(names, list) and {"direct", "path", "tof"} <= set(names)
    assert all(why is None for why in R.integrator_status().values())
    assert callable(R.get_integrator("tof"))
    with pytest.raises(ValueError, match="unknown integrator 'nope'"):
        R.get_integrator("nope")


def test_an_integrator_whose_module_is_missing_raises_with_the_import_error(monkeypatch):
    monkeypatch.setitem(I._MODULES, "bogus", BOGUS)
    assert "bogus" not in R.list_integrators()
    why = R.integrator_status()["bogus"]
    assert BOGUS in why and "ModuleNotFoundError" in why
    with pytest.raises(R.IntegratorUnavailableError, match=f"integrator 'bogus'.*{BOGUS}") as info:
        R.get_integrator("bogus")
    assert isinstance(info.value.__cause__, ModuleNotFoundError) and info.value.__cause__.name == BOGUS
    # asked for by a sensor: at construction, with the import error (not turned into "unknown integrator")
    with pytest.raises(R.IntegratorUnavailableError, match=BOGUS):
        ss.make_sensor("oak_d_lite", integrator="bogus")
    # and by a render request
    K = Intrinsics.from_fov(8, 6, 60.0)
    req = R.RenderRequest(ss.load_scene("board_demo"), (R.Imager("v", K, np.eye(4), channels=("radiance",), spp=1,
                                                                 integrator="bogus"),), seed=0)
    with pytest.raises(R.IntegratorUnavailableError, match=BOGUS):
        R.render(req)


def test_a_plugin_module_that_imports_but_registers_nothing(plugin_dir, monkeypatch):
    (plugin_dir / "ss_silent_plugin.py").write_text("X = 1\n")
    (plugin_dir / "ss_good_plugin.py").write_text(
        "from simsensors.render import register_integrator\n\n@register_integrator('ss_good')\n"
        "def build(mi, imager, request):\n    raise NotImplementedError\n")
    monkeypatch.setitem(I._MODULES, "ss_silent", "ss_silent_plugin")
    R.declare_integrator("ss_good", "ss_good_plugin")
    assert "did not register it" in R.integrator_status()["ss_silent"]
    with pytest.raises(R.IntegratorUnavailableError, match="ss_silent_plugin"):
        R.get_integrator("ss_silent")
    assert R.get_integrator("ss_good").__module__ == "ss_good_plugin"
    assert "ss_good" in R.list_integrators()


def test_cli_sensors_lists_an_unavailable_sensor_with_its_import_error(monkeypatch, capsys):
    from simsensors.cli import main
    monkeypatch.setitem(S._REGISTRY, "bogus", f"{BOGUS}:Bogus")
    assert main(["sensors"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("ideal ")
    bogus = [ln for ln in lines if ln.startswith("bogus ")]
    assert len(bogus) == 1 and "unavailable" in bogus[0] and BOGUS in bogus[0] and "ModuleNotFoundError" in bogus[0]
