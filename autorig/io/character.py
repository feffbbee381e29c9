"""Rigged, animated characters from FBX and GLB/glTF: :func:`load_rigged`, and the FBX reader.

The character they return, its conventions and its mapping onto the 22 joints are in
:mod:`autorig.io.character_model`; the glTF reader is :func:`autorig.io.gltf.read_rigged_gltf`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from autorig.errors import InputError
from autorig.io.character_model import (
    RiggedCharacter,
    body_joints,
    clip_from_world,
    joint_depth,
    joint_depths,
    normalise_rows,
    world_chain,
)

RIGGED_SUFFIXES = (".fbx", ".glb", ".gltf")


# --------------------------------------------------------------------------------------
# FBX
# --------------------------------------------------------------------------------------


def _load_fbx_rigged(path: Path, anim: bool = True) -> RiggedCharacter:
    from autorig.io.fbx import read_fbx_scene

    d = read_fbx_scene(path, anim=anim)
    names = [str(n) for n in d["node_names"]]
    nparent = d["node_parent"]
    n2w = d["node_n2w"]
    ninst = int(d["num_instances"])

    # Joints: bone nodes plus any node a skin cluster binds to.
    is_joint = d["node_is_bone"].copy()
    for k in range(ninst):
        cb = d.get(f"inst{k}_cl_bone")
        if cb is not None:
            is_joint[cb[cb >= 0]] = True
    if not is_joint.any():
        raise InputError(f"{path}: the file has no skeleton (no bones, no skin clusters)")
    joint_nodes = np.flatnonzero(is_joint)
    jindex = {int(n): j for j, n in enumerate(joint_nodes)}

    def joint_ancestor(n: int) -> int:
        n = int(nparent[n])
        while n >= 0 and n not in jindex:
            n = int(nparent[n])
        return jindex.get(n, -1)

    parents = np.array([joint_ancestor(n) for n in joint_nodes], dtype=np.int64)

    # Bind transforms: skin clusters first, then the file's bind pose, then the stored
    # pose relative to the nearest bound ancestor.
    S = len(joint_nodes)
    bind = np.full((S, 4, 4), np.nan)
    for k in range(ninst):
        cb = d.get(f"inst{k}_cl_bone")
        if cb is None:
            continue
        for c, n in enumerate(cb):
            if n >= 0 and np.isnan(bind[jindex[int(n)], 0, 0]):
                bind[jindex[int(n)]] = d[f"inst{k}_cl_b2w"][c]
    for n, B in zip(d["pose_node"], d["pose_b2w"]):
        j = jindex.get(int(n))
        if j is not None and np.isnan(bind[j, 0, 0]):
            bind[j] = B
    order = sorted(range(S), key=lambda j: joint_depth(j, parents))
    for j in order:
        if np.isnan(bind[j, 0, 0]):
            p = parents[j]
            if p >= 0:
                # local transform of the joint relative to its joint parent, as stored
                rel = np.linalg.inv(n2w[joint_nodes[p]]) @ n2w[joint_nodes[j]]
                bind[j] = bind[p] @ rel
            else:
                bind[j] = n2w[joint_nodes[j]]

    verts, posed, scene, faces, weights = [], [], [], [], []
    kept, dropped, rigid, unweighted, off = [], [], [], 0, 0
    n_skinned = 0
    insts = [k for k in range(ninst) if len(d[f"inst{k}_faces"]) and len(d[f"inst{k}_verts"])]
    # Skinned instances first: which joints deform decides the unskinned ones (UNSKINNED_RULE).
    skinned = [k for k in insts if f"inst{k}_cl_bone" in d]
    wsum = np.zeros(S)
    for k in skinned:
        cb = d[f"inst{k}_cl_bone"]
        cols = np.array([jindex.get(int(n), -1) for n in cb])
        wc = cols[d[f"inst{k}_w_cluster"]]
        np.add.at(wsum, wc[wc >= 0], np.clip(d[f"inst{k}_w_value"][wc >= 0], 0, None))
    deforms = body_joints([names[n] for n in joint_nodes], parents, wsum)
    for k in skinned + [k for k in insts if k not in skinned]:
        pre = f"inst{k}_"
        v = d[pre + "verts"]
        f = d[pre + "faces"]
        node = int(d[pre + "node"])
        W = np.zeros((len(v), S))
        if pre + "cl_bone" in d:
            cb = d[pre + "cl_bone"]
            G = d[pre + "cl_b2w"][0] @ d[pre + "cl_g2b"][0]
            rest = v @ G[:3, :3].T + G[:3, 3]
            cols = np.array([jindex.get(int(n), -1) for n in cb])
            wc = cols[d[pre + "w_cluster"]]
            ok = wc >= 0
            np.add.at(W, (d[pre + "w_vert"][ok], wc[ok]), d[pre + "w_value"][ok])
            fallback = joint_ancestor(node) if joint_ancestor(node) >= 0 else int(np.argmin(joint_depths(parents)))
        else:
            a = node if node in jindex else None
            j = jindex[a] if a is not None else joint_ancestor(node)
            if j < 0 or not deforms[j]:
                dropped.append(str(d[pre + "name"]))
                continue
            # A rigid part carried by a deforming bone: weight 1 to that bone, placed
            # where the bone's bind pose puts it.
            g2w = d[pre + "g2w"]
            rel = bind[j] @ np.linalg.inv(n2w[joint_nodes[j]]) @ g2w
            rest = v @ rel[:3, :3].T + rel[:3, 3]
            W[:, j] = 1.0
            fallback = j
            rigid.append(str(d[pre + "name"]))
        W, zero = normalise_rows(W)
        if zero.any():
            W[zero, fallback] = 1.0
            unweighted += int(zero.sum())
        g2w = d[pre + "g2w"]
        if pre + "cl_bone" in d:
            n_skinned += len(v)
        verts.append(rest)
        posed.append(d[pre + "posed"])
        scene.append(v @ g2w[:3, :3].T + g2w[:3, 3])
        faces.append(f + off)
        weights.append(W)
        kept.append(k)
        off += len(v)
    if not verts:
        raise InputError(f"{path}: the file contains no mesh bound to its skeleton")

    ch = RiggedCharacter(
        rest_verts=np.concatenate(verts), faces=np.concatenate(faces), posed_verts=np.concatenate(posed),
        joint_names=[names[n] for n in joint_nodes], parents=parents, bind_matrices=bind,
        weights=np.concatenate(weights), up_axis=str(d["up_axis"]), unit_meters=float(d["unit_meters"]),
        source=str(path), unweighted=unweighted, dropped_meshes=dropped, rigid_meshes=rigid,
        scene_verts=np.concatenate(scene), skinned_vertices=n_skinned, _instances=kept,
    )
    if anim:
        fps = float(d["fps"])
        for si, sname in enumerate(d["stack_names"]):
            local = d.get(f"anim{si}_local")
            if local is None or len(local) == 0:
                continue
            world = world_chain(local, nparent)[:, joint_nodes]
            ch.clips.append(clip_from_world(str(sname), fps, world, bind, parents))
            ch._clip_stack.append(si)
            ch._clip_times.append(d[f"anim{si}_times"])
    return ch


# --------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------


def load_rigged(path: str | Path, anim: bool = True) -> RiggedCharacter:
    """Read a skinned character (FBX or GLB/glTF): merged skinned meshes, skeleton, bind
    transforms, renormalised weights and, with ``anim``, every clip sampled per frame.

    Raises:
        InputError: unreadable file, unsupported format, no skeleton or no skinned mesh.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".fbx":
        return _load_fbx_rigged(path, anim)
    if suffix in (".glb", ".gltf"):
        from autorig.io.gltf import read_rigged_gltf

        return read_rigged_gltf(path, anim)
    raise InputError(
        f"{path}: unsupported rigged format {suffix or '(no extension)'!r}; expected FBX, GLB or glTF"
    )
