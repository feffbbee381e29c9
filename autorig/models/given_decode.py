"""Decoding the joints a user did not give, consistently with the ones they did.

``autorig rig --joints`` and the viewer's re-rig fix some joints by hand. Those are kept
exactly; the rest come from JointNet's heatmaps, but chosen *given* the fixed ones, by the
same building blocks as the skeleton decoder (:mod:`autorig.models.joint_decode`): the
strongest peaks of each heatmap as candidates, the bone-length prior between neighbours, the
height prior, no two chains of a limb pair on the same peaks, and the cost of two chains that
swap sides part-way (``w_cross``). So a given knee decides which peaks
make that leg (and the other leg keeps off them), a given groin (the hips) is where both
legs hang from, and a given left limb names the sides of the others (the facing it
implies).

Only the parts a given joint touches are decoded again: the spine when a spine joint is
given, a limb pair when one of its joints or its anchor (Spine2 for the arms, Hips for the
legs) is given or moved. The automatic skeleton's own positions are candidates too, and
win ties, so joints far from any given one stay where the automatic decode put them.
"""
from __future__ import annotations

import itertools

import numpy as np

from autorig.skeleton import FLIP_PERMUTATION, JOINT_INDEX, NUM_JOINTS

_SPINE = tuple(JOINT_INDEX[n] for n in ("Hips", "Spine", "Spine1", "Spine2", "Neck", "Head"))
_PAIRS = {part: (tuple(JOINT_INDEX["Left" + n] for n in names), tuple(JOINT_INDEX["Right" + n] for n in names),
                 JOINT_INDEX[anchor])
          for part, names, anchor in (("Arm", ("Shoulder", "Arm", "ForeArm", "Hand"), "Spine2"),
                                      ("Leg", ("UpLeg", "Leg", "Foot", "ToeBase"), "Hips"))}
#: the candidate of the automatic skeleton beats an equally scored peak by this much
_KEEP_BONUS = 1e-3


def given_mask(given: np.ndarray) -> np.ndarray:
    """(22,) bool: which rows of a (22, 3) array with NaN rows for free joints are given."""
    return np.all(np.isfinite(np.asarray(given, dtype=np.float64)), axis=-1)


def labelled_with_given(automatic: np.ndarray, given: np.ndarray) -> np.ndarray:
    """The skeleton with given joints for a labelled-sides network (``decode.canonical``).

    Every heatmap of such a network is one joint of one side with a peak of its own, so the
    automatic skeleton already is each joint's best place and nothing needs decoding again:
    the given joints replace their rows. A limb pair whose given joints lie nearer the other
    side's automatic chain than their own has its two chains exchanged first, so a given left
    knee on what the network called the right leg names that leg left (the user names the sides).

    Args:
        automatic: (22, 3) the skeleton decoded without given joints.
        given: (22, 3) positions of the given joints, NaN rows for the others.
    Returns:
        (22, 3) float64; ``out[g] == given[g]`` for every given row.
    """
    auto = np.asarray(automatic, dtype=np.float64)
    given = np.asarray(given, dtype=np.float64)
    g = given_mask(given)
    out = auto.copy()
    for left, right, _ in _PAIRS.values():
        rows = [i for i in left + right if g[i]]
        if not rows:
            continue
        own = sum(np.linalg.norm(given[i] - auto[i]) for i in rows)
        other = sum(np.linalg.norm(given[i] - auto[FLIP_PERMUTATION[i]]) for i in rows)
        if other < own:
            out[list(left + right)] = auto[list(right + left)]
    out[g] = given[g]
    return out


def decode_with_given(logits, sdf, origin, voxel_size: float, resolution: int, cfg: dict | None,
                      automatic: np.ndarray, given: np.ndarray) -> np.ndarray:
    """The skeleton with the given joints kept exactly and the others chosen around them.

    Args:
        logits: (1, 22, r, r, r) JointNet's last-stack logits for one mesh (tensor).
        sdf: (1, R, R, R) its input SDF (tensor, network units).
        origin: (3,), voxel_size, resolution: the input grid's GridSpec (R = resolution).
        cfg: the network's ``decode`` section (the prior, ``k``, the weights, centring).
        automatic: (22, 3) the skeleton decoded without given joints (network frame).
        given: (22, 3) network-frame positions of the given joints, NaN rows for the others.
    Returns:
        (22, 3) float64 joints, network frame; ``out[g] == given[g]`` for every given row.
    """
    import torch
    import torch.nn.functional as F

    from autorig.models.joint_decode import (CENTRE_JOINTS, PAD, _crossing, centre_joint_indices, centre_joints,
                                             decode_params, heatmap_peaks, height_cost_of, refine_peaks)
    from autorig.models.jointnet import heatmap_spec, occupancy_mask

    cfg = dict(cfg or {})
    given = np.asarray(given, dtype=np.float64).reshape(NUM_JOINTS, 3)
    auto = np.asarray(automatic, dtype=np.float64).reshape(NUM_JOINTS, 3)
    fixed = given_mask(given)
    if fixed.all() or not fixed.any():
        return np.where(fixed[:, None], given, auto)
    vs_t = torch.as_tensor([float(voxel_size)], dtype=sdf.dtype, device=sdf.device)
    mask = occupancy_mask(sdf, vs_t, float(cfg.get("margin_voxels", 1.0)))[0].cpu().numpy()
    logp = F.logsigmoid(logits.float())[0].cpu().numpy()
    prm = decode_params({k: v for k, v in cfg.items() if k not in ("method", "margin_voxels")})
    hs = heatmap_spec(np.asarray(origin, dtype=np.float64), float(voxel_size), int(resolution))
    q = float(hs.voxel_size)
    r = logp.shape[-1]
    pk, sc = heatmap_peaks(logp, mask, prm.k)
    # sub-voxel peaks, as the decoder reports them
    peaks = np.stack([np.asarray(hs.grid_to_world(refine_peaks(logp[[j] * prm.k], pk[j])))
                      for j in range(NUM_JOINTS)])                                   # (22, k, 3)

    # the height prior's frame, as the decoder takes it: the occupied heatmap voxels' lowest and highest
    y_range = (0.0, 1.0)
    if prm.w_height and np.asarray(prm.height_cost).size and mask.any():
        ys = np.nonzero(mask.any((0, 2)))[0]
        yc = hs.axis_centres()[1]
        y_range = (float(yc[ys.min()] - q / 2), float(yc[ys.max()] + q / 2))

    def logp_at(j: int, x: np.ndarray) -> np.ndarray:
        g = np.clip(np.rint(np.asarray(hs.world_to_grid(x.reshape(-1, 3)))).astype(np.int64), 0, r - 1)
        return logp[j][g[:, 0], g[:, 1], g[:, 2]]

    def candidates(j: int) -> tuple[np.ndarray, np.ndarray]:
        """(C, 3) candidates of joint j and their unary (C,): its own and its mirror's peaks
        (the sides are what a small network confuses) and the automatic positions of both."""
        if fixed[j]:
            return given[j][None], np.zeros(1)
        js = sorted({j, FLIP_PERMUTATION[j]})
        pts = np.concatenate([peaks[i][sc[i] > PAD] for i in js] + [auto[js]])
        keep = []
        for i, p in enumerate(pts):   # each place once
            if all(np.linalg.norm(p - pts[k]) > 0.5 * q for k in keep):
                keep.append(i)
        pts = pts[keep]
        un = np.max(np.stack([logp_at(i, pts) for i in js]), axis=0) - height_cost_of(prm, j, pts, y_range)
        # the automatic skeleton's own place is as good as the best peak, plus a tie-breaker
        is_auto = np.linalg.norm(pts - auto[j], axis=-1) < 1e-9
        un = np.where(is_auto, un.max() + _KEEP_BONUS, un)
        return pts, un

    out = np.where(fixed[:, None], given, auto)
    torso = float(np.linalg.norm(out[JOINT_INDEX["Neck"]] - out[JOINT_INDEX["Hips"]]))

    # The spine: the best chain through the given spine joints.
    if fixed[list(_SPINE)].any():
        cands = [candidates(j) for j in _SPINE]
        combo = _best_chains(None, cands, _SPINE, torso, prm, q, keep=1)[0][0]
        for i, j in enumerate(_SPINE):
            out[j] = cands[i][0][combo[i]]
        torso = float(np.linalg.norm(out[JOINT_INDEX["Neck"]] - out[JOINT_INDEX["Hips"]]))
    up = out[JOINT_INDEX["Neck"]] - out[JOINT_INDEX["Hips"]]
    up = up / max(float(np.linalg.norm(up)), 1e-9)

    # The limb pairs touched by a given joint or a moved anchor, left and right chosen together.
    labelled, unlabelled = {}, {}
    for part, (left, right, anchor) in _PAIRS.items():
        touched = fixed[list(left + right)].any()
        moved = np.linalg.norm(out[anchor] - auto[anchor]) > 1e-9
        if not (touched or moved):
            unlabelled[part] = (auto[list(left)], auto[list(right)], False)
            continue
        cl = [candidates(j) for j in left]
        cr = [candidates(j) for j in right]
        ca, sa = _best_chains(out[anchor], cl, left, torso, prm, q, keep=prm.limb_keep)
        cb, sb = _best_chains(out[anchor], cr, right, torso, prm, q, keep=prm.limb_keep)
        pa = np.stack([np.stack([cl[i][0][c[i]] for i in range(len(left))]) for c in ca])   # (Ma, 4, 3)
        pb = np.stack([np.stack([cr[i][0][c[i]] for i in range(len(right))]) for c in cb])
        dist = np.linalg.norm(pa[:, None, :, None] - pb[None, :, None, :], axis=-1)          # (Ma, Mb, 4, 4)
        clash = (dist < prm.overlap_voxels * q).sum((-1, -2))
        tot = sa[:, None] + sb[None, :] - prm.w_overlap * clash
        if prm.w_cross and part in prm.cross_parts.split(","):
            # chains that swap sides part-way (a hip on the right, its knee on the left) cost as in the decoder
            cross = _crossing(np.concatenate([pa, pb]), up)[: len(pa), len(pa):]
            tot = tot - prm.w_cross * cross / max(torso, 1e-9)
        a, b = np.unravel_index(int(np.argmax(tot)), tot.shape)
        (labelled if touched else unlabelled)[part] = (pa[a], pb[b], True)

    # A limb pair with a given joint knows its sides, and so the facing: name the others by it.
    forward = np.zeros(3)
    for lc, rc, _ in labelled.values():
        forward += _forward(lc, rc, up)
    for part, (lc, rc, redecoded) in unlabelled.items():
        if np.linalg.norm(forward) > 1e-9:
            swap = float(np.dot(_forward(lc, rc, up), forward)) < 0
        else:
            # no facing from the given joints: keep the automatic naming
            left, right, _ = _PAIRS[part]
            keep = np.linalg.norm(lc - auto[list(left)]) + np.linalg.norm(rc - auto[list(right)])
            swap = np.linalg.norm(lc - auto[list(right)]) + np.linalg.norm(rc - auto[list(left)]) < keep
        unlabelled[part] = (rc, lc, redecoded) if swap else (lc, rc, redecoded)
    for part, (lc, rc, _) in {**unlabelled, **labelled}.items():
        left, right, _ = _PAIRS[part]
        out[list(left)], out[list(right)] = lc, rc

    # Newly chosen limb joints to the middle of their limb, as the decoder centres its own.
    new = ~fixed & (np.linalg.norm(out - auto, axis=-1) > 1e-9)
    centre_voxels = float(cfg.get("centre_voxels", 0.0))
    if centre_voxels > 0 and new.any():
        which = [j for j in centre_joint_indices(cfg.get("centre_joints", CENTRE_JOINTS)) if new[j]]
        if which:
            out = centre_joints(out[None], sdf, np.asarray(origin, dtype=np.float64)[None],
                                np.array([float(voxel_size)]), which, centre_voxels,
                                float(cfg.get("centre_lam", 0.3)))[0]
    out[fixed] = given[fixed]
    return out


def _forward(left_chain: np.ndarray, right_chain: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The facing two named chains imply, read at their second joint (upper arm, knee) as the
    decoder reads sides: forward = lateral (right to left) x up."""
    lateral = left_chain[1] - right_chain[1]
    return np.cross(lateral / max(float(np.linalg.norm(lateral)), 1e-9), up)


def _best_chains(anchor, cands, joints, torso, prm, q, keep: int) -> tuple[np.ndarray, np.ndarray]:
    """Every choice of one candidate per chain position, scored by unaries less bone costs.

    Args:
        anchor: (3,) the joint the chain hangs from, or None for a chain from the root.
        cands: per position, ``(points (C_i, 3), unary (C_i,))``.
        joints: joint index per position (the bone-length prior of the bone into it).
    Returns:
        combos (M, n) candidate indices and scores (M,), best first, M <= keep.
    """
    from autorig.models.joint_decode import _pair_cost

    n = len(cands)
    combos = np.array(list(itertools.product(*[range(len(c[0])) for c in cands])), dtype=np.int64)
    tot = np.zeros(len(combos))
    for i in range(n):
        pts, un = cands[i]
        tot += un[combos[:, i]]
        if i == 0:
            if anchor is not None:
                tot -= _pair_cost(np.asarray(anchor)[None], pts, joints[0], torso, prm, q)[0][combos[:, 0]]
        else:
            c = _pair_cost(cands[i - 1][0], pts, joints[i], torso, prm, q)
            tot -= c[combos[:, i - 1], combos[:, i]]
    order = np.argsort(-tot, kind="stable")[:keep]
    return combos[order], tot[order]
