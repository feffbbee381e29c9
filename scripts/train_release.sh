#!/usr/bin/env bash
# The recipe of the shipped weights, in sixteen stages; every step resumes after a kill (re-run the
# script: the builds skip finished shards, the trainers continue from last.pt).
#
#   1. base: configs/data/cpu.yaml (anny bodies), the three networks from scratch (the previous
#      release; its weights are that stage's export);
#   2. fine-tune: configs/data/cpu_real.yaml (anny + the rigged game characters of ../shared at
#      40 % of the samples, rest-like and frame-0 poses, game-asset augmentation), each network
#      starting from stage 1 (train.init_from), then the decoder tuned on the validation split
#      (the stage-1 network is a candidate too) and the export into autorig/weights/;
#   3. refine: on the same data, FacingNet from scratch (the facing the decoder names left and
#      right by), JointNet fine-tuned further from stage 2, the decoder tuned again with the
#      facing (stage 2's network a candidate), JointNet's own predictions on the training split,
#      RotNet fine-tuned on them (augment.predictions), and the export into autorig/weights/;
#   4. weld: JointNet fine-tuned further from stage 3 on cpu_real rebuilt with the welding
#      builder (stages 2-3 of the shipped weights saw game meshes decimated unwelded, legs
#      lost; a fresh build has the fix from the start), beside it SkinNet (from stage 2) and
#      FacingNet (from stage 3) fine-tuned on the same data, the decoder tuned again with the
#      joint-height prior with either FacingNet (stage 3's JointNet and FacingNet candidates), RotNet
#      fine-tuned from stage 3 on the chosen network's predictions, and the export.
#   5. cross: stage 4's JointNet kept; FacingNet fine-tuned further (from stage 4's), SkinNet
#      fine-tuned (from stage 4's) on bone distances measured from JointNet's own predicted
#      joints (scripts/predicted_features.py on stage 4's predictions), the decoder tuned again
#      with the limb-crossing cost against FacingNet's weight (tune_decoder.py --cross, with
#      stage 4's FacingNet and this stage's), RotNet fine-tuned from stage 4 on the chosen
#      decoder's predictions, and the export.
#   6. elbow: no training; stage 5's networks kept, the decoder tuned again: the elbow cue of
#      the side vote and centring the limb joints in their cross-sections, against the bone-length
#      prior's weight (tune_decoder.py --elbow; only the validation split is read), and the export.
#   7. descent: no training; stage 6's decoder moved one setting at a time while a move helps the
#      validation split as a whole and both halves of its characters (tune_decoder.py --descent),
#      and the export, with RotNet's test-time views (4 turns x mirror) written into rotnet.pt.
#
#   8. sides: JointNet with labelled sides (configs/jointnet.yaml profile cpu_sides: grids turned by whole
#      quarter turns to face +Z, one channel per joint and side, argmax), fine-tuned from the shipped
#      network on configs/data/cpu_all.yaml (all 186 rigged characters of ../shared and anny bodies),
#      beside it FacingNet fine-tuned on the same data (its facing picks the turn at inference). Trained to
#      convergence over several sessions: a session that ends mid-run commits each run's last.pt and
#      metrics.csv under training/ (scripts/training_state.sh save), and a new machine restores them
#      (restore, done here) and resumes. Then RotNet is fine-tuned on its predictions and the four networks
#      (the shipped SkinNet) exported to RUNS/sides/export; they ship (copied to autorig/weights) only where
#      the validation split says they beat the release before (docs/training.md).
#
#   9. sides_skin: SkinNet fine-tuned on stage 8's predicted joints, exported with stage 8's other
#      networks to RUNS/sides/export_skin (SIDES_RUNS=DIR names stage 8's runs folder). Run once: no gain
#      on validation, so stage 8's export (the kept SkinNet) ships (docs/releases/sides.md).
#
#  10. facing: a wider FacingNet (profile paper: width 16, hidden 256, at batch 16) trained from scratch for
#      30 epochs on configs/data/cpu_all.yaml, exported with stage 8's other networks to RUNS/facing/export.
#      Run within one session: its checkpoint with the optimiser state is over training/'s 10 MB.
#  11. jitter: JointNet fine-tuned 2 epochs from stage 8's with the training turn's facing jittered 30 degrees
#      (not 15), RotNet fine-tuned on its predictions read with stage 10's FacingNet, exported with that
#      FacingNet and the kept SkinNet to RUNS/jitter/export: the release before (docs/releases/jitter.md).
#  12. extra: 16 more poses of every real training character (configs/data/cpu_real_extra.yaml, train split
#      only, the same characters), FacingNet and JointNet fine-tuned from stages 10 and 11 on both training
#      sets, RotNet on that JointNet's predictions, JointNet one more epoch, exported with the kept SkinNet
#      to RUNS/extra/export.
#  13. more: a second draw of it (the same file, seed 2028), FacingNet and JointNet fine-tuned from stage 12's on all
#      three training sets, exported with stage 12's RotNet and the kept SkinNet to RUNS/more/export
#      (docs/releases/more.md).
#  14. draws_skin: SkinNet fine-tuned one epoch from the kept one on cpu_all and three draws of the real training
#      characters (a third draw at seed 2029), on the true joints' bone distances, exported with stage 13's
#      other networks (MORE_RUNS=DIR names stage 13's runs folder) to RUNS/draws_skin/export: the release
#      before (docs/releases/draws_skin.md).
#  15. refinenet: RefineNet (configs/refinenet.yaml: an offset for every decoded joint, from SDF patches around
#      it) trained from scratch on stage 14's JointNet's own predictions (read with its FacingNet) on the
#      training poses of 51 anny bodies of cpu_all and of the first draw of the real training characters,
#      chosen on its predictions on cpu_all's validation split, exported with stage 14's four networks to
#      RUNS/refinenet/export: the release before (DRAWS_SKIN_RUNS=DIR names stage 14's runs folder;
#      docs/releases/refinenet.md).
#  16. frontnet: FrontNet (configs/frontnet.yaml: is a decoded skeleton's labelled front the body's front, from
#      SDF patches around its joints) trained from scratch on the same JointNet's predictions as stage 15, and on
#      a third draw of the real training characters (seed 2029) with its own predictions, its side labels swapped
#      half of the time; exported with stage 15's five networks to RUNS/frontnet/export: the shipped weights
#      (REFINENET_RUNS=DIR names stage 15's runs folder; docs/releases/frontnet.md).
#  17. wide: JointNet at twice the width (configs/jointnet.yaml profile cpu_wide: 32 channels, labelled sides)
#      from scratch on cpu_all and the first and third draws of the real training characters, resumable
#      across sessions: its state is kept under training/ (scripts/training_state.sh save RUNS/wide at the
#      end of a session; restore, done here, on a new machine); exported beside stage 16's other five networks
#      to RUNS/wide/export (FRONTNET_RUNS=DIR names stage 16's runs folder; docs/releases/wide.md).
#
#   bash scripts/train_release.sh [DATA_ROOT] [RUNS_DIR]
#
# Environment knobs (defaults are the shipped weights' settings, see autorig/weights/README.md):
#   STAGES       which stages to run (default "base finetune refine weld cross elbow descent"; stages sides,
#                sides_skin, facing, jitter, extra, more, draws_skin, refinenet, frontnet and wide only when named); BASE_WEIGHTS=DIR with
#                STAGES=finetune starts stage 2 from DIR's jointnet.pt/rotnet.pt/skinnet.pt (e.g. the
#                release before); FT_RUNS=DIR with STAGES=refine names stage 2's runs folder, and
#                REFINE_RUNS, WELD_RUNS, CROSS_RUNS, ELBOW_RUNS those of stages 3-6 for the stages after them
#   LIMIT        characters of each data config to build (default: all)
#   THREADS      torch threads per trainer
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${1:-datasets}
RUNS=${2:-runs/release}
THREADS=${THREADS:-1}
STAGES=${STAGES:-base finetune refine weld cross elbow descent}
LIMIT_ARG=()
[ -n "${LIMIT:-}" ] && LIMIT_ARG=(--limit "$LIMIT")
resume() { [ -f "$1/last.pt" ] && echo --resume || true; }
# predictions RUN SPLIT [FACINGNET]: RUN/jointnet/tuned.pt's joints on SPLIT of $DATA read with the facing of
# FACINGNET (default RUN/facingnet/best.pt), in two halves side by side (one thread each), then assembled
# into RUN/pred_SPLIT.npz
predictions() {
  local fn=${3:-$1/facingnet/best.pt}
  for part in 0/2 1/2; do
    python scripts/predict_joints.py --checkpoint "$1/jointnet/tuned.pt" --facing "$fn" \
      --data "$DATA" --split "$2" --part "$part" --out "$1/pred_$2.npz" --threads 1 &
  done
  wait
  python scripts/predict_joints.py --checkpoint "$1/jointnet/tuned.pt" --facing "$fn" \
    --data "$DATA" --split "$2" --out "$1/pred_$2.npz"
}
# real_draw OUT [KEY=VALUE...]: a draw of poses of the real training characters, the training split of
# configs/data/cpu_real_extra.yaml (overrides such as its seed pick another draw); a no-op where built
real_draw() {
  local out=$1
  shift
  python scripts/build_dataset.py --config configs/data/cpu_real_extra.yaml --out "$out" --splits train "$@" \
    "${LIMIT_ARG[@]}"
}
# rotnet_on_predictions RUN FACINGNET ROTNET_INIT: JointNet's own errors on the training split of
# $DATA (RUN/jointnet/tuned.pt; plain forward pass: 8-view averaging would triple the time), then
# RotNet fine-tuned from ROTNET_INIT on them into RUN/rotnet
rotnet_on_predictions() {
  python scripts/predict_joints.py --checkpoint "$1/jointnet/tuned.pt" --facing "$2" \
    --data "$DATA" --split train --no-tta --out "$1/pred_train.npz" --threads "$THREADS"
  python scripts/train_rotnet.py --config configs/rotnet.yaml $(resume "$1/rotnet") \
    data.root="$DATA" out_dir="$1/rotnet" threads="$THREADS" train.epochs=60 \
    train.init_from="$3" augment.noise_std=0.04 augment.predictions="$1/pred_train.npz"
}

# decoder_stage CHECKPOINT RUN FLAG [EXPORT_ARGS...]: a stage without training (6 and 7). The
# validation split of $DATA (all it reads; a no-op where the earlier stages built the folder),
# the decoder of CHECKPOINT tuned again with tune_decoder.py FLAG into RUN/jointnet/tuned.pt, and
# the export beside stage 5's RotNet, SkinNet and the FacingNet it shipped
decoder_stage() {
  local ck="$1" run="$2" flag="$3"
  shift 3
  local r5=${CROSS_RUNS:-$RUNS/cross}
  local fn5
  fn5=$(cat "$r5/facing_chosen.txt")
  mkdir -p "$run/jointnet"
  python scripts/build_dataset.py --config configs/data/cpu_real.yaml --out "$DATA" --splits val "${LIMIT_ARG[@]}"
  python scripts/tune_decoder.py --checkpoint "$ck" --facing "$fn5" "$flag" --tta off \
    --data "$DATA" --samples 300 --out "$run/jointnet/tuned.pt" | tee "$run/tune.log"
  python scripts/export_weights.py --jointnet "$run/jointnet/tuned.pt" --rotnet "$r5/rotnet/best.pt" \
    --skinnet "$r5/skinnet/best.pt" --facingnet "$fn5" "$@" --out autorig/weights
}

# choose_tuned RUN A FACINGNET_A B FACINGNET_B: of the two decoder tunings RUN/tune_{A,B}.log (one
# per FacingNet), the lower validation MPJPE (A on a tie) becomes RUN/jointnet/tuned.pt, and its
# FacingNet is $FN and RUN/facing_chosen.txt
choose_tuned() {
  best_of() { sed -n 's/^chose .*: \([0-9.]*\) (mean over.*/\1/p' "$1"; }
  if python -c "import sys; sys.exit(0 if float('$(best_of "$1/tune_$2.log")') <= float('$(best_of "$1/tune_$4.log")') else 1)"; then
    cp "$1/jointnet/tuned_$2.pt" "$1/jointnet/tuned.pt"; FN="$3"
  else
    cp "$1/jointnet/tuned_$4.pt" "$1/jointnet/tuned.pt"; FN="$5"
  fi
  echo "$FN" > "$1/facing_chosen.txt"
}

if [[ " $STAGES " == *" base "* ]]; then
  DATA="$ROOT/cpu"
  python scripts/build_dataset.py --config configs/data/cpu.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  python scripts/train_rotnet.py --config configs/rotnet.yaml $(resume "$RUNS/base/rotnet") \
    data.root="$DATA" out_dir="$RUNS/base/rotnet" threads="$THREADS" train.epochs=400 augment.noise_std=0.04
  # JointNet and SkinNet share the two cores.
  python scripts/train_jointnet.py --config configs/jointnet.yaml $(resume "$RUNS/base/jointnet") \
    data.root="$DATA" out_dir="$RUNS/base/jointnet" threads="$THREADS" train.epochs=3 \
    train.val_every_steps=1000 train.val_max_batches=40 &
  jn=$!
  python scripts/train_skinnet.py --config configs/skinnet.yaml $(resume "$RUNS/base/skinnet") \
    data.root="$DATA" out_dir="$RUNS/base/skinnet" threads="$THREADS" train.epochs=2 train.val_every_steps=400
  wait "$jn"
  python scripts/tune_decoder.py --checkpoint "$RUNS/base/jointnet/best.pt" "$RUNS/base/jointnet/last.pt" \
    --data "$DATA" --samples 64 --out "$RUNS/base/jointnet/tuned.pt"
  python scripts/export_weights.py --jointnet "$RUNS/base/jointnet/tuned.pt" --rotnet "$RUNS/base/rotnet/best.pt" \
    --skinnet "$RUNS/base/skinnet/best.pt" --out "$RUNS/base/export"
fi

if [[ " $STAGES " == *" finetune "* ]]; then
  BASE=${BASE_WEIGHTS:-$RUNS/base/export}
  DATA="$ROOT/cpu_real"
  python scripts/build_dataset.py --config configs/data/cpu_real.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  python scripts/train_jointnet.py --config configs/jointnet.yaml $(resume "$RUNS/ft/jointnet") \
    data.root="$DATA" out_dir="$RUNS/ft/jointnet" threads="$THREADS" train.epochs=2 train.lr=1.0e-3 \
    train.init_from="$BASE/jointnet.pt" train.val_every_steps=500 train.val_max_batches=40 &
  jn=$!
  python scripts/train_skinnet.py --config configs/skinnet.yaml $(resume "$RUNS/ft/skinnet") \
    data.root="$DATA" out_dir="$RUNS/ft/skinnet" threads="$THREADS" train.epochs=1 train.lr=1.5e-3 \
    train.init_from="$BASE/skinnet.pt" train.val_every_steps=500
  python scripts/train_rotnet.py --config configs/rotnet.yaml $(resume "$RUNS/ft/rotnet") \
    data.root="$DATA" out_dir="$RUNS/ft/rotnet" threads="$THREADS" train.epochs=100 \
    train.init_from="$BASE/rotnet.pt" augment.noise_std=0.04
  wait "$jn"
  # the decoder's few weights (and the checkpoint: the base network is a candidate) are chosen on
  # the validation split, never the test split, on the mean of the anny and real MPJPE
  python scripts/tune_decoder.py --checkpoint "$RUNS/ft/jointnet/best.pt" "$RUNS/ft/jointnet/last.pt" \
    "$BASE/jointnet.pt" --data "$DATA" --samples 32 --out "$RUNS/ft/jointnet/tuned.pt"
  python scripts/export_weights.py --jointnet "$RUNS/ft/jointnet/tuned.pt" --rotnet "$RUNS/ft/rotnet/best.pt" \
    --skinnet "$RUNS/ft/skinnet/best.pt" --out autorig/weights
fi

if [[ " $STAGES " == *" refine "* ]]; then
  FT=${FT_RUNS:-$RUNS/ft}
  DATA="$ROOT/cpu_real"
  R3="$RUNS/refine"
  python scripts/build_dataset.py --config configs/data/cpu_real.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  python scripts/train_facingnet.py --config configs/facingnet.yaml $(resume "$R3/facingnet") \
    data.root="$DATA" out_dir="$R3/facingnet" threads="$THREADS" &
  fn=$!
  python scripts/train_jointnet.py --config configs/jointnet.yaml $(resume "$R3/jointnet") \
    data.root="$DATA" out_dir="$R3/jointnet" threads="$THREADS" train.epochs=2 train.lr=7.0e-4 \
    train.init_from="$FT/jointnet/tuned.pt" train.val_every_steps=1000 train.val_max_batches=40
  wait "$fn"
  python scripts/tune_decoder.py --checkpoint "$R3/jointnet/best.pt" "$R3/jointnet/last.pt" \
    "$FT/jointnet/tuned.pt" --facing "$R3/facingnet/best.pt" --data "$DATA" --samples 64 \
    --out "$R3/jointnet/tuned.pt"
  rotnet_on_predictions "$R3" "$R3/facingnet/best.pt" "$FT/rotnet/best.pt"
  python scripts/export_weights.py --jointnet "$R3/jointnet/tuned.pt" --rotnet "$R3/rotnet/best.pt" \
    --skinnet "$FT/skinnet/best.pt" --facingnet "$R3/facingnet/best.pt" --out autorig/weights
fi

if [[ " $STAGES " == *" weld "* ]]; then
  FT=${FT_RUNS:-$RUNS/ft}
  R3=${REFINE_RUNS:-$RUNS/refine}
  R4="$RUNS/weld"
  DATA="$ROOT/cpu_real"
  # a folder built before the welding builder: the build rebuilds its rig_* shards (their
  # summaries lack the builder version); anny shards are unchanged by the fix and kept
  python scripts/build_dataset.py --config configs/data/cpu_real.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  ( python scripts/train_skinnet.py --config configs/skinnet.yaml $(resume "$R4/skinnet") \
      data.root="$DATA" out_dir="$R4/skinnet" threads="$THREADS" train.epochs=2 train.lr=1.5e-3 \
      train.init_from="$FT/skinnet/best.pt" train.val_every_steps=500
    python scripts/train_facingnet.py --config configs/facingnet.yaml $(resume "$R4/facingnet") \
      data.root="$DATA" out_dir="$R4/facingnet" threads="$THREADS" train.epochs=4 train.lr=5.0e-4 \
      train.init_from="$R3/facingnet/best.pt" train.val_every_steps=250 ) &
  sk=$!
  python scripts/train_jointnet.py --config configs/jointnet.yaml $(resume "$R4/jointnet") \
    data.root="$DATA" out_dir="$R4/jointnet" threads="$THREADS" train.epochs=4 train.lr=7.0e-4 \
    train.init_from="$R3/jointnet/tuned.pt" train.val_every_steps=1000 train.val_max_batches=40
  wait "$sk"
  # the decoder is tuned with each FacingNet (stage 3's and this stage's); the lower validation
  # MPJPE picks the JointNet checkpoint, its decoder and the FacingNet shipped beside it
  for fn in refine weld; do
    FNCK="$R3/facingnet/best.pt"; [ "$fn" = weld ] && FNCK="$R4/facingnet/best.pt"
    python scripts/tune_decoder.py --checkpoint "$R4/jointnet/best.pt" "$R4/jointnet/last.pt" \
      "$R3/jointnet/tuned.pt" --facing "$FNCK" --height --tta off --data "$DATA" \
      --samples 64 --out "$R4/jointnet/tuned_$fn.pt" | tee "$R4/tune_$fn.log"
  done
  choose_tuned "$R4" refine "$R3/facingnet/best.pt" weld "$R4/facingnet/best.pt"
  rotnet_on_predictions "$R4" "$FN" "$R3/rotnet/best.pt"
  python scripts/export_weights.py --jointnet "$R4/jointnet/tuned.pt" --rotnet "$R4/rotnet/best.pt" \
    --skinnet "$R4/skinnet/best.pt" --facingnet "$FN" --out autorig/weights
fi

if [[ " $STAGES " == *" cross "* ]]; then
  R3=${REFINE_RUNS:-$RUNS/refine}
  R4=${WELD_RUNS:-$RUNS/weld}
  R5="$RUNS/cross"
  DATA="$ROOT/cpu_real"
  FN4=$(cat "$R4/facing_chosen.txt")            # the FacingNet stage 4 shipped
  python scripts/build_dataset.py --config configs/data/cpu_real.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  # SkinNet's inputs from stage 4's own predictions (train: the file RotNet learned from; val:
  # the same network and decoder), so that it learns from the joints it will be given
  python scripts/predict_joints.py --checkpoint "$R4/jointnet/tuned.pt" --facing "$FN4" \
    --data "$DATA" --split val --no-tta --out "$R5/pred_val.npz" --threads "$THREADS"
  for split in train val; do
    PRED="$R4/pred_train.npz"; [ "$split" = val ] && PRED="$R5/pred_val.npz"
    python scripts/predicted_features.py --predictions "$PRED" --data "$DATA" --split "$split" \
      --out "$R5/features_$split"
  done
  python scripts/train_facingnet.py --config configs/facingnet.yaml $(resume "$R5/facingnet") \
    data.root="$DATA" out_dir="$R5/facingnet" threads="$THREADS" train.epochs=6 train.lr=3.0e-4 \
    train.init_from="$R4/facingnet/best.pt" train.val_every_steps=250 &
  fn=$!
  python scripts/train_skinnet.py --config configs/skinnet.yaml $(resume "$R5/skinnet") \
    data.root="$DATA" out_dir="$R5/skinnet" threads="$THREADS" train.epochs=2 train.lr=1.5e-3 \
    train.init_from="$R4/skinnet/best.pt" train.val_every_steps=500 \
    augment.predicted_features="$R5/features_train" augment.prediction_prob=0.5 \
    augment.val_predicted_features="$R5/features_val" train.best_metric=valpf/kind_mean/l1
  wait "$fn"
  # the decoder (w_cross against w_facenet) on all validation poses, with either FacingNet;
  # the lower mean of the kinds' MPJPE picks the decoder and the FacingNet shipped beside it
  for fn in weld cross; do
    FNCK="$FN4"; [ "$fn" = cross ] && FNCK="$R5/facingnet/best.pt"
    python scripts/tune_decoder.py --checkpoint "$R4/jointnet/tuned.pt" --facing "$FNCK" --cross --tta off \
      --data "$DATA" --samples 300 --out "$R5/jointnet/tuned_$fn.pt" | tee "$R5/tune_$fn.log"
  done
  choose_tuned "$R5" weld "$FN4" cross "$R5/facingnet/best.pt"
  rotnet_on_predictions "$R5" "$FN" "$R4/rotnet/best.pt"
  python scripts/export_weights.py --jointnet "$R5/jointnet/tuned.pt" --rotnet "$R5/rotnet/best.pt" \
    --skinnet "$R5/skinnet/best.pt" --facingnet "$FN" --out autorig/weights
fi

if [[ " $STAGES " == *" elbow "* ]]; then
  DATA="$ROOT/cpu_real"
  decoder_stage "${CROSS_RUNS:-$RUNS/cross}/jointnet/tuned.pt" "${ELBOW_RUNS:-$RUNS/elbow}" --elbow
fi

if [[ " $STAGES " == *" descent "* ]]; then
  DATA="$ROOT/cpu_real"
  # stage 5's RotNet was trained before configs/rotnet.yaml had its test-time views
  decoder_stage "${ELBOW_RUNS:-$RUNS/elbow}/jointnet/tuned.pt" "$RUNS/descent" --descent --rotnet-views 4
fi

if [[ " $STAGES " == *" sides "* ]]; then
  R8="$RUNS/sides"
  DATA="$ROOT/cpu_all"
  # the network it starts from: the shipped release's, copied once so the run records what it began with
  mkdir -p "$R8/init"
  [ -f "$R8/init/jointnet.pt" ] || cp "${PREV_WEIGHTS:-autorig/weights}/jointnet.pt" "$R8/init/jointnet.pt"
  [ -f "$R8/init/facingnet.pt" ] || cp "${PREV_WEIGHTS:-autorig/weights}/facingnet.pt" "$R8/init/facingnet.pt"
  bash scripts/training_state.sh restore "$R8"
  python scripts/build_dataset.py --config configs/data/cpu_all.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  python scripts/train_facingnet.py --config configs/facingnet.yaml $(resume "$R8/facingnet") \
    data.root="$DATA" out_dir="$R8/facingnet" threads="$THREADS" train.epochs=6 train.lr=3.0e-4 \
    train.init_from="$R8/init/facingnet.pt" train.val_every_steps=500 &
  fn=$!
  # 6 epochs, not the profile's 12: the validation curve was flat at the peak learning rate from 0.25 to
  # 0.94 CPU-hours, so the cosine decay was brought forward (to 8 epochs at step 6,000, to 6 at step 7,000;
  # a run from scratch with this line decays over 6 from the start)
  python scripts/train_jointnet.py --config configs/jointnet.yaml $(resume "$R8/jointnet") profile=cpu_sides \
    data.root="$DATA" out_dir="$R8/jointnet" threads="$THREADS" train.init_from="$R8/init/jointnet.pt" train.epochs=6 \
    train.val_every_steps=500 train.val_max_batches=80 train.best_metric=val/kind_mean/mpjpe
  wait "$fn"
  # the JointNet the trainer chose on validation (its decoder is the profile's argmax: nothing to tune),
  # and FacingNet's best, whose facing turns the grid at inference
  [ -f "$R8/jointnet/tuned.pt" ] || cp "$R8/jointnet/best.pt" "$R8/jointnet/tuned.pt"
  FN="$R8/facingnet/best.pt"
  for net in rotnet skinnet; do
    [ -f "$R8/init/$net.pt" ] || cp "${PREV_WEIGHTS:-autorig/weights}/$net.pt" "$R8/init/$net.pt"
  done
  # its own predictions on the training split (read as the pipeline reads: FacingNet's turn and the
  # mirrored view), two halves in parallel on the two cores, then assembled; RotNet fine-tuned from the
  # shipped one with those joints among its inputs; exported beside the shipped SkinNet
  predictions "$R8" train
  python scripts/train_rotnet.py --config configs/rotnet.yaml $(resume "$R8/rotnet") \
    data.root="$DATA" out_dir="$R8/rotnet" threads="$THREADS" train.epochs=60 \
    train.init_from="$R8/init/rotnet.pt" augment.noise_std=0.04 augment.predictions="$R8/pred_train.npz"
  python scripts/export_weights.py --jointnet "$R8/jointnet/tuned.pt" --rotnet "$R8/rotnet/best.pt" \
    --skinnet "$R8/init/skinnet.pt" --facingnet "$FN" --rotnet-views 4 --out "$R8/export"
fi

if [[ " $STAGES " == *" sides_skin "* ]]; then
  # 9. SkinNet fine-tuned on stage sides' predicted joints (bone distances of the predicted skeleton half of
  #    the time, ground-truth targets; validation on the predicted joints too), exported with stage sides'
  #    other three networks
  R8=${SIDES_RUNS:-$RUNS/sides}
  DATA="$ROOT/cpu_all"
  FN="$R8/facingnet/best.pt"
  predictions "$R8" val
  for split in train val; do
    for part in 0/2 1/2; do
      python scripts/predicted_features.py --predictions "$R8/pred_$split.npz" --data "$DATA" --split "$split" \
        --part "$part" --out "$R8/features_$split" &
    done
    wait
  done
  python scripts/train_skinnet.py --config configs/skinnet.yaml $(resume "$R8/skinnet") \
    data.root="$DATA" out_dir="$R8/skinnet" threads="$THREADS" train.epochs=2 train.lr=1.5e-3 \
    train.init_from="$R8/init/skinnet.pt" train.val_every_steps=500 \
    augment.predicted_features="$R8/features_train" augment.prediction_prob=0.5 \
    augment.val_predicted_features="$R8/features_val" train.best_metric=valpf/kind_mean/l1
  python scripts/export_weights.py --jointnet "$R8/jointnet/tuned.pt" --rotnet "$R8/rotnet/best.pt" \
    --skinnet "$R8/skinnet/best.pt" --facingnet "$FN" --rotnet-views 4 --out "$R8/export_skin"
fi

if [[ " $STAGES " == *" facing "* ]]; then
  # 10. a wider FacingNet from scratch on stage sides' data, exported with stage sides' other networks
  R8=${SIDES_RUNS:-$RUNS/sides}
  R10="$RUNS/facing"
  DATA="$ROOT/cpu_all"
  python scripts/build_dataset.py --config configs/data/cpu_all.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  python scripts/train_facingnet.py --config configs/facingnet.yaml $(resume "$R10/facingnet") profile=paper \
    data.root="$DATA" out_dir="$R10/facingnet" threads="$THREADS" train.batch_size=16 train.epochs=30 \
    train.val_every_steps=500
  python scripts/export_weights.py --jointnet "$R8/jointnet/tuned.pt" --rotnet "$R8/rotnet/best.pt" \
    --skinnet "$R8/init/skinnet.pt" --facingnet "$R10/facingnet/best.pt" --rotnet-views 4 --out "$R10/export"
fi

if [[ " $STAGES " == *" jitter "* ]]; then
  # 11. JointNet fine-tuned from stage sides' with the facing that picks each training grid's quarter turn
  #     jittered twice as much (30 degrees std, not 15), so that a FacingNet error past 45 degrees (a quarter
  #     turn off) is seen in training; its predictions on the training split read with stage facing's
  #     FacingNet, RotNet fine-tuned from stage sides' on them, exported with that FacingNet and the kept SkinNet
  R8=${SIDES_RUNS:-$RUNS/sides}
  R11="$RUNS/jitter"
  DATA="$ROOT/cpu_all"
  FN=${FACING_CK:-$RUNS/facing/facingnet/best.pt}
  python scripts/build_dataset.py --config configs/data/cpu_all.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  python scripts/train_jointnet.py --config configs/jointnet.yaml $(resume "$R11/jointnet") profile=cpu_sides \
    data.root="$DATA" out_dir="$R11/jointnet" threads="$THREADS" train.init_from="$R8/jointnet/tuned.pt" \
    augment.facing_noise_deg=30.0 train.lr=3.0e-4 train.epochs=2 train.val_every_steps=500 \
    train.val_max_batches=80 train.best_metric=val/kind_mean/mpjpe
  # the last step, not the trainer's best: its validation reads the true facing, which the jitter is not for
  [ -f "$R11/jointnet/tuned.pt" ] || cp "$R11/jointnet/last.pt" "$R11/jointnet/tuned.pt"
  predictions "$R11" train "$FN"
  python scripts/train_rotnet.py --config configs/rotnet.yaml $(resume "$R11/rotnet") \
    data.root="$DATA" out_dir="$R11/rotnet" threads="$THREADS" train.epochs=60 \
    train.init_from="$R8/rotnet/best.pt" augment.noise_std=0.04 augment.predictions="$R11/pred_train.npz"
  python scripts/export_weights.py --jointnet "$R11/jointnet/tuned.pt" --rotnet "$R11/rotnet/best.pt" \
    --skinnet "$R8/init/skinnet.pt" --facingnet "$FN" --rotnet-views 4 --out "$R11/export"
fi

if [[ " $STAGES " == *" extra "* ]]; then
  # 12. more real training samples: 16 more poses of every real training character (cpu_real_extra.yaml,
  #     its train split only, the same characters), FacingNet fine-tuned 6 epochs from stage facing's best and
  #     JointNet 2 epochs from stage jitter's on cpu_all's training split plus those, RotNet on the first
  #     epoch's predictions; exported with the kept SkinNet to RUNS/extra/export (docs/releases/more.md)
  R8=${SIDES_RUNS:-$RUNS/sides}
  R10="$RUNS/facing"
  R11="$RUNS/jitter"
  R12="$RUNS/extra"
  DATA="$ROOT/cpu_all"
  EXTRA="$ROOT/cpu_real_extra"
  python scripts/build_dataset.py --config configs/data/cpu_all.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  real_draw "$EXTRA"
  python scripts/train_facingnet.py --config configs/facingnet.yaml $(resume "$R12/facingnet") profile=paper \
    data.root="$DATA" data.extra_train_roots="[$EXTRA]" out_dir="$R12/facingnet" threads="$THREADS" \
    train.batch_size=16 train.epochs=6 train.lr=3.0e-4 train.val_every_steps=400 \
    train.init_from="$R10/facingnet/best.pt"
  python scripts/train_jointnet.py --config configs/jointnet.yaml $(resume "$R12/jointnet") profile=cpu_sides \
    data.root="$DATA" data.extra_train_roots="[$EXTRA]" out_dir="$R12/jointnet" threads="$THREADS" \
    train.init_from="$R11/jointnet/tuned.pt" augment.facing_noise_deg=30.0 train.lr=2.0e-4 train.epochs=1 \
    train.val_every_steps=1000 train.val_max_batches=80 train.best_metric=val/kind_mean/mpjpe
  # the last steps: FacingNet's 400-pose validation is too coarse to pick a checkpoint by, and JointNet's
  # reads the true facing
  [ -f "$R12/jointnet/tuned.pt" ] || cp "$R12/jointnet/last.pt" "$R12/jointnet/tuned.pt"
  # RotNet fine-tuned from stage jitter's on this JointNet's predictions (read with the new FacingNet)
  predictions "$R12" train "$R12/facingnet/last.pt"
  python scripts/train_rotnet.py --config configs/rotnet.yaml $(resume "$R12/rotnet") \
    data.root="$DATA" out_dir="$R12/rotnet" threads="$THREADS" train.epochs=60 \
    train.init_from="$R11/rotnet/best.pt" augment.noise_std=0.04 augment.predictions="$R12/pred_train.npz"
  # one more JointNet epoch at half the learning rate (validation MPJPE was still falling at the end of
  # the first); the RotNet above learnt from the first epoch's predictions
  python scripts/train_jointnet.py --config configs/jointnet.yaml $(resume "$R12/jointnet2") profile=cpu_sides \
    data.root="$DATA" data.extra_train_roots="[$EXTRA]" out_dir="$R12/jointnet2" threads="$THREADS" \
    train.init_from="$R12/jointnet/tuned.pt" augment.facing_noise_deg=30.0 train.lr=1.0e-4 train.epochs=1 \
    train.val_every_steps=1000 train.val_max_batches=80 train.best_metric=val/kind_mean/mpjpe
  [ -f "$R12/jointnet2/tuned.pt" ] || cp "$R12/jointnet2/last.pt" "$R12/jointnet2/tuned.pt"
  python scripts/export_weights.py --jointnet "$R12/jointnet2/tuned.pt" --rotnet "$R12/rotnet/best.pt" \
    --skinnet "$R8/init/skinnet.pt" --facingnet "$R12/facingnet/last.pt" --rotnet-views 4 --out "$R12/export"
fi

if [[ " $STAGES " == *" more "* ]]; then
  # 13. more: a second draw of the real training characters (cpu_real_extra.yaml with seed 2028: 16 more
  #     poses each, other poses, yaw and augmentation), FacingNet and JointNet fine-tuned from stage extra's
  #     on cpu_all's training split plus both draws; exported with stage extra's RotNet (its fine-tune on
  #     predictions changed no validation figure by more than 0.0004) and the kept SkinNet
  R8=${SIDES_RUNS:-$RUNS/sides}
  R12="$RUNS/extra"
  R13="$RUNS/more"
  DATA="$ROOT/cpu_all"
  EXTRA="$ROOT/cpu_real_extra"
  EXTRA2="$ROOT/cpu_real_extra2"
  python scripts/build_dataset.py --config configs/data/cpu_all.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  real_draw "$EXTRA"
  real_draw "$EXTRA2" seed=2028 name=cpu_real_extra2
  python scripts/train_facingnet.py --config configs/facingnet.yaml $(resume "$R13/facingnet") profile=paper \
    data.root="$DATA" data.extra_train_roots="[$EXTRA,$EXTRA2]" out_dir="$R13/facingnet" threads="$THREADS" \
    train.batch_size=16 train.epochs=4 train.lr=2.0e-4 train.val_every_steps=400 \
    train.init_from="$R12/facingnet/last.pt"
  python scripts/train_jointnet.py --config configs/jointnet.yaml $(resume "$R13/jointnet") profile=cpu_sides \
    data.root="$DATA" data.extra_train_roots="[$EXTRA,$EXTRA2]" out_dir="$R13/jointnet" threads="$THREADS" \
    train.init_from="$R12/jointnet2/tuned.pt" augment.facing_noise_deg=30.0 train.lr=1.5e-4 train.epochs=1 \
    train.val_every_steps=1000 train.val_max_batches=80 train.best_metric=val/kind_mean/mpjpe
  [ -f "$R13/jointnet/tuned.pt" ] || cp "$R13/jointnet/last.pt" "$R13/jointnet/tuned.pt"
  python scripts/export_weights.py --jointnet "$R13/jointnet/tuned.pt" --rotnet "$R12/rotnet/best.pt" \
    --skinnet "$R8/init/skinnet.pt" --facingnet "$R13/facingnet/last.pt" --rotnet-views 4 --out "$R13/export"
fi

if [[ " $STAGES " == *" draws_skin "* ]]; then
  # 14. draws_skin: SkinNet fine-tuned one epoch from the kept one (stage cross's, RUN/sides/init) on cpu_all's
  #     training split plus three draws of the real training characters (cpu_real_extra.yaml at seeds 2027,
  #     2028, 2029), on the true joints' bone distances; exported with stage more's other networks. (Half of
  #     cpu_all's samples from stage sides_skin's predicted-joint features instead: the same unposed error as
  #     the kept SkinNet on validation, so not used; docs/releases/draws_skin.md.)
  R8=${SIDES_RUNS:-$RUNS/sides}
  R13=${MORE_RUNS:-$RUNS/more}
  R14="$RUNS/draws_skin"
  DATA="$ROOT/cpu_all"
  EXTRA="$ROOT/cpu_real_extra"
  EXTRA2="$ROOT/cpu_real_extra2"
  EXTRA3="$ROOT/cpu_real_extra3"
  python scripts/build_dataset.py --config configs/data/cpu_all.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  real_draw "$EXTRA"
  real_draw "$EXTRA2" seed=2028 name=cpu_real_extra2
  real_draw "$EXTRA3" seed=2029 name=cpu_real_extra3
  python scripts/train_skinnet.py --config configs/skinnet.yaml $(resume "$R14/skinnet") \
    data.root="$DATA" data.extra_train_roots="[$EXTRA,$EXTRA2,$EXTRA3]" out_dir="$R14/skinnet" threads="$THREADS" \
    train.epochs=1 train.lr=1.5e-3 train.init_from="$R8/init/skinnet.pt" train.val_every_steps=500
  python scripts/export_weights.py --jointnet "$R13/export/jointnet.pt" --rotnet "$R13/export/rotnet.pt" \
    --skinnet "$R14/skinnet/best.pt" --facingnet "$R13/export/facingnet.pt" --out "$R14/export"
fi

if [[ " $STAGES " == *" refinenet "* ]]; then
  # 15. refinenet: the shipped JointNet's decoded joints (stage 14's export, read with its FacingNet as the
  #     pipeline reads them, one pass per pose) on the training poses of cpu_all's first 60 planned
  #     characters (51 anny bodies: the same shards as cpu_all's, --limit 60) and of the first real draw, and
  #     on cpu_all's validation split; then RefineNet from scratch on them, exported beside stage 14's networks
  R14=${DRAWS_SKIN_RUNS:-$RUNS/draws_skin}
  R15="$RUNS/refinenet"
  DATA="$ROOT/cpu_all"
  EXTRA="$ROOT/cpu_real_extra"
  ANNY="$ROOT/cpu_all_first60"
  python scripts/build_dataset.py --config configs/data/cpu_all.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  python scripts/build_dataset.py --config configs/data/cpu_all.yaml --out "$ANNY" --splits train --limit 60
  real_draw "$EXTRA"
  mkdir -p "$R15"
  for job in "train_anny:$ANNY:train" "train_real:$EXTRA:train" "val:$DATA:val"; do
    IFS=: read -r name root split <<< "$job"
    for part in 0/2 1/2; do
      python scripts/predict_joints.py --checkpoint "$R14/export/jointnet.pt" --facing "$R14/export/facingnet.pt" \
        --data "$root" --split "$split" --part "$part" --out "$R15/pred_$name.npz" --threads 1 &
    done
    wait
    python scripts/predict_joints.py --checkpoint "$R14/export/jointnet.pt" --facing "$R14/export/facingnet.pt" \
      --data "$root" --split "$split" --out "$R15/pred_$name.npz"
  done
  python scripts/train_refinenet.py --config configs/refinenet.yaml $(resume "$R15/refinenet") \
    data.root="$ANNY" data.extra_train_roots="[$EXTRA]" data.val_root="$DATA" \
    data.val_predictions="$R15/pred_val.npz" augment.predictions="[$R15/pred_train_anny.npz,$R15/pred_train_real.npz]" \
    augment.predicted_roots="[$ANNY,$EXTRA]" out_dir="$R15/refinenet" threads="$THREADS"
  python scripts/export_weights.py --jointnet "$R14/export/jointnet.pt" --rotnet "$R14/export/rotnet.pt" \
    --skinnet "$R14/export/skinnet.pt" --facingnet "$R14/export/facingnet.pt" \
    --refinenet "$R15/refinenet/best.pt" --out "$R15/export"
fi

if [[ " $STAGES " == *" frontnet "* ]]; then
  # 16. frontnet: stage 15's training predictions (the anny bodies and the first real draw) and validation
  #     predictions, plus the third real draw and its predictions by the same JointNet; FrontNet from scratch,
  #     exported beside stage 15's five networks
  R15=${REFINENET_RUNS:-$RUNS/refinenet}
  R16="$RUNS/frontnet"
  DATA="$ROOT/cpu_all"
  EXTRA="$ROOT/cpu_real_extra"
  EXTRA3="$ROOT/cpu_real_extra3"
  ANNY="$ROOT/cpu_all_first60"
  real_draw "$EXTRA3" seed=2029 name=cpu_real_extra3
  mkdir -p "$R16"
  for part in 0/2 1/2; do
    python scripts/predict_joints.py --checkpoint "$R15/export/jointnet.pt" --facing "$R15/export/facingnet.pt" \
      --data "$EXTRA3" --split train --part "$part" --out "$R16/pred_train_real3.npz" --threads 1 &
  done
  wait
  python scripts/predict_joints.py --checkpoint "$R15/export/jointnet.pt" --facing "$R15/export/facingnet.pt" \
    --data "$EXTRA3" --split train --out "$R16/pred_train_real3.npz"
  python scripts/train_frontnet.py --config configs/frontnet.yaml $(resume "$R16/frontnet") \
    data.root="$ANNY" data.extra_train_roots="[$EXTRA,$EXTRA3]" data.val_root="$DATA" \
    data.val_predictions="$R15/pred_val.npz" \
    augment.predictions="[$R15/pred_train_anny.npz,$R15/pred_train_real.npz,$R16/pred_train_real3.npz]" \
    augment.predicted_roots="[$ANNY,$EXTRA,$EXTRA3]" out_dir="$R16/frontnet" threads="$THREADS"
  python scripts/export_weights.py --jointnet "$R15/export/jointnet.pt" --rotnet "$R15/export/rotnet.pt" \
    --skinnet "$R15/export/skinnet.pt" --facingnet "$R15/export/facingnet.pt" \
    --refinenet "$R15/export/refinenet.pt" --frontnet "$R16/frontnet/best.pt" --out "$R16/export"
fi

if [[ " $STAGES " == *" wide "* ]]; then
  # 17. wide: the 32-channel JointNet from scratch, then continued; each trainer keeps its best checkpoint by
  #     the kinds' mean validation MPJPE (160 poses read in the true facing), and the second's is exported
  #     with stage 16's others
  R16=${FRONTNET_RUNS:-$RUNS/frontnet}
  R17="$RUNS/wide"
  DATA="$ROOT/cpu_all"
  EXTRA="$ROOT/cpu_real_extra"
  EXTRA3="$ROOT/cpu_real_extra3"
  python scripts/build_dataset.py --config configs/data/cpu_all.yaml --out "$DATA" "${LIMIT_ARG[@]}"
  real_draw "$EXTRA"
  real_draw "$EXTRA3" seed=2029 name=cpu_real_extra3
  bash scripts/training_state.sh restore "$R17"
  python scripts/train_jointnet.py --config configs/jointnet.yaml $(resume "$R17/jointnet") profile=cpu_wide \
    data.root="$DATA" data.extra_train_roots="[$EXTRA,$EXTRA3]" out_dir="$R17/jointnet" threads="$THREADS"
  # the first run (training/ holds it finished) saw 52 of cpu_all's anny shards, all its machine had
  # (docs/releases/wide.md); the second continues from its best on the full split, at a lower learning
  # rate, with a new schedule
  python scripts/train_jointnet.py --config configs/jointnet.yaml $(resume "$R17/jointnet2") profile=cpu_wide \
    data.root="$DATA" data.extra_train_roots="[$EXTRA,$EXTRA3]" out_dir="$R17/jointnet2" threads="$THREADS" \
    train.init_from="$R17/jointnet/best.pt" train.lr=3.0e-4 train.epochs=3
  python scripts/export_weights.py --jointnet "$R17/jointnet2/best.pt" --rotnet "$R16/export/rotnet.pt" \
    --skinnet "$R16/export/skinnet.pt" --facingnet "$R16/export/facingnet.pt" \
    --refinenet "$R16/export/refinenet.pt" --frontnet "$R16/export/frontnet.pt" --out "$R17/export"
fi
