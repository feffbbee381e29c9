"""Synthetic textured, multi-primitive characters for the look tests (written by the tests).

:func:`textured_parts` cuts a procedural humanoid into three primitives (legs, torso,
head) with their own vertices (so a seam splits the vertices on each cut, as in real
files), UV sets, vertex colours, three materials and two images (PNG and JPEG).
Writers put them into a GLB or glTF (optionally a skinned Mixamo-style Z-up,
centimetre mesh under a rotated and scaled armature) and into OBJ + MTL + PNG.
"""
from __future__ import annotations

import base64
import io
import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def png_bytes(size: int = 16, seed: int = 0, fmt: str = "PNG") -> bytes:
    from PIL import Image

    rng = np.random.default_rng(seed)
    a = (rng.random((size, size, 3)) * 255).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format=fmt)
    return buf.getvalue()


@dataclass
class Part:
    name: str
    verts: np.ndarray       # (n, 3) Y-up metres
    faces: np.ndarray       # (f, 3) over the part's vertices
    uvs: dict               # {set: (n, 2)} glTF orientation
    colors: np.ndarray | None
    material: int
    mesh: int


def textured_parts(n: int = 3000, pose: str = "walk"):
    """(parts, materials (glTF JSON), images [(bytes, mime)], the humanoid)."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _rig_helpers import humanoid

    c = humanoid(pose, n=n)
    v, f = np.asarray(c.verts, dtype=np.float64), np.asarray(c.faces, dtype=np.int64)
    h = float(np.ptp(v[:, 1]))
    cy = v[f].mean(1)[:, 1]
    groups = [("Legs", cy < 0.45 * h, 1, 0), ("Torso", (cy >= 0.45 * h) & (cy < 0.82 * h), 0, 0),
              ("Head", cy >= 0.82 * h, 2, 1)]
    parts = []
    for k, (name, sel, mat, mesh) in enumerate(groups):
        ff = f[sel]
        used, inv = np.unique(ff.reshape(-1), return_inverse=True)
        pv = v[used]
        ang = np.arctan2(pv[:, 0], pv[:, 2])
        uv0 = np.stack([(ang / (2 * np.pi)) + 0.5, 1.0 - pv[:, 1] / h], axis=1)
        uvs = {0: uv0}
        colors = None
        if name == "Torso":
            uvs[1] = np.stack([pv[:, 0] / 2 + 0.5, pv[:, 2] / 2 + 0.5], axis=1)
            colors = np.concatenate([np.clip(pv / h + 0.5, 0, 1), np.full((len(pv), 1), 0.75)], axis=1)
        parts.append(Part(name, pv, inv.reshape(-1, 3), uvs, colors, mat, mesh))
    materials = [
        {"name": "Shirt", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "baseColorFactor": [1, 0.9, 0.8, 1],
                                                    "metallicFactor": 0.1, "roughnessFactor": 0.7},
         "normalTexture": {"index": 1, "texCoord": 1, "scale": 0.5}},
        {"name": "Trousers", "pbrMetallicRoughness": {"baseColorFactor": [0.1, 0.2, 0.6, 1.0], "metallicFactor": 0.0,
                                                       "roughnessFactor": 0.9},
         "alphaMode": "MASK", "alphaCutoff": 0.3, "doubleSided": True},
        {"name": "Skin", "pbrMetallicRoughness": {"baseColorFactor": [0.9, 0.7, 0.6, 1.0], "metallicFactor": 0.0,
                                                   "roughnessFactor": 0.5},
         "emissiveTexture": {"index": 2}, "emissiveFactor": [0.2, 0.1, 0.0]},
    ]
    images = [(png_bytes(16, 0), "image/png"), (png_bytes(8, 1), "image/png"), (png_bytes(16, 2, "JPEG"), "image/jpeg")]
    return parts, materials, images, c


class _Bin:
    def __init__(self):
        self.blob = bytearray()
        self.views, self.accessors = [], []

    def view(self, data: bytes, target=None) -> int:
        while len(self.blob) % 4:
            self.blob.append(0)
        v = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if target:
            v["target"] = target
        self.blob.extend(data)
        self.views.append(v)
        return len(self.views) - 1

    def acc(self, a: np.ndarray, ctype: int, atype: str, target=None, minmax=False) -> int:
        dt = {5126: np.float32, 5125: np.uint32, 5121: np.uint8, 5123: np.uint16}[ctype]
        a = np.ascontiguousarray(a, dtype=dt)
        d = {"bufferView": self.view(a.tobytes(), target), "componentType": ctype, "count": int(len(a)), "type": atype}
        if minmax:
            flat = a.reshape(len(a), -1)
            d["min"], d["max"] = flat.min(0).tolist(), flat.max(0).tolist()
        self.accessors.append(d)
        return len(self.accessors) - 1


def write_textured_gltf(path: Path, parts, materials, images, binary: bool = True, external_images: bool = False,
                        zup_armature: bool = False, bind_joints=None, pose_rot=None) -> Path:
    """Write the parts as GLB (``binary``) or glTF with a .bin and, with ``external_images``,
    image files beside it.

    With ``zup_armature`` the parts are skinned, Mixamo style: the mesh node sits at the
    scene root with vertices stored Z-up in centimetres, the joints hang under an
    ``Armature`` node rotated 90 degrees about X and scaled 0.01, and the inverse bind
    matrices carry the mesh into that frame. ``pose_rot`` (3, 3), if given, turns the
    left upper arm (joint LeftArm) in the scene, so the skin must be applied to get the
    mesh right. Every vertex is bound rigidly to its nearest of ``bind_joints`` (22, 3).
    """
    from autorig.skeleton import PARENTS, mixamo_names

    path = Path(path)
    b = _Bin()
    nodes, meshes = [], []
    # Z-up cm storage: world = 0.01 Rx(+90) stored, so stored = 100 (x, z, -y).
    to_stored = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=np.float64) * 100.0
    by_mesh: dict[int, list] = {}
    for p in parts:
        by_mesh.setdefault(p.mesh, []).append(p)
    if zup_armature:
        bj = np.asarray(bind_joints, dtype=np.float64)
    for mi, plist in sorted(by_mesh.items()):
        prims = []
        for p in plist:
            v = p.verts @ to_stored.T if zup_armature else p.verts
            attrs = {"POSITION": b.acc(v, 5126, "VEC3", 34962, minmax=True)}
            for s, uv in p.uvs.items():
                attrs[f"TEXCOORD_{s}"] = b.acc(uv, 5126, "VEC2", 34962)
            if p.colors is not None:
                attrs["COLOR_0"] = b.acc(p.colors, 5126, "VEC4", 34962)
            if zup_armature:
                nearest = np.argmin(np.linalg.norm(p.verts[:, None] - bj[None], axis=2), axis=1)
                attrs["JOINTS_0"] = b.acc(np.stack([nearest, 0 * nearest, 0 * nearest, 0 * nearest], 1), 5121, "VEC4")
                attrs["WEIGHTS_0"] = b.acc(np.tile([1.0, 0, 0, 0], (len(v), 1)), 5126, "VEC4")
            prims.append({"attributes": attrs, "indices": b.acc(p.faces.reshape(-1), 5125, "SCALAR", 34963),
                          "material": p.material})
        meshes.append({"name": plist[0].name, "primitives": prims})
        node = {"name": plist[0].name + "_node", "mesh": mi}
        if zup_armature:
            node["skin"] = 0
        else:
            node["translation"] = [0.0, 0.0, 0.0]
        nodes.append(node)
    scene_nodes = list(range(len(nodes)))
    doc: dict = {"asset": {"version": "2.0", "generator": "autorig tests"}, "scene": 0, "nodes": nodes,
                 "meshes": meshes, "materials": materials}
    if zup_armature:
        # Armature node (Rx +90, scale 0.01), joints below it in its Z-up cm frame.
        arm = len(nodes)
        s = np.sqrt(0.5)
        nodes.append({"name": "Armature", "rotation": [s, 0.0, 0.0, s], "scale": [0.01, 0.01, 0.01], "children": []})
        names = mixamo_names()
        first = len(nodes)
        stored_j = bj @ to_stored.T
        for j in range(22):
            pj = PARENTS[j]
            off = stored_j[j] - (stored_j[pj] if pj >= 0 else 0.0)
            nodes.append({"name": names[j], "translation": off.tolist()})
        for j in range(22):
            kids = [first + c for c in range(22) if PARENTS[c] == j]
            if kids:
                nodes[first + j]["children"] = kids
        nodes[arm]["children"] = [first + PARENTS.index(-1)]
        if pose_rot is not None:
            from autorig.geometry.rotations import matrix_to_quaternion
            from autorig.skeleton import JOINT_INDEX

            # A world rotation R about the joint, seen in the armature's stored frame.
            Rs = to_stored @ np.asarray(pose_rot) @ np.linalg.inv(to_stored)
            q = np.asarray(matrix_to_quaternion(Rs))
            nodes[first + JOINT_INDEX["LeftArm"]]["rotation"] = [float(x) for x in q]
        # inverse bind: the bind world of joint j is A @ T(stored_j); the mesh is stored in
        # the same frame as the joints, so IBM_j = inv(A @ T(stored_j)) @ A = T(-stored_j).
        ibm = np.tile(np.eye(4), (22, 1, 1))
        ibm[:, :3, 3] = -stored_j
        doc["skins"] = [{"joints": list(range(first, first + 22)),
                         "inverseBindMatrices": b.acc(ibm.transpose(0, 2, 1).reshape(22, 16), 5126, "MAT4"),
                         "skeleton": arm}]
        scene_nodes.append(arm)
    doc["scenes"] = [{"nodes": scene_nodes}]
    imgs = []
    for k, (data, mime) in enumerate(images):
        if external_images:
            name = f"tex{k}.{'png' if mime == 'image/png' else 'jpg'}"
            (path.parent / name).write_bytes(data)
            imgs.append({"uri": name, "name": f"tex{k}"})
        else:
            imgs.append({"bufferView": b.view(data), "mimeType": mime, "name": f"tex{k}"})
    if imgs:
        doc["images"] = imgs
        doc["samplers"] = [{"magFilter": 9729, "minFilter": 9987, "wrapS": 33648, "wrapT": 10497}]
        doc["textures"] = [{"source": k, "sampler": 0} for k in range(len(imgs))]
    doc["accessors"], doc["bufferViews"] = b.accessors, b.views
    blob = bytes(b.blob) + b"\0" * (-len(b.blob) % 4)
    if binary:
        doc["buffers"] = [{"byteLength": len(blob)}]
        js = json.dumps(doc).encode()
        js += b" " * (-len(js) % 4)
        out = (struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(js) + 8 + len(blob)) + struct.pack("<I4s", len(js), b"JSON")
               + js + struct.pack("<I4s", len(blob), b"BIN\x00") + blob)
        path.write_bytes(out)
    else:
        (path.with_suffix(".bin")).write_bytes(blob)
        doc["buffers"] = [{"byteLength": len(blob), "uri": path.with_suffix(".bin").name}]
        path.write_text(json.dumps(doc))
    return path


def write_obj_mtl(path: Path, parts, materials, images) -> Path:
    """OBJ with ``v``/``vt`` per part, ``usemtl`` groups, an MTL and the base-colour PNG beside it."""
    path = Path(path)
    mtl = path.with_suffix(".mtl")
    (path.parent / "shirt.png").write_bytes(images[0][0])
    lines = [f"mtllib {mtl.name}"]
    voff = 1
    for p in parts:
        lines.append(f"o {p.name}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in p.verts]
        lines += [f"vt {u:.6f} {1 - w:.6f}" for u, w in p.uvs[0]]
        lines.append(f"usemtl {materials[p.material]['name']}")
        lines += [f"f {a + voff}/{a + voff} {b_ + voff}/{b_ + voff} {c + voff}/{c + voff}" for a, b_, c in p.faces]
        voff += len(p.verts)
    path.write_text("\n".join(lines) + "\n")
    m = []
    for mat in materials:
        pbr = mat["pbrMetallicRoughness"]
        kd = pbr.get("baseColorFactor", [1, 1, 1, 1])
        m += [f"newmtl {mat['name']}", f"Kd {kd[0]} {kd[1]} {kd[2]}", "Ka 0 0 0", "Ks 0.1 0.1 0.1", "d 1.0"]
        if "baseColorTexture" in pbr:
            m.append("map_Kd shirt.png")
    mtl.write_text("\n".join(m) + "\n")
    return path


def data_uri(data: bytes, mime: str) -> str:
    return f"data:{mime};base64," + base64.b64encode(data).decode()
