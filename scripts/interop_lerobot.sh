#!/usr/bin/env bash
# The interop check with the real LeRobot package, both ways (a manual check, run before a change
# to the dataset format; it does not fit CI: the side environment is a multi-GB install).
#
#   bash scripts/interop_lerobot.sh [--work DIR] [--bench | --bench-only] [--bench-out FILE.json]
#
# 1. A side environment with lerobot (Python >= 3.12, its own torch from PyPI), outside the
#    repository: $MAVP_INTEROP_ENV (default ~/.cache/mavp/interop-venv), made once, reused while
#    it holds lerobot $MAVP_LEROBOT_VERSION (default 0.7.1).
# 2. Two small mavp recordings (mavp sim record: 2 episodes, and 1 with --pack-mb) with mavp's environment
#    ($MAVP_PYTHON, default .venv/bin/python; this checkout's src/ comes first on PYTHONPATH).
# 3. LeRobot: LeRobotDatasetMetadata and LeRobotDataset read a mavp dataset (frames,
#    delta_timestamps, a DataLoader batch), aggregate_datasets joins the two, lerobot-train
#    trains ACT 3 steps on CPU; LeRobot's own writer writes a dataset with videos, one with
#    images in parquet (use_videos=False), and aggregate_datasets joins two of its own.
# 4. mavp: `mavp dataset info` is healthy on every dataset of step 3, the LeRobot-aggregated mavp
#    dataset reads as its sources, `mavp dataset import` reads LeRobot's written and aggregated ones.
# Every check prints PASS/FAIL with a reason; the script exits non-zero on any FAIL.
# --bench: then LeRobot ACT's and mavp ACT's training samples/s on the same recording, batch
# $MAVP_INTEROP_BATCH (8), $MAVP_INTEROP_THREADS (1) torch thread(s), one after the other;
# JSON to --bench-out (default docs/results/bench/interop/interop_lerobot.json). --bench-only
# skips the checks (steps 3-4): the timing then runs alone, e.g. on a --work DIR kept from a run.
# --work DIR keeps the run's files in DIR (recordings already there are reused); default a
# temporary folder, removed at the end.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
LEROBOT_VERSION=${MAVP_LEROBOT_VERSION:-0.7.1}
SIDE=${MAVP_INTEROP_ENV:-$HOME/.cache/mavp/interop-venv}
MAVP_PY=${MAVP_PYTHON:-$ROOT/.venv/bin/python}
WORK="" BENCH=0 CHECKS=1 BENCH_OUT=$ROOT/docs/results/bench/interop/interop_lerobot.json
while [ $# -gt 0 ]; do
  case "$1" in
    --work) WORK=$2; shift 2 ;;
    --bench) BENCH=1; shift ;;
    --bench-only) BENCH=1; CHECKS=0; shift ;;
    --bench-out) BENCH_OUT=$2; shift 2 ;;
    -h|--help) sed -n '2,26p' "$0"; exit 0 ;;
    *) echo "interop_lerobot.sh: error: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
if [ -z "$WORK" ]; then
  WORK=$(mktemp -d)
  trap 'rm -rf "$WORK"' EXIT
fi
mkdir -p "$WORK"
WORK=$(cd "$WORK" && pwd)
[ -x "$MAVP_PY" ] || { echo "interop_lerobot.sh: error: no mavp environment at $MAVP_PY (run scripts/setup.sh or set MAVP_PYTHON)" >&2; exit 2; }
export PYTHONPATH="$ROOT/src${PYTHONPATH:+:$PYTHONPATH}" MUJOCO_GL=${MUJOCO_GL:-egl}

python312() {  # a Python >= 3.12 for the side environment (LeRobot 0.7 requires it)
  if [ -n "${MAVP_INTEROP_PYTHON:-}" ]; then echo "$MAVP_INTEROP_PYTHON"; return; fi
  local c
  for c in python3.12 python3.13 python3; do
    if command -v "$c" >/dev/null && "$c" -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null; then
      command -v "$c"; return
    fi
  done
  if command -v pyenv >/dev/null; then
    for v in $(pyenv versions --bare | grep -E '^3\.1[2-9]' | sort -V); do
      echo "$(pyenv root)/versions/$v/bin/python"; return
    done
  fi
  echo "interop_lerobot.sh: error: no Python >= 3.12 found (set MAVP_INTEROP_PYTHON)" >&2; exit 2
}

has_lerobot() {
  [ -x "$SIDE/bin/python" ] && "$SIDE/bin/python" -c \
    "import importlib.metadata as m, sys; sys.exit(m.version('lerobot') != '$LEROBOT_VERSION')" 2>/dev/null
}
if ! has_lerobot; then
  PY=$(python312)
  echo "== side environment: lerobot $LEROBOT_VERSION with $("$PY" --version) in $SIDE (a multi-GB download the first time)"
  start=$(date +%s)
  "$PY" -m venv "$SIDE"
  # without this checkout on PYTHONPATH: pip would see its mavp.egg-info and report mavp's missing dependencies
  env -u PYTHONPATH "$SIDE/bin/python" -m pip install -q --upgrade pip
  env -u PYTHONPATH "$SIDE/bin/python" -m pip install -q "lerobot[dataset,accelerate-dep]==$LEROBOT_VERSION"
  echo "   installed in $(( $(date +%s) - start )) s, $(du -sh "$SIDE" | cut -f1)"
else
  echo "== side environment: $SIDE (lerobot $LEROBOT_VERSION, reused)"
fi

record() {  # record NAME EPISODES SEED [OPTIONS]: a mavp recording, reused when WORK holds it finished
  local out=$WORK/$1 episodes=$2 seed=$3
  shift 3
  if [ -f "$out/meta/mavp/record_config.json" ]; then echo "== $(basename "$out"): reused"; return; fi
  rm -rf "$out"
  echo "== recording $(basename "$out") ($episodes episode(s), seed $seed $*)"
  "$MAVP_PY" -m mavp.cli.main sim record --episodes "$episodes" --seed "$seed" --out "$out" "$@" \
    > "$out.record.log" 2>&1 || { tail -5 "$out.record.log"; echo "FAIL record: mavp sim record failed"; exit 1; }
}
record mavp_a 2 0                        # one episode per file (mavp's default)
record mavp_b 1 2 --pack-mb 100,200      # packed as LeRobot packs
export HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 HF_LEROBOT_HOME="$WORK/hf_lerobot_home"

fail=0
if [ "$CHECKS" = 1 ]; then
  # What LeRobot writes is made fresh every run.
  rm -rf "$WORK"/mavp_ab "$WORK"/lerobot_* "$WORK"/imported_* "$WORK"/mavp_train
  echo "== LeRobot $LEROBOT_VERSION reads, aggregates, trains on and writes datasets"
  "$SIDE/bin/python" "$ROOT/scripts/interop_lerobot.py" lerobot "$WORK" || fail=1
  echo "== mavp reads what LeRobot wrote"
  "$MAVP_PY" "$ROOT/scripts/interop_lerobot.py" mavp "$WORK" || fail=1
fi

if [ "$BENCH" = 1 ]; then
  B=${MAVP_INTEROP_BATCH:-8} T=${MAVP_INTEROP_THREADS:-1} S=${MAVP_INTEROP_STEPS:-30}
  rm -rf "$WORK"/mavp_train "$WORK"/bench_lerobot.json
  load=$(cut -d' ' -f1-3 /proc/loadavg)
  echo "== samples/s: LeRobot ACT, then mavp ACT (batch $B, $T thread(s), load average $load)"
  OMP_NUM_THREADS=$T "$SIDE/bin/python" "$ROOT/scripts/interop_lerobot.py" bench-lerobot "$WORK" \
    --steps "$S" --batch "$B" --threads "$T" > "$WORK/bench_lerobot.log" 2>&1 \
    || { tail -20 "$WORK/bench_lerobot.log"; echo "FAIL bench-lerobot"; fail=1; }
  if [ -f "$WORK/bench_lerobot.json" ]; then
    OMP_NUM_THREADS=$T "$MAVP_PY" "$ROOT/scripts/interop_lerobot.py" bench-mavp "$WORK" --steps "$S" \
      --batch "$B" --threads "$T" --out "$BENCH_OUT" --load "$load" || { echo "FAIL bench-mavp"; fail=1; }
  fi
fi
if [ "$fail" = 0 ]; then echo "interop: all checks passed"; else echo "interop: FAILED (see FAIL lines above)"; fi
exit "$fail"
