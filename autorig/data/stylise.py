"""Stylisation: game-like proportions and outfit geometry on a bind-pose character.

Two kinds of change, both seeded:

* **Proportions** (:func:`scale_bones`): per-bone length and thickness factors.
  Joints move along their (T-pose, straight) bones; each vertex moves with its LBS
  weights, ``v' = sum_k w_k f_k(v)``, where ``f_k`` stretches the part of bone k's
  segment the vertex projects onto and scales its distance from the bone axis, so the
  skin stays attached and stretches smoothly. Leaf parts (head, hands, toes) scale
  uniformly about their joint (big heads).
* **Outfits** (:func:`add_outfit`): extra closed shells -- a loose offset shell over
  the torso (coat / armour), a skirt or robe that bridges the legs, hats, hair
  volumes, shoulder pads, backpacks. Added geometry takes the skin weights of the
  nearest body surface (:func:`autorig.geometry.mesh_ops.transfer_weights`), so it
  follows the body under LBS; rigid props (backpack, hat, shoulder pads) take them
  from the nearest surface of the part they sit on, and a skirt's weights are
  smoothed over the skirt so it does not tear between the legs.

:func:`stylise` draws a recipe from :data:`STYLE_MIX` and :data:`OUTFIT_MIX`.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from autorig.data.characters import Character, normalise_weights, to_bind_frame
from autorig.skeleton import JOINT_INDEX, NUM_JOINTS, PARENTS, TOPO_ORDER

J = JOINT_INDEX

# --------------------------------------------------------------------------------------
# Proportions
# --------------------------------------------------------------------------------------

#: The segment each joint's vertices lie along: joint -> its primary child.
#: Hips and Spine2 have several children; their own segments do not stretch (only
#: thicken), which keeps every child offset consistent with the skin around it.
_PRIMARY_CHILD = {
    J["Spine"]: J["Spine1"], J["Spine1"]: J["Spine2"], J["Neck"]: J["Head"],
    J["LeftShoulder"]: J["LeftArm"], J["LeftArm"]: J["LeftForeArm"], J["LeftForeArm"]: J["LeftHand"],
    J["RightShoulder"]: J["RightArm"], J["RightArm"]: J["RightForeArm"], J["RightForeArm"]: J["RightHand"],
    J["LeftUpLeg"]: J["LeftLeg"], J["LeftLeg"]: J["LeftFoot"], J["LeftFoot"]: J["LeftToeBase"],
    J["RightUpLeg"]: J["RightLeg"], J["RightLeg"]: J["RightFoot"], J["RightFoot"]: J["RightToeBase"],
}
_LEAVES = (J["Head"], J["LeftHand"], J["RightHand"], J["LeftToeBase"], J["RightToeBase"])


def scale_bones(char: Character, length: np.ndarray, thickness: np.ndarray) -> Character:
    """Per-bone length and thickness scaling, skin following the weights.

    Args:
        char: bind-pose character.
        length: (22,) factor on the bone ending at each joint (its offset from its
            parent); ``length[0]`` is ignored.
        thickness: (22,) factor on the distance from each joint's segment axis; for
            the leaf joints (Head, hands, toes) the uniform size of the part about the
            joint (big heads).
    Returns:
        A new character, renormalised to the bind frame (height 1, feet at 0).
    """
    length = np.asarray(length, dtype=np.float64)
    thickness = np.asarray(thickness, dtype=np.float64)
    b = char.rest_joints
    nb = b.copy()
    for j in TOPO_ORDER:
        p = PARENTS[j]
        if p >= 0:
            nb[j] = nb[p] + length[j] * (b[j] - b[p])
    v = char.rest_verts
    out = np.zeros_like(v)
    w = char.weights
    for k in range(NUM_JOINTS):
        wk = w[:, k]
        sel = wk > 0
        if not sel.any():
            continue
        d = v[sel] - b[k]
        if k in _LEAVES:
            f = nb[k] + thickness[k] * d
        elif k in _PRIMARY_CHILD:
            c = _PRIMARY_CHILD[k]
            seg = b[c] - b[k]
            L = float(np.linalg.norm(seg))
            u = seg / max(L, 1e-9)
            a = d @ u
            perp = d - a[:, None] * u
            a_new = a + (length[c] - 1.0) * np.clip(a, 0.0, L)
            f = nb[k] + a_new[:, None] * u + thickness[k] * perp
        else:
            # Hips / Spine2: thicken across the vertical axis only.
            f = nb[k] + d * np.array([thickness[k], 1.0, thickness[k]])
        out[sel] += wk[sel, None] * f
    verts, joints, _ = to_bind_frame(out, nb)
    return char.replace(rest_verts=verts, rest_joints=joints)


def _sym(values: dict[str, float]) -> np.ndarray:
    """(22,) factors from a name -> factor dict; 'Arm' style keys apply to both sides."""
    out = np.ones(NUM_JOINTS)
    for name, f in values.items():
        names = [name] if name in J else ["Left" + name, "Right" + name]
        for n in names:
            out[J[n]] = f
    return out


def _u(rng, lo, hi):
    # Ranges from a character's own landmarks can come out reversed (a short-legged alien's
    # knee above its hips' margin); numpy refuses those.
    return float(rng.uniform(min(lo, hi), max(lo, hi)))


def _style_big_head(rng):
    return {"Head": _u(rng, 0.9, 1.2)}, {"Head": _u(rng, 1.35, 1.9), "Neck": _u(rng, 1.0, 1.3)}


def _style_short_legs(rng):
    s = _u(rng, 0.6, 0.85)
    return {"Leg": s, "Foot": s}, {"UpLeg": _u(rng, 1.0, 1.25), "Leg": _u(rng, 1.0, 1.2)}


def _style_long_arms(rng):
    s = _u(rng, 1.15, 1.45)
    return {"ForeArm": s, "Hand": _u(rng, 1.05, 1.4)}, {"Hand": _u(rng, 1.0, 1.25)}


def _style_chibi(rng):
    leg = _u(rng, 0.5, 0.7)
    arm = _u(rng, 0.65, 0.85)
    t = _u(rng, 1.1, 1.4)
    return (
        {"Leg": leg, "Foot": leg, "ForeArm": arm, "Hand": arm,
         "Spine1": _u(rng, 0.75, 0.95), "Spine2": _u(rng, 0.75, 0.95)},
        {"Head": _u(rng, 1.8, 2.5), "Hand": _u(rng, 1.0, 1.3), "UpLeg": t, "Leg": t, "Arm": t, "ForeArm": t,
         "Spine": t, "Spine1": t, "Hips": t},
    )


def _style_broad_shoulders(rng):
    return (
        {"Arm": _u(rng, 1.3, 1.8)},
        {"Spine2": _u(rng, 1.1, 1.3), "Spine1": _u(rng, 1.05, 1.2), "Arm": _u(rng, 1.1, 1.4),
         "Shoulder": _u(rng, 1.1, 1.4)},
    )


def _style_heroic(rng):
    return (
        {"Leg": _u(rng, 1.05, 1.2), "Foot": _u(rng, 1.05, 1.2)},
        {"Head": _u(rng, 0.85, 0.95), "Arm": _u(rng, 1.15, 1.45), "ForeArm": _u(rng, 1.1, 1.35), "Spine2": _u(rng, 1.1, 1.3),
         "UpLeg": _u(rng, 1.05, 1.3)},
    )


def _style_big_hands_feet(rng):
    # Leaf parts scale about their joint; a foot also lengthens (toe offset) and thickens about its axis.
    foot = _u(rng, 1.15, 1.5)
    return ({"ToeBase": foot},
            {"Hand": _u(rng, 1.3, 1.8), "Foot": foot, "ToeBase": _u(rng, 1.1, 1.4)})


def _style_random(rng):
    length = {n: _u(rng, 0.85, 1.2) for n in ("Spine", "Spine1", "Spine2", "Neck", "Head", "Shoulder",
                                               "Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot")}
    thick = {n: _u(rng, 0.85, 1.3) for n in ("Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "Arm",
                                              "ForeArm", "UpLeg", "Leg")}
    return length, thick


#: Proportion styles and their probabilities among stylised characters.
STYLE_MIX: dict[str, tuple[float, Any]] = {
    "none": (0.15, None),
    "big_head": (0.15, _style_big_head),
    "short_legs": (0.1, _style_short_legs),
    "long_arms": (0.1, _style_long_arms),
    "chibi": (0.15, _style_chibi),
    "broad_shoulders": (0.1, _style_broad_shoulders),
    "heroic": (0.1, _style_heroic),
    "random": (0.15, _style_random),
}


# --------------------------------------------------------------------------------------
# Outfit geometry
# --------------------------------------------------------------------------------------


def _vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    fn = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    n = np.zeros_like(verts)
    for i in range(3):
        np.add.at(n, faces[:, i], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _smooth(values: np.ndarray, faces: np.ndarray, iters: int) -> np.ndarray:
    """Umbrella-average per-vertex values over the mesh graph ``iters`` times."""
    import scipy.sparse as sp

    V = len(values)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(V, V)).tocsr()
    A.data[:] = 1.0
    deg = np.asarray(A.sum(1)).ravel()
    out = values
    for _ in range(iters):
        out = 0.5 * out + 0.5 * (A @ out) / np.maximum(deg, 1)[:, None]
    return out


def thick_shell(verts: np.ndarray, faces: np.ndarray, region: np.ndarray, outer: float, inner: float,
                smooth_iters: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A closed cloth layer over a region of a surface.

    The region's faces are offset along smoothed vertex normals to ``outer`` and
    ``inner`` distances; the two sheets are stitched along the region's boundary so
    the result is watertight.

    Args:
        verts: (V, 3); faces: (F, 3); region: (V,) bool, vertices to cover.
        outer, inner: offsets along the normal (outer > inner).
    Returns:
        (verts (2V', 3), faces) of the shell.
    """
    keep = region[faces].all(1)
    f = faces[keep]
    used = np.unique(f)
    if len(used) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    f = remap[f]
    v = verts[used]
    n = _smooth(_vertex_normals(verts, faces)[used], f, smooth_iters)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    vo = v + outer * n
    vi = v + inner * n
    m = len(v)
    faces_out = [f, f[:, ::-1] + m]
    # Boundary edges: directed edges whose reverse is not in the patch.
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = e[:, 0] * m + e[:, 1]
    rkey = e[:, 1] * m + e[:, 0]
    boundary = e[~np.isin(key, rkey)]
    if len(boundary):
        a, b = boundary[:, 0], boundary[:, 1]
        faces_out.append(np.stack([b, a, a + m], 1))
        faces_out.append(np.stack([b, a + m, b + m], 1))
    return np.concatenate([vo, vi]), np.concatenate(faces_out)


def _ring_tube(rings_outer: list[np.ndarray], rings_inner: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """A closed tube from matching outer/inner rings (each (S, 3), top to bottom)."""
    S = len(rings_outer[0])
    R = len(rings_outer)
    verts = np.concatenate(rings_outer + rings_inner)
    faces = []
    i = np.arange(S)
    j = (i + 1) % S

    def band(r0, r1, flip):
        a, b, c, d = r0 + i, r0 + j, r1 + i, r1 + j
        t1, t2 = np.stack([a, c, b], 1), np.stack([b, c, d], 1)
        return [t1[:, ::-1], t2[:, ::-1]] if flip else [t1, t2]

    for r in range(R - 1):
        faces += band(r * S, (r + 1) * S, False)
        faces += band(R * S + r * S, R * S + (r + 1) * S, True)
    # Close top and bottom rims between the outer and inner surfaces.
    faces += band(R * S, 0, False)
    faces += band((R - 1) * S, R * S + (R - 1) * S, False)
    return verts, np.concatenate(faces)


def _fix_orientation(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Flip all faces if the closed mesh's signed volume is negative."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum()
    return faces[:, ::-1].copy() if vol < 0 else faces


def _part_points(char: Character, joints: list[int], thr: float = 0.5) -> np.ndarray:
    sel = char.weights[:, joints].sum(1) > thr
    return char.rest_verts[sel]


def _coat(char, rng):
    w = char.weights
    torso = [J[n] for n in ("Hips", "Spine", "Spine1", "Spine2", "LeftShoulder", "RightShoulder")]
    region = w[:, torso].sum(1) > 0.5
    if rng.random() < 0.7:  # sleeves
        region |= w[:, [J["LeftArm"], J["RightArm"]]].sum(1) > 0.5
        if rng.random() < 0.4:
            region |= w[:, [J["LeftForeArm"], J["RightForeArm"]]].sum(1) > 0.5
    if rng.random() < 0.5:  # long coat over the thighs
        region |= w[:, [J["LeftUpLeg"], J["RightUpLeg"]]].sum(1) > 0.5
    region &= char.rest_verts[:, 1] < char.rest_joints[J["Neck"], 1]
    gap = _u(rng, 0.006, 0.02)
    th = _u(rng, 0.004, 0.015)
    return thick_shell(char.rest_verts, char.faces, region, gap + th, gap)


def _skirt_rings(char, rng, S: int = 32, R: int = 14) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Outer and inner rings (each (S, 3), hips down) of a flared skirt around both legs."""
    b = char.rest_joints
    v = char.rest_verts
    top = b[J["Hips"], 1] + _u(rng, -0.02, 0.06)
    knee = b[J["LeftLeg"], 1]
    ankle = b[J["LeftFoot"], 1]
    bottom = _u(rng, ankle + 0.02, knee + 0.05) if rng.random() < 0.6 else _u(rng, knee - 0.05, knee + 0.1)
    ys = np.linspace(top, bottom, R)
    legs = v[(char.weights[:, [J["Hips"], J["LeftUpLeg"], J["RightUpLeg"], J["LeftLeg"], J["RightLeg"],
                              J["Spine"]]].sum(1) > 0.5)]
    flare = _u(rng, 0.0, 0.08)
    th = _u(rng, 0.006, 0.015)
    ang = np.linspace(0, 2 * np.pi, S, endpoint=False)
    outer, inner = [], []
    for r, y in enumerate(ys):
        band = legs[np.abs(legs[:, 1] - y) < 0.03]
        if len(band) == 0:
            band = legs
        cx, cz = 0.5 * (band[:, 0].max() + band[:, 0].min()), 0.5 * (band[:, 2].max() + band[:, 2].min())
        rx = 0.5 * (band[:, 0].max() - band[:, 0].min())
        rz = 0.5 * (band[:, 2].max() - band[:, 2].min())
        t = r / (R - 1)
        # An ellipse around the whole cross-section (two legs included) that flares out.
        ex = rx * 1.15 + 0.01 + flare * t
        ez = rz * 1.2 + 0.01 + flare * t
        ring = np.stack([cx + ex * np.cos(ang), np.full(S, y), cz + ez * np.sin(ang)], 1)
        ringi = np.stack([cx + (ex - th) * np.cos(ang), np.full(S, y), cz + (ez - th) * np.sin(ang)], 1)
        outer.append(ring)
        inner.append(ringi)
    return outer, inner


def _skirt(char, rng):
    outer, inner = _skirt_rings(char, rng)
    verts, faces = _ring_tube(outer, inner)
    return verts, _fix_orientation(verts, faces)


def _head_frame(char):
    hv = _part_points(char, [J["Head"]], 0.8)
    lo, hi = hv.min(0), hv.max(0)
    return 0.5 * (lo + hi), 0.5 * (hi - lo), hi[1]


def _hat(char, rng):
    import trimesh

    c, r, top = _head_frame(char)
    kind = rng.choice(["top_hat", "helmet", "cone", "cap"])
    rad = max(r[0], r[2])
    if kind == "top_hat":
        h = _u(rng, 0.06, 0.12)
        crown = trimesh.creation.cylinder(radius=rad * _u(rng, 0.85, 1.0), height=h, sections=24)
        crown.apply_translation([c[0], top - 0.01 + h / 2, c[2]])
        brim = trimesh.creation.cylinder(radius=rad * _u(rng, 1.4, 1.8), height=0.008, sections=24)
        brim.apply_translation([c[0], top - 0.01, c[2]])
        m = trimesh.util.concatenate([crown, brim])
    elif kind == "helmet":
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.apply_scale([r[0] * 1.2, r[1] * 1.05, r[2] * 1.2])
        m.apply_translation([c[0], c[1] + r[1] * 0.25, c[2]])
    elif kind == "cone":
        h = _u(rng, 0.08, 0.2)
        m = trimesh.creation.cone(radius=rad * _u(rng, 1.0, 1.3), height=h, sections=24)
        m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
        m.apply_translation([c[0], top - 0.03, c[2]])
    else:
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.apply_scale([r[0] * 1.12, r[1] * 0.6, r[2] * 1.15])
        m.apply_translation([c[0], top - r[1] * 0.35, c[2] + 0.01])
    return np.asarray(m.vertices), np.asarray(m.faces), str(kind)


def _hair(char, rng):
    import trimesh

    c, r, top = _head_frame(char)
    m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    long_hair = rng.random() < 0.5
    v = np.asarray(m.vertices).copy()
    sx, sy, sz = r[0] * _u(rng, 1.1, 1.35), r[1] * _u(rng, 1.05, 1.25), r[2] * _u(rng, 1.1, 1.3)
    v *= [sx, sy, sz]
    v += [c[0], c[1] + 0.1 * r[1], c[2] - 0.15 * r[2]]
    if long_hair:
        # Pull the back-lower half down over the neck and shoulders.
        back = (v[:, 2] < c[2]) & (v[:, 1] < c[1])
        drop = _u(rng, 0.05, 0.18)
        v[back, 1] -= drop * (c[1] - v[back, 1]) / max(r[1], 1e-6)
    return v, np.asarray(m.faces), "long" if long_hair else "short"


def _shoulder_pads(char, rng):
    import trimesh

    parts = []
    size = _u(rng, 0.03, 0.06)
    for side in ("Left", "Right"):
        p = char.rest_joints[J[side + "Arm"]]
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.apply_scale([size * 1.2, size * 0.6, size])
        m.apply_translation([p[0], p[1] + size * 0.55, p[2]])
        parts.append(m)
    m = trimesh.util.concatenate(parts)
    return np.asarray(m.vertices), np.asarray(m.faces)


def _backpack(char, rng):
    import trimesh

    v = char.rest_verts
    b = char.rest_joints
    torso = _part_points(char, [J["Spine1"], J["Spine2"]], 0.5)
    back_z = torso[:, 2].min() if len(torso) else b[J["Spine1"], 2] - 0.05
    w = _u(rng, 0.12, 0.2)
    h = _u(rng, 0.14, 0.22)
    d = _u(rng, 0.05, 0.09)
    m = trimesh.creation.box(extents=[w, h, d])
    y = 0.5 * (b[J["Spine1"], 1] + b[J["Spine2"], 1])
    m.apply_translation([b[J["Spine1"], 0], y, back_z - d / 2 + 0.005])
    # Subdivide so the box deforms smoothly where it takes blended weights.
    m = m.subdivide().subdivide()
    return np.asarray(m.vertices), np.asarray(m.faces)


#: Outfit items and the probability that a stylised character gets each.
OUTFIT_MIX: dict[str, float] = {
    "coat": 0.35,
    "skirt": 0.25,
    "hat": 0.25,
    "hair": 0.35,
    "shoulder_pads": 0.15,
    "backpack": 0.2,
}


#: Body parts whose surface rigid outfit items take their weights from.
_ATTACH = {
    "backpack": ("Spine", "Spine1", "Spine2"),
    "hat": ("Head",),
    "shoulder_pads": ("LeftShoulder", "RightShoulder", "LeftArm", "RightArm", "Spine2"),
}


def add_outfit(char: Character, items: list[str], rng: np.random.Generator,
               rebind: bool = True) -> tuple[Character, dict]:
    """Append outfit shells; each takes the weights of the nearest body surface.

    Args:
        char: bind-pose character (the body).
        items: names from :data:`OUTFIT_MIX`.
        rebind: renormalise to the bind frame (height 1, feet at 0) afterwards; without
            it the body's vertices and joints are returned exactly as given.
    Returns:
        (character with the added shells, recipe details).
    """
    from autorig.geometry.mesh_ops import transfer_weights

    details: dict[str, Any] = {}
    verts = [char.rest_verts]
    faces = [char.faces]
    weights = [char.weights]
    n = len(char.rest_verts)
    for item in items:
        smooth = 0
        if item == "coat":
            v, f = _coat(char, rng)
        elif item == "skirt":
            v, f = _skirt(char, rng)
            smooth = 6  # a skirt spans both legs; smoothing its weights keeps it from tearing between them
        elif item == "hat":
            v, f, kind = _hat(char, rng)
            details["hat"] = kind
        elif item == "hair":
            v, f, kind = _hair(char, rng)
            details["hair"] = kind
        elif item == "shoulder_pads":
            v, f = _shoulder_pads(char, rng)
        elif item == "backpack":
            v, f = _backpack(char, rng)
        else:
            raise ValueError(f"unknown outfit item {item!r}")
        if len(v) == 0:
            continue
        # Rigid props take the weights of the body part they sit on, not of whatever limb
        # happens to be closer in the T-pose (a backpack corner near an arm would stretch).
        faces_src = char.faces
        if item in _ATTACH:
            part = char.weights[:, [J[n] for n in _ATTACH[item]]].sum(1) > 0.5
            sub = faces_src[part[faces_src].all(1)]
            if len(sub):
                faces_src = sub
        w = transfer_weights(char.rest_verts, faces_src, char.weights, v)
        w = normalise_weights(w)
        if smooth:
            w = normalise_weights(_smooth(w, f, smooth))
        verts.append(v)
        faces.append(np.asarray(f, dtype=np.int64) + n)
        weights.append(w)
        n += len(v)
    V = np.concatenate(verts)
    F = np.concatenate(faces)
    W = normalise_weights(np.concatenate(weights))
    if not rebind:
        return char.replace(rest_verts=V, faces=F, weights=W), details
    bverts, bjoints, _ = to_bind_frame(V, char.rest_joints)
    return char.replace(rest_verts=bverts, faces=F, weights=W, rest_joints=bjoints), details


def draw_recipe(rng: np.random.Generator, style_mix: dict | None = None,
                outfit_mix: dict[str, float] | None = None) -> dict[str, Any]:
    """A random stylisation recipe: a proportion style and a set of outfit items."""
    style_mix = style_mix or {k: p for k, (p, _) in STYLE_MIX.items()}
    outfit_mix = OUTFIT_MIX if outfit_mix is None else outfit_mix
    names = list(style_mix)
    p = np.array([style_mix[n] for n in names], dtype=np.float64)
    style = names[int(rng.choice(len(names), p=p / p.sum()))]
    items = [k for k, prob in outfit_mix.items() if rng.random() < prob]
    if "hat" in items and "hair" in items and rng.random() < 0.5:
        items.remove("hair")
    if style == "none" and not items:
        items = ["coat"]
    return {"style": style, "outfit": items}


def stylise(char: Character, rng: np.random.Generator, recipe: dict | None = None) -> Character:
    """A stylised copy of ``char``: proportions, then outfit (recipe drawn when not given)."""
    recipe = dict(recipe or draw_recipe(rng))
    out = char
    style = recipe.get("style", "none")
    if style != "none":
        fn = STYLE_MIX[style][1]
        length, thick = fn(rng)
        recipe["length"] = {k: round(v, 4) for k, v in length.items()}
        recipe["thickness"] = {k: round(v, 4) for k, v in thick.items()}
        out = scale_bones(out, _sym(length), _sym(thick))
    details = {}
    if recipe.get("outfit"):
        out, details = add_outfit(out, list(recipe["outfit"]), rng)
    recipe.update(details)
    meta = dict(char.meta)
    meta["stylisation"] = recipe
    return out.replace(id=char.id, stylised=True, source=char.source + "+stylised", meta=meta)
