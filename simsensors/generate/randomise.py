"""Randomised scenes and camera poses of a generation job.

Scene ``k`` of a job draws everything from ``SeedSequence([job_seed, k])`` (spawned into independent streams
for the objects, the camera poses and the capture seed), so it is the same whatever the job's other scenes are
and wherever it runs. A randomised scene is built as a plain dict in the scene-file schema and read with
:func:`simsensors.scene.scene_from_dict`, which checks it like any scene file; the dict is what the job writes
to ``DIR/scenes/scene_NNNN.json``.
"""
from __future__ import annotations

import numpy as np

from ..dataset import trajectory_indices
from ..dataset.io import DatasetError
from ..geometry import look_at
from ..scene import SceneError, load_scene, scene_from_dict
from .job import CameraSpec, Job, JobError

__all__ = ["scene_streams", "capture_seed", "random_scene_dict", "sample_poses", "resolve_scene", "scene_entry"]


def scene_streams(job_seed: int, k: int) -> tuple:
    """Independent generators of scene ``k`` (objects, camera) and its capture seed's sequence."""
    objects, camera, seed = np.random.SeedSequence([int(job_seed), int(k)]).spawn(3)
    return np.random.default_rng(objects), np.random.default_rng(camera), seed


def capture_seed(job_seed: int, k: int) -> int:
    """The capture seed of scene ``k``'s datasets (frame ``i`` gets ``seed + i``): below 2**31 - 2**20."""
    return int(scene_streams(job_seed, k)[2].generate_state(1, np.uint32)[0]) % (2**31 - 2**20)


def _draw(spec: dict, rng: np.random.Generator):
    if "value" in spec:
        return spec["value"]
    if "choices" in spec:
        return spec["choices"][int(rng.integers(len(spec["choices"])))]
    lo, hi = np.asarray(spec["min"], dtype=float), np.asarray(spec["max"], dtype=float)
    v = lo + (hi - lo) * rng.random(lo.shape)
    return [float(x) for x in v] if v.ndim else float(v)


def _bounding_sphere(obj: dict, where: str, source: str):
    """(centre, radius) of an object dict's bounding box corners, checking the object as the loader would."""
    try:
        o = scene_from_dict({"name": "check", "objects": [obj], "lights": []}, source=f"{source}: {where}").objects[0]
    except SceneError as e:
        raise JobError(str(e)) from None
    c = o.corners_world()
    centre = c.mean(axis=0)
    return centre, float(np.max(np.linalg.norm(c - centre, axis=1)))


def random_scene_dict(tpl: dict, rng: np.random.Generator, k: int, source: str = "<job>") -> tuple[dict, list]:
    """Scene ``k`` of a randomised template as a scene-file dict, and the bounding spheres of its objects (the
    background board left out)."""
    objects, spheres = [], []
    for ot in tpl["objects"]:
        lo_n, hi_n = ot["count"]
        n = int(rng.integers(lo_n, hi_n + 1))
        for j in range(n):
            for _ in range(tpl["max_tries"]):
                lo, hi = np.asarray(ot["region_min_m"]), np.asarray(ot["region_max_m"])
                obj = {"kind": ot["kind"],
                       "position_m": [float(x) for x in lo + (hi - lo) * rng.random(3)],
                       "rotation_deg": [float(x) for x in _draw(ot["rotation_deg"], rng)]}
                if ot["materials"]:
                    obj["material"] = ot["materials"][int(rng.integers(len(ot["materials"])))]
                for key, spec in ot["params"].items():
                    obj[key] = _draw(spec, rng)
                centre, r = _bounding_sphere(obj, f"scene {k}, {ot['where']}", source)
                if all(np.linalg.norm(centre - c) >= r + rc for c, rc in spheres):
                    break
            else:
                raise JobError(f"{source}: scene {k}, {ot['where']}: cannot place {ot['kind']} {j + 1} of {n} "
                               f"without overlapping the others in {tpl['max_tries']} tries (max_tries): enlarge "
                               f"the region, shrink the objects or lower the count")
            objects.append(obj)
            spheres.append((centre, r))
    bg = tpl["background"]
    if bg is not None:
        objects.append({"kind": "board", "position_m": list(bg["position_m"]), "size_m": list(bg["size_m"]),
                        "rotation_deg": list(bg["rotation_deg"]),
                        "material": bg["materials"][int(rng.integers(len(bg["materials"])))]})
    scene = {"name": f"{tpl['name']}_{k:04d}", "objects": objects}
    lights = []
    for lt in tpl["lights"]:
        lo_n, hi_n = lt["count"]
        for _ in range(int(rng.integers(lo_n, hi_n + 1))):
            lights.append({"kind": lt["kind"], **{key: _draw(s, rng) for key, s in lt["params"].items()}})
    if tpl["lights"]:
        scene["lights"] = lights
    return scene, spheres


def sample_poses(cam: CameraSpec, rng: np.random.Generator, frames: int, spheres=(), max_tries: int = 200,
                 where: str = "") -> list:
    """``frames`` camera poses around ``cam.target_m``: distance, azimuth (about the world's y axis, 0 = on the
    target's -z side) and elevation (towards +y) uniform in their ranges, the look-at point jittered uniformly
    in a cube of half-size ``look_at_jitter_m``; a pose whose camera lies inside an object's bounding sphere is
    drawn again."""
    target = np.asarray(cam.target_m, dtype=float)
    poses = []
    for i in range(frames):
        for _ in range(max_tries):
            d = cam.distance_m[0] + (cam.distance_m[1] - cam.distance_m[0]) * rng.random()
            a = np.deg2rad(cam.azimuth_deg[0] + (cam.azimuth_deg[1] - cam.azimuth_deg[0]) * rng.random())
            e = np.deg2rad(cam.elevation_deg[0] + (cam.elevation_deg[1] - cam.elevation_deg[0]) * rng.random())
            jitter = cam.look_at_jitter_m * (2.0 * rng.random(3) - 1.0)
            pos = target + d * np.array([np.sin(a) * np.cos(e), np.sin(e), -np.cos(a) * np.cos(e)])
            if all(np.linalg.norm(pos - c) > r for c, r in spheres):
                break
        else:
            raise JobError(f"{where}: camera pose {i}: every one of {max_tries} draws puts the camera inside an "
                           f"object: move [camera] target_m or raise distance_m")
        try:
            poses.append(look_at(pos, target + jitter, up=cam.up).tolist())
        except ValueError as e:
            raise JobError(f"{where}: camera pose {i}: {e} (the view direction is along [camera] up)") from None
    return poses


def scene_entry(job: Job, k: int):
    """The ``[[scenes]]`` entry scene ``k`` comes from and its index inside that entry."""
    if not 0 <= k < job.n_scenes:
        raise IndexError(f"scene {k} of a job of {job.n_scenes}")
    for e in job.scenes:
        if k < e.count:
            return e
        k -= e.count
    raise AssertionError("unreachable")


def resolve_scene(job: Job, k: int) -> tuple[dict, list | None]:
    """Scene ``k`` of ``job`` resolved: (its scene-file dict, the trajectory indices its frames take or None for
    the scene's fixed camera). Raises :class:`JobError` with one line when it cannot be built."""
    entry = scene_entry(job, k)
    rng_obj, rng_cam, _ = scene_streams(job.seed, k)
    where = f"{job.source}: scene {k}"
    spheres = []
    if entry.kind == "random":
        data, spheres = random_scene_dict(entry.template, rng_obj, k, job.source)
    else:
        try:
            scene = load_scene(entry.ref)
        except SceneError as e:
            raise JobError(f"{where}: {e}") from None
        data = scene.to_dict()
        for o in scene.objects:
            c = o.corners_world()
            spheres.append((c.mean(axis=0), float(np.max(np.linalg.norm(c - c.mean(axis=0), axis=1)))))
    if job.camera.mode == "sampled":
        data["trajectory"] = {"poses_T_world_cam": sample_poses(job.camera, rng_cam, job.frames, spheres,
                                                                where=where)}
        poses = list(range(job.frames))
    else:
        poses = None
    try:
        scene = scene_from_dict(data, source=f"scene {k}")
    except SceneError as e:
        raise JobError(f"{where}: {e}") from None
    if poses is None and scene.trajectory:
        try:
            poses = trajectory_indices(len(scene.trajectory), job.frames, None if job.camera.spread else
                                       job.camera.stride, job.camera.spread)
        except DatasetError as e:
            raise JobError(f"{where}: {e} ([camera] stride / spread, [job] frames)") from None
    return data, poses
