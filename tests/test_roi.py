"""ROI selection: truth masks, depth and colour segmentation (simsensors.metrology.roi)."""
import numpy as np
import pytest

from simsensors.frame import Frame, Truth
from simsensors.metrology import roi as R
from simsensors.scene.camera import Intrinsics

K = Intrinsics(80, 60, 70.0, 70.0, 39.5, 29.5)


def make_frame(depth, inst=None, normals=None, rgb=None, truth_depth=None):
    depth = np.asarray(depth, np.float32)
    td = depth.copy() if truth_depth is None else np.asarray(truth_depth, np.float32)
    truth = Truth(td, instance_id=None if inst is None else np.asarray(inst, np.int32), normals_cam=normals)
    images = {} if rgb is None else {"rgb": rgb}
    return Frame(depth, np.zeros(depth.shape, np.uint16), K, np.eye(4), truth, images=images)


def square_scene():
    """A 20 x 20 px square (id 2) 10 cm in front of a wall at 1 m (id 1)."""
    depth = np.full((60, 80), 1.0, np.float32)
    inst = np.ones((60, 80), np.int32)
    depth[20:40, 30:50] = 0.9
    inst[20:40, 30:50] = 2
    return depth, inst


def test_instance_mask_selects_ids_and_needs_truth():
    depth, inst = square_scene()
    f = make_frame(depth, inst)
    m = R.instance_mask(f, [2])
    assert m.sum() == 400 and m[20:40, 30:50].all()
    assert R.instance_mask(f, (1, 2)).all()
    with pytest.raises(ValueError, match="instance ids"):
        R.instance_mask(make_frame(depth), [1])


def test_facing_mask_picks_one_face():
    depth, _ = square_scene()
    normals = np.zeros((60, 80, 3), np.float32)
    normals[..., 2] = -1.0            # facing the camera
    normals[:, :10] = (-1.0, 0.0, 0.0)  # a side face
    f = make_frame(depth, normals=normals)
    m = R.facing_mask(f, [0.0, 0.0, -1.0])   # camera = world here
    assert m[:, 10:].all() and not m[:, :10].any()


def test_plane_rectangle_mask_cuts_a_board_sized_region_of_a_wall():
    depth = np.full((60, 80), 1.0, np.float32)   # wall at z = 1 m
    f = make_frame(depth)
    m = R.plane_rectangle_mask(f, [0.0, 0.0, 1.0], [1, 0, 0], [0, 1, 0], (0.1, 0.05))
    # |x| <= 0.1 m at z = 1 m is |u - cx| <= 7 px; |y| <= 0.05 m is |v - cy| <= 3.5 px
    v, u = np.nonzero(m)
    assert abs(u.min() - 32.5) <= 1 and abs(u.max() - 46.5) <= 1
    assert abs(v.min() - 26) <= 1 and abs(v.max() - 33) <= 1


def test_grow_ring_and_components():
    mask = np.zeros((30, 30), bool)
    mask[10:15, 10:15] = True
    g = R.grow_mask(mask, 2)
    assert g.sum() > mask.sum() and g[mask].all()
    ring = R.ring_mask(mask, 1, 3)
    assert not (ring & R.grow_mask(mask, 1)).any() and ring.any()
    two = mask.copy()
    two[20:29, 20:29] = True
    assert R.largest_component(two).sum() == 81
    assert R.components_touching(two, mask).sum() == 25


def test_depth_band_keeps_the_nearest_surface_and_its_component():
    depth, inst = square_scene()
    f = make_frame(depth, inst)
    window = R.grow_mask(inst == 2, 5)
    m = R.segment_depth_band(f, window, band_m=0.05)      # 5 cm band from the nearest surface
    assert m.sum() == 400 and (inst[m] == 2).all()
    m2 = R.segment_depth_band(f, window, 0.95, 1.05)     # the wall only
    assert (inst[m2] == 1).all() and m2.sum() == window.sum() - 400


def test_above_support_separates_an_object_from_its_table():
    depth, inst = square_scene()
    rng = np.random.default_rng(0)
    depth = depth + rng.normal(0, 0.0003, depth.shape).astype(np.float32)
    f = make_frame(depth, inst)
    obj = inst == 2
    window = R.grow_mask(obj, 4)
    m = R.segment_above_support(f, window, R.ring_mask(obj, 5, 12), min_height_m=0.01, rng=rng)
    assert m.sum() == 400 and (inst[m] == 2).all()


def test_intensity_floor_drops_the_background_and_mostly_background_mixed_pixels():
    """A ToF amplitude image: a board (amplitude 1000, falling to 800 across it), a background 4x dimmer and
    an outline of mixed pixels; the floor is half the board's dimmest (5th percentile) level."""
    img = np.full((40, 60), 250.0)
    board = np.zeros(img.shape, bool)
    board[10:30, 15:45] = True
    img[board] = np.linspace(1000.0, 800.0, 30)[None, :].repeat(20, 0).ravel()
    mixed_mostly_board, mixed_mostly_bg = (slice(10, 30), 14), (slice(10, 30), 45)
    img[mixed_mostly_board] = 0.7 * 1000 + 0.3 * 250   # 775: kept
    img[mixed_mostly_bg] = 0.2 * 800 + 0.8 * 250       # 360: below 0.5 x ~810
    window = np.ones(img.shape, bool)
    core = board.copy()
    m = R.segment_intensity_floor(img, window, core)
    assert m[board].all() and m[mixed_mostly_board].all()
    assert not m[mixed_mostly_bg].any() and not m[0:5].any()
    # a window keeps only its own pixels; no reference keeps the window; bad input is named
    assert not R.segment_intensity_floor(img, board, core)[~board].any()
    assert R.segment_intensity_floor(img, window, np.zeros_like(board)).all()
    with pytest.raises(ValueError, match="share"):
        R.segment_intensity_floor(img, window, core, share=0.0)
    with pytest.raises(ValueError, match="differ in shape"):
        R.segment_intensity_floor(img[:, :10], window, core)


def test_colour_segmentation_calibrated_on_reference_pixels():
    depth, inst = square_scene()
    rgb = np.full((60, 80, 3), 0.25, np.float32)        # grey wall
    rgb[20:40, 30:50] = (0.6, 0.1, 0.1)                   # red square
    rgb[5:10, 5:10] = (0.6, 0.1, 0.1)                     # a red patch elsewhere, not connected
    ref = np.zeros((60, 80), bool)
    ref[25:35, 35:45] = True                              # part of the square
    m = R.segment_colour(rgb, ref)
    assert m.sum() == 400 and m[20:40, 30:50].all()       # the whole square, not the other patch


def test_colour_segmentation_of_linear_radiance_with_highlights():
    """A rendered (linear, any scale) colour image is exposed like a camera's, so a highlight above 1 does
    not make it read as 8-bit: a light grey square on a dark grey wall (value contrast only) separates."""
    rgb = np.full((60, 80, 3), 0.3, np.float32)          # dark grey wall, linear radiance
    rgb[20:40, 30:50] = 1.5                               # light grey square
    rgb[2, 2] = 30.0                                      # one specular highlight
    ref = np.zeros((60, 80), bool)
    ref[25:35, 35:45] = True
    m = R.segment_colour(rgb, ref)
    assert m.sum() == 400 and m[20:40, 30:50].all()
    m8 = R.segment_colour(np.clip(rgb / 1.5 * 255, 0, 255).astype(np.uint8), ref)   # 8-bit: as given
    assert m8.sum() == 400


def test_select_roi_methods_and_fallbacks():
    depth, inst = square_scene()
    truth = inst == 2
    f = make_frame(depth, inst)
    r = R.select_roi(f, truth, "truth")
    assert r.method == "truth" and (r.mask == truth).all()
    r = R.select_roi(f, truth, "colour")                  # no colour image: depth instead, said so
    assert r.method == "depth" and "no colour image" in r.note and r.mask.sum() == 400
    r = R.select_roi(f, truth, "segment")
    assert r.method == "depth" and r.note == ""
    rgb = np.full((60, 80, 3), 0.25, np.float32)
    rgb[20:40, 30:50] = (0.1, 0.5, 0.1)
    r = R.select_roi(make_frame(depth, inst, rgb=rgb), truth, "segment")
    assert r.method == "colour" and r.mask.sum() == 400
    custom = R.select_roi(f, truth, "depth", depth_segmenter=lambda fr, w: w & (fr.depth_m < 0.95))
    assert custom.mask.sum() == 400
    with pytest.raises(ValueError, match="ROI method"):
        R.select_roi(f, truth, "magic")
