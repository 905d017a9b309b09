"""The package's architecture as tests: the layer contract, deferred imports with a reason, a light import.

The contract itself lives in ``pyproject.toml`` (``[tool.importlinter]``) and is explained in
``docs/architecture.md``.
"""
from __future__ import annotations

import ast
import pkgutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "simsensors"

#: What may be imported inside a function (deferred): heavy or optional third-party modules, the package's
#: numba kernel modules (numba and its cached kernels take a noticeable time to load), and the applications,
#: which the command line loads only for the commands that use them.
DEFERRABLE = {"cv2", "matplotlib", "open3d", "mitsuba", "drjit", "numba", "onnxruntime", "tqdm", "manifold3d",
              "trimesh", "scipy", "PIL", "simsensors._geometry_kernels", "simsensors.sensors.sgm_kernels",
              "simsensors.sensors.filter_kernels", "simsensors.render.denoise", "simsensors.studies",
              "simsensors.studies.thesis", "simsensors.studies.pepper", "simsensors.studies.pepper.study",
              "simsensors.studies.compare"}


def _function_level_imports():
    """(file, line, imported module, source line) of every import inside a function of the package."""
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        lines = text.splitlines()
        rel = path.relative_to(ROOT)
        pkg = ".".join(rel.with_suffix("").parts[:-1]) if path.name != "__init__.py" else \
            ".".join(rel.parent.parts)
        for node in ast.walk(ast.parse(text)):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for sub in ast.walk(node):
                if isinstance(sub, ast.Import):
                    mods = [a.name for a in sub.names]
                elif isinstance(sub, ast.ImportFrom):
                    if sub.level:
                        base = pkg.split(".")[: len(pkg.split(".")) - (sub.level - 1)]
                        mods = [".".join(base + ([sub.module] if sub.module else []))]
                    else:
                        mods = [sub.module]
                else:
                    continue
                for m in mods:
                    out.append((str(rel), sub.lineno, m, lines[sub.lineno - 1]))
    return sorted(set(out))


def test_layer_contract_holds():
    """import-linter over the whole package (function-level imports included): scene < frame < metrology <
    fusion < render < sensors < dataset < studies < cli, base modules import no layer, only the renderer
    imports Mitsuba and Dr.Jit."""
    import importlinter.cli  # a test dependency (the test extra): missing, this test fails rather than skips

    rc = importlinter.cli.lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True, no_logo=True)
    assert rc == 0, "a layer contract is broken: run `lint-imports` in the repository root for the import chain"


def _contracts():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]


def test_every_module_of_the_package_is_under_a_contract():
    """A new top-level module or package must be placed in a layer or among the base modules (and so under
    the Mitsuba rule), or the contracts would not see it."""
    # a layer may hold independent siblings ("a | b": neither imports the other)
    layers = [m.strip() for c in _contracts() if c["type"] == "layers" for layer in c["layers"]
              for m in layer.split("|")]
    base = next(c for c in _contracts() if c["name"].startswith("Base modules"))["source_modules"]
    mitsuba = next(c for c in _contracts() if "Mitsuba" in c["name"])["source_modules"]
    top = sorted(f"simsensors.{m.name}" for m in pkgutil.iter_modules([str(PACKAGE)]))
    unplaced = [m for m in top if m not in layers and m not in base]
    assert not unplaced, f"modules in no layer and not a base module: {unplaced}"
    unchecked = [m for m in layers + base if m != "simsensors.render" and m not in mitsuba]
    assert not unchecked, f"outside the 'only the renderer imports Mitsuba' contract: {unchecked}"


def test_modules_are_imported_by_name_only_in_the_registries():
    """import-linter cannot see ``importlib.import_module`` (the sensor and integrator registries, the lazy
    optional modules); nothing else may import that way, or it would slip past the contract."""
    allowed = {"simsensors/sensors/__init__.py", "simsensors/render/integrators.py", "simsensors/_optional.py"}
    found = {str(p.relative_to(ROOT)) for p in PACKAGE.rglob("*.py")
             if "import_module(" in p.read_text(encoding="utf-8") or "__import__(" in p.read_text(encoding="utf-8")}
    assert found <= allowed, f"imports by name outside the registries: {sorted(found - allowed)}"


def test_function_level_imports_are_deferred_heavy_dependencies_with_a_reason():
    found = _function_level_imports()
    assert found, "the scan found no function-level import at all: is it looking at the package?"
    wrong = [f"{f}:{n}: {m}" for f, n, m, _ in found
             if m not in DEFERRABLE and m.split(".")[0] not in DEFERRABLE]
    assert not wrong, "function-level imports of modules that are neither heavy nor optional (move them to " \
                      "the top of the module):\n" + "\n".join(wrong)
    silent = [f"{f}:{n}: {src.strip()}" for f, n, m, src in found if "# deferred" not in src]
    assert not silent, "deferred imports without a '# deferred: <reason>' comment:\n" + "\n".join(silent)


def test_importing_the_package_loads_no_heavy_dependency():
    """``import simsensors`` (and the metrology and fusion libraries) leave Open3D, Mitsuba, Dr.Jit, OpenCV,
    matplotlib and numba unloaded until a function needs them."""
    code = ("import sys, simsensors, simsensors.metrology, simsensors.fusion, simsensors.scene\n"
            "heavy = ['open3d', 'mitsuba', 'drjit', 'cv2', 'matplotlib', 'numba']\n"
            "print(','.join(m for m in heavy if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", f"loaded at import time: {r.stdout.strip()}"
