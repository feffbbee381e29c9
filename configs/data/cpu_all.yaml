# The data of JointNet's labelled-sides formulation (issue 23): anny bodies plus all 186 rigged characters of
# ../shared/data/characters (the 56 of cpu_real.yaml and the 130 added second, the 42 VALID avatars among them),
# split by design from real_characters.yaml (train 131 / val 27 / test 28 files).
#
# Budget: the builder costs about 1.3 CPU-s per sample on the 2-core machine (cpu_real.yaml's manifest), so
#   anny: 200 bodies x 10 poses                                   = 2,000 samples
#   real: share 0.6 -> 0.6 / 0.4 x 2,000 = 3,000 over 186 files   -> 16 poses per character = 2,976 (59.8 %)
#   total ~4,976 samples x 1.3 CPU-s ~ 1.8 CPU-hours.
# The pose mix leans further to the rest-like poses (T- and A-poses are the most common upload) and the
# template poses of the random kind (arms overhead, hands on hips, bows, crouches, crossed legs: where real
# characters failed), against cpu_real.yaml's mocap 0.45 / random 0.3 / rest 0.15 / frame 0 0.1.
# Without ../shared the rigged source is optional: the build is the anny samples only.
name: cpu_all
seed: 2026
workers: 2
characters:
  sources:
    - {kind: anny, count: 200}
    - kind: rigged
      roots: ["../../../shared/data/characters"]
      share: 0.6
      split_list: real_characters.yaml
      licence: "CC0-1.0 (Quaternius, KayKit; see ../shared/data/characters/SOURCES.md)"
      optional: true
      stylise: false   # already game-proportioned; `augment` gives them shells, sheets, low poly
  stylised_fraction: 0.4   # ranked over all characters; the rigged source opts out (80 of 200 anny bodies)
  # anny bodies and files missing from the split list; real characters follow real_characters.yaml
  split_fractions: {train: 0.85, val: 0.075, test: 0.075}
poses:
  per_character: 10
  mocap_fraction: 0.5   # ignored when `mix` is given (kept for the manifest)
  # Pose kinds (autorig/data/poses.py): retargeted mocap frames, the anatomical random sampler,
  # rest-like poses (T, A at 30-50 deg, arms down, arms forward; RestPoseSource) and frame 0 of every
  # clip (the calibration poses users' files are often in). A kind without poses in a split passes
  # its share on pro rata (recorded under pose_sources.kinds_unavailable).
  mix: {mocap: 0.35, random: 0.35, rest: 0.2, tpose_frames: 0.1}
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
