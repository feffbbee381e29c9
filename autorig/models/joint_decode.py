"""Skeleton-aware decoding of JointNet heatmaps.

Why: taking each heatmap's argmax on its own puts a joint on the wrong body part
whenever its heatmap also fires on a similar-looking part (an elbow heatmap lights
both elbows; a hand heatmap lights hand and foot in a crouch). On the builder's
validation characters the argmax of the cpu profile is 0.109 of height off on
average, while the best of each heatmap's 3 highest local maxima is 0.043 off: the
right answer is among the peaks, the argmax picks the wrong one.

So the decoder keeps the ``k`` strongest local maxima of every heatmap and picks one
per joint so that the skeleton as a whole is plausible (a pictorial-structures
choice over the kinematic tree):

- unary: the heatmap's log-probability at the peak, less (``w_height``) how rarely that
  joint sits at the peak's height between the posed mesh's lowest and highest point
  (:func:`height_prior`, measured on the training poses);
- every bone length is compared with the training characters' bone length relative
  to the torso (Hips -> Neck, whose joints the heatmaps find well), with a tolerance
  of the prior's spread plus one heatmap voxel;
- limbs are chosen as unlabelled pairs from the pooled peaks of a left heatmap and its
  right mirror, and the two limbs of a pair may not claim the same peaks;
- only then is one limb of each pair called left: by the heatmaps' own labels plus the
  facing given by the knees and toes (:func:`_facing_cue`), the forearms (``w_elbow``,
  :func:`_elbow_cue`) and, when there is one, FacingNet's facing of the whole shape
  (:mod:`autorig.models.facingnet`).

(A term for bones leaving the mesh, from the SDF along each segment, was tried and
made validation MPJPE worse: 0.065 vs 0.063 with the first release's network.)

After the choice, ``centre_voxels`` moves the limb joints and the neck to the deepest point
of their cross-section nearby (:func:`centre_joints`): the heatmaps are half the input's
resolution, and an artist's joint sits in the middle of the limb.

The spine (Hips .. Head) is chosen by dynamic programming along the chain; each limb
(4 joints, (2k)^4 combinations) is scored exhaustively given the spine, and the limb
pairs are then chosen jointly among their best few combinations. Everything is a pure
function of arrays; the priors and weights are plain numbers that travel inside the
JointNet checkpoint (``config.decode``).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from autorig.skeleton import CHILDREN, JOINT_INDEX, NUM_JOINTS, PARENTS

SPINE: tuple[int, ...] = tuple(JOINT_INDEX[n] for n in ("Hips", "Spine", "Spine1", "Spine2", "Neck", "Head"))
LIMBS: dict[str, tuple[int, ...]] = {
    side + part: tuple(JOINT_INDEX[side + n] for n in names)
    for side in ("Left", "Right")
    for part, names in (("Arm", ("Shoulder", "Arm", "ForeArm", "Hand")),
                        ("Leg", ("UpLeg", "Leg", "Foot", "ToeBase")))
}
_TORSO = (JOINT_INDEX["Hips"], JOINT_INDEX["Neck"])
#: score of a padding candidate: far below any log-probability, finite so sums stay ordered
PAD = -1e6


@dataclass
class DecodeParams:
    """Weights of the decoder's terms and the bone-length prior.

    ``log_ratio_mean/std``: (22,) per child joint, log(bone length / torso length) over
    the training characters (index 0, the root, is unused).
    """
    k: int = 4
    w_len: float = 1.0
    w_overlap: float = 5.0
    w_face: float = 10.0
    w_facenet: float = 0.0           # weight of FacingNet's facing (0: knees and toes only)
    w_side: float = 0.0              # with a facing: reward for a limb pair that keeps to its two sides
    w_out: float = 0.0               # cost of a bone by the share of it outside the volume
    w_height: float = 0.0            # cost of a peak by how rarely its joint sits at that height
    w_cross: float = 0.0             # cost of a limb pair whose chains swap sides part-way along
    w_elbow: float = 0.0             # weight of the elbow cue (forearms bend forward) in the side vote
    cross_parts: str = "Arm,Leg"     # the limbs w_cross applies to
    overlap_voxels: float = 1.5      # heatmap voxels: closer than this counts as the same peak
    limb_keep: int = 24              # best combinations per limb kept for the left/right pairing
    std_floor: float = 0.12
    log_ratio_mean: np.ndarray = field(default_factory=lambda: np.zeros(NUM_JOINTS))
    log_ratio_std: np.ndarray = field(default_factory=lambda: np.ones(NUM_JOINTS))
    #: (22, B) cost of each joint at B equal bins of normalised height in the posed mesh
    #: (:func:`height_prior`); empty: no height term
    height_cost: np.ndarray = field(default_factory=lambda: np.zeros((NUM_JOINTS, 0)))

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["log_ratio_mean"] = [float(x) for x in np.asarray(self.log_ratio_mean)]
        d["log_ratio_std"] = [float(x) for x in np.asarray(self.log_ratio_std)]
        d["height_cost"] = [[round(float(x), 4) for x in row] for row in np.asarray(self.height_cost)]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "DecodeParams":
        d = dict(d)
        for key in ("log_ratio_mean", "log_ratio_std", "height_cost"):
            if key in d:
                d[key] = np.asarray(d[key], dtype=np.float64)
        if "height_cost" in d and d["height_cost"].size == 0:
            d["height_cost"] = np.zeros((NUM_JOINTS, 0))
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})


def bone_length_prior(rest_joints) -> tuple[np.ndarray, np.ndarray]:
    """Log bone-length / torso-length statistics.

    Args:
        rest_joints: (N, 22, 3) bind-pose joints of N training characters.
    Returns:
        mean, std: (22,) per child joint (root entry 0).
    """
    J = np.asarray(rest_joints, dtype=np.float64)
    par = np.asarray(PARENTS)
    torso = np.linalg.norm(J[:, _TORSO[1]] - J[:, _TORSO[0]], axis=-1)
    L = np.linalg.norm(J[:, 1:] - J[:, par[1:]], axis=-1)
    r = np.log(np.maximum(L, 1e-6) / torso[:, None])
    mean = np.concatenate([[0.0], r.mean(0)])
    std = np.concatenate([[1.0], r.std(0)])
    return mean, std


def prior_from_shards(shards) -> dict:
    """The decoder's priors from a dataset split, as stored in a config's ``decode.prior``:
    bone lengths (bind pose) and joint heights (posed, :func:`height_prior`).

    Args:
        shards: dataset shard paths (each holds its character's ``rest_joints``, posed
            ``joints`` and ``verts``, and ``source_kind``).
    """
    from autorig.data.dataset import load_shard

    rest, posed, y_ranges, kinds = [], [], [], []
    for p in shards:
        d = load_shard(p, ["rest_joints", "joints", "verts", "source_kind"])
        rest.append(d["rest_joints"])
        posed.append(np.asarray(d["joints"], dtype=np.float64))
        y = np.asarray(d["verts"])[..., 1]
        y_ranges.append(np.stack([y.min(1), y.max(1)], 1))
        kinds += [str(d.get("source_kind", ""))] * len(d["joints"])
    mu, sd = bone_length_prior(rest)
    hc = height_prior(np.concatenate(posed), np.concatenate(y_ranges), kinds)
    return {"log_ratio_mean": [round(float(x), 6) for x in mu],
            "log_ratio_std": [round(float(x), 6) for x in sd],
            "height_cost": [[round(float(x), 4) for x in row] for row in hc]}


def height_prior(posed_joints, y_range, kinds=None, bins: int = 20, eps: float = 1e-3) -> np.ndarray:
    """Cost of each joint at each normalised height of the posed mesh.

    Why: on stylised bodies the heatmaps also fire in the wrong part of the body (the hips
    and legs inside a big head, feet at the top of a helmet); the bone-length prior cannot
    see that a whole chain sits upside down, but where a joint sits between the mesh's
    lowest and highest point varies little across training poses (on cpu_real's: toes in
    the lowest tenth in 86% of them, the hips above 0.6 in 4% of anny and 1% of real poses).

    Args:
        posed_joints: (N, 22, 3) ground-truth joints of N training poses, Y up.
        y_range: (N, 2) lowest and highest Y of each posed mesh (what normalises the heights).
        kinds: (N,) labels (anny, real, ...): each kind weighs the same whatever its pose
            count; None: one kind.
        bins: equal bins of normalised height in [0, 1].
        eps: probability floor (the largest cost is about ``-log(eps)``).
    Returns:
        (22, bins) ``-log((p + eps) / (max p + eps))`` per joint (0 at its most common
        height), left and right joints pooled (the decoder names the sides later).
    """
    from autorig.skeleton import FLIP_PERMUTATION

    J = np.asarray(posed_joints, dtype=np.float64)
    lo, hi = np.asarray(y_range, dtype=np.float64).reshape(-1, 2).T
    t = (J[..., 1] - lo[:, None]) / np.maximum(hi - lo, 1e-9)[:, None]
    b = np.clip((t * bins).astype(np.int64), 0, bins - 1)
    kinds = np.zeros(len(J), dtype=np.int64) if kinds is None else np.unique(np.asarray(kinds), return_inverse=True)[1]
    p = np.zeros((NUM_JOINTS, bins))
    for k in np.unique(kinds):
        h = np.stack([np.bincount(b[kinds == k, j], minlength=bins) for j in range(NUM_JOINTS)]).astype(np.float64)
        p += h / h.sum(1, keepdims=True)
    p = p / p.sum(1, keepdims=True)
    p = 0.5 * (p + p[list(FLIP_PERMUTATION)])
    return -np.log((p + eps) / (p.max(1, keepdims=True) + eps))


def height_cost_of(prm: "DecodeParams", joint: int, world: np.ndarray, y_range: tuple[float, float]) -> np.ndarray:
    """``w_height`` times the height prior of ``joint`` at world points (..., 3) -> (...,)."""
    tab = np.asarray(prm.height_cost)
    if not prm.w_height or tab.size == 0:
        return np.zeros(world.shape[:-1])
    lo, hi = y_range
    t = (world[..., 1] - lo) / max(hi - lo, 1e-9)
    b = np.clip((t * tab.shape[1]).astype(np.int64), 0, tab.shape[1] - 1)
    return prm.w_height * tab[joint][b]


def heatmap_peaks(logp: np.ndarray, mask: np.ndarray | None, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` highest local maxima (3^3 neighbourhood, not flat) of each heatmap.

    Args:
        logp: (J, r, r, r) log-probabilities.
        mask: (r, r, r) bool, voxels allowed to hold a joint (None: all). A heatmap
            with fewer than ``k`` allowed maxima repeats its best one with score ``PAD``
            (never chosen over a real peak).
    Returns:
        idx: (J, k, 3) int heatmap indices; score: (J, k) log-probabilities.
    """
    from scipy.ndimage import maximum_filter, minimum_filter

    J, r = logp.shape[0], logp.shape[-1]
    idx = np.zeros((J, k, 3), dtype=np.int64)
    score = np.zeros((J, k))
    for j in range(J):
        a = logp[j]
        # a flat neighbourhood (a saturated background) is not a peak
        is_max = (a >= maximum_filter(a, size=3, mode="nearest")) & (a > minimum_filter(a, size=3, mode="nearest"))
        if mask is not None and mask.any():
            is_max &= mask
        flat = np.flatnonzero(is_max)
        if flat.size == 0:
            flat = np.array([int(np.argmax(a))])
        order = flat[np.argsort(-a.reshape(-1)[flat])][:k]
        n = order.size
        order = np.concatenate([order, np.repeat(order[:1], k - n)])
        idx[j] = np.stack(np.unravel_index(order, a.shape), -1)
        score[j] = a.reshape(-1)[order]
        score[j, n:] = PAD
    return idx, score


def refine_peaks(logp: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Sub-voxel refinement: per axis, a parabola through the peak and its two
    neighbours (offset clamped to +-0.5; none on a face of the grid).

    Args:
        logp: (J, r, r, r); idx: (J, 3) int peak per joint.
    Returns:
        (J, 3) float heatmap indices.
    """
    J, r = logp.shape[0], logp.shape[-1]
    out = idx.astype(np.float64).copy()
    jj = np.arange(J)
    f0 = logp[jj, idx[:, 0], idx[:, 1], idx[:, 2]]
    for a in range(3):
        lo, hi = idx.copy(), idx.copy()
        lo[:, a] = np.clip(idx[:, a] - 1, 0, r - 1)
        hi[:, a] = np.clip(idx[:, a] + 1, 0, r - 1)
        fl = logp[jj, lo[:, 0], lo[:, 1], lo[:, 2]]
        fh = logp[jj, hi[:, 0], hi[:, 1], hi[:, 2]]
        curv = fl - 2 * f0 + fh
        ok = (idx[:, a] > 0) & (idx[:, a] < r - 1) & (curv < -1e-8)
        off = np.where(ok, 0.5 * (fl - fh) / np.where(ok, curv, -1.0), 0.0)
        out[:, a] += np.clip(off, -0.5, 0.5)
    return out


def _pair_cost(P: np.ndarray, C: np.ndarray, child: int, torso: float, prm: DecodeParams,
               quantum: float, outside=None) -> np.ndarray:
    """Bone cost between every parent candidate and every child candidate.

    The length term is a Gaussian around the prior length whose width is the prior's
    relative spread plus one heatmap voxel (``quantum``): peaks sit on voxel centres,
    so a short bone (foot -> toe is ~1.5 heatmap voxels) can measure anything from 0
    to twice its length, and a purely relative (log) width would punish that without
    bound.

    With ``outside`` (a function of (N, 3) world points -> (N,) bool) and ``prm.w_out``, a
    bone also costs ``w_out`` times the share of 5 points along it that lie outside the
    volume: a chain from the hips to an outstretched arm, or across a gap between two
    limbs, leaves the mesh.

    Args:
        P: (Kp, 3), C: (Kc, 3) world positions; quantum: heatmap voxel size.
    Returns:
        (Kp, Kc) cost (>= 0) of the bone.
    """
    d = C[None] - P[:, None]                               # (Kp, Kc, 3)
    L = np.linalg.norm(d, axis=-1)
    expect = max(torso, 1e-6) * float(np.exp(prm.log_ratio_mean[child]))
    width = max(float(prm.log_ratio_std[child]), prm.std_floor) * expect + quantum
    z = (L - expect) / width
    cost = prm.w_len * 0.5 * z * z
    if prm.w_out and outside is not None:
        ts = np.linspace(0.1, 0.9, 5)
        pts = P[:, None, None] + ts[None, None, :, None] * d[:, :, None]      # (Kp, Kc, 5, 3)
        cost = cost + prm.w_out * outside(pts.reshape(-1, 3)).reshape(pts.shape[:-1]).mean(-1)
    return cost


def _spine(cand, score, torso, prm, q, outside=None):
    """Viterbi along Hips -> Head. Returns the chosen candidate per spine joint."""
    K = cand.shape[1]
    best = score[SPINE[0]].copy()
    back = []
    for a, b in zip(SPINE[:-1], SPINE[1:]):
        tot = best[:, None] - _pair_cost(cand[a], cand[b], b, torso, prm, q, outside) + score[b][None]
        back.append(tot.argmax(0))
        best = tot.max(0)
    ch = [int(best.argmax())]
    for bk in reversed(back):
        ch.append(int(bk[ch[-1]]))
    ch = ch[::-1]
    assert len(ch) == len(SPINE) and max(ch) < K
    return dict(zip(SPINE, ch))


def _limb_chains(anchor_pos, cand, unary, child, torso, prm, q, outside=None):
    """Every choice of one candidate per chain position, scored; the best ``limb_keep``.

    Args:
        anchor_pos: (3,) the joint the limb hangs from; cand: (n, C, 3) candidates per
        chain position; unary: (n, C); child: joint index per position (for the prior).
    Returns:
        combos (M, n) candidate indices, scores (M,), best first.
    """
    n, C = unary.shape
    combos = np.array(list(itertools.product(range(C), repeat=n)))   # (C^n, n)
    tot = np.zeros(len(combos))
    for i in range(n):
        tot += unary[i][combos[:, i]]
        if i == 0:
            tot -= _pair_cost(anchor_pos[None], cand[0], child[0], torso, prm, q, outside)[0][combos[:, 0]]
        else:
            c = _pair_cost(cand[i - 1], cand[i], child[i], torso, prm, q, outside)
            tot -= c[combos[:, i - 1], combos[:, i]]
    order = np.argsort(-tot)[: prm.limb_keep]
    return combos[order], tot[order]


def _facing_cue(legs: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Which way the body faces, from two unlabelled leg chains, without knowing which is
    left: knees bend forward (knee ahead of the hip-ankle line) and toes point forward.
    On ground-truth skeletons of the training poses this agrees with the true facing in
    ~97% (knees) and ~96% (toes) of poses.

    Args:
        legs: (2, 4, 3) UpLeg, Leg, Foot, ToeBase of both legs; up: (3,) unit torso axis.
    Returns:
        (3,) cue vector perpendicular to ``up`` (length = strength of the evidence).
    """
    knee = legs[:, 1] - 0.5 * (legs[:, 0] + legs[:, 2])
    toe = legs[:, 3] - legs[:, 2]
    v = (knee + toe).sum(0)
    return v - np.dot(v, up) * up


def _elbow_cue(arms: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Which way the body faces, from two unlabelled arm chains: an elbow flexes forward, so
    the forearm leaves the line of the upper arm towards the front.

    Args:
        arms: (2, 4, 3) Shoulder, Arm, ForeArm, Hand of both arms; up: (3,) unit torso axis.
    Returns:
        (3,) cue vector perpendicular to ``up`` (0 for straight arms).
    """
    u = arms[:, 2] - arms[:, 1]
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-9)
    f = arms[:, 3] - arms[:, 2]
    v = (f - (f * u).sum(-1, keepdims=True) * u).sum(0)
    return v - np.dot(v, up) * up


def _crossing(pos: np.ndarray, up: np.ndarray) -> np.ndarray:
    """How far two chains swap sides part-way along, for every pair of candidate chains.

    The two chains of a limb pair keep one on each side of the body: along the line that
    separates them best (the principal direction, across ``up``, of their joint-to-joint
    offsets), every joint of one chain should stay on the same side of its partner. A chain
    that takes its knee, or its foot, from the other leg (hips on the right, knee on the
    left, as the heatmaps of wide-stance game characters invite) breaks that. The line's
    sign is irrelevant, so no facing is needed.

    Args:
        pos: (M, J, 3) candidate chains; up: (3,) unit torso axis.
    Returns:
        (M, M) the summed distance of the joints that lie on the minority side (0 for a
        pair that never crosses; symmetric).
    """
    up = np.asarray(up, dtype=np.float64)
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    d = pos[:, None] - pos[None, :]                                   # (M, M, J, 3) a - b
    u, v = d @ e1, d @ e2                                             # (M, M, J) in the plane across up
    # principal direction of the offsets: angle of the 2x2 scatter's main axis
    th = 0.5 * np.arctan2(2.0 * (u * v).sum(-1), (u * u).sum(-1) - (v * v).sum(-1))
    along = u * np.cos(th)[..., None] + v * np.sin(th)[..., None]
    return np.minimum(np.maximum(along, 0.0).sum(-1), np.maximum(-along, 0.0).sum(-1))


def structured_decode(logp: np.ndarray, mask: np.ndarray | None, origin, voxel_size: float,
                      resolution: int, prm: DecodeParams, facing: np.ndarray | None = None) -> np.ndarray:
    """Heatmaps of one mesh -> one skeleton (heatmap index coordinates).

    Limbs are found as unlabelled pairs first: a left heatmap and its right mirror
    both vote for the candidates of either side (a small network's errors are ~80%
    left/right swaps), two non-overlapping chains are chosen, and only then is one of
    them called left: by the heatmaps' own labels plus the facing cue (:func:`_facing_cue`).

    Args:
        logp: (22, r, r, r) heatmap log-probabilities (r = resolution / 2).
        mask: (r, r, r) bool occupied heatmap voxels, or None.
        origin (3,), voxel_size: the input grid's GridSpec.
        resolution: input-grid resolution R.
        facing: (3,) FacingNet's forward direction in the network frame, or None.
    Returns:
        (22, 3) float heatmap indices (sub-voxel refined).
    """
    from autorig.models.jointnet import heatmap_spec

    hs = heatmap_spec(np.asarray(origin, dtype=np.float64), float(voxel_size), int(resolution))
    pk, sc = heatmap_peaks(logp, mask, prm.k)
    to_world = lambda g: np.asarray(hs.grid_to_world(g.reshape(-1, 3).astype(np.float64))).reshape(g.shape)
    cand = to_world(pk)
    q = float(hs.voxel_size)
    y_range = (0.0, 1.0)
    if prm.w_height and np.asarray(prm.height_cost).size:
        occ = mask if mask is not None and mask.any() else np.ones(logp.shape[1:], dtype=bool)
        ys = np.nonzero(occ.any((0, 2)))[0]
        yc = hs.axis_centres()[1]
        y_range = (float(yc[ys.min()] - q / 2), float(yc[ys.max()] + q / 2))
        sc = np.where(sc > PAD, sc - np.stack([height_cost_of(prm, j, cand[j], y_range) for j in range(NUM_JOINTS)]),
                      sc)
    torso = float(np.linalg.norm(cand[_TORSO[1], 0] - cand[_TORSO[0], 0]))
    outside = None
    if prm.w_out and mask is not None and mask.any():
        r = mask.shape[0]

        def outside(x: np.ndarray) -> np.ndarray:
            g = np.rint(np.asarray(hs.world_to_grid(x))).astype(np.int64)
            inb = np.all((g >= 0) & (g < r), axis=-1)
            res = np.ones(len(g), dtype=bool)
            res[inb] = ~mask[g[inb, 0], g[inb, 1], g[inb, 2]]
            return res
    out = np.zeros((NUM_JOINTS, 3), dtype=np.int64)
    for j, c in _spine(cand, sc, torso, prm, q, outside).items():
        out[j] = pk[j, c]
    up = to_world(out[_TORSO[1]][None].astype(np.float64))[0] - to_world(out[_TORSO[0]][None].astype(np.float64))[0]
    up = up / max(np.linalg.norm(up), 1e-9)

    # The body's left-right axis from FacingNet's facing (its sign does not matter here): a
    # pair of limbs whose chains stay on opposite sides of the spine along their whole length
    # is preferred over one that crosses. A limb built from peaks of both sides crosses; with
    # the true facing given, such limbs kept 21% of real validation joints mirrored, 17% with
    # this term (w_side 10, the previous release's network).
    # FacingNet's facing in the torso's plane; its length (the agreement of its test-time
    # views, <= 1) is its confidence in the side vote below
    f_perp = None
    if facing is not None:
        f = np.asarray(facing, dtype=np.float64).reshape(3)
        f_perp = f - np.dot(f, up) * up
    side_axis = None
    if f_perp is not None and prm.w_side and np.linalg.norm(f_perp) > 1e-6:
        side_axis = np.cross(up, f_perp / np.linalg.norm(f_perp))

    pairs = {}
    for part, anchor in (("Arm", JOINT_INDEX["Spine2"]), ("Leg", JOINT_INDEX["Hips"])):
        left, right = LIMBS["Left" + part], LIMBS["Right" + part]
        # both sides' peaks, each voxel once (a symmetric network gives the same peaks
        # twice; duplicates would fill the best-chain list with copies of one limb)
        C = 2 * prm.k
        pool = np.zeros((len(left), C, 3), dtype=np.int64)
        valid = np.zeros((len(left), C), dtype=bool)
        for i, (jl, jr) in enumerate(zip(left, right)):
            both = np.concatenate([pk[jl][sc[jl] > PAD], pk[jr][sc[jr] > PAD]])
            u = np.unique(both, axis=0)
            pool[i, : len(u)], valid[i, : len(u)] = u, True
            pool[i, len(u):] = u[0]
        lab_l = np.stack([logp[j][tuple(pool[i].T)] for i, j in enumerate(left)])  # (4, C)
        lab_r = np.stack([logp[j][tuple(pool[i].T)] for i, j in enumerate(right)])
        pw = to_world(pool)
        unary = np.where(valid, np.maximum(lab_l, lab_r)
                         - np.stack([height_cost_of(prm, j, pw[i], y_range) for i, j in enumerate(left)]), PAD)
        apos = to_world(out[anchor][None].astype(np.float64))[0]
        combos, score = _limb_chains(apos, pw, unary, left, torso, prm, q, outside)
        pos = np.stack([pw[i][combos[:, i]] for i in range(len(left))], 1)         # (M, 4, 3)
        dist = np.linalg.norm(pos[:, None, :, None] - pos[None, :, None, :], axis=-1)
        clash = (dist < prm.overlap_voxels * q).sum((-1, -2))                      # (M, M)
        tot = score[:, None] + score[None, :] - prm.w_overlap * clash
        if side_axis is not None:
            # mean signed offset of each chain from the spine along the side axis, in torso
            # lengths, each joint's share capped so one far joint cannot carry a chain
            side = np.clip(((pos - apos) @ side_axis) / max(torso, 1e-9), -0.5, 0.5).mean(1)   # (M,)
            tot = tot + prm.w_side * np.abs(side[:, None] - side[None, :])
        if prm.w_cross and part in prm.cross_parts.split(","):
            tot = tot - prm.w_cross * _crossing(pos, up) / max(torso, 1e-9)
        a, b = np.unravel_index(int(np.argmax(tot)), tot.shape)
        rows = np.arange(len(left))
        as_left = lab_l[rows, combos[a]].sum() + lab_r[rows, combos[b]].sum()     # A left, B right
        as_right = lab_r[rows, combos[a]].sum() + lab_l[rows, combos[b]].sum()
        pairs[part] = dict(left=left, right=right, A=pool[rows, combos[a]], B=pool[rows, combos[b]],
                           pa=pos[a], pb=pos[b], net=as_left - as_right)
    cue = _facing_cue(np.stack([pairs["Leg"]["pa"], pairs["Leg"]["pb"]]), up) / max(torso, 1e-9)
    # every facing cue in one vector: knees and toes, forearms, FacingNet
    facing_vote = prm.w_face * cue
    if prm.w_elbow:
        facing_vote = facing_vote + prm.w_elbow * _elbow_cue(
            np.stack([pairs["Arm"]["pa"], pairs["Arm"]["pb"]]), up) / max(torso, 1e-9)
    if f_perp is not None:
        facing_vote = facing_vote + prm.w_facenet * f_perp
    # The side of a chain is read at its second joint: the upper arm for arms, the knee
    # for legs. The hip joints sit ~0.1 of height apart and the heatmaps place them
    # least well, so reading legs at the hips named them wrong in 19% of anny validation
    # poses (arms at the upper arm: 1%); at the knees, MPJPE 0.039 -> 0.030.
    for part, lateral_at in (("Arm", 1), ("Leg", 1)):
        p = pairs[part]
        lateral = p["pa"][lateral_at] - p["pb"][lateral_at]      # from B to A
        forward_if_a_left = np.cross(lateral / max(np.linalg.norm(lateral), 1e-9), up)
        vote = p["net"] + float(np.dot(forward_if_a_left, facing_vote))
        lo, ro = (p["A"], p["B"]) if vote >= 0 else (p["B"], p["A"])
        out[list(p["left"])] = lo
        out[list(p["right"])] = ro
    return refine_peaks(logp, out)


#: the joints :func:`centre_joints` moves by default (both sides of each limb name): on the real
#: validation characters the spine, head, hips and toes gained nothing or lost (stage elbow)
CENTRE_JOINTS = "Arm,ForeArm,Hand,Leg,Foot,Neck"


def centre_joint_indices(names: str) -> list[int]:
    """Joint indices of a comma-separated list: a skeleton name, or a limb name without its
    side (``"ForeArm"``: both forearms)."""
    out = []
    for n in (x.strip() for x in str(names).split(",") if x.strip()):
        found = [JOINT_INDEX[n]] if n in JOINT_INDEX else [JOINT_INDEX[s + n] for s in ("Left", "Right")
                                                           if s + n in JOINT_INDEX]
        if not found:
            raise ValueError(f"centre_joints: unknown joint {n!r}")
        out += found
    return sorted(set(out))


def section_normals(joints: np.ndarray) -> np.ndarray:
    """The bone direction through every joint: the bisector of the incoming and outgoing bone
    for a joint with one child, the incoming bone for a leaf or a branching joint (Spine2, Hips:
    their own child stands in for the root).

    Args:
        joints: (B, 22, 3).
    Returns:
        (B, 22, 3) unit vectors.
    """
    j = np.asarray(joints, dtype=np.float64)
    unit = lambda v: v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    out = np.zeros_like(j)
    for k in range(NUM_JOINTS):
        inc = unit(j[:, k] - j[:, PARENTS[k]]) if PARENTS[k] >= 0 else None
        if len(CHILDREN[k]) == 1:
            outg = unit(j[:, CHILDREN[k][0]] - j[:, k])
            out[:, k] = outg if inc is None else unit(inc + outg)
        else:
            out[:, k] = inc if inc is not None else unit(j[:, CHILDREN[k][0]] - j[:, k])
    return out


def centre_joints(joints, sdf, origin, voxel_size, which, radius_voxels: float, lam: float = 0.3,
                  rings: int = 4, spokes: int = 16) -> np.ndarray:
    """Move joints towards the middle of their limb: each joint in ``which`` goes to the point of
    its cross-section disc (perpendicular to :func:`section_normals`, radius ``radius_voxels``
    input voxels, sampled on ``rings`` x ``spokes`` points and its centre) whose depth inside the
    surface less ``lam`` times the shift is largest. A joint whose disc has no point inside
    stays. Depth is the trilinear SDF; with ``lam`` > 0 a move must gain ``lam`` times its length in
    depth, so a joint already mid-limb stays where the heatmaps put it.

    Args:
        joints: (B, 22, 3) network frame; sdf: (B, R, R, R) signed distances (negative inside)
            at the voxel centres of the grids ``origin`` (B, 3), ``voxel_size`` (B,).
        which: joint indices to move.
    Returns:
        (B, 22, 3) float64: the moved joints (the others unchanged); every shift is
        perpendicular to the joint's section normal and at most the disc's radius.
    """
    from autorig.geometry.voxel import GridSpec, SDFGrid

    j = np.array(joints, dtype=np.float64)
    which = list(which)
    if not which or radius_voxels <= 0:
        return j
    sdf = np.asarray(sdf.cpu() if hasattr(sdf, "cpu") else sdf, dtype=np.float64)
    origin = np.asarray(origin, dtype=np.float64).reshape(-1, 3)
    vs = np.asarray(voxel_size, dtype=np.float64).reshape(-1)
    n = section_normals(j)[:, which]                                            # (B, K, 3)
    helper = np.where(np.abs(n[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(n, e1)
    r = np.linspace(0.0, 1.0, rings + 1)[1:]
    th = np.linspace(0.0, 2 * np.pi, spokes, endpoint=False)
    cr = np.concatenate([[0.0], np.repeat(r, spokes)])                          # (P,)
    ca = np.concatenate([[0.0], np.tile(np.cos(th), rings)])
    sa = np.concatenate([[0.0], np.tile(np.sin(th), rings)])
    for b in range(len(j)):
        rad = float(radius_voxels) * vs[b]
        off = rad * cr[None, :, None] * (ca[None, :, None] * e1[b][:, None] + sa[None, :, None] * e2[b][:, None])
        pts = j[b, which][:, None] + off                                        # (K, P, 3)
        depth = -SDFGrid(sdf[b], GridSpec(origin[b], vs[b], sdf.shape[-1])).sample(pts)
        score = depth - lam * rad * cr[None, :]
        best = np.argmax(score, axis=1)
        k = np.arange(len(which))
        ok = depth[k, best] > 0
        j[b, np.asarray(which)[ok]] = pts[k[ok], best[ok]]
    return j


def decode_params(cfg: dict | None) -> DecodeParams:
    """DecodeParams from a config's ``decode`` section (``prior`` holds the bone-length
    statistics the trainer measured on its training split)."""
    cfg = dict(cfg or {})
    prior = cfg.pop("prior", None) or {}
    return DecodeParams.from_dict({**cfg, **prior})


def decode_joints(logits, sdf, origin, voxel_size, resolution: int, cfg: dict | None = None,
                  facing=None) -> np.ndarray:
    """JointNet's last-stack logits -> joints in the network frame, by the method the
    network was trained for (``cfg['method']``): ``argmax`` (independent per heatmap,
    :func:`autorig.models.jointnet.decode_heatmaps`) or ``skeleton`` (:func:`structured_decode`).

    Args:
        logits: (B, 22, r, r, r) tensor; sdf: (B, R, R, R) tensor (world units);
        origin: (B, 3) array; voxel_size: (B,) array (input grid).
        facing: (B, 3) FacingNet forward directions (:func:`autorig.models.facingnet.predict_facing`),
            or None; used by the skeleton decoder when ``cfg['w_facenet']`` or ``cfg['w_side']`` is set.
        ``cfg['centre_voxels']`` > 0 then centres ``cfg['centre_joints']`` in their limbs
        (:func:`centre_joints`, with ``cfg['centre_lam']``), whatever the method.
    Returns:
        (B, 22, 3) float64.
    """
    import torch
    import torch.nn.functional as F

    from autorig.models.jointnet import decode_heatmaps, heatmap_to_world, occupancy_mask

    cfg = cfg or {}
    origin = np.asarray(origin, dtype=np.float64).reshape(-1, 3)
    vs = np.asarray(voxel_size, dtype=np.float64).reshape(-1)
    mask = occupancy_mask(sdf, torch.as_tensor(vs, dtype=sdf.dtype, device=sdf.device),
                          float(cfg.get("margin_voxels", 1.0)))
    method = cfg.get("method", "argmax")
    if method == "argmax":
        idx = decode_heatmaps(logits, mask).cpu().numpy()
    elif method == "skeleton":
        prm = decode_params({k: v for k, v in cfg.items() if k not in ("method", "margin_voxels")})
        logp = F.logsigmoid(logits.float()).cpu().numpy()
        m = mask.cpu().numpy()
        fc = None if facing is None else np.asarray(facing.cpu() if hasattr(facing, "cpu") else facing,
                                                     dtype=np.float64).reshape(-1, 3)
        idx = np.stack([structured_decode(logp[b], m[b], origin[b], vs[b], resolution, prm,
                                          None if fc is None else fc[b])
                        for b in range(len(logp))])
    else:
        raise ValueError(f"unknown decode method {method!r} (argmax | skeleton)")
    out = heatmap_to_world(idx, origin, vs, resolution)
    if float(cfg.get("centre_voxels", 0.0)) > 0:
        out = centre_joints(out, sdf, origin, vs, centre_joint_indices(cfg.get("centre_joints", CENTRE_JOINTS)),
                            float(cfg["centre_voxels"]), float(cfg.get("centre_lam", 0.3)))
    return out
