"""The look's part of a rigged GLB: one primitive per input primitive, materials, embedded images.

Used by :func:`autorig.io.gltf.write_rigged_glb`; each primitive takes the rows of the
rig's T-pose vertices and weights that its ``verts_index`` names.
"""
from __future__ import annotations

import numpy as np

from autorig.io.glb_attributes import top4_influences, vertex_normals
from autorig.io.materials import Look, gltf_image, smooth_normals

_FLOAT, _UBYTE, _USHORT, _UINT = 5126, 5121, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963

#: The material for primitives the input gave none (the writer's plain grey).
DEFAULT_MATERIAL = {"name": "default", "pbrMetallicRoughness": {
    "baseColorFactor": [0.8, 0.8, 0.8, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.9}}


def _raw_view(b, data: bytes) -> int:
    while len(b.blob) % 4:
        b.blob.append(0)
    b.views.append({"buffer": 0, "byteOffset": len(b.blob), "byteLength": len(data)})
    b.blob.extend(data)
    return len(b.views) - 1


def _extension_names(d, out: set) -> None:
    if isinstance(d, dict):
        for k, v in d.items():
            if k == "extensions" and isinstance(v, dict):
                out.update(v.keys())
            _extension_names(v, out)
    elif isinstance(d, list):
        for v in d:
            _extension_names(v, out)


def add_look(b, look: Look, verts: np.ndarray, weights: np.ndarray, normals: list | None,
             mesh_name: str = "Character") -> tuple[list[dict], dict]:
    """Write the look's primitives and tables into the builder ``b``.

    Args:
        b: the GLB builder (``autorig.io.gltf._Builder``).
        verts: (V, 3) T-pose positions of the merged mesh. weights: (V, J).
        normals: per primitive (n, 3) unit normals, or None for smooth ones.
    Returns:
        (glTF meshes, dict of top-level ``materials``, ``textures``, ``images``,
        ``samplers``, ``extensionsUsed``).
    """
    look.check(len(verts))
    if normals is None:
        allv = smooth_normals(verts, np.concatenate([p.verts_index[p.faces] for p in look.primitives]))
        normals = [allv[p.verts_index] for p in look.primitives]
    materials = [m.to_gltf() for m in look.materials]
    default = None
    meshes: list[dict] = []
    mesh_of: dict[int, int] = {}
    for k, p in enumerate(look.primitives):
        v = np.asarray(verts, dtype=np.float64)[p.verts_index]
        n = np.asarray(normals[k], dtype=np.float64)
        bad = ~(np.linalg.norm(n, axis=1) > 1e-6) | ~np.isfinite(n).all(axis=1)
        if bad.any():
            n = n.copy()
            n[bad] = vertex_normals(v, p.faces)[bad]
        n32 = n.astype(np.float32)
        n32 /= np.linalg.norm(n32, axis=1, keepdims=True)
        attrs = {"POSITION": b.add(v.astype(np.float32), _FLOAT, "VEC3", _ARRAY_BUFFER, minmax=True),
                 "NORMAL": b.add(n32, _FLOAT, "VEC3", _ARRAY_BUFFER)}
        for s in sorted(p.uvs):
            attrs[f"TEXCOORD_{s}"] = b.add(np.asarray(p.uvs[s], dtype=np.float32), _FLOAT, "VEC2", _ARRAY_BUFFER)
        if p.colors is not None:
            attrs["COLOR_0"] = b.add(np.clip(np.asarray(p.colors, dtype=np.float32), 0, 1), _FLOAT, "VEC4",
                                     _ARRAY_BUFFER)
        jidx, jw = top4_influences(np.asarray(weights)[p.verts_index])
        attrs["JOINTS_0"] = b.add(jidx, _UBYTE if jidx.dtype == np.uint8 else _USHORT, "VEC4", _ARRAY_BUFFER)
        attrs["WEIGHTS_0"] = b.add(jw, _FLOAT, "VEC4", _ARRAY_BUFFER)
        ind = b.add(np.asarray(p.faces).reshape(-1).astype(np.uint32), _UINT, "SCALAR", _ELEMENT_ARRAY_BUFFER,
                    minmax=True)
        mat = p.material
        if mat is None:
            if default is None:
                default = len(materials)
                materials.append(dict(DEFAULT_MATERIAL))
            mat = default
        prim = {"attributes": attrs, "indices": ind, "mode": 4, "material": int(mat)}
        if p.mesh not in mesh_of:
            mesh_of[p.mesh] = len(meshes)
            meshes.append({"name": p.mesh_name or f"{mesh_name}_{len(meshes)}", "primitives": []})
        meshes[mesh_of[p.mesh]]["primitives"].append(prim)
    out: dict = {"materials": materials}
    if look.images:
        images = []
        for img in look.images:
            data, mime = gltf_image(img)
            entry = {"bufferView": _raw_view(b, data), "mimeType": mime}
            if img.name:
                entry["name"] = img.name
            images.append(entry)
        samplers, textures = [], []
        for t in look.textures:
            tex = {"source": int(t.image)}
            if t.sampler:
                tex["sampler"] = len(samplers)
                samplers.append({k: v for k, v in t.sampler.items() if k in ("magFilter", "minFilter", "wrapS", "wrapT")})
            if t.name:
                tex["name"] = t.name
            textures.append(tex)
        out["images"] = images
        out["textures"] = textures
        if samplers:
            out["samplers"] = samplers
    used: set = set()
    _extension_names(materials, used)
    if used:
        out["extensionsUsed"] = sorted(used)
    return meshes, out
