#!/usr/bin/env bash
# Set up simsensors on a fresh Debian/Ubuntu machine and run the demo.
#   bash setup.sh            # system libraries (if missing), .venv, package, demo render
#   bash setup.sh --no-demo  # everything but the demo
set -euo pipefail
cd "$(dirname "$0")"
want_demo=1
[ "${1:-}" = "--no-demo" ] && want_demo=0

# 0. Python >= 3.11 (PYTHON=/path/to/python3.11 picks another interpreter than python3).
PY=${PYTHON:-python3}
if ! "$PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' 2>/dev/null; then
  echo "setup: simsensors needs Python >= 3.11; '$PY' is $("$PY" --version 2>&1 | head -n1 || true)" \
       "(set PYTHON=/path/to/python3.11 or newer)" >&2
  exit 2
fi

# 1. System libraries: libLLVM >= 16 for Dr.Jit's LLVM backend (Debian's 14/15 are too old or
#    miscompile kernels), libusb for Open3D's wheel, and Debian's venv package where the Python lacks
#    ensurepip (without it `python3 -m venv` leaves a .venv without pip).
missing=()
"$PY" -c 'import ensurepip, venv' >/dev/null 2>&1 || missing+=(python3-venv)
ls /usr/lib/*-linux-gnu/libLLVM-19*.so* /usr/lib/*-linux-gnu/libLLVM.so.19* >/dev/null 2>&1 || missing+=(libllvm19)
ls /usr/lib/*-linux-gnu/libusb-1.0.so.0* >/dev/null 2>&1 || missing+=(libusb-1.0-0)
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing system libraries: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq || true
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi

# 2. Virtual environment and the package with its test extras.
# a .venv that a failed earlier run left without pip is made again
if [ -x .venv/bin/python ] && ! .venv/bin/python -m pip --version >/dev/null 2>&1; then
  echo "setup: .venv has no working pip (left by a failed run?); creating it again"
  rm -rf .venv
fi
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# constraints.txt pins the versions the test suite was last run with (a new release of a dependency has
# changed results before, e.g. manifold3d 4's CSG triangulation); SIMSENSORS_UNPINNED=1 skips it
if [ "${SIMSENSORS_UNPINNED:-0}" = "1" ]; then
  .venv/bin/python -m pip install -q -e ".[test]"
else
  .venv/bin/python -m pip install -q -c constraints.txt -e ".[test]"
fi
echo "setup: installed simsensors into .venv ($(.venv/bin/python --version))"

# 3. Demo: render the built-in demo scene with the ideal sensor, write depth PNG + PLY, print a summary.
if [ $want_demo -eq 1 ]; then
  .venv/bin/simsensors demo --out demo_out
fi
