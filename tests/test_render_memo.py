"""render_memo: identical requests render once, copies go out, and the study's unit groups give the parts
that units run alone give."""
import json

import numpy as np

import simsensors as ss
from conftest import flat_board
from simsensors.render import mitsuba_backend, render_memo


def test_identical_requests_render_once_and_get_copies(monkeypatch):
    calls = []
    real = mitsuba_backend.render
    monkeypatch.setattr(mitsuba_backend, "render", lambda req: calls.append(req.seed) or real(req))
    scene = flat_board(0.8, "matte_white")
    sensor = ss.make_sensor("ideal", width=64, height=48)
    ref = sensor.capture(scene, seed=0)
    assert len(calls) == 1
    with render_memo():
        a = sensor.capture(scene, seed=0)
        a.truth.depth_m[:] = -1.0                     # a caller modifying its frame does not touch the memo
        b = sensor.capture(scene, seed=0)
        sensor.capture(scene, seed=1)                 # another seed: rendered
        d = sensor.capture(flat_board(0.9, "matte_white"), seed=0)   # other content: rendered
    assert calls == [0, 0, 1, 0]
    np.testing.assert_array_equal(b.truth.depth_m, ref.truth.depth_m)
    np.testing.assert_array_equal(b.depth_m, ref.depth_m)
    assert not np.array_equal(d.truth.depth_m, ref.truth.depth_m)
    sensor.capture(scene, seed=0)                     # outside the block: rendered again
    assert len(calls) == 5


def _alone_then_grouped(tmp_path, monkeypatch, units, cfg):
    """Run ``units`` one by one into ``tmp_path/alone``, then as a group into ``tmp_path/grouped``,
    counting backend renders. Returns (alone dir, grouped dir, renders alone, renders grouped, group wall s)."""
    import time
    from simsensors.studies.thesis import run as S
    alone, grouped = tmp_path / "alone", tmp_path / "grouped"
    alone.mkdir()
    grouped.mkdir()
    calls = []
    real = mitsuba_backend.render
    monkeypatch.setattr(mitsuba_backend, "render", lambda req: calls.append(req.seed) or real(req))
    for u in units:
        S.run_unit(u, cfg, alone)
    n_alone = len(calls)
    t0 = time.perf_counter()
    S.run_unit_group(units, cfg, grouped)
    return alone, grouped, n_alone, len(calls) - n_alone, time.perf_counter() - t0


def test_presets_grouped_on_one_render_give_the_parts_of_units_run_alone(tmp_path, monkeypatch):
    """D415 presets differ only in the processing: the group renders the board once and every preset's
    part (rows) is the one the unit run alone writes."""
    from test_study import tiny_scenes
    from simsensors.studies.thesis import run as S
    small = {"width": 320, "height": 180, "num_disparities": 64}
    cfg = S.StudyConfig(sensor_params={"d415": small}, figures=False,
                        presets={"d415": ["high_accuracy", "high_density"]})
    scenes = [s for s in tiny_scenes(pedal=False) if s["name"] == "tiny_board"]
    units, _, _ = S.plan_units(["d415"], cfg, scenes=scenes)
    assert len(units) == 2 and len({u.scene_name for u in units}) == 1
    alone, grouped, n_alone, n_group, _ = _alone_then_grouped(tmp_path, monkeypatch, units, cfg)
    assert n_alone == 2 and n_group == 1                  # one capture per unit; the group renders once
    for u in units:
        ra = json.loads((alone / f"{u.key}.json").read_text())["rows"]
        rg = json.loads((grouped / f"{u.key}.json").read_text())["rows"]
        assert ra and ra == rg
    assert [len(g) for g in S._unit_groups(units)] == [2]


def test_pedal_presets_captured_in_lockstep_render_each_frame_once(tmp_path, monkeypatch):
    """The pedal units of two D415 presets run as a group: every frame of the trajectory is rendered once
    (not once per preset) and each preset's rows are those of the unit run alone (the pipelines' run
    times aside)."""
    from test_study import tiny_scenes
    from simsensors.studies.thesis import run as S
    small = {"width": 320, "height": 180, "num_disparities": 64}
    cfg = S.StudyConfig(sensor_params={"d415": small}, figures=False, pedal_frames=3,
                        presets={"d415": ["high_accuracy", "high_density"]}, pipelines=("thesis", "true_poses"))
    scenes = [s for s in tiny_scenes(pedal=True) if "pedal" in s["name"]]
    units, _, _ = S.plan_units(["d415"], cfg, scenes=scenes)
    units = [u for u in units if u.experiment == "pedal"]
    assert len(units) == 2 and len({u.scene_name for u in units}) == 1
    alone, grouped, n_alone, n_group, group_wall_s = _alone_then_grouped(tmp_path, monkeypatch, units, cfg)
    assert n_alone == 2 * 3
    assert n_group == 3                                   # each frame once for both presets
    assert not S._PRECAPTURED and not S._PRECAPTURE_COST  # nothing left behind
    # the group's time, lockstep capture included, is accounted for in its parts
    parts = [json.loads((grouped / f"{u.key}.json").read_text()) for u in units]
    assert sum(p["elapsed_s"] for p in parts) >= 0.95 * group_wall_s

    def rows(d, u):
        return [r for r in json.loads((d / f"{u.key}.json").read_text())["rows"] if r["metric"] != "pipeline_time"]
    for u in units:
        ra, rg = rows(alone, u), rows(grouped, u)
        assert ra and len(ra) == len(rg)
        for a, g in zip(ra, rg):
            # Open3D's ICP reduces over threads, so E_m_sampled differs between runs in the 14th digit
            # (seen 2.5913595380072385 against ...227); everything else is equal bit for bit
            va, vg = a.pop("value"), g.pop("value")
            assert a == g
            assert va == vg or abs(va - vg) <= 1e-9 * abs(va), (a["metric"], va, vg)
    assert [len(g) for g in S._unit_groups(units)] == [2]


def test_a_failing_pedal_capture_in_a_group_is_recorded_for_that_unit_only(tmp_path, monkeypatch):
    from test_study import tiny_scenes
    from simsensors.studies.thesis import run as S
    small = {"width": 160, "height": 90, "num_disparities": 32}
    cfg = S.StudyConfig(sensor_params={"d415": small}, figures=False, pedal_frames=2,
                        presets={"d415": ["high_accuracy", "high_density"]}, pipelines=("true_poses",))
    scenes = [s for s in tiny_scenes(pedal=True) if "pedal" in s["name"]]
    units = [u for u in S.plan_units(["d415"], cfg, scenes=scenes)[0] if u.experiment == "pedal"]
    real = S._pedal_capture

    def broken(unit, *a, **k):                           # a generator that fails at its first frame
        if unit.preset == "high_density":
            raise RuntimeError("imager unplugged")
        return (yield from real(unit, *a, **k))
    monkeypatch.setattr(S, "_pedal_capture", broken)
    out = {r["key"]: r for r in S.run_unit_group(units, cfg, tmp_path)}
    status = {u.preset: out[u.key]["status"] for u in units}
    assert status == {"high_accuracy": "ok", "high_density": "error"}
    assert "imager unplugged" in out[[u for u in units if u.preset == "high_density"][0].key]["reason"]
    assert not S._PRECAPTURED
