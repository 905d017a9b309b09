"""A dataset as a TUM RGB-D sequence (https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats).

Layout::

    OUT/rgb/TIMESTAMP.png      8-bit sRGB colour (the dataset's rgb.png), only where the sensor gives colour
    OUT/depth/TIMESTAMP.png    uint16 depth, 5000 per metre (value / 5000 = metres), 0 = invalid: the dataset's
                               depth.png, which already follows the TUM convention
    OUT/rgb.txt                "timestamp filename" per colour image, after TUM's three "# " header lines
    OUT/depth.txt              the same for the depth images
    OUT/groundtruth.txt        "timestamp tx ty tz qx qy qz qw" per frame: the camera-to-world pose T_world_cam
                               (position of the optical centre in metres, unit quaternion with qw last)
    OUT/associations.txt       "timestamp rgb/FILE timestamp depth/FILE" per frame (what TUM's associate.py
                               writes; colour only)
    OUT/intrinsics.json        the depth images' pinhole intrinsics (Open3D PinholeCameraIntrinsic JSON), which
                               the TUM format itself does not carry

Frame ``i`` has the timestamp ``t0 + i / fps`` seconds (defaults: 30 frames per second from t0 = 0; TUM's own
sequences use Unix time), written with six decimals, which are also the file names. The camera frame is
OpenCV's (x right, y down, z forward), TUM's optical frame; colour and depth are on one grid (registered), so
an association is the same frame. A dataset without colour gets ``depth/``, ``depth.txt``, ``groundtruth.txt``
and ``intrinsics.json`` only: tools that need ``rgb.txt`` (Open3D's TUM reader, most RGB-D SLAM front ends)
cannot read it; ``export_tum`` says so in its result (``rgb: False``) and the command line prints it."""
from __future__ import annotations

import json

from ._common import (ExportError, depth_png16, export_output, frame_times, iter_frames, open_source, png_bytes,
                      quaternion_xyzw, rgb_png8)

__all__ = ["export_tum", "tum_timestamp"]


def tum_timestamp(ns: int) -> str:
    """A time in nanoseconds as TUM writes it: seconds with six decimals."""
    us = (int(ns) + 500) // 1000
    return f"{us // 1_000_000}.{us % 1_000_000:06d}"


def _header(what: str, source: str, columns: str) -> str:
    return f"# {what}\n# file: '{source}'\n# {columns}\n"


def export_tum(path, out, *, fps: float = 30.0, t0: float = 0.0, progress=None) -> dict:
    """Export the dataset at ``path`` to ``out`` (new or empty) as a TUM RGB-D sequence (module docstring).
    ``fps`` and ``t0`` set the clock: frame ``i`` at ``t0 + i / fps`` seconds. ``progress(i, n)`` is called after
    each frame. Returns a summary (``out``, ``frames``, ``rgb``: whether colour images were written)."""
    ds = open_source(path)
    n = len(ds)
    stamps = [tum_timestamp(t) for t in frame_times(n, fps, t0)]
    if len(set(stamps)) != n:
        raise ExportError(f"fps {fps:g} puts two frames on one TUM timestamp (microseconds)")
    source = f"simsensors dataset {ds.manifest.get('scene_name', ds.path.name)}"
    colour = None
    rgb_lines, depth_lines, gt_lines, assoc = [], [], [], []
    with export_output(out, "the TUM RGB-D export") as stage:
        stage.mkdir()
        (stage / "depth").mkdir()
        for i, frame, colour in iter_frames(ds, path, n):
            if i == 0 and colour:
                (stage / "rgb").mkdir()
            ts = stamps[i]
            (stage / "depth" / f"{ts}.png").write_bytes(png_bytes(depth_png16(frame), "the depth image"))
            depth_lines.append(f"{ts} depth/{ts}.png")
            if colour:
                (stage / "rgb" / f"{ts}.png").write_bytes(png_bytes(rgb_png8(frame)[..., ::-1], "the colour image"))
                rgb_lines.append(f"{ts} rgb/{ts}.png")
                assoc.append(f"{ts} rgb/{ts}.png {ts} depth/{ts}.png")
            T = frame.T_world_cam
            q = quaternion_xyzw(T[:3, :3])
            gt_lines.append(f"{ts} " + " ".join(f"{x:.9f}" for x in (*T[:3, 3], *q)))
            if progress:
                progress(i, n)
        (stage / "depth.txt").write_text(_header("depth maps", source, "timestamp filename")
                                         + "".join(f"{s}\n" for s in depth_lines), encoding="utf-8")
        (stage / "groundtruth.txt").write_text(_header("ground truth trajectory", source,
                                                       "timestamp tx ty tz qx qy qz qw")
                                               + "".join(f"{s}\n" for s in gt_lines), encoding="utf-8")
        if colour:
            (stage / "rgb.txt").write_text(_header("color images", source, "timestamp filename")
                                           + "".join(f"{s}\n" for s in rgb_lines), encoding="utf-8")
            (stage / "associations.txt").write_text("".join(f"{s}\n" for s in assoc), encoding="utf-8")
        (stage / "intrinsics.json").write_text(json.dumps(ds.intrinsics.to_open3d_json(), indent=1) + "\n",
                                               encoding="utf-8")
    return {"out": str(out), "format": "tum", "frames": n, "rgb": bool(colour), "fps": float(fps),
            "t0": float(t0)}
