"""Rig-quality metrics: the paper's Table 1 (MPJPE, S-EMD, joint IoU/precision/recall),
RigNet's skeleton and skinning metrics, and the unposed-mesh and re-pose errors.

Every function is pure and works on numpy arrays. Every length is divided by the
``height`` argument, the ground-truth character's bind-pose (T-pose) height in the same
units as the inputs, so results are in "character heights" as the paper reports them.

Skeletons are given as joint positions ``(J, 3)`` plus a parents array ``(J,)`` (-1 for
roots). A skeleton's *bones* are its parent->child segments (the 22-joint skeleton has
21; the zero-length leaf bones SkinNet uses are not bones here).

Exact definitions (where papers leave room, the choice is written here):

* **MPJPE** (same topology): mean over joints of ``|p_j - g_j|``, joint j matched by
  index. Other topologies: mean over the Hungarian matching (Euclidean cost) pairs.
* **S-EMD** (:func:`s_emd`): each skeleton is turned into exactly ``n`` points (300)
  spread over its bones *evenly by length*: bone b gets ``n_b`` points, ``n_b``
  proportional to its length (largest-remainder rounding so they sum to n), placed at
  the midpoints ``t = (k + 0.5) / n_b`` (k = 0..n_b-1) of n_b equal sub-segments, which is
  symmetric under reversing the bone's direction. The exact optimal one-to-one
  assignment between the two point sets (``scipy.optimize.linear_sum_assignment`` on
  Euclidean distance) is found and S-EMD is the **mean matched distance**. This follows
  the issue's and the paper's description (300 points, EMD = optimal bijection). A public
  evaluation script that calls itself the paper's instead gives each bone
  ``int(300 / B)`` points regardless of length at the asymmetric positions
  ``t = i/(m+2)``, i = 2..m+1, and fills the remainder with random points;
  ``allocation="per_bone"`` gives a deterministic version of that equal-count rule
  (midpoint positions, remainder to the longest bones) for comparison.
* **Tolerance** (:func:`local_shape_diameter`), RigNet's "local shape diameter" at a
  ground-truth joint: for every bone incident to the joint (its parent bone and its child
  bones), 14 rays are cast from the joint in directions evenly spaced (every 360/14
  degrees) on the circle perpendicular to that bone; each ray's *nearest* surface hit
  distance is kept and the tolerance is the **mean hit distance over all rays that hit**.
  Despite the name this is a radius-like quantity: for a joint on the axis of a cylinder
  of radius r it is r (the test checks exactly that). Rays that miss (joint outside an
  open mesh) are ignored; a joint with no hit at all falls back to its distance to the
  closest surface point. Ray casting is trimesh's pure-python ``ray_triangle`` engine
  (rtree-accelerated; Embree is not required and not installed here).
* **IoU, precision, recall** (:func:`joint_iou_pr`): a predicted joint and a GT joint
  *match* when their distance is below the GT joint's tolerance. Correspondences are by
  index for the same topology, else the Hungarian matching on Euclidean distance.
  ``IoU = 2 * matched / (N_pred + N_gt)`` (the convention of the evaluation behind the
  paper's Table 1 and RigNet's; for N_pred = N_gt it is the matched fraction).
  Precision: fraction of predicted joints whose *nearest* GT joint lies within that GT
  joint's tolerance. Recall: fraction of GT joints whose nearest predicted joint lies
  within the GT joint's tolerance.
* **CD-J2J, CD-J2B, CD-B2B** (RigNet): symmetric Chamfer distances, each the average of
  the two directed mean nearest distances: joint-to-joint, joint-to-bone (a skeleton's
  joints to the other's bone segments, both ways), bone-to-bone (exact segment-segment
  distance).
* **Skinning** (:func:`skinning_metrics`, RigNet's): a joint *influences* a vertex when
  its weight exceeds ``threshold`` (1e-4). Precision / recall: per vertex
  ``|P n G| / |P|`` and ``|P n G| / |G|`` (P, G the predicted and GT influence sets),
  averaged over vertices. L1: per-vertex ``sum_j |w_pred - w_gt|`` averaged over
  vertices. Average (and max) distance: the mesh is deformed by the *GT* skeleton and
  poses with the predicted and with the GT weights; the mean (max) vertex distance.
* **Unposed-mesh error** (:func:`unposed_error`): both T-pose meshes (same vertex
  order) are translated so their root joints coincide; mean vertex distance.
* **Re-pose error** (:func:`repose_error`): the same global joint rotations (a GT clip)
  drive the predicted rig (bind joints, weights, unposed mesh) and the GT rig with LBS,
  both roots placed at the same position; mean vertex distance over vertices and frames.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from autorig import skeleton as sk

# --------------------------------------------------------------------------------------
# Skeleton helpers
# --------------------------------------------------------------------------------------


def bone_segments(joints: np.ndarray, parents) -> np.ndarray:
    """Parent->child bone segments of a skeleton.

    Args:
        joints: (J, 3) joint positions.
        parents: (J,) parent index per joint, -1 for roots.
    Returns:
        (B, 2, 3) segments ``[parent_pos, child_pos]``, one per non-root joint, in joint order.
    """
    joints = np.asarray(joints, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.int64)
    child = np.nonzero(parents >= 0)[0]
    return np.stack([joints[parents[child]], joints[child]], axis=1)


def point_segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance from every point to every segment.

    Args:
        points: (N, 3).
        segments: (B, 2, 3).
    Returns:
        (N, B) Euclidean distances (zero-length segments act as points).
    """
    p = np.asarray(points, dtype=np.float64)[:, None, :]
    a = segments[None, :, 0, :]
    d = segments[None, :, 1, :] - a
    l2 = np.sum(d * d, axis=-1)
    t = np.where(l2 > 1e-20, np.sum((p - a) * d, axis=-1) / np.maximum(l2, 1e-20), 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * d), axis=-1)


def segment_segment_distance(seg_a: np.ndarray, seg_b: np.ndarray) -> np.ndarray:
    """Exact minimum distance between every pair of segments.

    The squared distance between points ``a0 + s u`` and ``b0 + t v`` is convex in
    (s, t) on the unit square, so its minimum is the interior stationary point when that
    lies inside, else on an edge of the square, where it is a point-to-segment distance.

    Args:
        seg_a: (A, 2, 3); seg_b: (B, 2, 3).
    Returns:
        (A, B) distances.
    """
    a0, a1 = seg_a[:, 0], seg_a[:, 1]
    b0, b1 = seg_b[:, 0], seg_b[:, 1]
    # Edges of the parameter square: endpoints of one against the other segment.
    cand = np.minimum.reduce([
        point_segment_distance(a0, seg_b),
        point_segment_distance(a1, seg_b),
        point_segment_distance(b0, seg_a).T,
        point_segment_distance(b1, seg_a).T,
    ])
    u = (a1 - a0)[:, None, :]
    v = (b1 - b0)[None, :, :]
    w = a0[:, None, :] - b0[None, :, :]
    a = np.sum(u * u, -1)
    b = np.sum(u * v, -1)
    c = np.sum(v * v, -1)
    d = np.sum(u * w, -1)
    e = np.sum(v * w, -1)
    den = a * c - b * b
    ok = den > 1e-12 * np.maximum(a * c, 1e-30)
    s = np.where(ok, (b * e - c * d) / np.where(ok, den, 1.0), -1.0)
    t = np.where(ok, (a * e - b * d) / np.where(ok, den, 1.0), -1.0)
    inside = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    dist_in = np.linalg.norm(w + s[..., None] * u - t[..., None] * v, axis=-1)
    return np.where(inside, np.minimum(dist_in, cand), cand)


def hungarian_match(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-cost one-to-one matching of two joint sets on Euclidean distance.

    Args:
        pred: (N, 3); gt: (M, 3).
    Returns:
        ``(pred_idx (K,), gt_idx (K,), cost (N, M))`` with K = min(N, M).
    """
    cost = np.linalg.norm(np.asarray(pred, float)[:, None] - np.asarray(gt, float)[None], axis=-1)
    r, c = linear_sum_assignment(cost)
    return r, c, cost


# --------------------------------------------------------------------------------------
# Table 1 metrics
# --------------------------------------------------------------------------------------


def per_joint_error(pred: np.ndarray, gt: np.ndarray, height: float | np.ndarray) -> np.ndarray:
    """Per-joint position error in character heights.

    Args:
        pred, gt: (..., J, 3) corresponding joints.
        height: scalar or (...,) GT character height.
    Returns:
        (..., J).
    """
    err = np.linalg.norm(np.asarray(pred, float) - np.asarray(gt, float), axis=-1)
    return err / np.asarray(height, float)[..., None]


def mpjpe(pred: np.ndarray, gt: np.ndarray, height: float | np.ndarray) -> np.ndarray | float:
    """Mean per-joint position error (same topology, joints matched by index).

    Args:
        pred, gt: (..., J, 3).
        height: scalar or (...,).
    Returns:
        (...,) in character heights (a float for unbatched input).
    """
    out = per_joint_error(pred, gt, height).mean(axis=-1)
    return float(out) if np.ndim(out) == 0 else out


def far_and_mirrored(pred: np.ndarray, gt: np.ndarray, height: float, valid: np.ndarray | None = None,
                     threshold: float = 0.1) -> tuple[float, float]:
    """Share of joints placed badly, and the share placed on the mirror-image limb.

    A joint is *far* when it is more than ``threshold`` heights from its ground truth, and
    *mirrored* when it is far and nearer the ground truth of its left/right partner
    (:data:`autorig.skeleton.FLIP_PERMUTATION`) than its own: a side swap, the failure a
    randomly facing body invites. Centre joints are their own partners, so never mirrored.

    Args:
        pred, gt: (22, 3) joints in the 22-joint order; height: GT character height;
        valid: (22,) bool, joints to score (default all; a partner outside it still counts).
    Returns:
        (far share, mirrored share), both over the scored joints.
    """
    pred, gt = np.asarray(pred, float), np.asarray(gt, float)
    keep = np.ones(len(gt), bool) if valid is None else np.asarray(valid, bool)
    own = np.linalg.norm(pred - gt, axis=-1) / height
    partner = np.linalg.norm(pred - gt[list(sk.FLIP_PERMUTATION)], axis=-1) / height
    far = own > threshold
    mirrored = far & (partner < own) & (np.asarray(sk.FLIP_PERMUTATION) != np.arange(len(gt)))
    n = max(int(keep.sum()), 1)
    return float(far[keep].sum() / n), float(mirrored[keep].sum() / n)


#: The left/right pairs whose collapse onto the midline is counted (clavicles, hips, feet, hands): the
#: pairs closest together, which a summed left+right heatmap merges into one peak.
COLLAPSE_PAIRS: tuple[tuple[int, int], ...] = tuple((sk.JOINT_INDEX["Left" + n], sk.JOINT_INDEX["Right" + n])
                                                   for n in ("Shoulder", "UpLeg", "Foot", "Hand"))


def scored_pairs(gt: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Which of :data:`COLLAPSE_PAIRS` can be scored: both joints scored and apart in the truth.

    Args:
        gt: (22, 3) true joints; valid: (22,) bool, joints to score.
    Returns:
        (4,) bool.
    """
    gt = np.asarray(gt, float)
    keep = np.ones(len(gt), bool) if valid is None else np.asarray(valid, bool)
    return np.array([bool(keep[a] and keep[b] and np.linalg.norm(gt[a] - gt[b]) > 0) for a, b in COLLAPSE_PAIRS])


def collapsed_pairs(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None,
                    ratio: float = 0.5) -> np.ndarray:
    """Which of :data:`COLLAPSE_PAIRS` the prediction collapses: its two joints closer than ``ratio``
    times their true distance.

    Args:
        pred, gt: (22, 3) joints in the 22-joint order.
        valid: (22,) bool, joints to score (a pair counts only when both of its joints are scored).
    Returns:
        (4,) bool, False for pairs not scored.
    """
    pred, gt = np.asarray(pred, float), np.asarray(gt, float)
    out = np.zeros(len(COLLAPSE_PAIRS), bool)
    for i, ((a, b), scored) in enumerate(zip(COLLAPSE_PAIRS, scored_pairs(gt, valid))):
        if scored:
            out[i] = np.linalg.norm(pred[a] - pred[b]) < ratio * np.linalg.norm(gt[a] - gt[b])
    return out


def matched_mpjpe(pred: np.ndarray, gt: np.ndarray, height: float) -> float:
    """MPJPE for skeletons of different topology: mean distance over the Hungarian pairs.

    Args:
        pred: (N, 3); gt: (M, 3).
    """
    r, c, cost = hungarian_match(pred, gt)
    return float(cost[r, c].mean() / height)


def sample_bone_points(joints: np.ndarray, parents, n: int = 300, allocation: str = "length") -> np.ndarray:
    """Exactly ``n`` points along a skeleton's bones (see the module docstring).

    Args:
        joints: (J, 3); parents: (J,).
        n: number of points.
        allocation: ``"length"`` (points per bone proportional to bone length) or
            ``"per_bone"`` (equal count per bone, remainder to the longest bones).
    Returns:
        (n, 3) points. Deterministic; invariant to reversing any bone.
    """
    seg = bone_segments(joints, parents)
    if len(seg) == 0:
        return np.repeat(np.asarray(joints, float)[:1], n, axis=0)
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=-1)
    if allocation == "length":
        share = lengths / lengths.sum() if lengths.sum() > 0 else np.full(len(seg), 1.0 / len(seg))
    elif allocation == "per_bone":
        share = np.full(len(seg), 1.0 / len(seg))
    else:
        raise ValueError(f"unknown allocation {allocation!r}")
    exact = share * n
    counts = np.floor(exact).astype(np.int64)
    # Largest remainder, ties to the longer bone, then to the lower index: deterministic.
    rest = n - counts.sum()
    order = np.lexsort((np.arange(len(seg)), -lengths, -(exact - counts)))
    counts[order[:rest]] += 1
    pts = []
    for (a, b), m in zip(seg, counts):
        if m:
            t = (np.arange(m) + 0.5) / m
            pts.append(a[None] + t[:, None] * (b - a)[None])
    return np.concatenate(pts, axis=0)


def s_emd(
    pred_joints: np.ndarray,
    gt_joints: np.ndarray,
    height: float,
    pred_parents=sk.PARENTS,
    gt_parents=sk.PARENTS,
    n: int = 300,
    allocation: str = "length",
) -> float:
    """Skeletal Earth Mover's Distance in character heights.

    Args:
        pred_joints: (N, 3); gt_joints: (M, 3); parents default to the 22-joint skeleton.
        n: points per skeleton (300 in the paper).
    Returns:
        mean distance of the optimal bijection between the two n-point samples.
    """
    p = sample_bone_points(pred_joints, pred_parents, n, allocation)
    g = sample_bone_points(gt_joints, gt_parents, n, allocation)
    cost = np.linalg.norm(p[:, None] - g[None], axis=-1)
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].mean() / height)


def _perpendicular_dirs(v: np.ndarray, k: int) -> np.ndarray:
    """(k, 3) unit directions evenly spaced on the circle perpendicular to v."""
    v = v / np.linalg.norm(v)
    helper = np.eye(3)[np.argmin(np.abs(v))]
    e1 = np.cross(v, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(v, e1)
    ang = 2 * np.pi * np.arange(k) / k
    return np.cos(ang)[:, None] * e1[None] + np.sin(ang)[:, None] * e2[None]


def local_shape_diameter(
    verts: np.ndarray, faces: np.ndarray, joints: np.ndarray, parents=sk.PARENTS, rays_per_bone: int = 14
) -> np.ndarray:
    """RigNet's per-joint tolerance ("local shape diameter"; a mean ray length, see the module docstring).

    Args:
        verts: (V, 3); faces: (F, 3) the mesh the joints live in (the posed GT mesh).
        joints: (J, 3) GT joints; parents: (J,).
        rays_per_bone: rays per incident bone (14).
    Returns:
        (J,) tolerance per joint, in the units of ``verts`` (not divided by height).
    """
    import trimesh
    from trimesh.ray.ray_triangle import RayMeshIntersector

    joints = np.asarray(joints, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.int64)
    mesh = trimesh.Trimesh(np.asarray(verts, float), np.asarray(faces, np.int64), process=False)
    origins, dirs, owner = [], [], []
    for j in range(len(joints)):
        incident = [c for c in range(len(joints)) if parents[c] == j]
        if parents[j] >= 0:
            incident.append(int(parents[j]))
        for other in incident:
            v = joints[other] - joints[j]
            if np.linalg.norm(v) < 1e-12:
                continue
            d = _perpendicular_dirs(v, rays_per_bone)
            dirs.append(d)
            origins.append(np.repeat(joints[j][None], len(d), axis=0))
            owner.append(np.full(len(d), j))
    out = np.full(len(joints), np.nan)
    if dirs:
        origins_a = np.concatenate(origins)
        dirs_a = np.concatenate(dirs)
        owner_a = np.concatenate(owner)
        loc, ray_idx, _ = RayMeshIntersector(mesh).intersects_location(origins_a, dirs_a, multiple_hits=True)
        nearest = np.full(len(dirs_a), np.inf)
        if len(ray_idx):
            dist = np.linalg.norm(loc - origins_a[ray_idx], axis=-1)
            np.minimum.at(nearest, ray_idx, dist)
        hit = np.isfinite(nearest)
        for j in range(len(joints)):
            m = hit & (owner_a == j)
            if m.any():
                out[j] = nearest[m].mean()
    missing = ~np.isfinite(out)
    if missing.any():
        closest, dist, _ = trimesh.proximity.closest_point(mesh, joints[missing])
        out[missing] = dist
    return out


def joint_iou_pr(
    pred: np.ndarray, gt: np.ndarray, tolerance: np.ndarray, same_topology: bool | None = None
) -> dict[str, float]:
    """Joint IoU, precision and recall within per-GT-joint tolerances.

    Args:
        pred: (N, 3); gt: (M, 3); tolerance: (M,) per GT joint, same units.
        same_topology: match by index (requires N == M); default: True when N == M.
    Returns:
        ``{"iou", "precision", "recall"}`` as fractions in [0, 1].
    """
    pred = np.asarray(pred, float)
    gt = np.asarray(gt, float)
    tol = np.asarray(tolerance, float)
    if same_topology is None:
        same_topology = len(pred) == len(gt)
    cost = np.linalg.norm(pred[:, None] - gt[None], axis=-1)
    if same_topology:
        if len(pred) != len(gt):
            raise ValueError("same_topology needs equal joint counts")
        r = c = np.arange(len(gt))
    else:
        r, c = linear_sum_assignment(cost)
    matched = int(np.sum(cost[r, c] < tol[c]))
    iou = 2.0 * matched / (len(pred) + len(gt))
    nearest_gt = np.argmin(cost, axis=1)
    precision = float(np.mean(cost[np.arange(len(pred)), nearest_gt] < tol[nearest_gt]))
    nearest_pred = np.argmin(cost, axis=0)
    recall = float(np.mean(cost[nearest_pred, np.arange(len(gt))] < tol))
    return {"iou": iou, "precision": precision, "recall": recall}


# --------------------------------------------------------------------------------------
# RigNet's Chamfer metrics
# --------------------------------------------------------------------------------------


def cd_j2j(pred: np.ndarray, gt: np.ndarray, height: float) -> float:
    """Symmetric joint-to-joint Chamfer distance. pred: (N, 3); gt: (M, 3)."""
    d = np.linalg.norm(np.asarray(pred, float)[:, None] - np.asarray(gt, float)[None], axis=-1)
    return float(0.5 * (d.min(axis=1).mean() + d.min(axis=0).mean()) / height)


def cd_j2b(pred: np.ndarray, gt: np.ndarray, height: float, pred_parents=sk.PARENTS, gt_parents=sk.PARENTS) -> float:
    """Symmetric joint-to-bone Chamfer distance: each skeleton's joints to the other's bones."""
    pb = bone_segments(pred, pred_parents)
    gb = bone_segments(gt, gt_parents)
    a = point_segment_distance(pred, gb).min(axis=1).mean()
    b = point_segment_distance(gt, pb).min(axis=1).mean()
    return float(0.5 * (a + b) / height)


def cd_b2b(pred: np.ndarray, gt: np.ndarray, height: float, pred_parents=sk.PARENTS, gt_parents=sk.PARENTS) -> float:
    """Symmetric bone-to-bone Chamfer distance (exact segment-segment distances)."""
    d = segment_segment_distance(bone_segments(pred, pred_parents), bone_segments(gt, gt_parents))
    return float(0.5 * (d.min(axis=1).mean() + d.min(axis=0).mean()) / height)


# --------------------------------------------------------------------------------------
# Skinning and deformation
# --------------------------------------------------------------------------------------


def skinning_metrics(pred_w: np.ndarray, gt_w: np.ndarray, threshold: float = 1e-4) -> dict[str, float]:
    """RigNet's skinning precision, recall and L1.

    Args:
        pred_w, gt_w: (V, J) weights over the same joints (rows sum to 1).
        threshold: weight above which a joint influences a vertex.
    Returns:
        ``{"skin_precision", "skin_recall", "skin_l1"}``; precision/recall in [0, 1].
    """
    pred_w = np.asarray(pred_w, float)
    gt_w = np.asarray(gt_w, float)
    if pred_w.shape != gt_w.shape:
        raise ValueError(f"weight shapes differ: {pred_w.shape} vs {gt_w.shape}")
    p = pred_w > threshold
    g = gt_w > threshold
    inter = np.sum(p & g, axis=1)
    prec = inter / np.maximum(p.sum(axis=1), 1)
    rec = inter / np.maximum(g.sum(axis=1), 1)
    return {
        "skin_precision": float(prec.mean()),
        "skin_recall": float(rec.mean()),
        "skin_l1": float(np.abs(pred_w - gt_w).sum(axis=1).mean()),
    }


def _lbs_numpy(verts: np.ndarray, weights: np.ndarray, matrices: np.ndarray) -> np.ndarray:
    from autorig.geometry.kinematics import lbs

    return np.asarray(lbs(np.asarray(verts, np.float64), np.asarray(weights, np.float64), np.asarray(matrices, np.float64)))


def pose_rig(
    bind_verts: np.ndarray,
    weights: np.ndarray,
    bind_joints: np.ndarray,
    global_rot: np.ndarray,
    root_pos: np.ndarray,
    parents=sk.PARENTS,
) -> np.ndarray:
    """Drive a rig with global joint rotations by LBS.

    Args:
        bind_verts: (V, 3) T-pose mesh; weights: (V, J); bind_joints: (J, 3).
        global_rot: (F, J, 3, 3) bind -> posed rotations; root_pos: (F, 3).
    Returns:
        (F, V, 3) posed meshes.
    """
    from autorig.geometry.kinematics import lbs_matrices, posed_joints_from_rotations

    par = np.asarray(parents, dtype=np.int64)
    R = np.asarray(global_rot, np.float64)
    b = np.broadcast_to(np.asarray(bind_joints, np.float64), R.shape[:-2] + (3,)).copy()
    pos = posed_joints_from_rotations(R, b, par, np.asarray(root_pos, np.float64))
    M = lbs_matrices(R, pos, b)
    V = np.broadcast_to(np.asarray(bind_verts, np.float64), R.shape[:-3] + np.shape(bind_verts)).copy()
    W = np.broadcast_to(np.asarray(weights, np.float64), R.shape[:-3] + np.shape(weights)).copy()
    return _lbs_numpy(V, W, M)


def skinning_deformation_distance(
    bind_verts: np.ndarray,
    pred_w: np.ndarray,
    gt_w: np.ndarray,
    bind_joints: np.ndarray,
    global_rot: np.ndarray,
    height: float,
    parents=sk.PARENTS,
) -> dict[str, float]:
    """RigNet's deformation error: GT skeleton and poses, predicted vs GT weights.

    Args:
        bind_verts: (V, 3) GT T-pose mesh; pred_w, gt_w: (V, J); bind_joints: (J, 3) GT.
        global_rot: (F, J, 3, 3) poses to apply.
    Returns:
        ``{"skin_dist_avg", "skin_dist_max"}`` in character heights.
    """
    root = np.repeat(np.asarray(bind_joints, float)[None, 0], len(global_rot), axis=0)
    a = pose_rig(bind_verts, pred_w, bind_joints, global_rot, root, parents)
    b = pose_rig(bind_verts, gt_w, bind_joints, global_rot, root, parents)
    d = np.linalg.norm(a - b, axis=-1)
    return {"skin_dist_avg": float(d.mean() / height), "skin_dist_max": float(d.max() / height)}


def unposed_error(
    pred_verts: np.ndarray, gt_verts: np.ndarray, pred_root: np.ndarray, gt_root: np.ndarray, height: float
) -> float:
    """Mean vertex distance between two T-pose meshes after root alignment.

    Args:
        pred_verts, gt_verts: (V, 3) same vertex order; pred_root, gt_root: (3,) root joints.
    """
    d = (np.asarray(pred_verts, float) - np.asarray(pred_root, float)) - (
        np.asarray(gt_verts, float) - np.asarray(gt_root, float)
    )
    return float(np.linalg.norm(d, axis=-1).mean() / height)


def repose_error(
    pred_bind_verts: np.ndarray,
    pred_weights: np.ndarray,
    pred_bind_joints: np.ndarray,
    gt_bind_verts: np.ndarray,
    gt_weights: np.ndarray,
    gt_bind_joints: np.ndarray,
    global_rot: np.ndarray,
    height: float,
    parents=sk.PARENTS,
) -> float:
    """Re-pose both rigs with the same clip and compare the meshes.

    Args:
        pred_*: our rig (T-pose mesh (V, 3), weights (V, 22), bind joints (22, 3));
        gt_*: the GT rig, same vertex order.
        global_rot: (F, 22, 3, 3) the clip's global rotations.
    Returns:
        mean vertex distance over frames and vertices, in character heights. Both rigs'
        roots are placed at the origin in every frame, so global translation does not count.
    """
    root = np.zeros((len(global_rot), 3))
    a = pose_rig(pred_bind_verts, pred_weights, pred_bind_joints, global_rot, root, parents)
    b = pose_rig(gt_bind_verts, gt_weights, gt_bind_joints, global_rot, root, parents)
    return float(np.linalg.norm(a - b, axis=-1).mean() / height)
