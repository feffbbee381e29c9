"""``autorig rig``, ``autorig demo`` and ``autorig animate`` end to end, through the real CLI.

The rig runs with tiny weights trained by the tests (see _rig_helpers). The checks
on the outputs do not depend on how good those weights are: the rigged GLB reloads
with 22 Mixamo joints and normalised weights, and its ``input_pose`` clip puts the
T-pose mesh back onto the input mesh (the export / inverse-LBS chain is exact).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autorig.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS

from _rig_helpers import REPO, humanoid, tiny_weights, write_obj

HERE = Path(__file__).resolve().parent


def _cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "autorig", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=600)


@pytest.fixture(scope="module")
def weights():
    return tiny_weights()


@pytest.fixture(scope="module")
def rigged(tmp_path_factory, weights):
    d = tmp_path_factory.mktemp("rig")
    c = humanoid("walk", n=4000, yaw=20.0)
    src = write_obj(d / "walker.obj", c.verts, c.faces)
    out = d / "out"
    p = _cli("rig", src, "-o", out, "--weights", weights, "--up-axis", "Y")
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    return c, out, p


def test_writes_every_output(rigged):
    _, out, p = rigged
    assert (out / ".autorig-output").is_file()  # lets a rerun replace the folder
    names = sorted(x.name for x in out.iterdir() if not x.name.startswith("."))
    assert names == sorted(["rigged.glb", "unposed.obj", "skeleton.bvh", "weights.npz", "rig.txt", "preview.png",
                            "report.json"])
    assert not [x for x in out.parent.iterdir() if x.name.startswith(".out.")]
    assert "wrote" in p.stdout and "total" in p.stdout
    lines = p.stdout.strip().splitlines()
    assert lines[-2] == f"view it: autorig view {out}"  # the way to look at it
    sc = json.loads((out / "report.json").read_text())["selfcheck"]
    assert sc["verdict"] in ("good", "check", "failed") and 0.0 <= sc["score"] <= 1.0
    assert lines[-1].startswith(f"verdict: {sc['verdict']} (score {sc['score']:.2f})")   # the last word
    assert set(sc["checks"]) >= {"stretched_faces", "folded_faces", "height_ratio", "bbox_ratio",
                                 "skeleton_height_ratio", "joints_outside", "pair_separation", "bone_ratio",
                                 "skin_outliers", "min_confidence", "confidence"}
    assert len(sc["checks"]["confidence"]) == 22 and sc["attempts"][0]["name"] == "first"
    assert (out / "preview.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (out / "preview.png").stat().st_size > 20000


def test_rigged_glb_reloads_and_reproduces_the_input(rigged):
    from autorig.io.character import load_rigged

    c, out, _ = rigged
    rig = load_rigged(out / "rigged.glb")
    assert rig.num_joints == NUM_JOINTS
    assert [n.split(":")[-1] for n in rig.joint_names] == list(JOINT_NAMES)
    W = np.asarray(rig.weights)
    assert W.shape == (len(c.verts), NUM_JOINTS)
    np.testing.assert_allclose(W.sum(1), 1.0, atol=1e-5)
    clips = {cl.name: i for i, cl in enumerate(rig.clips)}
    assert "input_pose" in clips
    posed = rig.posed_by_lbs(clips["input_pose"], 0)
    height = np.ptp(c.verts[:, 1])
    err = np.linalg.norm(posed - c.verts, axis=1)
    assert err.max() < 0.01 * height, f"input_pose frame is {err.max() / height:.4f} heights off"
    c22 = rig.to_22()
    assert not c22.missing


def test_glb_passes_gltf_validator(rigged):
    import shutil

    from test_io_gltf import _validator_node_path  # the io tests' runner (installs the npm package if it can)

    if shutil.which("node") is None:
        pytest.skip("node is not installed")
    node_path = _validator_node_path()
    if node_path is None:
        pytest.skip("the gltf-validator npm package is not available")
    _, out, _ = rigged
    p = subprocess.run(["node", str(HERE / "gltf_validate.js"), str(out / "rigged.glb")], capture_output=True,
                       text=True, env=dict(os.environ, NODE_PATH=node_path), timeout=120)
    if p.returncode == 2:
        pytest.skip(f"the validator could not run: {p.stderr.strip()[:200]}")
    report = json.loads(p.stdout)
    assert report["numErrors"] == 0, report["messages"][:10]


def test_other_outputs_agree_with_each_other(rigged):
    from autorig.geometry.kinematics import forward_kinematics, lbs, lbs_matrices
    from autorig.io.bvh import read_bvh
    from autorig.io.exchange import read_rignet_rig

    c, out, _ = rigged
    with np.load(out / "weights.npz", allow_pickle=False) as z:
        W, bind, posed, G = z["weights"], z["bind_joints"], z["posed_joints"], z["global_rotations"]
        assert list(z["joint_names"]) == list(JOINT_NAMES) and list(z["parents"]) == list(PARENTS)
    np.testing.assert_allclose(W.sum(1), 1.0, atol=1e-5)
    unposed = np.loadtxt([ln[2:] for ln in (out / "unposed.obj").read_text().splitlines() if ln.startswith("v ")])
    assert unposed.shape == c.verts.shape
    # skinning the unposed OBJ with the npz reproduces the input
    back = lbs(unposed, W.astype(np.float64), lbs_matrices(G, posed, bind))
    np.testing.assert_allclose(back, c.verts, atol=1e-4 * np.ptp(c.verts[:, 1]))
    # the BVH frame is the same pose
    m = read_bvh(out / "skeleton.bvh")
    names = [n.split(":")[-1] for n in m.names]  # BVH lists joints depth-first
    assert m.num_frames == 1 and sorted(names) == sorted(JOINT_NAMES)
    root = int(np.flatnonzero(np.asarray(m.parents) < 0)[0])
    _, pos = forward_kinematics(m.rotations[0], m.offsets, list(m.parents), m.translations[0, root])
    order = [names.index(n) for n in JOINT_NAMES]
    np.testing.assert_allclose(pos[order], posed, atol=1e-4 * np.ptp(c.verts[:, 1]))
    # RigNet txt: bind joints and weights
    rr = read_rignet_rig(out / "rig.txt", num_verts=len(c.verts))
    assert rr.names == list(JOINT_NAMES) and list(rr.parents) == list(PARENTS)
    np.testing.assert_allclose(rr.joints, bind, atol=1e-6)
    np.testing.assert_allclose(rr.weights, W, atol=1e-6)


def test_report_json(rigged):
    c, out, _ = rigged
    r = json.loads((out / "report.json").read_text())
    assert r["mesh"]["vertices"] == len(c.verts) and r["mesh"]["faces"] == len(c.faces)
    assert r["mesh"]["shells"] == 1
    for k in ("load", "sdf", "jointnet", "rotnet", "geodesic", "skinnet", "unpose", "total"):
        assert k in r["timings_s"] and r["timings_s"][k] >= 0
    assert isinstance(r["warnings"], list)
    assert set(r["joints"]) == set(JOINT_NAMES)
    assert set(r["outputs"]) == {"rigged.glb", "unposed.obj", "skeleton.bvh", "weights.npz", "rig.txt", "preview.png",
                                 "report.json"}


def test_format_subset_and_rerun(tmp_path, weights):
    c = humanoid("wave", n=2000)
    src = write_obj(tmp_path / "w.obj", c.verts, c.faces)
    out = tmp_path / "o"
    p = _cli("rig", src, "-o", out, "--weights", weights, "--format", "glb,json")
    assert p.returncode == 0, p.stderr
    assert sorted(x.name for x in out.iterdir() if x.name[0] != ".") == ["report.json", "rigged.glb"]
    p = _cli("rig", src, "-o", out, "--weights", weights, "--format", "obj,npz", "--no-preview")
    assert p.returncode == 0, p.stderr
    # replaced, not merged; a folder holding only these is still recognised by its marker
    assert sorted(x.name for x in out.iterdir() if x.name[0] != ".") == ["unposed.obj", "weights.npz"]
    p = _cli("rig", src, "-o", out, "--weights", weights, "--format", "json")
    assert p.returncode == 0, p.stderr
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep")
    p = _cli("rig", src, "-o", foreign, "--weights", weights)
    assert p.returncode == 1 and "not an autorig output" in p.stderr
    assert [x.name for x in foreign.iterdir()] == ["notes.txt"]


def test_rigged_fbx_is_rigged_as_posed(tmp_path, weights, shared_data):
    fbx = sorted((shared_data / "characters" / "mixamo_named").glob("*.fbx"))
    if not fbx:
        pytest.skip("no mixamo_named FBX")
    out = tmp_path / "fbx"
    p = _cli("rig", fbx[0], "-o", out, "--weights", weights, "--format", "glb,json")
    assert p.returncode == 0, p.stderr
    from autorig.io.mesh import load_mesh

    m = load_mesh(fbx[0])  # the mesh as posed in the file; its rig is not used
    r = json.loads((out / "report.json").read_text())
    assert r["mesh"]["vertices"] == len(m.verts) and r["mesh"]["faces"] == len(m.faces)
    np.testing.assert_allclose(r["mesh"]["bbox_min"], m.verts.min(0), rtol=1e-6, atol=1e-6)


def test_demo(tmp_path, weights):
    p = _cli("demo", "-o", tmp_path / "demo", "--weights", weights, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    names = {x.name for x in (tmp_path / "demo").iterdir()}
    assert {"input.obj", "rigged.glb", "preview.png", "report.json"} <= names
    assert "stage timings" in p.stdout and "jointnet" in p.stdout


def test_animate(tmp_path):
    from autorig.commands.demo import POSES, pose_rotations, procedural_bind_joints
    from autorig.commands.rig_folder import rig_to_folder
    from autorig.io.bvh import write_bvh_22
    from autorig.io.character import load_rigged
    from autorig.pipeline import Pipeline

    from _rig_helpers import OracleModels

    # a rig with a true T-pose bind skeleton (the oracle's), so retargeted poses are checkable
    c = humanoid("walk", n=3000)
    out = tmp_path / "rig"
    rig_to_folder((c.verts, c.faces), out, formats=["glb"], up_axis="Y", pipeline=Pipeline(weights=OracleModels(c)))
    # a clip on a different (procedural, metre-scale) 22-joint skeleton, 3 frames
    bind = procedural_bind_joints() * 1.1
    L = np.stack([pose_rotations(POSES[k]) for k in ("tpose", "walk", "wave")])
    root = np.array([bind[0], bind[0] + [0, 0, 0.3], bind[0] + [0, 0, 0.6]])
    write_bvh_22(tmp_path / "clip.bvh", bind, L, root, fps=10.0)
    anim = tmp_path / "animated.glb"
    p = _cli("animate", out / "rigged.glb", tmp_path / "clip.bvh", "-o", anim, "--preview", tmp_path / "strip.png")
    assert p.returncode == 0, p.stderr
    rig = load_rigged(anim)
    clip = next(cl for cl in rig.clips if cl.name == "clip")
    assert clip.num_frames == 3
    assert (tmp_path / "strip.png").stat().st_size > 10000
    # frame 0 of the clip is the source's T-pose: the character comes back to its bind pose
    posed0 = rig.posed_by_lbs(rig.clips.index(clip), 0)
    bind_v = np.asarray(rig.rest_verts)
    off = posed0 - bind_v
    assert np.abs(off - off.mean(0)).max() < 0.02 * np.ptp(bind_v[:, 1])
    # frame 1 is the walk pose on a 10% larger skeleton: the character takes the same pose as its input mesh
    posed1 = rig.posed_by_lbs(rig.clips.index(clip), 1)
    d = posed1 - c.verts
    assert np.abs(d - d.mean(0)).max() < 0.02 * np.ptp(c.verts[:, 1])
    p = _cli("animate", out / "rigged.glb", tmp_path / "missing.bvh", "-o", tmp_path / "x.glb")
    assert p.returncode == 3 and "Traceback" not in p.stderr and not (tmp_path / "x.glb").exists()


def test_strict_exit_follows_the_verdict(rigged, tmp_path):
    """--strict: exit 10 exactly when the verdict is failed; the rig is written either way."""
    c, out, _ = rigged
    src = out.parent / "walker.obj"
    out2 = tmp_path / "strict"
    p = _cli("rig", src, "-o", out2, "--weights", tiny_weights(), "--up-axis", "Y", "--strict", "--format", "json",
             "--no-second-try")
    sc = json.loads((out2 / "report.json").read_text())["selfcheck"]
    verdict = sc["verdict"]
    assert p.returncode == (10 if verdict == "failed" else 0), (p.returncode, verdict, p.stderr)
    assert p.stdout.strip().splitlines()[-1].startswith(f"verdict: {verdict}")
    # --no-second-try hands over the first rig whatever its verdict; the second try is on by default
    assert [a["name"] for a in sc["attempts"]] == ["first"] and sc["chosen"] == "first"
    from autorig.cli import build_parser

    assert build_parser().parse_args(["rig", "a.obj", "-o", "b"]).second_try is True
    assert build_parser().parse_args(["rig", "a.obj", "-o", "b", "--no-second-try"]).second_try is False
