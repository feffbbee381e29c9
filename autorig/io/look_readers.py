"""Mesh readers that keep the look: glTF/GLB, FBX and OBJ + MTL.

Each returns the merged mesh :func:`autorig.io.mesh.load_mesh` hands the pipeline
(the same vertices, in the same order, as the plain readers, except that glTF's skins
are applied: :mod:`autorig.io.scene_mesh`) and a :class:`~autorig.io.materials.Look`
over it. FBX and OBJ store UVs per face corner: a position with two UVs (a seam)
becomes two primitive vertices that map to the one merged vertex.
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from autorig.errors import InputError
from autorig.io.materials import (GLTF_MIMES, Image, Look, Material, Primitive, Texture, TextureRef, gltf_image,
                                  image_mime, split_corners)

#: Sampler for textures from formats without one (repeat, linear, mipmapped).
DEFAULT_SAMPLER = {"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}


def read_with_look(path: Path, suffix: str):
    """``(verts, faces, up_axis, look, unit_meters)`` for the formats that carry a look,
    else None (``unit_meters``: metres per file unit, None where the format has none)."""
    if suffix in (".glb", ".gltf"):
        from autorig.io.scene_mesh import read_gltf_scene

        kind = suffix[1:].upper()
        try:
            v, f, look = read_gltf_scene(path)
        except InputError as e:
            msg = str(e)
            if "contains no" in msg:
                raise
            raise InputError(f"{path}: cannot read {kind} ({msg.removeprefix(f'{path}: ')})") from None
        except (KeyError, IndexError, TypeError, ValueError, AttributeError, OverflowError, struct.error) as e:
            # A malformed document (bad indices, wrong types, short buffers): unreadable.
            raise InputError(f"{path}: cannot read {kind} ({type(e).__name__}: {e})") from None
        return v, f, "Y", look, 1.0  # glTF is Y-up and in metres by spec
    if suffix == ".fbx":
        return read_fbx_with_look(path)
    if suffix == ".obj":
        got = read_obj_with_look(path)
        return None if got is None else (*got, None)
    return None


# ----------------------------------------------------------------------------- files


def _find_file(name: str, base: Path, extra: tuple[str, ...] = ()) -> Path | None:
    """A texture file named in a model: as given, relative to the model, or by its base
    name beside the model (exporters often write absolute paths of another machine)."""
    if not name:
        return None
    cands = [Path(name), base / name]
    leaf = name.replace("\\", "/").split("/")[-1]
    cands += [base / leaf] + [base / e / leaf for e in extra]
    for c in cands:
        try:
            if c.is_file():
                return c
        except OSError:
            continue
    return None


class _Images:
    """Deduplicating image/texture tables (one texture per distinct image)."""

    def __init__(self) -> None:
        self.images: list[Image] = []
        self.textures: list[Texture] = []
        self._by_bytes: dict[bytes, int] = {}

    def add(self, data: bytes, name: str) -> int | None:
        """Texture index of an image (PNG/JPEG kept as they are, other formats such as TGA
        converted to PNG for glTF), or None when it cannot be decoded."""
        key = data
        if key not in self._by_bytes:
            img = Image(data, image_mime(data, fallback="application/octet-stream"), name)
            if img.mime not in GLTF_MIMES:
                try:
                    img = Image(*gltf_image(img), name)
                except ValueError:
                    return None
            self.images.append(img)
            self.textures.append(Texture(len(self.images) - 1, dict(DEFAULT_SAMPLER), name))
            self._by_bytes[key] = len(self.textures) - 1
        return self._by_bytes[key]


# ----------------------------------------------------------------------------- FBX


def read_fbx_with_look(path: Path):
    from autorig.io.fbx import read_fbx_scene

    d = read_fbx_scene(path, anim=False, look=True)
    n = int(d["num_instances"])
    tables = _Images()
    warnings: list[str] = []
    tex_index: dict[int, int] = {}
    names = [str(x) for x in d.get("tex_names", [])]
    for i, name in enumerate(names):
        data = bytes(d[f"tex{i}_content"].tobytes()) if f"tex{i}_content" in d else b""
        if not data:
            f = _find_file(str(d["tex_file"][i]), path.parent, ("textures", "Textures", path.stem + ".fbm")) or \
                _find_file(str(d["tex_relative"][i]), path.parent, ("textures", "Textures", path.stem + ".fbm"))
            if f is None:
                warnings.append(f"texture {name or i} ({d['tex_file'][i] or d['tex_relative'][i]}) is neither "
                                "embedded nor beside the file; left out")
                continue
            data = f.read_bytes()
        t = tables.add(data, Path(str(d["tex_relative"][i]) or name).stem or name)
        if t is None:
            warnings.append(f"texture {name or i} cannot be decoded; left out")
            continue
        tex_index[i] = t

    materials = []
    for m in range(len(d.get("mat_names", []))):
        def ref(key: str) -> TextureRef | None:
            t = int(d[key][m])
            return TextureRef(tex_index[t]) if t in tex_index else None

        base = np.asarray(d["mat_base"][m], dtype=np.float64)
        rgb = np.clip(base[:3] * float(d["mat_base_factor"][m]), 0.0, 1.0)
        alpha = float(np.clip(d["mat_opacity"][m], 0.0, 1.0))
        bt = ref("mat_tex_base")
        if bt is not None:
            rgb = np.ones(3)  # FBX viewers show the diffuse map instead of the colour, not times it
        emis = np.clip(np.asarray(d["mat_emis"][m]) * float(d["mat_emis_factor"][m]), 0.0, 1.0)
        materials.append(Material(
            name=str(d["mat_names"][m]), base_color_factor=(*(float(x) for x in rgb), alpha),
            base_color_texture=bt, metallic_factor=float(np.clip(d["mat_metal"][m], 0, 1)),
            roughness_factor=float(np.clip(d["mat_rough"][m], 0, 1)), normal_texture=ref("mat_tex_normal"),
            emissive_factor=tuple(float(x) for x in emis), emissive_texture=ref("mat_tex_emis"),
            alpha_mode="BLEND" if alpha < 0.999 else "OPAQUE"))

    verts, faces, prims, off, mesh_id = [], [], [], 0, 0
    for k in range(n):
        pre = f"inst{k}_"
        v = d[pre + "posed"]
        f = d[pre + "faces"]
        if len(f) == 0:
            continue
        verts.append(v)
        faces.append(f + off)
        if pre + "tri_corner" in d:
            nuv = int(d[pre + "num_uv"])
            attrs = [d[pre + f"uv{s}"] for s in range(nuv)]
            has_col = pre + "color" in d
            if has_col:
                attrs.append(d[pre + "color"])
            groups = split_corners(d[pre + "corner_vert"], d[pre + "tri_corner"], attrs, d[pre + "tri_mat"])
            for g, vidx, pf, vals in groups:
                uvs = {s: np.stack([vals[s][:, 0], 1.0 - vals[s][:, 1]], axis=1) for s in range(nuv)}
                cols = np.clip(vals[nuv], 0.0, 1.0) if has_col else None
                prims.append(Primitive(vidx + off, pf, uvs, cols, None, g if 0 <= g < len(materials) else None,
                                       mesh_id, str(d[pre + "name"])))
        mesh_id += 1
        off += len(v)
    if not verts:
        raise InputError(f"{path}: the file contains no mesh")
    look = Look(prims, materials, tables.textures, tables.images, warnings)
    from autorig.io.fbx import unit_meters

    return np.concatenate(verts), np.concatenate(faces), str(d["up_axis"]), look, unit_meters(d)


# ----------------------------------------------------------------------------- OBJ


def parse_mtl(path: Path) -> dict[str, dict]:
    """``newmtl`` blocks of an MTL: {name: {key: rest of line}} (keys lower-cased)."""
    out: dict[str, dict] = {}
    cur = None
    for line in path.read_text(errors="replace").splitlines():
        parts = line.strip().split(None, 1)
        if not parts or parts[0].startswith("#"):
            continue
        key, rest = parts[0].lower(), (parts[1].strip() if len(parts) > 1 else "")
        if key == "newmtl":
            cur = out.setdefault(rest, {})
        elif cur is not None:
            cur[key] = rest
    return out


def _map_file(rest: str) -> str:
    """The file name of an MTL ``map_*`` line (options like ``-bm 1.0`` dropped)."""
    toks = rest.split()
    i = 0
    while i < len(toks) and toks[i].startswith("-"):
        i += 2 if toks[i] not in ("-clamp", "-blendu", "-blendv") else 2
    return " ".join(toks[i:]) if i < len(toks) else (toks[-1] if toks else "")


def _floats_of(s: str, n: int, default) -> list[float]:
    try:
        v = [float(x) for x in s.split()[:n]]
        return v if len(v) == n else list(default)
    except ValueError:
        return list(default)


def obj_materials(obj_path: Path, libs: list[str] | None = None) -> tuple[dict[str, int], list[Material], _Images,
                                                                         list[str]]:
    """Materials of every MTL an OBJ names (``libs``: those names, when already read), with their texture files' bytes."""
    if libs is None:
        libs = []
        for line in obj_path.read_text(errors="replace").splitlines():
            if line.startswith("mtllib"):
                libs.append(line.split(None, 1)[1].strip() if len(line.split(None, 1)) > 1 else "")
    index: dict[str, int] = {}
    materials: list[Material] = []
    tables = _Images()
    warnings: list[str] = []
    for lib in libs:
        lp = _find_file(lib, obj_path.parent)
        if lp is None:
            warnings.append(f"material library {lib} not found beside the OBJ")
            continue
        for name, m in parse_mtl(lp).items():
            def tex(key: str) -> TextureRef | None:
                if key not in m:
                    return None
                fn = _map_file(m[key])
                f = _find_file(fn, lp.parent)
                if f is None:
                    warnings.append(f"texture {fn} of material {name} not found; left out")
                    return None
                t = tables.add(f.read_bytes(), f.stem)
                if t is None:
                    warnings.append(f"texture {fn} of material {name} cannot be decoded; left out")
                    return None
                return TextureRef(t)

            kd = _floats_of(m.get("kd", ""), 3, (0.8, 0.8, 0.8))
            alpha = float(_floats_of(m.get("d", ""), 1, (1.0,))[0]) if "d" in m else \
                1.0 - float(_floats_of(m.get("tr", ""), 1, (0.0,))[0])
            bt = tex("map_kd")
            ke = _floats_of(m.get("ke", ""), 3, (0.0, 0.0, 0.0))
            et = tex("map_ke")
            ns = float(_floats_of(m.get("ns", ""), 1, (50.0,))[0])
            rough = float(_floats_of(m.get("pr", ""), 1, (np.sqrt(2.0 / (ns + 2.0)),))[0])
            index[name] = len(materials)
            materials.append(Material(
                name=name, base_color_factor=(*([1.0, 1.0, 1.0] if bt else kd), float(np.clip(alpha, 0, 1))),
                base_color_texture=bt, metallic_factor=float(_floats_of(m.get("pm", ""), 1, (0.0,))[0]),
                roughness_factor=float(np.clip(rough, 0.0, 1.0)),
                normal_texture=tex("norm") or tex("map_bump") or tex("bump"),
                emissive_factor=tuple(float(np.clip(x, 0, 1)) for x in ke) if (any(ke) or et) else (0.0, 0.0, 0.0),
                emissive_texture=et, alpha_mode="BLEND" if alpha < 0.999 else "OPAQUE"))
            if et is not None and not any(ke):
                materials[-1].emissive_factor = (1.0, 1.0, 1.0)
    return index, materials, tables, warnings


def read_obj_with_look(path: Path):
    """The OBJ as trimesh reads it (one piece per material group) with UVs and MTL materials.

    Returns None for an OBJ without ``mtllib`` and ``vt`` (the plain reader then reads it).
    """
    head = path.read_bytes()
    if b"mtllib" not in head and b"\nvt " not in head:
        return None
    from autorig.io.obj_fast import read_obj_fast

    # (vertices, faces, uv or None, material name or None, name, transform) per piece
    fast = read_obj_fast(path, head)
    if fast is not None:  # the common exporter OBJ, read as trimesh reads it, without importing trimesh
        pieces = [(fast.verts, fast.faces, fast.uv, fast.material, "", np.eye(4))]
    else:
        pieces = _trimesh_obj_pieces(path)
        if pieces is None:
            return None
    index, materials, tables, warnings = obj_materials(path, fast.mtllibs if fast is not None else None)
    verts, faces, prims, off = [], [], [], 0
    for mi, (gv, gf, uv, mat, gname, T) in enumerate(pieces):
        v = np.asarray(gv, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]
        f = np.asarray(gf, dtype=np.int64)
        verts.append(v)
        faces.append(f + off)
        uvs = {}
        if uv is not None and len(uv) == len(v):
            uv = np.asarray(uv, dtype=np.float64)
            uvs[0] = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)
        prims.append(Primitive(np.arange(off, off + len(v)), f.copy(), uvs, None, None, index.get(mat), mi,
                               str(gname or mat or f"part{mi}")))
        off += len(v)
    look = Look(prims, materials, tables.textures, tables.images, warnings)
    return np.concatenate(verts), np.concatenate(faces), "unknown", look


def _trimesh_obj_pieces(path: Path):
    """The OBJ's pieces as trimesh loads them (one per material group), or None."""
    import trimesh

    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as e:  # noqa: BLE001 - trimesh raises many types for malformed files
        raise InputError(f"{path}: cannot read OBJ ({type(e).__name__}: {e})") from None
    if isinstance(loaded, trimesh.Trimesh):
        found = [(loaded, np.eye(4))]
    elif isinstance(loaded, trimesh.Scene):
        found = []
        for node in loaded.graph.nodes_geometry:
            T, gname = loaded.graph[node]
            g = loaded.geometry[gname]
            if isinstance(g, trimesh.Trimesh) and len(g.faces):
                found.append((g, T))
    else:
        return None
    if not found:
        return None
    return [(g.vertices, g.faces, getattr(g.visual, "uv", None),
             getattr(getattr(g.visual, "material", None), "name", None), g.metadata.get("name", ""), T)
            for g, T in found]


def look_of_rig(path: Path, rest_verts: np.ndarray) -> Look | None:
    """The look of a rigged file whose scene shows exactly ``rest_verts`` (V, 3), e.g. an
    ``autorig rig`` rigged.glb read back for ``autorig animate``; None when the file has no
    look, or its vertices are not those (another order, another pose), so nothing can be
    mapped safely. Normals are kept only when they came with every primitive."""
    path = Path(path)
    try:
        got = read_with_look(path, path.suffix.lower())
    except (InputError, OSError, ValueError):
        return None
    if got is None:
        return None
    v, _, _, look, _ = got
    rest = np.asarray(rest_verts, dtype=np.float64)
    if look is None or look.is_plain or v.shape != rest.shape:
        return None
    h = float(np.ptp(rest, axis=0).max()) or 1.0
    if not np.abs(v - rest).max() <= 1e-5 * h:
        return None
    return look
