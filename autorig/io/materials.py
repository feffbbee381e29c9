"""The look of a character: its primitives, UV sets, vertex colours, materials and textures.

The pipeline rigs one merged triangle mesh (every primitive's vertices concatenated, in
file units). A :class:`Look` is collected at load time beside it and carried through
the pipeline untouched; each :class:`Primitive` says which merged vertices it uses
(``verts_index``), so an exporter gives every primitive the rig's weights and T-pose
positions of exactly its vertices and writes it with its own UVs, colours and material.

Conventions: UVs are stored as glTF has them (origin top-left, ``v`` down); OBJ/FBX
readers flip ``v``. Materials are glTF metallic-roughness materials; formats with
Phong materials are mapped onto them by their reader. Images keep the bytes of the
input file (nothing is re-encoded), so a texture survives bit for bit.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Image:
    """An encoded image (PNG, JPEG, ...) as found in the input. ``mime``: ``image/png``, ..."""

    data: bytes
    mime: str
    name: str = ""


@dataclass
class Texture:
    """A glTF texture: an image (index into :attr:`Look.images`) and its sampler (glTF JSON dict)."""

    image: int
    sampler: dict | None = None
    name: str = ""


@dataclass
class TextureRef:
    """A material's use of a texture. ``scale``: normal-map scale or occlusion strength.
    ``extensions``: glTF textureInfo extensions (``KHR_texture_transform``), passed through."""

    index: int
    texcoord: int = 0
    scale: float = 1.0
    extensions: dict | None = None

    def to_gltf(self, scale_key: str | None = None) -> dict:
        d: dict = {"index": int(self.index)}
        if self.texcoord:
            d["texCoord"] = int(self.texcoord)
        if scale_key and self.scale != 1.0:
            d[scale_key] = float(self.scale)
        if self.extensions:
            d["extensions"] = copy.deepcopy(self.extensions)
        return d

    @classmethod
    def from_gltf(cls, d: dict | None, scale_key: str | None = None) -> "TextureRef | None":
        if not d or "index" not in d:
            return None
        return cls(int(d["index"]), int(d.get("texCoord", 0)), float(d.get(scale_key, 1.0)) if scale_key else 1.0,
                   copy.deepcopy(d.get("extensions")) or None)


@dataclass
class Material:
    """A glTF 2.0 metallic-roughness material (defaults are glTF's)."""

    name: str = ""
    base_color_factor: tuple = (1.0, 1.0, 1.0, 1.0)
    base_color_texture: TextureRef | None = None
    metallic_factor: float = 1.0
    roughness_factor: float = 1.0
    metallic_roughness_texture: TextureRef | None = None
    normal_texture: TextureRef | None = None
    occlusion_texture: TextureRef | None = None
    emissive_factor: tuple = (0.0, 0.0, 0.0)
    emissive_texture: TextureRef | None = None
    alpha_mode: str = "OPAQUE"
    alpha_cutoff: float = 0.5
    double_sided: bool = False
    #: glTF material extensions (KHR_materials_*), passed through as JSON.
    extensions: dict = field(default_factory=dict)

    def texture_refs(self) -> list[TextureRef]:
        return [t for t in (self.base_color_texture, self.metallic_roughness_texture, self.normal_texture,
                            self.occlusion_texture, self.emissive_texture) if t is not None]

    def to_gltf(self) -> dict:
        pbr: dict = {"baseColorFactor": [float(x) for x in self.base_color_factor],
                     "metallicFactor": float(self.metallic_factor), "roughnessFactor": float(self.roughness_factor)}
        if self.base_color_texture:
            pbr["baseColorTexture"] = self.base_color_texture.to_gltf()
        if self.metallic_roughness_texture:
            pbr["metallicRoughnessTexture"] = self.metallic_roughness_texture.to_gltf()
        d: dict = {"name": self.name or "material", "pbrMetallicRoughness": pbr}
        if self.normal_texture:
            d["normalTexture"] = self.normal_texture.to_gltf("scale")
        if self.occlusion_texture:
            d["occlusionTexture"] = self.occlusion_texture.to_gltf("strength")
        if self.emissive_texture:
            d["emissiveTexture"] = self.emissive_texture.to_gltf()
        if any(float(x) for x in self.emissive_factor):
            d["emissiveFactor"] = [float(x) for x in self.emissive_factor]
        if self.alpha_mode != "OPAQUE":
            d["alphaMode"] = self.alpha_mode
            if self.alpha_mode == "MASK":
                d["alphaCutoff"] = float(self.alpha_cutoff)
        if self.double_sided:
            d["doubleSided"] = True
        if self.extensions:
            d["extensions"] = copy.deepcopy(self.extensions)
        return d

    @classmethod
    def from_gltf(cls, d: dict) -> "Material":
        pbr = d.get("pbrMetallicRoughness", {}) or {}
        return cls(
            name=str(d.get("name", "")),
            base_color_factor=tuple(float(x) for x in pbr.get("baseColorFactor", (1.0, 1.0, 1.0, 1.0))),
            base_color_texture=TextureRef.from_gltf(pbr.get("baseColorTexture")),
            metallic_factor=float(pbr.get("metallicFactor", 1.0)),
            roughness_factor=float(pbr.get("roughnessFactor", 1.0)),
            metallic_roughness_texture=TextureRef.from_gltf(pbr.get("metallicRoughnessTexture")),
            normal_texture=TextureRef.from_gltf(d.get("normalTexture"), "scale"),
            occlusion_texture=TextureRef.from_gltf(d.get("occlusionTexture"), "strength"),
            emissive_factor=tuple(float(x) for x in d.get("emissiveFactor", (0.0, 0.0, 0.0))),
            emissive_texture=TextureRef.from_gltf(d.get("emissiveTexture")),
            alpha_mode=str(d.get("alphaMode", "OPAQUE")),
            alpha_cutoff=float(d.get("alphaCutoff", 0.5)),
            double_sided=bool(d.get("doubleSided", False)),
            extensions=copy.deepcopy(d.get("extensions", {})) or {},
        )


@dataclass
class Primitive:
    """One drawable piece of the input, over a subset of the merged mesh's vertices.

    Attributes:
        verts_index: (n,) int64 merged-mesh vertex of each primitive vertex (a merged
            vertex may appear in several primitives, or several times in one where a
            UV seam splits it).
        faces: (f, 3) int64 triangles over the primitive's own vertices (0..n-1).
        uvs: {set: (n, 2) float} every TEXCOORD set, glTF orientation.
        colors: (n, 4) float RGBA in [0, 1], or None.
        normals: (n, 3) unit normals in the file frame as posed in the file, or None.
        material: index into :attr:`Look.materials`, or None for the default material.
        mesh: which input mesh the primitive belongs to (primitives of one mesh are
            written as one glTF mesh). mesh_name: its name.
    """

    verts_index: np.ndarray
    faces: np.ndarray
    uvs: dict[int, np.ndarray] = field(default_factory=dict)
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None
    material: int | None = None
    mesh: int = 0
    mesh_name: str = ""

    @property
    def num_vertices(self) -> int:
        return int(len(self.verts_index))


@dataclass
class Look:
    """Primitives, materials, textures and images of one input (see the module docstring)."""

    primitives: list[Primitive] = field(default_factory=list)
    materials: list[Material] = field(default_factory=list)
    textures: list[Texture] = field(default_factory=list)
    images: list[Image] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def is_plain(self) -> bool:
        """True when there is nothing to keep beyond the geometry: one primitive, no UVs,
        no colours and no material (the writers then use their default material)."""
        return (len(self.primitives) <= 1 and not self.materials and not self.images
                and all(not p.uvs and p.colors is None for p in self.primitives))

    def check(self, num_verts: int) -> None:
        """Raise ValueError unless every primitive indexes ``num_verts`` merged vertices consistently."""
        for k, p in enumerate(self.primitives):
            n = p.num_vertices
            if n == 0 or len(p.faces) == 0:
                raise ValueError(f"primitive {k} is empty")
            if p.verts_index.min() < 0 or p.verts_index.max() >= num_verts:
                raise ValueError(f"primitive {k} indexes vertices outside 0..{num_verts - 1}")
            if p.faces.min() < 0 or p.faces.max() >= n:
                raise ValueError(f"primitive {k} has face indices outside its {n} vertices")
            for s, uv in p.uvs.items():
                if np.shape(uv) != (n, 2):
                    raise ValueError(f"primitive {k} UV set {s} has shape {np.shape(uv)}, expected ({n}, 2)")
            if p.colors is not None and np.shape(p.colors) != (n, 4):
                raise ValueError(f"primitive {k} colours have shape {np.shape(p.colors)}")
            if p.normals is not None and np.shape(p.normals) != (n, 3):
                raise ValueError(f"primitive {k} normals have shape {np.shape(p.normals)}")
            if p.material is not None and not 0 <= p.material < len(self.materials):
                raise ValueError(f"primitive {k} uses material {p.material} of {len(self.materials)}")
        for m in self.materials:
            for t in m.texture_refs():
                if not 0 <= t.index < len(self.textures):
                    raise ValueError(f"material {m.name!r} uses texture {t.index} of {len(self.textures)}")
        for t in self.textures:
            if not 0 <= t.image < len(self.images):
                raise ValueError(f"a texture uses image {t.image} of {len(self.images)}")


def image_mime(data: bytes, fallback: str = "image/png") -> str:
    """The MIME type of encoded image bytes, from their magic number."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "image/webp"
    if data[:2] == b"BM":
        return "image/bmp"
    if data[:4] in (b"II*\x00", b"MM\x00*"):
        return "image/tiff"
    if data[:12] == b"\xabKTX 20\xbb\r\n\x1a\n":
        return "image/ktx2"
    if data[:4] == b"DDS ":
        return "image/vnd-ms.dds"
    if data[:10] == b"\x00\x00\x02\x00\x00\x00\x00\x00\x00\x00" or data[-18:-2] == b"TRUEVISION-XFILE":
        return "image/x-tga"
    return fallback


#: Images glTF 2.0 core can embed; others are converted to PNG (see :func:`gltf_image`).
GLTF_MIMES = ("image/png", "image/jpeg")


def gltf_image(img: Image) -> tuple[bytes, str]:
    """Bytes and MIME type glTF can hold: PNG/JPEG as they are, anything else (TGA, BMP,
    TIFF: common in FBX) decoded with Pillow and re-encoded as PNG."""
    if img.mime in GLTF_MIMES:
        return img.data, img.mime
    import io

    from PIL import Image as PILImage

    try:
        with PILImage.open(io.BytesIO(img.data)) as im:
            buf = io.BytesIO()
            im.save(buf, format="PNG")
    except Exception as e:  # noqa: BLE001 - Pillow raises many types for images it cannot read
        raise ValueError(f"image {img.name or '(unnamed)'}: cannot convert {img.mime} to PNG ({e})") from None
    return buf.getvalue(), "image/png"


def smooth_normals(verts: np.ndarray, faces: np.ndarray, weld_key: np.ndarray | None = None) -> np.ndarray:
    """Area-weighted vertex normals, shared across coincident vertices.

    Args:
        verts: (V, 3) positions. faces: (F, 3).
        weld_key: (V, 3) positions whose exact coincidence says two vertices are one
            point of the surface (a UV seam split); default ``verts``.
    Returns:
        (V, 3) float64 unit normals (``[0, 1, 0]`` where undefined).
    """
    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    key = v if weld_key is None else np.asarray(weld_key)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    tri = v[f]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    acc = np.zeros((int(inv.max()) + 1, 3))
    for k in range(3):
        np.add.at(acc, inv[f[:, k]], fn)
    n = acc[inv]
    ln = np.linalg.norm(n, axis=1)
    ok = ln > 1e-30
    n[ok] /= ln[ok, None]
    n[~ok] = (0.0, 1.0, 0.0)
    return n


def bind_normals(normals: np.ndarray, weights: np.ndarray, lbs_mats: np.ndarray) -> np.ndarray:
    """Carry posed normals back to the bind pose through the skin.

    A vertex skinned by the blended matrix ``A`` (bind -> posed) has its normal mapped by
    ``A^-T``; so the bind normal is ``A^T n`` renormalised.

    Args:
        normals: (n, 3) posed unit normals (output frame). weights: (n, J).
        lbs_mats: (J, 4, 4) bind -> posed skinning matrices.
    Returns:
        (n, 3) unit bind-pose normals.
    """
    A = np.einsum("vj,jab->vab", np.asarray(weights, dtype=np.float64), np.asarray(lbs_mats)[:, :3, :3])
    out = np.einsum("vba,vb->va", A, np.asarray(normals, dtype=np.float64))
    ln = np.linalg.norm(out, axis=1)
    ok = ln > 1e-20
    out[ok] /= ln[ok, None]
    out[~ok] = (0.0, 1.0, 0.0)
    return out


def plain_look(num_verts: int, faces: np.ndarray) -> Look:
    """A look of one primitive over every vertex, without material (today's default)."""
    return Look(primitives=[Primitive(np.arange(num_verts), np.asarray(faces, dtype=np.int64))])


def split_corners(corner_vert: np.ndarray, tri_corner: np.ndarray, corner_attrs: list[np.ndarray],
                  tri_group: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray, list[np.ndarray]]]:
    """Turn per-corner attributes (FBX and OBJ store UVs per face corner) into glTF-style
    vertices: one per distinct (position, attributes) pair, one primitive per group.

    Args:
        corner_vert: (C,) position index of each corner.
        tri_corner: (F, 3) corners of each triangle.
        corner_attrs: arrays (C, k) of per-corner attributes (UVs, colours, normals).
        tri_group: (F,) group (material slot) of each triangle.
    Returns:
        per group, in increasing order: (group, verts_index (n,), faces (f, 3), [attrs (n, k)]).
    """
    corner_vert = np.asarray(corner_vert, dtype=np.int64)
    tri_corner = np.asarray(tri_corner, dtype=np.int64)
    tri_group = np.asarray(tri_group, dtype=np.int64)
    cols = [corner_vert[:, None].astype(np.float64)] + [np.asarray(a, dtype=np.float64).reshape(len(corner_vert), -1)
                                                        for a in corner_attrs]
    key = np.concatenate(cols, axis=1) if cols else corner_vert[:, None]
    out = []
    for g in np.unique(tri_group):
        tc = tri_corner[tri_group == g]
        used = np.unique(tc.reshape(-1))
        _, first, inv = np.unique(key[used], axis=0, return_index=True, return_inverse=True)
        inv = inv.reshape(-1)
        remap = np.full(len(corner_vert), -1, dtype=np.int64)
        remap[used] = inv
        reps = used[first]
        out.append((int(g), corner_vert[reps], remap[tc],
                    [np.asarray(a).reshape(len(corner_vert), -1)[reps] for a in corner_attrs]))
    return out


def look_normals(result) -> list[np.ndarray] | None:
    """Bind-pose normals of every primitive of ``result.look`` (a :class:`autorig.stages.RigResult`).

    Primitives whose input carried normals get them through the rig's skin (so hard
    edges and authored normals survive, :func:`bind_normals`); the others get smooth
    normals of the T-pose mesh, shared across seams (vertices at one input position).
    """
    look = getattr(result, "look", None)
    if look is None or not look.primitives:
        return None
    smooth = None
    M = None
    R = np.asarray(result.normalization.rotation, dtype=np.float64)
    out = []
    for p in look.primitives:
        if p.normals is not None:
            if M is None:
                M = result.lbs_matrices()
            out.append(bind_normals(np.asarray(p.normals) @ R.T, result.weights[p.verts_index], M))
        else:
            if smooth is None:
                smooth = smooth_normals(result.unposed_verts, result.faces, weld_key=result.input_verts)
            out.append(smooth[p.verts_index])
    return out


def look_summary(look: Look | None) -> dict:
    """What report.json says about the look: counts of meshes, primitives, UV sets,
    coloured primitives, materials, textures and images (zeros and one primitive when None)."""
    if look is None:
        return {"meshes": 1, "primitives": 1, "uv_sets": 0, "colored_primitives": 0, "materials": 0,
                "textures": 0, "images": 0}
    return {"meshes": len({p.mesh for p in look.primitives}), "primitives": len(look.primitives),
            "uv_sets": max((len(p.uvs) for p in look.primitives), default=0),
            "colored_primitives": sum(p.colors is not None for p in look.primitives),
            "materials": len(look.materials), "textures": len(look.textures), "images": len(look.images)}
