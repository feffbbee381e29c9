"""The rigged character both readers fill, its mapping onto the 22 joints, and what the readers share.

The FBX reader (:mod:`autorig.io.character`) and the glTF reader (:mod:`autorig.io.gltf`)
both build a :class:`RiggedCharacter` with the helpers here; this module imports neither.

Conventions (DESIGN.md): bind frames are world-aligned, so a joint's bind transform
reduces to its position ``b_j``; a posed joint has a global rotation ``R_j`` (bind ->
posed) and position ``p_j``; skinning is ``M_j = T(p_j) R_j T(-b_j)``.

From a file's bind matrices ``B_j`` (joint-to-world at bind time, possibly rotated and
scaled) and posed world matrices ``W_j(t)``, the skinning map is ``W_j B_j^-1``; it is
rigid when the animation does not scale bones, and then equals ``T(p_j) R_j T(-b_j)``
with ``R_j`` its rotation, ``b_j`` the translation of ``B_j`` and ``p_j = W_j B_j^-1 b_j``.
Both readers reduce their files to exactly that.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from autorig.errors import InputError
from autorig.skeleton import (
    JOINT_NAMES,
    NUM_JOINTS,
    PARENTS,
    TOPO_ORDER,
    JointMap,
    fill_missing_joints,
    match_skeleton,
)

#: What both readers do with a mesh that has no skin, recorded on every character.
#: Game rigs hang accessories (all of a pack's swords and shields at once, on KayKit)
#: on socket bones that carry no skin weight; a user re-attaches those, and they are
#: not part of the body to rig. Parts hung on a body bone (a helmet on the head, a cape
#: on the chest, the rigid limbs of a robot whose bones carry no skin at all) move with
#: it and are part of the character. The rule looks at the skeleton only, never at mesh
#: names, so a prop parented straight to a body bone (a pistol on a finger) is kept.
UNSKINNED_RULE = (
    "an unskinned mesh under a body joint (one with skin weight, or one the name matcher maps onto the 22, "
    "or an ancestor of one) "
    "is kept rigid with weight 1 to that joint; one under any other joint (hand slots, prop sockets) "
    "or under no joint is dropped"
)


@dataclass
class Clip:
    """One animation clip of a source rig, sampled per frame.

    Attributes:
        name: clip name as stored in the file.
        fps: frames per second of the sampling.
        global_rot: (T, S, 3, 3) bind -> posed rotation per joint.
        joint_pos: (T, S, 3) posed joint positions (file units, world).
        local_rot: (T, S, 3, 3) ``R_parent^T R_j`` (roots: global).
        rigidity: max over frames/joints of how far ``W_j B_j^-1`` is from a rotation
            (0 for unscaled animation; the 22-joint clips keep only the rotation).
        skin_matrices: (T, S, 4, 4) the exact ``W_j B_j^-1`` (equal to
            ``T(p_j) R_j T(-b_j)`` when ``rigidity`` is 0; kept for animations that
            scale bones).
    """

    name: str
    fps: float
    global_rot: np.ndarray
    joint_pos: np.ndarray
    local_rot: np.ndarray
    rigidity: float = 0.0
    skin_matrices: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return int(self.global_rot.shape[0])


@dataclass
class Clip22:
    """A clip on the 22 joints: ``local_rot`` (T, 22, 3, 3), ``root_pos`` (T, 3) (posed
    Hips), plus the global rotations (T, 22, 3, 3) and posed joints (T, 22, 3; NaN for
    missing joints)."""

    name: str
    fps: float
    local_rot: np.ndarray
    root_pos: np.ndarray
    global_rot: np.ndarray
    joints: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.local_rot.shape[0])


@dataclass
class Character22:
    """A rigged character mapped onto the 22 joints (file units).

    Attributes:
        rest_verts: (V, 3) bind-pose mesh. faces: (F, 3).
        weights: (V, 22) rows sum to 1 (unmatched joints folded into kept ancestors).
        rest_joints: (22, 3) bind joints; interpolated joints placed halfway, missing NaN.
        jmap: the name mapping (``jmap.missing``, ``jmap.interpolated``).
        clips: per-frame local rotations of the 22 + root translation.
    """

    rest_verts: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    rest_joints: np.ndarray
    jmap: JointMap
    clips: list[Clip22] = field(default_factory=list)
    up_axis: str = "unknown"
    #: weighted bones outside the body's hierarchy and the joint their skin went to
    #: (:func:`detached_bone_targets`)
    reattached: dict[str, str] = field(default_factory=dict)
    source: str = ""

    @property
    def missing(self) -> list[str]:
        return list(self.jmap.missing)

    @property
    def interpolated(self) -> list[str]:
        return list(self.jmap.interpolated)


@dataclass
class RiggedCharacter:
    """A skinned character as its file defines it.

    Attributes:
        rest_verts: (V, 3) all skinned meshes merged, in the bind pose (world, file units).
        faces: (F, 3) int64.
        posed_verts: (V, 3) the same vertices as the file's stored (default) pose deforms them.
        joint_names: (S,) joint (bone) names. parents: (S,) parent index, -1 for roots.
        bind_matrices: (S, 4, 4) joint-to-world at bind time, as stored (may carry
            rotation and scale; only ``bind_positions`` enters our world-aligned frames).
        weights: (V, S) renormalised skin weights (any number of influences).
        clips: every animation clip, sampled per frame.
        up_axis, unit_meters: from the file ("Y" for glTF).
        unweighted: vertices that had no skin weight in the file (bound to their mesh's
            nearest joint).
        dropped_meshes: unskinned meshes left out of the character (:data:`UNSKINNED_RULE`).
        rigid_meshes: unskinned meshes kept as rigid parts of a deforming joint (weight 1).
        skinned_vertices: how many of the vertices, first in order, come from skinned
            meshes; the rest are the rigid parts' (None when unknown).
        scene_verts: (V, 3) the same vertices placed by the file's node transforms alone,
            without skinning (what a viewer that ignores skins shows; None when unknown).
            An independent check on the bind frame: its extent matches ``rest_verts``'s
            when the nodes rest in the bind pose.
    """

    rest_verts: np.ndarray
    faces: np.ndarray
    posed_verts: np.ndarray
    joint_names: list[str]
    parents: np.ndarray
    bind_matrices: np.ndarray
    weights: np.ndarray
    clips: list[Clip] = field(default_factory=list)
    up_axis: str = "unknown"
    unit_meters: float = 1.0
    source: str = ""
    unweighted: int = 0
    dropped_meshes: list[str] = field(default_factory=list)
    rigid_meshes: list[str] = field(default_factory=list)
    scene_verts: np.ndarray | None = None
    skinned_vertices: int | None = None
    _instances: list[int] = field(default_factory=list, repr=False)

    @property
    def bind_positions(self) -> np.ndarray:
        """(S, 3) bind joint positions."""
        return self.bind_matrices[:, :3, 3].copy()

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def height(self) -> float:
        """Bind-pose height along the file's up axis (largest extent when unknown)."""
        ext = self.rest_verts.max(axis=0) - self.rest_verts.min(axis=0)
        a = self.up_axis.lstrip("+-")
        return float(ext["XYZ".index(a)] if a in ("X", "Y", "Z") else ext.max())

    def skinning_matrices(self, clip: int, frame: int, rigid: bool = False) -> np.ndarray:
        """(S, 4, 4) skinning matrices for one frame: the file's exact ``W_j B_j^-1``, or
        with ``rigid`` (or when those were not kept) ``T(p_j) R_j T(-b_j)``."""
        from autorig.geometry.kinematics import lbs_matrices

        c = self.clips[clip]
        if c.skin_matrices is not None and not rigid:
            return c.skin_matrices[frame]
        return lbs_matrices(c.global_rot[frame], c.joint_pos[frame], self.bind_positions)

    def posed_by_lbs(self, clip: int, frame: int, rigid: bool = False) -> np.ndarray:
        """(V, 3) the rest mesh skinned with the file's own weights to one clip frame."""
        from autorig.geometry.kinematics import lbs

        return lbs(self.rest_verts, self.weights, self.skinning_matrices(clip, frame, rigid))

    def evaluated_posed_verts(self, clip: int, frame: int) -> np.ndarray:
        """(V, 3) the mesh at one clip frame as the file's own library evaluates it
        (ufbx ``scene.evaluate`` for FBX), in the same vertex order as ``rest_verts``."""
        if Path(self.source).suffix.lower() != ".fbx":
            raise InputError(f"{self.source}: library evaluation is only available for FBX")
        from autorig.io.fbx import evaluate_fbx_posed

        t = self._clip_times[clip][frame]
        q = evaluate_fbx_posed(self.source, [(self._clip_stack[clip], t)])[0]
        return np.concatenate([q[f"inst{k}"] for k in self._instances])

    def joint_map(self, user_map: dict[str, str | None] | None = None) -> JointMap:
        """How the joints map onto the 22 (name rules, plus deforming IK-named bones;
        ``user_map`` overrides both)."""
        wsum = self.weights.sum(axis=0)
        hints = _deform_hints(self.joint_names, self.parents, wsum)
        merged = dict(hints)
        merged.update(user_map or {})
        jm = match_skeleton(self.joint_names, self.parents, merged)
        controls = _control_bones(jm, self.parents, wsum)
        if not controls:
            return jm
        merged = {self.joint_names[s]: None for s in controls}
        merged.update(hints)
        merged.update(user_map or {})
        return match_skeleton(self.joint_names, self.parents, merged)

    def to_22(self, user_map: dict[str, str | None] | None = None) -> Character22:
        """Map onto the 22 joints (see :func:`autorig.skeleton.match_skeleton`)."""
        from autorig.geometry.kinematics import global_to_local

        jmap = self.joint_map(user_map)
        if (jmap.source_of < 0).all():
            raise InputError(f"{self.source}: no joint matches any of the 22 skeleton joints")
        rest_joints = fill_missing_joints(self.bind_positions, jmap)
        M = jmap.weight_matrix()
        reattached = detached_bone_targets(self.weights, self.rest_verts, self.parents, jmap, rest_joints)
        for s_, t in reattached.items():
            M[s_] = 0.0
            M[s_, t] = 1.0
        w22 = self.weights @ M
        s = w22.sum(axis=1, keepdims=True)
        w22 = w22 / np.where(s > 0, s, 1.0)
        clips = []
        for c in self.clips:
            T = c.num_frames
            grot = np.tile(np.eye(3), (T, NUM_JOINTS, 1, 1))
            for t in TOPO_ORDER:
                s_ = jmap.source_of[t]
                if s_ >= 0:
                    grot[:, t] = c.global_rot[:, s_]
                elif PARENTS[t] >= 0:
                    # Joints without a source (interpolated Spine1, missing toes) turn with
                    # their parent: their local rotation is the identity.
                    grot[:, t] = grot[:, PARENTS[t]]
            joints = fill_missing_joints(c.joint_pos, jmap)
            if jmap.interpolated:
                # Interpolated joints ride on their parent's bone, as LBS moves that bone.
                for name in jmap.interpolated:
                    t = JOINT_NAMES.index(name)
                    p = PARENTS[t]
                    joints[:, t] = joints[:, p] + np.einsum(
                        "tij,j->ti", grot[:, p], rest_joints[t] - rest_joints[p]
                    )
            lrot = global_to_local(grot, np.asarray(PARENTS))
            clips.append(Clip22(c.name, c.fps, lrot, joints[:, 0].copy(), grot, joints))
        return Character22(
            rest_verts=self.rest_verts.copy(), faces=self.faces.copy(), weights=w22,
            rest_joints=rest_joints, jmap=jmap, clips=clips, up_axis=self.up_axis, source=self.source,
            reattached={self.joint_names[s_]: JOINT_NAMES[t] for s_, t in reattached.items()},
        )

    # filled by the FBX reader for evaluated_posed_verts
    _clip_stack: list[int] = field(default_factory=list, repr=False)
    _clip_times: list[np.ndarray] = field(default_factory=list, repr=False)


# --------------------------------------------------------------------------------------
# Shared helpers
# --------------------------------------------------------------------------------------


def detached_bone_targets(weights: np.ndarray, verts: np.ndarray, parents, jmap: JointMap,
                          rest_joints: np.ndarray) -> dict[int, int]:
    """Skin on bones outside the body's hierarchy: which of the 22 joints takes it.

    Some rigs skin accessories to a bone of their own beside the body's chain (a second
    root: Quaternius's Cowboy hat and Goblin eyes hang on a root ``Bone``). Folding such a
    bone into its nearest kept ancestor would give its skin to the Hips (the root), and
    the hat would stay behind when the head moves. A weighted bone is *detached* when
    neither it nor any ancestor is one of the mapped joints and it is no ancestor of one;
    its skin goes to the mapped 22-joint nearest the weighted centroid of its vertices.

    Args:
        weights: (V, S) source skin weights; verts: (V, 3) bind mesh; parents: (S,) source
        parents; jmap: the name mapping; rest_joints: (22, 3) bind joints (NaN = missing).
    Returns:
        ``{source bone index: 22-joint index}`` for the detached weighted bones.
    """
    parents = np.asarray(parents)
    mapped = {int(s) for s in jmap.source_of if s >= 0}
    above_mapped: set[int] = set()
    for s in mapped:
        a = int(parents[s])
        while a >= 0:
            above_mapped.add(a)
            a = int(parents[a])
    have = np.flatnonzero(np.isfinite(rest_joints).all(1))
    out: dict[int, int] = {}
    for s in np.flatnonzero(weights.sum(0) > 0):
        if s in above_mapped:
            continue
        a, inside = int(s), False
        while a >= 0:
            if a in mapped:
                inside = True
                break
            a = int(parents[a])
        if inside or not len(have):
            continue
        w = weights[:, s]
        c = (w[:, None] * verts).sum(0) / w.sum()
        out[int(s)] = int(have[np.argmin(np.linalg.norm(rest_joints[have] - c, axis=1))])
    return out

_CONTROL_TOKENS = re.compile(r"(?i)(?<![a-z])(ik|fk|ctrl|control)(?![a-z])|(?<=[a-z])(IK|FK)(?![a-z])")


def _deform_hints(names: list[str], parents, weight_sums: np.ndarray) -> dict[str, str]:
    """Names a rig gives deforming bones that the name matcher would skip.

    Some rigs name the bone that actually carries the foot's skin weights after its
    IK role (Quaternius's Cowboy: ``FootIK.L``). Name matching alone must ignore IK/FK
    helpers, but a bone with skin weights deforms the mesh. For such a bone, the name
    without its IK/FK/ctrl token is classified; when that gives one of the 22 that no
    other joint claims, it is used.
    """
    from autorig.skeleton import classify_name

    claimed: dict[str, int] = {}
    for s, n in enumerate(names):
        side, part, ignored = classify_name(n)
        if not ignored and part is not None:
            claimed[(side or "") + part if part not in ("Hips", "Spine", "Neck", "Head") else part] = s
    hints: dict[str, str] = {}
    for s, n in enumerate(names):
        if weight_sums[s] <= 0:
            continue
        _, _, ignored = classify_name(n)
        if not ignored:
            continue
        stripped = _CONTROL_TOKENS.sub("", n)
        if stripped == n:
            continue
        side, part, ig = classify_name(stripped)
        if ig or part is None or part == "Spine":
            continue
        target = part if part in ("Hips", "Neck", "Head") else ((side or "") + part if side else None)
        if target is None or target not in JOINT_NAMES or target in claimed:
            continue
        hints[n] = target
        claimed[target] = s
    return hints



def _control_bones(jmap: JointMap, parents, weight_sums: np.ndarray) -> list[int]:
    """Source joints the name matcher took for one of the 22 that are IK or control
    targets: no skin weight in their whole subtree, and not below the joint that
    matched their 22-parent (an IK foot parented to the rig's root, as the Quaternius
    cyberpunk and mech rigs have). Such a bone says where an animator's handle sits,
    not where the body bends; the joint is left to the placement rules instead."""
    parents = [int(p) for p in parents]
    S = len(parents)
    sub = np.asarray(weight_sums, dtype=np.float64).copy()
    order = sorted(range(S), key=lambda s: -joint_depth(s, parents))
    for s in order:
        if parents[s] >= 0:
            sub[parents[s]] += sub[s]
    out = []
    for t in range(NUM_JOINTS):
        s = int(jmap.source_of[t])
        p = PARENTS[t]
        if s < 0 or p < 0 or jmap.source_of[p] < 0 or sub[s] > 0:
            continue
        a, ps = parents[s], int(jmap.source_of[p])
        while a >= 0 and a != ps:
            a = parents[a]
        if a != ps:
            out.append(s)
    return out


def body_joints(names: list[str], parents, weight_sums: np.ndarray) -> np.ndarray:
    """(S,) bool: joints that are part of the body for :data:`UNSKINNED_RULE`: they carry
    skin weight, or the name matcher makes them (or a descendant) one of the 22."""
    hints = _deform_hints(list(names), parents, weight_sums)
    jm = match_skeleton(list(names), parents, hints)
    out = np.asarray(weight_sums) > 0
    for s in jm.source_of[jm.source_of >= 0]:
        while s >= 0 and not out[s]:
            out[s] = True
            s = int(parents[s])
    return out


def _polar_rotation(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest rotation to each (..., 3, 3) and the residual ``|A - R|`` (max abs)."""
    from autorig.geometry.rotations import nearest_rotation

    R = nearest_rotation(np.asarray(A, dtype=np.float64))
    return R, np.abs(A - R).max(axis=(-1, -2)) if A.size else np.zeros(A.shape[:-2])


def clip_from_world(name: str, fps: float, world: np.ndarray, bind: np.ndarray, parents: np.ndarray) -> Clip:
    """world: (T, S, 4, 4) posed joint-to-world; bind: (S, 4, 4)."""
    from autorig.geometry.kinematics import global_to_local

    M = world @ np.linalg.inv(bind)[None]
    R, res = _polar_rotation(M[..., :3, :3])
    b = bind[:, :3, 3]
    p = np.einsum("tsij,sj->tsi", M[..., :3, :3], b) + M[..., :3, 3]
    lrot = global_to_local(R, parents)
    return Clip(name, float(fps), R, p, lrot, float(res.max()) if res.size else 0.0, M)


def normalise_rows(W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V, S) skin weights clipped at 0 with rows summing to 1, and (V,) bool: rows that had no
    weight (left all zero, for the reader to bind)."""
    W = np.clip(W, 0.0, None)
    s = W.sum(axis=1)
    zero = s <= 0
    return W / np.where(zero, 1.0, s)[:, None], zero


def world_chain(local: np.ndarray, parent: np.ndarray) -> np.ndarray:
    """(..., N, 4, 4) node-to-world from node-to-parent matrices."""
    N = len(parent)
    out = np.empty_like(local)
    done = np.zeros(N, bool)
    for i in range(N):
        chain = []
        j = i
        while j >= 0 and not done[j]:
            chain.append(j)
            j = parent[j]
        for j in reversed(chain):
            p = parent[j]
            out[..., j, :, :] = local[..., j, :, :] if p < 0 else out[..., p, :, :] @ local[..., j, :, :]
            done[j] = True
    return out


def joint_depth(j: int, parents) -> int:
    """How many ancestors joint ``j`` has; parents: (S,), -1 for a root."""
    d = 0
    while parents[j] >= 0:
        j = parents[j]
        d += 1
    return d


def joint_depths(parents) -> np.ndarray:
    """(S,) :func:`joint_depth` of every joint."""
    return np.array([joint_depth(j, parents) for j in range(len(parents))])
