"""Choosing and activating the Mitsuba variant, with a clear message when libLLVM is missing.

Dr.Jit's LLVM backend loads the system libLLVM at run time. Debian 12's LLVM 14 is refused and LLVM 15
miscompiles some kernels (``LLVM ERROR: Cannot select ... fmaximum``, measured with Dr.Jit 1.5: a projector
emitter under the direct integrator), so we look for libLLVM >= 16 ourselves and point ``DRJIT_LIBLLVM_PATH``
at it before Dr.Jit starts.
"""
from __future__ import annotations

import glob
import os
import re
import sys
import warnings

DEFAULT_VARIANT = "llvm_ad_rgb"
MIN_LLVM = 16
FIX = "sudo apt-get install -y libllvm19"
_active: str | None = None


def find_libllvm() -> tuple[str | None, int | None]:
    """Best libLLVM shared library on the system: ``(path, major)`` or ``(None, None)``."""
    pats = ["/usr/lib/*-linux-gnu/libLLVM-*.so*", "/usr/lib/*-linux-gnu/libLLVM.so.*",
            "/usr/lib/llvm-*/lib/libLLVM*.so*", "/usr/lib64/libLLVM*.so*", "/usr/local/lib/libLLVM*.so*"]
    best = (None, None)
    for pat in pats:
        for p in glob.glob(pat):
            m = re.search(r"libLLVM[-.]?(?:so\.)?(\d+)", os.path.basename(p)) or re.search(r"llvm-(\d+)", p)
            if not m:
                continue
            major = int(m.group(1))
            if best[1] is None or major > best[1]:
                best = (p, major)
    return best


def llvm_status() -> tuple[bool, str]:
    """``(ok, message)`` about the libLLVM that Dr.Jit will use."""
    override = os.environ.get("DRJIT_LIBLLVM_PATH")
    if override:
        return os.path.exists(override), f"DRJIT_LIBLLVM_PATH={override}"
    path, major = find_libllvm()
    if path is None:
        return False, f"no libLLVM found; Dr.Jit's LLVM backend needs libLLVM >= {MIN_LLVM}: run `{FIX}`"
    if major < MIN_LLVM:
        return False, (f"libLLVM {major} is too old for Dr.Jit's LLVM backend (needs >= {MIN_LLVM}; "
                       f"15 miscompiles some kernels): run `{FIX}`")
    return True, path


def activate(variant: str | None = None):
    """Import mitsuba, set the variant and return the module. Falls back to ``scalar_rgb`` with a warning
    when an LLVM variant is asked for but no usable libLLVM exists."""
    global _active
    variant = variant or os.environ.get("SIMSENSORS_VARIANT") or DEFAULT_VARIANT
    if variant.startswith("llvm") and "DRJIT_LIBLLVM_PATH" not in os.environ:
        ok, msg = llvm_status()
        if ok:
            os.environ["DRJIT_LIBLLVM_PATH"] = msg
        else:
            print(f"simsensors: {msg}", file=sys.stderr)
            warnings.warn(f"{msg}; falling back to the slow scalar_rgb variant", RuntimeWarning, stacklevel=2)
            variant = "scalar_rgb"
    import mitsuba as mi  # deferred: loads once DRJIT_LIBLLVM_PATH points at a usable libLLVM
    if _active != variant:
        try:
            mi.set_variant(variant)
        except (ImportError, AttributeError) as e:
            if variant.startswith("llvm"):
                print(f"simsensors: cannot start Mitsuba variant {variant} ({e}); run `{FIX}`", file=sys.stderr)
                warnings.warn(f"falling back to scalar_rgb: {e}", RuntimeWarning, stacklevel=2)
                variant = "scalar_rgb"
                mi.set_variant(variant)
            else:
                raise
        _active = variant
    return mi


def active_variant() -> str | None:
    return _active


def set_thread_count(n: int) -> None:
    """Cap Dr.Jit's worker thread pool at ``n`` threads (for parallel study workers: Dr.Jit, Open3D and
    OpenCV each start a pool on all cores and together oversubscribe the CPU, measured on a 2-core host)."""
    activate()  # libLLVM path first, so the backend starts the way render() would start it
    import drjit as dr  # deferred: as mitsuba above
    dr.set_thread_count(max(1, int(n)))
