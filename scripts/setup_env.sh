#!/usr/bin/env bash
# Make .venv (if missing) and install minivista with its test and notebook extras into it.
# Headless rendering needs Mesa's EGL and its software rasteriser; as root on Debian this script
# installs them when they are missing, otherwise it says which packages to install.
set -euo pipefail
cd "$(dirname "$0")/.."
SYSTEM_PACKAGES="python3-venv libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri"

missing_rendering_libraries() {
  for library in libEGL.so.1 libGL.so.1 libEGL_mesa.so.0; do
    ldconfig -p 2>/dev/null | grep -q "$library" || return 0
  done
  ls /usr/lib/*/dri/swrast_dri.so /usr/lib/*/dri/libdril_dri.so 2>/dev/null | grep -q . || return 0
  return 1
}

if missing_rendering_libraries; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "installing the Debian packages headless rendering needs: $SYSTEM_PACKAGES"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $SYSTEM_PACKAGES
  else
    echo "headless rendering needs these Debian packages: sudo apt-get install $SYSTEM_PACKAGES" >&2
    exit 1
  fi
fi

if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e '.[test,notebooks]'
