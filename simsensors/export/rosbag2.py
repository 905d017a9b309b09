"""A dataset as a ROS 2 bag, written with the pure-Python ``rosbags`` library (no ROS installation needed; the
optional ``ros`` extra: ``pip install 'simsensors[ros]'``).

``OUT`` is the bag directory: ``metadata.yaml`` and ``OUT_NAME.db3`` (SQLite 3 storage, the default; or
``OUT_NAME.mcap`` with ``storage="mcap"``), rosbag2 metadata version 8, message definitions of ROS 2 Humble
(the same for these types in later distributions). Topics, one message per frame each:

=============================  ===========================  ======================================================
topic                          type                         content
=============================  ===========================  ======================================================
``/camera/depth/image_raw``    ``sensor_msgs/msg/Image``    depth: ``16UC1`` in millimetres (0 = invalid, REP 118)
                                                            or ``32FC1`` in metres (NaN = invalid)
``/camera/depth/camera_info``  ``sensor_msgs/msg/CameraInfo``  K, P = [K | 0], R = I, ``plumb_bob`` with the
                                                            dataset's distortion (k1, k2, p1, p2, k3), size
``/camera/color/image_raw``    ``sensor_msgs/msg/Image``    ``rgb8`` sRGB (the dataset's rgb.png), where the sensor
                                                            gives colour; on the depth image's grid
``/camera/color/camera_info``  ``sensor_msgs/msg/CameraInfo``  the same camera (colour is registered to depth)
``/tf``                        ``tf2_msgs/msg/TFMessage``   ``world`` -> ``camera_depth_optical_frame``: the pose
                                                            T_world_cam (child frame in the parent frame)
=============================  ===========================  ======================================================

Every message of frame ``i`` carries the header stamp ``t0 + i / fps`` (defaults: 30 frames per second from
t0 = 0) and is written at that time. The images' ``frame_id`` is the optical frame (OpenCV axes: x right, y
down, z forward, REP 103's ``_optical`` frame); ``world_frame`` and ``camera_frame`` rename the two frames. The
16UC1 depth is rounded from the lossless float depth (``depth_m.npy``) to whole millimetres, so it is 0.5 mm
coarser than the dataset's 0.2 mm PNG; depth beyond 65.535 m is 0. 32FC1 is the float depth as it is."""
from __future__ import annotations

import numpy as np

from .._optional import LazyModule
from ._common import (ROS_EXTRA_MESSAGE, ExportError, ExportExtraMissing, export_output, frame_times, iter_frames,
                      open_source, quaternion_xyzw, rgb_png8)

__all__ = ["export_rosbag2", "DEPTH_ENCODINGS", "TOPICS", "WORLD_FRAME", "CAMERA_FRAME"]

#: rosbags, loaded when first used (the optional ``ros`` extra)
_rosbag2 = LazyModule("rosbags.rosbag2", "pip install 'simsensors[ros]'")
_typesys = LazyModule("rosbags.typesys", "pip install 'simsensors[ros]'")

DEPTH_ENCODINGS = ("16UC1", "32FC1")
TOPICS = {"depth": "/camera/depth/image_raw", "depth_info": "/camera/depth/camera_info",
          "color": "/camera/color/image_raw", "color_info": "/camera/color/camera_info", "tf": "/tf"}
WORLD_FRAME = "world"
CAMERA_FRAME = "camera_depth_optical_frame"
_STORAGES = ("sqlite3", "mcap")


def _rosbags():
    """(rosbags.rosbag2, rosbags.typesys), or :class:`ExportExtraMissing` naming the extra."""
    try:
        _rosbag2._load()
        _typesys._load()
    except ImportError as e:
        raise ExportExtraMissing(ROS_EXTRA_MESSAGE) from e
    return _rosbag2, _typesys


def _frame_name(name, what: str) -> str:
    if not isinstance(name, str) or not name or name.startswith("/") or any(c.isspace() for c in name):
        raise ExportError(f"{what} must be a non-empty tf frame name without spaces or a leading '/', got {name!r}")
    return name


def _depth_image(depth_m: np.ndarray, encoding: str) -> tuple[np.ndarray, int]:
    """(the image's bytes as uint8, its row step) in ``encoding``, little-endian."""
    H, W = depth_m.shape
    if encoding == "16UC1":
        mm = np.asarray(depth_m, np.float64) * 1000.0
        img = np.zeros((H, W), "<u2")
        ok = np.isfinite(mm) & (mm > 0) & (mm < 65535.5)
        img[ok] = np.round(mm[ok]).astype(np.uint16)
        return img.reshape(-1).view(np.uint8), 2 * W
    img = np.asarray(depth_m, "<f4")
    return np.ascontiguousarray(img).reshape(-1).view(np.uint8), 4 * W


def export_rosbag2(path, out, *, fps: float = 30.0, t0: float = 0.0, depth_encoding: str = "16UC1",
                   storage: str = "sqlite3", world_frame: str = WORLD_FRAME, camera_frame: str = CAMERA_FRAME,
                   progress=None) -> dict:
    """Export the dataset at ``path`` to the ROS 2 bag directory ``out`` (new or empty; module docstring: topics
    and conventions). ``depth_encoding``: ``"16UC1"`` (millimetres) or ``"32FC1"`` (metres); ``storage``:
    ``"sqlite3"`` or ``"mcap"``; ``fps``, ``t0``: frame ``i`` at ``t0 + i / fps`` seconds. ``progress(i, n)`` is
    called after each frame. Needs ``rosbags`` (the ``ros`` extra; :class:`ExportExtraMissing` otherwise)."""
    if depth_encoding not in DEPTH_ENCODINGS:
        raise ExportError(f"depth_encoding must be one of {', '.join(DEPTH_ENCODINGS)}, got {depth_encoding!r}")
    if storage not in _STORAGES:
        raise ExportError(f"storage must be one of {', '.join(_STORAGES)}, got {storage!r}")
    world_frame = _frame_name(world_frame, "world_frame")
    camera_frame = _frame_name(camera_frame, "camera_frame")
    if world_frame == camera_frame:
        raise ExportError(f"world_frame and camera_frame must differ, both are {world_frame!r}")
    rosbag2, typesys = _rosbags()
    ds = open_source(path)
    n = len(ds)
    stamps = frame_times(n, fps, t0)
    ts = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Image, CameraInfo, ROI = T["sensor_msgs/msg/Image"], T["sensor_msgs/msg/CameraInfo"], \
        T["sensor_msgs/msg/RegionOfInterest"]
    TFMessage, TransformStamped = T["tf2_msgs/msg/TFMessage"], T["geometry_msgs/msg/TransformStamped"]
    Transform, Vector3, Quaternion = (T["geometry_msgs/msg/Transform"], T["geometry_msgs/msg/Vector3"],
                                      T["geometry_msgs/msg/Quaternion"])
    colour = None
    counts = dict.fromkeys(TOPICS, 0)
    with export_output(out, "the ROS 2 bag") as stage:
        plugin = rosbag2.StoragePlugin.MCAP if storage == "mcap" else rosbag2.StoragePlugin.SQLITE3
        writer = rosbag2.Writer(stage, version=8, storage_plugin=plugin)
        writer.open()
        try:
            conn = {}

            def add(key, msgtype):
                conn[key] = writer.add_connection(TOPICS[key], msgtype, typestore=ts)

            def write(key, msg, t):
                writer.write(conn[key], t, ts.serialize_cdr(msg, msg.__msgtype__))
                counts[key] += 1

            add("depth", Image.__msgtype__)
            add("depth_info", CameraInfo.__msgtype__)
            add("tf", TFMessage.__msgtype__)
            for i, frame, colour in iter_frames(ds, path, n):
                if i == 0 and colour:
                    add("color", Image.__msgtype__)
                    add("color_info", CameraInfo.__msgtype__)
                t = stamps[i]
                stamp = Time(sec=int(t // 1_000_000_000), nanosec=int(t % 1_000_000_000))
                header = Header(stamp=stamp, frame_id=camera_frame)
                Kf = frame.intrinsics
                H, W = Kf.height, Kf.width
                info = CameraInfo(
                    header=header, height=H, width=W, distortion_model="plumb_bob",
                    d=np.asarray(Kf.distortion.coeffs, np.float64), k=Kf.K.reshape(-1).astype(np.float64),
                    r=np.eye(3).reshape(-1), p=np.hstack([Kf.K, np.zeros((3, 1))]).reshape(-1).astype(np.float64),
                    binning_x=0, binning_y=0, roi=ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
                data, step = _depth_image(frame.depth_m, depth_encoding)
                write("depth", Image(header=header, height=H, width=W, encoding=depth_encoding, is_bigendian=0,
                                     step=step, data=data), t)
                write("depth_info", info, t)
                if colour:
                    rgb = np.ascontiguousarray(rgb_png8(frame))
                    write("color", Image(header=header, height=H, width=W, encoding="rgb8", is_bigendian=0,
                                         step=3 * W, data=rgb.reshape(-1)), t)
                    write("color_info", info, t)
                Twc = frame.T_world_cam
                q = quaternion_xyzw(Twc[:3, :3])
                tf = TransformStamped(
                    header=Header(stamp=stamp, frame_id=world_frame), child_frame_id=camera_frame,
                    transform=Transform(translation=Vector3(x=float(Twc[0, 3]), y=float(Twc[1, 3]),
                                                            z=float(Twc[2, 3])),
                                        rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                                            w=float(q[3]))))
                write("tf", TFMessage(transforms=[tf]), t)
                if progress:
                    progress(i, n)
        except BaseException:
            writer.abort()
            raise
        writer.close()
    return {"out": str(out), "format": "rosbag2", "frames": n, "rgb": bool(colour), "fps": float(fps),
            "t0": float(t0), "depth_encoding": depth_encoding, "storage": storage,
            "topics": {TOPICS[k]: v for k, v in counts.items() if v}}
