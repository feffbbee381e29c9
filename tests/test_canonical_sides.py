"""JointNet's labelled-sides reading (``decode.canonical``): grids turned by whole quarter turns
to face +Z, one channel per joint and side.

Properties: the chosen turn brings any facing within 45 degrees of +Z; turning the input by a
quarter turn (or mirroring it) and its facing with it turns (or mirrors, with the sides swapped)
the heatmaps exactly, whatever the network's weights; the training dataset's canonical samples
face +Z and their labels still name the right joints.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from autorig.models.jointnet import (JointNet, _turn, canonical_logits, facing_of_joints, facing_quarter_turns,
                                     yaw90_sample)
from autorig.skeleton import FLIP_PERMUTATION, JOINT_INDEX


def _turn_vec(f: np.ndarray, k: int) -> np.ndarray:
    """A vector under k quarter turns (yaw90_sample's convention: (x, z) -> (z, -x))."""
    f = np.array(f, dtype=np.float64)
    for _ in range(k % 4):
        f = np.array([f[2], f[1], -f[0]])
    return f


@settings(max_examples=200, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-0.5, 0.5))
def test_the_chosen_turn_faces_plus_z_within_45_degrees(yaw, tilt):
    f = np.array([math.sin(yaw), tilt, math.cos(yaw)])
    k = int(facing_quarter_turns(f))
    g = _turn_vec(f, k)
    assert g[2] >= abs(g[0]) - 1e-12          # within 45 degrees of +Z about the vertical
    # and it is the only such turn away from the boundaries
    if abs(abs(math.sin(yaw)) - abs(math.cos(yaw))) > 1e-6:
        others = [j for j in range(4) if _turn_vec(f, j)[2] >= abs(_turn_vec(f, j)[0])]
        assert others == [k]


def test_turns_match_the_grid_turn_of_joints():
    """A skeleton's facing after yaw90_sample's turn is the turned facing."""
    rng = np.random.default_rng(3)
    R = 16
    joints = rng.uniform(3, R - 4, size=(22, 3))
    # a body facing +X: left (+) along -Z... built from its hips and shoulders
    joints[JOINT_INDEX["Hips"]] = [8, 5, 8]
    joints[JOINT_INDEX["Neck"]] = [8, 11, 8]
    for n, z in (("LeftUpLeg", 6), ("RightUpLeg", 10), ("LeftArm", 5), ("RightArm", 11)):
        joints[JOINT_INDEX[n]] = [8, 9 if "Arm" in n else 5, z]
    f = facing_of_joints(joints)
    np.testing.assert_allclose(f, [1, 0, 0], atol=1e-9)
    k = int(facing_quarter_turns(f))
    _, turned = yaw90_sample(np.zeros((R, R, R), np.float32), joints, k)
    np.testing.assert_allclose(facing_of_joints(turned), [0, 0, 1], atol=1e-9)


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    m = JointNet(resolution=16, channels=8, stacks=2, depth=2, stem="strided").eval()
    return m


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_canonical_reading_is_equivariant_to_quarter_turns(net, k):
    """Turning the input and its facing by k quarter turns turns the heatmaps by k: the network
    always sees the same canonical grid, so this holds exactly for any weights."""
    torch.manual_seed(1)
    x = torch.randn(1, 1, 16, 16, 16)
    f = np.array([0.3, 0.1, -0.9])
    with torch.no_grad():
        base = canonical_logits(net, x, facing_quarter_turns(f)[None])
        moved = canonical_logits(net, _turn(x, k), facing_quarter_turns(_turn_vec(f, k))[None])
    torch.testing.assert_close(moved, _turn(base, k), rtol=0, atol=1e-5)


def test_canonical_reading_mirrors_with_sides_swapped(net):
    torch.manual_seed(2)
    x = torch.randn(1, 1, 16, 16, 16)
    f = np.array([0.8, 0.0, 0.5])
    fm = f * np.array([-1, 1, 1])
    flip = torch.as_tensor(FLIP_PERMUTATION)
    with torch.no_grad():
        base = canonical_logits(net, x, facing_quarter_turns(f)[None])
        mir = canonical_logits(net, torch.flip(x, dims=[-3]), facing_quarter_turns(fm)[None])
        # one view alone is not mirror-symmetric: the mirrored view is what makes it so
        one = canonical_logits(net, x, facing_quarter_turns(f)[None], mirror=False)
        one_m = canonical_logits(net, torch.flip(x, dims=[-3]), facing_quarter_turns(fm)[None], mirror=False)
    torch.testing.assert_close(mir, torch.flip(base, dims=[-3])[:, flip], rtol=0, atol=1e-5)
    assert (one_m - torch.flip(one, dims=[-3])[:, flip]).abs().max() > 1e-3


def test_canonical_reading_batches_each_grid_by_its_own_turn(net):
    torch.manual_seed(4)
    x = torch.randn(3, 1, 16, 16, 16)
    turns = np.array([0, 3, 1])
    with torch.no_grad():
        both = canonical_logits(net, x, turns)
        each = torch.cat([canonical_logits(net, x[b:b + 1], turns[b:b + 1]) for b in range(3)])
    torch.testing.assert_close(both, each, rtol=1e-5, atol=1e-5)


def test_dataset_canonical_samples_face_plus_z(tiny_dataset):
    from autorig.train.datasets import JointNetDataset, list_shards

    shards = list_shards(tiny_dataset, "train")
    plain = JointNetDataset(shards, resolution=32)
    canon = JointNetDataset(shards, resolution=32, canonical=True)
    noisy = JointNetDataset(shards, resolution=32, canonical=True, augment=True, facing_noise_deg=15.0)
    seen = set()
    for i in range(len(plain)):
        f0 = facing_of_joints(plain[i]["joints"])
        f = facing_of_joints(canon[i]["joints"])
        assert f[2] >= abs(f[0]) - 1e-6, (i, f)
        # the turn is a whole number of quarter turns of the plain sample: same height, same spread
        np.testing.assert_allclose(f[1], f0[1], atol=1e-5)
        seen.add(int(facing_quarter_turns(f0)))
        # with the facing jittered by 15 degrees (and mirrors) the body still faces +Z within 45 + 3 x 15
        fn = facing_of_joints(noisy[i]["joints"])
        assert math.degrees(math.atan2(abs(fn[0]), fn[2])) <= 45 + 45 + 1e-6
    assert len(seen) >= 2   # the tiny poses have random yaw: the turns differ, so the test can fail


def test_facing_check_keeps_the_surer_of_the_two_half_turns(net):
    """With ``facing_check`` the half-turned reading replaces the first exactly when its peaks are surer,
    so the result is one of the two readings, and the surer one."""
    from autorig.models.jointnet import peak_confidence, read_logits

    torch.manual_seed(5)
    x = torch.randn(4, 1, 16, 16, 16)
    facing = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 0, -1.0], [-0.7, 0, 0.7]])
    dec = {"canonical": True, "mirror_tta": True}
    with torch.no_grad():
        first = read_logits(net, x, dec, facing)
        back = read_logits(net, x, dec, -facing * np.array([1, 0, 1]))   # the opposite facing: turns + 2
        checked = read_logits(net, x, {**dec, "facing_check": True}, facing)
    pick_back = peak_confidence(back) > peak_confidence(first)
    for b in range(4):
        torch.testing.assert_close(checked[b], (back if pick_back[b] else first)[b], rtol=0, atol=0)
    assert (peak_confidence(checked) >= peak_confidence(first) - 1e-6).all()
