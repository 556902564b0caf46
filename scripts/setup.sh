#!/usr/bin/env bash
# Sets up mavp on a fresh Debian machine: Mesa EGL for headless MuJoCo rendering, a .venv
# made with pip holding exactly the locked dependency set (requirements-lock.txt, the CPU
# build of torch included), and mavp itself (editable, with the dev extra).
#
#   bash scripts/setup.sh            the locked set, in .venv
#   bash scripts/setup.sh --latest   the newest versions pyproject.toml allows, in .venv-latest
#                                    (the check before a lock bump; docs/dependencies.md)
# MAVP_TORCH chooses another torch requirement (e.g. a CUDA build); the lock's torch then yields.
set -euo pipefail
cd "$(dirname "$0")/.."

latest=0
for arg in "$@"; do
  case "$arg" in
    --latest) latest=1 ;;
    *) echo "setup.sh: unknown option '$arg' (valid: --latest)" >&2; exit 2 ;;
  esac
done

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
LOCK=requirements-lock.txt
VENV=.venv
[ "$latest" = 1 ] && VENV=.venv-latest
[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
pip() { "$VENV/bin/python" -m pip "$@" 2>&1 | grep -v "^WARNING: Location" || true; }

if [ "$latest" = 1 ]; then
  pip install -q --upgrade pip
  # torch stays the one asked for: the newest allowed would be a multi-gigabyte CUDA build
  echo "${MAVP_TORCH:-torch==2.13.0}" > "$VENV/torch-constraint.txt"
  pip install -q -c "$VENV/torch-constraint.txt" --upgrade --upgrade-strategy eager -e ".[dev]"
else
  locked=$LOCK
  if [ -n "${MAVP_TORCH:-}" ]; then  # the user's torch replaces the locked one
    locked=$(mktemp); grep -vE '^torch==' "$LOCK" > "$locked"
    pip install -q "$MAVP_TORCH"
  fi
  pip install -q "$(grep -E '^pip==' "$LOCK")"
  pip install -q -r "$locked" -e ".[dev]"
  # Anything installed that the lock does not name, or names at another version, is said.
  drift=$("$VENV/bin/python" -m pip freeze --exclude-editable 2>/dev/null | sed 's/+cpu$//' \
          | grep -vxFf <(grep -vE '^#' "$locked") | grep -vE '^torch==' || true)
  [ -z "$drift" ] || { echo "[setup] installed but not in $LOCK as locked (run scripts/lock.sh to record):"; echo "$drift" | sed 's/^/  /'; }
fi
"$VENV/bin/python" -c "import mavp, mujoco, cv2, pycolmap, torch, numpy; print('[setup]', '$VENV', '| mavp', mavp.__version__, '| mujoco', mujoco.__version__, '| opencv', cv2.__version__, '| pycolmap', pycolmap.__version__, '| torch', torch.__version__, '| numpy', numpy.__version__)"
