"""The pipeline's self-check stage: check the rig, repair its weights, try again, keep the best.

Runs after the rig is computed (:meth:`autorig.pipeline.Pipeline.run`, stage 8b) on the
pipeline's stage outputs, and touches none of the stages before it:

1. **check** the first rig (:func:`autorig.selfcheck.checks.compute_checks`) and judge it
   (:func:`autorig.selfcheck.verdict.judge`);
2. **repair** its weights where the unposing tore the mesh (faces stretched > 4x on more than
   :data:`REPAIR_MIN_SHARE` of the mesh; :mod:`autorig.selfcheck.repair`), unpose again, and keep
   the repaired rig only if fewer faces are stretched; up to :data:`REPAIR_ROUNDS` rounds, each
   re-solving :data:`REPAIR_GROW` more rings of neighbours around the flung vertices;
3. **second try** (on by default; ``Pipeline(second_try=False)``, ``autorig rig --no-second-try``
   turn it off) when the verdict is not ``good``: the candidates of :data:`CANDIDATES`, cheapest
   first, each checked and repaired the same way (the side hypotheses only where the first rig's
   checks point at its sides: :func:`candidate_applies`); the best score wins, and a candidate
   replaces the first rig only if it scores strictly higher (higher by the checks: on validation
   that still made some rigs worse by the unposed-mesh error). It stops at the first ``good`` candidate, and a rig it replaced is
   handed over as ``check`` at best (:func:`second_try`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from autorig.selfcheck.checks import (
    VIEW_AGREE_VOXELS,
    RigChecks,
    adjacent_face_pairs,
    bone_length_ratios,
    compute_checks,
    joints_outside,
)
from autorig.selfcheck.verdict import GOOD_ABOVE, Verdict, judge
from autorig.skeleton import JOINT_NAMES, NUM_JOINTS

#: the repair runs when more than this share of faces is stretched > 4x (the issue's target for
#: an unposed mesh; a correct rig of a marching-cubes mesh posed at the knees and elbows reaches
#: ~0.4% from its creases opening, and is left alone)
REPAIR_MIN_SHARE = 0.005
#: at most this many repair rounds per rig (each re-solves what the previous one left torn; a rig
#: stops at the first round that does not help)
REPAIR_ROUNDS = 6
#: rings of neighbours the k-th repair round (from 0) adds to the flung vertices: REPAIR_GROW * k
#: (:func:`autorig.selfcheck.repair.repair_weights`). A first round re-solves the flung vertices
#: alone. Chosen with REPAIR_ROUNDS on validation (the 79 of 152 rigs the repair touches, release
#: ``more``): rigs left with > 0.5% of faces stretched 8 for 3 rounds of 1 ring, 3 for 6 rounds of 2
#: (and for 8 of 2), 2 for 6 of 3, which made two rigs worse by > 0.01 H against one (docs/selfcheck.md)
REPAIR_GROW = 2
#: every candidate the second try knows (:meth:`SelfCheckStage.candidate`), cheapest first
ALL_CANDIDATES = ("swap_legs", "swap_arms", "swap_both", "ik", "views_plain", "views_mirrored", "half_turn",
                  "template_fit")
#: the pipeline's default: the side hypotheses, gated below. Not the template fit, which costs ten
#: times the others (a 96^3 SDF and a medial-axis fit: 13-14 s against 0.5-1.5 s for one candidate
#: on the loaded 2-core machine), nor ``ik``: its rigs unpose as cleanly by the checks but are worse
#: by the unposed-mesh error (on validation the mean handed over 0.0855 H without it, 0.0881 H with
#: it). Nor the single views (``views_plain``, ``views_mirrored``) since RefineNet ships: the first
#: rig reads both views' mean and is refined, a single view is a noisier reading of the same network,
#: and on validation (release refinenet, 152 rigs) they replaced 31 rigs for a worse mean (0.0814 H
#: handed over against 0.0763 without them) and made 3 good rigs bad against 1 (docs/selfcheck.md)
CANDIDATES = ("swap_legs", "swap_arms", "swap_both", "half_turn")
#: A rig with its sides named the wrong way round unposes as cleanly as the right one, so the checks
#: cannot rank the side hypotheses against it: tried ungated they won 23 of 152 validation rigs and,
#: with the other candidates, made 8 good rigs bad. So they are tried only where the first rig's own
#: checks point at its sides: the limb swaps when ``side_flips`` reaches this (the rules' check knot:
#: limbs whose sides disagree with the rest of the body), ...
SWAP_MIN_SIDE_FLIPS = 1.5
#: ... and the half turn when FacingNet's views agree less than this (good rigs have a median near
#: 0.99). Chosen on validation (docs/selfcheck.md, "The second try").
HALF_TURN_MAX_AGREEMENT = 0.8
#: A side hypothesis (a limb swap or the half turn) whose skeleton FrontNet scores below this is a
#: body's back named as its front, and is not built. On validation (release frontnet, both readings of
#: all 542 poses, decoded joints) 427 of the 428 readings scored below it faced the wrong way; ungated,
#: ``swap_both`` turned a good test rig of an anny body (0.035 H) into a mirrored one (0.316 H). The
#: candidates are scored as built (refined joints; a limb swap renames part of the body), which the
#: statistic did not measure: it is a knot far below 0, not a fitted one.
FRONT_BACK_LOGIT = -2.0


def candidate_applies(name: str, checks: dict) -> bool:
    """Whether the second try builds candidate ``name`` for a first rig with these check values
    (:meth:`RigChecks.values`): the side hypotheses only with evidence against the first rig's sides."""
    if name.startswith("swap_"):
        return float(checks.get("side_flips", 0.0)) >= SWAP_MIN_SIDE_FLIPS
    if name == "half_turn":
        return float(checks.get("facing_agreement", 1.0)) < HALF_TURN_MAX_AGREEMENT
    return True


@dataclass
class Attempt:
    """One rig of a mesh: the pipeline's stage outputs, its checks and its verdict."""

    name: str
    joints: object      # autorig.stages.Joints
    rots: object        # Rotations
    skel: object        # BindSkeleton
    weights: object     # Weights
    unposed: object     # Unposed
    checks: RigChecks | None = None
    verdict: Verdict | None = None
    repaired_vertices: int = 0
    seconds: float = 0.0

    def summary(self) -> dict:
        return {"name": self.name, "verdict": self.verdict.verdict, "score": round(float(self.verdict.score), 4),
                "reasons": list(self.verdict.reasons), "repaired_vertices": int(self.repaired_vertices),
                "seconds": round(float(self.seconds), 4)}


@dataclass
class SelfCheck:
    """The self-check of one rig, for report.json (:meth:`to_dict`) and the callers.

    Attributes:
        verdict: of the rig handed over; checks: its measurements; chosen: the attempt it is.
        first: the first rig's attempt (arrays kept, network frame), before repair and second try.
        attempts: every attempt's summary, in the order tried.
    """

    verdict: Verdict
    checks: RigChecks
    chosen: str
    first: Attempt
    attempts: list[dict] = field(default_factory=list)

    @property
    def first_verdict(self) -> Verdict:
        return self.first.verdict

    def to_dict(self) -> dict:
        conf = self.checks.confidence
        return {**self.verdict.to_dict(), "chosen": self.chosen,
                "checks": self.checks.to_dict(),
                "low_confidence_joints": [JOINT_NAMES[j] for j in range(len(conf)) if conf[j] < LOW_CONFIDENCE],
                "first_try": {"verdict": self.first.verdict.verdict, "score": round(float(self.first.verdict.score), 4),
                              "reasons": list(self.first.verdict.reasons),
                              "checks": self.first.checks.to_dict()},
                "attempts": list(self.attempts)}


#: joints whose confidence is below this are listed (and coloured by the viewer)
LOW_CONFIDENCE = 0.3


@dataclass
class CheckTopology:
    """The input mesh as the checks read it: welded vertices (network frame) and their edges.

    Attributes:
        rep: (B,) one full-mesh vertex per welded vertex; rest: (B, 3); faces: (F, 3);
        edges: (E, 2); pairs: (P, 2) faces sharing an edge.
    """

    rep: np.ndarray
    rest: np.ndarray
    faces: np.ndarray
    edges: np.ndarray
    pairs: np.ndarray

    @classmethod
    def of(cls, prep) -> "CheckTopology":
        from autorig.geometry.mesh_ops import mesh_edges

        rep = np.unique(prep.base_index, return_index=True)[1]
        faces = np.asarray(prep.base_faces, dtype=np.int64)
        return cls(rep, np.asarray(prep.base_verts, dtype=np.float64), faces, mesh_edges(faces),
                   adjacent_face_pairs(faces))


class SelfCheckStage:
    """Steps 1-3 of the module docstring for one mesh (``pipe``: the :class:`Pipeline`)."""

    def __init__(self, pipe, prep, sdf, rules, view_peaks: np.ndarray | None, heatmap_voxel: float,
                 try_all: bool = False, facing: np.ndarray | None = None):
        self.pipe, self.prep, self.sdf, self.rules = pipe, prep, sdf, rules
        #: calibration: try every candidate, even after a good one, and keep them all in ``self.tried``
        self.try_all, self.tried = bool(try_all), []
        self.topo = CheckTopology.of(prep)
        self.view_peaks, self.view_radius = view_peaks, VIEW_AGREE_VOXELS * heatmap_voxel
        self.facing = None if facing is None else np.asarray(facing, dtype=np.float64).reshape(3)
        from autorig.stages import OUTSIDE_TOLERANCE

        self.outside_tol = OUTSIDE_TOLERANCE + float(sdf.sdf.spec.voxel_size)

    @classmethod
    def for_joints(cls, pipe, prep, sdf, rules, joints, try_all: bool = False) -> "SelfCheckStage":
        """The stage for a rig whose joints are ``joints`` (:class:`autorig.stages.Joints`): the
        test-time views' peaks and FacingNet's facing from its readout, where it has one."""
        r = getattr(joints, "readout", None)
        if r is None:
            return cls(pipe, prep, sdf, rules, None, 2.0 * float(sdf.sdf.spec.voxel_size), try_all=try_all)
        facing = None
        if r.facing is not None:
            f = r.facing
            facing = np.asarray(f.detach().cpu().numpy() if hasattr(f, "detach") else f, dtype=np.float64).reshape(3)
        return cls(pipe, prep, sdf, rules, r.peaks(), r.heatmap_voxel, try_all=try_all, facing=facing)

    # ------------------------------------------------------------------ one attempt
    def measure(self, att: Attempt, unposed=None) -> RigChecks:
        u = att.unposed if unposed is None else unposed
        t = self.topo
        return compute_checks(
            t.rest, np.asarray(u.verts)[t.rep], t.faces, t.edges, np.asarray(u.weights)[t.rep],
            att.skel.posed_joints, u.bind_joints, self.sdf.sdf.sample(att.skel.posed_joints), self.outside_tol,
            peak=getattr(att.joints, "confidence", None), view_joints=self.view_peaks,
            view_radius=self.view_radius, pairs=t.pairs, facing=self.facing)

    def judge(self, att: Attempt) -> Attempt:
        """Check and judge ``att``, repair it where torn and judge it again; returns a copy of
        ``att`` as it was before the repair (its own checks and verdict)."""
        att.checks = self.measure(att)
        att.verdict = judge(att.checks.values(), self.rules)
        before = Attempt(att.name, att.joints, att.rots, att.skel, att.weights, att.unposed, att.checks, att.verdict)
        if self.pipe.repair_weights and att.checks.stretched_faces > REPAIR_MIN_SHARE:
            self.repair(att)
            att.verdict = judge(att.checks.values(), self.rules)
        return before

    def repair(self, att: Attempt) -> None:
        """Re-solve flung vertices' weights and unpose again while fewer faces stay stretched and
        the verdict's score does not drop (a repair that opens folds elsewhere is not kept)."""
        from autorig.stages import Weights
        from autorig.selfcheck.repair import repair_weights

        t, prep = self.topo, self.prep
        for k in range(REPAIR_ROUNDS):
            w_base, n = repair_weights(t.rest, np.asarray(att.unposed.verts)[t.rep], t.edges,
                                       np.asarray(att.unposed.weights)[t.rep], faces=t.faces,
                                       joints=att.skel.posed_joints, grow=REPAIR_GROW * k)
            if n == 0:
                return
            w = Weights(att.weights.raw, att.weights.work, w_base[prep.base_index])
            unposed = self.pipe.unpose(prep, att.skel, att.rots, w)
            checks = self.measure(att, unposed)
            if not (checks.stretched_faces < att.checks.stretched_faces
                    and judge(checks.values(), self.rules).score >= judge(att.checks.values(), self.rules).score):
                return
            att.weights, att.unposed, att.checks = w, unposed, checks
            att.repaired_vertices += n

    # ------------------------------------------------------------------ candidates
    def from_joints(self, name: str, joints) -> Attempt:
        """A whole rig from other joints: RotNet, bind, geodesics, SkinNet, transfer, unpose."""
        p, prep, sdf = self.pipe, self.prep, self.sdf
        rots = p.rotations(prep, sdf, joints)
        skel = p.bind(joints, rots)
        w = p.skin(prep, p.features(prep, sdf, joints), joints)
        if prep.decimated:
            w = p.transfer(prep, w)
        return Attempt(name, joints, rots, skel, w, p.unpose(prep, skel, rots, w))

    def candidate(self, name: str, first: Attempt) -> Attempt | None:
        """The named candidate of the second try (:data:`CANDIDATES`), or None where it does not apply."""
        from autorig.stages import Joints, Rotations, Weights

        p, prep, sdf = self.pipe, self.prep, self.sdf
        j0 = first.joints
        given = getattr(j0, "given", None)
        if name != "ik" and given is not None and np.any(given):
            return None     # joints fixed by hand (--joints) stay where they were put
        if name == "ik":
            from autorig.evaluate.ik import swing_ik

            rots = Rotations(np.asarray(swing_ik(j0.positions)[0], dtype=np.float64))
            skel = p.bind(j0, rots)
            return Attempt(name, j0, rots, skel, first.weights, p.unpose(prep, skel, rots, first.weights))
        if name.startswith("swap_"):
            perm = side_swap_permutation(name[5:])
            joints = Joints(j0.positions[perm], j0.confidence[perm], readout=getattr(j0, "readout", None))
            if self.seen_from_behind(joints.positions, joints.readout):
                return None
            rots = p.rotations(prep, sdf, joints)
            skel = p.bind(joints, rots)
            w = first.weights
            w = Weights(w.raw[:, perm], w.work[:, perm], w.full[:, perm])
            return Attempt(name, joints, rots, skel, w, p.unpose(prep, skel, rots, w))
        if name.startswith("views_") or name == "half_turn":
            readout = getattr(j0, "readout", None)
            if readout is None:
                return None
            pos = dict(readout.alternatives())[name]
            if np.abs(pos - j0.positions).max() < 1e-6:
                return None
            if name == "half_turn" and self.seen_from_behind(pos, readout):
                return None
            return self.from_joints(name, Joints(np.asarray(pos, dtype=np.float64), j0.confidence,
                                                 readout=readout))
        if name == "template_fit":
            from autorig.baselines.template_fit import TemplateFit

            pos, _ = TemplateFit().run(prep.work_verts, prep.work_faces)
            return self.from_joints(name, Joints(np.asarray(pos, dtype=np.float64), j0.confidence,
                                                 readout=getattr(j0, "readout", None)))
        raise ValueError(f"unknown second-try candidate {name!r}")

    def seen_from_behind(self, positions: np.ndarray, readout) -> bool:
        """Whether FrontNet (when the weights have one, and the joints a readout of the SDF) calls the
        skeleton ``positions`` (22, 3), network frame, a view of the body's back named as its front:
        its logit below :data:`FRONT_BACK_LOGIT`."""
        frontnet = getattr(getattr(self.pipe, "models", None), "frontnet", None)
        if frontnet is None or readout is None:
            return False
        from autorig.models.frontnet import front_logit

        logit = front_logit(frontnet, readout.vals, readout.origin, np.array([readout.voxel_size]),
                            np.asarray(positions, dtype=np.float64)[None])[0]
        return bool(logit < FRONT_BACK_LOGIT)

    # ------------------------------------------------------------------ all of it
    def run(self, first: Attempt) -> tuple[Attempt, SelfCheck]:
        t0 = time.perf_counter()
        # the first rig's own checks and verdict, before any repair, are kept for the report
        first_record = self.judge(first)
        first.seconds = first_record.seconds = time.perf_counter() - t0
        self.tried = [first_record, first]
        built: dict[str, Attempt] = {}

        def attempt_of(name: str) -> Verdict | None:
            if name not in built:
                t1 = time.perf_counter()
                cand = self.candidate(name, first)
                if cand is None:
                    return None
                self.judge(cand)
                cand.seconds = time.perf_counter() - t1
                built[name] = cand
                self.tried.append(cand)
            return built[name].verdict

        names = self.pipe.second_try_candidates if self.pipe.second_try else ()
        if self.try_all:    # calibration: every candidate is built, whatever the first rig's checks
            for name in names:
                attempt_of(name)
        pick = second_try(first.verdict, first.checks.values(), names, attempt_of)
        best = first if pick.chosen == "first" else built[pick.chosen]
        # each attempt with its own verdict; the one handed over is pick.verdict
        attempts = [first.summary()] + [built[n].summary() for n in pick.tried[1:]]
        return best, SelfCheck(pick.verdict, best.checks, best.name, first_record, attempts)


@dataclass
class SecondTryPick:
    """What :func:`second_try` keeps: ``chosen`` (``"first"`` or a candidate's name), the verdict
    handed over with it, and the attempts tried, in order (``"first"`` first)."""

    chosen: str
    verdict: Verdict
    tried: list[str]


def second_try(first: Verdict, first_values: dict, names, verdict_of) -> SecondTryPick:
    """The second try's choice, apart from building the rigs (the pipeline builds them; the
    calibration replays recorded ones): when ``first`` is not ``good``, the candidates ``names`` in
    order, each where :func:`candidate_applies` to the first rig's check values, until one is good;
    the best score wins, and a candidate replaces the first rig only with a strictly higher one.

    ``verdict_of(name)`` gives a candidate's verdict (after its repair), or None where it has no rig.

    A rig the second try replaced is handed over as ``check`` at best, never ``good``: candidates are
    ranked by the same checks that found the first rig wanting, and some that scored ``good`` were
    still over 0.1 H (2 of 12 on validation, 4 of 6 on test); let through as ``good``, they took the
    share of bad rigs flagged below 90% (docs/selfcheck.md, "The second try"). So the verdict names
    the candidate (``second_try=NAME``) and asks for a look.
    """
    best, vb, tried = "first", first, ["first"]
    if first.verdict != "good":
        for name in names:
            if not candidate_applies(name, first_values):
                continue
            v = verdict_of(name)
            if v is None:
                continue
            tried.append(name)
            if v.score > vb.score + 1e-9:
                best, vb = name, v
            if vb.verdict == "good":
                break
    if best != "first" and vb.verdict == "good":
        vb = Verdict("check", min(float(vb.score), GOOD_ABOVE), [f"second_try={best}"])
    elif best != "first":
        vb = Verdict(vb.verdict, vb.score, [f"second_try={best}"] + list(vb.reasons))
    return SecondTryPick(best, vb, tried)


def side_swap_permutation(part: str) -> np.ndarray:
    """(22,) joint permutation that renames the left and right limbs of ``part`` (``legs``,
    ``arms`` or ``both``); its own inverse. ``joints[perm]`` and ``weights[:, perm]`` are the rig
    with those limbs' sides swapped."""
    from autorig.skeleton import FLIP_PERMUTATION

    limbs = {"legs": ("UpLeg", "Leg", "Foot", "ToeBase"), "arms": ("Shoulder", "Arm", "ForeArm", "Hand")}
    if part not in ("legs", "arms", "both"):
        raise ValueError(f"side swap of {part!r}: expected legs, arms or both")
    names = [n for k, v in limbs.items() if part in (k, "both") for n in v]
    perm = np.arange(NUM_JOINTS)
    for j, n in enumerate(JOINT_NAMES):
        if n.startswith(("Left", "Right")) and n.replace("Left", "").replace("Right", "") in names:
            perm[j] = FLIP_PERMUTATION[j]
    return perm


#: Left/right bone length ratio above this is reported as an asymmetric skeleton.
ASYMMETRY_RATIO = 1.5


def skeleton_warnings(sdf, joints, skel) -> list[str]:
    """What the predicted skeleton tells the user, one line each: joints outside the volume, a
    very asymmetric skeleton (either: the mesh may not be a biped). ``sdf``: the pipeline's
    :class:`autorig.stages.SDFStage`, ``joints``: :class:`~autorig.stages.Joints`, ``skel``:
    :class:`~autorig.stages.BindSkeleton`."""
    from autorig.stages import OUTSIDE_TOLERANCE

    w = []
    # A voxel of slack: the sampled SDF at the centre of a limb thinner than a voxel is
    # positive even though the joint is inside.
    tol = OUTSIDE_TOLERANCE + float(sdf.sdf.spec.voxel_size)
    outside = [JOINT_NAMES[j] for j in joints_outside(sdf.sdf.sample(joints.positions), tol)]
    if outside:
        w.append(f"{len(outside)} predicted joints lie outside the volume ({', '.join(outside)}); "
                 "the mesh may not be a biped")
    bad = [f"{JOINT_NAMES[left][4:]} {r:.1f}x" for left, r in bone_length_ratios(skel.bind_joints, 0.02).items()
           if r > ASYMMETRY_RATIO]
    if bad:
        w.append(f"the skeleton is very asymmetric (left/right bone length ratio: {', '.join(bad)}); "
                 "the mesh may not be a biped")
    return w


def selfcheck_warnings(check) -> list[str]:
    """What the self-check (:class:`SelfCheck`) tells the user, one line each."""
    w = []
    first = check.first_verdict
    if check.chosen != "first" or any(a.get("repaired_vertices") for a in check.attempts[:1]):
        fixed = [a for a in check.attempts if a["name"] == check.chosen][0]
        how = f"the second try's {check.chosen!r} rig" if check.chosen != "first" else "the rig"
        rep_n = f" after re-solving the weights of {fixed['repaired_vertices']} torn vertices" \
            if fixed["repaired_vertices"] else ""
        w.append(f"self-check: the first rig was {first.verdict} (score {first.score:.2f}); kept {how}{rep_n}, "
                 f"{check.verdict.verdict} (score {check.verdict.score:.2f})")
    if check.verdict.verdict != "good":
        w.append(f"self-check: the rig is {check.verdict.verdict} (score {check.verdict.score:.2f}): "
                 f"{', '.join(check.verdict.reasons)}; open it before using it")
    return w
