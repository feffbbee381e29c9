"""FacingNet: which way the body faces, from the same SDF grid JointNet reads.

Why a network of its own: JointNet is trained with symmetric left/right heatmaps
(``loss.symmetric_pairs``), so its heatmaps find both arms and both legs but cannot say
which is left; the skeleton decoder (:mod:`autorig.models.joint_decode`) names the sides
from the facing of the decoded legs (knees bend forward, toes point forward). On real
game characters the decoded legs are often wrong, and that cue then agreed with the
true facing in only 73% of the validation poses. Facing is a global property of the
whole shape (face, feet, chest, how the knees and elbows bend), so a small
convolutional net with a fully connected head, which sees the whole grid at once, is
trained for it alone: one unit vector per mesh, in the grid's frame.

The target is the forward direction of the ground-truth skeleton
(:func:`autorig.models.jointnet.facing_target`, beside JointNet's canonical read, which
turns grids to face it): perpendicular to the torso axis (Hips -> Neck), pointing to
where the character looks, i.e. ``cross(left, up)`` with ``left`` the mean of the
hip and shoulder left-minus-right vectors. The loss is ``1 - cos`` to it.

Test-time averaging (:func:`predict_facing`) runs the eight exact grid symmetries
JointNet's test-time averaging uses and maps each answer back (a mirrored view's
vector has its x negated; a quarter turn is undone), which makes the prediction
exactly equivariant to those symmetries.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from autorig.models.jointnet import sdf_to_input, tta_views

PROFILES: dict[str, dict] = {
    "cpu": dict(width=8, hidden=128, resolution=64, clip_voxels=8.0),
    "paper": dict(width=16, hidden=256, resolution=64, clip_voxels=8.0),
}

def facing_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean ``1 - cos`` between (B, 3) predictions and (B, 3) unit targets."""
    return (1.0 - F.cosine_similarity(pred, target, dim=-1, eps=1e-9)).mean()


class FacingNet(nn.Module):
    """``forward(x (B,1,R,R,R)) -> (B,3)`` forward direction (not normalised).

    Four stride-2 3x3x3 convolutions (Conv-BatchNorm-ReLU) take R^3 to (R/16)^3; a fully
    connected head reads the whole map, so where a feature sits relative to the others
    (a face above the chest, toes ahead of the heels) can count. Input: the same
    clipped SDF JointNet reads (:func:`autorig.models.jointnet.sdf_to_input`).
    """

    def __init__(self, width: int = 8, hidden: int = 128, resolution: int = 64, clip_voxels: float = 8.0):
        super().__init__()
        if resolution % 16:
            raise ValueError(f"FacingNet needs a resolution divisible by 16, got {resolution}")
        self.hparams = dict(width=width, hidden=hidden, resolution=resolution, clip_voxels=float(clip_voxels))
        ch = [1, width, 2 * width, 4 * width, 8 * width]
        self.features = nn.Sequential(*[
            layer for i in range(4) for layer in (
                nn.Conv3d(ch[i], ch[i + 1], 3, stride=2, padding=1, bias=False),
                nn.BatchNorm3d(ch[i + 1]), nn.ReLU(inplace=True))])
        cells = (resolution // 16) ** 3
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(ch[-1] * cells, hidden), nn.ReLU(inplace=True),
                                  nn.Linear(hidden, 3))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))


def build_facingnet(cfg_model: dict) -> FacingNet:
    cfg = dict(cfg_model)
    profile = cfg.pop("profile", None)
    base = dict(PROFILES.get(profile, PROFILES["cpu"])) if profile else {}
    base.update({k: v for k, v in cfg.items() if v is not None})
    return FacingNet(**base)


def _turn_vec(v: torch.Tensor, quarter_turns: int) -> torch.Tensor:
    """Quarter turns of (..., 3) grid-frame directions, as
    :func:`autorig.models.jointnet.yaw90_sample` turns positions: (x, z) -> (z, -x)."""
    for _ in range(int(quarter_turns) % 4):
        v = torch.stack([v[..., 2], v[..., 1], -v[..., 0]], dim=-1)
    return v


@torch.no_grad()
def predict_facing(model: FacingNet, x: torch.Tensor, tta: bool = True) -> torch.Tensor:
    """Forward directions of a batch of grids, in the grid's (= network) frame.

    With ``tta`` the answer is the mean of the eight views' unit vectors, so its length
    (<= 1) says how much the views agree: the decoder weighs the facing by it.

    Args:
        model: a FacingNet in eval mode.
        x: (B, 1, R, R, R) network input (the clipped SDF).
        tta: average the eight exact grid symmetries (4 quarter turns x mirror).
    Returns:
        (B, 3) float32: unit vectors without ``tta``, their mean over the views with it.
    """
    if not tta:
        return F.normalize(model(x).float(), dim=-1, eps=1e-9)
    B = x.shape[0]
    acc = torch.zeros(B, 3, dtype=torch.float32, device=x.device)
    for mirror in (False, True):
        out = F.normalize(model(tta_views(x, mirror)).float(), dim=-1, eps=1e-9).reshape(4, B, 3)
        for k in range(4):
            v = _turn_vec(out[k], 4 - k)
            if mirror:
                v = v * torch.tensor([-1.0, 1.0, 1.0], device=v.device)
            acc += v
    return acc / 8.0


@torch.no_grad()
def facing_from_sdf(model: FacingNet, sdf: torch.Tensor, voxel_size, tta: bool = True) -> torch.Tensor:
    """:func:`predict_facing` of raw SDF grids, clipped as this FacingNet was trained (its own
    ``clip_voxels``, which need not be JointNet's): the one entry point of the pipeline and the
    scripts.

    Args:
        sdf: (B, R, R, R) signed distances in network units; voxel_size: scalar or (B,).
    Returns:
        (B, 3) as :func:`predict_facing`.
    Raises:
        ValueError when R is not the resolution the net was trained at.
    """
    hp = model.hparams
    if int(hp["resolution"]) != int(sdf.shape[-1]):
        raise ValueError(f"the SDF grid is {sdf.shape[-1]}^3 but this FacingNet was trained at {hp['resolution']}^3")
    vs = torch.as_tensor(voxel_size, dtype=torch.float32).reshape(-1)
    x = sdf_to_input(sdf, vs, float(hp.get("clip_voxels", 8.0)))[:, None]
    return predict_facing(model, x, tta=tta)


def facing_agreement(pred: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Signed agreement of predicted and true facing, in the plane perpendicular to ``up``:
    the cosine of the angle between them there (> 0: the sides would be named right).

    Args:
        pred, target, up: (B, 3).
    Returns:
        (B,) cosines in [-1, 1].
    """
    u = up / np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-9)
    p = pred - (pred * u).sum(-1, keepdims=True) * u
    t = target - (target * u).sum(-1, keepdims=True) * u
    p /= np.maximum(np.linalg.norm(p, axis=-1, keepdims=True), 1e-9)
    t /= np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-9)
    return (p * t).sum(-1)
