"""Pose kinds for the builder: rest-like poses, clips' frame 0, the per-kind mix, and BVH
conventions (CMU ASF, cgspeed Max, Reallusion CC_Base, Z up, bone-local rest offsets)."""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autorig.data.poses import (
    REST_KINDS,
    BvhPoseSource,
    RestPoseSource,
    plausible_frames,
    pose_distance,
    reference_tpose,
    split_of,
    upper_arm_angles,
    within_limits,
)
from autorig.data.retarget import convention_map, rebase_rest, retarget_motion, upright_rest_motion
from autorig.geometry.kinematics import local_to_global
from autorig.geometry.rotations import axis_angle_to_matrix
from autorig.io.bvh import read_bvh, write_bvh, write_bvh_22
from autorig.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS

I = JOINT_INDEX


def random_locals(rng, T: int, J: int, max_deg: float) -> np.ndarray:
    aa = rng.normal(size=(T, J, 3))
    aa *= np.radians(max_deg) * rng.uniform(0, 1, size=(T, J, 1)) / np.linalg.norm(aa, axis=-1, keepdims=True)
    return np.asarray(axis_angle_to_matrix(aa))


def offsets_of(rest: np.ndarray) -> np.ndarray:
    return np.array([rest[j] - (rest[p] if p >= 0 else 0.0) for j, p in enumerate(PARENTS)])


# ------------------------------------------------------------------------------------- rest-like poses


def test_upper_arm_angles_measure_elevation_and_flexion():
    L = np.tile(np.eye(3), (3, NUM_JOINTS, 1, 1))
    # left arm 40 degrees down about +Z (anatomical z < 0 lowers it), right arm swung forward
    L[1, I["LeftArm"]] = axis_angle_to_matrix(np.array([0, 0, -np.radians(40.0)]))
    L[2, I["RightArm"]] = axis_angle_to_matrix(np.array([0, np.radians(90.0), 0]))  # -X -> +Z
    L[2, 0] = axis_angle_to_matrix(np.array([0, 1.3, 0]))  # facing does not matter
    a = upper_arm_angles(L)
    assert np.abs(a[0]).max() < 1.0  # the reference T-pose is level to within its small offsets
    assert a[1, 0, 0] == pytest.approx(40.0, abs=1.0) and abs(a[1, 1, 0]) < 1.0
    assert a[2, 1, 1] == pytest.approx(90.0, abs=1.0) and abs(a[2, 1, 0]) < 1.0
    assert abs(a[2, 0, 1]) < 1.0


def test_rest_poses_have_their_arm_angles_and_respect_limits():
    src = RestPoseSource(seed=5, count=600)
    L = np.stack([s.local_rot for s in src]).astype(np.float64)
    kinds = [src.kind_of(k) for k in range(src.count)]
    assert set(kinds) == set(REST_KINDS) and min(Counter(kinds).values()) > 100
    assert within_limits(L).all()
    A = upper_arm_angles(L)  # FK on the reference T-pose skeleton
    for kind, rng_ in REST_KINDS.items():
        sel = np.array([k == kind for k in kinds])
        (e0, e1), (f0, f1) = rng_["elevation"], rng_["flexion"]
        assert (A[sel, :, 0] >= e0 - 0.01).all() and (A[sel, :, 0] <= e1 + 0.01).all(), kind
        assert (A[sel, :, 1] >= f0 - 0.01).all() and (A[sel, :, 1] <= f1 + 0.01).all(), kind
        # not one point: the ranges are used, and other joints move too
        assert np.ptp(A[sel, 0, 0]) > 0.5 * (e1 - e0) or np.ptp(A[sel, 0, 1]) > 0.5 * (f1 - f0)
        d = pose_distance(L[sel][1:], L[sel][:-1])
        assert np.median(np.degrees(d)) > 1.0, kind
    # the stated ranges themselves: A-pose 30-50 below horizontal, arms down 70-85, forward ~90
    assert REST_KINDS["apose"]["elevation"] == (30.0, 50.0)
    assert REST_KINDS["arms_down"]["elevation"] == (70.0, 85.0)
    assert 80 <= REST_KINDS["arms_forward"]["flexion"][0] < 90 < REST_KINDS["arms_forward"]["flexion"][1] <= 100
    ex = [k for k in range(src.count) if kinds[k] == "tpose" and np.abs(L[k] - np.eye(3)).max() < 1e-6]
    assert ex, "some T-poses are exact"
    # legs: elbows bend only a little, knees stay almost straight
    knee = np.degrees(np.arccos(np.clip((np.trace(L[:, I["LeftLeg"]], axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
    assert knee.max() < 8.0


def test_rest_poses_are_deterministic_and_split_by_their_own_ids():
    a, b = RestPoseSource(1, 300), RestPoseSource(1, 1000)
    assert all(np.array_equal(a.sample(k).local_rot, b.sample(k).local_rot) for k in (0, 17, 299))
    assert not np.array_equal(RestPoseSource(2, 300).sample(17).local_rot, a.sample(17).local_rot)
    s = a.sample(17)
    assert s.clip_id == f"rest:{a.kind_of(17)}:17" and s.frame == 0
    train = {x.clip_id for x in a.samples("train")}
    test = {x.clip_id for x in a.samples("test")}
    assert not train & test
    assert all(split_of(c) == "test" for c in test)
    with pytest.raises(ValueError, match="rest kinds"):
        RestPoseSource(0, 10, kinds={"cartwheel": 1.0})


# ----------------------------------------------------------------------------------- synthetic BVH


def _write_clip(path: Path, rng, T: int = 60, first_tpose: bool = True, scale: float = 100.0) -> np.ndarray:
    rest = reference_tpose() * scale
    L = random_locals(rng, T, NUM_JOINTS, 35.0)
    if first_tpose:
        L[0] = np.eye(3)
    write_bvh_22(path, rest, L, np.tile(rest[0], (T, 1)), fps=30, precision=8)
    return L


def test_first_frames_are_kept_apart_from_key_frame_selection(tmp_path):
    rng = np.random.default_rng(0)
    for name in ("a", "b"):
        _write_clip(tmp_path / "clips" / f"{name}.bvh", rng)
    src = BvhPoseSource([tmp_path / "clips"], min_distance_deg=1e6, frame_step=1)
    assert src.first_frame_clips == ["bvh:clips/a", "bvh:clips/b"]
    for cid in src.first_frame_clips:
        assert np.abs(src.first_frame_rotations(cid) - np.eye(3)).max() < 1e-5
        assert upper_arm_angles(src.first_frame_rotations(cid)).max() < 1.0
    # re-targeted onto another skeleton: what retargeting the file's frame 0 there gives
    tgt = reference_tpose() * np.array([1.1, 0.9, 1.0])
    other = src.for_skeleton(tgt)
    direct = retarget_motion(read_bvh(tmp_path / "clips" / "a.bvh"), tgt).local_rot[0]
    assert np.abs(other.first_frame_rotations("bvh:clips/a") - direct).max() < 1e-5
    assert np.abs(upper_arm_angles(other.first_frame_rotations("bvh:clips/a"), tgt)).max() < 1.0


def test_clip_ids_unique_across_folders_and_independent_of_the_root_listed(tmp_path):
    rng = np.random.default_rng(1)
    for folder in ("daz", "max"):
        _write_clip(tmp_path / "motion" / folder / "01_01.bvh", rng, T=8)
    whole = BvhPoseSource([tmp_path / "motion"], frame_step=1)
    assert whole.clip_ids == ["bvh:daz/01_01", "bvh:max/01_01"]
    one = BvhPoseSource([tmp_path / "motion" / "max", tmp_path / "motion"], frame_step=1)
    assert sorted(one.clip_ids) == whole.clip_ids  # listed twice: read once, same id


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), up=st.sampled_from(["Z", "-Z", "X", "-Y"]), yaw=st.floats(-3.1, 3.1))
def test_z_up_bvh_retargets_like_its_y_up_original(tmp_path_factory, seed, up, yaw):
    """The same motion written Y up and rotated to another up axis (and facing) retargets alike."""
    rng = np.random.default_rng(seed)
    tmp = tmp_path_factory.mktemp("zup")
    rest = reference_tpose() * 90.0
    L = random_locals(rng, 6, NUM_JOINTS, 50.0)
    root = rest[0] + rng.normal(size=(6, 3))
    to_up = {"Z": [[1, 0, 0], [0, 0, -1], [0, 1, 0]], "-Z": [[1, 0, 0], [0, 0, 1], [0, -1, 0]],
             "X": [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], "-Y": [[1, 0, 0], [0, -1, 0], [0, 0, -1]]}[up]
    D = np.asarray(to_up, float) @ np.asarray(axis_angle_to_matrix(np.array([0.0, round(yaw / (np.pi / 2)) * np.pi / 2, 0.0])))
    assert np.isclose(np.linalg.det(D), 1.0)
    names = list(JOINT_NAMES)
    off = offsets_of(rest)
    # rotate the whole world: offsets, root path, and every joint's local frame (R' = D R D^T)
    G = np.asarray(local_to_global(L, list(PARENTS)))
    Gd = np.einsum("ab,tjbc,dc->tjad", D, G, D)
    Ld = np.array(Gd)
    for j, p in enumerate(PARENTS):
        if p >= 0:
            Ld[:, j] = np.swapaxes(Gd[:, p], -1, -2) @ Gd[:, j]
    write_bvh(tmp / "y.bvh", names, PARENTS, off, L, root, 1 / 30, precision=8)
    write_bvh(tmp / "z.bvh", names, PARENTS, off @ D.T, Ld, root @ D.T, 1 / 30, precision=8)
    a = retarget_motion(read_bvh(tmp / "y.bvh"), reference_tpose())
    b = retarget_motion(read_bvh(tmp / "z.bvh"), reference_tpose())
    assert np.abs(a.local_rot - b.local_rot).max() < 1e-5
    assert np.abs(a.root_pos - b.root_pos).max() < 1e-5


def test_bone_local_rest_offsets_are_rebased_onto_frame_0(tmp_path):
    """A BVH whose identity rest is no standing body (every bone along its joint's local +Y, as
    CC_Base exports are) and whose frame 0 is the T-pose retargets like the world-aligned file."""
    rng = np.random.default_rng(4)
    rest = reference_tpose() * 100
    T = 20
    L = random_locals(rng, T, NUM_JOINTS, 40.0)
    L[0] = np.eye(3)
    root = np.tile(rest[0], (T, 1)) + rng.normal(size=(T, 3))
    off = offsets_of(rest)
    # bind frames Q_j: each joint's local +Y along its bone to the first child (legs point up at rest)
    Q = np.tile(np.eye(3), (NUM_JOINTS, 1, 1))
    from autorig.data.retarget import shortest_arc
    from autorig.skeleton import CHILDREN

    for j in range(NUM_JOINTS):
        if CHILDREN[j]:
            Q[j] = shortest_arc(np.array([0.0, 1.0, 0.0]), off[CHILDREN[j][0]])
    # world globals G_t,j = G_true Q_j; locals and offsets in those frames
    G = np.asarray(local_to_global(L, list(PARENTS))) @ Q[None]
    Lb = np.array(G)
    offb = off.copy()
    for j, p in enumerate(PARENTS):
        if p >= 0:
            Lb[:, j] = np.swapaxes(G[:, p], -1, -2) @ G[:, j]
            offb[j] = Q[p].T @ off[j]
    write_bvh(tmp_path / "world.bvh", list(JOINT_NAMES), PARENTS, off, L, root, 1 / 30, precision=8)
    write_bvh(tmp_path / "local.bvh", list(JOINT_NAMES), PARENTS, offb, Lb, root, 1 / 30, precision=8)
    m = read_bvh(tmp_path / "local.bvh")
    up = upright_rest_motion(m)
    assert up is not m and getattr(up, "rest_frame", None) == 0
    assert upright_rest_motion(read_bvh(tmp_path / "world.bvh")).__class__ is m.__class__
    a = retarget_motion(read_bvh(tmp_path / "world.bvh"), reference_tpose())
    b = retarget_motion(m, reference_tpose())
    assert np.abs(a.local_rot - b.local_rot).max() < 1e-5
    assert np.abs(a.root_pos - b.root_pos).max() < 1e-4
    # rebasing keeps every frame's joint positions
    _, P0 = m.global_transforms()
    Lr, rp, offr = rebase_rest(m.rotations, m.root_positions(), m.offsets, m.parents, 0)
    from autorig.geometry.kinematics import forward_kinematics

    tr = np.tile(offr, (T, 1, 1))
    tr[:, 0] = rp
    _, P1 = forward_kinematics(Lr, tr, m.parents)
    assert np.abs(np.asarray(P1) - P0).max() < 1e-6


def test_convention_maps_apply_only_to_their_conventions():
    asf = ["root", "lhipjoint", "lfemur", "ltibia", "lfoot", "rhipjoint", "rfemur", "rtibia", "rfoot",
           "lowerback", "thorax", "lowerneck", "head", "lclavicle", "lhumerus", "lradius", "lwrist",
           "rclavicle", "rhumerus", "rradius", "rwrist"]
    m = convention_map(asf)
    assert m["lfemur"] == "LeftUpLeg" and m["rradius"] == "RightForeArm" and m["lowerneck"] == "Neck"
    # one shared name is not a convention
    assert convention_map(["Hips", "lfemur", "LeftLeg"]) == {}
    assert convention_map(["Hips", "LeftShoulder", "LeftArm"]) == {}
    mx = convention_map(["Hips", "LeftCollar", "LeftShoulder", "LeftElbow", "LeftWrist", "lowerneck", "Neck"])
    assert mx["leftshoulder"] == "LeftArm" and mx["neck"] is None
    assert convention_map(["CC_Base_Hip", "CC_Base_L_ToeBaseShareBone"]) == {"cc_base_l_toebasesharebone": None}


# ------------------------------------------------------------------------------------- builder mix


def _mix_cfg(tmp_path: Path, mix: dict | None, roots: list[str]) -> dict:
    from autorig.data.build import DEFAULT_CONFIG

    import copy

    cfg = copy.deepcopy(DEFAULT_CONFIG)
    cfg["_base_dir"] = str(tmp_path)
    cfg["poses"].update(bvh_roots=roots, random_count=300, rest_count=300, frame_step=1, min_distance_deg=2.0,
                        clip_split_fractions={"train": 0.9, "val": 0.05, "test": 0.05})
    if mix is not None:
        cfg["poses"]["mix"] = mix
    return cfg


def _kind(cid: str, frame: int) -> str:
    if cid.startswith("random:"):
        return "random"
    if cid.startswith("rest:"):
        return "rest"
    return "tpose_frames" if frame == 0 else "mocap"


def test_mix_fractions_are_honoured(tmp_path):
    from autorig.data import build as B

    rng = np.random.default_rng(7)
    for k in range(6):
        _write_clip(tmp_path / "clips" / f"c{k}.bvh", rng, T=40)
    mix = {"mocap": 0.45, "random": 0.3, "rest": 0.15, "tpose_frames": 0.1}
    B._WORKER.clear()
    prov = B.PoseProvider(_mix_cfg(tmp_path, mix, ["clips"]), "train")
    assert prov.kinds_available() == pytest.approx(mix)
    n, reps = 10, 400
    counts: Counter = Counter()
    draw_rng = np.random.default_rng(0)
    for _ in range(reps):
        got = prov.draw(draw_rng, n, reference_tpose())
        assert len(got) == n
        counts.update(_kind(c, f) for c, f, _ in got)
        for c, f, L in got:
            assert L.shape == (NUM_JOINTS, 3, 3)
            if _kind(c, f) == "tpose_frames":
                assert np.abs(L - np.eye(3)).max() < 1e-4  # the clips start in the bind T-pose
    total = n * reps
    for kind, p in mix.items():
        sd = np.sqrt(total * p * (1 - p))
        assert abs(counts[kind] - total * p) < 4.5 * sd, (kind, counts)
    # a kind with nothing in the split gives its share away and is named
    B._WORKER.clear()
    cfg = _mix_cfg(tmp_path, mix, ["no_such_folder"])
    prov2 = B.PoseProvider(cfg, "train")
    assert prov2.kinds_unavailable() == ["mocap", "tpose_frames"]
    assert prov2.kinds_available() == pytest.approx({"random": 0.3 / 0.45, "rest": 0.15 / 0.45})
    desc = B.describe_pose_sources(cfg)
    assert desc["mix"] == pytest.approx(mix)
    assert desc["splits"]["train"]["kinds_unavailable"] == ["mocap", "tpose_frames"]
    assert any(p.endswith("no_such_folder") for p in desc["bvh_roots_missing"])
    B._WORKER.clear()


def test_mix_is_checked_and_absent_mix_keeps_the_old_provider(tmp_path):
    from autorig.data import build as B

    B._WORKER.clear()
    with pytest.raises(ValueError, match="unknown pose kind"):
        B.PoseProvider(_mix_cfg(tmp_path, {"mocap": 0.5, "dance": 0.5}, []), "train")
    with pytest.raises(ValueError, match="non-negative"):
        B.PoseProvider(_mix_cfg(tmp_path, {"mocap": 0.0}, []), "train")
    prov = B.PoseProvider(_mix_cfg(tmp_path, None, []), "train")
    assert prov.mix is None and prov.rest is None
    desc = B.describe_pose_sources(_mix_cfg(tmp_path, None, []))
    assert "mix" not in desc and "kinds_unavailable" not in desc["splits"]["train"]
    got = prov.draw(np.random.default_rng(0), 8, reference_tpose())
    assert all(c.startswith("random:") for c, _, _ in got)
    B._WORKER.clear()


# ------------------------------------------------------------------------------------- real BVH


#: One clip per convention folder of ../shared/data/motion, and whether it starts in a T-pose.
REAL_CLIPS = [
    ("cmu/salsa_03.bvh", True),
    ("cmu_daz_Przestr/07_01.bvh", True),
    ("cmu_daz_Przestr/16_01.bvh", False),  # the 31-joint CMU ASF names
    ("cmu_iclone_DragonForged/007_04.bvh", True),
    ("cmu_iclone_DragonForged/002_05.bvh", False),
    ("cmu_max_bvh11/131_03.bvh", False),
    ("cmu_max_TMoCo/05_06.bvh", False),
]


@pytest.mark.parametrize("rel,starts_in_tpose", REAL_CLIPS)
def test_real_clip_of_each_convention_retargets_sanely(shared_data, rel, starts_in_tpose):
    from autorig.data.retarget import build_retargeter

    path = shared_data / "motion" / rel
    if not path.is_file():
        pytest.skip(f"{rel} is not in ../shared/data/motion")
    motion = upright_rest_motion(read_bvh(path))
    out = retarget_motion(motion, reference_tpose())
    assert not out.jmap.missing or set(out.jmap.missing) <= {"LeftToeBase", "RightToeBase"}
    ok = plausible_frames(out.local_rot)
    # the TMoCo file has a foot channel glitch over most of its frames; the filter catches it
    assert ok.mean() > (0.1 if "TMoCo" in rel else 0.6)
    J = out.joints()
    y = J[..., 1]
    # faithful: which of two joints is higher agrees with the source, in the source's own up axis
    C = build_retargeter(motion.names, motion.parents, motion.offsets, reference_tpose()).axes
    _, P = motion.global_transforms()
    ys = (P @ C.T)[..., 1]
    src = {n: motion.names.index(motion.names[int(out.jmap.source_of[I[n]])]) for n in
           ("Hips", "Head", "LeftLeg", "RightLeg", "LeftFoot", "RightFoot")}
    leg = np.linalg.norm(P[0, src["LeftLeg"]] - P[0, src["LeftFoot"]])
    for a, b in (("Head", "Hips"), ("Hips", "LeftLeg"), ("Hips", "RightLeg"), ("LeftLeg", "LeftFoot"),
                 ("RightLeg", "RightFoot")):
        ds = ys[:, src[a]] - ys[:, src[b]]
        clear = ok & (np.abs(ds) > 0.1 * leg)
        agree = np.sign(y[clear, I[a]] - y[clear, I[b]]) == np.sign(ds[clear])
        assert agree.mean() > 0.97, (a, b, agree.mean())
    # and the body mostly stands: feet below knees, head above hips
    for side in ("Left", "Right"):
        assert (y[ok, I[side + "Foot"]] < y[ok, I[side + "Leg"]]).mean() > 0.75, side
    assert (y[ok, I["Head"]] > y[ok, I["Hips"]]).mean() > 0.7
    # the pelvis is not flipped: it points up where the source's head is clearly above its hips
    up = ok & (ys[:, src["Head"]] - ys[:, src["Hips"]] > 0.5 * leg)
    assert up.sum() > 20 and (out.global_rot[up][:, 0, 1, 1] > 0).mean() > 0.97
    left = out.global_rot[ok][:, 0, :, 0]  # the left thigh is on the pelvis' left
    assert (np.sum((J[ok, I["LeftUpLeg"]] - J[ok, 0]) * left, -1) > 0).mean() > 0.95
    a0 = upper_arm_angles(out.local_rot[0])
    if starts_in_tpose:
        assert np.abs(a0).max() < 15.0, a0
    else:
        assert np.abs(a0).max() > 20.0, a0
