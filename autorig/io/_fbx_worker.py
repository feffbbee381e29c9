"""Child process that reads an FBX file with ufbx and writes plain arrays to an npz.

Why a child process: the ufbx 0.0.5 Python binding hands out cached element
wrappers without taking a reference for the caller, and its float-list buffer
export drops a reference on every release. Either one frees objects that the
binding later touches again, which segfaults the interpreter (mid-run or at
exit) in patterns that depend on the order objects die. Here every wrapper we
touch gets an extra reference (leaked on purpose: nothing is ever freed while
the scene lives), the process writes its result and leaves with ``os._exit``
without tearing ufbx down. The parent never imports ufbx, so user programs can
never crash on it; a crash here becomes a clear error in the parent.

Usage: ``python -m autorig.io._fbx_worker REQUEST.json``. The request holds
``path``, ``out`` (npz path) and ``mode``: ``"scene"`` (nodes, meshes, skins,
bind poses, animation stacks sampled per frame) or ``"posed"`` (skinned vertex
positions per mesh instance for a list of ``[stack_index, time]``).
"""
from __future__ import annotations

import ctypes
import json
import os
import sys
import traceback

import numpy as np

_INCREF = ctypes.pythonapi.Py_IncRef
_INCREF.argtypes = [ctypes.py_object]


def _hold(x, n: int = 1):
    """Give ``x`` extra references so the binding can never free it under us."""
    if x is not None:
        for _ in range(n):
            _INCREF(x)
    return x


def _items(lst) -> list:
    _hold(lst)
    return [_hold(x) for x in lst]


def _floats(lst, width: int) -> np.ndarray:
    """Copy a ufbx Vec3List/RealList into numpy through one memoryview."""
    _hold(lst, 2)  # one for the reference each buffer release drops
    n = len(lst)
    if n == 0:
        return np.zeros((0, width) if width > 1 else (0,), dtype=np.float64)
    with memoryview(lst) as mv:
        a = np.array(mv, dtype=np.float64, copy=True)
    return a.reshape((n, width) if width > 1 else (n,))


def _ints(lst) -> np.ndarray:
    _hold(lst, 2)
    return np.fromiter(lst, dtype=np.int64, count=len(lst))


def _mat(m) -> np.ndarray:
    out = np.eye(4)
    for c in range(4):
        out[:3, c] = [float(v) for v in m[c]]
    return out


def _trs(t) -> np.ndarray:
    """ufbx Transform (translation, quaternion xyzw, scale) -> 4x4 T R S."""
    x, y, z, w = (float(v) for v in t.rotation)
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    out = np.eye(4)
    out[:3, :3] = R * np.array([float(v) for v in t.scale])[None, :]
    out[:3, 3] = [float(v) for v in t.translation]
    return out


_AXIS = {0: "X", 1: "-X", 2: "Y", 3: "-Y", 4: "Z", 5: "-Z"}


def _triangulate(mesh) -> tuple[np.ndarray, np.ndarray]:
    """(F,3) triangles by fanning each face, and (F,) source face index."""
    vi = _ints(mesh.vertex_indices)
    faces = _items(mesh.faces)
    tris, src = [], []
    for f_i, f in enumerate(faces):
        b, n = int(f.index_begin), int(f.num_indices)
        for k in range(1, n - 1):
            tris.append((vi[b], vi[b + k], vi[b + k + 1]))
            src.append(f_i)
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3), np.asarray(src, dtype=np.int64)


def _corner_attr(attr, width: int) -> np.ndarray | None:
    """A ufbx vertex attribute (values + per-corner indices) as (num_indices, width) values."""
    attr = _hold(attr)
    if attr is None or not bool(attr.exists):
        return None
    vals = _floats(attr.values, width)
    idx = _ints(attr.indices)
    return vals[idx] if len(vals) else np.zeros((len(idx), width))


def _mesh_look(mesh, out: dict, pre: str, tri_count: int, src: np.ndarray) -> None:
    """Per-corner UV sets and colours, triangle corners and materials (for autorig.io.look_readers)."""
    vi = _ints(mesh.vertex_indices)
    corners = []
    for f in _items(mesh.faces):
        b, n = int(f.index_begin), int(f.num_indices)
        for k in range(1, n - 1):
            corners.append((b, b + k, b + k + 1))
    out[pre + "corner_vert"] = vi
    out[pre + "tri_corner"] = np.asarray(corners, dtype=np.int64).reshape(-1, 3)
    uv_sets = _items(mesh.uv_sets)
    out[pre + "num_uv"] = np.array(len(uv_sets))
    for s, uvs in enumerate(uv_sets):
        uv = _corner_attr(uvs.vertex_uv, 2)
        out[pre + f"uv{s}"] = uv if uv is not None else np.zeros((len(vi), 2))
    col = _corner_attr(mesh.vertex_color, 4)
    if col is not None:
        out[pre + "color"] = col
    mats = _items(mesh.materials)
    fm = _ints(mesh.face_material) if mats else np.zeros(0, np.int64)
    slot = [int(m.typed_id) for m in mats]
    if len(fm) and len(src):
        out[pre + "tri_mat"] = np.asarray([slot[int(fm[i])] if 0 <= int(fm[i]) < len(slot) else -1 for i in src],
                                          dtype=np.int64)
    else:
        out[pre + "tri_mat"] = np.full(tri_count, slot[0] if slot else -1, dtype=np.int64)


def _map_value(m, n: int) -> list[float]:
    m = _hold(m)
    return [float(x) for x in list(_hold(m.value_vec4))[:n]]


def _map_texture(m) -> int:
    t = _hold(_hold(m).texture)
    return int(t.typed_id) if t is not None else -1


def _scene_look(scene, out: dict) -> None:
    """Materials (ufbx's PBR reading of them) and textures (embedded bytes, file names)."""
    names, base, fac, metal, rough, emis, efac, opac, t_base, t_norm, t_emis, t_rough = ([] for _ in range(12))
    for m in _items(scene.materials):
        pbr = _hold(m.pbr)
        names.append(str(m.name))
        base.append(_map_value(pbr.base_color, 4))
        bf = _hold(pbr.base_factor)
        fac.append(float(_hold(bf.value_vec4)[0]) if bool(bf.has_value) else 1.0)
        metal.append(_map_value(pbr.metalness, 1)[0])
        rough.append(_map_value(pbr.roughness, 1)[0])
        emis.append(_map_value(pbr.emission_color, 3))
        efac.append(_map_value(pbr.emission_factor, 1)[0])
        op = _hold(pbr.opacity)
        opac.append(float(_hold(op.value_vec4)[0]) if bool(op.has_value) else 1.0)
        t_base.append(_map_texture(pbr.base_color))
        t_norm.append(_map_texture(pbr.normal_map))
        t_emis.append(_map_texture(pbr.emission_color))
        t_rough.append(_map_texture(pbr.roughness))
    out["mat_names"] = np.array(names, dtype=str)
    out["mat_base"] = np.array(base, dtype=np.float64).reshape(-1, 4)
    out["mat_base_factor"] = np.array(fac, dtype=np.float64)
    out["mat_metal"] = np.array(metal, dtype=np.float64)
    out["mat_rough"] = np.array(rough, dtype=np.float64)
    out["mat_emis"] = np.array(emis, dtype=np.float64).reshape(-1, 3)
    out["mat_emis_factor"] = np.array(efac, dtype=np.float64)
    out["mat_opacity"] = np.array(opac, dtype=np.float64)
    for key, vals in (("mat_tex_base", t_base), ("mat_tex_normal", t_norm), ("mat_tex_emis", t_emis),
                      ("mat_tex_rough", t_rough)):
        out[key] = np.array(vals, dtype=np.int64)
    tnames, tfile, trel = [], [], []
    for i, t in enumerate(_items(scene.textures)):
        tnames.append(str(t.name))
        tfile.append(str(t.absolute_filename or t.filename or ""))
        trel.append(str(t.relative_filename or ""))
        c = _hold(t.content)
        out[f"tex{i}_content"] = np.frombuffer(bytes(c), dtype=np.uint8) if c else np.zeros(0, np.uint8)
    out["tex_names"] = np.array(tnames, dtype=str)
    out["tex_file"] = np.array(tfile, dtype=str)
    out["tex_relative"] = np.array(trel, dtype=str)


def _scene(scene, req: dict) -> dict:
    out: dict[str, np.ndarray] = {}
    st = _hold(scene.settings)
    axes = st.axes
    out["up_axis"] = np.array(_AXIS.get(int(axes.up), "unknown"))
    out["front_axis"] = np.array(_AXIS.get(int(axes.front), "unknown"))
    out["unit_meters"] = np.array(float(st.unit_meters))
    fps = float(st.frames_per_second)
    out["fps"] = np.array(fps if fps > 0 else 30.0)

    nodes = _items(scene.nodes)
    index = {int(n.element_id): i for i, n in enumerate(nodes)}
    names, parents, is_bone, n2w, n2p = [], [], [], [], []
    for n in nodes:
        names.append(str(n.name))
        p = _hold(n.parent)
        parents.append(index[int(p.element_id)] if p is not None else -1)
        is_bone.append(_hold(n.bone) is not None)
        n2w.append(_mat(n.node_to_world))
        n2p.append(_mat(n.node_to_parent))
    out["node_names"] = np.array(names, dtype=str)
    out["node_parent"] = np.array(parents, dtype=np.int64)
    out["node_is_bone"] = np.array(is_bone, dtype=bool)
    out["node_n2w"] = np.array(n2w).reshape(-1, 4, 4)
    out["node_n2p"] = np.array(n2p).reshape(-1, 4, 4)

    pose_node, pose_b2w = [], []
    for pose in _items(scene.poses):
        if not bool(pose.is_bind_pose):
            continue
        for bp in _items(pose.bone_poses):
            bn = _hold(bp.bone_node)
            if bn is None:
                continue
            pose_node.append(index[int(bn.element_id)])
            pose_b2w.append(_mat(bp.bone_to_world))
    out["pose_node"] = np.array(pose_node, dtype=np.int64)
    out["pose_b2w"] = np.array(pose_b2w).reshape(-1, 4, 4)

    k = 0
    for mesh in _items(scene.meshes):
        insts = _items(mesh.instances)
        if not insts:
            continue
        verts = _floats(mesh.vertices, 3)
        tris, src = _triangulate(mesh)
        skinned = _floats(_hold(mesh.skinned_position).values, 3)
        local = bool(mesh.skinned_is_local)
        skins = _items(mesh.skin_deformers)
        for inst in insts:
            pre = f"inst{k}_"
            out[pre + "name"] = np.array(str(mesh.name))
            out[pre + "node"] = np.array(index[int(inst.element_id)])
            out[pre + "verts"] = verts
            out[pre + "faces"] = tris
            out[pre + "face_src"] = src
            g2w = _mat(inst.geometry_to_world)
            out[pre + "g2w"] = g2w
            sp = skinned if len(skinned) == len(verts) else verts
            if local:
                sp = sp @ g2w[:3, :3].T + g2w[:3, 3]
            out[pre + "posed"] = sp
            if req.get("look"):
                _mesh_look(mesh, out, pre, tri_count=len(tris), src=src)
            if skins:
                sk = skins[0]
                clusters = _items(sk.clusters)
                bones, g2b, b2w, cg2w, wv, wc, ww = [], [], [], [], [], [], []
                for ci, c in enumerate(clusters):
                    bn = _hold(c.bone_node)
                    bones.append(index[int(bn.element_id)] if bn is not None else -1)
                    g2b.append(_mat(c.geometry_to_bone))
                    b2w.append(_mat(c.bind_to_world))
                    cg2w.append(_mat(c.geometry_to_world))
                    cv = _ints(c.vertices)
                    cw = _floats(c.weights, 1)
                    wv.append(cv)
                    ww.append(cw)
                    wc.append(np.full(len(cv), ci, dtype=np.int64))
                out[pre + "cl_bone"] = np.array(bones, dtype=np.int64)
                out[pre + "cl_g2b"] = np.array(g2b).reshape(-1, 4, 4)
                out[pre + "cl_b2w"] = np.array(b2w).reshape(-1, 4, 4)
                out[pre + "cl_g2w"] = np.array(cg2w).reshape(-1, 4, 4)
                out[pre + "w_vert"] = np.concatenate(wv) if wv else np.zeros(0, np.int64)
                out[pre + "w_cluster"] = np.concatenate(wc) if wc else np.zeros(0, np.int64)
                out[pre + "w_value"] = np.concatenate(ww) if ww else np.zeros(0)
            k += 1
    out["num_instances"] = np.array(k)
    if req.get("look"):
        _scene_look(scene, out)

    stacks = _items(scene.anim_stacks)
    out["stack_names"] = np.array([str(s.name) for s in stacks], dtype=str)
    out["stack_begin"] = np.array([float(s.time_begin) for s in stacks])
    out["stack_end"] = np.array([float(s.time_end) for s in stacks])
    if req.get("anim", True):
        f = float(out["fps"])
        for si, s in enumerate(stacks):
            anim = _hold(s.anim)
            t0, t1 = float(s.time_begin), float(s.time_end)
            nf = int(round((t1 - t0) * f)) + 1
            local = np.empty((nf, len(nodes), 4, 4))
            for fi in range(nf):
                t = min(t0 + fi / f, t1) if fi < nf - 1 else t1
                for ni, n in enumerate(nodes):
                    local[fi, ni] = _trs(n.evaluate_transform(anim, t))
            out[f"anim{si}_local"] = local
            out[f"anim{si}_times"] = np.array([min(t0 + i / f, t1) if i < nf - 1 else t1 for i in range(nf)])
    return out


def _posed(scene, req: dict) -> dict:
    out: dict[str, np.ndarray] = {}
    stacks = _items(scene.anim_stacks)
    for qi, (si, t) in enumerate(req["queries"]):
        anim = _hold(stacks[int(si)].anim)
        ev = _hold(scene.evaluate(anim, float(t), evaluate_skinning=True))
        k = 0
        for mesh in _items(ev.meshes):
            insts = _items(mesh.instances)
            if not insts:
                continue
            verts = _floats(mesh.vertices, 3)
            skinned = _floats(_hold(mesh.skinned_position).values, 3)
            local = bool(mesh.skinned_is_local)
            for inst in insts:
                g2w = _mat(inst.geometry_to_world)
                sp = skinned if len(skinned) == len(verts) else verts
                if local:
                    sp = sp @ g2w[:3, :3].T + g2w[:3, 3]
                out[f"q{qi}_inst{k}"] = sp
                out[f"q{qi}_inst{k}_g2w"] = g2w
                k += 1
        nodes = _items(ev.nodes)
        out[f"q{qi}_node_n2w"] = np.array([_mat(n.node_to_world) for n in nodes]).reshape(-1, 4, 4)
        _hold(ev, 4)  # never free the evaluated scene while the process lives
    return out


def main(argv: list[str]) -> int:
    req = json.loads(open(argv[0]).read())
    try:
        import ufbx

        scene = ufbx.load_file(str(req["path"]), evaluate_skinning=True)
        _hold(scene, 4)
        data = _scene(scene, req) if req["mode"] == "scene" else _posed(scene, req)
        tmp = req["out"] + ".part.npz"
        np.savez(tmp, **data)
        os.replace(tmp, req["out"])
    except Exception as e:  # reported to the parent as one line
        msg = f"{type(e).__name__}: {e}".strip()
        with open(req["out"] + ".err", "w") as fh:
            fh.write(" ".join(msg.split()) or "unknown ufbx error")
            fh.write("\n" + traceback.format_exc())
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(2)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main(sys.argv[1:])
