"""Monocular (FCRN-class) behavioural model and real-model loaders."""
from __future__ import annotations

import math

import numpy as np
import pytest

import simsensors as ss
from simsensors.metrology import fit_plane_lsq
from simsensors.sensors.monocular import (Monocular, MonocularParams, load_tiny_model, nyu_like_metrics,
                                          save_tiny_model)
from simsensors.sensors.monocular import _conv2d_same

SMALL = dict(width=160, height=120, fx=131.25, fy=131.25, cx=79.5, cy=59.5, rgb_spp=2)
QUIET = dict(lowfreq_sigma=0.0, texture_gain=0.0, trail_strength=0.0, log_scale_sigma=0.0,
             scale_compression=1.0, offset_sigma_m=0.0)


def board_scene(d=2.0):
    return ss.scene_from_toml(f"""
name = "mono_board_{d}"
[[objects]]
kind = "board"
size_m = [1.2, 0.9, 0.02]
position_m = [0.0, 0.0, {d + 0.01}]
material = "matte_white"
[[objects]]
kind = "box"
size_m = [10.0, 4.0, 0.1]
position_m = [0.0, 0.0, {d + 1.0}]
material = "matte_grey"
""")


def plane_depth(W=160, H=120, f=131.25, z=2.0, tilt=0.3):
    u, v = np.meshgrid(np.arange(W) - (W - 1) / 2, np.arange(H) - (H - 1) / 2)
    # plane n.x = z with n = (sin t, 0, -cos t) seen along rays (u/f, v/f, 1): depth = z / (cos t - sin t u/f)
    return z / (math.cos(tilt) - math.sin(tilt) * u / f)


def test_configured_scale_error_on_a_rendered_board():
    s = ss.make_sensor("monocular", **SMALL, **QUIET, log_scale_mean=math.log(1.25))
    f = s.capture(board_scene(2.0), seed=0)
    assert np.isfinite(f.depth_m).all() and not f.invalid_reason.any()      # dense
    board = f.truth.instance_id == 1
    ratio = np.median(f.depth_m[board] / f.truth.depth_m[board])
    assert ratio == pytest.approx(1.25, rel=0.01)
    assert f.meta["scale"] == pytest.approx(1.25)
    assert f.images["rgb"].shape == (120, 160, 3)


def test_planar_regions_stay_planar_but_badly_scaled():
    from simsensors.geometry import backproject
    from simsensors.scene.camera import Intrinsics
    d = plane_depth()
    m = Monocular(**SMALL)
    rng = np.random.default_rng(1)
    rel_planarity, rel_scale = [], []
    K = Intrinsics(160, 120, 131.25, 131.25, 79.5, 59.5)
    pts_true = backproject(d, K)
    for _ in range(12):
        pred, info = m.error_model(d, None, rng)
        pts = backproject(pred, K)
        rel_planarity.append(fit_plane_lsq(pts).rmse_m / np.median(pred))
        rel_scale.append(abs(np.median(pred / d) - 1))
    assert fit_plane_lsq(pts_true).rmse_m < 1e-9
    assert np.median(rel_planarity) < 0.03           # planar to ~1-2 % of the distance
    assert np.median(rel_scale) > 2 * np.median(rel_planarity)    # the scale error dominates


def test_scale_regresses_towards_the_prior_depth():
    m = Monocular(**SMALL, log_scale_sigma=0.0, offset_sigma_m=0.0, lowfreq_sigma=0.0)
    rng = np.random.default_rng(0)
    near, _ = m.error_model(plane_depth(z=1.0, tilt=0.0), None, rng)
    far, _ = m.error_model(plane_depth(z=3.5, tilt=0.0), None, rng)
    assert np.median(near) / 1.0 > 1.3           # Bauer et al. 2019, table 2: +43 % at 1 m
    assert np.median(far) / 3.5 < 0.85           # and -22 % at 3.5 m


def test_trailing_artefact_from_foreground_edge_into_background():
    d = np.full((120, 160), 3.0)
    d[40:80, 40:80] = 1.0
    m = Monocular(**SMALL, **{**QUIET, "trail_strength": 0.5})     # trail 14 px at 640 = 3.5 px here
    pred, _ = m.error_model(d, None, np.random.default_rng(0))
    row = pred[60]
    # right of the square (background): pulled towards 1 m, recovering with distance from the edge
    assert row[81] < 2.6 and row[81] < row[84] < row[95]
    assert row[95] > 2.95
    assert abs(row[60] - 1.0) < 1e-6            # the foreground itself keeps its depth
    plain = Monocular(**SMALL, **{**QUIET, "output_size": (160, 120)})
    p2, _ = plain.error_model(d, None, np.random.default_rng(0))
    np.testing.assert_allclose(p2, d, rtol=1e-6)   # without trailing and blur: the truth


def test_nyu_like_metrics_match_the_published_fcrn_figures():
    m = nyu_like_metrics(n_images=60, seed=0, size=(80, 60))
    assert m["abs_rel"] == pytest.approx(0.127, abs=0.025)      # Laina et al. 2016 on NYU v2
    assert m["delta1"] == pytest.approx(0.811, abs=0.05)


def test_deterministic_per_seed_and_image():
    s = ss.make_sensor("monocular", **SMALL)
    sc = board_scene(2.0)
    a = s.capture(sc, seed=5)
    b = s.capture(sc, seed=5)
    c = s.capture(sc, seed=6)
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    assert a.meta["scale"] != c.meta["scale"]


def test_conv2d_same_matches_scipy():
    from scipy.signal import correlate2d
    rng = np.random.default_rng(0)
    x = rng.standard_normal((2, 7, 9)).astype(np.float32)
    w = rng.standard_normal((3, 2, 3, 3)).astype(np.float32)
    b = np.array([0.1, -0.2, 0.3], np.float32)
    y = _conv2d_same(x, w, b)
    for o in range(3):
        ref = sum(correlate2d(x[c], w[o, c], mode="same") for c in range(2)) + b[o]
        np.testing.assert_allclose(y[o], ref, rtol=1e-5, atol=1e-5)


def test_tiny_numpy_model_runs_as_the_estimator(tmp_path):
    # 2 layers: a 3x3 conv (zero weights) to 4 channels with ReLU, then 1x1 to depth; output = 2.0 m * 1.5
    w0 = np.zeros((4, 3, 3, 3), np.float32)
    b0 = np.array([1.0, 0.0, 0.5, 0.0], np.float32)
    w1 = np.array([1.0, 0.0, 2.0, 0.0], np.float32).reshape(1, 4, 1, 1)
    path = save_tiny_model(tmp_path / "tiny.npz", [(w0, b0, "relu"), (w1, np.zeros(1), "none")],
                           input_size=(32, 24), output_scale_m=1.5)
    model = load_tiny_model(path)
    assert model.input_size == (32, 24)
    f = ss.make_sensor("monocular", **SMALL, model_path=str(path)).capture(board_scene(2.0), seed=0)
    np.testing.assert_allclose(f.depth_m, 3.0, rtol=1e-6)
    assert f.meta["model"] == str(path)
    with pytest.raises(ValueError, match="not a"):
        np.savez(tmp_path / "bad.npz", x=np.zeros(2))
        load_tiny_model(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="model_path"):
        MonocularParams(model_path="model.pt")


def test_onnx_model_loader(tmp_path):
    onnx = pytest.importorskip("onnx", reason="onnx is not installed (optional: pip install onnx onnxruntime)")
    pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (optional: pip install onnxruntime)")
    from onnx import TensorProto, helper
    # depth = 2.5 m everywhere: ReduceMean over channels * 0 + 2.5
    x = helper.make_tensor_value_info("rgb", TensorProto.FLOAT, [1, 3, 24, 32])
    y = helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, 1, 24, 32])
    zero = helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0])
    c = helper.make_tensor("c", TensorProto.FLOAT, [], [2.5])
    nodes = [helper.make_node("ReduceMean", ["rgb"], ["m"], axes=[1], keepdims=1),
             helper.make_node("Mul", ["m", "zero"], ["z"]), helper.make_node("Add", ["z", "c"], ["depth"])]
    graph = helper.make_graph(nodes, "tiny", [x], [y], initializer=[zero, c])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    path = tmp_path / "tiny.onnx"
    onnx.save(model, str(path))
    f = ss.make_sensor("monocular", **SMALL, model_path=str(path)).capture(board_scene(2.0), seed=0)
    np.testing.assert_allclose(f.depth_m, 2.5, rtol=1e-6)
