# The release recipe's data (scripts/train_release.sh): anny bodies plus the real rigged characters of
# ../shared/data/characters at 40 % of the samples, split by character from real_characters.yaml.
# cpu.yaml stays as it was, to reproduce the weights shipped before this config. The shipped weights were built
# when the folder held its first 56 files; planned over today's folder this config takes all 186 (cpu_all.yaml
# is the data sized for them).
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
# on random and rest-like poses only, and the manifest lists the missing roots under "missing".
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
      stylise: false   # already game-proportioned; `augment` gives them shells, sheets, low poly
  stylised_fraction: 0.4   # ranked over all characters; the rigged source opts out (120 of 300 anny bodies)
  # anny bodies and files missing from the split list; real characters follow real_characters.yaml (70/14/16 %)
  split_fractions: {train: 0.85, val: 0.075, test: 0.075}
poses:
  per_character: 10
  mocap_fraction: 0.5   # ignored when `mix` is given (kept for the manifest)
  # Pose kinds (autorig/data/poses.py): retargeted mocap frames, the anatomical random sampler,
  # rest-like poses (T, A at 30-50 deg, arms down, arms forward; RestPoseSource) and frame 0 of every
  # clip (the calibration poses users' files are often in). A kind without poses in a split passes
  # its share on pro rata (recorded under pose_sources.kinds_unavailable).
  mix: {mocap: 0.45, random: 0.3, rest: 0.15, tpose_frames: 0.1}
  rest_count: 2000
  rest_exact: 0.1
  # every BVH of the motion folder (five skeleton conventions, 74 clips) and Debian's assimp-testmodels
  bvh_roots: ["../../../shared/data/motion", "/usr/share/assimp/models/BVH"]
  frame_step: 4
  min_distance_deg: 8.0
  max_frames_per_clip: 200
  random_count: 20000
  retarget_per_character: true
  yaw: true
  tilt_prob: 0.3
  tilt_deg: 10.0
# Game-asset mesh randomisation per character (autorig/data/augment.py), anny and real alike; the
# probability of game proportions is halved for rigged characters (proportions_rigged).
augment: {prob: 0.6, shells: 0.5, holes: 0.3, lowpoly: 0.5, lowpoly_range: [300, 8000], soup: 0.2, sheets: 0.3,
          proportions: 0.4, proportions_rigged: 0.5, nonuniform_scale: 0.3, nonuniform_range: [0.85, 1.15]}
mesh:
  max_vertices: 4000
sdf:
  resolution: 64
