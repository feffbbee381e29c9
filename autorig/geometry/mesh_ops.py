"""Mesh utilities: edges, decimation, weight transfer, neighbourhood graphs (numpy)."""
from __future__ import annotations

import numpy as np

__all__ = ["mesh_edges", "decimate", "transfer_weights", "closest_surface_points", "knn_graph", "remove_unreferenced",
           "weld"]


def mesh_edges(faces) -> np.ndarray:
    """Unique undirected edges of a triangle mesh.

    Args:
        faces: (F, 3) vertex indices.
    Returns:
        (E, 2) int64 with ``i < j`` per row, rows sorted lexicographically.
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=0)
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]  # degenerate triangles contribute no self-loops
    if len(e) == 0:
        return e.reshape(0, 2)
    # one int64 key per edge: a 1-D unique is several times faster than unique(axis=0),
    # and sorting the keys sorts the rows lexicographically
    n = int(e.max()) + 1
    k = np.unique(e[:, 0] * n + e[:, 1])
    return np.stack([k // n, k % n], axis=1)


def remove_unreferenced(verts, faces) -> tuple[np.ndarray, np.ndarray]:
    """Drop vertices no face uses and re-index the faces.

    Args:
        verts: (V, 3); faces: (F, 3).
    Returns:
        verts (V', 3), faces (F, 3) int64.
    """
    verts = np.asarray(verts)
    faces = np.asarray(faces, dtype=np.int64)
    used = np.zeros(len(verts), dtype=bool)
    used[faces.reshape(-1)] = True
    remap = np.cumsum(used) - 1
    return verts[used], remap[faces]


def weld(verts, faces) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge vertices with identical coordinates.

    Args:
        verts: (V, 3); faces: (F, 3).
    Returns:
        base_verts (B, 3), base_faces (F, 3) int64 and index (V,) with
        ``verts == base_verts[index]`` (the input itself when no vertex is shared).
    """
    v = np.asarray(verts)
    uniq, index = np.unique(v, axis=0, return_inverse=True)
    index = index.reshape(-1)
    if len(uniq) == len(v):
        return v, np.asarray(faces, dtype=np.int64), np.arange(len(v))
    return uniq, index[np.asarray(faces, dtype=np.int64)], index


def decimate(verts, faces, target_vertices: int, agg: float = 7.0) -> tuple[np.ndarray, np.ndarray]:
    """Quadric-error decimation (fast-simplification) to at most ``target_vertices``.

    fast-simplification targets a triangle count, and the vertex count it reaches
    depends on the topology (about F/2 for closed meshes, more with open borders and
    many shells), so the triangle target is tightened until the vertex bound holds.

    Args:
        verts: (V, 3) float.
        faces: (F, 3) int.
        target_vertices: upper bound on the output vertex count.
        agg: fast-simplification aggressiveness (higher is faster, lower quality).
    Returns:
        verts (V', 3) float64 with ``V' <= target_vertices``, faces (F', 3) int64; a mesh
        already within the bound is returned unchanged (minus unreferenced vertices),
        one whose welded copy is within it comes back welded.

    Coincident vertices are welded first. Game assets split every UV seam and hard edge
    (a flat-shaded glTF has about two vertices per face), and to the quadric collapse
    every split is a border it may shrink: decimating such a body of 13,884 vertices to
    3,900 left its feet 0.18 of its height from any vertex, while its welded copy has
    3,525 vertices and needs no decimation at all.
    """
    import fast_simplification

    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if target_vertices < 4:
        raise ValueError("target_vertices must be at least 4")
    v0, f0 = remove_unreferenced(verts, faces)
    if len(v0) <= target_vertices:
        return v0, f0
    v0, f0, _ = weld(v0, f0)
    f0 = f0[(f0[:, 0] != f0[:, 1]) & (f0[:, 1] != f0[:, 2]) & (f0[:, 2] != f0[:, 0])]
    v0, f0 = remove_unreferenced(v0, f0)
    if len(v0) <= target_vertices:
        return v0, f0
    # faces per vertex of this mesh: the first guess for the triangle target
    target_faces = int(len(f0) * target_vertices / len(v0))
    for _ in range(8):
        v, f = fast_simplification.simplify(v0, f0.astype(np.int32), target_count=max(target_faces, 4), agg=agg)
        v, f = remove_unreferenced(v, f)
        if len(v) <= target_vertices:
            return v, f.astype(np.int64)
        target_faces = int(target_faces * target_vertices / len(v) * 0.98)
    raise RuntimeError(f"decimation could not reach {target_vertices} vertices (got {len(v)})")


def decimate_staged(verts: np.ndarray, faces: np.ndarray, target: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`decimate` in steps of at most ~8x.

    In one large step fast-simplification can stall far above the target (seen on a
    350K-vertex subdivided mesh: it stops near 17.6K whatever the target, and every
    retry restarts from the full mesh); from an intermediate result it carries on.
    Where a step still cannot reach its target, the bound is relaxed (doubled, up to
    8x) rather than failing: the networks then see somewhat more vertices than asked
    (the caller reports it).
    """
    v, f = np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    targets = [int(target)]
    while len(v) / targets[-1] > 8:
        targets.append(targets[-1] * 4)
    for t in reversed(targets):
        bound = t
        while len(v) > bound:
            try:
                v, f = decimate(v, f, bound)
            except RuntimeError:
                if bound >= 8 * t:
                    raise
                bound *= 2
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)


def transfer_weights(src_verts, src_faces, src_weights, dst_points) -> np.ndarray:
    """Per-vertex attributes from a source surface at arbitrary points.

    Each point takes the barycentric interpolation of the source weights at its
    closest point on the source surface (exact point-triangle distance), so a
    decimated mesh inherits weights smoothly rather than from the nearest vertex.

    Args:
        src_verts: (V, 3); src_faces: (F, 3); src_weights: (V, J), rows summing to 1.
        dst_points: (N, 3).
    Returns:
        (N, J) float64; rows sum to 1 whenever the source rows do.
    """
    import trimesh

    src_verts = np.asarray(src_verts, dtype=np.float64)
    src_faces = np.asarray(src_faces, dtype=np.int64)
    src_weights = np.asarray(src_weights, dtype=np.float64)
    dst_points = np.asarray(dst_points, dtype=np.float64).reshape(-1, 3)
    if len(dst_points) == 0:
        return np.zeros((0, src_weights.shape[1]))
    closest, tri = closest_surface_points(src_verts, src_faces, dst_points)
    corners = src_faces[tri]  # (N, 3)
    bary = trimesh.triangles.points_to_barycentric(src_verts[corners], closest)
    # closest points lie on the triangle, so negatives are round-off (or a degenerate
    # triangle, where barycentrics are undefined and the corners share the weight)
    bary = np.clip(np.nan_to_num(bary, nan=1.0 / 3.0), 0.0, None)
    bary /= np.maximum(bary.sum(1, keepdims=True), 1e-12)
    return np.einsum("nc,ncj->nj", bary, src_weights[corners])


def transfer_geometry(src_verts, src_faces, dst_points) -> tuple[np.ndarray, np.ndarray]:
    """The weights-independent half of :func:`transfer_weights`.

    Args:
        src_verts: (V, 3); src_faces: (F, 3); dst_points: (N, 3).
    Returns:
        corners (N, 3) int64: the source triangle nearest each point, and bary (N, 3):
        the barycentrics of the closest point on it, clipped and renormalised exactly as
        ``transfer_weights`` does, so ``apply_transfer(corners, bary, W)`` equals
        ``transfer_weights(src_verts, src_faces, W, dst_points)``.
    """
    import trimesh

    src_verts = np.asarray(src_verts, dtype=np.float64)
    src_faces = np.asarray(src_faces, dtype=np.int64)
    dst_points = np.asarray(dst_points, dtype=np.float64).reshape(-1, 3)
    if len(dst_points) == 0:
        return np.zeros((0, 3), dtype=np.int64), np.zeros((0, 3))
    closest, tri = closest_surface_points(src_verts, src_faces, dst_points)
    corners = src_faces[tri]
    bary = trimesh.triangles.points_to_barycentric(src_verts[corners], closest)
    bary = np.clip(np.nan_to_num(bary, nan=1.0 / 3.0), 0.0, None)
    bary /= np.maximum(bary.sum(1, keepdims=True), 1e-12)
    return corners, bary


def apply_transfer(corners: np.ndarray, bary: np.ndarray, src_weights: np.ndarray) -> np.ndarray:
    """(N, J) weights at the points of :func:`transfer_geometry` from source weights (V, J)."""
    src_weights = np.asarray(src_weights, dtype=np.float64)
    if len(corners) == 0:
        return np.zeros((0, src_weights.shape[1]))
    return np.einsum("nc,ncj->nj", bary, src_weights[corners])


def closest_surface_points(verts, faces, points) -> tuple[np.ndarray, np.ndarray]:
    """Exact closest point on a triangle mesh for each query point.

    Candidate triangles come from trimesh's R-tree (every triangle whose box is
    within the nearest-vertex distance); the exact point-triangle closest point is
    then minimised per query. trimesh's own ``closest_point`` treats squared
    distances within 1e-8 as ties and then picks by normal, which can move the
    result ~1e-4 along the surface; here ties keep the truly nearest point.

    Args:
        verts: (V, 3); faces: (F, 3); points: (N, 3).
    Returns:
        closest (N, 3) float64 and triangle index (N,) int64.
    """
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int64), process=False)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    candidates = trimesh.proximity.nearby_faces(mesh, points)
    counts = np.fromiter((len(c) for c in candidates), dtype=np.int64, count=len(points))
    cand = np.concatenate(candidates).astype(np.int64)
    owner = np.repeat(np.arange(len(points)), counts)
    close = trimesh.triangles.closest_point(mesh.triangles.view(np.ndarray)[cand], points[owner])
    d2 = ((close - points[owner]) ** 2).sum(1)
    # per query, the candidate with the smallest distance: sort by (owner, d2)
    order = np.lexsort((d2, owner))
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    best = order[first]
    return close[best], cand[best]


def knn_graph(verts, k: int) -> np.ndarray:
    """Euclidean k-nearest-neighbour edges within one mesh (self excluded).

    Args:
        verts: (V, 3).
        k: neighbours per vertex (clipped to V - 1).
    Returns:
        (V * k, 2) int64 rows ``(i, neighbour of i)``, grouped by i, nearest first.
    """
    from scipy.spatial import cKDTree

    verts = np.asarray(verts, dtype=np.float64)
    V = len(verts)
    k = min(int(k), V - 1)
    if k <= 0:
        return np.zeros((0, 2), dtype=np.int64)
    _, idx = cKDTree(verts).query(verts, k=k + 1)
    # Coincident vertices can put the query point itself in any slot; drop it wherever it is.
    rows = np.arange(V)[:, None]
    not_self = idx != rows
    # keep the first k non-self neighbours per row
    order = np.argsort(~not_self, axis=1, kind="stable")[:, :k]
    nbr = np.take_along_axis(idx, order, axis=1)
    return np.stack([np.repeat(np.arange(V), k), nbr.reshape(-1)], axis=1).astype(np.int64)
