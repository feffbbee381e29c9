"""FrontNet: does a decoded skeleton's front face the body's front?

The labelled-sides JointNet reads the body turned by FacingNet's quarter turn. When FacingNet is
wrong by a half turn the network sees the body from behind, and every side is named the wrong way
round: on validation that was the single largest cause of real characters' joint error. FacingNet
looks at the whole grid at once; FrontNet looks where front and back differ, at each decoded joint:
an SDF patch around it in the **skeleton's own frame** (:func:`autorig.models.refinenet.skeleton_frame`:
across from the right joints to the left ones, up +Y, so forward is where the labels say the body
faces). Toes point forward, knees and elbows bend one way, a face and a chest are in front. A
skeleton whose labels are swapped (the same points, left and right exchanged) has its frame turned
half a turn and its patches show the body from behind.

The network scores each joint's patch with its joint embedding and sums the scores, plus a score of
the whole skeleton in its frame; the sum is one logit, > 0 for "the labels' front is the body's
front". It never moves a joint. At inference the mirrored input is averaged in
(:func:`front_logit`), which makes the logit exactly invariant to the mirror; quarter turns about the
vertical change nothing but the frame.

Shapes: ``B`` poses, ``J = 22`` joints, ``R`` the SDF grid's resolution, ``P`` the patch size.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn

from autorig.models.refinenet import (frame_skeleton, inference_inputs, joint_patches, mirror_inputs, patch_encoder,
                                     skeleton_frame)
from autorig.skeleton import FLIP_PERMUTATION, NUM_JOINTS


def swap_sides(joints: torch.Tensor) -> torch.Tensor:
    """(B, J, 3) -> (B, J, 3): the same points with left and right labels exchanged (no mirror):
    what a reading from behind gives, to first order."""
    return joints[:, torch.as_tensor(FLIP_PERMUTATION, device=joints.device)]


class FrontNet(nn.Module):
    """Decoded joints + SDF -> (B,) logit that the labels' front is the body's front.

    ``forward(values, origin, voxel_size, joints)``: values (B, R, R, R) network input in [-1, 1]
    (:func:`autorig.models.jointnet.sdf_to_input`), origin (B, 3), voxel_size (B,), joints
    (B, J, 3) decoded network-frame joints.
    """

    def __init__(self, patch: int = 12, spacings=(1.0, 2.5), width: int = 16, hidden: int = 64,
                 resolution: int = 64, clip_voxels: float = 8.0, dropout: float = 0.2):
        super().__init__()
        self.hparams = dict(patch=int(patch), spacings=[float(s) for s in spacings], width=int(width),
                            hidden=int(hidden), resolution=int(resolution), clip_voxels=float(clip_voxels),
                            dropout=float(dropout))
        w, c, h = int(width), len(spacings), int(hidden)
        self.patch_net = patch_encoder(c, w)
        side = math.ceil(math.ceil(int(patch) / 2) / 2)   # after the two stride-2 convolutions
        self.joint_in = nn.Sequential(nn.Dropout(float(dropout)), nn.Linear(4 * w * side ** 3, h))
        self.joint_embed = nn.Embedding(NUM_JOINTS, h)
        self.joint_out = nn.Sequential(nn.ReLU(inplace=True), nn.Linear(h, h), nn.ReLU(inplace=True), nn.Linear(h, 1))
        self.skeleton_net = nn.Sequential(nn.Linear(NUM_JOINTS * 3, 4 * h), nn.BatchNorm1d(4 * h),
                                          nn.ReLU(inplace=True), nn.Linear(4 * h, 1))

    def joint_scores(self, values, origin, voxel_size, joints):
        """(B, J) each joint's evidence for the front, and (B,) the skeleton's."""
        hp = self.hparams
        B, J, _ = joints.shape
        frames = skeleton_frame(joints)
        patches = joint_patches(values, origin, voxel_size, joints, frames, hp["patch"], tuple(hp["spacings"]))
        f = self.joint_in(self.patch_net(patches)).reshape(B, J, -1) + self.joint_embed.weight[None]
        per_joint = self.joint_out(f)[..., 0]
        skel = self.skeleton_net(frame_skeleton(joints, frames, voxel_size * values.shape[-1]))[:, 0]
        return per_joint, skel

    def forward(self, values, origin, voxel_size, joints):
        per_joint, skel = self.joint_scores(values, origin, voxel_size, joints)
        return per_joint.sum(-1) + skel


def build_frontnet(cfg: dict) -> FrontNet:
    keys = ("patch", "spacings", "width", "hidden", "resolution", "clip_voxels", "dropout")
    return FrontNet(**{k: cfg[k] for k in keys if k in cfg})


def front_logit(model: FrontNet, sdf, origin, voxel_size, joints, mirror: bool = True):
    """Inference: the logit that each skeleton's labelled front is the body's, numpy in and out.

    ``mirror``: average with the logit of the mirrored input (x -> -x, labels swapped), which has the
    same answer; the mean is exactly mirror-invariant, as the labelled-sides reading is equivariant.

    Args:
        sdf: (B, R, R, R) signed distances in network units (numpy or torch); origin (B, 3);
            voxel_size (B,); joints (B, J, 3) decoded joints in the same frame.
    Returns:
        (B,) float64.
    """
    with torch.inference_mode():
        x, o, vs, j = inference_inputs(model, sdf, origin, voxel_size, joints)
        out = model(x, o, vs, j)
        if mirror:
            out = (out + model(*mirror_inputs(x, o, vs, j))) / 2
    return out.double().cpu().numpy()
