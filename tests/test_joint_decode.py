"""Skeleton-aware heatmap decoding (autorig/models/joint_decode.py) on synthetic heatmaps."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from autorig.models.joint_decode import (PAD, DecodeParams, bone_length_prior, decode_joints, heatmap_peaks,
                                         height_prior,
                                         refine_peaks, structured_decode)
from autorig.models.jointnet import gaussian_heatmaps, heatmap_spec, jointnet_loss, symmetrise_pairs
from autorig.skeleton import FLIP_PERMUTATION, JOINT_INDEX, JOINT_NAMES, SYMMETRIC_PAIRS

R = 64                      # input grid; heatmaps are 32^3
ORIGIN = np.zeros(3)
VS = 1.0 / R                # the grid spans the unit cube
HS = heatmap_spec(ORIGIN, VS, R)

# A standing figure facing +Z with its left side at +X (the bind-frame convention), arms
# out, elbows and knees a little bent (knees forward), toes ahead of the ankles.
_HALF = {
    "Hips": (0.0, 0.45, 0.0), "Spine": (0.0, 0.52, 0.0), "Spine1": (0.0, 0.58, 0.0), "Spine2": (0.0, 0.64, 0.0),
    "Neck": (0.0, 0.74, 0.0), "Head": (0.0, 0.82, 0.0),
    # shoulders 4 heatmap voxels apart: two symmetric peaks closer than ~3 voxels merge into
    # one at this resolution, and then both sides share it (a known limit of the decoder)
    "Shoulder": (0.06, 0.71, 0.0), "Arm": (0.12, 0.71, 0.0), "ForeArm": (0.23, 0.70, -0.03),
    "Hand": (0.33, 0.70, 0.0), "UpLeg": (0.07, 0.43, 0.0), "Leg": (0.08, 0.25, 0.05),
    "Foot": (0.08, 0.08, 0.0), "ToeBase": (0.08, 0.05, 0.08),
}


def figure(yaw: float = 0.0, half: dict | None = None) -> np.ndarray:
    """(22, 3) world joints of the test figure (``half``: its left half and centre line, _HALF by
    default) turned by ``yaw`` about the grid's vertical centre line."""
    half = half or _HALF
    J = np.zeros((22, 3))
    for j, n in enumerate(JOINT_NAMES):
        if n.startswith("Left") or n.startswith("Right"):
            side = 1.0 if n.startswith("Left") else -1.0
            x, y, z = half[n.replace("Left", "").replace("Right", "")]
            J[j] = (side * x, y, z)
        else:
            J[j] = half[n]
    c, s = np.cos(yaw), np.sin(yaw)
    Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return J @ Ry.T + np.array([0.503, 0.0, 0.507])   # off the half-voxel grid: no tied peaks


def heatmaps(joints: np.ndarray, symmetric: bool = False) -> np.ndarray:
    """(22, 32, 32, 32) log-probabilities of Gaussians at the joints."""
    hm = torch.from_numpy(np.asarray(HS.world_to_grid(joints), dtype=np.float32))[None]
    g = gaussian_heatmaps(hm, R // 2, 1.6)
    if symmetric:
        g = symmetrise_pairs(g)
    return np.log(np.clip(g[0].numpy(), 1e-6, 1.0)).astype(np.float64)


def params(**kw) -> DecodeParams:
    mu, sd = bone_length_prior(figure()[None])
    return DecodeParams(log_ratio_mean=mu, log_ratio_std=sd, **kw)


def decode(logp, prm=None) -> np.ndarray:
    idx = structured_decode(logp, None, ORIGIN, VS, R, prm or params())
    return np.asarray(HS.grid_to_world(idx))


def err_voxels(pred, gt) -> np.ndarray:
    return np.linalg.norm(pred - gt, axis=-1) / HS.voxel_size


def test_bone_length_prior_is_scale_free():
    J = figure()
    mu, sd = bone_length_prior(np.stack([J, 2.5 * J]))
    mu1, _ = bone_length_prior(J[None])
    np.testing.assert_allclose(mu, mu1, atol=1e-12)
    np.testing.assert_allclose(sd[1:], 0.0, atol=1e-12)
    torso = np.linalg.norm(J[JOINT_INDEX["Neck"]] - J[JOINT_INDEX["Hips"]])
    hand = JOINT_INDEX["LeftHand"]
    assert np.isclose(np.exp(mu[hand]), np.linalg.norm(J[hand] - J[JOINT_INDEX["LeftForeArm"]]) / torso)


def test_peaks_are_sorted_local_maxima_and_padded():
    J = figure()
    logp = heatmaps(J, symmetric=True)
    idx, score = heatmap_peaks(logp, None, 3)
    assert idx.shape == (22, 3, 3) and score.shape == (22, 3)
    assert np.all(np.diff(score, axis=1) <= 1e-6)
    la, ra = JOINT_INDEX["LeftHand"], JOINT_INDEX["RightHand"]
    # a symmetric hand heatmap has exactly its two peaks; the third slot is padding
    g = np.asarray(HS.world_to_grid(J[[la, ra]]))
    found = idx[la, :2].astype(float)
    assert min(np.abs(found[0] - g[0]).max(), np.abs(found[0] - g[1]).max()) <= 0.5
    assert score[la, 1] > -1.0 and score[la, 2] == PAD


def test_refine_recovers_sub_voxel_position():
    J = figure()
    logp = heatmaps(J)
    idx = np.round(np.asarray(HS.world_to_grid(J))).astype(np.int64)
    got = refine_peaks(logp, idx)
    # a sampled log-Gaussian is exactly a parabola: the refinement is exact within +-0.5
    np.testing.assert_allclose(got, np.asarray(HS.world_to_grid(J)), atol=1e-6)


@settings(max_examples=12, deadline=None)
@given(st.floats(-np.pi, np.pi))
def test_labelled_heatmaps_decode_to_the_joints(yaw):
    J = figure(yaw)
    assert err_voxels(decode(heatmaps(J)), J).max() < 0.05


@settings(max_examples=16, deadline=None)
@given(st.floats(-np.pi, np.pi))
def test_symmetric_heatmaps_get_sides_from_the_facing_cue(yaw):
    """Left and right channels identical (the network did not say which side): the
    decoder must still name the sides right, from the knees and toes, at any facing."""
    J = figure(yaw)
    pred = decode(heatmaps(J, symmetric=True))
    assert err_voxels(pred, J).max() < 0.05


def test_without_the_facing_cue_symmetric_heatmaps_are_a_coin_toss():
    """Contrast: with w_face = 0 the decoder's side choice cannot follow the figure,
    so across facings it must get some of them mirrored."""
    wrong = 0
    for yaw in np.linspace(-np.pi, np.pi, 8, endpoint=False):
        J = figure(yaw)
        pred = decode(heatmaps(J, symmetric=True), params(w_face=0.0))
        wrong += int(err_voxels(pred, J).max() > 1.0)
    assert wrong >= 2


def test_argmax_on_symmetric_heatmaps_puts_both_sides_on_one_limb():
    """Why the skeleton decoder exists: per-heatmap argmax gives one peak to both sides."""
    J = figure(0.3)
    logp = torch.from_numpy(heatmaps(J, symmetric=True)).float()[None]
    sdf = -torch.ones((1, R, R, R)) * VS
    got = decode_joints(logp, sdf, ORIGIN[None], np.array([VS]), R, {"method": "argmax"})[0]
    for a, b in SYMMETRIC_PAIRS:
        assert np.linalg.norm(got[a] - got[b]) < 1e-6
    sk = decode_joints(logp, sdf, ORIGIN[None], np.array([VS]), R, {"method": "skeleton", **params().to_dict()})[0]
    assert err_voxels(sk, J).max() < 0.05


def test_decoder_prefers_a_plausible_limb_over_a_slightly_stronger_stray_peak():
    """A hand heatmap that also fires, a little more strongly, near the hip: the length
    prior must keep the hand at the end of the forearm."""
    J = figure()
    logp = heatmaps(J)
    hand = JOINT_INDEX["LeftHand"]
    stray = J[JOINT_INDEX["LeftUpLeg"]] + np.array([0.06, 0.0, 0.0])
    bump = heatmaps(np.repeat(stray[None], 22, 0))[hand] + 0.3
    logp[hand] = np.maximum(logp[hand], bump)
    sdf = -torch.ones((1, R, R, R)) * VS
    t = torch.from_numpy(logp).float()[None]
    argmax = decode_joints(t, sdf, ORIGIN[None], np.array([VS]), R, {"method": "argmax"})[0]
    assert err_voxels(argmax, J)[hand] > 3.0            # alone, the stray peak wins
    assert err_voxels(decode(logp), J)[hand] < 0.05


def test_symmetrise_pairs_is_mirror_invariant_and_idempotent():
    g = torch.rand(2, 22, 4, 4, 4)
    s = symmetrise_pairs(g)
    flip = list(FLIP_PERMUTATION)
    torch.testing.assert_close(s, s[:, flip])
    torch.testing.assert_close(symmetrise_pairs(s), s)
    torch.testing.assert_close(s[:, 0], g[:, 0])       # midline joints untouched
    assert torch.all(s >= g)


def test_loss_refuses_soft_argmax_with_symmetric_pairs():
    out = [torch.zeros(1, 22, 4, 4, 4)]
    with pytest.raises(ValueError):
        jointnet_loss(out, torch.full((1, 22, 3), 1.5), 1.0, integral_weight=0.1, symmetric_pairs=True)


def test_unknown_decode_method_is_refused():
    logp = torch.zeros(1, 22, 32, 32, 32)
    with pytest.raises(ValueError):
        decode_joints(logp, torch.zeros(1, R, R, R), ORIGIN[None], np.array([VS]), R, {"method": "mean"})


def test_decode_params_round_trip():
    p = params(k=5, w_face=3.0)
    q = DecodeParams.from_dict(p.to_dict())
    assert q.k == 5 and q.w_face == 3.0
    np.testing.assert_allclose(q.log_ratio_mean, p.log_ratio_mean)


def test_tta_logits_are_exactly_equivariant_for_any_network():
    """Averaging over the 8 grid symmetries makes any network's output equivariant: a turned
    (or mirrored) input gives the turned (or mirrored, sides swapped) heatmaps."""
    from autorig.models.jointnet import JointNet, _turn, tta_logits, yaw90_sample

    torch.manual_seed(0)
    net = JointNet(resolution=16, channels=4, stacks=1, depth=1, stem="strided").eval()
    x = torch.randn(1, 1, 16, 16, 16)
    base = tta_logits(net, x)
    assert base.shape == (1, 22, 8, 8, 8)
    # the turn helper is the augmentation's exact voxel permutation
    s = x[0, 0].numpy()
    np.testing.assert_array_equal(_turn(x[0, 0], 1).numpy(), yaw90_sample(s, np.zeros((22, 3)), 1)[0])
    for k in (1, 2, 3):
        torch.testing.assert_close(tta_logits(net, _turn(x, k)), _turn(base, k), atol=1e-5, rtol=1e-5)
    flipped = tta_logits(net, torch.flip(x, dims=[-3]))
    torch.testing.assert_close(flipped, torch.flip(base, dims=[-3])[:, list(FLIP_PERMUTATION)], atol=1e-5, rtol=1e-5)
    with torch.no_grad():
        plain = net(x)[-1]
    assert (plain - base).abs().max() > 1e-3       # and it is not the plain output


def _segment_mask(J: np.ndarray, radius_vox: float, blobs=()) -> np.ndarray:
    """(32, 32, 32) bool: heatmap voxels within ``radius_vox`` voxels of a bone of ``J`` or of a blob centre."""
    from autorig.skeleton import PARENTS

    r = R // 2
    g = np.stack(np.meshgrid(*[np.arange(r)] * 3, indexing="ij"), -1).reshape(-1, 3).astype(np.float64)
    X = np.asarray(HS.grid_to_world(g))
    d = np.full(len(X), np.inf)
    for c, p in enumerate(PARENTS):
        if p < 0:
            continue
        a, b = J[p], J[c]
        t = np.clip(((X - a) @ (b - a)) / max(np.dot(b - a, b - a), 1e-12), 0, 1)
        d = np.minimum(d, np.linalg.norm(X - (a + t[:, None] * (b - a)), axis=-1))
    for c in blobs:
        d = np.minimum(d, np.linalg.norm(X - c, axis=-1))
    return (d < radius_vox * HS.voxel_size).reshape(r, r, r)


def test_bone_outside_the_volume_costs_when_asked():
    """A detached prop (a blob hanging below the elbow, at forearm length) holds a
    slightly stronger left-hand peak: by bone length and score alone the hand goes there,
    but the forearm would cross empty space; with ``w_out`` the hand stays on the arm."""
    J = figure()
    lh, lf = JOINT_INDEX["LeftHand"], JOINT_INDEX["LeftForeArm"]
    forearm = np.linalg.norm(J[lh] - J[lf])
    prop = J[lf] + forearm * np.array([0.0, -1.0, 0.0])     # below the elbow, off the body
    mask = _segment_mask(J, 1.2, blobs=[prop])
    assert mask[tuple(np.rint(np.asarray(HS.world_to_grid(prop[None]))[0]).astype(int))]
    Js = J.copy()
    Js[lh] = prop
    logp = np.logaddexp(heatmaps(J), np.where(np.arange(22)[:, None, None, None] == lh, heatmaps(Js) + 0.5, -50.0))
    plain = np.asarray(HS.grid_to_world(structured_decode(logp, mask, ORIGIN, VS, R, params())))
    kept = np.asarray(HS.grid_to_world(structured_decode(logp, mask, ORIGIN, VS, R, params(w_out=10.0))))
    assert err_voxels(plain, J)[lh] > 2.0          # the contrast: the prop wins without the term
    assert err_voxels(kept, J).max() < 0.5


# ------------------------------------------------------------------------------ height prior


def test_height_prior_is_zero_at_each_joints_usual_height_and_pools_sides_and_kinds():
    rng = np.random.default_rng(0)
    J = figure()
    # kind "a": 50 poses of the figure; kind "b": 5 poses with the left hand raised over the head
    poses = np.repeat(J[None], 55, 0)
    poses[..., [0, 2]] += rng.normal(0, 0.005, (55, 22, 2))
    poses[50:, JOINT_INDEX["LeftHand"], 1] = 0.95
    y_range = np.tile([0.0, 1.0], (55, 1))
    kinds = ["a"] * 50 + ["b"] * 5
    c = height_prior(poses, y_range, kinds, bins=20, eps=1e-3)
    assert c.shape == (22, 20) and (c >= 0).all()
    assert np.allclose(c.min(1), 0.0)
    hips = JOINT_INDEX["Hips"]
    assert c[hips, int(0.45 * 20)] == 0.0 and c[hips, 19] > 6.0        # never seen at the top
    np.testing.assert_allclose(c, c[list(FLIP_PERMUTATION)])          # sides pooled
    lh = JOINT_INDEX["LeftHand"]
    # each kind weighs the same: kind b's 5 raised left hands are half the left hand's vote and
    # a quarter once the sides are pooled, so p(top) / p(usual) = 1/3 (by pose count: 1/21)
    assert abs(c[lh, 19] - np.log(3.0)) < 0.01 and c[lh, int(0.70 * 20)] == 0.0


def test_height_term_keeps_the_hips_out_of_the_head():
    """A stray Hips peak in the head, a little stronger than the true one (what a big-headed
    game character makes the network do); with the bone-length prior off, only the height
    term can tell."""
    J = figure()
    hips = JOINT_INDEX["Hips"]
    stray = J[JOINT_INDEX["Head"]] + np.array([0.0, 0.06, 0.0])
    logp = heatmaps(J)
    bump = heatmaps(np.repeat(stray[None], 22, 0))[hips] + 0.5
    logp[hips] = np.maximum(logp[hips], bump)
    table = height_prior(J[None], np.array([[0.0, 1.0]]))
    off = decode(logp, params(w_len=0.0, height_cost=table))
    assert err_voxels(off, J)[hips] > 5.0                               # the contrast
    np.testing.assert_allclose(off, decode(logp, params(w_len=0.0)))      # zero weight: as before
    on = decode(logp, params(w_len=0.0, w_height=1.0, height_cost=table))
    assert err_voxels(on, J)[hips] < 0.05
    q = DecodeParams.from_dict(params(w_height=1.0, height_cost=table).to_dict())
    np.testing.assert_allclose(q.height_cost, table, atol=1e-4)


_LEGS = ([JOINT_INDEX[n] for n in ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase")],
         [JOINT_INDEX[n] for n in ("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase")])
_ARMS = ([JOINT_INDEX[n] for n in ("LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand")],
         [JOINT_INDEX[n] for n in ("RightShoulder", "RightArm", "RightForeArm", "RightHand")])


@settings(max_examples=40, deadline=None)
@given(st.floats(-np.pi, np.pi), st.integers(0, 3), st.floats(0.02, 0.2))
def test_crossing_is_zero_for_separate_chains_and_the_stray_share_for_swapped_joints(yaw, j, gap):
    """Two chains a mirror apart never cross; taking joint j from the other chain costs the
    swapped joint's offset (twice the half gap), in any facing, and the answer is symmetric."""
    from autorig.models.joint_decode import _crossing

    c, s = np.cos(yaw), np.sin(yaw)
    Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    a = np.array([[gap, 0.45, 0.0], [gap, 0.25, 0.05], [gap, 0.08, 0.0], [gap, 0.05, 0.08]])
    b = a * np.array([-1.0, 1.0, 1.0])
    a2, b2 = a.copy(), b.copy()
    a2[j], b2[j] = b[j], a[j]
    pos = np.stack([a, b, a2, b2]) @ Ry.T
    got = _crossing(pos, np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(got, got.T, atol=1e-12)
    assert got[0, 1] < 1e-9 and got[2, 3] == pytest.approx(2 * gap, rel=1e-6)


def test_crossing_term_keeps_each_leg_whole():
    """Wide-stance legs and a bone-length prior that fits a chain taking the other leg's knee
    (a stand-in for the heatmaps and proportions of game characters that make the decoder do
    so): the pairing alone crosses the legs at the knee; with w_cross it keeps them whole."""
    J = figure()
    left, right = _LEGS
    Jc = J.copy()
    Jc[left[1]], Jc[right[1]] = J[right[1]], J[left[1]]
    mu, sd = bone_length_prior(Jc[None])
    logp = heatmaps(J, symmetric=True)
    off = decode(logp, DecodeParams(log_ratio_mean=mu, log_ratio_std=sd, w_len=0.3))
    assert err_voxels(off, J)[left + right].max() > 4.0                   # the contrast: crossed
    same = decode(logp, DecodeParams(log_ratio_mean=mu, log_ratio_std=sd, w_len=0.3, w_cross=10.0,
                                     cross_parts="Arm"))
    np.testing.assert_allclose(same, off)                               # arms only: legs as before
    on = decode(logp, DecodeParams(log_ratio_mean=mu, log_ratio_std=sd, w_len=0.3, w_cross=10.0))
    assert err_voxels(on, J).max() < 0.05
    assert DecodeParams.from_dict(params(w_cross=2.0, cross_parts="Leg").to_dict()).w_cross == 2.0


@settings(max_examples=24, deadline=None)
@given(st.floats(-np.pi, np.pi))
def test_elbow_cue_points_forward_and_ignores_which_arm_is_which(yaw):
    """Forearms bend forward: the cue of the test figure's arms agrees with its facing at any
    yaw, is the same for either order of the two arms, and is zero for straight arms."""
    from autorig.models.joint_decode import _elbow_cue

    J = figure(yaw)
    arms = np.stack([J[list(_ARMS[0])], J[list(_ARMS[1])]])
    up = np.array([0.0, 1.0, 0.0])
    forward = np.array([np.sin(yaw), 0.0, np.cos(yaw)])
    cue = _elbow_cue(arms, up)
    assert np.dot(cue, forward) > 0.9 * np.linalg.norm(cue) > 0
    np.testing.assert_allclose(_elbow_cue(arms[::-1], up), cue, atol=1e-12)
    straight = arms.copy()
    straight[:, 2] = 0.5 * (straight[:, 1] + straight[:, 3])
    assert np.linalg.norm(_elbow_cue(straight, up)) < 1e-9


def test_elbow_cue_names_the_sides_when_the_legs_say_nothing():
    """Straight legs with the toes pointing down give the knee/toe cue nothing to read, so
    symmetric heatmaps leave the sides to chance across facings; bent elbows name them."""
    half = {**_HALF, "Leg": (0.08, 0.25, 0.0), "ToeBase": (0.08, 0.04, 0.0), "ForeArm": (0.23, 0.70, -0.09)}
    figs = [figure(y, half) for y in np.linspace(-np.pi, np.pi, 8, endpoint=False)]
    mu, sd = bone_length_prior(figs[0][None])
    prm = lambda **kw: DecodeParams(log_ratio_mean=mu, log_ratio_std=sd, **kw)
    wrong = sum(int(err_voxels(decode(heatmaps(J, symmetric=True), prm()), J).max() > 1.0) for J in figs)
    assert wrong >= 2                                                     # the contrast
    for J in figs:
        assert err_voxels(decode(heatmaps(J, symmetric=True), prm(w_elbow=10.0)), J).max() < 0.05
        # its own weight: the elbow cue counts without the knee/toe cue too
        assert err_voxels(decode(heatmaps(J, symmetric=True), prm(w_elbow=10.0, w_face=0.0)), J).max() < 0.05


def _cylinder(axis, rho_vox, R=40):
    """An infinite cylinder of radius ``rho_vox`` voxels through the centre of an R^3 grid of
    the unit cube: its exact SDF at the voxel centres, the grid's origin and voxel size."""
    vs = 1.0 / R
    c = (np.arange(R) + 0.5) * vs
    P = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1) - 0.5
    d = np.linalg.norm(P - (P @ axis)[..., None] * axis, axis=-1)
    return (d - rho_vox * vs)[None], np.zeros((1, 3)), np.array([vs])


@settings(max_examples=30, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(0.0, 2.5), st.floats(0, 2 * np.pi),
       st.floats(0.0, 0.5))
def test_centre_joints_moves_a_joint_onto_the_limbs_axis_and_only_across_it(ax, ay, az, off_vox, phi, lam):
    """An elbow up to 2.5 voxels off the axis of a cylindrical arm (its shoulder and hand on the
    axis) comes back to within a voxel of it (the trilinear SDF is deepest at the voxel centres,
    which need not lie on the axis); the move is across the bone and no longer than the disc's radius;
    the other joints stay."""
    from autorig.models.joint_decode import centre_joints

    axis = np.array([ax, ay, az])
    if np.linalg.norm(axis) < 0.1:
        axis = np.array([0.0, 1.0, 0.0])
    axis /= np.linalg.norm(axis)
    sdf, origin, vs = _cylinder(axis, rho_vox=6.0)
    e1 = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 0, 1.0])
    e1 /= np.linalg.norm(e1)
    perp = np.cos(phi) * e1 + np.sin(phi) * np.cross(axis, e1)
    J = np.full((1, 22, 3), 0.5)
    a, f, h = JOINT_INDEX["LeftArm"], JOINT_INDEX["LeftForeArm"], JOINT_INDEX["LeftHand"]
    J[0, a], J[0, h] = 0.5 - 0.25 * axis, 0.5 + 0.25 * axis
    J[0, f] = 0.5 + off_vox * vs[0] * perp
    out = centre_joints(J, sdf, origin, vs, [f], radius_voxels=3.0, lam=lam)
    np.testing.assert_array_equal(np.delete(out, f, axis=1), np.delete(J, f, axis=1))
    shift = out[0, f] - J[0, f]
    assert abs(np.dot(shift, axis)) < 1e-9 and np.linalg.norm(shift) <= 3.0 * vs[0] + 1e-12
    dist = lambda p: np.linalg.norm((p - 0.5) - np.dot(p - 0.5, axis) * axis)
    assert dist(out[0, f]) < 1.0 * vs[0]


def test_centre_joints_leaves_a_joint_with_no_inside_point_and_decode_joints_applies_it():
    """A joint outside the limb by more than the disc's radius stays where it is; decode_joints
    with ``centre_voxels`` is decode_joints then centre_joints, and 0 leaves it off."""
    from autorig.models.joint_decode import CENTRE_JOINTS, centre_joint_indices, centre_joints

    axis = np.array([0.0, 1.0, 0.0])
    sdf, origin, vs = _cylinder(axis, rho_vox=3.0)
    J = np.full((1, 22, 3), 0.5)
    J[0, JOINT_INDEX["LeftArm"], 1], J[0, JOINT_INDEX["LeftHand"], 1] = 0.25, 0.75
    J[0, JOINT_INDEX["LeftForeArm"]] = (0.5 + 8 * vs[0], 0.5, 0.5)
    out = centre_joints(J, sdf, origin, vs, [JOINT_INDEX["LeftForeArm"]], radius_voxels=3.0)
    np.testing.assert_array_equal(out, J)
    assert centre_joint_indices("ForeArm,Neck") == sorted([JOINT_INDEX["LeftForeArm"], JOINT_INDEX["RightForeArm"],
                                                           JOINT_INDEX["Neck"]])
    with pytest.raises(ValueError, match="unknown joint"):
        centre_joint_indices("Elbow")

    Jf = figure(0.3)
    logits = torch.from_numpy(heatmaps(Jf))[None]
    P = np.stack(np.meshgrid(*(np.arange(R) + 0.5,) * 3, indexing="ij"), -1) * VS
    # a body: the union of balls of 0.04 around the figure's joints and bone midpoints
    pts = np.concatenate([Jf, 0.5 * (Jf + Jf[[max(p, 0) for p in range(22)]])])
    body = torch.from_numpy((np.linalg.norm(P[..., None, :] - pts, axis=-1).min(-1) - 0.04).astype(np.float32))[None]
    cfg = {**params().to_dict(), "method": "skeleton"}
    plain = decode_joints(logits, body, ORIGIN[None], np.array([VS]), R, cfg)
    on = decode_joints(logits, body, ORIGIN[None], np.array([VS]), R, {**cfg, "centre_voxels": 1.5})
    want = centre_joints(plain, body.numpy(), ORIGIN[None], np.array([VS]), centre_joint_indices(CENTRE_JOINTS), 1.5)
    np.testing.assert_allclose(on, want)
    assert not np.allclose(on, plain)
    np.testing.assert_array_equal(decode_joints(logits, body, ORIGIN[None], np.array([VS]), R,
                                                {**cfg, "centre_voxels": 0.0}), plain)
