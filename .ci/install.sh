#!/usr/bin/env bash
# Everything glvol needs on a fresh Debian 12 machine, as root: Mesa's EGL/OSMesa drivers
# (software OpenGL 4.5 through llvmpipe), the project itself (editable, with test extras),
# and the offline datasets (.ci/install-data.sh). Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
export DEBIAN_FRONTEND=noninteractive
PYTHON="${PYTHON:-$(command -v python || command -v python3)}"

echo "[install] apt: EGL, Mesa DRI (llvmpipe), OSMesa"
apt-get update
apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libosmesa6 libgbm1
echo "[install] apt: chromium (the gallery's browser tests drive Debian's /usr/bin/chromium; no browser download)"
apt-get install -y chromium

echo "[install] pip: glvol and its dependencies"
"$PYTHON" -m pip install --upgrade pip >/dev/null
"$PYTHON" -m pip install -e '.[test]'  # includes playwright (Python), used with the system chromium

bash .ci/install-data.sh
