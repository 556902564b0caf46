#!/usr/bin/env bash
# Sets up mavp on a fresh Debian machine: Mesa EGL for headless MuJoCo rendering, a .venv
# made with pip, the CPU build of torch, and mavp itself (editable, with the dev extra).
set -euo pipefail
cd "$(dirname "$0")/.."

need=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  echo "[setup] installing Debian packages: ${need[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip 2>&1 | grep -v "^WARNING: Location" || true
# CPU build on machines without a GPU; set MAVP_TORCH to choose another torch requirement.
.venv/bin/python -m pip install -q "${MAVP_TORCH:-torch==2.13.0}" 2>&1 | grep -v "^WARNING: Location" || true
.venv/bin/python -m pip install -q -e ".[dev]" 2>&1 | grep -v "^WARNING: Location" || true
.venv/bin/python -c "import mavp, mujoco, pycolmap, torch; print('[setup] mavp', mavp.__version__, '| mujoco', mujoco.__version__, '| pycolmap', pycolmap.__version__, '| torch', torch.__version__)"
