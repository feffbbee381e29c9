"""RefineNet: a second look at each decoded joint, on the SDF around it.

JointNet's heatmaps are read on a 32^3 grid (about 0.03 of height per cell) and the two joints of
a close pair (clavicles, hips) often come out closer together than they are. RefineNet takes
the decoded joints and, for every joint, two SDF patches centred on it at the full 64^3
resolution (a fine one, about 0.2 of height across, and a coarse one, about 0.5), plus the
whole decoded skeleton, and regresses the joint's offset (issue 23's "offset regression").

The patches are read in the **skeleton's own frame**: up is the network frame's +Y and the
across axis points from the right joints to the left ones of the decoded skeleton (arms, up-legs,
clavicles). The frame follows the decoded side labels, so the refiner only moves joints;
it never names sides, and a yaw of the input changes nothing but the frame.

Shapes: ``B`` poses, ``J = 22`` joints, ``R`` the SDF grid's resolution, ``P`` the patch size.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from autorig.skeleton import FLIP_PERMUTATION, JOINT_INDEX, NUM_JOINTS, ROOT

#: Pairs whose left-minus-right vectors, summed, give the skeleton frame's across axis.
ACROSS_PAIRS = tuple((JOINT_INDEX["Left" + n], JOINT_INDEX["Right" + n]) for n in ("Arm", "UpLeg", "Shoulder"))


def skeleton_frame(joints: torch.Tensor) -> torch.Tensor:
    """The decoded skeleton's frame.

    Args:
        joints: (B, J, 3) network-frame joints (+Y up).
    Returns:
        (B, 3, 3) rotation whose rows are the frame's axes in the network frame: x from the
        right joints to the left ones (horizontal), y = +Y, z = x cross y. Where the pairs
        cancel out (all joints of each pair on one point) x is the network's +X.
    """
    across = sum(joints[:, a] - joints[:, b] for a, b in ACROSS_PAIRS)
    across = torch.stack([across[:, 0], torch.zeros_like(across[:, 1]), across[:, 2]], -1)
    n = across.norm(dim=-1, keepdim=True)
    fallback = torch.tensor([1.0, 0.0, 0.0], dtype=joints.dtype, device=joints.device).expand_as(across)
    x = torch.where(n > 1e-6, across / n.clamp(min=1e-12), fallback)
    y = torch.tensor([0.0, 1.0, 0.0], dtype=joints.dtype, device=joints.device).expand_as(x)
    z = torch.cross(x, y, dim=-1)
    return torch.stack([x, y, z], 1)


def patch_offsets(size: int, spacing: torch.Tensor) -> torch.Tensor:
    """(B,) spacing -> (B, P^3, 3) sample offsets of a cube of ``size`` points a side, centred on 0,
    in frame coordinates (x fastest last, so reshaping to (P, P, P) keeps the frame's x, y, z axes)."""
    r = torch.arange(size, dtype=spacing.dtype, device=spacing.device) - (size - 1) / 2.0
    g = torch.stack(torch.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)  # (P^3, 3)
    return g[None] * spacing[:, None, None]


def sample_grid(values: torch.Tensor, origin: torch.Tensor, voxel_size: torch.Tensor,
                points: torch.Tensor) -> torch.Tensor:
    """Trilinear read of cell-centred grids at world points (border values outside).

    Args:
        values: (B, R, R, R) grid, array order x, y, z (``autorig.geometry.voxel``).
        origin: (B, 3) the grid's corner; voxel_size: (B,).
        points: (B, N, 3) network-frame positions.
    Returns:
        (B, N) values.
    """
    R = values.shape[-1]
    u = (points - origin[:, None]) / (voxel_size[:, None, None] * R) * 2.0 - 1.0  # align_corners=False
    grid = u[..., [2, 1, 0]][:, :, None, None]  # grid_sample's (x, y, z) index (W, H, D) = array (k, j, i)
    out = F.grid_sample(values[:, None].to(points.dtype), grid, mode="bilinear", padding_mode="border",
                        align_corners=False)
    return out[:, 0, :, 0, 0]


def joint_patches(values: torch.Tensor, origin: torch.Tensor, voxel_size: torch.Tensor, joints: torch.Tensor,
                  frames: torch.Tensor, size: int, spacings: tuple[float, ...]) -> torch.Tensor:
    """SDF patches around every joint, in the skeleton frame.

    Args:
        values: (B, R, R, R) network input (the clipped SDF); origin (B, 3); voxel_size (B,).
        joints: (B, J, 3) patch centres; frames: (B, 3, 3) (:func:`skeleton_frame`).
        spacings: the sample spacing of each channel, in voxels.
    Returns:
        (B * J, C, P, P, P), C = len(spacings).
    """
    B, J, _ = joints.shape
    chans = []
    for s in spacings:
        q = patch_offsets(size, voxel_size * float(s))                    # (B, P^3, 3) frame coordinates
        world = torch.einsum("bnk,bkc->bnc", q, frames)                   # rows of frames are the axes
        pts = joints[:, :, None] + world[:, None]                         # (B, J, P^3, 3)
        v = sample_grid(values, origin, voxel_size, pts.reshape(B, -1, 3))
        chans.append(v.reshape(B * J, size, size, size))
    return torch.stack(chans, 1)


def patch_encoder(channels: int, width: int) -> nn.Sequential:
    """The 3D CNN that reads a joint's patches: (N, channels, P, P, P) -> (N, 4 * width * ceil(P / 4)^3)."""
    def block(i, o, stride):
        return nn.Sequential(nn.Conv3d(i, o, 3, stride=stride, padding=1, bias=False), nn.BatchNorm3d(o),
                             nn.ReLU(inplace=True))

    w = int(width)
    return nn.Sequential(block(channels, w, 1), block(w, 2 * w, 2), block(2 * w, 4 * w, 2), block(4 * w, 4 * w, 1),
                         nn.Flatten())


def inference_inputs(model: nn.Module, sdf, origin, voxel_size, joints):
    """numpy or torch inference inputs -> the tensors a patch network's forward takes, on its device and
    in its dtype: (clipped SDF (B, R, R, R), origin (B, 3), voxel_size (B,), joints (B, J, 3))."""
    import numpy as np

    from autorig.models.jointnet import sdf_to_input

    p = next(model.parameters())
    vals = torch.as_tensor(sdf, device=p.device).to(p.dtype)
    vs = torch.as_tensor(np.asarray(voxel_size), device=p.device).to(p.dtype).reshape(-1)
    x = sdf_to_input(vals, vs, model.hparams["clip_voxels"]).to(p.dtype)
    o = torch.as_tensor(np.asarray(origin), device=p.device).to(p.dtype).reshape(-1, 3)
    j = torch.as_tensor(np.asarray(joints), device=p.device).to(p.dtype)
    return x, o, vs, j


def frame_skeleton(joints: torch.Tensor, frames: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """(B, J, 3) joints -> (B, J * 3) root-relative joints in the skeleton frame, over ``scale`` (B,)."""
    rel = joints - joints[:, ROOT:ROOT + 1]
    return (torch.einsum("bjc,bkc->bjk", rel, frames) / scale[:, None, None]).flatten(1)


class RefineNet(nn.Module):
    """Decoded joints + SDF -> refined joints.

    ``forward(values, origin, voxel_size, joints)``: values (B, R, R, R) network input in [-1, 1]
    (:func:`autorig.models.jointnet.sdf_to_input`), origin (B, 3), voxel_size (B,), joints
    (B, J, 3) decoded network-frame joints -> (B, J, 3) refined joints. Each joint moves by at
    most ``max_offset`` grid sides along each frame axis.
    """

    def __init__(self, patch: int = 12, spacings=(1.0, 2.5), width: int = 16, hidden: int = 256,
                 max_offset: float = 0.1, resolution: int = 64, clip_voxels: float = 8.0):
        super().__init__()
        self.hparams = dict(patch=int(patch), spacings=[float(s) for s in spacings], width=int(width),
                            hidden=int(hidden), max_offset=float(max_offset), resolution=int(resolution),
                            clip_voxels=float(clip_voxels))
        w, c = int(width), len(spacings)
        self.patch_net = patch_encoder(c, w)
        side = math.ceil(math.ceil(int(patch) / 2) / 2)   # after the two stride-2 convolutions
        n_patch = 4 * w * side ** 3
        self.skeleton_net = nn.Sequential(nn.Linear(NUM_JOINTS * 3, hidden), nn.BatchNorm1d(hidden),
                                          nn.ReLU(inplace=True), nn.Linear(hidden, hidden), nn.ReLU(inplace=True))
        self.joint_embed = nn.Embedding(NUM_JOINTS, 32)
        self.head = nn.Sequential(nn.Linear(n_patch + hidden + 32, hidden), nn.BatchNorm1d(hidden),
                                  nn.ReLU(inplace=True), nn.Linear(hidden, hidden), nn.ReLU(inplace=True),
                                  nn.Linear(hidden, 3))
        nn.init.zeros_(self.head[-1].weight)   # starts as the identity: the decoded joints
        nn.init.zeros_(self.head[-1].bias)

    def offsets(self, values, origin, voxel_size, joints):
        """(B, J, 3) offsets in the skeleton frame, in grid sides, and the (B, 3, 3) frames."""
        hp = self.hparams
        B, J, _ = joints.shape
        frames = skeleton_frame(joints)
        scale = voxel_size * values.shape[-1]
        patches = joint_patches(values, origin, voxel_size, joints, frames, hp["patch"], tuple(hp["spacings"]))
        f_patch = self.patch_net(patches)                                            # (B*J, n_patch)
        f_skel = self.skeleton_net(frame_skeleton(joints, frames, scale))            # (B, hidden)
        f_joint = self.joint_embed.weight                                            # (J, 32)
        feats = torch.cat([f_patch, f_skel[:, None].expand(B, J, -1).reshape(B * J, -1),
                           f_joint[None].expand(B, J, -1).reshape(B * J, -1)], -1)
        off = torch.tanh(self.head(feats)).reshape(B, J, 3) * hp["max_offset"]
        return off, frames

    def forward(self, values, origin, voxel_size, joints):
        off, frames = self.offsets(values, origin, voxel_size, joints)
        scale = voxel_size * values.shape[-1]
        return joints + torch.einsum("bjk,bkc->bjc", off, frames) * scale[:, None, None]


def build_refinenet(cfg: dict) -> RefineNet:
    keys = ("patch", "spacings", "width", "hidden", "max_offset", "resolution", "clip_voxels")
    return RefineNet(**{k: cfg[k] for k in keys if k in cfg})


def mirror_inputs(values, origin, voxel_size, joints):
    """The left/right mirror (x -> -x) of RefineNet's inputs, with the side labels swapped.

    Args:
        values: (B, R, R, R); origin: (B, 3); voxel_size: (B,); joints: (B, J, 3).
    Returns:
        the same four, mirrored: the grid flips along its first axis and its corner moves to
        -(origin + side) in x. Mirroring twice gives the inputs back.
    """
    o = origin.clone()
    o[:, 0] = -origin[:, 0] - voxel_size * values.shape[-1]
    return values.flip(1), o, voxel_size, mirror_joints(joints)


def mirror_joints(joints: torch.Tensor) -> torch.Tensor:
    """(B, J, 3) -> (B, J, 3): x -> -x with the side labels swapped."""
    flip = torch.as_tensor(FLIP_PERMUTATION, device=joints.device)
    sign = torch.tensor([-1.0, 1.0, 1.0], dtype=joints.dtype, device=joints.device)
    return (joints * sign)[:, flip]


def refine_joints(model: RefineNet, sdf, origin, voxel_size, joints, mirror: bool = True):
    """Inference: decoded joints -> refined joints, numpy in and out.

    ``mirror``: average with the refinement of the mirrored input (mirrored back), which makes the
    result exactly equivariant to the mirror, as the labelled-sides JointNet's reading is; the
    network itself is equivariant to quarter turns about the vertical by construction.

    Args:
        sdf: (B, R, R, R) signed distances in network units (numpy or torch); origin (B, 3);
            voxel_size (B,); joints (B, J, 3) decoded joints in the same frame.
    Returns:
        (B, J, 3) float64.
    """
    with torch.inference_mode():
        x, o, vs, j = inference_inputs(model, sdf, origin, voxel_size, joints)
        out = model(x, o, vs, j)
        if mirror:
            xm, om, vm, jm = mirror_inputs(x, o, vs, j)
            out = (out + mirror_joints(model(xm, om, vm, jm))) / 2
    return out.double().cpu().numpy()
