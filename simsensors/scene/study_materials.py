"""Materials of the two studies (thesis metrology study and Pepper whiteboard), with their sources.

Every material has a visible appearance (RGB imagers under room light) and a near-infrared one (850 nm: the
ToF illumination, the D415 dot projector and the Xtion speckle). Conductors carry complex indices of
refraction per RGB channel taken at 650 / 550 / 450 nm (R, G, B) for ``visible`` and at 850 nm (all three
channels) for ``nir``, linearly interpolated in the cited tables:

* Fe: P. B. Johnson and R. W. Christy, Phys. Rev. B 9, 5056 (1974), via refractiveindex.info
  (``database/data-nk/main/Fe/Johnson.yml``).
* Al: A. D. Rakic, Appl. Opt. 34, 4755 (1995), via refractiveindex.info (``main/Al/Rakic.yml``).
* Ni: E. D. Palik, Handbook of Optical Constants of Solids (1985), as bundled with Mitsuba 3
  (``mitsuba/data/ior/Ni_palik.*.spd``).

Diffuse albedos and roughnesses without a cited table are estimates; each says so, with its reasoning.
"""
from __future__ import annotations

from .materials import Appearance, Material, register_material

__all__ = ["STUDY_MATERIALS", "FE_ETA_K", "AL_ETA_K", "NI_ETA_K", "WOOD_NIR_MU_S_PRIME", "WOOD_NIR_MU_A"]


# wood at 850 nm, 1/mm: see the 'wood' material below
WOOD_NIR_MU_S_PRIME = 5.5
WOOD_NIR_MU_A = 0.0499


def _grey(v: float) -> tuple:
    return (v, v, v)


# (eta, k) per band; visible channels are (650, 550, 450) nm, nir is 850 nm in all three channels.
FE_ETA_K = {"visible": ((2.911, 2.950, 2.584), (3.089, 2.932, 2.767)),   # Johnson & Christy 1974
            "nir": (_grey(2.948), _grey(3.459))}                          # normal reflectance 0.51 / 0.57
AL_ETA_K = {"visible": ((1.558, 1.015, 0.633), (7.712, 6.627, 5.454)),   # Rakic 1995
            "nir": (_grey(2.588), _grey(8.169))}                          # 0.91 / 0.87 (interband dip)
NI_ETA_K = {"visible": ((2.014, 1.772, 1.629), (3.808, 3.253, 2.654)),   # Palik 1985 (Mitsuba data)
            "nir": (_grey(2.579), _grey(4.536))}                          # 0.61 / 0.69


def _conductor(table: dict, band: str, alpha: float, tint: float = 1.0) -> Appearance:
    eta, k = table[band]
    return Appearance("roughconductor", _grey(tint), alpha=alpha, eta=eta, k=k)


STUDY_MATERIALS = (
    Material(
        "wood",
        # Light plywood / spruce board: albedo rising from blue to red (0.26 / 0.40 / 0.55), matte.
        # Low-contrast grain (15 % std) on a 0.8 m tile (one tile across the board, 1.6 mm texels); the
        # grain shows less at 850 nm where wood is brighter and more uniform (lignin absorbs in the
        # visible, cellulose reflects in the NIR).
        visible=Appearance("diffuse", (0.55, 0.40, 0.26), texture="wood_grain", texture_scale_m=0.8,
                           texture_contrast=0.15),
        # Subsurface transport at 850 nm (render.subsurface): reduced scattering 5.5 /mm, the NIR end of the
        # 5.5-10 /mm scattering coefficients that a Kubelka-Munk analysis of VIS-NIR reflectance gives for
        # aspen and black spruce, falling towards long wavelengths (J. Near Infrared Spectrosc. 22, 2014,
        # doi 10.1255/jnirs.1174, abstract; a K-M S of 5.5 /mm read as mu_s' = 4/3 S would be 7.3 /mm, so 5.5
        # is the translucent end). The earlier value, 2 /mm, recalled from time-resolved measurements of
        # dry softwood (Kienle et al. 2008; D'Andrea et al. 2008) and never checked, made a ToF read
        # the board 8.6 mm far, which the thesis' good ToF board distance at 0.5 m rules out (with the
        # albedo-consistent mu_a it allows mu_s' >= 3.2 /mm: tools/wood_tof_delay.py).
        # The absorption is not taken from a paper but set so that the dipole's total diffuse reflectance
        # equals the 0.6 albedo above (R_d 0.600 at 0.0499 /mm; the inversion of R_d that Jensen & Buhler
        # 2002 use to build a translucent material from its reflectance), so the spread and the power
        # describe the same material. Half the light leaves within 0.39 mm of the point of entry, 90 %
        # within 1.6 mm; it travels 4.2 mm inside on average, so a ToF reads wood 3.1 mm far. Not in the
        # visible, where lignin absorbs and the spread is shorter (not modelled).
        nir=Appearance("diffuse", _grey(0.60), texture="wood_grain", texture_scale_m=0.8, texture_contrast=0.06,
                       subsurface_mu_s_prime_per_mm=WOOD_NIR_MU_S_PRIME, subsurface_mu_a_per_mm=WOOD_NIR_MU_A),
        source="estimate: light wood VIS albedo 0.26-0.55 and about 0.6 at 850 nm, as in published wood "
               "reflectance spectra (e.g. ECOSTRESS spectral library, construction wood); grain contrast estimate; "
               "NIR subsurface mu_s' 5.5 /mm, the NIR end of the Kubelka-Munk scattering of aspen and spruce "
               "(J. Near Infrared Spectrosc. 2014, doi 10.1255/jnirs.1174); "
               "mu_a 0.0499 /mm so that the dipole's R_d equals the 0.6 albedo",
    ),
    Material(
        "wood_turned",
        # Turned wooden ball (the wood sphere set): the wood above, with the rings running round the
        # sphere's pole (Mitsuba's sphere uv is azimuth x polar angle, so the plain grain would fan out).
        visible=Appearance("diffuse", (0.55, 0.40, 0.26), texture="wood_rings", texture_scale_m=0.8,
                           texture_contrast=0.15),
        nir=Appearance("diffuse", _grey(0.60), texture="wood_rings", texture_scale_m=0.8, texture_contrast=0.06,
                       subsurface_mu_s_prime_per_mm=WOOD_NIR_MU_S_PRIME, subsurface_mu_a_per_mm=WOOD_NIR_MU_A),
        source="as 'wood' (estimate); ring orientation chosen for the sphere's uv map",
    ),
    Material(
        "concrete",
        # Fair-faced concrete: grey, matte, strong texture from pores, sand and aggregate (40 % std).
        visible=Appearance("diffuse", (0.37, 0.36, 0.34), texture="concrete", texture_scale_m=1.0,
                           texture_contrast=0.40),
        nir=Appearance("diffuse", _grey(0.42), texture="concrete", texture_scale_m=1.0, texture_contrast=0.35),
        source="estimate: concrete albedo about 0.35 in VIS and 0.4 at 850 nm (ECOSTRESS spectral library, "
               "concrete); pores and aggregate modelled by the 'concrete' texture (estimate)",
    ),
    Material(
        "iron",
        # Wrought iron sphere, slightly shiny: rough conductor (GGX alpha 0.2, estimate).
        visible=_conductor(FE_ETA_K, "visible", alpha=0.20),
        nir=_conductor(FE_ETA_K, "nir", alpha=0.20),
        source="Fe n,k: Johnson & Christy 1974 (refractiveindex.info); roughness alpha 0.2 estimate",
    ),
    Material(
        "iron_oxidized",
        # Alternative finish for the iron spheres (not used by the study scenes): forged iron under its black
        # oxide (mill scale), modelled as a rough dielectric layer over a dark diffuse base. Layer index:
        # magnetite Fe3O4 at 850 nm n 2.236 (k 0.155 left out: F0 0.146 without, 0.148 with it; Querry 1985,
        # CRDC-CR-85034, via refractiveindex.info main/Fe3O4/Querry), used in the visible too (not checked
        # there). Roughness 0.19: the fits of MERL's measured "black-oxidized-steel" (Ngan, Durand & Matusik
        # 2005, Cook-Torrance m 0.19, a Beckmann width taken as the GGX alpha; shifted-gamma fit alpha
        # 0.19-0.20, Bagher et al. 2012 as tabulated in jdupuy/dj_brdf). Base albedo 0.03: a cast-iron object
        # measured flat 0.026-0.030 over 400-700 nm (AntonPalmqvist/physically-based-api, cast-iron; assumed
        # the same at 850 nm). The MERL fits put 40-47 % of that steel's reflected light in the diffuse term;
        # this layer model puts about 15 % there (base 0.03 under an interface of F0 0.15), so it is the
        # glossier reading (what it does to the sphere findings: iron_finish_probe in docs/probes.md).
        visible=Appearance("roughplastic", _grey(0.03), alpha=0.19, int_ior=2.236),
        nir=Appearance("roughplastic", _grey(0.03), alpha=0.19, int_ior=2.236),
        source="magnetite n 2.236 at 850 nm (Querry 1985); alpha 0.19 from MERL black-oxidized-steel fits "
               "(Ngan et al. 2005; Bagher et al. 2012); base albedo 0.03 from a measured cast-iron object",
    ),
    Material(
        "aluminium",
        # Polished aluminium sphere, gleaming: nearly smooth conductor (alpha 0.05, estimate).
        visible=_conductor(AL_ETA_K, "visible", alpha=0.05),
        nir=_conductor(AL_ETA_K, "nir", alpha=0.05),
        source="Al n,k: Rakic 1995 (refractiveindex.info); roughness alpha 0.05 estimate",
    ),
    Material(
        "pla_black",
        # Black opaque PLA print: uniform, no texture, low albedo. PLA n = 1.46 (estimate from typical
        # PLA refractive index 1.45-1.47); layer lines scatter the coating reflection (alpha 0.25).
        # NIR choice: 0.10. Carbon-black pigmented plastics stay at ~0.05 at 850 nm, dye-coloured ones
        # reach 0.2-0.5; the thesis' ToF and D415 both saw the black cuboids, so a low but not
        # vanishing 850 nm albedo is taken (estimate).
        visible=Appearance("roughplastic", _grey(0.04), alpha=0.25, int_ior=1.46),
        nir=Appearance("roughplastic", _grey(0.10), alpha=0.25, int_ior=1.46),
        source="estimate: black PLA albedo 0.04 (VIS), 0.10 at 850 nm (between carbon-black and dye-based "
               "black plastics); PLA index 1.46",
    ),
    Material(
        "whiteboard",
        # Glossy white board (melamine / enamelled steel): bright diffuse base under a smooth coating.
        visible=Appearance("roughplastic", _grey(0.80), alpha=0.05, int_ior=1.50),
        nir=Appearance("roughplastic", _grey(0.80), alpha=0.05, int_ior=1.50),
        source="estimate: white TiO2-pigmented coating, albedo 0.8 in VIS and at 850 nm, glossy (alpha 0.05)",
    ),
    Material(
        "testbed",
        # Camera test bed / table top: light grey laminate with a faint mottle.
        visible=Appearance("diffuse", _grey(0.45), texture="laminate", texture_scale_m=0.5, texture_contrast=0.12),
        nir=Appearance("diffuse", _grey(0.50), texture="laminate", texture_scale_m=0.5, texture_contrast=0.08),
        source="estimate: light grey laminate, albedo 0.45 (VIS) / 0.5 (850 nm), faint mottle",
    ),
    Material(
        "floor",
        # Grey vinyl / linoleum lab floor, slightly glossy.
        visible=Appearance("roughplastic", _grey(0.25), alpha=0.3, int_ior=1.5, texture="laminate",
                           texture_scale_m=0.5, texture_contrast=0.25),
        nir=Appearance("roughplastic", _grey(0.30), alpha=0.3, int_ior=1.5, texture="laminate",
                       texture_scale_m=0.5, texture_contrast=0.15),
        source="estimate: grey vinyl floor, albedo 0.25 (VIS) / 0.3 (850 nm), GGX alpha 0.3",
    ),
    Material(
        "support",
        # Support structure: grey powder-coated steel profiles.
        visible=Appearance("roughplastic", _grey(0.20), alpha=0.35, int_ior=1.5),
        nir=Appearance("roughplastic", _grey(0.25), alpha=0.35, int_ior=1.5),
        source="estimate: grey powder coat, albedo 0.2 (VIS) / 0.25 (850 nm), GGX alpha 0.35",
    ),
    Material(
        "wall_paint",
        # Painted room walls (matte white emulsion).
        visible=Appearance("diffuse", _grey(0.75)),
        nir=Appearance("diffuse", _grey(0.80)),
        source="estimate: matte white emulsion paint, albedo 0.75 (VIS) / 0.8 (850 nm, TiO2 stays bright)",
    ),
    Material(
        "pla_grey",
        # Sphere holder body: light grey PLA print (its material is not stated in the thesis; estimate).
        visible=Appearance("roughplastic", _grey(0.45), alpha=0.25, int_ior=1.46),
        nir=Appearance("roughplastic", _grey(0.50), alpha=0.25, int_ior=1.46),
        source="estimate: light grey PLA, albedo 0.45 (VIS) / 0.5 (850 nm), PLA index 1.46",
    ),
    Material(
        "cast_metal",
        # Pedal enclosure: shiny cast aluminium (thesis: cast metal, shiny), slightly dulled cast surface.
        visible=_conductor(AL_ETA_K, "visible", alpha=0.12, tint=0.9),
        nir=_conductor(AL_ETA_K, "nir", alpha=0.12, tint=0.9),
        source="Al n,k: Rakic 1995; roughness alpha 0.12 and 0.9 tint for the cast surface: estimate",
    ),
    Material(
        "nickel",
        # Foot switch, jack nuts: nickel-plated hardware, polished.
        visible=_conductor(NI_ETA_K, "visible", alpha=0.04),
        nir=_conductor(NI_ETA_K, "nir", alpha=0.04),
        source="Ni n,k: Palik 1985 (Mitsuba 3 data/ior/Ni_palik); roughness alpha 0.04 estimate",
    ),
    Material(
        "knob_plastic",
        # Potentiometer knobs: shiny black plastic (smooth dielectric coating over a dark base).
        visible=Appearance("plastic", _grey(0.03), int_ior=1.54),
        nir=Appearance("plastic", _grey(0.06), int_ior=1.54),
        source="estimate: glossy black ABS (n = 1.54), albedo 0.03 (VIS) / 0.06 (850 nm)",
    ),
)

for _m in STUDY_MATERIALS:
    register_material(_m, replace=True)
