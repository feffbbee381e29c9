# SkinNet: mesh graph + bone distances -> skin weights. python scripts/train_skinnet.py --config configs/skinnet.yaml
net: skinnet
profile: cpu
seed: 0
device: auto
threads: null           # torch.set_num_threads (null: torch's default)
out_dir: runs/skinnet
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
  flip_prob: 0.5
  yaw: true
  perturb_prob: 0.0     # probability of recomputing bone distances from perturbed joints on the fly (slow: ~1 s/sample)
  perturb_std: 0.02     # joint noise sigma, character heights
  val_perturb_std: 0.0  # >0: also validate on bone distances from perturbed joints (the inference setting)
  predicted_features: null      # scripts/predicted_features.py's folder for the training split: JointNet's
  prediction_prob: 0.5          #   joints and bone distances from them, used with this probability
  val_predicted_features: null  # the same for the validation split: also validate on them (valpf_*)
model:
  channels: 32
  layers: 2
  global_channels: 64
  head: [64]
  knn: 8
  tau: 0.02
filter:
  k: 3
  threshold: 0.2
  influence_threshold: 1.0e-4   # RigNet precision/recall: a joint influences a vertex when its weight > this
train:
  init_from: null      # start from this checkpoint's weights (fine-tuning); --resume takes precedence
  epochs: 40
  batch_size: 4
  optimizer: adam
  lr: 3.0e-3
  weight_decay: 0.0
  scheduler: cosine
  warmup_steps: 0
  min_lr_ratio: 0.05
  grad_clip: 5.0
  amp: true
  sync_bn: false
  val_every_steps: null # also validate + checkpoint every N steps (long epochs); null: once per epoch
  max_steps: null
  best_metric: val_l1
  tensorboard: true
profiles:
  cpu:
    model: {channels: 32, layers: 2, global_channels: 64, head: [64], knn: 8}
    train: {batch_size: 4, lr: 3.0e-3, epochs: 40}
  paper:
    # Kim et al. 2021: Adam 1e-4, batch 4
    model: {channels: 64, layers: 3, global_channels: 256, head: [256, 128], knn: 10}
    train: {batch_size: 4, lr: 1.0e-4, epochs: 200}
