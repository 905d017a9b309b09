"""Compiled census / SGM / WTA kernels (simsensors.sensors.sgm_kernels) and the denoiser's a-trous kernels
against the numpy oracles (tests/oracles): equal bit for bit on small random volumes."""
import os

import numpy as np
import pytest
from oracles import denoise_numpy, stereo_numpy as ref

from simsensors import _parallel
from simsensors.sensors import oak, sgm_kernels as K, stereo, stereo_core


def _volume(rng, D, H, W, hi=64):
    return rng.integers(0, hi, size=(D, H, W)).astype(np.int16)


def _hwd(C):
    """A plane-major (D, H, W) volume laid out pixel-major (H, W, D), contiguous."""
    return np.ascontiguousarray(np.asarray(C).transpose(1, 2, 0))


@pytest.mark.parametrize("threads", [1, 2, 3])
@pytest.mark.parametrize("D,H,W,P1,P2", [(16, 13, 17, 125, 250), (7, 9, 23, 8, 32), (1, 5, 6, 3, 9),
                                         (2, 4, 3, 0, 0), (24, 11, 10, 500, 1000), (12, 70, 67, 8, 96)])
def test_sgm_constant_penalties_equal_numpy(D, H, W, P1, P2, threads):
    C = _volume(np.random.default_rng(D * 100 + H), D, H, W)
    want = _hwd(ref.sgm_aggregate(C, P1, P2))
    np.testing.assert_array_equal(K.sgm_aggregate_hwd(_hwd(C), P1, P2, threads=threads), want)
    # the same through explicit (4, H, W) arrays
    A1, A2 = K.constant_penalties(H, W, P1, P2)
    np.testing.assert_array_equal(K.sgm_aggregate_hwd(_hwd(C), A1, A2, threads=threads), want)


@pytest.mark.parametrize("adaptive", [True, False])
@pytest.mark.parametrize("D,H,W", [(16, 13, 17), (9, 20, 8), (1, 3, 4), (12, 70, 41)])
def test_sgm_adaptive_penalties_equal_numpy(D, H, W, adaptive):
    rng = np.random.default_rng(7 + D + H)
    C = _volume(rng, D, H, W, hi=128)
    guide = rng.integers(0, 256, size=(H, W)).astype(np.uint8)
    guide[:, W // 2:] = guide[0, 0]                  # flat part: dI = 0 -> the largest penalties
    if adaptive:
        P1t, P2t = oak.penalty_tables(250, 500)
    else:
        P1t, P2t = np.full(256, 250, np.int16), np.full(256, 500, np.int16)
    want = _hwd(ref.sgm_aggregate(C, P1t, P2t, guide8=guide))
    P1, P2 = K.adaptive_penalties(guide, P1t, P2t)
    for threads in (1, 2):
        np.testing.assert_array_equal(K.sgm_aggregate_hwd(_hwd(C), P1, P2, threads=threads), want)


def test_sgm_int16_wrapping_equals_numpy():
    """Costs near the int16 limit: the path sums overflow and wrap in both implementations alike."""
    rng = np.random.default_rng(11)
    C = rng.integers(9000, 12000, size=(6, 7, 9)).astype(np.int16)
    want = ref.sgm_aggregate(C, 3000, 9000)
    assert want.min() < 0                            # it did overflow
    np.testing.assert_array_equal(K.sgm_aggregate_hwd(_hwd(C), 3000, 9000), _hwd(want))
    guide = rng.integers(0, 256, size=(7, 9)).astype(np.uint8)
    P1t, P2t = np.full(256, 3000, np.int16), (np.arange(256) * 100 + 2000).astype(np.int16)
    P1, P2 = K.adaptive_penalties(guide, P1t, P2t)
    np.testing.assert_array_equal(K.sgm_aggregate_hwd(_hwd(C), P1, P2),
                                  _hwd(ref.sgm_aggregate(C, P1t, P2t, guide8=guide)))


@pytest.mark.parametrize("window", [(7, 9), (5, 5), (3, 3)])
def test_census_transforms_equal_numpy(window):
    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, size=(19, 23)).astype(np.uint8)
    img[5:9, 4:12] = 77                              # ties with the centre / mean
    assert np.array_equal(stereo_core.census_transform(img, window), ref.census_transform(img, window))
    assert np.array_equal(oak.census_mean(img, window), ref.census_mean(img, window))


@pytest.mark.parametrize("D,d0", [(12, 0), (8, 3), (30, 0), (6, -2), (9, 20)])
def test_census_cost_volume_equals_numpy(D, d0):
    rng = np.random.default_rng(D)
    H, W = 9, 25
    img_l = rng.integers(0, 256, size=(H, W)).astype(np.uint8)
    img_r = np.roll(img_l, -3, axis=1)
    img_r[::2] = rng.integers(0, 256, size=img_r[::2].shape)
    cl, cr = ref.census_transform(img_l), ref.census_transform(img_r)
    np.testing.assert_array_equal(K.census_cost_volume_hwd(cl, cr, D, d0, 62), _hwd(ref.cost_volume(cl, cr, D, d0, 62)))
    if d0 == 0 and D <= W:                          # (the DepthAI oracle's loop needs D <= W)
        np.testing.assert_array_equal(K.census_cost_volume_hwd(cl, cr, D, 0, 63, depthai=True),
                                      _hwd(ref.cost_volume_depthai(cl, cr, D)))


def _random_aggregated(rng, D, H, W, d0=0):
    """Aggregated-looking costs with many ties, invalidated left columns as the matchers do."""
    S = rng.integers(0, 12, size=(D, H, W)).astype(np.int16) * 7
    S[:, rng.random((H, W)) < 0.1] = ref.INVALID_COST             # pixels without any candidate
    return ref.invalidate_outside(S, d0)


@pytest.mark.parametrize("uniqueness", [0.0, 10.0, 35.5, np.float64(15.0)])
@pytest.mark.parametrize("D,d0", [(10, 0), (6, 2), (1, 0), (2, 0), (16, 0), (5, 12)])
def test_wta_equals_numpy(D, d0, uniqueness):
    rng = np.random.default_rng(D + 17 * d0)
    S = _random_aggregated(rng, D, 11, 14, d0)
    left, right = K.wta_hwd(_hwd(S), uniqueness, d0)
    want = ref.wta(S, uniqueness, d0)
    assert left.dtype == want.dtype
    np.testing.assert_array_equal(left, want, strict=True)
    np.testing.assert_array_equal(right, ref.wta(ref.right_volume(S, d0), 0.0, d0), strict=True)
    assert K.wta_hwd(_hwd(S), uniqueness, d0, right=False)[1] is None


def test_wta_pair_equals_numpy_and_exercises_both_tests():
    S = _random_aggregated(np.random.default_rng(3), 16, 12, 20)
    for a, b in zip(K.wta_hwd(_hwd(S), 0.0, 0), ref.wta_pair(S)):
        np.testing.assert_array_equal(a, b, strict=True)
    dl, dr = K.wta_hwd(_hwd(S), 10.0, 0)
    assert np.isneginf(dl).any() and np.isnan(dl).any()            # uniqueness and no-candidate pixels


def _textured_pair(seed, H, W, shift, extra=16):
    import cv2
    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur((rng.random((H, W + extra)) * 255).astype(np.uint8), (0, 0), 1.0)
    return base[:, extra // 2:extra // 2 + W].copy(), base[:, extra // 2 - shift:extra // 2 - shift + W].copy()


@pytest.mark.parametrize("engine_kw", [dict(), dict(adaptive=False), dict(mean_census=False)])
def test_oak_match_equals_numpy_pipeline(monkeypatch, engine_kw):
    """The whole DepthAI engine on a textured shifted pair: kernels vs the numpy oracle of its matching stage
    (the checks after it are the same code)."""
    rng = np.random.default_rng(0)
    left, right = _textured_pair(0, 40, 64, 6)
    right = np.clip(right.astype(int) + rng.integers(-3, 4, size=right.shape), 0, 255).astype(np.uint8)
    mp = stereo.MatcherParams(cost="census", num_disparities=16, block_size=1, p1=250, p2=500,
                              lr_check=True, lr_max_diff_px=1, confidence_threshold=0.2, median_kernel=5)
    for a, b in zip(oak._depthai_disparities(left, right, mp, **engine_kw),
                    ref.depthai_disparities(left, right, mp, **engine_kw)):
        np.testing.assert_array_equal(a, b, strict=True)
    fast = oak.oak_match(left, right, mp, **engine_kw)
    monkeypatch.setattr(oak, "_depthai_disparities", ref.depthai_disparities)
    slow = oak.oak_match(left, right, mp, **engine_kw)
    assert np.isfinite(slow.disparity_px).mean() > 0.15          # a real comparison, not all NaN
    for name in ("disparity_px", "confidence", "invalid_reason", "raw_disparity_px"):
        assert np.array_equal(getattr(fast, name), getattr(slow, name), equal_nan=True), name


@pytest.mark.parametrize("kw", [dict(), dict(uniqueness_ratio=10.0, p1=8, p2=32), dict(block_size=3, p1=4, p2=16),
                                dict(block_size=5, p1=5, p2=10, uniqueness_ratio=10.0),
                                dict(min_disparity=2, num_disparities=16)])
def test_shared_census_sgm_equals_numpy_pipeline(kw):
    """stereo_core._census_sgm (census -> cost -> block sum -> SGM -> WTA left/right) against the oracle."""
    left, right = _textured_pair(1, 36, 60, 5)
    p = stereo.MatcherParams(**{**dict(cost="census", num_disparities=16, block_size=1, p1=40, p2=120), **kw})
    fast = stereo_core._census_sgm(left, right, p, p.uniqueness_ratio)
    slow = ref.census_sgm(left, right, p, p.uniqueness_ratio)
    assert np.isfinite(slow[0]).mean() > 0.5
    for a, b in zip(fast, slow):
        np.testing.assert_array_equal(a, b, strict=True)


def test_census_matcher_refuses_a_negative_disparity_shift():
    left, right = _textured_pair(1, 36, 60, 5)
    p = stereo.MatcherParams(cost="census", num_disparities=16, block_size=1, min_disparity=-2)
    with pytest.raises(ValueError, match="disparities >= 0"):
        stereo_core.match(left, right, p)


def _denoise_inputs(H, W, seed, sid_dtype=int):
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    z = (1.0 + 0.002 * u + 0.001 * v).astype(np.float32)
    z[H // 4:H // 2, W // 3:W // 2] += 0.01                        # a pocket
    P = np.dstack([(u - W / 2) / 100 * z, (v - H / 2) / 100 * z, z]).astype(np.float32)
    N = np.broadcast_to(np.array([0.0, 0.0, -1.0], np.float32), (H, W, 3)).copy()
    N[:, W // 2:] = np.array([0.0, 0.6, -0.8], np.float32)         # a tilted part
    N += 0.02 * rng.standard_normal(N.shape).astype(np.float32)
    N /= np.linalg.norm(N, axis=-1, keepdims=True)
    sid = np.zeros((H, W), sid_dtype)
    sid[:, 3 * W // 4:] = 1
    S = (1.0 + 0.3 * rng.standard_normal((H, W))).astype(np.float32)
    S[:3, :4] = np.nan                                              # sky
    P[H - 2:, :2] = np.nan
    return S, P, N, sid


@pytest.mark.parametrize("H,W,iterations,sid_dtype", [(37, 53, 4, int), (20, 16, 3, np.float32), (17, 19, 4, int)])
def test_atrous_kernel_equals_numpy(H, W, iterations, sid_dtype):
    from simsensors.render import denoise
    S, P, N, sid = _denoise_inputs(H, W, H + W, sid_dtype)
    want = denoise_numpy.atrous_shading_filter(S, P, N, sid, iterations=iterations)
    out = denoise.atrous_shading_filter(S, P, N, sid, iterations=iterations)
    assert out.dtype == np.float32
    assert np.array_equal(out, want, equal_nan=True), np.nanmax(np.abs(out - want))
    want = denoise_numpy.atrous_shading_filter(S, P, N, sid, iterations=2, plane_tol=0.01, normal_power=8)
    out = denoise.atrous_shading_filter(S, P, N, sid, iterations=2, plane_tol=0.01, normal_power=8)
    assert np.array_equal(out, want, equal_nan=True), np.nanmax(np.abs(out - want))


def test_wta_in_row_bands_equals_one_band():
    """The WTA runs on bands of rows in threads (OpenCV's thread setting): bit for bit one band."""
    import cv2
    rng = np.random.default_rng(3)
    S = _hwd(_random_aggregated(rng, 24, 97, 131))
    old = cv2.getNumThreads()
    try:
        cv2.setNumThreads(1)
        one = K.wta_hwd(S, 10.0, 0)
        cv2.setNumThreads(3)
        assert len(_parallel.row_bands(97)) > 1 or (os.cpu_count() or 1) == 1
        for a, b in zip(K.wta_hwd(S, 10.0, 0), one):
            np.testing.assert_array_equal(a, b, strict=True)
    finally:
        cv2.setNumThreads(old)


@pytest.mark.parametrize("shape,block,bands", [((40, 37, 9), 9, 1), ((100, 37, 9), 9, 3), ((70, 6, 4), 5, 2),
                                              ((7, 30, 3), 9, 1), ((40, 5, 3), 9, 1), ((20, 20, 5), 1, 1)])
def test_box_sum_hwd_equals_opencv_box_filter_per_plane(monkeypatch, shape, block, bands):
    """The pixel-major block sum: each disparity plane as cv2.boxFilter (CV_16S, unnormalised, replicated
    edges) gives it, for any split into row bands, blocks wider than the image included."""
    import cv2
    rng = np.random.default_rng(block + bands)
    C = rng.integers(0, 63, size=shape).astype(np.int16)
    monkeypatch.setattr(_parallel, "thread_budget", lambda: bands)      # row bands: min(threads, H // 32)
    out = K.box_sum_hwd(C, block)
    for k in range(shape[2]):
        want = cv2.boxFilter(np.ascontiguousarray(C[:, :, k]), cv2.CV_16S, (block, block), normalize=False,
                             borderType=cv2.BORDER_REPLICATE)
        np.testing.assert_array_equal(out[:, :, k], want)
    with pytest.raises(ValueError, match="odd"):
        K.box_sum_hwd(C, 4)


def test_census_block_cost_penalties_scale_with_the_block_area_and_int16_headroom_is_checked():
    """The census matcher's SGM penalties are per block pixel (p * block**2, OpenCV's convention for its block
    SAD): _census_sgm equals the kernels run by hand with those penalties. A block whose four path sums could
    pass int16 is refused."""
    import cv2
    rng = np.random.default_rng(4)
    base = cv2.GaussianBlur((rng.random((64, 120)) * 255).astype(np.uint8), (0, 0), 1.2)
    left, right = base[:, 20:110].copy(), base[:, 12:102].copy()
    p = stereo.MatcherParams(cost="census", num_disparities=16, block_size=3, p1=2.0, p2=8.0, uniqueness_ratio=0)
    cl, cr = stereo_core.census_transform(left, p.census_window), stereo_core.census_transform(right, p.census_window)
    C = K.box_sum_hwd(K.census_cost_volume_hwd(cl, cr, 16, 0, 62), 3)
    dl, dr = K.wta_hwd(K.sgm_aggregate_hwd(C, 18, 72), 0.0, 0)
    got = stereo_core._census_sgm(left, right, p, 0.0)
    assert np.array_equal(got[0], dl, equal_nan=True) and np.array_equal(got[1], dr, equal_nan=True)
    dl_old, _ = K.wta_hwd(K.sgm_aggregate_hwd(C, 6, 24), 0.0, 0)       # p * block: a weaker smoothing
    assert not np.array_equal(got[0], dl_old, equal_nan=True)
    stereo.MatcherParams(cost="census", block_size=9, p2=32.0)          # the D415's: 4 x (5022 + 2592) fits
    with pytest.raises(ValueError, match="int16"):
        stereo.MatcherParams(cost="census", block_size=11, p2=32.0)


@pytest.mark.parametrize("bands", [[(0, 48), (48, 97)], [(0, 33), (33, 64), (64, 97)], [(0, 5), (5, 97)]])
def test_atrous_bands_in_threads_equal_numpy(monkeypatch, bands):
    """The a-trous steps run on bands of rows in threads (one per thread of OpenCV's setting): bit for bit
    the numpy oracle for any split, the neighbour taps of a band reaching into the next one included."""
    from simsensors.render import denoise
    S, P, N, sid = _denoise_inputs(97, 71, 5)
    want = denoise_numpy.atrous_shading_filter(S, P, N, sid, iterations=4)
    monkeypatch.setattr(denoise, "_bands", lambda H: bands)
    out = denoise.atrous_shading_filter(S, P, N, sid, iterations=4)
    assert np.array_equal(out, want, equal_nan=True), np.nanmax(np.abs(out - want))


@pytest.mark.parametrize("bands", [1, 3, 4])
def test_census_bits_and_cost_volume_in_row_bands_equal_numpy(monkeypatch, bands):
    """census_bits and census_cost_volume_hwd split the rows into bands over threads (min(threads, H // 32)
    of them): every band count gives the numpy oracle's bits and costs, also on uneven heights and with
    the OAK-D-Lite's mean reference."""
    monkeypatch.setattr(_parallel, "thread_budget", lambda: bands)
    rng = np.random.default_rng(11 + bands)
    for H, W in ((131, 47), (100, 29)):
        img = rng.integers(0, 256, (H, W)).astype(np.uint8)
        img2 = np.roll(img, 4, axis=1)
        cl, cr = K.census_bits(img), K.census_bits(img2)
        assert np.array_equal(cl, ref.census_transform(img)) and np.array_equal(cr, ref.census_transform(img2))
        assert np.array_equal(oak.census_mean(img, (5, 5)), ref.census_mean(img, (5, 5)))
        for D, d0 in ((16, 0), (9, 3), (40, 20), (12, -2)):
            got = K.census_cost_volume_hwd(cl, cr, D, d0, 62)
            np.testing.assert_array_equal(got, _hwd(ref.cost_volume(cl, cr, D, d0, 62)))


def test_census_kernels_take_empty_images_and_refuse_windows_over_64_bits():
    """An image without rows gives empty results (the row bands are none); a census window needs at most 64
    bits (uint64) and odd sides."""
    e = np.zeros((0, 12), np.uint8)
    assert K.census_bits(e).shape == (0, 12)
    assert K.census_cost_volume_hwd(K.census_bits(e), K.census_bits(e), 8, 0, 62).shape == (0, 12, 8)
    img = np.zeros((10, 12), np.uint8)
    for bad in ((9, 9), (8, 8), (7, 0)):
        with pytest.raises(ValueError, match="census window"):
            K.census_bits(img, bad)
