# FacingNet: SDF grid -> the body's forward direction (names left and right for the joint
# decoder). python scripts/train_facingnet.py --config configs/facingnet.yaml [key=value ...]
net: facingnet
profile: cpu
seed: 0
device: auto
threads: null           # torch.set_num_threads (null: torch's default)
out_dir: runs/facingnet
data:
  root: datasets/cpu
  extra_train_roots: []  # more training shards: other dataset folders whose train split is added (e.g. configs/data/cpu_real_extra.yaml)
  train_split: train
  val_split: val
  max_shards: null
  max_poses: null
  num_workers: 0
augment:
  enabled: true
  flip_prob: 0.5        # mirror of the grid along x (the target's x is mirrored with it)
  yaw90: true           # random quarter turns about the grid's vertical axis (exact)
  shape_prob: 0.0       # share of grids whose shape is varied (autorig.train.datasets.shape_jitter):
  scale_std: 0.1        #   each axis stretched by exp(N(0, scale_std)),
  offset_voxels: 1.0    #   the surface moved in or out by up to this many voxels
model:
  resolution: 64        # input grid; shards at another resolution are resampled
  width: 8
  hidden: 128
  clip_voxels: 8.0      # as JointNet's input: distances clipped at this many voxels
train:
  init_from: null
  epochs: 12
  batch_size: 16
  optimizer: adam
  lr: 1.0e-3
  weight_decay: 0.0
  scheduler: cosine
  warmup_steps: 0
  min_lr_ratio: 0.05
  grad_clip: 5.0
  amp: true
  sync_bn: true
  val_every_steps: 500
  val_max_items: 400    # validate on at most this many poses, spread over the source kinds
  max_steps: null
  best_metric: val_wrong_side   # share of validation poses whose sides the facing would name wrong
  tensorboard: true
profiles:
  cpu:
    model: {width: 8, hidden: 128}
  paper:
    # not in the paper (FacingNet is this project's addition): the larger size for a GPU run,
    # under the profile name the other networks use for theirs
    model: {width: 16, hidden: 256}
    train: {batch_size: 32, epochs: 20}
