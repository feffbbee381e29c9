# The release recipe's data (scripts/train_release.sh): anny bodies plus the real rigged characters of
# ../shared/data/characters at 40 % of the samples, split by character from real_characters.yaml.
# cpu.yaml stays as it was, to reproduce the weights shipped before this config.
#
# Budget: <= 2 CPU-hours on the 2-core development machine. cpu.yaml's 6,000 samples took ~2.2 CPU-hours
# (1.29 CPU-s per sample under contention), so about 5,000-5,500 samples at most:
#   anny: 300 bodies x 10 poses                                  = 3,000 samples
#   real: share 0.4 -> 0.4 / (1 - 0.4) x 3,000 = 2,000 samples over 56 files
#         -> round(2,000 / 56) = 36 poses per character           = 2,016 samples (40.2 %)
#   total 5,016 samples x 1.29 CPU-s ~ 1.8 CPU-hours.
# Real characters cost about the same per sample: two of them (KayKit Knight, stylised; a Modular Women GLB)
# x 12 poses measured 1.17 s SDF + geodesic per sample and ~2 s per character for loading and decimation
# (load average 5.7), i.e. ~1.3 s per sample at 36 poses. The manifest's timings give the measured figure;
# poses.per_character=9 (4,492 samples) is the fallback if a build runs over.
# Without ../shared (a user's machine) the rigged source is optional: the build is the 3,000 anny samples
# on random poses only, and the manifest lists the missing roots under "missing".
name: cpu_real
seed: 2026
workers: 2
characters:
  sources:
    - {kind: anny, count: 300}
    - kind: rigged
      roots: ["../../../shared/data/characters"]
      share: 0.4
      split_list: real_characters.yaml
      licence: "CC0-1.0 (Quaternius, KayKit; see ../shared/data/characters/SOURCES.md)"
      optional: true
  stylised_fraction: 0.4
  # anny bodies and files missing from the split list; real characters follow real_characters.yaml (70/14/16 %)
  split_fractions: {train: 0.85, val: 0.075, test: 0.075}
poses:
  per_character: 10
  mocap_fraction: 0.5
  bvh_roots: ["../../../shared/data/motion/cmu", "/usr/share/assimp/models/BVH"]
  frame_step: 4
  min_distance_deg: 8.0
  max_frames_per_clip: 200
  random_count: 20000
  retarget_per_character: true
  yaw: true
  tilt_prob: 0.3
  tilt_deg: 10.0
  # PLACEHOLDER (poses engineer / coordinator): the pose-kind mix, e.g. `mix: {...}`. Absent = current
  # behaviour (mocap_fraction of mocap frames, the rest random).
# PLACEHOLDER (augmentation engineer / coordinator): the `augment:` section. Absent = current behaviour
# (no augmentation beyond stylised_fraction).
mesh:
  max_vertices: 4000
sdf:
  resolution: 64
