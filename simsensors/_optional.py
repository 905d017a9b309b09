"""Heavy or optional dependencies, imported on first use.

``open3d = LazyModule("open3d")`` stands in for the module: the real import happens when an attribute is first
read, so importing a package that uses Open3D in a few functions costs nothing until one of them runs (Open3D
alone takes seconds to import). A missing dependency raises ``ImportError`` naming what to install.
"""
from __future__ import annotations

import importlib
import types

__all__ = ["LazyModule", "open3d", "cv2", "trimesh", "manifold3d", "scipy_optimize", "scipy_ndimage", "scipy_fft"]


class LazyModule(types.ModuleType):
    """A module imported on first attribute access.

    Parameters
    ----------
    name : str
        The module's import name.
    install : str
        What to install when it is missing (shown in the error).
    """

    def __init__(self, name: str, install: str):
        super().__init__(name)
        self.__dict__["_install"] = install
        self.__dict__["_module"] = None

    def _load(self):
        mod = self.__dict__["_module"]
        if mod is None:
            try:
                mod = importlib.import_module(self.__name__)
            except ImportError as e:
                raise ImportError(f"{self.__name__} is needed here but cannot be imported ({e}); "
                                  f"install it with: {self.__dict__['_install']}") from e
            self.__dict__["_module"] = mod
        return mod

    def __getattr__(self, attr):
        if attr.startswith("__") and attr.endswith("__") and attr not in ("__version__", "__file__", "__path__"):
            # introspection (hasattr(m, "__wrapped__"), doctest, pickle) must neither import nor fail to import
            raise AttributeError(attr)
        return getattr(self._load(), attr)

    def __dir__(self):
        return dir(self._load())


#: Open3D (point clouds, ICP, TSDF, ray casting), a dependency of the package, loaded when first used.
open3d = LazyModule("open3d", "pip install open3d")
#: OpenCV (image filters, PNG files, matching), a dependency of the package.
cv2 = LazyModule("cv2", "pip install opencv-python-headless")
#: trimesh (mesh files), a dependency of the package.
trimesh = LazyModule("trimesh", "pip install trimesh")
#: manifold3d (CSG of the study artefacts), a dependency of the package.
manifold3d = LazyModule("manifold3d", "pip install manifold3d")
#: SciPy's optimisers (scipy.optimize alone takes most of a second to import), a dependency of the package.
scipy_optimize = LazyModule("scipy.optimize", "pip install scipy")
#: SciPy's image filters and FFT (a few tenths of a second each to import).
scipy_ndimage = LazyModule("scipy.ndimage", "pip install scipy")
scipy_fft = LazyModule("scipy.fft", "pip install scipy")
