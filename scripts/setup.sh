#!/usr/bin/env bash
# Set up Viseme Studio on a fresh Debian machine: system packages (when root or with sudo),
# a virtual environment in .venv, and the package with its test extras.
# Usage: bash scripts/setup.sh        (idempotent; quiet when everything is already there)
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(xvfb xauth libxcb-icccm4 libxcb-keysyms1 libgl1 libegl1 libxkbcommon-x11-0
              libxcb-cursor0 libxcb-shape0 libxcb-randr0 libxcb-render-util0 libxcb-image0
              libxcb-xinerama0 libfontconfig1 libdbus-1-3 espeak-ng sox
              libportaudio2 libasound2-plugins pulseaudio pulseaudio-utils
              chromium)   # chromium: the headless screenshot of the demo report
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  echo "setup: installing Debian packages: ${missing[*]}" >&2
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv" >&2
  "$PY" -m venv .venv
fi
if ! .venv/bin/python -c "import app, PySide6, pyvista, pytestqt" >/dev/null 2>&1 \
   || [ pyproject.toml -nt .venv/.installed ]; then
  echo "setup: installing viseme-studio into .venv" >&2
  if ! .venv/bin/python -m pip install --disable-pip-version-check -e '.[test]' >.venv/pip.log 2>&1; then
    grep -v "^WARNING: Location" .venv/pip.log | tail -40 >&2
    echo "setup: pip install failed (full log: .venv/pip.log)" >&2
    exit 1
  fi
  .venv/bin/python -c "import app, PySide6, pyvista, pytestqt"
  touch .venv/.installed
fi

# Khronos glTF-Validator (npm) for the GLB export tests, in the git-ignored .tools/ folder.
GLTF_VALIDATOR_VERSION=2.0.0-dev.3.10
if [ ! -f .tools/gltf-validator/node_modules/gltf-validator/package.json ] \
   || ! grep -q "\"version\": \"$GLTF_VALIDATOR_VERSION\"" .tools/gltf-validator/node_modules/gltf-validator/package.json; then
  if ! command -v npm >/dev/null 2>&1; then
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    echo "setup: installing Debian packages: nodejs npm" >&2
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends nodejs npm >/dev/null
  fi
  echo "setup: installing gltf-validator $GLTF_VALIDATOR_VERSION into .tools/gltf-validator" >&2
  mkdir -p .tools/gltf-validator
  [ -f .tools/gltf-validator/package.json ] || echo '{"private": true}' > .tools/gltf-validator/package.json
  npm install --prefix .tools/gltf-validator --no-audit --no-fund --loglevel=error \
      "gltf-validator@$GLTF_VALIDATOR_VERSION" >&2
fi

# Blender as a Python module (bpy, about 1 GB installed) for the GLB import test, only on request:
# VISEME_STUDIO_BLENDER=1 bash scripts/setup.sh. Its own environment, because bpy pins numpy 1.26.
BPY_VERSION=5.0.1
if [ "${VISEME_STUDIO_BLENDER:-0}" = "1" ] && ! .tools/bpy-venv/bin/python -c "import bpy" >/dev/null 2>&1; then
  echo "setup: installing bpy $BPY_VERSION into .tools/bpy-venv (large download)" >&2
  "$PY" -m venv .tools/bpy-venv
  .tools/bpy-venv/bin/python -m pip install --disable-pip-version-check -q "bpy==$BPY_VERSION" >&2
fi
