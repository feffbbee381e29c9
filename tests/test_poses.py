"""Pose sources (autorig.data.poses): anatomical random sampler, key-frame selection, splits, mocap source."""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autorig.data.poses import (
    DEFAULT_FRACTIONS,
    JOINT_LIMITS,
    TEMPLATES,
    BvhPoseSource,
    PoseSample,
    RandomPoseSource,
    limit_arrays,
    mirror_params,
    params_to_local,
    pose_distance,
    pose_parameters,
    random_root_rotation,
    reference_tpose,
    remove_heading,
    select_distinct_frames,
    split_of,
    within_limits,
)
from autorig.geometry.kinematics import local_to_global, posed_joints_from_rotations
from autorig.geometry.rotations import axis_angle_to_matrix
from autorig.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS

I = JOINT_INDEX
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ASSIMP_BVH = Path("/usr/share/assimp/models/BVH")


def posed(L: np.ndarray) -> np.ndarray:
    return np.asarray(posed_joints_from_rotations(local_to_global(L, list(PARENTS)), reference_tpose(), list(PARENTS)))


def joint_params(**kw) -> np.ndarray:
    p = np.zeros((NUM_JOINTS, 3))
    for k, v in kw.items():
        p[I[k]] = v
    return p


# ------------------------------------------------------------------------------------- random sampler


def test_random_poses_respect_limits_and_are_deterministic():
    src = RandomPoseSource(seed=3, count=400)
    L = np.stack([s.local_rot for s in src]).astype(np.float64)
    assert L.shape == (400, NUM_JOINTS, 3, 3) and L.dtype == np.float64
    assert within_limits(L, tol_deg=0.05).all()
    # proper rotations
    assert np.allclose(np.linalg.det(L), 1.0, atol=1e-5)
    again = np.stack([s.local_rot for s in RandomPoseSource(seed=3, count=400)])
    assert np.array_equal(again, L.astype(np.float32))
    # pose k depends on (seed, k) only, not on the count or the order of requests
    assert np.array_equal(RandomPoseSource(seed=3, count=1000).sample(123).local_rot, src.sample(123).local_rot)
    other = np.stack([s.local_rot for s in RandomPoseSource(seed=4, count=400)])
    assert np.abs(other - L).max() > 0.5
    s = src.sample(7)
    assert isinstance(s, PoseSample) and s.clip_id == "random:7" and s.frame == 0 and s.local_rot.dtype == np.float32


def test_within_limits_rejects_a_hyperextended_knee_and_elbow():
    bad = params_to_local(joint_params(LeftLeg=(-30, 0, 0)))  # knee bent backwards
    ok = within_limits(bad)
    assert not ok[I["LeftLeg"]] and ok[I["RightLeg"]]
    bad = params_to_local(joint_params(RightForeArm=(0, 40, 0)))  # elbow bent the wrong way
    assert not within_limits(bad)[I["RightForeArm"]]


def test_templates_lie_inside_the_limits():
    _, lo, hi = limit_arrays()
    for name, (kind, joints, root) in TEMPLATES.items():
        assert kind in ("natural", "extreme"), name
        p = RandomPoseSource._template_params(joints)
        assert np.all((p >= lo - 1e-9) & (p <= hi + 1e-9)), name
    kinds = Counter(k for k, _, _ in TEMPLATES.values())
    assert kinds["natural"] >= 8 and kinds["extreme"] >= 15


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_swing_twist_parameters_round_trip(seed):
    rng = np.random.default_rng(seed)
    _, lo, hi = limit_arrays()
    p = rng.uniform(lo, hi)
    p[0] = 0
    root = rng.uniform(-170, 170, size=3) / np.sqrt(3)
    q = pose_parameters(params_to_local(p, root))
    assert np.allclose(q[1:], p[1:], atol=1e-6)
    assert np.allclose(np.asarray(axis_angle_to_matrix(np.radians(q[0]))),
                       np.asarray(axis_angle_to_matrix(np.radians(root))), atol=1e-9)


def test_anatomical_signs_mean_what_the_docstring_says():
    rest = reference_tpose()
    up = lambda P, j: P[I[j], 1] - rest[I[j], 1]  # noqa: E731
    fwd = lambda P, j: P[I[j], 2] - rest[I[j], 2]  # noqa: E731
    # knee +x flexes: the foot goes backwards; the same numbers on both sides
    P = posed(params_to_local(joint_params(LeftLeg=(90, 0, 0), RightLeg=(90, 0, 0))))
    assert fwd(P, "LeftFoot") < -0.1 and fwd(P, "RightFoot") < -0.1
    # thigh -x flexes the hip: the knee comes forward and up
    P = posed(params_to_local(joint_params(LeftUpLeg=(-90, 0, 0), RightUpLeg=(-90, 0, 0))))
    assert fwd(P, "LeftLeg") > 0.15 and fwd(P, "RightLeg") > 0.15
    # thigh +z abducts: each knee moves away from the midline
    P = posed(params_to_local(joint_params(LeftUpLeg=(0, 0, 40), RightUpLeg=(0, 0, 40))))
    assert P[I["LeftLeg"], 0] > rest[I["LeftLeg"], 0] + 0.05 and P[I["RightLeg"], 0] < rest[I["RightLeg"], 0] - 0.05
    # arm +z raises, -y swings forward; forearm -y flexes the elbow forward
    P = posed(params_to_local(joint_params(LeftArm=(0, 0, 80), RightArm=(0, 0, 80))))
    assert up(P, "LeftHand") > 0.2 and up(P, "RightHand") > 0.2
    P = posed(params_to_local(joint_params(LeftArm=(0, -80, 0), RightArm=(0, -80, 0))))
    assert fwd(P, "LeftHand") > 0.2 and fwd(P, "RightHand") > 0.2
    P = posed(params_to_local(joint_params(LeftForeArm=(0, -90, 0), RightForeArm=(0, -90, 0))))
    assert fwd(P, "LeftHand") > 0.1 and fwd(P, "RightHand") > 0.1
    # spine +x bends forward
    P = posed(params_to_local(joint_params(Spine=(30, 0, 0), Spine1=(30, 0, 0))))
    assert fwd(P, "Head") > 0.1
    # foot +x points the toes down
    P = posed(params_to_local(joint_params(LeftFoot=(45, 0, 0))))
    assert up(P, "LeftToeBase") < -0.02


def test_mirror_params_mirrors_the_skeleton():
    rng = np.random.default_rng(5)
    _, lo, hi = limit_arrays()
    p = rng.uniform(lo, hi)
    root = np.array([20.0, 35.0, -10.0])
    pm, rm = mirror_params(p, root)
    A = posed(params_to_local(p, root))
    B = posed(params_to_local(pm, rm))
    flip = [I["Right" + n[4:]] if n.startswith("Left") else I["Left" + n[5:]] if n.startswith("Right") else j
            for j, n in enumerate(JOINT_NAMES)]
    # the reference T-pose is symmetric, so mirroring the pose mirrors the joints through x = 0
    assert np.allclose(B, A[flip] * [-1, 1, 1], atol=1e-9)


def test_random_sampler_covers_the_extremes():
    src = RandomPoseSource(seed=0, count=1500)
    L = np.stack([s.local_rot for s in src]).astype(np.float64)
    G = np.asarray(local_to_global(L, list(PARENTS)))
    P = np.asarray(posed_joints_from_rotations(G, reference_tpose(), list(PARENTS)))
    body_up = G[:, 0] @ np.array([0, 1.0, 0])
    lying = np.abs(body_up[:, 1]) < 0.5
    height = P[..., 1].max(1) - P[..., 1].min(1)
    low = height < 0.6  # crouch, kneel, sit
    hands_up = np.minimum(P[:, I["LeftHand"], 1], P[:, I["RightHand"], 1]) > P[:, I["Head"], 1]
    knees_deep = np.min(pose_parameters(L)[:, [I["LeftLeg"], I["RightLeg"]], 0], axis=1) > 100
    twisted = np.abs(pose_parameters(L)[:, [I["Spine"], I["Spine1"], I["Spine2"]], 1].sum(1)) > 35
    for name, m in (("lying", lying), ("low", low & ~lying), ("hands overhead", hands_up),
                    ("deep knees", knees_deep), ("twisted spine", twisted)):
        assert m.mean() > 0.02, name
    # and most poses are not extreme: upright bodies dominate
    assert (body_up[:, 1] > 0.8).mean() > 0.6
    labels = Counter(src.describe(k)[0].split(":")[0] for k in range(src.count))
    assert set(labels) == {"natural", "extreme", "uniform"}


def test_random_source_rejects_bad_configuration():
    with pytest.raises(ValueError):
        RandomPoseSource(0, 10, mix=((1.0, "acrobatic"),))
    with pytest.raises(ValueError):
        RandomPoseSource(0, 10, templates={"x": ("extreme", {"LeftKnee": (1, 0, 0)}, (0, 0, 0))})


# ---------------------------------------------------------------------------------- facing and distance


def test_random_root_rotation():
    rng = np.random.default_rng(0)
    yaw_only = np.stack([random_root_rotation(rng) for _ in range(200)])
    assert np.allclose(yaw_only @ np.array([0, 1.0, 0]), [0, 1, 0], atol=1e-12)
    assert np.allclose(np.linalg.det(yaw_only), 1)
    headings = np.arctan2(*(yaw_only @ np.array([0, 0, 1.0]))[:, [0, 2]].T)
    assert np.histogram(headings, bins=4, range=(-np.pi, np.pi))[0].min() > 25  # spread over all facings
    tilted = np.stack([random_root_rotation(rng, 15.0) for _ in range(300)])
    tilt = np.degrees(np.arccos(np.clip((tilted @ np.array([0, 1.0, 0]))[:, 1], -1, 1)))
    assert tilt.max() <= 15.0 + 1e-9 and tilt.max() > 10.0


def test_remove_heading_and_pose_distance_ignore_facing():
    src = RandomPoseSource(2, 5)
    L = np.stack([params_to_local(*src.describe(k)[1:]) for k in range(5)])  # float64
    yaw = np.asarray(axis_angle_to_matrix(np.array([0, 1.3, 0])))
    Ly = L.copy()
    Ly[:, 0] = yaw @ L[:, 0]
    assert np.allclose(remove_heading(Ly[:, 0]), remove_heading(L[:, 0]), atol=1e-9)
    assert np.allclose(pose_distance(L, Ly), 0, atol=1e-7)
    # R = Yaw @ remove_heading(R) with Yaw about +Y
    H = remove_heading(L[:, 0])
    Y = L[:, 0] @ np.swapaxes(H, -1, -2)
    assert np.allclose(Y @ np.array([0, 1.0, 0]), [0, 1, 0], atol=1e-9)
    # and distances do see a bent knee
    bent = L.copy()
    bent[:, I["LeftLeg"]] = bent[:, I["LeftLeg"]] @ np.asarray(axis_angle_to_matrix(np.array([1.0, 0, 0])))
    assert np.allclose(pose_distance(L, bent), 1.0 / NUM_JOINTS, atol=1e-6)


def _clip(T: int, moving: bool, rng) -> np.ndarray:
    t = np.linspace(0, 4 * np.pi, T)
    p = np.zeros((T, NUM_JOINTS, 3))
    p += rng.normal(scale=0.2, size=p.shape)  # sub-threshold jitter, degrees
    if moving:
        p[:, I["LeftUpLeg"], 0] += -30 * np.sin(t)
        p[:, I["RightUpLeg"], 0] += 30 * np.sin(t)
        p[:, I["LeftLeg"], 0] += 30 + 30 * np.sin(t)
        p[:, I["LeftArm"], 2] += -60 + 30 * np.cos(t)
        p[:, I["RightArm"], 2] += -60 + 30 * np.cos(t)
    p[..., I["LeftLeg"], 0] = np.abs(p[..., I["LeftLeg"], 0])
    return params_to_local(p)


def test_key_frames_by_pose_distance():
    rng = np.random.default_rng(2)
    static = _clip(400, False, rng)
    moving = _clip(400, True, rng)
    ks = select_distinct_frames(static, min_distance_deg=2.0)
    km = select_distinct_frames(moving, min_distance_deg=2.0)
    assert len(ks) == 1 and ks[0] == 0
    assert len(km) > 20
    # every kept frame is over the threshold from the previous kept one; every skipped frame is
    # within it of the last kept frame before it
    d = pose_distance(moving[km[1:]], moving[km[:-1]])
    assert (np.degrees(d) > 2.0).all()
    for a, b in zip(km[:-1], km[1:]):
        assert (np.degrees(pose_distance(moving[a + 1: b], moving[a][None])) <= 2.0).all()
    # frame_step restricts candidates, max_frames thins evenly
    assert (select_distinct_frames(moving, 2.0, frame_step=5) % 5 == 0).all()
    thin = select_distinct_frames(moving, 2.0, max_frames=10)
    assert len(thin) == 10 and set(thin) <= set(km)
    assert len(select_distinct_frames(moving[:0])) == 0


# ------------------------------------------------------------------------------------------------ splits


def test_splits_are_deterministic_disjoint_and_sized():
    ids = [f"random:{k}" for k in range(6000)] + [f"bvh:cmu/clip_{k:03d}" for k in range(300)]
    a = [split_of(c) for c in ids]
    assert a == [split_of(c) for c in ids]
    counts = Counter(a)
    assert set(counts) == set(DEFAULT_FRACTIONS)
    for name, frac in DEFAULT_FRACTIONS.items():
        assert abs(counts[name] / len(ids) - frac) < 0.02
    # each clip is in exactly one split: the split sets partition the ids
    parts = {s: {c for c, x in zip(ids, a) if x == s} for s in counts}
    assert sum(len(v) for v in parts.values()) == len(set(ids))
    assert all(not (parts[x] & parts[y]) for x in parts for y in parts if x != y)
    # the seed changes the assignment, a tuple of fractions works like the dict
    b = [split_of(c, seed=1) for c in ids]
    assert np.mean([x != y for x, y in zip(a, b)]) > 0.2
    assert a == [split_of(c, (0.8, 0.1, 0.1)) for c in ids]
    assert {split_of(c, {"train": 1.0, "test": 0.0}) for c in ids[:200]} == {"train"}
    with pytest.raises(ValueError):
        split_of("x", {"train": -1, "test": 0})


def test_random_source_split_views_are_disjoint():
    src = RandomPoseSource(1, 300)
    parts = {s: {p.clip_id for p in src.samples(s)} for s in ("train", "val", "test")}
    assert sum(len(v) for v in parts.values()) == 300
    assert not (parts["train"] & parts["test"]) and not (parts["train"] & parts["val"])


# ----------------------------------------------------------------------------------------- mocap source


def test_bvh_source_static_clip_keeps_fewer_frames_than_moving(tmp_path):
    from autorig.io.bvh import write_bvh_22

    rng = np.random.default_rng(3)
    rest = reference_tpose() * 100
    for name, moving in (("still", False), ("dance", True)):
        L = _clip(240, moving, rng)
        write_bvh_22(tmp_path / "clips" / f"{name}.bvh", rest, L, np.tile(rest[0], (240, 1)), fps=60)
    (tmp_path / "clips" / "broken.bvh").write_text("HIERARCHY\nROOT x {\n")
    src = BvhPoseSource([tmp_path / "clips", tmp_path / "missing"], min_distance_deg=2.0, frame_step=2)
    assert src.clip_ids == ["bvh:clips/dance", "bvh:clips/still"]
    assert len(src.skipped) == 1 and src.skipped[0][0].endswith("broken.bvh")
    assert len(src.frames("bvh:clips/still")) < len(src.frames("bvh:clips/dance"))
    assert len(src.frames("bvh:clips/still")) <= 2 and len(src.frames("bvh:clips/dance")) > 15
    samples = list(src)
    assert len(samples) == len(src)
    assert all(s.local_rot.shape == (NUM_JOINTS, 3, 3) and s.local_rot.dtype == np.float32 for s in samples)
    # retargeting onto the skeleton the clip was made on gives its rotations back
    same = src.for_skeleton(reference_tpose())
    from autorig.io.bvh import read_bvh

    f = same.frames("bvh:clips/dance")
    m = read_bvh(tmp_path / "clips" / "dance.bvh")
    file_rot = m.rotations[f][:, [m.names.index(n) for n in JOINT_NAMES]]  # file order is depth-first
    assert np.abs(same.clip_rotations("bvh:clips/dance") - file_rot).max() < 1e-4
    assert np.array_equal(same.frames("bvh:clips/dance"), src.frames("bvh:clips/dance"))


def _real_bvh_root(source: str, request) -> Path:
    """One named mocap folder, read explicitly (never one in place of the other)."""
    if source == "assimp":
        if not (ASSIMP_BVH.is_dir() and any(ASSIMP_BVH.glob("*.bvh"))):
            pytest.skip("Debian's assimp-testmodels is not installed")
        return ASSIMP_BVH
    return request.getfixturevalue("shared_data") / "motion" / "cmu"


@pytest.mark.parametrize("source", ["assimp", "shared"])
def test_bvh_source_on_real_mocap(source, request):
    roots = [_real_bvh_root(source, request)]
    files = sorted(f for r in roots for f in r.glob("*.bvh"))[:3]
    src = BvhPoseSource(files, min_distance_deg=6.0, frame_step=4)
    assert not src.skipped
    for cid in src.clip_ids:
        fr = src.frames(cid)
        assert 5 < len(fr) and np.all(np.diff(fr) > 0)
    by_split = {s: src.samples(s, seed=0) for s in ("train", "val", "test")}
    assert sum(len(v) for v in by_split.values()) == len(src)
    clips = {s: {p.clip_id for p in v} for s, v in by_split.items()}
    assert not (clips["train"] & clips["test"]) and not (clips["train"] & clips["val"])
    # per-character retargeting keeps the kept frames
    tall = reference_tpose() * [1.0, 1.3, 1.0]
    other = src.for_skeleton(tall)
    cid = src.clip_ids[0]
    assert np.array_equal(other.frames(cid), src.frames(cid))
    assert other.clip_rotations(cid).shape == src.clip_rotations(cid).shape
    # retargeted mocap stays inside the 22 joints' everyday range for the most part
    L = src.clip_rotations(cid).astype(np.float64)
    assert within_limits(L, tol_deg=15.0)[:, 1:].mean() > 0.8


# ------------------------------------------------------------------------------------ autorig pose


def ball_character():
    """A character made of one small ball per joint, each fully weighted to its joint."""
    import trimesh

    from autorig.data.characters import Character

    rest = reference_tpose()
    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.02)
    verts, faces, weights = [], [], []
    for j in range(NUM_JOINTS):
        faces.append(ball.faces + len(ball.vertices) * j)
        verts.append(ball.vertices + rest[j])
        w = np.zeros((len(ball.vertices), NUM_JOINTS))
        w[:, j] = 1.0
        weights.append(w)
    return Character(id="balls", rest_verts=np.vstack(verts), faces=np.vstack(faces), weights=np.vstack(weights),
                     rest_joints=rest, source="test", licence="CC0")


def moving_bvh(path: Path, T: int = 60) -> Path:
    from autorig.io.bvh import write_bvh_22

    rest = reference_tpose() * 100
    L = _clip(T, True, np.random.default_rng(11))
    root = rest[0] + np.stack([np.linspace(0, 50, T), np.zeros(T), np.zeros(T)], axis=1)
    write_bvh_22(path, rest, L, root, fps=30)
    return path


def test_pose_command_writes_a_consistent_folder(tmp_path):
    import trimesh

    from autorig.commands.pose import make_pose_folder, read_pose_folder
    from autorig.geometry.kinematics import lbs, lbs_matrices
    from autorig.io.exchange import read_rignet_rig

    char = ball_character()
    bvh = moving_bvh(tmp_path / "walk.bvh")
    out = tmp_path / "set"
    man = make_pose_folder(char, bvh, out, frames="3,10,40", yaw="90")
    assert man["frames"] == [3, 10, 40] and man["yaw_deg"] == [90.0, 90.0, 90.0]
    d = read_pose_folder(out)
    P, V = 3, len(char.rest_verts)
    assert d["joints"].shape == (P, 22, 3) and d["rotations"].shape == (P, 22, 3, 3)
    assert d["posed_verts"].shape == (P, V, 3) and d["weights"].shape == (V, 22)
    assert list(d["joint_names"]) == list(JOINT_NAMES) and list(d["parents"]) == list(PARENTS)
    assert np.allclose(d["rest_verts"], char.rest_verts) and np.allclose(d["rest_joints"], char.rest_joints)
    # the ground truth is self-consistent: joints from rotations, mesh from LBS, locals compose to globals
    G = d["rotations"]
    assert np.allclose(np.asarray(local_to_global(d["local_rot"], list(PARENTS))), G, atol=1e-9)
    J = np.asarray(posed_joints_from_rotations(G, d["rest_joints"], list(PARENTS), d["root_pos"]))
    assert np.allclose(J, d["joints"], atol=1e-9)
    pv = np.asarray(lbs(d["rest_verts"][None], d["weights"][None].astype(np.float64),
                        lbs_matrices(G, J, d["rest_joints"][None])))
    assert np.abs(pv - d["posed_verts"]).max() < 1e-5
    # each ball sits on its posed joint (it is weighted to it alone)
    centres = d["posed_verts"].reshape(P, 22, -1, 3).mean(2)
    assert np.abs(centres - d["joints"]).max() < 1e-4
    # the retargeted pose is the clip's (the clip was made on this skeleton), turned 90 degrees
    from autorig.io.bvh import read_bvh

    m = read_bvh(bvh)
    src = m.rotations[[3, 10, 40]][:, [m.names.index(n) for n in JOINT_NAMES]]
    Ry = np.asarray(axis_angle_to_matrix(np.array([0, np.pi / 2, 0])))
    assert np.abs(G - Ry @ np.asarray(local_to_global(src, list(PARENTS)))).max() < 1e-4
    # OBJ and RigNet files agree with the arrays
    for p, f in enumerate([3, 10, 40]):
        mesh = trimesh.load(out / "poses" / f"pose_{f:06d}.obj", process=False)
        assert np.abs(np.asarray(mesh.vertices) - d["posed_verts"][p]).max() < 1e-5
        assert np.array_equal(np.asarray(mesh.faces), d["faces"])
        rig = read_rignet_rig(out / "poses" / f"pose_{f:06d}_rig.txt", num_verts=V)
        assert rig.names == list(JOINT_NAMES) and np.abs(rig.joints - d["joints"][p]).max() < 1e-6
        assert np.abs(rig.weights - d["weights"]).max() < 1e-6
    rest_rig = read_rignet_rig(out / "rest_rig.txt", num_verts=V)
    assert np.abs(rest_rig.joints - char.rest_joints).max() < 1e-6
    assert (out / "rest.obj").is_file() and (out / "character.glb").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set", "walk.bvh"]  # no temporary folders left


def test_pose_command_frame_selection_and_refusals(tmp_path):
    from autorig.commands.pose import make_pose_folder, read_pose_folder
    from autorig.errors import InputError

    char = ball_character()
    bvh = moving_bvh(tmp_path / "walk.bvh", T=60)
    man = make_pose_folder(char, bvh, tmp_path / "every", every=25, glb=False)
    assert man["frames"] == [0, 25, 50] and not (tmp_path / "every" / "character.glb").exists()
    man = make_pose_folder(char, bvh, tmp_path / "key", max_frames=4, yaw="random", seed=2)
    assert 1 < len(man["frames"]) <= 4 and len(set(man["yaw_deg"])) == len(man["frames"])
    before = read_pose_folder(tmp_path / "key")["frames"]
    with pytest.raises(InputError, match="already exists"):
        make_pose_folder(char, bvh, tmp_path / "key", frames="1")
    assert np.array_equal(read_pose_folder(tmp_path / "key")["frames"], before)  # untouched
    make_pose_folder(char, bvh, tmp_path / "key", frames="1", force=True)
    assert list(read_pose_folder(tmp_path / "key")["frames"]) == [1]
    for kw in ({"frames": "5,99"}, {"frames": "a,b"}, {"every": 0}, {"yaw": "left"}):
        with pytest.raises(InputError):
            make_pose_folder(char, bvh, tmp_path / "bad", **kw)
        assert not (tmp_path / "bad").exists()
    with pytest.raises(InputError, match="no such"):
        make_pose_folder(char, tmp_path / "none.bvh", tmp_path / "bad")
    with pytest.raises(InputError, match="no such file"):
        make_pose_folder(str(tmp_path / "missing.fbx"), bvh, tmp_path / "bad")
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert not leftovers


def test_pose_cli_on_a_real_character(tmp_path, capsys):
    fbx = SHARED / "characters" / "mixamo_named" / "AnimatedWoman.fbx"
    if not fbx.is_file():
        pytest.skip("../shared/data characters are not present")
    from autorig.cli import main
    from autorig.commands.pose import read_pose_folder

    bvh = moving_bvh(tmp_path / "m.bvh", T=40)
    assert main(["pose", str(fbx), str(bvh), "--frames", "0,20,39", "-o", str(tmp_path / "out")]) == 0
    d = read_pose_folder(tmp_path / "out")
    assert d["posed_verts"].shape[0] == 3 and d["manifest"]["character"]["id"] == "AnimatedWoman"
    # bind frame: feet on the ground, height 1
    assert abs(d["rest_verts"][:, 1].min()) < 1e-6 and abs(np.ptp(d["rest_verts"][:, 1]) - 1) < 1e-6
    capsys.readouterr()
    assert main(["pose", str(fbx), str(bvh), "--frames", "400", "-o", str(tmp_path / "out2")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "outside the clip" in err[0] and not (tmp_path / "out2").exists()


def test_pose_command_writes_character_glb_in_metres(tmp_path):
    """glTF's unit is the metre: character.glb stands at the character's height in metres (the bind
    frame, height 1, scaled by ``meta["metres_per_unit"]``), while the arrays stay in bind units."""
    import dataclasses

    from autorig.commands.pose import make_pose_folder, read_pose_folder
    from autorig.io.character import load_rigged

    char = ball_character()
    char = dataclasses.replace(char, meta={**char.meta, "metres_per_unit": 1.75})
    bvh = moving_bvh(tmp_path / "walk.bvh", T=20)
    man = make_pose_folder(char, bvh, tmp_path / "set", frames="0,5")
    assert man["glb_metres_per_unit"] == 1.75
    rc = load_rigged(tmp_path / "set" / "character.glb", anim=False)
    bind_height = np.ptp(char.rest_verts[:, 1])
    np.testing.assert_allclose(np.ptp(np.asarray(rc.rest_verts)[:, 1]), 1.75 * bind_height, rtol=1e-5)
    d = read_pose_folder(tmp_path / "set")
    np.testing.assert_allclose(d["rest_verts"], char.rest_verts)   # the ground truth is not scaled
