"""Kinematics, skinning and normalisation: inverses recover inputs, LBS inverts exactly."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from autorig.errors import InputError
from autorig.geometry import kinematics as kin
from autorig.geometry import rotations as rot
from autorig.geometry.normalize import Normalization, fit_normalization, up_axis_rotation
from autorig.skeleton import NUM_JOINTS, PARENTS

SETTINGS = settings(max_examples=40, deadline=None)
seeds = st.integers(0, 2**31)


def random_pose(rng, batch=(), max_angle=math.pi):
    """Local rotations (batch, 22, 3, 3) with angles up to max_angle."""
    axis = rng.normal(size=batch + (NUM_JOINTS, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = rng.uniform(0, max_angle, size=batch + (NUM_JOINTS, 1))
    return rot.axis_angle_to_matrix(axis * angle)


def random_weights(rng, V, J=NUM_JOINTS, max_influences=4):
    """Rows summing to 1 with 1..max_influences non-zero entries."""
    w = np.zeros((V, J))
    for v in range(V):
        n = rng.integers(1, max_influences + 1)
        idx = rng.choice(J, size=n, replace=False)
        w[v, idx] = rng.random(n) + 0.05
    return w / w.sum(1, keepdims=True)


def shuffled_skeleton(rng):
    """A random permutation of the 22-joint tree, so parents may follow children."""
    perm = rng.permutation(NUM_JOINTS)
    inv = np.argsort(perm)
    parents = [-1 if PARENTS[perm[j]] < 0 else int(inv[PARENTS[perm[j]]]) for j in range(NUM_JOINTS)]
    return parents


# ------------------------------------------------------------------ FK and local/global


@SETTINGS
@given(seeds)
def test_fk_then_global_to_local_recovers_input(seed):
    rng = np.random.default_rng(seed)
    parents = shuffled_skeleton(rng)
    L = random_pose(rng, (3,))
    offsets = rng.normal(size=(3, NUM_JOINTS, 3))
    G, pos = kin.forward_kinematics(L, offsets, parents, rng.normal(size=(3, 3)))
    assert G.shape == (3, NUM_JOINTS, 3, 3) and pos.shape == (3, NUM_JOINTS, 3)
    np.testing.assert_allclose(kin.global_to_local(G, parents), L, atol=1e-10)
    np.testing.assert_allclose(kin.local_to_global(L, parents), G, atol=1e-10)


def test_fk_matches_hand_computed_chain():
    # Root at origin; child one unit along x; root turned +90 about Z puts the child on +y.
    parents = [-1, 0, 1]
    L = np.stack([rot.axis_rotation("Z", np.array(math.pi / 2)), np.eye(3), np.eye(3)])
    offsets = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0]], dtype=float)
    G, pos = kin.forward_kinematics(L, offsets, parents, np.array([5.0, 0, 0]))
    np.testing.assert_allclose(pos, [[5, 0, 0], [5, 1, 0], [3, 1, 0]], atol=1e-12)
    # without root_pos the root sits at its offset
    _, pos0 = kin.forward_kinematics(L, offsets, parents)
    np.testing.assert_allclose(pos0[0], [0, 0, 0])


def test_fk_rejects_cycles():
    with pytest.raises(ValueError):
        kin.forward_kinematics(np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 3)), [1, 0])


@SETTINGS
@given(seeds)
def test_posed_and_bind_joints_are_inverse(seed):
    rng = np.random.default_rng(seed)
    parents = shuffled_skeleton(rng)
    G = kin.local_to_global(random_pose(rng, (2,)), parents)
    bind = rng.normal(size=(NUM_JOINTS, 3))
    root = [j for j in range(NUM_JOINTS) if parents[j] < 0][0]
    root_pos = rng.normal(size=(2, 3))
    posed = kin.posed_joints_from_rotations(G, bind, parents, root_pos)
    np.testing.assert_allclose(posed[:, root], root_pos)
    back = kin.bind_joints_from_pose(posed, G, parents)
    # the bind root is placed at the posed root; bone vectors are preserved
    np.testing.assert_allclose(back - back[:, root : root + 1], np.broadcast_to(bind - bind[root], back.shape), atol=1e-10)
    np.testing.assert_allclose(kin.posed_joints_from_rotations(G, back, parents, root_pos), posed, atol=1e-10)


def test_posed_joints_agree_with_fk():
    # FK with offsets = bind bone vectors and locals from the globals gives the same positions
    rng = np.random.default_rng(0)
    bind = rng.normal(size=(NUM_JOINTS, 3))
    offsets = np.array([bind[j] - (bind[p] if p >= 0 else 0) for j, p in enumerate(PARENTS)])
    L = random_pose(rng)
    G, pos = kin.forward_kinematics(L, offsets, PARENTS, bind[0])
    np.testing.assert_allclose(kin.posed_joints_from_rotations(G, bind, PARENTS, bind[0]), pos, atol=1e-12)


# ------------------------------------------------------------------ LBS


def _setup_lbs(rng, V=300):
    bind = rng.normal(size=(NUM_JOINTS, 3))
    G = kin.local_to_global(random_pose(rng), PARENTS)
    posed = kin.posed_joints_from_rotations(G, bind, PARENTS, rng.normal(size=3))
    M = kin.lbs_matrices(G, posed, bind)
    verts = bind[rng.integers(0, NUM_JOINTS, V)] + 0.3 * rng.normal(size=(V, 3))
    return bind, G, posed, M, verts, random_weights(rng, V)


def test_lbs_matrices_move_bind_joints_to_posed():
    rng = np.random.default_rng(1)
    bind, G, posed, M, _, _ = _setup_lbs(rng)
    homog = np.concatenate([bind, np.ones((NUM_JOINTS, 1))], 1)
    np.testing.assert_allclose(np.einsum("jab,jb->ja", M, homog)[:, :3], posed, atol=1e-12)
    np.testing.assert_allclose(M[:, :3, :3], G)
    np.testing.assert_allclose(M[:, 3], np.broadcast_to([0, 0, 0, 1], (NUM_JOINTS, 4)))


def test_lbs_single_influence_is_rigid():
    rng = np.random.default_rng(2)
    bind, G, posed, M, verts, _ = _setup_lbs(rng)
    w = np.zeros((len(verts), NUM_JOINTS))
    w[:, 7] = 1
    expected = (verts - bind[7]) @ G[7].T + posed[7]
    np.testing.assert_allclose(kin.lbs(verts, w, M), expected, atol=1e-12)


@SETTINGS
@given(seeds)
def test_inverse_lbs_is_exact(seed):
    rng = np.random.default_rng(seed)
    _, _, _, M, verts, w = _setup_lbs(rng)
    A = kin.blend_matrices(w, M)[:, :, :3]
    # Only pathological blends (weights cancelling opposite rotations) are ill-posed.
    assume(np.linalg.cond(A).max() < 1e8)
    posed_verts = kin.lbs(verts, w, M)
    np.testing.assert_allclose(kin.inverse_lbs(posed_verts, w, M), verts, atol=1e-5)


def test_blending_inverse_matrices_is_not_exact():
    # The approximation the original code used: sum_k w_k M_k^-1. It is exact only
    # for one influence; with several it misses by far more than the exact inverse.
    rng = np.random.default_rng(3)
    _, _, _, M, verts, w = _setup_lbs(rng, V=500)
    posed_verts = kin.lbs(verts, w, M)
    exact = kin.inverse_lbs(posed_verts, w, M)
    approx = kin.lbs(posed_verts, w, np.linalg.inv(M))
    exact_err = np.abs(exact - verts).max()
    approx_err = np.abs(approx - verts).max()
    assert exact_err < 1e-8
    assert approx_err > 1e-2
    multi = (w > 0).sum(1) > 1
    assert np.abs(approx - verts)[multi].max(1).mean() > 1e-3


def test_inverse_lbs_singular_blend_is_finite_and_consistent():
    # Candy wrapper: half the weight on a joint twisted 180 degrees about x collapses
    # the blend's y and z; the exact inverse cannot exist, the least-squares one does.
    bind = np.zeros((2, 3))
    G = np.stack([np.eye(3), rot.axis_rotation("X", np.array(math.pi))])
    M = kin.lbs_matrices(G, bind, bind)
    w = np.array([[0.5, 0.5], [0.9, 0.1]])
    verts = np.array([[0.3, 0.2, -0.1], [0.1, 0.4, 0.2]])
    posed = kin.lbs(verts, w, M)
    np.testing.assert_allclose(posed[0], [0.3, 0, 0], atol=1e-12)  # collapsed onto the axis
    back = kin.inverse_lbs(posed, w, M)
    assert np.all(np.isfinite(back))
    np.testing.assert_allclose(back[1], verts[1], atol=1e-12)  # regular rows stay exact
    np.testing.assert_allclose(kin.lbs(back, w, M), posed, atol=1e-12)  # a preimage
    np.testing.assert_allclose(back[0], [0.3, 0, 0], atol=1e-12)  # the minimum-norm one


def test_lbs_batched_torch_and_gradients():
    rng = np.random.default_rng(4)
    bind = torch.tensor(rng.normal(size=(NUM_JOINTS, 3)))
    G = torch.tensor(kin.local_to_global(random_pose(rng, (5,)), PARENTS), requires_grad=True)
    posed = kin.posed_joints_from_rotations(G, bind, PARENTS)
    M = kin.lbs_matrices(G, posed, bind)
    w = torch.tensor(random_weights(rng, 50))
    verts = torch.tensor(rng.normal(size=(50, 3)))
    out = kin.lbs(verts, w, M)
    assert out.shape == (5, 50, 3)
    back = kin.inverse_lbs(out, w, M)
    torch.testing.assert_close(back, verts.expand(5, 50, 3), atol=1e-8, rtol=0)
    back.sum().backward()
    assert torch.isfinite(G.grad).all()


def test_inverse_bind_matrices():
    b = np.random.default_rng(5).normal(size=(NUM_JOINTS, 3))
    ibm = kin.inverse_bind_matrices(b)
    homog = np.concatenate([b, np.ones((NUM_JOINTS, 1))], 1)
    np.testing.assert_allclose(np.einsum("jab,jb->ja", ibm, homog), np.tile([0, 0, 0, 1.0], (NUM_JOINTS, 1)))
    # identity pose: M_j = T(b_j) T(-b_j) = I
    M = kin.lbs_matrices(np.tile(np.eye(3), (NUM_JOINTS, 1, 1)), b, b)
    np.testing.assert_allclose(M, np.tile(np.eye(4), (NUM_JOINTS, 1, 1)), atol=1e-12)


# ------------------------------------------------------------------ filter_weights


@SETTINGS
@given(seeds, st.integers(1, 5), st.floats(0.0, 0.6))
def test_filter_weights_properties(seed, k, threshold):
    rng = np.random.default_rng(seed)
    w = rng.random((200, NUM_JOINTS)) ** rng.uniform(1, 12)
    w[:5] = 0  # all-zero rows must not divide by zero
    w[5:10] = 0.01 * rng.random((5, NUM_JOINTS))  # nothing above the threshold (when it is >= 0.01)
    out = kin.filter_weights(w, k=k, threshold=threshold)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out.sum(1), 1.0, atol=1e-12)
    nz = (out > 0).sum(1)
    assert nz.max() <= k and nz.min() >= 1
    # the argmax always survives; every kept weight passed the threshold unless it is the fallback
    assert np.all(out[np.arange(len(w)), w.argmax(1)] > 0)
    kept_multi = nz > 1
    assert np.all((w[kept_multi] > threshold) | (out[kept_multi] == 0))


def test_filter_weights_example():
    w = np.array([[0.5, 0.25, 0.15, 0.1], [0.1, 0.1, 0.19, 0.61], [0.3, 0.3, 0.3, 0.1], [0.1, 0.12, 0.18, 0.6]])
    out = kin.filter_weights(w, k=3, threshold=0.2)
    np.testing.assert_allclose(out[0], [2 / 3, 1 / 3, 0, 0])
    np.testing.assert_allclose(out[1], [0, 0, 0, 1])
    np.testing.assert_allclose(out[2], [1 / 3, 1 / 3, 1 / 3, 0])
    # the fallback when nothing passes keeps only the argmax
    np.testing.assert_allclose(kin.filter_weights(w[3:] * 0.2, threshold=0.2), [[0, 0, 0, 1]])
    np.testing.assert_allclose(kin.filter_weights(np.zeros((1, 4))).sum(), 1.0)


# ------------------------------------------------------------------ normalisation


@pytest.mark.parametrize("axis", ["Y", "Z", "X", "-Y", "-Z", "-X", "+Z"])
def test_up_axis_rotation_is_proper_and_maps_up_to_y(axis):
    R = up_axis_rotation(axis)
    np.testing.assert_allclose(R @ R.T, np.eye(3))
    assert np.isclose(np.linalg.det(R), 1)
    sign = -1 if axis.startswith("-") else 1
    up = np.zeros(3)
    up["XYZ".index(axis[-1])] = sign
    np.testing.assert_allclose(R @ up, [0, 1, 0])


def test_z_up_front_maps_to_plus_z():
    # Blender characters face -Y; after Z-up -> Y-up they face +Z (Mixamo convention)
    np.testing.assert_allclose(up_axis_rotation("Z") @ [0, -1, 0], [0, 0, 1])


@SETTINGS
@given(seeds, st.sampled_from(["Y", "Z", "-X"]))
def test_normalization_round_trip_and_frame_rule(seed, axis):
    rng = np.random.default_rng(seed)
    verts = rng.normal(size=(100, 3)) * rng.uniform(0.1, 100, size=3) + rng.normal(size=3) * 50
    n = fit_normalization(verts, axis)
    x = n.apply(verts)
    lo, hi = x.min(0), x.max(0)
    np.testing.assert_allclose([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2], 0, atol=1e-9)
    np.testing.assert_allclose((hi - lo).max(), 1.0)
    np.testing.assert_allclose(n.invert(x), verts, atol=1e-9 * np.abs(verts).max())
    # torch points and dict round trip
    xt = n.apply(torch.tensor(verts))
    np.testing.assert_allclose(xt.numpy(), x)
    n2 = Normalization.from_dict(n.to_dict())
    np.testing.assert_allclose(n2.apply(verts), x)


def test_normalization_rotations_conjugate():
    n = fit_normalization(np.random.default_rng(0).normal(size=(10, 3)), "Z")
    Rf = rot.axis_rotation("Z", np.array(0.7))  # a yaw about the file's up axis
    Rn = n.apply_rotation(Rf)
    # a file-frame rotation about file-up is a network rotation about +Y
    np.testing.assert_allclose(Rn @ [0, 1, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(n.invert_rotation(Rn), Rf, atol=1e-12)


def test_fit_normalization_rejects_degenerate():
    with pytest.raises(InputError):
        fit_normalization(np.ones((5, 3)))
    with pytest.raises(InputError):
        fit_normalization(np.zeros((0, 3)))
    with pytest.raises(InputError):
        up_axis_rotation("W")


batch_shapes = st.lists(st.lists(st.sampled_from([0, 1, 2, 3, 5]), max_size=4), min_size=1, max_size=3)


@SETTINGS
@given(batch_shapes)
def test_broadcast_shapes_agrees_with_torch(shapes):
    try:
        want = torch.broadcast_shapes(*shapes)
    except RuntimeError:
        with pytest.raises(RuntimeError):
            kin._broadcast_shapes(*shapes)
        return
    got = kin._broadcast_shapes(*shapes)
    assert isinstance(got, torch.Size) and got == want


def test_kinematics_does_not_import_sympy():
    # torch.broadcast_shapes pulls in sympy (0.25-0.3 s per fresh process); the rig path must not.
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from autorig.geometry import kinematics as kin\n"
        "from autorig.skeleton import PARENTS\n"
        "J = len(PARENTS); L = np.tile(np.eye(3), (2, J, 1, 1)); off = np.random.default_rng(0).normal(size=(J, 3))\n"
        "G, p = kin.forward_kinematics(L, off, PARENTS)\n"
        "b = kin.bind_joints_from_pose(p, G, PARENTS)\n"
        "q = kin.posed_joints_from_rotations(G, b, PARENTS)\n"
        "M = kin.lbs_matrices(G, q, b); w = np.full((2, 5, J), 1.0 / J)\n"
        "kin.inverse_lbs(kin.lbs(np.zeros((2, 5, 3)), w, M), w, M)\n"
        "assert 'sympy' not in sys.modules, 'sympy was imported'\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
