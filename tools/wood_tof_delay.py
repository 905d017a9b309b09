"""What the wood's subsurface transport would do to a time-of-flight reading, against the thesis.

Usage::

    python scripts/wood_tof_delay.py [--tof-bias-mm -4.55] [--distance-mm 500] [--share 0.02]

Light that a translucent material reflects has travelled a mean path ``l`` inside it
(:func:`simsensors.render.subsurface.dipole_mean_path_mm`), so a ToF camera reads it ``eta * l / 2`` too
far; the ToF integrator adds it (``render/tof.py``). The thesis found every sensor's board distance
fine at 0 deg and short range (REFERENCE 4.2 item 5; the study's finding 5a: within ``share`` of the
distance). With the simulated ToF's own bias on the board at that distance WITHOUT the delay
(``--tof-bias-mm``: E_d_vs_truth of the stop-5 full study, -4.55 mm, negative = reads far), the delay may add at
most ``share * d + bias`` before the ToF leaves that band. The table prints, per (mu_s', mu_a), the total reflectance R_d (column ``albedo``: within 0.05 of
the wood's 850 nm albedo, which the dipole should reproduce), the radii holding 50 / 90 % of the reflected
power (what the D415's dots see) and the ToF range bias, and marks the pairs the thesis' ToF distance
allows (``*``: the study's wood, mu_s' 5.5 /mm, the NIR end of published Kubelka-Munk scattering of aspen and
spruce, and mu_a 0.0499 /mm, the value whose R_d is the 0.6 albedo; stop 6 had mu_s' 2 /mm and mu_a 0.0181 /mm,
stop 5 mu_a 0.007 /mm).
"""
from __future__ import annotations

import argparse


def main():
    from simsensors.render.subsurface import (dipole_mean_path_mm, dipole_total_reflectance,
                                              radius_for_fraction)
    from simsensors.scene.study_materials import WOOD_NIR_MU_A, WOOD_NIR_MU_S_PRIME
    from simsensors.scene.materials import get_material

    ap = argparse.ArgumentParser()
    ap.add_argument("--tof-bias-mm", type=float, default=-4.55,
                    help="simulated ToF E_d_vs_truth on the board at the distance, without the delay")
    ap.add_argument("--distance-mm", type=float, default=500.0)
    ap.add_argument("--share", type=float, default=0.02)
    a = ap.parse_args()
    app = get_material("wood").appearance("nir")
    eta = float(app.int_ior)
    albedo = float(sum(app.reflectance) / 3.0)
    room = a.share * a.distance_mm + a.tof_bias_mm          # the delay may add this much (mm)
    print(f"wood index {eta}, 850 nm albedo {albedo}; study coefficients mu_s' {WOOD_NIR_MU_S_PRIME} /mm, mu_a {WOOD_NIR_MU_A} /mm")
    print(f"ToF at {a.distance_mm:.0f} mm: own bias {a.tof_bias_mm:+.2f} mm, band +-{a.share * a.distance_mm:.1f} mm "
          f"-> room for a delay of {room:.2f} mm")
    print(f"{'mu_s_prime':>10} {'mu_a':>7} {'R_d':>6} {'r50_mm':>7} {'r90_mm':>7} {'path_mm':>8} {'tof_bias_mm':>11} albedo  ok")
    for mus in sorted({1.0, 2.0, 4.0, 8.0, WOOD_NIR_MU_S_PRIME}):
        for mua in sorted({0.003, 0.007, 0.015, 0.03, 0.06, 0.1} | ({WOOD_NIR_MU_A} if mus == WOOD_NIR_MU_S_PRIME else set())):
            l = dipole_mean_path_mm(mus, mua, eta)
            bias = eta * l / 2.0
            mark = " *" if (mus, mua) == (WOOD_NIR_MU_S_PRIME, WOOD_NIR_MU_A) else ""
            rd = dipole_total_reflectance(mus, mua, eta)
            print(f"{mus:10.1f} {mua:7.3f} {rd:6.3f} "
                  f"{radius_for_fraction(mus, mua, eta, 0.5):7.2f} {radius_for_fraction(mus, mua, eta, 0.9):7.2f} "
                  f"{l:8.2f} {bias:11.2f} {'yes' if abs(rd - albedo) <= 0.05 else 'no':>6}  "
                  f"{'yes' if bias <= room else 'no'}{mark}")


if __name__ == "__main__":
    main()
