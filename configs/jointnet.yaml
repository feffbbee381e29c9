# JointNet: SDF grid -> 22 joint heatmaps. python scripts/train_jointnet.py --config configs/jointnet.yaml [key=value ...]
net: jointnet
profile: cpu
seed: 0
device: auto
threads: null           # torch.set_num_threads (null: torch's default)
out_dir: runs/jointnet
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
  flip_prob: 0.5        # left/right mirror of the grid along x, joint labels swapped
  yaw90: true           # random quarter turns about the grid's vertical axis (exact voxel permutation)
  facing_noise_deg: 0.0 # decode.canonical: the facing that picks a sample's quarter turn is jittered by this (std)
  shape_prob: 0.0       # share of grids whose shape is varied (autorig.train.datasets.shape_jitter):
  scale_std: 0.1        #   each axis stretched by exp(N(0, scale_std)),
  offset_voxels: 1.0    #   the surface moved in or out by up to this many voxels
model:
  resolution: 64        # input grid; shards at another resolution are resampled (cell-centred trilinear)
  channels: 16
  stacks: 2
  depth: 2
  blocks: 1
  norm: group
  sigma: 3.27           # Gaussian sigma in INPUT voxels (4.5 at 88 scaled to 64: the same physical size)
  clip_voxels: 8.0
  stem: strided         # strided (4^3 stride-2 conv; cheap) | full (full-resolution block + max-pool)
loss:
  integral_weight: 0.0  # soft-argmax L1 position loss weight (0: BCE only, as in the paper)
  pos_weight: 1.0       # BCE weight on the target mass (1: plain BCE)
  symmetric_pairs: false  # left/right channels learn both sides' Gaussians; decode.method must be skeleton
decode:
  method: argmax        # argmax (per heatmap, as in the paper) | skeleton (autorig/models/joint_decode.py)
  tta: false            # at inference, average the heatmaps of the 8 grid symmetries (8x JointNet cost)
  canonical: false      # labelled sides: grids turned by whole quarter turns to face +Z (training: the true
                        # facing; inference: FacingNet's), one channel per joint and side, read by argmax
  mirror_tta: true      # canonical: also read the mirrored view (2x JointNet cost)
  facing_check: false   # canonical: also read the half-turned view, keep the surer one (2x again)
  margin_voxels: 1.0    # peaks restricted to heatmap voxels with SDF <= this many input voxels
  k: 4                  # skeleton: local maxima kept per heatmap
  w_len: 1.0            # skeleton: bone-length prior weight (prior measured on the training split)
  w_overlap: 5.0        # skeleton: penalty per shared peak between a left and a right limb
  w_face: 10.0          # skeleton: weight of the knee/toe facing cue when naming left and right
train:
  init_from: null      # start from this checkpoint's weights (fine-tuning); --resume takes precedence
  epochs: 30
  batch_size: 2
  optimizer: adam
  lr: 2.0e-3
  weight_decay: 0.0
  scheduler: cosine
  warmup_steps: 0
  min_lr_ratio: 0.05
  grad_clip: 5.0
  amp: true
  sync_bn: false
  val_every_steps: null # also validate + checkpoint every N steps (long epochs); null: once per epoch
  max_steps: null
  best_metric: val_mpjpe
  val_max_batches: null # validate on at most this many batches (null: all)
  tensorboard: true
profiles:
  cpu:
    # depth 4 reaches a 2^3 bottleneck (the whole body in one receptive field); the small net
    # cannot tell left from right under random facing, so pairs are learnt unlabelled and
    # the skeleton decoder names the sides (docs/DESIGN.md, "JointNet decoding")
    model: {resolution: 64, channels: 16, stacks: 2, depth: 4, sigma: 3.27, stem: strided}
    loss: {symmetric_pairs: true}
    decode: {method: skeleton}
    train: {batch_size: 2, lr: 2.0e-3, epochs: 3}
  cpu_sides:
    # the cpu network with labelled sides (issue 23): each pair's two joints get channels of their own, so
    # they cannot merge on the midline; the facing (FacingNet's at inference) names left and right
    model: {resolution: 64, channels: 16, stacks: 2, depth: 4, sigma: 3.27, stem: strided}
    loss: {symmetric_pairs: false}
    augment: {yaw90: false, facing_noise_deg: 15.0}
    decode: {method: argmax, canonical: true, mirror_tta: true}
    train: {batch_size: 2, lr: 1.0e-3, epochs: 12}
  cpu_wide:
    # cpu_sides at twice the width (242K parameters against 63K), from scratch (the narrow weights do not
    # fit): the 16-channel network's training BCE sat at its validation BCE (0.0058 both) with its
    # validation flat, as a network short of capacity would. On the 2-core machine a step costs 1.2x the
    # narrow one's. Not shipped yet (docs/releases/wide.md)
    model: {resolution: 64, channels: 32, stacks: 2, depth: 4, sigma: 3.27, stem: strided}
    loss: {symmetric_pairs: false}
    augment: {yaw90: false, facing_noise_deg: 30.0}
    decode: {method: argmax, canonical: true, mirror_tta: true}
    train: {batch_size: 2, lr: 1.0e-3, epochs: 6, val_every_steps: 1000, val_max_batches: 80,
            best_metric: val/kind_mean/mpjpe}
  paper:
    # Kim et al. 2021: 88^3 in, 44^3 heatmaps, 24 base channels, sigma 4.5 voxels at 88; Adam 3e-4, batch 4
    model: {resolution: 88, channels: 24, stacks: 2, depth: 3, sigma: 4.5, stem: full}
    loss: {symmetric_pairs: false}
    decode: {method: argmax}
    train: {batch_size: 4, lr: 3.0e-4, epochs: 100}
