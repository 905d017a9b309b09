"""Regions of interest (ROIs) of a frame: from the truth instance masks or by segmentation.

Two families, selectable by name (:data:`ROI_METHODS`):

``"truth"``
    The pixels whose exact truth instance id belongs to the artefact (optionally only one face of it,
    or a rectangle on a plane). No segmentation error at all: the measure sees exactly the artefact.
``"colour"``
    HSV thresholding of a colour image registered to the depth grid, as the thesis did for the RGB-D
    cameras. The thresholds are calibrated on the artefact's own pixels (standing in for the hand
    tuning of the thesis) and then applied to every pixel of a search window, so pixels of similar
    colour around the artefact, shading and specular highlights all change the ROI.
``"depth"``
    Depth thresholding inside a search window, as the thesis did for the ToF camera: a depth band
    around the nearest surface (spheres, boards), or "everything above the support plane" (objects on a
    table). Noise, flying pixels and holes of the sensor change the ROI.
``"segment"``
    What the thesis did per camera: ``"colour"`` when the frame carries a colour image on its depth
    grid, ``"depth"`` otherwise.

The search windows are the truth mask grown by a margin: the region a person would draw around the
artefact before thresholding. Every function returns ``(H, W)`` boolean masks on the depth grid; a
mask does not require valid depth (intersect with ``np.isfinite(frame.depth_m)`` for points).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._optional import cv2
from .fits import fit_plane_ransac

__all__ = [
    "ROI_METHODS",
    "Roi",
    "instance_mask",
    "facing_mask",
    "plane_rectangle_mask",
    "grow_mask",
    "ring_mask",
    "largest_component",
    "segment_intensity_floor",
    "components_touching",
    "segment_depth_band",
    "segment_above_support",
    "above_plane_mask",
    "segment_colour",
    "aligned_rgb",
    "select_roi",
]

ROI_METHODS = ("truth", "segment", "colour", "depth")


@dataclass(frozen=True)
class Roi:
    """An ROI and how it was obtained.

    Attributes
    ----------
    mask : (H, W) bool
    method : str
        The method actually used (``"segment"`` resolves to ``"colour"`` or ``"depth"``).
    note : str
        Why a fallback happened, if one did.
    """

    mask: np.ndarray
    method: str
    note: str = ""

    @property
    def n_pixels(self) -> int:
        return int(np.count_nonzero(self.mask))


# --------------------------------------------------------------------------- truth masks


def instance_mask(frame, instance_ids) -> np.ndarray:
    """Pixels whose truth instance id is in ``instance_ids``; ``(H, W)`` bool.

    Raises
    ------
    ValueError
        The frame carries no truth instance ids.
    """
    inst = frame.truth.instance_id
    if inst is None:
        raise ValueError("the frame has no truth instance ids; ROI by truth needs them")
    ids = np.asarray(sorted({int(i) for i in np.atleast_1d(instance_ids)}), dtype=np.int64)
    return np.isin(inst, ids)


def _bool_mask(m, shape, name: str) -> np.ndarray:
    """``m`` as an (H, W) bool mask of the frame's grid; an integer or float array is refused (as an index it
    would pick rows, not pixels)."""
    a = np.asarray(m)
    if a.dtype != bool:
        raise ValueError(f"{name} must be a bool mask, got dtype {a.dtype}")
    if a.shape != tuple(shape):
        raise ValueError(f"{name} has shape {a.shape}, the frame's grid is {tuple(shape)}")
    return a


def _unit(v, name: str) -> np.ndarray:
    n = np.asarray(v, dtype=np.float64)
    if n.shape != (3,) or not np.all(np.isfinite(n)) or not np.linalg.norm(n) > 0:
        raise ValueError(f"{name} must be a finite non-zero 3-vector, got {np.asarray(v).tolist()!r}")
    return n / np.linalg.norm(n)


def facing_mask(frame, normal_world, max_angle_deg: float = 10.0) -> np.ndarray:
    """Pixels whose truth surface normal is within ``max_angle_deg`` of ``normal_world``.

    Selects one face of an object (e.g. the front face of a board whose side faces share its id).

    Parameters
    ----------
    frame : Frame with ``truth.normals_cam`` (H, W, 3)
    normal_world : (3,) float64, world frame, pointing out of the face (towards the sensor)
    """
    nc = frame.truth.normals_cam
    if nc is None:
        raise ValueError("the frame has no truth normals; cannot select a face")
    n_cam = frame.T_world_cam[:3, :3].T @ _unit(normal_world, "normal_world")
    with np.errstate(invalid="ignore"):
        cos = np.nan_to_num(nc.astype(np.float64)) @ n_cam
    return cos > np.cos(np.deg2rad(max_angle_deg))


def plane_rectangle_mask(frame, centre_world, axis_u_world, axis_v_world, half_size_m) -> np.ndarray:
    """Pixels whose TRUE surface point lies in a rectangle on a plane.

    Used to cut a board-sized ROI out of a wall (the thesis reused the board masks for the wall).

    Parameters
    ----------
    centre_world : (3,) metres
    axis_u_world, axis_v_world : (3,) unit vectors spanning the rectangle
    half_size_m : (2,) metres, half extents along u and v
    """
    td = np.asarray(frame.truth.depth_m, dtype=np.float64)
    K = frame.intrinsics
    H, W = td.shape
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    pc = np.stack([(u - K.cx) / K.fx * td, (v - K.cy) / K.fy * td, td], axis=-1)
    pw = pc @ frame.T_world_cam[:3, :3].T + frame.T_world_cam[:3, 3]
    rel = pw - np.asarray(centre_world, dtype=np.float64)
    a = rel @ np.asarray(axis_u_world, dtype=np.float64)
    b = rel @ np.asarray(axis_v_world, dtype=np.float64)
    hu, hv = (float(x) for x in half_size_m)
    with np.errstate(invalid="ignore"):
        return np.isfinite(td) & (np.abs(a) <= hu) & (np.abs(b) <= hv)


# --------------------------------------------------------------------------- mask tools


def grow_mask(mask: np.ndarray, pixels: int) -> np.ndarray:
    """Dilate ``mask`` by ``pixels`` (elliptic structuring element)."""

    k = max(0, int(pixels))
    if k == 0:
        return mask.copy()
    se = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
    return cv2.dilate(mask.astype(np.uint8), se).astype(bool)


def ring_mask(mask: np.ndarray, inner_px: int, outer_px: int) -> np.ndarray:
    """The band between ``mask`` grown by ``inner_px`` and by ``outer_px`` pixels."""
    return grow_mask(mask, outer_px) & ~grow_mask(mask, inner_px)


def _components(mask: np.ndarray):

    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    return n, labels


def largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected component of ``mask`` (empty mask in, empty mask out)."""
    if not mask.any():
        return mask.copy()
    n, labels = _components(mask)
    counts = np.bincount(labels.ravel(), minlength=n)
    counts[0] = 0
    return labels == int(np.argmax(counts))


def components_touching(mask: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Union of the 8-connected components of ``mask`` that overlap ``seed``."""
    if not mask.any():
        return mask.copy()
    _, labels = _components(mask)
    keep = np.unique(labels[seed & mask])
    keep = keep[keep != 0]
    return np.isin(labels, keep)


def _window_points(frame, window: np.ndarray):
    """Valid pixels of the window and their camera-frame points (N, 3)."""
    d = frame.depth_m
    sel = window & np.isfinite(d)
    v, u = np.nonzero(sel)
    z = d[v, u].astype(np.float64)
    K = frame.intrinsics
    pts = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], axis=-1)
    return sel, v, u, pts


# --------------------------------------------------------------------------- depth segmentation


def segment_depth_band(
    frame,
    window: np.ndarray,
    near_m: float | None = None,
    far_m: float | None = None,
    *,
    band_m: float | None = None,
    near_percentile: float = 2.0,
    seed: np.ndarray | None = None,
) -> np.ndarray:
    """Depth thresholding inside a window: keep valid pixels with ``near_m <= depth <= far_m``.

    Give the band explicitly, or give ``band_m`` to take the band ``[z0, z0 + band_m]`` from the
    nearest surface ``z0`` (the ``near_percentile`` of the window's valid depths; e.g. the cap of a
    sphere seen from above). With ``seed`` only the connected components touching it are kept.

    Returns
    -------
    (H, W) bool
    """
    d = frame.depth_m
    window = _bool_mask(window, d.shape, "window")
    if seed is not None:
        seed = _bool_mask(seed, d.shape, "seed")
    valid = window & np.isfinite(d)
    if not valid.any():
        return valid
    if band_m is not None:
        z0 = float(np.percentile(d[valid], near_percentile))
        near_m, far_m = z0 - 0.005, z0 + float(band_m)
    lo = -np.inf if near_m is None else float(near_m)
    hi = np.inf if far_m is None else float(far_m)
    with np.errstate(invalid="ignore"):
        m = valid & (d >= lo) & (d <= hi)
    if seed is not None:
        m = components_touching(m, seed)
    return m


def segment_intensity_floor(
    image: np.ndarray,
    window: np.ndarray,
    reference: np.ndarray,
    *,
    share: float = 0.5,
    percentile: float = 5.0,
) -> np.ndarray:
    """Intensity thresholding of an active camera's amplitude image (a ToF's ``images["intensity"]``).

    Keeps the pixels of ``window`` whose intensity is at least ``share`` of the ``percentile`` of the
    ``reference`` pixels' intensity (the dimmest part of the artefact's interior): with the default 0.5 a
    kept pixel returns at least half the light of the artefact's dimmest part, so the dimmer background
    and the mixed pixels on the artefact's outline that see mostly background drop out. An empty
    reference keeps the whole window.

    Returns
    -------
    (H, W) bool
    """
    img = np.asarray(image, dtype=np.float64)
    window = np.asarray(window, dtype=bool)
    reference = np.asarray(reference, dtype=bool)
    if not (img.shape == window.shape == reference.shape):
        raise ValueError(f"intensity image {img.shape}, window {window.shape} and reference {reference.shape} "
                         "differ in shape")
    ref = reference & np.isfinite(img)
    if not (0.0 < share <= 1.0):
        raise ValueError(f"share must be in (0, 1], got {share}")
    if not ref.any():
        return window.copy()
    floor = float(share) * float(np.percentile(img[ref], percentile))
    with np.errstate(invalid="ignore"):
        return window & (img >= floor)


def segment_above_support(
    frame,
    window: np.ndarray,
    support: np.ndarray,
    min_height_m: float = 0.003,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Keep the valid pixels of ``window`` lying more than ``min_height_m`` above the support plane.

    The support plane (table, testbed) is fitted by RANSAC to the valid points of ``support`` (e.g. a
    ring around the object), oriented towards the camera. Returns an empty mask when the support has
    too few points.
    """

    rng = rng if rng is not None else np.random.default_rng(0)
    _, _, _, sp = _window_points(frame, support)
    sel, v, u, wp = _window_points(frame, window)
    out = np.zeros_like(window, dtype=bool)
    if sp.shape[0] < 20 or wp.shape[0] == 0:
        return out
    sigma = max(0.001, 0.002 * float(np.median(sp[:, 2])))
    try:
        plane = fit_plane_ransac(sp, 3.0 * sigma, 300, rng)
    except ValueError:
        return out
    # fits orient n with offset >= 0, i.e. away from the camera: height above = -(n.p - d)
    height = -(wp @ plane.normal - plane.offset_m)
    keep = height > float(min_height_m)
    out[v[keep], u[keep]] = True
    return out


def above_plane_mask(frame, normal_world, offset_m: float, min_height_m: float = 0.003) -> np.ndarray:
    """Valid pixels whose MEASURED point lies more than ``min_height_m`` above a known plane.

    The plane ``normal . x = offset_m`` is in the world frame with ``normal`` pointing up (away from the
    support, towards the sensor). Removing the support surface this way is how a scan's background is
    segmented out; it also drops the artefact's pixels that the sensor smeared down onto the support.
    """
    n = _unit(normal_world, "normal_world")
    sel, v, u, pc = _window_points(frame, np.ones(frame.depth_m.shape, dtype=bool))
    pw = pc @ frame.T_world_cam[:3, :3].T + frame.T_world_cam[:3, 3]
    keep = (pw @ n - float(offset_m)) > float(min_height_m)
    out = np.zeros(frame.depth_m.shape, dtype=bool)
    out[v[keep], u[keep]] = True
    return out


# --------------------------------------------------------------------------- colour segmentation


def aligned_rgb(frame) -> np.ndarray | None:
    """The frame's colour image if it lies on the depth grid, ``(H, W, 3)`` float, else None."""
    img = frame.images.get("rgb") if frame.images else None
    if img is None:
        return None
    img = np.asarray(img)
    if img.ndim != 3 or img.shape[2] != 3 or img.shape[:2] != frame.depth_m.shape:
        return None
    return img


def _hsv(rgb: np.ndarray) -> np.ndarray:
    """An 8-bit (display-encoded) or linear float RGB image to HSV with H in [0, 360), S and V in [0, 1].

    A float image is linear radiance of any scale: it is exposed as a camera would (its 99th percentile
    to full scale, highlights clipped) and display-encoded with a gamma of 1/2.2 (sRGB, approximately)."""

    if np.asarray(rgb).dtype == np.uint8:
        x = np.asarray(rgb, dtype=np.float32) / 255.0
    else:
        x = np.nan_to_num(np.asarray(rgb, dtype=np.float32))
        hi = float(np.percentile(x, 99.0))
        x = np.clip(x / hi if hi > 0 else x, 0.0, 1.0) ** (1.0 / 2.2)
    return cv2.cvtColor(x.astype(np.float32), cv2.COLOR_RGB2HSV)


def segment_colour(
    rgb: np.ndarray,
    reference: np.ndarray,
    window: np.ndarray | None = None,
    *,
    percentiles: tuple = (5.0, 95.0),
    margin: tuple = (12.0, 0.08, 0.08),
    open_px: int = 1,
) -> np.ndarray:
    """HSV thresholding calibrated on reference pixels.

    The thresholds are the ``percentiles`` of hue, saturation and value over the ``reference``
    pixels, widened by ``margin`` (degrees of hue, saturation, value). Hue is ignored for
    unsaturated references (greys: hue is meaningless there). Every pixel of ``window`` (all pixels by
    default) inside the thresholds is kept; a morphological opening of ``open_px`` removes specks and
    only components touching the reference survive.

    Parameters
    ----------
    rgb : (H, W, 3) float (linear) or uint8
    reference : (H, W) bool
    window : (H, W) bool, optional

    Returns
    -------
    (H, W) bool
    """

    hsv = _hsv(rgb)
    ref = np.asarray(reference, dtype=bool)
    if not ref.any():
        return np.zeros(ref.shape, dtype=bool)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    lo_p, hi_p = percentiles
    m = np.ones(ref.shape, dtype=bool) if window is None else np.asarray(window, dtype=bool).copy()
    s_lo, s_hi = np.percentile(s[ref], [lo_p, hi_p])
    v_lo, v_hi = np.percentile(v[ref], [lo_p, hi_p])
    m &= (s >= s_lo - margin[1]) & (s <= s_hi + margin[1])
    m &= (v >= v_lo - margin[2]) & (v <= v_hi + margin[2])
    if np.median(s[ref]) > 0.15:
        # circular hue statistics around the reference's mean hue
        ang = np.deg2rad(h[ref])
        mean_h = np.rad2deg(np.arctan2(np.sin(ang).mean(), np.cos(ang).mean())) % 360.0
        dh = np.abs((h - mean_h + 180.0) % 360.0 - 180.0)
        h_hi = np.percentile(dh[ref], hi_p)
        m &= dh <= h_hi + margin[0]
    if open_px > 0:
        se = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * open_px + 1, 2 * open_px + 1))
        m = cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_OPEN, se).astype(bool)
    return components_touching(m, ref)


# --------------------------------------------------------------------------- dispatcher


def select_roi(frame, truth_mask: np.ndarray, method: str = "truth", *, depth_segmenter=None,
               window_px: int | None = None) -> Roi:
    """The ROI of one artefact by the chosen method.

    Parameters
    ----------
    frame : Frame
    truth_mask : (H, W) bool
        The artefact's pixels by truth (see :func:`instance_mask`, :func:`facing_mask`).
    method : one of :data:`ROI_METHODS`
    depth_segmenter : callable ``(frame, window) -> (H, W) bool``, optional
        The experiment's depth thresholding (e.g. a :func:`segment_depth_band` or
        :func:`segment_above_support` closure). Without it ``"depth"`` keeps the valid pixels of the
        window within the depth range of the truth mask's surface, widened by 5 %.
    window_px : int, optional
        Margin of the search window around the truth mask (default: 10 % of the mask's larger side,
        at least 3 pixels).

    Returns
    -------
    Roi
    """
    if method not in ROI_METHODS:
        raise ValueError(f"ROI method must be one of {ROI_METHODS}, got {method!r}")
    truth_mask = np.asarray(truth_mask, dtype=bool)
    if method == "truth":
        return Roi(truth_mask, "truth")
    if window_px is None:
        if truth_mask.any():
            vv, uu = np.nonzero(truth_mask)
            side = max(vv.max() - vv.min(), uu.max() - uu.min()) + 1
            window_px = max(3, int(round(0.1 * side)))
        else:
            window_px = 3
    window = grow_mask(truth_mask, window_px)
    note = ""
    if method in ("segment", "colour"):
        rgb = aligned_rgb(frame)
        if rgb is not None:
            return Roi(segment_colour(rgb, truth_mask, window), "colour")
        if method == "colour":
            note = "no colour image on the depth grid; segmented by depth instead"
    if depth_segmenter is not None:
        mask = depth_segmenter(frame, window)
    else:
        td = frame.truth.depth_m[truth_mask]
        td = td[np.isfinite(td)]
        if td.size == 0:
            return Roi(np.zeros_like(truth_mask), "depth", "empty truth mask")
        lo, hi = float(td.min()), float(td.max())
        pad = 0.05 * hi
        mask = segment_depth_band(frame, window, lo - pad, hi + pad, seed=truth_mask)
    return Roi(mask, "depth", note)
