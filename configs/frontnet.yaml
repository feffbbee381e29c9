# FrontNet: decoded joints + SDF patches -> is the labels' front the body's front (autorig/models/frontnet.py).
#   python scripts/train_frontnet.py --config configs/frontnet.yaml [--resume] [key=value ...]
# Its inputs are JointNet's decoded joints (augment.predictions: scripts/predict_joints.py on the training
# splits, with the weights it will judge; data.val_predictions: the same on the validation split), their
# side labels swapped half of the time; the label is whether the labels face the way the true skeleton does.
net: frontnet
profile: cpu
seed: 0
device: auto            # auto | cpu | cuda
threads: null           # torch.set_num_threads (null: torch's default)
out_dir: runs/frontnet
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
  prediction_prob: 0.7    # else the GT joints with noise ~ U(0, noise_std) heights
  noise_std: 0.03
  jitter_std: 0.01        # Gaussian jitter of the predictions, in heights
  flip_prob: 0.5          # mirror: grid, joints and side labels (the answer stays)
  swap_prob: 0.5          # left and right labels exchanged in place (the answer flips)
model:
  patch: 12               # samples a side, per patch
  spacings: [1.0, 2.5]    # one channel per spacing, in voxels: about 0.2 and 0.5 of height across
  width: 16
  hidden: 64
  dropout: 0.2
  resolution: 64
  clip_voxels: 8.0        # SDF clip of the input, in voxels (as JointNet's)
train:
  init_from: null
  epochs: 8
  batch_size: 16
  optimizer: adamw
  lr: 1.0e-3
  weight_decay: 1.0e-2
  scheduler: cosine
  warmup_steps: 50
  min_lr_ratio: 0.05
  grad_clip: 5.0
  amp: true               # mixed precision on CUDA only
  sync_bn: true
  val_every_steps: null
  max_steps: null
  best_metric: val/kind_mean/wrong_side
  tensorboard: true
profiles:
  cpu: {}
