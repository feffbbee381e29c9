"""Rotation representations: round trips, known values, gradients, numpy/torch parity."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from autorig.geometry import rotations as rot

SETTINGS = settings(max_examples=60, deadline=None)


def random_rotations(seed: int, n: int = 16) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return rot.quaternion_to_matrix(q)


def assert_rotation(R, tol=1e-9):
    R = np.asarray(R)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=tol)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=tol)


# ------------------------------------------------------------------ 6D


@SETTINGS
@given(st.integers(0, 2**31), st.floats(1e-2, 10.0))
def test_rot6d_to_matrix_is_rotation_and_consistent(seed, scale):
    # Inputs drawn from a seed, not element by element: Hypothesis's own float arrays are mostly
    # zeros and repeated values, i.e. degenerate, and filtering them out failed its health check
    # on some seeds (8 kept of 58).
    x = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(5, 6)) * scale
    # degenerate 6D inputs (parallel or zero columns) have no defined rotation
    c1, c2 = x[:, :3], x[:, 3:]
    n1 = np.linalg.norm(c1, axis=1)
    perp = np.linalg.norm(np.cross(c1, c2), axis=1)
    assume(not (np.any(n1 < 1e-3) or np.any(perp < 1e-3 * n1 * np.linalg.norm(c2, axis=1) + 1e-6)))
    R = rot.rot6d_to_matrix(x)
    assert_rotation(R)
    # 6D -> matrix -> 6D -> matrix is a fixed point, and the first column keeps c1's direction
    x2 = rot.matrix_to_rot6d(R)
    np.testing.assert_allclose(rot.rot6d_to_matrix(x2), R, atol=1e-9)
    np.testing.assert_allclose(R[:, :, 0], c1 / n1[:, None], atol=1e-9)


@SETTINGS
@given(st.integers(0, 2**31))
def test_matrix_to_rot6d_round_trip(seed):
    R = random_rotations(seed)
    x = rot.matrix_to_rot6d(R)
    assert x.shape == (16, 6)
    np.testing.assert_allclose(x[:, :3], R[:, :, 0])
    np.testing.assert_allclose(x[:, 3:], R[:, :, 1])
    np.testing.assert_allclose(rot.rot6d_to_matrix(x), R, atol=1e-12)


# ------------------------------------------------------------------ geodesic angle


@pytest.mark.parametrize("angle", [0.0, 1e-4, 0.3, 1.0, math.pi / 2, 2.5, math.pi - 1e-4, math.pi])
@pytest.mark.parametrize("axis", ["X", "Y", "Z"])
def test_geodesic_angle_known_values(angle, axis):
    R1 = random_rotations(7, 4)
    R2 = R1 @ rot.axis_rotation(axis, np.full(4, angle))
    np.testing.assert_allclose(rot.geodesic_angle(R1, R2), angle, atol=1e-7)
    # symmetric
    np.testing.assert_allclose(rot.geodesic_angle(R2, R1), angle, atol=1e-7)


@SETTINGS
@given(arrays(np.float64, (8, 3), elements=st.floats(-3, 3)))
def test_geodesic_angle_equals_axis_angle_norm(aa):
    angles = np.linalg.norm(aa, axis=1)
    # rotation vectors beyond pi wrap around
    expected = np.where(angles <= math.pi, angles, 2 * math.pi - angles)
    R = rot.axis_angle_to_matrix(aa)
    np.testing.assert_allclose(rot.geodesic_angle(np.eye(3), R), expected, atol=1e-7)


@pytest.mark.parametrize("angle", [0.0, 1e-8, math.pi - 1e-7, math.pi])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_geodesic_angle_gradient_finite_at_0_and_pi(angle, dtype):
    R1 = torch.tensor(random_rotations(3, 4), dtype=dtype, requires_grad=True)
    R2 = (R1.detach() @ rot.axis_rotation("Y", torch.full((4,), angle, dtype=dtype))).requires_grad_(True)
    a = rot.geodesic_angle(R1, R2)
    a.sum().backward()
    assert torch.isfinite(R1.grad).all() and torch.isfinite(R2.grad).all()
    np.testing.assert_allclose(a.detach().numpy(), angle, atol=1e-3 if dtype == torch.float32 else 1e-7)


def test_geodesic_angle_gradient_drives_angle_down():
    # A real optimisation through the loss: gradient descent on 6D reaches the target.
    target = torch.tensor(random_rotations(11, 1)[0])
    x = torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0], dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([x], lr=0.05)
    for _ in range(400):
        opt.zero_grad()
        loss = rot.geodesic_angle(rot.rot6d_to_matrix(x), target)
        loss.backward()
        opt.step()
    assert loss.item() < 1e-2


# ------------------------------------------------------------------ Euler


def test_euler_order_meaning():
    z, x, y = 0.3, -0.7, 1.1
    expected = rot.axis_rotation("Z", np.array(z)) @ rot.axis_rotation("X", np.array(x)) @ rot.axis_rotation(
        "Y", np.array(y)
    )
    np.testing.assert_allclose(rot.euler_to_matrix(np.array([z, x, y]), "ZXY"), expected, atol=1e-15)
    # axis_rotation is right-handed: +90 about Z takes X to Y
    np.testing.assert_allclose(rot.axis_rotation("Z", np.array(math.pi / 2)) @ [1, 0, 0], [0, 1, 0], atol=1e-15)


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
@SETTINGS
@given(arrays(np.float64, (6, 3), elements=st.floats(-math.pi, math.pi)))
def test_euler_matrix_round_trip(order, angles):
    R = rot.euler_to_matrix(angles, order)
    assert_rotation(R)
    back = rot.matrix_to_euler(R, order)
    # angles are not unique, the rotation is
    np.testing.assert_allclose(rot.euler_to_matrix(back, order), R, atol=1e-9)
    assert np.all(np.abs(back[:, 1]) <= math.pi / 2 + 1e-12)
    # inside the canonical range the angles themselves come back
    canonical = np.abs(angles[:, 1]) < math.pi / 2 - 1e-3
    np.testing.assert_allclose(back[canonical], angles[canonical], atol=1e-8)


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
def test_euler_gimbal_lock(order):
    angles = np.array([[0.4, math.pi / 2, -0.9], [1.2, -math.pi / 2, 0.3]])
    R = rot.euler_to_matrix(angles, order)
    back = rot.matrix_to_euler(R, order)
    np.testing.assert_allclose(rot.euler_to_matrix(back, order), R, atol=1e-6)


def test_euler_rejects_bad_order():
    with pytest.raises(ValueError):
        rot.euler_to_matrix(np.zeros(3), "XYX")


# ------------------------------------------------------------------ axis-angle, quaternion


@SETTINGS
@given(arrays(np.float64, (8, 3), elements=st.floats(-3.1, 3.1)))
def test_axis_angle_round_trip(aa):
    aa = aa[np.linalg.norm(aa, axis=1) < math.pi - 1e-3]
    R = rot.axis_angle_to_matrix(aa)
    assert_rotation(R)
    np.testing.assert_allclose(rot.matrix_to_axis_angle(R), aa, atol=1e-8)


def test_axis_angle_near_zero_and_pi():
    aa = np.array([[0, 0, 0], [1e-9, 0, 0], [0, math.pi, 0], [math.pi / math.sqrt(2), math.pi / math.sqrt(2), 0]])
    R = rot.axis_angle_to_matrix(aa)
    back = rot.matrix_to_axis_angle(R)
    np.testing.assert_allclose(rot.axis_angle_to_matrix(back), R, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), np.linalg.norm(aa, axis=1), atol=1e-9)
    # gradient through Rodrigues at the origin is finite
    t = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    rot.axis_angle_to_matrix(t).sum().backward()
    assert torch.isfinite(t.grad).all()


@SETTINGS
@given(st.integers(0, 2**31))
def test_quaternion_round_trip(seed):
    q = np.random.default_rng(seed).normal(size=(32, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.sign(q[:, 3:4])
    R = rot.quaternion_to_matrix(q)
    assert_rotation(R)
    np.testing.assert_allclose(rot.matrix_to_quaternion(R), q, atol=1e-9)


def test_quaternion_convention_xyzw():
    # 90 degrees about Z: (0, 0, sin 45, cos 45)
    q = np.array([0, 0, math.sqrt(0.5), math.sqrt(0.5)])
    np.testing.assert_allclose(rot.quaternion_to_matrix(q), rot.axis_rotation("Z", np.array(math.pi / 2)), atol=1e-15)
    # 180-degree rotations about each axis (Shepperd's branches other than w)
    for axis, expected in zip("XYZ", np.eye(3)):
        q = rot.matrix_to_quaternion(rot.axis_rotation(axis, np.array(math.pi)))
        np.testing.assert_allclose(np.abs(q[:3]), expected, atol=1e-12)


# ------------------------------------------------------------------ numpy / torch parity


def test_numpy_and_torch_agree_and_types_preserved():
    rng = np.random.default_rng(5)
    e = rng.uniform(-1, 1, size=(2, 7, 3)).astype(np.float32)
    R_np = rot.euler_to_matrix(e, "YXZ")
    assert isinstance(R_np, np.ndarray) and R_np.dtype == np.float32 and R_np.shape == (2, 7, 3, 3)
    R_t = rot.euler_to_matrix(torch.from_numpy(e), "YXZ")
    assert isinstance(R_t, torch.Tensor) and R_t.dtype == torch.float32
    np.testing.assert_allclose(R_t.numpy(), R_np, atol=1e-6)
    for f in (rot.matrix_to_rot6d, rot.matrix_to_quaternion, rot.matrix_to_axis_angle):
        np.testing.assert_allclose(f(R_t).numpy(), f(R_np), atol=1e-5)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.01, 0.3))
def test_nearest_rotation_keeps_a_rotation_and_undoes_a_small_perturbation(seed, eps):
    """A rotation is its own nearest rotation; a slightly perturbed one comes back closer
    than the perturbation, with det +1 (also for a reflection-like input)."""
    from autorig.geometry.rotations import axis_angle_to_matrix, nearest_rotation

    rng = np.random.default_rng(seed)
    R = axis_angle_to_matrix(rng.normal(size=(8, 3)))
    np.testing.assert_allclose(nearest_rotation(R), R, atol=1e-12)
    A = R + eps * rng.normal(size=R.shape)
    N = nearest_rotation(A)
    np.testing.assert_allclose(N @ np.swapaxes(N, -1, -2), np.broadcast_to(np.eye(3), N.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(N), 1.0, atol=1e-12)
    assert (np.linalg.norm(N - A, axis=(-1, -2)) <= np.linalg.norm(R - A, axis=(-1, -2)) + 1e-12).all()
    assert np.linalg.det(nearest_rotation(-R)).min() > 0.999
