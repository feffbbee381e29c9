# More samples of the real characters of cpu_all.yaml, for the training split only (issue 23's question
# whether the networks' real-character errors come from too few real training samples): the same 186
# rigged files split by design from real_characters.yaml (so no validation or test character, clip or
# pose enters), 16 more poses each with other draws (seed 2027: poses, yaw, augmentation), no anny
# bodies. Built with --splits train and read beside cpu_all's shards; the shipped weights read two draws of
# it, this seed and seed=2028 name=cpu_real_extra2 given on the command line (docs/releases/more.md).
name: cpu_real_extra
seed: 2027
workers: 2
characters:
  sources:
    - kind: rigged
      roots: ["../../../shared/data/characters"]
      poses: 16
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
