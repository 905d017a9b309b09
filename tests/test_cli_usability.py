"""Small usability items of issue 29: "did you mean" for mistyped scene names, scene keys, sensor parameters and
presets; elapsed time and ETA on the progress lines; `simsensors sensors NAME` / `--params` listing each
parameter's value, unit, rule and description."""
from __future__ import annotations

import dataclasses
import re
import types

import pytest

import simsensors as ss
import simsensors.cli as cli
from simsensors.cli import main
from simsensors.scene import SceneError
from simsensors.scene.errors import close_match, did_you_mean, with_suggestions
from simsensors.scene.fields import Table
from simsensors.sensors.base import count, field_comments, param_listing, param_unit, positive


def _scene_error(text: str) -> str:
    with pytest.raises(SceneError) as ei:
        ss.scene_from_toml('name = "t"\n' + text, source="bad.toml")
    return str(ei.value)


SPHERE = 'kind = "sphere"\nradius_m = 0.1\n'


# -- 1. did you mean -------------------------------------------------------------------------------------------
def test_the_one_helper_suggests_the_closest_choice_or_nothing():
    assert close_match("board_dem", ["board_demo", "pedal"]) == "board_demo"
    assert close_match("xyz", ["board_demo", "pedal"]) is None
    assert did_you_mean("d451", ["ideal", "d415"]) == " (did you mean 'd415'?)"
    assert did_you_mean("kinect", ["ideal", "d415"]) == ""
    assert did_you_mean("a/bord.toml", ["board.toml", "x.toml"], by=lambda n: n.split("/")[-1]) == \
        " (did you mean 'board.toml'?)"
    assert with_suggestions(["nosie", "zzz"], ["noise", "gain"]) == "nosie (did you mean 'noise'?), zzz"


def test_a_mistyped_scene_name_gets_a_suggestion(tmp_path, capsys):
    with pytest.raises(SceneError, match=r"no such scene .*\(did you mean 'board_demo'\?\)"):
        ss.load_scene("board_dem")
    with pytest.raises(SceneError) as ei:
        ss.load_scene("nothing_like_any_scene_at_all")
    assert "did you mean" not in str(ei.value)
    (tmp_path / "my_board.toml").write_text('name = "b"\n')
    with pytest.raises(SceneError, match=r"file not found \(did you mean 'my_board.toml'\?\)"):
        ss.load_scene(tmp_path / "my_bord.toml")
    # the command line: one line, exit 2, nothing written
    assert main(["render", "board_dem", "--sensor", "ideal", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "did you mean 'board_demo'?" in err[0]
    assert not (tmp_path / "x").exists()
    assert main(["demo", "--scene", "board_dem", "--out", str(tmp_path / "d")]) == 2
    assert "did you mean 'board_demo'?" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_an_unknown_scene_key_names_the_key_it_probably_meant():
    msg = _scene_error("[[objects]]\n" + SPHERE + "position_m = [0, 0, 1]\nrotaton_deg = [0, 0, 0]\n")
    assert msg == ("bad.toml: objects[0] (kind 'sphere'): field 'rotaton_deg': unknown field(s): rotaton_deg "
                   "(did you mean 'rotation_deg'?)")
    assert "(did you mean 'position_m'?)" in _scene_error("[camera]\npositon_m = [0, 0, 0]\n")
    assert "(did you mean 'name'?)" in _scene_error("nme = 'x'\n")
    # a key close to nothing is still refused, without a guess
    msg = _scene_error("[[objects]]\n" + SPHERE + "position_m = [0, 0, 1]\ncolour = 'red'\n")
    assert "unknown field(s): colour" in msg and "did you mean" not in msg


def test_a_missing_required_key_names_the_typo_beside_it():
    msg = _scene_error("[[objects]]\n" + SPHERE + "positon_m = [0, 0, 1]\n")
    assert msg == ("bad.toml: objects[0] (kind 'sphere'): field 'position_m': missing required field "
                   "(found 'positon_m': a typo?)")
    assert "field 'centre_m': missing required field (found 'center_m': a typo?)" in _scene_error(
        "[trajectory]\nkind = 'arc'\ncenter_m = [0, 0, 1]\nradius_m = 0.5\nn_poses = 3\n")
    assert "field 'kind': missing required field (found 'knd': a typo?)" in _scene_error(
        "[[objects]]\nknd = 'sphere'\nradius_m = 0.1\nposition_m = [0, 0, 1]\n")
    # nothing close: the message as before
    msg = _scene_error("[[objects]]\nkind = 'sphere'\nposition_m = [0, 0, 1]\n")
    assert msg.endswith("field 'radius_m': missing required field")


def test_a_key_the_kind_takes_is_never_called_a_typo_of_a_missing_one():
    t = Table({"radius_mm": 3.0}, "x.toml", "objects[0]")
    with pytest.raises(SceneError) as ei:
        t.number("radius_m")
    assert "(found 'radius_mm': a typo?)" in str(ei.value)
    t = Table({"radius_mm": 3.0}, "x.toml", "objects[0]")
    t.fields = frozenset({"radius_m", "radius_mm"})          # a kind that takes both
    with pytest.raises(SceneError) as ei:
        t.number("radius_m")
    assert str(ei.value).endswith("field 'radius_m': missing required field")


def test_a_mistyped_kind_or_material_value_gets_a_suggestion():
    assert "unknown value 'sphre' (did you mean 'sphere'?); expected one of:" in _scene_error(
        "[[objects]]\nkind = 'sphre'\nradius_m = 0.1\nposition_m = [0, 0, 1]\n")
    assert "unknown value 'mate_white' (did you mean 'matte_white'?)" in _scene_error(
        "[[objects]]\n" + SPHERE + "position_m = [0, 0, 1]\nmaterial = 'mate_white'\n")
    assert "(did you mean 'point'?)" in _scene_error("[[lights]]\nkind = 'piont'\n")


def test_mistyped_sensor_parameters_and_presets_get_a_suggestion(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) speckle_contrst \(did you mean "
                                         r"'speckle_contrast'\?\); valid: "):
        ss.make_sensor("d415", speckle_contrst=0.1)
    with pytest.raises(ValueError) as ei:
        ss.make_sensor("ideal", zzzz=1)
    assert "unknown parameter(s) zzzz; valid:" in str(ei.value)
    with pytest.raises(ValueError, match=r"has no preset 'high_acuracy' \(did you mean 'high_accuracy'\?\)"):
        ss.make_sensor("d415", preset="high_acuracy")
    assert main(["render", "board_demo", "--sensor", "ideal", "--param", "widht=8", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "widht (did you mean 'width'?)" in err[0]
    assert not (tmp_path / "x").exists()


# -- 2. elapsed time and ETA -----------------------------------------------------------------------------------
def test_durations_read_in_seconds_minutes_and_hours():
    assert [cli._duration(s) for s in (0.04, 6.14, 59.9, 125.0, 3600.0, 3725.0)] == \
        ["0.0 s", "6.1 s", "59.9 s", "2 min 05 s", "1 h 00 min", "1 h 02 min"]


def test_progress_lines_give_elapsed_time_and_an_eta_from_the_frames_after_the_first(monkeypatch, tmp_path, capsys):
    """A fake clock: the first frame takes 5 s (loading, compiling), each further one 2 s; the ETA goes by those."""
    clock = {"t": 100.0}
    monkeypatch.setattr(cli, "time", types.SimpleNamespace(perf_counter=lambda: clock["t"]))

    def fake_write(scene, sensor, out, frames, progress, **kw):
        for i, step in enumerate([5.0, 2.0, 2.0, 2.0]):
            clock["t"] += step
            progress(i, frames, {"valid_pct": 50.0})
        return {"written": 4, "skipped": 0, "out": str(out)}

    monkeypatch.setattr(cli, "write_dataset", fake_write)
    assert main(["render", "board_demo", "--sensor", "ideal", "--param", "width=8", "--param", "height=6",
                 "--frames", "4", "--out", str(tmp_path / "x")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:4] == ["frame 1/4: valid 50.0 %; elapsed 5.0 s, ETA 15.0 s",
                         "frame 2/4: valid 50.0 %; elapsed 7.0 s, ETA 4.0 s",
                         "frame 3/4: valid 50.0 %; elapsed 9.0 s, ETA 2.0 s",
                         "frame 4/4: valid 50.0 %; elapsed 11.0 s"]


def test_progress_of_a_real_render_and_of_its_resume(tmp_path, capsys):
    out = str(tmp_path / "ds")
    args = ["render", "board_demo", "--sensor", "ideal", "--param", "width=8", "--param", "height=6",
            "--frames", "2", "--out", out]
    assert main(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert re.fullmatch(r"frame 1/2: valid [\d.]+ %, rmse [\d.]+ mm; elapsed [\d.]+ s, ETA [\d.]+ s", lines[0])
    assert re.fullmatch(r"frame 2/2: valid [\d.]+ %, rmse [\d.]+ mm; elapsed [\d.]+ s", lines[1])
    assert main(args) == 0                                  # resumed: every frame already complete
    lines = capsys.readouterr().out.splitlines()
    assert re.fullmatch(r"frame 1/2: skipped \(already complete\); elapsed [\d.]+ s", lines[0])
    assert main([*args, "--quiet"]) == 0
    assert capsys.readouterr().out == ""


# -- 3. the parameter listing ----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class _ToyParams:
    # a block above a field is a note for readers of the code, not its description
    width: int = count(64)             # image width
    baseline_m: float = positive(0.05)  # distance between the two imagers, a long comment
                                        # that goes on below
    pattern_px_per_deg: float = positive(40.0)
    exposure_us: float = 100.0
    label: str = "toy"
    flip: bool = False


def test_units_come_from_the_rule_or_the_name_suffix_in_one_place():
    assert [param_unit(n) for n in ("baseline_m", "outlier_tolerance_mm", "fov_x_deg", "exposure_ms",
                                    "exposure_us", "full_well_e", "led_intensity_w_sr", "projector_power_w",
                                    "cw_freq_mhz", "psf_sigma_px", "width", "gain")] == \
        ["m", "mm", "deg", "ms", "us", "e-", "W/sr", "W", "MHz", "px", "", ""]
    assert param_unit("pattern_px_per_deg") == "px/deg" and param_unit("disparity_units_per_px") == "1/px"
    assert param_unit("subsurface_mu_s_prime_per_mm") == "1/mm"
    assert param_unit("window", ss.sensors.base.Rule(unit="px")) == "px"


def test_descriptions_are_the_fields_own_comments_and_nothing_else():
    c = field_comments(_ToyParams)
    assert c == {"width": "image width",
                 "baseline_m": "distance between the two imagers, a long comment that goes on below"}
    rows = {r["name"]: r for r in param_listing(_ToyParams, {"width": 32})}
    assert rows["width"] == {"name": "width", "value": 32, "unit": "", "rule": "must be at least 1",
                             "description": "image width"}
    assert rows["baseline_m"]["unit"] == "m" and rows["baseline_m"]["rule"] == "must be positive"
    assert rows["pattern_px_per_deg"]["description"] == ""
    assert rows["exposure_us"]["rule"] == "must be finite" and rows["exposure_us"]["unit"] == "us"
    assert rows["label"]["rule"] == "a string" and rows["flip"]["rule"] == "true or false"


def test_sensors_name_lists_its_parameters_with_value_unit_rule_and_description(capsys):
    assert main(["sensors", "d415"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("d415: Intel RealSense D415")
    n = len(dataclasses.fields(ss.make_sensor("d415").params))
    assert f"{n} parameters" in lines[1] and "'default' preset" in lines[1]
    assert lines[2].split() == ["name", "value", "unit", "rule", "description"]
    row = {ln.split()[0]: ln for ln in lines[3:3 + n]}
    assert len(row) == n
    assert row["baseline_m"].split()[:5] == ["baseline_m", "0.055", "m", "must", "be"]
    assert row["projector"].split()[:3] == ["projector", "true", "-"]
    assert row["projector"].endswith("laser on (librealsense default laser_state 1)")
    assert "px/deg" in row["pattern_px_per_deg"].split()
    assert row["uniqueness_ratio"].split()[1] == "10.0"     # the 'default' preset's value, as used without --preset
    presets = [ln.strip() for ln in lines[3 + n:]]
    assert presets[0].startswith("preset default (used without --preset): uniqueness_ratio=10.0")
    assert any(p.startswith("preset high_accuracy: uniqueness_ratio=19.91") for p in presets)


def test_sensors_params_lists_every_sensor_and_a_typo_gets_a_suggestion(capsys):
    assert main(["sensors", "--params"]) == 0
    out = capsys.readouterr().out
    heads = [ln.split(":")[0] for ln in out.splitlines() if ln and not ln.startswith(" ")]
    assert heads == ss.list_sensors()
    assert main(["sensors"]) == 0                              # the short listing as before
    assert capsys.readouterr().out.splitlines()[0].startswith("ideal ")
    assert main(["sensors", "d451"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "did you mean 'd415'?" in err[0]
