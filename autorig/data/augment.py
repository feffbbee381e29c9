"""Game-asset mesh randomisation of a bind-pose character (issue 12, part 4).

The networks learn from MakeHuman-like bodies (anny) while users bring game
characters: eyes, hair cards, hats, belts and pads as separate shells, open seams,
300-28K vertices, triangle soups, single-sided capes and skirts, big heads. Each
function here is a pure function ``(Character, rng, ...) -> (Character, record)``
that moves a character toward such assets while keeping the ground truth exact:

* the augmented rest mesh with its weights *is* the ground truth -- the builder
  poses it by LBS -- so every new vertex gets weights from the body surface it sits
  on (closest-point barycentric transfer, :func:`autorig.geometry.mesh_ops.transfer_weights`,
  restricted to the body part the item belongs to and smoothed over the item where it
  spans joints); eyes are rigid on the Head;
* shells, sheets, holes, decimation and soups leave the joints (and the body's own
  vertices) exactly where they were; only :func:`game_proportions` and
  :func:`nonuniform_scale` move joints, and they move mesh and joints together.

New geometry is appended after the body's vertices, so ``verts[:V_body]`` is the
body. :func:`augment_character` draws a recipe from the ``augment:`` config section
(:data:`DEFAULTS`) and applies it; the builder calls it once per character, before
the one decimation, so all poses of a shard share one augmented rest mesh.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from autorig.data.characters import Character, normalise_weights, to_bind_frame
from autorig.skeleton import JOINT_INDEX

J = JOINT_INDEX

#: The ``augment:`` config section's keys and defaults. ``prob`` gates the whole
#: recipe per character; the others are independent per-item probabilities among the
#: augmented characters. Proportion changes hit rigged characters with probability
#: ``proportions * proportions_rigged`` (they already have game proportions, and their
#: own weights, which bone scaling follows, are less regular than anny's).
DEFAULTS: dict[str, Any] = {
    "prob": 0.6,
    "shells": 0.5,
    "holes": 0.3,
    "lowpoly": 0.5,
    "lowpoly_range": [300, 8000],
    "soup": 0.2,
    "sheets": 0.3,
    "proportions": 0.4,
    "proportions_rigged": 0.5,
    "nonuniform_scale": 0.3,
    "nonuniform_range": [0.85, 1.15],
}

#: Per-item probabilities inside :func:`add_shells` and :func:`add_sheets` (at least one is drawn).
SHELL_MIX: dict[str, float] = {"eyes": 0.5, "hair_cards": 0.35, "hat": 0.3, "belt": 0.35, "shoulder_pads": 0.25}
SHEET_MIX: dict[str, float] = {"cape": 0.4, "skirt": 0.35, "long_hair": 0.35}

_TORSO = ("Hips", "Spine", "Spine1", "Spine2", "Neck", "LeftShoulder", "RightShoulder")
_UPPER = ("Head", "Neck", "Spine2", "LeftShoulder", "RightShoulder")
_LEGS = ("Hips", "Spine", "LeftUpLeg", "RightUpLeg", "LeftLeg", "RightLeg")


def _u(rng, lo, hi) -> float:
    # Ranges from a character's own landmarks can come out reversed (a short-legged alien's
    # knee above its hips' margin); numpy refuses those.
    return float(rng.uniform(min(lo, hi), max(lo, hi)))


# --------------------------------------------------------------------------------------
# Weights and mesh assembly
# --------------------------------------------------------------------------------------


def _part_mask(char: Character, parts, thr: float = 0.5) -> np.ndarray:
    """(V,) bool: vertices whose weight on the named joints exceeds ``thr``."""
    return char.weights[:, [J[n] for n in parts]].sum(1) > thr


def attach_weights(char: Character, points: np.ndarray, faces: np.ndarray | None = None,
                   parts=None, smooth: int = 0) -> np.ndarray:
    """Skin weights for new geometry from the body surface it sits on.

    Args:
        char: the body.
        points: (N, 3) new vertices; faces: (F, 3) their triangles (for smoothing).
        parts: joint names; only the body faces mostly weighted to them are the source
            (a hair card behind the neck must not take a hand's weights in the T-pose).
        smooth: umbrella-smoothing iterations over the new geometry's own graph, for
            items spanning joints (a cape over spine and hips would otherwise crease).
    Returns:
        (N, 22) rows summing to 1, non-negative.
    """
    from autorig.data.stylise import _smooth
    from autorig.geometry.mesh_ops import transfer_weights

    src = char.faces
    if parts:
        m = _part_mask(char, parts)
        sub = src[m[src].all(1)]
        if len(sub):
            src = sub
    w = normalise_weights(transfer_weights(char.rest_verts, src, char.weights, points))
    if smooth and faces is not None and len(faces):
        w = normalise_weights(_smooth(w, np.asarray(faces, dtype=np.int64), smooth))
    return w


def _append(char: Character, v: np.ndarray, f: np.ndarray, w: np.ndarray) -> Character:
    n = char.num_vertices
    return char.replace(rest_verts=np.concatenate([char.rest_verts, v]),
                        faces=np.concatenate([char.faces, np.asarray(f, dtype=np.int64) + n]),
                        weights=np.concatenate([char.weights, w]))


def _grid_faces(R: int, C: int, wrap: bool = False) -> np.ndarray:
    """Triangles of an R x C vertex grid (row-major); ``wrap`` closes the columns into a tube."""
    i = np.arange(C if wrap else C - 1)
    j = (i + 1) % C
    out = []
    for r in range(R - 1):
        a, b, c, d = r * C + i, r * C + j, (r + 1) * C + i, (r + 1) * C + j
        out += [np.stack([a, c, b], 1), np.stack([b, c, d], 1)]
    return np.concatenate(out).astype(np.int64)


def _back_profile(char: Character, xs: np.ndarray, ys: np.ndarray, parts, gap: float) -> np.ndarray:
    """(R, C) z of a sheet hanging behind the body: behind the rearmost body point of each
    (x, y) cell and of every cell above it, so it falls straight from the shoulder
    blades past the buttocks instead of following the small of the back."""
    pts = char.rest_verts[_part_mask(char, parts)]
    if len(pts) == 0:
        pts = char.rest_verts
    z = np.full((len(ys), len(xs)), np.nan)
    for r, y in enumerate(ys):
        row = pts[np.abs(pts[:, 1] - y) < 0.03]
        for c, x in enumerate(xs):
            cell = row[np.abs(row[:, 0] - x) < 0.035]
            if len(cell):
                z[r, c] = cell[:, 2].min()
    fallback = np.nanmin(z) if np.isfinite(z).any() else pts[:, 2].min()
    z = np.where(np.isfinite(z), z, fallback)
    return np.minimum.accumulate(z, axis=0) - gap


# --------------------------------------------------------------------------------------
# Separate shells
# --------------------------------------------------------------------------------------


def _head(char: Character):
    """Head points, centre, half-extent and top (None when the rig has almost no head)."""
    hv = char.rest_verts[char.weights[:, J["Head"]] > 0.8]
    if len(hv) < 8:
        return None
    lo, hi = hv.min(0), hv.max(0)
    return hv, 0.5 * (lo + hi), 0.5 * (hi - lo), hi[1]


def _eyes(char, rng):
    import trimesh

    h = _head(char)
    if h is None:
        return None
    hv, c, r, _ = h
    rad = r[0] * _u(rng, 0.12, 0.2)
    y = c[1] + r[1] * _u(rng, -0.05, 0.2)
    dx = r[0] * _u(rng, 0.3, 0.45)
    sub = int(rng.integers(1, 3))
    parts = []
    for side in (1.0, -1.0):
        x = c[0] + side * dx
        near = hv[(np.abs(hv[:, 0] - x) < 0.35 * r[0]) & (np.abs(hv[:, 1] - y) < 0.35 * r[1])]
        front = near[:, 2].max() if len(near) else c[2] + r[2]
        # Partly sunk into the face, as game eyes are: their back half overlaps the head shell.
        m = trimesh.creation.icosphere(subdivisions=sub, radius=rad)
        m.apply_translation([x, y, front - rad * _u(rng, 0.2, 0.7)])
        parts.append(m)
    m = trimesh.util.concatenate(parts)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    # Rigid on the head: exactly the Head joint, so they move exactly with it.
    w = np.zeros((len(v), char.weights.shape[1]))
    w[:, J["Head"]] = 1.0
    return v, f, w, {"radius": round(rad, 4)}


def _hair_cards(char, rng):
    h = _head(char)
    if h is None:
        return None
    hv, c, r, _ = h
    roots = hv[(hv[:, 1] > c[1] - 0.1 * r[1]) & (hv[:, 2] < c[2] + 0.3 * r[2])]
    if len(roots) == 0:
        roots = hv
    n = int(rng.integers(8, 26))
    rows = 4
    length = 2 * r[1] * _u(rng, 0.35, 1.3)
    width = r[0] * _u(rng, 0.25, 0.5)
    verts, faces = [], []
    for k, p in enumerate(roots[rng.choice(len(roots), size=n, replace=len(roots) < n)]):
        o = p - c
        o[1] = max(o[1], 0.0) * 0.5
        o /= max(np.linalg.norm(o), 1e-9)
        d = np.array([0.0, -1.0, 0.0]) + 0.3 * np.array([o[0], 0.0, o[2]])
        d /= np.linalg.norm(d)
        a = np.cross(d, o)
        a /= max(np.linalg.norm(a), 1e-9)
        t = np.linspace(0.0, 1.0, rows + 1)
        # Lifted off the scalp and bowing outward as it falls, so it clears the head.
        centre = p + o * (0.004 + 0.35 * r[0] * t[:, None] ** 1.5) + d * (length * t[:, None])
        half = 0.5 * width * (1.0 - 0.5 * t[:, None])
        strip = np.stack([centre - half * a, centre + half * a], 1).reshape(-1, 3)
        verts.append(strip)
        faces.append(_grid_faces(rows + 1, 2) + k * 2 * (rows + 1))
    v, f = np.concatenate(verts), np.concatenate(faces)
    w = attach_weights(char, v, f, parts=_UPPER, smooth=3)
    return v, f, w, {"cards": n, "length": round(length, 4)}


def _belt(char, rng):
    from autorig.data.stylise import _fix_orientation, _ring_tube

    b = char.rest_joints
    y0 = b[J["Hips"], 1] + _u(rng, -0.02, 0.06)
    hgt = _u(rng, 0.02, 0.05)
    gap = _u(rng, 0.003, 0.012)
    th = _u(rng, 0.005, 0.012)
    pts = char.rest_verts[_part_mask(char, _LEGS)]
    band = pts[np.abs(pts[:, 1] - y0) < max(hgt, 0.02)]
    if len(band) < 8:
        return None
    cx = 0.5 * (band[:, 0].max() + band[:, 0].min())
    cz = 0.5 * (band[:, 2].max() + band[:, 2].min())
    S = 32
    ang = np.linspace(0, 2 * np.pi, S, endpoint=False)
    # The body's radius per angular bin around the waist (convex over empty bins).
    phi = np.arctan2(band[:, 2] - cz, band[:, 0] - cx) % (2 * np.pi)
    rad = np.hypot(band[:, 0] - cx, band[:, 2] - cz)
    bins = (phi / (2 * np.pi) * S).astype(int) % S
    rmax = np.zeros(S)
    np.maximum.at(rmax, bins, rad)
    rmax = np.maximum(rmax, np.maximum(np.roll(rmax, 1), np.roll(rmax, -1)) * 0.9)
    rmax = np.where(rmax > 0, rmax, rad.max())
    outer, inner = [], []
    for y in np.linspace(y0 + hgt / 2, y0 - hgt / 2, 3):
        for ring_list, rr in ((outer, rmax + gap + th), (inner, rmax + gap)):
            ring_list.append(np.stack([cx + rr * np.cos(ang), np.full(S, y), cz + rr * np.sin(ang)], 1))
    v, f = _ring_tube(outer, inner)
    f = _fix_orientation(v, f)
    w = attach_weights(char, v, f, parts=("Hips", "Spine"), smooth=3)
    return v, f, w, {"height": round(hgt, 4)}


_SHELL_BUILDERS = {"eyes": _eyes, "hair_cards": _hair_cards, "belt": _belt}


def add_shells(char: Character, rng: np.random.Generator, items: list[str] | None = None) -> tuple[Character, dict]:
    """Separate closed or card shells on the body: eyes, hair cards, hats, belts, shoulder pads.

    Hats and shoulder pads are :func:`autorig.data.stylise.add_outfit`'s items (without
    its bind-frame renormalisation); the rest are built here. Joints and the body's
    vertices are unchanged; the new vertices are appended.

    Args:
        char: bind-pose character; items: names from :data:`SHELL_MIX` (drawn when None).
    Returns:
        (character, {"shells": [applied items], item: details}).
    """
    from autorig.data.stylise import add_outfit

    if items is None:
        items = [k for k, p in SHELL_MIX.items() if rng.random() < p] or [str(rng.choice(list(SHELL_MIX)))]
    out, rec = char, {"shells": []}
    for item in items:
        if item in ("hat", "shoulder_pads"):
            out, det = add_outfit(out, [item], rng, rebind=False)
            rec.update(det)
        else:
            res = _SHELL_BUILDERS[item](out, rng)
            if res is None:
                continue
            v, f, w, det = res
            out = _append(out, v, f, w)
            rec[item] = det
        rec["shells"].append(item)
    return out, rec


# --------------------------------------------------------------------------------------
# Thin single-layer sheets
# --------------------------------------------------------------------------------------


def _cape(char, rng):
    b = char.rest_joints
    half = 0.5 * abs(b[J["LeftArm"], 0] - b[J["RightArm"], 0]) * _u(rng, 0.8, 1.15)
    y0 = b[J["Neck"], 1] - _u(rng, 0.0, 0.03)
    knee = b[J["LeftLeg"], 1]
    y1 = _u(rng, b[J["LeftFoot"], 1] + 0.04, knee) if rng.random() < 0.6 else _u(rng, knee, b[J["Hips"], 1] - 0.08)
    R, C = int(rng.integers(10, 17)), int(rng.integers(7, 12))
    ys = np.linspace(y0, y1, R)
    xs = np.linspace(-half, half, C) + b[J["Spine2"], 0]
    t = np.linspace(0.0, 1.0, R)[:, None]
    z = _back_profile(char, xs, ys, _TORSO + ("LeftUpLeg", "RightUpLeg", "LeftLeg", "RightLeg"),
                      _u(rng, 0.008, 0.02))
    z = z - _u(rng, 0.0, 0.08) * t ** 2
    widen = 1.0 + _u(rng, 0.0, 0.5) * t
    X = (xs[None, :] - b[J["Spine2"], 0]) * widen + b[J["Spine2"], 0]
    v = np.stack([X, np.broadcast_to(ys[:, None], X.shape), z], -1).reshape(-1, 3)
    f = _grid_faces(R, C)
    # Upper spine mostly: the torso's surface only, smoothed so the cape swings as one piece.
    w = attach_weights(char, v, f, parts=_TORSO, smooth=12)
    return v, f, w, {"rows": R, "cols": C, "bottom": round(float(y1), 4)}


def _skirt_sheet(char, rng):
    from autorig.data.stylise import _skirt_rings

    outer, _ = _skirt_rings(char, rng)
    v = np.concatenate(outer)
    f = _grid_faces(len(outer), len(outer[0]), wrap=True)
    # Heavier smoothing than the closed skirt's: a single layer between the legs shows every crease.
    w = attach_weights(char, v, f, smooth=25)
    return v, f, w, {"rows": len(outer)}


def _long_hair(char, rng):
    h = _head(char)
    if h is None:
        return None
    hv, c, r, _ = h
    b = char.rest_joints
    y_top = c[1] + r[1] * _u(rng, 0.3, 0.75)
    y_bot = b[J["Spine2"], 1] - _u(rng, -0.05, 0.15)
    R, C = int(rng.integers(10, 16)), int(rng.integers(9, 15))
    th0 = _u(rng, -0.35, 0.1)
    ang = np.linspace(th0, np.pi - th0, C)
    ys = np.linspace(y_top, y_bot, R)
    gap = _u(rng, 0.006, 0.02)
    rx, rz = r[0] * 1.1 + gap, r[2] * 1.1 + gap
    # A dome over the back of the skull, then straight down behind the neck and back.
    dome = np.sqrt(np.clip(1.0 - ((ys - c[1]) / (1.15 * r[1])) ** 2, 0.35 ** 2, 1.0))
    dome = np.where(ys < c[1], 1.0, dome)[:, None]
    X = c[0] + rx * dome * np.cos(ang)[None, :]
    Z = c[2] - rz * dome * np.sin(ang)[None, :]
    Y = np.broadcast_to(ys[:, None], X.shape)
    behind = _back_profile(char, X[-1], ys, _TORSO, gap)
    Z = np.where(Y < c[1] - r[1], np.minimum(Z, behind), Z)
    v = np.stack([X, Y, Z], -1).reshape(-1, 3)
    f = _grid_faces(R, C)
    w = attach_weights(char, v, f, parts=_UPPER, smooth=15)
    return v, f, w, {"rows": R, "cols": C}


_SHEET_BUILDERS = {"cape": _cape, "skirt": _skirt_sheet, "long_hair": _long_hair}


def add_sheets(char: Character, rng: np.random.Generator, items: list[str] | None = None) -> tuple[Character, dict]:
    """Single-layer open sheets: a cape down the back, a skirt, a long-hair sheet.

    Zero-thickness surfaces with open borders, like game cloth and hair planes. Joints
    and body vertices are unchanged.

    Args:
        items: names from :data:`SHEET_MIX` (drawn when None).
    Returns:
        (character, {"sheets": [applied items], item: details}).
    """
    if items is None:
        items = [k for k, p in SHEET_MIX.items() if rng.random() < p] or [str(rng.choice(list(SHEET_MIX)))]
    out, rec = char, {"sheets": []}
    for item in items:
        res = _SHEET_BUILDERS[item](out, rng)
        if res is None:
            continue
        v, f, w, det = res
        out = _append(out, v, f, w)
        rec["sheets"].append(item)
        rec[item] = det
    return out, rec


# --------------------------------------------------------------------------------------
# Topology: holes, low poly, soups
# --------------------------------------------------------------------------------------


def _drop_faces(char: Character, keep_faces: np.ndarray) -> Character:
    f = char.faces[keep_faces]
    used = np.zeros(char.num_vertices, dtype=bool)
    used[f.ravel()] = True
    remap = np.cumsum(used) - 1
    return char.replace(rest_verts=char.rest_verts[used], faces=remap[f], weights=char.weights[used])


#: Where seams open in game meshes: neck, wrists, ankles (joint names), or anywhere.
HOLE_SITES = ("Neck", "LeftHand", "RightHand", "LeftFoot", "RightFoot", "random")


def _thickness(verts: np.ndarray, faces: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(N,) local thickness of the part under each triangle.

    A ray from the centroid along either normal direction meets the surface again; the
    side with an odd number of crossings points into the solid (parity, whatever the
    winding). The largest ball centred midway along that ray that touches no surface
    has the part's local radius (a ray along a foot's length would give the foot's
    length, the ball its height). Where parity cannot tell (open or overlapping
    shells), the smaller side counts; 0 where neither ray hits (an open sheet).
    """
    import trimesh

    from autorig.geometry.mesh_ops import closest_surface_points

    mesh = trimesh.Trimesh(verts, faces, process=False)
    t = verts[faces[tri]]
    c = t.mean(1)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    eps = 1e-6
    origins = np.concatenate([c + eps * n, c - eps * n])
    dirs = np.concatenate([n, -n])
    loc, ray, _ = trimesh.ray.ray_triangle.RayMeshIntersector(mesh).intersects_location(
        origins, dirs, multiple_hits=True)
    dist = np.linalg.norm(loc - origins[ray], axis=1)
    ok = dist > 1e-5
    first = np.full(len(origins), np.inf)
    np.minimum.at(first, ray[ok], dist[ok])
    hits = np.bincount(ray[ok], minlength=len(origins))
    ball = np.full(len(origins), np.inf)
    hit = np.isfinite(first)
    if hit.any():
        mid = origins[hit] + dirs[hit] * (0.5 * first[hit, None])
        near, _ = closest_surface_points(verts, faces, mid)
        ball[hit] = 2.0 * np.linalg.norm(near - mid, axis=1)
    N = len(tri)
    odd = hits % 2 == 1
    a, b = ball[:N], ball[N:]
    out = np.minimum(a, b)
    out = np.where(odd[:N] & ~odd[N:], a, out)
    out = np.where(odd[N:] & ~odd[:N], b, out)
    return np.where(np.isfinite(out), out, 0.0)


def hole_min_thickness(sdf_resolution: int) -> float:
    """The thinnest part (bind units, height 1) that keeps its inside at an SDF resolution
    with a hole in it: a core two voxels clear of the half-voxel shell on both sides
    (about 5 voxels across); the network frame's cube spans about 1.1 bind units."""
    return 5.0 * 1.1 / float(sdf_resolution)


def punch_holes(char: Character, rng: np.random.Generator, count: int | None = None,
                radius: tuple[float, float] = (0.008, 0.025), tries: int = 32,
                min_thickness: float = 0.086) -> tuple[Character, dict]:
    """Delete small face patches, leaving open boundaries.

    Each hole removes the faces whose centroid lies within a random radius of a surface
    point near a seam site (:data:`HOLE_SITES`), at least the face the point is on. The
    SDF's solid fill (:func:`autorig.geometry.voxel.compute_sdf`) closes a hole only
    where the part has a core of free voxels over two voxels from its surface; a
    thinner part (wrist, ankle, a foot) with a hole leaks its interior to the outside.
    So a hole is kept only where the part is at least ``min_thickness`` thick
    (:func:`_thickness`; five voxels, :func:`hole_min_thickness`) and the hole no
    wider than the part is thick; otherwise another point is tried, up to ``tries``
    times. At R = 64 that leaves the torso, hips and thighs of an anny body: the SDF
    cannot hold a hole in a wrist or ankle at that resolution. Joints are unchanged.

    Returns:
        (character, {"holes": [{"site", "radius", "faces"}]}); fewer holes than
        ``count`` when no point passed.
    """
    count = int(rng.integers(1, 5)) if count is None else int(count)
    v, f = char.rest_verts, char.faces
    cent = v[f].mean(1)
    keep = np.ones(len(f), dtype=bool)
    rec = []
    # One batch of candidate points (``tries`` per hole), thickness measured once.
    cands = []
    # By area: game meshes spend their faces on hands and faces, a uniform face would land there.
    area = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    area = area / area.sum() if area.sum() > 0 else None
    for _ in range(count * tries):
        site = str(rng.choice(HOLE_SITES))
        if site == "random":
            t = int(rng.choice(len(f), p=area))
        else:
            d = np.linalg.norm(cent - char.rest_joints[J[site]], axis=1)
            near = np.flatnonzero(d < d.min() + 0.04)
            t = int(near[rng.integers(len(near))])
        cands.append((site, t, _u(rng, *radius)))
    thick = _thickness(v, f, np.array([t for _, t, _ in cands]))
    for (site, t, rad), th in zip(cands, thick):
        if len(rec) == count:
            break
        if not keep[t] or th < min_thickness:
            continue
        d = np.linalg.norm(cent - cent[t], axis=1)
        hole = (d < rad) & keep
        hole[t] = True
        size = np.linalg.norm(v[f[hole]].reshape(-1, 3) - cent[t], axis=1).max()
        if 2.0 * size <= th:
            keep &= ~hole
            rec.append({"site": site, "radius": round(float(rad), 4), "faces": int(hole.sum())})
    return _drop_faces(char, keep), {"holes": rec}


def lowpoly(char: Character, rng: np.random.Generator, lo: int = 300, hi: int = 8000,
            cap: int | None = None) -> tuple[Character, dict]:
    """Decimate to a log-uniform random vertex target in ``[lo, min(hi, cap)]``.

    Weights come from the full mesh at each kept vertex (barycentric, closest point).
    A mesh already below the target is unchanged.

    Returns:
        (character, {"lowpoly": target, "vertices": V'}).
    """
    from autorig.geometry.mesh_ops import decimate, transfer_weights

    hi = min(int(hi), int(cap)) if cap else int(hi)
    lo = min(int(lo), hi)
    target = int(round(np.exp(rng.uniform(np.log(lo), np.log(hi)))))
    if char.num_vertices <= target:
        return char, {"lowpoly": target, "vertices": char.num_vertices}
    v, f = decimate(char.rest_verts, char.faces, target)
    w = normalise_weights(transfer_weights(char.rest_verts, char.faces, char.weights, v))
    return char.replace(rest_verts=v, faces=f, weights=w), {"lowpoly": target, "vertices": len(v)}


def soup_vertex_count(faces: np.ndarray, labels: np.ndarray) -> int:
    """Vertices after splitting a mesh along the borders of per-face ``labels`` (F,)."""
    pairs = np.stack([faces.ravel(), np.repeat(labels, 3)], 1)
    return len(np.unique(pairs, axis=0))


def triangle_soup(char: Character, rng: np.random.Generator, mode: str | None = None,
                  patches: int | None = None) -> tuple[Character, dict]:
    """Unweld the mesh: duplicated vertices, same surface, weights copied.

    ``mode="full"``: every face gets its own three vertices (an exported triangle
    soup). ``mode="seams"``: faces are grouped into random patches (nearest of
    ``patches`` seed points) and vertices are split along the patch borders, like UV
    seams and hard edges. Positions and weights of the copies equal the original's.

    Returns:
        (character, {"soup": mode, "vertices": V'}).
    """
    from scipy.spatial import cKDTree

    mode = mode or ("full" if rng.random() < 0.5 else "seams")
    f = char.faces
    if mode == "full":
        labels = np.arange(len(f))
    elif mode == "seams":
        k = int(patches or rng.integers(3, 16))
        cent = char.rest_verts[f].mean(1)
        seeds = cent[rng.choice(len(f), size=min(k, len(f)), replace=False)]
        labels = cKDTree(seeds).query(cent)[1]
    else:
        raise ValueError(f"unknown soup mode {mode!r}")
    pairs = np.stack([f.ravel(), np.repeat(labels, 3)], 1)
    uniq, inv = np.unique(pairs, axis=0, return_inverse=True)
    src = uniq[:, 0]
    out = char.replace(rest_verts=char.rest_verts[src], faces=inv.reshape(-1, 3).astype(np.int64),
                       weights=char.weights[src])
    return out, {"soup": mode, "vertices": len(src)}


# --------------------------------------------------------------------------------------
# Proportions and scale (the only steps that move joints)
# --------------------------------------------------------------------------------------


def _game_styles():
    from autorig.data import stylise as s

    return {"big_head": (0.25, s._style_big_head), "big_hands_feet": (0.2, s._style_big_hands_feet),
            "chibi": (0.2, s._style_chibi), "long_arms": (0.15, s._style_long_arms),
            "short_legs": (0.2, s._style_short_legs)}


def game_proportions(char: Character, rng: np.random.Generator, style: str | None = None) -> tuple[Character, dict]:
    """Game proportions by bone scaling (:func:`autorig.data.stylise.scale_bones`):
    big heads, big hands and feet, chibi, long arms, short legs. Joints move along their
    bones and the skin follows its weights; renormalised to the bind frame."""
    from autorig.data.stylise import _sym, scale_bones

    styles = _game_styles()
    if style is None:
        names = list(styles)
        p = np.array([styles[n][0] for n in names])
        style = names[int(rng.choice(len(names), p=p / p.sum()))]
    length, thick = styles[style][1](rng)
    out = scale_bones(char, _sym(length), _sym(thick))
    return out, {"proportions": style, "length": {k: round(v, 4) for k, v in length.items()},
                 "thickness": {k: round(v, 4) for k, v in thick.items()}}


def nonuniform_scale(char: Character, rng: np.random.Generator,
                     lo: float = 0.85, hi: float = 1.15) -> tuple[Character, dict]:
    """Scale x and z (width, depth) by independent factors in ``[lo, hi]`` relative to y.

    Vertices and joints scale together about the bind origin (Hips at x = z = 0, feet
    at y = 0), so the bind frame is kept and the skeleton stays inside the mesh."""
    s = np.array([_u(rng, lo, hi), 1.0, _u(rng, lo, hi)])
    return (char.replace(rest_verts=char.rest_verts * s, rest_joints=char.rest_joints * s),
            {"scale_xz": [round(float(s[0]), 4), round(float(s[2]), 4)]})


# --------------------------------------------------------------------------------------
# The recipe
# --------------------------------------------------------------------------------------

#: Application order: shape (joints move) first, then added geometry on the final body,
#: then topology, so holes and soups are of the mesh the shard stores (a decimation after
#: the holes could collapse them). Holes land on the body's thick parts anyway: thin
#: shells and sheets fail :func:`punch_holes`' thickness gate.
ORDER = ("proportions", "nonuniform_scale", "shells", "sheets", "lowpoly", "holes", "soup")


def augment_character(char: Character, rng: np.random.Generator, params: dict | None,
                      max_vertices: int | None = None, kind: str = "anny",
                      sdf_resolution: int = 64) -> tuple[Character, dict]:
    """Apply a random game-asset recipe drawn from the ``augment:`` config section.

    Every decision is drawn up front and each step has its own child generator, so a
    seed gives the same character and switching one step off leaves the others' draws
    alone. The result is renormalised to the bind frame (a similarity: the ground truth
    stays exact). A soup is only made when the builder will not decimate it again:
    ``full`` when three vertices per face fit ``max_vertices``, else seams (after a
    decimation to fit when needed).

    Args:
        char: bind-pose character; params: the ``augment:`` section (missing keys take
            :data:`DEFAULTS`); max_vertices: the builder's ``mesh.max_vertices``;
        kind: the task kind (``anny`` or a rigged source) for ``proportions_rigged``;
        sdf_resolution: the builder's ``sdf.resolution`` (where holes may go, :func:`punch_holes`).
    Returns:
        (character, record) with ``record["applied"]`` listing the steps in order; the
        record is also stored in ``meta["augment"]``.
    """
    p = {**DEFAULTS, **(params or {})}
    rec: dict[str, Any] = {"applied": []}
    if rng.random() >= float(p["prob"]):
        return char, rec
    prob = {k: float(p[k]) for k in ORDER}
    if kind != "anny":
        prob["proportions"] *= float(p["proportions_rigged"])
    do = {k: bool(rng.random() < prob[k]) for k in ORDER}
    rngs = {k: np.random.default_rng(int(rng.integers(2**63))) for k in ORDER}
    lo_lp, hi_lp = (int(x) for x in p["lowpoly_range"])
    cap = int(max_vertices) if max_vertices else None
    out = char
    for step in ORDER:
        if not do[step]:
            continue
        r = rngs[step]
        if step == "proportions":
            out, det = game_proportions(out, r)
        elif step == "nonuniform_scale":
            out, det = nonuniform_scale(out, r, *(float(x) for x in p["nonuniform_range"]))
        elif step == "shells":
            out, det = add_shells(out, r)
        elif step == "sheets":
            out, det = add_sheets(out, r)
        elif step == "lowpoly":
            out, det = lowpoly(out, r, lo_lp, hi_lp, cap)
        elif step == "holes":
            # On the mesh the shard stores: the builder's own decimation could close them.
            out, det = _fit_cap(out, cap)
            h, dh = punch_holes(out, r, min_thickness=hole_min_thickness(sdf_resolution))
            out, det = h, {**det, **dh}
        else:
            out, det = _fitting_soup(out, r, cap)
        rec["applied"].append(step)
        rec.update(det)
    if rec["applied"]:
        v, j, _ = to_bind_frame(out.rest_verts, out.rest_joints)
        out = out.replace(rest_verts=v, rest_joints=j)
    meta = dict(char.meta)
    meta["augment"] = rec
    return out.replace(meta=meta), rec


def _fit_cap(char: Character, cap: int | None) -> tuple[Character, dict]:
    """The builder's decimation to ``mesh.max_vertices``, done here (it is then a no-op there)."""
    if cap is None or char.num_vertices <= cap:
        return char, {}
    from autorig.geometry.mesh_ops import decimate, transfer_weights

    v, f = decimate(char.rest_verts, char.faces, cap)
    w = normalise_weights(transfer_weights(char.rest_verts, char.faces, char.weights, v))
    return char.replace(rest_verts=v, faces=f, weights=w), {"fit_to_cap": len(v)}


def _fitting_soup(char: Character, rng: np.random.Generator, cap: int | None) -> tuple[Character, dict]:
    if cap is None or 3 * len(char.faces) <= cap:
        return triangle_soup(char, rng, mode="full")
    det: dict[str, Any] = {}
    k = int(rng.integers(3, 16))
    soup, d = triangle_soup(char, rng, mode="seams", patches=k)
    frac = 0.9
    while soup.num_vertices > cap and frac > 0.3:
        from autorig.geometry.mesh_ops import decimate, transfer_weights

        # Seams add vertices along the patch borders; leave room for them under the cap.
        v, f = decimate(char.rest_verts, char.faces, max(4, int(frac * cap)))
        w = normalise_weights(transfer_weights(char.rest_verts, char.faces, char.weights, v))
        base = char.replace(rest_verts=v, faces=f, weights=w)
        det["soup_decimated_to"] = len(v)
        soup, d = triangle_soup(base, rng, mode="seams", patches=k)
        frac -= 0.1
    det.update(d)
    return soup, det
