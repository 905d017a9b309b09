"""Fit a sensor model to a user's own captures of a flat target (``simsensors calibrate``; docs/calibration.md).

``read_captures(DIR)`` reads a folder of depth PNGs per distance and its intrinsics; ``fit_sensor(captures,
"d415")`` fits the model's free noise parameter and its unit-calibration scale so that the simulated temporal
noise and distance bias match; ``write_result`` writes the fit as JSON (a new file only).
"""
from __future__ import annotations

import json
from pathlib import Path

from .._files import atomic_write_text, json_default
from .captures import (ROI_FRACTION, TRIM_SHARE, CalibrationError, Captures, DistanceMeasure, plane_distance,
                       plane_measures, read_captures, write_captures)
from .fit import FIT_SPECS, TEXTURED_TARGET, FitSpec, board_scene, fit_sensor, simulate_measures

__all__ = ["CalibrationError", "Captures", "DistanceMeasure", "read_captures", "write_captures", "plane_measures",
           "plane_distance", "fit_sensor", "simulate_measures", "board_scene", "FitSpec", "FIT_SPECS",
           "TEXTURED_TARGET", "ROI_FRACTION", "TRIM_SHARE", "write_result"]


def write_result(result: dict, path) -> Path:
    """Write a fit result as JSON at ``path``, atomically; an existing file is refused (never overwritten)."""
    path = Path(path)
    if path.exists():
        raise CalibrationError(f"{path} exists; choose a new output file (a result is never written over a file)")
    atomic_write_text(path, json.dumps(result, indent=1, default=json_default) + "\n")
    return path
