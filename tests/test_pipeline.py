"""The rigging pipeline: validation, stages, frames, decimation, exact unposing.

Exactness checks use :class:`OracleModels` (the procedural character's own ground
truth standing in for the networks), so they test the pipeline's frames, bind
skeleton, weight transfer and inverse LBS independently of network accuracy. The
end-to-end runs use tiny weights trained by the tests themselves.
"""
from __future__ import annotations

import numpy as np
import pytest

from autorig import pipeline as P
from autorig.io.atomic import atomic_output_dir
from autorig.io.validate import count_shells
from autorig.selfcheck.stage import skeleton_warnings
from autorig.skeleton import JOINT_INDEX, NUM_JOINTS, PARENTS

from _rig_helpers import OracleModels, humanoid, tiny_weights


# ------------------------------------------------------------------------------- validation

def test_validate_mesh_classifies_each_problem():
    v = np.random.default_rng(0).normal(size=(10, 3))
    f = np.array([[0, 1, 2], [2, 3, 4]])
    with pytest.raises(P.DegenerateMeshError):
        P.validate_mesh(np.zeros((0, 3)), f)
    bad = v.copy()
    bad[3, 1] = np.nan
    with pytest.raises(P.NonFiniteError):
        P.validate_mesh(bad, f)
    bad[3, 1] = np.inf
    with pytest.raises(P.NonFiniteError):
        P.validate_mesh(bad, f)
    with pytest.raises(P.PointCloudError):
        P.validate_mesh(v, np.zeros((0, 3), int))
    with pytest.raises(P.DegenerateMeshError):
        P.validate_mesh(v, np.array([[0, 1, 99]]))
    line = np.c_[np.arange(5.0), np.zeros(5), np.zeros(5)]
    with pytest.raises(P.DegenerateMeshError):
        P.validate_mesh(line, np.array([[0, 1, 2], [2, 3, 4]]))
    vv, ff = P.validate_mesh(v, f)
    assert vv.dtype == np.float64 and ff.dtype == np.int64
    codes = {c.exit_code for c in (P.UnreadableInputError, P.NoMeshError, P.DegenerateMeshError, P.NonFiniteError,
                                   P.PointCloudError, P.TooThinError)}
    assert codes == {3, 4, 5, 6, 7, 8} and set(P.EXIT_CODES) >= codes | {0, 1, 2}


def test_too_thin_mesh_is_refused_before_the_networks():
    g = np.stack(np.meshgrid(np.linspace(0, 1, 8), np.linspace(0, 1, 8), indexing="ij"), -1).reshape(-1, 2)
    v = np.c_[g[:, 0], np.zeros(len(g)), g[:, 1]]
    i = (np.arange(7)[:, None] * 8 + np.arange(7)[None, :]).reshape(-1)
    f = np.concatenate([np.c_[i, i + 1, i + 8], np.c_[i + 1, i + 9, i + 8]])
    pipe = P.Pipeline(weights=OracleModels(humanoid("tpose", n=1500)))
    with pytest.raises(P.TooThinError):
        pipe.run((v, f), up_axis="Y")


def test_loader_errors_are_classified(tmp_path):
    (tmp_path / "e.obj").write_bytes(b"")
    with pytest.raises(P.UnreadableInputError):
        P.Pipeline().load(tmp_path / "e.obj")
    (tmp_path / "m.foo").write_text("x")
    with pytest.raises(P.UnreadableInputError):
        P.Pipeline().load(tmp_path / "m.foo")
    with pytest.raises(P.UnreadableInputError):
        P.Pipeline().load(tmp_path / "nothing.obj")
    (tmp_path / "p.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(P.PointCloudError):
        P.Pipeline().load(tmp_path / "p.obj")


def test_weld_merges_a_triangle_soup():
    c = humanoid("tpose", n=1500)
    soup_v = c.verts[c.faces.reshape(-1)]
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    bv, bf, idx = P.weld(soup_v, soup_f)
    assert len(bv) == len(np.unique(c.verts, axis=0))
    np.testing.assert_array_equal(bv[idx], soup_v)
    assert count_shells(len(bv), bf) == 1
    assert count_shells(len(soup_v), soup_f) == len(soup_f)


# ------------------------------------------------------------------------------- inverse LBS

def test_safe_inverse_lbs_is_exact_even_for_singular_blends():
    from autorig.geometry.kinematics import lbs, lbs_matrices
    from autorig.geometry.rotations import axis_angle_to_matrix

    rng = np.random.default_rng(0)
    J = NUM_JOINTS
    R = axis_angle_to_matrix(rng.normal(size=(J, 3)))
    R[1] = axis_angle_to_matrix(np.array([0.0, np.pi, 0.0])) @ R[0]  # opposite of joint 0 about y
    bind = rng.normal(size=(J, 3))
    posed = rng.normal(size=(J, 3))
    w = rng.dirichlet(np.ones(J) * 0.3, size=200)
    w[:5] = 0.0
    w[:5, 0] = w[:5, 1] = 0.5  # det of the blend ~ 0: singular
    rest = rng.normal(size=(200, 3))
    M = lbs_matrices(R, posed, bind)
    target = lbs(rest, w, M)
    out, w2, n_sing = P._safe_inverse_lbs(target, w, R, posed, bind)
    assert n_sing >= 5
    np.testing.assert_allclose(w2.sum(1), 1.0, atol=1e-12)
    np.testing.assert_allclose(lbs(out, w2, M), target, atol=1e-8)
    ok = np.abs(np.linalg.det((w @ M.reshape(J, 16)).reshape(-1, 4, 4)[:, :3, :3])) > P.SINGULAR_DET
    np.testing.assert_allclose(out[ok], rest[ok], atol=1e-8)  # untouched vertices: the exact inverse


# ------------------------------------------------------------------------------- atomic output

def test_atomic_output_dir(tmp_path):
    out = tmp_path / "result"
    with pytest.raises(RuntimeError):
        with atomic_output_dir(out) as tmp:
            (tmp / "rigged.glb").write_text("half")
            raise RuntimeError("boom")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with atomic_output_dir(out) as tmp:
        (tmp / "report.json").write_text("1")
    assert (out / "report.json").read_text() == "1"
    with atomic_output_dir(out) as tmp:
        (tmp / "report.json").write_text("2")
    assert (out / "report.json").read_text() == "2" and sorted(p.name for p in tmp_path.iterdir()) == ["result"]
    foreign = tmp_path / "docs"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("precious")
    with pytest.raises(P.InputError):
        with atomic_output_dir(foreign):
            pass
    assert (foreign / "thesis.tex").read_text() == "precious"


# ------------------------------------------------------------------------------- procedural character

def test_procedural_humanoid_is_a_closed_body_around_its_skeleton():
    import trimesh

    c = humanoid("walk", n=3000)
    m = trimesh.Trimesh(c.verts, c.faces, process=False)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert abs(c.verts[:, 1].min()) < 1e-9 and 1.6 < np.ptp(c.verts[:, 1]) < 1.9
    assert m.contains(c.joints).all(), "every joint lies inside the body"
    np.testing.assert_allclose(c.weights.sum(1), 1.0, atol=1e-6)
    from autorig.geometry.kinematics import posed_joints_from_rotations

    np.testing.assert_allclose(posed_joints_from_rotations(c.global_rot, c.bind_joints, list(PARENTS),
                                                           c.joints[0]), c.joints, atol=1e-9)


# ------------------------------------------------------------------------------- oracle runs

def _check_exact(res, char, scale=1.0, tol=1e-6):
    h = np.ptp(res.input_verts[:, 1])
    np.testing.assert_allclose(res.posed_joints, char.joints * scale, atol=tol * h)
    # bind skeleton = GT bind skeleton up to the vertical ground shift
    d = res.bind_joints - char.bind_joints * scale
    np.testing.assert_allclose(d - d[0], 0.0, atol=tol * h)
    assert abs(d[0, 0]) < tol * h and abs(d[0, 2]) < tol * h
    np.testing.assert_allclose(res.reposed_verts(), res.input_verts, atol=1e-6 * h)
    np.testing.assert_allclose(res.weights.sum(1), 1.0, atol=1e-9)
    assert (np.count_nonzero(res.weights, axis=1) <= 3).all()


def test_oracle_run_recovers_the_bind_skeleton_and_t_pose():
    c = humanoid("walk", n=3000)
    t = humanoid("tpose", n=3000)
    res = P.Pipeline(weights=OracleModels(c)).run((c.verts, c.faces), up_axis="Y")
    _check_exact(res, c)
    # the unposed mesh is a T-pose standing on the ground: arms level, height like the T-pose model
    b = res.bind_joints
    assert abs(b[JOINT_INDEX["LeftHand"], 1] - b[JOINT_INDEX["LeftArm"], 1]) < 0.02
    assert abs(res.unposed_verts[:, 1].min()) < 1e-9
    assert abs(np.ptp(res.unposed_verts[:, 1]) - np.ptp(t.verts[:, 1])) < 0.05 * np.ptp(t.verts[:, 1])
    assert abs(np.ptp(res.unposed_verts[:, 0]) - np.ptp(t.verts[:, 0])) < 0.08 * np.ptp(t.verts[:, 0])
    for k in ("load", "sdf", "jointnet", "rotnet", "bind", "geodesic", "skinnet", "unpose", "total"):
        assert k in res.timings
    assert res.stats.shells == 1 and res.stats.boundary_edges == 0
    # the one warning allowed: this marching-cubes mesh, posed by its field rather than by its
    # skin, opens its knee and elbow creases past 4x on ~0.9% of its faces, and the self-check's
    # weight repair says it re-solved them (autorig.selfcheck.stage.REPAIR_MIN_SHARE)
    assert not [w for w in res.warnings if not w.startswith("self-check: the first rig was")], res.warnings
    assert res.verdict == "good"


def test_oracle_run_in_file_units_and_z_up():
    c = humanoid("wave", n=3000)
    Rz = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # Y-up -> Z-up
    file_v = (c.verts * 100.0) @ Rz.T
    oracle = OracleModels(c, file_verts=file_v, up_axis="Z")
    oracle.joints_net = (c.joints * 100.0 - oracle.norm.offset) * oracle.norm.scale
    oracle.verts_net = (c.verts * 100.0 - oracle.norm.offset) * oracle.norm.scale
    res = P.Pipeline(weights=oracle).run((file_v, c.faces), up_axis="Z")
    np.testing.assert_allclose(res.input_verts, c.verts * 100.0, atol=1e-9)  # output frame: Y up, file units
    _check_exact(res, c, scale=100.0)
    assert 160 < res.height < 200


def test_decimated_run_transfers_weights_to_every_vertex():
    c = humanoid("walk", n=12000)
    res = P.Pipeline(weights=OracleModels(c), max_vertices=2500).run((c.verts, c.faces), up_axis="Y")
    assert res.stats.vertices == len(c.verts) and res.stats.working_vertices <= 2500
    assert res.weights.shape == (len(c.verts), NUM_JOINTS) and res.unposed_verts.shape == c.verts.shape
    _check_exact(res, c)
    # transferred weights agree with the truth on most of the body (seams may differ)
    agree = (res.weights.argmax(1) == c.weights.argmax(1)).mean()
    assert agree > 0.85


def test_multi_shell_and_open_meshes_rig_with_warnings():
    import trimesh

    c = humanoid("walk", n=3000)
    eye = trimesh.creation.icosphere(subdivisions=1, radius=0.015)
    ev = np.asarray(eye.vertices) + c.joints[JOINT_INDEX["Head"]] + [0.03, 0.08, 0.08]
    v = np.concatenate([c.verts, ev])
    keep = np.ones(len(c.faces), bool)
    keep[::97] = False
    f = np.concatenate([c.faces[keep], np.asarray(eye.faces) + len(c.verts)])
    res = P.Pipeline(weights=OracleModels(c)).run((v, f), up_axis="Y")
    assert res.stats.shells == 2 and res.stats.boundary_edges > 0
    text = " ".join(res.warnings)
    assert "2 separate shells" in text and "open" in text
    np.testing.assert_allclose(res.reposed_verts(), res.input_verts, atol=1e-6)


def test_skeleton_warnings_flag_non_bipeds():
    from autorig.geometry.voxel import compute_sdf

    c = humanoid("tpose", n=1500)
    net = (c.verts - c.verts.min(0)) / np.ptp(c.verts, axis=0).max()
    sdf = P.SDFStage(compute_sdf(net, c.faces, resolution=64), 100)
    j = (c.joints - c.verts.min(0)) / np.ptp(c.verts, axis=0).max()
    b = (c.bind_joints - c.verts.min(0)) / np.ptp(c.verts, axis=0).max()
    assert skeleton_warnings(sdf, P.Joints(j, np.ones(22)), P.BindSkeleton(b, j)) == []
    j_out = j.copy()
    j_out[JOINT_INDEX["LeftHand"]] += [0.0, 0.4, 0.0]
    w = skeleton_warnings(sdf, P.Joints(j_out, np.ones(22)), P.BindSkeleton(b, j_out))
    assert any("outside the volume" in x and "LeftHand" in x for x in w)
    b_asym = b.copy()
    ll = JOINT_INDEX["LeftLeg"]
    b_asym[ll:ll + 1] = b[JOINT_INDEX["LeftUpLeg"]] + 3.0 * (b[ll] - b[JOINT_INDEX["LeftUpLeg"]])
    w = skeleton_warnings(sdf, P.Joints(j, np.ones(22)), P.BindSkeleton(b_asym, j))
    assert any("asymmetric" in x for x in w)


# ------------------------------------------------------------------------------- tiny trained weights

@pytest.fixture(scope="module")
def weights_dir():
    return tiny_weights()


def test_end_to_end_with_trained_checkpoints(weights_dir):
    c = humanoid("walk", n=3000, yaw=30.0)
    pipe = P.Pipeline(weights=weights_dir)
    res = pipe.run((c.verts, c.faces), up_axis="Y")
    assert pipe.resolution == 32 and res.weights_source == str(weights_dir)
    assert res.posed_joints.shape == (22, 3) and np.isfinite(res.posed_joints).all()
    R = res.global_rot
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(res.weights.sum(1), 1.0, atol=1e-9)
    np.testing.assert_allclose(res.reposed_verts(), res.input_verts, atol=1e-6 * np.ptp(c.verts[:, 1]))
    assert np.isfinite(res.unposed_verts).all()
    # joints land inside the character's bounding box even with tiny weights
    lo, hi = c.verts.min(0) - 0.05, c.verts.max(0) + 0.05
    assert ((res.posed_joints > lo) & (res.posed_joints < hi)).all()


def test_bad_weights_folder_is_a_clean_error(tmp_path):
    with pytest.raises(P.InputError, match="missing"):
        P.Pipeline(weights=tmp_path).models
    (tmp_path / "jointnet.pt").write_bytes(b"junk")
    (tmp_path / "rotnet.pt").write_bytes(b"junk")
    (tmp_path / "skinnet.pt").write_bytes(b"junk")
    with pytest.raises(P.InputError):
        P.Pipeline(weights=tmp_path).models


def test_load_guesses_z_up_and_welds_soups(tmp_path):
    import trimesh

    c = humanoid("walk", n=3000)
    Rz = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # Y-up -> Z-up
    trimesh.Trimesh(c.verts @ Rz.T, c.faces, process=False).export(tmp_path / "zup.stl")  # STL: a triangle soup
    prep = P.Pipeline().load(tmp_path / "zup.stl")
    assert prep.stats.up_axis == "Z"
    assert prep.stats.shells == 1 and prep.stats.boundary_edges == 0
    assert len(prep.base_verts) == len(np.unique(c.verts, axis=0)) < len(prep.net_verts)
    # the network frame is Y-up with the feet at 0 and the largest extent 1
    assert abs(prep.net_verts[:, 1].min()) < 1e-9 and abs(np.ptp(prep.net_verts, axis=0).max() - 1) < 1e-9
    np.testing.assert_allclose(np.ptp(prep.net_verts[:, 1]) / np.ptp(prep.net_verts, axis=0).max(),
                               np.ptp(c.verts[:, 1]) / np.ptp(c.verts, axis=0).max(), atol=1e-6)
