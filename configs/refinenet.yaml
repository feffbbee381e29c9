# RefineNet: decoded joints + SDF patches -> refined joints (autorig/models/refinenet.py).
#   python scripts/train_refinenet.py --config configs/refinenet.yaml [--resume] [key=value ...]
# It learns JointNet's own errors: augment.predictions (scripts/predict_joints.py on a training split,
# with the weights it will refine) and data.val_predictions (the same on the validation split).
net: refinenet
profile: cpu
seed: 0
device: auto            # auto | cpu | cuda
threads: null           # torch.set_num_threads (null: torch's default)
out_dir: runs/refinenet
data:
  root: datasets/cpu_real_extra  # its training split (JointNet's predictions on it: augment.predictions)
  train_split: train
  val_root: datasets/cpu_all     # the validation split's dataset (null: data.root)
  val_split: val
  extra_train_roots: []   # more training shards (e.g. a draw of configs/data/cpu_real_extra.yaml)
  val_predictions: null   # npz of JointNet's predictions on the validation split (required)
  max_shards: null
  max_poses: null
  num_workers: 0
augment:
  enabled: true
  predictions: null       # npz (or a list of them) of JointNet's predictions on the training splits of
  predicted_roots: null   #   these dataset folders (null: [data.root]); a list as long as predictions
                          #   pairs them, file i for folder i (two draws of the same characters)
  prediction_prob: 0.8    # else the GT joints with noise ~ U(0, noise_std) heights
  noise_std: 0.03
  jitter_std: 0.005       # Gaussian jitter of the predictions, in heights
  flip_prob: 0.5          # mirror: grid, joints and side labels
model:
  patch: 12               # samples a side, per patch
  spacings: [1.0, 2.5]    # one channel per spacing, in voxels: about 0.2 and 0.5 of height across
  width: 16
  hidden: 256
  max_offset: 0.1         # in grid sides (about 0.11 of height), per frame axis
  resolution: 64
  clip_voxels: 8.0        # SDF clip of the input, in voxels (as JointNet's)
loss:
  pair_weight: 1.0        # + this x the error of the distances within clavicles, hips, feet, hands (heights)
train:
  init_from: null
  epochs: 12
  batch_size: 16
  optimizer: adamw
  lr: 1.0e-3
  weight_decay: 1.0e-4
  scheduler: cosine
  warmup_steps: 50
  min_lr_ratio: 0.05
  grad_clip: 5.0
  amp: true               # mixed precision on CUDA only
  sync_bn: true
  val_every_steps: null
  max_steps: null
  best_metric: val/kind_mean/mpjpe
  tensorboard: true
profiles:
  cpu: {}
