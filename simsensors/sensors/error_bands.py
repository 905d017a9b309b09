"""What depth error to expect from a sensor: bias and spread against distance and incidence, as measured on the
simulator by ``tools/measure_error_bands.py`` (its table is ``error_bands_table.py``, written by that tool's
``--install``; the table names the scene, the region, the seeds and the simsensors version that produced it).

``expected_error(sensor, z_m, incidence_deg=0, surface="matte")`` interpolates linearly in distance and in
incidence angle between the measured points and refuses to extrapolate. ``surface`` is ``"matte"`` (the
thesis wall's textured concrete) or ``"dark"`` (black PLA). Where the sensor gave (almost) no depth at a
measured point (under 5 % of the region) bias and sigma are None.
"""
from __future__ import annotations

import numpy as np

try:
    from .error_bands_table import TABLE as _TABLE    # written by tools/measure_error_bands.py --install
except ImportError:                                   # not installed yet: every lookup says how to make it
    _TABLE = {}

__all__ = ["expected_error", "error_table"]


def error_table() -> dict:
    """The installed table (``{"version", "seeds", "sensors": {name: {preset: {surface: {angle: [...]}}}}``);
    empty when none is installed."""
    return _TABLE


def _at_angle(points: list, z: float):
    zs = np.array([p["z_m"] for p in points], float)
    if not zs.min() <= z <= zs.max():
        raise ValueError(f"no error band measured at z = {z:g} m: the table covers {zs.min():g} to {zs.max():g} m")
    j = int(np.searchsorted(zs, z))
    lo, hi = points[max(0, j - 1)], points[min(j, len(points) - 1)]
    if z == zs[min(j, len(points) - 1)]:
        lo = hi
    t = 0.0 if lo is hi or hi["z_m"] == lo["z_m"] else (z - lo["z_m"]) / (hi["z_m"] - lo["z_m"])
    out = {"valid_fraction": (1 - t) * lo["valid_fraction"] + t * hi["valid_fraction"]}
    for k in ("bias_m", "sigma_m"):
        out[k] = None if lo[k] is None or hi[k] is None else (1 - t) * lo[k] + t * hi[k]
    return out


def expected_error(sensor, z_m: float, incidence_deg: float = 0.0, surface: str = "matte") -> dict:
    """``{"bias_m", "sigma_m", "valid_fraction", "source"}`` expected of ``sensor`` (a Sensor, or a name) on a
    flat ``surface`` at z-depth ``z_m`` seen at ``incidence_deg``; ValueError outside the measured range or for
    a sensor, preset or surface the table does not hold."""
    table = error_table()
    name = sensor if isinstance(sensor, str) else sensor.name
    preset = None if isinstance(sensor, str) else sensor.preset
    by_preset = table.get("sensors", {}).get(name)
    if by_preset is None:
        raise ValueError(f"no error band measured for sensor {name!r}; run tools/measure_error_bands.py "
                         f"--sensors {name} --install")
    key = preset or "default"
    if key not in by_preset:
        raise ValueError(f"no error band measured for sensor {name!r} preset {key!r} (measured: "
                         f"{', '.join(sorted(by_preset))}); run tools/measure_error_bands.py --presets --install")
    if not isinstance(sensor, str) and not _default_params(sensor):
        raise ValueError(f"sensor {name!r} has parameters other than its preset's: the table holds the preset's "
                         f"bands only")
    by_surface = by_preset[key].get(surface)
    if by_surface is None:
        raise ValueError(f"surface must be one of {sorted(by_preset[key])}, got {surface!r}")
    angles = sorted(float(a) for a in by_surface)
    a = float(incidence_deg)
    if not angles[0] <= a <= angles[-1]:
        raise ValueError(f"no error band measured at {a:g} deg incidence: the table covers {angles[0]:g} to "
                         f"{angles[-1]:g} deg")
    j = int(np.searchsorted(angles, a))
    a_lo, a_hi = angles[max(0, j - 1)], angles[min(j, len(angles) - 1)]
    if a == a_hi:
        a_lo = a_hi
    lo, hi = _at_angle(by_surface[f"{a_lo:g}"], z_m), _at_angle(by_surface[f"{a_hi:g}"], z_m)
    t = 0.0 if a_hi == a_lo else (a - a_lo) / (a_hi - a_lo)
    out = {"valid_fraction": (1 - t) * lo["valid_fraction"] + t * hi["valid_fraction"]}
    for k in ("bias_m", "sigma_m"):
        out[k] = None if lo[k] is None or hi[k] is None else (1 - t) * lo[k] + t * hi[k]
    out["source"] = f"tools/measure_error_bands.py, simsensors {table.get('version')}, seeds {table.get('seeds')}"
    return out


def _default_params(sensor) -> bool:
    """Whether ``sensor``'s parameters are its preset's (the bands were measured with nothing else set),
    the image size aside."""
    ref = type(sensor)(preset=sensor.preset)
    a, b = dict(vars(sensor.params)), dict(vars(ref.params))
    for k in ("width", "height"):
        a.pop(k, None)
        b.pop(k, None)
    return a == b
