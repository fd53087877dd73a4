#!/usr/bin/env bash
# Idempotent set-up for a fresh Debian 12 machine (run as root), then the project
# in ./.venv. Installs only what is missing:
#   1. a Vulkan software driver SAPIEN can render with (Mesa >= 25 lavapipe from
#      bookworm-backports; stock Mesa 22.3 lacks VK_KHR_external_semaphore_fd),
#   2. torch 2.13.0 CPU (before the rest, so nothing pulls a CUDA build),
#   3. the project with its dev extras and Ray (the optional distributed
#      backend of `vfi campaign`, which the tests exercise).
set -euo pipefail
cd "$(dirname "$0")/.."

need_mesa() {
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
  [ -z "$v" ] && return 0
  dpkg --compare-versions "$v" lt 25 && return 0
  ! dpkg-query -W -f='${Status}' libgl1 2>/dev/null | grep -q "ok installed"
}

if need_mesa; then
  src=/etc/apt/sources.list.d/vfi-backports.sources
  if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
    # Reuse the mirror this machine already uses for the main suite: no host is
    # written into the repository.
    uri=$(grep -hE '^URIs:' /etc/apt/sources.list.d/*.sources 2>/dev/null | grep -v security | head -n1 | awk '{print $2}')
    if [ -z "$uri" ]; then
      uri=$(grep -hE '^deb ' /etc/apt/sources.list 2>/dev/null | grep -v security | head -n1 | awk '{print $2}')
    fi
    [ -n "$uri" ] || { echo "setup: no Debian mirror found in apt sources" >&2; exit 1; }
    printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' "$uri" > "$src"
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 >/dev/null
  apt-get install -y -qq libgl1 libegl1 libglib2.0-0 >/dev/null
fi

if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
py=.venv/bin/python
if ! $py -c "import torch, sys; sys.exit(0 if torch.__version__.startswith('2.13.0') else 1)" 2>/dev/null; then
  $py -m pip install -q --upgrade pip
  $py -m pip install -q torch==2.13.0
fi
if ! $py -c "import vfi, sapien, mani_skill, pinocchio, filterpy, pytest, ruff, ray" 2>/dev/null \
   || [ pyproject.toml -nt .venv/.vfi-installed ]; then
  $py -m pip install -q -e ".[dev,ray]"
  # sapien pins the GUI OpenCV build; the design asks for headless. Both provide
  # the same cv2 package: keep them at one version so neither half-overwrites.
  cvv=$($py -c "import importlib.metadata as m; print(m.version('opencv-python'))" 2>/dev/null || true)
  if [ -n "$cvv" ]; then
    $py -m pip install -q "opencv-python-headless==$cvv"
  fi
  touch .venv/.vfi-installed
fi
$py -c "import cv2, torch, sapien, mani_skill" >/dev/null
