#!/usr/bin/env bash
# Pose every rigged character of a folder with key frames of the given BVH clips, for
# scripts/evaluate.py --dataset OUT (the README's "../shared characters" evaluation).
#
#   bash scripts/pose_characters.sh CHARACTERS_DIR MOTION_DIR OUT CLIP [CLIP ...]
#
# Each character x clip gets OUT/<character>_<clip>/ with 3 key frames at random yaw
# (seed 7). Finished folders are kept, so a killed run resumes where it stopped.
set -euo pipefail
[ $# -ge 4 ] || { echo "usage: $0 CHARACTERS_DIR MOTION_DIR OUT CLIP [CLIP ...]" >&2; exit 2; }
chars=$1; motion=$2; out=$3; shift 3
mkdir -p "$out"
find "$chars" -type f \( -iname '*.fbx' -o -iname '*.glb' \) | sort | while read -r c; do
  name=$(basename "${c%.*}")
  for clip in "$@"; do
    dst="$out/${name}_${clip}"
    [ -d "$dst" ] && continue
    autorig pose "$c" "$motion/$clip.bvh" -o "$dst" --max-frames 3 --yaw random --seed 7 --no-glb
  done
done
