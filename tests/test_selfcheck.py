"""The self-check (autorig.selfcheck): checks with known answers, the verdict, the weight repair
and the second try, on procedural rigs whose right answer is known."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autorig.selfcheck import checks as C
from autorig.selfcheck.repair import flung_vertices, repair_weights
from autorig.selfcheck.stage import side_swap_permutation
from autorig.selfcheck.verdict import Rule, judge, load_rules
from autorig.skeleton import JOINT_INDEX, NUM_JOINTS, PARENTS

from _rig_helpers import OracleModels, humanoid

J = JOINT_INDEX
ARMS_DOWN = {"LeftArm": (0, 0, -82), "RightArm": (0, 0, 82), "LeftForeArm": (0, -10, 0),
             "RightForeArm": (0, 10, 0)}


def lbs_posed(pose: dict, n: int = 3000):
    """The procedural T-pose humanoid skinned into ``pose`` by its own weights: a rig whose
    exact unposing is the T-pose mesh (a ProceduralCharacter with the posed mesh)."""
    from autorig.commands.demo import ProceduralCharacter, pose_rotations
    from autorig.geometry.kinematics import forward_kinematics, lbs, lbs_matrices

    t = humanoid("tpose", n=n)
    bind = np.asarray(t.bind_joints, dtype=np.float64)
    w = np.asarray(t.weights, dtype=np.float64)
    local = pose_rotations(pose)
    offsets = np.array([bind[j] - (bind[PARENTS[j]] if PARENTS[j] >= 0 else 0.0) for j in range(NUM_JOINTS)])
    glob, posed = forward_kinematics(local, offsets, list(PARENTS), bind[0])
    glob, posed = np.asarray(glob), np.asarray(posed)
    verts = np.asarray(lbs(np.asarray(t.verts, dtype=np.float64), w, lbs_matrices(glob, posed, bind)))
    return ProceduralCharacter(verts, t.faces, posed, glob, bind, w, pose), np.asarray(t.verts, dtype=np.float64)


class ArmOnTorso(OracleModels):
    """The oracle, except SkinNet's usual error where an arm rests on the torso: torso vertices
    within ``reach`` of an upper arm bone, below its upper 40%, are given that arm's weights
    (a patch of the torso that unposing carries up with the arm)."""

    def __init__(self, char, reach=0.07):
        super().__init__(char)
        w = np.asarray(char.weights, dtype=np.float64).copy()
        torso = np.isin(w.argmax(1), [J["Spine"], J["Spine1"], J["Spine2"], J["Hips"]])
        for side in ("Left", "Right"):
            a, b = char.joints[J[side + "Arm"]], char.joints[J[side + "ForeArm"]]
            t = np.clip(((char.verts - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
            d = np.linalg.norm(char.verts - (a + t[:, None] * (b - a)), axis=1)
            hit = torso & (d < reach) & (t > 0.4)
            w[hit] = 0.0
            w[hit, J[side + "Arm"]] = 1.0
        self.bad_weights = w
        self.hit = int((w != np.asarray(char.weights)).any(1).sum())

    def predict_weights(self, verts, faces, bone_dist, joints):
        from scipy.spatial import cKDTree

        return self.bad_weights[cKDTree(self.verts_net).query(np.asarray(verts))[1]]


class SwappedLegs(OracleModels):
    """A decoder that named the legs the wrong way round; RotNet and SkinNet follow the names they
    are given (rotations and weights of the joint now called ``LeftUpLeg`` are the right leg's)."""

    def __init__(self, char):
        super().__init__(char)
        self.perm = side_swap_permutation("legs")

    def predict_joints(self, sdf):
        return self.joints_net[self.perm], np.ones(NUM_JOINTS)

    def _swapped(self, joints) -> bool:
        return not np.allclose(joints, self.joints_net, atol=1e-9)

    def predict_rotations(self, joints, **_):
        R = np.asarray(self.char.global_rot, dtype=np.float64)
        return R[self.perm] if self._swapped(joints) else R

    def predict_weights(self, verts, faces, bone_dist, joints):
        w = super().predict_weights(verts, faces, bone_dist, joints)
        return w[:, self.perm] if self._swapped(joints) else w


def _pipeline(models, **kw):
    from autorig.pipeline import Pipeline

    return Pipeline(weights=models, max_vertices=20000, **kw)


# ---------------------------------------------------------------------------------- checks


def test_stretch_counts_faces_past_four_times():
    from autorig.geometry.mesh_ops import mesh_edges

    c = humanoid("tpose", n=1500)
    v = np.asarray(c.verts, dtype=np.float64)
    assert C.stretched_share(v, v * 3.9, c.faces) == 0.0          # uniform scale below 4x
    # edges shorter than the median count at the median's length (slivers): a uniform 4.1x
    # stretches exactly the faces with an edge at least that long
    e = mesh_edges(c.faces)
    med = np.median(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1))
    t = v[c.faces]
    longest = np.linalg.norm(t - np.roll(t, 1, axis=1), axis=2).max(1)
    assert C.stretched_share(v, v * 4.1, c.faces) == pytest.approx(np.mean(longest * 4.1 / med > 4.0))
    assert C.stretched_share(v, v * 4.1, c.faces) > 0.8
    moved = v.copy()
    moved[0] += 10.0                                               # one vertex thrown far away
    ring = np.unique(np.flatnonzero((c.faces == 0).any(1)))
    assert C.stretched_share(v, moved, c.faces) == pytest.approx(len(ring) / len(c.faces))
    assert C.skin_outlier_share(c.weights, mesh_edges(c.faces)) < 0.01


def test_fold_and_extent_checks():
    c = humanoid("tpose", n=1500)
    v = np.asarray(c.verts, dtype=np.float64)
    assert C.folded_share(v, v, c.faces) == 0.0
    assert C.folded_share(v, v * np.array([1.0, -1.0, 1.0]), c.faces) == 0.0   # a mirror flips no pair
    flat = v.copy()
    flat[:, 2] = 0.0            # squashed flat: the faces along the silhouette fold onto each other
    assert 0.05 < C.folded_share(v, flat, c.faces) < 0.5
    h, b = C.extent_ratios(v, v * 2.5)
    assert h == pytest.approx(2.5 * np.ptp(v[:, 1]) / np.ptp(v, axis=0).max()) and b == pytest.approx(2.5)


def test_skin_outliers_and_view_agreement():
    from autorig.geometry.mesh_ops import mesh_edges

    c = humanoid("tpose", n=1500)
    e = mesh_edges(c.faces)
    w = np.asarray(c.weights, dtype=np.float64).copy()
    rng = np.random.default_rng(0)
    odd = rng.choice(len(w), 30, replace=False)
    w[odd] = 0.0
    w[odd, J["LeftHand"]] = 1.0                                     # a hand weight amid the body
    base = C.skin_outlier_share(c.weights, e)
    assert C.skin_outlier_share(w, e) - base == pytest.approx(
        np.mean([c.weights[i, J["LeftHand"]] < 0.5 for i in odd]) * 30 / len(w), abs=2e-3)
    joints = np.asarray(c.joints)
    views = np.repeat(joints[None], 8, axis=0)
    views[:4, J["LeftHand"]] += 1.0                                 # half the views elsewhere
    views[:, J["LeftFoot"]] = joints[J["RightFoot"]]                # every view swaps the feet's names
    views[:, J["RightFoot"]] = joints[J["LeftFoot"]]
    agree = C.view_agreement(views, joints, 0.05)
    assert agree[J["LeftHand"]] == 0.5 and agree[J["LeftFoot"]] == 1.0 and agree[J["Hips"]] == 1.0



@settings(max_examples=15, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(0.1, 10.0), st.floats(-5.0, 5.0))
def test_unposed_asymmetry_sees_a_limb_without_its_mirror_partner_in_any_frame(angle, scale, shift):
    from scipy.spatial.transform import Rotation

    c = humanoid("tpose", n=1500)
    v, j = np.asarray(c.verts, dtype=np.float64), np.asarray(c.bind_joints, dtype=np.float64)
    one_arm, _ = lbs_posed({"LeftArm": (0, 0, -60)}, n=1500)       # unposed with one arm left down
    both_arms, _ = lbs_posed({"LeftArm": (0, 0, -60), "RightArm": (0, 0, 60)}, n=1500)
    R = Rotation.from_rotvec([0.3 * angle, angle, -0.5 * angle]).as_matrix()

    def asym(verts):  # the check in a rotated, scaled, shifted frame: lengths are divided by the extent
        w, k = scale * np.asarray(verts) @ R.T + shift, scale * j @ R.T + shift
        return C.unposed_asymmetry(w, k, np.ptp(w, axis=0).max())

    sym = asym(v)
    assert sym < 0.002                                               # the T-pose is its own mirror image
    assert asym(one_arm.verts) > 10 * sym + 0.01
    assert asym(both_arms.verts) < 0.002                             # both arms down: still symmetric
    assert asym(v + np.array([0.05, 0.0, 0.0]) * np.ptp(v[:, 1])) > 0.02   # the skeleton off the mesh's middle


def test_unposed_asymmetry_does_not_grow_on_a_low_poly_mesh():
    import fast_simplification

    c = humanoid("tpose", n=3000)
    v, j = np.asarray(c.verts, dtype=np.float64), np.asarray(c.bind_joints, dtype=np.float64)
    lv, _ = fast_simplification.simplify(v.astype(np.float32), np.asarray(c.faces, np.int32), 0.9)
    assert len(lv) < 0.2 * len(v)
    assert C.unposed_asymmetry(lv, j, np.ptp(v, axis=0).max()) < 0.002
    assert np.isnan(C.unposed_asymmetry(v, np.zeros_like(j), 1.0))   # no left-right axis

def test_bind_angles_see_a_leg_on_the_wrong_side():
    from autorig.baselines.template_fit import TEMPLATE_T_POSE

    perm = side_swap_permutation("legs")
    assert (perm[perm] == np.arange(NUM_JOINTS)).all() and (perm != np.arange(NUM_JOINTS)).sum() == 8
    t = TEMPLATE_T_POSE
    assert C.bind_bone_angles(t, t, C.AXIAL_BONES).max() < 1e-6
    assert C.bind_bone_angles(t[perm], t, C.AXIAL_BONES).max() > 90
    # the feet face +Z in the template: its sides agree with them, a swapped chain flips two pairs
    assert C.side_flips(t) == 0 and C.side_flips(t[perm]) == 2
    assert C.side_flips(t[side_swap_permutation("arms")]) == 2
    # every limb against the feet is a whole mirror image: it agrees with itself, so it counts none
    assert C.side_flips(t[side_swap_permutation("both")]) == 0
    # one pair against the other three
    one = np.arange(NUM_JOINTS)
    ia, ib = JOINT_INDEX["LeftArm"], JOINT_INDEX["RightArm"]
    one[ia], one[ib] = ib, ia
    assert C.side_flips(t[one]) == 1
    assert C.side_flips(t * np.array([-1.0, 1.0, -1.0])) == 0        # turned to face -Z: still agrees


def test_verdict_knots_and_the_shipped_rules():
    r = Rule("stretched_faces", "above", 0.0, 0.01, 0.05)
    assert r.score(0.0) == 1.0 and r.score(0.01) == pytest.approx(0.5) and r.score(0.05) == pytest.approx(0.2)
    assert r.score(0.1) == 0.0 and r.score(float("nan")) == 1.0
    low = Rule("pair_separation", "below", 0.1, 0.03, 0.01)
    assert low.score(0.2) == 1.0 and low.score(0.03) == pytest.approx(0.5) and low.score(0.0) < 0.2
    assert judge({"stretched_faces": 0.0, "pair_separation": 0.2}, [r, low]).verdict == "good"
    v = judge({"stretched_faces": 0.02, "pair_separation": 0.2}, [r, low])
    assert v.verdict == "check" and v.reasons == ["stretched_faces=0.02"]
    assert judge({"stretched_faces": 0.2, "pair_separation": 0.2}, [r, low]).verdict == "failed"
    rules = load_rules()
    assert {x.check for x in rules} <= set(C.RigChecks().values())


# ---------------------------------------------------------------------------------- repair


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 10_000))
def test_repair_leaves_a_correct_rig_alone(seed):
    """A mesh skinned from its T-pose and unposed with the same rig: nothing is flung, and the
    weights come back unchanged."""
    from autorig.commands.demo import random_pose
    from autorig.geometry.kinematics import inverse_lbs, lbs_matrices
    from autorig.geometry.mesh_ops import mesh_edges

    char, rest = lbs_posed(random_pose(np.random.default_rng(seed)), n=1500)
    un = np.asarray(inverse_lbs(char.verts, char.weights, lbs_matrices(char.global_rot, char.joints,
                                                                        char.bind_joints)))
    e = mesh_edges(char.faces)
    assert not flung_vertices(char.verts, un, e).any()
    w, n = repair_weights(char.verts, un, e, char.weights)
    assert n == 0 and np.abs(w - char.weights).max() <= 1e-6


def test_grow_rings_widens_along_mesh_edges_within_a_shell():
    from autorig.selfcheck.repair import grow_rings

    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [6, 7]])   # a path and a separate shell
    m = np.zeros(8, dtype=bool)
    m[2] = True
    assert np.flatnonzero(grow_rings(m, edges, 0)).tolist() == [2]
    assert np.flatnonzero(grow_rings(m, edges, 1)).tolist() == [1, 2, 3]
    assert np.flatnonzero(grow_rings(m, edges, 2)).tolist() == [0, 1, 2, 3, 4]
    assert np.flatnonzero(grow_rings(m, edges, 9)).tolist() == [0, 1, 2, 3, 4, 5]


def test_a_grown_repair_re_solves_more_vertices_and_keeps_the_rest():
    """grow widens the re-solved set around the flung vertices; vertices outside it keep their
    weights exactly."""
    from autorig.geometry.kinematics import inverse_lbs, lbs_matrices
    from autorig.geometry.mesh_ops import mesh_edges
    from autorig.selfcheck.repair import grow_rings

    char, rest = lbs_posed(ARMS_DOWN)
    bad = ArmOnTorso(char).bad_weights
    un = np.asarray(inverse_lbs(char.verts, bad, lbs_matrices(char.global_rot, char.joints, char.bind_joints)))
    e = mesh_edges(char.faces)
    w0, n0 = repair_weights(char.verts, un, e, bad, faces=char.faces, joints=char.joints)
    w2, n2 = repair_weights(char.verts, un, e, bad, faces=char.faces, joints=char.joints, grow=2)
    from autorig.selfcheck.repair import facing_own_bone, vertex_normals

    flung = flung_vertices(char.verts, un, e,
                           facing=facing_own_bone(char.verts, vertex_normals(char.verts, char.faces), bad, char.joints))
    region = grow_rings(flung, e, 2)
    assert n0 == flung.sum() > 0 and n2 == region.sum() > n0
    changed = np.abs(w2 - bad).max(1) > 0
    assert not changed[~region].any()
    assert changed[region & ~flung].any()     # the ring around the flung vertices is re-solved too


def test_arms_against_the_torso_are_repaired():
    char, rest = lbs_posed(ARMS_DOWN)
    models = ArmOnTorso(char)
    assert models.hit > 50
    res = _pipeline(models, second_try=False).run((char.verts, char.faces), up_axis="Y")
    sc = res.selfcheck
    assert sc.first.checks.stretched_faces > 0.01                     # the first unposing tore
    assert sc.first.verdict.verdict != "good"
    assert sc.attempts[0]["repaired_vertices"] > 0
    assert sc.checks.stretched_faces <= 0.005                         # the repair removed the stretch
    assert res.verdict == "good"
    # the repaired T-pose is the true one, up to the torso vertices' re-solved blend
    err = np.linalg.norm(res.unposed_verts - (rest - rest[:, 1].min() * np.array([0, 1, 0])), axis=1)
    assert np.median(err) < 1e-3 and err.max() < 0.05
    un = _pipeline(models, second_try=False, repair_weights=False).run((char.verts, char.faces), up_axis="Y")
    assert un.selfcheck.checks.stretched_faces > 0.01


def test_a_correct_rig_stays_good_and_untouched():
    from autorig.commands.demo import POSES

    char, rest = lbs_posed(POSES["walk"])
    res = _pipeline(OracleModels(char), second_try=True).run((char.verts, char.faces), up_axis="Y")
    off = _pipeline(OracleModels(char), self_check=False).run((char.verts, char.faces), up_axis="Y")
    assert res.verdict == "good" and res.selfcheck.chosen == "first"
    assert [a["name"] for a in res.selfcheck.attempts] == ["first"]
    assert res.selfcheck.attempts[0]["repaired_vertices"] == 0
    np.testing.assert_array_equal(res.unposed_verts, off.unposed_verts)
    np.testing.assert_array_equal(res.weights, off.weights)
    assert off.selfcheck is None and off.verdict is None


def test_second_try_fixes_a_swapped_leg_chain():
    from autorig.commands.demo import POSES

    char, rest = lbs_posed(POSES["walk"])
    models = SwappedLegs(char)
    res = _pipeline(models, second_try=True).run((char.verts, char.faces), up_axis="Y")
    sc = res.selfcheck
    assert sc.first.verdict.verdict != "good"
    assert any(r.startswith("side_flips=2") for r in sc.first.verdict.reasons)
    assert sc.chosen == "swap_legs"
    np.testing.assert_allclose(res.posed_joints, char.joints, atol=1e-9)
    # the swapped-back rig passes every check, but a replaced rig is handed over as check at best
    assert [a["verdict"] for a in sc.attempts if a["name"] == "swap_legs"] == ["good"]
    assert res.verdict == "check" and sc.verdict.reasons == ["second_try=swap_legs"]
    assert 0.2 < sc.verdict.score <= 0.5
    assert any("second try's 'swap_legs'" in w for w in res.warnings)
    default = _pipeline(models).run((char.verts, char.faces), up_axis="Y")      # the default tries again
    assert default.selfcheck.chosen == "swap_legs"
    first_only = _pipeline(models, second_try=False).run((char.verts, char.faces), up_axis="Y")
    assert first_only.verdict == sc.first.verdict.verdict and first_only.selfcheck.chosen == "first"
    assert any(w.startswith(f"self-check: the rig is {first_only.verdict}") for w in first_only.warnings)


def test_second_try_choice_keeps_strictly_better_candidates_and_never_certifies_them():
    """autorig.selfcheck.stage.second_try, the choice shared by the pipeline and the calibration."""
    from autorig.selfcheck.stage import second_try
    from autorig.selfcheck.verdict import Verdict

    def V(score):
        return Verdict("good" if score > 0.5 else "check" if score > 0.2 else "failed", score,
                       [] if score > 0.5 else ["stretched_faces=0.1"])

    asked = []

    def verdict_of(scores):
        def f(name):
            asked.append(name)
            return None if scores.get(name) is None else V(scores[name])
        return f

    sides_ok = {"side_flips": 0.0, "facing_agreement": 0.99}
    names = ("swap_legs", "views_plain", "views_mirrored", "half_turn")
    # a good first rig is kept as it is, nothing is built
    pick = second_try(V(0.9), sides_ok, names, verdict_of({"views_plain": 1.0}))
    assert (pick.chosen, pick.verdict.verdict, pick.tried, asked) == ("first", "good", ["first"], [])
    # ungated candidates in order; the first good one stops the search, and is handed over as check
    pick = second_try(V(0.1), sides_ok, names, verdict_of({"views_plain": 0.4, "views_mirrored": 0.8,
                                                           "half_turn": 1.0}))
    assert asked == ["views_plain", "views_mirrored"] and pick.tried == ["first", "views_plain", "views_mirrored"]
    assert pick.chosen == "views_mirrored" and pick.verdict.verdict == "check"
    assert pick.verdict.score == 0.5 and pick.verdict.reasons == ["second_try=views_mirrored"]
    # a better candidate that is still failed stays failed, its own reasons after the candidate's name
    asked.clear()
    pick = second_try(V(0.05), sides_ok, names, verdict_of({"views_plain": 0.15, "views_mirrored": 0.1}))
    assert pick.chosen == "views_plain" and pick.verdict.verdict == "failed"
    assert pick.verdict.reasons == ["second_try=views_plain", "stretched_faces=0.1"]
    # equal scores do not replace the first rig; a candidate without a rig is not tried
    asked.clear()
    pick = second_try(V(0.3), sides_ok, names, verdict_of({"views_plain": 0.3, "views_mirrored": None}))
    assert pick.chosen == "first" and pick.verdict.score == 0.3 and pick.tried == ["first", "views_plain"]
    # the side hypotheses only on evidence against the sides
    asked.clear()
    second_try(V(0.3), {"side_flips": 2.0, "facing_agreement": 0.5}, names, verdict_of({}))
    assert asked == list(names)


def test_side_hypotheses_are_tried_only_on_evidence_against_the_sides():
    """A rig torn by its weights (sides right) gets no side swaps from the second try; the swapped
    leg chain above, whose side_flips flag it, does."""
    from autorig.selfcheck.stage import candidate_applies

    char, _ = lbs_posed(ARMS_DOWN)
    models = ArmOnTorso(char)
    res = _pipeline(models, second_try=True, repair_weights=False).run((char.verts, char.faces), up_axis="Y")
    sc = res.selfcheck
    assert sc.first.verdict.verdict != "good" and sc.first.checks.side_flips < 1.5
    assert not any(a["name"].startswith("swap_") for a in sc.attempts)
    assert candidate_applies("swap_both", {"side_flips": 2.0}) and not candidate_applies("swap_both", {"side_flips": 1.0})
    assert candidate_applies("half_turn", {"facing_agreement": 0.3})
    assert not candidate_applies("half_turn", {"facing_agreement": 0.99})
    assert not candidate_applies("half_turn", {"facing_agreement": float("nan")})
    assert candidate_applies("views_plain", {"side_flips": 0.0, "facing_agreement": 0.99})


def test_calibration_fit_separates_what_a_check_separates():
    """scripts/calibrate_selfcheck.py's knot fit on rigs whose badness one check shows."""
    import importlib.util

    from _rig_helpers import REPO

    spec = importlib.util.spec_from_file_location("calibrate_selfcheck", REPO / "scripts" / "calibrate_selfcheck.py")
    cal = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cal)
    rng = np.random.default_rng(0)
    samples = []
    for i in range(40):
        bad = i % 4 == 0
        samples.append(({"stretched_faces": (0.05 if bad else 0.0) + rng.uniform(0, 0.004),
                         "min_confidence": rng.uniform(0.5, 0.9)}, 0.3 if bad else 0.03))
    rules = cal.fit_rules(samples, [Rule("stretched_faces", "above", 0.001, 0.01, 0.05),
                                    Rule("min_confidence", "below", 0.5, 0.3, 0.1)], 0.1, 0.9, 0.8)
    verdicts = [judge(v, rules).verdict for v, _ in samples]
    assert all(v == "failed" for v, (_, e) in zip(verdicts, samples) if e > 0.1)
    assert all(v == "good" for v, (_, e) in zip(verdicts, samples) if e <= 0.1)
    c = cal.confusion(np.array([e > 0.1 for _, e in samples]), verdicts)
    assert c["bad_flagged"] == 1.0 and c["failed_bad"] == 1.0
