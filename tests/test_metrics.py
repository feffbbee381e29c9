"""Metric tests against hand-computed cases."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autorig import skeleton as sk
from autorig.evaluate import metrics as M


def _tpose(height: float = 1.7) -> np.ndarray:
    """A plausible 22-joint T-pose (Y up, facing +Z, left along +X), height-scaled."""
    j = np.zeros((22, 3))
    named = {
        "Hips": (0, 0.55, 0), "Spine": (0, 0.62, 0), "Spine1": (0, 0.69, 0), "Spine2": (0, 0.76, 0),
        "Neck": (0, 0.85, 0), "Head": (0, 0.92, 0),
        "LeftShoulder": (0.04, 0.82, 0), "LeftArm": (0.12, 0.82, 0), "LeftForeArm": (0.28, 0.82, 0),
        "LeftHand": (0.43, 0.82, 0),
        "LeftUpLeg": (0.09, 0.52, 0), "LeftLeg": (0.09, 0.28, 0), "LeftFoot": (0.09, 0.05, 0),
        "LeftToeBase": (0.09, 0.01, 0.1),
    }
    for n, p in named.items():
        j[sk.JOINT_INDEX[n]] = p
        if n.startswith("Left"):
            q = (-p[0], p[1], p[2])
            j[sk.JOINT_INDEX["Right" + n[4:]]] = q
    return j * height


def test_identical_skeletons_score_zero_and_full():
    gt = _tpose()
    h = 1.7
    tol = np.full(22, 0.05)
    assert M.mpjpe(gt, gt, h) == 0.0
    assert M.s_emd(gt, gt, h) == pytest.approx(0.0, abs=1e-12)
    assert M.joint_iou_pr(gt, gt, tol) == {"iou": 1.0, "precision": 1.0, "recall": 1.0}
    assert M.cd_j2j(gt, gt, h) == 0.0
    assert M.cd_j2b(gt, gt, h) == pytest.approx(0.0, abs=1e-12)
    assert M.cd_b2b(gt, gt, h) == pytest.approx(0.0, abs=1e-12)


def test_shift_gives_that_mpjpe_and_semd():
    gt = _tpose()
    h = 1.7
    off = np.array([0.03, 0.04, 0.0])  # |off| = 0.05
    pred = gt + off
    assert M.mpjpe(pred, gt, h) == pytest.approx(0.05 / h)
    np.testing.assert_allclose(M.per_joint_error(pred, gt, h), 0.05 / h)
    # A rigid translation t moves every sample point by t; any bijection's mean distance is
    # at least |mean displacement| = |t| (Jensen), and the identity pairing attains it.
    assert M.s_emd(pred, gt, h) == pytest.approx(0.05 / h, rel=1e-9)
    assert M.cd_j2j(pred, gt, h) <= 0.05 / h + 1e-12


def test_batched_mpjpe():
    gt = np.stack([_tpose(), _tpose()])
    pred = gt.copy()
    pred[1] += np.array([0.0, 0.1, 0.0])
    np.testing.assert_allclose(M.mpjpe(pred, gt, np.array([1.0, 2.0])), [0.0, 0.05])


def test_semd_symmetric_and_reacts():
    rng = np.random.default_rng(0)
    a = _tpose() + rng.normal(0, 0.03, (22, 3))
    b = _tpose() + rng.normal(0, 0.03, (22, 3))
    ab = M.s_emd(a, b, 1.7)
    ba = M.s_emd(b, a, 1.7)
    assert ab == pytest.approx(ba, rel=1e-12)
    assert ab > 0.005


def test_bone_points_even_by_length_and_symmetric():
    joints = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 2.0, 0]])
    pts = M.sample_bone_points(joints, [-1, 0, 1], n=300)
    assert pts.shape == (300, 3)
    on_first = np.abs(pts[:, 1]) < 1e-12
    assert on_first.sum() == 100  # lengths 1 and 2 -> 100 and 200 points
    # Midpoint rule: spacing 1/100, first point 0.005 from either end (symmetric).
    xs = np.sort(pts[on_first, 0])
    np.testing.assert_allclose(xs, (np.arange(100) + 0.5) / 100)
    # Reversing the chain (same bones, opposite directions) gives the same point set.
    rev = M.sample_bone_points(joints[::-1].copy(), [1, 2, -1], n=300)
    np.testing.assert_allclose(np.sort(rev, axis=0), np.sort(pts, axis=0), atol=1e-12)
    per_bone = M.sample_bone_points(joints, [-1, 0, 1], n=300, allocation="per_bone")
    assert (np.abs(per_bone[:, 1]) < 1e-12).sum() == 150


def test_tolerance_on_cylinder_is_its_radius():
    import trimesh

    r = 0.3
    cyl = trimesh.creation.cylinder(radius=r, height=3.0, sections=256)
    # A three-joint chain on the cylinder's axis (z); rays perpendicular to z.
    joints = np.array([[0, 0, -0.5], [0, 0, 0.0], [0, 0, 0.5]])
    tol = M.local_shape_diameter(cyl.vertices, cyl.faces, joints, parents=[-1, 0, 1])
    # The 256-gon's inradius is r cos(pi/256); rays land between inradius and r.
    assert np.all(tol <= r + 1e-9)
    assert np.all(tol >= r * np.cos(np.pi / 256) - 1e-9)


def test_tolerance_off_axis_joint_is_mean_ray_length():
    import trimesh

    # A box 2 x 2 x 10 (half widths 1): a joint at x = 0.5 on a bone along z sees rays
    # whose lengths average to something between 0.5 and sqrt(2) * 1.5; a joint at the
    # centre sees rays of mean length in [1, sqrt 2].
    box = trimesh.creation.box(extents=[2.0, 2.0, 10.0])
    joints = np.array([[0.0, 0, -1], [0.0, 0, 1]])
    tol = M.local_shape_diameter(box.vertices, box.faces, joints, parents=[-1, 0])
    dirs = M._perpendicular_dirs(np.array([0, 0, 1.0]), 14)
    expected = np.mean(1.0 / np.max(np.abs(dirs[:, :2]), axis=1))
    np.testing.assert_allclose(tol, expected, rtol=1e-9)


def _line_skeleton(n=22):
    return np.stack([np.arange(n, dtype=float), np.zeros(n), np.zeros(n)], axis=1)


def test_iou_precision_recall_hand_case():
    gt = _line_skeleton()
    tol = np.full(22, 0.1)
    pred = gt.copy()
    pred[5] += [0, 0.5, 0]
    out = M.joint_iou_pr(pred, gt, tol)
    assert out["iou"] == pytest.approx(21 / 22)
    assert out["precision"] == pytest.approx(21 / 22)
    assert out["recall"] == pytest.approx(21 / 22)
    # Different topology: one spurious far-away joint, matching by Hungarian.
    pred2 = np.concatenate([gt[::-1], [[100.0, 0, 0]]])  # order scrambled, one extra
    out2 = M.joint_iou_pr(pred2, gt, tol)
    assert out2["iou"] == pytest.approx(44 / 45)
    assert out2["precision"] == pytest.approx(22 / 23)
    assert out2["recall"] == 1.0
    assert M.matched_mpjpe(pred2, gt, 1.0) == pytest.approx(0.0)


def test_chamfer_toy_cases():
    gt = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    par = [-1, 0]
    up = gt + [0, 1.0, 0]
    assert M.cd_j2j(up, gt, 1.0) == pytest.approx(1.0)
    assert M.cd_j2b(up, gt, 1.0, par, par) == pytest.approx(1.0)
    assert M.cd_b2b(up, gt, 1.0, par, par) == pytest.approx(1.0)
    cross = np.array([[0.5, 0.5, 0], [0.5, -0.5, 0]])
    assert M.cd_b2b(cross, gt, 2.0, par, par) == pytest.approx(0.0, abs=1e-12)
    assert M.cd_j2b(cross, gt, 1.0, par, par) == pytest.approx(0.5)
    assert M.cd_j2j(cross, gt, 1.0) == pytest.approx(np.sqrt(0.5))
    skew = np.array([[0.5, -1.0, 1.0], [0.5, 1.0, 1.0]])
    assert M.cd_b2b(skew, gt, 1.0, par, par) == pytest.approx(1.0)


_coord = st.floats(-2, 2, allow_nan=False)
_seg = st.tuples(*[_coord] * 6)


@settings(max_examples=60, deadline=None)
@given(_seg, _seg)
def test_segment_distance_matches_brute_force(a, b):
    sa = np.array(a).reshape(1, 2, 3)
    sb = np.array(b).reshape(1, 2, 3)
    d = M.segment_segment_distance(sa, sb)[0, 0]
    t = np.linspace(0, 1, 201)
    pa = sa[0, 0] + t[:, None] * (sa[0, 1] - sa[0, 0])
    pb = sb[0, 0] + t[:, None] * (sb[0, 1] - sb[0, 0])
    brute = np.linalg.norm(pa[:, None] - pb[None], axis=-1).min()
    step = (np.linalg.norm(sa[0, 1] - sa[0, 0]) + np.linalg.norm(sb[0, 1] - sb[0, 0])) / 200
    assert d <= brute + 1e-9
    assert d >= brute - step - 1e-9
    assert d == pytest.approx(M.segment_segment_distance(sb, sa)[0, 0], abs=1e-9)


def test_skinning_precision_recall_l1_toy():
    gt = np.array([[1.0, 0, 0], [0.5, 0.5, 0]])
    pred = np.array([[0.7, 0.3, 0], [0.5, 0.5, 0]])
    out = M.skinning_metrics(pred, gt)
    assert out["skin_precision"] == pytest.approx((0.5 + 1.0) / 2)
    assert out["skin_recall"] == pytest.approx(1.0)
    assert out["skin_l1"] == pytest.approx(0.3)
    same = M.skinning_metrics(gt, gt)
    assert same == {"skin_precision": 1.0, "skin_recall": 1.0, "skin_l1": 0.0}


def test_unposed_error_root_aligned():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(50, 3))
    root = np.array([0.1, 0.9, 0.0])
    assert M.unposed_error(v + 5.0, v, root + 5.0, root, 2.0) == pytest.approx(0.0, abs=1e-12)
    bumped = v.copy()
    bumped[:, 1] += 0.2
    assert M.unposed_error(bumped, v, root, root, 2.0) == pytest.approx(0.1)


def _rot_z(deg):
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def test_deformation_and_repose_hand_case():
    pytest.importorskip("autorig.geometry.kinematics")
    par = [-1, 0]
    bind = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    verts = np.array([[2.0, 0, 0]])
    R = np.stack([np.eye(3), _rot_z(90)])[None]  # (1, 2, 3, 3): child bent 90 deg about z
    w_child = np.array([[0.0, 1.0]])
    w_root = np.array([[1.0, 0.0]])
    posed = M.pose_rig(verts, w_child, bind, R, np.zeros((1, 3)), par)
    np.testing.assert_allclose(posed[0, 0], [1.0, 1.0, 0.0], atol=1e-12)
    d = M.skinning_deformation_distance(verts, w_root, w_child, bind, R, 1.0, par)
    assert d["skin_dist_avg"] == pytest.approx(np.sqrt(2))
    e = M.repose_error(verts, w_child, bind, verts, w_child, bind, R, 1.0, par)
    assert e == pytest.approx(0.0, abs=1e-12)
    e2 = M.repose_error(verts, w_root, bind, verts, w_child, bind, R, 2.0, par)
    assert e2 == pytest.approx(np.sqrt(2) / 2)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_far_and_mirrored_counts_side_swaps(seed):
    """Swapping the two legs of a posed skeleton makes exactly the displaced leg joints far
    and mirrored; a uniform shift below the threshold makes none; a large shift makes every
    joint far but none mirrored (it is no nearer the partner's ground truth)."""
    rng = np.random.default_rng(seed)
    gt = _tpose(1.0) + rng.normal(0, 0.005, (sk.NUM_JOINTS, 3))
    h = 1.0
    assert M.far_and_mirrored(gt, gt, h) == (0.0, 0.0)
    assert M.far_and_mirrored(gt + 0.05, gt, h) == (0.0, 0.0)
    far, mir = M.far_and_mirrored(gt + [0.3, 0.0, 0.0], gt, h)
    assert far == 1.0
    swapped = gt.copy()
    legs = [sk.JOINT_INDEX[s + n] for s in ("Left", "Right") for n in ("Leg", "Foot", "ToeBase")]
    flip = list(sk.FLIP_PERMUTATION)
    swapped[legs] = gt[[flip[j] for j in legs]]
    # the legs are 0.18 h apart: a swapped leg joint is far from its own GT, near its partner's
    far, mir = M.far_and_mirrored(swapped, gt, h)
    assert far == pytest.approx(len(legs) / sk.NUM_JOINTS) and mir == far
    valid = np.ones(sk.NUM_JOINTS, bool)
    valid[sk.JOINT_INDEX["LeftToeBase"]] = False
    far_v, mir_v = M.far_and_mirrored(swapped, gt, h, valid)
    assert mir_v == pytest.approx((len(legs) - 1) / (sk.NUM_JOINTS - 1))


def test_collapsed_pairs_counts_pairs_closer_than_half_their_true_distance():
    from autorig.evaluate.metrics import COLLAPSE_PAIRS, collapsed_pairs
    from autorig.skeleton import JOINT_INDEX

    rng = np.random.default_rng(0)
    gt = rng.normal(size=(22, 3))
    assert not collapsed_pairs(gt, gt).any()
    # a shifted, turned copy of the truth collapses nothing: only the pairs' own spacing counts
    c, s = np.cos(0.7), np.sin(0.7)
    assert not collapsed_pairs(gt @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]).T + 3.0, gt).any()
    pred = gt.copy()
    a, b = JOINT_INDEX["LeftUpLeg"], JOINT_INDEX["RightUpLeg"]
    mid = (gt[a] + gt[b]) / 2
    pred[a], pred[b] = mid + 0.24 * (gt[a] - gt[b]), mid - 0.24 * (gt[a] - gt[b])   # 0.48 of the true distance
    got = collapsed_pairs(pred, gt)
    assert got.tolist() == [p == (a, b) for p in COLLAPSE_PAIRS]
    pred[a], pred[b] = mid + 0.26 * (gt[a] - gt[b]), mid - 0.26 * (gt[a] - gt[b])   # 0.52: not collapsed
    assert not collapsed_pairs(pred, gt).any()
    # a pair with an unscored joint is not counted
    pred[a] = pred[b] = mid
    valid = np.ones(22, bool)
    valid[a] = False
    assert collapsed_pairs(pred, gt).any() and not collapsed_pairs(pred, gt, valid).any()
