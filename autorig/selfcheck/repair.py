"""Weight repair: skin weights that fling vertices away from their mesh neighbours are re-solved.

Where an arm rests against the torso, SkinNet (like any per-vertex predictor) gives some
torso vertices arm weights. Unposing raises the arm and takes those vertices with it: the
unposed mesh tears into sheets between them and the rest of the torso. The vertices'
positions are not what is wrong; their weights are. So the repair changes weights only:

1. cut every mesh edge the unposing stretched more than ``cut_ratio`` times;
2. in each shell (connected piece of the mesh), the largest piece left is the anchor; the
   vertices of every other piece, and the ends of the edges stretched past ``stretch_ratio``
   that remain in the anchor, were flung. A flung patch usually stays joined to the limb that
   flung it (torso vertices skinned to the upper arm reach the arm through the armpit), so
   with the input's normals and joints it is also found by its facing: a vertex whose normal
   points *towards* the bone of its dominant joint lies on the other side of a contact, on
   the body part the bone touches. Such vertices joined by edges to a cut edge's ends are
   flung too;
3. the flung vertices' weights are re-solved from their neighbours along mesh edges: the
   harmonic interpolation (graph Laplacian, Dirichlet at the vertices kept) of the kept
   vertices' weights, which never crosses from one shell into another;
4. the top-3 filter again, and the caller unposes again. Where a round leaves faces torn, the
   next widens the re-solved set by ``grow`` rings of mesh edges: the weights then change from
   one bone's to the other's over more edges, so each edge is stretched less (a short
   transition between two bones turned far apart stretches its few edges by the whole turn).

A rig with no edge past ``cut_ratio`` and none past ``stretch_ratio`` flags nothing, so a
correct rig's weights come back exactly as they went in.
"""
from __future__ import annotations

import numpy as np

from autorig.selfcheck.checks import STRETCH_RATIO, edge_stretch

#: edges stretched more than this separate a flung piece from its shell
CUT_RATIO = 2.5


def shell_labels(n_verts: int, edges: np.ndarray) -> np.ndarray:
    """(V,) connected-component label of every vertex over ``edges`` (E, 2)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    g = coo_matrix((np.ones(len(e), dtype=np.int8), (e[:, 0], e[:, 1])), shape=(n_verts, n_verts))
    return connected_components(g, directed=False)[1]


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals (zero for a vertex no face uses)."""
    f = np.asarray(faces, dtype=np.int64)
    t = verts[f]
    fn = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n = np.zeros_like(np.asarray(verts, dtype=np.float64))
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)


def facing_own_bone(verts: np.ndarray, normals: np.ndarray, weights: np.ndarray, joints: np.ndarray,
                    cos_limit: float = -0.3) -> np.ndarray:
    """(V,) bool: vertices whose normal points towards the bone of their dominant joint.

    The bones of joint ``j`` are the segments from it to its children (a leaf: the joint
    itself). On a limb's own surface the normal points away from its bone; a vertex of the
    torso skinned to an arm resting on it faces the arm.

    Args:
        verts, normals: (V, 3) the posed mesh; weights: (V, 22); joints: (22, 3) posed joints.
    """
    from autorig.skeleton import CHILDREN

    v = np.asarray(verts, dtype=np.float64)
    j = np.asarray(joints, dtype=np.float64)
    dom = np.asarray(weights).argmax(1)
    out = np.zeros(len(v), dtype=bool)
    for k in np.unique(dom):
        idx = np.flatnonzero(dom == k)
        p = v[idx]
        best_d = np.full((len(idx), 3), np.inf)
        for c in CHILDREN[k] or (k,):
            a, b = j[k], j[c]
            ab = b - a
            t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
            d = p - (a + t[:, None] * ab)
            closer = np.linalg.norm(d, axis=1) < np.linalg.norm(best_d, axis=1)
            best_d[closer] = d[closer]
        dn = best_d / np.maximum(np.linalg.norm(best_d, axis=1, keepdims=True), 1e-12)
        out[idx] = np.einsum("ij,ij->i", dn, normals[idx]) < cos_limit
    return out


def flung_vertices(rest_verts: np.ndarray, unposed_verts: np.ndarray, edges: np.ndarray,
                   cut_ratio: float = CUT_RATIO, stretch_ratio: float = STRETCH_RATIO,
                   facing: np.ndarray | None = None) -> np.ndarray:
    """(V,) bool: the vertices the unposing flung away from their shell (steps 1-2 above).

    Args:
        rest_verts: (V, 3) input mesh; unposed_verts: (V, 3); edges: (E, 2) mesh edges.
        facing: (V,) bool :func:`facing_own_bone`, or None (then pieces and far edges only).
    """
    n = len(rest_verts)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    ratio = edge_stretch(rest_verts, unposed_verts, edges)
    cut = ratio > cut_ratio
    out = np.zeros(n, dtype=bool)
    if not cut.any():
        return out
    shell = shell_labels(n, edges)
    piece = shell_labels(n, edges[~cut])
    # the anchor of each shell: its piece with the most vertices
    size = np.bincount(piece, minlength=n)
    best = np.full(shell.max() + 1, -1)
    order = np.argsort(size[piece], kind="stable")          # ascending; the last write wins
    best[shell[order]] = piece[order]
    out = piece != best[shell]
    far = ratio > stretch_ratio
    out[edges[far].reshape(-1)] = True
    if facing is not None and facing.any():
        ends = np.zeros(n, dtype=bool)
        ends[edges[cut].reshape(-1)] = True
        f = np.asarray(facing, dtype=bool)
        inner = edges[f[edges[:, 0]] & f[edges[:, 1]]]
        lab = shell_labels(n, inner)
        hit = np.unique(lab[ends & f])
        patch = f & np.isin(lab, hit)
        # a patch that covers much of its shell is no patch (e.g. a mesh wound inside out)
        share = np.bincount(shell[patch], minlength=shell.max() + 1) / np.bincount(shell)
        out |= patch & (share[shell] < 0.25)
    return out


def harmonic_weights(weights: np.ndarray, edges: np.ndarray, unknown: np.ndarray) -> np.ndarray:
    """Weights of the ``unknown`` vertices re-solved from the others along mesh edges.

    Each unknown vertex gets the mean of its neighbours' weights (uniform graph Laplacian,
    the known vertices fixed). An unknown piece with no known neighbour keeps its weights
    (a tiny pull towards them makes the system regular).

    Args:
        weights: (V, J); edges: (E, 2); unknown: (V,) bool.
    Returns:
        (V, J), rows of known vertices unchanged.
    """
    from scipy.sparse import coo_matrix, diags
    from scipy.sparse.linalg import splu

    w = np.asarray(weights, dtype=np.float64)
    out = w.copy()
    unk = np.flatnonzero(unknown)
    if len(unk) == 0:
        return out
    n = len(w)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    A = coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
    deg = np.asarray(A.sum(1)).reshape(-1)
    known = ~np.asarray(unknown, dtype=bool)
    A_uu = A[unk][:, unk]
    A_uk = A[unk][:, np.flatnonzero(known)]
    eps = 1e-8
    L = (diags(deg[unk] + eps) - A_uu).tocsc()
    rhs = A_uk @ w[known] + eps * w[unk]
    out[unk] = np.clip(splu(L).solve(rhs), 0.0, None)
    s = out[unk].sum(1, keepdims=True)
    out[unk] = np.where(s > 0, out[unk] / np.maximum(s, 1e-12), w[unk])
    return out


def grow_rings(mask: np.ndarray, edges: np.ndarray, rings: int) -> np.ndarray:
    """(V,) bool: ``mask`` widened by ``rings`` rings of neighbours along ``edges`` (E, 2)."""
    out = np.asarray(mask, dtype=bool).copy()
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    for _ in range(int(rings)):
        hit = out[e[:, 0]] | out[e[:, 1]]
        out[e[hit].reshape(-1)] = True
    return out


def repair_weights(rest_verts: np.ndarray, unposed_verts: np.ndarray, edges: np.ndarray,
                   weights: np.ndarray, cut_ratio: float = CUT_RATIO,
                   stretch_ratio: float = STRETCH_RATIO, faces: np.ndarray | None = None,
                   joints: np.ndarray | None = None, grow: int = 0) -> tuple[np.ndarray, int]:
    """Steps 1-4 of the module docstring on one unposed mesh.

    Args:
        rest_verts, unposed_verts: (V, 3); edges: (E, 2); weights: (V, 22) the weights the
            mesh was unposed with; faces (F, 3) and joints (22, 3, posed): for the facing test
            of step 2 (left out when either is None); grow: rings of neighbours added to the
            flung vertices (:func:`grow_rings`; 0: the flung vertices alone).
    Returns:
        ``(weights (V, 22), number of vertices re-solved)``; the weights are the input's,
        bit for bit, when nothing was flung.
    """
    from autorig.geometry.kinematics import filter_weights

    facing = None
    if faces is not None and joints is not None:
        facing = facing_own_bone(rest_verts, vertex_normals(rest_verts, faces), weights, joints)
    flung = flung_vertices(rest_verts, unposed_verts, edges, cut_ratio, stretch_ratio, facing)
    if not flung.any():
        return np.asarray(weights, dtype=np.float64), 0
    if grow > 0:
        flung = grow_rings(flung, edges, grow)
    new = harmonic_weights(weights, edges, flung)
    new[flung] = np.asarray(filter_weights(new[flung]))
    return new, int(flung.sum())
