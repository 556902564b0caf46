#!/usr/bin/env bash
# Sets up the project (scripts/setup.sh) and runs the whole test suite: both tiers, the fast and
# the slow one (tests/conftest.py), as CI does.
#   bash scripts/test.sh [PYTEST ARGS]            with the locked dependency set (.venv)
#   bash scripts/test.sh --latest [PYTEST ARGS]   with the newest allowed versions (.venv-latest)
#   bash scripts/test.sh -m "not slow"            the fast tier alone (a few minutes)
# The tests run in one pytest-xdist worker per core, a test file per worker at a time (the
# recordings and maps they share are made once: tests/helpers/once.py); MAVP_TEST_WORKERS sets
# the number of workers (0: one process, as plain `pytest` runs).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=.venv
if [ "${1:-}" = "--latest" ]; then
  shift; VENV=.venv-latest
  bash scripts/setup.sh --latest
else
  bash scripts/setup.sh
fi
export MUJOCO_GL=${MUJOCO_GL:-egl}
"$VENV/bin/python" -m pytest -q -n "${MAVP_TEST_WORKERS:-auto}" --dist loadfile "$@"
