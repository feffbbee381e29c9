"""SkinNet: EdgeConv graph network over the mesh -> per-vertex skin weights.

Per-vertex input (:func:`vertex_features`): root-relative position and the 26
volumetric geodesic bone distances, both divided by the skeleton's total bone
length (so the same features come from predicted joints at inference, where the
true character height is unknown), plus ``softmin(-d / tau)`` over the bones, a
bounded "which bone is nearest" cue that the raw distances only encode through
their differences.

Graph: two neighbourhoods, both within one mesh: the 1-ring of mesh edges and the
Euclidean k nearest neighbours of the posed vertices, each as a dense (V, D)
neighbour table that includes the vertex itself. A batch is the concatenation of its
meshes with index offsets (:func:`collate_graphs`), so no neighbourhood ever crosses
meshes; the global feature is a max-pool per mesh (by the
``batch`` vector), broadcast back to that mesh's vertices.

Output: (N, 22) log-softmax. Loss: soft cross-entropy against the ground-truth
weights. Inference output goes through :func:`autorig.geometry.kinematics.filter_weights`
(at most 3 influences above 0.2, renormalised).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn

from autorig.skeleton import NUM_BONES, NUM_JOINTS, PARENTS

PROFILES: dict[str, dict] = {
    "paper": dict(channels=64, layers=3, global_channels=256, head=(256, 128), knn=10, tau=0.02),
    "cpu": dict(channels=32, layers=2, global_channels=64, head=(64,), knn=8, tau=0.02),
}
FEATURE_DIM = 3 + 2 * NUM_BONES
FEATURE_GAIN = 8.0

_CHILD = np.arange(1, NUM_JOINTS)
_PARENT = np.asarray(PARENTS[1:])


def vertex_features(verts: np.ndarray, bone_dist: np.ndarray, joints: np.ndarray, tau: float = 0.02) -> np.ndarray:
    """Per-vertex SkinNet input.

    Args:
        verts: (V, 3) posed vertices, network frame.
        bone_dist: (V, 26) geodesic distances to skeleton.BONES, same units.
        joints: (22, 3) the joints the distances were computed from (GT or predicted).
        tau: softmin temperature, in units of total bone length.
    Returns:
        (V, 55) float32: [8 pos / s, 8 d / s, softmin(d / s / tau)] with s the total bone length.
    """
    joints = np.asarray(joints, dtype=np.float64)
    s = float(np.linalg.norm(joints[_CHILD] - joints[_PARENT], axis=-1).sum())
    s = max(s, 1e-8)
    pos = (np.asarray(verts, dtype=np.float64) - joints[0]) / s
    d = np.asarray(bone_dist, dtype=np.float64) / s
    z = -d / tau
    # O(1) inputs: an eighth of the total bone length (~0.3 character heights) as the unit
    pos, d = pos * FEATURE_GAIN, d * FEATURE_GAIN
    z = z - z.max(-1, keepdims=True)
    soft = np.exp(z)
    soft /= soft.sum(-1, keepdims=True)
    return np.concatenate([pos, d, soft], axis=-1).astype(np.float32)


def mesh_neighbours(edges: np.ndarray, num_verts: int) -> np.ndarray:
    """(E, 2) undirected edges -> (V, D) neighbour table: row i lists i itself and its
    mesh neighbours, padded with i (D = max valence + 1). A dense table makes the
    EdgeConv max a plain ``max`` over a dimension, far cheaper on CPU than a scatter."""
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    loops = np.arange(num_verts, dtype=np.int64)
    dst = np.concatenate([loops, e[:, 0], e[:, 1]])
    src = np.concatenate([loops, e[:, 1], e[:, 0]])
    order = np.argsort(dst, kind="stable")
    dst, src = dst[order], src[order]
    counts = np.bincount(dst, minlength=num_verts)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(len(dst)) - start[dst]
    table = np.repeat(loops[:, None], counts.max(), axis=1)
    table[dst, rank] = src
    return table


def knn_neighbours(verts: np.ndarray, k: int) -> np.ndarray:
    """(V, k+1) neighbour table: each vertex itself, then its k Euclidean nearest neighbours."""
    from autorig.geometry.mesh_ops import knn_graph

    V = len(verts)
    pairs = np.asarray(knn_graph(np.asarray(verts, dtype=np.float64), k), dtype=np.int64)
    kk = len(pairs) // max(V, 1)
    return np.concatenate([np.arange(V)[:, None], pairs[:, 1].reshape(V, kk)], axis=1)


def skinnet_item(verts, faces, bone_dist, joints, knn: int, tau: float, tables=None) -> dict:
    """One mesh's SkinNet input, built exactly as :class:`autorig.train.datasets.SkinNetDataset` builds it.

    ``tables``: ``skinnet_tables(verts, faces, knn)``, when already computed."""
    verts = np.asarray(verts, dtype=np.float64)
    mesh_nbr, knn_nbr = tables if tables is not None else skinnet_tables(verts, faces, knn)
    return {"x": vertex_features(verts, bone_dist, joints, tau), "mesh_nbr": mesh_nbr, "knn_nbr": knn_nbr}


def skinnet_tables(verts, faces, knn: int) -> tuple[np.ndarray, np.ndarray]:
    """SkinNet's neighbour tables of a mesh (they depend on the mesh alone, not on the joints).

    Returns ``(mesh_nbr (V, D), knn_nbr (V, knn + 1))`` as :func:`skinnet_item` uses them."""
    from autorig.geometry.mesh_ops import mesh_edges

    verts = np.asarray(verts, dtype=np.float64)
    return mesh_neighbours(np.asarray(mesh_edges(faces)), len(verts)), knn_neighbours(verts, knn)


@dataclass
class GraphBatch:
    """Meshes concatenated into one graph.

    x: (N, F) features; mesh_nbr / knn_nbr: (N, D) neighbour tables in global vertex
    indices (each row starts with / is padded by the vertex itself, so padding never
    changes a max); batch: (N,) mesh index per vertex; num_graphs: B.
    """

    x: torch.Tensor
    mesh_nbr: torch.Tensor
    knn_nbr: torch.Tensor
    batch: torch.Tensor
    num_graphs: int

    def to(self, device) -> "GraphBatch":
        return GraphBatch(self.x.to(device), self.mesh_nbr.to(device), self.knn_nbr.to(device),
                          self.batch.to(device), self.num_graphs)


def _pad_table(t: np.ndarray, width: int) -> np.ndarray:
    if t.shape[1] == width:
        return t
    pad = np.repeat(np.arange(len(t), dtype=t.dtype)[:, None], width - t.shape[1], axis=1)
    return np.concatenate([t, pad], axis=1)


def collate_graphs(items: list[dict]) -> dict:
    """Concatenate per-mesh dicts (x (V,F), mesh_nbr / knn_nbr (V,D) local neighbour
    tables, per-vertex arrays under ``v_*`` keys, per-mesh scalars) into one batch with
    index offsets, so no neighbourhood crosses meshes."""
    xs, me, ke, bt = [], [], [], []
    dm = max(it["mesh_nbr"].shape[1] for it in items)
    dk = max(it["knn_nbr"].shape[1] for it in items)
    off = 0
    for b, it in enumerate(items):
        v = it["x"].shape[0]
        xs.append(torch.as_tensor(it["x"]))
        me.append(torch.as_tensor(_pad_table(np.asarray(it["mesh_nbr"]), dm)) + off)
        ke.append(torch.as_tensor(_pad_table(np.asarray(it["knn_nbr"]), dk)) + off)
        bt.append(torch.full((v,), b, dtype=torch.int64))
        off += v
    out = {"graph": GraphBatch(torch.cat(xs), torch.cat(me), torch.cat(ke), torch.cat(bt), len(items))}
    for key in items[0]:
        if key in ("x", "mesh_nbr", "knn_nbr"):
            continue
        vals = [it[key] for it in items]
        if key.startswith("v_"):
            out[key] = torch.cat([torch.as_tensor(np.asarray(v)) for v in vals])  # per-vertex: concatenated
        elif isinstance(vals[0], (np.ndarray, float, int, np.floating, np.integer)):
            out[key] = torch.stack([torch.as_tensor(np.asarray(v)) for v in vals])
        else:
            out[key] = vals
    return out


def scatter_max(src: torch.Tensor, index: torch.Tensor, n: int) -> torch.Tensor:
    """(E, C) values -> (n, C) per-target max (targets with no entries get 0)."""
    out = src.new_zeros((n, src.shape[1]))
    return out.scatter_reduce(0, index[:, None].expand_as(src), src, reduce="amax", include_self=False)


class EdgeConv(nn.Module):
    """h_i = max_{j in N(i)} MLP([x_i, x_j - x_i]) (Wang et al. 2019).

    The first layer is linear in [x_i, x_j - x_i], so it is evaluated per vertex and
    gathered per neighbour: W [x_i; x_j - x_i] = (W_a - W_b) x_i + W_b x_j (identical
    result, D times fewer multiply-adds in that layer).
    """

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.lin_i = nn.Linear(cin, cout)  # (W_a - W_b), with the bias
        self.lin_j = nn.Linear(cin, cout, bias=False)  # W_b
        self.lin2 = nn.Linear(cout, cout)

    def forward(self, x: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
        n, d = nbr.shape
        # index_select (backward: index_add) rather than advanced indexing (backward:
        # accumulating index_put, several times slower on CPU)
        xj = self.lin_j(x).index_select(0, nbr.reshape(-1)).reshape(n, d, -1)
        h = torch.relu(self.lin_i(x)[:, None, :] + xj)  # (N, D, C)
        return self.lin2(h).amax(dim=1)


class DualEdgeConv(nn.Module):
    """EdgeConv over the mesh edges and over kNN, concatenated and fused (RigNet's GMEdgeConv idea)."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.mesh = EdgeConv(cin, cout)
        self.knn = EdgeConv(cin, cout)
        self.fuse = nn.Sequential(nn.Linear(2 * cout, cout), nn.ReLU(inplace=True))

    def forward(self, x, mesh_nbr, knn_nbr):
        return self.fuse(torch.cat([self.mesh(x, mesh_nbr), self.knn(x, knn_nbr)], dim=-1))


class SkinNet(nn.Module):
    """``forward(GraphBatch) -> (N, 22)`` log-probabilities per vertex."""

    def __init__(self, channels: int = 48, layers: int = 3, global_channels: int = 128, head=(128, 64),
                 knn: int = 8, tau: float = 0.02, in_dim: int = FEATURE_DIM, num_joints: int = NUM_JOINTS):
        super().__init__()
        head = tuple(int(h) for h in head)
        self.hparams = dict(channels=channels, layers=layers, global_channels=global_channels, head=list(head),
                            knn=knn, tau=tau, in_dim=in_dim, num_joints=num_joints)
        c = channels
        self.embed = nn.Sequential(nn.Linear(in_dim, c), nn.ReLU(inplace=True), nn.Linear(c, c), nn.ReLU(inplace=True))
        self.convs = nn.ModuleList([DualEdgeConv(c, c) for _ in range(layers)])
        local = c * (layers + 1)
        self.glob = nn.Sequential(nn.Linear(local, global_channels), nn.ReLU(inplace=True))
        dims = [local + global_channels, *head]
        mlp: list[nn.Module] = []
        for a, b in zip(dims[:-1], dims[1:]):
            mlp += [nn.Linear(a, b), nn.ReLU(inplace=True)]
        self.head = nn.Sequential(*mlp, nn.Linear(dims[-1], num_joints))

    def forward(self, g: GraphBatch) -> torch.Tensor:
        h = self.embed(g.x)
        feats = [h]
        for conv in self.convs:
            h = conv(h, g.mesh_nbr, g.knn_nbr)
            feats.append(h)
        local = torch.cat(feats, dim=-1)
        gfeat = scatter_max(self.glob(local), g.batch, g.num_graphs)  # (B, G) one per mesh
        logits = self.head(torch.cat([local, gfeat.index_select(0, g.batch)], dim=-1))
        return torch.log_softmax(logits, dim=-1)


def merge_placed_weights(target: torch.Tensor, joint_mask: torch.Tensor) -> torch.Tensor:
    """(N, 22) weights with each left-out joint's (``joint_mask`` 0) weight moved onto its
    nearest kept ancestor: a placed toe's weight was the foot's before the rule split it."""
    t = target.clone()
    keep = joint_mask.to(torch.bool)
    for j in range(NUM_JOINTS - 1, 0, -1):  # children before parents: chains collapse upwards
        drop = ~keep[:, j]
        if drop.any():
            moved = torch.where(drop, t[:, j], torch.zeros_like(t[:, j]))
            t[:, PARENTS[j]] = t[:, PARENTS[j]] + moved
            t[:, j] = t[:, j] - moved
    return t


def soft_cross_entropy(log_probs: torch.Tensor, target: torch.Tensor, batch: torch.Tensor | None = None,
                       num_graphs: int | None = None, joint_mask: torch.Tensor | None = None) -> torch.Tensor:
    """-sum_j w_j log p_j per vertex, averaged per mesh then over meshes (so a big mesh
    does not outweigh a small one).

    ``joint_mask`` (N, 22) per vertex, 0 for joints a rule placed: the prediction is
    renormalised over the kept joints and the target's placed weight merged into the
    parent (:func:`merge_placed_weights`), so the placed joints' outputs get no gradient.
    """
    if joint_mask is not None and not bool(joint_mask.all()):
        keep = joint_mask.to(log_probs.device, torch.bool)
        lp = log_probs.masked_fill(~keep, float("-inf"))
        lp = (lp - torch.logsumexp(lp, dim=-1, keepdim=True)).masked_fill(~keep, 0.0)
        per_vertex = -(merge_placed_weights(target, keep) * lp).sum(-1)
    else:
        per_vertex = -(target * log_probs).sum(-1)
    if batch is None:
        return per_vertex.mean()
    n = num_graphs if num_graphs is not None else int(batch.max()) + 1
    sums = per_vertex.new_zeros(n).index_add_(0, batch, per_vertex)
    counts = per_vertex.new_zeros(n).index_add_(0, batch, torch.ones_like(per_vertex))
    return (sums / counts.clamp(min=1)).mean()


def skin_metrics(pred: torch.Tensor, gt: torch.Tensor, threshold: float = 1e-4) -> dict[str, float]:
    """RigNet-style skinning metrics on (already filtered) weights, summed over vertices.

    For each vertex the influence sets are the joints with weight > ``threshold``
    in the prediction and in the ground truth; precision = |P & G| / |P|,
    recall = |P & G| / |G|, per vertex; L1 = sum_j |w_pred - w_gt| per vertex.
    Returns sums and the vertex count so callers can aggregate across batches and
    ranks before dividing. Same definition as autorig.evaluate.metrics.skinning_metrics.
    """
    P = pred > threshold
    G = gt > threshold
    inter = (P & G).sum(-1).float()
    prec = inter / P.sum(-1).clamp(min=1).float()
    rec = inter / G.sum(-1).clamp(min=1).float()
    l1 = (pred - gt).abs().sum(-1)
    return {"l1_sum": float(l1.sum()), "precision_sum": float(prec.sum()), "recall_sum": float(rec.sum()),
            "count": float(pred.shape[0])}


def build_skinnet(cfg_model: dict) -> SkinNet:
    keys = ("channels", "layers", "global_channels", "head", "knn", "tau")
    return SkinNet(**{k: cfg_model[k] for k in keys if k in cfg_model})
