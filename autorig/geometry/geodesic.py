"""Volumetric geodesic distances from mesh vertices to skeleton bones (SkinNet's input).

The distance from a vertex to a bone is measured inside the character's volume, so
a hand is far from the thigh it hangs next to. RigNet casts rays from every vertex
to every bone (minutes per mesh); here one shortest-path search on the interior
voxel graph per bone does the same in well under a second:

* nodes: voxels with SDF <= 0 (26-neighbourhood, edge length = centre distance);
  separate interior components are linked to the largest one by their closest
  voxel pair, so every bone reaches every vertex;
* sources: per bone, the interior voxels within a voxel of the bone segment, each
  starting at its exact distance to the segment (a leaf bone is a point); a bone
  lying entirely outside the volume starts from its nearest interior voxels;
* readout: a vertex takes ``D(voxel) + |vertex - voxel|`` minimised over its nearest
  interior voxels that it sees through the volume (the segment between them stays
  inside, up to half a voxel), so no vertex reads a voxel across a gap;
* where the bone is within ``sight_voxels`` (12) voxels and in sight through the
  volume, the straight distance replaces the graph distance (voxel paths zig-zag
  and overestimate straight runs by up to ~8%; beyond that range the excess stays:
  a median ~5% on long straight runs inside a capsule).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..skeleton import BONES, NUM_BONES, NUM_JOINTS
from .voxel import SDFGrid

__all__ = ["VolumeReadout", "bone_distances", "point_segment_distance", "volume_readout"]

# the 13 "forward" offsets of the 26-neighbourhood; each undirected edge once
_OFFSETS = np.array(
    [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1) if (dx, dy, dz) > (0, 0, 0)],
    dtype=np.int64,
)


#: Vertices per piece of the visibility test: (piece, k, 3) sample points stay in cache.
#: The chunk sizes change the speed only (measured on the 8K reference: visibility 0.035
#: -> 0.02 s, the straight-line test 0.07 -> 0.043 s with 64K samples instead of 1M), not a value.
_VISIBLE_CHUNK = 2048


def point_segment_distance(p, a, b) -> np.ndarray:
    """Distance from points to the segment ``a``-``b`` (a point when ``a == b``).

    Args:
        p: (N, 3); a, b: (3,).
    Returns:
        (N,).
    """
    p = np.asarray(p, dtype=np.float64)
    ab = np.asarray(b, dtype=np.float64) - a
    den = float(ab @ ab)
    t = np.zeros(len(p)) if den == 0 else np.clip((p - a) @ ab / den, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _interior_graph(inside: np.ndarray, spec, h: float):
    """Node ids and a symmetric edge list of the interior voxels.

    Returns:
        node_of (R, R, R) int64 (-1 off the graph), idx (N, 3), edges (E, 2), lengths (E,).
    """
    from scipy import ndimage
    from scipy.spatial import cKDTree

    R = inside.shape[0]
    idx = np.argwhere(inside)
    centres = spec.grid_to_world(idx)
    node_of = np.full(inside.shape, -1, dtype=np.int64)
    node_of[tuple(idx.T)] = np.arange(len(idx))
    src, dst, length = [], [], []
    for off in _OFFSETS:
        nb = idx + off
        ok = ((nb >= 0) & (nb < R)).all(1)
        j = np.full(len(idx), -1)
        j[ok] = node_of[tuple(nb[ok].T)]
        ok = j >= 0
        src.append(np.flatnonzero(ok))
        dst.append(j[ok])
        length.append(np.full(ok.sum(), h * np.sqrt(float(off @ off))))
    # Link every other interior component (a detached shell, a limb cut off at this
    # resolution) to the largest by its closest voxel pair.
    labels, n = ndimage.label(inside, structure=np.ones((3, 3, 3), dtype=bool))
    if n > 1:
        lab = labels[tuple(idx.T)]
        main = np.argmax(np.bincount(lab)[1:]) + 1
        main_nodes = np.flatnonzero(lab == main)
        tree = cKDTree(centres[main_nodes])
        for comp in range(1, n + 1):
            if comp == main:
                continue
            nodes = np.flatnonzero(lab == comp)
            d, k = tree.query(centres[nodes])
            best = np.argmin(d)
            src.append(np.array([nodes[best]]))
            dst.append(np.array([main_nodes[k[best]]]))
            length.append(np.array([d[best]]))
    src, dst, length = np.concatenate(src), np.concatenate(dst), np.concatenate(length)
    return node_of, idx, np.stack([src, dst], 1), length


def _bone_sources(a, b, centres, node_of, spec, inside_tree):
    """Interior voxels near the segment a-b with their exact distance to it."""
    R, h = spec.resolution, spec.voxel_size
    n = max(2, int(np.ceil(np.linalg.norm(b - a) / (0.5 * h))) + 1)
    samples = a + np.linspace(0, 1, n)[:, None] * (b - a)
    base = np.rint(spec.world_to_grid(samples)).astype(np.int64)
    cube = np.stack(np.meshgrid(*[np.arange(-1, 2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    cand = np.unique((base[:, None] + cube[None]).reshape(-1, 3), axis=0)
    cand = cand[((cand >= 0) & (cand < R)).all(1)]
    nodes = node_of[tuple(cand.T)]
    nodes = nodes[nodes >= 0]
    if len(nodes):
        d = point_segment_distance(centres[nodes], a, b)
        keep = d <= h * np.sqrt(3.0)  # within the voxel diagonal of the bone
        if keep.any():
            return nodes[keep], d[keep]
    # The bone lies outside the volume: start from the interior voxels nearest to it.
    d, k = inside_tree.query(samples, k=min(4, inside_tree.n))
    k, d = np.asarray(k).reshape(-1), np.asarray(d).reshape(-1)
    nodes = np.unique(k)
    return nodes, point_segment_distance(centres[nodes], a, b)


@dataclass
class VolumeReadout:
    """What :func:`bone_distances` needs of a mesh and its SDF that does not depend on the joints.

    Attributes:
        node_of: (R, R, R) int64 graph node of each interior voxel (-1 elsewhere).
        centres: (N, 3) interior voxel centres, world units.
        edges: (E, 2) int64 and lengths (E,): the interior voxel graph, each edge once.
        tree: cKDTree of ``centres``.
        straight: (V, k) distance from each vertex to its k nearest interior voxels; cand: (V, k) their nodes.
        visible: (V, k) bool, whether the vertex sees each of them through the volume.
        open_grid: (R, R, R) bool, inside or within half a voxel of the surface.
    """

    node_of: np.ndarray
    centres: np.ndarray
    edges: np.ndarray
    lengths: np.ndarray
    tree: object
    straight: np.ndarray
    cand: np.ndarray
    visible: np.ndarray
    open_grid: np.ndarray


def volume_readout(verts, sdf: SDFGrid, k_candidates: int = 16) -> VolumeReadout | None:
    """The joint-independent half of :func:`bone_distances` (None for a volume without interior voxels).

    It can run while the joints are still being predicted; passing it to
    :func:`bone_distances` gives the same result as letting that compute it.

    Args:
        verts: (V, 3) mesh vertices, in the SDF's frame.
        sdf: the mesh's :class:`SDFGrid`.
        k_candidates: interior voxels considered per vertex for the readout.
    """
    from scipy.spatial import cKDTree

    verts = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    spec = sdf.spec
    h = spec.voxel_size
    inside = sdf.values <= 0
    if not inside.any() or len(verts) == 0:
        return None
    node_of, idx, edges, length = _interior_graph(inside, spec, h)
    centres = spec.grid_to_world(idx)
    N = len(idx)
    inside_tree = cKDTree(centres)
    # Readout over the nearest interior voxels the vertex can see through the volume.
    k = min(k_candidates, N)
    straight, cand = inside_tree.query(verts, k=k)
    straight, cand = straight.reshape(len(verts), k), cand.reshape(len(verts), k)
    # "open": inside, or within half a voxel of the surface (vertices sit on it)
    open_grid = sdf.values < 0.5 * h
    fractions = np.array([0.25, 0.5, 0.75])
    visible = np.empty(cand.shape, dtype=bool)  # (V, k)
    for lo in range(0, len(verts), _VISIBLE_CHUNK):  # in cache-sized pieces; each point is independent
        v, c = verts[lo: lo + _VISIBLE_CHUNK], cand[lo: lo + _VISIBLE_CHUNK]
        along = v[:, None, None] + fractions[None, None, :, None] * (centres[c][:, :, None] - v[:, None, None])
        visible[lo: lo + _VISIBLE_CHUNK] = _open_at(along, open_grid, spec).all(-1)
    visible[~visible.any(1), 0] = True  # nothing visible: fall back to the nearest voxel
    return VolumeReadout(node_of, centres, edges, length, inside_tree, straight, cand, visible, open_grid)


def bone_distances(
    verts, sdf: SDFGrid, joints, k_candidates: int = 16, sight_voxels: float = 12.0,
    readout: VolumeReadout | None = None,
) -> np.ndarray:
    """Volumetric geodesic distance from every vertex to every bone of ``skeleton.BONES``.

    Args:
        verts: (V, 3) mesh vertices, in the SDF's frame.
        sdf: the mesh's :class:`SDFGrid` (its interior defines the volume).
        joints: (22, 3) joint positions.
        k_candidates: interior voxels considered per vertex for the readout.
        sight_voxels: bones within this many voxels of a vertex, in sight through the
            volume, get the straight distance (beyond, the graph's excess, typically
            a few percent, stays).
        readout: :func:`volume_readout` of these vertices, SDF and ``k_candidates``,
            when already computed.
    Returns:
        (V, 26) float32, in the SDF's world units. Without any interior voxel (an
        open sheet) the Euclidean vertex-bone distance is returned instead.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    verts = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    joints = np.asarray(joints, dtype=np.float64).reshape(-1, 3)
    if joints.shape != (NUM_JOINTS, 3) or not np.all(np.isfinite(joints)):
        raise ValueError(f"bone_distances needs ({NUM_JOINTS}, 3) finite joint positions")
    spec = sdf.spec
    h = spec.voxel_size
    if len(verts) == 0:
        return np.zeros((0, NUM_BONES), dtype=np.float32)
    if not (sdf.values <= 0).any():
        return np.stack([point_segment_distance(verts, joints[a], joints[b]) for a, b in BONES], 1).astype(np.float32)
    r = readout if readout is not None else volume_readout(verts, sdf, k_candidates)
    if r.straight.shape[0] != len(verts):
        raise ValueError(f"the readout is of {r.straight.shape[0]} vertices, not {len(verts)}")
    centres, N = r.centres, len(r.centres)

    # One virtual source per bone, joined to the bone's seed voxels by their offsets,
    # turns the multi-source search with initial distances into a plain Dijkstra.
    edges, length = r.edges, r.lengths
    rows, cols, w = [edges[:, 0], edges[:, 1]], [edges[:, 1], edges[:, 0]], [length, length]
    for bi, (a, b) in enumerate(BONES):
        nodes, d = _bone_sources(joints[a], joints[b], centres, r.node_of, spec, r.tree)
        rows.append(np.full(len(nodes), N + bi))
        cols.append(nodes)
        w.append(d + 1e-12)  # strictly positive: a sparse graph's explicit zeros are not edges
    graph = coo_matrix(
        (np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(N + NUM_BONES,) * 2
    ).tocsr()
    dist = dijkstra(graph, directed=True, indices=np.arange(N, N + NUM_BONES))[:, :N].T  # (N, 26)

    geo = np.full((len(verts), NUM_BONES), np.inf)
    for j in range(r.cand.shape[1]):
        via = dist[r.cand[:, j]] + r.straight[:, j, None]
        np.minimum(geo, np.where(r.visible[:, j, None], via, np.inf), out=geo)
    return _straight_where_visible(verts, joints, geo, r.open_grid, spec, sight_voxels * h).astype(np.float32)


def _open_at(points, open_grid: np.ndarray, spec) -> np.ndarray:
    """(...) bool: whether the voxel containing each point (..., 3) is open; outside the grid is not."""
    g = np.rint(spec.world_to_grid(points)).astype(np.int64)
    R = spec.resolution
    inside = ((g >= 0) & (g < R)).all(-1)
    g = np.clip(g, 0, R - 1)
    return open_grid[g[..., 0], g[..., 1], g[..., 2]] & inside


def _straight_where_visible(verts, joints, geo, open_grid, spec, max_dist: float, chunk: int = 65536):
    """Replace graph distances by the straight distance where the bone is in sight.

    Voxel paths zig-zag: the 26-neighbourhood metric overestimates straight runs by
    up to ~8%. Where the segment from a vertex to its closest bone point stays inside
    the volume, the geodesic distance *is* the Euclidean one. Only pairs whose graph
    distance is within that overestimate of the straight one can be in sight, so only
    those are tested, one voxel lookup per voxel length along the segment; and only
    within ``max_dist``, the near bones that dominate skinning, to bound the cost.
    """
    h = spec.voxel_size
    a = joints[[i for i, _ in BONES]]  # (26, 3)
    ab = joints[[j for _, j in BONES]] - a
    den = (ab * ab).sum(1)
    t = np.einsum("vbk,bk->vb", verts[:, None] - a[None], ab) / np.where(den > 0, den, 1.0)
    t = np.where(den > 0, np.clip(t, 0.0, 1.0), 0.0)
    target = a[None] + t[..., None] * ab[None]  # (V, 26, 3)
    euc = np.linalg.norm(target - verts[:, None], axis=-1)
    # graph excess: <= ~8% zig-zag plus the readout's detour of a few voxels
    vi, bi = np.nonzero((geo <= 1.1 * euc + 4.0 * h) & (euc <= max_dist))
    if len(vi) == 0:
        return geo
    d = euc[vi, bi]
    n = np.maximum(np.ceil(d / h).astype(np.int64), 1)
    out = geo.copy()
    ends = np.searchsorted(np.cumsum(n), np.arange(chunk, n.sum() + chunk, chunk)) + 1
    start = 0
    for stop in np.unique(np.minimum(ends, len(n))):  # chunks bound the sample arrays
        sl = slice(start, stop)
        start = stop
        cnt = n[sl]
        pair = np.repeat(np.arange(len(cnt)), cnt)
        step = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt) + 1  # 1..n
        frac = step / cnt[pair]  # the vertex end (frac 0) sits on the surface; skip it
        p0 = verts[vi[sl]]
        seg = target[vi[sl], bi[sl]] - p0
        p = p0[pair] + frac[:, None] * seg[pair]
        blocked = np.zeros(len(cnt), dtype=bool)
        blocked[pair[~_open_at(p, open_grid, spec)]] = True
        ok = np.flatnonzero(~blocked) + sl.start
        out[vi[ok], bi[ok]] = np.minimum(out[vi[ok], bi[ok]], d[ok])
    return out
