"""JointNet: a 3D stacked hourglass from an SDF grid to 22 joint heatmaps.

Input: the SDF on the cubic grid (B, 1, R, R, R), clipped to +-``clip_voxels``
voxels and scaled to [-1, 1] (:func:`sdf_to_input`): far-field values carry no joint
information and would dominate the first layer's statistics.

Output: per stack, 22 heatmap logits at R/2. The heatmap grid is the input grid
pooled by 2: heatmap voxel m covers input voxels 2m and 2m+1, so it shares the
input grid's origin and has twice its voxel size (:func:`heatmap_spec`). The stem
downsamples in a way that keeps that alignment: a 2-voxel max-pool after a
full-resolution block (``stem: full``, the paper profile), or a 4^3 stride-2 conv
with padding 1, centred on the same 2m + 0.5 (``stem: strided``, the cpu profile).
A stride-2 3^3 conv would centre on 2m, shifting the heatmaps by half an input voxel.

Loss: binary cross-entropy against Gaussians made on the fly from the joint
positions (never stored), on every stack, plus an optional integral (soft-argmax)
position loss. Decoding: argmax inside the occupied region, refined to sub-voxel
by a per-axis quadratic fit of the log-probability around the peak (exact for a
Gaussian peak), mapped to world by :class:`autorig.geometry.voxel.GridSpec`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from autorig.skeleton import FLIP_PERMUTATION, JOINT_INDEX, NUM_JOINTS

PROFILES: dict[str, dict] = {
    # 88^3 in, 44^3 heatmaps, 24 base channels, 2 stacks (Kim et al. 2021); sigma 4.5 voxels at 88.
    "paper": dict(resolution=88, channels=24, stacks=2, depth=3, blocks=1, norm="group", sigma=4.5, clip_voxels=8.0,
                  stem="full"),
    # Sized for 2 CPU cores: 64^3 in, 32^3 heatmaps, 12 channels, 2 shallower stacks.
    "cpu": dict(resolution=64, channels=16, stacks=2, depth=2, blocks=1, norm="group", sigma=3.27, clip_voxels=8.0,
                stem="strided"),
}


def sdf_to_input(sdf, voxel_size, clip_voxels: float = 8.0):
    """SDF in network units -> network input in [-1, 1].

    Args:
        sdf: (..., R, R, R) signed distance (negative inside), numpy or torch.
        voxel_size: scalar or (...,) voxel size in the same units.
        clip_voxels: distances beyond this many voxels are clipped.
    Returns:
        same type and shape, float32.
    """
    if isinstance(sdf, torch.Tensor):
        vs = torch.as_tensor(voxel_size, dtype=torch.float32, device=sdf.device).reshape(
            tuple(sdf.shape[:-3]) + (1, 1, 1))
        return torch.clamp(sdf.float() / (vs * clip_voxels), -1.0, 1.0)
    vs = np.asarray(voxel_size, dtype=np.float32).reshape(np.shape(sdf)[:-3] + (1, 1, 1))
    return np.clip(np.asarray(sdf, dtype=np.float32) / (vs * clip_voxels), -1.0, 1.0).astype(np.float32)


def heatmap_spec(origin, voxel_size: float, resolution: int):
    """The GridSpec of the heatmaps for an input grid (origin, voxel_size, R): same
    origin, voxel size doubled, resolution R // 2 (R must be even)."""
    from autorig.geometry.voxel import GridSpec

    if int(resolution) % 2:
        raise ValueError(f"JointNet needs an even input resolution, got {resolution}")
    return GridSpec(origin=np.asarray(origin, dtype=np.float64), voxel_size=float(voxel_size) * 2.0,
                    resolution=int(resolution) // 2)


# --------------------------------------------------------------------------- layers

def _norm(kind: str, c: int) -> nn.Module:
    if kind == "batch":
        return nn.BatchNorm3d(c)
    if kind == "group":
        # Batches are 1-4 volumes: batch statistics would be noise and differ between
        # train and eval; GroupNorm behaves identically in both.
        g = next(g for g in (8, 6, 4, 3, 2, 1) if c % g == 0)
        return nn.GroupNorm(g, c)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"unknown norm {kind!r}")


class Residual3d(nn.Module):
    """Pre-activation bottleneck residual block (norm-ReLU-conv x3, 1-3-1) with a
    1x1x1 projection on the skip when the width changes."""

    def __init__(self, cin: int, cout: int, norm: str = "group"):
        super().__init__()
        mid = max(cout // 2, 1)
        self.body = nn.Sequential(
            _norm(norm, cin), nn.ReLU(inplace=True), nn.Conv3d(cin, mid, 1, bias=False),
            _norm(norm, mid), nn.ReLU(inplace=True), nn.Conv3d(mid, mid, 3, padding=1, bias=False),
            _norm(norm, mid), nn.ReLU(inplace=True), nn.Conv3d(mid, cout, 1),
        )
        self.skip = nn.Identity() if cin == cout else nn.Conv3d(cin, cout, 1)

    def forward(self, x):
        return self.skip(x) + self.body(x)


def _res_stack(c: int, n: int, norm: str) -> nn.Sequential:
    return nn.Sequential(*[Residual3d(c, c, norm) for _ in range(max(n, 1))])


class Hourglass3d(nn.Module):
    """Recursive hourglass: full-resolution skip branch + (pool, recurse, upsample)."""

    def __init__(self, depth: int, c: int, blocks: int = 1, norm: str = "group"):
        super().__init__()
        self.skip = _res_stack(c, blocks, norm)
        self.down = _res_stack(c, blocks, norm)
        self.inner = Hourglass3d(depth - 1, c, blocks, norm) if depth > 1 else _res_stack(c, blocks, norm)
        self.up = _res_stack(c, blocks, norm)

    def forward(self, x):
        up1 = self.skip(x)
        low = F.max_pool3d(x, 2)
        low = self.up(self.inner(self.down(low)))
        # size= handles odd sizes (44 -> 22 -> 11 -> 5 -> back to 11)
        return up1 + F.interpolate(low, size=up1.shape[-3:], mode="nearest")


class JointNet(nn.Module):
    """Stacked 3D hourglass. ``forward(x (B,1,R,R,R)) -> list of (B,22,R/2,R/2,R/2) logits``,
    one per stack (the last is the prediction)."""

    def __init__(self, resolution: int = 64, channels: int = 12, stacks: int = 2, depth: int = 2, blocks: int = 1,
                 norm: str = "group", sigma: float = 3.27, clip_voxels: float = 8.0, stem: str = "full",
                 num_joints: int = NUM_JOINTS):
        super().__init__()
        if resolution % 2:
            raise ValueError("resolution must be even")
        self.hparams = dict(resolution=resolution, channels=channels, stacks=stacks, depth=depth, blocks=blocks,
                            norm=norm, sigma=sigma, clip_voxels=clip_voxels, stem=stem,
                            num_joints=num_joints)
        c = channels
        if stem == "full":
            # full-resolution conv + residual, then a 2-voxel max-pool
            self.stem = nn.Sequential(
                nn.Conv3d(1, c // 2, 3, padding=1, bias=False), _norm(norm, c // 2), nn.ReLU(inplace=True),
                Residual3d(c // 2, c, norm),
                nn.MaxPool3d(2),
                Residual3d(c, c, norm),
            )
        elif stem == "strided":
            # 4^3 kernel, stride 2, padding 1: output m sees input voxels 2m-1..2m+2, centred on
            # 2m + 0.5 like the pooled grid; ~10x cheaper than the full-resolution stem on CPU.
            self.stem = nn.Sequential(
                nn.Conv3d(1, c, 4, stride=2, padding=1, bias=False), _norm(norm, c), nn.ReLU(inplace=True),
                Residual3d(c, c, norm),
            )
        else:
            raise ValueError(f"unknown stem {stem!r} (full | strided)")
        self.hourglasses = nn.ModuleList([Hourglass3d(depth, c, blocks, norm) for _ in range(stacks)])
        self.features = nn.ModuleList([
            nn.Sequential(Residual3d(c, c, norm), nn.Conv3d(c, c, 1, bias=False), _norm(norm, c), nn.ReLU(inplace=True))
            for _ in range(stacks)])
        self.heads = nn.ModuleList([nn.Conv3d(c, num_joints, 1) for _ in range(stacks)])
        self.merge_feat = nn.ModuleList([nn.Conv3d(c, c, 1) for _ in range(stacks - 1)])
        self.merge_pred = nn.ModuleList([nn.Conv3d(num_joints, c, 1) for _ in range(stacks - 1)])
        for head in self.heads:
            # start at p ~ 0.01 everywhere: the targets are almost all zero, and a 0.5 start
            # spends the first hundreds of steps only learning the background.
            nn.init.constant_(head.bias, -4.6)

    @property
    def sigma_heatmap(self) -> float:
        """Gaussian sigma in heatmap voxels (config sigma is in input voxels)."""
        return float(self.hparams["sigma"]) / 2.0

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(x)
        outs = []
        for s, hg in enumerate(self.hourglasses):
            f = self.features[s](hg(x))
            h = self.heads[s](f)
            outs.append(h)
            if s < len(self.hourglasses) - 1:
                x = x + self.merge_feat[s](f) + self.merge_pred[s](h)
        return outs


# --------------------------------------------------------------------------- targets and loss

def _grid_coords(r: int, device, dtype=torch.float32) -> torch.Tensor:
    return torch.arange(r, device=device, dtype=dtype)


def gaussian_heatmaps(joints_hm: torch.Tensor, resolution: int, sigma: float) -> torch.Tensor:
    """Target heatmaps from joint positions in heatmap-grid index coordinates.

    Args:
        joints_hm: (B, J, 3) continuous heatmap indices (voxel centre m <-> m).
        resolution: heatmap resolution r.
        sigma: Gaussian sigma in heatmap voxels.
    Returns:
        (B, J, r, r, r) in [0, 1], peak 1 at the joint (separable product, so it
        costs 3 small (B,J,r) tensors before the outer product).
    """
    g = _grid_coords(resolution, joints_hm.device, joints_hm.dtype)
    d = (g[None, None, None, :] - joints_hm[..., :, None]) ** 2  # (B, J, 3, r)
    e = torch.exp(-d / (2.0 * sigma * sigma))
    return e[:, :, 0, :, None, None] * e[:, :, 1, None, :, None] * e[:, :, 2, None, None, :]


def soft_argmax(logits: torch.Tensor, temperature: float = 1.0) -> torch.Tensor:
    """(B, J, r, r, r) logits -> (B, J, 3) expected heatmap index under softmax(logits / T)."""
    B, J, r = logits.shape[0], logits.shape[1], logits.shape[-1]
    p = torch.softmax(logits.reshape(B, J, -1).float() / temperature, dim=-1).reshape(B, J, r, r, r)
    g = _grid_coords(r, logits.device)
    return torch.stack([
        (p.sum((3, 4)) * g).sum(-1),
        (p.sum((2, 4)) * g).sum(-1),
        (p.sum((2, 3)) * g).sum(-1),
    ], dim=-1)


@dataclass
class JointLoss:
    total: torch.Tensor
    bce: torch.Tensor
    integral: torch.Tensor


def symmetrise_pairs(target: torch.Tensor) -> torch.Tensor:
    """(B, 22, ...) heatmaps -> each left/right pair's channels both become the max of
    the two: "this is one of the two elbows", without saying which."""
    flip = torch.as_tensor(FLIP_PERMUTATION, device=target.device)
    return torch.maximum(target, target[:, flip])


def jointnet_loss(outputs: list[torch.Tensor], joints_hm: torch.Tensor, sigma: float,
                  integral_weight: float = 0.0, pos_weight: float = 1.0, symmetric_pairs: bool = False,
                  joint_mask: torch.Tensor | None = None) -> JointLoss:
    """BCE on every stack against on-the-fly Gaussians, plus an optional soft-argmax
    L1 loss (in heatmap voxels / r, i.e. grid fractions) on every stack.

    Args:
        outputs: list of (B, J, r, r, r) logits.
        joints_hm: (B, J, 3) target heatmap coordinates.
        pos_weight: weight of the target mass (``target * pos_weight``) against the
            background in the BCE; 1 is the paper's plain BCE.
        symmetric_pairs: train left/right channels on both sides' Gaussians
            (:func:`symmetrise_pairs`); sides are then assigned when decoding
            (:mod:`autorig.models.joint_decode`). The soft-argmax term needs one peak per
            channel, so it is refused here.
        joint_mask: optional (B, J), 1 for joints to learn and 0 for joints a rule placed
            (not in the asset): their channels are left out of both terms (no gradient).
    """
    if symmetric_pairs and integral_weight > 0:
        raise ValueError("the soft-argmax loss needs one peak per heatmap: not with symmetric_pairs")
    r = outputs[-1].shape[-1]
    target = gaussian_heatmaps(joints_hm.float(), r, sigma)
    if symmetric_pairs:
        target = symmetrise_pairs(target)
    bce = outputs[0].new_zeros((), dtype=torch.float32)
    integ = outputs[0].new_zeros((), dtype=torch.float32)
    # all joints kept: the plain means (bit-identical to training without masks)
    m = None if joint_mask is None or bool(joint_mask.all()) else joint_mask.to(outputs[0].device, torch.float32)
    for o in outputs:
        o = o.float()
        w = 1.0 + (pos_weight - 1.0) * target if pos_weight != 1.0 else None
        if m is None:
            bce = bce + F.binary_cross_entropy_with_logits(o, target, weight=w)
        else:
            per = F.binary_cross_entropy_with_logits(o, target, weight=w, reduction="none").mean(dim=(2, 3, 4))
            bce = bce + (per * m).sum() / m.sum().clamp(min=1.0)
        if integral_weight > 0:
            d = (soft_argmax(o) - joints_hm).abs()
            integ = integ + (d.mean() if m is None else (d.mean(-1) * m).sum() / m.sum().clamp(min=1.0)) / r
    n = len(outputs)
    bce, integ = bce / n, integ / n
    return JointLoss(bce + integral_weight * integ, bce, integ)


# --------------------------------------------------------------------------- decoding

def occupancy_mask(sdf: torch.Tensor, voxel_size, margin_voxels: float = 1.0) -> torch.Tensor:
    """Heatmap-resolution occupancy: a heatmap voxel is occupied when any of its 2x2x2
    input voxels has SDF <= margin (joints sit inside the volume, but a thin limb's
    voxel centres may all lie a little outside it).

    Args:
        sdf: (B, R, R, R) raw SDF in network units.
        voxel_size: (B,) input voxel size.
    Returns:
        (B, R/2, R/2, R/2) bool.
    """
    vs = torch.as_tensor(voxel_size, dtype=sdf.dtype, device=sdf.device).reshape(-1, 1, 1, 1)
    mn = -F.max_pool3d(-sdf[:, None].float(), 2)[:, 0]
    return mn <= margin_voxels * vs


def decode_heatmaps(logits: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Heatmap logits -> sub-voxel joint positions in heatmap index coordinates.

    The argmax is taken over the occupied voxels (all voxels when a joint's mask is
    empty), then each axis is refined by a quadratic fit through the log-probability
    at the peak and its two neighbours (offset clamped to +-0.5; no refinement on a
    face of the grid).

    Args:
        logits: (B, J, r, r, r).
        mask: (B, r, r, r) bool or None.
    Returns:
        (B, J, 3) continuous heatmap indices.
    """
    B, J, r = logits.shape[0], logits.shape[1], logits.shape[-1]
    logp = F.logsigmoid(logits.float())
    score = logp
    if mask is not None:
        m = mask[:, None].expand_as(logp)
        has = m.reshape(B, 1, -1).any(-1, keepdim=True).expand(B, J, 1).reshape(B, J, 1, 1, 1)
        score = torch.where(m | ~has, logp, torch.full_like(logp, -1e30))
    flat = score.reshape(B, J, -1).argmax(-1)
    idx = torch.stack([flat // (r * r), (flat // r) % r, flat % r], dim=-1)  # (B, J, 3)
    out = idx.to(torch.float32)
    bj = torch.arange(B, device=logits.device)[:, None].expand(B, J)
    jj = torch.arange(J, device=logits.device)[None, :].expand(B, J)
    for a in range(3):
        lo = idx.clone()
        hi = idx.clone()
        lo[..., a] = (idx[..., a] - 1).clamp(min=0)
        hi[..., a] = (idx[..., a] + 1).clamp(max=r - 1)
        f0 = logp[bj, jj, idx[..., 0], idx[..., 1], idx[..., 2]]
        fl = logp[bj, jj, lo[..., 0], lo[..., 1], lo[..., 2]]
        fh = logp[bj, jj, hi[..., 0], hi[..., 1], hi[..., 2]]
        curv = fl - 2 * f0 + fh
        inside = (idx[..., a] > 0) & (idx[..., a] < r - 1) & (curv < -1e-8)
        off = torch.where(inside, 0.5 * (fl - fh) / torch.where(inside, curv, -torch.ones_like(curv)),
                          torch.zeros_like(curv))
        out[..., a] = out[..., a] + off.clamp(-0.5, 0.5)
    return out


def heatmap_to_world(idx_hm: np.ndarray, origin: np.ndarray, voxel_size: np.ndarray, resolution: int) -> np.ndarray:
    """(B, J, 3) heatmap indices -> world (network frame) positions via GridSpec.

    Args:
        origin: (B, 3) input-grid origins; voxel_size: (B,) input voxel sizes;
        resolution: input-grid resolution R.
    """
    idx_hm = np.asarray(idx_hm, dtype=np.float64)
    out = np.empty_like(idx_hm)
    for b in range(idx_hm.shape[0]):
        out[b] = heatmap_spec(origin[b], float(voxel_size[b]), resolution).grid_to_world(idx_hm[b])
    return out


# --------------------------------------------------------------------------- augmentation

def flip_sample(sdf: np.ndarray, joints_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left/right mirror in grid index space: x index i -> R-1-i, labels swapped.

    The mirror plane is the grid's centre plane, so the grid's GridSpec is unchanged.

    Args:
        sdf: (R, R, R) with index order [x, y, z].
        joints_idx: (J, 3) continuous input-grid indices (voxel centre i <-> i).
    """
    R = sdf.shape[0]
    out = np.ascontiguousarray(sdf[::-1])
    j = joints_idx.copy()
    j[:, 0] = (R - 1) - j[:, 0]
    return out, j[list(FLIP_PERMUTATION)]


def yaw90_sample(sdf: np.ndarray, joints_idx: np.ndarray, quarter_turns: int) -> tuple[np.ndarray, np.ndarray]:
    """Rotate the grid by ``quarter_turns`` x 90 degrees about the grid's vertical (Y)
    centre line: exact (a permutation of voxels), with no resampling blur.

    One quarter turn is R_y(+90): (x, z) -> (z, -x) about the centre c = (R-1)/2, so
    the new grid at (a, j, b) holds the old grid at (R-1-b, j, a).
    """
    R = sdf.shape[0]
    c = (R - 1) / 2.0
    out = sdf
    j = joints_idx.copy()
    for _ in range(int(quarter_turns) % 4):
        out = np.transpose(out[::-1], (2, 1, 0))  # new[a, j, b] = old[R-1-b, j, a]
        x, z = j[:, 0] - c, j[:, 2] - c
        j = np.stack([c + z, j[:, 1], c - x], axis=-1)
    return np.ascontiguousarray(out), j


def build_jointnet(cfg_model: dict) -> JointNet:
    keys = ("resolution", "channels", "stacks", "depth", "blocks", "norm", "sigma", "clip_voxels", "stem")
    return JointNet(**{k: cfg_model[k] for k in keys if k in cfg_model})


def _turn(a: torch.Tensor, quarter_turns: int) -> torch.Tensor:
    """Quarter turns about the grid's vertical axis of (..., X, Y, Z) tensors (as yaw90_sample)."""
    for _ in range(int(quarter_turns) % 4):
        a = torch.flip(a, dims=[-3]).transpose(-3, -1)
    return a


def tta_views(x: torch.Tensor, mirror: bool) -> torch.Tensor:
    """The four quarter turns of ``x`` (mirrored along x first when ``mirror``), stacked
    along the batch: (4B, 1, R, R, R). One half of :func:`tta_logits`'s eight views."""
    xm = torch.flip(x, dims=[-3]) if mirror else x
    return torch.cat([_turn(xm, k) for k in range(4)])


def tta_combine(plain: torch.Tensor, mirrored: torch.Tensor) -> torch.Tensor:
    """Average the last-stack logits of both halves' views (:func:`tta_views`), each
    mapped back to the input's frame (a mirrored view's left/right channels swapped back).

    Args:
        plain, mirrored: (4B, 22, r, r, r) logits of ``tta_views(x, False/True)``.
    Returns:
        (B, 22, r, r, r).
    """
    acc = None
    for o in tta_aligned_views(plain, mirrored):
        acc = o if acc is None else acc + o
    return acc / 8.0


def tta_aligned_views(plain: torch.Tensor, mirrored: torch.Tensor) -> list[torch.Tensor]:
    """The eight views' logits of :func:`tta_combine`, each mapped back to the input's frame
    (quarter turns undone, a mirrored view flipped back with its left/right channels swapped),
    in the order :func:`tta_combine` sums them: 4 plain turns, then 4 mirrored.

    Returns:
        8 tensors (B, 22, r, r, r).
    """
    flip = torch.as_tensor(FLIP_PERMUTATION, device=plain.device)
    views = []
    for mirror, out in ((False, plain), (True, mirrored)):
        out = out.reshape(4, out.shape[0] // 4, *out.shape[1:])
        for k in range(4):
            o = _turn(out[k], 4 - k)
            if mirror:
                o = torch.flip(o, dims=[-3])[:, flip]
            views.append(o)
    return views


@torch.no_grad()
def tta_logits(model: "JointNet", x: torch.Tensor) -> torch.Tensor:
    """Last-stack logits averaged over the 8 exact grid symmetries the network was trained
    with (4 quarter turns about the vertical x optional mirror), each mapped back to the
    input's frame (a mirrored view's left/right channels swapped back).

    Args:
        x: (B, 1, R, R, R) network input.
    Returns:
        (B, 22, R/2, R/2, R/2).
    """
    return tta_combine(*(model(tta_views(x, m))[-1].float() for m in (False, True)))


def tta_halves(model, x, pool=None):
    """The two halves of :func:`tta_logits`'s eight views: the last-stack
    logits (4B, 22, r, r, r) of ``tta_views(x, False)`` and ``tta_views(x, True)``, the mirrored
    half on ``pool``'s thread when given.

    The halves are the same forward passes as there, and ``tta_combine`` sums the eight views in
    the same order, so ``tta_combine(*tta_halves(...))`` is bit-identical to ``tta_logits``
    (tests/test_pipeline_overlap.py checks it); with one torch thread per caller, the halves
    then run on two cores.
    """

    def half(mirror: bool):
        # inference_mode is per thread: the caller's does not reach the pool's thread.
        with torch.inference_mode():
            return model(tta_views(x, mirror))[-1].float()

    if pool is None:
        return half(False), half(True)
    mirrored = pool.submit(half, True)
    return half(False), mirrored.result()


def tta_logits_overlapped(model, x, pool):
    """:func:`tta_logits` with its mirrored half on ``pool``'s thread
    (:func:`tta_halves`)."""
    return tta_combine(*tta_halves(model, x, pool))


# --------------------------------------------------------------------------- labelled sides in a canonical facing
#
# Why: a JointNet that sees every yaw cannot tell its left from its right at the cpu profile's size, so
# its pairs were learnt unlabelled (``loss.symmetric_pairs``) and the two Gaussians of a pair summed in one
# channel; closer than about 2 sigma (clavicles, hips) they merge into one peak on the midline. Turned by
# whole quarter turns so that the body faces +Z within +-45 degrees, left is +X: every channel learns one
# joint of one side, as in the paper, whose characters all face +Z. Quarter turns are exact voxel
# permutations (no resampling blur, nothing clipped at the grid's corners). At inference FacingNet's
# facing picks the turn (``decode.canonical``).


def facing_quarter_turns(facing) -> np.ndarray:
    """Quarter turns (:func:`yaw90_sample`'s convention) that bring a facing nearest +Z.

    One turn maps a vector's (x, z) to (z, -x), so after k turns the forward component is
    fz, -fx, -fz, fx for k = 0, 1, 2, 3; the largest wins (the turned facing is then within
    45 degrees of +Z about the vertical).

    Args:
        facing: (..., 3) forward directions in the grid's frame (Y up).
    Returns:
        (...,) int64 in 0..3.
    """
    f = np.asarray(facing, dtype=np.float64)
    return np.argmax(np.stack([f[..., 2], -f[..., 0], -f[..., 2], f[..., 0]], axis=-1), axis=-1).astype(np.int64)


_HIPS, _NECK = JOINT_INDEX["Hips"], JOINT_INDEX["Neck"]
_LR = ((JOINT_INDEX["LeftUpLeg"], JOINT_INDEX["RightUpLeg"]), (JOINT_INDEX["LeftArm"], JOINT_INDEX["RightArm"]))


def facing_target(joints: torch.Tensor) -> torch.Tensor:
    """Forward direction of skeletons: unit, perpendicular to the torso axis (FacingNet's target,
    and the direction :func:`facing_quarter_turns` turns grids towards).

    Args:
        joints: (B, 22, 3) posed joints (any frame; the answer is in the same frame).
    Returns:
        (B, 3) unit vectors ``cross(left, up)``.
    """
    up = F.normalize(joints[:, _NECK] - joints[:, _HIPS], dim=-1, eps=1e-9)
    left = sum(joints[:, a] - joints[:, b] for a, b in _LR)
    left = left - (left * up).sum(-1, keepdim=True) * up
    return F.normalize(torch.cross(left, up, dim=-1), dim=-1, eps=1e-9)


def facing_of_joints(joints: np.ndarray) -> np.ndarray:
    """Forward direction of a skeleton, as :func:`facing_target` defines it.

    Args:
        joints: (22, 3) or (B, 22, 3) posed joints.
    Returns:
        (3,) or (B, 3) unit vectors.
    """
    j = np.asarray(joints, dtype=np.float64)
    out = facing_target(torch.as_tensor(j.reshape(-1, *j.shape[-2:]))).numpy()
    return out.reshape(j.shape[:-2] + (3,))


def canonical_turns_for(joints: np.ndarray, rng: np.random.Generator | None = None, noise_deg: float = 0.0) -> int:
    """The quarter turns a training sample is given (:func:`facing_quarter_turns` of its skeleton's
    facing), the facing first turned about the vertical by Gaussian noise of ``noise_deg``: near the
    +-45 degree boundary the network then also sees bodies a little beyond it, as a FacingNet error
    of that size will show them.

    Args:
        joints: (22, 3) posed joints in the grid's frame.
    """
    f = facing_of_joints(joints)
    if rng is not None and noise_deg > 0:
        a = math.radians(float(rng.normal(0.0, noise_deg)))
        c, s = math.cos(a), math.sin(a)
        f = np.array([c * f[0] + s * f[2], f[1], -s * f[0] + c * f[2]])
    return int(facing_quarter_turns(f))


def canonical_views(model: "JointNet", x: torch.Tensor, turns, mirror: bool = True) -> list[torch.Tensor]:
    """Last-stack logits of a labelled-sides JointNet (``decode.canonical``) view by view, each in
    the input's frame with its channels named as the input's sides.

    Each grid is turned by its ``turns`` (:func:`facing_quarter_turns` of its facing), read, and the
    heatmaps turned back. With ``mirror`` the mirrored view (x flipped, which keeps the facing's
    quarter, left and right channels swapped back) is the second view: the one symmetry the network
    was trained under that leaves the facing where it is.

    Args:
        x: (B, 1, R, R, R) network input.
        turns: (B,) quarter turns.
    Returns:
        one or two (B, 22, R/2, R/2, R/2) tensors: the plain view, then the mirrored one.
    """
    turns = [int(t) for t in np.asarray(turns).reshape(-1)]
    flip = torch.as_tensor(FLIP_PERMUTATION, device=x.device)
    views = torch.cat([_turn(x[b:b + 1], turns[b]) for b in range(len(turns))])
    B = len(turns)
    if mirror:
        views = torch.cat([views, torch.flip(views, dims=[-3])])
    out = model(views)[-1].float()
    canon = [out[:B]] + ([torch.flip(out[B:], dims=[-3])[:, flip]] if mirror else [])
    return [torch.cat([_turn(c[b:b + 1], 4 - turns[b]) for b in range(B)]) for c in canon]


def _mean_of_views(views: list[torch.Tensor]) -> torch.Tensor:
    return views[0] if len(views) == 1 else 0.5 * (views[0] + views[1])


def canonical_logits(model: "JointNet", x: torch.Tensor, turns, mirror: bool = True) -> torch.Tensor:
    """The mean of :func:`canonical_views`: (B, 22, R/2, R/2, R/2)."""
    return _mean_of_views(canonical_views(model, x, turns, mirror=mirror))


def peak_confidence(logits: torch.Tensor) -> torch.Tensor:
    """(B, J, r, r, r) logits -> (B,) the mean over joints of each heatmap's peak log-probability."""
    return F.logsigmoid(logits.float().flatten(2).max(-1).values).mean(-1)


@torch.no_grad()
def read_canonical(model: "JointNet", x: torch.Tensor, decode: dict, facing) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """A labelled-sides JointNet read in the quarter turn ``facing`` picks: (the logits the decoder
    reads (B, 22, r, r, r), the views they average, :func:`canonical_views`).

    Raises:
        ValueError: no facing.
    """
    if facing is None:
        raise ValueError("this JointNet reads the body turned to face +Z: it needs a facing (FacingNet)")
    f = facing.detach().cpu().numpy() if isinstance(facing, torch.Tensor) else np.asarray(facing)
    turns = facing_quarter_turns(f.reshape(-1, 3))
    mirror = bool(decode.get("mirror_tta", True))
    views = canonical_views(model, x, turns, mirror=mirror)
    logits = _mean_of_views(views)
    if decode.get("facing_check"):
        # a facing wrong by a half turn shows the network a body from behind; read that view too and
        # keep whichever the heatmaps are surer of (the mean of the joints' peak log-probability)
        back_views = canonical_views(model, x, (turns + 2) % 4, mirror=mirror)
        back = _mean_of_views(back_views)
        better = peak_confidence(back) > peak_confidence(logits)
        logits = torch.where(better[:, None, None, None, None], back, logits)
        views = [torch.where(better[:, None, None, None, None], b, v) for b, v in zip(back_views, views)]
    return logits, views


@torch.no_grad()
def read_logits(model: "JointNet", x: torch.Tensor, decode: dict, facing=None) -> torch.Tensor:
    """Last-stack logits the way the checkpoint's decoder says its network is read: turned to face
    +Z by ``facing`` (``decode.canonical``), averaged over the 8 grid symmetries (``decode.tta``),
    or one plain pass.

    Args:
        x: (B, 1, R, R, R) network input.
        facing: (B, 3) forward directions (FacingNet's), needed for ``decode.canonical``.
    Raises:
        ValueError: a canonical network without a facing.
    """
    if decode.get("canonical"):
        return read_canonical(model, x, decode, facing)[0]
    if decode.get("tta"):
        return tta_logits(model, x)
    return model(x)[-1]
