"""The self-check's measurements: numbers that tell a plausible rig from a broken one.

Every function is pure, on arrays, in one frame (the pipeline's network frame; lengths
are compared as ratios or divided by the input's largest extent, so units do not matter).
None needs the ground truth: each measures something a correct rig has by construction
(an unposed mesh keeps its edge lengths, a bind skeleton stands in its mesh, ...).
:func:`compute_checks` gathers them into :class:`RigChecks`, one number per field, for
``report.json`` and :mod:`autorig.selfcheck.verdict`.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from autorig.skeleton import BONES, FLIP_PERMUTATION, JOINT_INDEX, SYMMETRIC_PAIRS

#: an unposed edge longer than this many times its input length is "stretched" (the issue's 4x)
STRETCH_RATIO = 4.0
#: two weight rows whose total-variation distance exceeds this "disagree" (0: equal, 1: disjoint)
SKIN_DISAGREE = 0.5
#: a test-time view's peak within this many heatmap voxels of the decoded joint "agrees"
VIEW_AGREE_VOXELS = 2.0

_J = JOINT_INDEX
#: limb chains whose left and right copies must not coincide (mean separation over the chain)
SEPARATION_CHAINS = {"arms": ("Arm", "ForeArm", "Hand"), "legs": ("Leg", "Foot", "ToeBase")}
#: bind-pose bones whose direction a T-pose fixes: spine up, thighs and shins down, hips sideways
AXIAL_BONES = tuple((_J[a], _J[b]) for a, b in (
    ("Hips", "Spine"), ("Spine", "Spine1"), ("Spine1", "Spine2"), ("Spine2", "Neck"), ("Neck", "Head"),
    ("Hips", "LeftUpLeg"), ("LeftUpLeg", "LeftLeg"), ("LeftLeg", "LeftFoot"),
    ("Hips", "RightUpLeg"), ("RightUpLeg", "RightLeg"), ("RightLeg", "RightFoot")))
#: bind-pose arm bones: sideways in a T-pose, down to ~50 degrees in an A-pose rest
ARM_BONES = tuple((_J[a], _J[b]) for a, b in (
    ("Spine2", "LeftShoulder"), ("LeftShoulder", "LeftArm"), ("LeftArm", "LeftForeArm"),
    ("Spine2", "RightShoulder"), ("RightShoulder", "RightArm"), ("RightArm", "RightForeArm")))


@dataclass
class RigChecks:
    """One rig's self-check measurements (see the module functions for each definition).

    ``confidence`` (22,) is per joint; every other field is one number (NaN: not measured).
    """

    stretched_faces: float = float("nan")
    folded_faces: float = float("nan")
    height_ratio: float = float("nan")
    bbox_ratio: float = float("nan")
    skeleton_height_ratio: float = float("nan")
    joints_outside: float = float("nan")
    pair_separation: float = float("nan")
    bone_ratio: float = float("nan")
    bind_axial_deg: float = float("nan")
    bind_arm_deg: float = float("nan")
    side_flips: float = float("nan")
    skin_outliers: float = float("nan")
    min_confidence: float = float("nan")
    mean_confidence: float = float("nan")
    facing_agreement: float = float("nan")
    unposed_asymmetry: float = float("nan")
    confidence: list = field(default_factory=list)

    def values(self) -> dict[str, float]:
        """The scalar checks by name (what the verdict reads)."""
        return {k: float(v) for k, v in asdict(self).items() if k != "confidence"}

    def to_dict(self) -> dict:
        d = {k: (None if not np.isfinite(v) else round(v, 6)) for k, v in self.values().items()}
        d["confidence"] = [round(float(c), 4) for c in self.confidence]
        return d


def edge_stretch(rest_verts: np.ndarray, unposed_verts: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Length ratio unposed / input of every edge, an edge shorter than the mesh's median
    edge counted at the median's length.

    Without the floor, the slivers of a marching-cubes or decimated mesh (edges a hundredth of
    their neighbours') read as "stretched 6x" after moving a fraction of a millimetre: the
    procedural humanoid unposed with its own exact weights had 0.4% of its faces past 4x.

    Args:
        rest_verts: (V, 3) the input (posed) mesh; unposed_verts: (V, 3) the same vertices unposed;
        edges: (E, 2).
    Returns:
        (E,) ratios.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if len(edges) == 0:
        return np.zeros(0)
    a = np.linalg.norm(rest_verts[edges[:, 0]] - rest_verts[edges[:, 1]], axis=1)
    b = np.linalg.norm(unposed_verts[edges[:, 0]] - unposed_verts[edges[:, 1]], axis=1)
    floor = max(float(np.median(a)), 1e-12 * max(float(np.ptp(rest_verts, axis=0).max()), 1e-12))
    return b / np.maximum(a, floor)


def face_stretch(rest_verts: np.ndarray, unposed_verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) the largest edge length ratio (unposed / input) of each triangle (faces: (F, 3))."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    return edge_stretch(rest_verts, unposed_verts, e).reshape(3, -1).max(0)


def stretched_share(rest_verts, unposed_verts, faces, ratio: float = STRETCH_RATIO) -> float:
    """Share of faces with an edge stretched more than ``ratio`` times by the unposing."""
    if len(faces) == 0:
        return 0.0
    return float((face_stretch(rest_verts, unposed_verts, faces) > ratio).mean())


def _face_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    t = verts[faces]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)


def adjacent_face_pairs(faces: np.ndarray) -> np.ndarray:
    """(P, 2) pairs of faces sharing an edge (a non-manifold edge gives its faces in sorted runs)."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    n = int(f.max()) + 1 if f.size else 1
    key = e[:, 0] * n + e[:, 1]
    owner = np.tile(np.arange(len(f)), 3)
    order = np.argsort(key, kind="stable")
    k, o = key[order], owner[order]
    same = np.flatnonzero(k[1:] == k[:-1])
    return np.stack([o[same], o[same + 1]], axis=1)


def folded_share(rest_verts, unposed_verts, faces, pairs: np.ndarray | None = None) -> float:
    """Share of faces the unposing folded over a neighbour: a face pair sharing an edge whose
    normals turn from within 60 degrees of each other (input) to more than 120 degrees apart
    (unposed). Folds already in the input (thin sheets, creases) do not count."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return 0.0
    p = adjacent_face_pairs(f) if pairs is None else pairs
    if len(p) == 0:
        return 0.0
    n0, n1 = _face_normals(rest_verts, f), _face_normals(unposed_verts, f)
    d0 = np.einsum("ij,ij->i", n0[p[:, 0]], n0[p[:, 1]])
    d1 = np.einsum("ij,ij->i", n1[p[:, 0]], n1[p[:, 1]])
    fold = (d0 > 0.5) & (d1 < -0.5)
    bad = np.zeros(len(f), dtype=bool)
    bad[p[fold].reshape(-1)] = True
    return float(bad.mean())


def extent_ratios(rest_verts: np.ndarray, unposed_verts: np.ndarray) -> tuple[float, float]:
    """(unposed height, unposed largest bounding-box side), each over the input's largest side.

    A T-pose is about as wide as tall, and no pose is much smaller than its T-pose's height,
    so both stay near 1 for a correct rig (a crouch reads ~1.3); an exploded unposed mesh
    is several times larger."""
    ref = max(float(np.ptp(rest_verts, axis=0).max()), 1e-12)
    ext = np.ptp(unposed_verts, axis=0)
    return float(ext[1] / ref), float(ext.max() / ref)


def skeleton_height_ratio(bind_joints: np.ndarray, unposed_verts: np.ndarray) -> float:
    """Bind skeleton height (lowest joint to highest) over the unposed mesh's height (Y up).

    About 0.8-0.9 for a standing skeleton inside its mesh (the head joint sits below the crown,
    the ankles above the soles)."""
    h = max(float(np.ptp(unposed_verts[:, 1])), 1e-12)
    return float(np.ptp(np.asarray(bind_joints)[:, 1]) / h)


def joints_outside(sdf_at_joints: np.ndarray, tolerance: float) -> np.ndarray:
    """Indices of joints whose signed distance (negative inside) exceeds ``tolerance``.

    Args:
        sdf_at_joints: (22,) the SDF sampled at the posed joints.
    """
    return np.flatnonzero(np.asarray(sdf_at_joints, dtype=np.float64).reshape(-1) > tolerance)


def bone_lengths(joints: np.ndarray) -> dict[int, float]:
    """Length of every non-leaf bone, keyed by its child joint (joints: (22, 3))."""
    j = np.asarray(joints, dtype=np.float64)
    return {c: float(np.linalg.norm(j[c] - j[p])) for p, c in BONES if p != c}


def bone_length_ratios(joints: np.ndarray, min_length: float = 0.0) -> dict[int, float]:
    """Left/right bone length ratio (longer over shorter, >= 1) per left child joint, for the
    pairs whose longer bone exceeds ``min_length`` (joints: (22, 3))."""
    lengths = bone_lengths(joints)
    out = {}
    for left, right in SYMMETRIC_PAIRS:
        if left in lengths and right in lengths:
            lo, hi = sorted((lengths[left], lengths[right]))
            if hi > min_length:
                out[left] = hi / max(lo, 1e-9)
    return out


def pair_separation(posed_joints: np.ndarray, scale: float) -> float:
    """The smaller of the arms' and the legs' mean left-right joint distance over their chains
    (:data:`SEPARATION_CHAINS`), over ``scale``. Near 0 when both chains of a pair were put on
    the same limb."""
    j = np.asarray(posed_joints, dtype=np.float64)
    seps = []
    for chain in SEPARATION_CHAINS.values():
        seps.append(np.mean([np.linalg.norm(j[_J["Left" + n]] - j[_J["Right" + n]]) for n in chain]))
    return float(min(seps) / max(scale, 1e-12))


#: limb pairs whose left/right naming :func:`side_flips` checks (the upper joint of each limb and
#: the one below it: a whole chain named the wrong way round flips two)
SIDE_PAIRS = ("UpLeg", "Leg", "Arm", "ForeArm")


def side_flips(posed_joints: np.ndarray, min_offset: float = 0.3) -> float:
    """How many of the :data:`SIDE_PAIRS` are named against the others: a rig whose limbs do not
    agree among themselves which side is left (0, 1 or 2; a whole mirror image counts 0).

    The feet point forward whatever their names (the mean horizontal Foot -> ToeBase direction of
    both), the spine points up (Hips -> Neck), so the character's left is ``up x forward`` (Mixamo:
    facing +Z, left +X). A pair is against the feet when its left joint lies on the right side by
    more than ``min_offset`` of the pair's distance; the answer is the smaller of the pairs against
    the feet and the pairs with them. Why not the count against the feet alone: the sides come
    from FacingNet's facing, and where every limb disagreed with the feet (3 or 4 pairs, five
    validation rigs of the labelled-sides release), the feet were wrong each time: the evaluator
    found none of those rigs mirrored. A chain named against the rest of the body is a
    contradiction whichever facing is right. NaN when the feet give no horizontal direction.

    Args:
        posed_joints: (22, 3).
    """
    j = np.asarray(posed_joints, dtype=np.float64)
    up = j[_J["Neck"]] - j[_J["Hips"]]
    up /= max(np.linalg.norm(up), 1e-12)
    fwd = sum(j[_J[s + "ToeBase"]] - j[_J[s + "Foot"]] for s in ("Left", "Right"))
    fwd = fwd - np.dot(fwd, up) * up
    if np.linalg.norm(fwd) < 1e-9:
        return float("nan")
    left = np.cross(up, fwd / np.linalg.norm(fwd))
    n = 0
    for name in SIDE_PAIRS:
        d = j[_J["Left" + name]] - j[_J["Right" + name]]
        n += int(np.dot(d, left) < -min_offset * max(np.linalg.norm(d), 1e-12))
    return float(min(n, len(SIDE_PAIRS) - n))


def bind_bone_angles(bind_joints: np.ndarray, template_joints: np.ndarray, bones) -> np.ndarray:
    """(len(bones),) angle in degrees between each bind bone and the same bone of a T-pose template.

    Both skeletons face +Z with the character's left along +X (the bind frame of RotNet's
    rotations and of :data:`autorig.baselines.template_fit.TEMPLATE_T_POSE`). A leg chain bound to
    the other side, or a spine that bends over, turns these bones far from the template.
    """
    b = np.asarray(bind_joints, dtype=np.float64)
    t = np.asarray(template_joints, dtype=np.float64)
    idx = np.asarray(bones, dtype=np.int64)
    u = b[idx[:, 1]] - b[idx[:, 0]]
    v = t[idx[:, 1]] - t[idx[:, 0]]
    c = np.einsum("ij,ij->i", u, v) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-12)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def skin_outlier_share(weights: np.ndarray, edges: np.ndarray, threshold: float = SKIN_DISAGREE) -> float:
    """Share of vertices (with at least one edge) whose weights disagree with every neighbour's:
    the total-variation distance ``0.5 |w_i - w_j|_1`` to each mesh neighbour exceeds ``threshold``.

    Args:
        weights: (V, 22); edges: (E, 2).
    """
    w = np.asarray(weights, dtype=np.float64)
    if len(edges) == 0:
        return 0.0
    d = 0.5 * np.abs(w[edges[:, 0]] - w[edges[:, 1]]).sum(1)
    best = np.full(len(w), np.inf)
    np.minimum.at(best, edges[:, 0], d)
    np.minimum.at(best, edges[:, 1], d)
    has = np.isfinite(best)
    return float((best[has] > threshold).mean()) if has.any() else 0.0


def view_agreement(view_joints: np.ndarray, joints: np.ndarray, radius: float) -> np.ndarray:
    """Per joint, the share of test-time views whose own heatmap peak, or its mirror partner's,
    lies within ``radius`` of the decoded joint. Sides are named after the views are averaged
    (from the facing), so a view that puts the joint on the right limb under the other side's
    name still agrees on where the limb is.

    Args:
        view_joints: (K, 22, 3) each view's per-heatmap peak, mapped back to the input frame;
        joints: (22, 3) the decoded joints.
    Returns:
        (22,) in [0, 1].
    """
    v = np.asarray(view_joints, dtype=np.float64)
    j = np.asarray(joints, dtype=np.float64)
    own = np.linalg.norm(v - j[None], axis=-1) <= radius
    partner = np.linalg.norm(v[:, list(FLIP_PERMUTATION)] - j[None], axis=-1) <= radius
    return (own | partner).mean(0)


def facing_agreement(facing: np.ndarray, posed_joints: np.ndarray) -> float:
    """How much FacingNet's test-time views agree on the facing: the length of the mean of their
    unit forward vectors (:func:`autorig.models.facingnet.predict_facing`), in the plane across the
    torso (Hips to Neck of ``posed_joints``), where only the facing matters. 1: every view the
    same; near 0: views pointing every way, so the sides it names are a guess.

    Args:
        facing: (3,) the views' mean; posed_joints: (22, 3).
    """
    f = np.asarray(facing, dtype=np.float64).reshape(3)
    j = np.asarray(posed_joints, dtype=np.float64)
    up = j[JOINT_INDEX["Neck"]] - j[JOINT_INDEX["Hips"]]
    n = np.linalg.norm(up)
    if n > 1e-12:
        up = up / n
        f = f - np.dot(f, up) * up
    return float(np.linalg.norm(f))


#: the left-right axis of a bind skeleton: these pairs' left-minus-right vectors, summed
_MIRROR_PAIRS = tuple((_J["Left" + n], _J["Right" + n]) for n in ("UpLeg", "Shoulder", "Arm"))


def unposed_asymmetry(unposed_verts: np.ndarray, bind_joints: np.ndarray, scale: float,
                      max_points: int = 2000) -> float:
    """How far the unposed mesh is from its own mirror image across the bind skeleton's midplane:
    the mean distance from a mirrored vertex to the nearest unposed vertex beyond the vertex's own
    spacing, over ``scale``.

    Why it tells a bad rig: a character's true T-pose is close to left-right symmetric about its
    skeleton (props and hair aside), and a correct rig lands there. A limb left bent, twisted or
    flung by wrong joints or weights, or a skeleton off the mesh's middle, shows as mesh with no
    mirror partner, whatever the input pose was. The midplane passes through the joints' mean,
    across the left-right axis of the hips, clavicles and upper arms.

    Args:
        unposed_verts: (V, 3); bind_joints: (22, 3) in the same frame.
        scale: length the distance is divided by (the input's largest extent).
        max_points: vertices queried (evenly spaced in index order, for a cost flat in V).
    Returns:
        float >= 0; NaN when the skeleton gives no left-right axis.
    """
    from scipy.spatial import cKDTree

    v = np.asarray(unposed_verts, dtype=np.float64)
    j = np.asarray(bind_joints, dtype=np.float64)
    axis = sum(j[a] - j[b] for a, b in _MIRROR_PAIRS)
    n = np.linalg.norm(axis)
    if n < 1e-12 or len(v) == 0 or not np.isfinite(v).all():
        return float("nan")
    axis = axis / n
    centre = j.mean(axis=0)
    q = v[np.unique(np.linspace(0, len(v) - 1, min(max_points, len(v))).astype(np.int64))]
    mirrored = q - 2.0 * ((q - centre) @ axis)[:, None] * axis
    tree = cKDTree(v)
    dist, _ = tree.query(mirrored, k=1)
    # a mirror partner is only as near as the mesh is dense: count the distance beyond the
    # vertex's own spacing (its nearest other vertex), so a low-poly mesh is not called asymmetric
    spacing = tree.query(q, k=2)[0][:, 1]
    return float(np.maximum(dist - spacing, 0.0).mean() / max(scale, 1e-12))


def compute_checks(rest_verts: np.ndarray, unposed_verts: np.ndarray, faces: np.ndarray, edges: np.ndarray,
                   weights: np.ndarray, posed_joints: np.ndarray, bind_joints: np.ndarray,
                   sdf_at_joints: np.ndarray, outside_tolerance: float, peak: np.ndarray | None = None,
                   view_joints: np.ndarray | None = None, view_radius: float = 0.0,
                   pairs: np.ndarray | None = None, facing: np.ndarray | None = None) -> RigChecks:
    """Every check of one rig.

    Args:
        rest_verts: (V, 3) input mesh; unposed_verts: (V, 3); faces: (F, 3); edges: (E, 2) of the
            same (welded) vertices; weights: (V, 22) the weights the mesh was unposed with.
        posed_joints, bind_joints: (22, 3); sdf_at_joints: (22,) SDF at the posed joints.
        outside_tolerance: SDF above which a joint is outside the volume.
        peak: (22,) heatmap peak probability, or None; view_joints: (K, 22, 3) per-view peaks,
            or None (then the confidence is the peak alone); view_radius: see :func:`view_agreement`.
        pairs: :func:`adjacent_face_pairs` of ``faces`` when already known (they depend on the mesh alone).
        facing: (3,) FacingNet's test-time mean facing (:func:`facing_agreement`), or None.
    """
    from autorig.baselines.template_fit import TEMPLATE_T_POSE

    scale = max(float(np.ptp(rest_verts, axis=0).max()), 1e-12)
    h_ratio, b_ratio = extent_ratios(rest_verts, unposed_verts)
    ratios = bone_length_ratios(bind_joints, min_length=0.02 * scale)
    conf = np.ones(len(posed_joints)) if peak is None else np.asarray(peak, dtype=np.float64).copy()
    if view_joints is not None and len(view_joints):
        conf = conf * view_agreement(view_joints, posed_joints, view_radius)
    return RigChecks(
        stretched_faces=stretched_share(rest_verts, unposed_verts, faces),
        folded_faces=folded_share(rest_verts, unposed_verts, faces, pairs),
        height_ratio=h_ratio,
        bbox_ratio=b_ratio,
        skeleton_height_ratio=skeleton_height_ratio(bind_joints, unposed_verts),
        joints_outside=float(len(joints_outside(sdf_at_joints, outside_tolerance))),
        pair_separation=pair_separation(posed_joints, scale),
        bone_ratio=float(max(ratios.values(), default=1.0)),
        bind_axial_deg=float(bind_bone_angles(bind_joints, TEMPLATE_T_POSE, AXIAL_BONES).max()),
        bind_arm_deg=float(bind_bone_angles(bind_joints, TEMPLATE_T_POSE, ARM_BONES).max()),
        side_flips=side_flips(posed_joints),
        skin_outliers=skin_outlier_share(weights, edges),
        min_confidence=float(conf.min()),
        mean_confidence=float(conf.mean()),
        facing_agreement=float("nan") if facing is None else facing_agreement(facing, posed_joints),
        unposed_asymmetry=unposed_asymmetry(unposed_verts, bind_joints, scale),
        confidence=[float(c) for c in conf],
    )
