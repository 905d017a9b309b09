"""Thesis study measures: the ROI of each artefact in a frame and the thesis' measures on it, one function per
experiment (:data:`MEASURES`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ...geometry import backproject, invert_transform, transform_points
from ...metrology import multiview as MV, roi as R
from ...metrology.fits import fit_sphere_ransac
from ...metrology.iso import (
    PROBING_SHELL_HALF_WIDTH,
    VDI_TRIM_FRACTION,
    flatness,
    probing_crop,
    sphere_probing,
    sphere_spacing_deviations,
)
from ...metrology.measures import (
    concave_profile_error,
    distance_error,
    flat_form_error,
    sphere_radius_error,
    sphere_spacing_error,
)
from ...metrology.registration import apply_transform
from ...scene.artefacts import sample_cuboid_top
from ...sensors.base import seed_sequence
from .plan import (
    CUBOID_EDGE_MARGIN_M,
    MAX_FIT_POINTS,
    MM,
    PEDAL_MIN_HEIGHT_M,
    PLANE_RANSAC_ITERATIONS,
    PROFILE_SPACING_M,
    SPHERE_MIN_POINTS,
    SPHERE_RANSAC_ITERATIONS,
    StudyConfig,
    Unit,
    _fingerprint,
    _load_unit_scene,
    _pedal_indices,
    _read_part,
    _scene_meta_and_name,
    capture_seed,
)


def _rng(unit: Unit, config: StudyConfig, *keys) -> np.random.Generator:
    return seed_sequence(config.seed, "metrology", unit.key, *keys)


def _base_row(unit: Unit, roi: str, seed: int) -> dict:
    m = unit.meta
    return {"experiment": unit.experiment, "sensor": unit.sensor, "preset": unit.preset_label,
            "scene": unit.scene_name, "artefact": m.get("artefact") or "", "material": m.get("material") or "",
            "distance_mm": m.get("distance_mm"), "angle_deg": m.get("angle_deg"), "pocket": m.get("pocket") or "",
            "sphere_set": m.get("sphere_set") or "", "pipeline": "", "roi": roi, "seed": seed, "note": ""}


def _row(base: dict, metric: str, value, unit: str, n_points: int | None, note: str = "", **over) -> dict:
    r = dict(base)
    r.update(over)
    v = float(value) if value is not None else float("nan")
    notes = [n for n in (note, r.get("note", "")) if n]
    r.update({"metric": metric, "value": v, "unit": unit, "n_points": int(n_points) if n_points is not None else "",
              "note": "; ".join(dict.fromkeys(notes))})
    return r


def _subsample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    if points.shape[0] <= n:
        return points
    idx = np.sort(rng.choice(points.shape[0], size=n, replace=False))
    return points[idx]


def _world_to_cam(frame) -> np.ndarray:
    return invert_transform(frame.T_world_cam)


# --------------------------------------------------------------------------- experiments


def _sphere_truths(scene):
    """``[(centre_world (3,), radius_m, material, instance_id, label)]`` of every sphere to fit."""
    out = []
    for o in scene.objects:
        t = o.truth
        if isinstance(t, dict) and "spheres" in t:
            for k, s in enumerate(t["spheres"]):
                out.append((np.asarray(s["centre_m"], float), float(s["radius_m"]), s.get("material", o.material),
                            int(s["instance_id"]), s.get("seat", f"S{k + 1}")))
        elif o.kind == "sphere":
            out.append((np.asarray(t["centre_m"], float), float(t["radius_m"]), o.material, int(o.instance_id),
                        f"S{len(out) + 1}"))
    return out


def measure_spheres(unit, scene, sensor, config, rng):
    """E_r, E_s, PF, PS, SD of one top-down shot of the sphere holder."""

    spheres = _sphere_truths(scene)
    if not spheres:
        raise ValueError("scene has no spheres (sphere_holder truth or sphere objects)")
    frame = sensor.capture(scene, seed=capture_seed(config.seed, unit.scene_name))
    Tcw = _world_to_cam(frame)
    fitted, true_c, true_r, n_pts, details, probes, methods = [], [], [], [], [], [], set()
    probe_true_c, probe_n, cropped, probe_lost = [], [], [], []
    failures = 0
    for centre, radius, material, iid, label in spheres:
        tmask = R.instance_mask(frame, [iid])

        def seg(fr, window, r=radius, tm=tmask):
            # "segmented out from the background by depth" (thesis 4.4): the cut lies between the sphere
            # and the holder's plate around it, halfway from the sphere's equator (nearest measured surface
            # + r) to the plate's measured depth in a ring around the sphere, so the rim a sensor distorts
            # stays in (as it did for the thesis) unless it reads as deep as the plate
            d = fr.depth_m
            valid = window & np.isfinite(d)
            if not valid.any():
                return valid
            z0 = float(np.percentile(d[valid], 2.0))
            far = z0 + r
            ring = R.ring_mask(tm, 4, 12) & np.isfinite(d)
            if ring.any():
                far += 0.5 * max(0.0, float(np.median(d[ring])) - far)
            return R.segment_depth_band(fr, window, z0 - 0.005, far)

        roi = R.select_roi(frame, tmask, config.roi, depth_segmenter=seg)
        methods.add(roi.method)
        pts = frame.points_m("camera", mask=roi.mask)
        c_cam = Tcw[:3, :3] @ centre + Tcw[:3, 3]
        d = {"seat": label, "material": material, "radius_mm": radius * MM, "n_points": int(pts.shape[0])}
        n_pts.append(pts.shape[0])
        if pts.shape[0] < SPHERE_MIN_POINTS:
            failures += 1
            d["fit"] = f"too few points ({pts.shape[0]} < {SPHERE_MIN_POINTS})"
            details.append(d)
            continue
        thr = max(0.0015, 0.1 * radius)
        try:
            fit = fit_sphere_ransac(pts, thr, SPHERE_RANSAC_ITERATIONS, rng,
                                    radius_range_m=(0.5 * radius, 2.0 * radius))
        except ValueError as e:
            failures += 1
            d["fit"] = f"RANSAC failed: {e}"
            details.append(d)
            continue
        if not (0.5 * radius <= fit.radius_m <= 2.0 * radius):
            # the least-squares refinement left the radius range RANSAC searched: a flat or shapeless cap
            failures += 1
            d["fit"] = f"fit diverged (radius {fit.radius_m * MM:.1f} mm for a true {radius * MM:.1f} mm)"
            details.append(d)
            continue
        fitted.append(fit)
        true_c.append(c_cam)
        true_r.append(radius)
        # ISO-style probing on the points of the sphere as the sensor located it (iso.probing_crop): the ROI's
        # pixels that read another surface (limb ring, multipath tail) are left out and their share reported
        crop = probing_crop(pts, fit.centre_m, fit.radius_m, PROBING_SHELL_HALF_WIDTH * radius)
        d["probing_cropped_share"] = float(1.0 - crop.mean())
        cropped.append(d["probing_cropped_share"])
        why = None
        if int(crop.sum()) < SPHERE_MIN_POINTS:
            why = f"too few points in the probing crop ({int(crop.sum())} < {SPHERE_MIN_POINTS})"
        else:
            try:
                pr = sphere_probing(pts[crop], 2.0 * radius, trim_fraction=VDI_TRIM_FRACTION)
            except ValueError as e:
                why = f"least-squares fit failed: {e}"
            else:
                if 0.5 * radius <= pr.fit.radius_m <= 2.0 * radius:
                    probes.append(pr)
                    probe_true_c.append(c_cam)
                    probe_n.append(int(crop.sum()))
                    d.update({"PF_mm": pr.form_m * MM, "PS_mm": pr.size_m * MM})
                else:
                    # a flat or shapeless cap: the unconstrained LSQ sphere runs off towards a plane
                    why = (f"least-squares sphere degenerate (radius {pr.fit.radius_m * MM:.1f} mm for a true "
                           f"{radius * MM:.1f} mm)")
        if why:
            d["iso"] = why
            probe_lost.append(f"{label}: {why}")
        d.update({"fit": "ok", "radius_fit_mm": fit.radius_m * MM,
                  "centre_error_mm": float(np.linalg.norm(fit.centre_m - c_cam)) * MM})
        details.append(d)
    roi_used = "+".join(sorted(methods))
    base = _base_row(unit, roi_used, config.seed)
    n_total = int(sum(n_pts))
    rows = []
    note = f"{failures} of {len(spheres)} sphere fits failed" if failures else ""
    if fitted:
        rows.append(_row(base, "E_r", sphere_radius_error(fitted, true_r) * MM, "mm", n_total, note))
    else:
        rows.append(_row(base, "E_r", None, "mm", n_total, note or "no sphere could be fitted"))
    if len(fitted) >= 2:
        tc = np.array(true_c)
        fc = np.array([f.centre_m for f in fitted])
        rows.append(_row(base, "E_s", sphere_spacing_error(fc, tc) * MM, "mm", n_total, note))
    else:
        rows.append(_row(base, "E_s", None, "mm", n_total, "fewer than two spheres fitted"))
    # PF, PS, SD: least-squares fits on the probing crops; their n_points count the points those fits used
    pnote = (f"; {len(probe_lost)} of {len(fitted)} located spheres left out ({'; '.join(probe_lost)})"
             if probe_lost else "")
    n_probe = int(sum(probe_n))
    if len(probes) >= 2:
        # SD from the least-squares centres, like PF and PS
        sd = sphere_spacing_deviations(np.array([p.fit.centre_m for p in probes]), np.array(probe_true_c))
        k = int(np.argmax(np.abs(sd.deviation_m)))
        rows.append(_row(base, "SD", sd.deviation_m[k] * MM, "mm", n_probe,
                         "largest |SD| over the sphere pairs" + pnote))
    else:
        rows.append(_row(base, "SD", None, "mm", n_probe, "fewer than two least-squares spheres" + pnote))
    if probes:
        rows.append(_row(base, "PF", max(p.form_m for p in probes) * MM, "mm", n_probe,
                         "largest PF over the spheres" + pnote))
        ps = [p.size_m for p in probes]
        rows.append(_row(base, "PS", ps[int(np.argmax(np.abs(ps)))] * MM, "mm", n_probe,
                         "largest |PS| over the spheres" + pnote))
    else:
        why = "no sphere could be fitted" if not fitted else "no least-squares sphere" + pnote
        rows.append(_row(base, "PF", None, "mm", n_probe, why))
        rows.append(_row(base, "PS", None, "mm", n_probe, why))
    shell = (f"the shell of +-{PROBING_SHELL_HALF_WIDTH:g} nominal radii about the RANSAC sphere")
    if cropped:
        rows.append(_row(base, "probing_cropped", float(np.mean(cropped)), "1", n_total,
                         f"mean share of the located spheres' ROI points outside the probing crop ({shell})"))
    else:
        rows.append(_row(base, "probing_cropped", None, "1", n_total, "no sphere could be fitted"))
    rows.append(_row(base, "points_per_sphere", float(np.mean(n_pts)), "count", n_total))
    rows.append(_row(base, "fit_failures", failures, "count", n_total))
    return rows, {}, {"spheres": details}


def _plane_target(scene):
    """The planar target object (first object whose truth has a plane) and the ROI rectangle."""
    for o in scene.objects:
        t = o.truth
        if isinstance(t, dict) and "plane" in t:
            return o, t
    raise ValueError("scene has no planar target (an object whose truth has 'plane')")


# depth segmentation of a board or wall (roi "depth" / "segment" without a colour image): the band spans
# these percentiles of the measured depths of the artefact's interior (its outline eroded by this many
# pixels), padded by max(50 mm, 3 % of the depth). Choices of this project, not the thesis' (it gives none).
PLANE_SEGMENT_EROSION_PX = 3
# the truth ROI of a board or wall leaves out this many pixels along the artefact's outline (see _plane_roi):
# at 3 m / 0 deg the one-pixel ring held 3 % of the board's pixels and half of the ToF's and the D415's E_f
# (22.6 -> 10.4 mm, 16.3 -> 8.8 mm; the ToF's ring reads +291 mm; measured). Choice of this project.
PLANE_TRUTH_OUTLINE_PX = 1
PLANE_SEGMENT_PERCENTILES = (1.0, 99.0)
# the thesis segmented the ToF's board "by depth and intensity" (its 4.5): under "segment" a camera with an
# amplitude image and no colour image also keeps only pixels returning at least this share of the light of
# the dimmest part (this percentile) of the artefact's interior (roi.segment_intensity_floor). Choices of
# this project: half, i.e. a mixed outline pixel that sees more background than board drops out.
PLANE_SEGMENT_INTENSITY_SHARE = 0.5
PLANE_SEGMENT_INTENSITY_PERCENTILE = 5.0


def _plane_roi(scene, meta, frame, method, outline: bool | None = None):
    """(truth mask, Roi) of a board or wall shot: the truth pixels of its front face cut to the ROI rectangle
    of the scene meta, and the ROI by ``method`` (:func:`simsensors.metrology.roi.select_roi`).

    When the study's ROI is the truth (``outline``; default: ``method == "truth"``) both leave out the
    face's outline: pixels with a 4-neighbour off the artefact's front face, on another object or on its own
    side faces (:data:`PLANE_TRUTH_OUTLINE_PX`). Their footprint straddles the edge, so any camera mixes the background
    into them (a ToF's flying pixels, a stereo window over the edge); they measure the edge, not the face's
    flatness, and the thesis' segmentation dropped them too. The segmentation methods search around the
    whole face."""

    obj, truth = _plane_target(scene)
    roi_meta = (meta or {}).get("roi") or {}
    normal = np.asarray(roi_meta.get("normal", truth["plane"]["normal"]), float)
    centre = np.asarray(roi_meta.get("centre_m", truth.get("front_centre_m", obj.position_m)), float)
    size = roi_meta.get("size_m", truth.get("size_m", [0.8, 0.6])[:2])
    inst = R.instance_mask(frame, [obj.instance_id, *obj.part_ids])
    tmask = (inst & R.facing_mask(frame, normal)
             & R.plane_rectangle_mask(frame, centre, obj.R[:, 0], obj.R[:, 1], (size[0] / 2.0, size[1] / 2.0)))
    if outline is None:
        outline = method == "truth"
    if outline and PLANE_TRUTH_OUTLINE_PX > 0:
        # the face's own outline: also the crease to the board's side faces (same instance) at incidence
        tmask &= ~R.grow_mask(~(inst & R.facing_mask(frame, normal)), PLANE_TRUTH_OUTLINE_PX)

    def seg(fr, window):
        # the band an operator reads off the MEASURED depth of the artefact (the thesis' ToF ROI): the
        # measured depths of its interior, away from the mixed pixels of its outline, widened by a pad.
        # A band from the true depth would drop a board the sensor reads biased (ToF multipath: +0.25 m
        # at 3 m) and keep only its noise tail.
        core = ~R.grow_mask(~tmask, PLANE_SEGMENT_EROSION_PX) & np.isfinite(fr.depth_m)
        if np.count_nonzero(core) < 20:
            core = tmask & np.isfinite(fr.depth_m)
        if not core.any():
            return np.zeros_like(tmask)
        lo, hi = np.percentile(fr.depth_m[core], PLANE_SEGMENT_PERCENTILES)
        pad = max(0.05, 0.03 * float(hi))
        band = R.segment_depth_band(fr, window, float(lo) - pad, float(hi) + pad, seed=core)
        inten = (fr.images or {}).get("intensity")
        if method == "segment" and inten is not None and np.shape(inten) == band.shape:
            band = R.components_touching(
                R.segment_intensity_floor(inten, band, core, share=PLANE_SEGMENT_INTENSITY_SHARE,
                                          percentile=PLANE_SEGMENT_INTENSITY_PERCENTILE), core)
        return band

    return tmask, R.select_roi(frame, tmask, method, depth_segmenter=seg)


# the study run_unit is working for: lets a wall unit read the ROI mask its board unit saved (same sensor,
# preset, seed and code: the same mask a fresh capture gives, without the capture)
_RUN_CONTEXT: dict = {}


def _saved_board_mask(unit: Unit):
    """``(mask, method)`` the board unit of ``unit.roi_scene`` saved in this study's parts, if that part is
    current (its fingerprint under this study's configuration); else None."""
    parts_dir, config = _RUN_CONTEXT.get("parts_dir"), _RUN_CONTEXT.get("config")
    if parts_dir is None or config is None or unit.roi_scene is None:
        return None
    bname, bref = unit.roi_scene
    bunit = Unit("board", unit.sensor, unit.preset, bname, bref, {}, False, unit.repeat)  # key, fingerprint
    part = _read_part(Path(parts_dir), bunit.key)
    if not part or part.get("status") != "ok" or part.get("fingerprint") != _fingerprint(bunit, config):
        return None
    try:
        with np.load(Path(parts_dir) / f"{bunit.key}.npz") as z:
            return np.asarray(z["roi_mask"], bool), str(z["roi_method"])
    except (OSError, KeyError, ValueError):
        return None


def measure_plane(unit, scene, sensor, config, rng):
    """E_d, E_d_vs_truth, E_f (with spread), F and the valid share of one board or wall shot. Under a
    segmentation ROI a wall shot takes the ROI mask of the board shot at the same distance and angle
    (``unit.roi_scene``), as the thesis did."""

    frame = sensor.capture(scene, seed=capture_seed(config.seed, unit.scene_name))
    board_mask = unit.experiment == "wall" and config.roi != "truth" and unit.roi_scene is not None
    tmask, roi = _plane_roi(scene, unit.meta, frame, "truth" if board_mask else config.roi,
                            outline=config.roi == "truth")
    if unit.experiment == "wall" and config.roi != "truth":
        if board_mask:
            # the thesis' wall ROI: the mask of the board shot at the same distance and angle, segmented the
            # same way (its section 4.5); same capture seed as the board's own unit, so the same mask
            bname, bref = unit.roi_scene
            saved = _saved_board_mask(unit)
            if saved is None:
                try:
                    bscene = _load_unit_scene(Unit("board", unit.sensor, unit.preset, bname, bref, {}))
                    bmeta = _scene_meta_and_name(bref)[1]
                except Exception as e:  # noqa: BLE001 - name the lookup the wall's ROI depends on
                    raise ValueError(f"the board shot {bname!r} that gives this wall shot its ROI mask does not "
                                     f"load: {type(e).__name__}: {e}") from e
                bframe = sensor.capture(bscene, seed=capture_seed(config.seed, bname))
                _, broi = _plane_roi(bscene, bmeta, bframe, config.roi, outline=False)
                saved = (np.asarray(broi.mask, bool), broi.method)
            if saved[0].shape != frame.depth_m.shape:
                raise ValueError(f"the board shot {bname}'s ROI mask is {saved[0].shape}, the wall's grid "
                                 f"{frame.depth_m.shape}: the mask cannot be reused")
            roi = R.Roi(saved[0].copy(), f"{saved[1]} (board mask)",
                        f"the ROI mask of the board shot {bname}, as the thesis reused it for the wall")
        else:
            roi = R.Roi(roi.mask, roi.method, "no board shot at this distance and angle: the wall segmented alone")
    base = _base_row(unit, roi.method, config.seed)
    sel = roi.mask & np.isfinite(frame.depth_m)
    pts = frame.points_m("camera", mask=roi.mask)
    n = int(pts.shape[0])
    n_truth = int(np.count_nonzero(tmask))
    rows = [_row(base, "valid_share", n / n_truth if n_truth else None, "1", n,
                 f"valid points over the {n_truth} truth pixels of the ROI")]
    # a board shot under a segmentation ROI keeps its mask for the wall shot at its distance and angle
    keep = ({"roi_mask": np.asarray(roi.mask, bool), "roi_method": np.array(roi.method)}
            if unit.experiment == "board" and config.roi != "truth" else {})
    figdata = dict(keep)
    if n < 3:
        for m in ("E_d", "E_d_vs_truth", "E_f", "F"):
            rows.append(_row(base, m, None, "mm", n, "fewer than 3 valid points in the ROI"))
        return rows, figdata, {"roi_note": roi.note}
    d = float(unit.meta.get("distance_mm") or 0.0) / MM
    if d > 0:
        rows.append(_row(base, "E_d", distance_error(pts, d) * MM, "mm", n, roi.note))
    tz = frame.truth.depth_m[sel].astype(np.float64)
    mz = frame.depth_m[sel].astype(np.float64)
    ok = np.isfinite(tz)
    if ok.any():
        rows.append(_row(base, "E_d_vs_truth", float(np.mean(tz[ok] - mz[ok])) * MM, "mm", int(ok.sum())))
    sub = _subsample(pts, MAX_FIT_POINTS, rng)
    note = f"fitted on {sub.shape[0]} of {n} points" if sub.shape[0] < n else ""
    try:
        ff = flat_form_error(sub, rng, iterations=PLANE_RANSAC_ITERATIONS)
        st = ff.stats
        abs_r = np.abs(ff.residuals_m)
        rows.append(_row(base, "E_f", ff.mean_abs_m * MM, "mm", n, note))
        # the thesis' formula (its eq. 3.5): |z - Z(x, y)| to the same plane, i.e. the perpendicular residual
        # over |n_z|; equal at 0 deg, 2x at 60 deg (what its figures of E_f against the angle show)
        nz = abs(float(ff.fit.normal[2]))
        if nz > 1e-6:
            rows.append(_row(base, "E_f_z", ff.mean_abs_m / nz * MM, "mm", n,
                             "thesis eq. 3.5: distance along z to the fitted plane"))
        rows.append(_row(base, "E_f_std", st.std_m * MM, "mm", n))
        for name, q in (("E_f_p05", 5), ("E_f_q1", 25), ("E_f_median", 50), ("E_f_q3", 75), ("E_f_p95", 95)):
            rows.append(_row(base, name, float(np.percentile(abs_r, q)) * MM, "mm", n))
    except ValueError as e:
        rows.append(_row(base, "E_f", None, "mm", n, f"plane fit failed: {e}"))
    try:
        rows.append(_row(base, "F", flatness(sub, trim_fraction=VDI_TRIM_FRACTION) * MM, "mm", n,
                         "LSQ plane, 0.3 % of the points trimmed (VDI/VDE 2634-2)"))
    except ValueError as e:
        rows.append(_row(base, "F", None, "mm", n, str(e)))
    # side view (thesis fig. 4.11): x-z of the ROI points and of the truth, subsampled
    side = _subsample(pts, 4000, rng)
    tpts = _truth_points(frame, tmask)
    tside = _subsample(tpts, 2000, rng) if tpts.shape[0] else np.empty((0, 3))
    figdata = {"side_xz": side[:, [0, 2]].astype(np.float32), "truth_xz": tside[:, [0, 2]].astype(np.float32),
               **keep}
    return rows, figdata, {"roi_note": roi.note}


def _truth_points(frame, mask) -> np.ndarray:
    return backproject(frame.truth.depth_m, frame.intrinsics, mask)


def _cuboid_target(scene):
    for o in scene.objects:
        t = o.truth
        if isinstance(t, dict) and "pocket" in t and "top_face" in t:
            return o, t
    raise ValueError("scene has no cut-out cuboid (an object whose truth has 'top_face' and 'pocket')")


def measure_cuboid(unit, scene, sensor, config, rng):
    """E_p of one top-down shot of a cut-out cuboid, with the measured pocket depth.

    The ROI's points, taken into the model frame by the truth pose, are cropped to the top face (less
    :data:`CUBOID_EDGE_MARGIN_M`) and registered to the model's top profile by point-to-point ICP; every
    registered point inside the cut-out's outline counts (floor, wall and mixed pixels; see
    :func:`~simsensors.metrology.measures.concave_profile_error`). ``E_p`` is the definition's limit for an
    infinitely dense model (height difference to the model point at the same x-y), ``E_p_sampled`` the finite
    version with the model sampled every :data:`PROFILE_SPACING_M` (about 0.38 x that spacing larger)."""

    obj, truth = _cuboid_target(scene)
    T_world_model = np.asarray(truth["T_world_obj"], float)
    T_model_world = invert_transform(T_world_model)
    sx, sy, sz = (float(v) for v in truth["size_m"])
    pk = truth["pocket"]
    w, l, depth = float(pk["width_m"]), float(pk["length_m"]), float(pk["depth_m"])
    frame = sensor.capture(scene, seed=capture_seed(config.seed, unit.scene_name))
    ids = [obj.instance_id, *obj.part_ids]
    tmask = R.instance_mask(frame, ids)

    def seg(fr, window):
        return R.segment_depth_band(fr, window, band_m=depth + 0.008)

    roi = R.select_roi(frame, tmask, config.roi, depth_segmenter=seg)
    base = _base_row(unit, roi.method, config.seed)
    pts = frame.points_m("world", mask=roi.mask)
    pm = transform_points(T_model_world, pts) if pts.shape[0] else np.empty((0, 3))
    keep = ((np.abs(pm[:, 0]) <= sx / 2 - CUBOID_EDGE_MARGIN_M) & (np.abs(pm[:, 1]) <= sy / 2 - CUBOID_EDGE_MARGIN_M)
            & (pm[:, 2] >= sz - depth - 0.01) & (pm[:, 2] <= sz + 0.01))
    scan = pm[keep]
    n = int(scan.shape[0])
    model_w, in_pocket_model = sample_cuboid_top(truth, PROFILE_SPACING_M)
    model = transform_points(T_model_world, model_w)

    def pocket(xy):
        return (np.abs(xy[:, 0]) < w / 2) & (np.abs(xy[:, 1]) < l / 2)

    rows, figdata = [], {}
    if n < 10:
        note = f"only {n} top-face points"
        for m in ("E_p", "pocket_depth"):
            rows.append(_row(base, m, None, "mm", n, note))
        rows.append(_row(base, "pocket_points", 0, "count", n, note))
        return rows, figdata, {}
    try:
        res = concave_profile_error(scan, model, pocket, register=True, max_corr_m=0.005, icp_method="point_to_point",
                                    dense_limit=True)
        sampled = concave_profile_error(scan, model, pocket, register=False, init=np.asarray(res.registration.T))
    except ValueError as e:
        note = f"pocket not measured: {e}"
        rows.append(_row(base, "E_p", None, "mm", n, note))
        rows.append(_row(base, "pocket_depth", None, "mm", n, note))
        rows.append(_row(base, "pocket_points", 0, "count", n, note))
        return rows, figdata, {}
    moved = res.registered_scan_m
    inside = res.in_pocket
    n_in = int(np.count_nonzero(inside))
    measured_depth = float(np.median(sz - moved[inside, 2]))
    rows.append(_row(base, "E_p", res.mean_m * MM, "mm", n_in, f"{n} top-face points, {n_in} in the pocket"))
    rows.append(_row(base, "E_p_std", res.stats.std_m * MM, "mm", n_in))
    rows.append(_row(base, "E_p_sampled", sampled.mean_m * MM, "mm", n_in,
                     f"3-D distance to the nearest of the model samples {PROFILE_SPACING_M * MM:.1f} mm apart "
                     "(thesis' finite version of E_p)"))
    rows.append(_row(base, "pocket_depth", measured_depth * MM, "mm", n_in, f"true depth {depth * MM:.1f} mm"))
    rows.append(_row(base, "pocket_points", n_in, "count", n))
    # profile side view (thesis fig. 4.17): mean height along the pocket's long axis through its centre
    along, across, half = (1, 0, w / 2) if l >= w else (0, 1, l / 2)
    extent = (sy if along == 1 else sx) / 2
    edges = np.arange(-extent, extent + 1e-9, 0.001)
    strip = np.abs(moved[:, across]) < half
    mstrip = np.abs(model[:, across]) < half
    prof = _binned_mean(moved[strip, along], moved[strip, 2], edges)
    mprof = _binned_mean(model[mstrip, along], model[mstrip, 2], edges)
    figdata = {"profile_edges_m": edges.astype(np.float32), "profile_z_m": prof.astype(np.float32),
               "model_z_m": mprof.astype(np.float32), "top_z_m": np.float32(sz)}
    return rows, figdata, {}


def _binned_mean(x, y, edges):
    idx = np.digitize(x, edges) - 1
    nb = len(edges) - 1
    ok = (idx >= 0) & (idx < nb)
    s = np.bincount(idx[ok], weights=y[ok], minlength=nb)
    c = np.bincount(idx[ok], minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(c > 0, s / np.maximum(c, 1), np.nan)


class _DepthView:
    """The parts of a Frame the multi-view pipelines need (keeps 100 frames light in memory)."""

    def __init__(self, frame):
        self.depth_m = frame.depth_m
        self.intrinsics = frame.intrinsics
        self.T_world_cam = frame.T_world_cam

    def points_m(self, frame: str = "camera", mask=None):
        return backproject(self.depth_m, self.intrinsics, mask)


def _pedal_target(scene):
    for o in scene.objects:
        if o.kind == "pedal":
            return o
    for o in scene.objects:
        t = o.truth
        if isinstance(t, dict) and "mesh_path" in t:
            return o
    raise ValueError("scene has no pedal (an object of kind 'pedal' or with a reference mesh)")


def measure_pedal(unit, scene, sensor, config, rng):
    """Multi-view scan of the pedal: fuse with each pipeline, register to the reference, E_m."""

    obj = _pedal_target(scene)
    V, F, _ = MV.object_mesh(obj)
    views, masks, idx, (methods, notes) = _pedal_views(unit, scene, sensor, config, rng)
    return _pedal_fuse(unit, scene, config, rng, views, masks, idx, methods, notes, V, F)


#: unit key -> (captured trajectory, rng state after it) or the exception the capture raised; filled by
#: :func:`run_unit_group` for pedal units captured in lockstep, consumed by :func:`_pedal_views`
_PRECAPTURED: dict = {}
#: unit key -> (wall s, CPU s) its lockstep capture took (the first preset's share includes the render it
#: shares with the others); added to the unit's part by :func:`run_unit`
_PRECAPTURE_COST: dict = {}


def _pedal_views(unit, scene, sensor, config, rng):
    """Capture the pedal trajectory: ``(views, roi masks, pose indices, (roi methods, roi notes))``.

    If :func:`run_unit_group` captured it already (in lockstep with the unit's other presets), that
    result is handed out and ``rng`` is put into the state the capture left it in, so the rest of the
    unit draws exactly what it draws when the unit runs alone."""
    pre = _PRECAPTURED.pop(unit.key, None)
    if pre is not None:
        if isinstance(pre, BaseException):
            raise pre
        result, state = pre
        rng.bit_generator.state = state
        return result
    gen = _pedal_capture(unit, scene, sensor, config, rng)
    while True:
        try:
            next(gen)
        except StopIteration as stop:
            return stop.value


def _pedal_capture(unit, scene, sensor, config, rng):
    """Generator behind :func:`_pedal_views`: yields after each frame, returns its result."""

    obj = _pedal_target(scene)
    poses = list(scene.trajectory)
    if not poses:
        raise ValueError("the pedal scene has no trajectory")
    idx = _pedal_indices(unit, config, len(poses))
    poses = [poses[i] for i in idx]
    seed0 = capture_seed(config.seed, unit.scene_name)
    ids = [obj.instance_id, *obj.part_ids]
    base = obj.truth.get("base_plane") if isinstance(obj.truth, dict) else None
    views, masks, methods, notes = [], [], set(), set()
    stream = {} if config.pedal_stream else None
    for i, T in enumerate(poses):
        fr = sensor.capture(scene, seed=seed0 + i, pose=T, stream=stream)
        tmask = R.instance_mask(fr, ids)

        def seg(f, window, tm=tmask):
            support = R.ring_mask(tm, 6, 30)
            return R.segment_above_support(f, window, support, PEDAL_MIN_HEIGHT_M, rng)

        # "segment" (the thesis' way) is the height above the test bed here: the thesis segmented the
        # background out of its scans; a colour threshold on a grey cast pedal on a grey bed is not that
        roi = R.select_roi(fr, tmask, "depth" if config.roi == "segment" else config.roi, depth_segmenter=seg)
        mask = roi.mask
        if base is not None and roi.method in ("truth", "colour"):
            # background segmented out, as the thesis did with its scans (see PEDAL_MIN_HEIGHT_M)
            mask = mask & R.above_plane_mask(fr, base["normal"], base["offset_m"], PEDAL_MIN_HEIGHT_M)
        methods.add(roi.method)
        if roi.note:
            notes.add(roi.note)
        views.append(_DepthView(fr))
        masks.append(mask)
        del fr
        yield i
    return views, masks, idx, (methods, notes)


def _pedal_fuse(unit, scene, config, rng, views, masks, idx, methods, notes, V, F):
    """Fuse the captured views with each pipeline, register to the reference mesh (V, F), E_m rows."""

    T0 = views[0].T_world_cam
    n_roi = [int(np.count_nonzero(m & np.isfinite(v.depth_m))) for v, m in zip(views, masks)]
    details = {"n_frames": len(views), "pose_indices": idx, "roi_points_per_frame": n_roi}
    if sum(n_roi) == 0:
        base = _base_row(unit, "+".join(sorted(methods)), config.seed)
        rows = [_row(dict(base, pipeline=p), "E_m", None, "mm", 0,
                     "no valid point of the pedal (above the test bed) in any frame") for p in config.pipelines]
        return rows, {}, details
    clouds = [MV.frame_cloud(v, m) for v, m in zip(views, masks)]
    base = _base_row(unit, "+".join(sorted(methods)), config.seed)
    if unit.reduced_pedal:
        base["note"] = (f"ablation preset: {len(views)} of {len(scene.trajectory)} frames (the quick selection) "
                        "to keep the full study within its time budget")
    rows, figdata = [], {}
    for pipe in config.pipelines:
        pb = dict(base, pipeline=pipe)
        try:
            if pipe == "thesis":
                res = MV.thesis_fusion(clouds)
            elif pipe == "open3d":
                res = MV.open3d_fusion(views, masks, clouds=clouds)
            elif pipe == "true_poses":
                rel = [invert_transform(T0) @ v.T_world_cam for v in views]
                res = MV.open3d_fusion(views, masks, poses=rel)
            else:
                raise ValueError(f"unknown pipeline {pipe!r}")
        except Exception as e:  # noqa: BLE001 - a pipeline failing is a result of the study
            rows.append(_row(pb, "E_m", None, "mm", 0, f"pipeline failed: {type(e).__name__}: {e}"))
            continue
        if res.n_points < 3:
            rows.append(_row(pb, "E_m", None, "mm", res.n_points, "the fused scan is empty"))
            continue
        ev = MV.evaluate_scan(res.points_m, V, F, T0, rng)
        note = "" if ev.registered else f"registration to the reference failed (ICP fitness {ev.fitness:.2f})"
        if res.n_lost:
            note = (note + "; " if note else "") + f"{res.n_lost} of {res.n_frames - 1} frame-to-frame ICP steps lost"
        rows.append(_row(pb, "E_m", ev.e_m_m * MM, "mm", res.n_points, note))
        rows.append(_row(pb, "E_m_median", ev.stats.median_m * MM, "mm", res.n_points))
        rows.append(_row(pb, "E_m_sampled", ev.sampled_mean_m * MM, "mm", res.n_points,
                         "nearest of 60000 uniform mesh samples (thesis' finite version of E_m)"))
        rows.append(_row(pb, "registration_fitness", ev.fitness, "1", res.n_points))
        rows.append(_row(pb, "frames_lost", res.n_lost, "count", res.n_points))
        rows.append(_row(pb, "pipeline_time", res.elapsed_s, "s", res.n_points))
        rows.append(_row(pb, "n_frames", res.n_frames, "count", res.n_points))
        e = _subsample(ev.errors_m[:, None], 20000, rng)[:, 0]
        figdata[f"errors_{pipe}_m"] = e.astype(np.float32)

        pts_w = apply_transform(ev.T_ref_world, res.points_m)
        sub = rng.choice(pts_w.shape[0], size=min(8000, pts_w.shape[0]), replace=False)
        figdata[f"points_{pipe}_m"] = pts_w[sub].astype(np.float32)
        figdata[f"pointerr_{pipe}_m"] = ev.errors_m[sub].astype(np.float32)
    if notes:
        details["roi_notes"] = sorted(notes)
    return rows, figdata, details


MEASURES = {"spheres": measure_spheres, "board": measure_plane, "wall": measure_plane, "cuboid": measure_cuboid,
            "pedal": measure_pedal}
