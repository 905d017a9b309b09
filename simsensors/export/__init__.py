"""Exporters of simsensors datasets to other ecosystems' formats (BOP, TUM RGB-D, ROS 2 bags).

``export_dataset(DIR, "bop" | "tum" | "rosbag2", OUT, **options)`` or one function per format
(:func:`export_bop`, :func:`export_tum`, :func:`export_rosbag2`); ``simsensors export DIR --format F --out OUT``
on the command line. Each writes into ``OUT``, which must be new or empty (anything else is refused with one
line and left as it was), through a hidden staging folder whose entries are moved into place at the end, so a
failed or interrupted export leaves nothing behind. The formats, their files and conventions: each module's
docstring and ``docs/formats.md``."""
from __future__ import annotations

from ._common import ROS_EXTRA_MESSAGE, ExportError, ExportExtraMissing
from .bop import export_bop
from .rosbag2 import DEPTH_ENCODINGS, export_rosbag2
from .tum import export_tum

__all__ = ["export_dataset", "export_bop", "export_tum", "export_rosbag2", "FORMATS", "ExportError",
           "ExportExtraMissing", "ROS_EXTRA_MESSAGE", "DEPTH_ENCODINGS"]

#: format name -> exporter
FORMATS = {"bop": export_bop, "tum": export_tum, "rosbag2": export_rosbag2}

_OPTIONS = {"bop": ("split", "scene_id", "progress"), "tum": ("fps", "t0", "progress"),
            "rosbag2": ("fps", "t0", "depth_encoding", "storage", "world_frame", "camera_frame", "progress")}


def export_dataset(path, fmt: str, out, **options) -> dict:
    """Export the dataset at ``path`` to ``out`` in format ``fmt`` (``"bop"``, ``"tum"`` or ``"rosbag2"``) with
    that format's ``options`` (bop: ``split``, ``scene_id``; tum: ``fps``, ``t0``; rosbag2: ``fps``, ``t0``,
    ``depth_encoding``, ``storage``, ``world_frame``, ``camera_frame``; all: ``progress``). An unknown format or
    an option the format does not take raises :class:`ExportError` before anything is written. Returns the
    exporter's summary."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r} (formats: {', '.join(FORMATS)})")
    bad = sorted(set(options) - set(_OPTIONS[fmt]))
    if bad:
        raise ExportError(f"the {fmt} export takes no option {', '.join(map(repr, bad))} "
                          f"(its options: {', '.join(_OPTIONS[fmt])})")
    return FORMATS[fmt](path, out, **options)
