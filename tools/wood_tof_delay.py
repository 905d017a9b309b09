#!/usr/bin/env python
"""What the wood's subsurface transport does to a time-of-flight reading, and which coefficients the study may use.

What it computes
----------------
Light that a translucent material reflects has travelled a mean path ``l`` inside it
(:func:`simsensors.render.subsurface.dipole_mean_path_mm`, the dipole of Jensen et al. 2001 with the
time-resolved mean path of Patterson, Chance and Wilson 1989), so a ToF camera reads it ``eta * l / 2`` too
far; the ToF integrator adds that delay (``simsensors/render/tof.py``). For a grid of reduced scattering
``mu_s'`` and absorption ``mu_a`` coefficients the tool prints the dipole's total diffuse reflectance R_d,
the radii holding 50 / 90 % of the reflected power (the halo the D415's dots get), the mean path and the ToF
range bias. It then solves for

* the absorption whose R_d equals the wood's 850 nm albedo at the study's ``mu_s'`` (the inversion of R_d
  that Jensen & Buhler 2002 use to build a translucent material from its reflectance), and
* the smallest ``mu_s'`` (each with its albedo-consistent ``mu_a``) whose ToF bias keeps the simulated ToF
  inside the thesis' "good board distance at 0 deg, short range" band (the thesis study's finding 5a:
  within ``--share`` of the distance): with the simulated ToF's own bias on the board without the delay
  (``--tof-bias-mm``, -4.55 mm on the 500 mm board in the full study before the delay was modelled;
  negative = reads far), the delay may add at most ``share * d + bias``.

What it backs
-------------
* ``simsensors/scene/study_materials.py``: ``WOOD_NIR_MU_A = 0.0499`` (R_d = the 0.6 albedo at
  ``WOOD_NIR_MU_S_PRIME = 5.5``) and the comment that the ToF band allows ``mu_s' >= 3.2 /mm``;
* README "Subsurface" paragraph and ``simsensors/sensors/realsense.py`` / ``render/subsurface.py``
  docstrings: half the light within 0.39 mm, 90 % within 1.6 mm, mean path 4.2 mm, a ToF reads the wood
  3.1 mm far.

Run
---
::

    .venv/bin/python tools/wood_tof_delay.py [--out DIR] [--tof-bias-mm -4.55] [--distance-mm 500] [--share 0.02]

Under a second (closed-form dipole, no rendering), so there is no quick mode. With ``--out`` it also writes
``wood_tof_delay.csv`` (the table) and ``wood_tof_delay.json`` (the solved coefficients and the study's row).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _toolkit import OutDir  # noqa: E402

TOOL = "wood_tof_delay"
MU_S_GRID = (1.0, 2.0, 4.0, 8.0)
MU_A_GRID = (0.003, 0.007, 0.015, 0.03, 0.06, 0.1)


def albedo_mu_a(mu_s_prime: float, albedo: float, eta: float) -> float:
    """The absorption (1/mm) whose dipole total diffuse reflectance is ``albedo`` (R_d falls with mu_a)."""
    from scipy.optimize import brentq

    from simsensors.render.subsurface import dipole_total_reflectance
    return float(brentq(lambda a: dipole_total_reflectance(mu_s_prime, a, eta) - albedo, 1e-6, 10.0, xtol=1e-9))


def row(mus: float, mua: float, eta: float, albedo: float, room_mm: float) -> dict:
    from simsensors.render.subsurface import dipole_mean_path_mm, dipole_total_reflectance, radius_for_fraction
    path = dipole_mean_path_mm(mus, mua, eta)
    bias = eta * path / 2.0
    rd = dipole_total_reflectance(mus, mua, eta)
    return {"mu_s_prime_per_mm": mus, "mu_a_per_mm": round(mua, 5), "R_d": round(rd, 4),
            "r50_mm": round(radius_for_fraction(mus, mua, eta, 0.5), 3),
            "r90_mm": round(radius_for_fraction(mus, mua, eta, 0.9), 3),
            "mean_path_mm": round(path, 3), "tof_bias_mm": round(bias, 3),
            "albedo_ok": abs(rd - albedo) <= 0.05, "tof_ok": bias <= room_mm}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="also write the table and the solved values here")
    ap.add_argument("--tof-bias-mm", type=float, default=-4.55,
                    help="simulated ToF E_d_vs_truth on the board at the distance, without the delay")
    ap.add_argument("--distance-mm", type=float, default=500.0)
    ap.add_argument("--share", type=float, default=0.02, help="band of the good board distance, share of d")
    a = ap.parse_args(argv)
    out = OutDir(a.out, TOOL) if a.out is not None else None
    if out:
        out.check(f"{TOOL}.csv", f"{TOOL}.json")

    from scipy.optimize import brentq

    from simsensors.render.subsurface import dipole_mean_path_mm
    from simsensors.scene.materials import get_material
    from simsensors.scene.study_materials import WOOD_NIR_MU_A, WOOD_NIR_MU_S_PRIME

    app = get_material("wood").appearance("nir")
    eta = float(app.int_ior)
    albedo = float(sum(app.reflectance) / 3.0)
    room = a.share * a.distance_mm + a.tof_bias_mm          # the delay may add this much (mm)
    print(f"wood index {eta}, 850 nm albedo {albedo}; study coefficients mu_s' {WOOD_NIR_MU_S_PRIME} /mm, "
          f"mu_a {WOOD_NIR_MU_A} /mm")
    print(f"ToF at {a.distance_mm:.0f} mm: own bias {a.tof_bias_mm:+.2f} mm, band +-{a.share * a.distance_mm:.1f} mm "
          f"-> room for a delay of {room:.2f} mm")
    rows = []
    for mus in sorted(set(MU_S_GRID) | {WOOD_NIR_MU_S_PRIME}):
        for mua in MU_A_GRID:
            rows.append(row(mus, mua, eta, albedo, room))
        r = row(mus, albedo_mu_a(mus, albedo, eta), eta, albedo, room)
        r["albedo_consistent"] = True
        rows.append(r)
    print(f"{'mu_s_prime':>10} {'mu_a':>8} {'R_d':>6} {'r50_mm':>7} {'r90_mm':>7} {'path_mm':>8} "
          f"{'tof_bias_mm':>11} albedo  ToF-ok")
    for r in rows:
        is_study = (r["mu_s_prime_per_mm"], r["mu_a_per_mm"]) == (WOOD_NIR_MU_S_PRIME, WOOD_NIR_MU_A)
        mark = ("  <- R_d = albedo" if r.get("albedo_consistent") else "") + ("  * study" if is_study else "")
        print(f"{r['mu_s_prime_per_mm']:10.1f} {r['mu_a_per_mm']:8.4f} {r['R_d']:6.3f} {r['r50_mm']:7.2f} "
              f"{r['r90_mm']:7.2f} {r['mean_path_mm']:8.2f} {r['tof_bias_mm']:11.2f} "
              f"{'yes' if r['albedo_ok'] else 'no':>6}  {'yes' if r['tof_ok'] else 'no':>6}{mark}")

    mua_fit = albedo_mu_a(WOOD_NIR_MU_S_PRIME, albedo, eta)

    def excess(mus):            # ToF bias with the albedo-consistent mu_a, minus the room the band leaves
        return eta * dipole_mean_path_mm(mus, albedo_mu_a(mus, albedo, eta), eta) / 2.0 - room

    min_mus = float(brentq(excess, 0.2, 50.0, xtol=1e-4)) if excess(0.2) > 0 > excess(50.0) else None
    study = row(WOOD_NIR_MU_S_PRIME, WOOD_NIR_MU_A, eta, albedo, room)
    print(f"\nmu_a whose R_d is the {albedo} albedo at mu_s' {WOOD_NIR_MU_S_PRIME} /mm: {mua_fit:.4f} /mm "
          f"(study: {WOOD_NIR_MU_A})")
    print("smallest mu_s' (albedo-consistent mu_a) that keeps the ToF in the band: "
          + (f"{min_mus:.2f} /mm" if min_mus is not None else "none in 0.2-50 /mm"))
    print(f"study wood: R_d {study['R_d']}, half the light within {study['r50_mm']} mm, 90 % within "
          f"{study['r90_mm']} mm, mean path {study['mean_path_mm']} mm, ToF reads it {study['tof_bias_mm']} mm far")
    if out:
        fields = list(rows[0]) + ["albedo_consistent"]
        out.write_csv(f"{TOOL}.csv", [{**{"albedo_consistent": False}, **r} for r in rows], fields)
        p = out.write_json(f"{TOOL}.json", {
            "eta": eta, "albedo": albedo, "room_mm": room, "tof_bias_without_delay_mm": a.tof_bias_mm,
            "distance_mm": a.distance_mm, "share": a.share,
            "study_mu_s_prime_per_mm": WOOD_NIR_MU_S_PRIME, "study_mu_a_per_mm": WOOD_NIR_MU_A,
            "mu_a_for_albedo_per_mm": mua_fit, "min_mu_s_prime_in_band_per_mm": min_mus, "study": study})
        print("wrote", p.parent)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
