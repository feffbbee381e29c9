"""Skinned GLB output (22 Mixamo-named joints, optional clips) and skinned glTF input.

Writing follows DESIGN.md: bind frames are world-aligned, so each joint node's rest
transform is a pure translation (its bind offset from the parent), the inverse bind
matrices are ``T(-b_j)``, and an animated local rotation is exactly the local rotation
``L_j = R_parent^T R_j``. The Hips node is the skeleton root; its animated translation
is the posed Hips position.
"""
from __future__ import annotations

import base64
import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autorig.errors import InputError
from autorig.io.atomic import atomic_write_bytes
from autorig.io.glb_attributes import top4_influences, vertex_normals
from autorig.io.gltf_doc import GltfDocument

# glTF enums
_FLOAT, _UBYTE, _USHORT, _UINT, _BYTE, _SHORT = 5126, 5121, 5123, 5125, 5120, 5122
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_DTYPE = {_FLOAT: np.float32, _UBYTE: np.uint8, _USHORT: np.uint16, _UINT: np.uint32, _BYTE: np.int8, _SHORT: np.int16}


@dataclass
class GltfAnimation:
    """One clip for :func:`write_rigged_glb`.

    Attributes:
        name: clip name. fps: frames per second.
        local_rot: (T, 22, 3, 3) local joint rotations.
        root_pos: (T, 3) posed Hips position (file units).
    """

    name: str
    fps: float
    local_rot: np.ndarray
    root_pos: np.ndarray
    times: np.ndarray | None = None  # (T,) seconds; default ``arange(T) / fps``

    @classmethod
    def coerce(cls, a) -> "GltfAnimation":
        """Accept a GltfAnimation or a mapping with name, local_rot, root_pos and fps or times."""
        if isinstance(a, cls):
            return a
        if isinstance(a, dict):
            times = a.get("times")
            fps = a.get("fps")
            if fps is None:
                if times is None or len(times) < 2:
                    fps = 30.0
                else:
                    fps = 1.0 / float(np.median(np.diff(np.asarray(times, dtype=np.float64))))
            return cls(str(a.get("name", "clip")), float(fps), a["local_rot"], a["root_pos"],
                       None if times is None else np.asarray(times, dtype=np.float64))
        raise TypeError(f"not an animation: {type(a).__name__}")


class _Builder:
    def __init__(self) -> None:
        self.blob = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, data: np.ndarray, ctype: int, atype: str, target: int | None = None,
            minmax: bool = False, normalized: bool = False) -> int:
        data = np.ascontiguousarray(data, dtype=_DTYPE[ctype])
        while len(self.blob) % 4:
            self.blob.append(0)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": int(data.nbytes)}
        if target is not None:
            view["target"] = target
        self.blob.extend(data.tobytes())
        self.views.append(view)
        count = int(data.shape[0])
        acc = {"bufferView": len(self.views) - 1, "componentType": ctype, "count": count, "type": atype}
        if normalized:
            acc["normalized"] = True
        if minmax:
            flat = data.reshape(count, -1)
            conv = float if ctype == _FLOAT else int
            acc["min"] = [conv(v) for v in flat.min(axis=0)]
            acc["max"] = [conv(v) for v in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _continuous_quats(R: np.ndarray) -> np.ndarray:
    """(T, J, 3, 3) -> (T, J, 4) xyzw with sign chosen frame to frame (no long-way blends)."""
    from autorig.geometry.rotations import matrix_to_quaternion

    q = np.asarray(matrix_to_quaternion(np.asarray(R, dtype=np.float64)))
    for t in range(1, len(q)):
        flip = (q[t] * q[t - 1]).sum(axis=-1) < 0
        q[t, flip] *= -1
    return q


def _glb_bytes(doc: dict, blob: bytes) -> bytes:
    js = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    js += b" " * ((4 - len(js) % 4) % 4)
    blob = bytes(blob) + b"\x00" * ((4 - len(blob) % 4) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(blob), b"BIN\x00") + blob)


def write_rigged_glb(
    path: str | Path,
    verts: np.ndarray,
    faces: np.ndarray,
    weights: np.ndarray,
    bind_joints: np.ndarray,
    animations: list[GltfAnimation] | None = None,
    joint_names: list[str] | None = None,
    mesh_name: str = "Character",
    look=None,
    normals: list[np.ndarray] | None = None,
    compress: str | None = None,
) -> None:
    """Write a skinned character as one GLB (atomically).

    Args:
        verts: (V, 3) bind-pose mesh (file units). faces: (F, 3).
        weights: (V, 22) skin weights (the 4 largest are kept and renormalised).
        bind_joints: (22, 3) bind joint positions.
        animations: clips of local rotations (T, 22, 3, 3) and Hips positions (T, 3).
        joint_names: node names, default ``mixamorig:Hips`` ... (the 22 Mixamo names).
        look: the input's :class:`autorig.io.materials.Look` over ``verts``: each of its
            primitives is written with its own vertices (``verts``/``weights`` rows of its
            ``verts_index``), UV sets, colours and material, one glTF mesh per input mesh,
            with the images embedded. None or a plain look: one primitive, grey material.
        normals: per look primitive, (n, 3) bind-pose unit normals (default: smooth
            normals of ``verts``, shared across seams).
        compress: None (plain), ``"draco"`` or ``"meshopt"``: the geometry compressed
            as :mod:`autorig.io.gltf_compress` describes.
    """
    from autorig.skeleton import PARENTS, mixamo_names

    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    bind = np.asarray(bind_joints, dtype=np.float64)
    J = len(PARENTS)
    names = list(joint_names or mixamo_names())
    if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) == 0:
        raise InputError("write_rigged_glb: verts must be (V, 3) with V > 0")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0 or faces.min() < 0 or faces.max() >= len(verts):
        raise InputError("write_rigged_glb: faces must be (F, 3) indices into verts")
    if bind.shape != (J, 3) or not np.isfinite(bind).all():
        raise InputError(f"write_rigged_glb: bind_joints must be ({J}, 3) and finite")
    if np.shape(weights) != (len(verts), J):
        raise InputError(f"write_rigged_glb: weights must be ({len(verts)}, {J})")
    if len(names) != J:
        raise InputError(f"write_rigged_glb: {len(names)} joint names for {J} joints")
    if not np.isfinite(verts).all():
        raise InputError("write_rigged_glb: vertices must be finite")

    b = _Builder()
    if look is not None and not getattr(look, "is_plain", True):
        from autorig.io.look_gltf import add_look

        meshes, look_doc = add_look(b, look, verts, weights, normals, mesh_name)
    else:
        pos = b.add(verts.astype(np.float32), _FLOAT, "VEC3", _ARRAY_BUFFER, minmax=True)
        nrm = b.add(vertex_normals(verts, faces), _FLOAT, "VEC3", _ARRAY_BUFFER)
        jidx, jw = top4_influences(weights)
        jo = b.add(jidx, _UBYTE if jidx.dtype == np.uint8 else _USHORT, "VEC4", _ARRAY_BUFFER)
        wo = b.add(jw, _FLOAT, "VEC4", _ARRAY_BUFFER)
        ind = b.add(faces.reshape(-1).astype(np.uint32), _UINT, "SCALAR", _ELEMENT_ARRAY_BUFFER, minmax=True)
        meshes = [{"name": mesh_name, "primitives": [{
            "attributes": {"POSITION": pos, "NORMAL": nrm, "JOINTS_0": jo, "WEIGHTS_0": wo},
            "indices": ind, "mode": 4, "material": 0}]}]
        look_doc = {"materials": [{"name": "default", "pbrMetallicRoughness": {
            "baseColorFactor": [0.8, 0.8, 0.8, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.9}}]}
    ibm = np.tile(np.eye(4, dtype=np.float32), (J, 1, 1))
    ibm[:, :3, 3] = -bind
    ibm_acc = b.add(np.transpose(ibm, (0, 2, 1)).reshape(J, 16), _FLOAT, "MAT4")  # column-major

    # Nodes: one per mesh (all skinned by skin 0), then M + j = joint j.
    M = len(meshes)
    nodes: list[dict] = [{"name": m["name"], "mesh": i, "skin": 0} for i, m in enumerate(meshes)]
    for j in range(J):
        p = PARENTS[j]
        off = bind[j] - (bind[p] if p >= 0 else 0.0)
        nodes.append({"name": names[j], "translation": [float(x) for x in off]})
    for j in range(J):
        kids = [M + c for c in range(J) if PARENTS[c] == j]
        if kids:
            nodes[M + j]["children"] = kids
    root = M + PARENTS.index(-1)

    anims = []
    for a in animations or []:
        a = GltfAnimation.coerce(a)
        R = np.asarray(a.local_rot, dtype=np.float64)
        T = R.shape[0]
        if R.shape != (T, J, 3, 3) or T == 0:
            raise InputError(f"animation {a.name!r}: local_rot must be (T, {J}, 3, 3) with T > 0")
        rp = np.asarray(a.root_pos, dtype=np.float64).reshape(T, 3)
        if not (np.isfinite(R).all() and np.isfinite(rp).all()) or not a.fps > 0:
            raise InputError(f"animation {a.name!r}: non-finite values or fps <= 0")
        times = (np.arange(T) / float(a.fps) if a.times is None else np.asarray(a.times, np.float64)).astype(np.float32)
        if times.shape != (T,) or (T > 1 and not (np.diff(times) > 0).all()):
            raise InputError(f"animation {a.name!r}: times must be {T} strictly increasing values")
        t_acc = b.add(times, _FLOAT, "SCALAR", minmax=True)
        q = _continuous_quats(R).astype(np.float32)
        q /= np.linalg.norm(q, axis=-1, keepdims=True)
        samplers, channels = [], []
        for j in range(J):
            out = b.add(q[:, j], _FLOAT, "VEC4")
            samplers.append({"input": t_acc, "output": out, "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": M + j, "path": "rotation"}})
        out = b.add(rp.astype(np.float32), _FLOAT, "VEC3")
        samplers.append({"input": t_acc, "output": out, "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": root, "path": "translation"}})
        anims.append({"name": str(a.name), "samplers": samplers, "channels": channels})

    doc = {
        "asset": {"version": "2.0", "generator": "autorig"},
        "scene": 0,
        "scenes": [{"nodes": list(range(M)) + [root]}],
        "nodes": nodes,
        "meshes": meshes,
        **look_doc,
        "skins": [{"joints": [M + j for j in range(J)], "inverseBindMatrices": ibm_acc, "skeleton": root}],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": len(b.blob) + (-len(b.blob)) % 4}],
    }
    if anims:
        doc["animations"] = anims
    blob = bytes(b.blob)
    if compress:
        from autorig.io.gltf_compress import compress_gltf

        doc, blob = compress_gltf(doc, blob, compress)
    atomic_write_bytes(path, _glb_bytes(doc, blob))


# --------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------


#: The reader's document (kept under this name for the readers below and the tests).
_Doc = GltfDocument


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], axis=-1)
    return R.reshape(q.shape[:-1] + (3, 3))


def _trs_matrix(t: np.ndarray, q: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(..., 3), (..., 4) xyzw, (..., 3) -> (..., 4, 4) T R S."""
    R = _quat_to_mat(q)
    M = np.zeros(R.shape[:-2] + (4, 4))
    M[..., :3, :3] = R * s[..., None, :]
    M[..., :3, 3] = t
    M[..., 3, 3] = 1.0
    return M


def _slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    d = (q0 * q1).sum(-1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1, 1))
    sin = np.sin(theta)
    small = sin < 1e-8
    a = np.where(small, 1 - u, np.sin((1 - u) * theta) / np.where(small, 1, sin))
    c = np.where(small, u, np.sin(u * theta) / np.where(small, 1, sin))
    q = a * q0 + c * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _sample(times: np.ndarray, values: np.ndarray, interp: str, t: np.ndarray, path: str) -> np.ndarray:
    """Sample one glTF sampler at times t. CUBICSPLINE uses its keyframe values with
    linear blending between them (tangents ignored)."""
    if interp == "CUBICSPLINE":
        values = values.reshape(len(times), 3, -1)[:, 1]
    if len(times) == 1:
        return np.repeat(values[:1], len(t), axis=0)
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    t0, t1 = times[k], times[k + 1]
    u = np.clip((t - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0, 1.0)[:, None]
    if interp == "STEP":
        return np.where(u >= 1.0, values[k + 1], values[k])
    if path == "rotation":
        return _slerp(values[k], values[k + 1], u)
    return (1 - u) * values[k] + u * values[k + 1]


#: Largest disagreement, as a fraction of the skeleton's size, between two joints'
#: ``W_j IBM_j`` for them to count as showing the same bind frame (float32 files).
FRAME_TOL = 1e-3


def _frame_deviation(A: np.ndarray, B: np.ndarray, pts: np.ndarray) -> float:
    """How far two placements (4, 4) put skin-space points ``pts`` (K, 3) apart,
    relative to the placed points' extent (scale-free)."""
    pa = pts @ A[:3, :3].T + A[:3, 3]
    pb = pts @ B[:3, :3].T + B[:3, 3]
    size = float(np.linalg.norm(pa.max(0) - pa.min(0))) or 1.0
    return float(np.linalg.norm(pa - pb, axis=1).max()) / size


def skin_bind_frame(joint_world: np.ndarray, ibm: np.ndarray, candidates: list[np.ndarray],
                    order: np.ndarray | None = None) -> tuple[np.ndarray, str]:
    """Where a glTF skin's bind space sits in the world: the matrix ``G`` with
    ``G v`` the bind-pose world position of a skin-space vertex ``v``.

    glTF skins a vertex as ``sum_j w_j W_j IBM_j v`` (the mesh node's own transform is
    ignored), so joint ``j`` stands at its bind transform exactly when ``W_j IBM_j = G``;
    when the nodes rest in the bind pose every joint gives the same ``G``. Files whose
    nodes rest in an animation pose leave only some joints there, and siblings under a
    posed parent agree with each other on a wrong value, so a majority vote misleads.
    ``G`` is therefore the first of the ``candidates`` (the mesh node's world matrix,
    then the armature's: the frames exporters write inverse bind matrices against) that
    at least one joint confirms; failing that, the root-most joint's ``W_j IBM_j``.

    Args:
        joint_world: (J, 4, 4) joint node-to-world in the nodes' stored pose.
        ibm: (J, 4, 4) inverse bind matrices.
        candidates: (4, 4) matrices to try, in order of preference.
        order: (J,) joint indices root-most first (default: file order).
    Returns:
        (G (4, 4), which rule chose it: ``"candidate <i>"`` or ``"root joint"``).
    """
    M = joint_world @ ibm
    pts = np.linalg.inv(ibm)[:, :3, 3]
    order = np.arange(len(M)) if order is None else np.asarray(order)
    for i, C in enumerate(candidates):
        if any(_frame_deviation(M[k], C, pts) < FRAME_TOL for k in range(len(M))):
            return np.asarray(C, dtype=np.float64).copy(), f"candidate {i}"
    return M[order[0]].copy(), "root joint"


def _primitives(d: "_Doc", mesh_index: int, path: Path):
    """(verts (V, 3), faces (F, 3), attributes) of each triangle primitive of a mesh."""
    for prim in d.j["meshes"][mesh_index]["primitives"]:
        if prim.get("mode", 4) != 4:
            continue
        attr = prim["attributes"]
        if "POSITION" not in attr:
            continue
        v = d.accessor(attr["POSITION"])
        f = (d.accessor(prim["indices"]).reshape(-1) if "indices" in prim else np.arange(len(v))).astype(np.int64)
        if len(f) % 3:
            raise InputError(f"{path}: a triangle primitive has {len(f)} indices")
        yield v, f.reshape(-1, 3), attr


def _apply(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    return v @ M[:3, :3].T + M[:3, 3]


def read_rigged_gltf(path: str | Path, anim: bool = True):
    """Read a skinned GLB/glTF into a :class:`autorig.io.character_model.RiggedCharacter`.

    Frames: every vertex and bind matrix is put in the glTF world of the bind pose.
    A skinned mesh's vertices and its skin's ``IBM_j^-1`` live in the skin's bind space,
    which :func:`skin_bind_frame` places in the world (``G``): vertices become ``G v``
    and bind matrices ``G IBM_j^-1``, so node scales and rotations on the armature, its
    ancestors or the mesh nodes (100x scales, Z-up armatures) reach joints and vertices
    alike. Several skins and meshes are merged, each with its own ``G``.

    Unskinned meshes: see :mod:`autorig.io.character` (``UNSKINNED_RULE``): a mesh
    under a joint that carries skin weight is kept as a rigid part of that joint; one
    under a joint with no skin weight (hand slots, prop sockets) or under no joint is
    dropped. Both lists are recorded on the character.
    """
    from autorig.io.character_model import RiggedCharacter, body_joints, clip_from_world, normalise_rows, world_chain

    path = Path(path)
    d = _Doc(path)
    j = d.j
    nodes = j.get("nodes", [])
    N = len(nodes)
    parent = np.full(N, -1, dtype=np.int64)
    for i, n in enumerate(nodes):
        for c in n.get("children", []):
            parent[c] = i
    rest_t = np.zeros((N, 3))
    rest_q = np.tile([0.0, 0.0, 0.0, 1.0], (N, 1))
    rest_s = np.ones((N, 3))
    fixed = {}
    for i, n in enumerate(nodes):
        if "matrix" in n:
            fixed[i] = np.asarray(n["matrix"], dtype=np.float64).reshape(4, 4).T
        rest_t[i] = n.get("translation", rest_t[i])
        rest_q[i] = n.get("rotation", rest_q[i])
        rest_s[i] = n.get("scale", rest_s[i])

    def local_mats(t, q, s):
        L = _trs_matrix(t, q, s)
        for i, M in fixed.items():
            L[..., i, :, :] = M
        return L

    skins = j.get("skins", [])
    if not skins:
        raise InputError(f"{path}: the file has no skin (not a rigged character)")
    joint_nodes: list[int] = []
    for sk in skins:
        for n in sk["joints"]:
            if n not in joint_nodes:
                joint_nodes.append(n)
    jindex = {n: k for k, n in enumerate(joint_nodes)}
    S = len(joint_nodes)

    def joint_ancestor(n: int) -> int:
        n = int(parent[n])
        while n >= 0 and n not in jindex:
            n = int(parent[n])
        return jindex.get(n, -1)

    def node_depth(n: int) -> int:
        k = 0
        while parent[n] >= 0:
            n = int(parent[n])
            k += 1
        return k

    parents = np.array([joint_ancestor(n) for n in joint_nodes], dtype=np.int64)
    rest_world = world_chain(local_mats(rest_t, rest_q, rest_s), parent)
    mesh_nodes = [i for i, n in enumerate(nodes) if "mesh" in n]
    frames: list[np.ndarray] = []
    bind = np.full((S, 4, 4), np.nan)
    for si, sk in enumerate(skins):
        jn = list(sk["joints"])
        if "inverseBindMatrices" in sk:
            ibm = d.accessor(sk["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
        else:
            ibm = np.tile(np.eye(4), (len(jn), 1, 1))
        users = [i for i in mesh_nodes if nodes[i].get("skin") == si]
        order = np.array(sorted(range(len(jn)), key=lambda k: (node_depth(jn[k]), k)))
        root_parent = int(parent[jn[order[0]]])
        cands = [rest_world[u] for u in users[:1]] + ([rest_world[root_parent]] if root_parent >= 0 else [np.eye(4)])
        G, _ = skin_bind_frame(rest_world[jn], ibm, cands, order)
        frames.append(G)
        for k, n in enumerate(jn):
            if np.isnan(bind[jindex[n], 0, 0]):
                bind[jindex[n]] = G @ np.linalg.inv(ibm[k])

    verts, scene, faces, weights, off = [], [], [], [], 0
    unweighted = 0
    for ni in mesh_nodes:
        n = nodes[ni]
        if "skin" not in n:
            continue
        sk = skins[n["skin"]]
        G = frames[n["skin"]]
        cols = np.array([jindex[x] for x in sk["joints"]])
        for v, f, attr in _primitives(d, n["mesh"], path):
            W = np.zeros((len(v), S))
            k = 0
            while f"JOINTS_{k}" in attr and f"WEIGHTS_{k}" in attr:
                ji = d.accessor(attr[f"JOINTS_{k}"]).astype(np.int64)
                wv = d.accessor(attr[f"WEIGHTS_{k}"]).astype(np.float64)
                for c in range(ji.shape[1]):
                    np.add.at(W, (np.arange(len(v)), cols[ji[:, c]]), wv[:, c])
                k += 1
            W, zero = normalise_rows(W)
            if zero.any():
                a = joint_ancestor(ni)
                W[zero, a if a >= 0 else 0] = 1.0
                unweighted += int(zero.sum())
            verts.append(_apply(G, v))
            scene.append(_apply(rest_world[ni], v))
            faces.append(f + off)
            weights.append(W)
            off += len(v)
    if not verts:
        raise InputError(f"{path}: no skinned triangle mesh in the file")
    n_skinned = off
    names = [str(nodes[n].get("name", f"joint{k}")) for k, n in enumerate(joint_nodes)]
    deforms = body_joints(names, parents, np.concatenate(weights).sum(axis=0))

    # Unskinned meshes (UNSKINNED_RULE in autorig.io.character).
    rigid, dropped = [], []
    for ni in mesh_nodes:
        n = nodes[ni]
        if "skin" in n:
            continue
        name = str(n.get("name") or j["meshes"][n["mesh"]].get("name") or f"mesh{n['mesh']}")
        a = int(ni) if ni in jindex else None
        jj = jindex[a] if a is not None else joint_ancestor(ni)
        if jj < 0 or not deforms[jj]:
            dropped.append(name)
            continue
        # Carried by a deforming bone: placed where that bone's bind pose puts it.
        rel = bind[jj] @ np.linalg.inv(rest_world[joint_nodes[jj]]) @ rest_world[ni]
        for v, f, _ in _primitives(d, n["mesh"], path):
            W = np.zeros((len(v), S))
            W[:, jj] = 1.0
            verts.append(_apply(rel, v))
            scene.append(_apply(rest_world[ni], v))
            faces.append(f + off)
            weights.append(W)
            off += len(v)
        rigid.append(name)
    rest = np.concatenate(verts)
    Wall = np.concatenate(weights)
    Fall = np.concatenate(faces)
    if not np.isfinite(rest).all():
        raise InputError(f"{path}: NaN or infinite vertex coordinates")

    from autorig.geometry.kinematics import lbs

    M0 = rest_world[joint_nodes] @ np.linalg.inv(bind)
    posed = lbs(rest, Wall, M0)
    ch = RiggedCharacter(
        rest_verts=rest, faces=Fall, posed_verts=posed, joint_names=names, parents=parents,
        bind_matrices=bind, weights=Wall, up_axis="Y", unit_meters=1.0, source=str(path),
        unweighted=unweighted, dropped_meshes=dropped, rigid_meshes=rigid, scene_verts=np.concatenate(scene),
        skinned_vertices=n_skinned,
    )
    if anim:
        for ai, a in enumerate(j.get("animations", [])):
            chans = [c for c in a.get("channels", []) if c.get("target", {}).get("node") is not None
                     and c["target"].get("path") in ("translation", "rotation", "scale")]
            if not chans:
                continue
            inputs = [d.accessor(a["samplers"][c["sampler"]]["input"]).reshape(-1) for c in chans]
            t0 = min(float(x.min()) for x in inputs)
            t1 = max(float(x.max()) for x in inputs)
            steps = np.concatenate([np.diff(x) for x in inputs if len(x) > 1] or [np.array([1 / 30])])
            steps = steps[steps > 1e-6]
            fps = float(np.round(1.0 / np.median(steps), 3)) if len(steps) else 30.0
            nf = int(round((t1 - t0) * fps)) + 1
            t = t0 + np.arange(nf) / fps
            t = np.minimum(t, t1)
            T_ = np.repeat(rest_t[None], nf, 0)
            Q_ = np.repeat(rest_q[None], nf, 0)
            S_ = np.repeat(rest_s[None], nf, 0)
            for c, tin in zip(chans, inputs):
                smp = a["samplers"][c["sampler"]]
                vals = d.accessor(smp["output"])
                node, pth = c["target"]["node"], c["target"]["path"]
                v = _sample(tin, vals, smp.get("interpolation", "LINEAR"), t, pth)
                {"translation": T_, "rotation": Q_, "scale": S_}[pth][:, node] = v
            world = world_chain(local_mats(T_, Q_, S_), parent)[:, joint_nodes]
            ch.clips.append(clip_from_world(str(a.get("name", f"clip{ai}")), fps, world, bind, parents))
    return ch
