"""Shared fixtures: small scenes and analytic ray-intersection oracles (float64, independent of Mitsuba)."""
from __future__ import annotations

import numpy as np
import pytest

import simsensors as ss
from simsensors.geometry import pixel_rays_cam
from simsensors.scene.materials import Appearance, Material, get_material, register_material

DEMO_TOML = """
name = "truth_test"
[[objects]]
kind = "board"
size_m = [0.8, 0.6, 0.018]
position_m = [0.0, 0.0, 1.009]
rotation_deg = [0.0, 30.0, 0.0]
[[objects]]
kind = "sphere"
radius_m = 0.015
position_m = [0.05, 0.02, 0.6]
"""


def ray_plane_range(dirs: np.ndarray, origin, normal, offset) -> np.ndarray:
    """Range along unit ``dirs`` (..., 3) from ``origin`` to the plane n.x = d (inf if parallel/behind)."""
    n = np.asarray(normal, float)
    denom = dirs @ n
    t = (offset - np.asarray(origin, float) @ n) / np.where(np.abs(denom) < 1e-15, np.nan, denom)
    return np.where(t > 0, t, np.inf)


def ray_sphere_range(dirs: np.ndarray, origin, centre, radius) -> np.ndarray:
    """Range along unit ``dirs`` to the first hit of a sphere (inf on a miss)."""
    oc = np.asarray(origin, float) - np.asarray(centre, float)
    b = dirs @ oc
    disc = b * b - (oc @ oc - radius * radius)
    t = -b - np.sqrt(np.where(disc >= 0, disc, np.nan))
    return np.where(np.isfinite(t) & (t > 0), t, np.inf)


def flat_board(z, material="matte_white", size=(2.0, 1.5)):
    """A 2 cm board facing the camera, its front face at depth ``z`` (m), under constant ambient light."""
    return ss.scene_from_toml(f'''
name = "plane"
[[objects]]
kind = "board"
size_m = [{size[0]}, {size[1]}, 0.02]
position_m = [0.0, 0.0, {z + 0.01}]
material = "{material}"
[[lights]]
kind = "constant"
radiance = 0.3
''')


@pytest.fixture(scope="session")
def demo_scene():
    return ss.scene_from_toml(DEMO_TOML, source="truth_test.toml")


@pytest.fixture(scope="session")
def ideal_frame(demo_scene):
    return ss.make_sensor("ideal", width=640, height=480, fov_x_deg=60.0).capture(demo_scene, seed=0)


def world_rays(intrinsics, T_world_cam):
    d = pixel_rays_cam(intrinsics) @ T_world_cam[:3, :3].T
    return d, T_world_cam[:3, 3]


def noise_texture_material(name: str = "test_noise_texture") -> str:
    """A grey diffuse material with a noise texture (registered once), for the passive stereo cameras: its tile
    is wider than their disparity search range, so it gives no aliased matches."""
    try:
        get_material(name)
    except KeyError:
        app = Appearance("diffuse", (0.5, 0.5, 0.5), texture="noise", texture_scale_m=1.0, texture_contrast=0.5)
        register_material(Material(name, visible=app, nir=app, source="test texture"))
    return name

