"""Characters: anny re-binding, stylisation, rigged files and the Mixamo layout reader."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from autorig.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS

J = JOINT_INDEX


@pytest.fixture(scope="module")
def anny_source():
    pytest.importorskip("anny")
    from autorig.data.characters import AnnySource

    return AnnySource()


@pytest.fixture(scope="module")
def body(anny_source):
    return anny_source.random_character(np.random.default_rng(3), "body")


def _check_bind_frame(c, tol=1e-6):
    assert c.rest_verts[:, 1].min() == pytest.approx(0.0, abs=tol)
    assert np.ptp(c.rest_verts[:, 1]) == pytest.approx(1.0, abs=tol)
    assert abs(c.rest_joints[0, 0]) < tol and abs(c.rest_joints[0, 2]) < tol
    np.testing.assert_allclose(c.weights.sum(1), 1.0, atol=1e-9)
    assert (c.weights >= 0).all()
    assert np.isfinite(c.rest_joints).all()


def test_anny_bind_frame_and_tpose(body):
    c = body
    _check_bind_frame(c)
    assert c.weights.shape == (len(c.rest_verts), NUM_JOINTS)
    # Facing +Z, left on +X, head up.
    assert c.rest_joints[J["LeftHand"], 0] > 0.25 and c.rest_joints[J["RightHand"], 0] < -0.25
    assert c.rest_joints[J["LeftToeBase"], 2] > c.rest_joints[J["LeftFoot"], 2] + 0.03
    assert c.rest_joints[J["Head"], 1] > c.rest_joints[J["Hips"], 1] + 0.25
    # T-pose: the arm chain is horizontal (anny's rest is an A-pose, ~45 degrees down).
    for side in ("Left", "Right"):
        arm = c.rest_joints[[J[side + "Arm"], J[side + "ForeArm"], J[side + "Hand"]]]
        assert np.ptp(arm[:, 1]) < 0.01
        assert np.ptp(arm[:, 2]) < 0.01


def test_anny_single_shell_and_finger_fold(anny_source, body):
    from autorig.data.characters import largest_component_mask

    # Eyes and tongue shells are dropped: one connected body.
    assert largest_component_mask(body.faces, len(body.rest_verts)).all()
    st = anny_source._prepare()
    assert st["removed_vertices"] > 0
    # Every finger bone of anny folds into its hand.
    jm = st["jmap"]
    for s, name in enumerate(st["labels"]):
        if "Hand" in name and any(f in name for f in ("Thumb", "Index", "Middle", "Ring", "Pinky")):
            side = "Left" if "Left" in name else "Right"
            assert jm.target_of[s] == J[side + "Hand"], name
    # Hands carry weight (the fingers' folded in).
    assert body.weights[:, J["LeftHand"]].sum() > 50


def test_anny_phenotypes_differ(anny_source):
    thin = anny_source.character({"age": 0.7, "weight": 0.0, "muscle": 0.2, "gender": 1.0}, "thin")
    heavy = anny_source.character({"age": 0.7, "weight": 1.0, "muscle": 0.2, "gender": 1.0}, "heavy")
    child = anny_source.character({"age": 0.34, "weight": 0.5, "gender": 0.5}, "child")
    adult = anny_source.character({"age": 0.7, "weight": 0.5, "gender": 0.5}, "adult")

    def belly(c):  # depth of the lower torso, relative to the height (1)
        return np.ptp(c.rest_verts[c.weights[:, J["Spine"]] > 0.5, 2])

    def head(c):  # head height relative to the body height
        return 1.0 - c.rest_joints[J["Head"], 1]

    assert belly(heavy) > 1.25 * belly(thin)
    assert head(child) > 1.1 * head(adult)
    assert child.meta["metres_per_unit"] < adult.meta["metres_per_unit"]


def _box(lo, hi):
    """(8, 3) corners and (12, 3) outward triangles of an axis-aligned box."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def _box_man():
    """A T-posed figure of boxes (bind frame, height 1), its 22 joints and 22-joint
    weights (each box skinned wholly to one joint). Returns verts, faces, weights,
    joints and the box (lo, hi) of each joint's part."""
    parts = {  # joint -> box
        "Hips": ([-0.1, 0.45, -0.06], [0.1, 0.55, 0.06]),
        "Spine2": ([-0.12, 0.55, -0.07], [0.12, 0.8, 0.07]),
        "Head": ([-0.06, 0.8, -0.06], [0.06, 1.0, 0.06]),
        "LeftArm": ([0.12, 0.72, -0.04], [0.3, 0.79, 0.04]),
        "LeftForeArm": ([0.3, 0.72, -0.04], [0.55, 0.79, 0.04]),
        "RightArm": ([-0.3, 0.72, -0.04], [-0.12, 0.79, 0.04]),
        "RightForeArm": ([-0.55, 0.72, -0.04], [-0.3, 0.79, 0.04]),
        "LeftUpLeg": ([0.03, 0.25, -0.05], [0.13, 0.45, 0.05]),
        "LeftLeg": ([0.03, 0.0, -0.05], [0.13, 0.25, 0.05]),
        "RightUpLeg": ([-0.13, 0.25, -0.05], [-0.03, 0.45, 0.05]),
        "RightLeg": ([-0.13, 0.0, -0.05], [-0.03, 0.25, 0.05]),
    }
    verts, faces, weights = [], [], []
    for name, (lo, hi) in parts.items():
        v, f = _box(lo, hi)
        w = np.zeros((8, NUM_JOINTS))
        w[:, J[name]] = 1.0
        faces.append(f + sum(len(x) for x in verts))
        verts.append(v)
        weights.append(w)
    # A foot: a box in front of the shin, skinned to the shin like a rig with no foot bone.
    for sx, leg in ((1, "LeftLeg"), (-1, "RightLeg")):
        v, f = _box([0.03 * sx if sx > 0 else -0.13, 0.0, -0.05], [0.13 if sx > 0 else -0.03, 0.06, 0.16])
        w = np.zeros((8, NUM_JOINTS))
        w[:, J[leg]] = 1.0
        faces.append(f + sum(len(x) for x in verts))
        verts.append(v)
        weights.append(w)
    joints = np.full((NUM_JOINTS, 3), np.nan)
    for n, p in {"Hips": [0, 0.5, 0], "Spine": [0, 0.58, 0], "Spine1": [0, 0.65, 0], "Spine2": [0, 0.72, 0],
                 "Neck": [0, 0.8, 0], "Head": [0, 0.85, 0], "LeftShoulder": [0.05, 0.76, 0],
                 "LeftArm": [0.13, 0.755, 0], "LeftForeArm": [0.3, 0.755, 0], "LeftHand": [0.5, 0.755, 0],
                 "RightShoulder": [-0.05, 0.76, 0], "RightArm": [-0.13, 0.755, 0],
                 "RightForeArm": [-0.3, 0.755, 0], "RightHand": [-0.5, 0.755, 0],
                 "LeftUpLeg": [0.08, 0.45, 0], "LeftLeg": [0.08, 0.25, 0], "LeftFoot": [0.08, 0.05, 0],
                 "LeftToeBase": [0.08, 0.02, 0.1], "RightUpLeg": [-0.08, 0.45, 0], "RightLeg": [-0.08, 0.25, 0],
                 "RightFoot": [-0.08, 0.05, 0], "RightToeBase": [-0.08, 0.02, 0.1]}.items():
        joints[J[n]] = p
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(weights), joints, parts


def _inside_any_box(p, boxes, pad=1e-9):
    return any(np.all(p >= np.asarray(lo) - pad) and np.all(p <= np.asarray(hi) + pad) for lo, hi in boxes)


def test_place_missing_toes():
    from autorig.data.characters import place_missing_toes

    verts, faces, w, joints, _ = _box_man()
    # The rig has feet (skinning the foot boxes) but no toes.
    for side in ("Left", "Right"):
        foot_box = (verts[:, 2] > 0.055) | (verts[:, 1] < 0.061) & (np.abs(verts[:, 0]) > 0.0)
        on = (w[:, J[side + "Leg"]] > 0) & foot_box & (np.sign(verts[:, 0]) == (1 if side == "Left" else -1))
        w[on, J[side + "Foot"]] = w[on, J[side + "Leg"]]
        w[on, J[side + "Leg"]] = 0.0
    joints[J["LeftToeBase"]] = np.nan
    joints[J["RightToeBase"]] = np.nan
    j2, w2, placed = place_missing_toes(verts, w, joints, ["LeftToeBase", "RightToeBase"], faces)
    assert placed == ["LeftToeBase", "RightToeBase"]
    assert np.isfinite(j2).all()
    toe = j2[J["LeftToeBase"]]
    # In front of the ankle, inside the foot box (x 0.03..0.13, y 0..0.06, z up to 0.16).
    assert toe[2] > 0.05 and 0.0 < toe[1] < 0.06 and toe[0] == pytest.approx(0.08)
    assert _inside_any_box(toe, [([0.03, 0.0, -0.05], [0.13, 0.06, 0.16])])
    np.testing.assert_allclose(w2.sum(1), 1.0)
    # The front of the foot moves to the toe; nothing behind the ankle does.
    assert w2[:, J["LeftToeBase"]].max() > 0.9 and w2[verts[:, 2] < 0.0, J["LeftToeBase"]].max() < 1e-9


def test_placement_rules_put_every_joint_inside_its_part():
    """A rig with no hands, feet, toes, neck or clavicles and a two-segment spine: every
    rule places its joint inside the box figure, and the limb ends take weight."""
    from autorig.data.characters import PLACEMENT_RULES, place_missing_joints

    verts, faces, w, joints, parts = _box_man()
    lost = ["Neck", "LeftShoulder", "RightShoulder", "LeftHand", "RightHand",
            "LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase"]
    truth = joints.copy()
    for n in lost:
        joints[J[n]] = np.nan
    j2, w2, placed = place_missing_joints(verts, w, joints, lost, faces)
    assert sorted(placed) == sorted(lost)
    boxes = list(parts.values()) + [([0.03, 0.0, -0.05], [0.13, 0.06, 0.16]), ([-0.13, 0.0, -0.05], [-0.03, 0.06, 0.16])]
    for n in lost:
        assert _inside_any_box(j2[J[n]], boxes), (n, j2[J[n]])
        # Near where a complete rig has it (the box figure's own joints).
        assert np.linalg.norm(j2[J[n]] - truth[J[n]]) < 0.12, (n, j2[J[n]], truth[J[n]])
    np.testing.assert_allclose(w2.sum(1), 1.0)
    # Hands and feet take the end of their limb; Neck and clavicles take no weight.
    for n in ("LeftHand", "RightHand", "LeftFoot", "RightFoot", "LeftToeBase"):
        assert w2[:, J[n]].max() > 0.9, n
    for n in ("Neck", "LeftShoulder", "RightShoulder"):
        assert w2[:, J[n]].max() == 0.0
    # The hand sits at the wrist: past the elbow, short of the fist's far end.
    assert 0.3 < j2[J["LeftHand"], 0] < 0.55 and j2[J["RightHand"], 0] == pytest.approx(-j2[J["LeftHand"], 0])
    assert set(PLACEMENT_RULES) >= {"Hand", "Foot", "ToeBase", "Neck", "Shoulder", "Spine1"}


def test_character_placed_defaults_to_nothing():
    from autorig.data.characters import Character

    c = Character("x", np.zeros((3, 3)), np.array([[0, 1, 2]]), np.full((3, NUM_JOINTS), 1 / NUM_JOINTS),
                  np.zeros((NUM_JOINTS, 3)), "test", "CC0")
    assert c.placed.shape == (NUM_JOINTS,) and not c.placed.any()
    with pytest.raises(ValueError, match="placed"):
        c.replace(placed=np.zeros(3, bool))


# ---------------------------------------------------------------------------------------- rigged files


def test_rigged_quaternius_without_toes(shared_data):
    pytest.importorskip("ufbx")
    from autorig.data.characters import load_rigged_character

    c = load_rigged_character(shared_data / "characters" / "quaternius_rig" / "Male_Casual.fbx")
    _check_bind_frame(c)
    # No toe bones, and two spine segments (Spine1 is interpolated).
    assert set(c.meta["placed_joints"]) == {"LeftToeBase", "RightToeBase", "Spine1"}
    assert [JOINT_NAMES[j] for j in np.flatnonzero(c.placed)] == c.meta["placed_joints"]
    assert {"LeftToeBase", "RightToeBase"} <= set(c.meta["missing_joints"])
    assert c.rest_joints[J["LeftToeBase"], 2] > c.rest_joints[J["LeftFoot"], 2]
    assert c.rest_joints[J["LeftHand"], 0] > 0.2


def test_rigged_mixamo_named(shared_data):
    pytest.importorskip("ufbx")
    from autorig.data.characters import load_rigged_character

    c = load_rigged_character(shared_data / "characters" / "mixamo_named" / "AnimatedWoman.fbx")
    _check_bind_frame(c)
    assert c.meta["placed_joints"] == [] and not c.placed.any()
    assert c.rest_joints[J["LeftToeBase"], 2] > c.rest_joints[J["LeftFoot"], 2]


# ------------------------------------------------------------------------------------ Mixamo layout


def _write_layout(root: Path, c, name: str, local_matrices: bool):
    for d in ("objs", "transforms", "weights", "animated"):
        (root / d).mkdir(parents=True, exist_ok=True)
    with open(root / "objs" / f"{name}.obj", "w") as f:
        for v in c.rest_verts:
            f.write(f"v {v[0]:.7f} {v[1]:.7f} {v[2]:.7f}\n")
        for t in c.faces + 1:
            f.write(f"f {t[0]} {t[1]} {t[2]}\n")
    lines = []
    for j in range(NUM_JOINTS):
        p = c.rest_joints[j] - (c.rest_joints[PARENTS[j]] if (local_matrices and PARENTS[j] >= 0) else 0.0)
        M = np.eye(4)[:3]
        M[:, 3] = p
        lines.append(",".join(f"{x:.7f}" for x in M.ravel()))
    (root / "transforms" / f"{name}.txt").write_text("\n".join(lines) + "\n")
    np.savetxt(root / "weights" / f"{name}.txt", c.weights, fmt="%.7f")


@pytest.mark.parametrize("local_matrices", [False, True])
def test_mixamo_layout_roundtrip(tmp_path, body, local_matrices):
    from autorig.data.mixamo_layout import is_layout, list_layout_characters, load_layout_character

    # Write the character in a foreign frame (Z-up, facing -Y, 1.7 units tall) so the reader must canonicalise.
    R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    foreign = body.replace(rest_verts=body.rest_verts @ R.T * 1.7, rest_joints=body.rest_joints @ R.T * 1.7)
    _write_layout(tmp_path, foreign, "hero", local_matrices)
    (tmp_path / "weights" / "orphan.txt").write_text("0\n")  # no mesh: not listed
    assert is_layout(tmp_path)
    assert list_layout_characters(tmp_path) == ["hero"]
    c = load_layout_character(tmp_path, "hero")
    np.testing.assert_allclose(c.rest_joints, body.rest_joints, atol=1e-5)
    np.testing.assert_allclose(c.rest_verts, body.rest_verts, atol=1e-5)
    np.testing.assert_allclose(c.weights, body.weights, atol=1e-5)
    np.testing.assert_array_equal(c.faces, body.faces)


def test_mixamo_layout_sparse_named_weights(tmp_path, body):
    from autorig.data.mixamo_layout import read_layout_joints, read_layout_weights

    lines = [f"{JOINT_NAMES[j]} {p[0]} {p[1]} {p[2]}" for j, p in enumerate(body.rest_joints)][::-1]
    (tmp_path / "t.txt").write_text("\n".join(lines))
    np.testing.assert_allclose(read_layout_joints(tmp_path / "t.txt"), body.rest_joints)
    (tmp_path / "w.txt").write_text("0 mixamorig:Hips 0.25 Spine 0.75\n2 Head 1.0\n")
    W = read_layout_weights(tmp_path / "w.txt", 3)
    assert W[0, J["Hips"]] == 0.25 and W[0, J["Spine"]] == 0.75 and W[2, J["Head"]] == 1.0
    assert W[1, 0] == 1.0  # an unlisted vertex goes to the root, rows still sum to 1
    (tmp_path / "bad.txt").write_text("0 Tail 1.0\n")
    with pytest.raises(ValueError, match="unknown joint"):
        read_layout_weights(tmp_path / "bad.txt", 3)


# ------------------------------------------------------------------------- welding game meshes


def test_weld_character_mesh_merges_split_seams_and_averages_their_weights():
    import trimesh

    from autorig.data.characters import weld_character_mesh

    rng = np.random.default_rng(3)
    box = trimesh.creation.box()
    # flat-shaded: each face its own corners; a corner's copies carry slightly different weights
    sv = box.vertices[box.faces.reshape(-1)]
    sf = np.arange(len(sv)).reshape(-1, 3)
    base_w = rng.random((len(box.vertices), 22)) ** 3
    w = base_w[box.faces.reshape(-1)] + 0.01 * rng.random((len(sv), 22))
    w /= w.sum(1, keepdims=True)
    v, f, wv = weld_character_mesh(sv, sf, w)
    assert len(v) == 8 and len(f) == len(sf)
    np.testing.assert_allclose(v[f], sv[sf])                 # same triangles
    np.testing.assert_allclose(wv.sum(1), 1.0)
    for k in range(len(v)):                                  # each corner: the mean of its copies
        copies = np.all(sv == v[k], axis=1)
        np.testing.assert_allclose(wv[k], w[copies].mean(0) / w[copies].mean(0).sum(), atol=1e-12)
    # a welded mesh comes back as it was
    v2, f2, w2 = weld_character_mesh(v, f, wv)
    assert v2 is v and w2 is wv


def test_decimated_flat_shaded_game_character_keeps_its_feet(shared_data):
    # The builder decimated this flat-shaded glTF (13,884 vertices, 6,872 faces) without
    # welding it: its feet ended 0.18 of its height from any vertex, and the shards taught
    # JointNet feet outside the mesh.
    from scipy.spatial import cKDTree

    from autorig.data.build import decimate_character
    from autorig.data.characters import load_rigged_character

    c = load_rigged_character(shared_data / "characters" / "quaternius_ultimate_modular_women" / "Witch.gltf")
    v, f, w = decimate_character(c, 2000)
    assert len(v) <= 2000
    d, _ = cKDTree(v).query(c.rest_joints[~c.placed])
    assert d.max() < 0.07, d.round(3)
    feet = [J["LeftFoot"], J["RightFoot"]]
    assert cKDTree(v).query(c.rest_joints[feet])[0].max() < 0.03
