"""Every rigged character in ``../shared/data/characters`` loads correctly.

One test per file (skipped without ``../shared``), asserting:

* the bind height of the skinned meshes (from the skin's bind matrices) is within 5% of
  their height as the file's node transforms place them without skinning (the 100x node
  scales of some GLBs broke exactly this). Rigid parts are left out of this comparison:
  the nodes place them in the pose the nodes rest in, which is not the bind pose when a
  file rests in an animation pose (the space kit's pistols hang from lowered hands and
  make that mesh 12% taller). Files whose skinned positions are quantized integers
  (KHR_mesh_quantization: the quantizer moves the dequantization into the inverse bind
  matrices, so the nodes alone place a 2 cm cube) are compared with the mesh as glTF's
  skinning formula draws it instead (:func:`autorig.io.scene_mesh.read_gltf_scene`);
* every joint, placed by a rule or not, lies inside the volume or within one voxel of
  it, on the SDF the dataset builder computes (network-frame normalisation, the CPU
  profile's grid resolution);
* the 22-joint weights are non-negative and sum to 1;
* the placed-joint mask agrees with ``meta`` and every placed joint has its rule.
"""
from __future__ import annotations


import numpy as np
import pytest
import yaml

from conftest import REPO_ROOT, SHARED_DATA

CHARACTERS = SHARED_DATA / "characters"
_FILES = (
    sorted(str(p.relative_to(CHARACTERS)) for p in CHARACTERS.rglob("*")
           if p.suffix.lower() in (".fbx", ".glb", ".gltf") and p.is_file())
    if CHARACTERS.is_dir() else []
)

#: Files that cannot load for a reason outside our control, with the reason. None now;
#: a file listed here is xfailed with the reason instead of failing.
UNLOADABLE: dict[str, str] = {}


#: Joints that the files themselves put more than a voxel outside the mesh (measured
#: on the builder's grid). The loader keeps a file's joints as they are; these are
#: listed so that any change, better or worse, shows.
RIG_JOINTS_OUTSIDE: dict[str, set[str]] = {
    # The mechs' root bone "Body" (taken as Hips: no bone is named so) carries no skin
    # and sits below and in front of the torso, between the legs: 1.2, 3.1, 6.0 voxels.
    "quaternius_mech_pack/George.glb": {"Hips"},
    "quaternius_mech_pack/Mike.glb": {"Hips"},
    "quaternius_mech_pack/Stan.glb": {"Hips"},
    # Toe bones just under the thin banana feet (1.05, 1.12 voxels).
    "quaternius_fruit_characters/Banana.fbx": {"LeftToeBase", "RightToeBase"},
    # Knee bones just in front of the knees (1.16, 1.24 voxels).
    "quaternius_rig/Cowboy.fbx": {"LeftLeg", "RightLeg"},
    # The Rangers are outfit parts only: a hood with no head inside, so the Head bone
    # sits in the hood's empty interior (1.38, 1.6 voxels).
    "quaternius_modular_outfits_fantasy/Female_Ranger.gltf": {"Head"},
    "quaternius_modular_outfits_fantasy/Male_Ranger.gltf": {"Head"},
    # The pirate Skeleton's body is bones: the Hips and clavicle bones lie between them
    # (1.63, 2.93, 2.93 voxels).
    "quaternius_pirate_kit/Characters_Skeleton.gltf": {"Hips", "LeftShoulder", "RightShoulder"},
    # The RPG Wizard is a robe and sleeves with a face, hands and shoes: no body inside.
    # The shell's hollow is outside the volume, and so is every bone in it (1.0 to 4.5
    # voxels from the cloth).
    "quaternius_rpg_characters/Wizard.glb": {"Hips", "Spine", "Spine2", "Neck", "LeftShoulder", "LeftArm",
                                             "LeftForeArm", "RightShoulder", "RightArm", "RightForeArm",
                                             "LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg"},
}

#: Placed joints more than a voxel outside the mesh, with the reason: the Wizard's Spine1,
#: halfway between its Spine and Spine2 (two spine segments), lies in the robe's hollow
#: with them (4 voxels from the cloth; see RIG_JOINTS_OUTSIDE).
PLACED_JOINTS_OUTSIDE: dict[str, set[str]] = {
    "quaternius_rpg_characters/Wizard.glb": {"Spine1"},
}


def _quantized_skin(path) -> bool:
    """Whether a glTF stores a skinned mesh's positions as integers (KHR_mesh_quantization)."""
    if path.suffix.lower() not in (".glb", ".gltf"):
        return False
    from autorig.io.gltf_doc import GltfDocument

    d = GltfDocument(path)
    return any(d.j["accessors"][p["attributes"]["POSITION"]]["componentType"] != 5126
               for n in d.j.get("nodes", []) if "mesh" in n and "skin" in n
               for p in d.j["meshes"][n["mesh"]]["primitives"] if "POSITION" in p.get("attributes", {}))


def _surface_distance(verts: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(P,) exact distance from each point (P, 3) to the triangle mesh."""
    from autorig.geometry.voxel import closest_points_on_triangles

    tri = verts[faces]
    out = np.empty(len(points))
    for i, p in enumerate(points):
        q = closest_points_on_triangles(tri[:, 0], tri[:, 1], tri[:, 2], np.broadcast_to(p, (len(tri), 3)))
        out[i] = np.sqrt(((q - p) ** 2).sum(1).min())
    return out


def _sdf_resolution() -> int:
    cfg = yaml.safe_load((REPO_ROOT / "configs" / "data" / "cpu.yaml").read_text())
    return int(cfg["sdf"]["resolution"])


def test_every_shared_file_is_listed(shared_data):
    """The parametrised list is the folder's content (186 files: 17 older FBX, 39 added
    second, then 130 in 12 more folders, the 42 compressed VALID avatars among them)."""
    assert len(_FILES) == 186
    assert sum(f.startswith("valid_avatars/") for f in _FILES) == 42


@pytest.mark.parametrize("rel", _FILES or ["(no ../shared)"])
def test_shared_character_loads(shared_data, rel):
    from autorig.data.characters import PLACEMENT_RULES, load_rigged_character
    from autorig.geometry.normalize import fit_normalization
    from autorig.geometry.voxel import compute_sdf
    from autorig.io.character import load_rigged
    from autorig.skeleton import JOINT_NAMES

    if rel in UNLOADABLE:
        pytest.xfail(UNLOADABLE[rel])
    path = shared_data / "characters" / rel
    rc = load_rigged(path, anim=False)
    up = "XYZ".index(rc.up_axis.lstrip("+-")) if rc.up_axis.lstrip("+-") in ("X", "Y", "Z") else 1
    n = rc.skinned_vertices
    assert 0 < n <= len(rc.rest_verts)
    bind_height = float(np.ptp(rc.rest_verts[:n, up]))
    if _quantized_skin(path):
        from autorig.io.scene_mesh import read_gltf_scene

        drawn, _, _ = read_gltf_scene(path)
        mesh_height = float(np.ptp(drawn[:, up]))  # every mesh, as a viewer draws the rest pose
        bind_height = rc.height()
    else:
        mesh_height = float(np.ptp(rc.scene_verts[:n, up]))
    assert abs(bind_height / mesh_height - 1.0) < 0.05, (rel, bind_height, mesh_height)

    c = load_rigged_character(path)
    # Weights: non-negative rows summing to 1.
    assert (c.weights >= 0).all()
    np.testing.assert_allclose(c.weights.sum(1), 1.0, atol=1e-9)
    # Placed joints: mask, names and rules agree.
    names = [JOINT_NAMES[j] for j in np.flatnonzero(c.placed)]
    assert names == c.meta["placed_joints"]
    assert set(c.meta["placement_rules"]) == set(names)
    assert all(r in PLACEMENT_RULES.values() for r in c.meta["placement_rules"].values())
    assert np.isfinite(c.rest_joints).all()

    # Joints inside the volume, on the grid the builder uses.
    norm = fit_normalization(c.rest_verts, up_axis="Y")
    vn, jn = norm.apply(c.rest_verts), norm.apply(c.rest_joints)
    sdf = compute_sdf(vn, c.faces, resolution=_sdf_resolution())
    vox = sdf.voxel_size
    # Outside the volume, the distance to it is the distance to its surface; the grid's
    # trilinear SDF overstates that near thin parts, so the exact distance decides.
    d = np.where(sdf.sample(jn) < 0, 0.0, _surface_distance(vn, c.faces, jn)) / vox
    far = {JOINT_NAMES[j]: round(float(d[j]), 2) for j in np.flatnonzero(d > 1.0)}
    placed_far = {n: v for n, v in far.items() if c.placed[JOINT_NAMES.index(n)]}
    assert set(placed_far) == PLACED_JOINTS_OUTSIDE.get(rel, set()), \
        (rel, "placed joints outside the volume, in voxels:", placed_far)
    rig_far = {n: v for n, v in far.items() if n not in placed_far}
    assert set(rig_far) == RIG_JOINTS_OUTSIDE.get(rel, set()), (rel, "file joints outside the volume, in voxels:", rig_far)


def test_casual_bind_height_in_file_units(shared_data):
    """The issue's case: Casual.glb's armature and mesh nodes carry a 100x scale and a
    Z-up rotation; the bind pose must be 1.85 tall along glTF's +Y, joints included."""
    from autorig.io.character import load_rigged

    rc = load_rigged(shared_data / "characters" / "quaternius_ultimate_modular_women_glb" / "Casual.glb",
                     anim=False)
    assert rc.height() == pytest.approx(1.85, abs=0.01)
    b = rc.bind_positions
    head = b[rc.joint_names.index("Head")]
    hips = b[rc.joint_names.index("Hips")]
    assert 0.3 < (head[1] - hips[1]) / rc.height() < 0.5


def test_gltf_rest_pose_skinning_matches_the_spec(shared_data):
    """Re-skinning the bind-frame mesh with the stored node pose reproduces glTF's own
    formula ``sum_j w_j W_j IBM_j v`` on the raw accessors, for a file whose nodes rest in
    the bind pose (Casual) and one whose nodes rest in an animation pose (Cow)."""
    from autorig.geometry.kinematics import lbs
    from autorig.io.character import load_rigged
    from autorig.io.character_model import world_chain
    from autorig.io.gltf import _Doc, _primitives, _trs_matrix

    for rel in ("quaternius_ultimate_modular_women_glb/Casual.glb", "quaternius_ultimate_animated_characters/Cow.gltf"):
        path = shared_data / "characters" / rel
        rc = load_rigged(path, anim=False)
        d = _Doc(path)
        nodes = d.j["nodes"]
        parent = np.full(len(nodes), -1)
        for i, n in enumerate(nodes):
            for ch in n.get("children", []):
                parent[ch] = i
        L = np.stack([_trs_matrix(np.array(n.get("translation", [0.0] * 3)), np.array(n.get("rotation", [0, 0, 0, 1.0])),
                                  np.array(n.get("scale", [1.0] * 3))) for n in nodes])
        W = world_chain(L, parent)
        ref = []
        for n in nodes:
            if "mesh" not in n or "skin" not in n:
                continue
            sk = d.j["skins"][n["skin"]]
            ibm = d.accessor(sk["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
            M = W[sk["joints"]] @ ibm
            for v, _, attr in _primitives(d, n["mesh"], path):
                ji = d.accessor(attr["JOINTS_0"]).astype(int)
                wv = d.accessor(attr["WEIGHTS_0"])
                wv = wv / wv.sum(1, keepdims=True)
                vh = np.c_[v, np.ones(len(v))]
                ref.append(np.einsum("vk,vkij,vj->vi", wv, M[ji], vh)[:, :3])
        ref = np.concatenate(ref)
        joint_nodes = [next(i for i, n in enumerate(nodes) if n.get("name") == nm) for nm in rc.joint_names]
        mine = lbs(rc.rest_verts, rc.weights, W[joint_nodes] @ np.linalg.inv(rc.bind_matrices))
        assert np.abs(mine - ref).max() < 1e-4 * rc.height(), rel
        assert np.abs(rc.posed_verts - ref).max() < 1e-4 * rc.height(), rel


def test_unskinned_rule_on_kaykit(shared_data):
    """KayKit 1.0 hangs every weapon and shield of the pack on its hand-slot bones (no
    skin weight) and helmets and capes on the head and chest: the former are dropped,
    the latter kept as rigid parts of their bone, and both lists are recorded."""
    from autorig.data.characters import load_rigged_character
    from autorig.io.character import load_rigged
    from autorig.io.character_model import UNSKINNED_RULE
    from autorig.skeleton import JOINT_INDEX

    path = shared_data / "characters" / "kaykit_adventurers" / "Knight.glb"
    rc = load_rigged(path, anim=False)
    assert set(rc.dropped_meshes) == {"1H_Sword_Offhand", "Badge_Shield", "Rectangle_Shield", "Round_Shield",
                                      "Spike_Shield", "1H_Sword", "2H_Sword"}
    assert set(rc.rigid_meshes) == {"Knight_Helmet", "Knight_Cape"}
    c = load_rigged_character(path)
    assert c.meta["unskinned_rule"] == UNSKINNED_RULE
    assert c.meta["dropped_meshes"] == rc.dropped_meshes and c.meta["rigid_meshes"] == rc.rigid_meshes
    # The helmet rides on the head: the top of the character is all Head weight.
    top = c.rest_verts[:, 1] > 0.95
    assert top.any() and (c.weights[top, JOINT_INDEX["Head"]] == 1.0).all()
    # KayKit lacks neck and clavicles; the IK and control bones map to nothing.
    assert {"Neck", "LeftShoulder", "RightShoulder"} <= set(c.meta["placed_joints"])
    jm = rc.joint_map()
    for s, n in enumerate(rc.joint_names):
        if "IK" in n or "control" in n:
            assert jm.source_of[jm.target_of[s]] != s, n


def test_ik_foot_handles_are_not_feet(shared_data):
    """The cyberpunk character's Foot.L/R are weightless IK handles parented to the
    root; its feet are placed by the ankle rule instead, inside the shin's end."""
    from autorig.data.characters import load_rigged_character

    c = load_rigged_character(shared_data / "characters" / "quaternius_cyberpunk_kit" / "Character.glb")
    assert {"LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase"} <= set(c.meta["placed_joints"])


@pytest.mark.parametrize("name", ["Cowboy", "Goblin"])
def test_skin_on_a_second_root_bone_follows_the_head(shared_data, name):
    """Quaternius's Cowboy hat and Goblin eyes are skinned to a root bone of their own,
    beside the body's chain. Folded into the root they would stay with the Hips when the
    head turns; they go to the nearest joint (the Head) and the choice is recorded."""
    from autorig.data.characters import load_rigged_character
    from autorig.skeleton import JOINT_INDEX

    c = load_rigged_character(shared_data / "characters" / "quaternius_rig" / f"{name}.fbx")
    assert c.meta["reattached_bones"] == {"Bone": "Head"}
    # nothing above the shoulders is skinned to the Hips any more
    high = c.rest_verts[:, 1] > c.rest_joints[JOINT_INDEX["Neck"], 1]
    assert high.sum() > 30 and c.weights[high, JOINT_INDEX["Hips"]].max() < 1e-6


_AVATARS = [f for f in _FILES if f.startswith("valid_avatars/")]


@pytest.mark.parametrize("rel", _AVATARS or ["(no ../shared)"])
def test_valid_avatar_in_autorig_info(shared_data, rel):
    """Each VALID avatar (EXT_meshopt_compression, KHR_mesh_quantization, EXT_texture_webp,
    all required) reads in ``autorig info`` as a rigged character with all 22 joints, its
    mesh (the viewer's drawing, from the mesh reader) the same as the rig's bind mesh."""
    from autorig.commands.info import describe

    d = describe(shared_data / "characters" / rel)
    assert d["kind"] == "rigged" and d["unit_meters"] == 1.0
    assert len(d["rig"]["matched"]) == 22 and not d["rig"]["missing"]
    assert d["rig"]["skinned_vertices"] == d["vertices"] > 30000
    assert 1.5 < d["rig"]["bind_height"] < 1.95  # realistic adults, in metres
    assert abs(d["bbox_size"][1] / d["rig"]["bind_height"] - 1) < 1e-3  # the files rest in their bind pose
