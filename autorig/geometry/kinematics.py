"""Forward kinematics, bind/posed skeletons and linear blend skinning, batched.

numpy or torch in, same type out (see :mod:`autorig.geometry._backend`).
Conventions (docs/DESIGN.md): matrices act on column vectors; the global rotation
``R_j`` takes joint j's bind-pose frame to its posed frame; bind frames are
world-aligned, so a bind pose is just joint positions ``b_j``; the LBS matrix is
``M_j = T(p_j) R_j T(-b_j)``; local rotations are ``L_j = R_parent^T R_j`` with
``R_root = L_root``. ``parents`` is any int sequence with -1 for roots; joints may
be stored in any order (parents need not precede children).
"""
from __future__ import annotations

from typing import Sequence

import torch

from ._backend import dual, parents_list, topological_order

__all__ = [
    "forward_kinematics",
    "local_to_global",
    "global_to_local",
    "posed_joints_from_rotations",
    "bind_joints_from_pose",
    "lbs_matrices",
    "blend_matrices",
    "lbs",
    "inverse_lbs",
    "filter_weights",
    "inverse_bind_matrices",
]


def _broadcast_shapes(*shapes: Sequence[int]) -> torch.Size:
    """The broadcast of batch shapes, as :func:`torch.broadcast_shapes` gives it.

    Computed here because torch's own imports sympy (through its symbolic-shape
    machinery) on first use, 0.25-0.3 s of every fresh ``autorig rig`` process.
    Raises RuntimeError on incompatible shapes, as torch does.
    """
    ndim = max((len(s) for s in shapes), default=0)
    out = [1] * ndim
    for s in shapes:
        for i, n in enumerate(s, start=ndim - len(s)):
            n = int(n)
            if n != 1:
                if out[i] not in (1, n):
                    raise RuntimeError(f"shapes {[tuple(t) for t in shapes]} cannot be broadcast together")
                out[i] = n
    return torch.Size(out)


@dual
def forward_kinematics(local_rot, offsets, parents: Sequence[int], root_pos=None):
    """BVH-style forward kinematics.

    Args:
        local_rot: (..., J, 3, 3) local rotations ``L_j``.
        offsets: (..., J, 3) each joint's rest offset from its parent, in the parent's
            rest frame (for roots: the rest position).
        parents: (J,) parent indices, -1 for roots.
        root_pos: (..., 3) world position of the root(s); None uses the roots' offsets.
    Returns:
        global_rot (..., J, 3, 3) and positions (..., J, 3).
    """
    par = parents_list(parents)
    batch = _broadcast_shapes(local_rot.shape[:-3], offsets.shape[:-2])
    J = local_rot.shape[-3]
    glob: list[torch.Tensor | None] = [None] * J
    pos: list[torch.Tensor | None] = [None] * J
    for j in topological_order(par):
        p = par[j]
        if p < 0:
            glob[j] = local_rot[..., j, :, :].expand(batch + (3, 3))
            pos[j] = (root_pos if root_pos is not None else offsets[..., j, :]).expand(batch + (3,))
        else:
            glob[j] = glob[p] @ local_rot[..., j, :, :]
            pos[j] = pos[p] + (glob[p] @ offsets[..., j, :, None])[..., 0]
    return torch.stack(glob, dim=-3), torch.stack(pos, dim=-2)


@dual
def local_to_global(local_rot, parents: Sequence[int]):
    """Compose local rotations down the tree: ``R_j = R_parent @ L_j``.

    Args:
        local_rot: (..., J, 3, 3).
    Returns:
        (..., J, 3, 3).
    """
    par = parents_list(parents)
    glob: list[torch.Tensor | None] = [None] * len(par)
    for j in topological_order(par):
        L = local_rot[..., j, :, :]
        glob[j] = L if par[j] < 0 else glob[par[j]] @ L
    return torch.stack(glob, dim=-3)


@dual
def global_to_local(global_rot, parents: Sequence[int]):
    """``L_j = R_parent^T R_j`` (roots keep their global rotation).

    Args:
        global_rot: (..., J, 3, 3).
    Returns:
        (..., J, 3, 3).
    """
    par = parents_list(parents)
    out = [
        global_rot[..., j, :, :] if p < 0 else global_rot[..., p, :, :].transpose(-1, -2) @ global_rot[..., j, :, :]
        for j, p in enumerate(par)
    ]
    return torch.stack(out, dim=-3)


@dual
def posed_joints_from_rotations(global_rot, bind_joints, parents: Sequence[int], root_pos=None):
    """Posed joint positions from global rotations and the bind skeleton.

    ``p_c = p_parent + R_parent (b_c - b_parent)``: each bone keeps its bind length
    and is turned by its parent's rotation.

    Args:
        global_rot: (..., J, 3, 3).
        bind_joints: (..., J, 3) bind (T-pose) joint positions.
        root_pos: (..., 3) posed root position; None keeps the bind root position.
    Returns:
        (..., J, 3).
    """
    par = parents_list(parents)
    batch = _broadcast_shapes(global_rot.shape[:-3], bind_joints.shape[:-2])
    pos: list[torch.Tensor | None] = [None] * len(par)
    for j in topological_order(par):
        p = par[j]
        if p < 0:
            pos[j] = (root_pos if root_pos is not None else bind_joints[..., j, :]).expand(batch + (3,))
        else:
            bone = bind_joints[..., j, :] - bind_joints[..., p, :]
            pos[j] = pos[p] + (global_rot[..., p, :, :] @ bone[..., None])[..., 0]
    return torch.stack(pos, dim=-2)


@dual
def bind_joints_from_pose(posed_joints, global_rot, parents: Sequence[int]):
    """Bind skeleton from a posed skeleton and its global rotations.

    Inverse of :func:`posed_joints_from_rotations`: ``b_c = b_parent + R_parent^T (p_c - p_parent)``,
    with the bind root placed at the posed root.

    Args:
        posed_joints: (..., J, 3).
        global_rot: (..., J, 3, 3).
    Returns:
        (..., J, 3).
    """
    par = parents_list(parents)
    batch = _broadcast_shapes(global_rot.shape[:-3], posed_joints.shape[:-2])
    out: list[torch.Tensor | None] = [None] * len(par)
    for j in topological_order(par):
        p = par[j]
        if p < 0:
            out[j] = posed_joints[..., j, :].expand(batch + (3,))
        else:
            bone = posed_joints[..., j, :] - posed_joints[..., p, :]
            out[j] = out[p] + (global_rot[..., p, :, :].transpose(-1, -2) @ bone[..., None])[..., 0]
    return torch.stack(out, dim=-2)


@dual
def lbs_matrices(global_rot, posed_joints, bind_joints):
    """Per-joint skinning matrices ``M_j = T(p_j) R_j T(-b_j)``.

    Args:
        global_rot: (..., J, 3, 3).
        posed_joints: (..., J, 3).
        bind_joints: (..., J, 3).
    Returns:
        (..., J, 4, 4).
    """
    t = posed_joints - (global_rot @ bind_joints[..., None])[..., 0]
    top = torch.cat([global_rot, t[..., None]], dim=-1)
    bottom = torch.zeros(top.shape[:-2] + (1, 4), dtype=top.dtype, device=top.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


@dual
def blend_matrices(weights, matrices):
    """Per-vertex blended affine map ``A_v = sum_k w_vk M_k`` (top 3 rows).

    Args:
        weights: (..., V, J).
        matrices: (..., J, 4, 4); batch dimensions broadcast with the weights'.
    Returns:
        (..., V, 3, 4).
    """
    flat = matrices[..., :3, :].reshape(matrices.shape[:-2] + (12,))
    blended = weights @ flat
    return blended.reshape(blended.shape[:-1] + (3, 4))


@dual
def lbs(verts, weights, matrices):
    """Linear blend skinning: ``v' = (sum_k w_k M_k) v``.

    Args:
        verts: (..., V, 3) rest (bind-pose) vertices.
        weights: (..., V, J) skin weights, rows summing to 1.
        matrices: (..., J, 4, 4) from :func:`lbs_matrices`.
    Returns:
        (..., V, 3) posed vertices.
    """
    A = blend_matrices(weights, matrices)
    return (A[..., :3] @ verts[..., None])[..., 0] + A[..., 3]


@dual
def inverse_lbs(posed_verts, weights, matrices):
    """Exact inverse of :func:`lbs`: per vertex, solve ``(sum_k w_k M_k) v = v'``.

    Blending the inverse matrices, ``sum_k w_k M_k^-1``, is not the inverse of the
    blend and leaves visible errors wherever several joints with different rotations
    share a vertex; here the blended 3x3 part is solved per vertex. It is singular
    only where the weights cancel opposing rotations (a 50/50 blend across a 180
    degree twist collapses the vertex onto the axis: LBS's candy wrapper); there the
    minimum-norm least-squares solution (pseudo-inverse) is returned, so the rest
    vertex is still one that LBS maps onto the posed one whenever such a vertex exists.

    Args:
        posed_verts: (..., V, 3).
        weights: (..., V, J), rows summing to 1.
        matrices: (..., J, 4, 4).
    Returns:
        (..., V, 3) rest vertices.
    """
    A = blend_matrices(weights, matrices)
    rhs = (posed_verts - A[..., 3])[..., None]
    batch = _broadcast_shapes(A.shape[:-2], rhs.shape[:-2])
    lin = A[..., :3].expand(batch + (3, 3))
    rhs = rhs.expand(batch + (3, 1))
    # Relative to the blend's scale (rotations blend to norms <= 1), a determinant this
    # small means the solve would amplify round-off beyond any use.
    eps = 1e-9 if lin.dtype == torch.float64 else 1e-5
    adj, det = _adjugate_det(lin)
    singular = det.abs() < eps
    safe_det = torch.where(singular, torch.ones_like(det), det)[..., None, None]
    x = adj @ rhs / safe_det
    # one step of iterative refinement recovers the accuracy Cramer's rule gives away
    x = x + adj @ (rhs - lin @ x) / safe_det
    if bool(singular.any()):
        least = torch.linalg.pinv(lin[singular]) @ rhs[singular]
        x = x.index_put((singular,), least) if x.requires_grad else x.clone().index_put_((singular,), least)
    return x[..., 0]


def _adjugate_det(A):
    """Adjugate (..., 3, 3) and determinant (...) of 3x3 matrices in closed form.

    Batched LAPACK calls on many tiny matrices cost ~100x more than these products on
    CPU, and the closed form stays differentiable.
    """
    a = [[A[..., i, j] for j in range(3)] for i in range(3)]
    c = [
        [a[1][1] * a[2][2] - a[1][2] * a[2][1], a[1][2] * a[2][0] - a[1][0] * a[2][2], a[1][0] * a[2][1] - a[1][1] * a[2][0]],
        [a[0][2] * a[2][1] - a[0][1] * a[2][2], a[0][0] * a[2][2] - a[0][2] * a[2][0], a[0][1] * a[2][0] - a[0][0] * a[2][1]],
        [a[0][1] * a[1][2] - a[0][2] * a[1][1], a[0][2] * a[1][0] - a[0][0] * a[1][2], a[0][0] * a[1][1] - a[0][1] * a[1][0]],
    ]
    det = a[0][0] * c[0][0] + a[0][1] * c[0][1] + a[0][2] * c[0][2]
    adj = torch.stack([torch.stack([c[j][i] for j in range(3)], -1) for i in range(3)], -2)  # C^T
    return adj, det


@dual
def filter_weights(w, k: int = 3, threshold: float = 0.2):
    """Keep the top-k weights above ``threshold`` per vertex and renormalise.

    A vertex with no weight above the threshold keeps only its argmax (weight 1),
    so no row is ever divided by zero, even an all-zero row.

    Args:
        w: (..., V, J) non-negative weights (negatives are treated as 0).
        k: maximum number of influences kept.
        threshold: a weight must exceed this (before renormalisation) to be kept.
    Returns:
        (..., V, J), rows summing to 1 with at most k non-zeros.
    """
    w = torch.clamp(w, min=0.0)
    k = max(1, min(int(k), w.shape[-1]))
    top = torch.topk(w, k, dim=-1)
    keep = torch.zeros_like(w, dtype=torch.bool).scatter(-1, top.indices, top.values > threshold)
    kept = torch.where(keep, w, torch.zeros_like(w))
    total = kept.sum(-1, keepdim=True)
    onehot = torch.zeros_like(w).scatter(-1, torch.argmax(w, dim=-1, keepdim=True), 1.0)
    has = total > 0
    return torch.where(has, kept / torch.where(has, total, torch.ones_like(total)), onehot)


@dual
def inverse_bind_matrices(bind_joints):
    """Inverse bind matrices of world-aligned bind frames: ``IBM_j = T(-b_j)``.

    Args:
        bind_joints: (..., J, 3).
    Returns:
        (..., J, 4, 4).
    """
    eye = torch.eye(4, dtype=bind_joints.dtype, device=bind_joints.device)
    out = eye.expand(bind_joints.shape[:-1] + (4, 4)).clone()
    out[..., :3, 3] = -bind_joints
    return out
