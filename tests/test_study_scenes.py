"""Every experiment scene of both studies: generated from one study definition, loadable by name, placed as
the experiments were, and renderable."""
import json
import re

import numpy as np
import pytest

import simsensors as ss
from simsensors.scene import studies

META_KEYS = {"study", "experiment", "artefact", "material", "distance_mm", "angle_deg", "pocket", "sphere_set"}
PATTERNS = {
    "spheres": (r"thesis_spheres_(iron|iron_aluminium|wood)_(500|600|700|800)mm", 12),
    "board": (r"thesis_board_wood_(500|1000|1500|2000|2500|3000)mm_(0|30|60)deg", 18),
    "wall": (r"thesis_wall_concrete_(500|1000|1500|2000|2500|3000)mm_(0|30|60)deg", 18),
    "cuboid": (r"thesis_cuboid_(10x10|10x20|10x30|20x10|20x20|20x30)_(500|600|700|800)mm", 24),
    "pedal": (r"thesis_pedal_multiview", 1),
    "whiteboard": (r"pepper_whiteboard_(1\.0|1\.5|2\.0|2\.5|3\.0|3\.5)m", 6),
}


@pytest.fixture(scope="module")
def all_scenes():
    return {n: ss.load_scene(n) for n in studies.generated_scenes()}


def test_names_counts_and_listing():
    names = list(studies.generated_scenes())
    assert len(names) == len(set(names)) == sum(n for _, n in PATTERNS.values()) == 79
    listed = set(ss.list_scenes())
    assert set(names) <= listed
    for exp, (pat, count) in PATTERNS.items():
        assert sum(bool(re.fullmatch(pat, n)) for n in names) == count, exp
    assert len(studies.scene_names("thesis", "cuboid")) == 24 and len(studies.scene_names("pepper")) == 6


def test_every_scene_loads_with_meta_and_json_truth(all_scenes):
    for name, s in all_scenes.items():
        assert s.name == name and s.source == f"builtin:{name}"
        assert META_KEYS <= set(s.meta), name
        json.dumps(s.meta)
        json.dumps(s.truth)
        target = s.objects[0]
        assert target.kind == {"sphere_holder": "sphere_holder", "cutout_cuboid": "cutout_cuboid",
                               "pedal": "pedal"}.get(s.meta["artefact"], "board"), name
        assert target.instance_id == 1
        # room light: ambient plus an LED area panel with little NIR
        kinds = sorted(l.kind for l in s.lights)
        assert kinds == ["area", "constant"] and all(l.nir_fraction <= 0.05 for l in s.lights)
        assert bool(s.trajectory) == (s.meta["experiment"] == "pedal")


def test_planar_targets_are_placed_by_distance_and_incidence(all_scenes):
    for name, s in all_scenes.items():
        if s.meta["experiment"] not in ("board", "wall", "whiteboard"):
            continue
        tr = s.objects[0].truth
        d = s.meta["distance_mm"] / 1000.0
        a = np.deg2rad(s.meta["angle_deg"])
        np.testing.assert_allclose(tr["front_centre_m"], [0.0, 0.0, d], atol=1e-12)
        n = np.array(tr["plane"]["normal"])
        assert n @ np.array([0.0, 0.0, -1.0]) == pytest.approx(np.cos(a))   # incidence on the optical axis
        assert abs(n[1]) < 1e-12                                           # turned about the vertical axis
        assert tr["plane"]["offset_m"] == pytest.approx(n @ [0.0, 0.0, d])
        assert s.meta["roi"]["centre_m"] == pytest.approx([0.0, 0.0, d])
        mat = {"board": "wood", "wall": "concrete", "whiteboard": "whiteboard"}[s.meta["experiment"]]
        assert s.objects[0].material == s.meta["material"] == mat
        if s.meta["experiment"] == "board":
            assert s.objects[1].kind == "board_support" and tr["size_m"][:2] == [0.8, 0.6]


def test_table_top_artefacts_stand_on_the_test_bed(all_scenes):
    for name, s in all_scenes.items():
        exp = s.meta["experiment"]
        if exp not in ("spheres", "cuboid", "pedal"):
            continue
        d = s.meta["distance_mm"] / 1000.0
        if exp == "spheres":
            # the sphere distance runs from the holder top (the highest sphere's top) to the sensor
            # (simsensors/scene/studies.py)
            truth = s.objects[0].truth
            top = min(sp["centre_m"][2] - sp["radius_m"] for sp in truth["spheres"])
            assert top == pytest.approx(d, abs=1e-9)
            d = d + s.objects[0].top_height_m                                       # the base, on the bed
        base = s.objects[0].truth["base_plane"]
        assert base["normal"] == pytest.approx([0.0, 0.0, -1.0]) and base["offset_m"] == pytest.approx(-d)
        bed = next(o for o in s.objects if o.material == "testbed")
        assert bed.position_m[2] - bed.size_m[2] / 2 == pytest.approx(d)        # test-bed top at z = d
        if exp == "cuboid":
            w, l = s.meta["pocket_mm"]
            p = s.objects[0].truth["pocket"]
            assert (p["width_m"], p["length_m"], p["depth_m"]) == pytest.approx((w / 1e3, l / 1e3, 0.010))
            assert s.meta["pocket"] == f"{w}x{l}"
        if exp == "spheres":
            assert s.objects[0].truth["sphere_set"] == s.meta["sphere_set"]


def test_pedal_trajectory_is_an_arc_at_half_a_metre(all_scenes):
    s = all_scenes["thesis_pedal_multiview"]
    T = np.array(s.trajectory)
    assert T.shape == (100, 4, 4)
    RtR = np.einsum("nij,nik->njk", T[:, :3, :3], T[:, :3, :3])
    np.testing.assert_allclose(RtR, np.broadcast_to(np.eye(3), (100, 3, 3)), atol=1e-12)
    centre = np.array([0.0, 0.0, 0.5 - 0.0155])
    r = np.linalg.norm(T[:, :3, 3] - centre, axis=1)
    np.testing.assert_allclose(r, 0.5, atol=1e-12)
    # every pose looks at the pedal, consecutive poses are close (ICP frame to frame without a guess)
    look = (centre - T[:, :3, 3]) / r[:, None]
    np.testing.assert_allclose(np.einsum("ni,ni->n", look, T[:, :3, 2]), 1.0, atol=1e-12)
    assert np.max(np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)) < 0.01
    assert s.truth["trajectory_T_world_cam"] == T.tolist()
    np.testing.assert_allclose(s.T_world_cam, T[50], atol=1e-9)


def test_a_few_scenes_of_each_experiment_render_at_low_resolution():
    cam = ss.make_sensor("ideal", width=80, height=60, fov_x_deg=65.0, rgb=True, rgb_spp=2)
    for name in ("thesis_spheres_wood_800mm", "thesis_board_wood_3000mm_60deg", "thesis_wall_concrete_500mm_30deg",
                 "thesis_cuboid_10x30_700mm", "thesis_pedal_multiview", "pepper_whiteboard_1.0m"):
        s = ss.load_scene(name)
        f = cam.capture(s, seed=0)
        assert (f.truth.instance_id == 1).sum() > 0, name
        assert np.isfinite(f.images["rgb"]).all() and f.images["rgb"].max() > 0, name


@pytest.mark.slow
def test_every_experiment_scene_renders():
    cam = ss.make_sensor("ideal", width=160, height=120, fov_x_deg=65.0, rgb=True, rgb_spp=4)
    for name in studies.generated_scenes():
        s = ss.load_scene(name)
        poses = [s.T_world_cam] + ([s.trajectory[0], s.trajectory[-1]] if s.trajectory else [])
        for T in poses:
            f = cam.capture(s, seed=0, pose=T)
            assert (f.truth.instance_id == 1).sum() > 0, name
            assert np.isfinite(f.depth_m).mean() > 0.5, name
            rgb = f.images["rgb"]
            assert np.isfinite(rgb).all() and rgb.mean() > 0, name
