# RotNet: posed joints -> global rotations. python scripts/train_rotnet.py --config configs/rotnet.yaml [key=value ...]
net: rotnet
profile: cpu            # cpu | paper (or profile=... on the command line)
seed: 0
device: auto            # auto | cpu | cuda
threads: null           # torch.set_num_threads (null: torch's default)
out_dir: runs/rotnet
data:
  root: datasets/cpu    # a dataset folder (manifest.json, train/, val/); override with data.root=...
  train_split: train
  val_split: val
  extra_train_roots: []  # more training shards: other dataset folders whose train split is added (e.g. configs/data/cpu_real_extra.yaml)
  max_shards: null      # use only the first N characters (quick runs)
  max_poses: null       # use only the first N poses per character
  num_workers: 0
augment:
  enabled: true
  flip_prob: 0.5
  yaw: true             # continuous random yaw of joints and rotations
  noise_std: 0.03       # joint noise sigma ~ U(0, noise_std) character heights per sample (JointNet-like errors)
  val_noise_std: 0.01   # fixed noise level for validation (0: clean GT joints)
  predictions: null     # optional npz {character_id: (P,22,3)} of JointNet predictions on the train set
  prediction_prob: 0.5
predict:                # test-time views, averaged (autorig.models.rotnet.rotations_over_views): the
  yaw_views: 4          # symmetries of the augmentation above; on validation 4 turns x mirror took the
  mirror: true          # unposed error 0.0590 -> 0.0569 (anny), 0.1304 -> 0.1294 (real); 1 / false: one view
model:
  hidden: 512
  layers: 3
  dropout: 0.1
loss:
  bind_weight: 1.0      # weight of the bind-pose position term (character heights) vs the angle (radians)
train:
  init_from: null      # start from this checkpoint's weights (fine-tuning); --resume takes precedence
  epochs: 60
  batch_size: 128
  optimizer: adam
  lr: 1.0e-3
  weight_decay: 0.0
  scheduler: cosine
  warmup_steps: 0
  min_lr_ratio: 0.05
  grad_clip: 5.0
  amp: true             # mixed precision on CUDA only (no effect on CPU)
  sync_bn: true         # SyncBatchNorm under DDP on CUDA
  val_every_steps: null # also validate + checkpoint every N steps (long epochs); null: once per epoch
  max_steps: null       # stop after this many steps (tests, smoke runs)
  best_metric: val_angle_deg
  tensorboard: true
profiles:
  cpu:
    model: {hidden: 512, layers: 3, dropout: 0.1}
    train: {batch_size: 128, lr: 1.0e-3, epochs: 60}
  paper:
    # Kim et al. 2021: Adam 1e-3, batch 128
    model: {hidden: 1024, layers: 4, dropout: 0.1}
    train: {batch_size: 128, lr: 1.0e-3, epochs: 200}
