"""Retarget motion from any skeleton onto a 22-joint T-pose bind skeleton.

The source is a skeleton in the BVH sense: joint names, parents, rest offsets
(rest frames world-aligned, so the rest pose is where all local rotations are the
identity) and per-frame local rotations plus a root position. A :class:`Motion`
from :func:`autorig.io.bvh.read_bvh` is one; a rigged character's clip on its own
22 joints is another (:func:`retarget_clip22`).

The method (rest-pose relative transfer of global rotations)
-------------------------------------------------------------
Copying Euler channels between skeletons is wrong whenever their rest poses
differ (an A-pose source drives a T-pose target's arms 45 degrees too high).
Instead every target joint copies the *world* orientation its source joint has,
corrected by how the two rest poses differ:

1. ``C`` (3x3) takes the source's world axes to ours (Y up, facing +Z, left +X).
   It is read off the source's rest pose (up = hips -> neck, left = right leg ->
   left leg) and snapped to the nearest signed axis permutation, or given.
2. A rest alignment ``A_j`` per target joint, of one of two kinds.

   *Limbs* (arms, forearms, thighs, shins, feet) align bone directions. For target
   joint ``j`` with source joint ``s``, its child ``c`` in the 22 leads to the first
   matched descendant ``d`` whose source rest position is not on top of ``s``
   (zero-length helper joints are stepped over). With ``v = b_d - b_j`` the target
   rest bone and ``u = C (r_d - r_s)`` the source rest bone, both in our frame,
   ``A_j`` is the shortest arc with ``A_j v = u`` (no twist added). This is where
   rest poses genuinely differ: an A-pose arm, splayed legs, bent elbows.

   *Torso* joints (Hips, Spine, Spine1 with the pelvis frame; Spine2, Neck, Head
   and the clavicles with the chest frame) align upright body frames,
   ``A_j = F_s F_t^T`` with columns (left, up, forward), up the world's and left
   the horizontal part of the thigh line (pelvis) or arm line (chest): a turn
   about the vertical, the identity for symmetric rigs. The assumption is that
   every rig's rest torso is upright (T- and A-pose rigs alike); the torso's bone
   directions are rig design, not pose: CMU's hip sockets sit 20 degrees in front
   of its root, its clavicle bones rise 20 degrees where Daz-style ones drop 12,
   and where a rig puts its neck joint tilts the chest-to-neck bone. Matching
   those would pitch the target's pelvis and slump or shrug its shoulders.

   Leaves (hands, toes) have no bone of their own and use their parent's ``A``,
   so their local rotation is the source's, conjugated by it. A joint whose frame
   cannot be built (no left/right pair) falls back to Kabsch on its child directions.
3. With ``G_src`` the source global rotation of ``s``, written in our frame as
   ``G = C G_src C^T``, the target global rotation is

       R_j = G A_j.

   Why: the target bone in the pose is ``R_j v = G A_j v ~ G u``, which is where
   the source pose puts the source bone; and the target's rest frame (identity)
   maps to ``A_j``, which is the source's rest frame seen from the target. When
   the two rest poses agree, ``A_j = I`` and ``R_j = G`` (retargeting a skeleton
   onto itself is the identity).
   For a one-bone joint whose source bone passes through folded joints (CMU's
   ``Neck1`` between ``Neck`` and ``Head``) those joints rotate the bone too, so
   ``G`` is first corrected by the shortest arc taking ``G u`` to the posed
   source bone; without folded joints the correction is exactly the identity.
4. Target joints the source lacks (an interpolated ``Spine1``, toes of a rig
   without toes, a missing clavicle) keep their parent's global rotation (local
   identity): the bone above them was aimed past them at the next matched joint,
   so the chain stays on the source's segment.
5. Root translation: the source's hips position in our frame, scaled by the ratio
   of leg lengths (UpLeg -> Leg -> Foot chains, both sides averaged), so a walk
   keeps its stride relative to the body; a source whose floor is at height 0
   keeps feet on the floor.

Output: :class:`RetargetedMotion` with ``local_rot`` (T, 22, 3, 3) for the
target's bind skeleton (identity = bind T-pose) and ``root_pos`` (T, 3).

Conventions and odd rests
-------------------------
Names the generic matcher reads wrongly get overrides per recognised convention
(:func:`convention_map`: CMU's ASF names ``lfemur``/``lhumerus``/``lowerneck``,
cgspeed's 3ds Max names where ``Shoulder`` is the upper arm, Reallusion CC_Base's
``NeckTwist01`` neck and ``*ShareBone`` helpers); a convention applies only when
all of its signature names are present. A file whose identity rest is no standing
body -- offsets written in bone-local frames, so the legs point up, as CC_Base
exports do -- is rebased onto its frame 0 first (:func:`upright_rest_motion`,
exact: joint positions of every frame are unchanged). The source's up axis (Y, Z,
...) and facing come from that rest pose, so a Z-up file needs no option.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from autorig.geometry.kinematics import global_to_local, local_to_global, posed_joints_from_rotations
from autorig.skeleton import (
    CHILDREN, JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS, TOPO_ORDER, JointMap, match_skeleton,
)

__all__ = [
    "RetargetedMotion",
    "Retargeter",
    "build_retargeter",
    "retarget",
    "retarget_motion",
    "retarget_clip22",
    "source_axes_rotation",
    "convention_map",
    "rebase_rest",
    "upright_rest_motion",
    "rest_positions",
    "fill_chain_gaps",
    "shortest_arc",
    "kabsch_rotation",
]

_AXES = {"X": 0, "Y": 1, "Z": 2}


# ----------------------------------------------------------------------------------- small rotation helpers


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The minimal rotation taking direction ``a`` to direction ``b``.

    Args:
        a, b: (..., 3), any nonzero length.
    Returns:
        (..., 3, 3) rotation ``R`` with ``R a/|a| = b/|b|``; for opposite vectors a
        half turn about an axis perpendicular to ``a``.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = np.broadcast_arrays(a, b)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    K = np.zeros(a.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    opposite = c < -1.0 + 1e-9
    denom = np.where(opposite, 1.0, 1.0 + c)
    R = np.eye(3) + K + (K @ K) / denom[..., None, None]
    if np.any(opposite):
        # Half turn about any axis perpendicular to a: R = 2 n n^T - I.
        ao = a[opposite]
        helper = np.where(np.abs(ao[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
        n = np.cross(ao, helper)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        R[opposite] = 2.0 * n[:, :, None] * n[:, None, :] - np.eye(3)
    return R


def kabsch_rotation(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Least-squares rotation ``R`` minimising ``sum_k w_k |R src_k - dst_k|^2``.

    Args:
        src, dst: (..., K, 3) vectors (not centred: these are directions).
        weights: (..., K) or None.
    Returns:
        (..., 3, 3) proper rotation (det +1).
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    w = np.ones(src.shape[:-1]) if weights is None else np.asarray(weights, dtype=np.float64)
    H = np.einsum("...k,...ki,...kj->...ij", w, dst, src)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros(H.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    return U @ D @ Vt


def rest_positions(offsets: np.ndarray, parents: Sequence[int]) -> np.ndarray:
    """Rest joint positions of a BVH-style skeleton (all local rotations identity).

    Args:
        offsets: (J, 3) offset of each joint from its parent (roots: the position).
    Returns:
        (J, 3).
    """
    offsets = np.asarray(offsets, dtype=np.float64)
    parents = [int(p) for p in parents]
    pos = np.zeros_like(offsets)
    for j in _topo(parents):
        pos[j] = offsets[j] if parents[j] < 0 else pos[parents[j]] + offsets[j]
    return pos


def _axis_vector(spec: str) -> np.ndarray:
    spec = spec.strip().upper()
    sign = -1.0 if spec.startswith("-") else 1.0
    ax = spec.lstrip("+-")
    if ax not in _AXES:
        raise ValueError(f"axis must be one of X, Y, Z, -X, -Y, -Z, not {spec!r}")
    v = np.zeros(3)
    v[_AXES[ax]] = sign
    return v


def _snap(v: np.ndarray, exclude: int | None = None) -> np.ndarray:
    a = np.abs(v).copy()
    if exclude is not None:
        a[exclude] = -1.0
    i = int(np.argmax(a))
    out = np.zeros(3)
    out[i] = 1.0 if v[i] >= 0 else -1.0
    return out


def source_axes_rotation(
    rest: np.ndarray, jmap: JointMap, up_axis: str | None = None, snap: bool = True
) -> np.ndarray:
    """Rotation ``C`` taking the source's world axes to ours (X left, Y up, Z forward).

    Read off the source rest pose: up = hips -> neck (or the highest matched spine/
    head joint), left = right thigh -> left thigh (or right arm -> left arm).

    Args:
        rest: (S, 3) source rest positions.
        jmap: the source's match onto the 22.
        up_axis: "Y", "Z", "-Y", ... to force the source's up axis (facing still
            comes from the rest pose); None reads it from the rest pose.
        snap: snap to the nearest signed axis permutation (the usual case: a rest
            pose is axis aligned up to small asymmetries that belong in ``A``).
    Returns:
        (3, 3) proper rotation.
    """
    def pos(name: str) -> np.ndarray | None:
        s = jmap.source_of[JOINT_INDEX[name]]
        return None if s < 0 else rest[s]

    hips = pos("Hips")
    if hips is None:
        raise ValueError("the source skeleton has no joint matched to Hips")
    up = None
    if up_axis is not None:
        up = _axis_vector(up_axis)
    else:
        for name in ("Neck", "Head", "Spine2", "Spine1", "Spine"):
            p = pos(name)
            if p is not None and np.linalg.norm(p - hips) > 1e-9:
                up = p - hips
                break
        if up is None:
            raise ValueError("cannot tell the source's up axis: no spine, neck or head joint; pass up_axis")
    left = None
    for a, b in (("LeftUpLeg", "RightUpLeg"), ("LeftArm", "RightArm"), ("LeftShoulder", "RightShoulder"),
                 ("LeftFoot", "RightFoot"), ("LeftHand", "RightHand")):
        pa, pb = pos(a), pos(b)
        if pa is not None and pb is not None and np.linalg.norm(pa - pb) > 1e-9:
            left = pa - pb
            break
    if left is None:
        raise ValueError("cannot tell the source's left side: no left/right joint pair is matched")
    up = up / np.linalg.norm(up)
    if snap:
        up = _snap(up)
        left = _snap(left, exclude=int(np.argmax(np.abs(up))))
    else:
        left = left - up * np.dot(left, up)
        left /= np.linalg.norm(left)
    fwd = np.cross(left, up)
    return np.stack([left, up, fwd], axis=0)


# ----------------------------------------------------------------------------------------- the retargeter


@dataclass
class RetargetedMotion:
    """Motion on the target's 22-joint bind skeleton.

    Attributes:
        local_rot: (T, 22, 3, 3) float64 local rotations, identity = the bind T-pose.
        global_rot: (T, 22, 3, 3) float64 global rotations (bind frame -> posed frame).
        root_pos: (T, 3) posed Hips position, target units.
        rest_joints: (22, 3) the target bind skeleton.
        frame_time: seconds per frame (None when unknown).
        jmap: the source's :class:`JointMap`.
    """

    local_rot: np.ndarray
    global_rot: np.ndarray
    root_pos: np.ndarray
    rest_joints: np.ndarray
    frame_time: float | None = None
    jmap: JointMap | None = None

    def __len__(self) -> int:
        return len(self.local_rot)

    def joints(self) -> np.ndarray:
        """(T, 22, 3) posed joint positions."""
        return np.asarray(
            posed_joints_from_rotations(self.global_rot, self.rest_joints, list(PARENTS), self.root_pos)
        )


@dataclass
class Retargeter:
    """A fitted source -> target mapping; call :meth:`apply` on frames.

    Attributes:
        jmap: source joints matched onto the 22.
        source_parents: (S,) source parents.
        source_rest: (S, 3) source rest positions (source frame and units).
        target_rest: (22, 3) target bind joints.
        axes: (3, 3) ``C``, source world -> our world.
        align: (22, 3, 3) rest alignments ``A_j`` (identity for joints the source lacks).
        bones: per target joint, a list of ``(source descendant index, u_rest (3,) in our frame)``
            used for the folded-joint correction of one-bone joints.
        scale: target leg length / source leg length.
    """

    jmap: JointMap
    source_parents: list[int]
    source_rest: np.ndarray
    target_rest: np.ndarray
    axes: np.ndarray
    align: np.ndarray
    bones: list[list[tuple[int, np.ndarray]]] = field(repr=False)
    scale: float = 1.0

    def apply(self, local_rot: np.ndarray, root_pos: np.ndarray | None = None,
              frame_time: float | None = None) -> RetargetedMotion:
        """Retarget frames.

        Args:
            local_rot: (T, S, 3, 3) source local rotations.
            root_pos: (T, 3) source root (parentless joint) position per frame, source units and
                frame; None keeps the source rest root position.
        Returns:
            :class:`RetargetedMotion` with T frames.
        """
        L = np.asarray(local_rot, dtype=np.float64)
        if L.ndim == 3:
            L = L[None]
        T, S = L.shape[:2]
        if S != len(self.source_parents):
            raise ValueError(f"motion has {S} joints, the retargeter was fitted on {len(self.source_parents)}")
        G_src = np.asarray(local_to_global(L, self.source_parents))
        C = self.axes
        G = np.einsum("ab,tjbc,dc->tjad", C, G_src, C)  # C G C^T per joint
        need_pos = any(len(b) == 1 and b[0][0] >= 0 for b in self.bones)
        roots = [j for j, p in enumerate(self.source_parents) if p < 0]
        if root_pos is None:
            rp = np.broadcast_to(self.source_rest[roots[0]], (T, 3))
        else:
            rp = np.asarray(root_pos, dtype=np.float64).reshape(T, 3)
        hips_s = int(self.jmap.source_of[0])
        if need_pos or hips_s not in roots:
            # Source joint positions in our frame (only the hips and bone ends are used).
            offs = _offsets_from_rest(self.source_rest, self.source_parents)
            pos_src = _fk_positions(G_src, offs, self.source_parents, rp, roots)
            pos = pos_src @ C.T
        else:
            pos = None
        R = np.zeros((T, NUM_JOINTS, 3, 3))
        src_of = self.jmap.source_of
        for j in TOPO_ORDER:
            s = int(src_of[j])
            if s < 0:
                R[:, j] = R[:, PARENTS[j]] if PARENTS[j] >= 0 else np.eye(3)
                continue
            Gj = G[:, s]
            bones = self.bones[j]
            if len(bones) == 1 and bones[0][0] >= 0:
                d, u_rest = bones[0]
                u_now = pos[:, d] - pos[:, s]
                pred = Gj @ u_rest
                ok = np.linalg.norm(u_now, axis=-1) > 1e-12
                corr = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
                if np.any(ok):
                    corr[ok] = shortest_arc(pred[ok], u_now[ok])
                Gj = corr @ Gj
            R[:, j] = Gj @ self.align[j]
        local = np.asarray(global_to_local(R, list(PARENTS)))
        hips_pos = pos[:, hips_s] if pos is not None else rp @ C.T
        return RetargetedMotion(
            local_rot=local,
            global_rot=R,
            root_pos=hips_pos * self.scale,
            rest_joints=self.target_rest.copy(),
            frame_time=frame_time,
            jmap=self.jmap,
        )


def _offsets_from_rest(rest: np.ndarray, parents: Sequence[int]) -> np.ndarray:
    offs = rest.copy()
    for j, p in enumerate(parents):
        if p >= 0:
            offs[j] = rest[j] - rest[p]
    return offs


def _fk_positions(G: np.ndarray, offsets: np.ndarray, parents: Sequence[int], root_pos: np.ndarray,
                  roots: list[int]) -> np.ndarray:
    """(T, S, 3) positions from global rotations, BVH offsets and the first root's position."""
    T, S = G.shape[:2]
    pos = np.zeros((T, S, 3))
    order = _topo(parents)
    for j in order:
        p = parents[j]
        if p < 0:
            pos[:, j] = root_pos if j == roots[0] else offsets[j]
        else:
            pos[:, j] = pos[:, p] + np.einsum("tab,b->ta", G[:, p], offsets[j])
    return pos


def _topo(parents: Sequence[int]) -> list[int]:
    from autorig.geometry._backend import topological_order

    return topological_order(list(parents))


def fill_chain_gaps(jmap: JointMap, rest: np.ndarray) -> JointMap:
    """Give a missing limb joint the unmatched source joint that sits where it should.

    Some rigs name joints by what they drive in another convention (the CMU
    ``Boxing_Toes`` file calls the upper arm ``LeftShoulder`` under a
    ``LeftCollar``): name matching then leaves ``LeftArm`` empty although the
    source chain Collar -> Shoulder -> Elbow plainly has it. For each missing target
    joint whose parent and only child are matched, the root-most unmatched source
    joint strictly between them (not on top of the parent) takes it. Spine1 is
    left to interpolation.

    Args:
        jmap: a match from :func:`autorig.skeleton.match_skeleton`.
        rest: (S, 3) source rest positions.
    Returns:
        a new :class:`JointMap` (the input is not modified).
    """
    src_of = jmap.source_of.copy()
    parents = jmap.source_parents
    changed = False
    extent = float(np.ptp(rest, axis=0).max()) or 1.0
    for j in TOPO_ORDER:
        if src_of[j] >= 0 or JOINT_NAMES[j] in ("Spine1",) or PARENTS[j] < 0 or len(CHILDREN[j]) != 1:
            continue
        sp, sc = src_of[PARENTS[j]], src_of[CHILDREN[j][0]]
        if sp < 0 or sc < 0:
            continue
        chain = []
        x = parents[sc]
        while x >= 0 and x != sp:
            chain.append(x)
            x = parents[x]
        if x != sp:
            continue
        taken = set(int(s) for s in src_of if s >= 0)
        for s in reversed(chain):  # root-most first
            if s not in taken and np.linalg.norm(rest[s] - rest[sp]) > 1e-6 * extent:
                src_of[j] = s
                changed = True
                break
    if not changed:
        return jmap
    target_of = np.full(len(parents), -1, dtype=np.int64)
    tgt = {int(s): t for t, s in enumerate(src_of) if s >= 0}
    for s in range(len(parents)):
        x = s
        while x >= 0 and x not in tgt:
            x = parents[x]
        target_of[s] = tgt[x] if x >= 0 else (0 if src_of[0] >= 0 else -1)
    interpolated = [n for n in jmap.interpolated if src_of[JOINT_INDEX[n]] < 0]
    missing = [JOINT_NAMES[t] for t in range(NUM_JOINTS) if src_of[t] < 0 and JOINT_NAMES[t] not in interpolated]
    return JointMap(list(jmap.source_names), list(parents), target_of, src_of, missing, interpolated)


# ------------------------------------------------------------------------------ skeleton conventions

#: Name overrides for BVH conventions whose names the generic matcher reads wrongly, keyed by
#: lower-case name; applied only when every name of the convention's signature is present, so a
#: rig that merely shares one name is not touched. ``None`` folds the joint into its parent.
_CONVENTIONS: tuple[tuple[str, frozenset[str], dict[str, str | None]], ...] = (
    # CMU's own ASF names (the 31-joint files converted straight from the ASF/AMC data):
    # one-word names without a separable side token, and two neck segments.
    ("cmu_asf", frozenset({"lfemur", "rfemur", "lhumerus", "rhumerus", "ltibia", "rtibia"}), {
        **{f"{s}{k}": f"{side}{v}" for s, side in (("l", "Left"), ("r", "Right")) for k, v in (
            ("femur", "UpLeg"), ("tibia", "Leg"), ("foot", "Foot"), ("toes", "ToeBase"), ("clavicle", "Shoulder"),
            ("humerus", "Arm"), ("radius", "ForeArm"), ("wrist", "Hand"))},
        **{f"{s}{k}": None for s in "lr" for k in ("hipjoint", "hand", "fingers", "thumb")},
        "lowerneck": "Neck", "upperneck": None, "head": "Head",
    }),
    # cgspeed's 3ds Max names: Collar is the clavicle and *Shoulder* the upper arm; the CMU neck's
    # lower segment is "lowerneck" and the upper one "Neck".
    ("cgspeed_max", frozenset({"leftcollar", "leftshoulder", "leftelbow", "leftwrist", "lowerneck"}), {
        "leftcollar": "LeftShoulder", "rightcollar": "RightShoulder", "leftshoulder": "LeftArm",
        "rightshoulder": "RightArm", "lowerneck": "Neck", "neck": None, "lhand": None, "rhand": None,
    }),
    # Reallusion CC_Base: NeckTwist01 is the neck bone proper (the matcher drops "twist" bones).
    ("cc_base", frozenset({"cc_base_hip", "cc_base_necktwist01", "cc_base_head"}), {
        "cc_base_necktwist01": "Neck",
    }),
)


def convention_map(names: Sequence[str]) -> dict[str, str | None]:
    """Name overrides for the known BVH conventions a skeleton belongs to (empty when none).

    Also folds every ``*ShareBone`` (Reallusion's deformation helpers: they sit on a real
    joint, e.g. beside ``ToeBase``, and would otherwise take its name).
    """
    low = {str(n).strip().lower() for n in names}
    out: dict[str, str | None] = {}
    for _, signature, overrides in _CONVENTIONS:
        if signature <= low:
            out.update({k: v for k, v in overrides.items() if k in low})
    for n in names:
        if "sharebone" in str(n).lower():
            out[str(n).strip().lower()] = None
    return out


def _rest_is_upright(rest: np.ndarray, jmap: JointMap) -> bool:
    """True when a rest pose is a standing biped: head above the hips above both feet.

    "Above" is along hips -> head; BVH files whose offsets are in bone-local frames (every
    bone along +Y, as some DCC exporters write them) give a rest with the legs pointing up.
    """
    def p(name: str) -> np.ndarray | None:
        s = int(jmap.source_of[JOINT_INDEX[name]])
        return None if s < 0 else rest[s]

    hips = p("Hips")
    top = next((q for q in (p("Head"), p("Neck"), p("Spine2")) if q is not None), None)
    if hips is None or top is None:
        return True  # nothing to judge by; let the retargeter report what it lacks
    up = top - hips
    n = np.linalg.norm(up)
    if n < 1e-12:
        return True
    up /= n
    for side in ("Left", "Right"):
        for knee, foot in ((side + "Leg", side + "Foot"),):
            fk, ff = p(knee), p(foot)
            if ff is not None and np.dot(ff - hips, up) > -0.25 * n:
                return False
            if fk is not None and ff is not None and np.dot(ff - fk, up) > 0:
                return False
    return True


def rebase_rest(local_rot: np.ndarray, root_pos: np.ndarray, offsets: np.ndarray, parents: Sequence[int],
                frame: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Re-express a motion so that its rest pose (all local rotations identity) is one of its frames.

    Exact: every frame's joint positions are unchanged. With ``G`` the global rotations and
    ``k`` the frame, the new globals are ``G_t G_k^T`` and the new offsets ``G_k,parent o_j``
    (world-aligned), so FK of the new motion reproduces the old one.

    Args:
        local_rot: (T, S, 3, 3). root_pos: (T, 3) first root's position. offsets: (S, 3).
    Returns:
        ``(local_rot (T, S, 3, 3), root_pos (T, 3), offsets (S, 3))``.
    """
    parents = [int(p) for p in parents]
    L = np.asarray(local_rot, dtype=np.float64)
    G = np.asarray(local_to_global(L, parents))
    Gk = G[frame]
    offs = np.asarray(offsets, dtype=np.float64).copy()
    for j, p in enumerate(parents):
        if p >= 0:
            offs[j] = Gk[p] @ offs[j]
    G_new = G @ np.swapaxes(Gk, -1, -2)[None]
    L_new = np.asarray(global_to_local(G_new, parents))
    rp = np.asarray(root_pos, dtype=np.float64)
    roots = [j for j, p in enumerate(parents) if p < 0]
    offs[roots[0]] = rp[frame]
    return L_new, rp.copy(), offs


def upright_rest_motion(motion: Any, frame: int = 0, user_map: dict[str, str | None] | None = None) -> Any:
    """The motion itself when its rest pose stands upright, else a copy rebased onto ``frame``.

    See :func:`rebase_rest`; used for BVH files written with bone-local offsets (Reallusion's
    CC_Base exports: identity rotations put the legs above the head, frame 0 is the T-pose).

    Raises:
        ValueError: neither the rest pose nor the frame is an upright biped.
    """
    import copy

    names, parents, offsets, rot, root_pos, _ = _motion_fields(motion)
    jm = match_skeleton(names, parents, user_map if user_map else convention_map(names))
    if jm.source_of[0] < 0 or _rest_is_upright(rest_positions(offsets, parents), jm):
        return motion
    if root_pos is None:
        root_pos = np.broadcast_to(offsets[[j for j, p in enumerate(parents) if p < 0][0]], (len(rot), 3))
    L, rp, offs = rebase_rest(rot, root_pos, offsets, parents, frame)
    if not _rest_is_upright(rest_positions(offs, parents), jm):
        raise ValueError(f"neither the rest pose nor frame {frame} is an upright biped")
    out = copy.copy(motion)
    out.offsets = offs
    out.rotations = L
    trans = getattr(motion, "translations", None)
    if trans is not None and np.ndim(trans) == 3:
        # translations hold the offsets for joints without position channels
        t = np.broadcast_to(offs, np.shape(trans)).copy()
        has = np.asarray(getattr(motion, "has_position", np.zeros(len(parents), bool)))
        roots = [j for j, p in enumerate(parents) if p < 0]
        for j in np.flatnonzero(has):
            if j not in roots:
                raise ValueError("cannot rebase a motion with position channels below the root")
        t[:, roots[0]] = rp
        out.translations = t
    out.rest_frame = int(frame)
    return out


#: Joints whose rest orientation is a body frame, not a bone direction (see the module docstring).
_PELVIS_FRAME_JOINTS = ("Hips", "Spine", "Spine1")
_CHEST_FRAME_JOINTS = ("Spine2", "Neck", "Head", "LeftShoulder", "RightShoulder")


def _body_frame_alignment(which: str, b: np.ndarray, rest_w: np.ndarray, src_of: np.ndarray) -> np.ndarray | None:
    """``A = F_s F_t^T`` for the pelvis or chest body frame; None when the source lacks the joints.

    The frames' columns are (left, up, forward) with up the world's (+Y, after ``C``)
    and left the horizontal part of a left/right joint line: the thighs for the
    pelvis, the arms (else clavicles, forearms) for the chest. So ``A`` is a turn
    about the vertical, the identity for any two symmetric upright rest poses.
    """
    if which == "pelvis":
        pairs = [("LeftUpLeg", "RightUpLeg"), ("LeftLeg", "RightLeg"), ("LeftFoot", "RightFoot")]
    else:
        pairs = [("LeftArm", "RightArm"), ("LeftShoulder", "RightShoulder"), ("LeftForeArm", "RightForeArm")]
    pair = next(((JOINT_INDEX[a], JOINT_INDEX[c]) for a, c in pairs
                 if src_of[JOINT_INDEX[a]] >= 0 and src_of[JOINT_INDEX[c]] >= 0), None)
    if pair is None:
        return None
    l, r = pair
    up = np.array([0.0, 1.0, 0.0])
    F_t, F_s = _upright(b[l] - b[r], up), _upright(rest_w[src_of[l]] - rest_w[src_of[r]], up)
    if F_t is None or F_s is None:
        return None
    return F_s @ F_t.T


def _upright(lateral: np.ndarray, up: np.ndarray) -> np.ndarray | None:
    """Columns (left, up, forward) with ``up`` exact and left the part of ``lateral`` across it."""
    fwd = np.cross(lateral, up)
    n = np.linalg.norm(fwd)
    if n < 1e-9 * max(np.linalg.norm(lateral), 1e-12):
        return None
    fwd /= n
    return np.stack([np.cross(up, fwd), up, fwd], axis=1)


def _leg_length(points: np.ndarray, idx: dict[str, int]) -> float | None:
    total, n = 0.0, 0
    for side in ("Left", "Right"):
        names = [side + "UpLeg", side + "Leg", side + "Foot"]
        if all(idx.get(nm, -1) >= 0 for nm in names):
            a, b, c = (points[idx[nm]] for nm in names)
            total += np.linalg.norm(b - a) + np.linalg.norm(c - b)
            n += 1
    return total / n if n else None


def build_retargeter(
    names: Sequence[str],
    parents: Sequence[int],
    offsets: np.ndarray,
    target_rest_joints: np.ndarray,
    *,
    user_map: dict[str, str | None] | None = None,
    jmap: JointMap | None = None,
    up_axis: str | None = None,
    axes: np.ndarray | None = None,
    snap_axes: bool = True,
) -> Retargeter:
    """Fit the rest alignment between a source skeleton and a 22-joint target.

    Args:
        names: (S,) source joint names.
        parents: (S,) source parents, -1 for roots.
        offsets: (S, 3) BVH rest offsets (source frame and units).
        target_rest_joints: (22, 3) target bind joints (our frame: Y up, facing +Z, T-pose).
        user_map: optional name overrides for :func:`autorig.skeleton.match_skeleton`.
        jmap: a ready match (skips name matching).
        up_axis: force the source's up axis ("Y", "Z", "-Z", ...); default: from the rest pose.
        axes: force ``C`` (3, 3) outright.
        snap_axes: see :func:`source_axes_rotation`.
    Raises:
        ValueError: no Hips match, or the source lacks the joints to orient it.
    """
    parents = [int(p) for p in parents]
    offsets = np.asarray(offsets, dtype=np.float64).reshape(-1, 3)
    if len(names) != len(parents) or len(offsets) != len(parents):
        raise ValueError("names, parents and offsets differ in length")
    b = np.asarray(target_rest_joints, dtype=np.float64).reshape(NUM_JOINTS, 3)
    rest = rest_positions(offsets, parents)
    if jmap is None:
        jmap = match_skeleton(list(names), parents, user_map if user_map else convention_map(names))
        if not user_map:
            jmap = fill_chain_gaps(jmap, rest)
    if jmap.source_of[0] < 0:
        raise ValueError("the source skeleton has no joint matched to Hips; give a joint map")
    C = source_axes_rotation(rest, jmap, up_axis, snap_axes) if axes is None else np.asarray(axes, float)
    rest_w = rest @ C.T
    extent = float(np.ptp(rest_w, axis=0).max()) or 1.0
    eps = 1e-6 * extent
    src_of = jmap.source_of

    def first_matched(c: int, s_from: int) -> int:
        """First matched descendant of target joint c (c included) whose source joint is not on s_from."""
        queue = [c]
        while queue:
            x = queue.pop(0)
            sx = src_of[x]
            if sx >= 0 and np.linalg.norm(rest_w[sx] - rest_w[s_from]) > eps:
                return x
            queue.extend(CHILDREN[x])
        return -1

    frames = {k: _body_frame_alignment(k, b, rest_w, src_of) for k in ("pelvis", "chest")}
    if frames["chest"] is None:
        frames["chest"] = frames["pelvis"]
    align = np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)).copy()
    has_align = [False] * NUM_JOINTS
    bones: list[list[tuple[int, np.ndarray]]] = [[] for _ in range(NUM_JOINTS)]
    for j in TOPO_ORDER:
        s = int(src_of[j])
        if s < 0:
            continue
        pairs_t, pairs_s = [], []
        for c in CHILDREN[j]:
            d = first_matched(c, s)
            if d < 0:
                continue
            v = b[d] - b[j]
            u = rest_w[src_of[d]] - rest_w[s]
            if np.linalg.norm(v) < 1e-9:
                continue
            pairs_t.append(v / np.linalg.norm(v))
            pairs_s.append(u / np.linalg.norm(u))
            bones[j].append((int(src_of[d]), u))
        name = JOINT_NAMES[j]
        body = frames["pelvis" if name in _PELVIS_FRAME_JOINTS else "chest"] if (
            name in _PELVIS_FRAME_JOINTS or name in _CHEST_FRAME_JOINTS) else None
        if body is not None:
            align[j] = body
            has_align[j] = True
        elif len(pairs_t) == 1:
            align[j] = shortest_arc(pairs_t[0], pairs_s[0])
            has_align[j] = True
        elif len(pairs_t) >= 2:
            align[j] = kabsch_rotation(np.stack(pairs_t), np.stack(pairs_s))
            has_align[j] = True
        if len(bones[j]) > 1:
            bones[j] = [(-1, np.zeros(3))] * len(bones[j])  # several bones: no folded-joint correction
    # Leaves and bone-less joints: the nearest aligned ancestor's A.
    for j in TOPO_ORDER:
        if src_of[j] >= 0 and not has_align[j]:
            a = PARENTS[j]
            while a >= 0 and not has_align[a]:
                a = PARENTS[a]
            if a >= 0:
                align[j] = align[a]
    # Bones whose ends sit on the source joint are useless for the correction; bones through folded
    # joints are what it exists for. Store rest directions as unit vectors.
    for j in range(NUM_JOINTS):
        if len(bones[j]) == 1 and bones[j][0][0] >= 0:
            d, u = bones[j][0]
            bones[j] = [(d, u / np.linalg.norm(u))]
    idx = {n: int(src_of[i]) for i, n in enumerate(JOINT_NAMES)}
    src_leg = _leg_length(rest_w, idx)
    tgt_leg = _leg_length(b, {n: i for i, n in enumerate(JOINT_NAMES)})
    if src_leg and tgt_leg:
        scale = tgt_leg / src_leg
    else:
        # No legs: fall back to overall heights.
        scale = float(np.ptp(b[:, 1]) / max(np.ptp(rest_w[:, 1]), 1e-12))
    return Retargeter(jmap, parents, rest, b.copy(), C, align, bones, float(scale))


def retarget(
    names: Sequence[str],
    parents: Sequence[int],
    offsets: np.ndarray,
    local_rot: np.ndarray,
    root_pos: np.ndarray | None,
    target_rest_joints: np.ndarray,
    *,
    frame_time: float | None = None,
    **kwargs: Any,
) -> RetargetedMotion:
    """One call: fit (:func:`build_retargeter`, same keyword options) and apply.

    Args:
        local_rot: (T, S, 3, 3) source local rotations.
        root_pos: (T, 3) source root positions or None.
    """
    rt = build_retargeter(names, parents, offsets, target_rest_joints, **kwargs)
    return rt.apply(local_rot, root_pos, frame_time)


def _motion_fields(motion: Any) -> tuple[list[str], list[int], np.ndarray, np.ndarray, np.ndarray | None, float | None]:
    """(names, parents, offsets, local rotations (T, S, 3, 3), root positions (T, 3), frame time) of a Motion."""
    names = list(motion.names)
    parents = [int(p) for p in motion.parents]
    offsets = np.asarray(motion.offsets, dtype=np.float64)
    rot = np.asarray(motion.rotations, dtype=np.float64)
    trans = getattr(motion, "translations", None)
    root_pos = None
    if trans is not None:
        trans = np.asarray(trans, dtype=np.float64)
        # autorig.io.bvh keeps per-joint translations (T, J, 3); the first root's is the root motion
        root_pos = trans[:, [j for j, p in enumerate(parents) if p < 0][0]] if trans.ndim == 3 else trans.reshape(-1, 3)
    ft = getattr(motion, "frame_time", None)
    return names, parents, offsets, rot, root_pos, (float(ft) if ft is not None else None)


def retarget_motion(motion: Any, target_rest_joints: np.ndarray, **kwargs: Any) -> RetargetedMotion:
    """Retarget a :class:`autorig.io.bvh.Motion` onto a 22-joint bind skeleton.

    Keyword options as :func:`build_retargeter` (``user_map``, ``up_axis``, ...).
    """
    motion = upright_rest_motion(motion, user_map=kwargs.get("user_map"))
    names, parents, offsets, rot, root_pos, ft = _motion_fields(motion)
    return retarget(names, parents, offsets, rot, root_pos, target_rest_joints, frame_time=ft, **kwargs)


def retarget_clip22(
    source_rest_joints: np.ndarray,
    local_rot: np.ndarray,
    root_pos: np.ndarray | None,
    target_rest_joints: np.ndarray,
    frame_time: float | None = None,
    *,
    axes: np.ndarray | None = None,
    up_axis: str | None = None,
) -> RetargetedMotion:
    """Retarget a clip on one 22-joint bind skeleton (a rigged character's) onto another.

    For :class:`autorig.io.character_model.Character22` clips: ``retarget_clip22(c22.rest_joints,
    clip.local_rot, clip.root_pos, target)``. The source may be in its file's axes (Z up,
    any facing: read off its rest pose like a BVH's, or forced with ``axes``/``up_axis``)
    and may lack joints (NaN rest positions, e.g. toes of a rig without them): those are
    treated as missing, so the target's copies follow their parents.

    Args:
        source_rest_joints: (22, 3) the clip's bind joints (identity local rotations = this pose).
        local_rot: (T, 22, 3, 3) the clip's local rotations.
        root_pos: (T, 3) the clip's Hips positions, or None.
        target_rest_joints: (22, 3).
    """
    src = np.asarray(source_rest_joints, dtype=np.float64).reshape(NUM_JOINTS, 3)
    have = np.isfinite(src).all(axis=1)
    if not have[0]:
        raise ValueError("the source skeleton has no Hips position")
    src = src.copy()
    for j in TOPO_ORDER:  # missing joints sit on their parent: no bone, no influence
        if not have[j]:
            src[j] = src[PARENTS[j]]
    offs = _offsets_from_rest(src, PARENTS)
    source_of = np.where(have, np.arange(NUM_JOINTS), -1)
    target_of = np.arange(NUM_JOINTS)
    for j in TOPO_ORDER:
        if not have[j]:
            target_of[j] = target_of[PARENTS[j]]
    missing = [JOINT_NAMES[j] for j in range(NUM_JOINTS) if not have[j]]
    jm = JointMap(list(JOINT_NAMES), list(PARENTS), target_of, source_of, missing, [])
    return retarget(list(JOINT_NAMES), list(PARENTS), offs, local_rot, root_pos, target_rest_joints,
                    frame_time=frame_time, jmap=jm, axes=axes, up_axis=up_axis)


# ------------------------------------------------------------------------------------------ a visual check


def save_stick_strip(
    rows: Sequence[tuple[str, np.ndarray]],
    path: str,
    *,
    elev: float = 12.0,
    azim: float = -65.0,
    panel: float = 1.6,
) -> None:
    """Draw posed 22-joint skeletons as stick figures, one row per clip, to a PNG.

    Left side red, right side blue, centre line black; the view is orthographic from
    the character's front-left (``azim`` -90 would be straight from the front, +Z) so
    depth and left/right are both readable. Each panel is centred on its hips and
    shares one scale, so crouches look lower than stands.

    Args:
        rows: ``(title, joints (N, 22, 3))`` per clip.
        path: output PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from autorig.skeleton import BONES

    ncol = max(len(j) for _, j in rows)
    fig = plt.figure(figsize=(panel * ncol, panel * 1.25 * len(rows)))
    span = max(float(np.ptp(j[..., 1])) for _, j in rows)
    half = 0.5 * max(span, 1e-6)
    for r, (title, joints) in enumerate(rows):
        for c, J in enumerate(joints):
            ax = fig.add_subplot(len(rows), ncol, r * ncol + c + 1, projection="3d")
            ax.set_proj_type("ortho")
            cx, cz = J[0, 0], J[0, 2]
            ymin = float(joints[..., 1].min())
            for a, b in BONES[:21]:
                name = JOINT_NAMES[b]
                col = "tab:red" if name.startswith("Left") else "tab:blue" if name.startswith("Right") else "k"
                # plot axes (x, -z, y): a proper rotation of ours, so the picture is not mirrored
                ax.plot([J[a, 0] - cx, J[b, 0] - cx], [cz - J[a, 2], cz - J[b, 2]], [J[a, 1], J[b, 1]],
                        color=col, lw=1.6)
            ax.scatter(J[5, 0] - cx, cz - J[5, 2], J[5, 1], s=14, color="k")
            ax.plot([-half, half], [0, 0], [ymin, ymin], color="0.8", lw=0.8)
            ax.set_xlim(-half, half)
            ax.set_ylim(-half, half)
            ax.set_zlim(ymin, ymin + 2 * half)
            ax.set_box_aspect((1, 1, 1), zoom=1.2)
            ax.view_init(elev=elev, azim=azim)
            ax.set_axis_off()
            if c == 0:
                ax.set_title(title, fontsize=7, loc="left")
    fig.subplots_adjust(left=0, right=1, top=0.94, bottom=0, wspace=0, hspace=0.18)
    fig.savefig(path, dpi=110)
    plt.close(fig)
