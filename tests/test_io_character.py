"""Rigged characters from FBX (ufbx) and their mapping onto the 22 joints."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autorig.errors import InputError
from autorig.geometry.kinematics import lbs
from autorig.io.character import load_rigged
from autorig.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS

REPO = Path(__file__).resolve().parents[1]


#: The first 17 FBX characters (Mixamo-named and the Quaternius rig).
_FIRST = ("mixamo_named", "quaternius_rig")


def _characters(shared_data, first_only: bool = False):
    files = sorted((shared_data / "characters").glob("*/*.fbx"))
    if first_only:
        files = [f for f in files if f.parent.name in _FIRST]
        assert len(files) == 17
    else:
        # 17 from before, plus the Quaternius knight and the five fruit characters.
        assert len(files) == 23
    return files


def test_reskinning_reproduces_ufbx_posed_mesh(shared_data):
    """The rest mesh skinned with the file's own weights (kinematics.lbs) to a clip frame
    equals the mesh as ufbx evaluates that frame, within 1e-3 of the character height."""
    errors = {}
    for f in _characters(shared_data):
        ch = load_rigged(f)
        assert ch.clips, f.name
        ci = int(np.argmax([c.num_frames for c in ch.clips]))
        frame = ch.clips[ci].num_frames // 2
        ref = ch.evaluated_posed_verts(ci, frame)
        mine = lbs(ch.rest_verts, ch.weights, ch.skinning_matrices(ci, frame))
        # The pose is a real deformation, not the rest mesh.
        assert np.abs(ref - ch.rest_verts).max() > 1e-2 * ch.height(), f.name
        errors[f.name] = np.abs(mine - ref).max() / ch.height()
    bad = {k: v for k, v in errors.items() if v > 1e-3}
    assert not bad, bad


def test_rigid_decomposition_matches_where_bones_do_not_scale(shared_data):
    """T(p) R T(-b) from the per-joint rotations reproduces the exact skinning maps
    for every clip that does not scale bones."""
    first = _characters(shared_data, first_only=True)
    for f in first[:5] + first[6:8]:
        ch = load_rigged(f)
        for ci, c in enumerate(ch.clips[:3]):
            if c.rigidity > 1e-3:
                continue
            fr = c.num_frames - 1
            a = ch.posed_by_lbs(ci, fr, rigid=True)
            b = ch.posed_by_lbs(ci, fr)
            assert np.abs(a - b).max() < 1e-4 * ch.height(), (f.name, c.name)


def test_weights_renormalised_and_mapped(shared_data):
    for f in _characters(shared_data):
        ch = load_rigged(f, anim=False)
        np.testing.assert_allclose(ch.weights.sum(1), 1.0, atol=1e-12)
        assert (ch.weights >= 0).all()
        c22 = ch.to_22()
        assert c22.weights.shape == (len(ch.rest_verts), 22)
        np.testing.assert_allclose(c22.weights.sum(1), 1.0, atol=1e-12)
        known = np.isfinite(c22.rest_joints).all(1)
        assert [JOINT_NAMES[j] for j in np.flatnonzero(~known)] == c22.missing
        # Missing joints carry no weight; every kept vertex goes somewhere real.
        assert np.abs(c22.weights[:, ~known]).max(initial=0) == 0
        # Bind joints sit inside the character's extent.
        lo, hi = ch.rest_verts.min(0), ch.rest_verts.max(0)
        pad = 0.05 * (hi - lo).max()
        assert ((c22.rest_joints[known] > lo - pad) & (c22.rest_joints[known] < hi + pad)).all(), f.name
        # Bind pose with arms out: head above hips, hands far apart and level with each
        # other (the files face +X or +Z, so only the horizontal distance is checked).
        r = c22.rest_joints
        assert r[JOINT_INDEX["Head"], 1] > r[0, 1]
        hands = r[JOINT_INDEX["LeftHand"]] - r[JOINT_INDEX["RightHand"]]
        assert np.hypot(hands[0], hands[2]) > 0.4 * ch.height(), f.name
        assert abs(hands[1]) < 0.05 * ch.height(), f.name


def test_clips_on_the_22(shared_data):
    from autorig.geometry.kinematics import local_to_global

    f = shared_data / "characters" / "mixamo_named" / "AnimatedWoman.fbx"
    ch = load_rigged(f)
    c22 = ch.to_22()
    assert len(c22.clips) == len(ch.clips) == 10
    for c, src in zip(c22.clips, ch.clips):
        assert c.num_frames == src.num_frames and c.fps == 24.0
        assert c.local_rot.shape == (c.num_frames, 22, 3, 3) and c.root_pos.shape == (c.num_frames, 3)
        np.testing.assert_allclose(local_to_global(c.local_rot, np.array(PARENTS)), c.global_rot, atol=1e-9)
        np.testing.assert_allclose(c.root_pos, src.joint_pos[:, ch.joint_names.index("Hips")], atol=1e-9)
    # Sampling covers the clip at the file frame rate: Idle is 8.33 s at 24 fps.
    idle = next(c for c in c22.clips if c.name.endswith("Idle"))
    assert idle.num_frames == 201


def test_cowboy_ik_named_feet_are_the_feet(shared_data):
    ch = load_rigged(shared_data / "characters" / "quaternius_rig" / "Cowboy.fbx", anim=False)
    c22 = ch.to_22()
    assert c22.missing == ["LeftToeBase", "RightToeBase"]
    assert ch.joint_names[c22.jmap.source_of[JOINT_INDEX["LeftFoot"]]] == "FootIK.L"
    # A user map still wins over the hint.
    c = ch.to_22({"FootIK.L": None})
    assert "LeftFoot" in c.missing


def test_reader_process_exits_cleanly(shared_data):
    """ufbx segfaults at interpreter exit when its objects outlive the scene; the
    reader must leave a process that exits with status 0."""
    f = shared_data / "characters" / "quaternius_rig" / "Robot.fbx"
    code = (
        "import sys; from autorig.io.character import load_rigged; from autorig.io.mesh import load_mesh;"
        f"c = load_rigged({str(f)!r}); m = load_mesh({str(f)!r});"
        "v = c.evaluated_posed_verts(0, 1); print(len(c.rest_verts), len(m.verts), v.shape[0])"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-500:]
    n = [int(x) for x in proc.stdout.split()]
    assert n[0] == n[2] > 0


def test_ufbx_worker_alone_exits_cleanly(shared_data, tmp_path):
    import json

    f = shared_data / "characters" / "mixamo_named" / "Zombie.fbx"
    req = tmp_path / "req.json"
    out = tmp_path / "out.npz"
    req.write_text(json.dumps({"path": str(f), "out": str(out), "mode": "scene", "anim": True}))
    proc = subprocess.run([sys.executable, "-m", "autorig.io._fbx_worker", str(req)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-500:]
    with np.load(out) as z:
        assert int(z["num_instances"]) == 1 and len(z["stack_names"]) == 5


def test_errors(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_rigged(tmp_path / "none.fbx")
    p = tmp_path / "x.obj"
    p.write_text("v 0 0 0\n")
    with pytest.raises(InputError, match="unsupported rigged format"):
        load_rigged(p)
    q = tmp_path / "bad.fbx"
    q.write_bytes(b"Kaydara FBX Binary  \x00\x1a\x00" + b"\x00" * 40)
    with pytest.raises(InputError, match="no skeleton|cannot read FBX"):
        load_rigged(q)


def test_static_fbx_has_no_skeleton(tmp_path, shared_data):
    """A static FBX (here: none in ../shared, so write an ASCII FBX by hand) loads as a
    mesh and is refused as a rig with a clear message."""
    from autorig.io.mesh import load_mesh

    text = """; FBX 7.3.0 project file
FBXHeaderExtension:  {
    FBXHeaderVersion: 1003
    FBXVersion: 7300
}
Objects:  {
    Geometry: 1000, "Geometry::tri", "Mesh" {
        Vertices: *9 {
            a: 0,0,0,1,0,0,0,1,0
        }
        PolygonVertexIndex: *3 {
            a: 0,1,-3
        }
        GeometryVersion: 124
    }
    Model: 2000, "Model::tri", "Mesh" {
        Version: 232
    }
}
Connections:  {
    C: "OO",1000,2000
    C: "OO",2000,0
}
"""
    p = tmp_path / "tri.fbx"
    p.write_text(text)
    m = load_mesh(p)
    assert len(m.verts) == 3 and len(m.faces) == 1
    with pytest.raises(InputError, match="no skeleton"):
        load_rigged(p)


# ------------------------------------------------------------------ glTF node transforms


def _armatured_gltf(path: Path, A: np.ndarray, mesh_node: str, posed: bool, matrix: bool) -> tuple:
    """Write the stick figure of test_io_gltf as an exporter with an armature transform
    ``A`` (4, 4) does: vertices in the skin's own space (``A^-1 v``), inverse bind
    matrices relative to the armature, the root joint undoing ``A``. ``mesh_node``:
    ``"armature"`` gives the mesh node ``A`` too (the Ultimate Modular Women files),
    ``"none"`` leaves it at the scene root untransformed. ``posed`` rotates the left
    elbow in the stored node pose (files that rest in an animation pose). ``matrix``
    writes the armature transform as a node matrix instead of TRS.

    Returns (world bind vertices (V, 3), world bind joints (22, 3))."""
    import sys as _sys

    _sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_io_gltf import make_character

    from autorig.io.glb_attributes import top4_influences
    from autorig.io.gltf import _ARRAY_BUFFER, _FLOAT, _UINT, _USHORT, _Builder, _glb_bytes

    verts, faces, weights, b = make_character()
    Ainv = np.linalg.inv(A)
    vs = verts @ Ainv[:3, :3].T + Ainv[:3, 3]
    T = np.tile(np.eye(4), (22, 1, 1))
    T[:, :3, 3] = b
    ibm = np.linalg.inv(T) @ A  # inverse of the joints' armature-relative bind matrices
    bl = _Builder()
    pos = bl.add(vs.astype(np.float32), _FLOAT, "VEC3", _ARRAY_BUFFER, minmax=True)
    ji, jw = top4_influences(weights)
    jo = bl.add(ji.astype(np.uint16), _USHORT, "VEC4", _ARRAY_BUFFER)
    wo = bl.add(jw, _FLOAT, "VEC4", _ARRAY_BUFFER)
    ind = bl.add(faces.reshape(-1).astype(np.uint32), _UINT, "SCALAR")
    ib = bl.add(np.transpose(ibm, (0, 2, 1)).reshape(22, 16).astype(np.float32), _FLOAT, "MAT4")
    s = float(np.cbrt(np.linalg.det(A[:3, :3])))
    R = A[:3, :3] / s
    # quaternion (x, y, z, w) of R (a rotation about one axis here)
    w_ = np.sqrt(max(1e-12, 1 + np.trace(R))) / 2
    q = [(R[2, 1] - R[1, 2]) / (4 * w_), (R[0, 2] - R[2, 0]) / (4 * w_), (R[1, 0] - R[0, 1]) / (4 * w_), w_]
    arm = ({"matrix": [float(x) for x in A.T.reshape(-1)]} if matrix else
           {"translation": [float(x) for x in A[:3, 3]], "rotation": [float(x) for x in q], "scale": [s, s, s]})
    nodes = [{"name": "Body", "mesh": 0, "skin": 0, **(arm if mesh_node == "armature" else {})},
             {"name": "Armature", "children": [2 + PARENTS.index(-1)], **arm}]
    for j in range(22):
        p = PARENTS[j]
        nd = {"name": "mixamorig:" + JOINT_NAMES[j]}
        if p < 0:
            nd["matrix"] = [float(x) for x in (Ainv @ T[j]).T.reshape(-1)]
        else:
            nd["translation"] = [float(x) for x in b[j] - b[p]]
        kids = [2 + c for c in range(22) if PARENTS[c] == j]
        if kids:
            nd["children"] = kids
        nodes.append(nd)
    if posed:
        nodes[2 + JOINT_INDEX["LeftForeArm"]]["rotation"] = [0.0, 0.0, float(np.sin(0.4)), float(np.cos(0.4))]
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1]}], "nodes": nodes,
           "meshes": [{"primitives": [{"attributes": {"POSITION": pos, "JOINTS_0": jo, "WEIGHTS_0": wo},
                                       "indices": ind, "mode": 4}]}],
           "skins": [{"joints": [2 + j for j in range(22)], "inverseBindMatrices": ib}],
           "accessors": bl.accessors, "bufferViews": bl.views, "buffers": [{"byteLength": len(bl.blob)}]}
    path.write_bytes(_glb_bytes(doc, bytes(bl.blob)))
    return verts, b


@pytest.mark.parametrize("mesh_node", ["armature", "none"])
@pytest.mark.parametrize("posed", [False, True])
@pytest.mark.parametrize("matrix", [False, True])
def test_gltf_armature_transforms_reach_joints_and_vertices(tmp_path, mesh_node, posed, matrix):
    """A 100x scale and a Z-up rotation on the armature (and on the mesh node, or not),
    as TRS or as a matrix, with the nodes resting in the bind pose or in another pose:
    the bind mesh and joints come out in the world frame the file means, together."""
    c, s = np.cos(-np.pi / 2), np.sin(-np.pi / 2)
    A = np.eye(4)
    A[:3, :3] = 100.0 * np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    A[:3, 3] = [0.5, 0.0, -2.0]
    p = tmp_path / "armature.glb"
    verts, b = _armatured_gltf(p, A, mesh_node, posed, matrix)
    rc = load_rigged(p, anim=False)
    scale = np.ptp(verts[:, 1])
    np.testing.assert_allclose(rc.rest_verts, verts, atol=1e-5 * scale)
    order = [rc.joint_names.index("mixamorig:" + n) for n in JOINT_NAMES]
    np.testing.assert_allclose(rc.bind_positions[order], b, atol=1e-5 * scale)
    assert rc.height() == pytest.approx(scale, rel=1e-6)
    moved = np.abs(rc.posed_verts - rc.rest_verts).max()
    assert (moved > 1e-2 * scale) if posed else (moved < 1e-5 * scale)


def test_detached_weighted_bone_goes_to_the_nearest_joint():
    """A weighted bone that is neither inside nor above the body's mapped chain (a second
    root carrying a hat) gives its skin to the 22-joint nearest its vertices; bones of
    the chain, and weightless ones, are left to the usual folding."""
    import numpy as np

    from autorig.io.character_model import detached_bone_targets
    from autorig.skeleton import JOINT_INDEX, JOINT_NAMES, match_skeleton

    names = ["Root"] + list(JOINT_NAMES) + ["HatBone", "Prop"]
    parents = [-1] + [(-1 if p < 0 else p + 1) for p in __import__("autorig.skeleton", fromlist=["PARENTS"]).PARENTS]
    parents[1] = 0                                   # Hips under the armature root
    parents += [-1, -1]                              # HatBone and Prop: roots of their own
    jmap = match_skeleton(names, parents)
    rng = np.random.default_rng(0)
    rest = rng.normal(size=(22, 3))
    head = rest[JOINT_INDEX["Head"]]
    verts = np.concatenate([rng.normal(size=(20, 3)), head + 0.01 * rng.normal(size=(5, 3))])
    W = np.zeros((25, len(names)))
    W[:20, 1 + JOINT_INDEX["Spine"]] = 1.0           # body skin on a mapped joint
    W[20:, names.index("HatBone")] = 1.0             # the hat on the detached bone
    out = detached_bone_targets(W, verts, parents, jmap, rest)
    assert out == {names.index("HatBone"): JOINT_INDEX["Head"]}
    # the armature root above the chain is not detached even when it carries weight
    W[:2, 0] = 1.0
    W[:2, 1 + JOINT_INDEX["Spine"]] = 0.0
    assert names.index("Root") not in detached_bone_targets(W, verts, parents, jmap, rest)
