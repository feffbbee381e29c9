"""Rotation representations, batched, numpy or torch.

All functions take ``(..., 3, 3)`` rotation matrices acting on column vectors
and accept numpy arrays or torch tensors, returning the same type (see
:func:`autorig.geometry._backend.dual`). Angles are radians.

Conventions (docs/DESIGN.md):

* 6D rotation = the first two **columns** of the matrix, flattened ``[c1, c2]``.
* Euler angles are intrinsic, in the order BVH lists its channels: order ``"ZXY"``
  with angles ``(z, x, y)`` means ``R = Rz(z) @ Rx(x) @ Ry(y)``.
* Quaternions are ``(x, y, z, w)``.
"""
from __future__ import annotations

import torch

from ._backend import dual

__all__ = [
    "EULER_ORDERS",
    "rot6d_to_matrix",
    "matrix_to_rot6d",
    "geodesic_angle",
    "euler_to_matrix",
    "matrix_to_euler",
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "quaternion_to_matrix",
    "matrix_to_quaternion",
    "axis_rotation",
    "nearest_rotation",
]

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS = {"X": 0, "Y": 1, "Z": 2}


def _safe_norm(v: torch.Tensor, dim: int = -1, keepdim: bool = False) -> torch.Tensor:
    # sqrt has an infinite derivative at 0; clamping the squared norm keeps the
    # gradient finite (zero) for zero vectors without biasing non-tiny norms.
    tiny = torch.finfo(v.dtype).tiny ** 0.5
    return torch.sqrt(torch.clamp((v * v).sum(dim=dim, keepdim=keepdim), min=tiny))


# ---------------------------------------------------------------------------- 6D


@dual
def rot6d_to_matrix(x):
    """6D representation -> rotation matrix by Gram-Schmidt (Zhou et al. 2019).

    Args:
        x: (..., 6) as ``[c1, c2]``, two (not necessarily orthonormal) column vectors.
    Returns:
        (..., 3, 3) rotation whose first column is ``c1 / |c1|`` and whose second
        column lies in the plane of ``c1, c2``.
    """
    a1, a2 = x[..., 0:3], x[..., 3:6]
    b1 = a1 / _safe_norm(a1, keepdim=True)
    b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = b2 / _safe_norm(b2, keepdim=True)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


@dual
def matrix_to_rot6d(R):
    """Rotation matrix -> 6D: its first two columns, flattened ``[c1, c2]``.

    Args:
        R: (..., 3, 3).
    Returns:
        (..., 6).
    """
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


# ---------------------------------------------------------------------------- angle


@dual
def geodesic_angle(R1, R2):
    """Angle of the relative rotation ``R1^T R2``, in [0, pi].

    Computed as ``atan2(|skew part| , trace part)`` rather than ``acos`` of a clamped
    cosine: acos has infinite slope at 0 and pi, so training losses built on it blow
    up exactly when predictions get good (angle -> 0) or are upside down (-> pi).

    Args:
        R1, R2: (..., 3, 3), broadcastable.
    Returns:
        (...) radians.
    """
    R = R1.transpose(-1, -2) @ R2
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    skew = torch.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], dim=-1
    )
    # 2 sin(theta) = |skew|, 2 cos(theta) = tr - 1
    return torch.atan2(_safe_norm(skew), tr - 1.0)


@dual
def nearest_rotation(A):
    """The proper rotation nearest each matrix (Frobenius norm; the polar factor by SVD).

    Args:
        A: (..., 3, 3).
    Returns:
        (..., 3, 3) with det +1: ``U diag(1, 1, d) V^T`` for ``A = U S V^T``, ``d = sign det(U V^T)``.
    """
    U, _, Vh = torch.linalg.svd(A)
    d = torch.sign(torch.linalg.det(U @ Vh))
    U = torch.cat([U[..., :, :2], U[..., :, 2:] * d[..., None, None]], dim=-1)
    return U @ Vh


# ---------------------------------------------------------------------------- axis rotations / Euler


@dual
def axis_rotation(axis: str, angle):
    """Rotation about a coordinate axis.

    Args:
        axis: "X", "Y" or "Z".
        angle: (...) radians.
    Returns:
        (..., 3, 3).
    """
    c, s = torch.cos(angle), torch.sin(angle)
    o, z = torch.ones_like(angle), torch.zeros_like(angle)
    axis = axis.upper()
    if axis == "X":
        rows = [o, z, z, z, c, -s, z, s, c]
    elif axis == "Y":
        rows = [c, z, s, z, o, z, -s, z, c]
    elif axis == "Z":
        rows = [c, -s, z, s, c, z, z, z, o]
    else:
        raise ValueError(f"axis must be X, Y or Z, not {axis!r}")
    return torch.stack(rows, dim=-1).reshape(angle.shape + (3, 3))


def _check_order(order: str) -> str:
    order = order.upper()
    if order not in EULER_ORDERS:
        raise ValueError(f"Euler order must be one of {EULER_ORDERS}, not {order!r}")
    return order


@dual
def euler_to_matrix(angles, order: str = "ZXY"):
    """Intrinsic Euler angles -> rotation matrix, as BVH channels define them.

    Args:
        angles: (..., 3) radians, ``angles[..., i]`` about axis ``order[i]``.
        order: one of ``EULER_ORDERS``; ``"ZXY"`` means ``Rz @ Rx @ Ry``.
    Returns:
        (..., 3, 3).
    """
    order = _check_order(order)
    R = axis_rotation(order[0], angles[..., 0])
    R = R @ axis_rotation(order[1], angles[..., 1])
    return R @ axis_rotation(order[2], angles[..., 2])


@dual
def matrix_to_euler(R, order: str = "ZXY"):
    """Rotation matrix -> intrinsic Euler angles (inverse of :func:`euler_to_matrix`).

    The middle angle lies in [-pi/2, pi/2], the others in (-pi, pi]. At gimbal lock
    (middle angle = +-pi/2) the last angle is set to 0 and the first absorbs the rest.

    Args:
        R: (..., 3, 3).
        order: one of ``EULER_ORDERS``.
    Returns:
        (..., 3) radians, ``[..., i]`` about axis ``order[i]``.
    """
    order = _check_order(order)
    i, j, k = (_AXIS[a] for a in order)
    # +1 when (i, j, k) is a cyclic permutation of (x, y, z), -1 otherwise; it fixes
    # the signs of the off-diagonal terms for R = R_i(a) R_j(b) R_k(c).
    s = 1.0 if (j - i) % 3 == 1 else -1.0
    cos_b = torch.sqrt(R[..., i, i] ** 2 + R[..., i, j] ** 2)
    b = torch.atan2(s * R[..., i, k], cos_b)
    a = torch.atan2(-s * R[..., j, k], R[..., k, k])
    c = torch.atan2(-s * R[..., i, j], R[..., i, i])
    eps = 1e-6 if R.dtype == torch.float64 else 1e-4
    locked = cos_b < eps
    # With c = 0, column j of R is R_i(a) e_j = cos(a) e_j + s sin(a) e_k.
    a_locked = torch.atan2(s * R[..., k, j], R[..., j, j])
    a = torch.where(locked, a_locked, a)
    c = torch.where(locked, torch.zeros_like(c), c)
    return torch.stack([a, b, c], dim=-1)


# ---------------------------------------------------------------------------- axis-angle


@dual
def axis_angle_to_matrix(aa):
    """Axis-angle (rotation vector) -> rotation matrix (Rodrigues).

    Args:
        aa: (..., 3), direction = axis, norm = angle in radians.
    Returns:
        (..., 3, 3).
    """
    theta2 = (aa * aa).sum(-1)
    small = theta2 < 1e-8
    # Evaluate the trig factors only at safe angles so neither branch of the where
    # produces NaN gradients; small angles use the Taylor series.
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = torch.sqrt(theta2_safe)
    A = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    B = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2_safe)
    x, y, z = aa[..., 0], aa[..., 1], aa[..., 2]
    zero = torch.zeros_like(x)
    K = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(aa.shape[:-1] + (3, 3))
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand(K.shape)
    return eye + A[..., None, None] * K + B[..., None, None] * (K @ K)


@dual
def matrix_to_axis_angle(R):
    """Rotation matrix -> axis-angle with angle in [0, pi].

    Goes through the quaternion, which stays well conditioned near pi where the
    skew-symmetric part vanishes.

    Args:
        R: (..., 3, 3).
    Returns:
        (..., 3).
    """
    q = matrix_to_quaternion(R)  # w >= 0
    v, w = q[..., :3], q[..., 3]
    sin_half = _safe_norm(v)
    half = torch.atan2(sin_half, w)
    # angle / sin(angle/2) -> 2 as the angle -> 0
    small = sin_half < 1e-6
    factor = torch.where(small, 2.0 + half * half / 3.0, 2.0 * half / torch.where(small, torch.ones_like(sin_half), sin_half))
    return v * factor[..., None]


# ---------------------------------------------------------------------------- quaternions


@dual
def quaternion_to_matrix(q):
    """Quaternion ``(x, y, z, w)`` -> rotation matrix. ``q`` need not be unit length.

    Args:
        q: (..., 4).
    Returns:
        (..., 3, 3).
    """
    q = q / _safe_norm(q, keepdim=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(q.shape[:-1] + (3, 3))


@dual
def matrix_to_quaternion(R):
    """Rotation matrix -> unit quaternion ``(x, y, z, w)`` with ``w >= 0``.

    Each of the four algebraically equivalent formulas divides by one of
    ``|w|, |x|, |y|, |z|``; per matrix the one with the largest divisor is used
    (Shepperd's method), so the result is accurate for every rotation.

    Args:
        R: (..., 3, 3).
    Returns:
        (..., 4).
    """
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    m01, m02, m10 = R[..., 0, 1], R[..., 0, 2], R[..., 1, 0]
    m12, m20, m21 = R[..., 1, 2], R[..., 2, 0], R[..., 2, 1]
    # 4 * (w^2, x^2, y^2, z^2)
    sq = torch.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], dim=-1
    )
    d = 2.0 * torch.sqrt(torch.clamp(sq, min=1e-12))  # 4 * |component| for each candidate
    cands = torch.stack(
        [
            torch.stack([m21 - m12, m02 - m20, m10 - m01, d[..., 0] * d[..., 0] / 4], dim=-1) / d[..., 0:1],
            torch.stack([d[..., 1] * d[..., 1] / 4, m01 + m10, m02 + m20, m21 - m12], dim=-1) / d[..., 1:2],
            torch.stack([m01 + m10, d[..., 2] * d[..., 2] / 4, m12 + m21, m02 - m20], dim=-1) / d[..., 2:3],
            torch.stack([m02 + m20, m12 + m21, d[..., 3] * d[..., 3] / 4, m10 - m01], dim=-1) / d[..., 3:4],
        ],
        dim=-2,
    )  # (..., 4 candidates, 4 xyzw)
    best = torch.argmax(sq, dim=-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    q = q / _safe_norm(q, keepdim=True)
    return torch.where(q[..., 3:4] < 0, -q, q)
