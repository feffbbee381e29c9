"""The evaluator end to end on a tiny synthetic dataset folder (DESIGN.md shards)."""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autorig import skeleton as sk

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def synth_dataset(tmp_path_factory) -> Path:
    from _synthetic_shards import write_shard

    root = tmp_path_factory.mktemp("synth_eval")
    for i in range(2):
        write_shard(root / "test" / f"synth{200 + i:03d}.npz", 200 + i, poses=2, resolution=24)
    return root


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _write_rignet(path: Path, joints: np.ndarray, weights: np.ndarray, names) -> None:
    lines = [f"joints {n} {x:.8f} {y:.8f} {z:.8f}" for n, (x, y, z) in zip(names, joints)]
    lines.append(f"root {names[0]}")
    for v, row in enumerate(weights):
        nz = np.nonzero(row > 0)[0]
        lines.append("skin " + str(v) + " " + " ".join(f"{names[j]} {row[j]:.6f}" for j in nz))
    for c, p in enumerate(sk.PARENTS):
        if p >= 0:
            lines.append(f"hier {names[p]} {names[c]}")
    path.write_text("\n".join(lines) + "\n")


def test_end_to_end_outputs_and_gt_sanity(synth_dataset, tmp_path):
    from autorig.evaluate import runner

    samples = list(runner.iter_samples(synth_dataset))
    assert [s.id for s in samples] == ["synth200_000", "synth200_001", "synth201_000", "synth201_001"]
    # An external RigNet-format folder: GT joints with generic names and a displaced hand,
    # GT weights, for every sample; one sample left out to check it is reported, not fatal.
    ext = tmp_path / "rignet_out"
    ext.mkdir()
    names = [f"j{i}" for i in range(22)]
    for s in samples[:-1]:
        J = s.joints.copy()
        J[sk.JOINT_INDEX["LeftHand"]] += np.array([0.0, 0.2, 0.0]) * s.height
        _write_rignet(ext / f"{s.id}_rig.txt", J, s.weights, names)
    out = tmp_path / "eval"
    cmd = [sys.executable, str(REPO / "scripts" / "evaluate.py"), "--dataset", str(synth_dataset),
           "--methods", "template_fit,gt_joints", "--external", f"rignet={ext}", "-o", str(out), "-q"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    for f in ("per_sample.csv", "per_character.csv", "per_joint.csv", "table.md", "summary.json",
              "per_joint_error.png", "worst_cases.png"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    rows = _rows(out / "per_sample.csv")
    assert len(rows) == 4 * 3
    gt = [r for r in rows if r["method"] == "gt_joints"]
    for r in gt:
        assert float(r["mpjpe"]) == 0.0
        assert float(r["s_emd"]) < 1e-9
        assert float(r["iou"]) == 1.0 and float(r["precision"]) == 1.0 and float(r["recall"]) == 1.0
        assert float(r["skin_l1"]) < 1e-5 and float(r["skin_dist_avg"]) < 1e-5
        # GT rotations + exact inverse LBS must give back the GT T-pose, and re-posing it is exact.
        assert float(r["unposed_error"]) < 1e-4
        assert float(r["repose_error"]) < 1e-4
        assert float(r["rot_err"]) < 1e-3 and float(r["rot_err_nonleaf"]) < 1e-3
    tf = [r for r in rows if r["method"] == "template_fit"]
    assert all(r["error"] == "" for r in tf)
    # IK rotations from fitted joints: finite and clearly not the ground truth's
    assert all(0.5 < float(r["rot_err_nonleaf"]) < 120.0 for r in tf)
    assert all(not math.isfinite(float(r["rot_err"] or "nan")) for r in rows if r["method"] == "rignet")  # no rotations
    assert all(0.0 < float(r["mpjpe"]) < 0.3 for r in tf)
    # The external rig: 21 joints exact, one off by 0.2 heights -> MPJPE 0.2 / 22 (Hungarian).
    ex = [r for r in rows if r["method"] == "rignet"]
    assert [r["error"] != "" for r in ex] == [False, False, False, True]
    for r in ex[:-1]:
        assert float(r["mpjpe"]) == pytest.approx(0.2 / 22, rel=1e-4)
        assert float(r["recall"]) == pytest.approx(21 / 22)
        assert float(r["skin_l1"]) < 1e-4  # weights mapped back onto the 22 by the matching
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"] == {"template_fit": 4, "gt_joints": 4, "rignet": 3}
    table = (out / "table.md").read_text()
    assert "Pinocchio (paper)" in table and "0.0913" in table and "60.4%" in table
    assert "**template_fit** (this evaluator)" in table
    chars = _rows(out / "per_character.csv")
    assert {(r["method"], r["character"]) for r in chars} >= {("gt_joints", "synth200"), ("gt_joints", "synth201")}


def test_pinocchio_external_is_read_and_mapped(synth_dataset, tmp_path):
    from autorig.evaluate import runner

    s = next(iter(runner.iter_samples(synth_dataset, limit=1)))
    # A Pinocchio 18-joint skeleton taken from the GT joints it maps to.
    tgt = [sk.JOINT_INDEX[runner.PINOCCHIO_TO_22[n]] for n in runner.PINOCCHIO_JOINTS]
    par = {"shoulders": -1, "back": "shoulders", "hips": "back", "head": "shoulders"}
    for side in "lr":
        par.update({f"{side}thigh": "hips", f"{side}knee": f"{side}thigh", f"{side}ankle": f"{side}knee",
                    f"{side}foot": f"{side}ankle", f"{side}shoulder": "shoulders",
                    f"{side}elbow": f"{side}shoulder", f"{side}hand": f"{side}elbow"})
    idx = {n: i for i, n in enumerate(runner.PINOCCHIO_JOINTS)}
    parents = [-1 if par[n] == -1 else idx[par[n]] for n in runner.PINOCCHIO_JOINTS]
    d = tmp_path / "pin" / s.id
    d.mkdir(parents=True)
    d.joinpath("skeleton.out").write_text("\n".join(
        f"{i} {x} {y} {z} {p}" for i, ((x, y, z), p) in enumerate(zip(s.joints[tgt], parents))) + "\n")
    # Every vertex fully on the thigh bone (lthigh -> lknee): it moves with lthigh = LeftUpLeg.
    bones = [c for c in range(18) if parents[c] >= 0]
    att = np.zeros((len(s.verts), len(bones)))
    att[:, bones.index(idx["lknee"])] = 1.0
    np.savetxt(d / "attachment.out", att)
    m = runner.ExternalMethod("pinocchio", tmp_path / "pin")
    pred = m.predict(s)
    assert pred.joints.shape == (18, 3) and not pred.same_topology
    assert np.all(pred.weights22[:, sk.JOINT_INDEX["LeftUpLeg"]] == 1.0)
    met, per_joint = runner.score(s, pred, np.full(22, 1e-6))
    assert met["mpjpe"] == pytest.approx(0.0, abs=1e-12)  # every Pinocchio joint sits on a GT joint
    assert met["precision"] == 1.0 and met["recall"] == pytest.approx(18 / 22)
    assert np.isnan(per_joint).sum() == 4  # Spine1, Neck, both clavicles unmatched


def test_bad_inputs_one_line_error(tmp_path):
    cmd = [sys.executable, str(REPO / "scripts" / "evaluate.py"), "--dataset", str(tmp_path / "nope"),
           "--methods", "gt_joints", "-o", str(tmp_path / "o")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    assert r.stderr.strip().count("\n") == 0 and "does not exist" in r.stderr
    r2 = subprocess.run(cmd[:3] + [str(tmp_path)] + ["--methods", "bogus", "-o", str(tmp_path / "o")],
                        capture_output=True, text=True, timeout=120)
    assert r2.returncode == 1 and "unknown method" in r2.stderr
    assert not (tmp_path / "o").exists()


def test_swing_ik_reproduces_posed_chain():
    from autorig.baselines.template_fit import TEMPLATE_T_POSE
    from autorig.evaluate.ik import swing_ik
    from autorig.geometry.kinematics import posed_joints_from_rotations
    from autorig.geometry.rotations import axis_angle_to_matrix

    rng = np.random.default_rng(3)
    local = axis_angle_to_matrix(rng.normal(0, 0.4, (22, 3)))
    from autorig.geometry.kinematics import local_to_global

    G = np.asarray(local_to_global(local, list(sk.PARENTS)))
    bind = TEMPLATE_T_POSE * 1.8
    posed = np.asarray(posed_joints_from_rotations(G, bind, list(sk.PARENTS)))
    R, b = swing_ik(posed)
    re = np.asarray(posed_joints_from_rotations(R, b, list(sk.PARENTS), posed[0]))
    np.testing.assert_allclose(re, posed, atol=1e-9)
    # Bone lengths are kept, and bind bones point along the template's directions
    # wherever a joint has a single child.
    for c, p in enumerate(sk.PARENTS):
        if p >= 0:
            assert np.linalg.norm(b[c] - b[p]) == pytest.approx(np.linalg.norm(posed[c] - posed[p]))
            if len(sk.CHILDREN[p]) == 1:
                d = (b[c] - b[p]) / np.linalg.norm(b[c] - b[p])
                t = (bind[c] - bind[p]) / np.linalg.norm(bind[c] - bind[p])
                np.testing.assert_allclose(d, t, atol=1e-9)
    # Joints with several children (Hips, Spine2) are fully determined: the true rotation.
    np.testing.assert_allclose(R[sk.JOINT_INDEX["Hips"]], G[sk.JOINT_INDEX["Hips"]], atol=1e-9)
    np.testing.assert_allclose(R[sk.JOINT_INDEX["Spine2"]], G[sk.JOINT_INDEX["Spine2"]], atol=1e-9)
    # Rotations are proper.
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)


def test_pose_folder_is_read_and_gt_scores_zero(shared_data, tmp_path):
    from autorig.commands.pose import make_pose_folder
    from autorig.evaluate import runner

    out = tmp_path / "woman_indian"
    make_pose_folder(str(shared_data / "characters" / "mixamo_named" / "AnimatedWoman.fbx"),
                     str(shared_data / "motion" / "cmu" / "indian_04.bvh"), str(out), max_frames=2, glb=False)
    samples = list(runner.iter_samples(tmp_path))  # a folder of pose folders
    assert [s.id for s in samples] == ["woman_indian_000", "woman_indian_001"]
    s = samples[0]
    # Network frame: largest extent 1, feet on y = 0; the height is the normalisation scale.
    assert np.ptp(s.verts, axis=0).max() == pytest.approx(1.0)
    assert s.verts[:, 1].min() == pytest.approx(0.0, abs=1e-9)
    pred = runner.GTJointsMethod().predict(s)
    met, _ = runner.score(s, pred, np.full(22, 0.01))
    assert met["mpjpe"] == 0.0
    assert met["unposed_error"] < 1e-4 and met["repose_error"] < 1e-4


def test_ours_and_ours_ik_through_the_pipeline(synth_dataset):
    """The pipeline adapter with tiny trained weights (accuracy is not the point here)."""
    from _rig_helpers import tiny_weights

    from autorig.evaluate import runner

    s = next(iter(runner.iter_samples(synth_dataset, limit=1)))
    tol = np.full(22, 0.05 * s.height)
    w = tiny_weights()
    for name in ("ours", "ours_ik"):
        m = runner.make_method(name, weights=str(w))
        pred = m.predict(s)
        assert pred.joints.shape == (22, 3) and pred.weights22.shape == (len(s.verts), 22)
        assert pred.unposed_verts.shape == s.verts.shape and pred.bind_joints.shape == (22, 3)
        met, _ = runner.score(s, pred, tol)
        assert all(np.isfinite(met[k]) for k in runner.METRIC_KEYS), met
    # ours_ik re-poses its own T-pose exactly into the input with its IK rotations.
    from autorig.evaluate.ik import swing_ik
    from autorig.geometry.kinematics import lbs, lbs_matrices

    R, bind = swing_ik(pred.joints)
    back = np.asarray(lbs(pred.unposed_verts, pred.weights22, lbs_matrices(R, pred.joints, bind)))
    np.testing.assert_allclose(back, s.verts, atol=1e-6)



def test_error_attribution_methods_replace_one_network_each_by_the_truth(synth_dataset):
    """true_joints keeps the true joints exactly (JointNet out of the chain); true_joints_rotations
    also the true rotations, so what is left of its unposing error is the skin weights': with the
    true weights the same unposing is exact."""
    from _rig_helpers import tiny_weights

    from autorig.evaluate import runner
    from autorig.geometry.kinematics import lbs, lbs_matrices

    s = next(iter(runner.iter_samples(synth_dataset, limit=1)))
    tol = np.full(22, 0.05 * s.height)
    w = str(tiny_weights())
    tj = runner.make_method("true_joints", weights=w).predict(s)
    np.testing.assert_allclose(tj.joints, s.joints, atol=1e-9)
    met, _ = runner.score(s, tj, tol)
    assert met["mpjpe"] < 1e-9 and np.isfinite(met["unposed_error"]) and met["rot_err"] > 0.1   # RotNet's own
    tr = runner.make_method("true_joints_rotations", weights=w).predict(s)
    met, _ = runner.score(s, tr, tol)
    assert met["mpjpe"] < 1e-9 and met["rot_err"] < 1e-6
    # its unposed mesh re-poses into the input through the same weights and true rotations
    back = np.asarray(lbs(tr.unposed_verts, tr.weights22, lbs_matrices(s.rotations, s.joints, tr.bind_joints)))
    np.testing.assert_allclose(back, s.verts, atol=1e-6)
    gt = runner.make_method("gt_joints").predict(s)
    assert runner.score(s, gt, tol)[0]["unposed_error"] < 1e-6 < met["unposed_error"]

def test_pairs_collapsed_is_broken_down_by_pair(synth_dataset):
    """score(): each pair's own column says which pair a pose collapsed; pairs_collapsed is their any."""
    from autorig.evaluate import runner
    from autorig.skeleton import JOINT_INDEX

    s = next(iter(runner.iter_samples(synth_dataset, limit=1)))
    tol = np.full(22, 0.05 * s.height)
    met, _ = runner.score(s, runner.Prediction(s.joints.copy()), tol)
    assert met["pairs_collapsed"] == 0.0 and all(met[k] == 0.0 for k in runner.PAIR_COLLAPSE_KEYS)
    pred = s.joints.copy()
    a, b = JOINT_INDEX["LeftUpLeg"], JOINT_INDEX["RightUpLeg"]
    pred[a] = pred[b] = (s.joints[a] + s.joints[b]) / 2     # both hips on the midline
    met, _ = runner.score(s, runner.Prediction(pred), tol)
    assert met["pairs_collapsed"] == 1.0
    assert {k: met[k] for k in runner.PAIR_COLLAPSE_KEYS} == {
        "collapsed_Shoulder": 0.0, "collapsed_UpLeg": 1.0, "collapsed_Foot": 0.0, "collapsed_Hand": 0.0}
