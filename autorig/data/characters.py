"""Training characters: a T-pose bind mesh with the 22-joint skeleton and skin weights.

Every source ends in the same :class:`Character`, expressed in the **bind frame**:
right-handed, Y up, facing +Z with the left arm along +X, the lowest vertex at
y = 0, the root (Hips) at x = z = 0, and the mesh height (y extent) 1.

Sources:

* :class:`AnnySource` -- parametric MakeHuman-based bodies from the ``anny`` package
  (CC0 data, Apache-2.0 code), random phenotypes from a seed, re-bound in a T-pose.
* :func:`load_rigged_character` -- rigged FBX/GLB files through
  :func:`autorig.io.character.load_rigged`.
* :mod:`autorig.data.mixamo_layout` -- the paper's released Mixamo folder layout.
* :mod:`autorig.data.stylise` turns any character into a stylised one.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from autorig.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, match_skeleton

ANNY_LICENCE = "anny: Apache-2.0 code, CC0-1.0 model data (MakeHuman-derived)"

#: Phenotype ranges sampled for anny bodies; anny's age 1/3 is a child, 2/3 a young
#: adult and 1 an elder (its anchors are newborn, baby, child, young, old at -1/3..1).
ANNY_AGE_MIX = ((0.15, 0.33, 0.55), (0.65, 0.55, 0.85), (0.20, 0.85, 1.0))  # (probability, lo, hi)


@dataclass
class Character:
    """A bind-pose character.

    Attributes:
        id: unique, filename-safe identifier.
        rest_verts: (V, 3) float64 T-pose vertices in the bind frame.
        faces: (F, 3) int64 triangles.
        weights: (V, 22) float64 skin weights, rows sum to 1.
        rest_joints: (22, 3) float64 bind joint positions, bind frame.
        source: where it came from (``anny``, ``rigged:<file>``, ``mixamo-layout:<name>``).
        licence: licence of the underlying asset.
        stylised: whether :mod:`autorig.data.stylise` changed it.
        meta: JSON-serialisable provenance (phenotype, stylisation recipe, placed joints).
        placed: (22,) bool, True for joints the source did not have and a rule placed
            (:data:`PLACEMENT_RULES`); losses and metrics leave those out. All False for
            sources that define every joint (anny, complete rigs).
    """

    id: str
    rest_verts: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    rest_joints: np.ndarray
    source: str
    licence: str
    stylised: bool = False
    meta: dict[str, Any] = field(default_factory=dict)
    placed: np.ndarray = field(default_factory=lambda: np.zeros(NUM_JOINTS, dtype=bool))

    def __post_init__(self):
        self.rest_verts = np.asarray(self.rest_verts, dtype=np.float64)
        self.faces = np.asarray(self.faces, dtype=np.int64)
        self.weights = np.asarray(self.weights, dtype=np.float64)
        self.rest_joints = np.asarray(self.rest_joints, dtype=np.float64)
        V = len(self.rest_verts)
        if self.rest_verts.shape != (V, 3) or self.weights.shape != (V, NUM_JOINTS):
            raise ValueError(f"{self.id}: verts {self.rest_verts.shape} / weights {self.weights.shape} mismatch")
        if self.rest_joints.shape != (NUM_JOINTS, 3):
            raise ValueError(f"{self.id}: rest_joints must be (22, 3), got {self.rest_joints.shape}")
        self.placed = np.asarray(self.placed, dtype=bool).reshape(-1)
        if self.placed.shape != (NUM_JOINTS,):
            raise ValueError(f"{self.id}: placed must be (22,), got {self.placed.shape}")

    def replace(self, **kw) -> "Character":
        return dataclasses.replace(self, **kw)

    @property
    def num_vertices(self) -> int:
        return len(self.rest_verts)


# --------------------------------------------------------------------------------------
# Bind-frame helpers (shared by every source)
# --------------------------------------------------------------------------------------


def normalise_weights(w: np.ndarray) -> np.ndarray:
    """(V, J) rows clipped at 0 and renormalised to sum 1; an all-zero row goes to the root (index 0)."""
    w = np.clip(np.asarray(w, dtype=np.float64), 0.0, None)
    s = w.sum(1, keepdims=True)
    dead = s[:, 0] <= 1e-12
    if dead.any():
        w = w.copy()
        w[dead] = 0.0
        w[dead, 0] = 1.0
        s = w.sum(1, keepdims=True)
    return w / s


def to_bind_frame(verts: np.ndarray, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
    """Translate/scale a Y-up, +Z-facing character into the bind frame.

    Feet (lowest vertex) at y = 0, Hips at x = z = 0, height (y extent) 1.

    Args:
        verts: (V, 3); joints: (22, 3).
    Returns:
        (verts, joints, {"scale": s, "offset": [...]}) with ``x_bind = (x - offset) * s``.
    """
    verts = np.asarray(verts, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    lo, hi = verts[:, 1].min(), verts[:, 1].max()
    height = hi - lo
    if not height > 0:
        raise ValueError("character has zero height")
    offset = np.array([joints[0, 0], lo, joints[0, 2]])
    s = 1.0 / height
    return (verts - offset) * s, (joints - offset) * s, {"scale": s, "offset": offset.tolist()}


def canonical_rotation(joints: np.ndarray) -> np.ndarray:
    """Rotation taking a T-posed skeleton to Y-up with the left side on +X (facing +Z).

    The up direction is Hips -> Head snapped to the nearest axis (files are authored
    axis-aligned, and snapping keeps a T-pose exact); the yaw then puts the left-right
    direction (shoulders and hips) along +X.

    Args:
        joints: (22, 3).
    Returns:
        (3, 3) rotation matrix.
    """
    j = np.asarray(joints, dtype=np.float64)
    up = j[JOINT_INDEX["Head"]] - j[JOINT_INDEX["Hips"]]
    axis = int(np.argmax(np.abs(up)))
    up_axis = np.zeros(3)
    up_axis[axis] = np.sign(up[axis])
    R1 = _rotation_between(up_axis, np.array([0.0, 1.0, 0.0]))
    jr = j @ R1.T
    left = (jr[JOINT_INDEX["LeftArm"]] - jr[JOINT_INDEX["RightArm"]]) + (
        jr[JOINT_INDEX["LeftUpLeg"]] - jr[JOINT_INDEX["RightUpLeg"]]
    )
    ang = np.arctan2(left[2], left[0])  # rotate about +Y by ang takes (cos, sin) in xz to +X
    c, s = np.cos(ang), np.sin(ang)
    # R_y(theta) maps x -> (cos t, 0, -sin t); theta = ang sends (cos a, 0, sin a) to +X.
    R2 = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return R2 @ R1


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest-arc rotation taking unit direction a to unit direction b. (3, 3)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1 + 1e-9:
        # Opposite: rotate pi about any axis perpendicular to a.
        p = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(p) < 1e-6:
            p = np.cross(a, [0.0, 1.0, 0.0])
        p /= np.linalg.norm(p)
        return 2 * np.outer(p, p) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def largest_component_mask(faces: np.ndarray, num_vertices: int) -> np.ndarray:
    """(V,) bool: vertices of the connected component with the most vertices."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, dtype=np.int64)
    A = sp.coo_matrix(
        (np.ones(f.size), (f.ravel(), np.roll(f, 1, axis=1).ravel())), shape=(num_vertices, num_vertices)
    )
    _, lab = connected_components(A, directed=False)
    return lab == np.argmax(np.bincount(lab))


def submesh(verts: np.ndarray, faces: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Keep the vertices in ``keep`` (V,) bool and the faces wholly inside it.

    Returns:
        (verts (V', 3), faces (F', 3) reindexed, index (V',) of kept vertices).
    """
    idx = np.flatnonzero(keep)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[idx] = np.arange(len(idx))
    f = remap[np.asarray(faces, dtype=np.int64)]
    f = f[(f >= 0).all(1)]
    return np.asarray(verts)[idx], f, idx


# --------------------------------------------------------------------------------------
# anny
# --------------------------------------------------------------------------------------

_ANNY_MODELS: dict[str, Any] = {}

# Z-up, facing -Y (anny) -> Y-up, facing +Z; x (the left side) is unchanged.
ANNY_TO_BIND = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _anny_model(rig: str = "mixamo"):
    """One anny model per process (construction compiles/loads warp kernels)."""
    if rig not in _ANNY_MODELS:
        import warnings

        import anny
        import torch

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = anny.Anny(rig=rig)
        model.eval()
        with torch.no_grad():
            model.requires_grad_(False)
        _ANNY_MODELS[rig] = model
    return _ANNY_MODELS[rig]


def sample_anny_phenotype(rng: np.random.Generator) -> dict[str, float]:
    """A random anny phenotype: gender, age (child..elder), muscle, weight, height, proportions."""
    probs = np.array([p for p, _, _ in ANNY_AGE_MIX])
    k = rng.choice(len(ANNY_AGE_MIX), p=probs / probs.sum())
    _, lo, hi = ANNY_AGE_MIX[k]
    return {
        "gender": float(rng.uniform(0.0, 1.0)),
        "age": float(rng.uniform(lo, hi)),
        "muscle": float(rng.uniform(0.0, 1.0)),
        # Extreme weights are rarer in production characters than average ones.
        "weight": float(np.clip(rng.normal(0.5, 0.22), 0.0, 1.0)),
        "height": float(rng.uniform(0.0, 1.0)),
        "proportions": float(rng.uniform(0.0, 1.0)),
    }


class AnnySource:
    """Random anny bodies, re-bound in a Mixamo-style T-pose.

    What the conversion does (see :meth:`character`):

    1. anny's mesh (``rig="mixamo"``, default ``anny`` topology) has four connected
       shells: the body and separate tongue and eye shells (anny ships no teeth
       geometry; helper geometry is already dropped by its ``remove_unattached_vertices``).
       Only the body (largest connected component) is kept: eyes inside the head add
       nothing the networks need and would get Head weights only.
    2. Z-up / facing -Y is rotated to Y-up / facing +Z (left arm stays on +X).
    3. The A-pose rest (arms ~45 degrees down, elbows bent forward) is posed into a
       T-pose with LBS on anny's own 52-bone weights: upper arms and forearms are
       turned (shortest arc) to point along +-X, hands and fingers follow the forearm.
       The posed mesh and skeleton become the bind pose.
    4. Finger weights fold into the hands with :func:`autorig.skeleton.match_skeleton`
       on anny's bone labels (``JointMap.weight_matrix``).
    """

    licence = ANNY_LICENCE

    def __init__(self, rig: str = "mixamo"):
        self.rig = rig
        self._static: dict[str, Any] | None = None

    @property
    def model(self):
        return _anny_model(self.rig)

    def _prepare(self) -> dict[str, Any]:
        if self._static is None:
            import torch

            m = self.model
            labels = [str(b) for b in m.bone_labels]
            parents = [int(p) for p in m.bone_parents]
            jmap = match_skeleton(labels, parents)
            if jmap.missing:
                raise RuntimeError(f"anny rig {self.rig!r} lacks joints {jmap.missing}")
            V = int(m.template_vertices.shape[0])
            faces = m.faces.detach().cpu().numpy().astype(np.int64)
            keep = largest_component_mask(faces, V)
            idx = np.flatnonzero(keep)
            remap = np.full(V, -1, dtype=np.int64)
            remap[idx] = np.arange(len(idx))
            f = remap[faces]
            f = f[(f >= 0).all(1)]
            w = torch.zeros(V, len(labels), dtype=torch.float64)
            w.scatter_add_(1, m.vertex_bone_indices.long(), m.vertex_bone_weights.double())
            w = w.numpy()[idx]
            self._static = {
                "labels": labels,
                "parents": parents,
                "jmap": jmap,
                "keep": idx,
                "faces": f,
                "weights52": normalise_weights(w),
                "removed_vertices": int(V - len(idx)),
            }
        return self._static

    def rest_a_pose(self, phenotype: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """anny's own rest (A-pose) body for a phenotype, Y-up/+Z-facing, unscaled metres.

        Returns:
            (verts (V, 3) of the kept body shell, bone heads (B, 3)) with B = anny's bones.
        """
        import torch

        st = self._prepare()
        m = self.model
        kw = {k: torch.tensor([float(v)], dtype=m.dtype) for k, v in phenotype.items()}
        with torch.no_grad():
            params = m._parse_parameter_kwargs(kw, m.phenotype_labels, 0.5, "phenotype_kwargs")
            local = m._parse_parameter_kwargs(None, m.local_change_labels, 0.0, "local_changes_kwargs")
            facial = m._parse_parameter_kwargs(None, m.facial_action_labels, 0.0, "facial_actions")
            coeffs = m._get_phenotype_blendshape_coefficients(params, local, facial)
            rest = m.get_rest_model(coeffs)
        verts = rest["rest_vertices"][0].double().numpy()[st["keep"]] @ ANNY_TO_BIND.T
        heads = rest["rest_bone_heads"][0].double().numpy() @ ANNY_TO_BIND.T
        return verts, heads

    def t_pose_rotations(self, heads: np.ndarray) -> np.ndarray:
        """(B, 3, 3) global rotations that lift anny's A-pose arms into a T-pose.

        Upper arm and forearm each turn along their side's +-X (shortest arc from their
        own direction); the hand and fingers inherit the forearm's rotation.
        """
        st = self._prepare()
        labels, parents = st["labels"], st["parents"]
        jmap = st["jmap"]
        B = len(labels)
        R = np.tile(np.eye(3), (B, 1, 1))
        for side, sx in (("Left", 1.0), ("Right", -1.0)):
            arm = jmap.source_of[JOINT_INDEX[side + "Arm"]]
            fore = jmap.source_of[JOINT_INDEX[side + "ForeArm"]]
            hand = jmap.source_of[JOINT_INDEX[side + "Hand"]]
            target = np.array([sx, 0.0, 0.0])
            R[arm] = _rotation_between(heads[fore] - heads[arm], target)
            R[fore] = _rotation_between(heads[hand] - heads[fore], target)
            # Hand and everything below it keep their rest relation to the forearm.
            for b in range(B):
                a = b
                while a >= 0 and a != hand:
                    a = parents[a]
                if a == hand:
                    R[b] = R[fore]
        return R

    def character(self, phenotype: dict[str, float], char_id: str) -> Character:
        """The T-pose bind character for one phenotype."""
        from autorig.geometry.kinematics import lbs, lbs_matrices, posed_joints_from_rotations

        st = self._prepare()
        verts, heads = self.rest_a_pose(phenotype)
        R = self.t_pose_rotations(heads)
        posed_heads = posed_joints_from_rotations(R, heads, st["parents"])
        M = lbs_matrices(R, posed_heads, heads)
        tverts = lbs(verts, st["weights52"], M)
        jmap = st["jmap"]
        joints22 = posed_heads[jmap.source_of]
        weights22 = normalise_weights(st["weights52"] @ jmap.weight_matrix())
        bverts, bjoints, norm = to_bind_frame(tverts, joints22)
        return Character(
            id=char_id,
            rest_verts=bverts,
            faces=st["faces"].copy(),
            weights=weights22,
            rest_joints=bjoints,
            source="anny",
            licence=self.licence,
            stylised=False,
            meta={
                "phenotype": {k: round(float(v), 6) for k, v in phenotype.items()},
                "metres_per_unit": float(1.0 / norm["scale"]),
                "removed_shell_vertices": st["removed_vertices"],
            },
        )

    def random_character(self, rng: np.random.Generator, char_id: str) -> Character:
        return self.character(sample_anny_phenotype(rng), char_id)


# --------------------------------------------------------------------------------------
# Rigged files (FBX / GLB) through autorig.io
# --------------------------------------------------------------------------------------

RIGGED_EXTENSIONS = (".fbx", ".glb", ".gltf")


#: Joint placement rules for joints a rig lacks, by name; recorded in
#: ``meta["placement_rules"]`` for every joint they place. Positions are in the bind
#: frame (Y up, facing +Z, ground at y = 0, height 1). ``weights`` says whether the
#: rule gives the placed joint an influence: toes and hands take over the end of the
#: limb the rig skinned to the parent, so the ground truth has the influence a rig with
#: that joint would have; for the neck, clavicles and Spine1 the rig gives no
#: information on how skin would split, so weights stay as the rig has them.
PLACEMENT_RULES: dict[str, str] = {
    "Spine1": "halfway between Spine and Spine2 (the rig has two spine segments); weights unchanged",
    "ToeBase": "ball of the foot: x of the foot, 55% from the ankle to the front of the foot's vertices, a "
               "quarter of the ankle height above the ground, then centred in the cross-section of the foot's "
               "vertices there; the foot's weight ahead of it ramps to the toe",
    "Hand": "wrist: from the forearm joint along the upper arm -> forearm direction, one upper-arm length or "
            "60% of the way to the far end of the forearm's vertices if shorter, centred in the arm's cross-section; "
            "the forearm's weight beyond it ramps to the hand",
    "Foot": "ankle: on the thigh -> shin line extended below the knee, a fifth of the knee height above the "
            "ground, centred in the horizontal cross-section of the shin's vertices; the shin's weight below "
            "it ramps to the foot",
    "Neck": "70% of the way from Spine2 to Head, centred in the mesh cross-section there; weights unchanged",
    "Shoulder": "clavicle head: 40% of the way from Spine2 to the upper arm sideways, 75% of the way up from "
                "Spine2 to the upper arm, centred front-to-back in the torso cross-section; weights unchanged",
}


def _rule_key(name: str) -> str:
    for key in ("ToeBase", "Foot", "Hand", "Shoulder"):
        if name.endswith(key):
            return key
    return name


def section_centre(verts: np.ndarray, point: np.ndarray, normal: np.ndarray, radius: float,
                   thickness: float, faces: np.ndarray | None = None, mask: np.ndarray | None = None) -> np.ndarray:
    """Centre of the mesh's cross-section around ``point``.

    The section is cut by the plane through ``point`` with unit ``normal``: with
    ``faces``, the points where triangle edges cross the plane (exact even on coarse,
    low-poly meshes), else the vertices within ``thickness`` of the plane; either way
    only those within ``radius`` of ``point``. The result is the middle of their
    bounding box in the plane, so ``point`` moves only in the plane; it is returned
    unchanged when fewer than 3 section points are found.

    Args:
        verts: (V, 3); point: (3,); normal: (3,); faces: (F, 3) or None.
        mask: (V,) bool or None: only triangles with at least two vertices in it (or
            only those vertices) count, e.g. the vertices one joint skins.
    Returns:
        (3,) the centred point.
    """
    verts = np.asarray(verts, dtype=np.float64)
    point = np.asarray(point, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    sd = (verts - point) @ n
    pts = []
    vsel = np.abs(sd) < thickness
    if mask is not None:
        vsel &= mask
    pts.append(verts[vsel])
    if faces is not None and len(faces):
        f = np.asarray(faces, dtype=np.int64)
        if mask is not None:
            f = f[mask[f].sum(1) >= 2]
        e = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        sa, sb = sd[e[:, 0]], sd[e[:, 1]]
        cross = sa * sb < 0
        t = sa[cross] / (sa[cross] - sb[cross])
        va, vb = verts[e[cross, 0]], verts[e[cross, 1]]
        pts.append(va + t[:, None] * (vb - va))
    q = np.concatenate(pts) - point
    q = q - (q @ n)[:, None] * n
    q = q[np.linalg.norm(q, axis=1) < radius]
    if len(q) < 3:
        return point.copy()
    # Bounding-box middle in a basis of the plane (the axes closest to the world's).
    e1 = np.cross(n, [0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    c1, c2 = q @ e1, q @ e2
    return point + 0.5 * (c1.min() + c1.max()) * e1 + 0.5 * (c2.min() + c2.max()) * e2


def place_missing_toes(
    verts: np.ndarray, weights: np.ndarray, joints: np.ndarray, missing: list[str], faces: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Place absent toe joints (bind frame: Y up, facing +Z, ground at y = 0).

    A toe goes in front of its foot at the ball: x of the foot, 55% of the way from the
    ankle to the front of the foot's vertices, a quarter of the ankle height above the
    ground, then centred (sideways and vertically) in the cross-section of the vertices
    the foot skins, so it lies inside boots and plated feet. The foot's weight on vertices in front of it moves smoothly to the toe,
    so the ground truth has a toe influence like a rig with toes.

    Args:
        verts: (V, 3); weights: (V, 22); joints: (22, 3) with NaN rows for missing.
        missing: names of the missing joints.
        faces: (F, 3) triangles, for exact cross-sections (see :func:`section_centre`).
    Returns:
        (joints, weights, placed names).
    """
    joints = np.array(joints, dtype=np.float64)
    weights = np.array(weights, dtype=np.float64)
    placed = []
    height = verts[:, 1].max() - verts[:, 1].min()
    ground = verts[:, 1].min()
    for side in ("Left", "Right"):
        toe_name = side + "ToeBase"
        if toe_name not in missing:
            continue
        f, t = JOINT_INDEX[side + "Foot"], JOINT_INDEX[toe_name]
        foot = joints[f]
        if not np.all(np.isfinite(foot)):
            continue
        on_foot = weights[:, f] > 0.3
        front = verts[on_foot, 2].max() if on_foot.any() else foot[2] + 0.08 * height
        toe = np.array([foot[0], ground + 0.25 * (foot[1] - ground), foot[2] + 0.55 * (front - foot[2])])
        if on_foot.any():
            # Into the middle of the foot's own cross-section there (boots, plated feet).
            # Only the foot's own triangles count, so the radius can be generous.
            toe = section_centre(verts, toe, [0.0, 0.0, 1.0], radius=0.15 * height,
                                 thickness=0.01 * height, faces=faces, mask=on_foot)
        joints[t] = toe
        ramp = np.clip((verts[:, 2] - toe[2]) / (0.03 * height) + 0.5, 0.0, 1.0)
        moved = weights[:, f] * ramp
        weights[:, f] -= moved
        weights[:, t] += moved
        placed.append(toe_name)
    return joints, weights, placed


def place_missing_feet(
    verts: np.ndarray, weights: np.ndarray, joints: np.ndarray, missing: list[str], faces: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Place absent ankles (:data:`PLACEMENT_RULES` ``"Foot"``): rigs whose only foot
    bone is an IK handle skin the whole foot to the shin.

    Args / Returns: as :func:`place_missing_toes`.
    """
    joints = np.array(joints, dtype=np.float64)
    weights = np.array(weights, dtype=np.float64)
    placed = []
    height = verts[:, 1].max() - verts[:, 1].min()
    ground = verts[:, 1].min()
    for side in ("Left", "Right"):
        name = side + "Foot"
        if name not in missing:
            continue
        u, k, f = JOINT_INDEX[side + "UpLeg"], JOINT_INDEX[side + "Leg"], JOINT_INDEX[name]
        if not (np.isfinite(joints[u]).all() and np.isfinite(joints[k]).all()):
            continue
        d = joints[k] - joints[u]
        d = d / (np.linalg.norm(d) or 1.0)
        target_y = ground + 0.2 * (joints[k, 1] - ground)
        # A shin that does not point down (a kneeling rest pose) drops straight down.
        step = (joints[k, 1] - target_y) / -d[1] if d[1] < -0.3 else None
        guess = joints[k] + step * d if step is not None else np.array([joints[k, 0], target_y, joints[k, 2]])
        shin = weights[:, k] > 0.3
        if shin.any():
            # Only the shin's own triangles count (a blade shin may sweep far back).
            guess = section_centre(verts, guess, [0.0, 1.0, 0.0], radius=0.15 * height,
                                   thickness=0.01 * height, faces=faces, mask=shin)
        joints[f] = guess
        ramp = np.clip((guess[1] - verts[:, 1]) / (0.03 * height) + 0.5, 0.0, 1.0)
        moved = weights[:, k] * ramp
        weights[:, k] -= moved
        weights[:, f] += moved
        placed.append(name)
    return joints, weights, placed


def place_missing_hands(
    verts: np.ndarray, weights: np.ndarray, joints: np.ndarray, missing: list[str], faces: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Place absent hand joints at the wrist (:data:`PLACEMENT_RULES` ``"Hand"``).

    A rig without a hand bone skins the whole fist to the forearm. The wrist lies
    along the arm, one upper-arm length past the elbow (forearm and upper arm are about
    as long), but never beyond 60% of the way to the far end of the forearm's vertices;
    it is then centred in the arm's cross-section. The forearm's weight on vertices
    past the wrist ramps to the hand.

    Args / Returns: as :func:`place_missing_toes`.
    """
    joints = np.array(joints, dtype=np.float64)
    weights = np.array(weights, dtype=np.float64)
    placed = []
    height = verts[:, 1].max() - verts[:, 1].min()
    for side in ("Left", "Right"):
        name = side + "Hand"
        if name not in missing:
            continue
        a, f, h = JOINT_INDEX[side + "Arm"], JOINT_INDEX[side + "ForeArm"], JOINT_INDEX[name]
        if not (np.isfinite(joints[a]).all() and np.isfinite(joints[f]).all()):
            continue
        axis = joints[f] - joints[a]
        upper = float(np.linalg.norm(axis))
        if upper <= 0:
            continue
        axis = axis / upper
        on_fore = weights[:, f] > 0.3
        reach = float(((verts[on_fore] - joints[f]) @ axis).max()) if on_fore.any() else upper
        dist = min(upper, 0.6 * reach) if reach > 0 else upper
        guess = joints[f] + dist * axis
        joints[h] = section_centre(verts, guess, axis, radius=0.5 * upper, thickness=0.01 * height, faces=faces)
        s = (verts - joints[h]) @ axis
        ramp = np.clip(s / (0.03 * height) + 0.5, 0.0, 1.0)
        moved = weights[:, f] * ramp
        weights[:, f] -= moved
        weights[:, h] += moved
        placed.append(name)
    return joints, weights, placed


def place_missing_neck(verts: np.ndarray, joints: np.ndarray, missing: list[str],
                       faces: np.ndarray | None = None) -> tuple[np.ndarray, list[str]]:
    """Place an absent Neck (:data:`PLACEMENT_RULES` ``"Neck"``); weights are not touched.

    Returns:
        (joints, placed names).
    """
    joints = np.array(joints, dtype=np.float64)
    s2, hd, nk = JOINT_INDEX["Spine2"], JOINT_INDEX["Head"], JOINT_INDEX["Neck"]
    if "Neck" not in missing or not (np.isfinite(joints[s2]).all() and np.isfinite(joints[hd]).all()):
        return joints, []
    height = verts[:, 1].max() - verts[:, 1].min()
    guess = joints[s2] + 0.7 * (joints[hd] - joints[s2])
    span = float(np.linalg.norm(joints[hd] - joints[s2]))
    joints[nk] = section_centre(verts, guess, [0.0, 1.0, 0.0], radius=max(span, 0.02 * height),
                                thickness=0.01 * height, faces=faces)
    return joints, ["Neck"]


def place_missing_shoulders(verts: np.ndarray, joints: np.ndarray, missing: list[str],
                            faces: np.ndarray | None = None) -> tuple[np.ndarray, list[str]]:
    """Place absent clavicles (:data:`PLACEMENT_RULES` ``"Shoulder"``); weights are not touched.

    Returns:
        (joints, placed names).
    """
    joints = np.array(joints, dtype=np.float64)
    placed = []
    s2 = JOINT_INDEX["Spine2"]
    height = verts[:, 1].max() - verts[:, 1].min()
    for side in ("Left", "Right"):
        name = side + "Shoulder"
        arm = JOINT_INDEX[side + "Arm"]
        if name not in missing or not (np.isfinite(joints[s2]).all() and np.isfinite(joints[arm]).all()):
            continue
        d = joints[arm] - joints[s2]
        guess = joints[s2] + np.array([0.4 * d[0], 0.75 * d[1], 0.4 * d[2]])
        # Only front-to-back is centred: sideways the section runs into the arm.
        c = section_centre(verts, guess, [1.0, 0.0, 0.0], radius=0.05 * height, thickness=0.01 * height, faces=faces)
        joints[JOINT_INDEX[name]] = [guess[0], guess[1], c[2]]
        placed.append(name)
    return joints, placed


def place_missing_joints(
    verts: np.ndarray, weights: np.ndarray, joints: np.ndarray, missing: list[str], faces: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Every placement rule that applies: hands, feet, then toes (they move weight; toes
    need the foot), then Neck and clavicles. Joints a rule cannot place (its anchors are missing) stay NaN.

    Args / Returns: as :func:`place_missing_toes`.
    """
    joints, weights, hands = place_missing_hands(verts, weights, joints, missing, faces)
    joints, weights, feet = place_missing_feet(verts, weights, joints, missing, faces)
    joints, weights, toes = place_missing_toes(verts, weights, joints, missing, faces)
    joints, neck = place_missing_neck(verts, joints, missing, faces)
    joints, shoulders = place_missing_shoulders(verts, joints, missing, faces)
    placed = set(hands + feet + toes + neck + shoulders)
    return joints, weights, [n for n in JOINT_NAMES if n in placed]


def load_rigged_character(path: str | Path, char_id: str | None = None, licence: str = "unknown",
                          user_map: dict | None = None, require_all: bool = True) -> Character:
    """A rigged FBX/GLB file as a bind-frame :class:`Character`.

    Joints the rig lacks are placed by :data:`PLACEMENT_RULES` (:func:`place_missing_joints`;
    Spine1 of a two-segment spine is interpolated by the name matcher). They are marked
    in ``Character.placed`` and listed in ``meta["placed_joints"]`` with their rules in
    ``meta["placement_rules"]``; a joint no rule can place raises ``ValueError`` when
    ``require_all`` (training needs all 22), with the list in the message. Unskinned
    meshes follow :data:`autorig.io.character_model.UNSKINNED_RULE`; ``meta`` records the rule
    and which meshes were kept rigid or dropped.
    """
    from autorig.io.character import load_rigged
    from autorig.io.character_model import UNSKINNED_RULE

    path = Path(path)
    rc = load_rigged(path, anim=False)
    c22 = rc.to_22(user_map)
    verts = np.asarray(c22.rest_verts, dtype=np.float64)
    faces = np.asarray(c22.faces, dtype=np.int64)
    weights = normalise_weights(np.asarray(c22.weights, dtype=np.float64))
    verts, faces, weights = weld_character_mesh(verts, faces, weights)
    joints = np.asarray(c22.rest_joints, dtype=np.float64)
    jmap = c22.jmap
    missing = [n for n in JOINT_NAMES if not np.all(np.isfinite(joints[JOINT_INDEX[n]]))]
    missing = sorted(set(missing) | set(getattr(jmap, "missing", []) or []), key=JOINT_INDEX.get)
    known = np.isfinite(joints).all(1)
    # Canonical orientation needs Hips, Head, arms and up-legs.
    need = [JOINT_INDEX[n] for n in ("Hips", "Head", "LeftArm", "RightArm", "LeftUpLeg", "RightUpLeg")]
    if not known[need].all():
        raise ValueError(f"{path.name}: cannot orient, missing {[JOINT_NAMES[i] for i in need if not known[i]]}")
    R = canonical_rotation(np.where(known[:, None], joints, 0.0))
    verts = verts @ R.T
    joints = joints @ R.T
    joints[~known] = np.nan
    # Ground/scale first so the rules work in bind units.
    lo = verts[:, 1].min()
    h = verts[:, 1].max() - lo
    verts = (verts - [joints[0, 0], lo, joints[0, 2]]) / h
    joints = (joints - [joints[0, 0], lo, joints[0, 2]]) / h
    joints, weights, placed = place_missing_joints(verts, weights, joints, missing, faces)
    placed = [n for n in JOINT_NAMES if n in set(placed) | set(jmap.interpolated)]
    still = [n for n in JOINT_NAMES if not np.all(np.isfinite(joints[JOINT_INDEX[n]]))]
    if still and require_all:
        raise ValueError(f"{path.name}: missing joints {still} that no placement rule could place")
    verts, joints, _ = to_bind_frame(verts, joints)
    mask = np.array([n in placed for n in JOINT_NAMES])
    return Character(
        id=char_id or _safe_id(path.stem),
        rest_verts=verts,
        faces=faces,
        weights=weights,
        rest_joints=joints,
        source=f"rigged:{path.name}",
        licence=licence,
        placed=mask,
        meta={
            "missing_joints": missing,
            "placed_joints": placed,
            "placement_rules": {n: PLACEMENT_RULES[_rule_key(n)] for n in placed},
            "unskinned_rule": UNSKINNED_RULE,
            "rigid_meshes": list(rc.rigid_meshes),
            "dropped_meshes": list(rc.dropped_meshes),
            # skin on bones beside the body's chain (hats, eyes), given to the nearest joint
            "reattached_bones": dict(c22.reattached),
            "file": str(path),
            # metres per bind unit (the bind height is 1): the file's height in its unit, in metres
            "metres_per_unit": float(h * float(getattr(rc, "unit_meters", 1.0) or 1.0)),
        },
    )


def weld_character_mesh(verts: np.ndarray, faces: np.ndarray, weights: np.ndarray):
    """Merge coincident vertices of a skinned mesh, averaging their weights.

    Why: game files split every UV seam and hard edge into separate vertices, which is
    not the surface's topology; the inference pipeline welds its input, so training
    characters are welded too (SkinNet's graph and the decimation then see one surface).

    Args:
        verts: (V, 3); faces: (F, 3); weights: (V, J) rows summing to 1.
    Returns:
        verts (B, 3), faces (F, 3) int64, weights (B, J).
    """
    from autorig.geometry.mesh_ops import weld

    v, f, index = weld(verts, faces)
    if len(v) == len(verts):
        return verts, np.asarray(faces, dtype=np.int64), weights
    w = np.zeros((len(v), weights.shape[1]))
    np.add.at(w, index, weights)
    return np.asarray(v, dtype=np.float64), f, normalise_weights(w)


def _safe_id(s: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9_.-]+", "_", s).strip("_") or "character"


def find_rigged_files(root: str | Path) -> list[Path]:
    """Rigged character files under a folder, sorted (recursive)."""
    root = Path(root)
    return sorted(p for p in root.rglob("*") if p.suffix.lower() in RIGGED_EXTENSIONS and p.is_file())


def licence_for(path: Path) -> str:
    """A licence string from a LICENSE*/LICENCE* file next to (or above) the file, else 'unknown'."""
    for d in [path.parent, *path.parents][:3]:
        for lic in sorted(d.glob("LICEN[SC]E*")):
            text = lic.read_text(errors="ignore")[:400]
            if "CC0" in text or "Creative Commons Zero" in text or "CC0" in lic.name:
                return f"CC0-1.0 ({lic.name})"
            return f"see {lic.name}"
    return "unknown"
