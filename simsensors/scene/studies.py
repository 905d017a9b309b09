"""Every experiment scene of the two studies, generated from one study definition.

``STUDY`` below is the definition (pure data: artefacts, materials, distances, angles, poses); the
functions after it turn one configuration into a scene dict in the scene-file schema, and
:func:`generated_scenes` lists them all by name for :func:`simsensors.load_scene`.

Names (stable)::

    thesis_spheres_{iron|iron_aluminium|wood}_{500..800}mm          12  top-down, holder on the test bed
    thesis_board_wood_{500..3000}mm_{0|30|60}deg                    18  hung board, centre on the axis
    thesis_wall_concrete_{500..3000}mm_{0|30|60}deg                 18  exposed concrete wall
    thesis_cuboid_{WxL}_{500..800}mm                                24  cut-out cuboids, top-down
    thesis_pedal_multiview                                           1  100 poses on an arc (trajectory)
    pepper_whiteboard_{1.0..3.5}m                                    6  Pepper's whiteboard

Conventions: the sensor sits at the world origin looking along +z (OpenCV axes, y down). Table-top shots
(cuboids, pedal) have the test-bed plane at z = distance, so world "up" is -z there; sphere shots put the
holder's top (its highest sphere's top) at z = distance, with the test bed one holder height further. That
reading of the sphere distance is this project's: the thesis (section 4.4) states the sphere distances in the
same words as the cuboid ones (section 4.6), from the top of the test bed to the camera. Board and wall shots
have the front face centre at (0, 0, distance) on the optical axis, turned about the vertical (world y) axis by the
incidence angle, and the floor ``floor_drop_m`` below the axis (world "up" is -y there).

Every scene dict carries ``meta`` with study, experiment, artefact, material, distance_mm, angle_deg,
pocket, sphere_set (None where a key does not apply) and, for planar targets, the ROI the measures use.
"""
from __future__ import annotations

import functools

import numpy as np

from ..geometry import look_at, rotation_xyz_deg
from .artefacts import SphereHolder

__all__ = ["STUDY", "generated_scenes", "scene_names", "room_lights", "table_lights"]

# ---------------------------------------------------------------------------------------------------
# The study definition (thesis sections 3.2 and 4.4-4.7; Bauer et al. 2019, IEEE Access 7, section V)
STUDY = {
    "thesis": {
        "spheres": {"sphere_sets": ["iron", "iron_aluminium", "wood"], "distances_mm": [500, 600, 700, 800]},
        "board": {"material": "wood", "size_m": [0.8, 0.6, 0.018],            # 18 mm plywood (estimate)
                  "distances_mm": [500, 1000, 1500, 2000, 2500, 3000], "angles_deg": [0, 30, 60]},
        "wall": {"material": "concrete", "size_m": [8.0, 3.0, 0.2],           # wall larger than any view
                 "roi_size_m": [0.8, 0.6],                                    # thesis reused the board masks
                 "distances_mm": [500, 1000, 1500, 2000, 2500, 3000], "angles_deg": [0, 30, 60]},
        "cuboid": {"pockets_mm": [[10, 10], [10, 20], [10, 30], [20, 10], [20, 20], [20, 30]],
                   "pocket_depth_mm": 10.0,                                    # not stated in the thesis
                   "distances_mm": [500, 600, 700, 800]},
        "pedal": {"distance_mm": 500, "n_poses": 100, "arc_radius_m": 0.5,
                  "start_deg": -40.0, "end_deg": 40.0, "elevation_deg": 15.0},  # approximates thesis fig. 4.20
    },
    "pepper": {
        "whiteboard": {"material": "whiteboard", "size_m": [1.2, 0.9, 0.02],     # common size (estimate)
                       "distances_m": [1.0, 1.5, 2.0, 2.5, 3.0, 3.5],
                       "camera_height_m": 1.1},                                # Pepper's head sensor (estimate)
    },
    "room": {"floor_drop_m": 1.0,          # tripod height of the sensor above the floor (estimate)
             "ceiling_m": 2.6,             # room height (estimate)
             "back_wall_z_m": 5.5,         # a painted wall behind the targets
             "table_height_m": 0.75},      # test bed above the floor
}

#: share of a room light's power in the 850 nm band: white LED panels emit almost nothing there
#: (phosphor-converted LEDs end below ~780 nm), so ~1 % (estimate); the ambient term also stands for
#: some daylight, 3 % (estimate)
LED_NIR_FRACTION = 0.01
AMBIENT_NIR_FRACTION = 0.03


def _meta(study, experiment, artefact, material, distance_mm, angle_deg=0.0, pocket=None, sphere_set=None, **extra):
    m = {"study": study, "experiment": experiment, "artefact": artefact, "material": material,
         "distance_mm": float(distance_mm), "angle_deg": float(angle_deg),
         "pocket": pocket, "sphere_set": sphere_set}
    m.update(extra)
    return m


def table_lights(d: float) -> list:
    """Room light for table-top shots (test bed at z = d, up = -z): a dim ambient term and an LED ceiling
    panel above and beside the sensor. Radiances (W m^-2 sr^-1, linear RGB units of the renderer) are
    estimates chosen for an office-like exposure: irradiance on the test bed ~1.2, about 80 % from the panel."""
    return [{"kind": "constant", "radiance": 0.08, "nir_fraction": AMBIENT_NIR_FRACTION},
            {"kind": "area", "position_m": [0.35, -0.30, d - 1.8], "look_at_m": [0.0, 0.0, d], "size_m": 0.6,
             "radiance": 10.0, "nir_fraction": LED_NIR_FRACTION}]


def room_lights(floor_drop_m: float) -> list:
    """Room light for board/wall shots (up = -y): ambient plus an LED ceiling panel behind the sensor
    (radiances are estimates, as in :func:`table_lights`; the panel's share falls off with distance)."""
    ceiling_y = floor_drop_m - STUDY["room"]["ceiling_m"]
    return [{"kind": "constant", "radiance": 0.15, "nir_fraction": AMBIENT_NIR_FRACTION},
            {"kind": "area", "position_m": [0.3, ceiling_y + 0.05, -0.5], "look_at_m": [0.0, 0.0, 1.5],
             "size_m": 0.6, "radiance": 12.0, "nir_fraction": LED_NIR_FRACTION}]


def _testbed_and_floor(d: float) -> list:
    h = STUDY["room"]["table_height_m"]
    return [{"kind": "box", "size_m": [1.2, 0.8, 0.03], "position_m": [0.0, 0.0, d + 0.015], "material": "testbed"},
            {"kind": "box", "size_m": [6.0, 6.0, 0.02], "position_m": [0.0, 0.0, d + h + 0.01], "material": "floor"}]


def _room(floor_drop: float, back_z: float) -> list:
    """The lab room for shots along the horizontal: floor (first entry), ceiling, a painted wall behind
    the targets and two side walls; the room is open behind the sensor (1.5 m behind it), where
    the scene's constant ambient term still enters. A lab is closed: without side walls and ceiling the
    light of a ToF camera's LEDs that misses the target (most of it, for a board at 3 m) would leave the
    scene instead of coming back to the target as multipath. Room width 6 m and its extent behind the
    sensor are estimates (a teaching lab; the thesis gives no room plan); height from ``STUDY["room"]``.
    The concrete-wall shots use the floor only: the wall closes the view, and where it stood (a hall, an
    atrium or outdoors) is not known; a 2.6 m ceiling in front of it would add ~+100 mm of multipath at
    3 m (``tof_room_probe`` in docs/probes.md), against the thesis' good wall distances at 0 and 30 deg.
    Side effect on the passive imagers (direct-light renderers): the walls and ceiling block most of the
    constant ambient term, so the visible radiance of the board is about half of that in the former
    open room (floor and back wall only), e.g. 0.029 instead of 0.067 at 3 m and 0 deg."""
    ceil = STUDY["room"]["ceiling_m"]
    half_w = 3.0            # estimate: 6 m wide lab, sensor on the centre line
    rear_z = -1.5           # estimate: sensor tripod 1.5 m in front of the wall behind it
    depth = back_z - rear_z
    mid_z = 0.5 * (back_z + rear_z)
    top = floor_drop - ceil
    room = [{"kind": "box", "size_m": [14.0, 0.02, 14.0], "position_m": [0.0, floor_drop + 0.01, 4.0],
             "material": "floor"},
            {"kind": "box", "size_m": [2 * half_w, 0.02, depth], "position_m": [0.0, top - 0.01, mid_z],
             "material": "wall_paint"},
            {"kind": "box", "size_m": [2 * half_w, ceil, 0.1],
             "position_m": [0.0, floor_drop - ceil / 2, back_z + 0.05], "material": "wall_paint"}]
    room += [{"kind": "box", "size_m": [0.1, ceil, depth],
              "position_m": [sx * (half_w + 0.05), floor_drop - ceil / 2, mid_z], "material": "wall_paint"}
             for sx in (-1.0, 1.0)]
    return room


def _planar(size_m, d: float, angle_deg: float) -> dict:
    """Pose of a board whose front face centre is at (0, 0, d), turned by ``angle_deg`` about world y."""
    R = rotation_xyz_deg([0.0, angle_deg, 0.0])
    centre = np.array([0.0, 0.0, d]) + R @ np.array([0.0, 0.0, size_m[2] / 2.0])
    n = R @ np.array([0.0, 0.0, -1.0])
    return {"position_m": [float(x) for x in centre], "rotation_deg": [0.0, float(angle_deg), 0.0],
            "roi": {"centre_m": [0.0, 0.0, float(d)], "normal": [float(x) for x in n]}}


# ---------------------------------------------------------------------------------------------------
# scene builders
def spheres_scene(sphere_set: str, d_mm: int) -> dict:
    # the sphere distance is taken from the holder top to the sensor (this project's reading; see the module
    # docstring), so the holder's highest point (the top of its highest sphere) is at z = distance and its
    # base, on the test bed, one holder height further.

    d = d_mm / 1000.0
    base = d + SphereHolder(sphere_set=sphere_set).top_height_m
    return {"name": f"thesis_spheres_{sphere_set}_{d_mm}mm",
            "objects": [{"kind": "sphere_holder", "sphere_set": sphere_set, "position_m": [0.0, 0.0, base]},
                        *_testbed_and_floor(base)],
            "lights": table_lights(base),
            "meta": _meta("thesis", "spheres", "sphere_holder", sphere_set, d_mm, sphere_set=sphere_set)}


def cuboid_scene(pocket_mm, d_mm: int) -> dict:
    d = d_mm / 1000.0
    w, l = pocket_mm
    depth_mm = STUDY["thesis"]["cuboid"]["pocket_depth_mm"]
    return {"name": f"thesis_cuboid_{w}x{l}_{d_mm}mm",
            "objects": [{"kind": "cutout_cuboid", "pocket_m": [w / 1000.0, l / 1000.0],
                         "pocket_depth_m": depth_mm / 1000.0, "position_m": [0.0, 0.0, d]},
                        *_testbed_and_floor(d)],
            "lights": table_lights(d),
            "meta": _meta("thesis", "cuboid", "cutout_cuboid", "pla_black", d_mm, pocket=f"{w}x{l}",
                          pocket_mm=[w, l], pocket_depth_mm=depth_mm)}


def board_scene(d_mm: int, angle_deg: int) -> dict:
    cfg = STUDY["thesis"]["board"]
    d = d_mm / 1000.0
    size = cfg["size_m"]
    fd = STUDY["room"]["floor_drop_m"]
    pose = _planar(size, d, angle_deg)
    roi = dict(pose.pop("roi"), size_m=size[:2])
    return {"name": f"thesis_board_{cfg['material']}_{d_mm}mm_{angle_deg}deg",
            "objects": [{"kind": "board", "size_m": size, "material": cfg["material"], **pose},
                        {"kind": "board_support", "board_size_m": size, "floor_drop_m": fd, **pose},
                        *_room(fd, STUDY["room"]["back_wall_z_m"])],
            "lights": room_lights(fd),
            "meta": _meta("thesis", "board", "board", cfg["material"], d_mm, angle_deg, roi=roi)}


def wall_scene(d_mm: int, angle_deg: int) -> dict:
    cfg = STUDY["thesis"]["wall"]
    d = d_mm / 1000.0
    size = cfg["size_m"]
    fd = STUDY["room"]["floor_drop_m"]
    pose = _planar(size, d, angle_deg)
    roi = dict(pose.pop("roi"), size_m=cfg["roi_size_m"])
    return {"name": f"thesis_wall_{cfg['material']}_{d_mm}mm_{angle_deg}deg",
            "objects": [{"kind": "board", "size_m": size, "material": cfg["material"], **pose},
                        _room(fd, STUDY["room"]["back_wall_z_m"])[0]],
            "lights": room_lights(fd),
            "meta": _meta("thesis", "wall", "wall", cfg["material"], d_mm, angle_deg, roi=roi)}


def pedal_poses() -> list:
    """The multi-view trajectory: ``T_world_cam`` of every pose, looking at the pedal's centre."""
    cfg = STUDY["thesis"]["pedal"]
    d = cfg["distance_mm"] / 1000.0
    centre = np.array([0.0, 0.0, d - 0.0155])  # half the enclosure height above the test bed
    e = np.deg2rad(cfg["elevation_deg"])
    out = []
    for a in np.linspace(np.deg2rad(cfg["start_deg"]), np.deg2rad(cfg["end_deg"]), cfg["n_poses"]):
        off = np.array([np.sin(a), np.sin(e) * np.cos(a), -np.cos(a) * np.cos(e)]) * cfg["arc_radius_m"]
        out.append(look_at(centre + off, centre, up=(0.0, -1.0, 0.0)))
    return out


def pedal_scene() -> dict:
    cfg = STUDY["thesis"]["pedal"]
    d = cfg["distance_mm"] / 1000.0
    poses = pedal_poses()
    mid = poses[len(poses) // 2]
    cam = {"position_m": mid[:3, 3].tolist(), "look_at_m": (mid[:3, 3] + mid[:3, 2]).tolist(),
           "up": (-mid[:3, 1]).tolist()}
    return {"name": "thesis_pedal_multiview", "camera": cam,
            "objects": [{"kind": "pedal", "position_m": [0.0, 0.0, d]}, *_testbed_and_floor(d)],
            "lights": table_lights(d),
            "trajectory": {"poses_T_world_cam": [T.tolist() for T in poses]},
            "meta": _meta("thesis", "pedal", "pedal", "cast_metal", cfg["distance_mm"],
                          n_poses=cfg["n_poses"], arc_radius_m=cfg["arc_radius_m"])}


def whiteboard_scene(d_m: float) -> dict:
    cfg = STUDY["pepper"]["whiteboard"]
    size = cfg["size_m"]
    fd = cfg["camera_height_m"]
    pose = _planar(size, d_m, 0.0)
    roi = dict(pose.pop("roi"), size_m=size[:2])
    wall_z = d_m + size[2]
    ceil = STUDY["room"]["ceiling_m"]
    return {"name": f"pepper_whiteboard_{d_m:.1f}m",
            "objects": [{"kind": "board", "size_m": size, "material": cfg["material"], **pose},
                        {"kind": "box", "size_m": [10.0, 0.02, 10.0], "position_m": [0.0, fd + 0.01, wall_z - 4.0],
                         "material": "floor"},
                        {"kind": "box", "size_m": [10.0, ceil, 0.1], "position_m": [0.0, fd - ceil / 2, wall_z + 0.05],
                         "material": "wall_paint"}],
            "lights": room_lights(fd),
            "meta": _meta("pepper", "whiteboard", "whiteboard", cfg["material"], round(d_m * 1000.0), 0.0,
                          roi=roi, distance_m=d_m)}


# ---------------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _builders() -> dict:
    th = STUDY["thesis"]
    out = {}
    for s in th["spheres"]["sphere_sets"]:
        for d in th["spheres"]["distances_mm"]:
            out[f"thesis_spheres_{s}_{d}mm"] = functools.partial(spheres_scene, s, d)
    for d in th["board"]["distances_mm"]:
        for a in th["board"]["angles_deg"]:
            out[f"thesis_board_{th['board']['material']}_{d}mm_{a}deg"] = functools.partial(board_scene, d, a)
    for d in th["wall"]["distances_mm"]:
        for a in th["wall"]["angles_deg"]:
            out[f"thesis_wall_{th['wall']['material']}_{d}mm_{a}deg"] = functools.partial(wall_scene, d, a)
    for w, l in th["cuboid"]["pockets_mm"]:
        for d in th["cuboid"]["distances_mm"]:
            out[f"thesis_cuboid_{w}x{l}_{d}mm"] = functools.partial(cuboid_scene, (w, l), d)
    out["thesis_pedal_multiview"] = pedal_scene
    for d in STUDY["pepper"]["whiteboard"]["distances_m"]:
        out[f"pepper_whiteboard_{d:.1f}m"] = functools.partial(whiteboard_scene, d)
    return out


def generated_scenes() -> dict:
    """``{name: zero-argument callable returning the scene dict}`` for every experiment scene."""
    return dict(_builders())


def scene_names(study: str | None = None, experiment: str | None = None) -> list[str]:
    """Names of the generated scenes, optionally filtered by the name's study / experiment part."""
    out = []
    for n in _builders():
        parts = n.split("_")
        if study and parts[0] != study:
            continue
        if experiment and parts[1] != experiment:
            continue
        out.append(n)
    return out
