"""Where a result came from: the package version and a fingerprint of the code that made it.

The version has one source, the package metadata (``pyproject.toml``'s ``version``, read back through
:mod:`importlib.metadata`); it is bumped with every user-visible change (``CHANGELOG.md``). The code
fingerprint is a hash of the package's Python sources, so two checkouts of the same version with different
code (an edited sensor default, a fixed matcher) are told apart: dataset manifests and study parts record it,
and resuming refuses frames or parts that other code made.
"""
from __future__ import annotations

import functools
import hashlib
from importlib import metadata
from pathlib import Path

__all__ = ["package_version", "code_fingerprint", "source_fingerprint"]

_PACKAGE_DIR = Path(__file__).resolve().parent


@functools.lru_cache(maxsize=1)
def package_version() -> str:
    """The installed distribution's version (``pyproject.toml``); ``0+unknown`` when the sources run without
    being installed (e.g. from a copied tree on ``PYTHONPATH``)."""
    try:
        return metadata.version("simsensors")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def source_fingerprint(package_dir) -> str:
    """16 hex digits of SHA-256 over the relative path and the bytes of every ``*.py`` file under
    ``package_dir``."""
    package_dir = Path(package_dir)
    h = hashlib.sha256()
    for f in sorted(package_dir.rglob("*.py")):
        h.update(str(f.relative_to(package_dir).as_posix()).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """:func:`source_fingerprint` of this installed package (computed once per process)."""
    return source_fingerprint(_PACKAGE_DIR)
