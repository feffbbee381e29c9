"""A glTF/GLB file's meshes as its default scene shows them, with their look.

A viewer draws a skinned primitive at ``sum_k w_k * (joint_world_k @ inverse_bind_k) @ v``
(glTF 2.0 spec, "Skins": the skinned mesh node's own transform is ignored) and any
other primitive at ``node_world @ v``. Many Mixamo characters exported to glTF store
the skinned mesh Z-up in centimetres and put the 90-degree / 0.01 correction on the
armature node, which only the skin carries to the vertices; a reader that ignores the
skin sees the character lying down, 100 times too large. This reader applies it,
and the default morph-target weights, in the file's default scene pose (node rest
transforms; animations are not applied).

:func:`read_gltf_scene` returns the merged mesh the pipeline rigs (every primitive's
vertices concatenated, in traversal order) and a :class:`~autorig.io.materials.Look`
whose primitives index into it.
"""
from __future__ import annotations

import base64
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from autorig.errors import InputError
from autorig.io.materials import Image, Look, Material, Primitive, Texture, image_mime


def _local_matrix(node: dict) -> np.ndarray:
    from autorig.io.gltf import _trs_matrix

    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T
    t = np.asarray(node.get("translation", (0.0, 0.0, 0.0)), dtype=np.float64)
    q = np.asarray(node.get("rotation", (0.0, 0.0, 0.0, 1.0)), dtype=np.float64)
    s = np.asarray(node.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64)
    if not np.linalg.norm(q) > 0:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    return _trs_matrix(t, q, s)


def scene_node_order(j: dict) -> tuple[list[int], dict[int, np.ndarray]]:
    """Nodes of the default scene depth-first, and every reachable node's world matrix (4, 4)."""
    nodes = j.get("nodes", [])
    scenes = j.get("scenes", [])
    if scenes:
        roots = scenes[int(j.get("scene", 0)) if 0 <= int(j.get("scene", 0)) < len(scenes) else 0].get("nodes", [])
    else:  # no scene: every parentless node is a root
        children = {c for n in nodes for c in n.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    order: list[int] = []
    world: dict[int, np.ndarray] = {}
    stack = [(int(r), np.eye(4)) for r in reversed(roots)]
    while stack:
        i, parent = stack.pop()
        if i in world or not 0 <= i < len(nodes):
            continue  # a malformed file with a cycle or a bad index: visit once
        world[i] = parent @ _local_matrix(nodes[i])
        order.append(i)
        for c in reversed(nodes[i].get("children", [])):
            stack.append((int(c), world[i]))
    return order, world


def _triangles(prim: dict, indices: np.ndarray) -> np.ndarray | None:
    """(F, 3) triangles of a triangle, strip or fan primitive; None for points and lines."""
    mode = int(prim.get("mode", 4))
    i = indices.astype(np.int64)
    if mode == 4:
        return i[: len(i) // 3 * 3].reshape(-1, 3)
    if mode == 5:  # strip: every other triangle reversed to keep the winding
        if len(i) < 3:
            return np.zeros((0, 3), np.int64)
        k = np.arange(len(i) - 2)
        t = np.stack([i[k], i[k + 1], i[k + 2]], axis=1)
        odd = k % 2 == 1
        t[odd] = t[odd][:, [1, 0, 2]]
        return t
    if mode == 6:
        if len(i) < 3:
            return np.zeros((0, 3), np.int64)
        k = np.arange(1, len(i) - 1)
        return np.stack([np.full(len(k), i[0]), i[k], i[k + 1]], axis=1)
    return None


def read_look_tables(doc) -> tuple[list[Material], list[Texture], list[Image], list[str]]:
    """Materials, textures and images of a glTF document (images read from the GLB
    buffer, data URIs or files beside it). A missing image file becomes a warning, and
    textures that use it are dropped from the materials."""
    j = doc.j
    warnings: list[str] = []
    images: list[Image] = []
    image_map: dict[int, int] = {}
    ktx2: set[int] = set()
    for k, img in enumerate(j.get("images", [])):
        data = doc.image_bytes(img)
        if data is None:
            warnings.append(f"image {img.get('name') or img.get('uri') or k} is missing; its textures are dropped")
            continue
        mime = image_mime(data, str(img.get("mimeType", "image/png")))
        if mime == "image/ktx2":
            ktx2.add(k)
            continue
        image_map[k] = len(images)
        images.append(Image(data, mime,
                            str(img.get("name") or Path(unquote(img.get("uri", "") or "")).stem or f"image{k}")))
    samplers = j.get("samplers", [])
    textures: list[Texture] = []
    tex_map: dict[int, int] = {}
    basisu: list[str] = []
    for k, t in enumerate(j.get("textures", [])):
        src = t.get("source")
        name = None
        if src is None:  # only an extension's source: WebP (Pillow reads it), KTX2 (nothing here does)
            exts = t.get("extensions", {}) or {}
            name, src = next(((n, e.get("source")) for n, e in exts.items() if isinstance(e, dict) and "source" in e),
                             (None, None))
        if src in ktx2 or (src is None and name == "KHR_texture_basisu"):
            basisu.append(str(t.get("name") or k))
            continue
        if src not in image_map:
            continue
        s = t.get("sampler")
        sampler = dict(samplers[s]) if s is not None and 0 <= s < len(samplers) else None
        tex_map[k] = len(textures)
        textures.append(Texture(image_map[src], sampler, str(t.get("name", ""))))
    if basisu:
        warnings.append(f"{len(basisu)} KTX2 texture(s) (KHR_texture_basisu: {', '.join(basisu[:5])}"
                        f"{', ...' if len(basisu) > 5 else ''}) dropped: autorig does not decode KTX2 images")
    materials = []
    for m in j.get("materials", []):
        mat = Material.from_gltf(m)
        for attr in ("base_color_texture", "metallic_roughness_texture", "normal_texture", "occlusion_texture",
                     "emissive_texture"):
            ref = getattr(mat, attr)
            if ref is not None:
                if ref.index in tex_map:
                    ref.index = tex_map[ref.index]
                else:
                    setattr(mat, attr, None)
        # Extensions may name textures too (clearcoat, ...): keep them only when no
        # texture was dropped, so their indices stay right.
        if mat.extensions and tex_map != {k: k for k in range(len(j.get("textures", [])))}:
            mat.extensions = {}
        materials.append(mat)
    return materials, textures, images, warnings


def read_gltf_scene(path: str | Path) -> tuple[np.ndarray, np.ndarray, Look]:
    """Read every triangle primitive of a GLB/glTF's default scene, posed as a viewer shows it.

    Returns:
        verts (V, 3) float64 (file units, glTF's Y up), faces (F, 3) int64 over them,
        and the :class:`Look` (one :class:`Primitive` per drawn primitive instance,
        ``verts_index`` into ``verts``; normals carried through the same transforms).
    Raises:
        InputError: not glTF 2.0, missing buffers, no triangle mesh.
    """
    from autorig.io.gltf_doc import GltfDocument

    path = Path(path)
    doc = GltfDocument(path)
    j = doc.j
    nodes = j.get("nodes", [])
    meshes = j.get("meshes", [])
    skins = j.get("skins", [])
    order, world = scene_node_order(j)
    materials, textures, images, warnings = read_look_tables(doc)
    cache: dict[int, np.ndarray] = {}

    def acc(i: int) -> np.ndarray:
        if i not in cache:
            cache[i] = doc.accessor(int(i))
        return cache[i]

    ibm_cache: dict[int, np.ndarray] = {}

    def skin_mats(s: int) -> np.ndarray:
        """(J, 4, 4) joint_world @ inverse_bind for skin s."""
        if s not in ibm_cache:
            sk = skins[s]
            J = len(sk["joints"])
            if "inverseBindMatrices" in sk:
                ibm = acc(sk["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)[:J]
            else:
                ibm = np.tile(np.eye(4), (J, 1, 1))
            jw = np.stack([world.get(int(n), np.eye(4)) for n in sk["joints"]])
            M = jw @ ibm
            # A skin resting in its bind pose moves every vertex by one matrix (often the
            # identity): apply exactly that, so coincident vertices with different
            # weights stay coincident instead of drifting apart by round-off.
            tol = 1e-6 * (1.0 + np.abs(M[:, :3, 3]).max())
            if len(M) and np.abs(M - M[0]).max() <= tol:
                M0 = np.eye(4) if np.abs(M[0] - np.eye(4)).max() <= tol else M[0]
                M = np.broadcast_to(M0, M.shape)
            ibm_cache[s] = M
        return ibm_cache[s]

    verts, faces, prims = [], [], []
    off = 0
    for mesh_id, ni in enumerate(i for i in order if "mesh" in nodes[i]):
        node = nodes[ni]
        m = meshes[int(node["mesh"])]
        W = world[ni]
        default_w = node.get("weights", m.get("weights"))
        for prim in m.get("primitives", []):
            attr = prim.get("attributes", {})
            if "POSITION" not in attr:
                continue
            v = acc(attr["POSITION"]).astype(np.float64)
            n = len(v)
            idx = acc(prim["indices"]).reshape(-1) if "indices" in prim else np.arange(n)
            tri = _triangles(prim, idx)
            if tri is None or len(tri) == 0:
                continue
            if tri.min() < 0 or tri.max() >= n:
                raise InputError(f"{path}: a primitive's indices are out of range")
            nrm = acc(attr["NORMAL"]).astype(np.float64) if "NORMAL" in attr else None
            targets = prim.get("targets", [])
            if targets and default_w:
                for t, w in zip(targets, default_w):
                    if w and "POSITION" in t:
                        v = v + float(w) * acc(t["POSITION"])
                    if w and nrm is not None and "NORMAL" in t:
                        nrm = nrm + float(w) * acc(t["NORMAL"])
            skinned = "skin" in node and "JOINTS_0" in attr and "WEIGHTS_0" in attr and \
                0 <= int(node["skin"]) < len(skins)
            M = skin_mats(int(node["skin"])) if skinned else None
            if skinned and len(M) and _all_same(M):
                A = np.broadcast_to(M[0], (n, 4, 4))
            elif skinned:
                A = np.zeros((n, 4, 4))
                total = np.zeros(n)
                k = 0
                while f"JOINTS_{k}" in attr and f"WEIGHTS_{k}" in attr:
                    ji = acc(attr[f"JOINTS_{k}"]).astype(np.int64)
                    wv = acc(attr[f"WEIGHTS_{k}"]).astype(np.float64)
                    ji = np.clip(ji, 0, len(M) - 1)
                    for c in range(ji.shape[1]):
                        A += wv[:, c, None, None] * M[ji[:, c]]
                        total += wv[:, c]
                    k += 1
                ok = total > 1e-8
                A[ok] /= total[ok, None, None]
                A[~ok] = W  # unweighted vertices follow the node, as most viewers draw them
            else:
                A = np.broadcast_to(W, (n, 4, 4))
            pv = np.einsum("vab,vb->va", A[:, :3, :3], v) + A[:, :3, 3]
            if nrm is not None:
                inv_t = np.linalg.inv(A[:, :3, :3]).transpose(0, 2, 1) if not _all_same(A) else \
                    np.broadcast_to(np.linalg.inv(A[0, :3, :3]).T, (n, 3, 3))
                nrm = np.einsum("vab,vb->va", inv_t, nrm)
                ln = np.linalg.norm(nrm, axis=1)
                good = ln > 1e-20
                nrm[good] /= ln[good, None]
                nrm[~good] = (0.0, 1.0, 0.0)
            if np.linalg.det(A[0, :3, :3]) < 0 and _all_same(A):
                tri = tri[:, [0, 2, 1]]  # a mirroring node keeps the faces' outside out
            uvs = {}
            s = 0
            while f"TEXCOORD_{s}" in attr:
                uvs[s] = acc(attr[f"TEXCOORD_{s}"]).astype(np.float64)[:, :2]
                s += 1
            colors = None
            if "COLOR_0" in attr:
                c = acc(attr["COLOR_0"]).astype(np.float64)
                if np.issubdtype(c.dtype, np.integer):
                    c = c.astype(np.float64)
                colors = np.concatenate([c, np.ones((n, 1))], axis=1) if c.shape[1] == 3 else c[:, :4]
            mat = prim.get("material")
            verts.append(pv)
            faces.append(tri + off)
            prims.append(Primitive(np.arange(off, off + n), tri.copy(), uvs, colors, nrm,
                                   int(mat) if mat is not None and 0 <= int(mat) < len(materials) else None,
                                   mesh_id, str(m.get("name") or node.get("name") or f"mesh{mesh_id}")))
            off += n
    if not verts:
        raise InputError(f"{path}: the file contains no triangle mesh")
    look = Look(prims, materials, textures, images, warnings)
    return np.concatenate(verts), np.concatenate(faces).astype(np.int64), look


def _all_same(A: np.ndarray) -> bool:
    return bool(len(A) == 0 or np.array_equal(A.min(axis=0), A.max(axis=0)))
