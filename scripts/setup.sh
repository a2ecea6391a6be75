#!/usr/bin/env bash
# Sets up omnisynth on a fresh Debian machine (run as root): Debian's libllvm19 for Dr.Jit's
# LLVM backend (DESIGN.md §3: LLVM 15 cannot compile Dr.Jit 1.5's kernels), then a virtual
# environment in .venv with the project and its test tools installed from PyPI.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! ldconfig -p 2>/dev/null | grep -q 'libLLVM-19\|libLLVM.so.19'; then
  if [ "$(id -u)" -eq 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q
    apt-get install -y -q libllvm19
  else
    echo "setup: libllvm19 is missing; install it as root: apt-get install libllvm19" >&2
    exit 1
  fi
fi

# mrcal (the mrcal-opencv8 / mrcal-splined calibrators) runs in Debian's own python3, not in
# .venv (validate/models/mrcal_bridge.py); without it those calibrators report themselves unavailable.
if ! /usr/bin/python3 -c 'import mrcal' 2>/dev/null || ! command -v mrcal-calibrate-cameras >/dev/null; then
  if [ "$(id -u)" -eq 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q
    apt-get install -y -q mrcal python3-mrcal
  else
    echo "setup: mrcal is missing (calibrators mrcal-* unavailable); install it as root: apt-get install -y mrcal python3-mrcal" >&2
  fi
fi

# chromium and its driver: the headless browser tests/viewer/test_site.py opens `omnisynth view`'s
# page in (through selenium, from the test extra); without them that test is skipped.
if ! command -v chromium >/dev/null || ! command -v chromedriver >/dev/null; then
  if [ "$(id -u)" -eq 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q
    apt-get install -y -q chromium chromium-driver
  else
    echo "setup: chromium is missing (the viewer's browser test is skipped); install it as root: apt-get install -y chromium chromium-driver" >&2
  fi
fi

PYTHON=${PYTHON:-python3}
if ! "$PYTHON" -c 'import sys, venv, ensurepip; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  if [ "$(id -u)" -eq 0 ]; then
    apt-get install -y -q python3 python3-venv
    PYTHON=/usr/bin/python3
  else
    echo "setup: need Python >= 3.11 with venv" >&2
    exit 1
  fi
fi

if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[test,ray]'
echo "setup: ready (.venv)"
