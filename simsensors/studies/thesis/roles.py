"""Fitted or predicted: the ``role`` of each row of the thesis study's ``results.csv`` (docs/validation.md).

A row is ``fitted`` when a constant of the models was set so that the model meets the published thesis number
that row is compared with (the agreement is then by construction), and ``predicted`` otherwise. The fits are
declared in :data:`simsensors.studies.validation.FITS` (study ``"thesis"``) and the rule is
:func:`simsensors.studies.validation.role_of`; this module maps a thesis row onto its keys: the method is the
sensor configuration ``"sensor:preset"``, the metric ``"experiment:metric"`` (the board and the wall share
metrics and distances, and a fit on the one must leave the other held out), the distance in metres.

Audit (``docs/physics.md``'s fitted entries and the constants of ``simsensors/sensors``, ``simsensors/render``
and ``simsensors/scene``, searched for "fitted", "calibrated" and "tuned"): no constant of the shipped sensors
is fitted to a number of the thesis, so every row of the thesis' configurations is ``predicted``. The fitted
constants there are fitted to other sources:

* the D415's laser speckle contrast (0.15): to Intel's subpixel RMS of about 0.08 px (librealsense issue 3904);
* the Pepper Xtion's lens-cover field: to Bauer et al. 2019 (IEEE Access 7), tables 1-3 (the Pepper study);
* the monocular model's gamma, D_prior and low-frequency term: to the same paper's tables 1-2, and its scale
  spread to Laina et al. 2016 (NYU v2).

Tuned without a published number: the D415's speckle window (8 block areas, the smallest that leaves no wrong
too-close region on the simulated 500 mm boards, ``tools/d415_speckle_scale.py``). Choices in which a thesis
*statement* (not a number) weighed, listed so that a reader can weigh the findings they touch: the D415's dot
pitch stayed at 0.3 deg after a sparser pitch lost the far board that the thesis' D415 measured accurately
(5d, 2b); librealsense's neighbour threshold is not mapped because scaling the speckle window with it removed the
spheres the thesis' D415 fitted (1d); the concrete-wall scenes have no ceiling, where a ceiling would have
added multipath against the thesis' good wall distances at 0 and 30 deg (6a).

The one thesis declaration is the OAK-D-Lite unit preset ``thesis_unit`` (``tools/fit_oak_unit.py``), an
ablation configuration that the findings do not judge (:data:`~.results.THESIS_PRESETS`).
"""
from __future__ import annotations

from ..validation import fitted_numbers, role_of

__all__ = ["method_of", "metric_of", "row_role", "with_roles"]


def method_of(row: dict) -> str:
    """The validation key's method of a thesis row: ``"sensor:preset"``."""
    return f"{row.get('sensor', '')}:{row.get('preset') or 'default'}"


def metric_of(row: dict) -> str:
    """The validation key's metric of a thesis row: ``"experiment:metric"``."""
    return f"{row.get('experiment', '')}:{row.get('metric', '')}"


def _distance_m(row: dict):
    try:
        return float(row.get("distance_mm")) / 1000.0
    except (TypeError, ValueError):
        return None


def row_role(row: dict, fitted: dict | None = None) -> str:
    """``fitted`` or ``predicted`` (:func:`simsensors.studies.validation.role_of` with study ``"thesis"``);
    ``fitted``: a precomputed ``fitted_numbers("thesis")``."""
    return role_of("thesis", method_of(row), metric_of(row), _distance_m(row),
                   fitted=fitted_numbers("thesis") if fitted is None else fitted)


def with_roles(rows) -> list[dict]:
    """The rows with their ``role`` column set (new dicts; the inputs are left alone)."""
    fitted = fitted_numbers("thesis")
    return [{**r, "role": row_role(r, fitted)} for r in rows]
