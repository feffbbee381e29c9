"""Retargeting (autorig.data.retarget): rest-pose-relative transfer of global rotations."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from autorig.data.retarget import (
    build_retargeter,
    fill_chain_gaps,
    kabsch_rotation,
    rest_positions,
    retarget,
    retarget_clip22,
    retarget_motion,
    shortest_arc,
)
from autorig.geometry.kinematics import forward_kinematics, local_to_global
from autorig.geometry.rotations import axis_angle_to_matrix
from autorig.skeleton import CHILDREN, JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS, match_skeleton

I = JOINT_INDEX
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ASSIMP_BVH = Path("/usr/share/assimp/models/BVH")


def tpose() -> np.ndarray:
    """A hand-made T-pose 22-joint skeleton (Y up, facing +Z, left arm +X, feet at 0, height ~1)."""
    left = {"Hips": (0, .53, 0), "Spine": (0, .60, 0), "Spine1": (0, .67, 0), "Spine2": (0, .74, 0),
            "Neck": (0, .86, 0), "Head": (0, .92, .01), "LeftShoulder": (.03, .82, 0), "LeftArm": (.10, .82, 0),
            "LeftForeArm": (.26, .82, 0), "LeftHand": (.41, .82, 0), "LeftUpLeg": (.05, .50, 0),
            "LeftLeg": (.05, .28, 0), "LeftFoot": (.05, .05, -.01), "LeftToeBase": (.05, .0, .10)}
    out = np.zeros((NUM_JOINTS, 3))
    for n, p in left.items():
        out[I[n]] = p
        if n.startswith("Left"):
            out[I["Right" + n[4:]]] = (-p[0], p[1], p[2])
    return out


def offsets_of(rest: np.ndarray, parents=PARENTS) -> np.ndarray:
    return np.array([rest[j] - (rest[p] if p >= 0 else 0.0) for j, p in enumerate(parents)])


def random_locals(rng, T: int, J: int, max_deg: float = 50.0) -> np.ndarray:
    aa = rng.normal(size=(T, J, 3))
    aa *= (np.radians(max_deg) * rng.uniform(0, 1, size=(T, J, 1))) / np.linalg.norm(aa, axis=-1, keepdims=True)
    return np.asarray(axis_angle_to_matrix(aa))


def bone_dirs(pos: np.ndarray, parents, pairs) -> np.ndarray:
    d = np.stack([pos[..., c, :] - pos[..., p, :] for p, c in pairs], axis=-2)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


# Limb bones: the ones whose rest directions the retargeter aligns (torso joints align upright
# body frames).
LIMB_PAIRS = [(I[s + a], I[s + b]) for s in ("Left", "Right")
              for a, b in (("Arm", "ForeArm"), ("ForeArm", "Hand"), ("UpLeg", "Leg"), ("Leg", "Foot"),
                           ("Foot", "ToeBase"))]


def test_helpers_shortest_arc_and_kabsch():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    R = shortest_arc(a, b)
    assert np.allclose(np.einsum("nij,nj->ni", R, a / np.linalg.norm(a, axis=1, keepdims=True)),
                       b / np.linalg.norm(b, axis=1, keepdims=True), atol=1e-10)
    assert np.allclose(np.linalg.det(R), 1.0)
    # the shortest arc adds no twist: the axis is perpendicular to both
    Ropp = shortest_arc(np.array([1.0, 0, 0]), np.array([-1.0, 0, 0]))
    assert np.allclose(Ropp @ [1.0, 0, 0], [-1, 0, 0]) and np.isclose(np.linalg.det(Ropp), 1)
    Q = np.asarray(axis_angle_to_matrix(rng.normal(size=3)))
    src = rng.normal(size=(6, 3))
    assert np.allclose(kabsch_rotation(src, src @ Q.T), Q, atol=1e-10)


def test_retarget_onto_itself_is_identity():
    rng = np.random.default_rng(1)
    rest = tpose()
    L = random_locals(rng, 40, NUM_JOINTS, 80.0)
    root = rng.normal(size=(40, 3)) + rest[0]
    out = retarget(list(JOINT_NAMES), list(PARENTS), offsets_of(rest), L, root, rest)
    assert np.abs(out.local_rot - L).max() < 1e-5
    assert np.abs(out.root_pos - root).max() < 1e-5
    # the one-call path for rigged characters' clips too
    out2 = retarget_clip22(rest, L, root, rest)
    assert np.abs(out2.local_rot - L).max() < 1e-5


def test_retarget_onto_itself_through_a_bvh_file(tmp_path):
    from autorig.io.bvh import read_bvh, write_bvh_22

    rng = np.random.default_rng(2)
    rest = tpose() * 87.0  # centimetre-like file units
    L = random_locals(rng, 12, NUM_JOINTS, 70.0)
    root = rest[0] + rng.normal(size=(12, 3))
    write_bvh_22(tmp_path / "m.bvh", rest, L, root, fps=30, precision=8)
    out = retarget_motion(read_bvh(tmp_path / "m.bvh"), rest / 87.0)
    assert np.abs(out.local_rot - L).max() < 1e-5
    assert np.abs(out.root_pos - root / 87.0).max() < 1e-5


def test_reproportioned_target_keeps_joint_directions():
    rng = np.random.default_rng(3)
    src = tpose()
    # Scale every bone by its own factor, the same on both sides (directions kept): big head,
    # long arms, short legs, wide hips.
    off = offsets_of(src)
    factors = rng.uniform(0.5, 1.8, size=NUM_JOINTS)
    for j, n in enumerate(JOINT_NAMES):
        if n.startswith("Right"):
            factors[j] = factors[I["Left" + n[5:]]]
    tgt = rest_positions(off * factors[:, None], PARENTS)
    L = random_locals(rng, 30, NUM_JOINTS, 60.0)
    root = src[0] + 0.05 * rng.normal(size=(30, 3))
    out = retarget(list(JOINT_NAMES), list(PARENTS), off, L, root, tgt)
    _, pos_src = forward_kinematics(L, off, list(PARENTS), root)
    pairs = [(p, c) for c, p in enumerate(PARENTS) if p >= 0]
    assert np.abs(bone_dirs(out.joints(), PARENTS, pairs) - bone_dirs(pos_src, PARENTS, pairs)).max() < 1e-6
    # root translation scales with the leg length ratio
    def legs(r):
        seg = lambda s, a, b: np.linalg.norm(r[I[s + b]] - r[I[s + a]])  # noqa: E731
        return np.mean([seg(s, "UpLeg", "Leg") + seg(s, "Leg", "Foot") for s in ("Left", "Right")])

    assert np.allclose(out.root_pos, root * legs(tgt) / legs(src))


def a_pose_source():
    """The T-pose skeleton re-posed into an A-pose with splayed legs and a forward-bent forearm, as a new rest.

    Its collar bones also drop 15 degrees (as Daz-style rigs' do) -- rig design the
    retargeter must not copy: the torso of both rests is upright."""
    rest = tpose()
    L = np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)).copy()
    L[I["LeftArm"]] = axis_angle_to_matrix(np.array([0, 0, -np.radians(45)]))
    L[I["RightArm"]] = axis_angle_to_matrix(np.array([0, 0, np.radians(45)]))
    L[I["LeftForeArm"]] = axis_angle_to_matrix(np.array([0, -np.radians(20), 0]))
    L[I["LeftUpLeg"]] = axis_angle_to_matrix(np.array([0, 0, np.radians(12)]))
    L[I["RightUpLeg"]] = axis_angle_to_matrix(np.array([0, 0, -np.radians(12)]))
    L[I["LeftShoulder"]] = axis_angle_to_matrix(np.array([0, 0, -np.radians(15)]))
    L[I["RightShoulder"]] = axis_angle_to_matrix(np.array([0, 0, np.radians(15)]))
    _, pos = forward_kinematics(L, offsets_of(rest), list(PARENTS))
    return pos


def test_a_pose_source_onto_t_pose_target_transfers_bone_directions_not_euler_angles():
    rng = np.random.default_rng(4)
    src_rest = a_pose_source()
    off = offsets_of(src_rest)
    tgt = tpose()
    L = random_locals(rng, 25, NUM_JOINTS, 60.0)
    root = np.tile(src_rest[0], (25, 1))
    out = retarget(list(JOINT_NAMES), list(PARENTS), off, L, root, tgt)
    _, pos_src = forward_kinematics(L, off, list(PARENTS), root)
    d_src = bone_dirs(pos_src, PARENTS, LIMB_PAIRS)
    d_out = bone_dirs(out.joints(), PARENTS, LIMB_PAIRS)
    assert np.abs(d_out - d_src).max() < 1e-6
    # The torso takes the source's rotations as they are (upright rests agree on torso frames):
    # the clavicles are not dropped by the source rig's collar-bone direction.
    G = np.asarray(local_to_global(L, list(PARENTS)))
    for j in ("Hips", "Spine", "Spine2", "Neck", "Head", "LeftShoulder", "RightShoulder"):
        assert np.abs(out.global_rot[:, I[j]] - G[:, I[j]]).max() < 1e-9, j
    # Copying the local rotations (Euler channels) instead would be visibly wrong.
    naive = retarget_clip22(tgt, L, root, tgt)
    assert np.abs(bone_dirs(naive.joints(), PARENTS, LIMB_PAIRS) - d_src).max() > 0.3
    # At the source's rest pose the target takes the A-pose: arms 45 + 15 (collar) degrees down.
    rest_out = retarget(list(JOINT_NAMES), list(PARENTS), off, np.eye(3)[None, None].repeat(NUM_JOINTS, 1),
                        src_rest[0][None], tgt)
    arm = rest_out.joints()[0, I["LeftForeArm"]] - rest_out.joints()[0, I["LeftArm"]]
    src_arm = src_rest[I["LeftForeArm"]] - src_rest[I["LeftArm"]]
    assert np.allclose(arm / np.linalg.norm(arm), src_arm / np.linalg.norm(src_arm), atol=1e-9)
    assert np.degrees(np.arctan2(-arm[1], np.hypot(arm[0], arm[2]))) == pytest.approx(60.0, abs=1e-6)


@pytest.mark.parametrize("axes", ["z_up", "facing_minus_z", "x_up_facing_minus_y"])
def test_source_axes_do_not_matter(axes):
    rng = np.random.default_rng(5)
    rest = tpose() * 30
    off = offsets_of(rest)
    L = random_locals(rng, 10, NUM_JOINTS, 60.0)
    root = rest[0] + rng.normal(size=(10, 3))
    D = {
        "z_up": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float),  # Y -> Z
        "facing_minus_z": np.diag([-1.0, 1.0, -1.0]),
        "x_up_facing_minus_y": np.array([[0, 1, 0], [0, 0, -1], [-1, 0, 0]], float),
    }[axes]
    assert np.isclose(np.linalg.det(D), 1.0)
    ref = retarget(list(JOINT_NAMES), list(PARENTS), off, L, root, tpose())
    moved = retarget(list(JOINT_NAMES), list(PARENTS), off @ D.T, D @ L @ D.T, root @ D.T, tpose())
    assert np.abs(moved.local_rot - ref.local_rot).max() < 1e-9
    assert np.abs(moved.root_pos - ref.root_pos).max() < 1e-9


def test_missing_joints_follow_parents_and_span_the_gap():
    """A rig with two spine segments and no toes: Spine1 and the toes get their parent's rotation."""
    rng = np.random.default_rng(6)
    rest = tpose()
    keep = [j for j in range(NUM_JOINTS) if JOINT_NAMES[j] not in ("Spine1", "LeftToeBase", "RightToeBase")]
    remap = {j: k for k, j in enumerate(keep)}
    par = []
    for j in keep:
        p = PARENTS[j]
        while p >= 0 and p not in remap:
            p = PARENTS[p]
        par.append(remap.get(p, -1))
    names = [("chest" if JOINT_NAMES[j] == "Spine2" else "abdomen" if JOINT_NAMES[j] == "Spine" else JOINT_NAMES[j])
             for j in keep]
    jm = match_skeleton(names, par)
    assert jm.interpolated == ["Spine1"] and set(jm.missing) == {"LeftToeBase", "RightToeBase"}
    src_rest = rest[keep]
    off = offsets_of(src_rest, par)
    L = random_locals(rng, 20, len(keep), 50.0)
    out = retarget(names, par, off, L, np.tile(src_rest[0], (20, 1)), rest)
    for j in ("Spine1", "LeftToeBase", "RightToeBase"):
        assert np.allclose(out.local_rot[:, I[j]], np.eye(3), atol=1e-9)
    # The target's straight Spine -> Spine1 -> Spine2 chain lies on the source's Spine -> Spine2 segment.
    _, pos_src = forward_kinematics(L, off, par, np.tile(src_rest[0], (20, 1)))
    seg_src = pos_src[:, remap[I["Spine2"]]] - pos_src[:, remap[I["Spine"]]]
    J = out.joints()
    seg_out = J[:, I["Spine2"]] - J[:, I["Spine"]]
    cos = np.sum(seg_src * seg_out, -1) / np.linalg.norm(seg_src, axis=-1) / np.linalg.norm(seg_out, axis=-1)
    assert cos.min() > 1 - 1e-9


def test_zero_length_helpers_and_rotating_folded_joints():
    """CMU-style: clavicles at offset 0 from the chest, and an extra rotating Neck1 between Neck and Head."""
    rng = np.random.default_rng(7)
    rest = tpose()
    names = list(JOINT_NAMES) + ["Neck1"]
    par = list(PARENTS) + [I["Neck"]]
    pos = np.vstack([rest, 0.5 * (rest[I["Neck"]] + rest[I["Head"]])])
    par[I["Head"]] = len(names) - 1
    pos[I["LeftShoulder"]] = pos[I["Spine2"]]
    pos[I["RightShoulder"]] = pos[I["Spine2"]]
    off = offsets_of(pos, par)
    jm = match_skeleton(names, par)
    assert jm.source_of[I["Head"]] == I["Head"] and jm.target_of[len(names) - 1] == I["Neck"]
    L = random_locals(rng, 20, len(names), 50.0)
    out = retarget(names, par, off, L, np.tile(pos[0], (20, 1)), rest)
    _, ps = forward_kinematics(L, off, par, np.tile(pos[0], (20, 1)))
    J = out.joints()
    # the neck follows the source's Neck -> Neck1 -> Head segment, the arm its bone
    for a, b in (("Neck", "Head"), ("LeftArm", "LeftForeArm")):
        u = ps[:, I[b]] - ps[:, I[a]]
        v = J[:, I[b]] - J[:, I[a]]
        cos = np.sum(u * v, -1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
        assert cos.min() > 1 - 1e-9, (a, b)
    # The zero-length source clavicle has no usable bone, and a clavicle's direction is rig design
    # anyway: the target clavicle takes the source clavicle's rotation (both chests are upright).
    G = np.asarray(local_to_global(L, par))
    assert np.abs(out.global_rot[:, I["LeftShoulder"]] - G[:, I["LeftShoulder"]]).max() < 1e-9


def test_fill_chain_gaps_finds_an_upper_arm_named_shoulder():
    """The Boxing_Toes layout: Collar -> Shoulder (the upper arm) -> Elbow -> Wrist."""
    names = ["Hips", "Ab", "Chest", "Neck", "Head", "LeftCollar", "LeftShoulder", "LeftElbow", "LeftWrist",
             "RightCollar", "RightShoulder", "RightElbow", "RightWrist", "LeftHip", "LeftKnee", "LeftAnkle",
             "RightHip", "RightKnee", "RightAnkle"]
    par = [-1, 0, 1, 2, 3, 2, 5, 6, 7, 2, 9, 10, 11, 0, 13, 14, 0, 16, 17]
    jm = match_skeleton(names, par)
    rest = np.zeros((len(names), 3))
    rest[1:] = np.arange(1, len(names))[:, None] * np.array([0.01, 0.02, 0.0])  # distinct positions
    fixed = fill_chain_gaps(jm, rest)
    assert names[fixed.source_of[I["LeftArm"]]] == "LeftShoulder"
    assert names[fixed.source_of[I["RightArm"]]] == "RightShoulder"
    assert names[fixed.source_of[I["LeftShoulder"]]] == "LeftCollar"
    assert "LeftArm" not in fixed.missing and fixed.target_of[names.index("LeftShoulder")] == I["LeftArm"]


def test_retargeter_reports_unusable_sources():
    with pytest.raises(ValueError, match="Hips"):
        build_retargeter(["a", "b"], [-1, 0], np.zeros((2, 3)), tpose())


def _walk_clip(source: str, request) -> Path:
    """The walk clip of one named source, read explicitly (never one in place of the other)."""
    if source == "assimp":
        p = ASSIMP_BVH / "01_01.bvh"
        if not p.is_file():
            pytest.skip("Debian's assimp-testmodels is not installed")
        return p
    # CMU subject 7 trial 1 is a plain walk (a salsa has leg lifts that break the knee checks)
    return request.getfixturevalue("shared_data") / "motion" / "cmu_daz_Przestr" / "07_01.bvh"


@pytest.mark.parametrize("source", ["assimp", "shared"])
def test_retargeted_cmu_walk_keeps_legs_the_right_way_up(source, request):
    clip = _walk_clip(source, request)
    from autorig.io.bvh import read_bvh

    out = retarget_motion(read_bvh(clip), tpose())
    J = out.joints()
    y = J[..., 1]
    for side in ("Left", "Right"):
        feet_below_knees = y[:, I[side + "Foot"]] < y[:, I[side + "Leg"]]
        hips_above_knees = y[:, I[side + "UpLeg"]] > y[:, I[side + "Leg"]]
        assert feet_below_knees.mean() >= 0.95, (clip.name, side)
        assert hips_above_knees.mean() >= 0.95, (clip.name, side)
    # upright: the head is above the hips in every frame of a walk
    assert (y[:, I["Head"]] > y[:, I["Hips"]]).mean() >= 0.99
    # the left thigh is on the body's left (the pelvis frame's +X)
    left = np.einsum("tij,j->ti", out.global_rot[:, 0], [1.0, 0, 0])
    assert (np.sum((J[:, I["LeftUpLeg"]] - J[:, 0]) * left, -1) > 0).all()
    # knees bend forward: the knee lies in front of the hip-ankle line (pelvis forward = +Z)
    fwd = np.einsum("tij,j->ti", out.global_rot[:, 0], [0, 0, 1.0])
    for side in ("Left", "Right"):
        mid = 0.5 * (J[:, I[side + "UpLeg"]] + J[:, I[side + "Foot"]])
        assert (np.sum((J[:, I[side + "Leg"]] - mid) * fwd, -1) > -0.005).mean() >= 0.95


def test_character_clip_in_file_axes_with_missing_toes():
    """A Character22 clip as the FBX loader gives it: Z-up file axes, toes NaN."""
    rng = np.random.default_rng(8)
    rest = tpose() * 40
    L = random_locals(rng, 15, NUM_JOINTS, 50.0)
    root = rest[0] + rng.normal(size=(15, 3))
    D = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)  # our Y up -> file Z up
    rest_file = rest @ D.T
    rest_file[[I["LeftToeBase"], I["RightToeBase"]]] = np.nan
    L_file = D @ L @ D.T
    L_file[:, [I["LeftToeBase"], I["RightToeBase"]]] = np.eye(3)
    out = retarget_clip22(rest_file, L_file, root @ D.T, tpose())
    ref = retarget_clip22(tpose() * 40, L, root, tpose())
    keep = [j for j in range(NUM_JOINTS) if "Toe" not in JOINT_NAMES[j]]
    assert np.abs(out.local_rot[:, keep] - ref.local_rot[:, keep]).max() < 1e-9
    assert np.allclose(out.local_rot[:, [I["LeftToeBase"], I["RightToeBase"]]], np.eye(3))
    assert np.isfinite(out.joints()).all()
    with pytest.raises(ValueError, match="Hips"):
        retarget_clip22(np.full((NUM_JOINTS, 3), np.nan), L, None, tpose())
