"""Joints given by hand: the ``--joints`` file, the decoder around given joints, ``autorig rig --joints``.

The decoder test needs heatmaps whose answer is known: a stand-in JointNet puts one Gaussian
per joint at a procedural figure's true joints, with the two legs' labels swapped, as a small
network does. The real skeleton decoder then hands out a swapped leg; giving the two knees must
fix the whole leg pair and, with the true rotations and weights (the oracle's), give back the
true T-pose mesh.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from autorig.io.joints_file import JointsFileError, MARKERS, check_inside, parse_joints, read_joints_file
from autorig.skeleton import FLIP_PERMUTATION, JOINT_INDEX, JOINT_NAMES, NUM_JOINTS

from _rig_helpers import REPO, OracleModels, humanoid, tiny_weights, write_obj

LEGS = [JOINT_INDEX[s + n] for s in ("Left", "Right") for n in ("UpLeg", "Leg", "Foot", "ToeBase")]


def _cli(*args):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "autorig", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=600)


# ----------------------------------------------------------------------------------
# The file
# ----------------------------------------------------------------------------------


def test_joint_names_markers_and_prefixes():
    g = parse_joints(json.dumps({"LeftUpLeg": [1, 2, 3], "mixamorig:Head": [0, 1.5, 0], "left_knee": [0.1, 0.5, 0],
                                 "Groin": [0, 0.9, 0.0]}))
    assert g.names == ["Hips", "Head", "LeftUpLeg", "LeftLeg"]
    np.testing.assert_array_equal(g.positions["LeftLeg"], [0.1, 0.5, 0])
    assert g.markers == {"LeftLeg": "left_knee", "Hips": "groin"}
    a = g.array()
    assert a.shape == (NUM_JOINTS, 3) and np.isnan(a[JOINT_INDEX["Neck"]]).all()
    np.testing.assert_array_equal(a[JOINT_INDEX["LeftUpLeg"]], [1, 2, 3])
    assert set(MARKERS.values()) <= set(JOINT_NAMES)


def test_report_json_is_read_back_in_the_input_frame():
    rng = np.random.default_rng(0)
    R = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # a Z-up file: x_out = R x_file
    file_pts = rng.normal(size=(NUM_JOINTS, 3))
    rep = {"up_axis_rotation": R.tolist(),
           "joints": {n: {"posed": (R @ file_pts[i]).tolist(), "bind": [0, 0, 0], "confidence": 0.5}
                      for i, n in enumerate(JOINT_NAMES)}}
    g = parse_joints(json.dumps(rep))
    np.testing.assert_allclose(g.array(), file_pts, atol=1e-12)
    np.testing.assert_allclose(g.automatic, file_pts, atol=1e-12)  # an automatic rig's joints
    # a report of a corrected rig keeps pointing at the automatic rig it corrected
    rep["given_joints"] = {"names": ["LeftLeg"]}
    rep["automatic_joints"] = {n: (R @ (file_pts[i] + 1)).tolist() for i, n in enumerate(JOINT_NAMES)}
    np.testing.assert_allclose(parse_joints(json.dumps(rep)).automatic, file_pts + 1, atol=1e-12)


@pytest.mark.parametrize("text, words", [
    ('{"LeftKnee": [0, 0, 0]}', "unknown joint or marker name 'LeftKnee'"),
    ('{"LeftLeg": [NaN, 0, 0]}', "NaN or infinite"),
    ('{"LeftLeg": [Infinity, 0, 0]}', "NaN or infinite"),
    ('{"LeftLeg": [0, 0, 0], "LeftLeg": [1, 0, 0]}', "LeftLeg given twice ('LeftLeg' appears twice)"),
    ('{"LeftLeg": [0, 0, 0], "left_knee": [1, 0, 0]}', "LeftLeg given twice ('left_knee' repeats 'LeftLeg')"),
    ('{"mixamorig:Hips": [0, 0, 0], "Hips": [1, 0, 0]}', "Hips given twice"),
    ('{"LeftLeg": [0, 0]}', "expected [x, y, z]"),
    ('{"LeftLeg": [0, "1", 0]}', "expected [x, y, z]"),
    ('{"LeftLeg": [true, 0, 0]}', "expected [x, y, z]"),
    ('{}', "no joints"),
    ('[1, 2, 3]', "expected a JSON object"),
    ('{"LeftLeg": [0, 0, 0]', "not valid JSON"),
])
def test_bad_files_are_one_clear_error(text, words):
    with pytest.raises(JointsFileError) as e:
        parse_joints(text, source="j.json")
    assert words in str(e.value) and str(e.value).startswith("j.json: ") and "\n" not in str(e.value)


def test_joints_far_outside_the_mesh_are_refused():
    box = np.array([[0.0, 0, 0], [1, 2, 0.5]])
    check_inside(parse_joints('{"Head": [0.5, 2.4, 0.2], "LeftFoot": [-0.3, 0, 0]}'), box)  # within 0.25 x 2
    with pytest.raises(JointsFileError, match="far outside the mesh's bounding box"):
        check_inside(parse_joints('{"Head": [0.5, 2.6, 0.2]}'), box)
    with pytest.raises(JointsFileError, match="left_knee by 110,"):  # centimetres for metres
        check_inside(parse_joints('{"left_knee": [10, 50, 100]}', source="j"), box * [1, 1, 3])


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(JointsFileError, match="no such file"):
        read_joints_file(tmp_path / "nope.json")
    (tmp_path / "b.json").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(JointsFileError, match="not a UTF-8 JSON file|not valid JSON"):
        read_joints_file(tmp_path / "b.json")


# ----------------------------------------------------------------------------------
# The decoder around given joints
# ----------------------------------------------------------------------------------


def _gaussian_jointnet(positions, spec, decode):
    """A stand-in JointNet: one Gaussian heatmap per joint at ``positions`` (22, 3), network frame."""
    import torch

    from autorig.models.jointnet import heatmap_spec

    hs = heatmap_spec(np.asarray(spec.origin), float(spec.voxel_size), int(spec.resolution))
    r = int(hs.resolution)
    g = np.stack(np.meshgrid(*[np.arange(r)] * 3, indexing="ij"), -1).astype(np.float64)
    centres = np.asarray(hs.grid_to_world(g.reshape(-1, 3))).reshape(r, r, r, 3)
    sigma = 1.5 * float(hs.voxel_size)
    d2 = ((centres[None] - np.asarray(positions)[:, None, None, None]) ** 2).sum(-1)
    p = np.clip(0.95 * np.exp(-0.5 * d2 / sigma ** 2), 1e-7, None)
    logits = torch.as_tensor(np.log(p / (1 - p)), dtype=torch.float32)[None]

    class Net(torch.nn.Module):
        def forward(self, x):
            return [logits]

    net = Net()
    net.hparams = {"resolution": int(spec.resolution), "clip_voxels": 8.0}
    net.decode = decode
    return net


def _heatmap_models(char, swap_legs: bool):
    """Models with the Gaussian JointNet (legs' labels swapped) and the oracle's rotations and weights."""
    from autorig.commands.demo import procedural_bind_joints
    from autorig.models.joint_decode import bone_length_prior
    from autorig.pipeline import Models, Pipeline

    oracle = OracleModels(char)
    pipe = Pipeline(weights=oracle)
    prep = pipe.load((char.verts, char.faces), "Y")
    sdf = pipe.voxelise(prep)
    truth = prep.normalization.apply(char.joints)
    labels = truth.copy()
    if swap_legs:
        labels[LEGS] = truth[[FLIP_PERMUTATION[j] for j in LEGS]]
    mu, sd = bone_length_prior(procedural_bind_joints()[None])
    # no facing cue: the labels name the sides, as a network without a side vote would
    decode = {"method": "skeleton", "k": 4, "w_face": 0.0, "log_ratio_mean": mu.tolist(),
              "log_ratio_std": sd.tolist()}

    class HeatmapModels(Models):
        def predict_rotations(self, joints, **_):
            return oracle.predict_rotations(joints)

        def predict_weights(self, verts, faces, bone_dist, joints, tables=None):
            return oracle.predict_weights(verts, faces, bone_dist, joints)

    return HeatmapModels(_gaussian_jointnet(labels, sdf.sdf.spec, decode), None, None, source="test")


@pytest.fixture(scope="module")
def walker():
    c = humanoid("walk", n=3000, yaw=30.0)
    from autorig.pipeline import Pipeline

    reference = Pipeline(weights=OracleModels(c)).run((c.verts, c.faces), up_axis="Y")  # the true T-pose
    return c, reference


def _given(names, char):
    from autorig.io.joints_file import GivenJoints

    return GivenJoints({n: char.joints[JOINT_INDEX[n]].copy() for n in names}, "test")


def test_given_knees_fix_a_swapped_leg(walker):
    from autorig.pipeline import Pipeline

    c, ref = walker
    H = float(np.ptp(c.verts[:, 1]))
    models = _heatmap_models(c, swap_legs=True)
    # the first rig alone: the self-check's second try would find the swap and undo it by itself
    wrong = Pipeline(weights=models, overlap=False, second_try=False).run((c.verts, c.faces), up_axis="Y")
    err = np.linalg.norm(wrong.posed_joints - c.joints, axis=1) / H
    assert err[LEGS].mean() > 0.05  # the decoder swapped the legs, as the labels said
    unposed_wrong = np.linalg.norm(wrong.unposed_verts - ref.unposed_verts, axis=1).mean() / H

    fixed = Pipeline(weights=models, overlap=False).run((c.verts, c.faces), up_axis="Y",
                                                         given_joints=_given(["LeftLeg", "RightLeg"], c))
    for n in ("LeftLeg", "RightLeg"):
        np.testing.assert_allclose(fixed.posed_joints[JOINT_INDEX[n]], c.joints[JOINT_INDEX[n]], atol=1e-9)
    mpjpe = np.linalg.norm(fixed.posed_joints - c.joints, axis=1).mean() / H
    assert mpjpe <= 0.02, mpjpe
    unposed = np.linalg.norm(fixed.unposed_verts - ref.unposed_verts, axis=1).mean() / H
    assert unposed < 0.01 and unposed_wrong > 5 * unposed, (unposed, unposed_wrong)
    assert fixed.given_joints == ("LeftLeg", "RightLeg")
    np.testing.assert_allclose(fixed.automatic_joints, wrong.posed_joints, atol=1e-9)


def test_one_given_joint_names_the_other_limbs(walker):
    """The arms' labels are right; given a left knee, the legs follow it and the arms stay."""
    from autorig.pipeline import Pipeline

    c, _ = walker
    H = float(np.ptp(c.verts[:, 1]))
    models = _heatmap_models(c, swap_legs=True)
    res = Pipeline(weights=models, overlap=False).run((c.verts, c.faces), up_axis="Y",
                                                       given_joints=_given(["LeftLeg"], c))
    err = np.linalg.norm(res.posed_joints - c.joints, axis=1) / H
    assert err.max() < 0.02, dict(zip(JOINT_NAMES, err.round(3)))


def test_given_joints_far_from_the_peaks_are_kept_and_the_rest_stays(walker):
    """Without a swap, the automatic rig is right: a moved hand is kept where it is put and
    every joint outside that arm keeps its automatic place."""
    from autorig.pipeline import Pipeline

    c, _ = walker
    models = _heatmap_models(c, swap_legs=False)
    auto = Pipeline(weights=models, overlap=False).run((c.verts, c.faces), up_axis="Y")
    hand = c.joints[JOINT_INDEX["LeftHand"]] + [0.0, 0.05, 0.03]
    from autorig.io.joints_file import GivenJoints

    res = Pipeline(weights=models, overlap=False).run((c.verts, c.faces), up_axis="Y",
                                                       given_joints=GivenJoints({"LeftHand": hand}, "t"))
    np.testing.assert_allclose(res.posed_joints[JOINT_INDEX["LeftHand"]], hand, atol=1e-9)
    arm = [JOINT_INDEX["Left" + n] for n in ("Shoulder", "Arm", "ForeArm", "Hand")]
    rest = [j for j in range(NUM_JOINTS) if j not in arm]
    np.testing.assert_allclose(res.posed_joints[rest], auto.posed_joints[rest], atol=1e-9)


def test_all_joints_given_skip_jointnet(walker):
    from autorig.pipeline import Pipeline

    c, ref = walker

    class NoJointNet(OracleModels):
        def predict_joints(self, sdf):
            raise AssertionError("JointNet ran although every joint was given")

    res = Pipeline(weights=NoJointNet(c)).run((c.verts, c.faces), up_axis="Y",
                                              given_joints=_given(JOINT_NAMES, c))
    np.testing.assert_allclose(res.posed_joints, c.joints, atol=1e-9)
    np.testing.assert_allclose(res.unposed_verts, ref.unposed_verts, atol=1e-9)
    assert res.given_joints == JOINT_NAMES and res.automatic_joints is None


# ----------------------------------------------------------------------------------
# autorig rig --joints
# ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rigged(tmp_path_factory):
    d = tmp_path_factory.mktemp("given")
    c = humanoid("walk", n=3000, yaw=20.0)
    # a Z-up file in centimetres: given joints are in the file's own frame and units
    Rz = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    src = write_obj(d / "walker.obj", (c.verts * 100.0) @ Rz.T, c.faces)
    out = d / "auto"
    p = _cli("rig", src, "-o", out, "--weights", tiny_weights(), "--up-axis", "Z", "--no-preview")
    assert p.returncode == 0, p.stderr
    return d, src, out, c, Rz


def test_rig_with_a_joints_file_keeps_them(rigged):
    d, src, out, c, Rz = rigged
    knees = {"left_knee": (100 * c.joints[JOINT_INDEX["LeftLeg"]] @ Rz.T).tolist(),
             "RightLeg": (100 * c.joints[JOINT_INDEX["RightLeg"]] @ Rz.T).tolist()}
    (d / "knees.json").write_text(json.dumps(knees))
    p = _cli("rig", src, "-o", d / "fixed", "--weights", tiny_weights(), "--up-axis", "Z", "--no-preview",
             "--joints", d / "knees.json")
    assert p.returncode == 0, p.stderr
    rep = json.loads((d / "fixed" / "report.json").read_text())
    assert rep["given_joints"]["names"] == ["LeftLeg", "RightLeg"]
    assert rep["given_joints"]["markers"] == {"LeftLeg": "left_knee"}
    assert [n for n, j in rep["joints"].items() if j["given"]] == ["LeftLeg", "RightLeg"]
    R = np.asarray(rep["up_axis_rotation"])
    for n, key in (("LeftLeg", "left_knee"), ("RightLeg", "RightLeg")):  # report.json: the Y-up output frame
        np.testing.assert_allclose(R.T @ np.asarray(rep["joints"][n]["posed"]), knees[key], atol=1e-4)
    auto = json.loads((out / "report.json").read_text())
    assert "given_joints" not in auto and not any(j["given"] for j in auto["joints"].values())
    assert set(rep["automatic_joints"]) == set(JOINT_NAMES)


def test_rig_with_an_earlier_report_reproduces_its_joints(rigged):
    d, src, out, c, _ = rigged
    p = _cli("rig", src, "-o", d / "again", "--weights", tiny_weights(), "--up-axis", "Z", "--no-preview",
             "--joints", out / "report.json")
    assert p.returncode == 0, p.stderr
    a, b = (json.loads((f / "report.json").read_text()) for f in (out, d / "again"))
    for n in JOINT_NAMES:
        np.testing.assert_allclose(b["joints"][n]["posed"], a["joints"][n]["posed"], atol=1e-4)
    assert b["given_joints"]["names"] == list(JOINT_NAMES)
    # the automatic rig it came from is remembered (the viewer's reset)
    assert b["automatic_joints"] == {n: a["joints"][n]["posed"] for n in JOINT_NAMES}
    assert b["timings_s"]["jointnet"] < 0.05  # all 22 given: no JointNet


@pytest.mark.parametrize("case", ["unknown", "nan", "twice", "far", "missing", "garbage"])
def test_bad_joints_files_write_nothing(rigged, case):
    d, src, _, c, _ = rigged
    body = {"unknown": '{"LeftKnee": [0, 0, 90]}', "nan": '{"LeftLeg": [NaN, 0, 90]}',
            "twice": '{"LeftLeg": [0, 0, 50], "left_knee": [0, 0, 50]}',
            "far": '{"LeftLeg": [0, 0, 5000]}', "garbage": "\x00\x01 not json"}.get(case)
    jf = d / f"bad-{case}.json"
    if body is not None:
        jf.write_text(body)
    out = d / f"out-{case}"
    p = _cli("rig", src, "-o", out, "--weights", tiny_weights(), "--up-axis", "Z", "--joints", jf)
    assert p.returncode == 9, (p.returncode, p.stderr)
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr
    assert p.stderr.startswith("autorig: error: ")
    assert not out.exists() and not [x for x in d.iterdir() if x.name.startswith(f".out-{case}")]


def test_joints_with_a_batch_is_a_usage_error(rigged, tmp_path):
    d, src, _, _, _ = rigged
    (tmp_path / "j.json").write_text('{"LeftLeg": [0, 0, 50]}')
    p = _cli("rig", src, src, "-o", tmp_path / "o", "--joints", tmp_path / "j.json")
    assert p.returncode == 2 and "one input" in p.stderr and not (tmp_path / "o").exists()


def test_reused_mesh_gives_the_same_rig(rigged):
    """``Pipeline(reuse_mesh=True)`` (the editor's) keeps the mesh, SDF and joint-independent helpers
    between runs of one file: the rigs are those of a fresh pipeline, and a changed file is read again."""
    from autorig.io.joints_file import read_joints_file
    from autorig.pipeline import Pipeline

    d, src, out, c, _ = rigged
    given = read_joints_file(out / "report.json")
    fresh = Pipeline(weights=tiny_weights(), max_vertices=2000).run(src, up_axis="Z", given_joints=given)
    pipe = Pipeline(weights=tiny_weights(), max_vertices=2000, reuse_mesh=True)
    for _ in range(2):
        res = pipe.run(src, up_axis="Z", given_joints=given)
        np.testing.assert_array_equal(res.weights, fresh.weights)
        np.testing.assert_array_equal(res.unposed_verts, fresh.unposed_verts)
    assert res.stats.working_vertices <= 2000 < res.stats.vertices  # decimated: the transfer was reused too
    assert pipe._mesh_memo is not None and {"sdf", "tables", "transfer", "readout"} <= set(pipe._mesh_memo)
    memo = pipe._mesh_memo["prep"]
    os.utime(src, ns=(os.stat(src).st_atime_ns, os.stat(src).st_mtime_ns + 10 ** 9))
    pipe.run(src, up_axis="Z", given_joints=given)
    assert pipe._mesh_memo["prep"] is not memo  # the file changed: read again
