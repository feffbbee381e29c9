#!/usr/bin/env bash
# Build the release dataset (configs/data/cpu_real.yaml: anny bodies plus the real rigged
# characters of ../shared at 40 % of the samples) and retrain the three shipped networks from
# scratch, then export them into autorig/weights/. Every step resumes after a kill: re-run the
# script (the build skips finished shards, the trainers continue from last.pt).
# The weights shipped before it came from configs/data/cpu.yaml: DATA_CONFIG=configs/data/cpu.yaml.
#
#   bash scripts/train_release.sh [DATA_DIR] [RUNS_DIR]
#
# Environment knobs (defaults are the shipped weights' settings, see autorig/weights/README.md):
#   DATA_CONFIG  the data config (default configs/data/cpu_real.yaml)
#   LIMIT        characters of the data config to build (default: all)
#   JN_EPOCHS    JointNet epochs;  SK_EPOCHS SkinNet epochs;  RN_EPOCHS RotNet epochs
#   THREADS      torch threads per trainer
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-datasets/cpu_real}
DATA_CONFIG=${DATA_CONFIG:-configs/data/cpu_real.yaml}
RUNS=${2:-runs/release}
THREADS=${THREADS:-1}
LIMIT_ARG=()
[ -n "${LIMIT:-}" ] && LIMIT_ARG=(--limit "$LIMIT")

python scripts/build_dataset.py --config "$DATA_CONFIG" --out "$DATA" "${LIMIT_ARG[@]}"

resume() { [ -f "$1/last.pt" ] && echo --resume || true; }

# RotNet is cheap; JointNet and SkinNet share the two cores.
python scripts/train_rotnet.py --config configs/rotnet.yaml $(resume "$RUNS/rotnet") \
  data.root="$DATA" out_dir="$RUNS/rotnet" threads="$THREADS" train.epochs="${RN_EPOCHS:-400}" augment.noise_std=0.04
python scripts/train_jointnet.py --config configs/jointnet.yaml $(resume "$RUNS/jointnet") \
  data.root="$DATA" out_dir="$RUNS/jointnet" threads="$THREADS" train.epochs="${JN_EPOCHS:-3}" \
  train.val_every_steps=1000 train.val_max_batches=40 &
jn=$!
python scripts/train_skinnet.py --config configs/skinnet.yaml $(resume "$RUNS/skinnet") \
  data.root="$DATA" out_dir="$RUNS/skinnet" threads="$THREADS" train.epochs="${SK_EPOCHS:-2}" train.val_every_steps=400
wait "$jn"

# the decoder's few weights are chosen on the validation split (never the test split), on the mean
# of the anny and real characters' MPJPE (--samples poses of each kind)
python scripts/tune_decoder.py --checkpoint "$RUNS/jointnet/best.pt" "$RUNS/jointnet/last.pt" --data "$DATA" --samples 64 \
  --out "$RUNS/jointnet/tuned.pt"
python scripts/export_weights.py --jointnet "$RUNS/jointnet/tuned.pt" --rotnet "$RUNS/rotnet/best.pt" \
  --skinnet "$RUNS/skinnet/best.pt" --out autorig/weights
