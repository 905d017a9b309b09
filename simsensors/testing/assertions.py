"""Assertions for tests against simsensors' truth, with failure messages that give the measured against the
expected values: :func:`assert_plane`, :func:`assert_sphere`, :func:`assert_depth_close`; masks by surface
name (:func:`surface_mask`) and the surfaces of a scene (:func:`find_surface`).

The expected plane or sphere defaults to the scene's analytic truth of the surface (or object) the mask shows:
the surface most of the mask's pixels show (``frame.truth.surface_id`` and the objects' ``truth["surfaces"]``),
else the object most of them show. A frame from the plugin's fixtures (``ss_capture``, ``ss_stream``) knows its
scene; for others pass ``scene=`` (or the expected values). Geometry is compared in world coordinates.

The default tolerances are those of a noiseless sensor (the ideal one): a normal within 1e-4 deg, offsets,
centres and radii within 1 um, depth within 1 um. Pass a real sensor's error band explicitly.
"""
from __future__ import annotations

import math

import numpy as np

from ..frame import Frame, Invalid, erode_mask
from ..metrology.fits import fit_plane_lsq, fit_sphere_lsq
from ..sensors import make_sensor
from .kit import remember_scene, scene_of

__all__ = ["assert_plane", "assert_sphere", "assert_depth_close", "surface_mask", "find_surface", "remember_scene",
           "scene_of"]

# --------------------------------------------------------------------------- formatting


def _len(x: float) -> str:
    """A length with a readable unit: ``0.12 mm``, ``3.4 um``, ``1.25 m``."""
    a = abs(x)
    if not math.isfinite(x):
        return str(x)
    if a >= 0.1:
        return f"{x:.6g} m"
    if a >= 1e-4:
        return f"{x * 1e3:.4g} mm"
    return f"{x * 1e6:.4g} um"


def _vec(v) -> str:
    return "[" + ", ".join(f"{float(c):.6f}" for c in np.asarray(v, float)) + "]"


def _fail(lines: list[str]) -> None:
    raise AssertionError("\n".join(lines))


# --------------------------------------------------------------------------- masks and surfaces


def _objects_truth(scene) -> list[dict]:
    objs = getattr(scene, "objects", None) or []
    return [o.truth for o in objs]


def _surfaces(scene) -> list[dict]:
    out = []
    for t in _objects_truth(scene):
        for s in t.get("surfaces", []) or []:
            out.append(s)
    return out


def find_surface(scene, name=None, surface_id: int | None = None, instance_id: int | None = None) -> dict:
    """The one surface of ``scene`` named ``name`` (e.g. ``"front"``, ``"sphere"``) or with ``surface_id``,
    optionally on the object (or part) ``instance_id``; ValueError naming the candidates if none or several."""
    cands = _surfaces(scene)
    if not cands:
        raise ValueError(f"scene {getattr(scene, 'name', '?')!r} lists no surfaces (truth['surfaces'] of its "
                         f"objects)")
    sel = [s for s in cands
           if (name is None or s.get("name") == name) and (surface_id is None or s.get("surface_id") == surface_id)
           and (instance_id is None or int(s.get("surface_id", 0)) // 1000 == int(instance_id)
                or s.get("instance_id") == instance_id)]
    if len(sel) == 1:
        return sel[0]
    listing = ", ".join(f"{s.get('surface_id')} {s.get('name')!r}" for s in cands)
    what = " and ".join(x for x in (f"name {name!r}" if name is not None else "",
                                     f"surface_id {surface_id}" if surface_id is not None else "",
                                     f"instance_id {instance_id}" if instance_id is not None else "") if x)
    if not sel:
        raise ValueError(f"scene {getattr(scene, 'name', '?')!r} has no surface with {what}; its surfaces: {listing}")
    raise ValueError(f"scene {getattr(scene, 'name', '?')!r} has {len(sel)} surfaces with {what} "
                     f"({', '.join(str(s.get('surface_id')) for s in sel)}): pass instance_id= or surface_id=")


def surface_mask(frame: Frame, surface, erode_px: int = 0, scene=None, instance_id: int | None = None) -> np.ndarray:
    """(H, W) bool: the pixels whose truth shows ``surface`` (a name such as ``"front"``, or a surface id),
    eroded by ``erode_px`` pixels (``simsensors.frame.erode_mask``)."""
    sid = getattr(frame.truth, "surface_id", None)
    if sid is None:
        raise ValueError("this frame has no per-surface truth (frame.truth.surface_id)")
    if isinstance(surface, (int, np.integer)) and not isinstance(surface, bool):
        target = int(surface)
    else:
        sc = scene_of(frame, scene)
        if sc is None:
            raise ValueError("surface_mask needs the frame's scene to look a surface name up: pass scene= (frames "
                             "from the ss_capture and ss_stream fixtures know theirs) or a surface id")
        target = int(find_surface(sc, name=surface, instance_id=instance_id)["surface_id"])
    m = np.asarray(sid) == target
    return erode_mask(m, erode_px) if erode_px else m


def _check_mask(frame: Frame, mask, what: str) -> np.ndarray:
    m = np.asarray(mask)
    if m.shape != frame.depth_m.shape:
        raise ValueError(f"{what}: the mask has shape {m.shape}, the frame's depth map {frame.depth_m.shape}")
    if m.dtype != bool:
        raise ValueError(f"{what}: the mask must be a bool array (H, W), got {m.dtype}")
    return m


def _majority(ids: np.ndarray) -> tuple[int, float]:
    ids = ids[ids > 0]
    if ids.size == 0:
        return 0, 0.0
    vals, counts = np.unique(ids, return_counts=True)
    k = int(np.argmax(counts))
    return int(vals[k]), float(counts[k] / ids.size)


def _truth_shape(frame: Frame, mask: np.ndarray, scene, kind: str, what: str) -> tuple[dict, str]:
    """The analytic truth of the surface (or object) most of the mask shows, and a description of it."""
    sc = scene_of(frame, scene)
    if sc is None:
        raise ValueError(f"{what}: no expected {kind} given and no scene known for this frame: pass the expected "
                         f"values or scene= (frames from the ss_capture and ss_stream fixtures know theirs)")
    sid = getattr(frame.truth, "surface_id", None)
    if sid is not None and _surfaces(sc):
        s, share = _majority(np.asarray(sid)[mask])
        if s:
            surf = next((x for x in _surfaces(sc) if x.get("surface_id") == s), None)
            if surf is not None:
                note = (f"surface {s} {surf.get('name')!r}" +
                        (f" ({100 * share:.1f} % of the mask's pixels; the others show other surfaces)"
                         if share < 1 else ""))
                if surf.get("kind") != kind:
                    raise ValueError(f"{what}: most of the mask shows {note}, a {surf.get('kind')}, not a {kind}: "
                                     f"pass the expected values")
                return surf, note
    inst = frame.truth.instance_id
    if inst is None:
        raise ValueError(f"{what}: the frame has no instance truth: pass the expected values")
    iid, share = _majority(np.asarray(inst)[mask])
    if not iid:
        raise ValueError(f"{what}: the mask shows no object (only background): pass the expected values")
    t = next((o for o in _objects_truth(sc) if o.get("instance_id") == iid), None)
    note = f"object {iid}" + (f" ({100 * share:.1f} % of the mask's pixels)" if share < 1 else "")
    if t is not None:
        if kind == "plane" and isinstance(t.get("plane"), dict):
            return t["plane"], note + f" ({t.get('kind', 'its truth')} plane)"
        if kind == "sphere" and "centre_m" in t and "radius_m" in t:
            return t, note
    raise ValueError(f"{what}: the truth of {note} has no {kind}: pass the expected values")


def _points(frame: Frame, mask: np.ndarray, what: str, minimum: int) -> tuple[np.ndarray, str]:
    n_mask = int(mask.sum())
    valid = mask & frame.valid
    n_valid = int(valid.sum())
    where = f"{n_valid} valid of {n_mask} masked pixels"
    if n_valid < minimum:
        reasons = _reasons(frame, mask & ~frame.valid)
        _fail([f"{what} failed: only {where} (at least {minimum} needed)" + (f"; invalid: {reasons}" if reasons
                                                                               else "")])
    return frame.points_m("world", mask=valid), where


def _reasons(frame: Frame, m: np.ndarray, most: int = 4) -> str:
    if not m.any():
        return ""
    counts = {}
    for f in Invalid:
        if f.value:
            n = int(np.count_nonzero(frame.invalid_reason[m] & f.value))
            if n:
                counts[f.name] = n
    none = int(np.count_nonzero(frame.invalid_reason[m] == 0))
    if none:
        counts["no flag"] = none
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])[:most])


# --------------------------------------------------------------------------- assertions


def _plane_spec(plane) -> tuple[np.ndarray, float]:
    """(unit normal, offset) of ``n . x = offset`` from a dict (``normal`` and ``offset_m`` or ``point_m``), a
    PlaneFit-like object or a ``(normal, offset_m)`` pair."""
    if isinstance(plane, dict):
        n = np.asarray(plane["normal"], float)
        if "offset_m" in plane:
            d = float(plane["offset_m"])
        elif "point_m" in plane:
            d = float(n @ np.asarray(plane["point_m"], float))
        else:
            raise ValueError("a plane dict needs 'normal' and 'offset_m' or 'point_m'")
    elif hasattr(plane, "normal") and hasattr(plane, "offset_m"):
        n, d = np.asarray(plane.normal, float), float(plane.offset_m)
    else:
        n, d = np.asarray(plane[0], float), float(plane[1])
    norm = float(np.linalg.norm(n))
    if n.shape != (3,) or not norm > 0:
        raise ValueError(f"a plane normal must be a non-zero 3-vector, got {n!r}")
    return n / norm, d / norm


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two unoriented directions (0..90 deg), accurate for tiny angles."""
    c = abs(float(a @ b))
    s = float(np.linalg.norm(np.cross(a, b)))
    return math.degrees(math.atan2(s, c))


def assert_plane(frame: Frame, mask, plane=None, *, normal_tol_deg: float = 1e-4, offset_tol_m: float = 1e-6,
                 scene=None, min_points: int = 3) -> dict:
    """Fit a plane (total least squares, ``simsensors.metrology.fit_plane_lsq``) to the frame's valid points in
    ``mask`` (world frame) and compare it with ``plane`` (world: a dict with ``normal`` and ``offset_m`` or
    ``point_m``, a ``(normal, offset_m)`` pair or a PlaneFit; default: the truth of the surface the mask shows).

    Fails when the normals differ by more than ``normal_tol_deg`` or the fitted plane's centroid lies more
    than ``offset_tol_m`` off the expected plane; the message gives both, measured against expected. Returns
    ``{"angle_deg", "offset_m", "rmse_m", "n_points", "fit", "expected"}``."""
    what = "assert_plane"
    mask = _check_mask(frame, mask, what)
    note = "the plane given"
    if plane is None:
        plane, note = _truth_shape(frame, mask, scene, "plane", what)
        note = f"the truth of {note}"
    n_true, d_true = _plane_spec(plane)
    pts, where = _points(frame, mask, what, max(3, int(min_points)))
    try:
        fit = fit_plane_lsq(pts)
    except ValueError as e:
        _fail([f"{what} failed: no plane can be fitted to the {where} ({e})"])
    centroid = pts.mean(axis=0)
    angle = _angle_deg(fit.normal, n_true)
    offset = float(n_true @ centroid - d_true)
    n_fit = fit.normal if float(fit.normal @ n_true) >= 0 else -fit.normal
    res = {"angle_deg": angle, "offset_m": offset, "rmse_m": fit.rmse_m, "n_points": int(len(pts)), "fit": fit,
           "expected": {"normal": n_true.tolist(), "offset_m": d_true}}
    bad_n, bad_d = not angle <= normal_tol_deg, not abs(offset) <= offset_tol_m
    if bad_n or bad_d:
        _fail([f"{what} failed: the plane fitted to {where} is not the expected plane ({note})",
               f"  normal: measured {_vec(n_fit)}, expected {_vec(n_true)}: {angle:.4g} deg apart "
               f"({'>' if bad_n else '<='} tolerance {normal_tol_deg:g} deg)",
               f"  offset: the fit's centroid {_vec(centroid)} m lies {_len(offset)} off the expected plane "
               f"({'>' if bad_d else '<='} tolerance {_len(offset_tol_m)}); measured offset "
               f"{_len(float(n_fit @ centroid))}, expected {_len(d_true)}",
               f"  fit rmse {_len(fit.rmse_m)} over {len(pts)} points"])
    return res


def assert_sphere(frame: Frame, mask, centre_m=None, radius_m: float | None = None, *, centre_tol_m: float = 1e-6,
                  radius_tol_m: float = 1e-6, scene=None, min_points: int = 4) -> dict:
    """Fit a sphere (geometric least squares, ``simsensors.metrology.fit_sphere_lsq``) to the frame's valid points
    in ``mask`` (world frame) and compare it with ``centre_m`` (world) and ``radius_m`` (default: the truth of
    the surface, else the object, the mask shows).

    Fails when the centre lies more than ``centre_tol_m`` from the expected one or the radius differs by more
    than ``radius_tol_m``; the message gives both, measured against expected. Returns ``{"centre_error_m",
    "radius_error_m", "rmse_m", "n_points", "fit", "expected"}``."""
    what = "assert_sphere"
    mask = _check_mask(frame, mask, what)
    note = "the sphere given"
    if centre_m is None or radius_m is None:
        truth, note = _truth_shape(frame, mask, scene, "sphere", what)
        note = f"the truth of {note}"
        centre_m = truth["centre_m"] if centre_m is None else centre_m
        radius_m = truth["radius_m"] if radius_m is None else radius_m
    c_true = np.asarray(centre_m, float)
    r_true = float(radius_m)
    pts, where = _points(frame, mask, what, max(4, int(min_points)))
    try:
        fit = fit_sphere_lsq(pts)
    except ValueError as e:
        _fail([f"{what} failed: no sphere can be fitted to the {where} ({e})"])
    dc = fit.centre_m - c_true
    ec, er = float(np.linalg.norm(dc)), float(fit.radius_m - r_true)
    res = {"centre_error_m": ec, "radius_error_m": er, "rmse_m": fit.rmse_m, "n_points": int(len(pts)), "fit": fit,
           "expected": {"centre_m": c_true.tolist(), "radius_m": r_true}}
    bad_c, bad_r = not ec <= centre_tol_m, not abs(er) <= radius_tol_m
    if bad_c or bad_r:
        _fail([f"{what} failed: the sphere fitted to {where} is not the expected sphere ({note})",
               f"  radius: measured {_len(fit.radius_m)}, expected {_len(r_true)}: off by {_len(er)} "
               f"({'>' if bad_r else '<='} tolerance {_len(radius_tol_m)})",
               f"  centre: measured {_vec(fit.centre_m)} m, expected {_vec(c_true)} m: {_len(ec)} apart "
               f"({'>' if bad_c else '<='} tolerance {_len(centre_tol_m)}; x, y, z off by "
               f"{', '.join(_len(float(v)) for v in dc)})",
               f"  fit rmse {_len(fit.rmse_m)} over {len(pts)} points"])
    return res


#: how many expected standard deviations (beyond the expected bias) a pixel may be off by default
SIGMAS = 4.0
#: the share of the expected valid fraction that must be valid by default
VALID_SHARE = 0.9
#: the share of valid pixels that may lie outside the default tolerance of a noisy sensor: its depth has heavier
#: tails than a Gaussian (measured: 0.24 % of the D415's measured board_demo front-face pixels beyond 4 sigma)
OUTLIER_SHARE = 0.01


def _expected_tolerance(frame: Frame, reg: np.ndarray, truth: np.ndarray, surface: str, incidence_deg: float):
    """The default ``(atol, min_valid, how)`` of :func:`assert_depth_close`: exact for the ideal sensor; for
    others ``|bias| + SIGMAS sigma`` and ``VALID_SHARE x valid_fraction`` of the sensor's expected error band
    (``Sensor.expected_error``, measured on the simulator) at the region's median truth depth."""
    if frame.sensor in ("", "ideal"):
        return 1e-6, 1.0, "exact (the ideal sensor)"
    sensor = make_sensor(frame.sensor, preset=frame.preset)
    z = float(np.median(truth[reg]))
    try:
        band = sensor.expected_error(z, incidence_deg, surface)
    except ValueError as e:
        raise ValueError(f"assert_depth_close: no default tolerance for this frame ({e}); pass atol= and "
                         f"min_valid=") from None
    if band["sigma_m"] is None:
        raise ValueError(f"assert_depth_close: the {frame.sensor} gives (almost) no depth on a {surface} surface at "
                         f"{z:.2f} m in its error band table; pass atol= and min_valid=")
    atol = abs(band["bias_m"]) + SIGMAS * band["sigma_m"]
    how = (f"|bias| {_len(abs(band['bias_m']))} + {SIGMAS:g} sigma {_len(band['sigma_m'])} of the "
           f"{frame.sensor}'s error band at {z:.2f} m ({surface}, {incidence_deg:g} deg; {band['source']})")
    return atol, VALID_SHARE * band["valid_fraction"], how


def assert_depth_close(frame: Frame, *, rtol: float = 0.0, atol: float | None = None, region=None,
                       min_valid: float | None = None, worst: int = 5, surface: str = "matte",
                       incidence_deg: float = 0.0, max_outliers: float | None = None) -> dict:
    """Compare ``frame.depth_m`` with ``frame.truth.depth_m`` pixel by pixel in ``region`` ((H, W) bool; default
    every pixel with a truth surface): each valid pixel must lie within ``atol + rtol * truth`` of the truth, and
    at least the fraction ``min_valid`` of the region's pixels must be valid. The message gives the count of
    pixels off, the largest error and the ``worst`` pixels (u, v, measured, truth, error). Returns
    ``{"n_region", "n_valid", "valid_fraction", "max_abs_error_m", "rmse_m", "tolerance"}``.

    Without ``atol`` / ``min_valid`` the tolerance is exact (1 um, every pixel valid) for the ideal sensor and,
    for the others, ``|bias| + 4 sigma`` and 90 % of the valid fraction of the sensor's expected error band
    (:meth:`simsensors.sensors.base.Sensor.expected_error`, measured on the simulator on flat targets) at the
    region's median truth depth, for ``surface`` (``"matte"`` or ``"dark"``) at ``incidence_deg``: a default
    for flat, fronto-parallel-ish regions of a frame made with the preset's parameters. ``max_outliers`` is the
    share of valid pixels that may lie outside the tolerance: 0 by default with an explicit ``atol`` and for the
    ideal sensor, :data:`OUTLIER_SHARE` (1 %) with a noisy sensor's default tolerance."""
    what = "assert_depth_close"
    truth = np.asarray(frame.truth.depth_m, np.float64)
    has_truth = np.isfinite(truth)
    reg = has_truth if region is None else _check_mask(frame, region, what) & has_truth
    n_region = int(reg.sum())
    if n_region == 0:
        _fail([f"{what} failed: the region holds no pixel with a truth surface"])
    how = "given"
    banded = atol is None and frame.sensor not in ("", "ideal")
    if atol is None or min_valid is None:
        d_atol, d_valid, how = _expected_tolerance(frame, reg, truth, surface, incidence_deg)
        atol = d_atol if atol is None else atol
        min_valid = d_valid if min_valid is None else min_valid
    if max_outliers is None:
        max_outliers = OUTLIER_SHARE if banded else 0.0
    valid = reg & frame.valid
    n_valid = int(valid.sum())
    frac = n_valid / n_region
    depth = frame.depth_m.astype(np.float64)
    err = np.where(valid, depth - truth, 0.0)
    tol = atol + rtol * np.abs(truth)
    bad = valid & (np.abs(err) > tol)
    res = {"n_region": n_region, "n_valid": n_valid, "valid_fraction": frac,
           "max_abs_error_m": float(np.abs(err[valid]).max()) if n_valid else float("nan"),
           "rmse_m": float(np.sqrt(np.mean(err[valid] ** 2))) if n_valid else float("nan"),
           "tolerance": {"atol_m": float(atol), "rtol": float(rtol), "min_valid": float(min_valid),
                         "max_outliers": float(max_outliers), "from": how},
           "outlier_share": float(bad.sum() / n_valid) if n_valid else 0.0}
    lines = []
    if frac < min_valid or n_valid == 0:
        reasons = _reasons(frame, reg & ~frame.valid)
        lines.append(f"  valid: {n_valid} of {n_region} pixels ({100 * frac:.2f} %), expected at least "
                     f"{100 * min_valid:.2f} %" + (f"; invalid: {reasons}" if reasons else ""))
    if bad.any() and res["outlier_share"] > max_outliers:
        nb = int(bad.sum())
        lines.append(f"  depth: {nb} of {n_valid} valid pixels ({100 * nb / n_valid:.2f} %, at most "
                     f"{100 * max_outliers:g} % allowed) off the truth by more "
                     f"than atol {_len(atol)} + rtol {rtol:g} x truth; largest error {_len(res['max_abs_error_m'])}, "
                     f"rmse {_len(res['rmse_m'])}")
        vv, uu = np.nonzero(bad)
        order = np.argsort(-np.abs(err[vv, uu]), kind="stable")[:max(0, int(worst))]
        lines.append("  worst pixels (u, v): measured, truth, error, tolerance")
        for k in order:
            v, u = int(vv[k]), int(uu[k])
            lines.append(f"    ({u}, {v}): {_len(depth[v, u])}, {_len(truth[v, u])}, {_len(err[v, u])}, "
                         f"{_len(tol[v, u])}")
    if lines:
        _fail([f"{what} failed over {n_region} pixels" + (" of the region" if region is not None else
                                                           " with a truth surface")] + lines
              + [f"  tolerance: {how}"])
    return res
