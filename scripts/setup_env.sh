#!/usr/bin/env bash
# Make .venv (if missing), install minivista with its test and notebook extras into it, then check
# that headless rendering works by rendering (python -m minivista.rendering_check). Only where
# something is missing does it name the Debian packages; run as root on Debian, it installs them.
# An ordinary user needs no privileges when the packages are present.
set -euo pipefail
cd "$(dirname "$0")/.."

need_debian_packages() {  # $@: the packages; installs them as root with apt-get, else names them and stops
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "installing the Debian packages: $*"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@"
  else
    echo "minivista needs these Debian packages: sudo apt-get install $* (or ask your administrator), then run this again" >&2
    exit 1
  fi
}

# A venv made without ensurepip has a python but no pip: such a half-made .venv is made again.
if ! .venv/bin/python -m pip --version >/dev/null 2>&1; then
  rm -rf .venv
  if ! python3 -m venv .venv; then
    rm -rf .venv
    need_debian_packages python3-venv
    python3 -m venv .venv
  fi
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e '.[test,notebooks]'

# The check prints what is wrong and which packages would mend it.
if ! .venv/bin/python -m minivista.rendering_check; then
  need_debian_packages $(.venv/bin/python -c "from minivista.rendering_check import SYSTEM_PACKAGES; print(*SYSTEM_PACKAGES)")
  .venv/bin/python -m minivista.rendering_check
fi
