#!/usr/bin/env bash
# Moves the lock forward: resolves the newest versions pyproject.toml allows in a scratch venv
# and writes them to requirements-lock.txt, then prints what changed. Run
# `bash scripts/test.sh --latest` first; after the bump, `bash scripts/test.sh` and commit the
# lock with the versions named (docs/dependencies.md).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
LOCK=requirements-lock.txt
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
"$PY" -m venv "$tmp/venv"
pip() { "$tmp/venv/bin/python" -m pip "$@" 2>&1 | grep -v "^WARNING: Location" || true; }
pip install -q --upgrade pip
echo "${MAVP_TORCH:-torch==2.13.0}" > "$tmp/torch-constraint.txt"  # not the newest: a CUDA build
pip install -q -c "$tmp/torch-constraint.txt" ".[dev]"
old=$(mktemp)
[ -f "$LOCK" ] && grep -vE '^#' "$LOCK" > "$old" || true
{
  grep -E '^#' "$LOCK" 2>/dev/null || echo "# The dependency set mavp's tests and committed results run with."
  "$tmp/venv/bin/python" -m pip freeze --all 2>/dev/null | grep -iE '^pip=='
  "$tmp/venv/bin/python" -m pip freeze 2>/dev/null | grep -viE '^(mavp[= @]|-e |#)' | sed 's/+cpu$//'
} > "$LOCK.new"
mv "$LOCK.new" "$LOCK"
echo "[lock] $LOCK written; changes:"
diff <(sort "$old") <(grep -vE '^#' "$LOCK" | sort) | grep -E '^[<>]' || echo "  none"
