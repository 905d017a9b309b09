"""Fitted or predicted: which published numbers each calibration used (the protocol of docs/validation.md).

Every number a study compares with a publication gets a role:

* ``fitted``: the published value was used by a fit of a constant that produces the simulated value (the
  agreement is then partly built in and is no evidence for the model);
* ``predicted``: no fit of those constants used it.

:data:`FITS` declares every fit: the constants, the methods whose numbers they produce and the published
numbers ``(method, metric, distance_m)`` the fit used. :data:`INHERITS` declares the numbers that are, by
construction of a method, the same quantity as another method's (FusionV1 is raw monocular depth on the
depth sensor's valid pixels), so a fit of the one is a fit of the other. :func:`role_of` applies both.

A study adds its own declarations by appending :class:`Fit` entries to :data:`FITS` (and, if needed, to
:data:`INHERITS`) in this module; ``study`` keeps the two studies apart.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from ..sensors.structured_light import read_pepper_cover_file

__all__ = ["Fit", "FITS", "INHERITS", "ROLES", "role_of", "fits_of", "fitted_numbers", "pepper_cover_numbers"]

ROLES = ("fitted", "predicted")
_ALL_PEPPER_DISTANCES = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5)   # Bauer et al. 2019, tables 1-3


@dataclass(frozen=True)
class Fit:
    """One calibration.

    name : short name (e.g. ``"pepper_cover"``).
    study : the study whose numbers it used (``"pepper"``, ``"thesis"``).
    constants : the fitted constants.
    produces : the methods (study rows' ``method``) whose simulated numbers these constants produce.
    used : the published numbers the fit used, ``((method, metric, distance_m), ...)``, or a callable that
        returns them (read at call time, e.g. from an installed provenance file).
    source : where the fit is documented.
    """

    name: str
    study: str
    constants: tuple
    produces: tuple
    used: tuple | Callable[[], tuple]
    source: str

    def numbers(self) -> tuple:
        """The ``(method, metric, distance_m)`` numbers the fit used (distances rounded to 3 decimals)."""
        used = self.used() if callable(self.used) else self.used
        return tuple((str(m), str(k), round(float(d), 3)) for m, k, d in used)


def pepper_cover_numbers(path=None) -> tuple:
    """The published numbers the installed Pepper lens-cover fit used, from ``pepper_cover.py``'s PROVENANCE.

    ``fitted_numbers`` (written by ``tools/calibrate_pepper.py`` since issue 32) lists them; a file without it
    (the protocol before) was fitted to tables 1-3 at every distance of ``per_distance_sim_vs_pub``. No file:
    no fit (the zero field)."""
    data = read_pepper_cover_file(path)
    if data is None:
        return ()
    prov = data.get("provenance", {})
    if "fitted_numbers" in prov:
        return tuple((m, k, float(d)) for m, k, d, *_ in prov["fitted_numbers"])
    dists = [float(d) for d in prov.get("per_distance_sim_vs_pub", {})] or list(_ALL_PEPPER_DISTANCES)
    return tuple(("pepper", k, d) for k in ("planarity_rmse_mm", "distance_rmse_mm", "density_pct") for d in dists)


def _mono(keys: str) -> str:
    return f"simsensors.sensors.monocular.CALIBRATION[{keys}]"


#: Every fit of a constant whose output a study compares with a published number.
FITS: list[Fit] = [
    Fit("pepper_cover", "pepper", ("amplitude_px", "wavelength_px", "phase_rad", "prism_px"), ("pepper",),
        pepper_cover_numbers, "simsensors/sensors/pepper_cover.py PROVENANCE (tools/calibrate_pepper.py)"),
    # gamma and D_prior: the FCRN whiteboard distance errors at the two ends, Bauer et al. 2019 table 2
    Fit("monocular_scale", "pepper", ("scale_compression", "scale_prior_depth_m"), ("monocular",),
        (("monocular", "distance_rmse_mm", 1.0), ("monocular", "distance_rmse_mm", 3.5)),
        _mono("'scale_compression'], ['scale_prior_depth_m'")),
    # lowfreq_sigma: the mean of the FCRN whiteboard planarity over all six distances, table 1
    Fit("monocular_lowfreq", "pepper", ("lowfreq_sigma",), ("monocular",),
        tuple(("monocular", "planarity_rmse_mm", d) for d in _ALL_PEPPER_DISTANCES), _mono("'lowfreq_sigma'")),
    # log_scale_sigma: NYU v2 figures (Laina et al. 2016), no number of the Pepper study
    Fit("monocular_log_scale_sigma", "pepper", ("log_scale_sigma",), ("monocular",), (),
        _mono("'log_scale_sigma'")),
    # The thesis study (simsensors.studies.thesis.roles: methods "sensor:preset", metrics "experiment:metric").
    # Audit (issue 32): no constant of the shipped sensors is fitted to a thesis number (docs/physics.md's
    # fitted constants are fitted to Intel's subpixel RMS, the Pepper paper and NYU), so the thesis' rows are
    # predicted. The one declaration: the OAK-D-Lite unit preset of tools/fit_oak_unit.py, fitted on the
    # board distances at >= 30 deg and >= 1.5 m (its reading of 5e); the wall (6b) stays held out. Angle is
    # not in the key: the board's 0 deg rows at those distances are labelled fitted too (over-labelling only).
    Fit("oak_thesis_unit", "thesis", ("calib_baseline_scale",), ("oak_d_lite:thesis_unit",),
        tuple(("oak_d_lite:thesis_unit", "board:E_d_vs_truth", d) for d in (1.5, 2.0, 2.5, 3.0)),
        "tools/fit_oak_unit.py (the thesis_unit preset of simsensors/sensors/oak.py)"),
]

#: ``(study, method, metric) -> (method, metric)``: numbers that are by construction the same quantity as
#: another method's at the same distance. FusionV1 keeps the raw monocular depth on the depth sensor's valid
#: pixels (simsensors.fusion.fusion_v1), so its planarity and true-plane RMSE are the monocular ones on a
#: subset and its density is (at most) Pepper's. FusionV2 mixes both inputs after a fitted similarity: its
#: numbers are the method's own and inherit nothing.
INHERITS: dict = {
    ("pepper", "fusion_v1", "planarity_rmse_mm"): ("monocular", "planarity_rmse_mm"),
    ("pepper", "fusion_v1", "distance_rmse_mm"): ("monocular", "distance_rmse_mm"),
    ("pepper", "fusion_v1", "density_pct"): ("pepper", "density_pct"),
}


def fits_of(study: str) -> list[Fit]:
    """The declared fits of one study."""
    return [f for f in FITS if f.study == study]


def fitted_numbers(study: str) -> dict:
    """``{(method, metric, distance_m): [fit names]}`` of every published number a fit of ``study`` used."""
    out: dict = {}
    for f in fits_of(study):
        for key in f.numbers():
            if key[0] in f.produces:
                out.setdefault(key, []).append(f.name)
    return out


def role_of(study: str, method: str, metric: str, distance, *, fitted: dict | None = None) -> str:
    """``"fitted"`` if the published ``(method, metric, distance)`` number of ``study`` was used by a fit of the
    constants that produce it (directly, or through :data:`INHERITS`), else ``"predicted"``.

    ``fitted``: a precomputed :func:`fitted_numbers` (saves re-reading provenance files per row)."""
    fitted = fitted_numbers(study) if fitted is None else fitted
    d = round(float(distance), 3) if distance is not None and distance != "" else None
    key = (method, metric, d)
    seen = set()
    while key not in seen:
        if key in fitted:
            return "fitted"
        seen.add(key)
        nxt = INHERITS.get((study, key[0], key[1]))
        if nxt is None:
            break
        key = (nxt[0], nxt[1], d)
    return "predicted"
