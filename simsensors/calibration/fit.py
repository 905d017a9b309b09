"""Fit a simulated sensor's free noise and unit-calibration parameters to captures of a flat target.

Method (docs/calibration.md):

1. The captures are measured (:func:`~simsensors.calibration.captures.plane_measures`): per distance the
   target's distance along the optical axis (trimmed plane fits) and the temporal noise.
2. The simulation captures a board facing the camera at each nominal distance (else at the measured one)
   with the captures' intrinsics (or a central crop of them), as many frames per distance as
   ``sim_frames``, and measures them the same way. The renders are memoised: a changed processing parameter
   does not render again.
3. The scale ``calib_baseline_scale`` s multiplies the simulated depth (``z' = s z``, the disparity-to-depth
   conversion; module docstring of ``sensors/stereo.py``), so for a given noise parameter the least-squares
   scale over the distances is closed-form, ``s = sum(m_i o_i) / sum(m_i^2)`` (m: simulated, o: measured
   distance), and the simulated noise scales with it. Only with nominal distances; without them the
   scale is not fitted.
4. The noise parameter: a coarse grid (log-spaced over its range), then a bounded scalar refinement
   (scipy.optimize.minimize_scalar) of ``sum_i log(s sigma_i(p) / sigma_obs_i)^2`` between the neighbours of
   the best grid point. Common random numbers: every evaluation uses the same capture seeds.
5. A last simulation with both fitted values gives the residuals reported (not the closed form).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..render import render_memo
from ..scene.loading import scene_from_toml
from ..scene.materials import Appearance, Material, get_material, register_material
from ..sensors import make_sensor
from .captures import CalibrationError, Captures, plane_measures

__all__ = ["FitSpec", "FIT_SPECS", "fit_sensor", "simulate_measures", "board_scene", "TEXTURED_TARGET"]


@dataclass(frozen=True)
class FitSpec:
    """What is fitted for a sensor: its noise parameter and the range searched, and whether it has the
    stereo / structured-light scale ``calib_baseline_scale``."""

    noise_param: str
    noise_range: tuple
    scale_param: str | None


#: per sensor: the parameter whose value sets its temporal depth noise, and its unit-calibration scale
FIT_SPECS = {
    "d415": FitSpec("speckle_contrast", (0.03, 0.6), "calib_baseline_scale"),
    "oak_d_lite": FitSpec("read_noise_e", (1.0, 200.0), "calib_baseline_scale"),
    "basler_tof": FitSpec("read_noise_e", (3.0, 600.0), None),
    "xtion": FitSpec("read_noise_e", (1.0, 400.0), None),
    "ideal": FitSpec("", (), None),
}

#: the most frames per distance a fit simulates (by default as many as the captures hold)
MAX_SIM_FRAMES = 8

#: a noise texture for passive stereo (the OAK-D-Lite sees no pattern on a plain board)
TEXTURED_TARGET = "calibration_noise_texture"


def _target_material(sensor: str) -> str:
    if sensor != "oak_d_lite":
        return "matte_white"
    try:
        get_material(TEXTURED_TARGET)
    except KeyError:
        app = Appearance("diffuse", (0.5, 0.5, 0.5), texture="noise", texture_scale_m=1.0, texture_contrast=0.5)
        register_material(Material(TEXTURED_TARGET, visible=app, nir=app,
                                   source="calibration target: a printed noise texture (passive stereo needs one)"))
    return TEXTURED_TARGET


def board_scene(z_m: float, material: str = "matte_white"):
    """A 4 x 3 m board facing the camera, front face at ``z_m``, under constant ambient light (the target)."""
    return scene_from_toml(f'''
name = "calibration_target_{z_m * 1000:.0f}mm"
[[objects]]
kind = "board"
size_m = [4.0, 3.0, 0.02]
position_m = [0.0, 0.0, {z_m + 0.01}]
material = "{material}"
[[lights]]
kind = "constant"
radiance = 0.3
''')


def _sensor_kwargs(K, crop):
    """width, height, fov_x_deg of the simulation: the captures' own grid, or its central ``crop`` (W, H) at
    the same focal length (a narrower field of view)."""
    w, h = (K.width, K.height) if crop is None else (int(crop[0]), int(crop[1]))
    return {"width": w, "height": h, "fov_x_deg": math.degrees(2.0 * math.atan(w / (2.0 * K.fx)))}


def simulate_measures(sensor: str, targets: list, K, params: dict, frames: int, seed: int = 0, crop=None,
                      units_per_m: float = 5000.0) -> list:
    """The measures of simulated captures: ``targets`` [(label, z_m, nominal_m)], ``frames`` captures each (seeds
    ``seed + k``), depth rounded to the PNG units as the user's files are."""
    kw = _sensor_kwargs(K, crop)
    s = make_sensor(sensor, **kw, **params)
    Ks = s.depth_intrinsics
    mat = _target_material(sensor)
    out = []
    for label, z, nominal in targets:
        scene = board_scene(z, mat)
        fr = []
        for k in range(frames):
            d = s.capture(scene, seed=seed + k).depth_m
            fr.append((np.round(d.astype(np.float64) * units_per_m) / units_per_m).astype(np.float32))
        out.append(plane_measures(fr, Ks, label, nominal))
    return out


def fit_sensor(captures: Captures, sensor: str, *, fixed: dict | None = None, noise_param: str | None = None,
               noise_range=None, fit_scale: bool = True, sim_frames: int | None = None, grid: int = 5,
               refine_iters: int = 8,
               crop=None, seed: int = 0, units_per_m: float = 5000.0, progress=None) -> dict:
    """Fit ``sensor``'s noise parameter (and ``calib_baseline_scale`` where the sensor has it and the captures
    carry nominal distances) to ``captures``. Returns a JSON-able dict: the fitted values (labelled fitted),
    the measured and simulated figures per distance, the residuals and the ``--param`` command line."""
    from scipy.optimize import minimize_scalar  # deferred: scipy.optimize loads only for a fit

    if sensor not in FIT_SPECS:
        raise CalibrationError(f"no fit is defined for sensor {sensor!r}; sensors: {', '.join(sorted(FIT_SPECS))}")
    spec = FIT_SPECS[sensor]
    fixed = dict(fixed or {})
    noise_param = noise_param or spec.noise_param
    lo, hi = tuple(noise_range or spec.noise_range) or (None, None)
    K = captures.intrinsics
    obs = [plane_measures(f, K, label, captures.nominal_m.get(label)) for label, f in captures.frames.items()]
    obs = [o for o in obs if math.isfinite(o.distance_m) and math.isfinite(o.noise_m) and o.noise_m > 0]
    if not obs:
        raise CalibrationError("no distance of the captures has a measurable plane and temporal noise "
                               "(the target must fill the central half of the image)")
    if sim_frames is None:
        # as many frames as the captures: the median of per-pixel sample stds depends on the frame count
        sim_frames = min(MAX_SIM_FRAMES, min(o.n_frames for o in obs))
    targets = [(o.label, o.nominal_m if o.nominal_m is not None else o.distance_m, o.nominal_m) for o in obs]
    with_scale = bool(fit_scale and spec.scale_param and all(o.nominal_m is not None for o in obs))
    o_dist = np.array([o.distance_m for o in obs])
    o_noise = np.array([o.noise_m for o in obs])
    evals = []

    def run(p_value, scale=1.0):
        params = dict(fixed)
        if noise_param:
            params[noise_param] = float(p_value)
        if scale != 1.0:
            params[spec.scale_param] = float(scale)
        sim = simulate_measures(sensor, targets, K, params, sim_frames, seed, crop, units_per_m)
        return np.array([m.distance_m for m in sim]), np.array([m.noise_m for m in sim]), sim

    def cost(logp):
        m_dist, m_noise, _ = run(math.exp(logp))
        s = float(np.sum(m_dist * o_dist) / np.sum(m_dist * m_dist)) if with_scale else 1.0
        c = float(np.sum(np.log(s * m_noise / o_noise) ** 2))
        evals.append({noise_param: math.exp(logp), "scale": s, "cost": c})
        if progress:
            progress(f"{noise_param} = {math.exp(logp):.4g}: scale {s:.4f}, cost {c:.4g}")
        return c if math.isfinite(c) else 1e9

    with render_memo(max_entries=len(targets) * sim_frames + 2):
        if noise_param:
            xs = np.linspace(math.log(lo), math.log(hi), int(grid))
            cs = [cost(x) for x in xs]
            i = int(np.argmin(cs))
            a, b = xs[max(i - 1, 0)], xs[min(i + 1, len(xs) - 1)]
            r = minimize_scalar(cost, bounds=(a, b), method="bounded",
                                options={"maxiter": int(refine_iters), "xatol": 0.01})
            p_fit = float(math.exp(r.x if r.fun <= min(cs) else xs[i]))
        else:
            p_fit = None
        m_dist, m_noise, _ = run(p_fit if p_fit is not None else 0.0)
        s_fit = float(np.sum(m_dist * o_dist) / np.sum(m_dist * m_dist)) if with_scale else 1.0
        # the fitted unit simulated (not the closed form): the residuals reported
        f_dist, f_noise, f_sim = run(p_fit if p_fit is not None else 0.0, s_fit)
    fitted = {}
    if noise_param:
        fitted[noise_param] = round(p_fit, 4)
    if with_scale:
        fitted[spec.scale_param] = round(s_fit, 5)
    rows = []
    for o, sd, sn in zip(obs, f_dist, f_noise):
        rows.append({"label": o.label, "nominal_m": o.nominal_m, "measured_distance_m": o.distance_m,
                     "measured_bias_m": o.bias_m, "measured_noise_m": o.noise_m, "frames": o.n_frames,
                     "valid_fraction": o.valid_fraction, "simulated_distance_m": float(sd),
                     "simulated_noise_m": float(sn), "distance_residual_m": float(sd - o.distance_m),
                     "noise_residual_rel": float(sn / o.noise_m - 1.0)})
    cmd = " ".join(f"--param {k}={v}" for k, v in {**fixed, **fitted}.items())
    return {"format": "simsensors-calibration/1", "sensor": sensor, "role": "fitted", "fitted": fitted,
            "fixed": fixed, "noise_param": noise_param or None,
            "scale_fitted": with_scale,
            "scale_note": None if with_scale else ("not fitted: the sensor has no calibration scale or the captures "
                                                   "carry no nominal distances"),
            "distances": rows,
            "rms_distance_residual_m": float(np.sqrt(np.mean((f_dist - o_dist) ** 2))),
            "rms_noise_residual_rel": float(np.sqrt(np.mean((f_noise / o_noise - 1.0) ** 2))),
            "simulation": {**_sensor_kwargs(K, crop), "frames_per_distance": sim_frames, "seed": seed,
                           "evaluations": evals},
            "command": f"simsensors render SCENE --sensor {sensor} {cmd}".strip()}
