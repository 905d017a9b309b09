"""A dataset as a BOP dataset (BOP-scenewise, https://github.com/thodan/bop_toolkit/blob/master/docs/
bop_datasets_format.md): one scene, its frames as images, every scene object as a BOP object.

Layout::

    OUT/camera.json                     fx, fy, cx, cy, width, height, depth_scale of the dataset's depth images
    OUT/models/obj_NNNNNN.ply           each object's mesh in millimetres, in the dataset's model frame (binary
                                        little-endian PLY: float x y z nx ny nz, uchar/int faces); NNNNNN = obj_id
    OUT/models/models_info.json         per obj_id: diameter, min_x/y/z, size_x/y/z (mm)
    OUT/<split>/<scene_id:06d>/
        rgb/IMID.png                    8-bit sRGB (the dataset's rgb.png), only where the sensor gives colour
        depth/IMID.png                  uint16 depth, value * depth_scale = millimetres (depth_scale 0.2: the
                                        dataset's 5000 units per metre), 0 invalid
        mask/IMID_GTID.png              the object's whole silhouette (amodal: the model drawn alone, no occlusion)
        mask_visib/IMID_GTID.png        its visible part (the dataset's truth instance ids of the object's pixels)
        scene_camera.json               per image: cam_K (row-major 3x3), depth_scale, cam_R_w2c (row-major),
                                        cam_t_w2c (mm)
        scene_gt.json                   per image: a list of {obj_id, cam_R_m2c (row-major), cam_t_m2c (mm)}
        scene_gt_info.json              per image, per annotation: bbox_obj, bbox_visib, px_count_all,
                                        px_count_valid, px_count_visib, visib_fract

IMID is the dataset's frame index (six digits), GTID the annotation's index in the image's ``scene_gt.json``
list: every scene object in every image, in the order of the dataset's ``models`` (an object outside the view
has ``px_count_visib`` 0). ``obj_id`` is the object's instance id in the dataset; a composite object (a sphere
holder) is one BOP object, and its visible mask covers all its parts' instance ids.

Conventions: ``cam_R_m2c, cam_t_m2c`` = ``inverse(T_world_cam) @ T_world_model`` with the translation in mm (so
``K @ (R_m2c @ p_m + t_m2c)`` projects a model point in mm onto the image), ``cam_R_w2c, cam_t_w2c`` =
``inverse(T_world_cam)``; camera axes are OpenCV's, as in the dataset. The model frame is the dataset's own
(``T_world_model``), not re-centred on the bounding box as BOP's own datasets are. ``scene_gt_info.json``
follows bop_toolkit's ``calc_gt_info.py``: ``px_count_all`` and ``bbox_obj`` from the silhouette on a canvas three
times the image size (a truncated object counts whole), ``bbox`` = ``[x, y, w, h]`` with ``w = x_max - x_min``
(its ``misc.calc_2d_bbox``), ``[-1, -1, -1, -1]`` when nothing of the object is visible; the visible part comes
from the dataset's exact instance ids, not from a depth test. The amodal mask is drawn from the mesh the
dataset rendered, united with the visible mask: for a tessellated analytic sphere (``approximate`` in the
dataset's models) the truth's rim can reach a pixel beyond the mesh, and that pixel is the object's too, so
``mask_visib`` always lies within ``mask``. Objects without any truth instance mask in the dataset get empty
visible masks."""
from __future__ import annotations

import json
import math

import numpy as np

from .._optional import trimesh
from ..geometry import invert_transform
from ._common import ExportError, depth_png16, export_output, iter_frames, open_source, png_bytes, rgb_png8
from ._raster import silhouette

__all__ = ["export_bop", "BOP_DEPTH_SCALE", "bop_models_info"]

#: BOP's depth_scale of the exported depth PNGs: value * 0.2 = millimetres (the dataset's 5000 units per metre)
BOP_DEPTH_SCALE = 0.2


def _json(obj: dict) -> bytes:
    """JSON as bop_toolkit's ``save_json`` lays it out: one line per top-level key (image or object id)."""
    lines = [f"  {json.dumps(str(k))}: {json.dumps(v, sort_keys=True, allow_nan=False)}" for k, v in obj.items()]
    return ("{\n" + ",\n".join(lines) + "\n}\n").encode("utf-8")


def _ply_mm(vertices_m: np.ndarray, faces: np.ndarray) -> bytes:
    """Binary little-endian PLY in millimetres with vertex normals, in the types bop_toolkit's ``load_ply``
    reads (``float``, ``uchar``, ``int``)."""
    V = np.asarray(vertices_m, np.float64) * 1000.0
    F = np.asarray(faces, np.int64)
    N = np.asarray(trimesh.Trimesh(V, F, process=False).vertex_normals, np.float64)
    head = ("ply\nformat binary_little_endian 1.0\ncomment simsensors BOP export, units: mm\n"
            f"element vertex {len(V)}\nproperty float x\nproperty float y\nproperty float z\n"
            "property float nx\nproperty float ny\nproperty float nz\n"
            f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n").encode("ascii")
    vert = np.hstack([V, N]).astype("<f4").tobytes()
    face = np.zeros(len(F), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"] = 3
    face["i"] = F
    return head + vert + face.tobytes()


def _diameter(P: np.ndarray) -> float:
    """The largest distance between two of the points (on their convex hull; all pairs when it is flat)."""
    if len(P) < 2:
        return 0.0
    try:
        from scipy.spatial import ConvexHull  # deferred: scipy.spatial loads Qhull, only the BOP export needs it

        P = P[ConvexHull(P).vertices]
    except Exception:   # noqa: BLE001  (a flat or degenerate point set: Qhull refuses it; all points then)
        P = np.unique(P, axis=0)
    best = 0.0
    step = max(1, (1 << 22) // max(1, len(P)))
    for i in range(0, len(P), step):
        d = ((P[i:i + step, None, :] - P[None, :, :]) ** 2).sum(axis=-1)
        best = max(best, float(d.max()))
    return math.sqrt(best)


def bop_models_info(vertices_m: np.ndarray) -> dict:
    """BOP's ``models_info.json`` entry of one model (millimetres): diameter, min_x/y/z, size_x/y/z."""
    P = np.asarray(vertices_m, np.float64) * 1000.0
    lo, hi = P.min(axis=0), P.max(axis=0)
    return {"diameter": _diameter(P), "min_x": float(lo[0]), "min_y": float(lo[1]), "min_z": float(lo[2]),
            "size_x": float(hi[0] - lo[0]), "size_y": float(hi[1] - lo[1]), "size_z": float(hi[2] - lo[2])}


def _bbox(mask: np.ndarray, off_u: int = 0, off_v: int = 0) -> list[int]:
    """bop_toolkit's ``calc_2d_bbox`` of a mask's pixels: ``[x, y, x_max - x, y_max - y]``."""
    ys, xs = np.nonzero(mask)
    if not len(xs):
        return [-1, -1, -1, -1]
    x, y = int(xs.min()) - off_u, int(ys.min()) - off_v
    return [x, y, int(xs.max()) - off_u - x, int(ys.max()) - off_v - y]


def _mask_png(mask: np.ndarray) -> bytes:
    return png_bytes(np.where(mask, np.uint8(255), np.uint8(0)), "a mask")


def export_bop(path, out, *, split: str = "test", scene_id: int = 0, progress=None) -> dict:
    """Export the dataset at ``path`` to ``out`` (new or empty) as a BOP dataset (module docstring: the layout
    and conventions). ``split`` names the image folder (``test``, ``val``, ``train``, ``train_pbr``, ...),
    ``scene_id`` the scene's subfolder (``OUT/<split>/<scene_id:06d>``). ``progress(i, n)`` is called after each
    frame. Returns a summary (``out``, ``frames``, ``objects``, ``rgb``, ``scene_dir``)."""
    if not isinstance(split, str) or not split or not all(c.isalnum() or c in "_-" for c in split):
        raise ExportError(f"split must be a folder name of letters, digits, '_' and '-' (e.g. test, train_pbr), "
                          f"got {split!r}")
    if isinstance(scene_id, bool) or not isinstance(scene_id, (int, np.integer)) or not 0 <= scene_id <= 999999:
        raise ExportError(f"scene_id must be a whole number in [0, 999999], got {scene_id!r}")
    ds = open_source(path)
    K = ds.intrinsics
    if not K.distortion.is_zero:
        raise ExportError(f"dataset {path} has lens distortion {K.distortion.coeffs.tolist()}, which BOP's "
                          f"pinhole cam_K cannot describe")
    records = [r for r in ds.models if isinstance(r, dict)]
    if not records:
        raise ExportError(f"dataset {path} has no models (written before datasets carried their truth meshes?); "
                          f"render it again to export it to BOP")
    meshes = {}
    for r in records:
        try:
            meshes[int(r["instance_id"])] = ds.model_mesh(int(r["instance_id"]))
        except (KeyError, TypeError, ValueError) as e:
            raise ExportError(f"dataset {path}: model {r.get('instance_id')!r}: {e}") from None
    poses = {int(r["instance_id"]): np.asarray(r["T_world_model"], np.float64) for r in records}
    part_ids = {int(r["instance_id"]): sorted({int(r["instance_id"]), *map(int, r.get("instance_ids") or [])})
                for r in records}
    W, H = K.width, K.height
    n = len(ds)
    scene_rel = f"{split}/{int(scene_id):06d}"
    colour = None
    with export_output(out, "the BOP export") as stage:
        stage.mkdir()
        models = stage / "models"
        models.mkdir()
        info = {}
        for oid, (V, F) in meshes.items():
            (models / f"obj_{oid:06d}.ply").write_bytes(_ply_mm(V, F))
            info[str(oid)] = bop_models_info(V)
        (models / "models_info.json").write_bytes(_json(info))
        (stage / "camera.json").write_bytes(_json({"cx": K.cx, "cy": K.cy, "depth_scale": BOP_DEPTH_SCALE,
                                                   "fx": K.fx, "fy": K.fy, "height": H, "width": W}))
        sdir = stage / split / f"{int(scene_id):06d}"
        for sub in ("depth", "mask", "mask_visib"):
            (sdir / sub).mkdir(parents=True)
        cams, gts, gt_infos = {}, {}, {}
        for i, frame, colour in iter_frames(ds, path, n):
            if frame.intrinsics.to_dict() != K.to_dict():
                raise ExportError(f"dataset {path}, frame {i}: intrinsics differ from the dataset's; BOP's scene "
                                  f"files take one camera per image, but the masks here assume one for all")
            if i == 0 and colour:
                (sdir / "rgb").mkdir()
            im = f"{i:06d}"
            depth16 = depth_png16(frame)
            (sdir / "depth" / f"{im}.png").write_bytes(png_bytes(depth16, "the depth image"))
            if colour:
                (sdir / "rgb" / f"{im}.png").write_bytes(png_bytes(rgb_png8(frame)[..., ::-1], "the colour image"))
            T_cam_world = invert_transform(frame.T_world_cam)
            cams[str(i)] = {"cam_K": K.K.reshape(-1).tolist(), "depth_scale": BOP_DEPTH_SCALE,
                            "cam_R_w2c": T_cam_world[:3, :3].reshape(-1).tolist(),
                            "cam_t_w2c": (1000.0 * T_cam_world[:3, 3]).tolist()}
            inst = frame.truth.instance_id
            gts[str(i)], gt_infos[str(i)] = [], []
            for gt_id, oid in enumerate(meshes):
                T_cam_model = T_cam_world @ poses[oid]
                gts[str(i)].append({"obj_id": oid, "cam_R_m2c": T_cam_model[:3, :3].reshape(-1).tolist(),
                                    "cam_t_m2c": (1000.0 * T_cam_model[:3, 3]).tolist()})
                V, F = meshes[oid]
                Vc = V @ T_cam_model[:3, :3].T + T_cam_model[:3, 3]
                large = silhouette(Vc, F, K, 3 * W, 3 * H, offset=(W, H))
                visib = (np.isin(inst, part_ids[oid]) if inst is not None else np.zeros((H, W), bool))
                # the visible part is the object's by the truth: a tessellated sphere's rim pixel beyond its
                # mesh belongs to the silhouette too (so mask_visib lies within mask, visib_fract <= 1)
                large[H:2 * H, W:2 * W] |= visib
                amodal = large[H:2 * H, W:2 * W]
                px_visib = int(visib.sum())
                px_all = int(large.sum())
                gt_infos[str(i)].append({
                    "bbox_obj": _bbox(large, W, H) if px_visib else [-1, -1, -1, -1],
                    "bbox_visib": _bbox(visib), "px_count_all": px_all,
                    "px_count_valid": int((amodal & (depth16 > 0)).sum()), "px_count_visib": px_visib,
                    "visib_fract": float(px_visib / px_all) if px_all else 0.0})
                name = f"{im}_{gt_id:06d}.png"
                (sdir / "mask" / name).write_bytes(_mask_png(amodal))
                (sdir / "mask_visib" / name).write_bytes(_mask_png(visib))
            if progress:
                progress(i, n)
        (sdir / "scene_camera.json").write_bytes(_json(cams))
        (sdir / "scene_gt.json").write_bytes(_json(gts))
        (sdir / "scene_gt_info.json").write_bytes(_json(gt_infos))
    return {"out": str(out), "format": "bop", "frames": n, "objects": sorted(meshes), "rgb": bool(colour),
            "scene_dir": scene_rel}
