"""Build hook: the package data of the wheel comes from the repository's top-level folders.

``scenes/`` (hand-written scene files and generation jobs) and ``artefacts/`` (reference meshes, solved
layouts) stay where people edit them; building the wheel copies their data files into
``simsensors/data/scenes`` and ``simsensors/data/artefacts`` inside the package
(:mod:`simsensors.resources` finds them there, or in the checkout when run from the source tree).
Everything else is in ``pyproject.toml``.
"""
from pathlib import Path
import shutil

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
#: top-level folder -> the data files of it that ship (globs, recursive)
PACKAGE_DATA = {"scenes": ("**/*.toml",), "artefacts": ("*.ply", "*.json")}


class BuildPyWithData(build_py):
    def run(self):
        super().run()
        if self.editable_mode:          # an editable install reads the checkout's folders directly
            return
        for folder, globs in PACKAGE_DATA.items():
            src = ROOT / folder
            dst = Path(self.build_lib) / "simsensors" / "data" / folder
            for g in globs:
                for f in sorted(src.glob(g)):
                    out = dst / f.relative_to(src)
                    out.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(f, out)


setup(cmdclass={"build_py": BuildPyWithData})
