import numpy as np
import pytest

import simsensors as ss


def test_list_and_make_sensor_errors():
    assert ss.list_sensors()[0] == "ideal"
    with pytest.raises(ValueError, match="unknown sensor 'nope'; available: ideal"):
        ss.make_sensor("nope")
    with pytest.raises(ValueError, match="unknown parameter"):
        ss.make_sensor("ideal", widht=10)
    with pytest.raises(ValueError, match="no preset"):
        ss.make_sensor("ideal", preset="fast")


def test_parameter_of_the_wrong_type_is_refused_by_every_sensor():
    """A string "false" for a bool parameter used to be truthy and left the feature on without a word."""
    import dataclasses

    checked = 0
    for name in ss.list_sensors():
        cls = ss.sensors.sensor_class(name)
        for f in dataclasses.fields(cls.Params):
            d = f.default
            if isinstance(d, bool):
                wrong = "false"
            elif isinstance(d, int):
                wrong = d + 0.5
            elif isinstance(d, float):
                wrong = "1.0"
            else:
                continue
            with pytest.raises(ValueError, match=f"{name}.*wrong type.*{f.name}="):
                ss.make_sensor(name, **{f.name: wrong})
            checked += 1
        # the right types still pass (an int where a float is expected too)
        floats = [f.name for f in dataclasses.fields(cls.Params) if type(f.default) is float]
        if floats:
            ss.make_sensor(name, **{floats[0]: 1})
    assert checked > 50
    # None where the annotation allows it (``fx: float | None``: intrinsics from the field of view)
    assert ss.make_sensor("pepper_xtion", fx=None, fy=None, cx=None, cy=None).params.fx is None
    with pytest.raises(ValueError, match="spp=None"):
        ss.make_sensor("d415", spp=None)


def test_ideal_measurement_equals_truth(ideal_frame):
    f = ideal_frame
    np.testing.assert_array_equal(f.depth_m, f.truth.depth_m)
    assert f.depth_m.dtype == np.float32 and f.invalid_reason.dtype == np.uint16
    assert f.truth.instance_id.dtype == np.int32
    assert f.T_world_cam.shape == (4, 4)
    assert f.intrinsics.K.shape == (3, 3)


def test_explicit_intrinsics_and_range_limits(demo_scene):
    s = ss.make_sensor("ideal", width=320, height=240, fx=262.5, fy=262.5, cx=159.75, cy=119.75,
                       max_range_m=0.9)
    f = s.capture(demo_scene)
    assert f.depth_m.shape == (240, 320)
    far = np.isfinite(f.truth.depth_m) & (f.truth.depth_m > 0.9)
    assert far.any() and np.isnan(f.depth_m[far]).all()
    assert (f.invalid_reason[far] & int(ss.Invalid.OUT_OF_RANGE)).all()


def test_points_and_open3d_and_pose(demo_scene, ideal_frame, tmp_path):
    f = ideal_frame
    p = f.points_m()
    assert p.shape == (np.isfinite(f.depth_m).sum(), 3)
    pc = f.to_open3d()
    assert len(pc.points) == len(p)
    # world points of a moved camera land on the same surface
    T = np.eye(4)
    T[:3, 3] = [0.02, 0.0, -0.1]
    f2 = ss.make_sensor("ideal", width=320, height=240).capture(demo_scene, pose=T)
    sph = f2.truth.instance_id == 2
    pw = f2.points_m("world", mask=sph)
    r = np.linalg.norm(pw - np.array([0.05, 0.02, 0.6]), axis=1)
    assert np.max(np.abs(r - 0.015)) < 1e-5
    import open3d as o3d
    for ext in ("ply", "pcd"):
        out = f.save_points(tmp_path / f"c.{ext}")
        back = o3d.io.read_point_cloud(str(out))
        assert len(back.points) == len(p)
    with pytest.raises(ValueError, match=".ply or .pcd"):
        f.save_points(tmp_path / "c.xyz")


def test_capture_deterministic(demo_scene):
    s = ss.make_sensor("ideal", width=160, height=120, rgb=True, rgb_spp=4)
    a, b = s.capture(demo_scene, seed=3), s.capture(demo_scene, seed=3)
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    np.testing.assert_array_equal(a.images["rgb"], b.images["rgb"])
