"""Streams (Sensor.capture_stream): the device's frame-to-frame processing carried across captures."""
import numpy as np
import pytest

import simsensors as ss
from conftest import flat_board


def _d415(**kw):
    return ss.make_sensor("d415", width=640, height=360, num_disparities=64, **kw)


def _d415_small(**kw):
    """A quarter of ``_d415``'s pixels (the size test_dataset_cli's stream uses), for the tests whose property is
    exact (frames equal bit for bit, state objects kept or redrawn) and so does not depend on the image size."""
    return ss.make_sensor("d415", width=320, height=180, num_disparities=32, **kw)


def _err(frame):
    m = frame.truth.instance_id == 1
    H, W = m.shape
    c = np.zeros_like(m)
    c[H // 4:3 * H // 4, W // 4:3 * W // 4] = True
    e = (frame.depth_m - frame.truth.depth_m)[m & c]
    return e[np.isfinite(e)]


@pytest.fixture(scope="module")
def board():
    return flat_board(0.6, "matte_white")


def test_stream_without_state_equals_independent_captures(board):
    """Sensors with no frame-to-frame state, and a moving D415 with its temporal filter off (a new pose
    draws a new speckle), stream exactly the frames that independent captures with seeds seed + i give."""
    poses = []
    for k in range(3):
        T = board.T_world_cam.copy()
        T[0, 3] += 0.007 * k
        poses.append(T)
    # bit-for-bit equality of the two code paths: independent of the image size, so the small D415
    for sensor in (ss.make_sensor("ideal", width=160, height=120), _d415_small(temporal_filter=False)):
        streamed = list(sensor.capture_stream(board, poses, seed=5))
        for i, f in enumerate(streamed):
            single = sensor.capture(board, seed=5 + i, pose=poses[i])
            assert f.seed == 5 + i
            np.testing.assert_array_equal(f.depth_m, single.depth_m)


def test_d415_temporal_filter_runs_across_a_stream(board):
    """On a static scene the temporal filter (alpha 0.4) averages the stream: by the fourth frame the depth
    noise is clearly below a single frame's (seen: 0.49 -> 0.35 mm; independent frames would reach
    variance x alpha / (2 - alpha) = 0.25 in steady state, but the speckle is the same in every frame of a
    static stream, so only the imager and render noise average out). The first frame of a stream is the
    single capture."""
    T = board.T_world_cam
    sensor = _d415()
    frames = list(sensor.capture_stream(board, [T] * 4, seed=0))
    singles = [sensor.capture(board, seed=s) for s in range(4)]        # seed 0 also the first-frame check
    np.testing.assert_array_equal(frames[0].depth_m, singles[0].depth_m)
    single = [np.std(_err(f)) for f in singles]
    streamed = np.std(_err(frames[-1]))
    assert streamed < 0.8 * np.mean(single), (streamed, single)
    # deterministic: the same stream again
    again = list(sensor.capture_stream(board, [T] * 4, seed=0))
    np.testing.assert_array_equal(again[-1].depth_m, frames[-1].depth_m)


def test_temporal_filter_does_not_blend_a_jump_beyond_delta(board):
    """A stream that jumps to another distance: the disparity change is far above the filter's delta
    (20 / 32 px), so the new frame is not pulled towards the old surface."""
    T = board.T_world_cam
    near = board
    far = flat_board(0.9, "matte_white")
    sensor = _d415()
    stream = {}
    sensor.capture(near, seed=0, pose=T, stream=stream)
    jumped = sensor.capture(far, seed=1, pose=T, stream=stream)
    fresh = sensor.capture(far, seed=1, pose=T)
    e_j, e_f = _err(jumped), _err(fresh)
    assert abs(np.median(e_j)) < 0.002 and abs(np.median(e_j) - np.median(e_f)) < 0.0005


def test_static_stream_keeps_its_speckle_and_a_moving_one_redraws_it(board):
    """The laser speckle belongs to the geometry: the same pose in a stream keeps it (so the temporal filter
    cannot average it away), a new pose draws a new one."""
    sensor = _d415_small()                  # the identity of the state's speckle: independent of the image size
    T = board.T_world_cam
    stream = {}
    sensor.capture(board, seed=0, pose=T, stream=stream)
    first = stream["speckle"][2][0]
    sensor.capture(board, seed=1, pose=T, stream=stream)
    assert stream["speckle"][2][0] is first
    T2 = T.copy()
    T2[0, 3] += 0.007
    sensor.capture(board, seed=2, pose=T2, stream=stream)
    assert not np.array_equal(stream["speckle"][2][0], first)


def test_depth_held_over_by_the_temporal_filter_is_flagged():
    """librealsense's persistence (valid in 2 of the last 4 frames) keeps the last value where a pixel turns
    invalid: after two frames of a large board, the pixels around a small board carry the old depth; they
    are flagged in images["temporal_held"], not passed off as measured."""
    big = flat_board(0.6, "matte_white")
    small = flat_board(0.6, "matte_white", size=(0.3, 0.2))
    sensor = _d415()
    stream = {}
    T = big.T_world_cam
    f1 = sensor.capture(big, seed=0, pose=T, stream=stream)
    assert "temporal_held" not in f1.images
    sensor.capture(big, seed=1, pose=T, stream=stream)
    f3 = sensor.capture(small, seed=2, pose=T, stream=stream)
    held = f3.images["temporal_held"]
    off_board = f3.truth.instance_id != 1
    assert held.sum() > 1000
    assert np.mean(off_board[held]) > 0.99
    np.testing.assert_allclose(np.nanmedian(f3.depth_m[held]), 0.6, atol=0.005)
