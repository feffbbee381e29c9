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
