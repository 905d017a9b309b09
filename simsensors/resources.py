"""Where the data that ships with simsensors lies: built-in scene files, generation jobs, artefact meshes.

An installed wheel carries them inside the package (``simsensors/data/scenes``, ``simsensors/data/artefacts``,
copied there from the repository's top-level ``scenes/`` and ``artefacts/`` when the wheel is built:
``setup.py``); run from a source checkout (an editable install, or the tree on ``PYTHONPATH``) they are read
from those top-level folders. Nothing else is searched: a missing folder is an error naming both places.
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["data_dir", "DATA_KINDS"]

_PACKAGE = Path(__file__).resolve().parent
#: the folders of shipped data
DATA_KINDS = ("scenes", "artefacts")


def data_dir(kind: str) -> Path:
    """The folder of shipped data of ``kind`` (``"scenes"`` or ``"artefacts"``)."""
    if kind not in DATA_KINDS:
        raise ValueError(f"unknown data folder {kind!r}; known: {', '.join(DATA_KINDS)}")
    packaged = _PACKAGE / "data" / kind
    if packaged.is_dir():
        return packaged
    checkout = _PACKAGE.parent / kind
    if checkout.is_dir() and (_PACKAGE.parent / "pyproject.toml").is_file():
        return checkout
    raise FileNotFoundError(f"simsensors' {kind} data is missing: neither {packaged} (an installed wheel) nor "
                            f"{checkout} (a source checkout) exists; reinstall simsensors")
