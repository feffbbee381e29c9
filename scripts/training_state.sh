#!/usr/bin/env bash
# The resumable state of a multi-session training stage, kept in the repository under training/ (one
# checkpoint per network, replaced each time, plus its metrics log for the learning curve), so that a new
# machine continues a run instead of starting over (the dataset is rebuilt by the recipe).
#
#   bash scripts/training_state.sh save RUN_DIR      # RUN_DIR/<net>/last.pt -> training/<net>.pt (+ metrics.csv)
#   bash scripts/training_state.sh restore RUN_DIR   # training/<net>.pt -> RUN_DIR/<net>/last.pt where RUN_DIR has none
#
# training/STAGE names the stage the state belongs to (RUN_DIR's folder name, e.g. sides): saving another
# stage replaces the whole state, and restore puts a state back only into a run folder of its own stage, so
# that a finished stage's checkpoints never pass for the start of another. A run folder's last.pt is newer
# than the committed one whenever both exist, so restore never overwrites it. A checkpoint over MAX_MB
# (default 10, training/'s budget) is not saved: that run has to finish within one session.
set -euo pipefail
cd "$(dirname "$0")/.."
cmd=${1:?save or restore}
run=${2:?run folder}
stage=$(basename "$run")
max_mb=${MAX_MB:-10}
mkdir -p training
held=$(cat training/STAGE 2>/dev/null || true)
case "$cmd" in
  save)
    if [ "$held" != "$stage" ]; then
      rm -f training/*.pt training/*_metrics.csv
      echo "$stage" > training/STAGE
    fi
    for d in "$run"/*/; do
      d=${d%/}
      net=$(basename "$d")
      [ -f "$d/last.pt" ] || continue
      mb=$(( $(stat -c %s "$d/last.pt") / 1048576 ))
      if [ "$mb" -ge "$max_mb" ]; then
        echo "not saved: $d/last.pt is $mb MB, over training/'s $max_mb MB"
        continue
      fi
      # strip nothing: the optimiser and scheduler state are what makes it resumable
      cp "$d/last.pt" "training/$net.pt.tmp" && mv "training/$net.pt.tmp" "training/$net.pt"
      [ -f "$d/metrics.csv" ] && cp "$d/metrics.csv" "training/${net}_metrics.csv"
      echo "saved $d/last.pt -> training/$net.pt"
    done
    du -ch training/*.pt 2>/dev/null | tail -1 || true
    ;;
  restore)
    if [ "$held" != "$stage" ]; then
      echo "training/ holds the state of stage ${held:-(none)}, not of $stage: nothing restored"
      exit 0
    fi
    for f in training/*.pt; do
      [ -f "$f" ] || continue
      net=$(basename "$f" .pt)
      if [ ! -f "$run/$net/last.pt" ]; then
        mkdir -p "$run/$net"
        cp "$f" "$run/$net/last.pt"
        [ -f "training/${net}_metrics.csv" ] && cp "training/${net}_metrics.csv" "$run/$net/metrics.csv"
        echo "restored training/$net.pt -> $run/$net/last.pt"
      fi
    done
    ;;
  *) echo "training_state.sh: unknown command $cmd (save | restore)" >&2; exit 2 ;;
esac
