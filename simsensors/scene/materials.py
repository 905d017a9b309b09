"""Material registry (pure data).

A :class:`Material` has two appearances because the sensors look in two bands: ``visible`` (RGB and
passive mono imagers under room light) and ``nir`` (850 nm: ToF illumination, IR dot projectors and
structured-light speckle). Each appearance is a small BSDF description that the renderer turns into a
Mitsuba BSDF; textures are named procedural generators (``simsensors.render.textures``) so scenes stay
plain data.

Adding a material is one :func:`register_material` call (or one entry in ``_BUILTIN`` below).
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Appearance", "Material", "register_material", "get_material", "list_materials",
           "material_index"]

_BSDFS = ("diffuse", "roughconductor", "conductor", "roughplastic", "plastic")


@dataclass(frozen=True)
class Appearance:
    """One band's BSDF.

    Attributes
    ----------
    bsdf : str
        ``diffuse`` | ``roughplastic`` | ``plastic`` | ``roughconductor`` | ``conductor``.
    reflectance : tuple[float, float, float]
        Diffuse albedo (linear RGB; for ``nir`` the three values should be equal) or, for
        conductors, a specular tint multiplier.
    alpha : float
        GGX roughness for rough BSDFs.
    eta, k : tuple or None
        Complex index of refraction for conductors (per RGB channel); ``int_ior`` for plastics.
    int_ior : float
        Interior index of refraction of dielectric-coated BSDFs (plastics).
    texture : str or None
        Name of a procedural texture that modulates ``reflectance``.
    texture_scale_m : float
        Physical size of one texture tile on the surface (metres).
    texture_contrast : float
        Relative amplitude of the texture modulation (0 = uniform).
    subsurface_mu_s_prime_per_mm, subsurface_mu_a_per_mm : float
        Reduced scattering and absorption coefficients (1/mm) of a translucent ``diffuse`` material: its
        reflected light leaves the surface spread by the dipole diffusion profile
        (:mod:`simsensors.render.subsurface`; index ``int_ior``). Both 0 (default): no subsurface
        transport.
    """

    bsdf: str = "diffuse"
    reflectance: tuple = (0.8, 0.8, 0.8)
    alpha: float = 0.1
    eta: tuple | None = None
    k: tuple | None = None
    int_ior: float = 1.49
    texture: str | None = None
    texture_scale_m: float = 0.2
    texture_contrast: float = 0.0
    subsurface_mu_s_prime_per_mm: float = 0.0
    subsurface_mu_a_per_mm: float = 0.0

    def __post_init__(self):
        if self.bsdf not in _BSDFS:
            raise ValueError(f"Appearance.bsdf must be one of {_BSDFS}, got {self.bsdf!r}")
        if len(self.reflectance) != 3 or any(not (0.0 <= c <= 1.0) for c in self.reflectance):
            raise ValueError(f"Appearance.reflectance must be 3 values in [0, 1], got {self.reflectance!r}")
        if self.bsdf.endswith("conductor") and (self.eta is None or self.k is None):
            raise ValueError("conductor appearances need eta and k")
        mus, mua = self.subsurface_mu_s_prime_per_mm, self.subsurface_mu_a_per_mm
        if mus < 0 or mua < 0 or (mus > 0) != (mua > 0):
            raise ValueError("Appearance subsurface coefficients must both be 0 (none) or both > 0, got "
                             f"mu_s'={mus}, mu_a={mua} (1/mm)")
        if mus > 0 and self.bsdf != "diffuse":
            raise ValueError(f"subsurface transport is modelled for 'diffuse' appearances only, not {self.bsdf!r}")

    @property
    def has_subsurface(self) -> bool:
        return self.subsurface_mu_s_prime_per_mm > 0


@dataclass(frozen=True)
class Material:
    """A named material with a visible and a near-infrared appearance and the source of its values."""

    name: str
    visible: Appearance
    nir: Appearance
    source: str = "estimate"

    def appearance(self, band: str) -> Appearance:
        if band == "visible":
            return self.visible
        if band == "nir":
            return self.nir
        raise ValueError(f"band must be 'visible' or 'nir', got {band!r}")


_REGISTRY: dict[str, Material] = {}


def register_material(material: Material, replace: bool = False) -> Material:
    """Add a material to the registry; raises if the name exists unless ``replace``."""
    if material.name in _REGISTRY and not replace:
        raise ValueError(f"material {material.name!r} is already registered")
    _REGISTRY[material.name] = material
    return material


def get_material(name: str) -> Material:
    """Look a material up by name; unknown names raise ``KeyError`` listing the known ones."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown material {name!r}; known: {', '.join(list_materials())}") from None


def list_materials() -> list[str]:
    return sorted(_REGISTRY)


def material_index(name: str) -> int:
    """Stable 1-based id of a material (0 = background) used in ``truth.material_id``."""
    return list_materials().index(name) + 1


def _grey(v: float) -> tuple:
    return (v, v, v)


# Built-in materials. The study materials (wood, concrete, iron, ...) are registered by
# simsensors.scene.study_materials so that their sources sit next to their values.
register_material(Material(
    "matte_white",
    visible=Appearance("diffuse", _grey(0.8)),
    nir=Appearance("diffuse", _grey(0.8)),
    # ~0.8 albedo: typical white matte paint / Spectralon-like target in VIS and NIR (estimate)
    source="estimate: white matte paint, albedo 0.8 in VIS and at 850 nm",
))
register_material(Material(
    "matte_grey",
    visible=Appearance("diffuse", _grey(0.3)),
    nir=Appearance("diffuse", _grey(0.3)),
    source="estimate: neutral grey matte surface, albedo 0.3",
))
from . import study_materials  # noqa: E402,F401  (registers the study's materials)
