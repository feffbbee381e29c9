"""The one definition of autorig's 22-joint skeleton, and name matching from other rigs.

Everything else in the package imports the joint order, parents, bones and
symmetry from here; nothing re-declares them.

Bones: the 21 parent->child bones (``BONES[:21]``, ordered by child joint) plus a
zero-length leaf bone at each of the 5 leaves (``BONES[21:]``: Head, toes, hands),
which SkinNet's geodesic features need. A bone is a pair ``(a, b)`` of joint
indices; a leaf bone has ``a == b``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "Hips", "Spine", "Spine1", "Spine2", "Neck", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm",
    "RightShoulder", "RightArm", "RightForeArm",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "LeftHand", "RightHand",
)
NUM_JOINTS = len(JOINT_NAMES)
PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 3, 4, 3, 6, 7, 3, 9, 10, 0, 12, 13, 14, 0, 16, 17, 18, 8, 11)
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(JOINT_NAMES)}
ROOT = 0

CHILDREN: tuple[tuple[int, ...], ...] = tuple(
    tuple(c for c in range(NUM_JOINTS) if PARENTS[c] == j) for j in range(NUM_JOINTS)
)
LEAVES: tuple[int, ...] = tuple(j for j in range(NUM_JOINTS) if not CHILDREN[j])  # Head, toes, hands

BONES: tuple[tuple[int, int], ...] = tuple((PARENTS[c], c) for c in range(1, NUM_JOINTS)) + tuple(
    (j, j) for j in LEAVES
)
NUM_BONES = len(BONES)  # 26

def _depth(j: int) -> int:
    d = 0
    while PARENTS[j] >= 0:
        j = PARENTS[j]
        d += 1
    return d


#: A topological order (parents before children). Joint indices are *not* in
#: topological order (the hands come last), so kinematics must iterate this.
TOPO_ORDER: tuple[int, ...] = tuple(sorted(range(NUM_JOINTS), key=lambda j: (_depth(j), j)))

#: Left/right pairs (left index, right index).
SYMMETRIC_PAIRS: tuple[tuple[int, int], ...] = tuple(
    (i, JOINT_INDEX["Right" + n[4:]]) for i, n in enumerate(JOINT_NAMES) if n.startswith("Left")
)
#: ``FLIP_PERMUTATION[j]`` is the joint that ``j`` becomes under a left/right mirror.
FLIP_PERMUTATION: tuple[int, ...] = tuple(
    next((b if a == j else a for a, b in SYMMETRIC_PAIRS if j in (a, b)), j) for j in range(NUM_JOINTS)
)
#: Bone permutation under the mirror (leaf bones included).
BONE_FLIP_PERMUTATION: tuple[int, ...] = tuple(
    BONES.index((FLIP_PERMUTATION[a], FLIP_PERMUTATION[b])) for a, b in BONES
)

#: Mixamo bone names, as written in files exported by Mixamo.
MIXAMO_PREFIX = "mixamorig:"


def mixamo_names(prefix: str = MIXAMO_PREFIX) -> list[str]:
    return [prefix + n for n in JOINT_NAMES]


def parents_array() -> np.ndarray:
    return np.asarray(PARENTS, dtype=np.int64)


def bones_array() -> np.ndarray:
    """(26, 2) int64 joint index pairs."""
    return np.asarray(BONES, dtype=np.int64)


# --------------------------------------------------------------------------------------
# Name matching
# --------------------------------------------------------------------------------------

# Exact names (after prefix stripping, lower-cased) whose meaning a heuristic would get
# wrong. ``None`` means "not one of the 22: fold into the nearest kept ancestor".
_EXACT: dict[str, str | None] = {
    # CMU 31-joint BVH layout: LHipJoint is a pelvis offset, not the thigh.
    "lhipjoint": None, "rhipjoint": None, "lowerback": "Spine",
    "lthumb": None, "rthumb": None, "leftfingerbase": None, "rightfingerbase": None,
    # Daz-style: Shldr is the upper arm, Collar the clavicle, Buttock a pelvis offset.
    "lshldr": "LeftArm", "rshldr": "RightArm", "lcollar": "LeftShoulder", "rcollar": "RightShoulder",
    "lbuttock": None, "rbuttock": None, "hip": "Hips",
}

_SIDE_LEFT = {"l", "left", "lft"}
_SIDE_RIGHT = {"r", "right", "rgt", "rt"}
_IGNORE_TOKENS = {
    "end", "top", "site", "twist", "roll", "thumb", "index", "middle", "mid", "ring", "pinky", "pinkie",
    "finger", "fingers", "hand_end", "eye", "jaw", "tongue", "teeth", "pole", "poletarget", "target",
    "ik", "fk", "ctrl", "control", "helper", "metacarpal", "carpal", "middlehand", "nub", "tip",
    "breast", "ponytail", "hair", "tail", "weapon", "prop", "eyebrow", "lid", "lip", "cheek",
}
# Body-part synonyms, matched on the joined side-free tokens.
_PART_SYNONYMS: list[tuple[str, tuple[str, ...]]] = [
    ("Hips", ("hips", "hip", "pelvis")),
    ("Neck", ("neck",)),
    ("Head", ("head",)),
    ("Shoulder", ("shoulder", "collar", "clavicle", "collarbone", "shldr_clav")),
    ("ForeArm", ("forearm", "lowerarm", "lowarm", "elbow", "loarm")),
    ("Arm", ("upperarm", "uparm", "arm", "shldr")),
    ("Hand", ("hand", "palm", "wrist", "fist")),
    ("UpLeg", ("upleg", "upperleg", "thigh", "hip", "uprleg")),
    ("Leg", ("leg", "shin", "calf", "lowerleg", "lowleg", "knee", "loleg")),
    ("Foot", ("foot", "ankle")),
    ("ToeBase", ("toebase", "toe", "toes", "ball")),
    ("Spine", ("spine", "abdomen", "chest", "torso", "spine1", "spine2", "spine3", "back", "belly",
               "stomach", "waist", "upperchest", "lowerback", "upperback")),
]


def strip_prefix(name: str) -> str:
    """Remove namespace prefixes: ``mixamorig:``, ``mixamorig1:``, ``mixamorig_``, ``Armature|``."""
    n = name.strip()
    n = re.split(r"[:|]", n)[-1]
    n = re.sub(r"^mixamorig\d*_", "", n, flags=re.IGNORECASE)
    return n


def _tokens(name: str) -> list[str]:
    n = strip_prefix(name)
    # camelCase and digit boundaries; a leading single l/r followed by a capital is a side token
    n = re.sub(r"([a-z0-9])([A-Z])", r"\1 \2", n)
    n = re.sub(r"([A-Z]+)([A-Z][a-z])", r"\1 \2", n)
    n = re.sub(r"([A-Za-z])(\d)", r"\1 \2", n)
    return [t for t in re.split(r"[\s_.\-]+", n.lower()) if t]


def classify_name(name: str) -> tuple[str | None, str | None, bool]:
    """Heuristic meaning of a bone name.

    Returns ``(side, part, ignored)`` where side is ``"Left"``, ``"Right"`` or None,
    part is one of Hips/Spine/Neck/Head/Shoulder/Arm/ForeArm/Hand/UpLeg/Leg/Foot/ToeBase
    or None, and ``ignored`` says the name denotes something the 22 joints do not have
    (fingers, twist bones, end sites, IK helpers).
    """
    toks = _tokens(name)
    side = None
    rest = []
    for t in toks:
        if t in _SIDE_LEFT and side is None:
            side = "Left"
        elif t in _SIDE_RIGHT and side is None:
            side = "Right"
        elif t.isdigit():
            rest.append(t)
        else:
            rest.append(t)
    words = [t for t in rest if not t.isdigit()]
    if any(w in _IGNORE_TOKENS for w in words):
        return side, None, True
    joined = "".join(words)
    # "LeftUpLeg" -> up+leg; "LeftForeArm" -> fore+arm; try the joined form first, then each word.
    candidates = [joined] + words[::-1]
    for cand in candidates:
        for part, syns in _PART_SYNONYMS:
            if cand in syns:
                if part == "UpLeg" and cand == "hip" and side is None:
                    return side, "Hips", False
                if part in ("Hips", "Spine", "Neck", "Head") and side is not None:
                    continue
                return side, part, False
    return side, None, False


@dataclass
class JointMap:
    """How a source rig's joints correspond to the 22.

    Attributes:
        source_names: the source joint names, in source order.
        source_parents: parent index per source joint (-1 for roots).
        target_of: per source joint, the target joint (0..21) it *is* or folds into
            (its skin weights go there); -1 only when the source has no matched joint at all.
        source_of: per target joint, the matched source joint index, or -1.
        missing: target joint names with no source joint and no interpolation (reported,
            never invented: a rig with no toes has both toes here).
        interpolated: target joints with no source joint that are placed halfway between
            their matched parent and child (a rig with two spine segments gets Spine1 so).
    """

    source_names: list[str]
    source_parents: list[int]
    target_of: np.ndarray
    source_of: np.ndarray
    missing: list[str] = field(default_factory=list)
    interpolated: list[str] = field(default_factory=list)

    @property
    def matched(self) -> list[str]:
        return [JOINT_NAMES[t] for t in range(NUM_JOINTS) if self.source_of[t] >= 0]

    def weight_matrix(self) -> np.ndarray:
        """(S, 22) 0/1 matrix that sums source skin weights into the 22 joints."""
        m = np.zeros((len(self.source_names), NUM_JOINTS))
        for s, t in enumerate(self.target_of):
            if t >= 0:
                m[s, t] = 1.0
        return m


def load_name_map(path: str | Path) -> dict[str, str | None]:
    """A user YAML map ``{source_name: TargetName or null}``; target names are the 22 Mixamo names."""
    import yaml

    data = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a joint map must be a YAML mapping of source name -> target name")
    out: dict[str, str | None] = {}
    for k, v in data.items():
        if v is not None:
            v = strip_prefix(str(v))
            if v not in JOINT_INDEX:
                raise ValueError(f"{path}: unknown target joint {v!r} (expected one of the 22 Mixamo names)")
        out[str(k)] = v
    return out


def _ancestors(j: int, parents) -> list[int]:
    out = []
    while parents[j] >= 0:
        j = parents[j]
        out.append(j)
    return out


def match_skeleton(
    names: list[str], parents: list[int] | np.ndarray, user_map: dict[str, str | None] | None = None
) -> JointMap:
    """Map a source skeleton onto the 22 joints.

    Args:
        names: (S,) source joint names.
        parents: (S,) parent index per source joint, -1 for roots. Parents need not
            precede children.
        user_map: optional ``{source_name: target_name or None}`` that overrides
            every rule (None forces a fold).

    The rules, in order: the user map; exact names of known rigs (CMU, Daz); the
    heuristic side/part classifier. The spine is assigned by structure: the chain
    of joints strictly between Hips and Neck becomes Spine, Spine1, Spine2 (first,
    middle, last; extra segments fold into their kept ancestor). When a name maps to
    a target already taken, the joint nearest the root keeps it. Joints that match
    nothing fold into their nearest kept ancestor, or into the root joint when they
    have none.
    """
    parents = [int(p) for p in parents]
    S = len(names)
    if len(parents) != S:
        raise ValueError("names and parents differ in length")
    user_map = {strip_prefix(k).lower(): v for k, v in (user_map or {}).items()}
    depth = [len(_ancestors(s, parents)) for s in range(S)]
    target: list[str | None] = [None] * S
    forced: list[bool] = [False] * S
    spine_like = [False] * S
    for s, name in enumerate(names):
        key = strip_prefix(name).lower()
        if key in user_map:
            target[s] = user_map[key]
            forced[s] = True
            continue
        if key in _EXACT:
            t = _EXACT[key]
            if t == "Spine":
                spine_like[s] = True
            else:
                target[s] = t
            continue
        side, part, ignored = classify_name(name)
        if ignored or part is None:
            continue
        if part == "Spine":
            spine_like[s] = True
        elif part in ("Hips", "Neck", "Head"):
            target[s] = part
        elif side is not None:
            target[s] = side + part
    # A 'hip'-named side joint above a matched UpLeg (CMU's LHipJoint style) is an offset, not the thigh.
    for s in range(S):
        t = target[s]
        if t and t.endswith("UpLeg") and not forced[s]:
            if any(target[c] == t for c in range(S) if parents[c] == s):
                target[s] = None
    # Resolve duplicates: the joint nearest the root keeps the target.
    owner: dict[str, int] = {}
    for s in sorted(range(S), key=lambda s: (depth[s], s)):
        t = target[s]
        if t is None:
            continue
        if t in owner:
            target[s] = None
        else:
            owner[t] = s
    # Structural spine: joints strictly between Hips and Neck (or the shoulders' common parent).
    hips = owner.get("Hips")
    top = owner.get("Neck")
    if top is None:
        for sh in ("LeftShoulder", "RightShoulder", "LeftArm", "RightArm"):
            if sh in owner:
                top = owner[sh]
                break
    if hips is None and top is not None:
        # No Hips name: the root-most spine-like ancestor's parent, or the top's root.
        anc = _ancestors(top, parents)
        if anc:
            hips = anc[-1]
            target[hips] = "Hips"
            owner["Hips"] = hips
    chain: list[int] = []
    if hips is not None and top is not None:
        anc = _ancestors(top, parents)
        if hips in anc:
            chain = list(reversed(anc[: anc.index(hips)]))  # root-most first
            if top != owner.get("Neck"):
                chain = chain + [top] if target[top] is None else chain
    for s in chain:
        if target[s] in ("Spine", "Spine1", "Spine2"):
            target[s] = None
    for name in ("Spine", "Spine1", "Spine2"):
        if owner.get(name) is not None and owner[name] not in chain:
            chain = sorted(set(chain) | {owner[name]}, key=lambda s: depth[s])
        owner.pop(name, None)
    chain = [s for s in chain if not forced[s] or target[s] in ("Spine", "Spine1", "Spine2", None)]
    interpolated: list[str] = []
    if len(chain) >= 3:
        picks = {"Spine": chain[0], "Spine1": chain[len(chain) // 2], "Spine2": chain[-1]}
    elif len(chain) == 2:
        picks = {"Spine": chain[0], "Spine2": chain[1]}
        interpolated.append("Spine1")
    elif len(chain) == 1:
        picks = {"Spine2": chain[0]}
    else:
        picks = {}
    for s in chain:
        target[s] = None
    for t, s in picks.items():
        target[s] = t
        owner[t] = s
    source_of = np.full(NUM_JOINTS, -1, dtype=np.int64)
    for s in range(S):
        if target[s] is not None:
            source_of[JOINT_INDEX[target[s]]] = s
    # Folding: nearest matched ancestor, else the matched root joint.
    root_t = 0 if source_of[0] >= 0 else next((t for t in range(NUM_JOINTS) if source_of[t] >= 0), -1)
    target_of = np.full(S, -1, dtype=np.int64)
    for s in range(S):
        if target[s] is not None:
            target_of[s] = JOINT_INDEX[target[s]]
            continue
        t = -1
        for a in _ancestors(s, parents):
            if target[a] is not None:
                t = JOINT_INDEX[target[a]]
                break
        target_of[s] = t if t >= 0 else root_t
    interpolated = [n for n in interpolated if source_of[JOINT_INDEX[n]] < 0]
    missing = [JOINT_NAMES[t] for t in range(NUM_JOINTS) if source_of[t] < 0 and JOINT_NAMES[t] not in interpolated]
    return JointMap(list(names), parents, target_of, source_of, missing, interpolated)


def fill_missing_joints(positions: np.ndarray, jmap: JointMap) -> np.ndarray:
    """Place the 22 joints from source joint positions, interpolating reported gaps.

    Args:
        positions: (..., S, 3) source joint positions.
    Returns:
        (..., 22, 3) positions; joints in ``jmap.interpolated`` lie halfway between
        their parent and child; other missing joints are NaN (never invented).
    """
    positions = np.asarray(positions, dtype=np.float64)
    out = np.full(positions.shape[:-2] + (NUM_JOINTS, 3), np.nan)
    for t in range(NUM_JOINTS):
        if jmap.source_of[t] >= 0:
            out[..., t, :] = positions[..., jmap.source_of[t], :]
    for name in jmap.interpolated:
        t = JOINT_INDEX[name]
        p, c = PARENTS[t], CHILDREN[t][0]
        out[..., t, :] = 0.5 * (out[..., p, :] + out[..., c, :])
    return out
