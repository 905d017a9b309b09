#!/usr/bin/env python
"""Fit the Pepper 1.8a lens-cover displacement field against the published whiteboard results.

What it backs
-------------
``simsensors/sensors/pepper_cover.py`` (the ``COVER`` dict that
:func:`simsensors.sensors.structured_light.load_pepper_cover` reads for the ``pepper_xtion`` sensor) is this
tool's output, installed with ``--install``; its ``PROVENANCE`` holds the simulated against published table.

What is fitted
--------------
The cover in front of Pepper's Xtion is modelled as an optic that displaces the image the IR camera
sees (``simsensors.sensors.structured_light.CoverParams``): a circular ripple of amplitude
``amplitude_px``, wavelength ``wavelength_px`` and phase ``phase_rad`` about the principal point, plus a
uniform horizontal deviation ``prism_px`` (all in pixels of the 640-px-wide IR image). Its horizontal
component adds to the measured pattern shift, so the depth error is about ``-z^2 dx / (f b)``.

Against what
------------
Bauer et al. 2019, "Refining the fusion of Pepper robot and estimated depth maps", IEEE Access 7, tables 1-3
and section III.A: planarity RMSE (best plane, infinite inlier threshold, 60000 trials), RMSE to the true
plane, density on the 640 x 480 colour grid, for a whiteboard at 1.0 ... 3.5 m; mean / farthest
point-to-plane error at 1 m and the farthest at 3 m (weakly weighted: the paper's 20.4 mm mean at 1 m
exceeds its own 12.4 mm RMSE at 1 m, so they come from different captures).

``--fit-on`` names the published numbers the loss uses (:data:`FIT_TERMS`; docs/validation.md). The default
is the held-out protocol, Pepper's planarity at 1.0, 2.0 and 3.0 m: every other number is predicted, and the
prism stays 0 because only the true-plane RMSE constrains it. ``--fit-on all`` is the fit to every number
above (the protocol before issue 32). The installed module's ``PROVENANCE["fitted_numbers"]`` lists exactly
the ``[method, metric, distance_m, published]`` numbers used; ``simsensors.studies.validation`` reads it to
label the Pepper study's rows fitted or predicted.

``--loo`` (instead of a fit) writes the leave-one-distance-out table: per distance, the cover fitted on the
planarity of the other distances (the surrogate's best candidate, refined by ``--loo-evals N`` full
simulations) and the left-out distance's simulated planarity, true-plane RMSE and density (``loo.csv``,
``loo.json``; the Markdown table is printed).

How
---
1. Each whiteboard scene (``pepper_whiteboard_<d>m``, built by ``simsensors.scene.studies``) is rendered
   once with the PepperXtion (IR image, truth); the cover acts after rendering, so the same render
   serves every trial. The stored cover is evaluated on these renders first (the "stored" rows).
2. Coarse search on a linear surrogate (on the planarity and true-plane terms of ``--fit-on``): per
   distance, the depth change of a unit ripple (horizontal
   displacement averaged over the 9 x 9 correlation window, ``dz = -z^2 dx / (f b)``) and of a unit
   prism on the board's pixels; planarity and true-plane RMSE follow in closed form, with the noise
   floor of the cover-free simulation added in quadrature. Grid over wavelength and phase, amplitude and
   prism by a dense 2-D search.
3. Refinement with the full simulation (warp, correlation, sub-pixel, quantisation, registration):
   Nelder-Mead on the best surrogate candidates.
4. ``OUT/pepper_cover.py`` (the module, as it would ship) and ``OUT/calibration.json`` (fitted and stored
   parameters, losses, the per-distance table) are written; the table of simulated against published
   values is printed, with the standalone Xtion (no cover) and the monocular model on the same boards.

Run
---
::

    .venv/bin/python tools/calibrate_pepper.py --out DIR            # fit; writes DIR/pepper_cover.py
    .venv/bin/python tools/calibrate_pepper.py --out DIR --install  # ... and replaces the package's file
    .venv/bin/python tools/calibrate_pepper.py --out DIR --check    # only evaluate the stored parameters
    .venv/bin/python tools/calibrate_pepper.py --out DIR --quick    # smoke run: 1 and 3 m, a few trials
    .venv/bin/python tools/calibrate_pepper.py --out DIR --fit-on "planarity@1.0,2.0,3.0;true_plane@3.5"
    .venv/bin/python tools/calibrate_pepper.py --out DIR --loo      # leave one distance out (surrogate fits)

The full fit makes about 90 full simulations of the six boards (2 candidates x 45, about 3 s each on two
cores once the six renders are cached) plus the Xtion and monocular captures: roughly 5-10 minutes;
``--check`` under a minute; ``--quick`` about 10 s (boards at 1 and 3 m, a coarse surrogate grid,
6 simulations, no Xtion / monocular rows; ``--fit-on`` terms at other distances are left out). ``--loo``
takes about 2 minutes (surrogate fits, one full simulation per fold). ``--install`` refuses a ``--quick``,
``--check`` or ``--loo`` run and any existing file that this tool did not generate.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import pprint
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import simsensors as ss  # noqa: E402
from _toolkit import OutDir, add_common, set_threads  # noqa: E402
from simsensors.geometry import backproject, transform_points  # noqa: E402
from simsensors.metrology import fit_plane_lsq, planarity_rmse, plane_rmse_to_truth  # noqa: E402
from simsensors.render import render  # noqa: E402
from simsensors.scene.camera import Intrinsics  # noqa: E402
from simsensors.sensors.structured_light import (PEPPER_COVER_FILE, CoverParams,  # noqa: E402
                                                 cover_displacement, load_pepper_cover)

TOOL = "calibrate_pepper"
PAPER = "Bauer et al. 2019, IEEE Access 7, tables 1-3"
# first docstring line of every generated pepper_cover.py: --install replaces only a file that carries it
COVER_HEADER = '"""Fitted Pepper 1.8a lens-cover displacement field (structured_light.CoverParams).'

# Bauer et al. 2019 (IEEE Access 7), tables 1-3; section III.A for the mean / farthest errors; mm
DISTANCES_M = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5)
PUB_PLANARITY_MM = {1.0: 12.422, 1.5: 23.2205, 2.0: 37.6301, 2.5: 56.4277, 3.0: 70.0697, 3.5: 112.202}
PUB_TRUE_PLANE_MM = {1.0: 93.7632, 1.5: 81.9094, 2.0: 55.7695, 2.5: 70.1055, 3.0: 119.266, 3.5: 285.817}
PUB_DENSITY_PCT = {1.0: 23.9551, 1.5: 23.5073, 2.0: 23.4122, 2.5: 23.2482, 3.0: 23.2825, 3.5: 22.9414}
PUB_MONO_PLANARITY_MM = {1.0: 22.0738, 1.5: 11.9214, 2.0: 19.7721, 2.5: 69.0246, 3.0: 62.7262, 3.5: 47.8647}
PUB_MONO_TRUE_PLANE_MM = {1.0: 430.007, 1.5: 23.0732, 2.0: 214.786, 2.5: 198.306, 3.0: 427.858, 3.5: 758.839}
PUB_MEAN_1M_MM, PUB_MAX_1M_MM, PUB_MAX_3M_MM = 20.36, 79.15, 279.12

PLANARITY_TRIALS = 60000        # the paper's number of RANSAC trials (section III.A)
SEED = 0                        # capture seed of every simulated frame
# loss weights: true-plane RMSE (cannot be met at 1-1.5 m by any displacement, see the report), density
# (published 22.9-24.0 % at every distance: a tight constraint on holes), mean / farthest errors (weak)
W_TRUE, W_DENSITY, W_EXTREMES = 0.15, 2.0, 0.05
# "a wave-like pattern over the whole image" (Bauer et al. 2019, section III.A, fig. 2): at least two
# periods across the 640-px width. Without this bound a single broad radial bend (wavelength ~620 px,
# 1.5 px) fits the planarity as well (loss 0.606 against 0.609) but tears holes at the top and bottom of the
# 1 m board (density 21 % instead of 24 %) and is no longer a ripple.
MAX_WAVELENGTH_PX = 320.0

# The published numbers a loss term can use (--fit-on NAME@D,D,...): name -> (study metric, {distance: value},
# weight). The study metrics are the columns of the Pepper study's results.csv (method "pepper"); mean_abs and
# max_abs (section III.A) are not in results.csv.
FIT_TERMS = {
    "planarity": ("planarity_rmse_mm", PUB_PLANARITY_MM, 1.0),
    "true_plane": ("distance_rmse_mm", PUB_TRUE_PLANE_MM, W_TRUE),
    "density": ("density_pct", PUB_DENSITY_PCT, W_DENSITY),
    "mean_abs": ("mean_abs_mm", {1.0: PUB_MEAN_1M_MM}, W_EXTREMES),
    "max_abs": ("max_abs_mm", {1.0: PUB_MAX_1M_MM, 3.0: PUB_MAX_3M_MM}, W_EXTREMES),
}
#: The held-out protocol (docs/validation.md): planarity at 1.0, 2.0 and 3.0 m; every other number is predicted.
HELD_OUT_FIT_ON = "planarity@1.0,2.0,3.0"
#: The protocol before issue 32: every number of tables 1-3 and the section III.A extremes (``--fit-on all``).
ALL_FIT_ON = "planarity@all;true_plane@all;density@all;mean_abs@all;max_abs@all"


# ---------------------------------------------------------------------------------------------------
def cover_module_text(cover: dict, provenance: dict) -> str:
    """The fitted parameters as a small Python module of two literal dicts (ships with the package)."""
    return (COVER_HEADER + "\n\n"
            "Written by ``tools/calibrate_pepper.py --install``; do not edit by hand. Read (parsed, not imported)\n"
            "by ``simsensors.sensors.structured_light.load_pepper_cover``.\n\"\"\"\n\n"
            f"COVER = {pprint.pformat(cover, sort_dicts=False)}\n\n"
            f"PROVENANCE = {pprint.pformat(provenance, sort_dicts=False, width=110)}\n")


def install_cover_module(text: str, path: Path = PEPPER_COVER_FILE) -> None:
    """Replace the package's cover module, only if it is missing or was generated by this tool."""
    if path.exists() and not path.read_text(encoding="utf-8").startswith(COVER_HEADER):
        raise SystemExit(f"{TOOL}: {path} was not generated by this tool; not replaced")
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def whiteboard_scene(d: float):
    return ss.load_scene(f"pepper_whiteboard_{d:.1f}m")


def board_id(scene) -> int:
    for o in scene.objects:
        if o.kind == "board":
            return o.instance_id
    raise ValueError(f"scene {scene.name} has no board")


@dataclasses.dataclass
class Measures:
    planarity_mm: float
    true_plane_mm: float
    density_pct: float
    mean_abs_mm: float
    max_abs_mm: float
    n_points: int


def board_measures(points_cam, T_world_cam, plane, valid_share, rng_seed=0) -> Measures:
    """The paper's measures on the board points (camera frame): planarity (best of 60000 three-point
    planes, infinite threshold), RMSE to the true plane, mean / farthest distance to the fitted plane."""
    pts = np.asarray(points_cam, float)
    pl = planarity_rmse(pts, PLANARITY_TRIALS, np.random.default_rng(rng_seed), refine=False)
    fit = fit_plane_lsq(pts)
    r = np.abs(fit.residuals_m)
    pw = transform_points(T_world_cam, pts)
    tr = plane_rmse_to_truth(pw, plane["normal"], plane["offset_m"])
    return Measures(1e3 * pl, 1e3 * tr, 100.0 * valid_share, 1e3 * float(r.mean()), 1e3 * float(r.max()), len(pts))


def pepper_measures(frame, scene) -> Measures:
    """Measures on the 640 x 480 colour grid the depth is registered to (ROI: the board's pixels)."""
    bid = board_id(scene)
    Kc = _colour_K(frame)
    roi = frame.images["colour_instance_id"] == bid
    reg = frame.images["depth_registered_m"]
    pts = backproject(reg, Kc, roi)
    share = float(np.isfinite(reg[roi]).mean())
    return board_measures(pts, frame.T_world_cam, scene.objects[bid - 1].truth["plane"], share)


def _colour_K(frame) -> Intrinsics:
    fx, fy, cx, cy, w, h = frame.meta["colour_intrinsics"]
    return Intrinsics(int(w), int(h), float(fx), float(fy), float(cx), float(cy))


def frame_measures(frame, scene) -> Measures:
    """Measures on the frame's own grid (standalone Xtion, monocular), ROI: the board's pixels."""
    bid = board_id(scene)
    roi = frame.truth.instance_id == bid
    pts = frame.points_m(mask=roi)
    share = float(np.isfinite(frame.depth_m[roi]).mean())
    return board_measures(pts, frame.T_world_cam, scene.objects[bid - 1].truth["plane"], share)


# ---------------------------------------------------------------------------------------------------
class PepperRig:
    """Rendered whiteboard views, reused for every cover trial."""

    def __init__(self, distances=DISTANCES_M):
        self.distances = tuple(distances)
        self.scenes = {d: whiteboard_scene(d) for d in self.distances}
        self.sensor0 = ss.make_sensor("pepper_xtion", cover=None)
        self.views = {}
        for d, sc in self.scenes.items():
            self.views[d] = render(self.sensor0.plan(sc, sc.T_world_cam, SEED))

    def simulate(self, cover: CoverParams | None) -> dict:
        s = ss.make_sensor("pepper_xtion", cover=cover)
        out = {}
        for d, sc in self.scenes.items():
            f = s.process(self.views[d], sc, sc.T_world_cam, SEED)
            out[d] = pepper_measures(f, sc)
        return out


def parse_fit_on(specs) -> tuple:
    """``(name, distance_m)`` terms of ``--fit-on`` values such as ``planarity@1.0,2.0,3.0`` (groups separated
    by ``;`` or given as repeated options; ``NAME`` or ``NAME@all``: every published distance; ``all``: every
    published number). Raises ValueError with one line on a bad name or distance."""
    terms = []
    for spec in ([specs] if isinstance(specs, str) else list(specs)):
        spec = ALL_FIT_ON if spec.strip() == "all" else spec
        for group in filter(None, (g.strip() for g in spec.replace(" ", ";").split(";"))):
            name, _, ds = group.partition("@")
            if name not in FIT_TERMS:
                raise ValueError(f"--fit-on: unknown number {name!r}; valid: {', '.join(FIT_TERMS)}, all")
            pub = FIT_TERMS[name][1]
            if ds in ("", "all"):
                dist = list(pub)
            else:
                try:
                    dist = [round(float(x), 3) for x in ds.split(",") if x.strip()]
                except ValueError:
                    raise ValueError(f"--fit-on: {group!r}: distances must be numbers in m") from None
            for d in dist:
                if d not in pub:
                    raise ValueError(f"--fit-on: {name} has no published value at {d} m "
                                     f"(published: {', '.join(f'{x:.1f}' for x in pub)})")
                terms.append((name, d))
    if not terms:
        raise ValueError("--fit-on: no published number named")
    order = {n: i for i, n in enumerate(FIT_TERMS)}
    return tuple(sorted(set(terms), key=lambda t: (order[t[0]], t[1])))


def format_fit_on(terms) -> str:
    """The ``--fit-on`` value of ``terms`` (groups by number, ``;``-separated)."""
    groups = {}
    for name, d in terms:
        groups.setdefault(name, []).append(d)
    return ";".join(f"{n}@{','.join(f'{d:.1f}' for d in ds)}" for n, ds in groups.items())


def fitted_numbers(terms) -> list:
    """``[method, metric, distance_m, published]`` of every published number the loss uses (PROVENANCE)."""
    return [["pepper", FIT_TERMS[n][0], d, FIT_TERMS[n][1][d]] for n, d in terms]


def frees_prism(terms) -> bool:
    """A uniform horizontal deviation moves the board as a whole (a plane fit removes it): only the RMSE to
    the true plane constrains ``prism_px``; otherwise it stays 0."""
    return any(n == "true_plane" for n, _ in terms)


def _measure(m: Measures, name: str) -> float:
    return {"planarity": m.planarity_mm, "true_plane": m.true_plane_mm, "density": max(m.density_pct, 1e-3),
            "mean_abs": m.mean_abs_mm, "max_abs": m.max_abs_mm}[name]


def loss(meas: dict, terms=None) -> float:
    """Sum over the fitted terms of weight * log^2(simulated / published); ``terms`` default: held-out protocol.
    Terms at distances not in ``meas`` are left out (quick runs render 1 and 3 m only)."""
    terms = parse_fit_on(HELD_OUT_FIT_ON) if terms is None else terms
    total = 0.0
    for name, d in terms:
        if d in meas:
            _, pub, w = FIT_TERMS[name]
            total += w * math.log(_measure(meas[d], name) / pub[d]) ** 2
    return total


def loss_definition(terms) -> str:
    parts = []
    for name, ds in _groups(terms).items():
        w = FIT_TERMS[name][2]
        parts.append(f"{'' if w == 1.0 else f'{w} '}sum over {', '.join(f'{d:.1f}' for d in ds)} m "
                     f"of log^2({name} sim/pub)")
    return " + ".join(parts)


def _groups(terms) -> dict:
    out = {}
    for name, d in terms:
        out.setdefault(name, []).append(d)
    return out


# ---------------------------------------------------------------------------------------------------
# linear surrogate
class Surrogate:
    """Closed-form planarity / true-plane RMSE of the cover's first-order depth change on the board."""

    def __init__(self, rig: PepperRig, base: dict):
        import cv2
        self.rig, self.base = rig, base
        s = rig.sensor0
        self.K = s.ir_intrinsics
        self.fb = self.K.fx * s.params.baseline_m
        self.win = s.params.window_px
        self.step = s.params.output_step
        self.cv2 = cv2
        self.data = {}
        Ko = s.intrinsics
        for d, sc in rig.scenes.items():
            v = rig.views[d]["depth"]
            roi = (v.instance_id == board_id(sc)) & np.isfinite(v.depth_m)
            vv, uu = np.nonzero(roi)
            z = v.depth_m[vv, uu].astype(np.float64)
            x = (uu - Ko.cx) / Ko.fx * z
            y = (vv - Ko.cy) / Ko.fy * z
            A = np.stack([np.ones_like(x), x, y], axis=1)
            Q, _ = np.linalg.qr(A)
            self.data[d] = dict(vv=vv * self.step, uu=uu * self.step, z=z, Q=Q)

    def _dx_window(self, cover):
        dx, _ = cover_displacement(self.K, cover)
        return self.cv2.boxFilter(dx, -1, (self.win, self.win), borderType=self.cv2.BORDER_REFLECT)

    def components(self, wavelength_px, phase_rad):
        """Per distance: (rms of the plane-fit residual, mean square, cross term with the prism, prism
        mean square) of a unit-amplitude ripple."""
        dxw = self._dx_window(CoverParams(amplitude_px=1.0, wavelength_px=wavelength_px, phase_rad=phase_rad))
        out = {}
        for d, t in self.data.items():
            r = -t["z"] ** 2 * dxw[t["vv"], t["uu"]] / self.fb   # depth change of a unit ripple, m
            q = -t["z"] ** 2 / self.fb                            # of a unit prism
            res = r - t["Q"] @ (t["Q"].T @ r)
            out[d] = (float(np.sqrt(np.mean(res ** 2))), float(np.mean(r * r)), float(np.mean(r * q)),
                      float(np.mean(q * q)))
        return out

    def predict(self, comps, A, p):
        """Planarity and true-plane RMSE (mm) arrays over amplitude ``A`` and prism ``p`` grids."""
        P, T = {}, {}
        for d, (rp, rr, rq, qq) in comps.items():
            b = self.base[d]
            P[d] = 1e3 * np.sqrt((b.planarity_mm * 1e-3) ** 2 + (A * rp) ** 2)
            T[d] = 1e3 * np.sqrt((b.true_plane_mm * 1e-3) ** 2 + A ** 2 * rr + 2 * A * p * rq + p ** 2 * qq)
        return P, T


def surrogate_grid(sur: Surrogate, max_wavelength_px=MAX_WAVELENGTH_PX, coarse=False) -> list:
    """``[(wavelength, phase, components)]`` over the search grid (computed once, reused by every fold)."""
    key = (max_wavelength_px, coarse)
    cache = sur.__dict__.setdefault("_grid", {})
    if key not in cache:
        lams = np.geomspace(40.0, 800.0, 10 if coarse else 28)
        lams = lams[lams <= max_wavelength_px]
        phis = np.linspace(0.0, 2 * np.pi, 4 if coarse else 12, endpoint=False)
        cache[key] = [(float(lam), float(phi), sur.components(lam, phi)) for lam in lams for phi in phis]
    return cache[key]


def surrogate_search(sur: Surrogate, n_best=4, max_wavelength_px=MAX_WAVELENGTH_PX, coarse=False, terms=None):
    """Best ``(loss, wavelength, phase, amplitude, prism)`` candidates of the surrogate on the planarity and
    true-plane terms of ``terms`` (the surrogate predicts neither density nor the extremes). Without a
    true-plane term the prism stays 0 (see :func:`frees_prism`)."""
    terms = parse_fit_on(HELD_OUT_FIT_ON) if terms is None else terms
    tp = [d for n, d in terms if n == "planarity" and d in sur.data]
    tt = [d for n, d in terms if n == "true_plane" and d in sur.data]
    A = np.linspace(0.0, 2.5, 126)[:, None]
    p = np.linspace(-1.5, 1.5, 121)[None, :] if frees_prism(terms) else np.zeros((1, 1))
    cands = []
    for lam, phi, comps in surrogate_grid(sur, max_wavelength_px, coarse):
        P, T = sur.predict({d: comps[d] for d in set(tp) | set(tt)}, A, p)
        L = np.zeros(np.broadcast_shapes(A.shape, p.shape))
        for d in tp:
            L = L + np.log(P[d] / PUB_PLANARITY_MM[d]) ** 2
        for d in tt:
            L = L + W_TRUE * np.log(T[d] / PUB_TRUE_PLANE_MM[d]) ** 2
        i, j = np.unravel_index(np.argmin(L), L.shape)
        cands.append((float(L[i, j]), lam, phi, float(A[i, 0]), float(p[0, j])))
    cands.sort()
    # keep distinct wavelengths
    out = []
    for c in cands:
        if all(abs(math.log(c[1] / o[1])) > 0.15 for o in out):
            out.append(c)
        if len(out) >= n_best:
            break
    return out


def refine(rig: PepperRig, x0, max_evals=60, log=print, max_wavelength_px=MAX_WAVELENGTH_PX, terms=None):
    """Nelder-Mead on the full simulation from ``x0 = (amplitude, wavelength, phase, prism)``; the prism is
    held at ``x0[3]`` when ``terms`` do not constrain it."""
    from scipy.optimize import minimize  # deferred: SciPy's optimiser, only the refinement needs it
    terms = parse_fit_on(HELD_OUT_FIT_ON) if terms is None else terms
    free_p = frees_prism(terms)
    cache = {}

    def unpack(x):
        return CoverParams(amplitude_px=abs(float(x[0])), wavelength_px=float(math.exp(x[1])),
                           phase_rad=float(x[2]) % (2 * math.pi), prism_px=float(x[3]) if free_p else float(x0[3]))

    def f(x):
        key = tuple(np.round(x, 5))
        if key not in cache:
            m = rig.simulate(unpack(x))
            over = max(0.0, x[1] - math.log(max_wavelength_px))
            cache[key] = (loss(m, terms) + 10.0 * over ** 2, m, unpack(x))
        return cache[key][0]

    x = np.array([x0[0], math.log(x0[1]), x0[2], x0[3]][:4 if free_p else 3])
    if max_evals <= 0:
        f(x)
    else:
        minimize(f, x, method="Nelder-Mead",
                 options={"maxfev": max_evals, "initial_simplex": _simplex(x), "xatol": 1e-3, "fatol": 1e-3})
    best = min(cache.values(), key=lambda t: t[0])
    log(f"  refined: loss {best[0]:.4f} after {len(cache)} simulations: {best[2]}")
    return best[2], best[0], best[1]


def _simplex(x):
    steps = np.array([0.08, 0.08, 0.35, 0.1])[:len(x)]
    return np.vstack([x] + [x + np.eye(len(x))[i] * steps[i] for i in range(len(x))])


# ---------------------------------------------------------------------------------------------------
def density_on_grid(frame, scene) -> float:
    """Share (%) of the board's colour-grid pixels that carry a registered depth value."""
    roi = frame.images["colour_instance_id"] == board_id(scene)
    return 100.0 * float(np.isfinite(frame.images["depth_registered_m"][roi]).mean())


def measures_table(meas: dict, density: dict | None = None, terms=None) -> dict:
    """Per distance: the simulated measures with the published values beside them (JSON-ready); with
    ``terms``, ``fitted`` names the measures of that distance the loss used (the others are predicted)."""
    out = {}
    keys = {"planarity": "planarity_mm", "true_plane": "true_plane_mm", "density": "density_pct",
            "mean_abs": "mean_abs_mm", "max_abs": "max_abs_mm"}
    for d, m in meas.items():
        dens = density[d] if density else m.density_pct
        out[f"{d:.1f}"] = {"planarity_mm": [round(m.planarity_mm, 2), PUB_PLANARITY_MM[d]],
                           "true_plane_mm": [round(m.true_plane_mm, 2), PUB_TRUE_PLANE_MM[d]],
                           "density_pct": [round(dens, 2), PUB_DENSITY_PCT[d]],
                           "mean_abs_mm": round(m.mean_abs_mm, 2), "max_abs_mm": round(m.max_abs_mm, 2)}
        if terms is not None:
            out[f"{d:.1f}"]["fitted"] = [keys[n] for n, dd in terms if dd == d]
    return out


def cover_dict(cover: CoverParams) -> dict:
    return {"amplitude_px": round(cover.amplitude_px, 4), "wavelength_px": round(cover.wavelength_px, 2),
            "phase_rad": round(cover.phase_rad, 4), "prism_px": round(cover.prism_px, 4)}


LOO_COLUMNS = ("left_out_m", "fit_on", "amplitude_px", "wavelength_px", "phase_rad", "prism_px",
               "fit_loss", "planarity_sim_mm", "planarity_pub_mm", "planarity_ratio", "true_plane_sim_mm",
               "true_plane_pub_mm", "true_plane_ratio", "density_sim_pct", "density_pub_pct", "method")


def run_loo(rig: PepperRig, sur: Surrogate, out: OutDir, *, coarse=False, evals=0,
            max_wavelength_px=MAX_WAVELENGTH_PX, t0=None) -> int:
    """Leave-one-distance-out: per rendered distance, fit the cover on the planarity of the others (surrogate
    search, then ``evals`` full simulations of Nelder-Mead; 0: the surrogate's best candidate as it stands),
    simulate it in full and predict the left-out distance's planarity, true-plane RMSE and density."""
    t0 = time.time() if t0 is None else t0
    method = "surrogate fit" if evals <= 0 else f"surrogate + {evals} full simulations"
    rows = []
    for d in rig.distances:
        others = [x for x in rig.distances if x != d]
        if not others:
            raise SystemExit(f"{TOOL}: --loo needs at least two distances")
        terms = tuple(("planarity", x) for x in others)
        c = surrogate_search(sur, n_best=1, max_wavelength_px=max_wavelength_px, coarse=coarse, terms=terms)[0]
        x0 = (c[3], c[1], c[2], c[4])
        if evals > 0:
            cover, L, meas = refine(rig, x0, max_evals=evals, max_wavelength_px=max_wavelength_px, terms=terms)
        else:
            cover = CoverParams(amplitude_px=c[3], wavelength_px=c[1], phase_rad=c[2], prism_px=c[4])
            meas = rig.simulate(cover)
            L = loss(meas, terms)
        m = meas[d]
        rows.append({"left_out_m": d, "fit_on": format_fit_on(terms), **cover_dict(cover), "fit_loss": round(L, 5),
                     "planarity_sim_mm": round(m.planarity_mm, 2), "planarity_pub_mm": PUB_PLANARITY_MM[d],
                     "planarity_ratio": round(m.planarity_mm / PUB_PLANARITY_MM[d], 3),
                     "true_plane_sim_mm": round(m.true_plane_mm, 2), "true_plane_pub_mm": PUB_TRUE_PLANE_MM[d],
                     "true_plane_ratio": round(m.true_plane_mm / PUB_TRUE_PLANE_MM[d], 3),
                     "density_sim_pct": round(m.density_pct, 2), "density_pub_pct": PUB_DENSITY_PCT[d],
                     "method": method})
        print(f"left out {d:.1f} m: {cover} (fit loss {L:.4f}); planarity {m.planarity_mm:.1f} / "
              f"{PUB_PLANARITY_MM[d]:.1f} mm, true plane {m.true_plane_mm:.1f} / {PUB_TRUE_PLANE_MM[d]:.1f} mm, "
              f"density {m.density_pct:.2f} / {PUB_DENSITY_PCT[d]:.2f} %")
    print()
    print(loo_markdown(rows))
    out.write_csv("loo.csv", rows, list(LOO_COLUMNS))
    out.write_json("loo.json", {"mode": "loo" + ("-quick" if coarse else ""), "method": method,
                                "distances_m": list(rig.distances), "seed": SEED,
                                "elapsed_s": round(time.time() - t0, 1), "rows": rows})
    print("wrote", out.path)
    return 0


def loo_markdown(rows) -> str:
    """The leave-one-distance-out table as Markdown (docs/validation.md)."""
    lines = ["| left out (m) | cover fitted on the others' planarity (A px, lambda px, phi rad) "
             "| planarity sim / pub (mm) | true-plane RMSE sim / pub (mm) | density sim / pub (%) |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['left_out_m']:.1f} | {r['amplitude_px']:.3f}, {r['wavelength_px']:.1f}, "
                     f"{r['phase_rad']:.2f} | {r['planarity_sim_mm']:.1f} / {r['planarity_pub_mm']:.1f} "
                     f"(x{r['planarity_ratio']:.2f}) | {r['true_plane_sim_mm']:.1f} / {r['true_plane_pub_mm']:.1f} "
                     f"(x{r['true_plane_ratio']:.2f}) | {r['density_sim_pct']:.2f} / {r['density_pub_pct']:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_common(ap)
    ap.add_argument("--install", action="store_true",
                    help="replace simsensors/sensors/pepper_cover.py by the fitted module (full fit only)")
    ap.add_argument("--check", action="store_true", help="only evaluate the stored parameters")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: boards at 1 and 3 m, coarse surrogate, 6 simulations, no Xtion / monocular")
    ap.add_argument("--evals", type=int, default=None, help="full simulations per refined candidate (45; quick 6)")
    ap.add_argument("--candidates", type=int, default=None, help="surrogate candidates to refine (2; quick 1)")
    ap.add_argument("--no-mono", action="store_true", help="skip the monocular rows")
    ap.add_argument("--max-wavelength", type=float, default=MAX_WAVELENGTH_PX,
                    help="largest ripple wavelength (px) the fit may use")
    ap.add_argument("--fit-on", action="append", default=None, metavar="NAME@D,D,...",
                    help="published numbers the loss uses (repeatable or ';'-separated; NAME: "
                         f"{', '.join(FIT_TERMS)}; NAME alone: every published distance; 'all': every number "
                         f"of tables 1-3 and section III.A; default: the held-out protocol {HELD_OUT_FIT_ON})")
    ap.add_argument("--loo", action="store_true",
                    help="leave-one-distance-out table instead of a fit: per distance, fit the planarity of the "
                         "others and predict its planarity, true-plane RMSE and density (writes loo.csv, loo.json)")
    ap.add_argument("--loo-evals", type=int, default=0,
                    help="full simulations refining each --loo fold (default 0: the surrogate's fit)")
    args = ap.parse_args(argv)
    if args.install and (args.quick or args.check or args.loo):
        ap.error("--install needs a full fit (no --quick, no --check, no --loo)")
    if args.loo and (args.check or args.fit_on):
        ap.error("--loo fits the planarity of the other distances; it takes no --check or --fit-on")
    try:
        terms = parse_fit_on(args.fit_on or [HELD_OUT_FIT_ON])
    except ValueError as e:
        ap.error(str(e))
    out = OutDir(args.out, TOOL)
    names = (["loo.json", "loo.csv"] if args.loo else
             ["calibration.json"] + ([] if args.check else ["pepper_cover.py"]))
    out.check(*names)
    evals = args.evals if args.evals is not None else (6 if args.quick else 45)
    n_cand = args.candidates if args.candidates is not None else (1 if args.quick else 2)
    distances = (1.0, 3.0) if args.quick else DISTANCES_M
    if args.quick:
        skipped = [t for t in terms if t[1] not in distances]
        terms = tuple(t for t in terms if t[1] in distances)
        if skipped:
            print(f"quick: terms {format_fit_on(skipped)} left out (boards at 1.0 and 3.0 m only)")
        if not terms and not args.loo:
            ap.error("--quick renders 1.0 and 3.0 m only: name a number at one of them in --fit-on")
    set_threads(args.threads)
    t0 = time.time()
    rig = PepperRig(distances)
    print(f"rendered {len(rig.scenes)} whiteboard scenes in {time.time() - t0:.1f} s "
          f"({', '.join(sc.name for sc in rig.scenes.values())})")
    base = rig.simulate(None)
    if args.loo:
        return run_loo(rig, Surrogate(rig, base), out, coarse=args.quick, evals=args.loo_evals,
                       max_wavelength_px=args.max_wavelength, t0=t0)
    print(f"fit on: {format_fit_on(terms)} ({len(terms)} published numbers; prism "
          f"{'free' if frees_prism(terms) else 'held at 0: no fitted number constrains it'})")
    stored = load_pepper_cover()
    stored_meas = rig.simulate(stored)
    stored_loss = loss(stored_meas, terms)
    print(f"stored cover: {stored} (loss {stored_loss:.4f} on these boards and terms)")
    if args.check:
        cover, L, pep = stored, stored_loss, stored_meas
    else:
        sur = Surrogate(rig, base)
        cands = surrogate_search(sur, n_best=max(1, n_cand), max_wavelength_px=args.max_wavelength,
                                 coarse=args.quick, terms=terms)
        for c in cands:
            print(f"surrogate candidate: loss {c[0]:.4f} wavelength {c[1]:.1f} px phase {c[2]:.2f} rad "
                  f"amplitude {c[3]:.3f} px prism {c[4]:.3f} px")
        best = None
        for c in cands:
            cov, L, meas = refine(rig, (c[3], c[1], c[2], c[4]), max_evals=evals,
                                  max_wavelength_px=args.max_wavelength, terms=terms)
            if best is None or L < best[1]:
                best = (cov, L, meas)
        cover, L, pep = best
    pep_density = {}
    s = ss.make_sensor("pepper_xtion", cover=cover)
    for d, sc in rig.scenes.items():
        f = s.process(rig.views[d], sc, sc.T_world_cam, SEED)
        pep_density[d] = density_on_grid(f, sc)
    xt, mono = {}, None
    if not args.quick:
        sx = ss.make_sensor("xtion")
        xt = {d: frame_measures(sx.capture(sc, seed=SEED), sc) for d, sc in rig.scenes.items()}
        if not args.no_mono and "monocular" in ss.list_sensors():
            sm = ss.make_sensor("monocular")
            mono = {d: frame_measures(sm.capture(sc, seed=SEED), sc) for d, sc in rig.scenes.items()}
    print()
    print(f"cover: amplitude {cover.amplitude_px:.3f} px, wavelength {cover.wavelength_px:.1f} px, "
          f"phase {cover.phase_rad:.3f} rad, prism {cover.prism_px:.3f} px   (loss {L:.4f})")
    print()
    print("d_m | Pepper planarity sim/pub mm | RMSE true plane sim/pub mm | density sim/pub % | "
          "mean|max to plane sim mm" + (" | xtion (no cover) planarity/true mm" if xt else "")
          + (" | monocular planarity sim/pub | monocular true plane sim/pub" if mono else ""))
    for d in rig.distances:
        m = pep[d]
        rp, rt = m.planarity_mm / PUB_PLANARITY_MM[d] - 1, m.true_plane_mm / PUB_TRUE_PLANE_MM[d]
        row = (f"{d:.1f} | {m.planarity_mm:6.1f} / {PUB_PLANARITY_MM[d]:6.1f} ({rp:+.0%})"
               f" | {m.true_plane_mm:6.1f} / {PUB_TRUE_PLANE_MM[d]:6.1f} (x{rt:.2f})"
               f" | {pep_density[d]:5.2f} / {PUB_DENSITY_PCT[d]:5.2f}"
               f" | {m.mean_abs_mm:5.1f} | {m.max_abs_mm:6.1f}")
        if xt:
            row += f" | {xt[d].planarity_mm:5.1f} / {xt[d].true_plane_mm:5.1f}"
        if mono:
            mm = mono[d]
            row += (f" | {mm.planarity_mm:6.1f} / {PUB_MONO_PLANARITY_MM[d]:6.1f}"
                    f" | {mm.true_plane_mm:6.1f} / {PUB_MONO_TRUE_PLANE_MM[d]:6.1f}")
        print(row)
    print(f"published: mean {PUB_MEAN_1M_MM} mm and farthest {PUB_MAX_1M_MM} mm at 1 m, farthest "
          f"{PUB_MAX_3M_MM} mm at 3 m (section III.A)")
    elapsed = time.time() - t0
    print(f"total {elapsed:.0f} s")
    fit_on = format_fit_on(terms)
    prov = {
        "summary": f"fitted by tools/calibrate_pepper.py to {PAPER}: {fit_on}; every other number predicted",
        "fit_on": fit_on,
        # [method, metric, distance_m, published] of every number the loss used (simsensors.studies.validation)
        "fitted_numbers": fitted_numbers(terms),
        "held_at": {} if frees_prism(terms) else {"prism_px": 0.0},
        "units": "pixels of the 640 x 480 IR image; field as in structured_light.CoverParams",
        "script": "tools/calibrate_pepper.py --install",
        "scenes": [sc.name for sc in rig.scenes.values()],
        "seed": SEED,
        "loss": round(L, 5),
        "max_wavelength_px": args.max_wavelength,
        "loss_definition": loss_definition(terms),
        "per_distance_sim_vs_pub": measures_table(pep, pep_density, terms),
    }
    report = {"mode": "check" if args.check else ("quick" if args.quick else "fit"),
              "distances_m": list(rig.distances), "fit_on": fit_on, "fitted_numbers": fitted_numbers(terms),
              "elapsed_s": round(elapsed, 1),
              "stored_cover": {**cover_dict(stored), "source": stored.source}, "stored_loss": round(stored_loss, 5),
              "stored_per_distance": measures_table(stored_meas),
              "cover": cover_dict(cover), "loss": round(L, 5), "provenance": prov}
    if xt:
        report["xtion_per_distance"] = measures_table(xt)
    if mono:
        report["monocular_per_distance"] = {
            f"{d:.1f}": {"planarity_mm": [round(m.planarity_mm, 2), PUB_MONO_PLANARITY_MM[d]],
                         "true_plane_mm": [round(m.true_plane_mm, 2), PUB_MONO_TRUE_PLANE_MM[d]]}
            for d, m in mono.items()}
    out.write_json("calibration.json", report)
    if not args.check:
        text = cover_module_text(cover_dict(cover), prov)
        out.write_text("pepper_cover.py", text)
        if args.install:
            install_cover_module(text)
            print(f"installed {PEPPER_COVER_FILE.name} into {PEPPER_COVER_FILE.parent}")
    print("wrote", out.path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
