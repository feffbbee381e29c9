"""The whole pipeline with a labelled-sides JointNet (``decode.canonical``): FacingNet's facing picks
the quarter turn, the network reads the turned grid, and the joints come back in the mesh's frame.

The networks are the tiny trained ones of ``_rig_helpers`` with the JointNet's decoder switched to the
canonical reading and a FacingNet of random weights beside it. For any weights the reading is
equivariant (``tests/test_canonical_sides.py`` proves it on logits); here the same must hold end to end,
through normalisation, voxelisation, FacingNet's eight views, the turn and the decoder: a mirrored mesh
gives the mirrored skeleton with its sides swapped, and a mesh turned by a quarter turn gives the turned
skeleton. A frame mix-up anywhere on that path (a facing in the wrong frame, a turn undone the wrong
way, sides not swapped back) breaks one of them.
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from _rig_helpers import humanoid, tiny_weights

from autorig.skeleton import FLIP_PERMUTATION


@pytest.fixture(scope="module")
def canonical_weights(tmp_path_factory):
    from autorig.models.facingnet import FacingNet
    from autorig.train.checkpoint import load_checkpoint, make_state, save_checkpoint

    src = tiny_weights()
    out = tmp_path_factory.mktemp("canonical-weights")
    for name in ("rotnet.pt", "skinnet.pt"):
        shutil.copy(src / name, out / name)
    st = load_checkpoint(src / "jointnet.pt", net="jointnet")
    st["config"] = {**st["config"], "decode": {"method": "argmax", "canonical": True, "mirror_tta": True}}
    save_checkpoint(out / "jointnet.pt", st)
    torch.manual_seed(0)
    fn = FacingNet(width=4, hidden=16, resolution=32).eval()
    save_checkpoint(out / "facingnet.pt", make_state(net="facingnet", model=fn, step=0, epoch=0,
                                                     config={"net": "facingnet", "model": dict(fn.hparams)}))
    return out


@pytest.fixture(scope="module")
def refined_weights(canonical_weights, tmp_path_factory):
    """The canonical weights with a RefineNet of random weights (its zero-initialised output layer
    given weights too, so it moves every joint)."""
    from autorig.models.refinenet import RefineNet
    from autorig.train.checkpoint import make_state, save_checkpoint

    out = tmp_path_factory.mktemp("refined-weights")
    for name in ("jointnet.pt", "rotnet.pt", "skinnet.pt", "facingnet.pt"):
        shutil.copy(canonical_weights / name, out / name)
    torch.manual_seed(1)
    rn = RefineNet(patch=6, width=4, hidden=16, max_offset=0.05, resolution=32)
    with torch.no_grad():
        for p in rn.head[-1].parameters():
            p.normal_(0.0, 0.5)
    rn.eval()
    save_checkpoint(out / "refinenet.pt", make_state(net="refinenet", model=rn, step=0, epoch=0,
                                                     config={"net": "refinenet", "model": dict(rn.hparams)}))
    return out


@pytest.fixture(params=["canonical", "refined"])
def weights(request):
    return request.getfixturevalue(f"{request.param}_weights")


def test_the_refinenet_beside_the_weights_moves_the_joints(canonical_weights, refined_weights):
    c = humanoid("walk", n=3000, yaw=30.0)
    a, b = _rig(canonical_weights, c.verts, c.faces), _rig(refined_weights, c.verts, c.faces)
    moved = np.linalg.norm(b.posed_joints - a.posed_joints, axis=-1) / np.ptp(c.verts[:, 1])
    assert moved.min() > 1e-4 and moved.max() < 0.1


def _rig(weights, verts, faces):
    from autorig.pipeline import Pipeline

    return Pipeline(weights=weights).run((verts, faces), up_axis="Y")


def test_a_canonical_jointnet_without_facingnet_is_one_clear_error(canonical_weights, tmp_path):
    from autorig.errors import InputError

    for name in ("jointnet.pt", "rotnet.pt", "skinnet.pt"):
        shutil.copy(canonical_weights / name, tmp_path / name)
    c = humanoid("walk", n=2000)
    with pytest.raises(InputError, match="facingnet.pt"):
        _rig(tmp_path, c.verts, c.faces)


def test_a_mirrored_mesh_gives_the_mirrored_skeleton_with_sides_swapped(weights):
    c = humanoid("walk", n=3000, yaw=30.0)
    m = np.array([-1.0, 1.0, 1.0])
    base = _rig(weights, c.verts, c.faces)
    mir = _rig(weights, c.verts * m, c.faces[:, ::-1])
    height = np.ptp(c.verts[:, 1])
    err = np.linalg.norm(mir.posed_joints[list(FLIP_PERMUTATION)] * m - base.posed_joints, axis=-1) / height
    # The voxeliser is not exactly mirror-equivariant (the distance transform breaks ties between
    # equidistant sites by scan order: up to 0.15 voxel in a few voxels away from the surface with
    # scipy 1.17), and a weak heatmap peak of these tiny networks can jump a cell on that, so one joint
    # may move by a cell (measured 0.0019 H). Sides not swapped back, or a wrong frame, move most joints by
    # tenths of H.
    assert np.median(err) < 1e-3 and err.max() < 0.05, err.round(4)
    # not trivially so: the skeleton is not itself mirror-symmetric (walking, turned by 30 degrees)
    assert (np.linalg.norm(base.posed_joints * m - base.posed_joints, axis=-1) / height).max() > 0.05


@pytest.mark.parametrize("k", [1, 2])
def test_a_mesh_turned_by_quarter_turns_gives_the_turned_skeleton(weights, k):
    c = humanoid("walk", n=3000, yaw=20.0)
    a = np.pi / 2 * k
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    base = _rig(weights, c.verts, c.faces)
    turned = _rig(weights, c.verts @ R.T, c.faces)
    height = np.ptp(c.verts[:, 1])
    err = np.linalg.norm(turned.posed_joints - base.posed_joints @ R.T, axis=-1) / height
    # The voxeliser itself is not exactly equivariant to turns (the turned mesh's SDF differs by up to 0.65
    # voxel in places): most joints move by less than 0.002 H, and a weak heatmap peak of these tiny
    # networks (a hand) can jump a 32^3 cell (measured 0.020 H). A turn undone the wrong way, or a facing in
    # the wrong frame, moves most joints by tenths of H.
    assert np.median(err) < 0.002 and err.max() < 0.05, err.round(4)


def test_given_joints_are_kept_with_a_canonical_jointnet(canonical_weights):
    """``--joints`` with a labelled-sides network: given joints are kept exactly, and the joints of
    parts no given joint touches keep their automatic places."""
    from autorig.io.joints_file import GivenJoints
    from autorig.skeleton import JOINT_INDEX, JOINT_NAMES

    c = humanoid("walk", n=3000, yaw=30.0)
    auto = _rig(canonical_weights, c.verts, c.faces)
    knee = c.joints[JOINT_INDEX["LeftLeg"]].copy()
    from autorig.pipeline import Pipeline

    res = Pipeline(weights=canonical_weights).run((c.verts, c.faces), up_axis="Y",
                                                  given_joints=GivenJoints({"LeftLeg": knee}, "test"))
    np.testing.assert_allclose(res.posed_joints[JOINT_INDEX["LeftLeg"]], knee, atol=1e-9)
    arms_and_spine = [JOINT_INDEX[n] for n in JOINT_NAMES if "Leg" not in n and "Foot" not in n and "Toe" not in n
                      and n != "Hips"]
    np.testing.assert_allclose(res.posed_joints[arms_and_spine], auto.posed_joints[arms_and_spine], atol=1e-9)


def test_a_given_joint_on_the_other_sides_chain_exchanges_that_limb_pair():
    """The user names the sides: a left knee given on the automatic right knee makes that leg the
    left one (both leg chains exchanged); the arms and spine are untouched."""
    from autorig.models.given_decode import labelled_with_given
    from autorig.skeleton import JOINT_INDEX, JOINT_NAMES

    rng = np.random.default_rng(0)
    auto = rng.normal(size=(22, 3))
    given = np.full((22, 3), np.nan)
    given[JOINT_INDEX["LeftLeg"]] = auto[JOINT_INDEX["RightLeg"]] + 0.01
    out = labelled_with_given(auto, given)
    np.testing.assert_array_equal(out[JOINT_INDEX["LeftLeg"]], given[JOINT_INDEX["LeftLeg"]])
    for n in ("UpLeg", "Foot", "ToeBase"):
        np.testing.assert_array_equal(out[JOINT_INDEX["Left" + n]], auto[JOINT_INDEX["Right" + n]])
        np.testing.assert_array_equal(out[JOINT_INDEX["Right" + n]], auto[JOINT_INDEX["Left" + n]])
    np.testing.assert_array_equal(out[JOINT_INDEX["RightLeg"]], auto[JOINT_INDEX["LeftLeg"]])
    rest = [i for i, n in enumerate(JOINT_NAMES) if not n.endswith(("UpLeg", "Leg", "Foot", "ToeBase"))]
    np.testing.assert_array_equal(out[rest], auto[rest])
    # given on its own side: nothing exchanged
    given[JOINT_INDEX["LeftLeg"]] = auto[JOINT_INDEX["LeftLeg"]] + 0.01
    out = labelled_with_given(auto, given)
    np.testing.assert_array_equal(out[JOINT_INDEX["RightLeg"]], auto[JOINT_INDEX["RightLeg"]])


def test_the_canonical_readout_gives_its_two_views_and_the_half_turn(canonical_weights):
    """The self-check's view of a labelled-sides network: its plain and mirrored views, whose mean
    is what the joints were decoded from, each view's peaks for the per-joint agreement, and the
    reading at the opposite facing as a second-try candidate."""
    from autorig.models.joint_decode import decode_joints
    from autorig.models.jointnet import read_logits, sdf_to_input
    from autorig.models.loader import Models
    from autorig.pipeline import Pipeline

    c = humanoid("walk", n=3000, yaw=30.0)
    pipe = Pipeline(weights=canonical_weights)
    prep = pipe.load((c.verts, c.faces), up_axis="Y")
    sdf = pipe.voxelise(prep)
    assert isinstance(pipe.models, Models)
    pos, conf, r = pipe.models.predict_joints(sdf.sdf, views=True)
    assert r is not None and len(r.views()) == 2
    args = (r.vals, r.origin, np.array([r.voxel_size]), r.resolution, r.decode_cfg)
    mean = 0.5 * (r.views()[0] + r.views()[1])
    np.testing.assert_allclose(decode_joints(mean, *args, facing=r.facing)[0], pos, atol=1e-9)
    assert r.peaks().shape == (2, 22, 3)
    alts = dict(r.alternatives())
    assert set(alts) == {"views_plain", "views_mirrored", "half_turn"}
    np.testing.assert_allclose(alts["views_plain"], decode_joints(r.views()[0], *args, facing=r.facing)[0], atol=1e-9)
    net = pipe.models.jointnet
    x = sdf_to_input(r.vals, torch.tensor([r.voxel_size]), float(net.hparams.get("clip_voxels", 8.0)))[:, None]
    back = read_logits(net, x, r.decode_cfg, -r.facing * torch.tensor([1.0, 0.0, 1.0]))
    np.testing.assert_allclose(alts["half_turn"], decode_joints(back, *args, facing=r.facing)[0], atol=1e-9)
    # the opposite facing is another reading, not the same one under another name
    assert np.abs(alts["half_turn"] - pos).max() > 1e-3


def test_the_second_try_candidates_are_refined_as_the_first_rig_is(refined_weights):
    """With a RefineNet beside the weights, the first rig's joints are RefineNet's reading of the
    decoded joints, and so is every second-try candidate (views and half turn): a candidate left
    unrefined would be judged against a refined first rig at the coarser precision of the decoder."""
    from autorig.models.joint_decode import decode_joints
    from autorig.models.refinenet import refine_joints
    from autorig.pipeline import Pipeline

    c = humanoid("walk", n=3000, yaw=30.0)
    pipe = Pipeline(weights=refined_weights)
    sdf = pipe.voxelise(pipe.load((c.verts, c.faces), up_axis="Y"))
    pos, _, r = pipe.models.predict_joints(sdf.sdf, views=True)
    vs = np.array([r.voxel_size])

    def refined(p):
        return refine_joints(pipe.models.refinenet, r.vals, r.origin, vs, p[None])[0]

    args = (r.vals, r.origin, vs, r.resolution, r.decode_cfg)
    mean = 0.5 * (r.views()[0] + r.views()[1])
    np.testing.assert_allclose(pos, refined(decode_joints(mean, *args, facing=r.facing)[0]), atol=1e-9)
    alts = dict(r.alternatives())
    assert set(alts) == {"views_plain", "views_mirrored", "half_turn"}
    for name, i in (("views_plain", 0), ("views_mirrored", 1)):
        plain = decode_joints(r.views()[i], *args, facing=r.facing)[0]
        np.testing.assert_allclose(alts[name], refined(plain), atol=1e-9)
        assert np.abs(alts[name] - plain).max() > 1e-4   # the random RefineNet moves them


def test_the_self_check_of_a_canonical_rig_reads_both_views_and_the_facing(canonical_weights):
    """Each joint's confidence is its peak probability times the share of the two views whose peak
    (or its mirror partner's) is at the joint: 0, 1/2 or 1 of it; FacingNet's agreement is measured."""
    from autorig.pipeline import Pipeline

    c = humanoid("walk", n=3000, yaw=30.0)
    pipe = Pipeline(weights=canonical_weights)
    prep = pipe.load((c.verts, c.faces), up_axis="Y")
    joints = pipe.joints(pipe.voxelise(prep))
    res = pipe.run((c.verts, c.faces), up_axis="Y")
    checks = res.selfcheck.first.checks
    assert 0.0 <= checks.facing_agreement <= 1.0
    from autorig.selfcheck.checks import view_agreement
    from autorig.selfcheck.stage import VIEW_AGREE_VOXELS

    r = joints.readout
    share = view_agreement(r.peaks(), res.selfcheck.first.skel.posed_joints, VIEW_AGREE_VOXELS * r.heatmap_voxel)
    assert set(np.round(share, 6)) <= {0.0, 0.5, 1.0}
    np.testing.assert_allclose(checks.confidence, joints.confidence * share, atol=1e-9)
    # a random FacingNet and tiny JointNet: some joints' two views disagree, so the product is not the peak
    assert share.min() < 1.0
    assert "facing_agreement" in res.selfcheck.to_dict()["checks"]


class _StubFrontNet(torch.nn.Module):
    """A FrontNet whose answer is known: the skeleton's labelled forward (its frame's z axis) against
    a fixed direction, so a reading whose labels face ``towards`` scores > 0 and one facing away < 0.
    The tests put :meth:`logit` in place of ``front_logit`` (whose mirrored pass this stub, tied to
    one direction, would not survive; tests/test_models_frontnet.py covers that pass)."""

    def __init__(self, towards):
        super().__init__()
        self.towards = np.asarray(towards, dtype=np.float64)
        self.calls = 0

    def logit(self, model, sdf, origin, voxel_size, joints, mirror=True):
        from autorig.models.refinenet import skeleton_frame

        assert model is self
        self.calls += 1
        return 10.0 * skeleton_frame(torch.as_tensor(np.asarray(joints)))[:, 2].numpy() @ self.towards


def _front_models(canonical_weights, towards, monkeypatch):
    import autorig.models.frontnet as frontnet
    from autorig.models.loader import Models

    m = Models.load(canonical_weights)
    stub = _StubFrontNet(towards).eval()
    monkeypatch.setattr(frontnet, "front_logit", stub.logit)
    return Models(m.jointnet, m.rotnet, m.skinnet, facingnet=m.facingnet, frontnet=stub)


def test_frontnet_reads_the_half_turn_when_the_first_reading_faces_the_back(canonical_weights, monkeypatch):
    """FacingNet picks the quarter turn; when FrontNet scores the decoded skeleton < 0 (seen from
    behind), the grid is read at the half turn and that reading kept if FrontNet scores it higher. The
    self-check's ``half_turn`` candidate is then the first reading. A skeleton FrontNet calls a front
    is kept as it was, at the cost of one FrontNet pass."""
    from autorig.models.joint_decode import decode_joints
    from autorig.models.loader import Models
    from autorig.pipeline import Pipeline

    c = humanoid("walk", n=3000, yaw=30.0)
    pipe = Pipeline(weights=canonical_weights)
    sdf = pipe.voxelise(pipe.load((c.verts, c.faces), up_axis="Y")).sdf
    plain = Models.load(canonical_weights)
    pos0, conf0, r0 = plain.predict_joints(sdf, views=True)
    half = dict(r0.alternatives())["half_turn"]
    assert np.abs(half - pos0).max() > 1e-3
    from autorig.models.refinenet import skeleton_frame

    # the labelled forward of each reading (these tiny networks need not face FacingNet's way)
    fwd0, fwd_half = (skeleton_frame(torch.as_tensor(p)[None])[0, 2].numpy() for p in (pos0, half))
    assert np.linalg.norm(fwd_half - fwd0) > 1e-3
    away = (fwd_half - fwd0) / np.linalg.norm(fwd_half - fwd0)   # the first < 0, the half turn > 0

    # FrontNet calls the first reading a front: it stays, FrontNet ran once
    agree = _front_models(canonical_weights, fwd0, monkeypatch)
    pos, conf, r = agree.predict_joints(sdf, views=True)
    np.testing.assert_allclose(pos, pos0, atol=1e-12)
    np.testing.assert_allclose(conf, conf0, atol=1e-12)
    assert agree.frontnet.calls == 1

    # FrontNet calls the first reading a back and the half turn more of a front: the half turn is kept
    back = _front_models(canonical_weights, away, monkeypatch)
    pos, conf, r = back.predict_joints(sdf, views=True)
    np.testing.assert_allclose(pos, half, atol=1e-9)
    assert back.frontnet.calls == 2
    args = (r.vals, r.origin, np.array([r.voxel_size]), r.resolution, r.decode_cfg)
    np.testing.assert_allclose(decode_joints(0.5 * (r.views()[0] + r.views()[1]), *args, facing=r.facing)[0], pos,
                               atol=1e-9)
    np.testing.assert_allclose(dict(r.alternatives())["half_turn"], pos0, atol=1e-9)
    assert np.abs(conf - conf0).max() > 1e-6   # the confidence is the kept reading's

    # both readings called a back, the half turn no more of a front than the first: the first stays
    both = -(fwd0 + fwd_half) / np.linalg.norm(fwd0 + fwd_half) - 0.1 * away
    worse = _front_models(canonical_weights, both, monkeypatch)
    pos, _, r = worse.predict_joints(sdf, views=True)
    assert worse.frontnet.calls == 2
    np.testing.assert_allclose(pos, pos0, atol=1e-12)
    np.testing.assert_allclose(dict(r.alternatives())["half_turn"], half, atol=1e-9)


def test_a_frontnet_beside_the_weights_is_loaded_and_keeps_the_rig_equivariant(canonical_weights, tmp_path):
    """A FrontNet checkpoint in the weights folder is loaded in eval mode, and the whole rig stays
    equivariant to the mirror with it (FrontNet's logit is mirror-invariant, so the choice of reading
    is the same for a mesh and its mirror image)."""
    from autorig.models.frontnet import FrontNet
    from autorig.models.loader import Models
    from autorig.train.checkpoint import make_state, save_checkpoint

    for name in ("jointnet.pt", "rotnet.pt", "skinnet.pt", "facingnet.pt"):
        shutil.copy(canonical_weights / name, tmp_path / name)
    torch.manual_seed(3)
    fn = FrontNet(patch=6, width=4, hidden=8, resolution=32).eval()
    save_checkpoint(tmp_path / "frontnet.pt", make_state(net="frontnet", model=fn, step=0, epoch=0,
                                                         config={"net": "frontnet", "model": dict(fn.hparams)}))
    models = Models.load(tmp_path)
    assert models.frontnet is not None and not models.frontnet.training
    c = humanoid("walk", n=3000, yaw=30.0)
    m = np.array([-1.0, 1.0, 1.0])
    base = _rig(tmp_path, c.verts, c.faces)
    mir = _rig(tmp_path, c.verts * m, c.faces[:, ::-1])
    height = np.ptp(c.verts[:, 1])
    err = np.linalg.norm(mir.posed_joints[list(FLIP_PERMUTATION)] * m - base.posed_joints, axis=-1) / height
    assert np.median(err) < 1e-3 and err.max() < 0.05, err.round(4)   # as without FrontNet (above)


def test_side_candidates_frontnet_calls_a_back_are_not_built(canonical_weights, monkeypatch):
    """The second try's side hypotheses (limb swaps, the half turn) are skipped where FrontNet scores
    their skeleton below ``FRONT_BACK_LOGIT``: a body's back named as its front. Without a FrontNet, or
    above the knot, they are built as before."""
    import autorig.models.frontnet as frontnet
    from autorig.models.loader import Models
    from autorig.pipeline import Pipeline
    from autorig.selfcheck.stage import FRONT_BACK_LOGIT, Attempt, SelfCheckStage

    c = humanoid("walk", n=3000, yaw=30.0)
    base = Models.load(canonical_weights)
    logit = {"value": 0.0}

    class Fixed(torch.nn.Module):
        pass

    monkeypatch.setattr(frontnet, "front_logit", lambda model, *a, **k: np.array([logit["value"]]))
    built = {}
    for value in (FRONT_BACK_LOGIT - 1.0, FRONT_BACK_LOGIT + 1.0, None):
        fn = None if value is None else Fixed()
        # the first reading is kept (FrontNet above 0 for it); the knot is what the candidates meet
        logit["value"] = 1.0
        models = Models(base.jointnet, base.rotnet, base.skinnet, facingnet=base.facingnet, frontnet=fn)
        pipe = Pipeline(weights=models)
        prep = pipe.load((c.verts, c.faces), up_axis="Y")
        sdf = pipe.voxelise(prep)
        joints = pipe.joints(sdf)
        rots = pipe.rotations(prep, sdf, joints)
        skel = pipe.bind(joints, rots)
        w = pipe.skin(prep, pipe.features(prep, sdf, joints), joints)
        first = Attempt("first", joints, rots, skel, w, pipe.unpose(prep, skel, rots, w))
        stage = SelfCheckStage.for_joints(pipe, prep, sdf, pipe.selfcheck_rules, joints)
        logit["value"] = 0.0 if value is None else value
        built[value] = {n: stage.candidate(n, first) is not None for n in ("swap_legs", "swap_both", "half_turn")}
    assert built[None] == {"swap_legs": True, "swap_both": True, "half_turn": True}
    assert built[FRONT_BACK_LOGIT + 1.0] == built[None]
    assert built[FRONT_BACK_LOGIT - 1.0] == {"swap_legs": False, "swap_both": False, "half_turn": False}
