"""RotNet: an MLP with batch norm from posed joint positions to global joint rotations.

Input: the 22 posed joints, root-relative and divided by the skeleton's total bone
length (pose-invariant, and computable from predicted joints at inference, unlike
the ground-truth character height), flattened to 66 values.
Output: a 6D rotation (Zhou et al. 2019, ``[c1, c2]`` columns) per joint, the global
rotation bind -> posed (it includes the character's yaw).

Loss: mean geodesic angle + ``bind_weight`` x bind-pose position error: the bind
skeleton rebuilt from the (perturbed) input joints and the predicted rotations
(:func:`autorig.geometry.kinematics.bind_joints_from_pose`) against the ground-truth
bind skeleton, in units of character height.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn

from autorig.geometry.kinematics import bind_joints_from_pose
from autorig.geometry.rotations import geodesic_angle, nearest_rotation, rot6d_to_matrix
from autorig.skeleton import NUM_JOINTS, PARENTS

PROFILES: dict[str, dict] = {
    "paper": dict(hidden=1024, layers=4, dropout=0.1),
    "cpu": dict(hidden=512, layers=3, dropout=0.1),
}

_CHILD = np.arange(1, NUM_JOINTS)
_PARENT = np.asarray(PARENTS[1:])


def skeleton_scale(joints: torch.Tensor) -> torch.Tensor:
    """(..., 22, 3) -> (...) total length of the 21 bones (pose-invariant)."""
    d = joints[..., _CHILD, :] - joints[..., _PARENT, :]
    return torch.linalg.norm(d, dim=-1).sum(-1)


def normalise_joints(joints: torch.Tensor) -> torch.Tensor:
    """(B, 22, 3) posed joints -> (B, 66) root-relative, divided by total bone length."""
    rel = joints - joints[:, :1]
    s = skeleton_scale(joints).clamp(min=1e-8)
    return (rel / s[:, None, None]).reshape(joints.shape[0], -1)


class RotNet(nn.Module):
    """``forward(joints (B,22,3)) -> (B,22,3,3)`` global rotations.

    Hidden blocks are Linear-BatchNorm-ReLU-Dropout with a residual connection
    between equal widths. BatchNorm and dropout follow ``model.train()/eval()``;
    inference must run in eval mode (the original code's bug was skipping it).
    """

    def __init__(self, hidden: int = 512, layers: int = 3, dropout: float = 0.1, num_joints: int = NUM_JOINTS):
        super().__init__()
        self.hparams = dict(hidden=hidden, layers=layers, dropout=dropout, num_joints=num_joints)
        self.inp = nn.Sequential(nn.Linear(num_joints * 3, hidden), nn.BatchNorm1d(hidden), nn.ReLU(inplace=True))
        self.blocks = nn.ModuleList([
            nn.Sequential(nn.Linear(hidden, hidden), nn.BatchNorm1d(hidden), nn.ReLU(inplace=True), nn.Dropout(dropout))
            for _ in range(max(layers - 1, 0))])
        self.out = nn.Linear(hidden, num_joints * 6)
        # bias towards the identity (6D of I = [1,0,0, 0,1,0]) so training starts from a sane rotation
        with torch.no_grad():
            self.out.weight.mul_(0.1)
            self.out.bias.copy_(torch.tensor([1.0, 0, 0, 0, 1.0, 0]).repeat(num_joints))

    def forward_6d(self, joints: torch.Tensor) -> torch.Tensor:
        h = self.inp(normalise_joints(joints))
        for b in self.blocks:
            h = h + b(h)
        return self.out(h).reshape(joints.shape[0], -1, 6)

    def forward(self, joints: torch.Tensor) -> torch.Tensor:
        return rot6d_to_matrix(self.forward_6d(joints))


_MIRROR = np.diag([-1.0, 1.0, 1.0])


def symmetry_views(yaw_views: int = 1, mirror: bool = False) -> list[tuple[np.ndarray, bool]]:
    """The test-time views of a RotNet trained under yaw and mirror augmentation.

    Returns:
        ``[(Y (3, 3), mirrored), ...]``: ``yaw_views`` equal turns about +Y (the identity
        first), each also mirrored left/right when ``mirror``.
    """
    out = []
    for m in ((False, True) if mirror else (False,)):
        for k in range(max(int(yaw_views), 1)):
            t = 2.0 * np.pi * k / max(int(yaw_views), 1)
            c, s = np.cos(t), np.sin(t)
            out.append((np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]), m))
    return out


def rotations_over_views(rotnet: nn.Module, joints: np.ndarray, yaw_views: int = 1,
                         mirror: bool = False) -> np.ndarray:
    """Global rotations averaged over the symmetry views (:func:`symmetry_views`).

    Each view turns (and mirrors, relabelling left and right) the joints, the network
    predicts, the prediction is mapped back by the inverse view, and the views' rotations
    are averaged (the chordal mean: their sum projected onto SO(3)). The symmetries are
    those the network was trained under, so every view asks the same question; averaging
    makes the answer exactly equivariant to the views (a quarter turn of the input turns
    the output by the same quarter turn) and cancels part of each view's error.

    Args:
        rotnet: a :class:`RotNet` in eval mode; joints: (22, 3) posed joints.
    Returns:
        (22, 3, 3) float64 proper rotations.
    """
    from autorig.skeleton import FLIP_PERMUTATION

    flip = np.asarray(FLIP_PERMUTATION)
    j = np.asarray(joints, dtype=np.float64)
    views = symmetry_views(yaw_views, mirror)
    batch = np.stack([((j @ _MIRROR)[flip] if m else j) @ Y.T for Y, m in views])
    p = next(rotnet.parameters())
    with torch.inference_mode():
        R = rotnet(torch.as_tensor(batch, dtype=torch.float32, device=p.device)).double().cpu().numpy()
    acc = np.zeros((len(j), 3, 3))
    for (Y, m), Rv in zip(views, R):
        back = Y.T @ Rv
        acc += (_MIRROR @ back @ _MIRROR)[flip] if m else back
    return nearest_rotation(acc)


@dataclass
class RotLoss:
    total: torch.Tensor
    geodesic: torch.Tensor  # mean angle, radians
    bind: torch.Tensor  # mean bind-joint error, character heights


def rotnet_loss(pred_rot: torch.Tensor, gt_rot: torch.Tensor, input_joints: torch.Tensor, gt_bind: torch.Tensor,
                height: torch.Tensor, bind_weight: float = 1.0, joint_mask: torch.Tensor | None = None) -> RotLoss:
    """Args:
        pred_rot, gt_rot: (B, 22, 3, 3).
        input_joints: (B, 22, 3) the joints the network saw (perturbed in training).
        gt_bind: (B, 22, 3) ground-truth bind joints placed at the GT posed root.
        height: (B,) character (bind) height in network units (norm_scale).
        joint_mask: optional (B, 22), 0 for joints a rule placed: left out of both terms.
    """
    geo = geodesic_angle(pred_rot, gt_rot)
    bind = bind_pose_error(pred_rot, input_joints, gt_bind, height)
    if joint_mask is None or bool(joint_mask.all()):
        geo, bind = geo.mean(), bind.mean()
    else:
        m = joint_mask.to(geo.device, geo.dtype)
        n = m.sum().clamp(min=1.0)
        geo, bind = (geo * m).sum() / n, (bind * m).sum() / n
    return RotLoss(geo + bind_weight * bind, geo, bind)


def bind_pose_error(pred_rot, input_joints, gt_bind, height) -> torch.Tensor:
    """(B, 22) per-joint distance between the predicted and GT bind skeletons, in character
    heights, after aligning roots (the bind root is the posed root by convention)."""
    pred_bind = bind_joints_from_pose(input_joints, pred_rot, PARENTS)
    pred_bind = pred_bind - pred_bind[:, :1]
    gt = gt_bind - gt_bind[:, :1]
    return torch.linalg.norm(pred_bind - gt, dim=-1) / height[:, None]


def build_rotnet(cfg_model: dict) -> RotNet:
    keys = ("hidden", "layers", "dropout")
    return RotNet(**{k: cfg_model[k] for k in keys if k in cfg_model})
