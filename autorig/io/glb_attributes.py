"""Per-vertex attributes as a skinned GLB stores them: four joint influences and unit normals.

Shared by the plain-mesh writer (:func:`autorig.io.gltf.write_rigged_glb`) and the writer
of a textured look's primitives (:mod:`autorig.io.look_gltf`); imports neither.
"""
from __future__ import annotations

import numpy as np

from autorig.errors import InputError


def top4_influences(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """JOINTS_0 and WEIGHTS_0 from (V, J) weights: the four largest per vertex.

    Returns (V, 4) joint indices (uint8, uint16 above 256 joints) and (V, 4) float32
    weights summing to 1 to float32 rounding. Raises InputError for a vertex without weight.
    """
    W = np.clip(np.asarray(weights, dtype=np.float64), 0.0, None)
    V, J = W.shape
    idx = np.argsort(-W, axis=1, kind="stable")[:, :4]
    w = np.take_along_axis(W, idx, axis=1)
    s = w.sum(axis=1, keepdims=True)
    if (s <= 0).any():
        raise InputError(f"{int((s <= 0).sum())} vertices have no skin weight")
    w = w / s
    w32 = w.astype(np.float32)
    # Unused slots point at joint 0 with weight 0 (what the validator expects).
    idx = np.where(w32 > 0, idx, 0)
    # Make every row sum to 1 in float32, putting the rounding residue on the largest weight.
    resid = (1.0 - w32.astype(np.float64).sum(axis=1)).astype(np.float32)
    w32[:, 0] += resid
    return idx.astype(np.uint8 if J <= 256 else np.uint16), w32


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """NORMAL: (V, 3) float32 unit area-weighted normals of verts (V, 3) over faces (F, 3)."""
    v = np.asarray(verts, dtype=np.float64)
    tri = v[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    ln = np.linalg.norm(n, axis=1)
    ok = ln > 1e-20
    n[ok] /= ln[ok, None]
    n[~ok] = [0.0, 1.0, 0.0]  # isolated or degenerate vertices still need a unit normal
    n32 = n.astype(np.float32)
    return n32 / np.linalg.norm(n32, axis=1, keepdims=True)
