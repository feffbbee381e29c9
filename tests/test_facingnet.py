"""FacingNet (autorig/models/facingnet.py) and the decoder's use of its facing."""
from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from autorig.models.facingnet import FacingNet, _turn_vec, facing_agreement, facing_loss, predict_facing
from autorig.models.jointnet import _turn, facing_target
from autorig.skeleton import FLIP_PERMUTATION
from test_joint_decode import HS, ORIGIN, R, VS, err_voxels, figure, heatmaps, params

from autorig.models.joint_decode import structured_decode


def _yaw(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def test_target_of_the_bind_convention_is_plus_z():
    """The test figure faces +Z with its left at +X (the Mixamo bind convention)."""
    f = facing_target(torch.from_numpy(figure())[None])[0].numpy()
    np.testing.assert_allclose(f, [0.0, 0.0, 1.0], atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(0.2, 5.0), st.lists(st.floats(-2, 2), min_size=3, max_size=3))
def test_target_turns_with_the_body_and_ignores_scale_and_translation(yaw, scale, shift):
    J = figure()
    f0 = facing_target(torch.from_numpy(J)[None])[0].numpy()
    J2 = scale * J @ _yaw(yaw).T + np.asarray(shift)
    f2 = facing_target(torch.from_numpy(J2)[None])[0].numpy()
    np.testing.assert_allclose(f2, _yaw(yaw) @ f0, atol=1e-9)


@settings(max_examples=10, deadline=None)
@given(st.floats(-np.pi, np.pi))
def test_target_of_a_mirrored_body_is_the_mirrored_target(yaw):
    """Mirroring x and swapping the labels (the dataset's flip augmentation) mirrors the
    target: the net is trained on what a mirrored character really faces."""
    J = figure(yaw)
    M = np.diag([-1.0, 1.0, 1.0])
    Jm = (J @ M.T)[list(FLIP_PERMUTATION)]
    f = facing_target(torch.from_numpy(J)[None])[0].numpy()
    fm = facing_target(torch.from_numpy(Jm)[None])[0].numpy()
    np.testing.assert_allclose(fm, M @ f, atol=1e-9)


def test_turn_vec_matches_the_grid_turn():
    """A quarter turn of a direction is the turn the grid's voxels get (jointnet._turn): a
    one-voxel blob moved along a vector lands where the turned vector says."""
    x = torch.zeros(1, 1, 8, 8, 8)
    x[..., 3, 3, 3] = 1.0
    y = x.clone()
    y[..., 5, 3, 4] = 1.0          # blob B = A + (2, 0, 1)
    for k in range(4):
        a = torch.nonzero(_turn(x, k)[0, 0])[0].double()
        b = [p for p in torch.nonzero(_turn(y, k)[0, 0]).double() if not torch.equal(p, a)][0]
        np.testing.assert_allclose((b - a).numpy(), _turn_vec(torch.tensor([2.0, 0.0, 1.0]), k).numpy())


def test_test_time_averaging_is_exactly_equivariant():
    torch.manual_seed(0)
    net = FacingNet(width=2, hidden=8, resolution=32).eval()
    x = torch.randn(2, 1, 32, 32, 32)
    base = predict_facing(net, x)
    # the mean of 8 unit vectors: at most 1 long, exactly 1 only when the views agree
    assert torch.all(base.norm(dim=-1) <= 1.0 + 1e-6)
    torch.testing.assert_close(predict_facing(net, x, tta=False).norm(dim=-1), torch.ones(2))
    for k in range(1, 4):
        torch.testing.assert_close(predict_facing(net, _turn(x, k)), _turn_vec(base, k), atol=1e-5, rtol=1e-5)
    mirrored = predict_facing(net, torch.flip(x, dims=[-3]))
    torch.testing.assert_close(mirrored, base * torch.tensor([-1.0, 1.0, 1.0]), atol=1e-5, rtol=1e-5)


def test_a_small_net_learns_the_facing_of_a_turned_asymmetric_shape():
    """Learning, not just plumbing: a box with a nose, turned by quarter turns and
    mirrored, its facing learned to > 95% right sides in a few hundred steps."""
    torch.manual_seed(0)
    g = torch.zeros(1, 1, 16, 16, 16) + 1.0
    g[..., 5:11, 2:14, 6:10] = -1.0           # body
    g[..., 7:9, 10:12, 10:13] = -1.0          # nose at +z, high up
    g[..., 6:10, 2:4, 10:12] = -1.0           # toes at +z, low down
    fwd = torch.tensor([0.0, 0.0, 1.0])
    views, targets = [], []
    for m in (False, True):
        gm = torch.flip(g, dims=[-3]) if m else g
        fm = fwd * torch.tensor([-1.0, 1.0, 1.0]) if m else fwd
        for k in range(4):
            views.append(_turn(gm, k))
            targets.append(_turn_vec(fm, k))
    X, T = torch.cat(views), torch.stack(targets)
    net = FacingNet(width=4, hidden=16, resolution=16)
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    for _ in range(150):
        noisy = X + 0.1 * torch.randn_like(X)
        loss = facing_loss(net(noisy), T)
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.eval()
    with torch.no_grad():
        cos = facing_agreement(net(X).numpy(), T.numpy(), np.tile([0.0, 1.0, 0.0], (len(X), 1)))
    assert (cos > 0.7).mean() > 0.95, cos


def test_agreement_is_measured_in_the_torso_plane():
    up = np.array([[0.0, 1.0, 0.0]])
    # a prediction tilted up/down but pointing the right way is a full agreement
    assert np.isclose(facing_agreement(np.array([[0.0, 5.0, 1.0]]), np.array([[0.0, 0.0, 1.0]]), up)[0], 1.0)
    assert np.isclose(facing_agreement(np.array([[0.0, 0.0, -1.0]]), np.array([[0.0, 0.0, 1.0]]), up)[0], -1.0)


def _decode(logp, facing, **kw):
    idx = structured_decode(logp, None, ORIGIN, VS, R, params(**kw), facing)
    return np.asarray(HS.grid_to_world(idx))


@settings(max_examples=12, deadline=None)
@given(st.floats(-np.pi, np.pi))
def test_decoder_names_sides_by_the_facing_alone(yaw):
    """Symmetric heatmaps (no side labels) and no knee/toe cue (w_face = 0): the facing
    names the sides, and the reversed facing names them the other way round."""
    J = figure(yaw)
    logp = heatmaps(J, symmetric=True)
    fwd = _yaw(yaw) @ np.array([0.0, 0.0, 1.0])
    good = _decode(logp, fwd, w_face=0.0, w_facenet=10.0)
    assert err_voxels(good, J).max() < 0.05
    bad = _decode(logp, -fwd, w_face=0.0, w_facenet=10.0)
    Jm = J[list(FLIP_PERMUTATION)]
    assert err_voxels(bad, Jm).max() < 0.05


def test_facing_is_ignored_with_zero_weight():
    J = figure(0.7)
    logp = heatmaps(J, symmetric=True)
    fwd = _yaw(0.7) @ np.array([0.0, 0.0, 1.0])
    a = _decode(logp, -fwd, w_face=10.0, w_facenet=0.0)
    b = _decode(logp, None, w_face=10.0)
    np.testing.assert_array_equal(a, b)


@settings(max_examples=12, deadline=None)
@given(st.floats(-np.pi, np.pi), st.booleans())
def test_side_keeping_term_keeps_an_exact_decode_exact(yaw, flip_facing):
    """The side-keeping reward reads only the left-right axis: with either sign of the facing
    (and w_facenet 0, so the knee/toe cue names the sides) the figure decodes exactly."""
    J = figure(yaw)
    logp = heatmaps(J, symmetric=True)
    fwd = _yaw(yaw) @ np.array([0.0, 0.0, 1.0])
    got = _decode(logp, -fwd if flip_facing else fwd, w_side=10.0)
    assert err_voxels(got, J).max() < 0.05



def test_facing_from_raw_sdf_uses_the_nets_own_clip_and_resolution():
    import pytest

    from autorig.models.facingnet import facing_from_sdf
    from autorig.models.jointnet import sdf_to_input

    torch.manual_seed(1)
    net = FacingNet(width=2, hidden=8, resolution=32, clip_voxels=4.0).eval()
    sdf = 0.05 * torch.randn(1, 32, 32, 32)
    want = predict_facing(net, sdf_to_input(sdf, torch.tensor([0.01]), 4.0)[:, None])
    torch.testing.assert_close(facing_from_sdf(net, sdf, 0.01), want)
    # JointNet's clip (8 voxels) would give another input, so another answer
    assert not torch.allclose(predict_facing(net, sdf_to_input(sdf, torch.tensor([0.01]), 8.0)[:, None]), want)
    with pytest.raises(ValueError, match="trained at 32"):
        facing_from_sdf(net, torch.zeros(1, 16, 16, 16), 0.01)
